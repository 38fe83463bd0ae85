r"""``prdc-reproduce lineworld``: the paper's generalisation experiment (Section 5.2).

Protocol (the paper's): BEAR, TD3+BC and PRDC train for 10k steps on each of the
four lineworld datasets over 5 seeds; each learned policy is evaluated for 10
episodes at the end; a method accomplishes a dataset only if all 5 x 10 episodes
reach the goal. The other methods of the paper's D4RL table run through the same
protocol; the paper did not run them on lineworld. Every job is an ordinary ``prdc-train`` run (same configs, data,
trainer, evaluation) in ``<out>/<task>/<algorithm>/seed_<seed>``, so
``prdc-results <out>`` reads them too.

Writes ``<out>/table.md`` (the paper's table with the paper's entries beside ours),
``<out>/policies.png`` (action against state of every learned policy),
``<out>/datasets.png`` (dataset compositions) and ``<out>/curves.png``.
"""

from __future__ import annotations

from pathlib import Path

import torch

from prdc_torchrl.experiments.sweep import STEP_COST, Job, timed_run

__all__ = ["ALGORITHMS", "DATASETS", "LINEWORLD_OVERRIDES", "PAPER_TABLE", "make_jobs", "reproduce_lineworld"]

DATASETS = ("easy", "medium", "hard", "superhard")
ALGORITHMS = ("bc", "bcq", "bear", "awac", "cql", "iql", "td3bc", "doge", "spot", "prdc")
_LABELS = {
    "bc": "BC", "bcq": "BCQ", "bear": "BEAR", "awac": "AWAC", "cql": "CQL", "iql": "IQL",
    "td3bc": "TD3+BC", "doge": "DOGE", "spot": "SPOT", "prdc": "PRDC",
}
# Table "Accomplishments of BEAR, TD3+BC, and PRDC" of the paper.
PAPER_TABLE = {
    "easy": {"bear": True, "td3bc": True, "prdc": True},
    "medium": {"bear": False, "td3bc": True, "prdc": True},
    "hard": {"bear": False, "td3bc": False, "prdc": True},
    "superhard": {"bear": False, "td3bc": False, "prdc": True},
}
_STATE_GRID = torch.linspace(0.0, 101.0, 203).unsqueeze(-1)
# One setting per algorithm for all four datasets (the paper gives none for lineworld):
# - 64-wide networks everywhere, VAEs and distance functions included, as deep as each
#   method's own: the state is 1-D, and the D4RL sizes would take hours here
#   (benchmarks/README.md, lineworld_steps.py).
# - Phases measured in steps last the same fraction of the 10k-step run as of the
#   official 1M: BEAR's MMD-only warm-up, SPOT's VAE pretraining and DOGE's distance
#   training 10% (the official 100k of 1M).
_WIDE = "network.hidden=[64,64]"
LINEWORLD_OVERRIDES = {
    "bc": [_WIDE],
    "bcq": [_WIDE, "network.vae_hidden=[64,64]"],
    "bear": [_WIDE, "network.vae_hidden=[64,64]", "optim.warmup_steps=1000"],
    "awac": ["network.hidden=[64,64,64]"],
    "cql": ["network.hidden=[64,64,64]"],
    "iql": [_WIDE],
    "td3bc": [_WIDE],
    "doge": [_WIDE, "network.distance_hidden=[64,64,64]", "optim.distance_steps=1000"],
    "spot": [_WIDE, "network.vae_hidden=[64,64]", "optim.vae_steps=1000"],
    "prdc": [_WIDE],
}


def policy_actions(trainer) -> list[float]:
    """The trained policy's action at each state of :data:`_STATE_GRID`, for the plot."""
    from prdc_torchrl.experiments.job import acting_policy, policy_function

    return policy_function(acting_policy(trainer.loss_module))(_STATE_GRID).squeeze(-1).tolist()


def make_jobs(out, seeds, steps, episodes, datasets, algorithms, overrides) -> list[Job]:
    """The protocol's jobs: every (dataset, algorithm, seed), evaluated once at the end."""
    # The runs' overrides name their runs: a change would make a second call rerun
    # every finished job instead of reusing it.
    common = (
        f"trainer.total_steps={steps}", f"trainer.eval_interval={steps}",
        f"trainer.eval_episodes={episodes}", "trainer.eval_max_steps=105",
        f"trainer.checkpoint_interval={steps}", "logger=none",
    )
    return [
        Job(
            str(out), f"lineworld-{d}", a, s,
            (*common, *LINEWORLD_OVERRIDES[a], *overrides), cost=STEP_COST.get(a, 1.0),
            after=policy_actions,
        )
        for d in datasets for a in algorithms for s in range(seeds)
    ]


def _goal_line(result: dict) -> str:
    evaluation = result["last_evaluation"]
    if evaluation is None:
        return "no evaluation"
    return f"goal in {evaluation['success_rate']:.0%} of the last evaluation's episodes"


