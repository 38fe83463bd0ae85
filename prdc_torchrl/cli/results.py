r"""``prdc-results``: the paper-style table of ``prdc-train`` runs, with learning curves.

Examples::

    prdc-results runs/sweeps/2026-12-13_10-00-00 --plot curves.png
"""

from __future__ import annotations

import argparse

from prdc_torchrl.experiments.results import collect_runs, format_table, plot_curves, summarize

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Console entry point of ``prdc-results``."""
    parser = argparse.ArgumentParser(
        prog="prdc-results",
        description="The paper-style table of prdc-train runs: per task and algorithm, the "
        "mean ± std over seeds of each run's final score (mean normalised score of its "
        "last 10 evaluations, or of all of them where it has fewer).",
    )
    parser.add_argument("roots", nargs="+", help="sweep or run directories, searched for runs")
    parser.add_argument("--plot", help="write the learning curves to this PNG file")
    args = parser.parse_args(argv)
    runs = collect_runs(args.roots)
    if not runs:
        print(f"No runs (run.json + evaluations.csv) found below {', '.join(args.roots)}.")
        return 1
    print(format_table(summarize(runs)))
    if args.plot:
        plot_curves(runs, args.plot)
        print(f"learning curves: {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
