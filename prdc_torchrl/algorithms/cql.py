r"""CQL-SAC: a tanh-Gaussian actor and twin critics on TorchRL's
:class:`~torchrl.objectives.CQLLoss`."""

from __future__ import annotations

from collections.abc import Sequence

from torchrl.data import ReplayBuffer
from torchrl.envs import ObservationNorm
from torchrl.objectives import CQLLoss, SoftUpdate, ValueEstimators

from prdc_torchrl.modules import make_qvalue, make_tanh_normal_actor
from prdc_torchrl.trainers import CQLStepper, adam

__all__ = ["make_loss", "make_networks", "make_stepper"]


def make_networks(
    obs_dim: int, act_dim: int, normalizer: ObservationNorm, *, hidden: Sequence[int]
) -> dict:
    """CQL-SAC's tanh-Gaussian actor and critic, both reading ``z(s)``."""
    return {
        "actor": make_tanh_normal_actor(obs_dim, act_dim, normalizer=normalizer, hidden=hidden),
        "qvalue": make_qvalue(obs_dim, act_dim, normalizer=normalizer, hidden=hidden),
    }


def make_loss(
    networks: dict,
    replay_buffer: ReplayBuffer,
    normalizer: ObservationNorm,
    action_spec=None,
    *,
    min_q_weight: float,
    temperature: float,
    num_random: int,
    max_q_backup: bool,
    deterministic_backup: bool,
    with_lagrange: bool,
    lagrange_thresh: float,
    alpha_init: float,
    fixed_alpha: bool,
    target_entropy: str | float,
    loss_function: str,
    gamma: float,
    deactivate_vmap: bool,
) -> CQLLoss:
    """TorchRL's :class:`~torchrl.objectives.CQLLoss` over ``networks`` with a TD(0) target."""
    loss = CQLLoss(
        networks["actor"], networks["qvalue"],
        loss_function=loss_function, alpha_init=alpha_init, fixed_alpha=fixed_alpha,
        target_entropy=target_entropy, temperature=temperature, min_q_weight=min_q_weight,
        max_q_backup=max_q_backup, deterministic_backup=deterministic_backup,
        num_random=num_random, with_lagrange=with_lagrange, lagrange_thresh=lagrange_thresh,
        deactivate_vmap=deactivate_vmap,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return loss


def make_stepper(
    loss: CQLLoss,
    *,
    actor_lr: float,
    critic_lr: float,
    alpha_lr: float,
    alpha_prime_lr: float,
    tau: float,
) -> CQLStepper:
    r"""Adam on CQL's actor, critics, entropy temperature and (with Lagrange) :math:`\alpha'`.

    The temperature gets no optimiser when the loss has ``fixed_alpha``.
    """
    optimizers = {
        "actor": adam(loss.actor_network_params.values(True, True), actor_lr),
        "qvalue": adam(loss.qvalue_network_params.values(True, True), critic_lr),
    }
    if not loss.fixed_alpha:
        optimizers["alpha"] = adam([loss.log_alpha], alpha_lr)
    if loss.with_lagrange:
        optimizers["alpha_prime"] = adam([loss.log_alpha_prime], alpha_prime_lr)
    return CQLStepper(loss, optimizers, target_net_updater=SoftUpdate(loss, tau=tau))
