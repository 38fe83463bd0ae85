r"""Per-task facts used by evaluation: Gymnasium env, D4RL reference scores, adapters.

Every task of ``conf/task/`` has a :class:`TaskSpec` in :data:`TASKS`. Its
``ref_min_score`` / ``ref_max_score`` are D4RL's ``REF_MIN_SCORE`` /
``REF_MAX_SCORE`` (``d4rl/infos.py``; the locomotion ``-v2`` and Adroit ``-v1``
entries are copied there from the ``-v0`` ones), turned into scores by
:func:`normalized_score`. :func:`make_eval_env` builds the TorchRL env a trained
policy is evaluated in, the closest Gymnasium version of the env D4RL recorded the
dataset in; ``TaskSpec.note`` says which one and why.

The D4RL datasets come from gym/mujoco-py envs that Gymnasium no longer ships. The
Gymnasium-Robotics ports of the maze and Adroit envs differ from them in ways that
would silently break a policy trained on the D4RL data, so each of those families
gets a small :class:`gymnasium.Wrapper` that restores D4RL's observation layout and
frame, start and goal distributions, reward and termination (the ``obs_adapter`` of
its spec):

* ``"antmaze"`` (:class:`D4RLAntMaze`): D4RL's 29-dim ``concat(qpos[:15], qvel[:14])``
  (x, y first) in D4RL's frame, D4RL's maze and goal, and D4RL's ant model
  (Gymnasium's ant has 5x the torque at half the time step).
* ``"maze2d"`` (:class:`D4RLMaze2d`): D4RL's ``(x, y, vx, vy)`` in D4RL's
  frame, which is the maze transposed.
* ``"adroit"`` (:class:`D4RLAdroit`): D4RL's reward (Gymnasium-Robotics 1.4.2
  flipped the sign of one term) and D4RL's pen termination.

There is no evaluation env for the kitchen tasks (see :func:`make_gym_env`).

Example:
    >>> normalized_score("hopper-medium-v2", TASKS["hopper-medium-v2"].ref_max_score)
    100.0
    >>> env = make_eval_env("lineworld-superhard", seed=0)
    >>> env.observation_spec["observation"].shape, env.action_spec.shape
    (torch.Size([1]), torch.Size([1]))
"""

from __future__ import annotations

import difflib
import re
import warnings
from dataclasses import dataclass
from typing import Any, TypeVar

import gymnasium as gym
import numpy as np
import torch
from torchrl.envs import DoubleToFloat, EnvBase, GymWrapper, TransformedEnv

__all__ = [
    "TASKS",
    "D4RLAdroit",
    "D4RLAntMaze",
    "D4RLMaze2d",
    "TaskSpec",
    "close_task_names",
    "goal_reward",
    "make_eval_env",
    "make_gym_env",
    "normalized_score",
]

Score = TypeVar("Score", float, torch.Tensor)

_ROBOTICS_HINT = 'pip install -e ".[robotics]"'


@dataclass(frozen=True)
class TaskSpec:
    r"""What evaluation needs to know about one task.

    Attributes:
        name: The task name, also the stem of its ``conf/task/<name>.yaml``.
        env_id: The Gymnasium id :func:`make_gym_env` builds.
        ref_min_score: D4RL's ``REF_MIN_SCORE`` (a random policy's return).
        ref_max_score: D4RL's ``REF_MAX_SCORE`` (an expert's return).
        obs_adapter: The wrapper restoring the dataset's observation layout (and
            D4RL's reward and resets): ``"antmaze"``, ``"maze2d"``, ``"adroit"``;
            ``None`` where the env is used as is (locomotion, lineworld) or there is
            no evaluation env (kitchen).
        note: Which Gymnasium env version is used and why.
    """

    name: str
    env_id: str
    ref_min_score: float
    ref_max_score: float
    obs_adapter: str | None
    note: str


# ----------------------------------------------------------------------------- D4RL facts

