r"""``prdc-reproduce locomotion``: the paper's D4RL table (Table 1), in small.

Every method of ``algorithm=`` on hopper, halfcheetah and walker2d x medium and
medium-expert, each an ordinary ``prdc-train`` run with its own settings (its
``conf/tuned/<algorithm>/`` values included), evaluated every ``steps / 10`` steps.
The score of a run is the mean normalised score of its last 10 evaluations, as the
paper reports; the table gives mean ± std over seeds, beside the paper's score
(its Table 1: 1M steps, 5 seeds, the full D4RL datasets) and a uniformly random
policy's. A method's first phase (BEAR's warm start, SPOT's VAE, DOGE's distance
function) takes the same fraction of the run as of the paper's 1M steps
(:func:`~prdc_torchrl.experiments.sweep.phase_overrides`).

Data: ``--data DIR`` trains on ``DIR/<task>.hdf5`` (D4RL-format files, e.g. written by
the locomotion generator); without it each task's ``d4rl:`` dataset is downloaded.

Writes ``<out>/table.md`` and ``<out>/curves.png`` (learning curves, one panel per task).
"""

from __future__ import annotations

from pathlib import Path

from prdc_torchrl.experiments.results import collect_runs, count, plot_curves, score_cell, summarize
from prdc_torchrl.experiments.sweep import (
    STEP_COST, Job, data_note, data_overrides, phase_overrides, run_overrides, timed_run,
)

__all__ = ["ALGORITHMS", "PAPER", "TASKS", "reproduce_locomotion"]

TASKS = tuple(f"{env}-{data}-v2" for env in ("hopper", "halfcheetah", "walker2d") for data in ("medium", "medium-expert"))
ALGORITHMS = ("bc", "bcq", "bear", "awac", "cql", "iql", "td3bc", "doge", "spot", "prdc")
_LABELS = {
    "bc": "BC", "bcq": "BCQ", "bear": "BEAR", "awac": "AWAC", "cql": "CQL", "iql": "IQL",
    "td3bc": "TD3+BC", "doge": "DOGE", "spot": "SPOT", "prdc": "PRDC",
}
#: The PRDC paper's Table 1 (normalised scores; final 10 evaluations, 5 seeds, 1M steps).
PAPER = {
    "halfcheetah-medium-v2": dict(bc=42.6, bcq=47.0, bear=41.0, awac=43.5, cql=44.0, iql=47.4, td3bc=48.3, doge=45.3, spot=58.4, prdc=63.5),
    "hopper-medium-v2": dict(bc=52.9, bcq=56.7, bear=51.9, awac=57.0, cql=58.5, iql=66.2, td3bc=59.3, doge=98.6, spot=86.0, prdc=100.3),
    "walker2d-medium-v2": dict(bc=75.3, bcq=72.6, bear=80.9, awac=72.4, cql=72.5, iql=78.3, td3bc=83.7, doge=86.8, spot=86.4, prdc=85.2),
    "halfcheetah-medium-expert-v2": dict(bc=55.2, bcq=89.1, bear=38.9, awac=42.8, cql=91.6, iql=86.7, td3bc=90.7, doge=78.7, spot=86.9, prdc=94.5),
    "hopper-medium-expert-v2": dict(bc=52.5, bcq=81.8, bear=17.7, awac=55.8, cql=105.4, iql=91.5, td3bc=98.0, doge=102.7, spot=99.3, prdc=109.2),
    "walker2d-medium-expert-v2": dict(bc=107.5, bcq=109.5, bear=95.4, awac=74.5, cql=108.8, iql=109.6, td3bc=110.1, doge=110.4, spot=112.0, prdc=111.2),
}


