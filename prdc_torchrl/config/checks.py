r"""The valid values of every setting, checked before a run writes anything.

:data:`CHECKS` maps each setting (``group.key``, or a top-level key) to what it
accepts; :func:`invalid_settings` lists a composed config's values that break
them. A key shared by several algorithms (``loss.gamma``) means the same thing in
each and has one check. ``tests/config/test_checks.py`` checks that every field of
every config dataclass has a check here or is listed in :data:`UNCHECKED` with the
reason, and that the choices below are the implementations' own.

Choices name the implementation's tuple or ``Literal`` (``"module:NAME"``), read when
a config is checked, so that this module, like the rest of :mod:`prdc_torchrl.config`,
imports no implementation.

Example:
    >>> from omegaconf import OmegaConf
    >>> invalid_settings(OmegaConf.create({"seed": -1, "trainer": {"total_steps": 0}}))
    ['seed=-1: must be an integer in [0, 2**32)', 'trainer.total_steps=0: must be an integer >= 1']
"""

from __future__ import annotations

import importlib
import math
import typing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["CHECKS", "UNCHECKED", "Check", "invalid_settings"]


@dataclass(frozen=True)
class Check:
    """What one setting accepts: ``test(value)`` is true, and ``describe()`` says so.

    ``optional`` settings also accept ``None`` (``null`` on the command line).
    """

    test: Callable[[Any], bool]
    describe: Callable[[], str]
    optional: bool = False

    def __call__(self, value: Any) -> bool:
        return (self.optional and value is None) or self.test(value)

    @property
    def says(self) -> str:
        return self.describe() + (", or null" if self.optional else "")

    def or_none(self) -> Check:
        return Check(self.test, self.describe, optional=True)


def _check(test: Callable[[Any], bool], says: str) -> Check:
    return Check(test, lambda: says)


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return (_is_int(value) or isinstance(value, float)) and math.isfinite(value)


def integer(low: int) -> Check:
    """An integer >= ``low``."""
    return _check(lambda v: _is_int(v) and v >= low, f"an integer >= {low}")


def number(low: float, high: float | None = None, *, open_low: bool = False, open_high: bool = False) -> Check:
    """A finite number between ``low`` and ``high``, each end open or closed."""
    if high is None:
        says = f"a number {'>' if open_low else '>='} {low:g}"
    else:
        says = f"a number in {'(' if open_low else '['}{low:g}, {high:g}{')' if open_high else ']'}"

    def test(v) -> bool:
        if not _is_number(v):
            return False
        above = v > low if open_low else v >= low
        below = high is None or (v < high if open_high else v <= high)
        return above and below

    return _check(test, says)


def sizes() -> Check:
    """A non-empty list of layer widths, each an integer >= 1."""
    return _check(lambda v: isinstance(v, (list, tuple)) and len(v) > 0 and all(_is_int(x) and x >= 1 for x in v),
                  "a non-empty list of integers >= 1")


def bounds(low: float | None = None) -> Check:
    """A pair ``[lo, hi]`` of numbers with ``lo < hi`` (and ``lo > low`` when given)."""
    says = "a pair [lo, hi] with lo < hi" + ("" if low is None else f" and lo > {low:g}")
    return _check(
        lambda v: isinstance(v, (list, tuple)) and len(v) == 2 and all(map(_is_number, v)) and v[0] < v[1]
        and (low is None or v[0] > low),
        says,
    )


def boolean() -> Check:
    """``true`` or ``false``: a top-level key has no type, so ``resume=yes`` would be a
    string, and true."""
    return _check(lambda v: isinstance(v, bool), "true or false")


def subset_of(source: str) -> Check:
    """A list of values of the implementation's tuple ``"module:NAME"``."""
    choice = one_of(source)
    return Check(lambda v: isinstance(v, (list, tuple)) and all(map(choice.test, v)),
                 lambda: "a list of " + choice.describe().removeprefix("one of "))


def one_of(source: str) -> Check:
    """One of the values of the implementation's tuple or ``Literal`` ``"module:NAME"``."""

    def choices() -> tuple:
        module, name = source.split(":")
        found = getattr(importlib.import_module(module), name)
        return typing.get_args(found) or tuple(found)

    return Check(lambda v: v in choices(), lambda: "one of " + ", ".join(map(repr, choices())))


COUNT = integer(1)
STEPS = integer(0)  # a phase that may be skipped
POSITIVE = number(0, open_low=True)
NON_NEGATIVE = number(0)
RATE = number(0, 1, open_low=True)  # a learning rate > 0 and <= 1
FRACTION = number(0, 1)
THREADS = _check(lambda v: _is_int(v) and (v >= 1 or v == -1), "an integer >= 1, or -1 for every core")

