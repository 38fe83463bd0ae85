r"""``prdc-dataset``: inspect offline datasets before training on them, or make them.

Usage::

    prdc-dataset info hopper-medium-v2
    prdc-dataset info /data/hopper_medium-v2.hdf5 --json
    prdc-dataset info minari:mujoco/hopper/medium-v0 --no-download
    prdc-dataset make hopper-medium-expert-v2 --out ~/data/hopper-medium-expert-v2.hdf5 --size 100000

``info`` takes a dataset source or any name that ``prdc-train task=`` takes. ``make``
writes a D4RL-format locomotion file from the shipped pretrained policies
(:mod:`prdc_torchrl.data.generate`); ``prdc-train dataset.path=FILE`` trains on it.
"""

from __future__ import annotations

import argparse
import json
import sys

from prdc_torchrl.cli import quiet_torchrl
from prdc_torchrl.data import OBS_STD_EPS, SOURCE_FORMS, DatasetError, dataset_info, load_dataset

__all__ = ["format_info", "main"]


def format_info(source: str, info: dict) -> str:
    r"""Renders :func:`~prdc_torchrl.data.dataset_info` as a compact text report.

    Args:
        source (str): the dataset source, printed as the title.
        info (dict): the output of :func:`~prdc_torchrl.data.dataset_info`.

    Returns:
        The report, one line per scalar and one table row per dimension.

    Examples:
        >>> info = {"transitions": 2, "episodes": 1, "terminals": 0, "timeouts": 1,
        ...         "reward_mean": 2.0, "reward_std": 1.0, "reward_min": 1.0,
        ...         "reward_max": 3.0, "obs_dim": 1, "act_dim": 1,
        ...         "obs_min": [0.0], "obs_max": [2.0], "obs_mean": [1.0],
        ...         "obs_std": [1.001], "act_min": [-1.0], "act_max": [1.0]}
        >>> print(format_info("hdf5:toy.hdf5", info))  # doctest: +NORMALIZE_WHITESPACE
        dataset      hdf5:toy.hdf5
        transitions  2
        episodes     1
        terminals    0
        timeouts     1  (truncations, not terminals)
        reward       mean 2  std 1  min 1  max 3
        observation  dim 1  (std includes +0.001, as in the official PRDC code)
          dim         min         max        mean         std
            0           0           2           1       1.001
        action       dim 1
          dim         min         max
            0          -1           1
    """
    lines = [
        f"dataset      {source}",
        f"transitions  {info['transitions']}",
        f"episodes     {info['episodes']}",
        f"terminals    {info['terminals']}",
        f"timeouts     {info['timeouts']}  (truncations, not terminals)",
        f"reward       mean {info['reward_mean']:.6g}  std {info['reward_std']:.6g}  "
        f"min {info['reward_min']:.6g}  max {info['reward_max']:.6g}",
        f"observation  dim {info['obs_dim']}  "
        f"(std includes +{OBS_STD_EPS:g}, as in the official PRDC code)",
        _table(("min", "max", "mean", "std"), info["obs_min"], info["obs_max"],
               info["obs_mean"], info["obs_std"]),
        f"action       dim {info['act_dim']}",
        _table(("min", "max"), info["act_min"], info["act_max"]),
    ]
    return "\n".join(lines)


def _table(header: tuple[str, ...], *columns: list[float]) -> str:
    rows = ["  dim" + "".join(f" {name:>11}" for name in header)]
    for dim, values in enumerate(zip(*columns)):
        rows.append(f"  {dim:>3}" + "".join(f" {value:>11.5g}" for value in values))
    return "\n".join(rows)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="prdc-dataset", description="Inspect offline RL datasets used by PRDC."
    )
    commands = parser.add_subparsers(dest="command", required=True)
    info = commands.add_parser(
        "info",
        help="print size, dimensions, ranges and statistics of a dataset",
        description="Print size, dimensions, ranges and statistics of a dataset.",
    )
    info.add_argument("source", help="dataset source; one of: " + "; ".join(SOURCE_FORMS))
    info.add_argument("--root", help="d4rl cache directory / minari datasets directory")
    info.add_argument(
        "--no-download",
        action="store_true",
        help="fail instead of downloading a d4rl or minari dataset",
    )
    info.add_argument("--seed", type=int, default=0, help="seed of lineworld sources")
    info.add_argument("--json", action="store_true", help="print the statistics as JSON")
    from prdc_torchrl.data.generate import generated_tasks

    make = commands.add_parser(
        "make",
        help="write a D4RL-format locomotion dataset from the shipped pretrained policies",
        description="Write a D4RL-format locomotion dataset by rolling out the shipped pretrained "
        "policies (rl-baselines3-zoo agents, MIT) in the task's Gymnasium env. The last line "
        "printed is a JSON summary with the behaviour's normalised score.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    make.add_argument("task", choices=generated_tasks(), metavar="TASK",
                      help="one of " + ", ".join(generated_tasks()))
    make.add_argument("--out", required=True, help="the HDF5 file to write")
    make.add_argument("--size", type=int, default=1_000_000,
                      help="transitions (medium-expert: half medium, then half expert)")
    make.add_argument("--seed", type=int, default=0, help="seed of the env's first reset and of the noise")
    make.add_argument("--noise", type=float, default=0.1, help="std of the Gaussian action noise")
    make.add_argument("--force", action="store_true", help="replace an existing file")
    return parser


def main(argv: list[str] | None = None) -> int:
    r"""Entry point of ``prdc-dataset``.

    Args:
        argv (list of str, optional): the arguments; ``sys.argv[1:]`` when ``None``.

    Returns:
        The exit status: ``0`` on success, ``1`` when the dataset cannot be loaded
        (the reason goes to stderr).
    """
    args = _parser().parse_args(argv)
    quiet_torchrl()
    if args.command == "make":
        return _make(args)
    from prdc_torchrl.envs.tasks import TASKS

    source = TASKS[args.source].dataset if args.source in TASKS else args.source
    try:
        data = load_dataset(
            source, root=args.root, download=not args.no_download, seed=args.seed
        )
    except DatasetError as err:
        print(f"prdc-dataset: error: {err}", file=sys.stderr)
        return 1
    info = dataset_info(data)
    print(json.dumps(info, indent=2) if args.json else format_info(source, info))
    return 0


def _make(args: argparse.Namespace) -> int:
    from prdc_torchrl.data.generate import make_locomotion_dataset

    try:
        summary = make_locomotion_dataset(args.task, args.out, size=args.size, seed=args.seed,
                                          noise=args.noise, overwrite=args.force)
    except (ValueError, FileExistsError) as err:
        print(f"prdc-dataset: error: {err}", file=sys.stderr)
        return 2
    parts = ", ".join(f"{part} {_score(s['normalized_score'])}" for part, s in summary["parts"].items())
    print(f"wrote {args.out}: {summary['transitions']} transitions, behaviour score "
          f"{_score(summary['normalized_score'])} over {summary['complete_episodes']} complete episodes "
          f"({parts})", file=sys.stderr)
    print(json.dumps(summary))
    return 0


def _score(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.1f}"


if __name__ == "__main__":
    sys.exit(main())
