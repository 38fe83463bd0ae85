r"""Tests of dataset loading (``prdc_torchrl.data``) and the ``prdc-dataset`` CLI.

All data is hand-built with known values; the d4rl and minari sources run offline:
the D4RL download is served from a local file by patching ``urlretrieve`` (so
torchrl's whole download, conversion and cache code runs), and the Minari datasets
are created locally in a temporary ``MINARI_DATASETS_PATH``.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
import urllib.error
import urllib.request
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from prdc_torchrl.data import (
    DatasetDownloadError,
    DatasetError,
    DatasetNotFoundError,
    check_dims,
    dataset_info,
    load_dataset,
)
from prdc_torchrl.cli.dataset import main

OBS_DIM, ACT_DIM = 11, 3
# hopper-like file of 9 rows: episode 0 = rows 0-2 ending in a terminal, episode 1 =
# rows 3-6 ending in a timeout, episode 2 = rows 7-8 cut by the end of the file
N_ROWS, TERMINAL_ROW, TIMEOUT_ROW = 9, 2, 6
D4RL_ID = "hopper-medium-v2"
TORCHRL_IMPORT_WARNING = r"Creating \w+ which inherits from WeightUpdaterBase is deprecated"


def hopper_like_arrays(*, next_observations: bool = True) -> dict[str, np.ndarray]:
    r"""A D4RL-format dict of arrays whose values are exact in float32."""
    rows = np.arange(N_ROWS, dtype=np.float32)[:, None]
    observations = rows + np.arange(OBS_DIM, dtype=np.float32) / 16
    terminals = np.zeros(N_ROWS, dtype=bool)
    terminals[TERMINAL_ROW] = True
    timeouts = np.zeros(N_ROWS, dtype=bool)
    timeouts[TIMEOUT_ROW] = True
    arrays = {
        "observations": observations,
        "actions": (rows * ACT_DIM + np.arange(ACT_DIM, dtype=np.float32)) / 32,
        "rewards": rows[:, 0] / 4,
        "terminals": terminals,
        "timeouts": timeouts,
        "infos/qpos": np.zeros((N_ROWS, 6), dtype=np.float32),
        "metadata/algorithm": np.bytes_("hand-built"),
    }
    if next_observations:
        arrays["next_observations"] = observations + 0.5
    return arrays


def write_d4rl_hdf5(path: Path, data: dict[str, np.ndarray]) -> Path:
    r"""Writes ``data`` as an HDF5 file; ``"a/b"`` keys become datasets in groups."""
    with h5py.File(path, "w") as file:
        for key, value in data.items():
            file[key] = value
    return path


@pytest.fixture
def hopper_file(tmp_path) -> Path:
    return write_d4rl_hdf5(tmp_path / "hopper.hdf5", hopper_like_arrays())


@pytest.fixture
def hopper_file_without_next_obs(tmp_path) -> Path:
    arrays = hopper_like_arrays(next_observations=False)
    return write_d4rl_hdf5(tmp_path / "hopper_no_next.hdf5", arrays)


def rows_of(values, rows) -> torch.Tensor:
    return torch.as_tensor(np.asarray(values)[rows])


def assert_same_transitions(actual, expected):
    keys = set(expected.keys(include_nested=True, leaves_only=True))
    assert set(actual.keys(include_nested=True, leaves_only=True)) == keys
    assert actual.batch_size == expected.batch_size
    for key in keys:
        assert actual[key].dtype == expected[key].dtype, key
        assert torch.equal(actual[key], expected[key]), key


# ----------------------------------------------------------------------------- hdf5


def test_hdf5_layout_and_exact_values(hopper_file):
    data = load_dataset(f"hdf5:{hopper_file}")
    arrays = hopper_like_arrays()
    assert data.batch_size == torch.Size([N_ROWS])
    assert set(data.keys(include_nested=True, leaves_only=True)) == {
        "observation",
        "action",
        "episode",
        ("next", "observation"),
        ("next", "reward"),
        ("next", "done"),
        ("next", "terminated"),
        ("next", "truncated"),
    }
    assert torch.equal(data["observation"], torch.as_tensor(arrays["observations"]))
    assert torch.equal(data["action"], torch.as_tensor(arrays["actions"]))
    assert torch.equal(
        data["next", "observation"], torch.as_tensor(arrays["next_observations"])
    )
    assert torch.equal(data["next", "reward"], torch.as_tensor(arrays["rewards"])[:, None])
    assert data["next", "done"].shape == (N_ROWS, 1)
    assert data["episode"].dtype == torch.int64


def test_timeout_is_not_terminal(hopper_file):
    data = load_dataset(f"hdf5:{hopper_file}")
    terminated = data["next", "terminated"].squeeze(-1)
    truncated = data["next", "truncated"].squeeze(-1)
    assert terminated.nonzero().flatten().tolist() == [TERMINAL_ROW]
    assert truncated.nonzero().flatten().tolist() == [TIMEOUT_ROW]
    assert data["next", "done"].squeeze(-1).nonzero().flatten().tolist() == [
        TERMINAL_ROW,
        TIMEOUT_ROW,
    ]


def test_episodes_split_after_terminal_and_timeout(hopper_file):
    data = load_dataset(f"hdf5:{hopper_file}")
    assert data["episode"].tolist() == [0, 0, 0, 1, 1, 1, 1, 2, 2]


def test_missing_next_obs_drops_timeout_and_end_of_file_transitions(
    hopper_file_without_next_obs,
):
    data = load_dataset(f"hdf5:{hopper_file_without_next_obs}")
    kept = [0, 1, 2, 3, 4, 5, 7]
    observations = hopper_like_arrays()["observations"]
    assert torch.equal(data["observation"], rows_of(observations, kept))
    assert data["episode"].tolist() == [0, 0, 0, 1, 1, 1, 2]
    assert not data["next", "truncated"].any()
    # the non-terminal transitions (file rows 0, 1, 3, 4, 5, 7) continue in the next row
    non_terminal = [0, 1, 3, 4, 5, 6]
    following = rows_of(observations, [1, 2, 4, 5, 6, 8])
    assert torch.equal(data["next", "observation"][non_terminal], following)


def test_terminal_next_obs_is_not_the_next_episodes_first_state(
    hopper_file_without_next_obs,
):
    data = load_dataset(f"hdf5:{hopper_file_without_next_obs}")
    assert data["next", "terminated"][TERMINAL_ROW].item()
    assert torch.equal(data["next", "observation"][TERMINAL_ROW], torch.zeros(OBS_DIM))


def test_plain_h5_path_is_read_as_hdf5(tmp_path):
    path = write_d4rl_hdf5(tmp_path / "hopper.h5", hopper_like_arrays())
    assert torch.equal(
        load_dataset(str(path))["observation"],
        torch.as_tensor(hopper_like_arrays()["observations"]),
    )


def test_missing_file_raises_not_found_naming_the_path(tmp_path):
    path = tmp_path / "absent.hdf5"
    with pytest.raises(DatasetNotFoundError, match="does not exist") as info:
        load_dataset(f"hdf5:{path}")
    assert isinstance(info.value, FileNotFoundError)
    assert str(path) in str(info.value)


def test_non_hdf5_file_is_rejected(tmp_path):
    path = tmp_path / "notes.hdf5"
    path.write_text("observations,actions\n")
    with pytest.raises(DatasetError, match="not an HDF5 file"):
        load_dataset(str(path))


def test_truncated_hdf5_is_reported_as_corrupt(hopper_file, tmp_path):
    cut = tmp_path / "cut.hdf5"
    cut.write_bytes(hopper_file.read_bytes()[:1500])
    with pytest.raises(DatasetError, match="truncated or corrupt"):
        load_dataset(str(cut))


def test_missing_required_key_is_named(tmp_path):
    arrays = hopper_like_arrays()
    del arrays["timeouts"]
    path = write_d4rl_hdf5(tmp_path / "no_timeouts.hdf5", arrays)
    with pytest.raises(DatasetError, match=r"lacks the D4RL keys \['timeouts'\]"):
        load_dataset(str(path))


def test_length_mismatch_names_the_lengths(tmp_path):
    arrays = hopper_like_arrays()
    arrays["rewards"] = arrays["rewards"][:-1]
    path = write_d4rl_hdf5(tmp_path / "short_rewards.hdf5", arrays)
    with pytest.raises(DatasetError, match="different lengths") as info:
        load_dataset(str(path))
    assert "'rewards': 8" in str(info.value) and "'observations': 9" in str(info.value)


@pytest.mark.parametrize(
    "file_key, entry",
    [
        ("observations", "'observation'"),
        ("actions", "'action'"),
        ("rewards", r"\('next', 'reward'\)"),
    ],
)
def test_non_finite_values_report_key_and_row_count(tmp_path, file_key, entry):
    arrays = hopper_like_arrays()
    arrays[file_key][4] = np.nan
    arrays[file_key][5] = np.inf
    path = write_d4rl_hdf5(tmp_path / "nan.hdf5", arrays)
    with pytest.raises(DatasetError, match=f"{entry} has NaN/inf in 2 of 9 transitions"):
        load_dataset(str(path))


def test_unknown_prefix_lists_valid_forms():
    with pytest.raises(ValueError, match="unknown dataset source 'd5rl:hopper'") as info:
        load_dataset("d5rl:hopper")
    for form in ("d4rl:<id>", "minari:<id>", "hdf5:<path>", "lineworld:<name>", ".h5"):
        assert form in str(info.value)


def test_empty_dataset_name_is_rejected():
    with pytest.raises(DatasetError, match="names no dataset"):
        load_dataset("d4rl:")


def test_check_dims_accepts_matching_env(hopper_file):
    check_dims(load_dataset(str(hopper_file)), OBS_DIM, ACT_DIM, str(hopper_file))


def test_check_dims_names_both_mismatching_dims(hopper_file):
    data = load_dataset(str(hopper_file))
    with pytest.raises(DatasetError, match="does not match the environment") as info:
        check_dims(data, 17, 6, "d4rl:hopper-medium-v2")
    message = str(info.value)
    assert "observation dim 11 in the dataset vs 17 in the env" in message
    assert "action dim 3 in the dataset vs 6 in the env" in message
    assert "d4rl:hopper-medium-v2" in message


def test_dataset_info_exact_statistics(hopper_file):
    info = dataset_info(load_dataset(str(hopper_file)))
    offsets = np.arange(OBS_DIM) / 16
    row_std = np.arange(N_ROWS).std()  # population std, as NumPy in the PRDC code
    assert (info["transitions"], info["episodes"]) == (9, 3)
    assert (info["obs_dim"], info["act_dim"]) == (OBS_DIM, ACT_DIM)
    assert (info["terminals"], info["timeouts"]) == (1, 1)
    assert info["obs_min"] == pytest.approx(offsets)
    assert info["obs_max"] == pytest.approx(8 + offsets)
    assert info["obs_mean"] == pytest.approx(4 + offsets)
    assert info["obs_std"] == pytest.approx(np.full(OBS_DIM, row_std + 1e-3))
    assert info["act_min"] == pytest.approx([0, 1 / 32, 2 / 32])
    assert info["act_max"] == pytest.approx([24 / 32, 25 / 32, 26 / 32])
    assert info["reward_mean"] == pytest.approx(1.0)
    assert info["reward_std"] == pytest.approx(row_std / 4)
    assert (info["reward_min"], info["reward_max"]) == (0.0, 2.0)


# ----------------------------------------------------------------------------- d4rl


@pytest.fixture
def serve_d4rl_file(monkeypatch, tmp_path):
    r"""Makes torchrl's D4RL download copy a local file; returns the requested URLs."""
    monkeypatch.delenv("D4RL_DATASET_DIR", raising=False)

    def serve(arrays: dict[str, np.ndarray]) -> list[str]:
        served = write_d4rl_hdf5(tmp_path / "served.hdf5", arrays)
        requested = []

        def urlretrieve(url, filename):
            requested.append(url)
            shutil.copyfile(served, filename)

        monkeypatch.setattr(urllib.request, "urlretrieve", urlretrieve)
        return requested

    return serve


