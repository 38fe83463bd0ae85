"""The state-candidate lists on disk: reused across runs and beta, rebuilt when they do
not hold for the data, never used stale."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from helpers import trajectory_data
from prdc_torchrl.transforms import NearestNeighborTransform
from prdc_torchrl.transforms._search.cache import ListCache


def dataset(n=400, seed=0):
    obs, act = trajectory_data(n, 3, 2, seed=seed)
    return TensorDict(observation=obs, action=act, batch_size=[n])


def build(data, cache_dir, beta=2.0, **kwargs):
    return NearestNeighborTransform(beta, state_candidates=16, cache_dir=cache_dir, **kwargs).build(data).wait()


def entry_files(cache_dir):
    return sorted(p.name for p in cache_dir.glob("state_candidates-*.pt"))


def test_a_second_build_reads_the_lists_and_finds_the_same_neighbours(tmp_path):
    data = dataset()
    first = build(data, tmp_path)
    assert first.cache_status == "missing" and len(entry_files(tmp_path)) == 1
    second = build(data, tmp_path)
    assert second.cache_status == "hit"
    assert torch.equal(first._index.candidates.lists, second._index.candidates.lists)
    queries = data["observation"][:50], data["action"][:50].flip(0)
    rows = torch.arange(50)
    assert torch.equal(first.query(*queries, rows)["index"], second.query(*queries, rows)["index"])


def test_one_entry_serves_every_beta(tmp_path):
    data = dataset()
    build(data, tmp_path, beta=1.0)
    for beta in (0.1, 5.0, 1000.0):
        cached = build(data, tmp_path, beta=beta)
        fresh = build(data, None, beta=beta)
        assert cached.cache_status == "hit"
        for (w1, r1), (w2, r2) in zip(cached._index.candidates.stages, fresh._index.candidates.stages):
            assert w1 == w2 and torch.equal(r1, r2)
    assert len(entry_files(tmp_path)) == 1


def test_same_answers_with_and_without_the_cache_on_every_engine(tmp_path):
    data = dataset()
    queries = data["observation"], data["action"] + 0.3
    rows = torch.arange(len(data))
    build(data, tmp_path)  # fills the cache
    for backend in ("kdtree", "torch", "adaptive"):
        cached = build(data, tmp_path, backend=backend).query(*queries, rows)
        plain = build(data, None, backend=backend).query(*queries, rows)
        assert torch.equal(cached["index"], plain["index"]), backend


def test_other_data_gets_its_own_entry(tmp_path):
    build(dataset(seed=0), tmp_path)
    other = build(dataset(seed=1), tmp_path)
    assert other.cache_status == "missing" and len(entry_files(tmp_path)) == 2


def corrupt(path, change):
    entry = torch.load(path, weights_only=True)
    change(entry)
    torch.save(entry, path)


@pytest.mark.parametrize("what, change, reason", [
    ("a flipped list entry", lambda e: e["lists"].__setitem__((5, 3), (e["lists"][5, 3] + 1) % 400), "checksum"),
    ("lists of other states", lambda e: e.__setitem__("states_sha256", "0" * 64), "states"),
    ("a different format", lambda e: e.__setitem__("format", 0), "format"),
])
def test_a_corrupt_or_stale_entry_is_rebuilt_and_replaced(tmp_path, what, change, reason):
    data = dataset()
    build(data, tmp_path)
    (path,) = tmp_path.glob("state_candidates-*.pt")
    good = torch.load(path, weights_only=True)["lists"].clone()
    corrupt(path, change)
    rebuilt = build(data, tmp_path)
    assert rebuilt.cache_status.startswith("stale") and reason in rebuilt.cache_status, what
    assert torch.equal(rebuilt._index.candidates.lists.cpu(), good)
    assert build(data, tmp_path).cache_status == "hit"  # replaced by a good entry


def test_wrong_lists_with_a_matching_checksum_fail_the_spot_check(tmp_path):
    # An entry written by faulty code is self-consistent: only the data can refute it.
    data = dataset()
    build(data, tmp_path)
    (path,) = tmp_path.glob("state_candidates-*.pt")

    def reverse(entry):
        from prdc_torchrl.transforms._search.cache import _digest

        entry["lists"] = entry["lists"].flip(1).contiguous()
        entry["payload_sha256"] = _digest(entry["lists"].numpy(), entry["radii"].numpy())

    corrupt(path, reverse)  # the same rows, so the sorted distances still match ...
    assert build(data, tmp_path).cache_status == "hit"

    def shift(entry):
        from prdc_torchrl.transforms._search.cache import _digest

        entry["lists"] = ((entry["lists"] + 1) % 400).contiguous()
        entry["payload_sha256"] = _digest(entry["lists"].numpy(), entry["radii"].numpy())

    corrupt(path, shift)  # ... other rows do not
    assert build(data, tmp_path).cache_status == "stale (spot check)"


def test_an_unreadable_entry_is_rebuilt(tmp_path):
    data = dataset()
    build(data, tmp_path)
    (path,) = tmp_path.glob("state_candidates-*.pt")
    path.write_bytes(path.read_bytes()[:100])  # cut short
    assert build(data, tmp_path).cache_status.startswith("unreadable")
    assert build(data, tmp_path).cache_status == "hit"


def test_an_unwritable_cache_warns_and_the_build_goes_on(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.warns(UserWarning, match="cannot be written"):
        transform = build(dataset(), blocker / "index")
    assert transform.cache_status == "missing" and len(transform) == 400


def test_no_cache_dir_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    transform = build(dataset(), None)
    assert transform.cache_status is None and list(tmp_path.iterdir()) == []


def test_the_key_covers_the_list_widths():
    states = np.random.default_rng(0).normal(size=(100, 3))
    assert ListCache("/x", states, 16, [8, 16]).path != ListCache("/x", states, 32, [8, 16, 32]).path


def test_the_second_run_of_a_sweep_reads_the_lists_its_first_run_wrote(tmp_path):
    from helpers import write_hopper_file
    from prdc_torchrl.experiments.job import compose_config, run, run_summary

    path = write_hopper_file(tmp_path / "hopper.hdf5", steps=600)
    common = [f"dataset.path={path}", "task=hopper-medium-v2", "trainer.total_steps=10",
              "trainer.eval_interval=10", "trainer.eval_episodes=1", "trainer.eval_max_steps=5",
              "trainer.progress_bar=false", "logger=none", "network.hidden=[8]",
              f"loss.cache_dir={tmp_path / 'index'}"]
    first = run(compose_config([*common, "seed=0"]), tmp_path / "a", "prdc")
    first.loss_module.neighbors.wait()  # the lists are built beside the training
    second = run(compose_config([*common, "seed=1", "loss.beta=5"]), tmp_path / "b", "prdc")
    second.loss_module.neighbors.wait()
    assert run_summary(first)["index"] == {"state_candidates": "missing"}
    assert run_summary(second)["index"] == {"state_candidates": "hit"}


def test_runs_that_start_together_build_the_lists_once(tmp_path, monkeypatch):
    # Two runs of a sweep started beside each other both missed the cache and both built
    # the same lists (minutes each at 1M states).
    import threading
    import time

    from prdc_torchrl.transforms._search import state_candidates

    real_build, calls = state_candidates.StateCandidates._build, []

    def slow_build(self, *args):
        calls.append(threading.get_ident())
        time.sleep(1.0)  # the second run starts while the first is still building
        return real_build(self, *args)

    monkeypatch.setattr(state_candidates.StateCandidates, "_build", slow_build)
    data, statuses = dataset(), []

    def run():
        statuses.append(build(data, tmp_path).cache_status)

    threads = [threading.Thread(target=run) for _ in range(2)]
    for thread in threads:
        thread.start()
        time.sleep(0.2)
    for thread in threads:
        thread.join()
    assert len(calls) == 1 and sorted(statuses) == ["hit", "missing"]


def test_no_empty_lock_file_stays_in_the_cache(tmp_path):
    # Every entry used to leave an empty <entry>.lock behind.
    build(dataset(), tmp_path)
    build(dataset(), tmp_path)
    assert sorted(p.suffix for p in tmp_path.iterdir()) == [".pt"]


_KILLED_BUILD = """
import os, signal, sys, torch
from tensordict import TensorDict
from prdc_torchrl.transforms import NearestNeighborTransform
from prdc_torchrl.transforms._search import cache, state_candidates
from helpers import trajectory_data

