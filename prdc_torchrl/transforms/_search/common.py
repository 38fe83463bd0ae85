r"""What every search engine shares: one float64 distance, one order, one tie rule.

Every engine answers with the ``k`` keys nearest to each query in the order of
``(distance, key id)``, the distance being :func:`squared_distances`'s, computed the
same way whichever engine found the candidates. Engines differ only in how they
find a set of candidates that certainly holds those ``k`` keys; the choice among
the candidates is :func:`select`'s. So which engine ran never changes a result,
exact ties included: they go to the lowest key id, which the index numbers in the
order of the dataset rows.
"""

from __future__ import annotations

import torch

__all__ = ["F32_UNIT", "TIE_TOLERANCE", "select", "squared_distances"]

#: float32 rounding unit; the brute-force scan bounds its matrix-product error with it.
F32_UNIT = 2.0**-24
#: Relative gap under which an engine's own distance cannot tell two keys apart, so
#: both go to :func:`select`: far above float64 rounding (about 1e-16), far below
#: any real gap between keys.
TIE_TOLERANCE = 1e-9


def squared_distances(queries: torch.Tensor, keys: torch.Tensor) -> torch.Tensor:
    r"""Float64 :math:`\|q - x\|^2`, summed over the columns from left to right.

    ``queries`` and ``keys`` broadcast against each other; the last dimension is the
    key width. A cumulative sum adds the columns in a fixed order, so the value of a
    pair does not depend on the shape of the batch it was computed in.
    """
    return torch.cumsum((queries - keys).square(), -1)[..., -1]


def select(
    queries: torch.Tensor, keys: torch.Tensor, candidates: torch.Tensor, k: int
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""The ``k`` nearest of each query's candidates, ordered by (distance, id).

    Args:
        queries: ``[B, M]`` float64 queries.
        keys: ``[U, M]`` float64 keys, indexed by id.
        candidates: ``[B, C]`` key ids, ``C >= k``; ``-1`` pads a shorter list.
        k: how many to keep.

    Returns:
        the distances (not squared) and ids, both ``[B, k]``; a query with fewer
        than ``k`` candidates gets ``inf`` and ``-1`` in the missing places.
    """
    valid = candidates >= 0
    ids = candidates.clamp(min=0)
    distance = squared_distances(queries.unsqueeze(1), keys[ids])
    distance = distance.masked_fill(~valid, float("inf"))
    ids = ids.masked_fill(~valid, keys.shape[0])
    if k == 1:
        # The order's first: the least distance, then the least id at it.
        least = distance.amin(1, keepdim=True)
        ids = torch.where(distance == least, ids, keys.shape[0]).amin(1, keepdim=True)
        distance = least
    else:
        order = ids.argsort(dim=1, stable=True)
        order = order.gather(1, distance.gather(1, order).argsort(dim=1, stable=True))[:, :k]
        ids, distance = ids.gather(1, order), distance.gather(1, order)
    return distance.sqrt(), ids.masked_fill(ids == keys.shape[0], -1)
