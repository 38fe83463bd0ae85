"""prdc-train: config composition, end-to-end runs, resume, logging and bad input."""

import csv
import inspect
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from hydra.utils import get_method
from omegaconf import OmegaConf

from prdc_torchrl.data import DatasetError, DatasetNotFoundError
from prdc_torchrl.loggers import make_logger, wandb_mode
from prdc_torchrl.tasks import TASKS, make_gym_env
from prdc_torchrl.train import CONFIG_DIR, _check_task_argument, build_trainer, train

TASK_FILES = sorted(p.stem for p in (Path(CONFIG_DIR) / "task").glob("*.yaml"))
ALGORITHMS = sorted(p.stem for p in (Path(CONFIG_DIR) / "algorithm").glob("*.yaml"))
# Groups whose node is the keyword arguments of its `_target_`.
TARGET_GROUPS = ("dataset", "network", "loss", "optim", "trainer", "logger")
SHORT = [
    "trainer.total_steps=20", "trainer.steps_per_batch=10", "trainer.eval_interval=20",
    "trainer.eval_episodes=1", "trainer.eval_max_steps=5", "trainer.progress_bar=false",
    "logger=none",
]


def composed(*overrides):
    with initialize_config_dir(version_base="1.3", config_dir=CONFIG_DIR):
        return compose("config", overrides=list(overrides))


@pytest.mark.parametrize("task", TASK_FILES)
def test_every_task_config_composes_and_every_key_reaches_an_argument(task):
    cfg = composed(f"task={task}", "trainer.total_steps=200")
    for group in TARGET_GROUPS:
        node = OmegaConf.to_container(cfg[group], resolve=True)
        target = get_method(node.pop("_target_"))
        node.pop("_partial_", None)
        # bind_partial raises TypeError on any key that is not a parameter.
        inspect.signature(target).bind_partial(**node)
    unresolved = json.dumps(OmegaConf.to_container(composed(f"task={task}"), resolve=False))
    for key in cfg.task:
        assert key == "name" or f"${{task.{key}}}" in unresolved, f"task.{key} reaches nothing"


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_every_algorithm_builds_its_pipeline_on_lineworld(algorithm, tmp_path):
    cfg = composed("task=lineworld-hard", f"algorithm={algorithm}", *SHORT)
    summary = train(cfg, tmp_path, algorithm)
    assert summary["steps"] == 20
    assert np.isfinite(summary["final_score"])


def test_task_list_matches_the_task_registry():
    assert set(TASK_FILES) == set(TASKS)


def test_paper_defaults_of_the_trainer_and_optimiser():
    cfg = composed("task=hopper-medium-v2")
    assert cfg.trainer.total_steps == 1_000_000 and cfg.trainer.batch_size == 256
    assert composed("task=lineworld-hard").trainer.total_steps == 10_000
    assert cfg.optim.actor_lr == 3e-4 and cfg.optim.critic_lr == 3e-4
    assert (cfg.optim.tau, cfg.optim.policy_freq) == (0.005, 2)
    assert (cfg.loss.policy_noise, cfg.loss.noise_clip, cfg.loss.k) == (0.2, 0.5, 1)
    assert (cfg.loss.alpha, cfg.loss.beta, cfg.loss.gamma) == (2.5, 2.0, 0.99)
    antmaze = composed("task=antmaze-large-play-v2")
    assert (antmaze.optim.critic_lr, antmaze.loss.gamma) == (1e-3, 0.995)
    assert (antmaze.loss.alpha, antmaze.loss.beta) == (20.0, 15.0)
    assert (antmaze.dataset.reward_scale, antmaze.dataset.reward_shift) == (10000.0, -1.0)


def test_command_line_override_reaches_the_loss():
    assert composed("task=hopper-medium-v2", "loss.beta=5").loss.beta == 5


def test_unknown_config_key_fails_with_hydras_message():
    with pytest.raises(ConfigCompositionException, match="loss.bogus"):
        composed("loss.bogus=1")


def test_unknown_task_names_close_matches():
    with pytest.raises(SystemExit, match="Unknown task 'hoper-medium-v2'. Close names: hopper-medium-v2"):
        _check_task_argument(["task=hoper-medium-v2"])


