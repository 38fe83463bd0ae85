r"""The dataset and trainer factories every algorithm shares."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.data import ReplayBuffer
from torchrl.envs import EnvBase
from torchrl.record.loggers import Logger

from prdc_torchrl.data import load_dataset
from prdc_torchrl.trainers import Evaluator, OfflineTrainer

__all__ = ["action_box", "make_dataset", "make_trainer", "rescale_returns"]


def action_box(action_spec) -> dict:
    """The TD3 family's keyword for the action box: the evaluation env's ``action_spec``,
    or, for a caller without an env, the box :math:`[-1, 1]` of every task here."""
    return {"bounds": (-1.0, 1.0)} if action_spec is None else {"action_spec": action_spec}


def rescale_returns(data: TensorDict, return_range: float) -> None:
    r"""Scales the rewards in place so that the episodes' returns span ``return_range``.

    .. math:: r \leftarrow r \cdot \frac{\text{return\_range}}{\max_e R_e - \min_e R_e}

    over the dataset's episodes :math:`e` (IQL's MuJoCo reward scaling,
    ikostrikov/implicit_q_learning ``train_offline.py``, with ``return_range=1000``).
    """
    reward = data.get(("next", "reward"))
    episode = data.get("episode")
    returns = torch.zeros(int(episode.max()) + 1, dtype=torch.float64)
    returns.index_add_(0, episode, reward.reshape(-1).to(torch.float64))
    spread = float(returns.max() - returns.min())
    if spread <= 0:
        raise ValueError(
            "dataset.return_range needs episodes of different returns; every episode "
            f"returns {float(returns[0])}."
        )
    data.set(("next", "reward"), (reward * (return_range / spread)).to(reward.dtype))


def make_dataset(
    *,
    source: str,
    path: str | None = None,
    root: str | None = None,
    download: bool = True,
    reward_scale: float = 1.0,
    reward_shift: float = 0.0,
    return_range: float | None = None,
    seed: int = 0,
) -> TensorDict:
    r"""Loads the dataset and transforms its rewards.

    With ``return_range``, the rewards are first rescaled by :func:`rescale_returns`;
    then :math:`\tilde r = \text{scale} \cdot r + \text{shift}` (the PRDC paper's
    linear reward transformation, appendix "Implementation Details").

    Args:
        source: ``d4rl:<id>``, ``minari:<id>``, ``hdf5:<path>`` or ``lineworld:<name>``
            (see :func:`prdc_torchrl.data.load_dataset`).
        path: a local D4RL-format HDF5 file; when set it replaces ``source``.
        root, download, seed: see :func:`~prdc_torchrl.data.load_dataset`.
        reward_scale, reward_shift: the linear transformation; ``1`` and ``0`` leave
            the rewards as they are.
        return_range: the span of the episodes' returns after rescaling; ``None``
            does not rescale.
    """
    data = load_dataset(
        f"hdf5:{path}" if path is not None else source, root=root, download=download, seed=seed
    )
    if return_range is not None:
        rescale_returns(data, return_range)
    reward = data.get(("next", "reward"))
    data.set(("next", "reward"), reward * reward_scale + reward_shift)
    return data


def make_trainer(
    loss_module,
    replay_buffer: ReplayBuffer,
    optimization_stepper,
    *,
    policy: TensorDictModuleBase,
    probes: list,
    eval_env: EnvBase,
    normalized_score: Callable[[float], float],
    goal_reward: float | None,
    logger: Logger | None,
    run_dir: str | Path | None,
    seed: int,
    total_steps: int,
    batch_size: int,
    steps_per_batch: int,
    log_interval: int,
    eval_interval: int,
    eval_episodes: int,
    eval_max_steps: int,
    checkpoint_interval: int,
    progress_bar: bool,
    clip_norm: float | None,
) -> OfflineTrainer:
    """The :class:`~prdc_torchrl.trainers.OfflineTrainer` with its periodic evaluation."""
    run_dir = None if run_dir is None else Path(run_dir)
    evaluator = Evaluator(
        policy, eval_env, normalized_score, goal_reward=goal_reward,
        interval=eval_interval, episodes=eval_episodes, max_steps=eval_max_steps,
        history_path=None if run_dir is None else run_dir / "evaluations.csv",
        print_results=progress_bar,
        probes=probes,
    )
    return OfflineTrainer(
        loss_module=loss_module,
        replay_buffer=replay_buffer,
        optimization_stepper=optimization_stepper,
        total_steps=total_steps,
        batch_size=batch_size,
        steps_per_batch=steps_per_batch,
        logger=logger,
        log_interval=log_interval,
        checkpoint_path=None if run_dir is None else run_dir / "checkpoint",
        checkpoint_interval=checkpoint_interval,
        progress_bar=progress_bar,
        seed=seed,
        clip_norm=clip_norm,
        evaluator=evaluator,
    )