@pytest.fixture
def no_network(monkeypatch):
    def urlretrieve(url, filename):
        raise urllib.error.URLError("no network in the test")

    monkeypatch.setattr(urllib.request, "urlretrieve", urlretrieve)


def test_d4rl_download_keeps_real_next_obs_at_timeouts_and_terminals(
    serve_d4rl_file, tmp_path, hopper_file
):
    requested = serve_d4rl_file(hopper_like_arrays())
    data = load_dataset(f"d4rl:{D4RL_ID}", root=tmp_path / "cache")
    assert requested == [
        "http://rail.eecs.berkeley.edu/datasets/offline_rl/gym_mujoco_v2/hopper_medium-v2.hdf5"
    ]
    # torchrl drops the file's last row; everything else equals the hdf5 source
    expected = load_dataset(f"hdf5:{hopper_file}")[:-1]
    assert_same_transitions(data, expected)
    assert data["next", "truncated"][TIMEOUT_ROW].item()
    assert not data["next", "terminated"][TIMEOUT_ROW].item()


def test_d4rl_without_next_obs_drops_timeout_transition(
    serve_d4rl_file, tmp_path, hopper_file_without_next_obs
):
    serve_d4rl_file(hopper_like_arrays(next_observations=False))
    data = load_dataset(f"d4rl:{D4RL_ID}", root=tmp_path / "cache")
    expected = load_dataset(f"hdf5:{hopper_file_without_next_obs}")
    assert_same_transitions(data, expected)


