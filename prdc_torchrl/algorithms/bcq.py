r"""BCQ: the perturbation network, twin critics and the behaviour VAE on
:class:`~prdc_torchrl.objectives.BCQLoss`."""

from __future__ import annotations

from collections.abc import Sequence

from torchrl.data import ReplayBuffer
from torchrl.envs import ObservationNorm
from torchrl.objectives import SoftUpdate, ValueEstimators

from prdc_torchrl.modules import ConditionalVAE, make_qvalue
from prdc_torchrl.modules.bcq import make_bcq_perturbation
from prdc_torchrl.objectives import BCQLoss
from prdc_torchrl.trainers import BCQStepper, adam

__all__ = ["make_loss", "make_networks", "make_stepper"]


def make_networks(
    obs_dim: int,
    act_dim: int,
    normalizer: ObservationNorm,
    *,
    hidden: Sequence[int],
    phi: float,
    vae_hidden: Sequence[int],
    vae_latent_dim: int | None,
) -> dict:
    """BCQ's perturbation network, critic and behaviour VAE, all reading ``z(s)``."""
    return {
        "actor": make_bcq_perturbation(obs_dim, act_dim, normalizer=normalizer, phi=phi, num_cells=hidden),
        "qvalue": make_qvalue(obs_dim, act_dim, normalizer=normalizer, hidden=hidden),
        "vae": ConditionalVAE(
            obs_dim, act_dim, normalizer=normalizer, latent_dim=vae_latent_dim, num_cells=list(vae_hidden)
        ),
    }


def make_loss(
    networks: dict,
    replay_buffer: ReplayBuffer,
    normalizer: ObservationNorm,
    action_spec=None,
    *,
    num_qvalue_nets: int,
    num_samples_target: int,
    num_samples_act: int,
    lmbda: float,
    loss_function: str,
    gamma: float,
    deactivate_vmap: bool,
) -> BCQLoss:
    """:class:`~prdc_torchrl.objectives.BCQLoss` over ``networks`` with a TD(0) target."""
    loss = BCQLoss(
        networks["actor"], networks["qvalue"], networks["vae"], num_qvalue_nets=num_qvalue_nets,
        num_samples_target=num_samples_target, num_samples_act=num_samples_act, lmbda=lmbda,
        loss_function=loss_function, deactivate_vmap=deactivate_vmap,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return loss


def make_stepper(loss: BCQLoss, *, actor_lr: float, critic_lr: float, vae_lr: float, tau: float) -> BCQStepper:
    """Adam on BCQ's VAE, critics and perturbation network, stepped in the official order."""
    return BCQStepper(
        loss,
        {
            "vae": adam(loss.vae_network_params.values(True, True), vae_lr),
            "qvalue": adam(loss.qvalue_network_params.values(True, True), critic_lr),
            "actor": adam(loss.actor_network_params.values(True, True), actor_lr),
        },
        target_net_updater=SoftUpdate(loss, tau=tau),
    )
