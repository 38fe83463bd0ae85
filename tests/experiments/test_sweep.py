"""An experiment's jobs: a failed job is reported and the others finish."""

import pytest

from prdc_torchrl.experiments.sweep import ExperimentError, Job, run_job, run_jobs

TINY = ("trainer.total_steps=10", "trainer.eval_interval=10", "trainer.eval_episodes=1",
        "trainer.eval_max_steps=5", "network.hidden=[8]", "logger=none")


def test_a_failed_job_is_named_with_its_traceback_and_the_others_finish(tmp_path, capsys):
    good = Job(str(tmp_path), "lineworld-easy", "td3bc", 0, TINY)
    bad = Job(str(tmp_path), "lineworld-easy", "prdc", 0, (*TINY, "dataset.path=/nonexistent.hdf5"))
    with pytest.raises(ExperimentError, match=r"1 of 2 jobs failed") as error:
        run_jobs([good, bad], workers=2)
    assert str(bad.run_dir) in str(error.value) and "nonexistent" in str(error.value)
    assert (good.run_dir / "summary.json").exists()
    assert "DatasetNotFoundError" in (bad.run_dir / "error.log").read_text()
    assert "FAILED" in capsys.readouterr().out


def test_a_job_stopped_by_a_signal_is_resumed_not_reused(tmp_path, monkeypatch):
    # A signal stops the trainer cleanly and the run writes a summary of the steps done;
    # a sweep took that summary for a finished run and never trained the rest.
    from prdc_torchrl.experiments import job as job_module

    job = Job(str(tmp_path), "lineworld-easy", "td3bc", 0,
              ("trainer.total_steps=40", "trainer.steps_per_batch=10", "trainer.eval_interval=40",
               "trainer.eval_episodes=1", "trainer.eval_max_steps=5", "network.hidden=[8]", "logger=none"))
    build = job_module.build_trainer

    def stopped_after_one_batch(*args, **kwargs):
        trainer = build(*args, **kwargs)
        trainer.register_op("post_steps", lambda: trainer.request_stop("a test's signal"))
        return trainer

    monkeypatch.setattr(job_module, "build_trainer", stopped_after_one_batch)
    stopped = run_job(job)
    assert (stopped["steps"], stopped["total_steps"], stopped["last_evaluation"]) == (10, 40, None)
    monkeypatch.setattr(job_module, "build_trainer", build)
    resumed = run_job(job)
    assert not resumed["reused"] and resumed["steps"] == 40
    assert resumed["last_evaluation"]["step"] == 40
    assert run_job(job)["reused"]


def test_a_job_that_succeeds_after_failing_keeps_no_error_log(tmp_path):
    job = Job(str(tmp_path), "lineworld-easy", "td3bc", 0, TINY)
    run_jobs([job], workers=1)
    (job.run_dir / "error.log").write_text("the traceback of an earlier attempt")
    run_jobs([job], workers=1)
    assert not (job.run_dir / "error.log").exists()
