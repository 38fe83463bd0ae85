"""prdc-train from the command line: runs, signals, sweeps, help, and bad input."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import write_hopper_file
from hydra import compose, initialize_config_dir

from prdc_torchrl.cli.train import check_overrides, help_text
from prdc_torchrl.config import CONFIG_DIR
from prdc_torchrl.errors import ConfigError

SHORT = [
    "trainer.total_steps=20", "trainer.steps_per_batch=10", "trainer.eval_interval=20",
    "trainer.eval_episodes=1", "trainer.eval_max_steps=5", "trainer.progress_bar=false",
    "logger=none",
]


def prdc_train(*args, timeout=300, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "prdc_torchrl.cli.train", *args],
        capture_output=True, text=True, timeout=timeout, cwd=cwd,
    )


@pytest.fixture(scope="module")
def hopper_file(tmp_path_factory):
    return write_hopper_file(tmp_path_factory.mktemp("data") / "hopper.hdf5")


def train_metrics(run_dir):
    metrics = {}
    for path in Path(run_dir, "logs").rglob("*.csv"):
        name = str(path.relative_to(next(Path(run_dir, "logs").rglob("scalars")))).removesuffix(".csv")
        with path.open() as handle:
            metrics[name] = [(int(float(r[0])), float(r[1])) for r in csv.reader(handle)]
    return metrics


def test_local_hopper_dataset_trains_and_evaluates_end_to_end(hopper_file, tmp_path):
    run_dir = tmp_path / "run"
    result = prdc_train(
        "task=hopper-medium-v2", f"dataset.path={hopper_file}", "trainer.total_steps=200",
        "trainer.steps_per_batch=50", "trainer.eval_interval=100", "trainer.eval_episodes=2",
        "trainer.eval_max_steps=50", "trainer.log_interval=0", f"hydra.run.dir={run_dir}",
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
    lines = result.stdout.splitlines()
    # One line of who, what and where first; the final score says what it averages.
    assert lines[0].startswith(f"prdc-train: prdc on hopper-medium-v2, seed 0; data hdf5:{hopper_file}")
    assert "evaluation at step 100: return" in result.stdout
    assert "final score" in lines[-1] and "last 2 of 2 evaluations (steps 100-200" in lines[-1]
    assert "Initialized LazyTensorStorage" not in result.stdout + result.stderr
    assert not list(run_dir.glob("*.log"))


def test_the_progress_bar_keeps_its_step_count_and_rate_at_80_columns(hopper_file, tmp_path):
    import os

    env = {**os.environ, "COLUMNS": "80"}
    result = subprocess.run(
        [sys.executable, "-m", "prdc_torchrl.cli.train", "task=lineworld-hard", "network.hidden=[16]",
         "trainer.total_steps=200", "trainer.steps_per_batch=50", "trainer.eval_interval=100",
         "trainer.eval_episodes=1", "logger=none", f"hydra.run.dir={tmp_path / 'run'}"],
        capture_output=True, text=True, timeout=300, env=env,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    frames = [f for f in result.stderr.replace("\r", "\n").splitlines() if "|" in f]
    assert frames and all(len(f) <= 80 for f in frames)
    assert "200/200" in frames[-1] and "it/s" in frames[-1]
    assert not any("eval/" in f or "steps_per_s" in f for f in frames)


def test_ctrl_c_stops_at_a_boundary_and_leaves_a_resumable_checkpoint(tmp_path):
    run_dir = tmp_path / "run"
    common = ["task=lineworld-hard", "network.hidden=[16,16]", "trainer.eval_interval=1000000",
              "trainer.steps_per_batch=10", "trainer.progress_bar=false", "logger=none",
              f"hydra.run.dir={run_dir}"]
    process = subprocess.Popen(
        [sys.executable, "-m", "prdc_torchrl.cli.train", "trainer.total_steps=1000000", *common],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    deadline = time.monotonic() + 120
    while not (run_dir / "run.json").exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(2.0)  # inside trainer.train(), under stop_on_signal
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 0, stderr[-3000:]
    steps = json.loads((run_dir / "summary.json").read_text())["steps"]
    assert 0 < steps < 1_000_000
    assert f"stopped at step {steps} of 1000000; the same command with resume=true" in stdout
    resumed = prdc_train(f"trainer.total_steps={steps + 20}", "resume=true", *common, timeout=120)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert f"resumed at step {steps}" in resumed.stdout
    assert json.loads((run_dir / "summary.json").read_text())["steps"] == steps + 20


def test_joblib_sweep_runs_every_job(tmp_path):
    result = prdc_train("-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "seed=0,1",
                        *SHORT, f"hydra.sweep.dir={tmp_path}")
    assert result.returncode == 0, result.stderr[-3000:]
    seeds = sorted(json.loads(p.read_text())["seed"] for p in tmp_path.rglob("summary.json"))
    assert seeds == [0, 1]


def test_slurm_launcher_preset_composes():
    with initialize_config_dir(version_base="1.3", config_dir=str(CONFIG_DIR)):
        cfg = compose("config", overrides=["hydra/launcher=prdc_slurm"], return_hydra_config=True)
    assert "submitit" in cfg.hydra.launcher._target_
    assert cfg.hydra.launcher.gpus_per_node == 1


# ------------------------------------------------------------------ bad input
def test_a_run_time_error_is_one_error_block_and_leaves_no_directories(tmp_path):
    run_dir = tmp_path / "runs" / "hopper-medium-v2" / "prdc" / "seed_0"
    result = prdc_train("task=hopper-medium-v2", f"dataset.path={tmp_path / 'missing.hdf5'}",
                        f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        f"error: dataset 'hdf5:{tmp_path / 'missing.hdf5'}': {tmp_path / 'missing.hdf5'} does not exist."
    ]
    assert not (tmp_path / "runs").exists()


def test_an_existing_run_directory_is_one_error_block(tmp_path):
    run_dir = tmp_path / "run"
    assert prdc_train(*SHORT, "network.hidden=[16]", f"hydra.run.dir={run_dir}").returncode == 0
    again = prdc_train(*SHORT, "network.hidden=[16]", f"hydra.run.dir={run_dir}")
    assert again.returncode == 2 and "Traceback" not in again.stderr
    assert again.stderr.startswith(f"error: {run_dir} already holds a run's checkpoint. Pass resume=true")


def test_a_misspelt_key_fails_before_anything_runs_with_the_close_names(tmp_path):
    result = prdc_train("loss.bta=3", f"hydra.run.dir={tmp_path / 'run'}", timeout=60)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.startswith("error: 'loss.bta' is not a setting of loss (prdc). Close settings: beta")
    assert not (tmp_path / "run").exists()


def test_hydra_full_error_shows_the_traceback_of_a_user_error(tmp_path):
    env = {**os.environ, "HYDRA_FULL_ERROR": "1"}
    result = subprocess.run(
        [sys.executable, "-m", "prdc_torchrl.cli.train", "loss.bta=3", f"hydra.run.dir={tmp_path / 'run'}"],
        capture_output=True, text=True, timeout=60, env=env,
    )
    assert result.returncode != 0
    assert "Traceback" in result.stderr and "ConfigError" in result.stderr
    assert "Close settings: beta" in result.stderr


@pytest.mark.parametrize(("overrides", "message"), [
    (["loss.bta=3"], "'loss.bta' is not a setting of loss (prdc). Close settings: beta"),
    (["+loss.bta=3"], "A key added with + reaches no argument"),
    (["algorithm=bear", "loss.beta=3"], "'loss.beta' is not a setting of loss (bear)"),
    (["algorithm=bera"], "unknown algorithm 'bera'. Close algorithm names: bear"),
    (["task=hoper-medium-v2"], "unknown task 'hoper-medium-v2'. Close task names: hopper-medium-v2"),
    (["loss=bear"], "choose the whole algorithm with algorithm=..."),
    (["trainer.total_steps=many"], "trainer.total_steps"),
    (["-m", "algorithm=prdc,bear", "loss.beta=3"], "'loss.beta' is not a setting of loss (bear)"),
])
def test_bad_overrides_name_the_problem_and_the_fix(overrides, message):
    with pytest.raises(ConfigError) as caught:
        check_overrides([o for o in overrides if not o.startswith("-")])
    assert message in str(caught.value)


def test_good_overrides_and_sweeps_pass_the_check():
    check_overrides(["task=hopper-medium-v2", "loss.alpha=5", "seed=0,1", "algorithm=prdc,td3bc",
                     "task=glob(*-medium-v2)", "hydra.run.dir=/tmp/x", "optim.tau=0.01"])


def test_help_lists_this_projects_groups_and_settings_only():
    text = help_text()
    algorithms = ", ".join(sorted(p.stem for p in (CONFIG_DIR / "algorithm").glob("*.yaml")))
    for shown in ("task ", "algorithm ", algorithms, "hopper-medium-v2", "mujoco/hopper/medium-v0",
                  "beta: 2.0", "state_candidates: 32", "total_steps: 10000"):
        assert shown in text, shown
    for hidden in ("ppo", "dqn", "brax", "habitat", "grpo", "_target_", "prdc/antmaze"):
        assert hidden not in text, hidden


def test_help_from_the_command_line_does_not_load_torch():
    code = ("import sys, runpy; sys.argv = ['prdc-train', '--help']; "
            "from prdc_torchrl.cli.train import main; main(); "
            "print('torch loaded:', 'torch' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().endswith("torch loaded: False")
