r"""One training run from a composed config: what ``prdc-train`` runs, and every
experiment of :mod:`prdc_torchrl.experiments` runs for each of its jobs.

A run directory holds ``run.json`` (what ran on which data, written at the start),
``evaluations.csv``, the logger's output, ``checkpoint/`` and, at the end,
``summary.json`` (the final score and what it averages), in one schema whoever
started the run.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from prdc_torchrl.config import CONFIG_DIR, register_configs
from prdc_torchrl.data import check_action_bounds, check_dims, dataset_normalizer, make_replay_buffer
from prdc_torchrl.data.fingerprint import dataset_fingerprint
from prdc_torchrl.envs.tasks import make_eval_env, normalized_score, task_spec, with_reference_scores
from prdc_torchrl.errors import ConfigError
from prdc_torchrl.experiments.run_dir import check_run_dir, write_record
from prdc_torchrl.trainers import OfflineTrainer
from prdc_torchrl.trainers.checkpoints import load_checkpoint
from prdc_torchrl.trainers.evaluation import FINAL_EVALUATIONS

__all__ = [
    "FINAL_EVALUATIONS", "acting_policy", "build_trainer", "compose_config", "restore_run", "run", "run_summary",
    "train",
]


def compose_config(overrides: list[str]) -> DictConfig:
    """``prdc-train``'s config with ``overrides``, composed outside a Hydra run."""
    from hydra import compose, initialize_config_dir

    register_configs()
    with initialize_config_dir(version_base="1.3", config_dir=str(CONFIG_DIR)):
        return compose("config", overrides=overrides)


def _data_record(cfg: DictConfig, data: TensorDict) -> dict[str, Any]:
    path = cfg.dataset.path
    return {
        "source": f"hdf5:{Path(path).expanduser().resolve()}" if path is not None else cfg.dataset.source,
        "transitions": int(data.shape[0]),
        "sha256": dataset_fingerprint(data),
    }


def acting_policy(loss):
    """The policy that acts for a loss: its own ``policy()`` when it has one (BCQ and
    BEAR pick among sampled actions by Q, as their official codes act), else its actor."""
    policy = getattr(loss, "policy", None)
    return policy() if callable(policy) else loss.actor_network


def make_probes(cfg: DictConfig, loss, data, normalizer) -> list:
    """The evaluation probes ``cfg.probes`` names (:mod:`prdc_torchrl.trainers.probes`)."""
    from prdc_torchrl.trainers.probes import PROBES, DistanceProbe, ValueProbe

    probes = []
    for name in cfg.probes:
        if name == "value":
            probes.append(ValueProbe(loss, cfg.loss.gamma, reward_scale=cfg.dataset.reward_scale,
                                     reward_shift=cfg.dataset.reward_shift))
        elif name == "distance":
            probes.append(DistanceProbe(data, normalizer))
        else:
            raise ConfigError(f"unknown probe {name!r}; the probes are {', '.join(PROBES)}.")
    return probes


