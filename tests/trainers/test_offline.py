"""The offline trainer: the steps it runs and the times it records."""

from prdc_torchrl.experiments.job import build_trainer, compose_config

SHORT = [
    "trainer.eval_episodes=1", "trainer.eval_max_steps=5", "trainer.progress_bar=false",
    "logger=none", "network.hidden=[16]",
]


def test_last_batch_runs_only_the_remaining_steps_not_a_whole_batch(tmp_path):
    cfg = compose_config(["trainer.total_steps=30", "trainer.steps_per_batch=20",
                          "trainer.eval_interval=30", *SHORT])
    trainer = build_trainer(cfg, tmp_path, "prdc")
    steps = []
    trainer.register_op("post_optim", lambda: steps.append(trainer.collected_frames))
    trainer.train()
    assert len(steps) == 30 and trainer.collected_frames == 30


def test_timing_counts_this_call_and_its_evaluations(tmp_path):
    cfg = compose_config(["trainer.total_steps=20", "trainer.steps_per_batch=10",
                          "trainer.eval_interval=10", *SHORT])
    trainer = build_trainer(cfg, tmp_path, "prdc")
    trainer.train()
    timing = trainer.timing
    assert timing["steps"] == 20
    assert 0 < timing["evaluation_s"] < timing["train_s"]
    assert trainer.setup_seconds > 0


def test_evaluations_fall_on_their_interval_whatever_the_batch_size(tmp_path):
    cfg = compose_config(["trainer.total_steps=45", "trainer.steps_per_batch=100",
                          "trainer.eval_interval=15", *SHORT])
    trainer = build_trainer(cfg, tmp_path, "prdc")
    trainer.train()
    assert [h["step"] for h in trainer.evaluator.history] == [15, 30, 45]


def test_a_phase_that_ends_inside_a_batch_does_not_break_the_batch_average(tmp_path):
    # SPOT's VAE phase and its TD3 phase report different losses; a batch that held
    # both failed in TorchRL's loss average (None * int).
    cfg = compose_config(["algorithm=spot", "optim.vae_steps=7", "trainer.total_steps=20",
                          "trainer.steps_per_batch=10", "trainer.eval_interval=20", *SHORT])
    trainer = build_trainer(cfg, tmp_path, "spot")
    sizes = []
    trainer.register_op("pre_steps_log", lambda batch: sizes.append(batch.numel()))
    trainer.train()
    assert sizes == [7, 3, 10] and trainer.collected_frames == 20


def test_an_extended_run_evaluates_on_the_interval_not_an_interval_after_its_old_end(tmp_path):
    # A finished run evaluates at its end; resumed with more steps, it then evaluated an
    # interval after that end (30, 50) instead of on the interval's steps (40, 60).
    short = ["trainer.steps_per_batch=10", "trainer.eval_interval=20", *SHORT]
    build_trainer(compose_config(["trainer.total_steps=30", *short]), tmp_path, "prdc").train()
    trainer = build_trainer(compose_config(["trainer.total_steps=60", "resume=true", *short]), tmp_path, "prdc")
    trainer.train()
    assert [h["step"] for h in trainer.evaluator.history] == [20, 30, 40, 60]


def test_training_metrics_are_logged_on_the_log_interval_and_at_the_last_step(tmp_path):
    # TorchRL logs a metric once more than log_interval steps have passed: with
    # log_interval=20 and 15-step batches, at 30 and 60, and never at the run's end.
    cfg = compose_config(["trainer.total_steps=50", "trainer.steps_per_batch=15", "trainer.log_interval=20",
                          "trainer.eval_interval=50", *SHORT])
    trainer = build_trainer(cfg, tmp_path, "prdc")
    logged = []
    trainer.logger = type("Recorder", (), {"log_scalar": lambda self, key, value, step: logged.append((key, step))})()
    trainer.train()
    assert sorted({step for key, step in logged if key == "train/loss_qvalue"}) == [20, 40, 50]
    assert [step for key, step in logged if key == "eval/normalized_score"] == [50]


def test_checkpoints_are_written_on_the_checkpoint_interval_and_at_the_end(tmp_path):
    # TorchRL saves once more than the interval has passed: with checkpoint_interval=20
    # and 15-step batches, at 30, so a run killed at 25 lost 25 steps, not 5.
    cfg = compose_config(["trainer.total_steps=50", "trainer.steps_per_batch=15", "trainer.checkpoint_interval=20",
                          "trainer.eval_interval=50", *SHORT])
    trainer = build_trainer(cfg, tmp_path, "prdc")
    saved, save = [], trainer.checkpoint.save
    trainer.checkpoint.save = lambda *args, **kwargs: (saved.append(trainer.collected_frames), save(*args, **kwargs))[1]
    trainer.train()
    assert saved == [20, 40, 50]
