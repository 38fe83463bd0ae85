"""prdc-train's run directories: named after the settings, continued only with the
same settings, never rewritten by a command it refuses."""

import json
import os
from pathlib import Path

import pytest

from prdc_torchrl.cli.train import main

TINY = ["task=lineworld-easy", "network.hidden=[8]", "trainer.eval_interval=20", "trainer.eval_episodes=1",
        "trainer.eval_max_steps=5", "trainer.steps_per_batch=10", "trainer.progress_bar=false", "logger=none"]


def prdc_train(*args) -> int:
    """``prdc-train`` in this process; its exit status."""
    try:
        main(list(args))
    except SystemExit as stop:
        return stop.code
    return 0


def snapshot(directory: Path) -> dict[str, tuple[int, int]]:
    """Every file below ``directory`` with its size and modification time."""
    return {str(p.relative_to(directory)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(directory.rglob("*")) if p.is_file()}


@pytest.fixture()
def first_run(tmp_path, monkeypatch):
    """A finished 40-step run in ``out``, made with the default beta (2)."""
    monkeypatch.chdir(tmp_path)
    assert prdc_train(*TINY, "trainer.total_steps=40", "hydra.run.dir=out") == 0
    return tmp_path / "out"


def test_a_resume_with_a_changed_setting_is_refused_and_writes_nothing(first_run, capsys):
    # It continued at step 40 with beta = 50 and rewrote .hydra/config.yaml to say so.
    before = snapshot(first_run)
    code = prdc_train(*TINY, "trainer.total_steps=80", "loss.beta=50", "resume=true", "hydra.run.dir=out")
    error = capsys.readouterr().err
    assert code == 2
    assert error.startswith("error: resume=true would continue the run in out with other settings")
    assert "  loss.beta: 2.0 -> 50.0" in error and "another directory" in error
    assert error.count("error:") == 1 and "Traceback" not in error
    assert snapshot(first_run) == before


def test_a_rerun_with_a_changed_setting_names_it_and_leaves_the_run(first_run, capsys):
    before = snapshot(first_run)
    assert prdc_train(*TINY, "trainer.total_steps=40", "loss.alpha=3", "hydra.run.dir=out") == 2
    error = capsys.readouterr().err
    assert "out holds a run made with other settings:\n  loss.alpha: 2.5 -> 3.0" in error
    assert "resume=true" not in error
    assert snapshot(first_run) == before


def test_a_resume_may_extend_the_run_and_the_record_says_from_which_step(first_run):
    assert prdc_train(*TINY, "trainer.total_steps=60", "trainer.eval_interval=30", "resume=true",
                      "hydra.run.dir=out") == 0
    record = json.loads((first_run / "run.json").read_text())
    assert record["resumes"] == [{"step": 40, "changed": {"trainer.total_steps": [40, 60],
                                                          "trainer.eval_interval": [20, 30]}}]
    assert "total_steps: 60" in (first_run / ".hydra" / "config.yaml").read_text()
    assert json.loads((first_run / "summary.json").read_text())["steps"] == 60


def test_a_resume_cannot_shorten_a_run(first_run, capsys):
    before = snapshot(first_run)
    assert prdc_train(*TINY, "trainer.total_steps=30", "resume=true", "hydra.run.dir=out") == 2
    assert "trainer.total_steps=30 is below the 40 steps" in capsys.readouterr().err
    assert snapshot(first_run) == before


def test_a_new_setting_gets_a_run_directory_named_after_it(tmp_path, monkeypatch, capsys):
    # Every run of a task, algorithm and seed shared one directory, so `prdc-train
    # loss.beta=5` after the main job collided with it.
    monkeypatch.chdir(tmp_path)
    assert prdc_train(*TINY, "trainer.total_steps=20") == 0
    assert prdc_train(*TINY, "trainer.total_steps=20", "loss.beta=5") == 0
    runs = tmp_path / "runs" / "lineworld-easy" / "prdc"
    common = "network.hidden=[8],trainer.eval_episodes=1,trainer.eval_max_steps=5"
    assert sorted(p.parent.relative_to(runs).as_posix() for p in runs.rglob("summary.json")) == [
        f"loss.beta=5,{common}/seed_0", f"{common}/seed_0",
    ]
    # The same command twice refuses, as before, and says how to continue.
    capsys.readouterr()
    assert prdc_train(*TINY, "trainer.total_steps=20", "loss.beta=5") == 2
    assert "already holds a run's checkpoint. Pass resume=true" in capsys.readouterr().err


def test_the_run_directory_leaves_out_what_a_resume_may_change(tmp_path, monkeypatch):
    # Extending a run with trainer.total_steps=... resume=true must find the run.
    monkeypatch.chdir(tmp_path)
    assert prdc_train(*TINY, "trainer.total_steps=20") == 0
    assert prdc_train(*TINY, "trainer.total_steps=40", "resume=true") == 0
    (summary,) = (tmp_path / "runs").rglob("summary.json")
    assert json.loads(summary.read_text())["steps"] == 40


def test_resume_with_nothing_to_continue_writes_no_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert prdc_train(*TINY, "resume=true", "loss.beta=7") == 2
    assert "no run in" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_help_shows_the_settings_of_the_chosen_algorithm_and_task(capsys):
    # --help ignored the command line and printed algorithm=prdc on lineworld-superhard.
    assert prdc_train("task=hopper-medium-v2", "algorithm=td3bc", "loss.alpha=3", "--help") == 0
    text = capsys.readouterr().out
    assert "The settings of algorithm=td3bc on task=hopper-medium-v2, with loss.alpha=3" in text
    assert "source: d4rl:hopper-medium-v2" in text and "alpha: 3.0" in text and "beta:" not in text


@pytest.mark.parametrize("bad", [
    ("dataset.reward_scale=0", "dataset.reward_scale=0.0: must be a number > 0"),
    ("network.hidden=[64,0]", "network.hidden=[64, 0]: must be a non-empty list of integers >= 1"),
    ("loss.beta=-1", "loss.beta=-1.0: must be a number > 0"),
    ("loss.gamma=1.5", "loss.gamma=1.5: must be a number in [0, 1]"),
    ("optim.actor_lr=0", "optim.actor_lr=0.0: must be a number in (0, 1]"),
    ("optim.tau=2", "optim.tau=2.0: must be a number in (0, 1]"),
    ("trainer.total_steps=-5", "trainer.total_steps=-5: must be an integer >= 1"),
    ("trainer.eval_episodes=0", "trainer.eval_episodes=0: must be an integer >= 1"),
    ("trainer.total_steps=abc", "trainer.total_steps=abc: Value 'abc' of type 'str' could not be converted to Integer"),
    ("loss.k_mode=median", "loss.k_mode='median': must be one of 'kth', 'mean'"),
    ("logger=wandb logger.mode=sideways", "logger.mode='sideways': must be one of 'auto', 'online', 'offline'"),
    ("seed=-1", "seed=-1: must be an integer in [0, 2**32)"),
    ("threads=0", "threads=0: must be an integer >= 1"),
    ("-m loss.beta=1,-2", "loss.beta=-2.0: must be a number > 0"),
], ids=lambda bad: bad[0] if isinstance(bad, tuple) else bad)
def test_an_invalid_value_stops_before_anything_runs(bad, tmp_path, monkeypatch, capsys):
    # loss.beta=-1 ended in a Hydra traceback; trainer.total_steps=-5 left .hydra/ and
    # empty log folders behind; trainer.total_steps=abc said only "Error merging override".
    monkeypatch.chdir(tmp_path)
    assert prdc_train(*bad[0].split(), "trainer.total_steps=10" if "total_steps" not in bad[0] else "seed=0") == 2
    error = capsys.readouterr().err
    assert error.startswith("error: invalid settings; nothing was run or written:\n")
    assert f"  {bad[1]}" in error.splitlines()
    assert error.count("error:") == 1 and "Traceback" not in error
    assert not any(tmp_path.iterdir())
