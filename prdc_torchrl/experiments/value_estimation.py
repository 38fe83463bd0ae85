r"""``prdc-reproduce value-estimation``: the paper's value-overestimation figure (Section 5.3).

PRDC and TD3 with no constraint at all (``algorithm=td3``, TorchRL's
:class:`~torchrl.objectives.TD3Loss`) train on hopper-medium. Every ``interval``
steps, 10 evaluation episodes start from the env's initial state distribution; the
``value`` probe (:class:`~prdc_torchrl.trainers.ValueProbe`) records the critic's
:math:`Q_1(s_0, \pi(s_0))` at their first states and the Monte-Carlo discounted
return of the policy from there. The paper's claim: TD3's estimate runs away from
its true value, PRDC's stays near it.

Writes ``<out>/table.md`` and ``<out>/values.png`` (estimate and truth against steps).
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

from prdc_torchrl.experiments.results import collect_runs, count
from prdc_torchrl.experiments.sweep import STEP_COST, Job, data_note, data_overrides, run_overrides, timed_run

__all__ = ["reproduce_value_estimation"]

ALGORITHMS = ("td3", "prdc")
_LABELS = {"td3": "TD3", "prdc": "PRDC"}


def _curves(runs) -> dict[str, dict[str, list]]:
    """Per algorithm: the steps and the seed means of ``q_estimate`` and ``q_true``."""
    grouped = defaultdict(list)
    for run in runs:
        grouped[run.algorithm].append(run)
    curves = {}
    for algorithm, group in grouped.items():
        length = min(len(r.steps) for r in group)
        mean = lambda key: [sum(r.columns[key][i] for r in group) / len(group) for i in range(length)]  # noqa: E731
        curves[algorithm] = {"steps": group[0].steps[:length], "q_estimate": mean("q_estimate"),
                             "q_true": mean("q_true"), "seeds": len(group)}
    return curves


def _plot(curves, path: Path) -> None:
    from matplotlib.figure import Figure

    figure = Figure(figsize=(7, 4), layout="constrained")
    axis = figure.subplots()
    for algorithm, curve in sorted(curves.items()):
        line, = axis.plot(curve["steps"], curve["q_estimate"], label=f"{_LABELS[algorithm]} estimate")
        axis.plot(curve["steps"], curve["q_true"], "--", color=line.get_color(),
                  label=f"{_LABELS[algorithm]} true (Monte Carlo)")
    axis.set_yscale("symlog")
    axis.set_xlabel("gradient steps")
    axis.set_ylabel("value at the start states")
    axis.legend(fontsize=8)
    figure.savefig(path, dpi=100)


def reproduce_value_estimation(
    out: str | Path,
    *,
    data: str | Path | None = None,
    task: str = "hopper-medium-v2",
    seeds: int = 2,
    steps: int = 100_000,
    interval: int = 5000,
    workers: int = 2,
    overrides: tuple[str, ...] = (),
) -> str:
    """Runs both methods, writes the table and the figure into ``out``; returns the report."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    common = run_overrides(steps, interval, 10, "probes=[value]")
    jobs = [
        Job(str(out), task, algorithm, seed, (*data_overrides(task, data), *common, *overrides),
            cost=STEP_COST.get(algorithm, 1.0))
        for algorithm in ALGORITHMS for seed in range(seeds)
    ]
    _, minutes = timed_run(jobs, workers)
    curves = _curves([r for r in collect_runs([out], finished_only=True) if r.task == task])
    _plot(curves, out / "values.png")
    lines = ["| method | step | estimated value | true value | estimate / true |", "| --- | ---: | ---: | ---: | ---: |"]
    for algorithm in ALGORITHMS:
        curve = curves.get(algorithm)
        if curve is None:
            continue
        marks = sorted({0, len(curve["steps"]) // 2, len(curve["steps"]) - 1})
        for i in marks:
            estimate, truth = curve["q_estimate"][i], curve["q_true"][i]
            ratio = f"{estimate / truth:.2f}" if truth else "-"
            lines.append(f"| {_LABELS[algorithm]} | {curve['steps'][i]} | {estimate:.1f} | {truth:.1f} | {ratio} |")
    report = (
        "\n".join(lines)
        + f"\n\nMeans over {count(seeds, 'seed')} and 10 start states each; {steps} gradient steps on {task} "
        f"(the paper: 1M steps), the values every {interval} steps. {data_note(data)} "
        f"Wall time {minutes:.1f} min on {count(workers, 'worker')}.\n"
    )
    (out / "table.md").write_text(report)
    return report
