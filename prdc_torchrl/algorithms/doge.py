r"""DOGE: TD3's networks and the distance function on :class:`~prdc_torchrl.objectives.DOGELoss`."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torchrl.data import ReplayBuffer
from torchrl.envs import ObservationNorm
from torchrl.objectives import SoftUpdate

from prdc_torchrl.algorithms.td3 import make_networks as make_td3_networks
from prdc_torchrl.algorithms.common import action_box
from prdc_torchrl.modules.doge import make_distance_network
from prdc_torchrl.objectives import DOGELoss
from prdc_torchrl.trainers import DOGEStepper, adam

__all__ = ["make_loss", "make_networks", "make_stepper"]


def make_networks(
    obs_dim: int,
    act_dim: int,
    normalizer: ObservationNorm,
    *,
    hidden: Sequence[int],
    distance_hidden: Sequence[int],
) -> dict:
    """TD3's actor and critic, and the distance network, all reading ``z(s)``."""
    networks = make_td3_networks(obs_dim, act_dim, normalizer, hidden=hidden)
    networks["distance"] = make_distance_network(obs_dim, act_dim, normalizer=normalizer, hidden=distance_hidden)
    return networks


def make_loss(
    networks: dict,
    replay_buffer: ReplayBuffer,
    normalizer: ObservationNorm,
    action_spec=None,
    *,
    alpha: float,
    num_negatives: int,
    negative_scale: float,
    lmbda_init: float,
    lmbda_bounds: Sequence[float],
    constraint_threshold: float,
    policy_noise: float,
    noise_clip: float,
    loss_function: str,
    gamma: float,
    deactivate_vmap: bool,
) -> DOGELoss:
    """:class:`~prdc_torchrl.objectives.DOGELoss` over ``networks`` with a TD(0) target."""
    loss = DOGELoss(
        networks["actor"], networks["qvalue"], networks["distance"], alpha=alpha,
        num_negatives=num_negatives, negative_scale=negative_scale, lmbda_init=lmbda_init,
        lmbda_bounds=tuple(float(b) for b in lmbda_bounds), constraint_threshold=constraint_threshold,
        policy_noise=policy_noise, noise_clip=noise_clip, loss_function=loss_function,
        deactivate_vmap=deactivate_vmap, **action_box(action_spec),
    )
    loss.make_value_estimator(gamma=gamma)
    return loss


def make_stepper(
    loss: DOGELoss,
    *,
    actor_lr: float,
    critic_lr: float,
    distance_lr: float,
    lmbda_lr: float,
    tau: float,
    policy_freq: int,
    distance_steps: int,
) -> DOGEStepper:
    """Adam on DOGE's critics, distance network and actor; plain SGD on the multiplier,
    whose official update is a gradient step of that size."""
    return DOGEStepper(
        loss,
        {
            "qvalue": adam(loss.qvalue_network_params.values(True, True), critic_lr),
            "distance": adam(loss.distance_network_params.values(True, True), distance_lr),
            "lmbda": torch.optim.SGD([loss.lmbda], lr=lmbda_lr),
            "actor": adam(loss.actor_network_params.values(True, True), actor_lr),
        },
        target_net_updater=SoftUpdate(loss, tau=tau),
        distance_steps=distance_steps,
        policy_freq=policy_freq,
    )
