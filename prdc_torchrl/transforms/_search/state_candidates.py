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
row beyond it, each stage only for the queries the previous ones left, and scoring
only the rows it adds beside the ``k`` nearest found so far. The rest go
to the index's engine, told that their ``k``-th neighbour is no farther than their
``k``-th candidate, which prunes the tree and lets the scan skip far chunks.

The lists are built in a background thread at the lowest CPU priority, block by
block, or loaded from the cache there, so that training starts at once and the build
takes the CPU time the training leaves idle: until a row's list is in place its
radii are 0 and its query goes to the engine, bounded by the row itself and the rows
after it (distinct rows, hence a valid bound on the ``k``-th distance). Which rows
were ready changes the cost of a search, never its answer.
"""

from __future__ import annotations

import atexit
import os
import sys
import threading
import time
import weakref

import numpy as np
import torch

from prdc_torchrl.transforms._search.common import select

__all__ = ["StateCandidates"]


def _lowest_priority() -> None:
    """Gives the calling thread the lowest CPU priority (Linux, where a thread id is a
    process id to ``setpriority``; elsewhere nothing), so that the build takes the CPU
    time the training leaves idle rather than the training's."""
    if not sys.platform.startswith("linux"):
        return
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
    except OSError:
        pass


# The builds still running, stopped and waited for at exit.
_RUNNING: weakref.WeakSet = weakref.WeakSet()


@atexit.register
def _stop_running_builds(timeout: float = 60.0) -> None:
    """Stops every build at its next block and waits for it (at most ``timeout``
    seconds in all): a daemon thread still inside scipy or torch when the interpreter
    finalises can abort the process ("terminate called without an active exception")
    after a run that succeeded."""
    running = list(_RUNNING)
    for candidates in running:
        candidates.stop()
    deadline = time.monotonic() + timeout
    for candidates in running:
        candidates._thread.join(max(0.0, deadline - time.monotonic()))


class _Stopped(Exception):
    """The build was stopped: nothing is saved."""