# D4RL's REF_MIN_SCORE / REF_MAX_SCORE (d4rl/infos.py), per environment.
_LOCOMOTION_REF = {
    "halfcheetah": (-280.178953, 12135.0),
    "hopper": (-20.272305, 3234.3),
    "walker2d": (1.629008, 4592.3),
}
_MAZE2D_REF = {"umaze": (23.85, 161.86), "medium": (13.13, 277.39), "large": (6.7, 273.99)}
_ADROIT_REF = {
    "pen": (96.262799, 3076.8331017826877),
    "hammer": (-274.856578, 12794.134825156867),
    "door": (-56.512833, 2880.5693087298737),
    "relocate": (-6.425911, 4233.877797728884),
}
_ANTMAZE_REF = (0.0, 1.0)
_KITCHEN_REF = (0.0, 4.0)

# D4RL's maze maps ("#" wall, "O" free, "R" start, "G" goal) as D4RL indexes them,
# with the horizon (max_episode_steps) of the task. AntMaze evaluates every dataset
# of a size in the same single-goal maze (d4rl/locomotion/maze_env.py *_MAZE_TEST).
_ANTMAZE_LAYOUTS = {
    "umaze": (("#####", "#ROO#", "###O#", "#GOO#", "#####"), 700),
    "medium": (
        (
            "########",
            "#RO##OO#",
            "#OO#OOO#",
            "##OOO###",
            "#OO#OOO#",
            "#O#OO#O#",
            "#OOO#OG#",
            "########",
        ),
        1000,
    ),
    "large": (
        (
            "############",
            "#ROOO#OOOOO#",
            "#O##O#O#O#O#",
            "#OOOOOO#OOO#",
            "#O####O###O#",
            "#OO#O#OOOOO#",
            "##O#O#O#O###",
            "#OO#OOO#OGO#",
            "############",
        ),
        1000,
    ),
}
# d4rl/pointmaze/maze_model.py U_MAZE, MEDIUM_MAZE, LARGE_MAZE (maze2d-*-v1).
_MAZE2D_LAYOUTS = {
    "umaze": (("#####", "#GOO#", "###O#", "#OOO#", "#####"), 300),
    "medium": (
        (
            "########",
            "#OO##OO#",
            "#OO#OOO#",
            "##OOO###",
            "#OO#OOO#",
            "#O#OO#O#",
            "#OOO#OG#",
            "########",
        ),
        600,
    ),
    "large": (
        (
            "############",
            "#OOOO#OOOOO#",
            "#O##O#O#O#O#",
            "#OOOOOO#OOO#",
            "#O####O###O#",
            "#OO#O#OOOOO#",
            "##O#O#O#O###",
            "#OO#OOO#OGO#",
            "############",
        ),
        800,
    ),
}
# D4RL's Adroit horizons (hand_manipulation_suite MAX_STEPS).
_ADROIT_HORIZON = {"pen": 100, "hammer": 200, "door": 200, "relocate": 200}

