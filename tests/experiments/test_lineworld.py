"""prdc-reproduce lineworld: a CI-sized smoke run, the table's rule; the full run is opt-in."""

import json

import pytest

from prdc_torchrl.cli.reproduce import main
from prdc_torchrl.experiments.lineworld import ALGORITHMS, DATASETS, _goal_line, _table, make_jobs, reproduce_lineworld
from prdc_torchrl.experiments.results import collect_runs

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_smoke_run_writes_table_plots_and_ordinary_runs(tmp_path, capsys):
    report = reproduce_lineworld(
        tmp_path, seeds=1, steps=40, episodes=2, workers=1, datasets=("hard",),
        algorithms=("bear", "td3bc", "prdc"), overrides=("trainer.steps_per_batch=20",),
    )
    assert "| method | lineworld-easy |" in report and "| PRDC | - (paper ✓) | - (paper ✓) | " in report
    for name in ("policies.png", "datasets.png", "curves.png"):
        assert (tmp_path / name).read_bytes()[:8] == PNG_MAGIC, name
    assert (tmp_path / "table.md").read_text() == report
    runs = collect_runs([tmp_path])
    assert sorted(r.algorithm for r in runs) == ["bear", "prdc", "td3bc"]
    assert all(r.steps == [40] for r in runs)
    # One summary schema, whoever ran the job (prdc-train writes the same one).
    summary = json.loads((tmp_path / "lineworld-hard" / "prdc" / "seed_0" / "summary.json").read_text())
    assert {"task", "algorithm", "seed", "data", "steps", "final_score", "final_evaluations"} <= set(summary)


def test_a_second_run_reuses_finished_jobs(tmp_path, capsys):
    args = dict(seeds=1, steps=20, episodes=1, workers=1, datasets=("easy",), algorithms=("td3bc",),
                overrides=("trainer.steps_per_batch=10", "network.hidden=[16]"))
    reproduce_lineworld(tmp_path, **args)
    capsys.readouterr()
    reproduce_lineworld(tmp_path, **args)
    assert "(reused)" in capsys.readouterr().out


def test_longest_jobs_start_first_so_no_worker_idles_at_the_end():
    jobs = make_jobs("out", 5, 10_000, 10, DATASETS, ALGORITHMS, ())
    assert len({(j.task, j.algorithm, j.seed) for j in jobs}) == 5 * len(DATASETS) * len(ALGORITHMS)
    costs = [job.cost for job in sorted(jobs, key=lambda job: -job.cost)]
    assert costs == sorted(costs, reverse=True) and costs[0] > costs[-1]


def test_a_dataset_is_accomplished_only_when_every_episode_of_every_seed_reaches_the_goal():
    results = [{"dataset": "easy", "algorithm": "prdc", "seed": s, "success_rate": rate}
               for s, rate in enumerate([1.0, 1.0, 0.9])]
    def easy_cell(results):
        row = next(line for line in _table(results, 3, 10).splitlines() if line.startswith("| PRDC |"))
        return row.split(" | ")[1]

    assert easy_cell(results) == "× 29/30 (paper ✓)"
    results[2]["success_rate"] = 1.0
    assert easy_cell(results) == "✓ 30/30 (paper ✓)"
    assert easy_cell(results[:2]) == "× 20/20 (paper ✓)"  # a missing seed is no accomplishment


def test_reproduce_help_gives_each_option_a_description_and_default(capsys):
    with pytest.raises(SystemExit):
        main(["lineworld", "--help"])
    text = capsys.readouterr().out
    for option in ("--seeds", "--steps", "--episodes", "--workers", "--out"):
        line = next(line for line in text.splitlines() if line.strip().startswith(option))
        assert "(default:" in line or "(default:" in text.split(option, 1)[1].split("--", 1)[0], option


@pytest.mark.slow
def test_full_lineworld_reproduction(tmp_path):
    assert main(["lineworld", "--out", str(tmp_path)]) == 0


def test_a_job_without_an_evaluation_is_described_not_a_crash():
    # A reused run with no evaluation stopped the whole experiment before its table.
    assert _goal_line({"last_evaluation": None}) == "no evaluation"
    assert _goal_line({"last_evaluation": {"success_rate": 0.9}}) == "goal in 90% of the last evaluation's episodes"


def test_an_empty_policy_panel_says_not_run(tmp_path, monkeypatch):
    # The quick policies.png left 9 of 12 panels empty, with nothing to say why.
    from matplotlib.axes import Axes

    from prdc_torchrl.experiments import lineworld

    texts, real = [], Axes.text

    def recording(self, x, y, s, *args, **kwargs):
        texts.append(s)
        return real(self, x, y, s, *args, **kwargs)

    monkeypatch.setattr(Axes, "text", recording)
    states = lineworld._STATE_GRID.shape[0]
    ran = {"dataset": lineworld.DATASETS[0], "algorithm": "prdc", "seed": 0, "actions": [0.0] * states}
    lineworld._plot_policies([ran], tmp_path / "policies.png")
    assert texts.count("not run") == len(lineworld.DATASETS) - 1
    assert (tmp_path / "policies.png").exists()
