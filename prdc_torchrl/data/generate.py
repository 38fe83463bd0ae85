r"""D4RL-format locomotion datasets, rolled out from pretrained policies.

D4RL's files cannot be downloaded everywhere; these are made locally instead, in
D4RL's layout, by rolling out the pretrained actors shipped in
``prdc_torchrl/data/policies/`` (rl-baselines3-zoo's trained agents, MIT licence:
see ``SOURCE.md`` there) in Gymnasium's ``-v4`` MuJoCo envs, the envs the tasks
are evaluated in.

A task name ``<env>-<kind>-v2`` picks the data:

- ``random``: uniform actions in the action bounds;
- ``medium`` / ``expert``: the env's medium or expert actor, its deterministic
  action plus Gaussian noise of std ``noise``, clipped to the bounds;
- ``medium-expert``: the medium dataset of ``size // 2`` transitions followed by
  the expert dataset of the rest, both with the same seed (D4RL concatenates its
  medium and expert files the same way).

The rollout is numpy only and one env: ``seed`` seeds the env's first reset (later
resets continue the env's generator) and the noise generator, so the same seed
gives the same arrays. An episode ends at a termination or after 1000 steps; the
1000th step is a timeout, not a terminal (as D4RL writes it), and so is the last
step of the file's unfinished episode.

The file holds D4RL's keys (``observations``, ``actions``, ``rewards``,
``next_observations``, ``terminals``, ``timeouts``, ``infos/qpos``, ``infos/qvel``:
the simulator state before each action), gzip-compressed, and, as attributes, the
task, size, seed, noise and each part's policy source.

Example:
    >>> policy = StoredPolicy.load("hopper", "expert")
    >>> policy(np.zeros(11), t=0).shape
    (3,)
    >>> parse_task("walker2d-medium-expert-v2")
    ('walker2d', 'medium-expert')
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

__all__ = ["ENVS", "KINDS", "StoredPolicy", "generated_tasks", "make_locomotion_dataset", "parse_task", "rollout"]

#: The envs with shipped policies; each is rolled out in its tasks' evaluation env.
ENVS = ("hopper", "halfcheetah", "walker2d")
KINDS = ("random", "medium", "expert", "medium-expert")
#: D4RL's episode length for the locomotion tasks.
MAX_EPISODE_STEPS = 1000
_HIDDEN = {"relu": lambda x: np.maximum(x, 0.0), "tanh": np.tanh}


def generated_tasks() -> tuple[str, ...]:
    """The task names :func:`make_locomotion_dataset` can write."""
    return tuple(f"{env}-{kind}-v2" for env in ENVS for kind in KINDS)


def parse_task(task: str) -> tuple[str, str]:
    """``(env, kind)`` of a task name ``<env>-<kind>-v2``.

    Raises:
        ValueError: when the task is not one of :func:`generated_tasks`.
    """
    if task not in generated_tasks():
        raise ValueError(
            f"no generator for {task!r}: the generated tasks are {', '.join(generated_tasks())} "
            "(D4RL's replay datasets need the training runs' buffers, which are not shipped)"
        )
    env, kind = task.removesuffix("-v2").split("-", 1)
    return env, kind


@dataclass(frozen=True)
class StoredPolicy:
    r"""A deterministic MLP actor read from a ``policies/<env>_<kind>.npz`` file.

    .. math::

        x_0 = \mathrm{clip}\big((o \oplus f_t - \mu) / \sqrt{\sigma^2 + \epsilon}, -c, c\big),
        \qquad x_{j+1} = h(W_j x_j + b_j), \qquad
        a = \mathrm{out}(W_{n-1} x_{n-1} + b_{n-1})

    where :math:`f_t = 1 - t / 1000` is the time feature of the policies trained with
    one (walker2d's medium actor), the standardisation applies to those trained
    behind a ``VecNormalize``, :math:`h` is the hidden activation and ``out`` is
    ``tanh`` rescaled to the action bounds (SAC, TQC) or a clip to them (PPO, TRPO).
    """

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    hidden: str
    output: str
    low: np.ndarray
    high: np.ndarray
    obs_mean: np.ndarray | None
    obs_std: np.ndarray | None
    obs_clip: float
    time_feature_steps: int | None
    source: dict

    @classmethod
    def load(cls, env: str, kind: str) -> StoredPolicy:
        """The shipped policy of ``env``'s ``kind`` (``"medium"`` or ``"expert"``)."""
        with resources.as_file(resources.files("prdc_torchrl.data") / "policies" / f"{env}_{kind}.npz") as path:
            return cls.from_file(path)

    @classmethod
    def from_file(cls, path: str | Path) -> StoredPolicy:
        with np.load(path, allow_pickle=False) as stored:
            layers = range(int(stored["n_layers"]))
            normalised = bool(stored["obs_norm"])
            return cls(
                weights=tuple(stored[f"W{j}"].astype(np.float64) for j in layers),
                biases=tuple(stored[f"b{j}"].astype(np.float64) for j in layers),
                hidden=str(stored["hidden_activation"]),
                output=str(stored["output"]),
                low=stored["action_low"].astype(np.float64),
                high=stored["action_high"].astype(np.float64),
                obs_mean=stored["obs_mean"].astype(np.float64) if normalised else None,
                obs_std=np.sqrt(stored["obs_var"] + stored["obs_eps"]) if normalised else None,
                obs_clip=float(stored["obs_clip"]) if normalised else np.inf,
                time_feature_steps=int(stored["time_feature_max_steps"]) if bool(stored["time_feature"]) else None,
                source={key: str(stored[key]) for key in ("algo", "source_repo", "source_file", "source_commit",
                                                         "source_license") if key in stored.files},
            )

    def __call__(self, obs: np.ndarray, t: int) -> np.ndarray:
        """The action at observation ``obs``, ``t`` steps into the episode."""
        x = np.asarray(obs, np.float64)
        if self.time_feature_steps is not None:
            x = np.append(x, 1.0 - t / self.time_feature_steps)
        if self.obs_mean is not None:
            x = np.clip((x - self.obs_mean) / self.obs_std, -self.obs_clip, self.obs_clip)
        *hidden, last = zip(self.weights, self.biases)
        for weight, bias in hidden:
            x = _HIDDEN[self.hidden](weight @ x + bias)
        x = last[0] @ x + last[1]
        if self.output == "tanh":
            return self.low + (np.tanh(x) + 1.0) * (self.high - self.low) / 2
        return np.clip(x, self.low, self.high)


def rollout(task: str, policy: StoredPolicy | None, size: int, *, seed: int, noise: float,
            progress=None) -> tuple[dict[str, np.ndarray], list[float]]:
    """``size`` transitions of ``policy`` (uniform actions when ``None``) in one env.

    Args:
        task: the task whose evaluation env (:func:`~prdc_torchrl.envs.tasks.make_gym_env`)
            is rolled out.
        policy: the actor, or ``None`` for uniformly random actions.
        size: transitions to write.
        seed: seeds the first reset and the noise (or random actions) generator.
        noise: std of the Gaussian noise added to the policy's action.
        progress: a ``tqdm`` bar to advance by one per transition, or ``None``.

    Returns:
        The D4RL arrays, and the returns of the episodes that ended in the file.
    """
    from prdc_torchrl.envs.tasks import make_gym_env

    env = make_gym_env(task)
    sim = env.unwrapped.data
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    arrays = {
        "observations": np.empty((size, obs_dim), np.float32),
        "actions": np.empty((size, act_dim), np.float32),
        "rewards": np.empty(size, np.float32),
        "next_observations": np.empty((size, obs_dim), np.float32),
        "terminals": np.zeros(size, bool),
        "timeouts": np.zeros(size, bool),
        "infos/qpos": np.empty((size, sim.qpos.size), np.float32),
        "infos/qvel": np.empty((size, sim.qvel.size), np.float32),
    }
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    t, episode_return, returns = 0, 0.0, []
    for i in range(size):
        arrays["infos/qpos"][i], arrays["infos/qvel"][i] = sim.qpos, sim.qvel
        if policy is None:
            action = rng.uniform(low, high)
        else:
            action = policy(obs, t)
            if noise > 0:
                action = np.clip(action + noise * rng.standard_normal(act_dim), low, high)
        action = action.astype(np.float32)
        next_obs, reward, terminated, _, _ = env.step(action)
        t += 1
        episode_return += float(reward)
        # D4RL marks the 1000th step a timeout even where the env also terminates.
        timeout = t == MAX_EPISODE_STEPS
        arrays["observations"][i], arrays["actions"][i], arrays["rewards"][i] = obs, action, reward
        arrays["next_observations"][i] = next_obs
        arrays["terminals"][i], arrays["timeouts"][i] = bool(terminated) and not timeout, timeout
        if terminated or timeout:
            returns.append(episode_return)
            (obs, _), t, episode_return = env.reset(), 0, 0.0
        else:
            obs = next_obs
        if progress is not None:
            progress.update()
    if t > 0:
        arrays["timeouts"][size - 1] = True
    env.close()
    return arrays, returns


def make_locomotion_dataset(task: str, out: str | Path, *, size: int = 1_000_000, seed: int = 0,
                            noise: float = 0.1, overwrite: bool = False, progress: bool = True) -> dict:
    """Writes ``task``'s generated dataset to the HDF5 file ``out``.

    The file is written beside ``out`` and moved into place when complete, so an
    interrupted call leaves no partial file under ``out``'s name.

    Args:
        task: one of :func:`generated_tasks`, e.g. ``"hopper-medium-expert-v2"``.
        out: the file to write.
        size: transitions in the file (D4RL's medium and expert files hold 1M;
            its medium-expert files 2M).
        seed: the rollout's seed (:func:`rollout`).
        noise: std of the Gaussian action noise of the medium and expert policies.
            The default 0.1 follows the shared generator this project's pages
            used (``shared/locomotion/README.md``): D4RL sampled its actions from
            stochastic SAC policies, which these deterministic actors are not.
        overwrite: replace an existing file instead of refusing.
        progress: draw a progress bar on stderr.

    Returns:
        What the file holds: transitions, episodes, and the behaviour's mean
        normalised score over the episodes that end in the file, per part and in all.

    Raises:
        ValueError: an unknown task, a size below 1 or a negative noise.
        FileExistsError: ``out`` exists and ``overwrite`` is false.
    """
    import h5py
    from tqdm.auto import tqdm

    from prdc_torchrl.envs.tasks import TASKS, normalized_score

    env, kind = parse_task(task)
    env_id = TASKS[task].env
    if size < 1 or noise < 0:
        raise ValueError(f"size must be at least 1 (got {size}) and noise at least 0 (got {noise})")
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists; pass another path, or overwrite it explicitly")
    parts = [("medium", size // 2), ("expert", size - size // 2)] if kind == "medium-expert" else [(kind, size)]
    chunks, summary = [], {"task": task, "env": env_id, "size": size, "seed": seed,
                           "noise": 0.0 if kind == "random" else noise, "parts": {}}
    all_returns, sources = [], {}
    with tqdm(total=size, desc=task, unit="step", mininterval=1.0, disable=not progress) as bar:
        for part, n in parts:
            policy = None if part == "random" else StoredPolicy.load(env, part)
            arrays, returns = rollout(task, policy, n, seed=seed, noise=summary["noise"], progress=bar)
            chunks.append(arrays)
            all_returns += returns
            summary["parts"][part] = _behaviour(task, normalized_score, n, returns)
            if policy is not None:
                sources[part] = policy.source
    summary.update(_behaviour(task, normalized_score, size, all_returns))
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(f".{out.name}.partial-{os.getpid()}")
    try:
        with h5py.File(partial, "w") as file:
            for key in chunks[0]:
                file.create_dataset(key, data=np.concatenate([chunk[key] for chunk in chunks]), compression="gzip")
            file.attrs.update(task=task, env_id=env_id, size=size, seed=seed, noise_std=summary["noise"],
                              max_episode_steps=MAX_EPISODE_STEPS, policies=json.dumps(sources),
                              generator="prdc-dataset make")
        os.replace(partial, out)
    finally:
        partial.unlink(missing_ok=True)
    return summary


def _behaviour(task, normalized_score, transitions: int, returns: list[float]) -> dict:
    mean = float(np.mean(returns)) if returns else None
    return {
        "transitions": transitions, "complete_episodes": len(returns),
        "return_mean": mean, "normalized_score": None if mean is None else float(normalized_score(task, mean)),
    }
