r"""Optimisation steppers: one gradient step of an algorithm, in its official order.

:class:`~prdc_torchrl.trainers.OfflineTrainer` calls ``stepper.step(trainer, batch)``
once per gradient step. A stepper owns the optimisers (by name), the step counter
and the metrics it averages between two logs (:class:`MetricsStepper`); its
``state_dict`` holds all of them, so that a resumed run continues exactly.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torch import optim
from torchrl.objectives.utils import TargetNetUpdater
from torchrl.trainers import OptimizationStepper, Trainer

from prdc_torchrl.objectives._torchrl import use_vmap

__all__ = [
    "BCStepper",
    "MetricsStepper",
    "NamedOptimizersStepper",
    "TD3Stepper",
    "adam",
    "clip_gradients",
]


def adam(params, lr: float) -> torch.optim.Adam:
    """Adam, fused, on the trainable tensors of ``params`` (buffers left out).

    A loss's parameter TensorDict also holds the networks' normaliser (``loc``,
    ``scale``) as buffers: they are data, and an optimiser must not own them. The fused
    kernel is the same update in one call instead of one per tensor.
    """
    return torch.optim.Adam([p for p in params if p.requires_grad], lr=lr, fused=True)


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

    Subclasses call :meth:`_accumulate` in :meth:`step`; the trainer logs
    :meth:`pop_metrics` under ``train/``. Metrics of updates that do not run every
    step (delayed actor updates) thus average over the steps they ran. The values
    stay where they were computed until :meth:`pop_metrics`, so a CUDA run does not
    wait for the device at every step.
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


class NamedOptimizersStepper(MetricsStepper):
    r"""Named optimisers (and learning-rate schedulers) over one loss, with a step counter.

    Subclasses write :meth:`step` from :meth:`_descend`. The trainer's ``clip_norm``
    applies to every optimiser.

    Args:
        loss: the loss module whose parameters the optimisers hold.
        optimizers (dict of str to optim.Optimizer): the optimisers, by name.

    Keyword Args:
        schedulers (dict of str to LRScheduler, optional): per-optimiser schedulers,
            stepped after each step of the optimiser of the same name.
        target_net_updater (TargetNetUpdater, optional): the target-network update,
            e.g. :class:`~torchrl.objectives.SoftUpdate`.
    """

    def __init__(
        self,
        loss,
        optimizers: dict[str, optim.Optimizer],
        *,
        schedulers: dict[str, optim.lr_scheduler.LRScheduler] | None = None,
        target_net_updater: TargetNetUpdater | None = None,
    ) -> None:
        super().__init__()
        self.loss = loss
        self.optimizers = dict(optimizers)
        self.schedulers = dict(schedulers or {})
        unknown = set(self.schedulers) - set(self.optimizers)
        if unknown:
            raise ValueError(f"Schedulers without an optimiser of that name: {sorted(unknown)}.")
        self.target_net_updater = target_net_updater
        self.update_counter = 0

    def _descend(self, name: str, value: torch.Tensor, trainer: Trainer) -> None:
        """One gradient step of optimiser ``name`` on the scalar ``value``."""
        optimizer = self.optimizers[name]
        value.backward()
        clip_gradients(optimizer, trainer)
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
        if name in self.schedulers:
            self.schedulers[name].step()

    def state_dict(self) -> dict[str, Any]:
        state: dict[str, Any] = {"update_counter": self.update_counter}
        for name, optimizer in self.optimizers.items():
            state[f"optimizer_{name}"] = optimizer.state_dict()
        for name, scheduler in self.schedulers.items():
            state[f"scheduler_{name}"] = scheduler.state_dict()
        return state

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.update_counter = int(state_dict["update_counter"])
        for name, optimizer in self.optimizers.items():
            optimizer.load_state_dict(state_dict[f"optimizer_{name}"])
        for name, scheduler in self.schedulers.items():
            scheduler.load_state_dict(state_dict[f"scheduler_{name}"])


class TD3Stepper(NamedOptimizersStepper):
    r"""The official TD3 / TD3+BC / PRDC update order.

    Each call: one critic step; every ``policy_freq``-th call also one actor step
    followed by one soft target update (sfujim/TD3_BC ``TD3_BC.py``, ``train``).
    TorchRL's :class:`~torchrl.trainers.algorithms.td3.TD3OptimizationStepper` calls
    ``value_loss``, which :class:`~torchrl.objectives.TD3BCLoss` does not have, and
    leaves target updates to a hook that runs after every critic step.

    Critic metrics average over every step, actor metrics over actor steps.
    Optimiser names: ``"qvalue"``, ``"actor"``. :meth:`compile` runs the tensor work
    of a step (both losses, backward passes, optimiser steps, target update) under
    :func:`torch.compile`; the step counter and the metrics stay in Python.

    Args:
        loss: a :class:`~torchrl.objectives.TD3BCLoss`, :class:`~prdc_torchrl.PRDCLoss`
            or :class:`~torchrl.objectives.TD3Loss`.
        optimizers (dict of str to optim.Optimizer): ``"actor"`` and ``"qvalue"``.

    Keyword Args:
        target_net_updater (TargetNetUpdater): usually
            :class:`~torchrl.objectives.SoftUpdate` with ``tau=0.005``.
        policy_freq (int): critic steps per actor step. Defaults to ``2``
            (sfujim/TD3_BC ``main.py``, ``--policy_freq``).
        critic_loss (str): the name of the loss's critic-loss method. Defaults to
            ``"qvalue_loss"``, TD3+BC's and every loss's of this package; TorchRL's
            ``TD3Loss`` names it ``"value_loss"``.
    """

    def __init__(
        self,
        loss,
        optimizers: dict[str, optim.Optimizer],
        *,
        target_net_updater: TargetNetUpdater,
        policy_freq: int = 2,
        critic_loss: str = "qvalue_loss",
    ) -> None:
        if policy_freq < 1:
            raise ValueError(f"policy_freq must be >= 1, got {policy_freq}.")
        super().__init__(loss, optimizers, target_net_updater=target_net_updater)
        self.policy_freq = int(policy_freq)
        if not callable(getattr(loss, critic_loss, None)):
            raise ValueError(f"{type(loss).__name__} has no critic-loss method {critic_loss!r}.")
        self.critic_loss = critic_loss

    def compile(self, **kwargs) -> TD3Stepper:
        """Runs each step's tensor work under ``torch.compile(**kwargs)``.

        The critic and the actor updates compile once each (the actor step is a
        separate graph, taken every ``policy_freq`` calls); PRDC's neighbour search
        runs eagerly between two graphs (:func:`prdc_torchrl.objectives.prdc.search`).
        A loss built with ``deactivate_vmap=True`` is switched to :func:`torch.vmap`
        over its critics (the same numbers), which compiles once where the loop does not.

        Returns:
            the stepper itself.
        """
        use_vmap(self.loss)
        self._update = torch.compile(self._update, **kwargs)
        return self

    def _update(self, trainer: Trainer, sub_batch: TensorDictBase, update_actor: bool) -> dict:
        critic_loss, critic_meta = getattr(self.loss, self.critic_loss)(sub_batch)
        self._descend("qvalue", critic_loss, trainer)
        metrics = {"loss_qvalue": critic_loss.detach(), "q_pred": critic_meta["pred_value"]}
        if update_actor:
            actor_loss, actor_meta = self.loss.actor_loss(sub_batch)
            self._descend("actor", actor_loss, trainer)
            self.target_net_updater.step()
            metrics.update(loss_actor=actor_loss.detach(), **actor_meta)
        return metrics

    def step(self, trainer: Trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        self.update_counter += 1
        metrics = self._update(trainer, sub_batch, self.update_counter % self.policy_freq == 0)
        self._accumulate(metrics)
        return TensorDict({"loss_qvalue": metrics["loss_qvalue"]}, batch_size=[])


class BCStepper(NamedOptimizersStepper):
    r"""One actor step on TorchRL's :class:`~torchrl.objectives.BCLoss` per call.

    Optimiser names: ``"actor"``.
    """

    def step(self, trainer: Trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        self.update_counter += 1
        bc_loss = self.loss(sub_batch).get("loss_bc")
        self._descend("actor", bc_loss, trainer)
        self._accumulate({"loss_bc": bc_loss})
        return TensorDict({"loss_bc": bc_loss.detach()}, batch_size=[])
