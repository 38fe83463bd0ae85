"""The Evaluator's checkpointed state: history and the evaluation env's generator."""

import math

import torch

from prdc_torchrl.envs.tasks import make_eval_env
from prdc_torchrl.trainers import Evaluator


def _evaluator(seed):
    return Evaluator(None, make_eval_env("lineworld-hard", seed=seed), lambda r: r)


def _generator(evaluator):
    return evaluator.env.base_env._env.unwrapped.np_random


def _history(evaluator):
    return [(h["step"], h["return"]) for h in evaluator.history]


def test_state_holds_the_env_generator_and_a_fresh_evaluator_continues_its_draws():
    source = _evaluator(seed=0)
    source.history = [{"step": 20, "return": 1.5, "normalized_score": 3.0}]
    _generator(source).uniform(size=7)  # as an evaluation's resets would
    state = source.state_dict()
    resumed = _evaluator(seed=0)
    resumed.load_state_dict(state)
    assert _history(resumed) == [(20, 1.5)]
    assert _generator(resumed).uniform() == _generator(source).uniform()


def test_checkpoint_without_env_generator_still_loads_and_keeps_the_env_seeding():
    # Checkpoints written before the generator was saved hold the history only.
    source = _evaluator(seed=0)
    source.history = [{"step": 20, "return": 1.5, "normalized_score": 3.0}]
    old = {k: v for k, v in source.state_dict().items() if k != "env_rng"}
    resumed, untouched = _evaluator(seed=3), _evaluator(seed=3)
    resumed.load_state_dict(old)
    assert _history(resumed) == [(20, 1.5)]
    assert _generator(resumed).uniform() == _generator(untouched).uniform()


def test_a_task_without_a_goal_has_no_success_rate_column(tmp_path):
    # evaluations.csv had a success_rate column of nan for every goal-less task.
    evaluator = Evaluator(None, make_eval_env("lineworld-hard", seed=0), lambda r: r, history_path=tmp_path / "e.csv")
    evaluator.policy = lambda td: td.set("action", td["observation"].clamp(-1, 1) * 0)
    evaluator._trainer = type("T", (), {"collected_frames": 5, "total_frames": 5})()
    evaluator.episodes, evaluator.max_steps = 1, 3
    logged = evaluator(None)
    assert (tmp_path / "e.csv").read_text().splitlines()[0] == "step,return,normalized_score"
    assert "eval/success_rate" not in logged


def test_an_old_checkpoint_with_a_nan_success_rate_loads_without_the_column():
    # Checkpoints of goal-less tasks written before the column was dropped hold it as NaN.
    source = _evaluator(seed=0)
    source.history = [{"step": 20, "return": 1.5, "normalized_score": 3.0}]
    old = {**source.state_dict(), "success_rate": torch.tensor([math.nan], dtype=torch.float64)}
    resumed = _evaluator(seed=0)
    resumed.load_state_dict(old)
    assert resumed.fields == ["step", "return", "normalized_score"]
    assert resumed.history == [{"step": 20, "return": 1.5, "normalized_score": 3.0}]