_ROBOTICS_VERSION_NOTE = f"Gymnasium-Robotics 1.4.2 (the newest on PyPI; {_ROBOTICS_HINT})"
_LOCOMOTION_NOTE = (
    "{env}-v4: D4RL's -v2 datasets were recorded in gym's mujoco-py {env}-v3, which "
    "Gymnasium 1.4 no longer has. {env}-v4 is the same model, {obs}-dim observation "
    "and reward on the new mujoco bindings; -v5 changes the reward (the healthy "
    "reward is only paid while healthy{extra}), which would bias returns against "
    "D4RL's reference scores. Gymnasium flags -v4 as out of date; that one "
    "DeprecationWarning is filtered."
)
_ANTMAZE_NOTE = (
    "AntMaze_{size}-v5 of {robotics}, with D4RL's antmaze-{maze}-v2 eval maze "
    "(one goal cell, shared by -play and -diverse), flipped upside down because "
    "Gymnasium-Robotics puts row 0 at the top (+y) where D4RL puts it at y=0. The "
    "'antmaze' adapter returns D4RL's 29-dim obs (ant qpos[:15] then qvel[:14], x,y "
    "first) in D4RL's frame (start cell at the origin), resets the ant at the start "
    "cell with D4RL's qpos U(-0.1, 0.1) and qvel 0.1*N(0, 1) noise, draws D4RL's goal "
    "(goal cell + U(0, 1) + U(0, 0.5) per axis) every reset, pays reward 1 and "
    "terminates within 0.5 of it (Gymnasium-Robotics: 0.45), and sets D4RL's ant "
    "model (time step 0.02, torque 30*action, contact solimp 0.8 0.8 0.01; Gymnasium's "
    "ant has 0.01 and 150*action). Horizon {horizon}. Exact trajectories still differ "
    "(MuJoCo 4 vs the MuJoCo 2.1 of mujoco-py)."
)
_MAZE2D_NOTE = (
    "PointMaze_{size}-v3 of {robotics}, with D4RL's maze2d-{maze} maze, rotated by 90 "
    "degrees because D4RL's x is the maze row and its y the column. The 'maze2d' "
    "adapter returns D4RL's (x, y, vx, vy) in D4RL's frame (particle coordinates: "
    "cell (row, col) centred at (row - 0.2, col - 0.2)), resets at a uniform free or "
    "goal cell with D4RL's U(-0.1, 0.1) position and 0.1*N(0, 1) velocity noise "
    "(Gymnasium-Robotics: no noise, never the goal cell), keeps D4RL's fixed target "
    "(the goal cell, no noise) and pays reward 1 within 0.5 of it at every step, "
    "never terminating. Same point-mass model. Horizon {horizon}."
)
_ADROIT_NOTE = (
    "AdroitHand{env}-v1 of {robotics}, the port of D4RL's hand_dapg env, whose "
    "observation ({obs} dims) is D4RL's. {fix} Horizon {horizon}, D4RL's."
)
_ADROIT_FIXES = {
    "pen": (
        "Same reward; the 'adroit' adapter restores D4RL's termination when the pen "
        "drops (height < 0.075), which Gymnasium-Robotics removed."
    ),
    **{
        env: (
            "Gymnasium-Robotics 1.2.1-1.4.2 flipped the sign of the hand-to-{obj} "
            "distance term (+0.1*d instead of D4RL's -0.1*d); the 'adroit' adapter "
            "restores D4RL's reward."
        ).format(obj=obj)
        for env, obj in (("hammer", "hammer"), ("door", "handle"), ("relocate", "object"))
    },
}
_ADROIT_OBS = {"pen": 45, "hammer": 46, "door": 39, "relocate": 39}
_KITCHEN_NOTE = (
    "No evaluation env. FrankaKitchen-v1 of Gymnasium-Robotics 1.4.2, the only "
    "Gymnasium port of D4RL's kitchen, cannot be built with mujoco 4 (see "
    "make_gym_env), and D4RL's 60-dim observation (robot qpos 9 + object qpos 21 + "
    "30-dim task goal) would need an adapter that could not be checked against a "
    "real instance."
)
_KITCHEN_ERROR = (
    "{task}: no evaluation env. What is missing: (1) a FrankaKitchen-v1 that builds "
    "with the installed mujoco: Gymnasium-Robotics 1.4.2 fails with an "
    "AssertionError in gymnasium_robotics.utils.mujoco_utils.get_joint_qpos, whose "
    "`model.jnt_type[i] in (mjtJoint.mjJNT_HINGE, mjtJoint.mjJNT_SLIDE)` is False "
    "under mujoco 4 for NumPy integers; (2) an adapter rebuilding D4RL's 60-dim "
    "kitchen observation (robot qpos 9, object qpos 21, 30-dim task goal) from "
    "FrankaKitchen's 59-dim positions and velocities, tested on a real instance."
)
_LINEWORLD_NOTE = (
    "Lineworld-v0 (prdc_torchrl.envs, registered on import), the env the lineworld "
    "datasets are built from. Not a D4RL task: the reference scores are 0 (no goal "
    "reached) and 100 (one goal reward), so the normalised score is the success rate "
    "in percent."
)

