r"""``prdc-train``: offline PRDC from the Hydra command line.

Examples::

    prdc-train task=hopper-medium-v2 seed=3 loss.beta=5
    prdc-train -m task=glob(*-medium-v2) seed=0,1,2,3,4
    prdc-train task=lineworld-superhard trainer.total_steps=10000 logger=wandb

The run directory is ``runs/<task>/<algorithm>/seed_<seed>`` (``hydra.run.dir``);
``resume=true`` continues the checkpoint found there.
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from prdc_torchrl.configs import register_configs
from prdc_torchrl.data import check_dims
from prdc_torchrl.neighbors import dataset_normalizer
from prdc_torchrl.pipeline import make_replay_buffer
from prdc_torchrl.tasks import (
    TASKS,
    close_task_names,
    goal_reward,
    make_eval_env,
    normalized_score,
)

__all__ = ["build_trainer", "compose_config", "main", "train"]

CONFIG_DIR = str(Path(__file__).resolve().parent.parent / "conf")

register_configs()


def compose_config(overrides: list[str]) -> DictConfig:
    """``prdc-train``'s config with ``overrides``, composed outside a Hydra run."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(version_base="1.3", config_dir=CONFIG_DIR):
        return compose("config", overrides=overrides)


def _check_run_dir(run_dir: Path, resume: bool) -> Path | None:
    """The checkpoint to resume from, after checking the directory is usable."""
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=run_dir).close()
    except OSError as err:
        raise PermissionError(
            f"The run directory {run_dir} is not writable ({err.strerror}); "
            "choose another one with hydra.run.dir=..."
        ) from err
    checkpoint = run_dir / "checkpoint"
    if checkpoint.exists() and not resume:
        raise FileExistsError(
            f"{run_dir} already holds a checkpoint. Pass resume=true to continue that run, "
            "or choose another directory with hydra.run.dir=..."
        )
    if resume and not checkpoint.exists():
        raise FileNotFoundError(f"resume=true but there is no checkpoint in {run_dir}.")
    return checkpoint if resume else None


def build_trainer(cfg: DictConfig, run_dir: str | Path, algorithm: str):
    """Builds data, networks, loss, stepper, logger and trainer from a composed config.

    Args:
        cfg: the composed config (``prdc-train``'s, or ``hydra.compose``'s).
        run_dir: an existing directory for the checkpoint, logs and summary.
        algorithm: the name of the ``algorithm`` group option, for names and summaries.

    Returns:
        the :class:`~prdc_torchrl.trainer.PRDCTrainer`, restored from the run
        directory's checkpoint when ``cfg.resume``.
    """
    torch.set_num_threads(cfg.threads)
    # Seeded before the networks are initialised; the trainer re-seeds for sampling.
    torch.manual_seed(cfg.seed)
    run_dir = Path(run_dir)
    resume_from = _check_run_dir(run_dir, cfg.resume)

    # Data: the dataset, its state normaliser, and the buffer the trainer samples.
    data = instantiate(cfg.dataset)(seed=cfg.seed)
    normalizer = dataset_normalizer(data["observation"])
    replay_buffer = make_replay_buffer(data)

    # The evaluation env must match the data before anything trains.
    eval_env = make_eval_env(cfg.task.name, seed=cfg.seed)
    obs_dim, act_dim = data["observation"].shape[-1], data["action"].shape[-1]
    check_dims(
        data,
        eval_env.observation_spec["observation"].shape[-1],
        eval_env.action_spec.shape[-1],
        cfg.dataset.source,
    )

    # Networks, loss (with the neighbour index), optimisation stepper, trainer.
    networks = instantiate(cfg.network)(obs_dim, act_dim, normalizer)
    loss = instantiate(cfg.loss)(networks, replay_buffer, normalizer)
    stepper = instantiate(cfg.optim)(loss)
    logger = instantiate(cfg.logger)(
        run_dir=run_dir,
        exp_name=f"{cfg.task.name}_{algorithm}_seed{cfg.seed}",
        hparams=OmegaConf.to_container(cfg, resolve=True),
    )
    trainer = instantiate(cfg.trainer)(
        loss, replay_buffer, stepper,
        eval_env=eval_env,
        normalized_score=lambda ret: normalized_score(cfg.task.name, ret),
        goal_reward=goal_reward(cfg.task.name),
        logger=logger, run_dir=run_dir, seed=cfg.seed,
    )
    (run_dir / "run.json").write_text(
        json.dumps({"task": cfg.task.name, "algorithm": algorithm, "seed": cfg.seed})
    )
    if resume_from is not None:
        trainer.load_from_file(resume_from)
        print(f"Resumed {run_dir} at step {trainer.collected_frames}.")
    return trainer


def train(cfg: DictConfig, run_dir: str | Path, algorithm: str) -> dict:
    """Builds the trainer (:func:`build_trainer`), trains, and writes ``summary.json``.

    Returns:
        the summary: task, algorithm, seed, steps done, final score (mean of the last
        10 evaluations) and the last evaluation.
    """
    run_dir = Path(run_dir)
    trainer = build_trainer(cfg, run_dir, algorithm)
    with trainer.stop_on_signal():
        trainer.train()

    evaluator = trainer.evaluator
    summary = {
        "task": cfg.task.name,
        "algorithm": algorithm,
        "seed": cfg.seed,
        "steps": trainer.collected_frames,
        "final_score": evaluator.final_score() if evaluator is not None else float("nan"),
        "last_evaluation": evaluator.history[-1] if evaluator and evaluator.history else None,
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    if cfg.task.name.startswith("lineworld"):
        from prdc_torchrl.envs.lineworld import plot_policy

        plot_policy(_policy_function(trainer.loss_module.actor_network), str(run_dir / "policy.png"),
                    title=f"{algorithm} on {cfg.task.name}")
        print(f"policy plot: {run_dir / 'policy.png'}")
    print(f"final score (mean of the last 10 evaluations): {summary['final_score']:.2f}")
    last = summary["last_evaluation"]
    if last is not None and goal_reward(cfg.task.name) is not None:
        reached = round(last["success_rate"] * cfg.trainer.eval_episodes)
        print(f"goal reached in {reached}/{cfg.trainer.eval_episodes} evaluation episodes")
    return summary


def _policy_function(actor):
    """``states -> actions`` with the actor's mode, for plotting."""

    def act(states: torch.Tensor) -> torch.Tensor:
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return actor(TensorDict(observation=states, batch_size=states.shape[:1]))["action"]

    return act


def _only_hydra_files(run_dir: Path) -> bool:
    return all(p.name == ".hydra" or p.suffix == ".log" for p in run_dir.iterdir())


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="config")
def _hydra_main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    fresh = _only_hydra_files(run_dir)
    try:
        train(cfg, run_dir, HydraConfig.get().runtime.choices.algorithm)
    except BaseException:
        # A run that failed before writing anything of its own leaves nothing behind.
        if fresh and _only_hydra_files(run_dir):
            shutil.rmtree(run_dir, ignore_errors=True)
        raise


def _check_task_argument(argv: list[str]) -> None:
    """Names the close task names before Hydra's long list of every option."""
    for arg in argv:
        if arg.startswith("task="):
            for name in arg.split("=", 1)[1].split(","):
                if name in TASKS or "(" in name or "*" in name:
                    continue
                close = ", ".join(close_task_names(name)) or "none"
                raise SystemExit(f"Unknown task {name!r}. Close names: {close}.")


def main() -> None:
    """Console entry point of ``prdc-train``."""
    _check_task_argument(sys.argv[1:])
    _hydra_main()


if __name__ == "__main__":
    main()