def test_seed_zero_is_a_real_seed(tmp_path):
    first = build_trainer(composed("seed=0", *SHORT), tmp_path / "a", "prdc")
    second = build_trainer(composed("seed=0", *SHORT), tmp_path / "b", "prdc")
    other = build_trainer(composed("seed=1", *SHORT), tmp_path / "c", "prdc")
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


def test_resumed_run_matches_uninterrupted_run(tmp_path):
    common = ["task=lineworld-superhard", "trainer.steps_per_batch=25", "trainer.log_interval=0",
              "trainer.eval_interval=50", "trainer.eval_episodes=1", "trainer.eval_max_steps=5",
              "trainer.progress_bar=false", "logger=csv"]
    straight = tmp_path / "straight"
    train(composed(*common, "trainer.total_steps=100"), straight, "prdc")
    killed = tmp_path / "killed"
    train(composed(*common, "trainer.total_steps=50"), killed, "prdc")
    train(composed(*common, "trainer.total_steps=100", "resume=true"), killed, "prdc")
    a, b = train_metrics(straight), train_metrics(killed)
    for name in ("train/loss_qvalue", "train/loss_actor", "train/dc_loss"):
        after = [v for v in a[name] if v[0] > 50]
        assert after and after == [v for v in b[name] if v[0] > 50], name


def test_resume_without_checkpoint_and_rerun_over_checkpoint_fail(tmp_path):
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        build_trainer(composed("resume=true", *SHORT), tmp_path, "prdc")
    train(composed(*SHORT), tmp_path, "prdc")
    with pytest.raises(FileExistsError, match="resume=true"):
        build_trainer(composed(*SHORT), tmp_path, "prdc")


def test_non_writable_run_dir_fails_clearly(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(PermissionError, match="not writable"):
        build_trainer(composed(*SHORT), blocker / "run", "prdc")


def test_missing_dataset_file_fails_and_leaves_no_checkpoint(tmp_path):
    cfg = composed("task=hopper-medium-v2", f"dataset.path={tmp_path / 'missing.hdf5'}", *SHORT)
    with pytest.raises(DatasetNotFoundError, match="missing.hdf5"):
        build_trainer(cfg, tmp_path / "run", "prdc")
    assert not (tmp_path / "run" / "checkpoint").exists()


def test_cli_failure_before_training_leaves_no_run_directory(tmp_path):
    run_dir = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "-m", "prdc_torchrl.train", "task=hopper-medium-v2",
         f"dataset.path={tmp_path / 'missing.hdf5'}", f"hydra.run.dir={run_dir}"],
        capture_output=True, text=True, timeout=120,
    )
    assert result.returncode != 0
    assert "missing.hdf5 does not exist" in result.stderr
    assert not run_dir.exists()


def test_dataset_that_does_not_match_the_env_fails(tmp_path):
    cfg = composed("task=hopper-medium-v2", "dataset.source=lineworld:easy", *SHORT)
    with pytest.raises(DatasetError, match="lineworld:easy"):
        build_trainer(cfg, tmp_path, "prdc")


def hopper_rollouts(steps=600, seed=0):
    """A small D4RL-format hopper dataset from random actions in the eval env's model."""
    env = make_gym_env("hopper-medium-v2")
    rng = np.random.default_rng(seed)
    rows = {k: [] for k in ("observations", "actions", "rewards", "terminals", "timeouts", "next_observations")}
    obs, _ = env.reset(seed=seed)
    for t in range(steps):
        action = rng.uniform(-1, 1, 3).astype(np.float32)
        next_obs, reward, terminated, _, _ = env.step(action)
        timeout = not terminated and (t + 1) % 100 == 0
        for key, value in zip(rows, (obs, action, reward, terminated, timeout, next_obs)):
            rows[key].append(value)
        obs = env.reset()[0] if terminated or timeout else next_obs
    return {k: np.asarray(v, dtype=np.float32 if k not in ("terminals", "timeouts") else bool)
            for k, v in rows.items()}


@pytest.fixture(scope="module")
def hopper_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "hopper.hdf5"
    with h5py.File(path, "w") as handle:
        for key, value in hopper_rollouts().items():
            handle[key] = value
    return path


def test_nan_in_the_dataset_fails_naming_the_key(hopper_file, tmp_path):
    bad = tmp_path / "bad.hdf5"
    with h5py.File(hopper_file) as src, h5py.File(bad, "w") as dst:
        for key in src:
            dst[key] = src[key][()]
        rewards = dst["rewards"][()]
        rewards[7] = np.nan
        dst["rewards"][...] = rewards
    with pytest.raises(DatasetError, match="reward"):
        build_trainer(composed("task=hopper-medium-v2", f"dataset.path={bad}", *SHORT), tmp_path / "r", "prdc")


