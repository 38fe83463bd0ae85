r"""The paper-style table of a sweep's runs, with learning curves (``prdc-results``).

Every run directory written by ``prdc-train`` holds ``run.json`` (task, algorithm,
seed) and ``evaluations.csv`` (one row per evaluation). A run's score is the mean
normalised score of its last 10 evaluations, as the paper reports it; the table
gives mean ± std over seeds (population std, 0 for one seed).

Examples::

    prdc-results runs/sweeps/2026-12-13_10-00-00 --plot curves.png
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from prdc_torchrl.trainers.evaluation import FINAL_EVALUATIONS, final_score

__all__ = [
    "RunResult", "averaged_note", "collect_runs", "count", "format_table", "plot_curves", "score_cell", "summarize",
]


@dataclass
class RunResult:
    """One run: its identity and its evaluation history."""

    task: str
    algorithm: str
    seed: int
    steps: list[int]
    scores: list[float]
    path: Path
    #: Every column of ``evaluations.csv`` (probes' measurements included).
    columns: dict[str, list[float]] = field(default_factory=dict)

    @property
    def label(self) -> str:
        """The run's variant: the name of its directory's parent (an experiment's label,
        e.g. ``prdc-beta5``; the algorithm for ``prdc-train``'s own layout)."""
        return self.path.parent.name

    @property
    def final_score(self) -> float:
        return final_score(self.scores)


def collect_runs(roots: list[str | Path], *, finished_only: bool = False) -> list[RunResult]:
    """Finds every run directory below ``roots`` (a run directory itself counts).

    ``finished_only``: only runs whose ``summary.json`` says they did all their steps
    (an experiment's table: a run stopped part way, by a signal or by an earlier call
    with more seeds, would count as a seed with the few evaluations it has).
    """
    runs = []
    for root in roots:
        for meta in sorted(Path(root).rglob("run.json")):
            history = meta.parent / "evaluations.csv"
            if not history.exists() or (finished_only and not _finished(meta.parent)):
                continue
            info = json.loads(meta.read_text())
            with history.open() as handle:
                rows = list(csv.DictReader(handle))
            runs.append(
                RunResult(
                    task=info["task"], algorithm=info["algorithm"], seed=int(info["seed"]),
                    steps=[int(float(r["step"])) for r in rows],
                    scores=[float(r["normalized_score"]) for r in rows],
                    path=meta.parent,
                    columns={key: [float(r[key]) for r in rows] for key in (rows[0] if rows else {})},
                )
            )
    return runs


def _finished(run_dir: Path) -> bool:
    summary = run_dir / "summary.json"
    if not summary.exists():
        return False
    record = json.loads(summary.read_text())
    return record.get("steps", 0) >= record.get("total_steps", float("inf"))


def summarize(runs: list[RunResult]) -> dict[tuple[str, str], dict[str, float]]:
    """``(task, algorithm) -> {mean, std, seeds}`` of the runs' final scores."""
    groups: dict[tuple[str, str], list[RunResult]] = defaultdict(list)
    for run in runs:
        groups[(run.task, run.algorithm)].append(run)
    table = {}
    for key, group in groups.items():
        scores = [r.final_score for r in group]
        mean = sum(scores) / len(scores)
        std = math.sqrt(sum((s - mean) ** 2 for s in scores) / len(scores))
        averaged = sorted({min(len(r.scores), FINAL_EVALUATIONS) for r in group})
        table[key] = {"mean": mean, "std": std, "seeds": len(group), "evaluations": averaged}
    return table


def averaged_note(table: dict[tuple[str, str], dict]) -> str:
    """How many evaluations the final scores of :func:`summarize`'s table average:
    ``"its last 10 evaluations"``, or the counts of runs with fewer than 10.

    Example:
        >>> averaged_note({("t", "a"): {"evaluations": [2]}})
        'the mean of all its evaluations (2: it has fewer than 10)'
    """
    counts = sorted({n for entry in table.values() for n in entry.get("evaluations", [FINAL_EVALUATIONS])})
    if counts == [FINAL_EVALUATIONS]:
        return f"the mean of its last {FINAL_EVALUATIONS} evaluations"
    fewer = ", ".join(str(n) for n in counts if n < FINAL_EVALUATIONS)
    more = f"the last {FINAL_EVALUATIONS} where it has more, " if FINAL_EVALUATIONS in counts else ""
    return f"the mean of {more}all its evaluations ({fewer}: it has fewer than {FINAL_EVALUATIONS})"


def score_cell(entry: dict[str, float] | None) -> str:
    """A Markdown cell of :func:`summarize`'s entry: ``mean ± std``, or ``mean (1 seed)``
    where one seed gives no spread, or ``-`` for no runs."""
    if entry is None:
        return "-"
    if entry["seeds"] == 1:
        return f"{entry['mean']:.1f} (1 seed)"
    return f"{entry['mean']:.1f} ± {entry['std']:.1f}"


def count(number: int, noun: str) -> str:
    """``"1 seed"``, ``"2 seeds"``: for the lines under the tables."""
    return f"{number} {noun}" if number == 1 else f"{number} {noun}s"


def format_table(table: dict[tuple[str, str], dict[str, float]]) -> str:
    """Tasks as rows and algorithms as columns: ``mean ± std (n)`` of the final
    scores over ``n`` seeds, as the line under the table says."""
    tasks = sorted({task for task, _ in table})
    algorithms = sorted({algorithm for _, algorithm in table})
    width = max([len(t) for t in tasks] + [9])
    header = f"{'task':<{width}} | " + " | ".join(f"{a:>20}" for a in algorithms)
    lines = [header, "-" * len(header)]
    for task in tasks:
        cells = []
        for algorithm in algorithms:
            entry = table.get((task, algorithm))
            cells.append(
                f"{'-':>20}" if entry is None
                else f"{entry['mean']:>7.1f} ± {entry['std']:<5.1f} ({entry['seeds']})"
            )
        lines.append(f"{task:<{width}} | " + " | ".join(cells))
    lines.append(
        f"final score of a run: {averaged_note(table)} (normalised scores); each cell: "
        "mean ± population std over seeds (number of seeds)"
    )
    return "\n".join(lines)


def _steps(number: int) -> str:
    """``200k``, ``1.5M``, ``50``: a step count for a figure's title."""
    for size, suffix in ((1_000_000, "M"), (1_000, "k")):
        if number >= size:
            return f"{number / size:g}{suffix}"
    return str(number)


def plot_curves(
    runs: list[RunResult], path: str | Path, *, by: str = "algorithm", order: list[str] | None = None
):
    """One panel per task: mean normalised score against steps, one line per algorithm
    (``by="label"``: per run label), the seeds' range shaded, in the legend in
    ``order`` (names not in it after, alphabetically) with the number of seeds; each
    panel's title gives the task and its runs' steps. Returns the matplotlib figure it
    saved."""
    from matplotlib.figure import Figure

    tasks = sorted({r.task for r in runs})
    columns = min(3, len(tasks))
    rows = -(-len(tasks) // columns)
    figure = Figure(figsize=(5 * columns, 3.5 * rows), layout="constrained")
    axes = [axis for line in figure.subplots(rows, columns, squeeze=False) for axis in line]
    for axis in axes[len(tasks):]:
        axis.set_visible(False)
    rank = {name: i for i, name in enumerate(order or [])}
    for axis, task in zip(axes, tasks):
        by_algorithm: dict[str, list[RunResult]] = defaultdict(list)
        for run in runs:
            if run.task == task:
                by_algorithm[getattr(run, by)].append(run)
        for algorithm, group in sorted(by_algorithm.items(), key=lambda item: (rank.get(item[0], len(rank)), item[0])):
            length = min(len(r.scores) for r in group)
            if length == 0:
                continue
            steps = group[0].steps[:length]
            mean = [sum(r.scores[i] for r in group) / len(group) for i in range(length)]
            (line,) = axis.plot(steps, mean, marker="o" if length < 3 else None,
                                label=f"{algorithm} ({count(len(group), 'seed')})")
            if len(group) > 1:
                low = [min(r.scores[i] for r in group) for i in range(length)]
                high = [max(r.scores[i] for r in group) for i in range(length)]
                axis.fill_between(steps, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
        last = max((r.steps[-1] for r in runs if r.task == task and r.steps), default=0)
        axis.set_title(f"{task}, {_steps(last)} steps")
        axis.set_xlabel("gradient steps")
        axis.set_ylabel("normalised score")
        axis.legend(fontsize=7)
    figure.savefig(path, dpi=100)
    return figure
