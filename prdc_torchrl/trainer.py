r"""Offline training on TorchRL's :class:`~torchrl.trainers.Trainer`.

The trainer's "collector" yields empty batches whose size is a number of gradient
steps, so that TorchRL's frame counter, progress bar, logging intervals and
checkpoint intervals all count optimisation steps; each step samples the dataset's
replay buffer in the ``process_optim_batch`` hook.
"""

from __future__ import annotations

import time
from collections import defaultdict
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torch import optim
from torchrl.checkpoint import Checkpoint
from torchrl.data import ReplayBuffer
from torchrl.objectives.utils import TargetNetUpdater
from torchrl.record.loggers import Logger
from torchrl.trainers import OptimizationStepper, Trainer, TrainerHookBase

__all__ = ["clip_gradients", "MetricsStepper", "PRDCOptimizationStepper", "OfflineStepSource", "PRDCTrainer"]


def clip_gradients(optimizer: optim.Optimizer, trainer: Trainer) -> None:
    """Clips the gradients of ``optimizer``'s parameters as the trainer is configured.

    ``trainer.clip_norm=None`` (the default, as in the paper) clips nothing;
    ``clip_grad_norm`` chooses between clipping the total norm and each value.
    """
    if trainer.clip_norm is None:
        return
    parameters = [p for group in optimizer.param_groups for p in group["params"]]
    if trainer.clip_grad_norm:
        torch.nn.utils.clip_grad_norm_(parameters, trainer.clip_norm)
    else:
        torch.nn.utils.clip_grad_value_(parameters, trainer.clip_norm)


class MetricsStepper(OptimizationStepper):
    """An optimisation stepper that averages its own metrics between two logs.

    Subclasses call :meth:`_accumulate` in :meth:`step`; :class:`PRDCTrainer` logs
    :meth:`pop_metrics` under ``train/`` after each batch of steps. Metrics of updates
    that do not run every step (delayed actor updates) thus average over the steps
    they ran. The values stay where they were computed until :meth:`pop_metrics`, so
    a CUDA run does not wait for the device at every step.
    """

    def __init__(self) -> None:
        self._values: dict[str, list[torch.Tensor]] = defaultdict(list)

    def _accumulate(self, metrics: dict[str, torch.Tensor]) -> None:
        for key, value in metrics.items():
            self._values[key].append(value.detach())

    def pop_metrics(self) -> dict[str, torch.Tensor]:
        """Mean over the steps since the last call of each metric's batch mean, then resets them."""
        means = {}
        for key, values in self._values.items():
            if all(value.shape == values[0].shape for value in values):
                # Equal sizes: the mean of the batch means is the mean of everything.
                means[key] = torch.stack(values).float().mean().cpu()
            else:
                means[key] = torch.stack([value.float().mean() for value in values]).mean().cpu()
        self._values.clear()
        return means


