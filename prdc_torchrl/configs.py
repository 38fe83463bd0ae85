r"""Hydra structured configs, registered in TorchRL's ConfigStore.

Each dataclass is the signature of the factory named by its ``_target_`` in
:mod:`prdc_torchrl.pipeline` (``tests/test_configs.py`` checks it), so every key a
user can set reaches a real argument. Defaults are the paper's appendix table; the
per-task values come from ``conf/task/<task>.yaml`` through ``${task.*}``.

They are stored next to TorchRL's own configs (importing
:mod:`torchrl.trainers.algorithms.configs` registers those) in the groups ``loss``
(``prdc``, ``td3bc``), ``trainer`` (``prdc_offline``), ``dataset`` (``offline``), ``network``
(``td3``) and ``optim`` (``td3``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from hydra.core.config_store import ConfigStore
from torchrl.trainers.algorithms.configs.common import ConfigBase
from torchrl.trainers.algorithms.configs.logging import LoggerConfig
from torchrl.trainers.algorithms.configs.objectives import LossConfig
from torchrl.trainers.algorithms.configs.trainers import TrainerConfig

__all__ = [
    "OfflineDatasetConfig",
    "NetworkConfig",
    "OptimConfig",
    "PRDCLossConfig",
    "TD3BCLossConfig",
    "PRDCTrainerConfig",
    "RunLoggerConfig",
    "WandbRunLoggerConfig",
    "register_configs",
]


@dataclass
class OfflineDatasetConfig(ConfigBase):
    """The offline dataset: :func:`prdc_torchrl.pipeline.make_dataset`."""

    source: str = "${task.dataset}"
    path: Any = None
    root: Any = None
    download: bool = True
    reward_scale: float = "${task.reward_scale}"  # type: ignore[assignment]
    reward_shift: float = "${task.reward_shift}"  # type: ignore[assignment]
    _target_: str = "prdc_torchrl.pipeline.make_dataset"
    # Partial, so that a bad dataset raises its own error, not Hydra's wrapper.
    _partial_: bool = True

    def __post_init__(self) -> None:
        """Nothing to derive."""


@dataclass
class NetworkConfig(ConfigBase):
    """Actor and critic MLPs: :func:`prdc_torchrl.pipeline.make_networks`."""

    hidden: list[int] = field(default_factory=lambda: [256, 256])
    _target_: str = "prdc_torchrl.pipeline.make_networks"
    _partial_: bool = True

    def __post_init__(self) -> None:
        """Nothing to derive."""


@dataclass
class OptimConfig(ConfigBase):
    """Optimisers and update order: :func:`prdc_torchrl.pipeline.make_td3_stepper`."""

    actor_lr: float = 3e-4
    critic_lr: float = "${task.critic_lr}"  # type: ignore[assignment]
    policy_freq: int = 2
    tau: float = 0.005
    # Searching during the critic step measured no gain on 2 busy cores (16.0 against
    # 12.6 ms per step on lineworld; equal at N=1M, benchmarks/step_ratio.py).
    overlap_search: bool = False
    _target_: str = "prdc_torchrl.pipeline.make_td3_stepper"
    _partial_: bool = True

    def __post_init__(self) -> None:
        """Nothing to derive."""


@dataclass
class PRDCLossConfig(LossConfig):
    """PRDC loss and its neighbour index: :func:`prdc_torchrl.pipeline.make_prdc_loss`."""

    alpha: float = "${task.alpha}"  # type: ignore[assignment]
    beta: float = "${task.beta}"  # type: ignore[assignment]
    k: int = 1
    k_mode: str = "kth"
    backend: str = "auto"
    # Threads of a kd-tree search and of the brute-force scan on the CPU; -1 for all
    # cores. Under auto, the most a search may use (it also tries one thread).
    kdtree_workers: int = 1
    torch_threads: int = 1
    # None: 2048 keys per matrix product on the CPU, 131072 on CUDA.
    chunk_size: Optional[int] = None
    # Lists of each row's 32 nearest dataset states let most searches skip the backend,
    # exactly (NearestNeighborTransform); their distance also bounds the rest, which lets
    # auto's scan skip far chunks. N=1M, M=23, 256 queries near/mid, ms, interleaved in
    # one run: 32 lists (tried 8, 16, then 32 rows) 0.83/3.22, 16 lists at once (the
    # previous default) 1.16/7.14. The build takes longer: 30 against 13 s at N=1M, M=23,
    # 279 against 71 s at N=2M, M=37 (benchmarks/query_backends.py). 0 turns them off.
    state_candidates: int = 32
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    loss_function: str = "l2"
    gamma: float = "${task.discount}"  # type: ignore[assignment]
    # A loop over the twin critics instead of torch.vmap: the same numbers, and on
    # this 2-core CPU neither is consistently faster (loop 12.6 against vmap 15.9
    # ms per step in one run; vmap 3-10% faster in benchmarks/profile_step.py).
    deactivate_vmap: bool = True
    _target_: str = "prdc_torchrl.pipeline.make_prdc_loss"
    _partial_: bool = True


@dataclass
class TD3BCLossConfig(LossConfig):
    """TorchRL's TD3+BC loss: :func:`prdc_torchrl.pipeline.make_td3bc_loss`."""

    alpha: float = "${task.alpha}"  # type: ignore[assignment]
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    loss_function: str = "l2"
    gamma: float = "${task.discount}"  # type: ignore[assignment]
    deactivate_vmap: bool = True
    _target_: str = "prdc_torchrl.pipeline.make_td3bc_loss"
    _partial_: bool = True


