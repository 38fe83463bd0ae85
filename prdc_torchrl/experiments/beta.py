r"""``prdc-reproduce beta``: the paper's sensitivity to :math:`\beta` (Section 5.4).

PRDC with :math:`\beta \in \{0.1, 1, 2, 5, 10, 1000\}` on the medium datasets of
hopper, halfcheetah and walker2d, every other setting its own. The runs of one
dataset share its index's state candidates, which depend on the states only
(``loss.cache_dir``).

Writes ``<out>/table.md`` and ``<out>/beta_<env>.png`` (learning curves per
:math:`\beta`, one figure per env).
"""

from __future__ import annotations

from pathlib import Path

from prdc_torchrl.experiments.results import collect_runs, count, plot_curves, score_cell, summarize
from prdc_torchrl.experiments.sweep import Job, data_note, data_overrides, run_overrides, timed_run

__all__ = ["BETAS", "reproduce_beta"]

BETAS = (0.1, 1.0, 2.0, 5.0, 10.0, 1000.0)
TASKS = ("hopper-medium-v2", "halfcheetah-medium-v2", "walker2d-medium-v2")


def _label(beta: float) -> str:
    return f"prdc-beta{beta:g}"


def reproduce_beta(
    out: str | Path,
    *,
    data: str | Path | None = None,
    tasks: tuple[str, ...] = TASKS,
    betas: tuple[float, ...] = BETAS,
    seeds: int = 2,
    steps: int = 10_000,
    episodes: int = 5,
    workers: int = 2,
    overrides: tuple[str, ...] = (),
) -> str:
    """Runs every (task, beta, seed), writes the table and one figure per env; returns the report."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    common = run_overrides(steps, max(1, steps // 10), episodes)
    jobs = [
        Job(str(out), task, "prdc", seed, (*data_overrides(task, data), *common, f"loss.beta={beta}", *overrides),
            label=_label(beta))
        for task in tasks for beta in betas for seed in range(seeds)
    ]
    _, minutes = timed_run(jobs, workers)
    runs = [r for r in collect_runs([out], finished_only=True) if r.task in tasks]
    for run in runs:
        run.algorithm = run.label
    summary = summarize(runs)
    lines = ["| task | " + " | ".join(f"beta {b:g}" for b in betas) + " |",
             "| --- | " + " | ".join("---:" for _ in betas) + " |"]
    for task in tasks:
        cells = []
        for beta in betas:
            cells.append(score_cell(summary.get((task, _label(beta)))))
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
        plot_curves([r for r in runs if r.task == task], out / f"beta_{task.split('-')[0]}.png", by="label",
                    order=[_label(beta) for beta in betas])
    report = (
        "\n".join(lines)
        + f"\n\nEach cell: mean ± std over {count(seeds, 'seed')} of the mean normalised score of the last 10 "
        f"evaluations ({steps} gradient steps; the paper: 1M steps, 5 seeds). {data_note(data)} "
        f"Wall time {minutes:.1f} min on {count(workers, 'worker')}.\n"
    )
    (out / "table.md").write_text(report)
    return report