class StateCandidates:
    r"""Per-row candidate lists and the radii that certify them.

    ``lists[i]``: the ``K`` rows whose states :math:`z(s_j)` are nearest to
    row ``i``'s (``i`` among them), nearest first. ``stages``: ``(width, radius)``
    pairs, widths 8, 16, ... up to ``K`` (halving from ``K`` while at least
    ``max(k, 8)``), ``radius[i]`` the state distance of the first row beyond the
    first ``width`` rows of ``lists[i]`` (``inf`` when every row is listed), at
    :math:`\beta = 1`: a key off those rows is at least ``beta * radius[i]`` away.

    Args:
        keys: ``[N, M]`` float64 keys of every dataset row, :math:`\beta z(s) \oplus a`.
        states: ``[N, obs_dim]`` float64 normalised states :math:`z(s)` of the rows: the
            lists and radii are built on them, so that they do not depend on
            :math:`\beta` (and can be cached, :mod:`.cache`). Released once built.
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
    # Rows per block: the build stops (at exit, or when the index is replaced) at the
    # end of one, which a process ending mid-build waits for at the lowest priority.
    _BUILD_BLOCK = 1024
    # Rows of the first stage (benchmarks/README.md, query_backends.py).
    _MIN_HEAD = 8

    def __init__(self, keys: torch.Tensor, states: torch.Tensor, beta: float, size: int, k: int,
                 *, cache_dir=None) -> None:
        n = keys.shape[0]
        self.keys = keys
        self.obs_dim = states.shape[-1]
        # A difference of two keys is rounded relative to the keys, not to the
        # difference: an absolute margin covers near-identical states.
        low, high = keys.aminmax()
        self._slack = self._MARGIN * max(float(high), -float(low))
        widths = [min(size, n)]  # a list holds at most every row
        while size < n and widths[0] // 2 >= max(k, self._MIN_HEAD):
            widths.insert(0, widths[0] // 2)
        self.beta = float(beta)
        #: ``"hit"`` when the lists came from the cache, else why they were built;
        #: ``"building"`` until that is known.
        self.cache_status = None if cache_dir is None else "building"
        #: An error that stopped the build; the search goes on without the lists.
        self.error: BaseException | None = None
        # A row's radii stay 0, which certifies nothing, until its list is built.
        self.lists = torch.zeros(n, min(size, n), dtype=torch.int32, device=keys.device)
        self.stages = [(width, torch.zeros(n, dtype=torch.float64, device=keys.device)) for width in widths]
        self._thread = None
        self._stopped = False
        #: Every row's list is in place (radii of 0 then mean repeated states only).
        self.complete = False
        if size >= n:
            self.lists[:] = torch.arange(n, dtype=torch.int32, device=keys.device)
            for _, radius in self.stages:
                radius.fill_(float("inf"))
            self.complete = True
            return
        plain = states.to(torch.float64).cpu().numpy()
        self._thread = threading.Thread(
            target=self._fill, args=(plain, size, widths, cache_dir), daemon=True,
            name="prdc-state-candidates",
        )
        _RUNNING.add(self)
        self._thread.start()

    def wait(self) -> None:
        """Blocks until the lists are built (or loaded); re-raises a build's error."""
        if self._thread is not None:
            self._thread.join()
        if self.error is not None:
            raise self.error

    def stop(self) -> None:
        """Ends the build at its next block (the index is being replaced, or the
        process ends)."""
        self._stopped = True

    def _fill(self, states: np.ndarray, size: int, widths: list[int], cache_dir) -> None:
        _lowest_priority()
        try:
            if cache_dir is None:
                self._build(states, size, widths)
                self.complete = True
                return
            from prdc_torchrl.transforms._search.cache import ListCache

            cache = ListCache(cache_dir, states, size, widths)
            with cache.locked():
                found = cache.load()
                if found is not None:
                    self._store(0, *found)
                else:
                    self._build(states, size, widths)
                    radii = torch.stack([radius for _, radius in self.stages], -1)
                    cache.save(self.lists.cpu().numpy(), radii.cpu().numpy())
                self.complete = True
                self.cache_status = cache.status
        except _Stopped:
            pass
        except BaseException as error:  # noqa: BLE001 - kept for wait(); the search is exact without lists
            self.error = error
        finally:
            _RUNNING.discard(self)

    def _store(self, start: int, lists: np.ndarray, radii: np.ndarray) -> None:
        """Rows ``start...``: their lists, then their radii. A row is used once its last
        radius is positive, so all else must be in place before it."""
        stop = start + lists.shape[0]
        self.lists[start:stop] = torch.from_numpy(np.ascontiguousarray(lists, dtype=np.int32))
        for i, (_, radius) in enumerate(self.stages):
            radius[start:stop] = torch.from_numpy(np.ascontiguousarray(radii[:, i]))

    def _build(self, states: np.ndarray, size: int, widths: list[int]) -> None:
        """Builds the lists and radii into place, block by block."""
        from scipy.spatial import cKDTree

        tree = cKDTree(states)
        # In blocks, so that the float64 distances of all K + 1 neighbours of all N rows
        # never exist at once, and so that the rows built so far serve at once. One
        # worker: the training runs beside it.
        for start in range(0, states.shape[0], self._BUILD_BLOCK):
            if self._stopped:
                raise _Stopped
            block = states[start : start + self._BUILD_BLOCK]
            distance, index = tree.query(block, k=size + 1, workers=1)
            self._store(start, index[:, :size], distance[:, widths])

    @property
    def radius(self) -> torch.Tensor:
        """The state distance of the nearest row off each whole list (at beta 1)."""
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
        # radius 0: the row's list is not built yet, or its state repeats more than K
        # times; nothing can be certified. Read once: the build goes on beside.
        built = self.radius[rows] > 0
        eligible = built & (queries[:, : self.obs_dim] == own_state).all(-1)
        if self.complete and not bool(eligible.any()):
            # Nothing to certify and no list missing (e.g. repeated states): the engine alone.
            return engine(queries, k, None)
        distance = torch.empty(queries.shape[0], k, dtype=queries.dtype, device=queries.device)
        index = torch.empty(queries.shape[0], k, dtype=torch.int64, device=queries.device)
        unsettled = torch.ones_like(eligible)
        # The first stage bounds every query, eligible or not. A row not built yet is
        # bounded by itself and the rows after it: distinct rows (consecutive
        # transitions, nearby states).
        n, width = self.keys.shape[0], self.stages[0][0]
        following = (rows.unsqueeze(-1) + torch.arange(width, device=rows.device)) % n
        lists = torch.where(built.unsqueeze(-1), self.lists[rows, :width].long(), following)
        sub, sub_rows, sub_queries = torch.arange(queries.shape[0], device=rows.device), rows, queries
        found_d, found_i = select(queries, self.keys, lists, k)
        for stage, (width, radius) in enumerate(self.stages):
            if stage:
                # The k nearest so far and the rows this stage adds: its k nearest.
                previous = self.stages[stage - 1][0]
                lists = torch.cat([found_i, self.lists[sub_rows, previous:width].long()], 1)
                found_d, found_i = select(sub_queries, self.keys, lists, k)
            distance[sub], index[sub] = found_d, found_i
            certified = found_d[:, -1] * (1 + self._MARGIN) + self._slack < (
                radius[sub_rows] * self.beta * (1 - self._MARGIN)
            )
            certified &= eligible[sub]
            unsettled[sub[certified]] = False
            go_on = eligible[sub] & ~certified
            if not bool(go_on.any()):
                break
            sub, sub_rows, sub_queries = sub[go_on], sub_rows[go_on], sub_queries[go_on]
            found_i = found_i[go_on]
        if not bool(unsettled.any()):
            return distance, index
        missing = unsettled.nonzero().squeeze(-1)
        full_d, full_i = engine(queries[missing], k, distance[missing, -1])
        distance[missing] = full_d.to(distance)
        index[missing] = full_i.to(index)
        return distance, index