#: Every checked setting and what it accepts.
CHECKS: dict[str, Check] = {
    # NumPy's generators take seeds in [0, 2**32).
    "seed": _check(lambda v: _is_int(v) and 0 <= v < 2**32, "an integer in [0, 2**32)"),
    "threads": integer(1),
    "resume": boolean(),
    "compile": boolean(),
    "probes": subset_of("prdc_torchrl.trainers.probes:PROBES"),
    # dataset
    "dataset.reward_scale": POSITIVE,
    "dataset.reward_shift": number(-math.inf),
    "dataset.return_range": POSITIVE.or_none(),
    # network
    "network.hidden": sizes(),
    "network.vae_hidden": sizes(),
    "network.distance_hidden": sizes(),
    "network.vae_latent_dim": COUNT.or_none(),
    "network.log_std_bounds": bounds(),
    "network.phi": FRACTION,
    # loss
    "loss.alpha": NON_NEGATIVE,
    "loss.alpha_init": POSITIVE,
    "loss.awac_lambda": POSITIVE,
    "loss.beta": POSITIVE,
    "loss.backend": one_of("prdc_torchrl.transforms.nearest_neighbor:Backend"),
    "loss.chunk_size": COUNT.or_none(),
    "loss.constraint_threshold": NON_NEGATIVE,
    "loss.epsilon": NON_NEGATIVE,
    "loss.exp_adv_max": POSITIVE,
    "loss.expectile": number(0, 1, open_low=True, open_high=True),
    "loss.gamma": FRACTION,
    "loss.k": COUNT,
    "loss.k_mode": one_of("prdc_torchrl.transforms.nearest_neighbor:KMode"),
    "loss.kdtree_workers": THREADS,
    "loss.kernel": one_of("prdc_torchrl.objectives.functional:KERNELS"),
    "loss.lagrange_thresh": NON_NEGATIVE,
    "loss.lambd": NON_NEGATIVE,
    "loss.lmbda": FRACTION,
    "loss.lmbda_bounds": bounds(low=0),
    "loss.lmbda_init": POSITIVE,
    "loss.log_alpha_bounds": bounds(),
    "loss.loss_function": one_of("prdc_torchrl.config.checks:LOSS_FUNCTIONS"),
    "loss.min_q_weight": NON_NEGATIVE,
    "loss.mmd_sigma": POSITIVE,
    "loss.negative_scale": POSITIVE,
    "loss.noise_clip": NON_NEGATIVE,
    "loss.num_negatives": COUNT,
    "loss.num_qvalue_nets": COUNT,
    "loss.num_random": COUNT,
    "loss.num_samples": COUNT,
    "loss.num_samples_act": COUNT,
    "loss.num_samples_mmd_match": COUNT,
    "loss.num_samples_target": COUNT,
    "loss.policy_noise": NON_NEGATIVE,
    "loss.q_ensemble_reduction": one_of("prdc_torchrl.objectives.bear:_ENSEMBLE_REDUCTIONS"),
    "loss.state_candidates": integer(0),
    "loss.temperature": POSITIVE,
    "loss.torch_threads": THREADS,
    # optim
    "optim.actor_cosine_steps": COUNT.or_none(),
    "optim.actor_lr": RATE,
    "optim.alpha_lr": RATE,
    "optim.alpha_prime_lr": RATE,
    "optim.critic_lr": RATE,
    "optim.distance_lr": RATE,
    "optim.distance_steps": STEPS,
    "optim.lmbda_lr": RATE,
    "optim.lr": RATE,
    "optim.policy_freq": COUNT,
    "optim.tau": number(0, 1, open_low=True),
    "optim.vae_lr": RATE,
    "optim.vae_steps": STEPS,
    "optim.value_lr": RATE,
    "optim.warmup_steps": STEPS,
    # trainer
    "trainer.total_steps": COUNT,
    "trainer.batch_size": COUNT,
    "trainer.steps_per_batch": COUNT,
    "trainer.log_interval": integer(0),  # 0: after every batch
    "trainer.eval_interval": COUNT,
    "trainer.eval_episodes": COUNT,
    "trainer.eval_max_steps": COUNT,
    "trainer.checkpoint_interval": COUNT,
    "trainer.clip_norm": POSITIVE.or_none(),
    # logger
    "logger.mode": one_of("prdc_torchrl.trainers.loggers:WANDB_MODES"),
}

#: TorchRL's ``distance_loss`` (``torchrl/objectives/utils.py``) accepts these.
LOSS_FUNCTIONS = ("l1", "l2", "smooth_l1")

#: Settings without a check here, and why.
UNCHECKED: dict[str, str] = {
    "dataset.source": "checked when the data loads: the error names the valid source forms",
    "dataset.path": "checked when the data loads: a missing or corrupt file has its own error",
    "dataset.root": "a directory, checked when the data loads",
    "dataset.download": "a bool: OmegaConf rejects any other value",
    "logger.backend": "chosen by the logger option, not set by hand",
    "logger.project": "any W&B project name",
    "loss.cache_dir": "a directory, created on first use",
    "loss.deactivate_vmap": "a bool",
    "loss.deterministic_backup": "a bool",
    "loss.fixed_alpha": "a bool",
    "loss.max_q_backup": "a bool",
    "loss.normalize_q": "a bool",
    "loss.with_lagrange": "a bool",
    "loss.target_entropy": "'auto' or a number: TorchRL's CQLLoss reads it",
    "trainer.progress_bar": "a bool",
}


def _select(cfg, key: str):
    from omegaconf import OmegaConf

    return OmegaConf.select(cfg, key, default=_ABSENT, throw_on_missing=False)


_ABSENT = object()


def invalid_settings(cfg) -> list[str]:
    """``key=value: must be ...`` for each value of ``cfg`` that breaks its check.

    Keys the config does not hold (another algorithm's) are skipped.
    """
    from omegaconf import DictConfig, ListConfig, OmegaConf

    problems = []
    for key, check in CHECKS.items():
        value = _select(cfg, key)
        if value is _ABSENT:
            continue
        if isinstance(value, (DictConfig, ListConfig)):
            value = OmegaConf.to_container(value, resolve=True)
        if not check(value):
            problems.append(f"{key}={value!r}: must be {check.says}")
    return problems
