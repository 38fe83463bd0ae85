r"""A run's checkpoint directory, as :class:`~torchrl.checkpoint.Checkpoint` writes it.

TorchRL writes a checkpoint into a staging directory beside it,
``.checkpoint.stage-<id>``, then renames the old checkpoint to
``.checkpoint.backup-<id>``, the staging directory to ``checkpoint``, and removes the
backup. A process killed while writing leaves a staging directory and the previous
checkpoint in place; one killed between the two renames leaves the previous
checkpoint as the backup only. :func:`recover_checkpoint` puts that backup back, so
the next resume continues from the previous checkpoint either way.

TorchRL reads a truncated tensor file without an error (a memory map of the bytes
that are there), so :func:`verify_checkpoint` checks every file against the sizes
its component's ``meta.json`` gives before a checkpoint is loaded.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

import torch

from prdc_torchrl.errors import RunDirectoryError

__all__ = ["CorruptCheckpointError", "checkpoint_step", "load_checkpoint", "recover_checkpoint", "verify_checkpoint"]

_STAGE, _BACKUP = ".checkpoint.stage-", ".checkpoint.backup-"


class CorruptCheckpointError(RunDirectoryError):
    """A checkpoint file is missing, truncated or unreadable; the message names it."""


def recover_checkpoint(run_dir: str | Path) -> list[str]:
    """Restores ``run_dir/checkpoint`` from the backup of a save that was killed
    between TorchRL's two renames, and removes unfinished staging directories.

    Returns:
        one line per thing done, for the run to print.
    """
    run_dir = Path(run_dir)
    done = []
    checkpoint = run_dir / "checkpoint"
    backups = sorted(run_dir.glob(f"{_BACKUP}*"))
    if not checkpoint.exists() and len(backups) == 1:
        os.replace(backups[0], checkpoint)
        done.append(f"restored {checkpoint} from {backups[0].name}, left by a save that was stopped")
    for stage in sorted(run_dir.glob(f"{_STAGE}*")):
        # A staging directory is a save that never became the checkpoint.
        shutil.rmtree(stage, ignore_errors=True)
        done.append(f"removed {stage.name}, an unfinished checkpoint save")
    return done


def _component_states(checkpoint: Path) -> list[Path]:
    manifest_file = checkpoint / "manifest.json"
    manifest = _read_json(manifest_file)
    states = []
    for name, record in manifest.get("components", {}).items():
        component = checkpoint / record["path"]
        for file in record.get("files", []):
            if not (component / file).is_file():
                raise CorruptCheckpointError(f"the checkpoint file {component / file} is missing (component {name}).")
        states.append(component / "state")
    return states


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError as err:
        raise CorruptCheckpointError(f"the checkpoint file {path} is missing.") from err
    except (OSError, ValueError) as err:
        raise CorruptCheckpointError(f"the checkpoint file {path} is truncated or corrupt ({err}).") from err


def verify_checkpoint(checkpoint: str | Path) -> int:
    """Checks that every file of a checkpoint is there, readable and of full size.

    Returns:
        the number of tensor files checked against their recorded sizes.

    Raises:
        CorruptCheckpointError: naming the first bad file.
    """
    checkpoint = Path(checkpoint)
    checked = 0
    for state in _component_states(checkpoint):
        for json_file in [state.parent / "state.json", *state.glob("*.json")]:
            _read_json(json_file)
        meta = state / "meta.json"
        if not meta.is_file():
            continue
        for key, tensor in _read_json(meta).items():
            if not isinstance(tensor, dict) or "shape" not in tensor or "dtype" not in tensor:
                continue
            file = state / f"{key}.memmap"
            dtype = getattr(torch, str(tensor["dtype"]).removeprefix("torch."))
            expected = math.prod(tensor["shape"]) * torch.empty((), dtype=dtype).element_size()
            if expected == 0:
                continue  # an empty tensor (an evaluation history before the first one) has no bytes
            size = file.stat().st_size if file.is_file() else -1
            if size < expected:
                what = "is missing" if size < 0 else f"holds {size} bytes of {expected}"
                raise CorruptCheckpointError(
                    f"the checkpoint file {file} {what}: it is truncated or corrupt."
                )
            checked += 1
    return checked


def checkpoint_step(checkpoint: str | Path) -> int:
    """The gradient steps a checkpoint was written at, read without building a trainer."""
    from torchrl.checkpoint import Checkpoint

    class _State:
        state: dict = {}

        def state_dict(self) -> dict:
            return {}

        def load_state_dict(self, state: dict) -> None:
            self.state = state

    holder = _State()
    Checkpoint(trainer_state=holder).load(Path(checkpoint), components=["trainer_state"])
    return int(holder.state["collected_frames"])


def load_checkpoint(trainer, checkpoint: str | Path) -> None:
    """``trainer.load_from_file(checkpoint)`` after :func:`verify_checkpoint`.

    Raises:
        CorruptCheckpointError: a file is missing or truncated, or TorchRL could not
            read the checkpoint; the message names the file, or the checkpoint.
    """
    verify_checkpoint(checkpoint)
    try:
        trainer.load_from_file(checkpoint)
    except (OSError, ValueError, KeyError, RuntimeError) as err:
        raise CorruptCheckpointError(
            f"the checkpoint {checkpoint} could not be loaded ({type(err).__name__}: {err})."
        ) from err
