"""Shared helpers of the benchmark scripts (synthetic data, pipeline builders, timing).

Not a benchmark itself. Everything here uses the public factories of
:mod:`prdc_torchrl.pipeline`, so the scripts time the pipeline a user gets.
"""

from __future__ import annotations

import copy
import os
import platform
import statistics
import sys
import time
import types
from pathlib import Path

import torch
from tensordict import TensorDict

# Make ``import prdc_torchrl`` work from a checkout without installing it.
_ROOT = Path(__file__).resolve().parent.parent
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

from prdc_torchrl.neighbors import dataset_normalizer  # noqa: E402
from prdc_torchrl.pipeline import (  # noqa: E402
    make_networks,
    make_prdc_loss,
    make_replay_buffer,
    make_td3_stepper,
    make_td3bc_loss,
)

BETA = 2.0  # the paper's beta for MuJoCo tasks
ALPHA = 2.5
BATCH = 256


# ---------------------------------------------------------------------------- data
def synthetic_dataset(
    n: int,
    obs_dim: int = 17,
    act_dim: int = 6,
    *,
    episode_len: int = 1000,
    state_step: float = 0.05,
    action_rho: float = 0.95,
    action_noise: float = 0.3,
    seed: int = 0,
    device: str | torch.device = "cpu",
) -> TensorDict:
    r"""Trajectory-like offline data: random walks in state, smooth actions.

    ``n // episode_len`` episodes (the last one shorter when ``n`` is not a
    multiple). In each, ``s_0 ~ N(0, I)`` and ``s_{t+1} = s_t + N(0, state_step^2 I)``
    (a plain random walk). The behaviour policy is a fixed smooth function of the
    state plus temporally correlated noise: ``a_t = tanh(W s_t + action_noise * u_t)``
    with ``W ~ N(0, 1/obs_dim)`` and ``u`` a unit-variance AR(1) process
    (``u_{t+1} = action_rho u_t + sqrt(1 - action_rho^2) N(0, 1)``), so actions are
    smooth in time and a policy can learn to come near the data. Rewards are a fixed
    smooth function of state and action; no episode terminates, the last step of each
    episode is truncated.
    """
    g = torch.Generator().manual_seed(seed)
    episodes = -(-n // episode_len)
    shape = (episodes, episode_len + 1)
    s0 = torch.randn(episodes, 1, obs_dim, generator=g)
    steps = torch.randn(*shape, obs_dim, generator=g) * state_step
    steps[:, 0] = 0.0
    states = s0 + steps.cumsum(1)
    w = torch.randn(obs_dim, act_dim, generator=g) / obs_dim**0.5
    u = torch.empty(*shape, act_dim)
    u[:, 0] = torch.randn(episodes, act_dim, generator=g)
    noise = torch.randn(*shape, act_dim, generator=g) * (1 - action_rho**2) ** 0.5
    for t in range(1, episode_len + 1):
        u[:, t] = action_rho * u[:, t - 1] + noise[:, t]
    actions = torch.tanh(states[:, :-1] @ w + action_noise * u[:, :-1])
    obs = states[:, :-1].reshape(-1, obs_dim)[:n].contiguous()
    next_obs = states[:, 1:].reshape(-1, obs_dim)[:n].contiguous()
    act = actions.reshape(-1, act_dim)[:n].contiguous()
    reward = (obs[:, :1].tanh() - 0.1 * act.pow(2).sum(-1, keepdim=True)).float()
    truncated = torch.zeros(n, 1, dtype=torch.bool)
    truncated[episode_len - 1 :: episode_len] = True
    terminated = torch.zeros(n, 1, dtype=torch.bool)
    return TensorDict(
        observation=obs,
        action=act,
        next=TensorDict(
            observation=next_obs,
            reward=reward,
            done=truncated | terminated,
            terminated=terminated,
            truncated=truncated,
            batch_size=[n],
        ),
        batch_size=[n],
        device=device,
    )


def regime_actions(
    dataset_action: torch.Tensor, regime: str, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Query actions of a regime, for states whose dataset actions are given.

    ``near``: dataset action + N(0, 0.1^2); ``mid``: + N(0, 0.3^2); ``far``: uniform in
    [-1, 1]. Near and mid are clipped to [-1, 1] (the actor's tanh range).
    """
    if regime == "far":
        u = torch.rand(dataset_action.shape, generator=generator, device=dataset_action.device)
        return u * 2 - 1
    sigma = {"near": 0.1, "mid": 0.3}[regime]
    noise = torch.randn(dataset_action.shape, generator=generator, device=dataset_action.device)
    return (dataset_action + sigma * noise).clamp(-1.0, 1.0)


REGIMES = ("near", "mid", "far")


# ---------------------------------------------------------------------------- pipeline
def fake_trainer(loss) -> types.SimpleNamespace:
    """What PRDCOptimizationStepper.step reads from a trainer."""
    return types.SimpleNamespace(loss_module=loss, clip_norm=None)


def build(
    data: TensorDict,
    algo: str,
    *,
    backend: str = "auto",
    overlap_search: bool = False,
    kdtree_workers: int = 1,
    torch_threads: int = 1,
    networks: dict | None = None,
    replay_buffer=None,
    normalizer=None,
    seed: int = 0,
    deactivate_vmap: bool = True,
    state_candidates: int = 0,
):
    """One algorithm through our pipeline: ``(loss, stepper, replay_buffer)``.

    ``algo`` is ``"prdc"`` (PRDCLoss + NearestNeighborTransform attached to the
    buffer) or ``"td3bc"`` (TorchRL's TD3BCLoss). Both use ``make_networks`` (a deep
    copy of ``networks`` when given, so both start from the same weights) and
    ``make_td3_stepper`` (PRDCOptimizationStepper, fused Adam 3e-4, policy_freq 2).
    """
    if normalizer is None:
        normalizer = dataset_normalizer(data["observation"])
    if replay_buffer is None:
        replay_buffer = make_replay_buffer(data, device=data.device or "cpu")
    if networks is None:
        torch.manual_seed(seed)
        networks = make_networks(data["observation"].shape[-1], data["action"].shape[-1], normalizer)
    networks = copy.deepcopy(networks)
    # TorchRL re-draws the twin critics when the loss expands the Q network to
    # num_qvalue_nets copies (the given critic's weights are not used): seed it, so
    # that every loss built with the same seed starts from the same critics.
    torch.manual_seed(seed)
    if algo == "prdc":
        loss = make_prdc_loss(
            networks, replay_buffer, normalizer, alpha=ALPHA, beta=BETA, backend=backend,
            deactivate_vmap=deactivate_vmap, state_candidates=state_candidates,
            kdtree_workers=kdtree_workers, torch_threads=torch_threads,
        )
    elif algo == "td3bc":
        loss = make_td3bc_loss(
            networks, replay_buffer, normalizer, alpha=ALPHA, deactivate_vmap=deactivate_vmap
        )
    else:
        raise ValueError(algo)
    stepper = make_td3_stepper(loss, overlap_search=overlap_search)
    return loss, stepper, replay_buffer


def detach_transforms(replay_buffer) -> None:
    """Removes the transforms a previous ``build`` attached (each PRDC build appends one)."""
    from torchrl.envs import Compose

    replay_buffer._transform = Compose()


# ---------------------------------------------------------------------------- timing
def rss_bytes() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    return -1


def machine_line() -> str:
    load = os.getloadavg()
    return (
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"load avg {load[0]:.2f}/{load[1]:.2f}/{load[2]:.2f}; torch {torch.__version__}, "
        f"threads {torch.get_num_threads()}"
    )


def median(xs) -> float:
    return statistics.median(xs)


def timed(fn, *args, **kwargs) -> float:
    t0 = time.perf_counter()
    fn(*args, **kwargs)
    return time.perf_counter() - t0


def print_table(rows: list[dict], columns: list[str] | None = None, floatfmt: str = ".3g") -> None:
    if not rows:
        return
    columns = columns or list(rows[0].keys())

    def fmt(v):
        if isinstance(v, float):
            return format(v, floatfmt)
        return str(v)

    cells = [[fmt(r.get(c, "")) for c in columns] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(columns)]
    print("  ".join(c.rjust(w) for c, w in zip(columns, widths)))
    print("  ".join("-" * w for w in widths))
    for row in cells:
        print("  ".join(v.rjust(w) for v, w in zip(row, widths)))
