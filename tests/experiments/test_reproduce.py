"""prdc-reproduce's MuJoCo experiments: each one's --quick form, end to end, on a small
hopper file made here (a user's clone has no ../shared); the full forms are opt-in."""

import json
from pathlib import Path

import pytest

from helpers import write_hopper_file
from prdc_torchrl.cli.reproduce import EXPERIMENTS, main
from prdc_torchrl.experiments.results import collect_runs

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    directory = tmp_path_factory.mktemp("locomotion")
    write_hopper_file(directory / "hopper-medium-v2.hdf5", steps=600)
    return directory


def reproduce(experiment, data, out, *extra):
    assert main([experiment, "--quick", "--data", str(data), "--out", str(out), *extra]) == 0
    return (out / "table.md").read_text()


def assert_png(path: Path):
    assert path.read_bytes()[:8] == PNG_MAGIC, path


def test_locomotion_quick_runs_every_method_beside_a_random_policy(data, tmp_path, capsys):
    table = reproduce("locomotion", data, tmp_path)
    assert table in capsys.readouterr().out
    header, _, row = table.splitlines()[:3]
    assert header.split(" | ")[1:3] == ["random", "BC"] and "PRDC" in header
    assert row.startswith("| hopper-medium-v2 | ") and " / 100.3 |" in row  # the paper's PRDC score
    runs = collect_runs([tmp_path])
    assert len(runs) == 10 and {r.steps[-1] for r in runs} == {50}
    assert all(len(r.steps) == 10 for r in runs)  # every steps / 10
    assert "600 transitions" in table and "50 gradient steps" in table
    assert "(BC 1 seed, BCQ 1 seed," in table and "1 episode per evaluation" in table  # not "1 episodes"
    assert_png(tmp_path / "curves.png")


def test_locomotion_short_runs_give_each_first_phase_its_share_of_the_run(data, tmp_path):
    reproduce("locomotion", data, tmp_path, "--algorithms", "spot", "doge", "bear", "--steps", "100")
    overrides = {
        r.algorithm: json.loads(json.dumps(list(
            __import__("omegaconf").OmegaConf.load(r.path / ".hydra" / "overrides.yaml"))))
        for r in collect_runs([tmp_path])
    }
    # 10% (SPOT's VAE, DOGE's distance: 100k of 1M) and 4% (BEAR: 40k of 1M) of 100 steps.
    assert "optim.vae_steps=10" in overrides["spot"]
    assert "optim.distance_steps=10" in overrides["doge"]
    assert "optim.warmup_steps=4" in overrides["bear"]


def test_value_estimation_quick_records_estimate_and_truth_at_every_interval(data, tmp_path):
    table = reproduce("value-estimation", data, tmp_path)
    runs = collect_runs([tmp_path])
    assert sorted(r.algorithm for r in runs) == ["prdc", "td3"]
    for run in runs:
        assert run.steps == [30, 60]
        assert all(v == v for v in run.columns["q_estimate"] + run.columns["q_true"])  # no NaN
    assert "| TD3 | 30 |" in table and "| PRDC | 60 |" in table
    assert "Means over 1 seed and" in table  # not "1 seeds"
    assert_png(tmp_path / "values.png")


def test_distance_quick_pairs_each_evaluation_with_its_distance(data, tmp_path):
    table = reproduce("distance", data, tmp_path)
    runs = collect_runs([tmp_path])
    assert sorted(r.algorithm for r in runs) == ["awac", "cql", "iql", "td3bc"]
    assert all(len(r.columns["distance"]) == len(r.scores) == 2 for r in runs)
    assert all(d > 0 for r in runs for d in r.columns["distance"])
    assert [line.split(" | ")[0] for line in table.splitlines()[2:7]] == ["| AWAC", "| CQL", "| TD3+BC", "| IQL", "| all"]
    assert "1 episode per evaluation, 1 seed, on" in table  # not "1 episodes", "1 seeds"
    assert_png(tmp_path / "distance.png")


def test_beta_quick_runs_one_variant_per_beta(data, tmp_path):
    table = reproduce("beta", data, tmp_path)
    runs = collect_runs([tmp_path])
    assert sorted(r.label for r in runs) == ["prdc-beta1", "prdc-beta1000"]
    assert table.splitlines()[0] == "| task | beta 1 | beta 1000 |"
    assert_png(tmp_path / "beta_hopper.png")


def test_runtime_quick_times_every_method_without_its_evaluation(data, tmp_path):
    table = reproduce("runtime", data, tmp_path)
    rows = [line for line in table.splitlines()[2:] if line.startswith("| ")]
    assert len(rows) == 10 and [r for r in rows if r.startswith("| TD3+BC |")][0].split(" | ")[2] == "1.00"
    assert "one after the other, 1 torch thread, on" in table  # not "thread(s)"
    for summary in tmp_path.rglob("summary.json"):
        timing = json.loads(summary.read_text())["timing"]
        assert timing["steps"] == 50 and 0 < timing["evaluation_s"] < timing["train_s"]
    assert_png(tmp_path / "runtime.png")


def test_quick_values_yield_to_the_command_line(data, tmp_path):
    reproduce("beta", data, tmp_path, "--betas", "2")
    assert [r.label for r in collect_runs([tmp_path])] == ["prdc-beta2"]


@pytest.mark.parametrize("experiment", sorted(EXPERIMENTS))
def test_each_experiment_has_a_quick_form_and_help_with_defaults(experiment, capsys):
    with pytest.raises(SystemExit):
        main([experiment, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--quick" in text and f"(default: runs/reproduce/{experiment})" in text


def test_a_second_call_with_other_options_deletes_nothing_and_names_the_option(data, tmp_path, capsys):
    # run_job removed a job's directory when its saved overrides differed: the same
    # call with --steps 100 erased every checkpoint of the first call.
    first = ["locomotion", "--quick", "--data", str(data), "--out", str(tmp_path), "--algorithms", "bc", "td3bc"]
    assert main(first) == 0
    before = {p: p.read_bytes() for p in sorted(tmp_path.rglob("*")) if p.is_file() and "checkpoint" in p.parts
              or p.name == "summary.json"}
    capsys.readouterr()
    assert main([*first, "--steps", "100"]) == 1
    error = capsys.readouterr().err
    assert error.startswith("error: 2 of 2 runs exist with other settings; nothing was run, changed or deleted:")
    assert "trainer.total_steps: 50 -> 100 (--steps)" in error and "another --out" in error
    assert {p: p.read_bytes() for p in before} == before
    assert sum(p.name == "summary.json" for p in before) == 2


def test_a_second_call_that_adds_runs_keeps_the_first_calls_runs(data, tmp_path):
    reproduce("locomotion", data, tmp_path, "--algorithms", "bc")
    (first,) = tmp_path.rglob("summary.json")
    summary = first.read_text()
    reproduce("locomotion", data, tmp_path, "--algorithms", "bc", "--seeds", "2")
    assert first.read_text() == summary and len(list(tmp_path.rglob("summary.json"))) == 2
