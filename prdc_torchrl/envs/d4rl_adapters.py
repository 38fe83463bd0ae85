r"""Wrappers that make Gymnasium-Robotics' maze and Adroit envs behave as D4RL's.

The D4RL datasets come from gym/mujoco-py envs that Gymnasium no longer ships. The
Gymnasium-Robotics ports of the maze and Adroit envs differ from them in ways that
would silently break a policy trained on the D4RL data, so each of those families
gets a small :class:`gymnasium.Wrapper` that restores D4RL's observation layout and
frame, start and goal distributions, reward and termination (a task's ``adapter``,
see ``conf/task/_*.yaml``):

* ``"antmaze"`` (:class:`D4RLAntMaze`): D4RL's 29-dim ``concat(qpos[:15], qvel[:14])``
  (x, y first) in D4RL's frame, D4RL's maze and goal, and D4RL's ant model
  (Gymnasium's ant has 5x the torque at half the time step).
* ``"maze2d"`` (:class:`D4RLMaze2d`): D4RL's ``(x, y, vx, vy)`` in D4RL's
  frame, which is the maze transposed.
* ``"adroit"`` (:class:`D4RLAdroit`): D4RL's reward (Gymnasium-Robotics 1.4.2
  flipped the sign of one term) and D4RL's pen termination.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from prdc_torchrl.errors import require

__all__ = [
    "ADAPTERS",
    "ANTMAZE_LAYOUTS",
    "D4RLAdroit",
    "D4RLAntMaze",
    "D4RLMaze2d",
    "MAZE2D_LAYOUTS",
    "make_adapted_env",
]

#: The adapters of this module, by the name a task file gives them.
ADAPTERS = ("antmaze", "maze2d", "adroit")

# D4RL's maze maps ("#" wall, "O" free, "R" start, "G" goal) as D4RL indexes them,
# with the horizon (max_episode_steps) of the task. AntMaze evaluates every dataset
# of a size in the same single-goal maze (d4rl/locomotion/maze_env.py *_MAZE_TEST).
ANTMAZE_LAYOUTS = {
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
MAZE2D_LAYOUTS = {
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
ADROIT_HORIZON = {"pen": 100, "hammer": 200, "door": 200, "relocate": 200}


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
    D4RL layout flipped upside down (:func:`make_adapted_env` builds it). D4RL puts maze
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
    (:func:`make_adapted_env` builds it): D4RL's particle moves along x with the maze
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


def _import_robotics(env_id: str) -> None:
    gym.register_envs(require("gymnasium_robotics", "robotics", f"{env_id} (like every maze and Adroit env)"))


def make_adapted_env(adapter: str, env_id: str, layout_name: str) -> gym.Env:
    r"""The Gymnasium-Robotics env ``env_id`` behind the D4RL adapter ``adapter``.

    Args:
        adapter: ``"antmaze"``, ``"maze2d"`` or ``"adroit"``.
        env_id: the Gymnasium-Robotics id, e.g. ``"AntMaze_UMaze-v5"``.
        layout_name: the D4RL maze (``"umaze"``, ``"medium"``, ``"large"``) or hand
            task (``"pen"``, ``"hammer"``, ``"door"``, ``"relocate"``).

    Raises:
        ImportError: without ``gymnasium-robotics``, naming the extra to install.
    """
    _import_robotics(env_id)
    if adapter == "antmaze":
        layout, horizon = ANTMAZE_LAYOUTS[layout_name]
        env = gym.make(
            env_id,
            maze_map=_gymnasium_robotics_map(layout[::-1]),
            continuing_task=True,
            reset_target=False,
            include_cfrc_ext_in_observation=False,
            max_episode_steps=horizon,
        )
        return D4RLAntMaze(env, layout)
    if adapter == "maze2d":
        layout, horizon = MAZE2D_LAYOUTS[layout_name]
        # Row i, column j of the rotated map is D4RL's cell (j, n_cols - 1 - i).
        rotated = tuple("".join(row[-1 - i] for row in layout) for i in range(len(layout[0])))
        env = gym.make(
            env_id,
            maze_map=_gymnasium_robotics_map(rotated),
            continuing_task=True,
            reset_target=False,
            max_episode_steps=horizon,
        )
        return D4RLMaze2d(env, layout)
    if adapter == "adroit":
        env = gym.make(env_id, max_episode_steps=ADROIT_HORIZON[layout_name])
        return D4RLAdroit(env, layout_name)
    raise ValueError(f"unknown adapter {adapter!r}; known: {ADAPTERS}.")
