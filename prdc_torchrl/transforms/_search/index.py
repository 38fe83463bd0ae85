r"""The exact index over a dataset's keys: duplicates merged, one engine, dataset rows out."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from prdc_torchrl.transforms._search.adaptive import AdaptiveSearch
from prdc_torchrl.transforms._search.brute_force import BruteForceSearch
from prdc_torchrl.transforms._search.kdtree import KDTreeSearch
from prdc_torchrl.transforms._search.state_candidates import StateCandidates

__all__ = ["ENGINES", "ExactIndex"]

#: The engines by the name :class:`~prdc_torchrl.NearestNeighborTransform` gives them.
ENGINES = ("kdtree", "torch", "adaptive")


@dataclass
class _Duplicates:
    """Rows that share a key, grouped: key ids are numbered in the order of their
    lowest row, so that the lowest id is the lowest row."""

    first_row: torch.Tensor  # [U] the lowest row of each key
    members: torch.Tensor  # [N] rows sorted by key id, then by row
    starts: torch.Tensor  # [U] each key's first position in ``members``
    counts: torch.Tensor  # [U] rows per key


def _deduplicate(keys: torch.Tensor) -> tuple[torch.Tensor, _Duplicates | None]:
    # Identical rows have identical projections (summed column by column, elementwise,
    # in a fixed order, so wherever the row is); distinct rows rarely do. With no
    # projection repeated, no key repeats, and the full sort of the rows is skipped.
    # Column by column also makes no temporary of the keys' size.
    weights = torch.linspace(1.0, 2.0, keys.shape[1], dtype=keys.dtype, device=keys.device)
    projection = keys[:, 0] * weights[0]
    term = torch.empty_like(projection)
    for column in range(1, keys.shape[1]):
        projection += torch.mul(keys[:, column], weights[column], out=term)
    # Sorted in place by numpy: torch's sort returns a copy and the order beside it.
    projection = projection.cpu().numpy()
    projection.sort()
    if not (projection[1:] == projection[:-1]).any():
        return keys, None
    unique, inverse = torch.unique(keys, dim=0, return_inverse=True)
    n, u = keys.shape[0], unique.shape[0]
    if u == n:
        return keys, None
    rows = torch.arange(n, device=keys.device)
    first = torch.full((u,), n, dtype=torch.int64, device=keys.device)
    first = first.scatter_reduce(0, inverse, rows, "amin")
    order = first.argsort()
    rank = torch.empty_like(order)
    rank[order] = torch.arange(u, device=keys.device)
    group = rank[inverse]
    counts = torch.bincount(group, minlength=u)
    duplicates = _Duplicates(
        first_row=first[order],
        members=group.argsort(stable=True),
        starts=counts.cumsum(0) - counts,
        counts=counts,
    )
    return unique[order], duplicates


class ExactIndex:
    r"""Exact ``k`` nearest dataset rows of float64 queries, ties to the lowest row.

    Rows with identical keys are indexed once (a dataset of repeated transitions,
    such as lineworld's, shrinks to its distinct keys); the ``k`` nearest rows are then
    the ``k`` first of the rows of the nearest keys, in the order (distance, row).

    Args:
        keys: ``[N, M]`` float64 keys of every dataset row, :math:`\beta z(s) \oplus a`.
        states: ``[N, obs_dim]`` float64 normalised states :math:`z(s)` of the rows,
            for the state candidates (``None`` without them).
        beta: the weight of the state in ``keys``.

    Keyword Args:
        engine: ``"kdtree"``, ``"torch"`` (the brute-force scan) or ``"adaptive"``
            (on the CPU, the tree or the scan per search).
        k: neighbours per query, for the state candidates' stages.
        state_candidates: rows per state-candidate list; 0 for none.
        workers: kd-tree threads.
        threads: CPU threads of the scan.
        chunk_size: keys per matrix product of the scan.
        cache_dir: where the state-candidate lists are kept between runs; ``None``
            for nowhere.
    """

    def __init__(
        self,
        keys: torch.Tensor,
        states: torch.Tensor | None,
        beta: float,
        *,
        engine: str,
        k: int,
        state_candidates: int,
        workers: int,
        threads: int,
        chunk_size: int,
        cache_dir=None,
    ) -> None:
        self.keys = keys
        unique, self.duplicates = _deduplicate(keys)
        self.distinct = unique.shape[0]
        if engine == "kdtree":
            self.engine = KDTreeSearch(unique, workers)
        elif engine == "torch":
            self.engine = BruteForceSearch(unique, chunk_size, threads)
        else:
            self.engine = AdaptiveSearch(unique, workers, chunk_size, threads)
        self.candidates = (
            StateCandidates(keys, states, beta, state_candidates, k, cache_dir=cache_dir)
            if state_candidates else None
        )

    def wait(self) -> None:
        """Blocks until the state-candidate lists are built (see :mod:`.state_candidates`)."""
        if self.candidates is not None:
            self.candidates.wait()

    def close(self) -> None:
        """Stops building the lists of an index that is being replaced."""
        if self.candidates is not None:
            self.candidates.stop()

    def search(
        self, queries: torch.Tensor, k: int, rows: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Distances ``[B, k]`` (float64) and dataset rows ``[B, k]`` of the ``k`` nearest.

        ``rows``: the dataset row each query's state comes from, which lets the state
        candidates answer without the engine (see :mod:`.state_candidates`).
        """
        if self.candidates is not None and rows is not None:
            return self.candidates.search(queries, rows, k, self.search_engine)
        return self.search_engine(queries, k, None)

    def search_engine(
        self, queries: torch.Tensor, k: int, bound: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The engine's answer, in dataset rows."""
        found = self.duplicates
        if found is not None and k > 1:
            # A bound on the k-th row is no bound on the k-th distinct key, which may lie
            # beyond it when rows repeat.
            bound = None
        distance, ids = self.engine.search(queries, min(k, self.distinct), bound)
        device = self.keys.device
        distance, ids = distance.to(device), ids.to(device)
        if found is None:
            return distance, ids
        if k == 1:
            return distance, found.first_row[ids]
        # Each key found contributes its lowest rows, at most k; the k first rows in the
        # order (distance, row) are among them.
        offset = torch.arange(k, device=device)
        position = found.starts[ids].unsqueeze(-1) + offset
        valid = offset < found.counts[ids].unsqueeze(-1)
        rows = found.members[position.clamp(max=found.members.shape[0] - 1)]
        n = self.keys.shape[0]
        rows = rows.masked_fill(~valid, n).flatten(1)
        dist = distance.unsqueeze(-1).expand_as(valid).masked_fill(~valid, float("inf")).flatten(1)
        order = rows.argsort(dim=1, stable=True)
        order = order.gather(1, dist.gather(1, order).argsort(dim=1, stable=True))[:, :k]
        return dist.gather(1, order), rows.gather(1, order)