def build_trainer(
    cfg: DictConfig, run_dir: str | Path, algorithm: str, *, overrides: list[str] | None = None, keep_record: bool = True,
) -> OfflineTrainer:
    """Builds data, networks, loss, stepper, logger and trainer from a composed config.

    Args:
        cfg: the composed config (``prdc-train``'s, or :func:`compose_config`'s).
        run_dir: the run directory, for the checkpoint, logs and records.
        algorithm: the name of the ``algorithm`` option, for names and records.
        overrides: the command line that composed ``cfg``, kept in
            ``.hydra/overrides.yaml``.
        keep_record: write the run's settings into ``.hydra/`` (and, on a resume, the
            resume into ``run.json``); off to restore a finished run for reading.

    Returns:
        the :class:`~prdc_torchrl.trainers.OfflineTrainer`, restored from the run
        directory's checkpoint when ``cfg.resume``; ``trainer.record`` holds what
        ``run.json`` says.

    Raises:
        RunDirectoryError: the run directory cannot be used with these settings
            (:func:`~prdc_torchrl.experiments.run_dir.check_run_dir`), before anything
            is written.
    """
    start = time.perf_counter()
    torch.set_num_threads(cfg.threads)
    # Seeded before the networks are initialised; the trainer re-seeds for sampling.
    torch.manual_seed(cfg.seed)
    run_dir = Path(run_dir)
    resume_from, resumed_at = check_run_dir(run_dir, cfg)
    spec = task_spec(cfg.task)

    # Data: the dataset, its state normaliser, and the buffer the trainer samples.
    data = instantiate(cfg.dataset)(seed=cfg.seed)
    record = {
        "task": spec.name, "algorithm": algorithm, "seed": cfg.seed,
        "data": _data_record(cfg, data), "run_dir": str(run_dir),
    }
    source = record["data"]["source"]
    spec = with_reference_scores(spec, source, root=cfg.dataset.root)
    record["reference_scores"] = [spec.ref_min_score, spec.ref_max_score]
    normalizer = dataset_normalizer(data["observation"])
    replay_buffer = make_replay_buffer(data)

    # The evaluation env must match the data before anything trains.
    eval_env = make_eval_env(spec, seed=cfg.seed)
    obs_dim, act_dim = data["observation"].shape[-1], data["action"].shape[-1]
    check_dims(
        data,
        eval_env.observation_spec["observation"].shape[-1],
        eval_env.action_spec.shape[-1],
        source,
    )
    action_spec = eval_env.action_spec
    check_action_bounds(data, action_spec.space.low, action_spec.space.high, source)

    # Networks, loss, optimisation stepper, logger, trainer.
    networks = instantiate(cfg.network)(obs_dim, act_dim, normalizer)
    loss = instantiate(cfg.loss)(networks, replay_buffer, normalizer, action_spec)
    stepper = instantiate(cfg.optim)(loss)
    if cfg.compile:
        if not hasattr(stepper, "compile"):
            raise ConfigError(f"compile=true: {algorithm}'s stepper has no compiled form; the TD3 family has.")
        stepper.compile()
    previous = run_dir / "run.json"
    if keep_record:
        resumes = write_record(run_dir, cfg, step=resumed_at, overrides=overrides)
    else:
        resumes = json.loads(previous.read_text()).get("resumes", []) if previous.is_file() else []
    if resumes:
        record["resumes"] = resumes
    data_name = f"_{Path(cfg.dataset.path).stem}" if cfg.dataset.path is not None else ""
    hparams = OmegaConf.to_container(cfg, resolve=True)
    hparams["data"] = record["data"]
    logger = instantiate(cfg.logger)(
        run_dir=run_dir,
        exp_name=f"{spec.name}{data_name}_{algorithm}_seed{cfg.seed}",
        hparams=hparams,
    )
    trainer = instantiate(cfg.trainer)(
        loss, replay_buffer, stepper,
        policy=acting_policy(loss), probes=make_probes(cfg, loss, data, normalizer), eval_env=eval_env,
        normalized_score=lambda ret: normalized_score(spec, ret),
        goal_reward=spec.goal_reward, logger=logger, run_dir=run_dir, seed=cfg.seed,
    )
    if getattr(loss, "neighbors", None) is not None:
        record["index"] = _index_record(loss)
    trainer.record = record
    (run_dir / "run.json").write_text(json.dumps(record, indent=2))
    if resume_from is not None:
        load_checkpoint(trainer, resume_from)
    trainer.setup_seconds = time.perf_counter() - start
    return trainer


def restore_run(run_dir: str | Path) -> tuple[OfflineTrainer, dict[str, Any]]:
    """A run's trainer restored from its directory's last checkpoint, with logging off.

    Reads the overrides that ``prdc-train`` and ``prdc-reproduce`` both keep in
    ``.hydra/overrides.yaml``; it rewrites ``run.json`` and ``evaluations.csv`` with
    what they held at the checkpoint and writes nothing else.

    Returns:
        the trainer and the run's ``run.json`` record.

    Raises:
        FileNotFoundError: ``run_dir`` holds no overrides or no checkpoint.
    """
    run_dir = Path(run_dir)
    saved = run_dir / ".hydra" / "overrides.yaml"
    if not saved.is_file() or not (run_dir / "checkpoint").is_dir():
        raise FileNotFoundError(
            f"{run_dir} is not a run directory of prdc-train or prdc-reproduce with a "
            f"checkpoint: it has no {saved.relative_to(run_dir)} or no checkpoint/."
        )
    record = json.loads((run_dir / "run.json").read_text())
    cfg = compose_config([*OmegaConf.load(saved), "logger=none", "resume=true"])
    return build_trainer(cfg, run_dir, record["algorithm"], keep_record=False), record


def _index_record(loss) -> dict[str, Any]:
    # Where the index's state-candidate lists came from (the cache, or built); they are
    # built beside the training, so "building" until that is known.
    return {"state_candidates": loss.neighbors.cache_status}


