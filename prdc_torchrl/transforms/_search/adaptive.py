r"""On the CPU: the kd-tree or the brute-force scan, whichever has cost least lately."""

from __future__ import annotations

import time

import numpy as np
import torch

from prdc_torchrl.transforms._search.brute_force import BruteForceSearch
from prdc_torchrl.transforms._search.kdtree import KDTreeSearch

__all__ = ["AdaptiveSearch"]


class AdaptiveSearch:
    """The kd-tree (on ``workers`` threads) or the brute-force scan (on ``threads``),
    whichever has cost least per query lately (measured wall time).

    All paths are exact and agree on every tie (:mod:`~.common`), so the choice
    changes the cost, never the answer. Their costs differ by orders of magnitude
    with how far the queries lie from the data: the tree prunes near it; the scan
    costs about the same everywhere, less within a bound, since its keys are stored
    in the tree's leaf order with each chunk's bounding box and chunks farther than
    the bound are skipped.

    Costs are kept per size of call (queries in powers of two, :meth:`size_class`):
    the scan has a fixed cost per chunk, so a call of a few queries costs it nearly
    what a full batch does, unlike the tree. Each call takes the path whose running
    mean cost per query in its size class is lowest; a path not yet measured counts
    as free, so that the first searches measure each path on real queries, and a
    class seen for the first time starts from the nearest measured class's
    estimates. Another path is measured again on a whole call once its estimate is
    ``_REFRESH`` times its cost ratio calls of that class old, so that a change of
    regime is seen while re-measuring wastes at most about 1/``_REFRESH`` of the
    search time per path. (Probing with a few queries instead would mislead: the
    tree's cost per query is much higher on tiny calls; ``benchmarks/README.md``.)
    """

    _REFRESH = 20
    # Weight of the past in the running mean of the path in use.
    _DECAY = 0.8
    # Calls of more queries than this share one size class.
    _LARGEST_CLASS = 8

    def __init__(self, keys: torch.Tensor, workers: int, chunk_size: int, threads: int) -> None:
        self.tree = KDTreeSearch(keys, workers)
        # In the tree's leaf order, so that the scan can skip chunks far from a query.
        leaf_order = torch.from_numpy(self.tree.tree.indices.astype(np.int64))
        self.scan = BruteForceSearch(keys, chunk_size, threads, leaf_order)
        # An unmeasured path has cost 0 and is tried first.
        self.paths = {"tree": self.tree, "scan": self.scan}
        # Per size class: each path's cost per query, and calls since it was measured.
        self.cost: dict[int, dict[str, float]] = {}
        self.age: dict[int, dict[str, int]] = {}
        # Untimed: a first call pays once for what later calls reuse. No timed
        # calibration: on dataset keys, without the bounds that real searches have, it
        # would put the scan's cost several times too high and keep the costlier tree
        # in use early in training (benchmarks/README.md).
        self.scan.search(keys[:1], 1)

    @classmethod
    def size_class(cls, queries: int) -> int:
        """``ceil(log2(queries))``, at most ``_LARGEST_CLASS``."""
        return min(max(queries - 1, 0).bit_length(), cls._LARGEST_CLASS)

    def _class_costs(self, size_class: int) -> tuple[dict[str, float], dict[str, int]]:
        if size_class not in self.cost:
            nearest = min(self.cost, key=lambda c: abs(c - size_class), default=None)
            start = self.cost[nearest] if nearest is not None else dict.fromkeys(self.paths, 0.0)
            self.cost[size_class] = dict(start)
            self.age[size_class] = dict.fromkeys(self.paths, 0)
        return self.cost[size_class], self.age[size_class]

    def search(
        self, keys: torch.Tensor, k: int, bound: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        cost, age = self._class_costs(self.size_class(keys.shape[0]))
        best = min(cost, key=cost.get)
        for name, calls in age.items():
            if calls >= self._REFRESH * cost[name] / max(cost[best], 1e-12):
                return self._run(name, keys, k, bound, refresh=True)
        return self._run(best, keys, k, bound, refresh=False)

    def _run(self, name, keys, k, bound, refresh):
        start = time.perf_counter()
        result = self.paths[name].search(keys, k, bound)
        cost, age = self._class_costs(self.size_class(keys.shape[0]))
        measured = (time.perf_counter() - start) / max(keys.shape[0], 1)
        past = cost[name]
        cost[name] = (
            measured if refresh or past == 0.0 else self._DECAY * past + (1 - self._DECAY) * measured
        )
        for other in age:
            age[other] = 0 if other == name else age[other] + 1
        return result