_LOCOMOTION_DATASETS = (
    "random", "medium", "medium-replay", "medium-expert", "expert", "full-replay"
)
_ANTMAZE_DATASETS = {
    "umaze": ("umaze", "umaze-diverse"),
    "medium": ("medium-play", "medium-diverse"),
    "large": ("large-play", "large-diverse"),
}
_GYM_MAZE_NAMES = {"umaze": "UMaze", "medium": "Medium", "large": "Large"}


def _build_tasks() -> dict[str, TaskSpec]:
    tasks: list[TaskSpec] = []
    gym_names = {"halfcheetah": "HalfCheetah", "hopper": "Hopper", "walker2d": "Walker2d"}
    obs_dims = {"halfcheetah": 17, "hopper": 11, "walker2d": 17}
    for env, (low, high) in _LOCOMOTION_REF.items():
        extra = "; Walker2d-v5 also changes the foot friction" if env == "walker2d" else ""
        note = _LOCOMOTION_NOTE.format(env=gym_names[env], obs=obs_dims[env], extra=extra)
        for dataset in _LOCOMOTION_DATASETS:
            name = f"{env}-{dataset}-v2"
            tasks.append(TaskSpec(name, f"{gym_names[env]}-v4", low, high, None, note))
    for size, datasets in _ANTMAZE_DATASETS.items():
        for dataset in datasets:
            note = _ANTMAZE_NOTE.format(
                size=_GYM_MAZE_NAMES[size], robotics=_ROBOTICS_VERSION_NOTE, maze=size,
                horizon=_ANTMAZE_LAYOUTS[size][1],
            )
            env_id = f"AntMaze_{_GYM_MAZE_NAMES[size]}-v5"
            name = f"antmaze-{dataset}-v2"
            tasks.append(TaskSpec(name, env_id, *_ANTMAZE_REF, "antmaze", note))
    for size, (low, high) in _MAZE2D_REF.items():
        note = _MAZE2D_NOTE.format(
            size=_GYM_MAZE_NAMES[size], robotics=_ROBOTICS_VERSION_NOTE, maze=size,
            horizon=_MAZE2D_LAYOUTS[size][1],
        )
        env_id = f"PointMaze_{_GYM_MAZE_NAMES[size]}-v3"
        tasks.append(TaskSpec(f"maze2d-{size}-v1", env_id, low, high, "maze2d", note))
    for env, (low, high) in _ADROIT_REF.items():
        note = _ADROIT_NOTE.format(
            env=env.capitalize(), robotics=_ROBOTICS_VERSION_NOTE, obs=_ADROIT_OBS[env],
            fix=_ADROIT_FIXES[env], horizon=_ADROIT_HORIZON[env],
        )
        for dataset in ("human", "cloned", "expert"):
            env_id = f"AdroitHand{env.capitalize()}-v1"
            tasks.append(TaskSpec(f"{env}-{dataset}-v1", env_id, low, high, "adroit", note))
    for dataset in ("complete", "partial", "mixed"):
        name = f"kitchen-{dataset}-v0"
        tasks.append(TaskSpec(name, "FrankaKitchen-v1", *_KITCHEN_REF, None, _KITCHEN_NOTE))
    for level in ("easy", "medium", "hard", "superhard"):
        name = f"lineworld-{level}"
        tasks.append(TaskSpec(name, "Lineworld-v0", 0.0, 100.0, None, _LINEWORLD_NOTE))
    return {spec.name: spec for spec in tasks}


#: Every task with a ``conf/task/<name>.yaml``, by name.
TASKS: dict[str, TaskSpec] = _build_tasks()


def close_task_names(name: str, n: int = 5) -> list[str]:
    r"""The task names closest to ``name``, for "unknown task" errors.

    Args:
        name: A task name, possibly misspelt.
        n: At most this many names are returned.

    Returns:
        Names of :data:`TASKS`, closest first (possibly none).

    Example:
        >>> close_task_names("hoper-medium-v2", n=1)
        ['hopper-medium-v2']
    """
    return difflib.get_close_matches(name, list(TASKS), n=n)


def _spec(task: str) -> TaskSpec:
    try:
        return TASKS[task]
    except KeyError:
        close = ", ".join(close_task_names(task)) or "none"
        raise KeyError(f"Unknown task {task!r}. Close names: {close}.") from None


