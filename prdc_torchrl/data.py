r"""Loading offline RL datasets as one flat TorchRL transition TensorDict.

Every source is turned into the same layout, a :class:`~tensordict.TensorDict` of
batch size ``[N]`` (one row per transition, TorchRL's TED convention)::

    "observation"               float32 [N, obs_dim]
    "action"                    float32 [N, act_dim]
    ("next", "observation")     float32 [N, obs_dim]
    ("next", "reward")          float32 [N, 1]
    ("next", "done")            bool    [N, 1]   terminated | truncated
    ("next", "terminated")      bool    [N, 1]
    ("next", "truncated")       bool    [N, 1]   D4RL "timeouts"
    "episode"                   int64   [N]      0-based, increasing

A timeout is a truncation, never a terminal: the critic must keep bootstrapping
from the real next observation of a timed-out transition.

Sources (see :func:`load_dataset`): ``"d4rl:<id>"``, ``"minari:<id>"``,
``"hdf5:<path>"`` or a bare ``*.hdf5`` / ``*.h5`` path, and ``"lineworld:<name>"``.

Two torchrl 0.15 dataset classes are not used as they are:

* :class:`~torchrl.data.datasets.D4RLExperienceReplay` sets
  ``done = terminated | truncated`` and zeroes ``("next", "observation")`` wherever
  ``done`` is set, so timed-out transitions would bootstrap from a zero state. The
  d4rl source builds it with ``use_truncated_as_done=False`` through a subclass that
  also writes the real next observation of terminal transitions back into the cache,
  and drops timed-out transitions whose next observation the file does not hold.
* :class:`~torchrl.data.datasets.MinariExperienceReplay` fills its buffer and then
  stores ``memmap_like`` of it, which allocates the files without copying a value:
  every entry reads back as zero. The minari source reads episodes with the
  ``minari`` package instead.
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

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

__all__ = [
    "OBS_STD_EPS",
    "SOURCE_FORMS",
    "DatasetDownloadError",
    "DatasetError",
    "DatasetNotFoundError",
    "check_dims",
    "dataset_info",
    "load_dataset",
]

SOURCE_FORMS = (
    "d4rl:<id> (e.g. d4rl:hopper-medium-v2)",
    "minari:<id> (e.g. minari:mujoco/hopper/medium-v0)",
    "hdf5:<path> (a local D4RL-format file)",
    "<path>.hdf5 or <path>.h5",
    "lineworld:<name> (e.g. lineworld:superhard)",
)

#: Added to the observation standard deviation, as in the official PRDC code.
OBS_STD_EPS = 1e-3

_TORCHRL_IMPORT_WARNING = r"Creating \w+ which inherits from WeightUpdaterBase is deprecated"
_PREFIXES = ("d4rl", "minari", "hdf5", "lineworld")
_H5_REQUIRED = ("observations", "actions", "rewards", "terminals", "timeouts")
_LOCAL_HDF5_HINT = (
    "To train from a local D4RL-format HDF5 file instead, pass "
    "dataset.path=/path/to/file.hdf5 (source 'hdf5:/path/to/file.hdf5')."
)


class DatasetError(ValueError):
    r"""An offline dataset is unknown, unreadable, malformed or does not fit the env."""


class DatasetNotFoundError(DatasetError, FileNotFoundError):
    r"""The dataset is neither on disk nor allowed to be downloaded."""


class DatasetDownloadError(DatasetError):
    r"""Downloading a d4rl or minari dataset failed (e.g. no network)."""


def load_dataset(
    source: str,
    *,
    root: str | os.PathLike | None = None,
    download: bool = True,
    seed: int = 0,
) -> TensorDict:
    r"""Loads a whole offline dataset as one flat transition TensorDict.

    Args:
        source (str): where the data comes from, one of

            * ``"d4rl:<id>"``: a D4RL dataset, downloaded and cached by torchrl's
              :class:`~torchrl.data.datasets.D4RLExperienceReplay` under
              ``<root>/<id>`` (``root`` defaults to ``~/.cache/torchrl/d4rl``). The
              file's last row is not kept (torchrl drops it).
            * ``"minari:<id>"``: a Minari dataset, looked up in ``root`` or else in
              ``$MINARI_DATASETS_PATH`` (default ``~/.minari/datasets``). Only flat
              ``Box`` observations and actions are supported.
            * ``"hdf5:<path>"`` or a path ending in ``.hdf5`` / ``.h5``: a local
              D4RL-format file with ``observations``, ``actions``, ``rewards``,
              ``terminals`` and ``timeouts``, and optionally ``next_observations``.
            * ``"lineworld:<name>"``: a generated toy dataset from
              :func:`prdc_torchrl.envs.lineworld.make_lineworld_dataset`.

    Keyword Args:
        root (str or path, optional): cache directory for ``d4rl`` sources, datasets
            directory for ``minari`` sources; unused otherwise.
        download (bool): whether a ``d4rl`` or ``minari`` dataset that is not on disk
            may be downloaded. Defaults to ``True``.
        seed (int): generator seed of ``lineworld`` sources; unused otherwise.
            Defaults to ``0``.

    Returns:
        A TensorDict of batch size ``[N]`` in the layout of this module's docstring.

    Raises:
        DatasetNotFoundError: the file or cached dataset does not exist (and may not
            be downloaded).
        DatasetDownloadError: the download failed; the message names the local
            alternatives.
        DatasetError: the source is malformed (unknown prefix, corrupt file, missing
            keys, mismatching lengths, NaN/inf values, ...).

    Episodes end after a terminal or a timeout. Without ``next_observations`` in an
    HDF5 file, the next observation is the following row's observation; the last
    transition of an episode whose next observation is thereby unknown (a timeout,
    or the end of the file) is dropped, as D4RL's ``qlearning_dataset`` does, and a
    terminal transition gets a zero next observation, which no TD target uses.

    Examples:
        >>> data = load_dataset("hdf5:~/data/hopper_medium-v2.hdf5")  # doctest: +SKIP
        >>> data["next", "truncated"].sum()  # doctest: +SKIP
        tensor(1176)
    """
    kind, target = _parse_source(source)
    if kind == "d4rl":
        data = _load_d4rl(target, root=root, download=download, source=source)
    elif kind == "minari":
        data = _load_minari(target, root=root, download=download, source=source)
    elif kind == "hdf5":
        data = _load_hdf5(Path(target).expanduser(), source=source)
    else:
        from prdc_torchrl.envs.lineworld import make_lineworld_dataset

        data = make_lineworld_dataset(target, seed=seed)
    _validate(data, source)
    return data


def check_dims(data: TensorDictBase, obs_dim: int, act_dim: int, source: str) -> None:
    r"""Checks that a dataset's observation and action sizes match an environment.

    Args:
        data (TensorDictBase): a dataset from :func:`load_dataset`.
        obs_dim (int): the environment's observation size.
        act_dim (int): the environment's action size.
        source (str): the dataset source, named in the error.

    Raises:
        DatasetError: if either size differs.

    Examples:
        >>> data = TensorDict(
        ...     {"observation": torch.zeros(2, 11), "action": torch.zeros(2, 3)}, [2]
        ... )
        >>> check_dims(data, 11, 3, "d4rl:hopper-medium-v2")
        >>> check_dims(data, 17, 3, "d4rl:hopper-medium-v2")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        prdc_torchrl.data.DatasetError: dataset 'd4rl:hopper-medium-v2' does not match ...
    """
    found_obs = data["observation"].shape[-1]
    found_act = data["action"].shape[-1]
    problems = []
    if found_obs != obs_dim:
        problems.append(f"observation dim {found_obs} in the dataset vs {obs_dim} in the env")
    if found_act != act_dim:
        problems.append(f"action dim {found_act} in the dataset vs {act_dim} in the env")
    if problems:
        raise DatasetError(
            f"dataset {source!r} does not match the environment: {'; '.join(problems)}. "
            "Use the dataset recorded in that environment "
            "(e.g. a d4rl:hopper-* dataset for Hopper)."
        )


def dataset_info(data: TensorDictBase) -> dict:
    r"""Summary statistics of a dataset from :func:`load_dataset`.

    Standard deviations are population ones (``ddof=0``, as NumPy's ``std`` in the
    official PRDC code), and ``obs_std`` includes the ``+1e-3`` (:data:`OBS_STD_EPS`)
    that the official PRDC code adds before normalising observations.

    Args:
        data (TensorDictBase): a dataset in the layout of :func:`load_dataset`.

    Returns:
        A dict with ``transitions``, ``episodes``, ``obs_dim``, ``act_dim``,
        ``terminals``, ``timeouts`` (ints), ``reward_mean``, ``reward_std``,
        ``reward_min``, ``reward_max`` (floats) and per-dimension lists
        ``obs_min``, ``obs_max``, ``obs_mean``, ``obs_std``, ``act_min``,
        ``act_max``.

    Examples:
        >>> flag = torch.zeros(2, 1, dtype=torch.bool)
        >>> data = TensorDict(
        ...     {
        ...         "observation": torch.tensor([[0.0], [2.0]]),
        ...         "action": torch.tensor([[-1.0], [1.0]]),
        ...         "episode": torch.zeros(2, dtype=torch.int64),
        ...         "next": {"reward": torch.tensor([[1.0], [3.0]]),
        ...                  "terminated": flag, "truncated": flag},
        ...     },
        ...     [2],
        ... )
        >>> info = dataset_info(data)
        >>> info["obs_mean"], info["obs_std"], info["reward_std"]
        ([1.0], [1.001], 1.0)
    """
    obs = data["observation"].to(torch.float64)
    act = data["action"].to(torch.float64)
    reward = data["next", "reward"].to(torch.float64).reshape(-1)
    return {
        "transitions": data.shape[0],
        "episodes": torch.unique(data["episode"]).numel(),
        "obs_dim": obs.shape[-1],
        "act_dim": act.shape[-1],
        "obs_min": obs.amin(0).tolist(),
        "obs_max": obs.amax(0).tolist(),
        "obs_mean": obs.mean(0).tolist(),
        "obs_std": (obs.std(0, correction=0) + OBS_STD_EPS).tolist(),
        "act_min": act.amin(0).tolist(),
        "act_max": act.amax(0).tolist(),
        "reward_mean": reward.mean().item(),
        "reward_std": reward.std(correction=0).item(),
        "reward_min": reward.min().item(),
        "reward_max": reward.max().item(),
        "terminals": int(data["next", "terminated"].sum()),
        "timeouts": int(data["next", "truncated"].sum()),
    }


def _parse_source(source: str) -> tuple[str, str]:
    prefix, sep, rest = source.partition(":")
    if sep and prefix.lower() in _PREFIXES:
        if not rest:
            raise DatasetError(
                f"dataset source {source!r} names no dataset after {prefix!r}:. "
                f"Valid forms: {'; '.join(SOURCE_FORMS)}."
            )
        return prefix.lower(), rest
    if source.lower().endswith((".hdf5", ".h5")):
        return "hdf5", source
    raise DatasetError(
        f"unknown dataset source {source!r}. Valid forms: {'; '.join(SOURCE_FORMS)}."
    )


def _episode_ids(episode_end: torch.Tensor) -> torch.Tensor:
    # a row belongs to the episode numbered by the episode ends strictly before it
    ends = episode_end.to(torch.int64)
    return torch.cumsum(ends, 0) - ends


def _transitions(
    observation: torch.Tensor,
    action: torch.Tensor,
    next_observation: torch.Tensor,
    reward: torch.Tensor,
    terminated: torch.Tensor,
    truncated: torch.Tensor,
    episode: torch.Tensor,
) -> TensorDict:
    terminated = terminated.to(torch.bool).reshape(-1, 1)
    truncated = truncated.to(torch.bool).reshape(-1, 1)
    return TensorDict(
        {
            "observation": observation.to(torch.float32),
            "action": action.to(torch.float32),
            "episode": episode.to(torch.int64),
            "next": {
                "observation": next_observation.to(torch.float32),
                "reward": reward.to(torch.float32).reshape(-1, 1),
                "done": terminated | truncated,
                "terminated": terminated,
                "truncated": truncated,
            },
        },
        batch_size=[observation.shape[0]],
    )


def _validate(data: TensorDictBase, source: str) -> None:
    # entry -> (dtype, trailing shape); None stands for the feature size
    layout = {
        "observation": (torch.float32, (None,)),
        "action": (torch.float32, (None,)),
        ("next", "observation"): (torch.float32, (None,)),
        ("next", "reward"): (torch.float32, (1,)),
        ("next", "done"): (torch.bool, (1,)),
        ("next", "terminated"): (torch.bool, (1,)),
        ("next", "truncated"): (torch.bool, (1,)),
        "episode": (torch.int64, ()),
    }
    present = data.keys(include_nested=True)
    missing = [key for key in layout if key not in present]
    if missing:
        raise DatasetError(f"dataset {source!r} lacks the entries {missing}.")
    if data.batch_dims != 1 or data.shape[0] == 0:
        raise DatasetError(
            f"dataset {source!r} must be a non-empty flat batch of transitions, "
            f"got batch size {tuple(data.shape)}."
        )
    for key, (dtype, trailing) in layout.items():
        value = data[key]
        shape = value.shape[1:]
        if (
            value.dtype != dtype
            or len(shape) != len(trailing)
            or any(want is not None and got != want for got, want in zip(shape, trailing))
        ):
            expected = ["N", *("dim" if want is None else want for want in trailing)]
            raise DatasetError(
                f"dataset {source!r}: entry {key!r} must be {dtype} of shape "
                f"[{', '.join(map(str, expected))}], got {value.dtype} of shape "
                f"{list(value.shape)}."
            )
    if data["next", "observation"].shape != data["observation"].shape:
        raise DatasetError(
            f"dataset {source!r}: ('next', 'observation') has shape "
            f"{list(data['next', 'observation'].shape)} but 'observation' has "
            f"{list(data['observation'].shape)}."
        )
    if (data["next", "done"] != (data["next", "terminated"] | data["next", "truncated"])).any():
        raise DatasetError(
            f"dataset {source!r}: ('next', 'done') differs from terminated | truncated."
        )
    for key in ("observation", "action", ("next", "observation"), ("next", "reward")):
        bad = ~torch.isfinite(data[key]).all(-1)
        count = int(bad.sum())
        if count:
            first = int(bad.nonzero()[0, 0])
            raise DatasetError(
                f"dataset {source!r}: {key!r} has NaN/inf in {count} of "
                f"{data.shape[0]} transitions (first at transition {first}). "
                "Clean the file or drop those transitions before training."
            )


# ----------------------------------------------------------------------------- hdf5


def _load_hdf5(path: Path, *, source: str) -> TensorDict:
    import h5py

    if not path.is_file():
        what = "is a directory, not a file" if path.is_dir() else "does not exist"
        raise DatasetNotFoundError(f"dataset {source!r}: {path} {what}.")
    if not h5py.is_hdf5(path):
        raise DatasetError(
            f"dataset {source!r}: {path} is not an HDF5 file (wrong signature); "
            "expected a D4RL-format .hdf5 file."
        )
    try:
        with h5py.File(path, "r") as file:
            arrays = _read_d4rl_arrays(file, source)
    except OSError as err:
        raise DatasetError(
            f"dataset {source!r}: {path} could not be read as HDF5 ({err}); "
            "the file is probably truncated or corrupt."
        ) from err
    return _d4rl_arrays_to_transitions(**arrays)


def _read_d4rl_arrays(file, source: str) -> dict[str, np.ndarray | None]:
    import h5py

    def dataset_keys(group, prefix=""):
        for name, item in group.items():
            if isinstance(item, h5py.Dataset):
                yield prefix + name
            elif name not in ("infos", "metadata"):
                yield from dataset_keys(item, f"{prefix}{name}/")

    present = sorted(dataset_keys(file))
    missing = [key for key in _H5_REQUIRED if key not in present]
    if missing:
        raise DatasetError(
            f"dataset {source!r}: {file.filename} lacks the D4RL keys {missing} "
            f"(required: {list(_H5_REQUIRED)}; found: {present})."
        )
    keys = _H5_REQUIRED + tuple(key for key in ("next_observations",) if key in present)
    arrays = {key: file[key][()] for key in keys}
    lengths = {key: (value.shape[0] if value.ndim else 0) for key, value in arrays.items()}
    if len(set(lengths.values())) != 1:
        raise DatasetError(
            f"dataset {source!r}: {file.filename} has arrays of different lengths "
            f"{lengths}; every key needs one row per transition."
        )
    n = lengths["observations"]
    for key in ("observations", "actions", "next_observations"):
        if key in arrays and arrays[key].ndim != 2:
            raise DatasetError(
                f"dataset {source!r}: {key!r} must have shape [N, dim], "
                f"got {arrays[key].shape}."
            )
    for key in ("rewards", "terminals", "timeouts"):
        if arrays[key].size != n:
            raise DatasetError(
                f"dataset {source!r}: {key!r} must have shape [N] or [N, 1], "
                f"got {arrays[key].shape}."
            )
        arrays[key] = arrays[key].reshape(n)
    next_obs = arrays.get("next_observations")
    if next_obs is not None and next_obs.shape != arrays["observations"].shape:
        raise DatasetError(
            f"dataset {source!r}: 'next_observations' has shape "
            f"{arrays['next_observations'].shape} but 'observations' has "
            f"{arrays['observations'].shape}."
        )
    return {
        "observations": arrays["observations"],
        "actions": arrays["actions"],
        "rewards": arrays["rewards"],
        "terminals": arrays["terminals"] != 0,
        "timeouts": arrays["timeouts"] != 0,
        "next_observations": next_obs,
    }


def _d4rl_arrays_to_transitions(
    observations: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    terminals: np.ndarray,
    timeouts: np.ndarray,
    next_observations: np.ndarray | None,
) -> TensorDict:
    observation = torch.as_tensor(observations, dtype=torch.float32)
    terminated = torch.as_tensor(terminals)
    truncated = torch.as_tensor(timeouts)
    episode = _episode_ids(terminated | truncated)
    if next_observations is not None:
        next_observation = torch.as_tensor(next_observations, dtype=torch.float32)
        keep = torch.ones_like(terminated)
    else:
        next_observation = torch.zeros_like(observation)
        next_observation[:-1] = observation[1:]
        # after a terminal the following row is the next episode's first state;
        # zero it so that wrong state cannot leak anywhere (TD targets mask it)
        next_observation[terminated] = 0
        # a timeout, or the file's last row, has no next observation in the file
        keep = terminated.clone()
        keep[:-1] |= ~truncated[:-1]
    return _transitions(
        observation[keep],
        torch.as_tensor(actions)[keep],
        next_observation[keep],
        torch.as_tensor(rewards)[keep],
        terminated[keep],
        truncated[keep],
        episode[keep],
    )


# ----------------------------------------------------------------------------- d4rl


@contextlib.contextmanager
def _environ(name: str, value: str | None) -> Iterator[None]:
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

    Built on first use: importing ``torchrl.data.datasets`` takes about a second,
    which the hdf5, minari and lineworld sources should not pay.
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
            data["episode"] = _episode_ids(terminated | truncated)
            if not has_next_obs:
                return data[~truncated | terminated]
            rows = terminated.nonzero().reshape(-1)
            if rows.numel():
                self._terminal_next_obs = (rows, data["next", "observation"][rows].clone())
            return data

    return _RealNextObsD4RLReplay, Path(_get_root_dir("d4rl")), D4RL_DATASETS


def _load_d4rl(dataset_id: str, *, root, download: bool, source: str) -> TensorDict:
    replay_cls, default_root, known_ids = _d4rl_replay()
    if dataset_id not in known_ids:
        close = difflib.get_close_matches(dataset_id, list(known_ids), n=5)
        raise DatasetError(
            f"dataset {source!r}: {dataset_id!r} is not a D4RL dataset id known to "
            f"torchrl (close matches: {close or 'none'}). {_LOCAL_HDF5_HINT}"
        )
    root = Path(root).expanduser() if root is not None else default_root
    cache = root / dataset_id
    cached = cache.exists()
    if not cached and not download:
        raise DatasetNotFoundError(
            f"dataset {source!r} is not cached at {cache} and download=False. "
            f"Allow the download, or point root at an existing cache. {_LOCAL_HDF5_HINT}"
        )
    # torchrl points D4RL_DATASET_DIR at a temporary directory and never resets it
    with _environ("D4RL_DATASET_DIR", None):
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
                    f"cache {cache} failed ({type(err).__name__}: {err}). {_LOCAL_HDF5_HINT}"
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
        episode = _episode_ids(terminated | truncated)
    # clone: the returned tensors must not alias the memory-mapped cache files
    return _transitions(
        stored["observation"].clone(),
        stored["action"].clone(),
        stored["next", "observation"].clone(),
        stored["next", "reward"].clone(),
        terminated.clone(),
        truncated.clone(),
        episode.clone(),
    )


# ----------------------------------------------------------------------------- minari


def _load_minari(dataset_id: str, *, root, download: bool, source: str) -> TensorDict:
    import minari

    datasets_path = None if root is None else str(Path(root).expanduser())
    with _environ("MINARI_DATASETS_PATH", datasets_path):
        local = os.environ.get("MINARI_DATASETS_PATH", "~/.minari/datasets")
        hint = (
            f"Minari looks for local datasets in $MINARI_DATASETS_PATH (now {local}); "
            f"place the dataset there or set that variable. {_LOCAL_HDF5_HINT}"
        )
        try:
            dataset = minari.load_dataset(dataset_id)
        except FileNotFoundError as err:
            if not download:
                raise DatasetNotFoundError(
                    f"dataset {source!r} is not available locally and download=False. {hint}"
                ) from err
            try:
                minari.download_dataset(dataset_id)
            except Exception as download_err:
                # the remotes fail in many ways (network, auth, unknown id): all mean
                # the data is not here, and the local alternatives are the same
                raise DatasetDownloadError(
                    f"dataset {source!r}: downloading from the Minari remote failed "
                    f"({type(download_err).__name__}: {download_err}). {hint}"
                ) from download_err
            dataset = minari.load_dataset(dataset_id)
        return _minari_transitions(dataset, source)


def _minari_transitions(dataset, source: str) -> TensorDict:
    names = ("obs", "action", "next_obs", "reward", "term", "trunc", "episode")
    parts = {name: [] for name in names}
    for index, episode in enumerate(dataset.iterate_episodes()):
        obs, action, steps = episode.observations, episode.actions, len(episode)
        if not isinstance(obs, np.ndarray) or obs.ndim != 2:
            raise DatasetError(
                f"dataset {source!r}: episode {episode.id} has observations of type "
                f"{type(obs).__name__}; only flat Box observations are supported."
            )
        if not isinstance(action, np.ndarray) or action.ndim != 2:
            raise DatasetError(
                f"dataset {source!r}: episode {episode.id} has actions of type "
                f"{type(action).__name__} with shape {getattr(action, 'shape', None)}; "
                "PRDC needs continuous Box actions of shape [T, act_dim]."
            )
        if obs.shape[0] != steps + 1 or action.shape[0] != steps:
            raise DatasetError(
                f"dataset {source!r}: episode {episode.id} has {steps} steps but "
                f"{obs.shape[0]} observations and {action.shape[0]} actions "
                "(expected steps + 1 and steps)."
            )
        parts["obs"].append(obs[:-1])
        parts["next_obs"].append(obs[1:])
        parts["action"].append(action)
        parts["reward"].append(episode.rewards)
        parts["term"].append(episode.terminations)
        parts["trunc"].append(episode.truncations)
        parts["episode"].append(np.full(steps, index, dtype=np.int64))
    if not parts["obs"]:
        raise DatasetError(f"dataset {source!r} contains no episodes.")
    arrays = {key: torch.as_tensor(np.concatenate(value)) for key, value in parts.items()}
    return _transitions(
        arrays["obs"],
        arrays["action"],
        arrays["next_obs"],
        arrays["reward"],
        arrays["term"],
        arrays["trunc"],
        arrays["episode"],
    )
