r"""Exact brute-force search: float32 matrix products, then a float64 re-score."""

from __future__ import annotations

import torch

from prdc_torchrl.transforms._search.common import F32_UNIT, squared_distances

__all__ = ["BruteForceSearch"]


class BruteForceSearch:
    r"""Chunked brute force: float32 products, block minima, float64 re-score; exact.

    Each key is stored in float32 as :math:`(x, \|x\|^2)` and each query as
    :math:`(-2q, 1)`, so that one matrix product gives :math:`f(x)`, the float32 value
    of :math:`\|x\|^2 - 2 q^\top x`. It differs from the exact
    :math:`g(x) = \|q - x\|^2 - \|q\|^2` by at most
    :math:`E_q = (2M + 4) u (\|q\| + \max_j \|x_j\|)^2` (:math:`u = 2^{-24}`; rounding
    of the inputs, of :math:`\|x\|^2` and of an :math:`M + 1`-term dot product). The keys
    are cut into blocks of ``_BLOCK`` rows, and only each block's minimum of :math:`f` is
    kept. If :math:`U` is the ``k``-th smallest block minimum, ``k`` keys have
    :math:`g \le U + E_q`. So every key among the exact ``k`` nearest, ties included, has
    :math:`f \le U + 2 E_q`, and lies in a block whose minimum is that small. Those
    blocks are re-scored in float64: no key is ruled out on float32 alone, and ties go
    to the lowest row.

    Given ``order``, a permutation that puts nearby keys next to each other (a kd-tree's
    leaf order), the keys are stored in that order with each chunk's bounding box. A
    search given ``bound`` (an upper bound on each query's ``k``-th distance) then skips
    the chunks whose box lies farther than the bound from the query, which cannot hold
    any of its ``k`` nearest.
    """

    # Rows per block: the scan keeps 1/_BLOCK of the distance matrix, and each query
    # re-scores a few blocks in float64.
    _BLOCK = 64
    # Float64 distances computed at once while re-scoring (bounds memory when a query
    # has many keys at its nearest distance, e.g. duplicated transitions).
    _RESCORE = 2**22
    # f of the rows that pad the last chunk: far above any real key's, and finite.
    _PAD = 1e38

    def __init__(
        self,
        keys: torch.Tensor,
        chunk_size: int,
        threads: int,
        order: torch.Tensor | None = None,
    ) -> None:
        n, width = keys.shape
        self.keys64 = keys
        self.max_norm = keys.norm(dim=-1).max()
        # Whole blocks per chunk, so that no block straddles two matrix products.
        self.chunk_size = max(self._BLOCK, chunk_size // self._BLOCK * self._BLOCK)
        self.threads = threads if keys.device.type == "cpu" else None
        self.rows = order
        chunks = -(-n // self.chunk_size)
        padded = torch.zeros(chunks * self.chunk_size, width + 1, device=keys.device)
        padded[n:, width] = self._PAD
        self.keys32 = padded.view(chunks, self.chunk_size, width + 1)
        low = torch.empty(chunks, width, dtype=keys.dtype, device=keys.device)
        high = torch.empty_like(low)
        # Chunk by chunk, so that no reordered or float32 copy of all keys is made
        # beside the stored one.
        for chunk in range(chunks):
            start, stop = chunk * self.chunk_size, min((chunk + 1) * self.chunk_size, n)
            ordered = keys[start:stop] if order is None else keys[order[start:stop]]
            stored = ordered.to(torch.float32)
            padded[start:stop, :width] = stored
            padded[start:stop, width] = stored.pow(2).sum(-1)
            if order is not None:
                low[chunk], high[chunk] = ordered.aminmax(dim=0)
        self.boxes = None
        if order is not None:
            # Each chunk's box as float32 centre and half-width, dimension first: the box
            # test is one pass per dimension over [chunks, queries]. The half-width is the
            # farthest bound from the rounded centre (one float64 subtraction each),
            # rounded up to float32 and one step more, so that it covers every key.
            centre32 = ((low + high) / 2).to(torch.float32)
            half = torch.maximum(high - centre32.double(), centre32.double() - low)
            half32 = half.to(torch.float32)
            inf = torch.full_like(half32, float("inf"))
            half32 = torch.where(half32.double() < half, half32.nextafter(inf), half32).nextafter(inf)
            self.boxes = (centre32.T.contiguous(), half32.T.contiguous())

    def search(
        self,
        queries: torch.Tensor,
        k: int,
        bound: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The ``k`` nearest keys; ``bound``: a known upper bound on each ``k``-th
        distance, used to skip chunks when the keys have a spatial order."""
        if self.threads is None:
            return self._search(queries, k, bound)
        caller_threads = torch.get_num_threads()
        torch.set_num_threads(self.threads)
        try:
            return self._search(queries, k, bound)
        finally:
            torch.set_num_threads(caller_threads)

    def _search(self, queries, k, bound):
        batch, width = queries.shape
        augmented = torch.cat(
            [-2 * queries.to(torch.float32), queries.new_ones(batch, 1, dtype=torch.float32)], -1
        )
        if bound is None or self.boxes is None:
            owners, first_blocks, minima = self._scan_all(augmented)
        else:
            owners, first_blocks, minima = self._scan_near(augmented, queries, bound)
        if k == 1:
            kth = torch.full((batch,), float("inf"), device=queries.device)
            kth = kth.scatter_reduce(0, owners, minima.amin(1), "amin")
        else:
            dense = torch.full(
                (batch, self.keys32.shape[0] * self.keys32.shape[1] // self._BLOCK),
                float("inf"), device=queries.device,
            )
            blocks = first_blocks.unsqueeze(1) + torch.arange(minima.shape[1], device=queries.device)
            dense[owners.unsqueeze(1), blocks] = minima
            if dense.shape[1] >= k:
                kth = dense.topk(k, 1, largest=False).values[:, -1]
            else:  # fewer blocks than neighbours: no block minimum bounds the k-th key
                kth = torch.full((batch,), float("inf"), device=queries.device)
        error = (2 * width + 4) * F32_UNIT * (queries.norm(dim=-1) + self.max_norm).pow(2)
        limit = kth.to(torch.float64) + 2 * error
        # Rounded up to float32, so that the float32 comparison keeps every block <= limit.
        limit32 = (limit + limit.abs() * 1e-6 + 1e-30).to(torch.float32)
        pair, block = (minima <= limit32[owners].unsqueeze(1)).nonzero(as_tuple=True)
        return self._rescore(queries, first_blocks[pair] + block, owners[pair], k)

    def _scan_all(self, augmented):
        """Every chunk against every query: ``(owners, first blocks, minima)`` per pair."""
        batch = augmented.shape[0]
        chunks, size, _ = self.keys32.shape
        per_chunk = size // self._BLOCK
        minima = torch.empty(chunks, batch, per_chunk, device=augmented.device)
        for chunk in range(chunks):
            f = torch.mm(augmented, self.keys32[chunk].T)
            torch.amin(f.view(batch, per_chunk, self._BLOCK), -1, out=minima[chunk])
        owners = torch.arange(batch, device=augmented.device).repeat(chunks)
        first_blocks = torch.arange(chunks, device=augmented.device).repeat_interleave(batch)
        return owners, first_blocks * per_chunk, minima.view(chunks * batch, per_chunk)

    def _scan_near(self, augmented, queries, bound):
        """Only the chunks whose box lies within each query's ``bound``."""
        q32 = queries.to(torch.float32).T
        # Squared distance of each query to each chunk's box, [chunks, queries].
        centres, halves = self.boxes
        box_distance = torch.zeros(centres.shape[1], q32.shape[1], device=queries.device)
        for centre, half, q in zip(centres, halves, q32):
            gap = (centre.unsqueeze(1) - q).abs_().sub_(half.unsqueeze(1)).clamp_(min=0)
            box_distance.addcmul_(gap, gap)
        # Slack for the float32 box distance (relative and absolute, far above its error:
        # a few float32 roundings of each coordinate, the half-widths' norm at most
        # sqrt(M) times the largest key's).
        slack = 1e-5 * (1 + queries.norm(dim=-1) + queries.shape[1] ** 0.5 * self.max_norm)
        reach = (bound * (1 + 1e-5) + slack).to(torch.float32)
        chunk_of, owners = (box_distance <= reach.pow(2)).nonzero(as_tuple=True)
        counts = torch.bincount(chunk_of, minlength=self.keys32.shape[0])
        per_chunk = self.keys32.shape[1] // self._BLOCK
        minima = torch.empty(owners.shape[0], per_chunk, device=augmented.device)
        # Each pair's query, gathered once and sliced per chunk (pairs come chunk by chunk).
        paired = augmented[owners]
        hit = counts.nonzero().squeeze(-1)
        stops = counts.cumsum(0)[hit]
        for chunk, start, stop in zip(hit.tolist(), (stops - counts[hit]).tolist(), stops.tolist()):
            f = torch.mm(paired[start:stop], self.keys32[chunk].T)
            torch.amin(f.view(stop - start, per_chunk, self._BLOCK), -1, out=minima[start:stop])
        return owners, chunk_of * per_chunk, minima

    def _rescore(
        self, queries: torch.Tensor, blocks: torch.Tensor, owners: torch.Tensor, k: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The ``k`` nearest of each query among the keys of its ``(block, owner)`` pairs.

        A running top-``k`` per query is merged with each slice of pairs by three
        stable sorts (id, distance, query): the order of :func:`~.common.select`,
        with :func:`~.common.squared_distances`, so that the scan and the tree
        agree on every tie. For ``k = 1`` two per-query minima give that order's
        first: the least distance, then the least id at it.
        """
        n, width = self.keys64.shape
        batch, device = queries.shape[0], queries.device
        offsets = torch.arange(self._BLOCK, device=device)
        best_d = torch.full((batch, k), float("inf"), dtype=torch.float64, device=device)
        best_i = torch.full((batch, k), n, dtype=torch.long, device=device)
        best_o = torch.arange(batch, device=device).repeat_interleave(k)
        step = max(1, self._RESCORE // (self._BLOCK * width))
        for start in range(0, blocks.shape[0], step):
            stored = blocks[start : start + step].unsqueeze(1) * self._BLOCK + offsets
            owner = owners[start : start + step]
            valid = stored < n  # rows that pad the last chunk
            stored = stored.clamp(max=n - 1)
            rows = stored if self.rows is None else self.rows[stored]
            d = squared_distances(queries[owner].unsqueeze(1), self.keys64[rows])
            d = d.masked_fill(~valid, float("inf"))
            rows = rows.masked_fill(~valid, n)
            dist = torch.cat([best_d.view(-1), d.view(-1)])
            index = torch.cat([best_i.view(-1), rows.view(-1)])
            owner = torch.cat([best_o, owner.repeat_interleave(self._BLOCK)])
            if k == 1:
                least = torch.full_like(best_d.view(-1), float("inf"))
                least = least.scatter_reduce(0, owner, dist, "amin")
                at_least = dist == least[owner]
                first_id = torch.full_like(best_i.view(-1), n)
                first_id = first_id.scatter_reduce(0, owner[at_least], index[at_least], "amin")
                best_d, best_i = least.view(batch, 1), first_id.view(batch, 1)
                continue
            order = index.argsort(stable=True)
            order = order[dist[order].argsort(stable=True)]
            order = order[owner[order].argsort(stable=True)]
            counts = torch.bincount(owner, minlength=batch)
            first = counts.cumsum(0) - counts
            pick = order[(first.unsqueeze(1) + torch.arange(k, device=device)).view(-1)]
            best_d, best_i = dist[pick].view(batch, k), index[pick].view(batch, k)
        return best_d.sqrt(), best_i
