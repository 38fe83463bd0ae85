"""Offline datasets: loading every source into one layout, the state normaliser, the buffer."""

from prdc_torchrl.data.datasets import (
    SOURCE_FORMS,
    DatasetDownloadError,
    DatasetError,
    DatasetNotFoundError,
    check_action_bounds,
    check_dims,
    dataset_info,
    load_dataset,
)
from prdc_torchrl.data.normalization import OBS_STD_EPS, dataset_normalizer
from prdc_torchrl.data.replay import make_replay_buffer

__all__ = [
    "OBS_STD_EPS",
    "SOURCE_FORMS",
    "DatasetDownloadError",
    "DatasetError",
    "DatasetNotFoundError",
    "check_action_bounds",
    "check_dims",
    "dataset_info",
    "dataset_normalizer",
    "load_dataset",
    "make_replay_buffer",
]
