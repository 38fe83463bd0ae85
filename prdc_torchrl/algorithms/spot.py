r"""SPOT's offline phase: TD3's networks and the behaviour VAE on
:class:`~prdc_torchrl.objectives.SPOTLoss`."""

from __future__ import annotations

from collections.abc import Sequence

from torchrl.data import ReplayBuffer
from torchrl.envs import ObservationNorm
from torchrl.objectives import SoftUpdate

from prdc_torchrl.algorithms.td3 import make_networks as make_td3_networks
from prdc_torchrl.algorithms.common import action_box
from prdc_torchrl.modules import ConditionalVAE
from prdc_torchrl.objectives import SPOTLoss
from prdc_torchrl.trainers import SPOTStepper, adam

__all__ = ["make_loss", "make_networks", "make_stepper"]


def make_networks(
    obs_dim: int, act_dim: int, normalizer: ObservationNorm, *, hidden: Sequence[int], vae_hidden: Sequence[int]
) -> dict:
    """TD3's actor and critic, and the behaviour VAE, all reading ``z(s)``."""
    networks = make_td3_networks(obs_dim, act_dim, normalizer, hidden=hidden)
    networks["vae"] = ConditionalVAE(obs_dim, act_dim, normalizer=normalizer, num_cells=list(vae_hidden))
    return networks


def make_loss(
    networks: dict,
    replay_buffer: ReplayBuffer,
    normalizer: ObservationNorm,
    action_spec=None,
    *,
    lambd: float,
    beta: float,
    num_samples: int,
    normalize_q: bool,
    policy_noise: float,
    noise_clip: float,
    loss_function: str,
    gamma: float,
    deactivate_vmap: bool,
) -> SPOTLoss:
    """:class:`~prdc_torchrl.objectives.SPOTLoss` over ``networks`` with a TD(0) target."""
    loss = SPOTLoss(
        networks["actor"], networks["qvalue"], networks["vae"], lambd=lambd, beta=beta,
        num_samples=num_samples, normalize_q=normalize_q, policy_noise=policy_noise,
        noise_clip=noise_clip, loss_function=loss_function, deactivate_vmap=deactivate_vmap,
        **action_box(action_spec),
    )
    loss.make_value_estimator(gamma=gamma)
    return loss


def make_stepper(
    loss: SPOTLoss,
    *,
    actor_lr: float,
    critic_lr: float,
    vae_lr: float,
    tau: float,
    policy_freq: int,
    vae_steps: int,
) -> SPOTStepper:
    """Adam on SPOT's VAE (pretrained first), critics and actor."""
    return SPOTStepper(
        loss,
        {
            "vae": adam(loss.vae_network_params.values(True, True), vae_lr),
            "qvalue": adam(loss.qvalue_network_params.values(True, True), critic_lr),
            "actor": adam(loss.actor_network_params.values(True, True), actor_lr),
        },
        target_net_updater=SoftUpdate(loss, tau=tau),
        vae_steps=vae_steps,
        policy_freq=policy_freq,
    )
