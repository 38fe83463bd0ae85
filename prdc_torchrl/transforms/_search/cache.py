r"""The state-candidate lists on disk, keyed by the states they were built from.

The lists (:mod:`.state_candidates`) and their certifying radii depend on the
dataset's normalised states :math:`z(s)` only: :math:`\beta` scales every state
distance alike, so the lists at any :math:`\beta` are those at :math:`\beta = 1`, and the
radii are :math:`\beta` times theirs. One entry thus serves every run of a sweep over
seeds and :math:`\beta` values, and a resumed run.

An entry is named by the SHA-256 of the states' float64 bytes (and the list
widths), and holds that digest again, the SHA-256 of its own lists and radii, and
nothing else. It is used only when all of these agree with the data at hand and a
spot check of a few rows against a full scan of the states finds the same
neighbour distances; anything else (another dataset, a file cut short, a flipped
bit, an unreadable file) rebuilds the entry and replaces it. Entries are written to
a temporary file and renamed, so that no run reads half an entry (a run killed while
writing leaves its temporary file, which the next one removes), and a run builds
an entry under a lock on it (:meth:`ListCache.locked`), so that the runs of a sweep
that start together build it once: the others wait, then load it. The lock file is
removed when it is released.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
import warnings
from pathlib import Path

import numpy as np
import torch

__all__ = ["ListCache"]

_FORMAT = 1
# Rows of the spot check, spread over the dataset.
_CHECKED_ROWS = 8


def _digest(*arrays: np.ndarray) -> str:
    digest = hashlib.sha256()
    for array in arrays:
        digest.update(np.ascontiguousarray(array).data)
    return digest.hexdigest()


class ListCache:
    r"""One cache entry: the lists of ``size`` rows and radii at ``widths`` of ``states``.

    Args:
        directory: the cache directory (created when written to).
        states: ``[N, obs_dim]`` float64 normalised states, :math:`z(s)`.
        size: rows per list.
        widths: the stages' widths, whose radii the entry holds.
    """

    def __init__(self, directory: str | Path, states: np.ndarray, size: int, widths: list[int]) -> None:
        self.directory = Path(directory).expanduser()
        self.states = np.ascontiguousarray(states, dtype=np.float64)
        self.size = int(size)
        self.widths = [int(w) for w in widths]
        self.states_sha256 = _digest(self.states, np.asarray([self.size, *self.widths], dtype=np.int64))
        self.path = self.directory / f"state_candidates-{self.states_sha256[:32]}.pt"
        #: What the last :meth:`load` found: ``"hit"``, ``"missing"`` or why it was not used.
        self.status: str | None = None

    @contextlib.contextmanager
    def locked(self):
        """Holds an exclusive lock on this entry (``<entry>.lock``, ``flock``) while a
        run loads or builds it, and removes what a killed run left of its writes. Where
        there is no ``flock`` (Windows) or the directory cannot be written, it does not
        lock, and runs that start together each build."""
        lock = self.path.with_suffix(".lock")
        handle = None
        try:
            import fcntl

            self.directory.mkdir(parents=True, exist_ok=True)
            while handle is None:
                handle = open(lock, "a")  # noqa: SIM115 - held for the block
                fcntl.flock(handle, fcntl.LOCK_EX)
                # The holder before us removed the file on leaving: a lock on a removed
                # file excludes no one, so lock the file that is there now.
                if not lock.exists() or os.stat(lock).st_ino != os.fstat(handle.fileno()).st_ino:
                    handle.close()
                    handle = None
        except (ImportError, OSError):
            if handle is not None:
                handle.close()
                handle = None
        if handle is None:
            # Outside the except clause: an error of the block is not chained to this one.
            yield
            return
        try:
            for partial in self.directory.glob(f"{self.path.name}.*.tmp"):
                partial.unlink(missing_ok=True)  # a killed run's; no one else writes now
            yield
        finally:
            lock.unlink(missing_ok=True)  # removed while held, so no one waits on it
            handle.close()  # releases the lock

    def load(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The entry's ``(lists, radii)`` at :math:`\\beta = 1`, or ``None`` when it is
        absent or does not hold for these states (:attr:`status` says which)."""
        if not self.path.exists():
            self.status = "missing"
            return None
        try:
            entry = torch.load(self.path, weights_only=True)
            lists, radii = entry["lists"].numpy(), entry["radii"].numpy()
            checks = {
                "format": entry["format"] == _FORMAT,
                "states": entry["states_sha256"] == self.states_sha256,
                "shape": lists.shape == (self.states.shape[0], self.size)
                and radii.shape == (self.states.shape[0], len(self.widths)),
                "checksum": entry["payload_sha256"] == _digest(lists, radii),
            }
        except Exception as error:  # noqa: BLE001 - any unreadable entry is rebuilt
            self.status = f"unreadable ({type(error).__name__})"
            return None
        failed = [name for name, ok in checks.items() if not ok]
        if not failed and not self._spot_check(lists, radii):
            failed = ["spot check"]
        if failed:
            self.status = f"stale ({', '.join(failed)})"
            return None
        self.status = "hit"
        return lists, radii

    def _spot_check(self, lists: np.ndarray, radii: np.ndarray) -> bool:
        """A few rows' listed and certifying distances against a scan of every state."""
        n = self.states.shape[0]
        rows = np.unique(np.linspace(0, n - 1, min(_CHECKED_ROWS, n)).astype(np.int64))
        states = torch.from_numpy(self.states)
        for row in rows.tolist():
            distance = (states - states[row]).square().sum(-1).sqrt()
            nearest = torch.sort(distance).values[: self.size + 1].numpy()
            listed = np.sort(distance[torch.from_numpy(lists[row].astype(np.int64))].numpy())
            scale = 1e-9 * (1.0 + nearest[-1])
            if lists[row].min() < 0 or lists[row].max() >= n:
                return False
            if not np.allclose(listed, nearest[: self.size], rtol=1e-9, atol=scale):
                return False
            if not np.allclose(radii[row], nearest[self.widths], rtol=1e-9, atol=scale):
                return False
        return True

    def save(self, lists: np.ndarray, radii: np.ndarray) -> None:
        """Writes the entry (atomically); a directory that cannot be written is warned
        about, and the run goes on without the cache."""
        lists = np.ascontiguousarray(lists, dtype=np.int32)
        radii = np.ascontiguousarray(radii, dtype=np.float64)
        entry = {
            "format": _FORMAT,
            "states_sha256": self.states_sha256,
            "payload_sha256": _digest(lists, radii),
            "lists": torch.from_numpy(lists),
            "radii": torch.from_numpy(radii),
        }
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            handle, temporary = tempfile.mkstemp(dir=self.directory, prefix=f"{self.path.name}.", suffix=".tmp")
            os.close(handle)
            try:
                torch.save(entry, temporary)
                os.replace(temporary, self.path)
            finally:
                if os.path.exists(temporary):
                    os.unlink(temporary)
        except OSError as error:
            warnings.warn(
                f"the state-candidate cache {self.directory} cannot be written ({error}); "
                "the lists are built again at every run.",
                stacklevel=2,
            )
