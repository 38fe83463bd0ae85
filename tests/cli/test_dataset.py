"""prdc-dataset: info on any name prdc-train takes, and make's generated locomotion files."""

import json

import h5py
import numpy as np
import pytest

from prdc_torchrl.cli.dataset import main
from prdc_torchrl.data import load_dataset
from prdc_torchrl.envs.tasks import normalized_score


def make(tmp_path, name, *args):
    out = tmp_path / name
    assert main(["make", *args, "--out", str(out)]) == 0
    return out


def arrays(path):
    with h5py.File(path) as file:
        return {key: file[key][()] for key in ("observations", "actions", "rewards", "next_observations",
                                               "terminals", "timeouts", "infos/qpos", "infos/qvel")}


def behaviour_score(path, task):
    """The mean normalised return of the episodes that end in the file, from its arrays."""
    data = arrays(path)
    ends = np.flatnonzero(data["terminals"] | data["timeouts"])
    starts = np.concatenate([[0], ends[:-1] + 1])
    returns = [data["rewards"][a:b + 1].sum() for a, b in zip(starts, ends)]
    return float(normalized_score(task, np.mean(returns[:-1] if data["timeouts"][-1] else returns)))


def test_info_takes_a_task_name_as_prdc_train_does(capsys):
    # prdc-dataset info lineworld-hard failed with "unknown dataset source".
    assert main(["info", "lineworld-hard"]) == 0
    assert capsys.readouterr().out.startswith("dataset      lineworld:hard\ntransitions")


def test_info_on_a_d4rl_task_name_reaches_the_d4rl_source(capsys, tmp_path):
    assert main(["info", "hopper-medium-v2", "--no-download", "--root", str(tmp_path)]) == 1
    error = capsys.readouterr().err
    assert "d4rl:hopper-medium-v2" in error and "unknown dataset source" not in error


def test_make_is_deterministic_by_seed(tmp_path, capsys):
    first = arrays(make(tmp_path, "a.hdf5", "hopper-medium-expert-v2", "--size", "400"))
    again = arrays(make(tmp_path, "b.hdf5", "hopper-medium-expert-v2", "--size", "400"))
    other = arrays(make(tmp_path, "c.hdf5", "hopper-medium-expert-v2", "--size", "400", "--seed", "1"))
    assert all(np.array_equal(first[key], again[key]) for key in first)
    assert not np.array_equal(first["observations"], other["observations"])
    summary = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert summary["seed"] == 1 and set(summary["parts"]) == {"medium", "expert"}


@pytest.mark.parametrize(("task", "low", "high"), [
    # shared/locomotion/README.md, 100k transitions: hopper expert 90.2, medium 40.2, random
    # actions fall at once (D4RL's reference "random" return is 0).
    ("hopper-expert-v2", 60.0, 115.0),
    ("hopper-medium-v2", 25.0, 60.0),
    ("hopper-random-v2", -5.0, 10.0),
])
def test_a_small_file_scores_as_its_policy_does_and_trains(task, low, high, tmp_path):
    path = make(tmp_path, f"{task}.hdf5", task, "--size", "3000")
    assert low < behaviour_score(path, task) < high
    data = load_dataset(f"hdf5:{path}")
    assert data.shape == (3000,) and data["observation"].shape == (3000, 11)
    assert bool(data["next", "truncated"][-1])  # the file's unfinished episode ends in a timeout


def test_make_never_overwrites_a_file_unless_told(tmp_path, capsys):
    path = make(tmp_path, "d.hdf5", "walker2d-medium-v2", "--size", "50")
    before = path.read_bytes()
    assert main(["make", "walker2d-medium-v2", "--size", "60", "--out", str(path)]) == 2
    assert "exists" in capsys.readouterr().err and path.read_bytes() == before
    assert main(["make", "walker2d-medium-v2", "--size", "60", "--out", str(path), "--force"]) == 0
    assert arrays(path)["rewards"].shape == (60,)
    assert not list(tmp_path.glob(".*partial*"))
