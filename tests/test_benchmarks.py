"""The benchmark scripts are not run by the suite (they take minutes), but they must load,
and one cheap script runs end to end, so that a broken import or API call in the shared
helpers fails here."""

import builtins
import importlib
import symtable
from pathlib import Path

import pytest
import torch

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.fixture
def benchmarks(monkeypatch):
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    threads = torch.get_num_threads()
    yield importlib.import_module
    # The scripts set the process's torch threads (--threads); the suite runs on one.
    torch.set_num_threads(threads)


def global_names_used(source: str) -> set[str]:
    """The global names that the module's code reads, at its top level or in any function."""
    used = set()

    def visit(table):
        for symbol in table.get_symbols():
            if symbol.is_referenced() and (table.get_type() == "module" or symbol.is_global()):
                used.add(symbol.get_name())
        for child in table.get_children():
            visit(child)

    visit(symtable.symtable(source, "<script>", "exec"))
    return used


@pytest.mark.parametrize("script", sorted(p.stem for p in BENCHMARKS.glob("[!_]*.py")))
def test_benchmark_script_imports_what_it_uses(script, benchmarks):
    # A lint pass once dropped a re-export of _common that two scripts imported; a name
    # read only inside a function fails only when that function runs.
    module = benchmarks(script)
    source = (BENCHMARKS / f"{script}.py").read_text()
    bound = {symbol.get_name() for symbol in symtable.symtable(source, "<script>", "exec").get_symbols()
             if symbol.is_assigned() or symbol.is_imported() or symbol.is_namespace()}
    missing = {name for name in global_names_used(source) - bound
               if not hasattr(module, name) and not hasattr(builtins, name)}
    assert missing == set()


def synthetic_pipeline(benchmarks, n, episode_len):
    """step_ratio, and synthetic data with its normaliser and the config's networks."""
    common = benchmarks("_common")
    data = common.synthetic_dataset(n, 3, 2, episode_len=episode_len)
    normalizer = common.dataset_normalizer(data["observation"])
    return benchmarks("step_ratio"), data, normalizer, common.make_networks(3, 2, normalizer)


def test_step_ratio_arm_forwards_loss_options(benchmarks):
    # profile_step.py builds vmapped-critic arms with deactivate_vmap; the keyword was
    # once dropped. The other options are the composed config's.
    common = benchmarks("_common")
    step_ratio, data, normalizer, networks = synthetic_pipeline(benchmarks, 64, 16)
    arm = step_ratio.Arm("vmap", data, normalizer, networks, "td3bc", deactivate_vmap=False)
    assert arm.loss.deactivate_vmap is False
    prdc = step_ratio.Arm("prdc", data, normalizer, networks, "prdc", state_candidates=16)
    defaults = common.prdc_defaults()
    assert prdc.loss.neighbors.state_candidates == 16
    assert prdc.loss.neighbors.beta == defaults["beta"]
    assert prdc.loss.deactivate_vmap is defaults["deactivate_vmap"]
    with pytest.raises(TypeError, match="no option"):
        step_ratio.Arm("typo", data, normalizer, networks, "prdc", state_candidate=16)


def test_step_ratio_regime_reaches_the_search_and_the_step_still_runs(benchmarks):
    # The regimes replace the query action given to the transform (PRDCLoss.actor_loss
    # searches on pi(s).detach()); far queries are farther from the data than near ones.
    step_ratio, data, normalizer, networks = synthetic_pipeline(benchmarks, 512, 64)
    arm = step_ratio.Arm("prdc", data, normalizer, networks, "prdc")
    distance = {}
    for regime in ("near", "far"):
        arm.set_regime(regime)
        arm.run(4)
        distance[regime] = float(arm.stepper.pop_metrics()["nn_distance"])
    arm.set_regime(None)
    assert "query" not in arm.loss.neighbors.__dict__
    assert distance["near"] < distance["far"]


def test_cli_help_runs_end_to_end(benchmarks, capsys):
    benchmarks("cli_help").main(["--quick"])
    out = capsys.readouterr().out
    assert "prdc-train --help" in out and "prdc-reproduce lineworld --help" in out
    assert "median s" in out


def test_whole_run_stretch_ratios_leave_out_the_windows_that_hold_a_stop(benchmarks, tmp_path):
    # 100 steps logged every 10: TD3+BC at 80 steps/s, PRDC at 40 to step 20 and 60
    # after. Windows slowed to 8 or 6 by the other run's turn are most of a stretch
    # here (TD3+BC's steps 30-40, PRDC's 60-80), so a median that kept them would be
    # theirs.
    whole_run = benchmarks("whole_run")
    logs = {
        "td3bc": {step: 8.0 if step in (30, 40) else 80.0 for step in range(10, 101, 10)},
        "prdc": {step: 40.0 if step <= 20 else (6.0 if step in (60, 70, 80) else 60.0)
                 for step in range(10, 101, 10)},
    }
    for arm, rates in logs.items():
        folder = tmp_path / arm / "logs" / "run" / "scalars" / "time"
        folder.mkdir(parents=True)
        (folder / "steps_per_s.csv").write_text("".join(f"{s},{r}\n" for s, r in rates.items()))
    # Stretches (0, 5], (5, 20], (20, 50], (50, 100]: no window in the first.
    assert whole_run.stretch_ratios(tmp_path, 100) == [None, 2.0, 80 / 60, 80 / 60]
