r"""A run's identity: its directory's name, and what a resume may change.

A single run lives in ``runs/<task>/<algorithm>/[<variant>/]seed_<seed>``, where the
variant names the settings the command line changed (``loss.beta=5``), sorted, so
that another setting gives another directory and the same command gives the same
one. Settings that do not change what a run learns, :data:`RESUMABLE`, are left out
of the name: they are the ones a resume may change.

Example:
    >>> variant(["seed=1", "loss.beta=5", "dataset.path=/data/hopper.hdf5", "trainer.total_steps=800"])
    'dataset.path=hopper.hdf5,loss.beta=5/'
    >>> variant(["task=lineworld-hard", "resume=true"])
    ''
    >>> changed_settings({"loss": {"beta": 2.0}, "trainer": {"total_steps": 400}},
    ...                  {"loss": {"beta": 50.0}, "trainer": {"total_steps": 800}})
    [('loss.beta', 2.0, 50.0)]
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping
from typing import Any

__all__ = [
    "IDENTITY", "RESUMABLE", "changed_settings", "differences", "flatten", "resumable", "sweep_variant", "variant",
]

#: What a resume may change (a key, or a group and every key in it). The length of the
#: run (``trainer.total_steps``, never below the steps done), the cadence of
#: evaluations, logs, checkpoints and the progress bar, the logger, the torch threads,
#: ``compile`` (eager's numbers to float rounding), and the search's engine settings,
#: which give the same neighbours whichever is set; none of them changes what is learnt.
RESUMABLE = (
    "trainer.total_steps", "trainer.eval_interval", "trainer.log_interval", "trainer.checkpoint_interval",
    "trainer.steps_per_batch", "trainer.progress_bar", "threads", "compile", "logger",
    "loss.backend", "loss.chunk_size", "loss.state_candidates", "loss.kdtree_workers", "loss.torch_threads",
    "loss.cache_dir", "resume",
)
#: Keys that name a run directory's own levels (``<task>/<algorithm>/.../seed_<seed>``).
IDENTITY = ("task", "algorithm", "seed")
#: Longer variant names are cut and end with a hash of the whole name.
_MAX_NAME = 120


def resumable(key: str) -> bool:
    """Whether a resume may change ``key`` (:data:`RESUMABLE`)."""
    return any(key == allowed or key.startswith(f"{allowed}.") for allowed in RESUMABLE)


def _key(override: str) -> str:
    return override.split("=", 1)[0].lstrip("+~")


def _name(overrides: Iterable[str], drop: tuple[str, ...]) -> str:
    items = []
    for override in overrides:
        key = _key(override)
        if key in drop or resumable(key) or key.startswith("hydra"):
            continue
        value = override.split("=", 1)[1] if "=" in override else ""
        # A path names nested directories: keep its last part.
        items.append(f"{key}={value.rstrip('/').rsplit('/', 1)[-1]}")
    name = ",".join(sorted(items))
    if len(name) > _MAX_NAME:
        name = f"{name[:_MAX_NAME - 9]}-{hashlib.sha1(name.encode()).hexdigest()[:8]}"
    return name


def variant(overrides: Iterable[str]) -> str:
    """The directory level that names a single run's changed settings, with its
    trailing ``/``; ``""`` when the run changes none (Hydra resolver ``prdc_variant``)."""
    name = _name(overrides, IDENTITY)
    return f"{name}/" if name else ""


def sweep_variant(overrides: Iterable[str]) -> str:
    """A sweep job's directory: its overrides, the identity keys included, without the
    resumable ones, so that a resumed sweep finds its jobs (resolver ``prdc_sweep_variant``)."""
    return _name(overrides, ()) or "default"


def flatten(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested config as ``{"group.key": value}``."""
    flat = {}
    for key, value in config.items():
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[tuple[str, Any, Any]]:
    """``(key, old, new)`` for each setting (a dotted key) that differs between two
    nested configs; a key only one side has is ``None`` on the other."""
    old, new = flatten(old), flatten(new)
    keys = [*old, *(key for key in new if key not in old)]
    return [(key, old.get(key), new.get(key)) for key in keys if old.get(key) != new.get(key)]


def changed_settings(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[tuple[str, Any, Any]]:
    """The :func:`differences` that a resume may not make."""
    return [change for change in differences(old, new) if not resumable(change[0])]
