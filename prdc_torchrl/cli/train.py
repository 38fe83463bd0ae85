r"""``prdc-train``: offline training from the Hydra command line.

Examples::

    prdc-train task=hopper-medium-v2 seed=3 loss.beta=5
    prdc-train -m task='glob(*-medium-v2)' seed=0,1,2,3,4
    prdc-train task=lineworld-hard algorithm=td3bc logger=wandb

The run directory is ``runs/<task>/<algorithm>/[<settings>/]seed_<seed>``
(``hydra.run.dir``), named after the settings the command line changes
(:mod:`prdc_torchrl.config.runs`); ``resume=true`` continues the checkpoint found
there, with the same settings but those a resume may change. Before Hydra starts, the
command line is checked here (:func:`check_overrides`), so that a misspelt task,
option or key, or a value out of its range, fails with the fix instead of a
traceback, and so is the run directory a single run would use, so that a refused
command writes nothing; any error a user can fix is printed as one ``error:`` block
(``HYDRA_FULL_ERROR=1`` shows the traceback). ``prdc-train --help`` imports no torch.
"""

from __future__ import annotations

import difflib
import os
import textwrap
import shutil
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from prdc_torchrl.cli import quiet_torchrl
from prdc_torchrl.config import CONFIG_DIR, GROUPS, register_configs
from prdc_torchrl.config.checks import invalid_settings
from prdc_torchrl.errors import ConfigError, RunDirectoryError, UsageError

__all__ = ["check_overrides", "help_text", "main"]

register_configs()

_HELP_FLAGS = {"--help", "-h", "--hydra-help", "--cfg", "-c", "--info", "-i", "--resolve",
               "--shell-completion", "-sc", "--version", "--package", "-p"}
# Chosen by `algorithm`, not by hand: a loss needs the networks and stepper it was written for.
_BY_ALGORITHM = ("network", "loss", "optim")
# Hydra plugins of the extras, by launcher option.
_LAUNCHER_EXTRAS = {"joblib": "joblib", "submitit_slurm": "slurm", "submitit_local": "slurm",
                    "prdc_slurm": "slurm", "ray": "ray", "prdc_ray": "ray"}


def _options(group: str) -> list[str]:
    """The options of a YAML config group (``task``, ``algorithm``, ``hydra/launcher``)."""
    if group == "hydra/launcher":
        from hydra.core.config_store import ConfigStore
        from hydra.core.plugins import Plugins

        import yaml

        Plugins.instance()  # stores the installed launchers' configs
        stored = ConfigStore.instance().repo.get("hydra", {}).get("launcher", {})
        names = {Path(name).stem for name in stored}
        # A preset of this project is offered when the launcher it extends is installed.
        for preset in (CONFIG_DIR / "hydra" / "launcher").glob("*.yaml"):
            base = (yaml.safe_load(preset.read_text()) or {}).get("defaults", [None])[0]
            if base in names:
                names.add(preset.stem)
        return sorted(names)
    root = CONFIG_DIR / group
    # Options in folders too (task=mujoco/hopper/medium-v0), but not another group's.
    pattern = "**/[!_]*.yaml" if group == "task" else "[!_]*.yaml"
    return sorted(p.relative_to(root).with_suffix("").as_posix() for p in root.glob(pattern))


def _close(word: str, candidates, what: str) -> str:
    close = difflib.get_close_matches(word, list(candidates), n=5, cutoff=0.5)
    return f"Close {what}: {', '.join(close)}." if close else f"Valid {what}: {', '.join(sorted(candidates))}."


def _compose(overrides: list[str]):
    from hydra import compose, initialize_config_dir
    from hydra.errors import ConfigCompositionException, MissingConfigException

    try:
        with initialize_config_dir(version_base="1.3", config_dir=str(CONFIG_DIR)):
            return compose("config", overrides=overrides, return_hydra_config=True)
    except (ConfigCompositionException, MissingConfigException) as err:
        message = str(err).strip().splitlines()[0]
        # A value of the wrong type: OmegaConf's reason is on the cause, Hydra's message
        # says only "Error merging override".
        cause = err.__cause__
        if cause is not None and type(cause).__name__ == "ValidationError":
            override = message.removeprefix("Error merging override ").strip()
            reason = str(cause).strip().splitlines()[0]
            raise ConfigError(f"invalid settings; nothing was run or written:\n  {override}: {reason}") from err
        raise ConfigError(f"{message} (from Hydra; see prdc-train --help).") from err


