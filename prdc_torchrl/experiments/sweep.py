r"""Running an experiment's jobs: ordinary ``prdc-train`` runs, in parallel workers.

Each :class:`Job` is one run directory ``<out>/<task>/<algorithm>/seed_<seed>`` of
``prdc-train`` with the job's overrides (saved in ``.hydra/overrides.yaml``, where
``prdc-train`` keeps them, so that a tool can re-compose the config). A job whose
directory already holds a summary of all its steps with the same overrides is not
run again, and one that holds a checkpoint of fewer steps (killed, or stopped by a
signal) resumes: an interrupted experiment continues where it stopped. A directory
that holds a run with other overrides is never touched: the experiment stops before
any job runs and names each differing setting (:func:`check_jobs`).
"""

from __future__ import annotations

import multiprocessing
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from prdc_torchrl.errors import UsageError

__all__ = [
    "STEP_COST", "ExperimentError", "Job", "check_jobs", "data_note", "data_overrides", "phase_overrides", "run_job", "run_jobs",
    "run_overrides", "timed_run",
]

class ExperimentError(UsageError):
    """Jobs of an experiment failed; the message names each one and its error."""


# The options that give a method's first phase in steps (the BEAR warm start, the
# SPOT VAE's pretraining, DOGE's distance training), by the config that holds them.
_PHASES = {
    "bear": ("optim.warmup_steps", "prdc_torchrl.config.bear:BEAROptimConfig", "warmup_steps"),
    "spot": ("optim.vae_steps", "prdc_torchrl.config.spot:SPOTOptimConfig", "vae_steps"),
    "doge": ("optim.distance_steps", "prdc_torchrl.config.doge:DOGEOptimConfig", "distance_steps"),
}


#: Each method's time per gradient step relative to TD3+BC's, as ``prdc-reproduce
#: runtime`` measured them on hopper-medium (docs/runtime.md). Sweeps start their
#: jobs longest first with these; only the order matters. TD3 (not timed there) runs
#: TD3+BC's networks and update without the BC term, so it gets TD3+BC's cost.
STEP_COST = {
    "cql": 17.0, "bear": 7.1, "bcq": 4.4, "prdc": 2.3, "awac": 2.3, "doge": 1.8,
    "spot": 1.7, "iql": 1.35, "td3": 1.0, "td3bc": 1.0, "bc": 0.26,
}


def data_overrides(task: str, data: str | Path | None) -> tuple[str, ...]:
    """The overrides that train ``task`` on ``<data>/<task>.hdf5`` (a D4RL-format file,
    e.g. written by the locomotion generator), or on the task's own source without ``data``."""
    if data is None:
        return ()
    path = Path(data).expanduser().resolve() / f"{task}.hdf5"
    return (f"dataset.path={path}",)


def data_note(data: str | Path | None) -> str:
    """The report's sentence on where the data came from."""
    return f"Data: {'the d4rl: datasets of the tasks' if data is None else data}."


def run_overrides(steps: int, interval: int, episodes: int, *extra: str) -> tuple[str, ...]:
    """What an experiment's runs share: ``steps`` gradient steps, an evaluation of
    ``episodes`` episodes, a log line and a checkpoint every ``interval`` steps (a
    killed run loses at most one interval); then ``extra``."""
    return (
        f"trainer.total_steps={steps}", f"trainer.eval_interval={interval}",
        f"trainer.eval_episodes={episodes}", f"trainer.log_interval={interval}",
        f"trainer.checkpoint_interval={interval}", *extra,
    )


def phase_overrides(algorithm: str, steps: int, full_steps: int) -> tuple[str, ...]:
    """The override that gives a method's first phase the same fraction of a
    ``steps``-step run as its default takes of a ``full_steps``-step one.

    A run shorter than the paper's would otherwise spend all its steps in SPOT's VAE
    pretraining (100k), DOGE's distance training (100k) or BEAR's warm start (40k).

    Example:
        >>> phase_overrides("spot", 10_000, 1_000_000)
        ('optim.vae_steps=1000',)
        >>> phase_overrides("td3bc", 10_000, 1_000_000)
        ()
    """
    if algorithm not in _PHASES:
        return ()
    import importlib

    key, config, name = _PHASES[algorithm]
    module, cls = config.split(":")
    default = getattr(getattr(importlib.import_module(module), cls), name)
    return (f"{key}={round(default * steps / full_steps)}",)


