r"""The baselines' optimisation steppers: each one's update order, from its official code.

Pretraining phases (SPOT's VAE) are ordinary steps of the run, so that checkpoints
and resume cover them; they count towards ``trainer.total_steps``.
"""

from __future__ import annotations

from tensordict import TensorDict, TensorDictBase
from torch import optim
from torchrl.objectives.utils import TargetNetUpdater
from torchrl.trainers import Trainer

from prdc_torchrl.trainers.steppers import NamedOptimizersStepper, clip_gradients

__all__ = [
    "AWACStepper",
    "BCQStepper",
    "BEARStepper",
    "CQLStepper",
    "DOGEStepper",
    "IQLStepper",
    "SPOTStepper",
]


class BEARStepper(NamedOptimizersStepper):
    r"""The official BEAR-QL update order, with its warm start.

    Each call: one VAE step, one critic step, one actor step and one step of the
    Lagrange multiplier :math:`\alpha` (dual ascent on the MMD constraint), then one
    soft target update (aviralkumar2907/BEAR ``algos.py``, ``BEAR.train``). During the
    first ``warmup_steps`` calls the actor minimises
    :meth:`~prdc_torchrl.objectives.BEARLoss.warmup_actor_loss` (the MMD alone, no Q
    term) and :math:`\alpha` keeps its value. This differs from both references,
    which keep stepping :math:`\alpha` in the warm start (the official ``algos.py``
    steps it outside its ``epoch >= 20`` test; the D4RL port after every policy step):
    with no Q term to balance it, the dual step would only drive :math:`\alpha` to a
    bound of ``log_alpha_bounds`` before the constrained phase begins.

    Optimiser names: ``"vae"``, ``"qvalue"``, ``"actor"``, ``"alpha"``.

    Keyword Args:
        target_net_updater (TargetNetUpdater): usually ``SoftUpdate(loss, tau=0.005)``.
        warmup_steps (int): gradient steps of the MMD-only actor phase.
    """

    def __init__(
        self,
        loss,
        optimizers: dict[str, optim.Optimizer],
        *,
        target_net_updater: TargetNetUpdater,
        warmup_steps: int,
    ) -> None:
        if warmup_steps < 0:
            raise ValueError(f"warmup_steps must be >= 0, got {warmup_steps}.")
        super().__init__(loss, optimizers, target_net_updater=target_net_updater)
        self.warmup_steps = int(warmup_steps)
        #: Where a phase ends: the trainer's batches stop there.
        self.phase_ends = (self.warmup_steps,)

    def step(self, trainer: Trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        loss = self.loss
        self.update_counter += 1
        warmup = self.update_counter <= self.warmup_steps

        vae_loss, _ = loss.vae_loss(sub_batch)
        self._descend("vae", vae_loss, trainer)

        critic_loss, critic_meta = loss.qvalue_loss(sub_batch)
        self._descend("qvalue", critic_loss, trainer)

        if warmup:
            actor_loss, actor_meta = loss.warmup_actor_loss(sub_batch)
        else:
            actor_loss, actor_meta = loss.actor_loss(sub_batch)
        self._descend("actor", actor_loss, trainer)

        metrics = {
            "loss_vae": vae_loss,
            "loss_qvalue": critic_loss,
            "q_pred": critic_meta["pred_value"],
            "loss_actor": actor_loss,
            "mmd": actor_meta["mmd"],
        }
        if not warmup:
            alpha_loss, _ = loss.alpha_loss(actor_meta["mmd"], sub_batch)
            self._descend("alpha", alpha_loss, trainer)
            metrics.update(loss_alpha=alpha_loss, q_actor=actor_meta["q_actor"])
        self.target_net_updater.step()
        metrics["alpha"] = loss.log_alpha.detach().clamp(*loss.log_alpha_bounds).exp()
        self._accumulate(metrics)
        return TensorDict(
            {"loss_qvalue": critic_loss.detach(), "loss_actor": actor_loss.detach()},
            batch_size=[],
        )


class IQLStepper(NamedOptimizersStepper):
    r"""IQL's updates on TorchRL's :class:`~torchrl.objectives.IQLLoss`.

    Each call: one step of the value network on the expectile loss, one critic step,
    one actor step on the advantage-weighted log-likelihood, then one soft update of
    the target critics. The official code (ikostrikov/implicit_q_learning
    ``learner.py``, ``_update_jit``) steps value, actor, critic; the actor and
    critic losses both read only the new value network and the target critics, so the
    two orders give the same updates.

    Optimiser names: ``"value"``, ``"qvalue"``, ``"actor"`` (which may have a scheduler).
    """

    def step(self, trainer: Trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        loss = self.loss
        self.update_counter += 1
        value_loss, _ = loss.value_loss(sub_batch)
        self._descend("value", value_loss, trainer)
        critic_loss, _ = loss.qvalue_loss(sub_batch)
        self._descend("qvalue", critic_loss, trainer)
        actor_loss, _ = loss.actor_loss(sub_batch)
        self._descend("actor", actor_loss, trainer)
        self.target_net_updater.step()
        self._accumulate(
            {"loss_value": value_loss, "loss_qvalue": critic_loss, "loss_actor": actor_loss}
        )
        return TensorDict(
            {
                "loss_value": value_loss.detach(),
                "loss_qvalue": critic_loss.detach(),
                "loss_actor": actor_loss.detach(),
            },
            batch_size=[],
        )


class CQLStepper(NamedOptimizersStepper):
    r"""CQL-SAC's updates on TorchRL's :class:`~torchrl.objectives.CQLLoss`.

    Each call computes every loss on the same parameters, as the reference code
    does: the critics' TD loss plus the conservative term, the SAC actor loss, the
    entropy temperature's loss and, with ``with_lagrange``, the loss of the
    conservative weight :math:`\alpha'`. Each loss reaches only its own optimiser's
    parameters (the others are detached inside the loss), so one backward pass of
    their sum gives every optimiser its gradient; the optimisers then step, and the
    target critics get one soft update.

    Optimiser names: ``"actor"``, ``"qvalue"``, ``"alpha"`` unless the loss has
    ``fixed_alpha``, and ``"alpha_prime"`` when it has ``with_lagrange``.
    """

    def step(self, trainer: Trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        loss = self.loss
        self.update_counter += 1
        # q_loss and cql_loss write their predictions into the batch for what follows.
        batch = sub_batch.clone(False)
        td_loss, _ = loss.q_loss(batch)
        cql_loss, _ = loss.cql_loss(batch)
        actor_loss, actor_meta = loss.actor_loss(batch)
        losses = {"qvalue": td_loss + cql_loss, "actor": actor_loss}
        metrics = {
            "loss_qvalue": td_loss,
            "loss_cql": cql_loss,
            "loss_actor": actor_loss,
            "entropy": -actor_meta[loss.tensor_keys.log_prob],
        }
        if "alpha" in self.optimizers:
            alpha_loss, _ = loss.alpha_loss(actor_meta, mask_tensordict=batch)
            losses["alpha"] = metrics["loss_alpha"] = alpha_loss
        if loss.with_lagrange:
            alpha_prime_loss, _ = loss.alpha_prime_loss(batch)
            losses["alpha_prime"] = alpha_prime_loss
            metrics["loss_alpha_prime"] = alpha_prime_loss
        sum(losses.values()).backward()
        for name in losses:
            optimizer = self.optimizers[name]
            clip_gradients(optimizer, trainer)
            optimizer.step()
            optimizer.zero_grad(set_to_none=True)
        self.target_net_updater.step()
        metrics["alpha"] = loss.log_alpha.detach().exp()
        self._accumulate(metrics)
        return TensorDict(
            {
                "loss_qvalue": td_loss.detach(),
                "loss_cql": cql_loss.detach(),
                "loss_actor": actor_loss.detach(),
            },
            batch_size=[],
        )


class BCQStepper(NamedOptimizersStepper):
    r"""BCQ's update order (sfujim/BCQ ``continuous_BCQ/BCQ.py``, ``BCQ.train``).

    Each call: one VAE step, one critic step, one step of the perturbation network,
    then one soft update of its target and the critics' targets.

    Optimiser names: ``"vae"``, ``"qvalue"``, ``"actor"``.
    """

    def step(self, trainer: Trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        loss = self.loss
        self.update_counter += 1
        vae_loss, vae_meta = loss.vae_loss(sub_batch)
        self._descend("vae", vae_loss, trainer)
        critic_loss, critic_meta = loss.qvalue_loss(sub_batch)
        self._descend("qvalue", critic_loss, trainer)
        actor_loss, actor_meta = loss.actor_loss(sub_batch)
        self._descend("actor", actor_loss, trainer)
        self.target_net_updater.step()
        self._accumulate({
            "loss_vae": vae_loss, "loss_qvalue": critic_loss, "loss_actor": actor_loss,
            **vae_meta, "q_pred": critic_meta["pred_value"], **actor_meta,
        })
        return TensorDict({"loss_qvalue": critic_loss.detach()}, batch_size=[])


class AWACStepper(NamedOptimizersStepper):
    r"""AWAC's update order (tinkoff-ai/CORL ``algorithms/offline/awac.py``, ``update``).

    Each call: one critic step, one actor step, then one soft update of the critics'
    targets.

    Optimiser names: ``"qvalue"``, ``"actor"``.
    """

    def step(self, trainer: Trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        loss = self.loss
        self.update_counter += 1
        critic_loss, critic_meta = loss.qvalue_loss(sub_batch)
        self._descend("qvalue", critic_loss, trainer)
        actor_loss, actor_meta = loss.actor_loss(sub_batch)
        self._descend("actor", actor_loss, trainer)
        self.target_net_updater.step()
        self._accumulate({"loss_qvalue": critic_loss, "loss_actor": actor_loss, **actor_meta})
        return TensorDict({"loss_qvalue": critic_loss.detach()}, batch_size=[])


class SPOTStepper(NamedOptimizersStepper):
    r"""SPOT's two phases: the VAE's pretraining, then TD3 with the support regulariser.

    The first ``vae_steps`` calls step the behaviour VAE only (thuml/SPOT
    ``train_vae.py``); the VAE is then frozen, and each call steps the critics, and
    every ``policy_freq``-th call the actor and the targets (thuml/SPOT ``SPOT.py``,
    ``train``).

    Optimiser names: ``"vae"``, ``"qvalue"``, ``"actor"``.

    Keyword Args:
        vae_steps (int): the VAE's pretraining steps.
        policy_freq (int): critic steps per actor step.
    """

    def __init__(self, loss, optimizers, *, target_net_updater: TargetNetUpdater, vae_steps: int,
                 policy_freq: int) -> None:
        if vae_steps < 0 or policy_freq < 1:
            raise ValueError(f"vae_steps must be >= 0 and policy_freq >= 1, got {vae_steps}, {policy_freq}.")
        super().__init__(loss, optimizers, target_net_updater=target_net_updater)
        self.vae_steps = int(vae_steps)
        #: Where a phase ends: the trainer's batches stop there.
        self.phase_ends = (self.vae_steps,)
        self.policy_freq = int(policy_freq)

    def step(self, trainer: Trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        loss = self.loss
        self.update_counter += 1
        if self.update_counter <= self.vae_steps:
            vae_loss, vae_meta = loss.vae_loss(sub_batch)
            self._descend("vae", vae_loss, trainer)
            self._accumulate({"loss_vae": vae_loss, **vae_meta})
            return TensorDict({"loss_vae": vae_loss.detach()}, batch_size=[])
        critic_loss, critic_meta = loss.qvalue_loss(sub_batch)
        self._descend("qvalue", critic_loss, trainer)
        self._accumulate({"loss_qvalue": critic_loss, "q_pred": critic_meta["pred_value"]})
        if (self.update_counter - self.vae_steps) % self.policy_freq == 0:
            actor_loss, actor_meta = loss.actor_loss(sub_batch)
            self._descend("actor", actor_loss, trainer)
            self.target_net_updater.step()
            self._accumulate({"loss_actor": actor_loss, **actor_meta})
        return TensorDict({"loss_qvalue": critic_loss.detach()}, batch_size=[])


class DOGEStepper(NamedOptimizersStepper):
    r"""DOGE's update order (Facebear-ljx/DOGE ``RL_algos/doge.py``, ``learn``).

    Each call: one critic step; during the first ``distance_steps`` calls, one step of
    the distance function; every ``policy_freq``-th call, one step of the Lagrange
    multiplier, then one actor step (which sees the new multiplier) and one soft
    update of the targets.

    Optimiser names: ``"qvalue"``, ``"distance"``, ``"lmbda"``, ``"actor"``.

    Keyword Args:
        distance_steps (int): the calls that train the distance function.
        policy_freq (int): critic steps per actor step.
    """

    def __init__(self, loss, optimizers, *, target_net_updater: TargetNetUpdater, distance_steps: int,
                 policy_freq: int) -> None:
        if distance_steps < 0 or policy_freq < 1:
            raise ValueError(
                f"distance_steps must be >= 0 and policy_freq >= 1, got {distance_steps}, {policy_freq}."
            )
        super().__init__(loss, optimizers, target_net_updater=target_net_updater)
        self.distance_steps = int(distance_steps)
        #: Where a phase ends: the trainer's batches stop there.
        self.phase_ends = (self.distance_steps,)
        self.policy_freq = int(policy_freq)

    def step(self, trainer: Trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        loss = self.loss
        self.update_counter += 1
        critic_loss, critic_meta = loss.qvalue_loss(sub_batch)
        self._descend("qvalue", critic_loss, trainer)
        metrics = {"loss_qvalue": critic_loss, "q_pred": critic_meta["pred_value"]}
        if self.update_counter <= self.distance_steps:
            distance_loss, distance_meta = loss.distance_loss(sub_batch)
            self._descend("distance", distance_loss, trainer)
            metrics.update(loss_distance=distance_loss, **distance_meta)
        if self.update_counter % self.policy_freq == 0:
            lmbda_loss, lmbda_meta = loss.lmbda_loss(sub_batch)
            self._descend("lmbda", lmbda_loss, trainer)
            actor_loss, actor_meta = loss.actor_loss(sub_batch)
            self._descend("actor", actor_loss, trainer)
            self.target_net_updater.step()
            actor_meta.pop("constraint")
            metrics.update(loss_actor=actor_loss, loss_lmbda=lmbda_loss, **lmbda_meta, **actor_meta)
        self._accumulate(metrics)
        return TensorDict({"loss_qvalue": critic_loss.detach()}, batch_size=[])
