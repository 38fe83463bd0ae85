r"""``prdc-reproduce <experiment>``: the paper's experiments, each one command.

Every experiment runs ordinary ``prdc-train`` jobs (resumable, logged) in parallel
workers and writes its table as Markdown and its figures as PNG into ``--out``; a
second call with the same options reuses the finished runs and resumes the others.
``--quick`` runs a few-minute form of it (the test suite runs it): fewer tasks,
seeds and steps, unless the options given say otherwise.

Examples::

    prdc-reproduce lineworld
    prdc-reproduce locomotion --data ~/.cache/prdc_torchrl/locomotion
    prdc-reproduce beta --data ~/.cache/prdc_torchrl/locomotion --quick
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import sys
from pathlib import Path

from prdc_torchrl.cli import quiet_torchrl
from prdc_torchrl.errors import ConfigError, UsageError

__all__ = ["EXPERIMENTS", "main"]

# An option whose choices are the values of its default (every method, every dataset).
_DEFAULTS = "the default's values"
# Episodes of an evaluation end at this many steps in the quick forms: an untrained
# HalfCheetah never falls, and 1000-step episodes would take most of the time.
_QUICK_EPISODE = "trainer.eval_max_steps=100"
_DATA_HELP = ("a directory of D4RL-format files <task>.hdf5 (e.g. the locomotion generator's); "
              "without it, each task's d4rl: dataset is downloaded")


class _Experiment:
    """One subcommand: its function, its options (each a keyword of the function) and
    the values its ``--quick`` form uses where the command line gives none."""

    def __init__(self, name: str, summary: str, function: str, options: dict[str, dict], quick: dict) -> None:
        self.name = name
        self.summary = summary
        self.function = function
        self.options = options
        self.quick = quick

    def load(self):
        module, name = self.function.split(":")
        return getattr(importlib.import_module(module), name)

    def defaults(self) -> dict:
        """The function's own defaults (each default lives there, once), lists for tuples."""
        parameters = inspect.signature(self.load()).parameters
        defaults = {name: list(p.default) if isinstance(p.default, tuple) else p.default
                    for name, p in parameters.items() if name in self.options}
        return {**defaults, "out": f"runs/reproduce/{self.name}"}

    def add_to(self, parser: argparse.ArgumentParser) -> None:
        defaults = self.defaults()
        for name, spec in self.options.items():
            if spec.get("choices") == _DEFAULTS:
                spec = {**spec, "choices": defaults[name], "metavar": name.upper().rstrip("S")}
            parser.add_argument(f"--{name.replace('_', '-')}", dest=name, default=defaults[name], **spec)
        parser.add_argument(
            "--quick", action="store_true",
            help="the few-minute form: " + ", ".join(f"{k}={_show(v)}" for k, v in self.quick.items()),
        )
        parser.add_argument("overrides", nargs="*", help="extra prdc-train overrides for every run, e.g. loss.beta=1")

    def run(self, args: argparse.Namespace, argv: list[str]) -> str:
        kwargs = {name: getattr(args, name) for name in self.options}
        overrides = tuple(args.overrides)
        if args.quick:
            # An option given on the command line wins, even when it equals its default.
            flags = {token.split("=", 1)[0] for token in argv if token.startswith("--")}
            for key, value in self.quick.items():
                if key == "overrides":
                    overrides = (*value, *overrides)
                elif f"--{key.replace('_', '-')}" not in flags:
                    kwargs[key] = value
        for key, value in kwargs.items():
            if isinstance(value, list):
                kwargs[key] = tuple(value)
        if args.overrides:
            # Checked as prdc-train checks them, for each method, before any job starts.
            from prdc_torchrl.cli.train import check_overrides

            for algorithm in kwargs.get("algorithms", (None,)):
                check_overrides([*([f"algorithm={algorithm}"] if algorithm else []), *args.overrides])
        return self.load()(**kwargs, overrides=overrides)


def _show(value) -> str:
    return " ".join(map(str, value)) if isinstance(value, tuple) else str(value)