def _probes(overrides: list[str]) -> list[list[str]]:
    """Non-sweep override lists that cover every algorithm of a sweep, and every value
    of its other swept keys (each value once, beside the others' first values)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides(overrides)
    fixed, algorithms, swept = [], [None], []
    for override in parsed:
        key = override.key_or_group
        if not override.is_sweep_override():
            fixed.append(override.input_line)
            continue
        values = (
            list(override.sweep_string_iterator())
            if override.value_type.name == "SIMPLE_CHOICE_SWEEP" else None
        )
        if key == "algorithm" and values:
            algorithms = values
        elif values:
            element = "task" if key == "task" else override.get_key_element()
            fixed.append(f"{element}={values[0]}")
            swept.extend((len(fixed) - 1, f"{element}={value}") for value in values[1:])
    probes = [fixed + ([f"algorithm={a}"] if a else []) for a in algorithms]
    for position, line in swept:
        probe = list(probes[0])
        probe[position] = line
        probes.append(probe)
    return probes


def check_overrides(overrides: list[str], *, values: bool = True) -> None:
    r"""Checks a command line's overrides against the configs, before Hydra runs.

    Raises:
        ConfigError: for an unknown task, option or key (naming the close ones), a
            key added with ``+`` that no option reads, a ``network``/``loss``/``optim``
            option chosen by hand, a value of the wrong type or out of its range
            (:mod:`prdc_torchrl.config.checks`, every value of a sweep), or any
            composition error.
        MissingExtraError: for a launcher whose extra is not installed.

    With ``values=False`` the values are not checked against their ranges, which
    imports the implementations (torch): ``--help`` stays fast.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from prdc_torchrl.errors import MissingExtraError

    for override in OverridesParser.create().parse_overrides(overrides):
        key = override.key_or_group
        if key in _BY_ALGORITHM:
            raise ConfigError(
                f"{key}={override.value()} chooses one part of an algorithm by hand; choose the "
                f"whole algorithm with algorithm=... ({', '.join(_options('algorithm'))}), "
                f"and set its keys with {key}.<key>=..."
            )
        if key in ("task", "algorithm", "hydra/launcher"):
            known = _options(key)
            values = (
                list(override.sweep_string_iterator())
                if override.value_type.name == "SIMPLE_CHOICE_SWEEP"
                else [] if override.is_sweep_override() else [str(override.value())]
            )
            for value in values:
                if value in known:
                    continue
                if key == "hydra/launcher" and value in _LAUNCHER_EXTRAS:
                    raise MissingExtraError(
                        f"hydra/launcher={value} needs its Hydra plugin, which is not installed. "
                        f"Install it with pip install 'prdc_torchrl[{_LAUNCHER_EXTRAS[value]}]'."
                    )
                raise ConfigError(f"unknown {key} {value!r}. {_close(value, known, key + ' names')}")
    problems: list[str] = []
    for probe in _probes(overrides):
        cfg = _check_keys(probe)
        if values:
            problems += [p for p in invalid_settings(cfg) if p not in problems]
    if problems:
        lines = "\n".join(f"  {problem}" for problem in problems)
        raise ConfigError(f"invalid settings; nothing was run or written:\n{lines}")


def _check_keys(overrides: list[str]):
    """Composes ``overrides`` after checking that each key is a setting; returns the config."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    choices = [o for o in overrides if o.split("=", 1)[0].lstrip("+~") in ("task", "algorithm", "logger", "dataset", "trainer") or "/" in o.split("=", 1)[0]]
    base = _compose(choices)
    for override in OverridesParser.create().parse_overrides(overrides):
        key = override.key_or_group
        if "/" in key or key.startswith("hydra.") or key in ("task", "algorithm", "logger", "dataset", "trainer"):
            continue
        parent, _, leaf = key.rpartition(".")
        node = OmegaConf.select(base, parent) if parent else base
        if isinstance(node, DictConfig) and leaf in node:
            continue
        if not isinstance(node, DictConfig):
            raise ConfigError(f"{key!r} is not a setting: {parent!r} is not a group of settings.")
        known = [k for k in node.keys() if not str(k).startswith("_") and k != "hydra"]
        where = f"{parent} ({base.hydra.runtime.choices.get(parent, parent)})" if parent else "the top level"
        raise ConfigError(
            f"{key!r} is not a setting of {where}. {_close(leaf, known, 'settings')}"
            + (" A key added with + reaches no argument." if override.is_add() or override.is_force_add() else "")
        )
    return _compose(overrides)


def help_text(overrides: list[str] = ()) -> str:
    """``prdc-train [overrides] --help``: the groups, their options, and the settings
    that ``overrides`` give (the defaults without any)."""
    cfg = _compose(list(overrides))
    shown = ("seed", "threads", "resume", "compile", "dataset", "network", "loss", "optim", "trainer", "logger")
    settings = OmegaConf.to_yaml(
        {key: OmegaConf.to_container(cfg[key], resolve=True) if isinstance(cfg[key], DictConfig) else cfg[key]
         for key in shown}
    )
    settings = "\n".join(
        line for line in settings.splitlines() if "_target_" not in line and "_partial_" not in line
    )
    tasks = textwrap.fill(
        ", ".join(_options("task")), 78, initial_indent=" " * 18, subsequent_indent=" " * 18,
        break_on_hyphens=False,
    )
    default = _compose([]).hydra.runtime.choices
    others = [o for o in overrides if o.split("=", 1)[0] not in ("task", "algorithm")]
    given = f", with {' '.join(others)}" if others else ""
    launchers = _options("hydra/launcher")
    missing = sorted({extra for name, extra in _LAUNCHER_EXTRAS.items() if name not in launchers})
    more = f"; more with the extras {', '.join(missing)}" if missing else ""
    return f"""prdc-train: offline RL on TorchRL from the Hydra command line (PRDC and its baselines).

