r"""Periodic deterministic evaluation as a TorchRL trainer hook."""

from __future__ import annotations

import csv
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.trainers import Trainer, TrainerHookBase

__all__ = ["FINAL_EVALUATIONS", "Evaluator", "final_score"]

#: The paper reports "the final ten evaluations" (Section 5.1).
FINAL_EVALUATIONS = 10

_HISTORY_FIELDS = ("step", "return", "normalized_score", "success_rate")

# The state_dict key of the evaluation env's generator; every other key is a history field.
_ENV_RNG = "env_rng"


def _gym_env(env: EnvBase) -> Any | None:
    """The unwrapped Gymnasium env under a (transformed) TorchRL env, or ``None``.

    Its ``np_random`` draws every reset state, so a resumed run must restore it to
    start its later evaluations where the uninterrupted run would have.
    """
    while hasattr(env, "base_env"):
        env = env.base_env
    gym_env = getattr(env, "_env", None)
    return getattr(gym_env, "unwrapped", None) if hasattr(gym_env, "np_random") else None


def final_score(scores: list[float], last: int = FINAL_EVALUATIONS) -> float:
    """The paper's final score: the mean of the last ``last`` evaluations (of all, when
    there are fewer); NaN without any."""
    if not scores:
        return float("nan")
    tail = scores[-last:]
    return sum(tail) / len(tail)


