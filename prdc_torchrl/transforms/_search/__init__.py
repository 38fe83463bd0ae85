r"""The exact search behind :class:`~prdc_torchrl.NearestNeighborTransform`.

A query meets, in this order:

1. :mod:`.index` (:class:`ExactIndex`): identical dataset keys (lineworld's repeated
   transitions) are indexed once; a query given its dataset row goes to 2 (when the
   index has lists), any other to 3.
2. :mod:`.state_candidates`, for a query made at a dataset row's own state (every PRDC
   actor update): the row's list of the rows with the nearest states answers when a
   certificate proves the answer exact. Other queries, and those it cannot certify,
   go to 3 with an upper bound on their distance. Built in a background thread at
   the lowest CPU priority (or read from :mod:`.cache`, which keeps the lists on
   disk between runs); off with ``state_candidates=0``.
3. One engine, chosen by ``backend``: :mod:`.kdtree` (scipy's ``cKDTree``, on the
   CPU; cheap near the data), :mod:`.brute_force` (float32 matrix products under an
   error bound, then a float64 re-score; the engine on CUDA), or :mod:`.adaptive`
   (the CPU default: the tree or the scan, whichever has cost less lately; the scan
   wins far from the data, early in training).

:mod:`.common` holds the float64 distance and the tie rule that every path uses, so
which path answered never changes a result. ``benchmarks/README.md`` has the measured
regime of each path. To read how a neighbour is found: :mod:`.common`,
:mod:`.kdtree`, :mod:`.index`, then :mod:`.state_candidates`.
"""

from prdc_torchrl.transforms._search.index import ENGINES, ExactIndex

__all__ = ["ENGINES", "ExactIndex"]