_OUT = {"out": dict(help="where the runs, table and figures go")}
_DATA = {"data": dict(help=_DATA_HELP)}
def _count(text: str) -> int:
    """A positive integer option: argparse's error names the option and the value."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text} is not an integer >= 1")
    return value


_WORKERS = {"workers": dict(type=_count, help="runs at once, one process each")}


def _int(text: str) -> dict:
    return dict(type=_count, help=text)

EXPERIMENTS = {
    "lineworld": _Experiment(
        "lineworld", "the paper's lineworld table (Section 5.2): every method on the four datasets",
        "prdc_torchrl.experiments.lineworld:reproduce_lineworld",
        {
            **_OUT,
            "seeds": _int("seeds per dataset and method"),
            "steps": _int("gradient steps per run"),
            "episodes": _int("evaluation episodes at the end of a run"),
            **_WORKERS,
            "datasets": dict(nargs="+", choices=_DEFAULTS, help="lineworld datasets"),
            "algorithms": dict(nargs="+", choices=_DEFAULTS, help="methods"),
        },
        dict(seeds=1, steps=200, episodes=2, datasets=("hard",), algorithms=("bear", "td3bc", "prdc")),
    ),
    "locomotion": _Experiment(
        "locomotion", "the paper's D4RL table (Table 1) in small: every method on three envs x medium, medium-expert",
        "prdc_torchrl.experiments.locomotion:reproduce_locomotion",
        {
            **_OUT, **_DATA,
            "tasks": dict(nargs="+", metavar="TASK", help="tasks"),
            "algorithms": dict(nargs="+", choices=_DEFAULTS, help="methods"),
            "seeds": _int("seeds per task and method"),
            "steps": _int("gradient steps per run"),
            "episodes": _int("episodes per evaluation"),
            "interval": _int("steps between two evaluations (default: steps / 10); "
                             "the final score averages the last 10"),
            **_WORKERS,
        },
        dict(tasks=("hopper-medium-v2",), seeds=1, steps=50, episodes=1, overrides=(_QUICK_EPISODE,)),
    ),
    "value-estimation": _Experiment(
        "value-estimation", "the paper's value-overestimation figure (Section 5.3): PRDC against unconstrained TD3",
        "prdc_torchrl.experiments.value_estimation:reproduce_value_estimation",
        {
            **_OUT, **_DATA,
            "task": dict(help="the task"),
            "seeds": _int("seeds per method"),
            "steps": _int("gradient steps per run"),
            "interval": _int("steps between two measurements (10 episodes each)"),
            **_WORKERS,
        },
        dict(seeds=1, steps=60, interval=30, overrides=(_QUICK_EPISODE,)),
    ),
    "distance": _Experiment(
        "distance", "the paper's point-to-set distance figure (Section 5.3): return against distance",
        "prdc_torchrl.experiments.distance:reproduce_distance",
        {
            **_OUT, **_DATA,
            "task": dict(help="the task"),
            "seeds": _int("seeds per method"),
            "steps": _int("gradient steps per run"),
            "interval": _int("steps between two evaluations"),
            "episodes": _int("episodes per evaluation"),
            **_WORKERS,
        },
        dict(seeds=1, steps=60, interval=30, episodes=1, overrides=(_QUICK_EPISODE,)),
    ),
    "beta": _Experiment(
        "beta", "the paper's beta ablation (Section 5.4): PRDC's beta on the three envs' medium data",
        "prdc_torchrl.experiments.beta:reproduce_beta",
        {
            **_OUT, **_DATA,
            "tasks": dict(nargs="+", metavar="TASK", help="tasks"),
            "betas": dict(nargs="+", type=float, metavar="BETA", help="beta values"),
            "seeds": _int("seeds per task and beta"),
            "steps": _int("gradient steps per run (10 evaluations)"),
            "episodes": _int("episodes per evaluation"),
            **_WORKERS,
        },
        dict(tasks=("hopper-medium-v2",), betas=(1.0, 1000.0), seeds=1, steps=50, episodes=1,
             overrides=(_QUICK_EPISODE,)),
    ),
    "runtime": _Experiment(
        "runtime", "the paper's run-time figure (Section 5.5): wall time per 1k steps of every method, side by side",
        "prdc_torchrl.experiments.runtime:reproduce_runtime",
        {
            **_OUT, **_DATA,
            "task": dict(help="the task"),
            "algorithms": dict(nargs="+", choices=_DEFAULTS, help="methods"),
            "steps": _int("gradient steps per run"),
            "threads": _int("torch threads of every run"),
        },
        dict(steps=50, overrides=(_QUICK_EPISODE,)),
    ),
}


def main(argv: list[str] | None = None) -> int:
    """Console entry point of ``prdc-reproduce``."""
    parser = argparse.ArgumentParser(
        prog="prdc-reproduce", description=__doc__.split("\n\n")[0].split(": ", 1)[1],
        epilog="examples:" + __doc__.split("Examples::", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    experiments = parser.add_subparsers(dest="experiment", required=True, metavar="experiment")
    argv = list(sys.argv[1:] if argv is None else argv)
    chosen = next((a for a in argv if not a.startswith("-")), None)
    for name, experiment in EXPERIMENTS.items():
        sub = experiments.add_parser(
            name, help=experiment.summary, description=experiment.summary,
            formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        )
        # Only the chosen experiment's options: they import its module (and torch).
        if name == chosen:
            experiment.add_to(sub)
    args = parser.parse_args(argv)
    quiet_torchrl()
    try:
        report = EXPERIMENTS[args.experiment].run(args, argv)
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except UsageError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    print(report)
    print(f"table and figures in {Path(args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
