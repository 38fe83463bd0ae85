r"""Lineworld, the one-dimensional generalization benchmark of the PRDC paper.

The environment (:class:`LineworldEnv`, registered as ``"Lineworld-v0"`` by
importing :mod:`prdc_torchrl.envs`), the four offline datasets of the paper's
figure "Compositions of four lineworld datasets"
(:func:`make_lineworld_dataset`), and the plots used to inspect them and the
policies learned from them (:func:`plot_lineworld_datasets`,
:func:`plot_policy`).

Example:
    >>> data = make_lineworld_dataset("lineworld-superhard")
    >>> lineworld_composition(data)[98.0], lineworld_composition(data)[99.0]
    ((100, 0), (99, 1))
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict

STATE_LOW = 0.0
STATE_HIGH = 101.0
GOAL = 100.0
GOAL_REWARD = 100.0
MAX_EPISODE_STEPS = 105
SAMPLES_PER_STATE = 100
DATASET_NAMES = ("easy", "medium", "hard", "superhard")

PolicyFn = Callable[[torch.Tensor], torch.Tensor]


def goal_reached(next_state: Any, goal: float = GOAL, inclusive: bool = True) -> Any:
    r"""Whether a next state lies in the goal region.

    Written with comparison operators only so that the environment (NumPy)
    and the dataset builder (torch) share one definition of the goal.

    Args:
        next_state: A float, NumPy array or torch tensor of next states.
        goal: The goal boundary :math:`g`.
        inclusive: ``True`` for :math:`s' \ge g`, ``False`` for the paper's
            literal :math:`s' \in (g, 101]`, i.e. :math:`s' > g`.

    Returns:
        A boolean (or boolean array/tensor of the same shape).

    Example:
        >>> bool(goal_reached(100.0)), bool(goal_reached(100.0, inclusive=False))
        (True, False)
    """
    return next_state >= goal if inclusive else next_state > goal


class LineworldEnv(gym.Env[np.ndarray, np.ndarray]):
    r"""The deterministic lineworld of the PRDC paper.

    The state is a position on :math:`[0, 101]`, the action a displacement
    on :math:`[-1, 1]`:

    .. math::

        s_0 \sim \mathcal{U}[0, 1], \qquad
        s_{t+1} = \operatorname{clip}\bigl(s_t + \operatorname{clip}(a_t, -1, 1),
        0, 101\bigr), \qquad
        r_t = 100 \cdot \mathbb{1}[s_{t+1} \in \mathcal{G}].

    Reaching the goal region :math:`\mathcal{G}` terminates the episode
    (``terminated=True``, reward 100); every other step is rewarded 0. The
    episode is truncated (``truncated=True``) by the environment's own step
    counter on the ``max_episode_steps``-th step (105 by default) unless
    that step reached the goal, in which case only ``terminated`` is set.
    No :class:`~gymnasium.wrappers.TimeLimit` is involved, so
    ``spec.max_episode_steps`` is ``None`` and the horizon is identical
    whether the environment is built directly or via :func:`gymnasium.make`.
    Always stepping :math:`+1` from :math:`s_0 \in [0, 1)` reaches
    :math:`s = 100` on exactly the 100th step, well within the horizon.

    **The goal boundary.** The paper defines the goal as "its state falls at
    :math:`(100, 101]`", i.e. :math:`\mathcal{G} = \{s' > 100\}`. Its
    datasets, however, contain only integer states and actions
    :math:`\pm 1`, so the only transitions with :math:`s' > 100` are
    :math:`100 \xrightarrow{+1} 101`; the odd states :math:`1, 3, \dots, 99`
    of lineworld-medium and -hard reach at most :math:`99 + 1 = 100`, and
    in lineworld-superhard state 100 only carries action :math:`-1`. Under
    that strict reading lineworld-medium, -hard and -superhard contain no
    rewarded transition at all, so no offline method could learn to move
    right from them, contradicting the paper's results. Hence the goal is a
    constructor argument:

    * ``inclusive=True`` (default): :math:`\mathcal{G} = \{s' \ge
      \mathrm{goal}\}`. Rewarded dataset transitions are: easy 198 (99 at
      :math:`99 \to 100`, 99 at :math:`100 \to 101`), medium 50, hard 1,
      superhard 1 (each at :math:`99 \to 100`).
    * ``inclusive=False``: the literal :math:`\mathcal{G} = \{s' >
      \mathrm{goal}\}`. Rewarded transitions: easy 99 (at
      :math:`100 \to 101`), medium 0, hard 0, superhard 0.

    Under the inclusive reading the datasets' transitions out of state 100
    start inside the goal region, a state an online episode never leaves
    from; they are kept because the paper's figure lists them.

    Args:
        goal: The goal boundary.
        inclusive: Whether reaching exactly ``goal`` counts (see above).
        max_episode_steps: Steps after which the episode is truncated.

    Example:
        >>> env = LineworldEnv()
        >>> obs, info = env.reset(seed=0, options={"state": 99.0})
        >>> obs, reward, terminated, truncated, info = env.step(
        ...     np.array([1.0], dtype=np.float32))
        >>> obs, reward, terminated, truncated
        (array([100.], dtype=float32), 100.0, True, False)
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        goal: float = GOAL,
        inclusive: bool = True,
        max_episode_steps: int = MAX_EPISODE_STEPS,
    ) -> None:
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        self.goal = float(goal)
        self.inclusive = bool(inclusive)
        self.max_episode_steps = int(max_episode_steps)
        self.observation_space = gym.spaces.Box(
            STATE_LOW, STATE_HIGH, shape=(1,), dtype=np.float32
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._state = np.zeros(1, dtype=np.float32)
        self._elapsed_steps = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        r"""Start an episode.

        Args:
            seed: Seeds the environment's ``np_random``.
            options: ``{"state": s}`` starts at ``s`` in :math:`[0, 101]`
                instead of :math:`\mathcal{U}[0, 1]` (to probe the dynamics
                from a chosen state).

        Returns:
            The initial observation (float32, shape ``(1,)``) and an empty info.

        Raises:
            ValueError: If ``options["state"]`` lies outside :math:`[0, 101]`.
        """
        super().reset(seed=seed)
        if options is not None and "state" in options:
            start = float(options["state"])
            if not STATE_LOW <= start <= STATE_HIGH:
                raise ValueError(f"start state must lie in [0, 101], got {start}")
        else:
            start = self.np_random.uniform(0.0, 1.0)
        self._state = np.array([start], dtype=np.float32)
        self._elapsed_steps = 0
        return self._state.copy(), {}

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        r"""Move by the clipped action.

        Args:
            action: Array of shape ``(1,)``; values outside :math:`[-1, 1]`
                are clipped rather than rejected, as policies with unbounded
                outputs are common.

        Returns:
            ``(observation, reward, terminated, truncated, info)``.
        """
        move = np.clip(np.asarray(action, dtype=np.float32).reshape(1), -1.0, 1.0)
        # Clip in float32 so that the observation is the state itself.
        self._state = np.clip(self._state + move, STATE_LOW, STATE_HIGH).astype(np.float32)
        self._elapsed_steps += 1
        terminated = bool(goal_reached(self._state[0], self.goal, self.inclusive))
        truncated = not terminated and self._elapsed_steps >= self.max_episode_steps
        reward = GOAL_REWARD if terminated else 0.0
        return self._state.copy(), reward, terminated, truncated, {}


def _dataset_name(name: str) -> str:
    short = name.removeprefix("lineworld-")
    if short not in DATASET_NAMES:
        raise ValueError(
            f"unknown lineworld dataset {name!r}; expected one of "
            f"{DATASET_NAMES} (optionally prefixed with 'lineworld-')"
        )
    return short


def _dataset_counts(name: str) -> list[tuple[int, int, int]]:
    """``(state, #action -1, #action +1)`` per listed state, from the paper's figure."""
    all_states = range(0, 101)
    odd_states = range(1, 100, 2)
    if name == "easy":
        return [(s, 1, 99) for s in all_states]
    if name == "medium":
        return [(s, 50, 50) for s in odd_states]
    if name == "hard":
        return [(s, 99, 1) for s in odd_states]
    return [(s, 99, 1) if s % 2 else (s, SAMPLES_PER_STATE, 0) for s in all_states]


def make_lineworld_dataset(name: str, seed: int = 0, *, inclusive: bool = True) -> TensorDict:
    r"""Build one of the paper's four lineworld datasets.

    Every listed state holds 100 single-step transitions with actions
    exactly :math:`\pm 1` in the ratio given by the paper's figure:

    ========== ======================== ==========================================
    dataset    states                   action :math:`-1 : +1` per state
    ========== ======================== ==========================================
    easy       :math:`0, 1, \dots, 100` 1 : 99
    medium     :math:`1, 3, \dots, 99`  50 : 50
    hard       :math:`1, 3, \dots, 99`  99 : 1
    superhard  :math:`0, 1, \dots, 100` odd states 99 : 1, even states 100 : 0
    ========== ======================== ==========================================

    Next states, rewards and terminations follow :class:`LineworldEnv`
    with the default goal of 100 and the given ``inclusive`` reading (see
    that class for why the reading matters). As every row is an isolated
    transition, each row is its own episode: ``"episode"`` is
    :math:`0, \dots, N-1` before shuffling.

    Args:
        name: ``"easy"``, ``"medium"``, ``"hard"`` or ``"superhard"``,
            optionally prefixed with ``"lineworld-"``.
        seed: Seeds the row shuffle only; the composition is exact for
            every seed.
        inclusive: Goal reading used for rewards and terminations.

    Returns:
        A flat TensorDict of batch size ``[N]`` (N = 10100 for easy and
        superhard, 5000 for medium and hard) with ``"observation"``,
        ``"action"``, ``("next", "observation")``, ``("next", "reward")``
        (float32 ``[N, 1]``), ``("next", "done")``, ``("next", "terminated")``,
        ``("next", "truncated")`` (bool ``[N, 1]``, ``done == terminated``,
        ``truncated`` all ``False``) and ``"episode"`` (int64 ``[N]``).

    Raises:
        ValueError: For an unknown ``name``.

    Example:
        >>> data = make_lineworld_dataset("hard")
        >>> data.batch_size
        torch.Size([5000])
        >>> int(data["next", "terminated"].sum())
        1
    """
    counts = _dataset_counts(_dataset_name(name))
    states = [float(s) for s, n_minus, n_plus in counts for _ in range(n_minus + n_plus)]
    actions = [a for _, n_minus, n_plus in counts for a in [-1.0] * n_minus + [1.0] * n_plus]
    generator = torch.Generator().manual_seed(seed)
    order = torch.randperm(len(states), generator=generator)
    observation = torch.tensor(states, dtype=torch.float32)[order].unsqueeze(-1)
    action = torch.tensor(actions, dtype=torch.float32)[order].unsqueeze(-1)
    next_observation = (observation + action).clamp(STATE_LOW, STATE_HIGH)
    terminated = goal_reached(next_observation, GOAL, inclusive)
    n = observation.shape[0]
    return TensorDict(
        {
            "observation": observation,
            "action": action,
            "episode": torch.arange(n, dtype=torch.int64),
            "next": {
                "observation": next_observation,
                "reward": terminated.to(torch.float32) * GOAL_REWARD,
                "done": terminated.clone(),
                "terminated": terminated,
                "truncated": torch.zeros_like(terminated),
            },
        },
        batch_size=[n],
    )


def lineworld_composition(data: TensorDict) -> dict[float, tuple[int, int]]:
    r"""Count the negative and positive actions taken at each state.

    Args:
        data: A TensorDict with ``"observation"`` and ``"action"`` of shape
            ``[N, 1]`` (e.g. from :func:`make_lineworld_dataset`).

    Returns:
        ``{state: (#action < 0, #action > 0)}`` for every state present,
        in increasing state order.

    Example:
        >>> lineworld_composition(make_lineworld_dataset("medium"))[1.0]
        (50, 50)
    """
    observation = data["observation"].reshape(-1)
    action = data["action"].reshape(-1)
    states, inverse = torch.unique(observation, return_inverse=True)
    n_minus = torch.bincount(inverse[action < 0], minlength=states.numel())
    n_plus = torch.bincount(inverse[action > 0], minlength=states.numel())
    return {
        s: (m, p) for s, m, p in zip(states.tolist(), n_minus.tolist(), n_plus.tolist())
    }


def plot_lineworld_datasets(path: str) -> None:
    r"""Plot the four dataset compositions like the paper's figure.

    One panel per dataset; for each state a stacked bar of the number of
    :math:`-1` (red) and :math:`+1` (blue) actions.

    Args:
        path: Where to write the PNG.
    """
    from matplotlib.figure import Figure

    # A bare Figure renders through Agg without touching pyplot's global
    # backend, which the caller (or another test) may have configured.
    fig = Figure(figsize=(12, 7), layout="constrained")
    for ax, name in zip(fig.subplots(2, 2).flat, DATASET_NAMES):
        composition = lineworld_composition(make_lineworld_dataset(name))
        states = list(composition)
        n_minus = [m for m, _ in composition.values()]
        n_plus = [p for _, p in composition.values()]
        ax.bar(states, n_minus, width=0.8, color="tab:red", label="action $-1$")
        ax.bar(states, n_plus, width=0.8, bottom=n_minus, color="tab:blue", label="action $+1$")
        ax.set_title(f"lineworld-{name}")
        ax.set_xlim(STATE_LOW - 1.0, STATE_HIGH)
        ax.set_ylim(0, SAMPLES_PER_STATE * 1.05)
        ax.set_xlabel("state")
        ax.set_ylabel("samples")
    # One shared legend above the panels: inside, it would hide the bars.
    fig.legend(*ax.get_legend_handles_labels(), loc="outside upper center", ncols=2)
    fig.savefig(path, dpi=100)


def plot_policy(
    policy_fn: PolicyFn | Mapping[str, PolicyFn],
    path: str,
    title: str = "",
    num_points: int = 1011,
) -> None:
    r"""Plot a policy's action against the state over :math:`[0, 101]`.

    Args:
        policy_fn: A callable mapping float32 states ``[K, 1]`` (CPU) to
            actions ``[K, 1]``, or ``{label: callable}`` for several curves.
            Called under :func:`torch.no_grad`.
        path: Where to write the PNG.
        title: Figure title.
        num_points: Number of evenly spaced states evaluated.
    """
    from matplotlib.figure import Figure

    policies = policy_fn if isinstance(policy_fn, Mapping) else {"policy": policy_fn}
    states = torch.linspace(STATE_LOW, STATE_HIGH, num_points, dtype=torch.float32).unsqueeze(-1)
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.subplots()
    with torch.no_grad():
        for label, fn in policies.items():
            actions = torch.as_tensor(fn(states)).detach().cpu().reshape(-1)
            ax.plot(states.reshape(-1).numpy(), actions.numpy(), label=label)
    ax.set_xlim(STATE_LOW, STATE_HIGH)
    ax.set_ylim(-1.1, 1.1)
    ax.set_xlabel("state")
    ax.set_ylabel("action")
    ax.set_title(title)
    if len(policies) > 1:
        ax.legend()
    fig.savefig(path, dpi=100)