def killed(*args, **kwargs):
    if sys.argv[1] == "writing":
        with open(args[1], "wb") as partial:
            partial.write(b"half an entry")
    os.kill(os.getpid(), signal.SIGKILL)

if sys.argv[1] == "writing":
    cache.torch.save = killed
else:
    state_candidates.StateCandidates._build = killed
obs, act = trajectory_data(400, 3, 2, seed=0)
data = TensorDict(observation=obs, action=act, batch_size=[400])
NearestNeighborTransform(2.0, state_candidates=16, cache_dir=sys.argv[2]).build(data).wait()
"""


@pytest.mark.parametrize("when", ["building", "writing"])
def test_a_run_killed_while_it_builds_the_entry_leaves_one_the_next_run_rebuilds(tmp_path, when):
    import subprocess
    import sys
    from pathlib import Path

    env = {**__import__("os").environ, "PYTHONPATH": str(Path(__file__).parents[1])}
    killed = subprocess.run([sys.executable, "-c", _KILLED_BUILD, when, str(tmp_path)], env=env, timeout=120)
    assert killed.returncode == -9
    assert entry_files(tmp_path) == []
    assert [p.name.endswith(".tmp") for p in tmp_path.iterdir() if p.suffix != ".lock"] == (
        [True] if when == "writing" else []
    )
    rebuilt = build(dataset(), tmp_path)
    assert rebuilt.cache_status == "missing"
    fresh = NearestNeighborTransform(2.0, state_candidates=16).build(dataset()).wait()
    assert torch.equal(rebuilt._index.candidates.lists, fresh._index.candidates.lists)
    assert sorted(p.suffix for p in tmp_path.iterdir()) == [".pt"]
    assert build(dataset(), tmp_path).cache_status == "hit"