Usage: prdc-train [group=option ...] [key=value ...]
       prdc-train -m key=v1,v2 ...            (a sweep: one run per combination)

Groups (group=option):
  task            {len(_options("task"))} tasks, default {default.task}:
{tasks}
  algorithm       {", ".join(_options("algorithm"))} (default {default.algorithm})
  logger          {", ".join(GROUPS["logger"])} (default {default.logger})
  hydra/launcher  {", ".join(launchers)} (for -m sweeps{more})

An algorithm sets the network, loss and optim settings below (set any of them with
group.key=value, e.g. loss.beta=5); its per-task values are in conf/tuned/<algorithm>/.
The settings of algorithm={cfg.hydra.runtime.choices.algorithm} on task={cfg.hydra.runtime.choices.task}{given}
(prdc-train task=... algorithm=... --help shows another's):

{settings}
The task's own keys: prdc-train task=<name> --cfg job --package task
Hydra's own options: prdc-train --hydra-help
"""


def _check_single_run(overrides: list[str]) -> None:
    """Checks the run directory a single run would use, before Hydra creates it: a
    refused resume or overwrite writes nothing (a sweep's jobs check their own)."""
    run_dir = _run_dir(overrides)
    if not run_dir.exists():
        cfg = _compose(overrides)
        if cfg.resume:
            raise RunDirectoryError(f"resume=true, but there is no run in {run_dir} to continue.")
        return
    from prdc_torchrl.experiments.run_dir import check_run_dir

    check_run_dir(run_dir, _compose(overrides))


def _run_dir(overrides: list[str]) -> Path:
    cfg = _compose(overrides)
    HydraConfig.instance().set_config(cfg)
    return Path(cfg.hydra.run.dir)


def _is_sweep(override: str) -> bool:
    from hydra.core.override_parser.overrides_parser import OverridesParser

    return OverridesParser.create().parse_override(override).is_sweep_override()


def _run_dir_parents_to_prune(run_dir: Path) -> list[Path]:
    return [parent for parent in run_dir.parents if parent != Path.cwd() and Path.cwd() in parent.parents]


def _remove_empty_run_dir(run_dir: Path) -> None:
    """Removes a failed run's directory when it holds only its record's ``.hydra/``,
    or nothing, and its parents up to the working directory while they are empty."""
    if not run_dir.is_dir() or any(p.name != ".hydra" for p in run_dir.iterdir()):
        return
    shutil.rmtree(run_dir, ignore_errors=True)
    for parent in _run_dir_parents_to_prune(run_dir.resolve()):
        try:
            parent.rmdir()
        except OSError:
            break


def _report(err: BaseException) -> None:
    print(f"error: {err}", file=sys.stderr)


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="config")
def _hydra_main(cfg: DictConfig) -> None:
    from prdc_torchrl.experiments.job import train

    hydra_cfg = HydraConfig.get()
    run_dir = Path(hydra_cfg.runtime.output_dir)
    try:
        train(cfg, run_dir, hydra_cfg.runtime.choices.algorithm, report=True,
              overrides=list(hydra_cfg.overrides.task))
    except BaseException as err:
        _remove_empty_run_dir(run_dir)
        if isinstance(err, UsageError) and not os.environ.get("HYDRA_FULL_ERROR"):
            _report(err)
            raise SystemExit(1) from None
        raise


def main(argv: list[str] | None = None) -> None:
    """Console entry point of ``prdc-train``."""
    argv = sys.argv[1:] if argv is None else argv
    if "--help" in argv or "-h" in argv:
        overrides = [a for a in argv if not a.startswith("-")]
        try:
            check_overrides(overrides, values=False)
            print(help_text([o for o in overrides if not _is_sweep(o)]))
        except UsageError as err:
            _report(err)
            raise SystemExit(2) from None
        return
    if not _HELP_FLAGS & set(argv):
        overrides = [a for a in argv if not a.startswith("-")]
        try:
            check_overrides(overrides)
            if not {"-m", "--multirun"} & set(argv):
                _check_single_run(overrides)
        except UsageError as err:
            if os.environ.get("HYDRA_FULL_ERROR"):
                raise
            _report(err)
            raise SystemExit(2) from None
    quiet_torchrl()
    sys.argv = [sys.argv[0], *argv]
    _hydra_main()


if __name__ == "__main__":
    main()
