r"""Offline training on TorchRL's :class:`~torchrl.trainers.Trainer`.

The trainer's "collector" yields empty batches whose size is a number of gradient
steps, so that TorchRL's frame counter, progress bar, logging intervals and
checkpoint intervals all count optimisation steps; each step samples the dataset's
replay buffer in the ``process_optim_batch`` hook.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from tensordict import TensorDict, TensorDictBase
from torchrl.checkpoint import Checkpoint
from torchrl.data import ReplayBuffer
from torchrl.record.loggers import Logger
from torchrl.trainers import OptimizationStepper, Trainer, TrainerHookBase

from prdc_torchrl.trainers.evaluation import Evaluator
from prdc_torchrl.trainers.steppers import MetricsStepper

__all__ = ["OfflineStepSource", "OfflineTrainer"]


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
            done = self.trainer.collected_frames
            yield TensorDict(batch_size=[self.trainer.next_stop(done, self.steps_per_batch) - done])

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
            # Logged, not shown in the bar: tqdm shows its own rate.
            out["time/steps_per_s"] = (optim_steps - self._last_step) / (now - self._last_time)
        self._last_time, self._last_step = now, optim_steps
        return out

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state_dict: dict) -> None:
        return None

    def register(self, trainer: Trainer, name: str = "train_logger") -> None:
        trainer.register_op("post_optim_complete_log", self.train_metrics)
        trainer.register_op("post_optim_complete_log", self.throughput)


class OfflineTrainer(Trainer):
    r"""TorchRL's :class:`~torchrl.trainers.Trainer`, run offline, for every algorithm here.

    One "frame" is one gradient step. Each step samples ``replay_buffer``, then runs
    ``optimization_stepper``. Checkpoints use :class:`torchrl.checkpoint.Checkpoint`
    (atomic directory writes) and hold the loss module (networks, targets,
    normaliser, index parameters), the stepper (optimisers, update counter), every
    registered hook, the step counter and the global RNG state, so a resumed run
    continues exactly.

    Args:
        loss_module: the loss, e.g. :class:`~prdc_torchrl.PRDCLoss`.
        replay_buffer (ReplayBuffer): the dataset buffer; it is not checkpointed.
        optimization_stepper (OptimizationStepper): e.g.
            :class:`~prdc_torchrl.trainers.TD3Stepper`.
        total_steps (int): gradient steps of the run.

    Keyword Args:
        batch_size (int): transitions per gradient step. Defaults to ``256``.
        steps_per_batch (int): steps between progress-bar updates. Defaults to ``100``.
        logger (Logger, optional): a TorchRL logger.
        log_interval (int): steps between two logs of the training metrics, which are
            logged at its multiples and at the last step; ``0`` logs after every batch.
            Defaults to ``1000``.
        checkpoint_path (str or Path, optional): where to checkpoint; ``None`` disables it.
        checkpoint_interval (int): steps between checkpoints, written at its multiples
            and at the end. Defaults to ``50000``.
        progress_bar (bool): show a tqdm bar. Defaults to ``True``.
        seed (int, optional): seeds torch and numpy (``0`` is a seed).
        clip_norm (float, optional): gradient clipping, off by default as in the paper.
        evaluator (Evaluator, optional): the periodic evaluation; registered as a hook
            and checkpointed with the trainer.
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
        evaluator: Evaluator | None = None,
    ) -> None:
        if total_steps < 1 or steps_per_batch < 1 or checkpoint_interval < 1:
            raise ValueError("total_steps, steps_per_batch and checkpoint_interval must be >= 1.")
        self.checkpoint_interval = checkpoint_interval
        super().__init__(
            collector=OfflineStepSource(self, steps_per_batch),
            total_frames=total_steps,
            frame_skip=1,
            optim_steps_per_batch=steps_per_batch,
            loss_module=loss_module,
            optimization_stepper=optimization_stepper,
            logger=logger,
            log_interval=log_interval,
            # TorchRL saves once more than the interval has passed since the last save;
            # with batches that stop on the interval's multiples (next_stop), one less
            # saves on those multiples.
            save_trainer_interval=checkpoint_interval - 1,
            save_trainer_file=None if checkpoint_path is None else str(checkpoint_path),
            checkpoint=None if checkpoint_path is None else Checkpoint(),
            progress_bar=progress_bar,
            seed=seed,
            clip_norm=clip_norm,
            auto_log_optim_steps=False,
            batch_size=batch_size,
        )
        self.dataset_buffer = replay_buffer
        self.evaluator = evaluator
        self.timing: dict[str, float] | None = None
        if evaluator is not None:
            evaluator.register(self)
        self.register_op("process_optim_batch", self._sample)
        if isinstance(optimization_stepper, MetricsStepper):
            _TrainLogger(optimization_stepper).register(self)

    def next_stop(self, step: int, steps_per_batch: int) -> int:
        """The step the batch that starts at ``step`` ends at: the next multiple of
        ``steps_per_batch``, unless an evaluation, a log or a checkpoint (multiples of
        their intervals), the end of a stepper's phase (``phase_ends``) or the end of
        the run comes first.

        Hooks run between batches, so evaluations, logs and checkpoints fall on their
        steps whatever the batch size; and one batch never mixes two phases, whose
        metrics differ.
        """
        stops = [self.total_frames, (step // steps_per_batch + 1) * steps_per_batch,
                 (step // self.checkpoint_interval + 1) * self.checkpoint_interval]
        if self._log_interval > 0:
            stops.append((step // self._log_interval + 1) * self._log_interval)
        if self.evaluator is not None:
            stops.append((step // self.evaluator.interval + 1) * self.evaluator.interval)
        stops.extend(end for end in getattr(self.optimization_stepper, "phase_ends", ()) if end > step)
        return min(stops)

    def optim_steps(self, batch: TensorDictBase, **kwargs) -> None:
        # The last batch of a run holds the remaining steps only; TorchRL would run a
        # whole optim_steps_per_batch of them however few the batch counts.
        kwargs.setdefault("optim_steps_per_batch", batch.numel())
        super().optim_steps(batch, **kwargs)

    def _log(self, log_pbar: bool = False, **kwargs) -> None:
        # TorchRL logs a key once more than log_interval steps have passed since it last
        # did (steps 1100, 2200, ... with 100-step batches) and not at the run's end.
        # Here training metrics are logged on the interval's multiples, where batches
        # stop (next_stop), and at the last step; evaluations whenever they run.
        step = self.collected_frames
        due = self._log_interval == 0 or step % self._log_interval == 0 or step >= self.total_frames
        for key in kwargs:
            self._last_log[key] = -self._log_interval - 1 if due or key.startswith("eval/") else step
        super()._log(log_pbar=log_pbar, **kwargs)

    def _sample(self, batch: TensorDictBase) -> TensorDictBase:
        return self.dataset_buffer.sample(self.batch_size)

    def _pbar_description(self) -> None:
        # TorchRL puts every metric logged with log_pbar into the bar's description,
        # which pushes the step count and rate off an 80-column line; evaluations are
        # printed as lines above the bar instead (Evaluator(print_results=True)).
        self._pbar.set_description("steps", refresh=False)

    def train(self) -> None:
        """Trains to ``total_steps``; :attr:`timing` then holds this call's wall seconds
        (``train_s``, evaluations included in it and in ``evaluation_s``) and its steps."""
        first = self.collected_frames
        evaluating = self.evaluator.seconds if self.evaluator is not None else 0.0
        start = time.perf_counter()
        try:
            super().train()
        finally:
            self.timing = {
                "steps": self.collected_frames - first,
                "train_s": time.perf_counter() - start,
                "evaluation_s": (self.evaluator.seconds - evaluating) if self.evaluator is not None else 0.0,
            }
            # TorchRL leaves its bar open, so that what is printed next would share its line.
            bar = getattr(self, "_pbar", None)
            if bar is not None:
                bar.close()