def test_d4rl_cache_is_reused_without_network(serve_d4rl_file, tmp_path, monkeypatch):
    serve_d4rl_file(hopper_like_arrays())
    first = load_dataset(f"d4rl:{D4RL_ID}", root=tmp_path / "cache")
    monkeypatch.setattr(urllib.request, "urlretrieve", pytest.fail)
    second = load_dataset(f"d4rl:{D4RL_ID}", root=tmp_path / "cache", download=False)
    assert_same_transitions(second, first)


def test_d4rl_result_does_not_alias_the_cache(serve_d4rl_file, tmp_path):
    serve_d4rl_file(hopper_like_arrays())
    load_dataset(f"d4rl:{D4RL_ID}", root=tmp_path / "cache")["observation"].zero_()
    reloaded = load_dataset(f"d4rl:{D4RL_ID}", root=tmp_path / "cache")
    assert reloaded["observation"].abs().sum() > 0


def test_d4rl_load_does_not_leak_d4rl_dataset_dir(serve_d4rl_file, tmp_path):
    serve_d4rl_file(hopper_like_arrays())
    load_dataset(f"d4rl:{D4RL_ID}", root=tmp_path / "cache")
    assert "D4RL_DATASET_DIR" not in os.environ


def test_d4rl_download_failure_names_local_alternative(no_network, tmp_path):
    with pytest.raises(DatasetDownloadError, match="downloading .* failed .*URLError") as info:
        load_dataset(f"d4rl:{D4RL_ID}", root=tmp_path / "cache")
    message = str(info.value)
    # Both offline routes, and the one cache path the data would have gone to.
    assert "dataset.path=/path/to/file.hdf5" in message and "$MINARI_DATASETS_PATH" in message
    assert str(tmp_path / "cache" / D4RL_ID) in message and "/tmp/tmp" not in message
    assert not (tmp_path / "cache" / D4RL_ID).exists()


