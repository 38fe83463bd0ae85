r"""Whether a command may use a run directory, and the record it keeps there.

A run directory's record is ``.hydra/config.yaml`` (the run's settings),
``.hydra/overrides.yaml`` (its command line) and ``run.json``; they are written only
after :func:`check_run_dir` has accepted the command, so a refused command leaves
them as they were. A directory that holds a checkpoint is continued only with
``resume=true``, and only with the same settings but those a resume may change
(:data:`~prdc_torchrl.config.runs.RESUMABLE`, and ``trainer.total_steps`` no lower than
the steps done); ``run.json`` lists each resume and what it changed.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from prdc_torchrl.config.runs import changed_settings, differences
from prdc_torchrl.errors import RunDirectoryError
from prdc_torchrl.trainers.checkpoints import checkpoint_step, recover_checkpoint, verify_checkpoint

__all__ = ["SettingsChangedError", "check_run_dir", "saved_settings", "settings", "write_record"]


class SettingsChangedError(RunDirectoryError):
    """The command would continue or overwrite a run with other settings."""


def settings(cfg: DictConfig) -> dict[str, Any]:
    """A config's settings as plain values, resolved where they can be, without Hydra's."""
    cfg = OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"]) if "hydra" in cfg else cfg
    try:
        return OmegaConf.to_container(cfg, resolve=True)
    except Exception:  # noqa: BLE001 - an interpolation that needs Hydra: compare as written
        return OmegaConf.to_container(cfg, resolve=False)


def saved_settings(run_dir: Path) -> dict[str, Any] | None:
    """The settings of the run in ``run_dir`` (its ``.hydra/config.yaml``), if any."""
    saved = run_dir / ".hydra" / "config.yaml"
    return settings(OmegaConf.load(saved)) if saved.is_file() else None


def _changes(changes) -> str:
    return "\n".join(f"  {key}: {old!r} -> {new!r}" for key, old, new in changes)


def check_run_dir(run_dir: str | Path, cfg: DictConfig) -> tuple[Path | None, int]:
    """Checks that the command ``cfg`` may use ``run_dir``, before anything is written.

    Puts back a checkpoint that a killed save left as its backup
    (:func:`~prdc_torchrl.trainers.checkpoints.recover_checkpoint`) and verifies the
    checkpoint a resume would load.

    Returns:
        the checkpoint to resume from (``None`` for a new run) and its step.

    Raises:
        RunDirectoryError: the directory is not writable, holds a run and
            ``resume`` is false, or holds no checkpoint and ``resume`` is true.
        SettingsChangedError: it holds a run whose settings differ from ``cfg``'s in
            a setting a resume may not change, naming each with its old and new value.
        CorruptCheckpointError: a file of the checkpoint is missing or truncated.
    """
    run_dir = Path(run_dir)
    if run_dir.is_dir():
        for line in recover_checkpoint(run_dir):
            print(f"prdc-train: {line}", flush=True)
    checkpoint = run_dir / "checkpoint"
    saved = saved_settings(run_dir)
    changes = [] if saved is None else changed_settings(saved, settings(cfg))
    another = ("Run these settings in another directory: without hydra.run.dir, prdc-train names one "
               "after the settings the command line changes; or pass hydra.run.dir=... .")
    if checkpoint.exists() and not cfg.resume:
        if changes:
            raise SettingsChangedError(
                f"{run_dir} holds a run made with other settings:\n{_changes(changes)}\n{another}"
            )
        raise RunDirectoryError(
            f"{run_dir} already holds a run's checkpoint. Pass resume=true to continue "
            "that run, or choose another directory with hydra.run.dir=..."
        )
    if not cfg.resume:
        _check_writable(run_dir)
        return None, 0
    if not checkpoint.exists():
        raise RunDirectoryError(
            f"resume=true, but {run_dir} holds no checkpoint yet: a run writes its first "
            "one after trainer.checkpoint_interval steps, or when it stops. Start the run "
            "without resume=true."
        )
    if changes:
        raise SettingsChangedError(
            f"resume=true would continue the run in {run_dir} with other settings; nothing was "
            f"run or written:\n{_changes(changes)}\nA resume may change only the run's length "
            "(trainer.total_steps, not below the steps done), the cadence of its evaluations, logs "
            "and checkpoints, its logger, its threads, compile and the search's engine settings "
            f"(RESUMABLE in prdc_torchrl/config/runs.py). {another}"
        )
    verify_checkpoint(checkpoint)
    step = checkpoint_step(checkpoint)
    if cfg.trainer.total_steps < step:
        raise SettingsChangedError(
            f"trainer.total_steps={cfg.trainer.total_steps} is below the {step} steps the run in "
            f"{run_dir} has done; a resume can extend a run, not shorten it."
        )
    _check_writable(run_dir)
    return checkpoint, step


def _check_writable(run_dir: Path) -> None:
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=run_dir).close()
    except OSError as err:
        raise RunDirectoryError(
            f"the run directory {run_dir} is not writable ({err.strerror}). "
            "Choose another one with hydra.run.dir=..."
        ) from err


def write_record(run_dir: Path, cfg: DictConfig, *, step: int, overrides: list[str] | None = None) -> list[dict]:
    """Writes ``.hydra/config.yaml`` (and ``overrides.yaml`` when given) after a
    command was accepted; returns the run's resumes, the one at ``step`` included,
    with the settings each changed, for ``run.json``."""
    hydra_dir = run_dir / ".hydra"
    saved = saved_settings(run_dir)
    previous = run_dir / "run.json"
    resumes = json.loads(previous.read_text()).get("resumes", []) if cfg.resume and previous.is_file() else []
    if cfg.resume:
        changed = {} if saved is None else {
            key: [old, new] for key, old, new in differences(saved, settings(cfg)) if key != "resume"
        }
        resumes = [*resumes, {"step": step, "changed": changed}]
    hydra_dir.mkdir(parents=True, exist_ok=True)
    body = OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"]) if "hydra" in cfg else cfg
    OmegaConf.save(body, hydra_dir / "config.yaml")
    if overrides is not None:
        OmegaConf.save(OmegaConf.create(list(overrides)), hydra_dir / "overrides.yaml")
    return resumes
