r"""Minari datasets, read episode by episode with the ``minari`` package.

torchrl 0.15's :class:`~torchrl.data.datasets.MinariExperienceReplay` fills its
buffer and then stores ``memmap_like`` of it, which allocates the files without
copying a value: every entry reads back as zero. So it is not used.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from prdc_torchrl.data.d4rl import environ
from prdc_torchrl.errors import require
from prdc_torchrl.data.datasets import (
    OFFLINE_HINT,
    DatasetDownloadError,
    DatasetError,
    DatasetNotFoundError,
    transitions,
)

__all__ = ["load_minari", "minari_reference_scores"]


def load_minari(dataset_id: str, *, root, download: bool, source: str) -> TensorDict:
    minari = require("minari", "minari", "A minari: dataset source")

    datasets_path = None if root is None else str(Path(root).expanduser())
    with environ("MINARI_DATASETS_PATH", datasets_path):
        local = os.environ.get("MINARI_DATASETS_PATH", "~/.minari/datasets")
        hint = (
            f"Minari looks for local datasets in $MINARI_DATASETS_PATH (now {local}); "
            f"place the dataset there or set that variable. {OFFLINE_HINT}"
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


def minari_reference_scores(dataset_id: str, *, root) -> tuple[float, float] | None:
    """``(ref_min_score, ref_max_score)`` of a local Minari dataset's metadata, or
    ``None`` when it stores none (the dataset must be loaded already: this is read
    after :func:`load_minari`)."""
    minari = require("minari", "minari", "A minari: dataset source")
    datasets_path = None if root is None else str(Path(root).expanduser())
    with environ("MINARI_DATASETS_PATH", datasets_path):
        metadata = minari.load_dataset(dataset_id).storage.metadata
    low, high = metadata.get("ref_min_score"), metadata.get("ref_max_score")
    return None if low is None or high is None else (float(low), float(high))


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
    return transitions(
        arrays["obs"],
        arrays["action"],
        arrays["next_obs"],
        arrays["reward"],
        arrays["term"],
        arrays["trunc"],
        arrays["episode"],
    )
