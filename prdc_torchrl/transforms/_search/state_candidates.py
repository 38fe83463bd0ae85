r"""State candidates: per-row lists of the nearest dataset states, with a certificate.

A PRDC query is :math:`(\beta z(s_i)) \oplus \pi(s_i)` for a dataset row :math:`i`.
Any key :math:`x_j` is at least :math:`\beta\|z(s_i) - z(s_j)\|` from it, its state
part alone. So if row :math:`i`'s candidates are the :math:`K` rows with the states
nearest to :math:`s_i`, and :math:`r_i` is the state distance of the nearest row left
out, a key off the list is at least :math:`r_i` away:

.. math::

    \|q - x_j\| \ge \beta \|z(s_i) - z(s_j)\| \ge r_i
    \quad \text{for every } j \text{ not among } i\text{'s candidates},

and when the ``k``-th nearest candidate is closer than :math:`r_i`, the candidates
hold the exact answer. The candidates are tried in stages of growing length (8, 16,
then 32 rows for :math:`K = 32`), each certified by the state distance of the first
row beyond it, each stage only for the queries the previous ones left. The rest go
to the index's engine, told that their ``k``-th neighbour is no farther than their
``k``-th candidate, which prunes the tree and lets the scan skip far chunks.
"""

from __future__ import annotations

import numpy as np
import torch

from prdc_torchrl.transforms._search.common import select

__all__ = ["StateCandidates"]


class StateCandidates:
    r"""Per-row candidate lists and the radii that certify them.

    ``lists[i]``: the ``K`` rows whose states :math:`z(s_j)` are nearest to
    row ``i``'s (``i`` among them), nearest first. ``stages``: ``(width, radius)``
    pairs, widths 8, 16, ... up to ``K`` (halving from ``K`` while at least
    ``max(k, 8)``), ``radius[i]`` the state distance of the first row beyond the
    first ``width`` rows of ``lists[i]`` (``inf`` when every row is listed).

    Args:
        keys: ``[N, M]`` float64 keys of every dataset row, :math:`\beta z(s) \oplus a`.
        states: ``[N, obs_dim]`` float64 normalised states :math:`z(s)` of the rows: the
            lists are built on them and the radii scaled by :math:`\beta`, so that they
            do not depend on :math:`\beta` (and can be cached, :mod:`.cache`).
        beta: the weight of the state in ``keys``.
        size: ``K``, rows per list.
        k: neighbours per query.

    Keyword Args:
        cache_dir: where the lists are kept between runs (:class:`.cache.ListCache`);
            ``None`` builds them every time.
    """

    # Relative float64 rounding margin of the certificate: the distances compared are
    # sums of at most a few hundred squares, each correct to about 1e-16.
    _MARGIN = 1e-12
    _BUILD_BLOCK = 65536
    # Rows of the first stage (benchmarks/README.md, query_backends.py).
    _MIN_HEAD = 8

    def __init__(self, keys: torch.Tensor, states: torch.Tensor, beta: float, size: int, k: int,
                 *, cache_dir=None) -> None:
        n = keys.shape[0]
        self.keys = keys
        self.obs_dim = states.shape[-1]
        # A difference of two keys is rounded relative to the keys, not to the
        # difference: an absolute margin covers near-identical states.
        self._slack = self._MARGIN * float(keys.abs().max())
        widths = [size]
        while size < n and widths[0] // 2 >= max(k, self._MIN_HEAD):
            widths.insert(0, widths[0] // 2)
        #: ``"hit"`` when the lists came from the cache, else why they were built.
        self.cache_status = None
        if size >= n:
            lists = np.broadcast_to(np.arange(n), (n, n))
            radii = np.full((n, 1), np.inf)
        else:
            plain = states.to(torch.float64).cpu().numpy()
            if cache_dir is None:
                lists, radii = self._build(plain, size, widths)
            else:
                from prdc_torchrl.transforms._search.cache import ListCache

                cache = ListCache(cache_dir, plain, size, widths)
                with cache.locked():
                    found = cache.load()
                    self.cache_status = cache.status
                    lists, radii = found if found is not None else self._build(plain, size, widths)
                    if found is None:
                        cache.save(lists, radii)
            radii = radii * beta
        self.lists = torch.from_numpy(np.ascontiguousarray(lists, dtype=np.int32)).to(keys.device)
        self.stages = [
            (width, torch.from_numpy(np.ascontiguousarray(radii[:, i])).to(keys.device))
            for i, width in enumerate(widths)
        ]

    def _build(self, states: np.ndarray, size: int, widths: list[int]):
        from scipy.spatial import cKDTree
        from tqdm.auto import tqdm

        n = states.shape[0]
        tree = cKDTree(states)
        lists = np.empty((n, size), dtype=np.int32)
        radii = np.empty((n, len(widths)))
        # In blocks, so that the float64 distances of all K + 1 neighbours of all N rows
        # never exist at once; workers=-1: one pass at build time, unlike queries. The
        # bar shows on terminals only (disable=None).
        bar = tqdm(total=n, desc="state candidates", unit="row", disable=None, leave=False)
        with bar:
            for start in range(0, n, self._BUILD_BLOCK):
                block = states[start : start + self._BUILD_BLOCK]
                distance, index = tree.query(block, k=size + 1, workers=-1)
                lists[start : start + block.shape[0]] = index[:, :size]
                radii[start : start + block.shape[0]] = distance[:, widths]
                bar.update(block.shape[0])
        return lists, radii

    @property
    def radius(self) -> torch.Tensor:
        """The state distance of the nearest row off each whole list."""
        return self.stages[-1][1]

    def search(self, queries: torch.Tensor, rows: torch.Tensor, k: int, engine):
        """The ``k`` nearest rows of each query, through the candidates where certified.

        Args:
            queries: ``[B, M]`` float64 keys.
            rows: ``[B]`` the dataset row each query was made at.
            k: neighbours per query.
            engine: ``engine(queries, k, bound)``, the full search for the rest.
        """
        own_state = self.keys[rows, : self.obs_dim]
        # radius 0: the row's state repeats more than K times, nothing can be certified.
        eligible = (self.radius[rows] > 0) & (queries[:, : self.obs_dim] == own_state).all(-1)
        if not bool(eligible.any()):
            return engine(queries, k, None)
        distance = torch.empty(queries.shape[0], k, dtype=queries.dtype, device=queries.device)
        index = torch.empty(queries.shape[0], k, dtype=torch.int64, device=queries.device)
        unsettled = torch.ones_like(eligible)
        searched = unsettled.clone()  # the first stage bounds every query, eligible or not
        for width, radius in self.stages:
            sub = searched.nonzero().squeeze(-1)
            lists = self.lists[rows[sub], :width].long()
            distance[sub], index[sub] = select(queries[sub], self.keys, lists, k)
            certified = eligible[sub] & (
                distance[sub, -1] * (1 + self._MARGIN) + self._slack
                < radius[rows[sub]] * (1 - self._MARGIN)
            )
            unsettled[sub[certified]] = False
            searched = unsettled & eligible
            if not bool(searched.any()):
                break
        if not bool(unsettled.any()):
            return distance, index
        missing = unsettled.nonzero().squeeze(-1)
        full_d, full_i = engine(queries[missing], k, distance[missing, -1])
        distance[missing] = full_d.to(distance)
        index[missing] = full_i.to(index)
        return distance, index
