"""The benchmark scripts are not run by the suite (they take minutes), but they must load."""

import importlib
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.mark.parametrize("script", sorted(p.stem for p in BENCHMARKS.glob("[!_]*.py")))
def test_benchmark_script_imports_what_it_uses(script, monkeypatch):
    # A lint pass once dropped a re-export of _common that two scripts imported.
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    module = importlib.import_module(script)
    assert callable(module.main)


def test_step_ratio_arm_forwards_deactivate_vmap(monkeypatch):
    # profile_step.py builds vmapped-critic arms with it; the keyword was once dropped.
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    common = importlib.import_module("_common")
    step_ratio = importlib.import_module("step_ratio")
    data = common.synthetic_dataset(64, 3, 2, episode_len=16)
    normalizer = common.dataset_normalizer(data["observation"])
    networks = common.make_networks(3, 2, normalizer)
    arm = step_ratio.Arm("vmap", data, normalizer, networks, "td3bc", deactivate_vmap=False)
    assert arm.loss.deactivate_vmap is False
