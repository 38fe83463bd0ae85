"""prdc-reproduce lineworld and prdc-results: a CI-sized smoke run; the full run is opt-in."""

import json

import pytest

from prdc_torchrl.reproduce import ALGORITHMS, DATASETS, PAPER_TABLE, _make_jobs, main, reproduce_lineworld
from prdc_torchrl.results import collect_runs, format_table, summarize
from prdc_torchrl.results import main as results_main

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_smoke_run_writes_table_plots_and_readable_runs(tmp_path, capsys):
    report = reproduce_lineworld(
        tmp_path, seeds=1, steps=40, episodes=2, workers=1,
        datasets=("hard",), overrides=("trainer.steps_per_batch=20",),
    )
    assert "| lineworld-hard |" in report and "BEAR (ours)" in report
    for name in ("policies.png", "datasets.png", "curves.png"):
        assert (tmp_path / name).read_bytes()[:8] == PNG_MAGIC, name
    assert (tmp_path / "table.md").read_text() == report
    runs = collect_runs([tmp_path])
    assert sorted(r.algorithm for r in runs) == ["bear", "prdc", "td3bc"]
    assert all(r.steps == [40] for r in runs)
    summary = json.loads((tmp_path / "lineworld-hard" / "prdc" / "seed_0" / "summary.json").read_text())
    assert set(summary) >= {"success_rate", "return", "seconds"}
    assert results_main([str(tmp_path)]) == 0
    assert "lineworld-hard" in capsys.readouterr().out


def test_bear_jobs_start_first_so_no_worker_idles_at_the_end():
    jobs = _make_jobs("out", 5, 10_000, 10, DATASETS, ALGORITHMS, ())
    order = [job["algorithm"] for job in jobs]
    assert order == ["bear"] * 20 + ["prdc"] * 20 + ["td3bc"] * 20
    assert len({(j["dataset"], j["algorithm"], j["seed"]) for j in jobs}) == 60


def test_results_table_is_mean_and_population_std_over_seeds(tmp_path):
    for seed, scores in enumerate([[0.0, 10.0], [0.0, 30.0]]):
        run = tmp_path / f"seed_{seed}"
        run.mkdir()
        (run / "run.json").write_text(json.dumps({"task": "t", "algorithm": "a", "seed": seed}))
        rows = "".join(f"{(i + 1) * 10},0,{s},nan\n" for i, s in enumerate(scores))
        (run / "evaluations.csv").write_text("step,return,normalized_score,success_rate\n" + rows)
    table = summarize(collect_runs([tmp_path]))
    # Final scores (mean of the last 10 evaluations): 5 and 15.
    assert table[("t", "a")] == {"mean": 10.0, "std": 5.0, "seeds": 2}
    assert "10.0 ± 5.0" in format_table(table)


def test_paper_table_is_the_papers():
    assert [PAPER_TABLE[d]["prdc"] for d in ("easy", "medium", "hard", "superhard")] == [True] * 4
    assert [PAPER_TABLE[d]["td3bc"] for d in ("easy", "medium", "hard", "superhard")] == [
        True, True, False, False]
    assert [PAPER_TABLE[d]["bear"] for d in ("easy", "medium", "hard", "superhard")] == [
        True, False, False, False]


@pytest.mark.slow
def test_full_lineworld_reproduction(tmp_path):
    assert main(["lineworld", "--out", str(tmp_path)]) == 0
