r"""TD3's family, on the official TD3+BC networks and update order: TD3+BC and plain
TD3 (TorchRL's losses); PRDC's loss is :mod:`.prdc`'s."""

from __future__ import annotations

from collections.abc import Sequence

from torchrl.data import ReplayBuffer
from torchrl.envs import ObservationNorm
from torchrl.objectives import SoftUpdate, TD3BCLoss, TD3Loss

from prdc_torchrl.algorithms.common import action_box
from prdc_torchrl.modules import make_actor, make_qvalue
from prdc_torchrl.trainers import TD3Stepper, adam

__all__ = ["make_networks", "make_stepper", "make_td3_loss", "make_td3bc_loss"]


def make_networks(
    obs_dim: int, act_dim: int, normalizer: ObservationNorm, *, hidden: Sequence[int]
) -> dict:
    """The deterministic actor and (single) critic, both reading ``z(s)``."""
    return {
        "actor": make_actor(obs_dim, act_dim, normalizer=normalizer, hidden=hidden),
        "qvalue": make_qvalue(obs_dim, act_dim, normalizer=normalizer, hidden=hidden),
    }


def make_td3bc_loss(
    networks: dict,
    replay_buffer: ReplayBuffer,
    normalizer: ObservationNorm,
    action_spec=None,
    *,
    alpha: float,
    policy_noise: float,
    noise_clip: float,
    loss_function: str,
    gamma: float,
    deactivate_vmap: bool,
) -> TD3BCLoss:
    """TorchRL's :class:`~torchrl.objectives.TD3BCLoss` with a TD(0) target of discount ``gamma``."""
    loss = TD3BCLoss(
        networks["actor"], networks["qvalue"], **action_box(action_spec), alpha=alpha,
        policy_noise=policy_noise, noise_clip=noise_clip, loss_function=loss_function,
        deactivate_vmap=deactivate_vmap,
    )
    loss.make_value_estimator(gamma=gamma)
    return loss


def make_td3_loss(
    networks: dict,
    replay_buffer: ReplayBuffer,
    normalizer: ObservationNorm,
    action_spec=None,
    *,
    policy_noise: float,
    noise_clip: float,
    loss_function: str,
    gamma: float,
    deactivate_vmap: bool,
) -> TD3Loss:
    """TorchRL's :class:`~torchrl.objectives.TD3Loss`: TD3 with no constraint at all."""
    loss = TD3Loss(
        networks["actor"], networks["qvalue"], **action_box(action_spec), policy_noise=policy_noise,
        noise_clip=noise_clip, loss_function=loss_function, deactivate_vmap=deactivate_vmap,
    )
    loss.make_value_estimator(gamma=gamma)
    return loss


def make_stepper(
    loss, *, actor_lr: float, critic_lr: float, policy_freq: int, tau: float
) -> TD3Stepper:
    """Adam on the actor and the critics, stepped in the official TD3 order."""
    return TD3Stepper(
        loss,
        {
            "qvalue": adam(loss.qvalue_network_params.values(True, True), critic_lr),
            "actor": adam(loss.actor_network_params.values(True, True), actor_lr),
        },
        target_net_updater=SoftUpdate(loss, tau=tau),
        policy_freq=policy_freq,
        # TorchRL's TD3Loss is the one loss here whose critic loss is not qvalue_loss.
        critic_loss="value_loss" if isinstance(loss, TD3Loss) else "qvalue_loss",
    )
