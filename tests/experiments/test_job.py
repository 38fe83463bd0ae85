"""One training run from a composed config: composition, runs, resume, records, bad input."""

import csv
import inspect
import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from hydra.utils import get_method
from omegaconf import OmegaConf

from helpers import write_hopper_file

from prdc_torchrl.config import CONFIG_DIR, GROUPS
from prdc_torchrl.data import DatasetError, DatasetNotFoundError
from prdc_torchrl.envs.tasks import TASKS
from prdc_torchrl.errors import ConfigError, RunDirectoryError
from prdc_torchrl.experiments.job import build_trainer, compose_config, train

ALGORITHMS = sorted(p.stem for p in (CONFIG_DIR / "algorithm").glob("*.yaml"))
SHORT = [
    "trainer.total_steps=20", "trainer.steps_per_batch=10", "trainer.eval_interval=20",
    "trainer.eval_episodes=1", "trainer.eval_max_steps=5", "trainer.progress_bar=false",
    "logger=none",
]


@pytest.mark.parametrize("task", sorted(TASKS))
def test_every_task_composes_and_every_key_reaches_an_argument(task):
    cfg = compose_config([f"task={task}", "trainer.total_steps=200"])
    for group in GROUPS:
        node = OmegaConf.to_container(cfg[group], resolve=True)
        target = get_method(node.pop("_target_"))
        node.pop("_partial_", None)
        # bind_partial raises TypeError on any key that is not a parameter.
        inspect.signature(target).bind_partial(**node)


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_every_algorithm_trains_and_evaluates_on_lineworld(algorithm, tmp_path):
    cfg = compose_config(["task=lineworld-hard", f"algorithm={algorithm}", "network.hidden=[16]", *SHORT])
    trainer = build_trainer(cfg, tmp_path, algorithm)
    before = [p.detach().clone() for p in trainer.loss_module.parameters()]
    trainer.train()
    after = list(trainer.loss_module.parameters())
    assert trainer.optimization_stepper.update_counter == 20
    assert any(not torch.equal(a, b) for a, b in zip(before, after)), "no parameter was trained"
    (evaluation,) = trainer.evaluator.history
    assert evaluation["step"] == 20 and np.isfinite(evaluation["normalized_score"])


@pytest.mark.parametrize("algorithm", ["prdc", "td3bc", "td3", "spot", "doge"])
def test_the_losses_action_box_is_the_eval_envs_action_spec(algorithm, tmp_path, monkeypatch):
    # The factories hard-coded bounds=(-1, 1) with the env's action spec at hand.
    from prdc_torchrl.envs import tasks

    make_env = tasks.make_eval_env

    def half_box(*args, **kwargs):
        env = make_env(*args, **kwargs)
        env.action_spec.space.low.fill_(-0.5)
        env.action_spec.space.high.fill_(0.5)
        return env

    monkeypatch.setattr("prdc_torchrl.experiments.job.make_eval_env", half_box)
    monkeypatch.setattr("prdc_torchrl.experiments.job.check_action_bounds", lambda *args: None)
    trainer = build_trainer(compose_config([f"algorithm={algorithm}", *SHORT]), tmp_path, algorithm)
    assert trainer.loss_module.max_action.tolist() == [0.5]
    assert trainer.loss_module.min_action.tolist() == [-0.5]


def test_compile_true_compiles_the_td3_family_stepper(tmp_path):
    trainer = build_trainer(compose_config(["compile=true", *SHORT]), tmp_path, "prdc")
    stepper = trainer.optimization_stepper
    assert stepper._update is not type(stepper)._update.__get__(stepper)
    assert getattr(stepper._update, "_torchdynamo_orig_callable", None) is not None
    assert trainer.loss_module.deactivate_vmap is False  # the loop of critics recompiles


def test_compile_true_with_a_stepper_that_has_no_compiled_form_stops(tmp_path):
    with pytest.raises(ConfigError, match="compile=true"):
        build_trainer(compose_config(["compile=true", "algorithm=bc", *SHORT]), tmp_path, "bc")


