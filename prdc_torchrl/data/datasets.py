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

Two torchrl 0.15 dataset classes are not used as they are (their traps are in
:mod:`prdc_torchrl.data.d4rl` and :mod:`prdc_torchrl.data.minari`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from prdc_torchrl.data.normalization import OBS_STD_EPS
from prdc_torchrl.errors import UsageError

__all__ = [
    "SOURCE_FORMS",
    "DatasetDownloadError",
    "DatasetError",
    "DatasetNotFoundError",
    "check_dims",
    "dataset_info",
    "load_dataset",
    "reference_scores",
]

SOURCE_FORMS = (
    "d4rl:<id> (e.g. d4rl:hopper-medium-v2)",
    "minari:<id> (e.g. minari:mujoco/hopper/medium-v0)",
    "hdf5:<path> (a local D4RL-format file)",
    "<path>.hdf5 or <path>.h5",
    "lineworld:<name> (e.g. lineworld:superhard)",
)

_PREFIXES = ("d4rl", "minari", "hdf5", "lineworld")
_H5_REQUIRED = ("observations", "actions", "rewards", "terminals", "timeouts")
OFFLINE_HINT = (
    "Without a download, train from a local copy: a D4RL-format HDF5 file with "
    "dataset.path=/path/to/file.hdf5 (source 'hdf5:/path/to/file.hdf5'), or a Minari "
    "dataset placed under $MINARI_DATASETS_PATH with dataset.source=minari:<id> "
    "dataset.download=false."
)


class DatasetError(UsageError, ValueError):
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
        from prdc_torchrl.data.d4rl import load_d4rl

        data = load_d4rl(target, root=root, download=download, source=source)
    elif kind == "minari":
        from prdc_torchrl.data.minari import load_minari

        data = load_minari(target, root=root, download=download, source=source)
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
        prdc_torchrl.data.datasets.DatasetError: dataset 'd4rl:hopper-medium-v2' does not match ...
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
            "Use a dataset recorded in that environment, or choose the task whose "
            "environment recorded this dataset (task=...)."
        )


def check_action_bounds(data: TensorDictBase, low: torch.Tensor, high: torch.Tensor, source: str) -> None:
    r"""Checks that a dataset's actions lie inside the environment's action box.

    The losses bound the policy's actions to the box; a dataset action outside it is
    one the policy can never take.

    Raises:
        DatasetError: naming how many actions lie outside, and the extremes.

    Examples:
        >>> data = TensorDict({"action": torch.tensor([[0.5], [-1.0]])}, [2])
        >>> check_action_bounds(data, torch.tensor([-1.0]), torch.tensor([1.0]), "lineworld:easy")
    """
    action = data["action"]
    low, high = (torch.as_tensor(b, dtype=action.dtype).expand(action.shape[-1:]) for b in (low, high))
    outside = ((action < low) | (action > high)).any(-1)
    if outside.any():
        raise DatasetError(
            f"dataset {source!r} has {int(outside.sum())} of {action.shape[0]} actions outside the "
            f"environment's action box [{low.tolist()}, {high.tolist()}] (dataset range "
            f"[{action.min(0).values.tolist()}, {action.max(0).values.tolist()}]). Clip the "
            "dataset's actions to the box, or choose the task whose environment recorded it."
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


def reference_scores(source: str, *, root=None) -> tuple[float, float] | None:
    r"""The random and expert returns the dataset itself stores, or ``None``.

    Minari datasets keep them in their metadata (``ref_min_score``,
    ``ref_max_score``, as :func:`minari.get_normalized_score` reads them); D4RL files
    and the other sources keep none (D4RL's are in the task files).

    Args:
        source (str): a dataset source, as for :func:`load_dataset`.
        root (str or path, optional): the Minari datasets directory, as for
            :func:`load_dataset`.
    """
    kind, target = _parse_source(source)
    if kind != "minari":
        return None
    from prdc_torchrl.data.minari import minari_reference_scores

    return minari_reference_scores(target, root=root)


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


def episode_ids(episode_end: torch.Tensor) -> torch.Tensor:
    # a row belongs to the episode numbered by the episode ends strictly before it
    ends = episode_end.to(torch.int64)
    return torch.cumsum(ends, 0) - ends


def transitions(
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
    episode = episode_ids(terminated | truncated)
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
    return transitions(
        observation[keep],
        torch.as_tensor(actions)[keep],
        next_observation[keep],
        torch.as_tensor(rewards)[keep],
        terminated[keep],
        truncated[keep],
        episode[keep],
    )