class PRDCOptimizationStepper(MetricsStepper):
    r"""The official TD3 / TD3+BC / PRDC update order, as a TorchRL optimisation stepper.

    Each call: one critic step on ``qvalue_loss``; every ``policy_freq``-th call also
    one actor step on ``actor_loss`` followed by one soft target update. TorchRL's
    :class:`~torchrl.trainers.algorithms.td3.TD3OptimizationStepper` calls a
    ``value_loss`` method that :class:`~torchrl.objectives.TD3BCLoss` does not have,
    and leaves target updates to a hook that runs after every critic step.

    With ``overlap_search`` and a loss that searches neighbours (``PRDCLoss`` with
    ``neighbors``), the search for :math:`(s, \pi(s))` starts on a worker thread
    before the critic step and is collected for the actor step. The critic step
    does not touch the actor's parameters, so the result is exactly the one a
    search after the critic step would return. scipy's cKDTree and torch release
    the GIL, so the two overlap.

    Critic metrics average over every step, actor metrics over actor steps
    (:meth:`MetricsStepper.pop_metrics`).

    Args:
        optimizer_actor (optim.Optimizer): the actor's optimiser.
        optimizer_critic (optim.Optimizer): the critics' optimiser.
        target_net_updater (TargetNetUpdater): usually
            :class:`~torchrl.objectives.SoftUpdate` with ``tau=0.005``.

    Keyword Args:
        policy_freq (int): critic steps per actor step. Defaults to ``2``.
        overlap_search (bool): run the neighbour search during the critic step.
            Defaults to ``False``: on 2 busy cores it measured no gain (see
            ``benchmarks/``); it pays only with a free core.
    """

    def __init__(
        self,
        optimizer_actor: optim.Optimizer,
        optimizer_critic: optim.Optimizer,
        target_net_updater: TargetNetUpdater,
        *,
        policy_freq: int = 2,
        overlap_search: bool = False,
    ) -> None:
        if policy_freq < 1:
            raise ValueError(f"policy_freq must be >= 1, got {policy_freq}.")
        super().__init__()
        self.optimizer_actor = optimizer_actor
        self.optimizer_critic = optimizer_critic
        self.target_net_updater = target_net_updater
        self.policy_freq = int(policy_freq)
        self.overlap_search = overlap_search
        self.update_counter = 0
        self._pool: ThreadPoolExecutor | None = None

    def state_dict(self) -> dict[str, Any]:
        return {
            "update_counter": self.update_counter,
            "optimizer_actor": self.optimizer_actor.state_dict(),
            "optimizer_critic": self.optimizer_critic.state_dict(),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.update_counter = int(state_dict["update_counter"])
        self.optimizer_actor.load_state_dict(state_dict["optimizer_actor"])
        self.optimizer_critic.load_state_dict(state_dict["optimizer_critic"])

    def _start_search(self, loss, batch: TensorDictBase):
        neighbors = getattr(loss, "neighbors", None)
        if neighbors is None or batch.get(loss.tensor_keys.nn_action, None) is not None:
            return None
        observation = batch.get(loss.tensor_keys.observation)
        # pi(s) is computed here, not on the worker: the loss swaps parameters into
        # its shared actor module, and the critic loss does so too (target actor).
        policy_action = loss.policy_action(batch)
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="prdc-search")
        index = batch.get(loss.tensor_keys.index, None)
        return self._pool.submit(neighbors.query, observation, policy_action, index)

    def step(self, trainer: Trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        loss = trainer.loss_module
        self.update_counter += 1
        do_actor = self.update_counter % self.policy_freq == 0
        search = self._start_search(loss, sub_batch) if do_actor and self.overlap_search else None

        critic_loss, critic_meta = loss.qvalue_loss(sub_batch)
        critic_loss.backward()
        clip_gradients(self.optimizer_critic, trainer)
        self.optimizer_critic.step()
        self.optimizer_critic.zero_grad(set_to_none=True)
        self._accumulate({"loss_qvalue": critic_loss, "q_pred": critic_meta["pred_value"]})

        if do_actor:
            actor_batch = sub_batch
            if search is not None:
                found = search.result()
                keys = loss.neighbors.tensor_keys
                actor_batch = sub_batch.clone(False)
                actor_batch.set(loss.tensor_keys.nn_action, found.get(keys.action))
                actor_batch.set(loss.tensor_keys.nn_distance, found.get(keys.distance))
            actor_loss, actor_meta = loss.actor_loss(actor_batch)
            actor_loss.backward()
            clip_gradients(self.optimizer_actor, trainer)
            self.optimizer_actor.step()
            self.optimizer_actor.zero_grad(set_to_none=True)
            self.target_net_updater.step()
            self._accumulate({"loss_actor": actor_loss, **actor_meta})
        return TensorDict({"loss_qvalue": critic_loss.detach()}, batch_size=[])

    def shutdown(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None


class OfflineStepSource:
    """Stands in for a collector: yields empty batches sized in optimisation steps.

    Args:
        trainer (Trainer): the trainer it feeds, read for the steps done so far.
        steps_per_batch (int): optimisation steps between two trainer "collections",
            i.e. between progress-bar updates and post-step hooks.
    """

    init_random_frames = 0

    def __init__(self, trainer: Trainer, steps_per_batch: int) -> None:
        self.trainer = trainer
        self.steps_per_batch = steps_per_batch

    def __iter__(self):
        while self.trainer.collected_frames < self.trainer.total_frames:
            remaining = self.trainer.total_frames - self.trainer.collected_frames
            yield TensorDict(batch_size=[min(self.steps_per_batch, remaining)])

    def set_seed(self, seed: int, static_seed: bool = False) -> int:
        return seed

    def shutdown(self) -> None:
        return None

    def update_policy_weights_(self, *args, **kwargs) -> None:
        # Nothing to sync: there is no acting copy of the policy offline.
        return None

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state_dict: dict) -> None:
        return None


class _TrainLogger(TrainerHookBase):
    """Logs the stepper's metrics under ``train/`` and throughput under ``time/``."""

    def __init__(self, stepper: MetricsStepper) -> None:
        self.stepper = stepper
        self._last_time: float | None = None
        self._last_step = 0

    def train_metrics(self, optim_steps: int, average_losses: TensorDictBase | None) -> dict:
        return {f"train/{k}": v for k, v in self.stepper.pop_metrics().items()}

    def throughput(self, optim_steps: int, average_losses: TensorDictBase | None) -> dict:
        now = time.perf_counter()
        out: dict[str, Any] = {}
        if self._last_time is not None and now > self._last_time:
            out["time/steps_per_s"] = (optim_steps - self._last_step) / (now - self._last_time)
            out["log_pbar"] = True
        self._last_time, self._last_step = now, optim_steps
        return out

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state_dict: dict) -> None:
        return None

    def register(self, trainer: Trainer, name: str = "train_logger") -> None:
        trainer.register_op("post_optim_complete_log", self.train_metrics)
        trainer.register_op("post_optim_complete_log", self.throughput)


