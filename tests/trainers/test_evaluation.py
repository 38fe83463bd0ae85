"""The Evaluator's checkpointed state: history and the evaluation env's generator."""

import math

from prdc_torchrl.envs.tasks import make_eval_env
from prdc_torchrl.trainers import Evaluator


def _evaluator(seed):
    return Evaluator(None, make_eval_env("lineworld-hard", seed=seed), lambda r: r)


def _generator(evaluator):
    return evaluator.env.base_env._env.unwrapped.np_random


def _history(evaluator):
    return [(h["step"], h["return"], math.isnan(h["success_rate"])) for h in evaluator.history]


def test_state_holds_the_env_generator_and_a_fresh_evaluator_continues_its_draws():
    source = _evaluator(seed=0)
    source.history = [{"step": 20, "return": 1.5, "normalized_score": 3.0, "success_rate": math.nan}]
    _generator(source).uniform(size=7)  # as an evaluation's resets would
    state = source.state_dict()
    resumed = _evaluator(seed=0)
    resumed.load_state_dict(state)
    assert _history(resumed) == [(20, 1.5, True)]
    assert _generator(resumed).uniform() == _generator(source).uniform()


def test_checkpoint_without_env_generator_still_loads_and_keeps_the_env_seeding():
    # Checkpoints written before the generator was saved hold the history only.
    source = _evaluator(seed=0)
    source.history = [{"step": 20, "return": 1.5, "normalized_score": 3.0, "success_rate": math.nan}]
    old = {k: v for k, v in source.state_dict().items() if k != "env_rng"}
    resumed, untouched = _evaluator(seed=3), _evaluator(seed=3)
    resumed.load_state_dict(old)
    assert _history(resumed) == [(20, 1.5, True)]
    assert resumed.fields == ["step", "return", "normalized_score", "success_rate"]
    assert _generator(resumed).uniform() == _generator(untouched).uniform()