def test_local_hopper_dataset_trains_and_evaluates_end_to_end_from_the_cli(hopper_file, tmp_path):
    run_dir = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "-m", "prdc_torchrl.train", "task=hopper-medium-v2",
         f"dataset.path={hopper_file}", "trainer.total_steps=200", "trainer.steps_per_batch=50",
         "trainer.eval_interval=100", "trainer.eval_episodes=2", "trainer.eval_max_steps=50",
         "trainer.log_interval=0", f"hydra.run.dir={run_dir}"],
        capture_output=True, text=True, timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["steps"] == 200 and np.isfinite(summary["final_score"])
    with (run_dir / "evaluations.csv").open() as handle:
        assert [int(r["step"]) for r in csv.DictReader(handle)] == [100, 200]
    metrics = train_metrics(run_dir)
    for name in ("train/loss_actor", "train/dc_loss", "train/nn_distance", "train/lmbd",
                 "eval/normalized_score", "time/steps_per_s"):
        assert name in metrics, sorted(metrics)
    assert "final score (mean of the last 10 evaluations)" in result.stdout


def test_ctrl_c_stops_at_a_boundary_and_leaves_a_resumable_checkpoint(tmp_path):
    run_dir = tmp_path / "run"
    common = ["task=lineworld-hard", "network.hidden=[16,16]", "trainer.eval_interval=1000000",
              "trainer.steps_per_batch=10", "trainer.progress_bar=false", "logger=none",
              f"hydra.run.dir={run_dir}"]
    process = subprocess.Popen(
        [sys.executable, "-m", "prdc_torchrl.train", "trainer.total_steps=1000000", *common],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    deadline = time.monotonic() + 120
    while not (run_dir / "run.json").exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(2.0)  # inside trainer.train(), under stop_on_signal
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 0, stderr[-3000:]
    steps = json.loads((run_dir / "summary.json").read_text())["steps"]
    assert 0 < steps < 1_000_000
    resumed = subprocess.run(
        [sys.executable, "-m", "prdc_torchrl.train", f"trainer.total_steps={steps + 20}",
         "resume=true", *common],
        capture_output=True, text=True, timeout=120,
    )
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert f"Resumed {run_dir} at step {steps}." in resumed.stdout
    assert json.loads((run_dir / "summary.json").read_text())["steps"] == steps + 20


def test_joblib_sweep_runs_every_job(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "prdc_torchrl.train", "-m", "hydra/launcher=joblib",
         "hydra.launcher.n_jobs=2", "seed=0,1", *SHORT, f"hydra.sweep.dir={tmp_path}"],
        capture_output=True, text=True, timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    seeds = sorted(json.loads(p.read_text())["seed"] for p in tmp_path.rglob("summary.json"))
    assert seeds == [0, 1]


def test_slurm_launcher_preset_composes():
    with initialize_config_dir(version_base="1.3", config_dir=CONFIG_DIR):
        cfg = compose("config", overrides=["hydra/launcher=prdc_slurm"], return_hydra_config=True)
    assert "submitit" in cfg.hydra.launcher._target_
    assert cfg.hydra.launcher.gpus_per_node == 1


def test_wandb_without_credentials_logs_offline(tmp_path, monkeypatch):
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.netrc
    monkeypatch.setenv("NETRC", str(tmp_path / "none"))
    assert wandb_mode("auto") == "offline"
    logger = make_logger(backend="wandb", run_dir=tmp_path, exp_name="t", hparams={"seed": 0})
    logger.log_scalar("train/loss_actor", 1.0, step=1)
    logger.experiment.finish()
    assert list((tmp_path / "wandb").glob("offline-run-*"))


def test_wandb_mode_env_var_forces_offline(monkeypatch):
    monkeypatch.setenv("WANDB_API_KEY", "x" * 40)
    monkeypatch.setenv("WANDB_MODE", "offline")
    assert wandb_mode("auto") == "offline"
    monkeypatch.delenv("WANDB_MODE")
    assert wandb_mode("auto") == "online"
    with pytest.raises(ValueError, match="logger.mode"):
        wandb_mode("sometimes")
