r"""D4RL datasets through torchrl's :class:`~torchrl.data.datasets.D4RLExperienceReplay`.

torchrl 0.15's class sets ``done = terminated | truncated`` and zeroes
``("next", "observation")`` wherever ``done`` is set, so timed-out transitions would
bootstrap from a zero state. It is built here with ``use_truncated_as_done=False``
through a subclass that also writes the real next observation of terminal
transitions back into the cache, and drops timed-out transitions whose next
observation the file does not hold.
"""

from __future__ import annotations

import contextlib
import difflib
import functools
import http.client
import os
import shutil
import warnings
from collections.abc import Iterator
from pathlib import Path

import torch
from tensordict import TensorDict

from prdc_torchrl.data.datasets import (
    OFFLINE_HINT,
    DatasetDownloadError,
    DatasetError,
    DatasetNotFoundError,
    episode_ids,
    transitions,
)

__all__ = ["environ", "load_d4rl"]

_TORCHRL_IMPORT_WARNING = r"Creating \w+ which inherits from WeightUpdaterBase is deprecated"


@contextlib.contextmanager
def environ(name: str, value: str | None) -> Iterator[None]:
    r"""Sets ``os.environ[name]`` (``None``: leaves it) and restores it on exit."""
    previous = os.environ.get(name)
    if value is not None:
        os.environ[name] = value
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = previous


@functools.cache
def _d4rl_replay():
    r"""The D4RL replay class of this module, its default root and its known ids.

    Built on first use: importing ``torchrl.data.datasets`` is slow (it loads
    TorchRL's dataset modules), and the hdf5, minari and lineworld sources should
    not pay for it.
    """
    with warnings.catch_warnings():
        # torchrl 0.15 deprecates its own weight updaters while importing
        # torchrl.collectors (pulled in by torchrl.data.datasets); nothing to fix here
        warnings.filterwarnings("ignore", _TORCHRL_IMPORT_WARNING, DeprecationWarning)
        from torchrl.data.datasets.d4rl import D4RLExperienceReplay
        from torchrl.data.datasets.d4rl_infos import D4RL_DATASETS
        from torchrl.data.datasets.utils import _get_root_dir

    class _RealNextObsD4RLReplay(D4RLExperienceReplay):
        r"""D4RLExperienceReplay whose cache keeps every next observation real.

        Built with ``use_truncated_as_done=False``, so torchrl zeroes the next
        observation of terminal transitions only; those are written back from the
        file after torchrl has built the cache. Without ``next_observations`` in the
        file torchrl takes the following row as next observation, which after a
        timeout is the next episode's first state, so those transitions are
        dropped. The cache also stores ``"episode"``, counted before that drop.
        """

        def __init__(self, dataset_id: str, *, root: Path, download: bool):
            self._terminal_next_obs = None
            super().__init__(
                dataset_id,
                batch_size=1,
                root=root,
                download=download,
                direct_download=True,
                use_truncated_as_done=False,
            )
            if self._terminal_next_obs is not None:
                rows, values = self._terminal_next_obs
                restored = self.storage[rows].clone()
                restored["next", "observation"] = values
                self.storage.set(rows, restored)
                self._terminal_next_obs = None

        def _process_data_from_env(self, dataset, env=None):
            has_next_obs = "next_observations" in dataset.keys()
            data = super()._process_data_from_env(dataset, env)
            terminated = data["next", "terminated"].reshape(-1)
            if ("next", "truncated") in data.keys(include_nested=True):
                truncated = data["next", "truncated"].reshape(-1)
            else:
                truncated = torch.zeros_like(terminated)
            data["episode"] = episode_ids(terminated | truncated)
            if not has_next_obs:
                return data[~truncated | terminated]
            rows = terminated.nonzero().reshape(-1)
            if rows.numel():
                self._terminal_next_obs = (rows, data["next", "observation"][rows].clone())
            return data

    return _RealNextObsD4RLReplay, Path(_get_root_dir("d4rl")), D4RL_DATASETS


def load_d4rl(dataset_id: str, *, root, download: bool, source: str) -> TensorDict:
    replay_cls, default_root, known_ids = _d4rl_replay()
    if dataset_id not in known_ids:
        close = difflib.get_close_matches(dataset_id, list(known_ids), n=5)
        raise DatasetError(
            f"dataset {source!r}: {dataset_id!r} is not a D4RL dataset id known to "
            f"torchrl (close matches: {close or 'none'}). {OFFLINE_HINT}"
        )
    root = Path(root).expanduser() if root is not None else default_root
    cache = root / dataset_id
    cached = cache.exists()
    if not cached and not download:
        raise DatasetNotFoundError(
            f"dataset {source!r} is not cached at {cache} and download=False. "
            f"Allow the download, or point root at an existing cache. {OFFLINE_HINT}"
        )
    # torchrl points D4RL_DATASET_DIR at a temporary directory and never resets it
    with environ("D4RL_DATASET_DIR", None):
        try:
            replay = replay_cls(dataset_id, root=root, download=download)
        except BaseException as err:
            if not cached:
                # torchrl would load a half-written cache next time as if complete
                shutil.rmtree(cache, ignore_errors=True)
            if cached and isinstance(err, OSError):
                raise DatasetError(
                    f"dataset {source!r}: the cache at {cache} is unreadable ({err}); "
                    "delete that directory so that it is downloaded again."
                ) from err
            if isinstance(err, (OSError, http.client.HTTPException)):
                raise DatasetDownloadError(
                    f"dataset {source!r}: downloading {known_ids[dataset_id]} into the "
                    f"cache {cache} failed ({type(err).__name__}: {err}). {OFFLINE_HINT}"
                ) from err
            raise
    stored = replay.storage[0 : len(replay)]
    nested = stored.keys(include_nested=True)
    terminated = stored["next", "terminated"].reshape(-1)
    if ("next", "truncated") in nested:
        truncated = stored["next", "truncated"].reshape(-1)
    else:
        truncated = torch.zeros_like(terminated)
    if (stored["next", "done"].reshape(-1) & ~terminated).any():
        raise DatasetError(
            f"dataset {source!r}: the cache at {cache} was built by torchrl with "
            "use_truncated_as_done=True, which zeroes the next observation of every "
            f"timeout. Delete {cache} (or pass another root) to rebuild it."
        )
    if "episode" in nested:
        episode = stored["episode"]
    else:
        episode = episode_ids(terminated | truncated)
    # clone: the returned tensors must not alias the memory-mapped cache files
    return transitions(
        stored["observation"].clone(),
        stored["action"].clone(),
        stored["next", "observation"].clone(),
        stored["next", "reward"].clone(),
        terminated.clone(),
        truncated.clone(),
        episode.clone(),
    )