class Evaluator(TrainerHookBase):
    r"""Runs ``episodes`` deterministic episodes at every multiple of ``interval``
    gradient steps, and at the end of the run.

    The policy normalises its own input with the training normaliser, so the env is
    used as is; stochastic policies act with their deterministic action (their
    ``DETERMINISTIC`` exploration type). Logs ``eval/return``,
    ``eval/normalized_score`` and, for tasks with a goal, ``eval/success_rate`` (the
    fraction of episodes with a reward of at least ``goal_reward``), appends them to
    ``history_path`` (CSV) and keeps them in its state so a resumed run keeps its
    history. The state also holds the evaluation env's random generator (Gymnasium's
    ``np_random``, which draws the episodes' start states), so that a resumed run's
    evaluations start from the states the uninterrupted run's would have; an env that is
    not Gymnasium-backed has no generator to hold, and is re-seeded on resume instead.
    With ``print_results``, each evaluation is also printed as a line (above
    the trainer's progress bar). Each of ``probes`` (see :mod:`prdc_torchrl.trainers.probes`)
    is called with the evaluation's rollouts and adds its measurements to the
    evaluation's record, its CSV row and the logger (``eval/<name>``).

    Args:
        policy (TensorDictModuleBase): the deterministic actor.
        env (EnvBase): the evaluation env, seeded once.
        normalized_score (callable): maps a mean return to the D4RL normalised score.

    Keyword Args:
        goal_reward (float, optional): the reward of reaching the goal; ``None`` for
            tasks without one (they have no success rate: no column, no metric).
        interval (int): gradient steps between evaluations. Defaults to ``5000``.
        episodes (int): episodes per evaluation. Defaults to ``10``.
        max_steps (int): step cap of an episode. Defaults to ``1000``.
        history_path (str or Path, optional): CSV file of the history.
        print_results (bool): print each evaluation as a line. Defaults to ``False``.
        probes (sequence of callables, optional): ``probe(rollouts) -> dict[str, float]``,
            called after each evaluation with its episodes' rollouts.
    """

    def __init__(
        self,
        policy: TensorDictModuleBase,
        env: EnvBase,
        normalized_score: Callable[[float], float],
        *,
        goal_reward: float | None = None,
        interval: int = 5000,
        episodes: int = 10,
        max_steps: int = 1000,
        history_path: str | Path | None = None,
        print_results: bool = False,
        probes: Sequence[Callable[[list[TensorDictBase]], dict[str, float]]] = (),
    ) -> None:
        if interval < 1 or episodes < 1:
            raise ValueError("interval and episodes must be >= 1.")
        self.policy = policy
        self.env = env
        self.normalized_score = normalized_score
        self.goal_reward = goal_reward
        self.interval = interval
        self.episodes = episodes
        self.max_steps = max_steps
        self.history_path = None if history_path is None else Path(history_path)
        self.print_results = print_results
        self.probes = list(probes)
        #: The columns every evaluation has: a success rate only for tasks with a goal.
        self.base_fields = [f for f in _HISTORY_FIELDS if f != "success_rate" or goal_reward is not None]
        self.fields = list(self.base_fields)
        self.history: list[dict[str, float]] = []
        #: Wall seconds spent evaluating in this process (not checkpointed).
        self.seconds = 0.0
        self._trainer: Trainer | None = None

    @torch.no_grad()
    def evaluate(self) -> dict[str, float]:
        """Runs the episodes now and returns the mean return, score and success rate."""
        returns, successes, rollouts = [], [], []
        for _ in range(self.episodes):
            with set_exploration_type(ExplorationType.DETERMINISTIC):
                rollout = self.env.rollout(
                    self.max_steps, self.policy, break_when_any_done=True,
                    auto_cast_to_device=True,
                )
            rollouts.append(rollout)
            rewards = rollout["next", "reward"]
            returns.append(float(rewards.sum()))
            if self.goal_reward is not None:
                successes.append(bool((rewards >= self.goal_reward).any()))
        mean_return = sum(returns) / len(returns)
        result = {"return": mean_return, "normalized_score": float(self.normalized_score(mean_return))}
        if self.goal_reward is not None:
            result["success_rate"] = sum(successes) / len(successes)
        for probe in self.probes:
            result.update({key: float(value) for key, value in probe(rollouts).items()})
        return result

    def __call__(self, batch: TensorDictBase | None) -> dict[str, Any] | None:
        step = self._trainer.collected_frames
        # On the interval's own steps, not an interval after the last evaluation: a run
        # extended past its end (where it evaluated) keeps the schedule of a longer run.
        if step % self.interval and step < self._trainer.total_frames:
            return None
        start = time.perf_counter()
        result = {"step": step, **self.evaluate()}
        self.seconds += time.perf_counter() - start
        self.fields = [*self.base_fields, *(key for key in result if key not in self.base_fields)]
        self.history.append(result)
        if self.history_path is not None:
            new_file = not self.history_path.exists()
            with self.history_path.open("a", newline="") as handle:
                writer = csv.DictWriter(handle, fieldnames=self.fields)
                if new_file:
                    writer.writeheader()
                writer.writerow(result)
        logged = {"eval/return": result["return"], "eval/normalized_score": result["normalized_score"]}
        logged.update({f"eval/{key}": result[key] for key in self.fields[len(self.base_fields):]})
        line = (
            f"evaluation at step {step}: return {result['return']:.2f}, "
            f"normalised score {result['normalized_score']:.2f}"
        )
        if self.goal_reward is not None:
            logged["eval/success_rate"] = result["success_rate"]
            line += f", goal reached in {round(result['success_rate'] * self.episodes)}/{self.episodes} episodes"
        if self.print_results:
            from tqdm.auto import tqdm

            tqdm.write(line)
        return logged

    def final_score(self) -> float:
        """Mean normalised score of the last 10 evaluations (the paper's final score)."""
        return final_score([h["normalized_score"] for h in self.history])

    def state_dict(self) -> dict[str, Any]:
        fields = self.fields if self.history else list(self.base_fields)
        state: dict[str, Any] = {
            field: torch.tensor([h[field] for h in self.history], dtype=torch.float64)
            for field in fields
        }
        gym_env = _gym_env(self.env)
        if gym_env is not None:
            state[_ENV_RNG] = gym_env.np_random.bit_generator.state
        return state

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        gym_env = _gym_env(self.env)
        if gym_env is not None and _ENV_RNG in state_dict:
            # A checkpoint written before the generator was saved holds none: the env
            # then keeps the seeding it was built with.
            gym_env.np_random.bit_generator.state = state_dict[_ENV_RNG]
        # Checkpoints written before goal-less tasks dropped the column hold a NaN success rate.
        state_dict = {k: v for k, v in state_dict.items() if k != _ENV_RNG and (k in self.fields or k not in _HISTORY_FIELDS)}
        self.fields = [*self.base_fields, *(f for f in state_dict if f not in self.base_fields)]
        columns = [state_dict[field].tolist() for field in self.fields]
        self.history = [
            dict(zip(self.fields, row, strict=True)) for row in zip(*columns, strict=True)
        ]
        for h in self.history:
            h["step"] = int(h["step"])
        if self.history_path is not None:
            # Evaluations after the checkpoint were lost with the run: drop them here too.
            with self.history_path.open("w", newline="") as handle:
                writer = csv.DictWriter(handle, fieldnames=self.fields)
                writer.writeheader()
                writer.writerows(self.history)

    def register(self, trainer: Trainer, name: str = "evaluator") -> None:
        self._trainer = trainer
        trainer.register_op("post_steps_log", self)
        trainer.register_module(name, self)