@dataclass(frozen=True)
class Job:
    """One ``prdc-train`` run of an experiment."""

    out: str
    task: str
    algorithm: str
    seed: int
    overrides: tuple[str, ...] = ()
    #: Expected seconds, to start the longest jobs first.
    cost: float = 1.0
    #: Called in the worker with the trained trainer; its result is the job's ``extra``.
    after: Callable[[Any], Any] | None = field(default=None, compare=False)
    #: The run's variant, its directory's name: the algorithm unless an experiment
    #: runs several settings of one (``prdc-beta5``).
    label: str | None = None

    @property
    def run_dir(self) -> Path:
        return Path(self.out) / self.task / (self.label or self.algorithm) / f"seed_{self.seed}"

    @property
    def all_overrides(self) -> list[str]:
        return [
            f"task={self.task}", f"algorithm={self.algorithm}", f"seed={self.seed}",
            "trainer.progress_bar=false", *self.overrides,
        ]


# The prdc-reproduce options that set an experiment's shared overrides (run_overrides,
# data_overrides), for the message that names a changed one.
_OPTIONS = {
    "trainer.total_steps": "--steps", "trainer.eval_interval": "--interval or --steps",
    "trainer.log_interval": "--interval or --steps", "trainer.checkpoint_interval": "--interval or --steps",
    "trainer.eval_episodes": "--episodes", "dataset.path": "--data",
}


def _changed_settings(job: Job) -> str | None:
    """How the run in ``job``'s directory was made differently from ``job``, or
    ``None`` when the directory holds no run or one with the same overrides."""
    from omegaconf import OmegaConf

    saved = job.run_dir / ".hydra" / "overrides.yaml"
    if not saved.exists():
        if (job.run_dir / "checkpoint").exists():
            return f"{job.run_dir} holds a checkpoint but no {saved.relative_to(job.run_dir)}"
        return None
    old, new = (dict(item.split("=", 1) for item in items) for items in (OmegaConf.load(saved), job.all_overrides))
    changes = [f"{key}: {old.get(key, '(not set)')} -> {new.get(key, '(not set)')} "
               f"({_OPTIONS.get(key, 'an override of the command line, or the experiment')})"
               for key in [*old, *(k for k in new if k not in old)] if old.get(key) != new.get(key)]
    return f"{job.run_dir}: " + "; ".join(changes) if changes else None


def check_jobs(jobs: Sequence[Job]) -> None:
    """Stops before anything runs when a job's directory holds a run made with other settings.

    Raises:
        ExperimentError: naming each such directory and each setting that differs
            (old -> new); nothing is run, changed or deleted.
    """
    changed = [change for change in map(_changed_settings, jobs) if change is not None]
    if changed:
        lines = "\n".join(f"  {change}" for change in changed)
        raise ExperimentError(
            f"{len(changed)} of {len(jobs)} runs exist with other settings; nothing was run, "
            f"changed or deleted:\n{lines}\nGive the new settings another --out, or repeat "
            "the options that made these runs to continue them."
        )