class PRDCTrainer(Trainer):
    r"""TorchRL :class:`~torchrl.trainers.Trainer` for offline PRDC (and TD3+BC).

    One "frame" is one gradient step. Each step samples ``replay_buffer``, then runs
    ``optimization_stepper``. Checkpoints use :class:`torchrl.checkpoint.Checkpoint`
    (atomic directory writes) and hold the loss module (networks, targets,
    normaliser, index parameters), the stepper (optimisers, update counter), every
    registered hook, the step counter and the global RNG state, so a resumed run
    continues exactly.

    Args:
        loss_module: the loss, e.g. :class:`~prdc_torchrl.PRDCLoss`.
        replay_buffer (ReplayBuffer): the dataset buffer; it is not checkpointed.
        optimization_stepper (OptimizationStepper): e.g. :class:`PRDCOptimizationStepper`.
        total_steps (int): gradient steps of the run.

    Keyword Args:
        batch_size (int): transitions per gradient step. Defaults to ``256``.
        steps_per_batch (int): steps between progress-bar updates. Defaults to ``100``.
        logger (Logger, optional): a TorchRL logger.
        log_interval (int): steps between two logs of a metric. Defaults to ``1000``.
        checkpoint_path (str or Path, optional): where to checkpoint; ``None`` disables it.
        checkpoint_interval (int): steps between checkpoints. Defaults to ``50000``.
        progress_bar (bool): show a tqdm bar. Defaults to ``True``.
        seed (int, optional): seeds torch and numpy (``0`` is a seed).
        clip_norm (float, optional): gradient clipping, off by default as in the paper.
    """

    def __init__(
        self,
        *,
        loss_module,
        replay_buffer: ReplayBuffer,
        optimization_stepper: OptimizationStepper,
        total_steps: int,
        batch_size: int = 256,
        steps_per_batch: int = 100,
        logger: Logger | None = None,
        log_interval: int = 1000,
        checkpoint_path: str | Path | None = None,
        checkpoint_interval: int = 50000,
        progress_bar: bool = True,
        seed: int | None = None,
        clip_norm: float | None = None,
    ) -> None:
        if total_steps < 1 or steps_per_batch < 1:
            raise ValueError("total_steps and steps_per_batch must be >= 1.")
        super().__init__(
            collector=OfflineStepSource(self, steps_per_batch),
            total_frames=total_steps,
            frame_skip=1,
            optim_steps_per_batch=steps_per_batch,
            loss_module=loss_module,
            optimization_stepper=optimization_stepper,
            logger=logger,
            log_interval=log_interval,
            save_trainer_interval=checkpoint_interval,
            save_trainer_file=None if checkpoint_path is None else str(checkpoint_path),
            checkpoint=None if checkpoint_path is None else Checkpoint(),
            progress_bar=progress_bar,
            seed=seed,
            clip_norm=clip_norm,
            auto_log_optim_steps=False,
            batch_size=batch_size,
        )
        self.dataset_buffer = replay_buffer
        # Set by whoever registers an Evaluator; read for the run's final score.
        self.evaluator = None
        self.register_op("process_optim_batch", self._sample)
        if isinstance(optimization_stepper, MetricsStepper):
            _TrainLogger(optimization_stepper).register(self)

    def _sample(self, batch: TensorDictBase) -> TensorDictBase:
        return self.dataset_buffer.sample(self.batch_size)

    def train(self) -> None:
        try:
            super().train()
        finally:
            shutdown = getattr(self.optimization_stepper, "shutdown", None)
            if shutdown is not None:
                shutdown()
