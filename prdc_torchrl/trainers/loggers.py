r"""TorchRL loggers for a run, with Weights & Biases falling back to offline mode."""

from __future__ import annotations

import netrc
import os
from pathlib import Path

from torchrl.record.loggers import CSVLogger, Logger, TensorboardLogger, WandbLogger

from prdc_torchrl.errors import ConfigError, require

__all__ = ["WANDB_MODES", "make_logger", "wandb_mode"]

_BACKENDS = ("wandb", "csv", "tensorboard", "none")
#: ``logger.mode`` of ``logger=wandb``.
WANDB_MODES = ("auto", "online", "offline")


def _has_wandb_credentials() -> bool:
    if os.environ.get("WANDB_API_KEY"):
        return True
    try:
        return netrc.netrc().authenticators("api.wandb.ai") is not None
    except (FileNotFoundError, netrc.NetrcParseError):
        return False


def wandb_mode(mode: str) -> str:
    """Resolves ``"auto"`` to ``"online"`` when W&B credentials exist, else ``"offline"``.

    ``WANDB_MODE`` in the environment wins over ``"auto"``, as it does for wandb itself.
    """
    if mode not in WANDB_MODES:
        raise ValueError(f"logger.mode must be one of {WANDB_MODES}, got {mode!r}.")
    if mode != "auto":
        return mode
    if os.environ.get("WANDB_MODE") in ("offline", "dryrun", "disabled"):
        return "offline"
    return "online" if _has_wandb_credentials() else "offline"


def make_logger(
    *,
    backend: str,
    run_dir: str | Path,
    exp_name: str,
    hparams: dict | None = None,
    project: str = "prdc_torchrl",
    mode: str = "auto",
) -> Logger | None:
    r"""Builds the run's logger and logs the resolved config as hyper-parameters.

    Args:
        backend: ``"wandb"``, ``"csv"``, ``"tensorboard"`` or ``"none"``.
        run_dir: the run directory; every backend writes below it.
        exp_name: the run's name.
        hparams: the resolved config, logged once.
        project: the W&B project.
        mode: W&B mode, ``"auto"`` (offline unless credentials exist), ``"online"``
            or ``"offline"``. If an online start fails (no network), the run goes on
            offline and can be synced later with ``wandb sync``.
    """
    if backend not in _BACKENDS:
        raise ConfigError(f"logger.backend must be one of {_BACKENDS}, got {backend!r}.")
    run_dir = Path(run_dir)
    if backend == "none":
        return None
    if backend == "csv":
        logger = CSVLogger(exp_name=exp_name, log_dir=str(run_dir / "logs"))
    elif backend == "tensorboard":
        require("tensorboard", "tensorboard", "logger=tensorboard")
        logger = TensorboardLogger(exp_name=exp_name, log_dir=str(run_dir / "tensorboard"))
    else:
        resolved = wandb_mode(mode)
        kwargs = dict(exp_name=exp_name, save_dir=str(run_dir), project=project)
        try:
            logger = WandbLogger(offline=resolved == "offline", **kwargs)
        except Exception as err:  # wandb raises its own errors (CommError, UsageError...)
            if resolved == "offline":
                raise
            print(f"W&B could not start online ({type(err).__name__}: {err}); logging offline.")
            logger = WandbLogger(offline=True, **kwargs)
    if hparams is not None:
        logger.log_hparams(hparams)
    return logger