def test_d4rl_failed_first_build_leaves_no_partial_cache(serve_d4rl_file, tmp_path, monkeypatch):
    from tensordict import TensorDict

    serve_d4rl_file(hopper_like_arrays())
    memmap = TensorDict.memmap

    def memmap_then_disk_full(self, *args, **kwargs):
        memmap(self, *args, **kwargs)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(TensorDict, "memmap", memmap_then_disk_full)
    with pytest.raises(DatasetDownloadError, match="No space left on device"):
        load_dataset(f"d4rl:{D4RL_ID}", root=tmp_path / "cache")
    assert not (tmp_path / "cache" / D4RL_ID).exists()


def test_d4rl_without_cache_or_download_raises_not_found(no_network, tmp_path):
    with pytest.raises(DatasetNotFoundError, match="download=False"):
        load_dataset(f"d4rl:{D4RL_ID}", root=tmp_path / "cache", download=False)


def test_d4rl_unknown_id_suggests_close_matches():
    with pytest.raises(DatasetError, match="hopper-medium-v2"):
        load_dataset("d4rl:hoper-medium-v2")


def test_torchrl_default_cache_zeroes_timeout_next_obs_and_is_rejected(
    serve_d4rl_file, tmp_path
):
    serve_d4rl_file(hopper_like_arrays())
    with warnings.catch_warnings():
        # torchrl 0.15 deprecates its own weight updaters on first import
        warnings.filterwarnings("ignore", TORCHRL_IMPORT_WARNING, DeprecationWarning)
        from torchrl.data.datasets.d4rl import D4RLExperienceReplay

    replay = D4RLExperienceReplay(D4RL_ID, batch_size=1, root=tmp_path / "cache")
    stored = replay.storage[0 : len(replay)]
    # the upstream trap this module works around: a zero state after every timeout
    assert torch.equal(stored["next", "observation"][TIMEOUT_ROW], torch.zeros(OBS_DIM))
    with pytest.raises(DatasetError, match="use_truncated_as_done=True"):
        load_dataset(f"d4rl:{D4RL_ID}", root=tmp_path / "cache")


