"""prdc-results: the paper-style table of a sweep."""

import json

from prdc_torchrl.cli.results import main
from prdc_torchrl.experiments.results import RunResult, collect_runs, count, format_table, plot_curves, score_cell, summarize


def write_run(root, seed, scores, task="t", algorithm="a"):
    run = root / f"seed_{seed}"
    run.mkdir()
    (run / "run.json").write_text(json.dumps({"task": task, "algorithm": algorithm, "seed": seed}))
    rows = "".join(f"{(i + 1) * 10},0,{s},nan\n" for i, s in enumerate(scores))
    (run / "evaluations.csv").write_text("step,return,normalized_score,success_rate\n" + rows)


def test_results_table_is_mean_and_population_std_over_seeds(tmp_path):
    for seed, scores in enumerate([[0.0, 10.0], [0.0, 30.0]]):
        write_run(tmp_path, seed, scores)
    table = summarize(collect_runs([tmp_path]))
    # Final scores (mean of the last 10 evaluations): 5 and 15.
    assert table[("t", "a")] == {"mean": 10.0, "std": 5.0, "seeds": 2, "evaluations": [2]}
    text = format_table(table)
    assert "10.0 ± 5.0" in text and "(2)" in text
    assert "(number of seeds)" in text.splitlines()[-1]


def test_the_table_says_how_many_evaluations_a_final_score_averages(tmp_path):
    # prdc-results said "its last 10 evaluations" for runs that had 2.
    write_run(tmp_path, 0, [1.0, 2.0])
    footer = format_table(summarize(collect_runs([tmp_path]))).splitlines()[-1]
    assert footer.startswith("final score of a run: the mean of all its evaluations (2: it has fewer than 10)")
    write_run(tmp_path, 1, [1.0] * 12)
    footer = format_table(summarize(collect_runs([tmp_path]))).splitlines()[-1]
    assert "the mean of the last 10 where it has more, all its evaluations (2: it has fewer than 10)" in footer


def test_results_cli_prints_the_table_and_says_when_there_is_nothing(tmp_path, capsys):
    assert main([str(tmp_path)]) == 1
    write_run(tmp_path, 0, [50.0])
    assert main([str(tmp_path)]) == 0
    assert "50.0 ± 0.0" in capsys.readouterr().out


def test_one_seed_is_shown_as_one_seed_not_as_a_spread_of_zero():
    assert score_cell({"mean": 45.25, "std": 0.0, "seeds": 1}) == "45.2 (1 seed)"
    assert score_cell({"mean": 45.25, "std": 3.04, "seeds": 3}) == "45.2 ± 3.0"
    assert score_cell(None) == "-"
    assert (count(1, "seed"), count(2, "worker")) == ("1 seed", "2 workers")


def test_curves_list_the_variants_in_the_given_order_not_alphabetically(tmp_path):
    # The beta figure listed beta 0.1, 1, 10, 1000, 2, 5.
    runs = [RunResult("t", label, 0, [10], [1.0], tmp_path / label / "seed_0") for label in ("b10", "b2", "b1")]
    figure = plot_curves(runs, tmp_path / "curves.png", by="label", order=["b1", "b2", "b10"])
    (axis,) = figure.axes
    assert [text.get_text() for text in axis.get_legend().get_texts()] == ["b1 (1 seed)", "b2 (1 seed)", "b10 (1 seed)"]


def test_curves_shade_the_seeds_range_and_say_how_many_seeds_and_steps(tmp_path):
    runs = [RunResult("hopper", "prdc", seed, [100_000, 200_000], scores, tmp_path / "prdc" / f"seed_{seed}")
            for seed, scores in ((0, [10.0, 30.0]), (1, [20.0, 50.0]))]
    (axis,) = plot_curves(runs, tmp_path / "curves.png").axes
    assert axis.get_title() == "hopper, 200k steps"
    assert [text.get_text() for text in axis.get_legend().get_texts()] == ["prdc (2 seeds)"]
    (band,) = axis.collections
    low, high = band.get_paths()[0].vertices[:, 1].min(), band.get_paths()[0].vertices[:, 1].max()
    assert (low, high) == (10.0, 50.0)
    assert list(axis.lines[0].get_ydata()) == [15.0, 40.0]


def test_an_experiments_table_leaves_out_a_run_stopped_part_way(tmp_path):
    # A PRDC seed stopped at 10k of 200k steps counted as a seed of the long-run table,
    # its one evaluation averaged with a finished seed's ten (50.1 ± 28.1).
    for seed, steps in enumerate([200, 10]):
        write_run(tmp_path, seed, [float(seed)])
        (tmp_path / f"seed_{seed}" / "summary.json").write_text(json.dumps({"steps": steps, "total_steps": 200}))
    write_run(tmp_path, 2, [2.0])  # no summary: still running, or killed
    assert [r.seed for r in collect_runs([tmp_path], finished_only=True)] == [0]
    assert [r.seed for r in collect_runs([tmp_path])] == [0, 1, 2]
