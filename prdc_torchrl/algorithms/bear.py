r"""BEAR-QL: a tanh-Gaussian actor, twin critics and the behaviour VAE on
:class:`~prdc_torchrl.objectives.BEARLoss`."""

from __future__ import annotations

from collections.abc import Sequence

from torchrl.data import ReplayBuffer
from torchrl.envs import ObservationNorm
from torchrl.objectives import SoftUpdate, ValueEstimators

from prdc_torchrl.modules import ConditionalVAE, make_qvalue, make_tanh_normal_actor
from prdc_torchrl.objectives import BEARLoss
from prdc_torchrl.trainers import BEARStepper, adam

__all__ = ["make_loss", "make_networks", "make_stepper"]


def make_networks(
    obs_dim: int,
    act_dim: int,
    normalizer: ObservationNorm,
    *,
    hidden: Sequence[int],
    vae_hidden: Sequence[int],
    vae_latent_dim: int | None,
) -> dict:
    """BEAR's tanh-Gaussian actor, critic and behaviour VAE, all reading ``z(s)``."""
    return {
        "actor": make_tanh_normal_actor(obs_dim, act_dim, normalizer=normalizer, hidden=hidden),
        "qvalue": make_qvalue(obs_dim, act_dim, normalizer=normalizer, hidden=hidden),
        "vae": ConditionalVAE(
            obs_dim, act_dim, normalizer=normalizer, latent_dim=vae_latent_dim,
            num_cells=list(vae_hidden),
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
    num_samples_mmd_match: int,
    lmbda: float,
    kernel: str,
    mmd_sigma: float,
    epsilon: float,
    alpha_init: float,
    log_alpha_bounds: Sequence[float],
    q_ensemble_reduction: str,
    loss_function: str,
    gamma: float,
    deactivate_vmap: bool,
) -> BEARLoss:
    """:class:`~prdc_torchrl.objectives.BEARLoss` over ``networks`` with a TD(0) target."""
    loss = BEARLoss(
        networks["actor"], networks["qvalue"], networks["vae"],
        num_qvalue_nets=num_qvalue_nets, num_samples_target=num_samples_target,
        num_samples_mmd_match=num_samples_mmd_match, lmbda=lmbda, kernel=kernel,
        mmd_sigma=mmd_sigma, epsilon=epsilon, alpha_init=alpha_init,
        log_alpha_bounds=tuple(float(b) for b in log_alpha_bounds),
        q_ensemble_reduction=q_ensemble_reduction, loss_function=loss_function,
        deactivate_vmap=deactivate_vmap,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return loss


def make_stepper(
    loss: BEARLoss,
    *,
    actor_lr: float,
    critic_lr: float,
    vae_lr: float,
    alpha_lr: float,
    tau: float,
    warmup_steps: int,
) -> BEARStepper:
    """Adam on BEAR's VAE, critics, actor and multiplier, stepped in the official order."""
    return BEARStepper(
        loss,
        {
            "vae": adam(loss.vae_network_params.values(True, True), vae_lr),
            "qvalue": adam(loss.qvalue_network_params.values(True, True), critic_lr),
            "actor": adam(loss.actor_network_params.values(True, True), actor_lr),
            "alpha": adam([loss.log_alpha], alpha_lr),
        },
        target_net_updater=SoftUpdate(loss, tau=tau),
        warmup_steps=warmup_steps,
    )
