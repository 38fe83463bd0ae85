r"""PRDC: TD3's networks and update order, and :class:`~prdc_torchrl.PRDCLoss` with the
neighbour index attached to the dataset's replay buffer."""

from __future__ import annotations

from torchrl.data import ReplayBuffer
from torchrl.envs import ObservationNorm

from prdc_torchrl.algorithms.common import action_box
from prdc_torchrl.objectives import PRDCLoss
from prdc_torchrl.transforms import NearestNeighborTransform

__all__ = ["make_loss"]


def make_loss(
    networks: dict,
    replay_buffer: ReplayBuffer,
    normalizer: ObservationNorm,
    action_spec=None,
    *,
    alpha: float,
    beta: float,
    k: int,
    k_mode: str,
    backend: str,
    kdtree_workers: int,
    torch_threads: int,
    chunk_size: int | None,
    state_candidates: int,
    cache_dir: str | None,
    policy_noise: float,
    noise_clip: float,
    loss_function: str,
    gamma: float,
    deactivate_vmap: bool,
) -> PRDCLoss:
    """The PRDC loss, its :class:`~prdc_torchrl.NearestNeighborTransform` attached to
    ``replay_buffer``, with a TD(0) target of discount ``gamma``."""
    neighbors = NearestNeighborTransform(
        beta, normalizer=normalizer, k=k, k_mode=k_mode, backend=backend,
        device=replay_buffer.storage.device, kdtree_workers=kdtree_workers,
        torch_threads=torch_threads, chunk_size=chunk_size, state_candidates=state_candidates,
        cache_dir=cache_dir,
    ).attach(replay_buffer)
    loss = PRDCLoss(
        networks["actor"], networks["qvalue"], neighbors=neighbors, **action_box(action_spec),
        alpha=alpha, policy_noise=policy_noise, noise_clip=noise_clip,
        loss_function=loss_function, deactivate_vmap=deactivate_vmap,
    )
    loss.make_value_estimator(gamma=gamma)
    return loss