def run_job(job: Job) -> dict:
    """Runs one job (or reuses its finished run) and returns its summary, with the
    wall time in ``"seconds"`` and ``after``'s result in ``"extra"``.

    Raises:
        ExperimentError: the job's directory holds a run with other overrides
            (:func:`check_jobs`); it is left as it is.
    """
    import json

    from omegaconf import OmegaConf

    from prdc_torchrl.experiments.job import compose_config, run

    check_jobs([job])
    overrides = job.all_overrides
    run_dir = job.run_dir
    saved = run_dir / ".hydra" / "overrides.yaml"
    summary_path = run_dir / "summary.json"
    same = saved.exists()
    summary = json.loads(summary_path.read_text()) if same and summary_path.exists() else None
    # A run stopped by a signal also writes its summary: it is resumed, not reused.
    finished = summary is not None and summary["steps"] >= compose_config(overrides).trainer.total_steps
    if finished and job.after is None:
        return {**summary, "seconds": 0.0, "reused": True}
    resume = same and (run_dir / "checkpoint").exists() and not finished
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / ".hydra").mkdir(exist_ok=True)
    OmegaConf.save(OmegaConf.create(overrides), saved)
    start = time.perf_counter()
    reused = finished
    if reused:
        from prdc_torchrl.experiments.job import restore_run

        trainer, _ = restore_run(run_dir)
        trainer.summary = summary
    else:
        cfg = compose_config([*overrides, f"resume={str(resume).lower()}"])
        trainer = run(cfg, run_dir, job.algorithm)
    result = {**trainer.summary, "seconds": time.perf_counter() - start, "reused": reused}
    if job.after is not None:
        result["extra"] = job.after(trainer)
    return result


def run_jobs(jobs: Sequence[Job], workers: int, describe: Callable[[dict], str] | None = None) -> list[dict]:
    """Runs ``jobs`` on ``workers`` spawned processes, longest first; prints a line per job.

    A job that fails is reported on its line and the others go on; the error then
    names every failed job (their run directories keep what they wrote, and a second
    call resumes them).

    Returns:
        the jobs' results (:func:`run_job`), in the order they finished.

    Raises:
        ExperimentError: when any job failed, or, before any job runs, when a job's
            directory holds a run made with other settings (:func:`check_jobs`).
    """
    from concurrent.futures import ProcessPoolExecutor, as_completed

    check_jobs(jobs)
    ordered = sorted(jobs, key=lambda job: -job.cost)
    results, failures = [], []
    # Spawned workers: each job sets its own torch threads and seeds from scratch. A
    # worker that dies fails its job here instead of leaving the pool waiting for it.
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max(1, workers), mp_context=context) as pool:
        futures = {pool.submit(run_job, job): job for job in ordered}
        for done, future in enumerate(as_completed(futures), 1):
            job = futures[future]
            where = f"[{done}/{len(ordered)}] {job.label or job.algorithm} on {job.task}, seed {job.seed}"
            try:
                result = future.result()
            except Exception as error:  # noqa: BLE001 - reported, then raised below
                failures.append((job, error))
                # The worker's traceback travels as the error's cause.
                job.run_dir.mkdir(parents=True, exist_ok=True)
                (job.run_dir / "error.log").write_text("".join(traceback.format_exception(error)))
                print(f"{where}: FAILED: {type(error).__name__}: {error} "
                      f"(traceback in {job.run_dir / 'error.log'})", flush=True)
                continue
            results.append(result)
            # An earlier attempt's traceback would say this job failed.
            (job.run_dir / "error.log").unlink(missing_ok=True)
            what = describe(result) if describe is not None else _describe(result)
            reused = " (reused)" if result["reused"] else f" ({result['seconds']:.0f} s)"
            print(f"{where}: {what}{reused}", flush=True)
    if failures:
        lines = "\n".join(f"  {job.run_dir}: {type(error).__name__}: {error}" for job, error in failures)
        raise ExperimentError(
            f"{len(failures)} of {len(ordered)} jobs failed (the others finished; the same "
            f"command again reruns only these):\n{lines}"
        )
    return results


def timed_run(jobs: Sequence[Job], workers: int, describe: Callable[[dict], str] | None = None):
    """:func:`run_jobs`, and the minutes it took."""
    start = time.perf_counter()
    results = run_jobs(jobs, workers, describe)
    return results, (time.perf_counter() - start) / 60


def _describe(result: dict) -> str:
    score = result["final_score"]
    return "no evaluation" if score is None else f"final score {score:.1f}"
