"""The README's examples run as shown."""

import importlib.util
import math
import re
from pathlib import Path

import pytest
import torch

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


README = EXAMPLES.parent / "README.md"


def readme_snippet() -> str:
    """The README's Python block under "PRDCLoss in your own TorchRL loop"."""
    section = README.read_text().split("## PRDCLoss in your own TorchRL loop", 1)[1]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


def test_the_readme_snippet_runs_as_written_and_trains_the_actor():
    # The snippet once built the normaliser from a `data` TensorDict that a user of
    # TorchRL's D4RLExperienceReplay does not have.
    namespace = {}
    exec(compile(readme_snippet(), str(README), "exec"), namespace)
    loss = namespace["loss"]
    assert loss.loss_function == "l2" and loss.neighbors.normalizer is namespace["norm"]
    assert int(namespace["critic_optim"].state_dict()["state"][0]["step"]) == 100
    assert int(namespace["actor_optim"].state_dict()["state"][0]["step"]) == 50


def test_minimal_loop_takes_one_critic_step_per_update_and_an_actor_step_every_second():
    example = load("minimal_loop")
    steps = []

    class Counting:
        def __init__(self, name):
            self.name = name

        def step(self):
            steps.append(self.name)

        def zero_grad(self, set_to_none=True):
            pass

    class Loss:
        def qvalue_loss(self, batch):
            return torch.ones((), requires_grad=True), {}

        def actor_loss(self, batch):
            return torch.ones((), requires_grad=True), {"dc_loss": torch.zeros(())}

    update = example.make_update(Loss(), Counting("actor"), Counting("critic"), Counting("targets"))
    metrics = [update(None, update_actor=step % 2 == 0) for step in (1, 2, 3, 4)]
    assert steps == ["critic", "critic", "actor", "targets"] * 2
    assert [sorted(m) for m in metrics[:2]] == [["loss_qvalue"], ["dc_loss", "loss_actor", "loss_qvalue"]]


def test_diagnosis_sorts_left_going_states_by_what_holds_them():
    diagnosis = load("lineworld_diagnosis")
    actions = diagnosis.ACTIONS
    right = actions >= 0
    # Row 0: lower loss to the right, but pushed down on the way (held); row 1: the
    # loss is lowest where the policy is (prefers left); row 2: lower loss to the
    # right and pushed up all the way (moving right); row 3 goes right already.
    loss_right_lower = torch.where(right, -1.0, 0.0)
    loss_left_lower = torch.where(right, 1.0, 0.0)
    push_down, push_up = torch.full_like(actions, -1.0), torch.ones_like(actions)
    field = {
        "policy": torch.tensor([-1.0, -1.0, -0.5, 0.5]),
        "actor_loss": torch.stack([loss_right_lower, loss_left_lower, loss_right_lower, loss_left_lower]),
        "force": torch.stack([push_down, push_up, push_up, push_down]),
    }
    assert diagnosis.classify(field) == {"prefers_left": [1], "held": [0], "moving_right": [2]}


def test_diagnosis_reads_a_reproduction_run_and_plots_its_force_field(tmp_path, capsys):
    from prdc_torchrl.experiments.lineworld import make_jobs
    from prdc_torchrl.experiments.sweep import run_job

    (job,) = make_jobs(tmp_path, 1, 20, 1, ("hard",), ("prdc",), ("trainer.steps_per_batch=10",))
    run_job(job)
    run_dir = tmp_path / "lineworld-hard" / "prdc" / "seed_0"
    found = load("lineworld_diagnosis").main([str(run_dir)])
    rows = found["prefers_left"] + found["held"] + found["moving_right"]
    left = int(re.search(r"goes left at (\d+) of 50 dataset states", capsys.readouterr().out)[1])
    assert len(set(rows)) == len(rows) == left
    assert (run_dir / "force.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_diagnosis_refuses_a_directory_that_is_not_a_run(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a run directory"):
        load("lineworld_diagnosis").main([str(tmp_path)])


def test_policy_support_mse_is_per_action_dimension():
    from types import SimpleNamespace

    from tensordict.nn import TensorDictModule

    zero_policy = TensorDictModule(lambda obs: torch.zeros(len(obs), 2), ["observation"], ["action"])
    loss = SimpleNamespace(tensor_keys=SimpleNamespace(action="action"), vae_network=None)
    action = torch.tensor([[1.0, -1.0], [0.5, 0.5]])
    found = load("policy_support").support(loss, zero_policy, torch.zeros(2, 3), action, seed=0)
    assert found == {"mse": pytest.approx((1 + 1 + 0.25 + 0.25) / 4), "saturated": 0.0}


def test_policy_support_counts_actions_at_the_bound_as_saturated():
    from types import SimpleNamespace

    from tensordict.nn import TensorDictModule

    policy = TensorDictModule(lambda obs: torch.tensor([[1.0, 0.995], [-1.0, 0.98]]), ["observation"], ["action"])
    loss = SimpleNamespace(tensor_keys=SimpleNamespace(action="action"), vae_network=None)
    found = load("policy_support").support(loss, policy, torch.zeros(2, 3), torch.zeros(2, 2), seed=0)
    assert found["saturated"] == 0.75


def test_policy_support_reads_a_spot_run_and_scores_three_actions_with_its_vae(tmp_path, capsys):
    from prdc_torchrl.experiments.lineworld import make_jobs
    from prdc_torchrl.experiments.sweep import run_job

    (job,) = make_jobs(tmp_path, 1, 20, 1, ("hard",), ("spot",), ("trainer.steps_per_batch=10",))
    run_job(job)
    (found,) = load("policy_support").main([str(tmp_path / "lineworld-hard" / "spot" / "seed_0"), "--states", "64"])
    assert set(found) == {"mse", "saturated", "neg_elbo_policy", "neg_elbo_dataset", "neg_elbo_uniform"}
    assert all(math.isfinite(v) for v in found.values())
    assert "spot on lineworld-hard, seed 0, step 20" in capsys.readouterr().out
