r"""``prdc-reproduce runtime``: the paper's run-time figure (Section 5.5).

Every method trains on the same hopper-medium data on this machine, one run after
the other (one worker, so that no run shares the cores with another), and the
figure gives each one's wall time per 1k gradient steps: the training loop's time
less its evaluation's, over the run's steps. A method's first phase takes the same
fraction of the run as of a 1M-step one
(:func:`~prdc_torchrl.experiments.sweep.phase_overrides`), so the time is that of
1k steps of a full run. Building the run (data, networks, PRDC's index) is reported
beside it. The paper's claim: PRDC runs at an acceptable speed, faster than CQL.

Writes ``<out>/table.md`` and ``<out>/runtime.png`` (a bar chart).
"""

from __future__ import annotations

from pathlib import Path

from prdc_torchrl.experiments.results import count
from prdc_torchrl.experiments.sweep import Job, data_note, data_overrides, phase_overrides, run_overrides, timed_run

__all__ = ["ALGORITHMS", "reproduce_runtime"]

ALGORITHMS = ("bc", "bcq", "bear", "awac", "cql", "iql", "td3bc", "doge", "spot", "prdc")
_LABELS = {
    "bc": "BC", "bcq": "BCQ", "bear": "BEAR", "awac": "AWAC", "cql": "CQL", "iql": "IQL",
    "td3bc": "TD3+BC", "doge": "DOGE", "spot": "SPOT", "prdc": "PRDC",
}


def seconds_per_1k(summary: dict) -> float:
    """Wall seconds per 1k gradient steps of a run's summary, evaluation excluded."""
    timing = summary["timing"]
    return 1000.0 * (timing["train_s"] - timing["evaluation_s"]) / timing["steps"]


def reproduce_runtime(
    out: str | Path,
    *,
    data: str | Path | None = None,
    task: str = "hopper-medium-v2",
    algorithms: tuple[str, ...] = ALGORITHMS,
    steps: int = 2000,
    threads: int = 1,
    overrides: tuple[str, ...] = (),
) -> str:
    """Runs every method once, one at a time; writes the table and the bar chart into
    ``out``; returns the report."""
    from matplotlib.figure import Figure

    from prdc_torchrl.envs.tasks import TASKS

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    common = run_overrides(steps, steps, 1, f"threads={threads}")
    full = TASKS[task].total_steps
    jobs = [
        Job(str(out), task, algorithm, 0,
            (*data_overrides(task, data), *common, *phase_overrides(algorithm, steps, full), *overrides))
        for algorithm in algorithms
    ]
    finished, minutes = timed_run(jobs, 1, describe=lambda r: f"{seconds_per_1k(r):.1f} s per 1k steps")
    results = {Path(r["run_dir"]).parent.name: r for r in finished}
    rows = [(a, seconds_per_1k(results[a]), results[a]["timing"]["setup_s"]) for a in algorithms]
    figure = Figure(figsize=(7, 4), layout="constrained")
    axis = figure.subplots()
    bars = axis.bar([_LABELS.get(a, a) for a, _, _ in rows], [s for _, s, _ in rows])
    axis.bar_label(bars, fmt="%.1f", fontsize=8)
    axis.set_ylabel("wall seconds per 1k gradient steps")
    axis.set_title(f"{task}, {count(threads, 'thread')}, one run at a time")
    figure.savefig(out / "runtime.png", dpi=100)
    td3bc = dict((a, s) for a, s, _ in rows).get("td3bc")
    lines = ["| method | s per 1k steps | x TD3+BC | setup s | hours per 1M steps |",
             "| --- | ---: | ---: | ---: | ---: |"]
    for algorithm, seconds, setup in rows:
        ratio = f"{seconds / td3bc:.2f}" if td3bc else "-"
        lines.append(f"| {_LABELS.get(algorithm, algorithm)} | {seconds:.1f} | {ratio} | {setup:.1f} | "
                     f"{seconds * 1000 / 3600:.1f} |")
    transitions = next(iter(results.values()))["data"]["transitions"]
    report = (
        "\n".join(lines)
        + f"\n\nOne run of {steps} gradient steps per method, one after the other, {count(threads, 'torch thread')}, "
        f"on {task} ({transitions} transitions); setup: data, networks and index. "
        f"The paper timed 1M steps. {data_note(data)} Wall time {minutes:.1f} min.\n"
    )
    (out / "table.md").write_text(report)
    return report