def make_jobs(out, *, data, tasks, algorithms, seeds, steps, episodes, interval, overrides) -> list[Job]:
    """One ``prdc-train`` run per (task, algorithm, seed), evaluated every ``interval``
    steps (``None``: ``steps / 10``, 10 evaluations)."""
    common = run_overrides(steps, interval or max(1, steps // 10), episodes)
    from prdc_torchrl.envs.tasks import TASKS

    return [
        Job(str(out), task, algorithm, seed,
            (*data_overrides(task, data), *common,
             *phase_overrides(algorithm, steps, TASKS[task].total_steps), *overrides),
            cost=STEP_COST.get(algorithm, 1.0))
        for task in tasks for algorithm in algorithms for seed in range(seeds)
    ]


def random_policy_score(task: str, *, episodes: int = 10, seed: int = 0) -> float:
    """The mean normalised score of uniformly random actions in the task's env."""
    from prdc_torchrl.envs.tasks import make_eval_env, normalized_score

    env = make_eval_env(task, seed=seed)
    returns = [float(env.rollout(1000, break_when_any_done=True)["next", "reward"].sum())
               for _ in range(episodes)]
    return float(normalized_score(task, sum(returns) / episodes))


def table(runs, algorithms, tasks, random_scores) -> str:
    """``ours mean ± std / paper`` per task and method, after a uniform-random policy's score."""
    summary = summarize(runs)
    head = "| task | random | " + " | ".join(_LABELS.get(a, a) for a in algorithms) + " |"
    lines = [head, "| --- | ---: | " + " | ".join("---:" for _ in algorithms) + " |"]
    for task in tasks:
        cells = [f"{random_scores[task]:.1f}"]
        for algorithm in algorithms:
            ours = score_cell(summary.get((task, algorithm)))
            paper = PAPER.get(task, {}).get(algorithm)
            cells.append(ours if paper is None else f"{ours} / {paper:.1f}")
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def reproduce_locomotion(
    out: str | Path,
    *,
    data: str | Path | None = None,
    tasks: tuple[str, ...] = TASKS,
    algorithms: tuple[str, ...] = ALGORITHMS,
    seeds: int = 2,
    steps: int = 5000,
    episodes: int = 5,
    interval: int | None = None,
    workers: int = 2,
    overrides: tuple[str, ...] = (),
) -> str:
    """Runs the jobs, writes the table and the learning curves into ``out``; returns the report."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = make_jobs(out, data=data, tasks=tasks, algorithms=algorithms, seeds=seeds, steps=steps,
                     episodes=episodes, interval=interval, overrides=overrides)
    results, minutes = timed_run(jobs, workers)
    # The table holds every run in `out` of these tasks: an earlier call's methods too
    # (`--algorithms bc` after `--algorithms prdc td3bc`, say).
    runs = [r for r in collect_runs([out], finished_only=True) if r.task in tasks]
    shown = [a for a in ALGORITHMS if a in algorithms or any(r.algorithm == a for r in runs)]
    shown += [a for a in algorithms if a not in shown]
    transitions = sorted({r["data"]["transitions"] for r in results})
    seeds_of = summarize(runs)
    per_method = ", ".join(
        f"{_LABELS.get(a, a)} {count(max(seeds_of[(t, a)]['seeds'] for t in tasks if (t, a) in seeds_of), 'seed')}"
        for a in shown if any((t, a) in seeds_of for t in tasks))
    run_steps = sorted({r.steps[-1] for r in runs if r.steps})
    random_scores = {task: random_policy_score(task) for task in tasks}
    report = (
        f"{table(runs, shown, tasks, random_scores)}\n\n"
        "random: uniformly random actions, 10 episodes. "
        f"Each other cell: ours, mean ± std over the seeds ({per_method}) of the mean normalised score of "
        f"the last 10 evaluations ({'/'.join(map(str, run_steps))} gradient steps, {count(episodes, 'episode')} "
        f"per evaluation, datasets of {', '.join(map(str, transitions))} transitions) / the paper's Table 1 "
        "(1M steps, 5 seeds, the D4RL datasets).\n"
        f"{data_note(data)} Wall time {minutes:.1f} min on {count(workers, 'worker')}.\n"
    )
    (out / "table.md").write_text(report)
    plot_curves(runs, out / "curves.png")
    return report
