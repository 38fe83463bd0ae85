r"""Behaviour cloning: the deterministic actor on TorchRL's :class:`~torchrl.objectives.BCLoss`."""

from __future__ import annotations

import warnings
from collections.abc import Sequence

from torchrl.data import ReplayBuffer
from torchrl.envs import ObservationNorm
from torchrl.objectives import BCLoss

from prdc_torchrl.modules import make_actor
from prdc_torchrl.trainers import BCStepper, adam

__all__ = ["make_loss", "make_networks", "make_stepper"]


def make_networks(
    obs_dim: int, act_dim: int, normalizer: ObservationNorm, *, hidden: Sequence[int]
) -> dict:
    """The deterministic actor, alone: BC has no critic."""
    return {"actor": make_actor(obs_dim, act_dim, normalizer=normalizer, hidden=hidden)}


def make_loss(
    networks: dict, replay_buffer: ReplayBuffer, normalizer: ObservationNorm, action_spec=None, *,
    loss_function: str
) -> BCLoss:
    """The regression of the dataset actions by ``networks["actor"]``."""
    with warnings.catch_warnings():
        # torchrl 0.15's BCLoss lacks the annotation of the target parameters that its
        # own convert_to_functional looks for; the loss has no target, nothing is wrong.
        warnings.filterwarnings("ignore", "The name target_actor_network_params", UserWarning)
        return BCLoss(networks["actor"], loss_function=loss_function)


def make_stepper(loss: BCLoss, *, lr: float) -> BCStepper:
    """Adam on the actor."""
    return BCStepper(loss, {"actor": adam(loss.actor_network_params.values(True, True), lr)})