# ----------------------------------------------------------------------------- minari

MINARI_ID = "test/pendulum/tiny-v0"
# (steps, terminated, truncated) of each episode; the last one ends unflagged
MINARI_EPISODES = [(3, True, False), (4, False, True), (2, False, False)]


def minari_episode_arrays(index: int) -> dict[str, np.ndarray]:
    steps, terminated, truncated = MINARI_EPISODES[index]
    flags = np.zeros(steps, dtype=bool)
    return {
        "observations": np.arange((steps + 1) * 3, dtype=np.float32).reshape(-1, 3) / 8
        + 10 * index,
        "actions": np.linspace(-1, 1, steps, dtype=np.float32)[:, None] * (index + 1) / 4,
        "rewards": np.arange(steps, dtype=np.float64) - index / 2,
        "terminations": np.concatenate([flags[:-1], [terminated]]),
        "truncations": np.concatenate([flags[:-1], [truncated]]),
    }


@pytest.fixture(scope="module")
def minari_datasets_path(tmp_path_factory) -> Path:
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    path = tmp_path_factory.mktemp("minari_datasets")
    buffers = [
        EpisodeBuffer(id=index, infos={}, **minari_episode_arrays(index))
        for index in range(len(MINARI_EPISODES))
    ]
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MINARI_DATASETS_PATH", str(path))
        minari.create_dataset_from_buffers(
            MINARI_ID,
            buffers,
            env="Pendulum-v1",
            eval_env="Pendulum-v1",
            algorithm_name="hand-built",
            author="prdc_torchrl tests",
            author_email="tests@example.invalid",
            code_permalink="tests/test_data.py",
            description="three hand-built Pendulum episodes with known values",
        )
    return path


def test_minari_values_are_not_zeroed(minari_datasets_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(minari_datasets_path))
    data = load_dataset(f"minari:{MINARI_ID}", download=False)
    episodes = [minari_episode_arrays(i) for i in range(len(MINARI_EPISODES))]

    def cat(key, part=slice(None)):
        return torch.as_tensor(np.concatenate([episode[key][part] for episode in episodes]))

    assert torch.equal(data["observation"], cat("observations", slice(None, -1)))
    assert torch.equal(data["next", "observation"], cat("observations", slice(1, None)))
    assert torch.equal(data["action"], cat("actions"))
    assert torch.equal(data["next", "reward"], cat("rewards")[:, None].float())
    assert torch.equal(data["next", "terminated"], cat("terminations")[:, None])
    assert torch.equal(data["next", "truncated"], cat("truncations")[:, None])
    assert data["episode"].tolist() == [0, 0, 0, 1, 1, 1, 1, 2, 2]