# The reward of one step at the goal, for the tasks that have one (the lineworld env,
# and the D4RL maze adapters of this module, which give 1 within 0.5 of the goal).
_GOAL_REWARDS = {"lineworld": 100.0, "antmaze": 1.0, "maze2d": 1.0}


def goal_reward(task: str) -> float | None:
    """The reward of reaching the goal, or ``None`` for tasks without a goal.

    An evaluation episode reached the goal when one of its rewards is at least this.
    """
    _spec(task)
    return _GOAL_REWARDS.get(task.split("-")[0])


def normalized_score(task: str, episode_return: Score) -> Score:
    r"""D4RL's normalised score, in percent.

    .. math:: 100 \cdot \frac{R - R_\text{min}}{R_\text{max} - R_\text{min}}

    as ``100 * d4rl.get_normalized_score(task, R)``.

    Args:
        task: A task name of :data:`TASKS`.
        episode_return: An undiscounted episode return (a float or a tensor of them).

    Returns:
        The score, of the type of ``episode_return``.

    Raises:
        KeyError: For an unknown task (naming the closest task names).

    Example:
        >>> round(normalized_score("antmaze-umaze-v2", 0.7), 6)
        70.0
    """
    spec = _spec(task)
    return 100.0 * (episode_return - spec.ref_min_score) / (spec.ref_max_score - spec.ref_min_score)


# ----------------------------------------------------------------------------- adapters


def _cells(layout: tuple[str, ...], kinds: str) -> list[tuple[int, int]]:
    return [(i, j) for i, row in enumerate(layout) for j, cell in enumerate(row) if cell in kinds]


def _gymnasium_robotics_map(layout: tuple[str, ...]) -> list[list[int | str]]:
    r"""A D4RL layout in the ``maze_map`` encoding of Gymnasium-Robotics."""
    from gymnasium_robotics.envs.maze.maps import GOAL, RESET

    codes = {"#": 1, "O": 0, "G": GOAL, "R": RESET}
    return [[codes[cell] for cell in row] for row in layout]


