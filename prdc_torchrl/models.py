r"""The networks of the official TD3+BC / PRDC code, as TensorDict modules.

Both networks read the raw observation and normalise it with the dataset's
:class:`~torchrl.envs.ObservationNorm` first, so the same normaliser serves the
neighbour index, the actor's input and evaluation (the evaluation env needs no
transform of its own) and is saved with the networks.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.envs import ObservationNorm

__all__ = ["make_actor", "make_qvalue", "normalized_input"]

_NORMALIZED_KEY = "observation_norm"


def normalized_input(normalizer: ObservationNorm | None, observation_key="observation"):
    r"""An :class:`~torchrl.envs.ObservationNorm` writing :math:`z(s)` to ``"observation_norm"``.

    The raw observation stays in the batch untouched, for the neighbour search. With
    ``normalizer=None`` the observation is copied as is.
    """
    if normalizer is None:
        loc, scale = torch.zeros(()), torch.ones(())
    else:
        loc, scale = normalizer.loc, normalizer.scale
    return ObservationNorm(
        loc=loc.clone(), scale=scale.clone(), in_keys=[observation_key],
        out_keys=[_NORMALIZED_KEY], standard_normal=True,
    )


def _mlp(in_dim: int, out_dim: int, hidden: Sequence[int]) -> list[nn.Module]:
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(in_dim, width), nn.ReLU()]
        in_dim = width
    layers.append(nn.Linear(in_dim, out_dim))
    return layers


class _ScaledTanh(nn.Module):
    def __init__(self, max_action: float) -> None:
        super().__init__()
        self.max_action = max_action

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.max_action * torch.tanh(x)


class _QValue(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int]) -> None:
        super().__init__()
        self.net = nn.Sequential(*_mlp(obs_dim + act_dim, 1, hidden))

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([observation, action], -1))


def make_actor(
    obs_dim: int,
    act_dim: int,
    *,
    normalizer: ObservationNorm | None,
    max_action: float = 1.0,
    hidden: Sequence[int] = (256, 256),
    observation_key="observation",
    action_key="action",
) -> TensorDictSequential:
    r"""The deterministic actor :math:`\pi(s) = a_{max} \tanh(\mathrm{MLP}(z(s)))`.

    Examples:
        >>> actor = make_actor(3, 2, normalizer=None, hidden=(8,))
        >>> from tensordict import TensorDict
        >>> actor(TensorDict(observation=torch.zeros(4, 3), batch_size=[4]))["action"].shape
        torch.Size([4, 2])
    """
    return TensorDictSequential(
        normalized_input(normalizer, observation_key),
        TensorDictModule(
            nn.Sequential(*_mlp(obs_dim, act_dim, hidden), _ScaledTanh(max_action)),
            [_NORMALIZED_KEY], [action_key],
        ),
    )


def make_qvalue(
    obs_dim: int,
    act_dim: int,
    *,
    normalizer: ObservationNorm | None,
    hidden: Sequence[int] = (256, 256),
    observation_key="observation",
    action_key="action",
) -> TensorDictSequential:
    r"""One critic :math:`Q(s, a) = \mathrm{MLP}(z(s) \oplus a)`; the loss makes the twin."""
    return TensorDictSequential(
        normalized_input(normalizer, observation_key),
        TensorDictModule(
            _QValue(obs_dim, act_dim, hidden),
            [_NORMALIZED_KEY, action_key], ["state_action_value"],
        ),
    )
