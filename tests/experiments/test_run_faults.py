"""A run killed at the worst moment, or a damaged checkpoint, leaves a usable state."""

import subprocess
import sys
import textwrap

import pytest

from prdc_torchrl.errors import RunDirectoryError
from prdc_torchrl.experiments.job import compose_config, train
from prdc_torchrl.trainers.checkpoints import CorruptCheckpointError, verify_checkpoint

COMMON = ["task=lineworld-easy", "network.hidden=[8]", "trainer.eval_interval=20", "trainer.checkpoint_interval=20",
          "trainer.eval_episodes=1", "trainer.eval_max_steps=5", "trainer.steps_per_batch=10",
          "trainer.progress_bar=false", "logger=none"]

# Trains to step 60 and kills itself with SIGKILL during the second checkpoint save
# (step 40): when TorchRL writes its manifest, or between its two renames.
KILLED_RUN = textwrap.dedent("""
    import json, os, signal, sys
    from prdc_torchrl.experiments.job import compose_config, train

    where, run_dir, overrides = sys.argv[1], sys.argv[2], sys.argv[3:]
    saves = 0

    def kill_on_second_save(is_save):
        def wrapper(real):
            def call(*args, **kwargs):
                global saves
                if is_save(*args):
                    saves += 1
                    if saves == 2:
                        os.kill(os.getpid(), signal.SIGKILL)
                return real(*args, **kwargs)
            return call
        return wrapper

    if where == "manifest":
        json.dump = kill_on_second_save(lambda obj, fp, *a: fp.name.endswith("manifest.json"))(json.dump)
    else:
        os.replace = kill_on_second_save(lambda src, dst: ".checkpoint.stage-" in str(src))(os.replace)
    train(compose_config(overrides), run_dir, "prdc")
""")


@pytest.mark.parametrize("where", ["manifest", "rename"])
def test_a_run_killed_while_it_checkpoints_resumes_from_the_previous_checkpoint(where, tmp_path):
    straight, killed = tmp_path / "straight", tmp_path / "killed"
    train(compose_config([*COMMON, "trainer.total_steps=60"]), straight, "prdc")
    result = subprocess.run([sys.executable, "-c", KILLED_RUN, where, str(killed), *COMMON, "trainer.total_steps=60"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == -9, result.stderr[-2000:]
    assert not (killed / "summary.json").exists()
    if where == "rename":
        # Killed between TorchRL's two renames: the previous checkpoint is its backup only.
        assert not (killed / "checkpoint").exists() and list(killed.glob(".checkpoint.backup-*"))
    summary = train(compose_config([*COMMON, "trainer.total_steps=60", "resume=true"]), killed, "prdc")
    assert summary["resumes"][0]["step"] == 20
    assert (killed / "evaluations.csv").read_text() == (straight / "evaluations.csv").read_text()
    assert not list(killed.glob(".checkpoint.*"))


def test_a_truncated_checkpoint_file_is_named(tmp_path, capsys):
    train(compose_config([*COMMON, "trainer.total_steps=20"]), tmp_path, "prdc")
    largest = max((tmp_path / "checkpoint").rglob("*.memmap"), key=lambda p: p.stat().st_size)
    with largest.open("r+b") as handle:
        handle.truncate(largest.stat().st_size // 2)
    with pytest.raises(CorruptCheckpointError, match=f"{largest}.*truncated"):
        train(compose_config([*COMMON, "trainer.total_steps=40", "resume=true"]), tmp_path, "prdc")
    assert isinstance(CorruptCheckpointError("x"), RunDirectoryError)


def test_the_checkpoint_check_reads_every_tensor_file_of_torchrls_format(tmp_path):
    # TorchRL reads a truncated tensor file without an error; if its layout changed so
    # that the check found no file to check, truncation would go unnoticed again.
    train(compose_config([*COMMON, "trainer.total_steps=20"]), tmp_path, "prdc")
    files = [p for p in (tmp_path / "checkpoint").rglob("*.memmap") if p.stat().st_size]
    assert len(files) > 10 and verify_checkpoint(tmp_path / "checkpoint") == len(files)
