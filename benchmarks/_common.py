"""Shared helpers of the benchmark scripts (synthetic data, pipeline builders, timing).

Not a benchmark itself. The pipelines are built as ``prdc-train`` builds them: the
factories that the composed Hydra config names (``cfg.network``, ``cfg.loss``,
``cfg.optim``), called with that config's values, so that the scripts time the
defaults a user gets. The config is ``prdc-train``'s for :data:`TASK` (the D4RL
MuJoCo defaults) unless a script composes another task; a benchmark changes only
the values it compares, by name (:func:`build`'s ``loss_options``).
"""

from __future__ import annotations

import argparse
import copy
import functools
import os
import platform
import statistics
import sys
import types
from pathlib import Path

# TorchRL logs every storage it initialises at INFO; the tables are the output here.
os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402

# Make ``import prdc_torchrl`` work from a checkout without installing it.
_ROOT = Path(__file__).resolve().parent.parent
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

from prdc_torchrl.data import dataset_normalizer, load_dataset, make_replay_buffer  # noqa: E402

__all__ = [
    "BATCH", "REGIMES", "TASK", "add_threads_option", "build", "composed", "dataset_file",
    "dataset_normalizer", "factory", "fake_trainer", "make_networks", "make_replay_buffer",
    "machine_line", "median", "options", "perturbed_actions", "prdc_defaults", "print_table",
    "regime_actions", "rss_bytes", "search_defaults", "set_threads", "synthetic_dataset",
]

#: The task whose composed config gives the benchmarks' defaults (beta 2, alpha 2.5,
#: (256, 256) networks, backend auto, state_candidates 32, ...).
TASK = "hopper-medium-v2"
BATCH = 256  # the trainer's batch size in every config


# ---------------------------------------------------------------------------- config
@functools.lru_cache(maxsize=None)
def composed(algorithm: str = "prdc", task: str = TASK, overrides: tuple[str, ...] = ()):
    """``prdc-train``'s config for ``task`` and ``algorithm`` (cached: composing is slow)."""
    from prdc_torchrl.experiments.job import compose_config

    return compose_config([f"task={task}", f"algorithm={algorithm}", *overrides])


def options(node) -> dict:
    """A factory's keyword arguments from its config node (the ``_target_``/``_partial_``
    entries left out)."""
    from omegaconf import OmegaConf

    values = OmegaConf.to_container(node, resolve=True)
    return {k: v for k, v in values.items() if not k.startswith("_")}


def factory(node):
    """The function a config node's ``_target_`` names."""
    from hydra.utils import get_method

    return get_method(node._target_)


def prdc_defaults(task: str = TASK) -> dict:
    """The PRDC loss options of the composed config (beta, backend, state_candidates, ...)."""
    return options(composed("prdc", task).loss)


def search_defaults(task: str = TASK) -> dict:
    """The :class:`~prdc_torchrl.NearestNeighborTransform` keywords of the composed PRDC
    config (what ``prdc_torchrl.algorithms.prdc.make_loss`` passes it, device aside)."""
    loss = prdc_defaults(task)
    names = ("k", "k_mode", "backend", "kdtree_workers", "torch_threads", "chunk_size",
             "state_candidates")
    return {"beta": loss["beta"], **{name: loss[name] for name in names}}


# ---------------------------------------------------------------------------- threads
def add_threads_option(parser: argparse.ArgumentParser, default: int = 1) -> None:
    parser.add_argument("--threads", type=int, default=default,
                        help=f"torch intra-op threads of this process (default: {default})")


def set_threads(threads: int) -> int:
    """Sets torch's intra-op thread count; returns it, for the header."""
    if threads < 1:
        raise SystemExit(f"--threads must be >= 1, got {threads}")
    torch.set_num_threads(threads)
    return torch.get_num_threads()


# ---------------------------------------------------------------------------- data
def dataset_file(path: Path) -> tuple[str, TensorDict, object]:
    """A D4RL-format file named ``<task>.hdf5``: its task, its data and their state
    normaliser, as ``prdc-train`` makes them."""
    data = load_dataset(str(Path(path).resolve()))
    return Path(path).stem, data, dataset_normalizer(data["observation"])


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
    return perturbed_actions(dataset_action, {"near": 0.1, "mid": 0.3}[regime], generator)


def perturbed_actions(
    dataset_action: torch.Tensor, sigma: float, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Dataset actions + N(0, sigma^2) noise, clipped to [-1, 1] (the actor's tanh range)."""
    noise = torch.randn(dataset_action.shape, generator=generator, device=dataset_action.device)
    return (dataset_action + sigma * noise).clamp(-1.0, 1.0)


REGIMES = ("near", "mid", "far")


# ---------------------------------------------------------------------------- pipeline
def fake_trainer(loss) -> types.SimpleNamespace:
    """What ``TD3Stepper.step`` reads from a trainer (``clip_norm=None``: the configs')."""
    return types.SimpleNamespace(loss_module=loss, clip_norm=None, clip_grad_norm=True)


def make_networks(obs_dim: int, act_dim: int, normalizer, *, task: str = TASK) -> dict:
    """The networks of the composed config (``cfg.network``)."""
    node = composed("prdc", task).network
    return factory(node)(obs_dim, act_dim, normalizer, **options(node))


def build(
    data: TensorDict,
    algo: str,
    *,
    networks: dict | None = None,
    replay_buffer=None,
    normalizer=None,
    seed: int = 0,
    task: str = TASK,
    **loss_options,
):
    """One algorithm as ``prdc-train`` builds it: ``(loss, stepper, replay_buffer)``.

    ``algo`` is ``"prdc"`` (PRDCLoss, its NearestNeighborTransform attached to the
    buffer) or ``"td3bc"`` (TorchRL's TD3BCLoss): the config's ``algorithm`` option.
    The loss and the stepper (``TD3Stepper``) are the config's factories with its
    values, ``loss_options`` replacing some of the loss's (``backend="kdtree"``,
    ``state_candidates=16``, ``deactivate_vmap=False``, ...). The networks are a deep
    copy of ``networks`` when given (so that every arm starts from the same weights),
    else the config's, seeded with ``seed``.
    """
    cfg = composed(algo, task)
    if normalizer is None:
        normalizer = dataset_normalizer(data["observation"])
    if replay_buffer is None:
        replay_buffer = make_replay_buffer(data, device=data.device or "cpu")
    if networks is None:
        torch.manual_seed(seed)
        networks = make_networks(
            data["observation"].shape[-1], data["action"].shape[-1], normalizer, task=task
        )
    networks = copy.deepcopy(networks)
    values = options(cfg.loss)
    unknown = set(loss_options) - set(values)
    if unknown:
        raise TypeError(
            f"{algo}'s loss config has no option {sorted(unknown)}; it has {sorted(values)}"
        )
    values.update(loss_options)
    # TorchRL re-draws the twin critics when the loss expands the Q network to
    # num_qvalue_nets copies (the given critic's weights are not used): seed it, so
    # that every loss built with the same seed starts from the same critics.
    torch.manual_seed(seed)
    loss = factory(cfg.loss)(networks, replay_buffer, normalizer, **values)
    if getattr(loss, "neighbors", None) is not None:
        # The steps are timed with the state-candidate lists in place (they are built
        # beside the training, so a run's first steps go without them).
        loss.neighbors.wait()
    stepper = factory(cfg.optim)(loss, **options(cfg.optim))
    return loss, stepper, replay_buffer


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
        f"torch threads {torch.get_num_threads()}"
    )


def median(xs) -> float:
    return statistics.median(xs)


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
