r"""The dataset's state normaliser, shared by the networks, the index and evaluation."""

from __future__ import annotations

import torch
from tensordict.utils import NestedKey
from torchrl.data import ReplayBuffer
from torchrl.data.replay_buffers.storages import Storage
from torchrl.envs import ObservationNorm

__all__ = ["OBS_STD_EPS", "dataset_normalizer"]

#: Added to the observation standard deviation: sfujim/TD3_BC ``utils.py``,
#: ``ReplayBuffer.normalize_states(eps=1e-3)``, which the official PRDC code builds on.
OBS_STD_EPS = 1e-3


def dataset_normalizer(
    observation: torch.Tensor | ReplayBuffer | Storage,
    *,
    eps: float = OBS_STD_EPS,
    in_keys: list[NestedKey] | None = None,
    observation_key: NestedKey = "observation",
) -> ObservationNorm:
    r"""Builds the dataset's state normaliser :math:`z(s) = (s - \mu) / (\sigma + \epsilon)`.

    This is the normaliser of the official PRDC (and TD3+BC) code: the mean and the
    (population, as NumPy's ``std``) standard deviation over the whole dataset, with
    :math:`\epsilon = 10^{-3}` added to the standard deviation. The returned
    :class:`~torchrl.envs.ObservationNorm` can be shared by the actor input, the
    evaluation environment and :class:`~prdc_torchrl.NearestNeighborTransform`.

    Args:
        observation (torch.Tensor, ReplayBuffer or Storage): all dataset observations,
            shape ``[N, obs_dim]``, or the replay buffer (or storage) that holds the
            dataset, e.g. a :class:`~torchrl.data.datasets.D4RLExperienceReplay`: its
            ``observation_key`` entry is read from the storage, transforms left out.

    Keyword Args:
        eps (float): added to the standard deviation. Defaults to ``1e-3``.
        in_keys (list of NestedKey, optional): the keys the normaliser reads when used
            as a transform. Defaults to ``["observation", ("next", "observation")]``.
        observation_key (NestedKey): the entry read from a buffer or storage. Defaults
            to ``"observation"``.

    Returns:
        an :class:`~torchrl.envs.ObservationNorm` with ``standard_normal=True``.

    Examples:
        >>> obs = torch.tensor([[0.0], [2.0]])
        >>> norm = dataset_normalizer(obs)
        >>> norm.loc, norm.scale
        (tensor([1.]), tensor([1.0010]))
    """
    if isinstance(observation, ReplayBuffer):
        observation = observation.storage
    if isinstance(observation, Storage):
        # Read the storage, not the buffer: ``rb[:]`` runs the buffer's transforms.
        observation = observation[0 : len(observation)].get(observation_key)
        observation = observation.reshape(-1, observation.shape[-1])
    if observation.ndim != 2 or observation.shape[0] < 2:
        raise ValueError(
            "dataset_normalizer expects observations of shape [N, obs_dim] with N >= 2, "
            f"got {tuple(observation.shape)}."
        )
    observation = observation.to(torch.float64)
    loc = observation.mean(0)
    scale = observation.std(0, correction=0) + eps
    if in_keys is None:
        in_keys = ["observation", ("next", "observation")]
    return ObservationNorm(
        loc=loc.to(torch.float32),
        scale=scale.to(torch.float32),
        in_keys=in_keys,
        standard_normal=True,
    )