def test_seed_zero_is_a_real_seed(tmp_path):
    first = build_trainer(compose_config(["seed=0", *SHORT]), tmp_path / "a", "prdc")
    second = build_trainer(compose_config(["seed=0", *SHORT]), tmp_path / "b", "prdc")
    other = build_trainer(compose_config(["seed=1", *SHORT]), tmp_path / "c", "prdc")
    a, b, c = (t.loss_module.actor_network_params.flatten_keys() for t in (first, second, other))
    assert all(torch.equal(a[k], b[k]) for k in a.keys())
    assert not all(torch.equal(a[k], c[k]) for k in a.keys() if k.endswith("weight"))


def train_metrics(run_dir):
    """Every logged scalar of the csv logger: {name: [(step, value), ...]}."""
    metrics = {}
    for path in Path(run_dir, "logs").rglob("*.csv"):
        name = str(path.relative_to(next(Path(run_dir, "logs").rglob("scalars")))).removesuffix(".csv")
        with path.open() as handle:
            metrics[name] = [(int(float(r[0])), float(r[1])) for r in csv.reader(handle)]
    return metrics


@pytest.mark.parametrize(("algorithm", "extra", "metrics"), [
    ("prdc", [], ("train/loss_qvalue", "train/loss_actor", "train/dc_loss")),
    # Interrupted during the VAE's pretraining, resumed into the offline phase.
    ("spot", ["network.hidden=[32]", "network.vae_hidden=[32]", "optim.vae_steps=75"],
     ("train/loss_vae", "train/loss_qvalue", "train/loss_actor", "train/neg_log_beta")),
])
def test_resumed_run_matches_uninterrupted_run(algorithm, extra, metrics, tmp_path):
    common = ["task=lineworld-superhard", f"algorithm={algorithm}", "trainer.steps_per_batch=25",
              "trainer.log_interval=0", "trainer.eval_interval=50", "trainer.eval_episodes=1",
              "trainer.eval_max_steps=5", "trainer.progress_bar=false", "logger=csv", *extra]
    straight = tmp_path / "straight"
    train(compose_config([*common, "trainer.total_steps=100"]), straight, algorithm)
    killed = tmp_path / "killed"
    train(compose_config([*common, "trainer.total_steps=50"]), killed, algorithm)
    train(compose_config([*common, "trainer.total_steps=100", "resume=true"]), killed, algorithm)
    a, b = train_metrics(straight), train_metrics(killed)
    for name in metrics:
        after = [v for v in a[name] if v[0] > 50]
        assert after and after == [v for v in b[name] if v[0] > 50], name


def test_resumed_run_evaluates_from_the_start_states_of_the_uninterrupted_run(hopper_file, tmp_path):
    # The evaluation env's generator was re-seeded on resume, so a resumed run's later
    # evaluations started from other reset states than the uninterrupted run's. Hopper's
    # reset noise makes the returns differ when that happens (lineworld's cannot show it).
    common = ["task=hopper-medium-v2", f"dataset.path={hopper_file}", "network.hidden=[16]",
              "trainer.steps_per_batch=10", "trainer.eval_interval=20", "trainer.eval_episodes=2",
              "trainer.eval_max_steps=30", "trainer.progress_bar=false", "logger=none"]
    straight, killed = tmp_path / "straight", tmp_path / "killed"
    train(compose_config([*common, "trainer.total_steps=60"]), straight, "td3bc")
    train(compose_config([*common, "trainer.total_steps=20"]), killed, "td3bc")
    train(compose_config([*common, "trainer.total_steps=60", "resume=true"]), killed, "td3bc")
    a, b = ((straight / "evaluations.csv").read_text(), (killed / "evaluations.csv").read_text())
    assert a.count("\n") == 4 and a == b