def run_summary(trainer: OfflineTrainer) -> dict[str, Any]:
    r"""The record of a run that returned: what ran, the steps done of ``total_steps``
    (fewer when a signal stopped it), and the final score.

    ``final_score`` is the mean normalised score of the last
    :data:`FINAL_EVALUATIONS` evaluations (all of them when there are fewer), and
    ``final_evaluations`` says how many it averages and from which steps; JSON
    ``null`` where there is no evaluation.
    """
    history = trainer.evaluator.history if trainer.evaluator is not None else []
    tail = history[-FINAL_EVALUATIONS:]
    score = sum(h["normalized_score"] for h in tail) / len(tail) if tail else None
    last = tail[-1] if tail else None
    record = dict(trainer.record)
    if "index" in record:
        record["index"] = _index_record(trainer.loss_module)
    return {
        **record,
        "steps": trainer.collected_frames,
        # Fewer steps than this: the run was stopped (a signal) and resume=true continues it.
        "total_steps": trainer.total_frames,
        "final_score": score,
        "final_evaluations": {
            "count": len(tail),
            "of": len(history),
            "steps": [tail[0]["step"], tail[-1]["step"]] if tail else None,
        },
        # This process's wall seconds: building (data, index) and training.
        "timing": {"setup_s": getattr(trainer, "setup_seconds", None), **(trainer.timing or {})},
        "last_evaluation": None if last is None else {
            key: (None if isinstance(value, float) and math.isnan(value) else value)
            for key, value in last.items()
        },
    }


def policy_function(actor):
    """``states -> actions`` with the actor's deterministic action, for plotting."""

    def act(states: torch.Tensor) -> torch.Tensor:
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            return actor(TensorDict(observation=states, batch_size=states.shape[:1]))["action"]

    return act


def run(
    cfg: DictConfig, run_dir: str | Path, algorithm: str, *, report: bool = False, overrides: list[str] | None = None,
) -> OfflineTrainer:
    """Builds the trainer (:func:`build_trainer`), trains, and writes ``summary.json``.

    With ``report``, prints what a user at a terminal reads: the run's identity at
    the start, and the final score and what it averages at the end; a task whose
    env module draws policies (lineworld) also gets ``policy.png``.

    Returns:
        the trained trainer; ``trainer.summary`` is :func:`run_summary`'s record.
    """
    run_dir = Path(run_dir)
    trainer = build_trainer(cfg, run_dir, algorithm, overrides=overrides)
    record = trainer.record
    if report:
        data = record["data"]
        resumed = f", resumed at step {trainer.collected_frames}" if cfg.resume else ""
        print(
            f"prdc-train: {algorithm} on {record['task']}, seed {cfg.seed}; data "
            f"{data['source']} ({data['transitions']} transitions); {trainer.total_frames} "
            f"steps in {run_dir}{resumed}",
            flush=True,
        )
    with trainer.stop_on_signal():
        trainer.train()
    trainer.summary = run_summary(trainer)
    (run_dir / "summary.json").write_text(json.dumps(trainer.summary, indent=2, allow_nan=False))
    if report:
        _report_end(cfg, trainer, trainer.summary, run_dir, algorithm)
    return trainer


def train(
    cfg: DictConfig, run_dir: str | Path, algorithm: str, *, report: bool = False, overrides: list[str] | None = None,
) -> dict:
    """:func:`run`, returning the run's summary."""
    return run(cfg, run_dir, algorithm, report=report, overrides=overrides).summary


def _report_end(cfg, trainer, summary, run_dir: Path, algorithm: str) -> None:
    from prdc_torchrl.envs import policy_plotter

    plot = policy_plotter(task_spec(cfg.task))
    if plot is not None:
        plot(policy_function(acting_policy(trainer.loss_module)), str(run_dir / "policy.png"),
             title=f"{algorithm} on {summary['task']}")
        print(f"policy plot: {run_dir / 'policy.png'}")
    if summary["steps"] < summary["total_steps"]:
        print(
            f"stopped at step {summary['steps']} of {summary['total_steps']}; the same command "
            f"with resume=true continues the run from {run_dir / 'checkpoint'}"
        )
    final = summary["final_evaluations"]
    if summary["final_score"] is None:
        print("no evaluation ran: trainer.eval_interval is longer than the run.")
        return
    first, last = final["steps"]
    steps = f"step {last}" if first == last else f"steps {first}-{last}"
    print(
        f"final score {summary['final_score']:.2f}: mean normalised score of the last "
        f"{final['count']} of {final['of']} evaluations ({steps}; the paper averages the "
        f"last {FINAL_EVALUATIONS})"
    )
    evaluation = summary["last_evaluation"]
    if evaluation.get("success_rate") is not None:
        reached = round(evaluation["success_rate"] * cfg.trainer.eval_episodes)
        print(
            f"goal reached in {reached}/{cfg.trainer.eval_episodes} episodes of the last "
            f"evaluation (step {evaluation['step']})"
        )
