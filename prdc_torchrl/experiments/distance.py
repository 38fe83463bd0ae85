r"""``prdc-reproduce distance``: the paper's point-to-set distance figure (Section 5.3).

AWAC, CQL, TD3+BC and IQL train for 3k steps on hopper-medium, evaluated every 100
steps. The ``distance`` probe (:class:`~prdc_torchrl.trainers.DistanceProbe`)
records, for each evaluation's own state-action pairs, their mean point-to-set
distance to the dataset with :math:`\beta = 1` (the exact index). The paper
observes an inverse relation between the normalised return and that distance.

Writes ``<out>/table.md`` (the correlation per method) and ``<out>/distance.png``
(return against distance, one point per evaluation).
"""

from __future__ import annotations

import math
from pathlib import Path

from prdc_torchrl.experiments.results import collect_runs, count
from prdc_torchrl.experiments.sweep import STEP_COST, Job, data_note, data_overrides, run_overrides, timed_run

__all__ = ["reproduce_distance"]

ALGORITHMS = ("awac", "cql", "td3bc", "iql")
_LABELS = {"awac": "AWAC", "cql": "CQL", "td3bc": "TD3+BC", "iql": "IQL"}


def _correlation(x: list[float], y: list[float]) -> float:
    n = len(x)
    if n < 2:
        return float("nan")
    mx, my = sum(x) / n, sum(y) / n
    sx = math.sqrt(sum((a - mx) ** 2 for a in x))
    sy = math.sqrt(sum((b - my) ** 2 for b in y))
    return sum((a - mx) * (b - my) for a, b in zip(x, y)) / (sx * sy) if sx and sy else float("nan")


def reproduce_distance(
    out: str | Path,
    *,
    data: str | Path | None = None,
    task: str = "hopper-medium-v2",
    seeds: int = 3,
    steps: int = 3000,
    interval: int = 100,
    episodes: int = 5,
    workers: int = 2,
    overrides: tuple[str, ...] = (),
) -> str:
    """Runs the four methods, writes the table and the figure into ``out``; returns the report."""
    from matplotlib.figure import Figure

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    common = run_overrides(steps, interval, episodes, "probes=[distance]")
    jobs = [
        Job(str(out), task, algorithm, seed, (*data_overrides(task, data), *common, *overrides),
            cost=STEP_COST.get(algorithm, 1.0))
        for algorithm in ALGORITHMS for seed in range(seeds)
    ]
    _, minutes = timed_run(jobs, workers)
    runs = [r for r in collect_runs([out], finished_only=True) if r.task == task and r.algorithm in ALGORITHMS]
    figure = Figure(figsize=(6, 4.5), layout="constrained")
    axis = figure.subplots()
    lines = ["| method | evaluations | mean distance | mean score | correlation(score, distance) |",
             "| --- | ---: | ---: | ---: | ---: |"]
    everything = ([], [])
    for algorithm in ALGORITHMS:
        group = [r for r in runs if r.algorithm == algorithm]
        distance = [d for r in group for d in r.columns["distance"]]
        score = [s for r in group for s in r.scores]
        if not group:
            continue
        everything[0].extend(distance)
        everything[1].extend(score)
        axis.scatter(distance, score, s=8, label=_LABELS[algorithm])
        lines.append(
            f"| {_LABELS[algorithm]} | {len(score)} | {sum(distance) / len(distance):.3f} | "
            f"{sum(score) / len(score):.1f} | {_correlation(score, distance):.2f} |"
        )
    lines.append(f"| all | {len(everything[1])} | | | {_correlation(everything[1], everything[0]):.2f} |")
    axis.set_xlabel("mean point-to-set distance of the evaluation's (s, a), beta = 1")
    axis.set_ylabel("normalised score")
    axis.legend()
    figure.savefig(out / "distance.png", dpi=100)
    report = (
        "\n".join(lines)
        + f"\n\nEvery {interval} steps of {steps} (the paper's protocol), {count(episodes, 'episode')} per "
        f"evaluation, {count(seeds, 'seed')}, on {task}. {data_note(data)} "
        f"Wall time {minutes:.1f} min on {count(workers, 'worker')}.\n"
    )
    (out / "table.md").write_text(report)
    return report