def test_resume_without_checkpoint_and_rerun_over_checkpoint_fail(tmp_path):
    with pytest.raises(RunDirectoryError, match="holds no checkpoint yet"):
        build_trainer(compose_config(["resume=true", *SHORT]), tmp_path, "prdc")
    train(compose_config(SHORT), tmp_path, "prdc")
    with pytest.raises(RunDirectoryError, match="resume=true"):
        build_trainer(compose_config(SHORT), tmp_path, "prdc")


def test_non_writable_run_dir_fails_clearly(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(RunDirectoryError, match="not writable"):
        build_trainer(compose_config(SHORT), blocker / "run", "prdc")


def test_missing_dataset_file_fails_and_leaves_no_checkpoint(tmp_path):
    cfg = compose_config(["task=hopper-medium-v2", f"dataset.path={tmp_path / 'missing.hdf5'}", *SHORT])
    with pytest.raises(DatasetNotFoundError, match="missing.hdf5"):
        build_trainer(cfg, tmp_path / "run", "prdc")
    assert not (tmp_path / "run" / "checkpoint").exists()


def test_dataset_that_does_not_match_the_env_fails(tmp_path):
    cfg = compose_config(["task=hopper-medium-v2", "dataset.source=lineworld:easy", *SHORT])
    with pytest.raises(DatasetError, match="lineworld:easy"):
        build_trainer(cfg, tmp_path, "prdc")


@pytest.fixture(scope="module")
def hopper_file(tmp_path_factory):
    return write_hopper_file(tmp_path_factory.mktemp("data") / "hopper.hdf5")


def test_nan_in_the_dataset_fails_naming_the_key_and_the_file(hopper_file, tmp_path):
    bad = tmp_path / "bad.hdf5"
    with h5py.File(hopper_file) as src, h5py.File(bad, "w") as dst:
        for key in src:
            dst[key] = src[key][()]
        rewards = dst["rewards"][()]
        rewards[7] = np.nan
        dst["rewards"][...] = rewards
    cfg = compose_config(["task=hopper-medium-v2", f"dataset.path={bad}", *SHORT])
    with pytest.raises(DatasetError, match=r"hdf5:.*bad\.hdf5.*reward"):
        build_trainer(cfg, tmp_path / "r", "prdc")


def test_a_local_file_is_named_as_such_in_errors_and_records(hopper_file, tmp_path):
    # A dataset.path file was once reported as the task's d4rl id.
    mismatch = compose_config(["task=walker2d-random-v2", f"dataset.path={hopper_file}", *SHORT])
    with pytest.raises(DatasetError, match=r"hdf5:.*hopper\.hdf5") as caught:
        build_trainer(mismatch, tmp_path / "a", "prdc")
    assert "d4rl:walker2d-random-v2" not in str(caught.value)
    summary = train(compose_config(["task=hopper-medium-v2", f"dataset.path={hopper_file}", *SHORT]),
                    tmp_path / "b", "prdc")
    record = json.loads((tmp_path / "b" / "run.json").read_text())
    assert record["data"]["source"] == f"hdf5:{hopper_file.resolve()}"
    assert len(record["data"]["sha256"]) == 64 and record["data"]["transitions"] > 0
    assert summary["data"] == record["data"]


def test_summary_is_valid_json_and_says_what_the_final_score_averages(tmp_path):
    cfg = compose_config([*SHORT, "trainer.total_steps=60", "trainer.eval_interval=20"])
    summary = train(cfg, tmp_path, "prdc")
    text = (tmp_path / "summary.json").read_text()
    assert "NaN" not in text and json.loads(text) == summary
    assert summary["final_evaluations"] == {"count": 3, "of": 3, "steps": [20, 60]}
    with (tmp_path / "evaluations.csv").open() as handle:
        scores = [float(r["normalized_score"]) for r in csv.DictReader(handle)]
    assert summary["final_score"] == pytest.approx(sum(scores) / 3)


def test_a_task_without_a_goal_records_no_success_rate(hopper_file, tmp_path):
    summary = train(compose_config(["task=hopper-medium-v2", f"dataset.path={hopper_file}", *SHORT]),
                    tmp_path, "td3bc")
    assert "success_rate" not in summary["last_evaluation"]