class D4RLAntMaze(gym.Wrapper):
    r"""Gymnasium-Robotics' AntMaze made to behave as D4RL's ``antmaze-*-v2`` eval env.

    Wraps a ``gym.make("AntMaze_*-v5", maze_map=..., continuing_task=True,
    reset_target=False, include_cfrc_ext_in_observation=False)`` env whose map is the
    D4RL layout flipped upside down (:func:`make_gym_env` builds it). D4RL puts maze
    cell ``(row, col)`` at ``(col, row) * 4`` minus the start cell's position, so the
    ant starts at the origin; Gymnasium-Robotics centres the maze and puts row 0 at
    the top. With the flipped map the two frames differ by a translation,
    :attr:`offset`, and the physics is the same.

    Per step, the observation is D4RL's 29-dim ``concat(qpos[:15], qvel[:14])`` of
    the ant, i.e. ``concat(achieved_goal + offset, observation)``; the reward is 1
    and the episode terminates once the torso is within 0.5 of the goal (0 and not
    terminated otherwise), as D4RL's ``eval=True`` sparse env. Every reset draws a
    new goal as D4RL's ``v2_resets``: the goal cell plus ``U(0, 1) + U(0, 0.5)`` per
    axis. The ant starts at the start cell with D4RL's reset noise, qpos
    ``+ U(-0.1, 0.1)`` and qvel ``0.1 * N(0, 1)``.

    Gymnasium's ant model is not D4RL's: it has gear 150 on ``[-1, 1]`` controls and
    a 0.01 time step, D4RL's ant torque ``30 * action`` with a 0.02 time step (both
    with 5 frames per step) and softer contacts. The wrapper sets D4RL's values on
    the compiled model, so a D4RL-trained policy moves the ant as in its data.

    Args:
        env: The Gymnasium-Robotics AntMaze env (with its ``TimeLimit``).
        layout: The D4RL layout the env's map was made from.

    Attributes:
        offset: D4RL position minus Gymnasium-Robotics position.
        goal: D4RL-frame goal of the current episode (after a reset).
    """

    GOAL_RADIUS = 0.5
    RESET_NOISE = 0.1
    TIMESTEP = 0.02
    TORQUE = 30.0
    SOLIMP = (0.8, 0.8, 0.01, 0.5, 2.0)

    def __init__(self, env: gym.Env, layout: tuple[str, ...]) -> None:
        super().__init__(env)
        maze = self.unwrapped
        # The ant's own reset noise is D4RL's whole start noise; Gymnasium-Robotics'
        # extra +-1 on the start cell would move starts off D4RL's distribution.
        maze.position_noise_range = 0.0
        maze.ant_env._reset_noise_scale = self.RESET_NOISE
        model = maze.ant_env.model
        model.opt.timestep = self.TIMESTEP
        model.actuator_gear[:, 0] = self.TORQUE
        # D4RL's ant.xml sets this solimp on its default geom class, which the maze
        # blocks and the floor use as well.
        model.geom_solimp[:] = self.SOLIMP

        n_rows = len(layout)
        (start,) = _cells(layout, "R")
        (goal,) = _cells(layout, "G")
        self._scale = maze.maze.maze_size_scaling
        start_xy = maze.maze.cell_rowcol_to_xy(np.array([n_rows - 1 - start[0], start[1]]))
        self.offset = -start_xy
        # D4RL's x is the column, its y the row, both from the start cell.
        self._goal_cell = self._scale * np.array([goal[1] - start[1], goal[0] - start[0]], float)
        self.goal: np.ndarray | None = None
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(29,), dtype=np.float64)

    def _observation(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([obs["achieved_goal"] + self.offset, obs["observation"]])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        r"""Starts an episode with a new D4RL goal (see the class docstring)."""
        obs, info = self.env.reset(seed=seed, options=options)
        rng = self.unwrapped.np_random
        quarter = 0.25 * self._scale
        # D4RL's goal_sampler: cell + U(0, scale / 4), then + U(0, 0.5) * scale / 4.
        noise = rng.uniform(0.0, quarter, size=2) + rng.uniform(0.0, 0.5, size=2) * quarter
        self.goal = self._goal_cell + noise
        # The inner env's goal only places the rendered target: reward and
        # termination are D4RL's, computed here.
        maze = self.unwrapped
        maze.goal = self.goal - self.offset
        maze.update_target_site_pos()
        return self._observation(obs), info

    def step(self, action):
        r"""Steps the ant; reward 1 and termination within 0.5 of the goal."""
        obs, _, _, truncated, info = self.env.step(action)
        obs = self._observation(obs)
        reached = bool(np.linalg.norm(obs[:2] - self.goal) <= self.GOAL_RADIUS)
        info["success"] = reached
        return obs, float(reached), reached, truncated, info


class D4RLMaze2d(gym.Wrapper):
    r"""Gymnasium-Robotics' PointMaze made to behave as D4RL's ``maze2d-*-v1`` env.

    Wraps a ``gym.make("PointMaze_*-v3", maze_map=..., continuing_task=True,
    reset_target=False)`` env whose map is the D4RL layout rotated by 90 degrees
    (:func:`make_gym_env` builds it): D4RL's particle moves along x with the maze
    row and along y with the column, and sits at ``(row, col) + 1.2`` in the world
    when its qpos is ``(row, col)``, while the walls of cell ``(row, col)`` are
    centred at ``(row, col) + 1``. In D4RL coordinates a cell is thus centred at
    ``(row - 0.2, col - 0.2)``; the frames differ by the translation
    :attr:`offset`. The point-mass model is the same in both.

    The observation is D4RL's ``(x, y, vx, vy)``. A reset puts the particle at a
    uniformly drawn free or goal cell's ``(row, col) + U(-0.1, 0.1)`` with velocity
    ``0.1 * N(0, 1)``; the target is the goal cell's ``(row, col)``, fixed; the
    reward is 1 at every step within 0.5 of it, 0 otherwise, and the episode never
    terminates (it is truncated by the horizon), all as in D4RL.

    Args:
        env: The Gymnasium-Robotics PointMaze env (with its ``TimeLimit``).
        layout: The D4RL layout the env's map was made from.

    Attributes:
        offset: D4RL position minus Gymnasium-Robotics position.
        target: D4RL-frame target.
    """

    GOAL_RADIUS = 0.5
    RESET_NOISE = 0.1
    # The particle's body offset in D4RL's model, beyond the walls' offset of 1.
    PARTICLE_SHIFT = 0.2

    def __init__(self, env: gym.Env, layout: tuple[str, ...]) -> None:
        super().__init__(env)
        maze = self.unwrapped
        n_cols = len(layout[0])
        (goal,) = _cells(layout, "G")
        self.target = np.array(goal, dtype=float)
        self._starts = np.array(_cells(layout, "OG"), dtype=float)
        goal_xy = maze.maze.cell_rowcol_to_xy(np.array([n_cols - 1 - goal[1], goal[0]]))
        self.offset = self.target - self.PARTICLE_SHIFT - goal_xy
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float64)

    def _observation(self) -> np.ndarray:
        data = self.unwrapped.point_env.data
        return np.concatenate([data.qpos + self.offset, data.qvel])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        r"""Starts an episode at a D4RL start state (see the class docstring)."""
        _, info = self.env.reset(seed=seed, options=options)
        maze = self.unwrapped
        rng = maze.np_random
        start = self._starts[rng.integers(len(self._starts))]
        qpos = start + rng.uniform(-self.RESET_NOISE, self.RESET_NOISE, size=2)
        qvel = self.RESET_NOISE * rng.standard_normal(2)
        maze.point_env.set_state(qpos - self.offset, qvel)
        maze.goal = self.target - self.offset
        maze.update_target_site_pos()
        return self._observation(), info

    def step(self, action):
        r"""Steps the particle; reward 1 within 0.5 of the target, never terminal."""
        _, _, _, truncated, info = self.env.step(action)
        obs = self._observation()
        reached = bool(np.linalg.norm(obs[:2] - self.target) <= self.GOAL_RADIUS)
        info["success"] = reached
        return obs, float(reached), False, truncated, info


