r"""AWAC, CORL's variant: a Gaussian actor and twin critics on
:class:`~prdc_torchrl.objectives.AWACLoss`."""

from __future__ import annotations

from collections.abc import Sequence

from torchrl.data import ReplayBuffer
from torchrl.envs import ObservationNorm
from torchrl.objectives import SoftUpdate, ValueEstimators

from prdc_torchrl.modules import make_qvalue
from prdc_torchrl.modules.awac import make_awac_actor
from prdc_torchrl.objectives import AWACLoss
from prdc_torchrl.trainers import AWACStepper, adam

__all__ = ["make_loss", "make_networks", "make_stepper"]


def make_networks(
    obs_dim: int,
    act_dim: int,
    normalizer: ObservationNorm,
    *,
    hidden: Sequence[int],
    log_std_bounds: Sequence[float],
) -> dict:
    """AWAC's Gaussian actor and critic, both reading ``z(s)``."""
    return {
        "actor": make_awac_actor(
            obs_dim, act_dim, normalizer=normalizer, num_cells=hidden,
            log_std_bounds=tuple(float(b) for b in log_std_bounds),
        ),
        "qvalue": make_qvalue(obs_dim, act_dim, normalizer=normalizer, hidden=hidden),
    }


def make_loss(
    networks: dict,
    replay_buffer: ReplayBuffer,
    normalizer: ObservationNorm,
    action_spec=None,
    *,
    num_qvalue_nets: int,
    awac_lambda: float,
    exp_adv_max: float,
    loss_function: str,
    gamma: float,
    deactivate_vmap: bool,
) -> AWACLoss:
    """:class:`~prdc_torchrl.objectives.AWACLoss` over ``networks`` with a TD(0) target."""
    box = {} if action_spec is None else {
        "action_low": action_spec.space.low, "action_high": action_spec.space.high}
    loss = AWACLoss(
        networks["actor"], networks["qvalue"], **box, num_qvalue_nets=num_qvalue_nets,
        awac_lambda=awac_lambda, exp_adv_max=exp_adv_max, loss_function=loss_function,
        deactivate_vmap=deactivate_vmap,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return loss


def make_stepper(loss: AWACLoss, *, actor_lr: float, critic_lr: float, tau: float) -> AWACStepper:
    """Adam on AWAC's critics and actor, stepped in CORL's order."""
    return AWACStepper(
        loss,
        {
            "qvalue": adam(loss.qvalue_network_params.values(True, True), critic_lr),
            "actor": adam(loss.actor_network_params.values(True, True), actor_lr),
        },
        target_net_updater=SoftUpdate(loss, tau=tau),
    )
