r"""IQL: a Gaussian actor, twin critics and a value network on TorchRL's
:class:`~torchrl.objectives.IQLLoss`."""

from __future__ import annotations

from collections.abc import Sequence

from torch import optim
from torchrl.data import ReplayBuffer
from torchrl.envs import ObservationNorm
from torchrl.objectives import IQLLoss, SoftUpdate, ValueEstimators

from prdc_torchrl.modules import make_gaussian_actor, make_qvalue, make_state_value
from prdc_torchrl.trainers import IQLStepper, adam

__all__ = ["make_loss", "make_networks", "make_stepper"]


def make_networks(
    obs_dim: int,
    act_dim: int,
    normalizer: ObservationNorm,
    *,
    hidden: Sequence[int],
    log_std_bounds: Sequence[float],
) -> dict:
    r"""IQL's Gaussian actor (tanh mean), critic and state-value network on ``z(s)``."""
    return {
        "actor": make_gaussian_actor(
            obs_dim, act_dim, normalizer=normalizer, hidden=hidden, log_std_bounds=log_std_bounds
        ),
        "qvalue": make_qvalue(obs_dim, act_dim, normalizer=normalizer, hidden=hidden),
        "value": make_state_value(obs_dim, normalizer=normalizer, hidden=hidden),
    }


def make_loss(
    networks: dict,
    replay_buffer: ReplayBuffer,
    normalizer: ObservationNorm,
    action_spec=None,
    *,
    expectile: float,
    temperature: float,
    num_qvalue_nets: int,
    loss_function: str,
    gamma: float,
    deactivate_vmap: bool,
) -> IQLLoss:
    """TorchRL's :class:`~torchrl.objectives.IQLLoss` over ``networks`` with a TD(0) target."""
    loss = IQLLoss(
        networks["actor"], networks["qvalue"], networks["value"],
        num_qvalue_nets=num_qvalue_nets, loss_function=loss_function,
        temperature=temperature, expectile=expectile, deactivate_vmap=deactivate_vmap,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return loss


def make_stepper(
    loss: IQLLoss,
    *,
    actor_lr: float,
    critic_lr: float,
    value_lr: float,
    tau: float,
    actor_cosine_steps: int | None,
) -> IQLStepper:
    r"""Adam on IQL's actor, critics and value network.

    With ``actor_cosine_steps`` the actor's learning rate follows a cosine decay from
    ``actor_lr`` to 0 over that many steps; ``None`` keeps it constant.
    """
    actor_optimizer = adam(loss.actor_network_params.values(True, True), actor_lr)
    schedulers = {}
    if actor_cosine_steps is not None:
        schedulers["actor"] = optim.lr_scheduler.CosineAnnealingLR(
            actor_optimizer, T_max=int(actor_cosine_steps)
        )
    return IQLStepper(
        loss,
        {
            "value": adam(loss.value_network_params.values(True, True), value_lr),
            "qvalue": adam(loss.qvalue_network_params.values(True, True), critic_lr),
            "actor": actor_optimizer,
        },
        schedulers=schedulers,
        target_net_updater=SoftUpdate(loss, tau=tau),
    )