def _table(results: list[dict], seeds: int, episodes: int) -> str:
    """Rows: methods; columns: datasets; cells: reached/total episodes, ✓ only when
    every episode of every seed reached the goal, and the paper's entry where it has one."""
    lines = [
        "| method | " + " | ".join(f"lineworld-{d}" for d in DATASETS) + " |",
        "| --- | " + " | ".join(":---:" for _ in DATASETS) + " |",
    ]
    for algorithm in ALGORITHMS:
        cells = []
        for dataset in DATASETS:
            runs = [r for r in results if r["dataset"] == dataset and r["algorithm"] == algorithm]
            paper = PAPER_TABLE[dataset].get(algorithm)
            paper = "" if paper is None else f" (paper {'✓' if paper else '×'})"
            if not runs:
                cells.append(f"-{paper}")
                continue
            reached = round(sum(r["success_rate"] for r in runs) * episodes)
            total = len(runs) * episodes
            mark = "✓" if reached == total and len(runs) == seeds else "×"
            cells.append(f"{mark} {reached}/{total}{paper}")
        if any(cell[0] != "-" for cell in cells) or any(PAPER_TABLE[d].get(algorithm) is not None for d in DATASETS):
            lines.append(f"| {_LABELS[algorithm]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _job_times(results: list[dict]) -> str:
    means = ", ".join(
        f"{_LABELS[a]} {sum(times) / len(times):.0f} s"
        for a in ALGORITHMS
        if (times := [r["seconds"] for r in results if r["algorithm"] == a])
    )
    total = sum(r["seconds"] for r in results)
    return f"mean time per job: {means}; all jobs together {total / 60:.1f} min"


def _plot_policies(results: list[dict], path: Path) -> None:
    from matplotlib.figure import Figure

    algorithms = [a for a in ALGORITHMS if any(r["algorithm"] == a for r in results)]
    figure = Figure(figsize=(3.2 * len(algorithms), 2.4 * len(DATASETS)), layout="constrained")
    axes = figure.subplots(len(DATASETS), len(algorithms), squeeze=False, sharex=True, sharey=True)
    states = _STATE_GRID.squeeze(-1).tolist()
    for row, dataset in enumerate(DATASETS):
        for col, algorithm in enumerate(algorithms):
            axis = axes[row][col]
            ran = [r for r in results if r["dataset"] == dataset and r["algorithm"] == algorithm]
            for r in ran:
                axis.plot(states, r["actions"], lw=1, label=f"seed {r['seed']}")
            if not ran:
                axis.text(0.5, 0.5, "not run", transform=axis.transAxes, ha="center", va="center", color="grey")
            axis.axhline(0.0, color="grey", lw=0.5)
            axis.set_ylim(-1.1, 1.1)
            axis.set_title(f"{_LABELS[algorithm]} on lineworld-{dataset}", fontsize=9)
            if row == len(DATASETS) - 1:
                axis.set_xlabel("state")
            if col == 0:
                axis.set_ylabel("action")
    figure.savefig(path, dpi=90)


def reproduce_lineworld(
    out: str | Path,
    *,
    seeds: int = 5,
    steps: int = 10_000,
    episodes: int = 10,
    workers: int = 2,
    datasets: tuple[str, ...] = DATASETS,
    algorithms: tuple[str, ...] = ALGORITHMS,
    overrides: tuple[str, ...] = (),
) -> str:
    """Runs the protocol, writes the table and plots into ``out`` and returns the table."""
    from prdc_torchrl.envs.lineworld import plot_lineworld_datasets
    from prdc_torchrl.experiments.results import collect_runs, count, format_table, plot_curves, summarize

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = make_jobs(out, seeds, steps, episodes, datasets, algorithms, overrides)
    results, minutes = timed_run(jobs, workers, describe=_goal_line)
    for result in results:
        result["dataset"] = result["task"].removeprefix("lineworld-")
        result["success_rate"] = result["last_evaluation"]["success_rate"]
        result["actions"] = result["extra"]
    table = _table(results, seeds, episodes)
    runs = collect_runs([out], finished_only=True)
    report = (
        f"{table}\n\nEach cell: reached/total evaluation episodes over {count(seeds, 'seed')} "
        f"({steps} steps each); ✓ only if every episode reached the goal.\n"
        f"Normalised score (return / 100 * 100), mean ± std over seeds:\n\n"
        f"{format_table(summarize(runs))}\n\nwall time: {minutes:.1f} min, {count(workers, 'worker')}; "
        f"{_job_times(results)}\n"
    )
    (out / "table.md").write_text(report)
    _plot_policies(results, out / "policies.png")
    plot_lineworld_datasets(str(out / "datasets.png"))
    plot_curves(runs, out / "curves.png")
    return report