@dataclass
class PRDCTrainerConfig(TrainerConfig):
    """The offline trainer: :func:`prdc_torchrl.pipeline.make_trainer`."""

    total_steps: int = "${task.total_steps}"  # type: ignore[assignment]
    batch_size: int = 256
    steps_per_batch: int = 100
    log_interval: int = 1000
    eval_interval: int = 5000
    eval_episodes: int = 10
    eval_max_steps: int = 1000
    checkpoint_interval: int = 50000
    progress_bar: bool = True
    clip_norm: Any = None
    _target_: str = "prdc_torchrl.pipeline.make_trainer"
    _partial_: bool = True


@dataclass
class RunLoggerConfig(LoggerConfig):
    """A run's logger: :func:`prdc_torchrl.loggers.make_logger` (``logger=csv``)."""

    backend: str = "csv"
    _target_: str = "prdc_torchrl.loggers.make_logger"
    _partial_: bool = True


@dataclass
class WandbRunLoggerConfig(RunLoggerConfig):
    """W&B, offline unless credentials exist (``mode=auto``); see :func:`~prdc_torchrl.loggers.wandb_mode`."""

    backend: str = "wandb"
    project: str = "prdc_torchrl"
    mode: str = "auto"


def register_configs() -> None:
    """Stores the configs in Hydra's (and so TorchRL's) ConfigStore."""
    # Importing TorchRL's configs registers its own groups first, so ours compose
    # with them (``loss: td3`` and ``loss: prdc`` side by side, for instance).
    import torchrl.trainers.algorithms.configs  # noqa: F401

    cs = ConfigStore.instance()
    cs.store(group="dataset", name="offline", node=OfflineDatasetConfig)
    cs.store(group="network", name="td3", node=NetworkConfig)
    cs.store(group="optim", name="td3", node=OptimConfig)
    cs.store(group="loss", name="prdc", node=PRDCLossConfig)
    cs.store(group="loss", name="td3bc", node=TD3BCLossConfig)
    cs.store(group="trainer", name="prdc_offline", node=PRDCTrainerConfig)
    # These replace TorchRL's own logger/{csv,tensorboard,wandb} entries: a run's logger
    # needs its run directory and W&B's offline fallback, which TorchRL's lack.
    cs.store(group="logger", name="csv", node=RunLoggerConfig(backend="csv"))
    cs.store(group="logger", name="tensorboard", node=RunLoggerConfig(backend="tensorboard"))
    cs.store(group="logger", name="none", node=RunLoggerConfig(backend="none"))
    cs.store(group="logger", name="wandb", node=WandbRunLoggerConfig)

    from prdc_torchrl.baseline_pipeline import register_baseline_configs

    register_baseline_configs()