def test_torchrl_minari_replay_still_zeroes_values(minari_datasets_path, monkeypatch, tmp_path):
    # the upstream trap that makes load_dataset read Minari episodes itself
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(minari_datasets_path))
    with warnings.catch_warnings():
        # torchrl 0.15 deprecates its own weight updaters on first import
        warnings.filterwarnings("ignore", TORCHRL_IMPORT_WARNING, DeprecationWarning)
        from torchrl.data.datasets.minari_data import MinariExperienceReplay

    replay = MinariExperienceReplay(
        MINARI_ID, batch_size=1, root=tmp_path / "cache", load_from_local_minari=True
    )
    stored = replay.storage[0 : len(replay)]
    assert not stored["observation"].any() and not stored["action"].any()


def test_minari_root_overrides_datasets_path(minari_datasets_path, monkeypatch, tmp_path):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    data = load_dataset(f"minari:{MINARI_ID}", root=minari_datasets_path, download=False)
    assert data.batch_size == torch.Size([9])
    assert os.environ["MINARI_DATASETS_PATH"] == str(tmp_path)


def test_minari_download_failure_names_local_path_env_var(monkeypatch, tmp_path):
    import minari

    def download_dataset(dataset_id, force_download=False):
        raise ConnectionError("no network in the test")

    monkeypatch.setattr(minari, "download_dataset", download_dataset)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    with pytest.raises(DatasetDownloadError, match="Minari remote failed") as info:
        load_dataset("minari:mujoco/hopper/medium-v0")
    assert "MINARI_DATASETS_PATH" in str(info.value) and str(tmp_path) in str(info.value)
    assert "hdf5:/path/to/file.hdf5" in str(info.value)


def test_minari_absent_without_download_raises_not_found(monkeypatch, tmp_path):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    with pytest.raises(DatasetNotFoundError, match="MINARI_DATASETS_PATH"):
        load_dataset("minari:mujoco/hopper/medium-v0", download=False)


# ----------------------------------------------------------------------------- CLI


def test_cli_info_prints_counts_and_dims(hopper_file, capsys):
    assert main(["info", str(hopper_file)]) == 0
    out = capsys.readouterr().out
    for line in (
        "transitions  9",
        "episodes     3",
        "terminals    1",
        "timeouts     1",
        "observation  dim 11",
        "action       dim 3",
    ):
        assert line in out


def test_cli_info_json_equals_dataset_info(hopper_file, capsys):
    assert main(["info", "--json", str(hopper_file)]) == 0
    assert json.loads(capsys.readouterr().out) == dataset_info(load_dataset(str(hopper_file)))


def test_cli_reports_dataset_error_without_traceback(tmp_path, capsys):
    assert main(["info", str(tmp_path / "absent.hdf5")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("prdc-dataset: error:") and "does not exist" in err


def test_console_script_is_registered():
    scripts = importlib.metadata.entry_points(group="console_scripts")
    assert scripts["prdc-dataset"].value == "prdc_torchrl.cli.dataset:main"


def test_dataset_actions_outside_the_env_action_box_are_refused():
    # Nothing checked them: the losses bound the policy to the box, so such a target is unreachable.
    from tensordict import TensorDict

    from prdc_torchrl.data import check_action_bounds

    data = TensorDict({"action": torch.tensor([[0.5, 0.0], [1.5, -1.0], [-1.0, 1.0]])}, [3])
    with pytest.raises(DatasetError, match=r"has 1 of 3 actions outside"):
        check_action_bounds(data, torch.tensor([-1.0, -1.0]), torch.tensor([1.0, 1.0]), "hdf5:x")
    check_action_bounds(data, -2.0, 2.0, "hdf5:x")