class D4RLAdroit(gym.Wrapper):
    r"""Gymnasium-Robotics' Adroit hand envs with D4RL's reward and termination.

    The observations are already D4RL's. Two things are not:

    * ``hammer``, ``door``, ``relocate``: since Gymnasium-Robotics 1.2.1 the first
      reward term is ``+0.1 * d`` where D4RL has ``-0.1 * d``, ``d`` the distance
      from the palm to the hammer, door handle or object. The wrapper subtracts
      ``0.2 * d``, with ``d`` read from the observation (which holds both points, or
      their difference, of the same simulation state as the reward).
    * ``pen``: D4RL terminates the episode when the pen falls below height 0.075;
      Gymnasium-Robotics never terminates. The pen's height is observation entry 26.

    Args:
        env: The Gymnasium-Robotics ``AdroitHand*-v1`` env (with its ``TimeLimit``).
        hand_task: ``"pen"``, ``"hammer"``, ``"door"`` or ``"relocate"``.
    """

    PEN_HEIGHT_INDEX = 26
    PEN_DROP_HEIGHT = 0.075
    # Observation slices of the palm and of the point it reaches for; ``None`` where
    # the observation holds their difference in the first slice.
    REACH_SLICES = {
        "hammer": (slice(33, 36), slice(36, 39)),
        "door": (slice(35, 38), None),
        "relocate": (slice(30, 33), None),
    }

    def __init__(self, env: gym.Env, hand_task: str) -> None:
        super().__init__(env)
        self.hand_task = hand_task

    def reach_distance(self, obs: np.ndarray) -> float:
        r"""The palm's distance to what it reaches for, from an observation."""
        palm, other = self.REACH_SLICES[self.hand_task]
        delta = obs[palm] if other is None else obs[palm] - obs[other]
        return float(np.linalg.norm(delta))

    def step(self, action):
        r"""Steps the hand with D4RL's reward and termination."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.hand_task == "pen":
            terminated = bool(obs[self.PEN_HEIGHT_INDEX] < self.PEN_DROP_HEIGHT)
        else:
            reward = float(reward) - 0.2 * self.reach_distance(obs)
        return obs, reward, terminated, truncated, info


# ----------------------------------------------------------------------------- envs


def _import_robotics(task: str):
    try:
        import gymnasium_robotics
    except ImportError as err:
        raise ImportError(
            f"{task} is evaluated in a gymnasium-robotics env; install it with {_ROBOTICS_HINT}"
        ) from err
    gym.register_envs(gymnasium_robotics)


def make_gym_env(task: str) -> gym.Env:
    r"""The Gymnasium env of a task, with its adapter (what :func:`make_eval_env` wraps).

    Args:
        task: A task name of :data:`TASKS`.

    Returns:
        The unseeded Gymnasium env.

    Raises:
        KeyError: For an unknown task.
        ImportError: For a maze or Adroit task without ``gymnasium-robotics``.
        RuntimeError: For a kitchen task, naming what is missing.
    """
    spec = _spec(task)
    family = task.split("-")[0]
    if family == "kitchen":
        raise RuntimeError(_KITCHEN_ERROR.format(task=task))
    if family == "lineworld":
        import prdc_torchrl.envs  # noqa: F401  (registers Lineworld-v0)

        return gym.make(spec.env_id)
    if spec.obs_adapter is None:
        with warnings.catch_warnings():
            # -v4 is deliberately used (see TaskSpec.note); Gymnasium's nudge to -v5
            # would be an error under this project's warning filters.
            warnings.filterwarnings(
                "ignore",
                message=rf".*The environment {re.escape(spec.env_id)} is out of date",
                category=DeprecationWarning,
            )
            return gym.make(spec.env_id)
    _import_robotics(task)
    size = task.split("-")[1]
    if spec.obs_adapter == "antmaze":
        layout, horizon = _ANTMAZE_LAYOUTS[size]
        env = gym.make(
            spec.env_id,
            maze_map=_gymnasium_robotics_map(layout[::-1]),
            continuing_task=True,
            reset_target=False,
            include_cfrc_ext_in_observation=False,
            max_episode_steps=horizon,
        )
        return D4RLAntMaze(env, layout)
    if spec.obs_adapter == "maze2d":
        layout, horizon = _MAZE2D_LAYOUTS[size]
        # Row i, column j of the rotated map is D4RL's cell (j, n_cols - 1 - i).
        rotated = tuple("".join(row[-1 - i] for row in layout) for i in range(len(layout[0])))
        env = gym.make(
            spec.env_id,
            maze_map=_gymnasium_robotics_map(rotated),
            continuing_task=True,
            reset_target=False,
            max_episode_steps=horizon,
        )
        return D4RLMaze2d(env, layout)
    hand_task = family
    env = gym.make(spec.env_id, max_episode_steps=_ADROIT_HORIZON[hand_task])
    return D4RLAdroit(env, hand_task)


def make_eval_env(task: str, *, seed: int, device: str | torch.device = "cpu") -> EnvBase:
    r"""The TorchRL env a policy trained on ``task``'s dataset is evaluated in.

    The Gymnasium env of :func:`make_gym_env` in a :class:`~torchrl.envs.GymWrapper`,
    seeded once, with float64 observations cast to float32 (the dataset's dtype).
    There is no observation normalisation: the policy normalises its own input.

    Args:
        task: A task name of :data:`TASKS`.
        seed: Seeds the env's random number generators.
        device: Device of the env's tensors.

    Returns:
        The env, reading ``"observation"`` and writing ``"action"``.

    Raises:
        KeyError: For an unknown task.
        ImportError: For a maze or Adroit task without ``gymnasium-robotics``.
        RuntimeError: For a kitchen task, naming what is missing.

    Example:
        >>> env = make_eval_env("hopper-medium-v2", seed=0)
        >>> env.rollout(3)["next", "observation"].shape
        torch.Size([3, 11])
    """
    env = TransformedEnv(GymWrapper(make_gym_env(task), device=device), DoubleToFloat())
    env.set_seed(seed)
    return env
