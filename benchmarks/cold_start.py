"""Cold start: the wall time from the ``prdc-train`` command to its first training step.

For each D4RL-format file, ``prdc-train`` runs one gradient step (and a one-step
evaluation) for TD3+BC and for PRDC, one after the other, each with an empty index
cache (``PRDC_TORCHRL_CACHE`` in a new temporary directory), ``--reps`` times
interleaved. What is timed is the whole process (imports, loading the file, building
the index, the step, exit), and ``summary.json``'s ``setup_s`` (building the trainer).
``--prdc-train`` names other ``prdc-train`` executables to time beside this
checkout's (an earlier install, say), as extra PRDC arms.

    python benchmarks/cold_start.py /path/hopper-medium-v2.hdf5 /path/halfcheetah-medium-v2.hdf5
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path


def one_run(executable: str, algorithm: str, path: Path) -> tuple[float, float]:
    """``(process wall s, setup_s)`` of a one-step run with an empty cache."""
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        command = [
            executable, f"task={path.stem}", f"algorithm={algorithm}", f"dataset.path={path}",
            "trainer.total_steps=1", "trainer.eval_interval=1", "trainer.eval_episodes=1",
            "trainer.eval_max_steps=1", "trainer.progress_bar=false", "logger=none",
            f"hydra.run.dir={scratch / 'run'}",
        ]
        env = {**os.environ, "PRDC_TORCHRL_CACHE": str(scratch / "cache")}
        start = time.perf_counter()
        subprocess.run(command, env=env, check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - start
        summary = json.loads((scratch / "run" / "summary.json").read_text())
        return wall, summary["timing"]["setup_s"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+", type=Path, help="D4RL-format files named <task>.hdf5")
    parser.add_argument("--reps", type=int, default=2, help="interleaved repetitions per arm")
    parser.add_argument("--prdc-train", nargs="*", default=[],
                        help="other prdc-train executables, timed as extra PRDC arms")
    args = parser.parse_args()
    ours = shutil.which("prdc-train")
    arms = [("td3bc", ours, "td3bc"), ("prdc", ours, "prdc")]
    arms += [(f"prdc ({other})", other, "prdc") for other in args.prdc_train]
    print("| file | arm | process s | setup s | x TD3+BC (process) |")
    print("| --- | --- | ---: | ---: | ---: |")
    for path in args.files:
        times = {name: [] for name, _, _ in arms}
        for _ in range(args.reps):
            for name, executable, algorithm in arms:
                times[name].append(one_run(executable, algorithm, path))
        base = statistics.median(wall for wall, _ in times["td3bc"])
        for name, values in times.items():
            wall = statistics.median(w for w, _ in values)
            setup = statistics.median(s for _, s in values)
            print(f"| {path.stem} | {name} | {wall:.1f} | {setup:.1f} | {wall / base:.2f} |", flush=True)


if __name__ == "__main__":
    main()
