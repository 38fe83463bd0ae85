r"""Exact search with scipy's kd-tree, the official PRDC code's choice."""

from __future__ import annotations

import numpy as np
import torch

from prdc_torchrl.transforms._search.common import TIE_TOLERANCE, select

__all__ = ["KDTreeSearch"]


class KDTreeSearch:
    r""":class:`scipy.spatial.cKDTree` over float64 keys, on the CPU.

    Building costs :math:`O(U \log U)` for :math:`U` keys; a query costs about
    :math:`O(M \log U)` near the keys and grows towards :math:`O(U M)` far from them.
    Each query asks the tree for one neighbour more than it needs: when that one is
    as far as the ``k``-th (within :data:`~.common.TIE_TOLERANCE`), every key that
    far is fetched (``query_ball_point``), so that :func:`~.common.select` breaks the
    tie as every engine does.

    Args:
        keys: ``[U, M]`` float64 keys.
        workers: threads of a query, ``-1`` for all cores.
    """

    # Queries searched per call under a bound: sorted by bound, so that each call's
    # bound (its largest) is tight for most of its queries.
    _GROUP = 64

    def __init__(self, keys: torch.Tensor, workers: int) -> None:
        from scipy.spatial import cKDTree

        self.keys = keys.cpu()
        self.tree = cKDTree(self.keys.numpy())
        self.workers = workers

    def search(
        self,
        queries: torch.Tensor,
        k: int,
        bound: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The ``k`` nearest key ids of each query and their distances, ``[B, k]``.

        ``bound``: a known upper bound on each query's ``k``-th distance, which
        prunes the tree.
        """
        workers = self.workers
        queries = queries.cpu()
        points = queries.numpy()
        wanted = min(k + 1, self.tree.n)
        distance, index = self._query(points, wanted, k, bound, workers)
        candidates = torch.from_numpy(index.astype(np.int64))
        candidates[candidates >= self.tree.n] = -1
        if wanted == k:
            return select(queries, self.keys, candidates, k)
        kth = distance[:, k - 1]
        tied = np.flatnonzero(distance[:, k] <= kth * (1 + TIE_TOLERANCE))
        if tied.size == 0:
            return select(queries, self.keys, candidates, k)
        found_d, found_i = select(queries, self.keys, candidates, k)
        radius = kth[tied] * (1 + TIE_TOLERANCE)
        balls = self.tree.query_ball_point(points[tied], radius, workers=workers)
        width = max(len(ball) for ball in balls)
        padded = torch.full((tied.size, width), -1, dtype=torch.int64)
        for row, ball in enumerate(balls):
            padded[row, : len(ball)] = torch.as_tensor(ball, dtype=torch.int64)
        rows = torch.from_numpy(tied)
        found_d[rows], found_i[rows] = select(queries[rows], self.keys, padded, k)
        return found_d, found_i

    def _query(self, points: np.ndarray, wanted: int, k: int, bound, workers: int):
        ks = list(range(1, wanted + 1))
        if bound is None:
            return self.tree.query(points, k=ks, workers=workers)
        bound_np = bound.cpu().numpy()
        distance = np.empty((points.shape[0], wanted))
        index = np.empty((points.shape[0], wanted), dtype=np.int64)
        order = np.argsort(bound_np)
        for start in range(0, order.shape[0], self._GROUP):
            group = order[start : start + self._GROUP]
            # Widened: the tree's own float64 distances may round past the bound, and
            # a key tying with the k-th must be found too.
            limit = float(bound_np[group].max()) * (1 + 2 * TIE_TOLERANCE) + 1e-300
            distance[group], index[group] = self.tree.query(
                points[group], k=ks, workers=workers, distance_upper_bound=limit
            )
        # One of the k nearest beyond the bound: only if the bound was not one.
        lost = (index[:, :k] >= self.tree.n).any(-1)
        if lost.any():
            distance[lost], index[lost] = self.tree.query(points[lost], k=ks, workers=workers)
        return distance, index
