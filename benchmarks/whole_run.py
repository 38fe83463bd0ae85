"""A whole training run: PRDC's wall time against TD3+BC's, interleaved in one run.

For each D4RL-format file, one ``prdc-train`` run per algorithm (``algorithm=td3bc``,
``algorithm=prdc``; the task's config, ``trainer.total_steps=--steps``, everything else
as the config has it: evaluations, logging, checkpoints) with an empty index cache,
as a user's first run on that file. The two processes take turns: one runs for
``--slice`` seconds while the other is stopped (``SIGSTOP``/``SIGCONT`` of its process
group), until both have ended, so that both see the same load on the machine. A run's
wall time is the sum of its turns, from its start to its exit, imports, set-up and
evaluations included. (The runs' own ``summary.json`` timings count the time they were
stopped, so they are not used; each run's CPU time, which stopping does not change,
is printed beside.)

    python benchmarks/whole_run.py D/hopper-medium-v2.hdf5 --steps 100000 --out ~/prdc-runs/whole

A second table gives PRDC's step over TD3+BC's per stretch of the runs (the first 5%
of the steps, to 20%, to 50%, the rest): each run's median logged ``time/steps_per_s``
(the csv logger's), leaving out the windows that hold a stop.

``--out`` keeps each run (``<out>/<task>/<algorithm>``, its ``summary.json`` and
metrics) and the table (``<out>/whole_run.md``); a file whose two runs are already
there is reported from ``<out>/<task>/times.json``, not rerun, so that the script
resumes after an interruption with the files it had not finished.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import signal
import statistics
import subprocess
import time
from pathlib import Path

ARMS = ("td3bc", "prdc")


class Turn:
    """One ``prdc-train`` process, run in turns."""

    def __init__(self, command: list[str], env: dict, log: Path) -> None:
        self.command, self.env, self.log = command, env, log
        self.process: subprocess.Popen | None = None
        self.wall = 0.0
        self.cpu = None

    @property
    def done(self) -> bool:
        return self.cpu is not None

    def run_for(self, seconds: float) -> None:
        start = time.perf_counter()
        if self.process is None:
            with self.log.open("w") as out:
                self.process = subprocess.Popen(
                    self.command, env=self.env, stdout=out, stderr=subprocess.STDOUT,
                    start_new_session=True,
                )
        else:
            os.killpg(self.process.pid, signal.SIGCONT)
        deadline = start + seconds
        while True:
            pid, status, usage = os.wait4(self.process.pid, os.WNOHANG)
            if pid:
                self.wall += time.perf_counter() - start
                self.cpu = usage.ru_utime + usage.ru_stime
                code = os.waitstatus_to_exitcode(status)
                if code != 0:
                    raise SystemExit(f"{' '.join(self.command)} failed ({code}); see {self.log}")
                return
            if time.perf_counter() >= deadline:
                os.killpg(self.process.pid, signal.SIGSTOP)
                self.wall += time.perf_counter() - start
                return
            time.sleep(0.05)

    def stop(self) -> None:
        if self.process is not None and not self.done:
            os.killpg(self.process.pid, signal.SIGKILL)


def one_file(executable: str, path: Path, steps: int, slice_s: float, out: Path) -> dict:
    """``{arm: {"wall_s", "cpu_s"}}`` of the two interleaved runs on ``path``."""
    times_file = out / "times.json"
    if times_file.exists():
        return json.loads(times_file.read_text())
    if out.exists():  # an interrupted measurement: its runs' turns are lost with it
        stale = out.with_name(f"{out.name}.interrupted-{time.strftime('%Y%m%d-%H%M%S')}")
        out.rename(stale)
        print(f"{out} held an unfinished measurement, kept as {stale}; measuring again")
    out.mkdir(parents=True)
    env = {**os.environ, "PRDC_TORCHRL_CACHE": str(out / "cache")}
    turns = {
        arm: Turn(
            [executable, f"task={path.stem}", f"algorithm={arm}", f"dataset.path={path}",
             f"trainer.total_steps={steps}", "trainer.progress_bar=false",
             f"hydra.run.dir={out / arm}"],
            env, out / f"{arm}.log",
        )
        for arm in ARMS
    }
    try:
        while not all(turn.done for turn in turns.values()):
            for turn in turns.values():
                if not turn.done:
                    turn.run_for(slice_s)
    finally:
        for turn in turns.values():
            turn.stop()
    times = {arm: {"wall_s": turn.wall, "cpu_s": turn.cpu} for arm, turn in turns.items()}
    times_file.write_text(json.dumps(times, indent=1))
    return times


# Stretches of a run, as fractions of its steps, over which the logged rates are compared.
STRETCHES = (0.0, 0.05, 0.2, 0.5, 1.0)


def stretch_ratios(out: Path, steps: int) -> list[float | None]:
    """PRDC's step over TD3+BC's per stretch: each run's median logged ``steps_per_s``
    over the stretch's windows, leaving out those that hold a stop (the other run's
    turn), below 0.4 of the stretch's fastest. ``None`` where a run logged nothing."""
    rates = {}
    for arm in ARMS:
        logged = sorted(out.glob(f"{arm}/logs/*/scalars/time/steps_per_s.csv"))
        if not logged:
            return [None] * (len(STRETCHES) - 1)
        with logged[0].open() as f:
            rates[arm] = [(float(step), float(rate)) for step, rate in csv.reader(f)]
    ratios = []
    for low, high in zip(STRETCHES, STRETCHES[1:]):
        median = {}
        for arm, logged in rates.items():
            window = [rate for step, rate in logged if low * steps < step <= high * steps]
            window = [rate for rate in window if rate >= 0.4 * max(window, default=0.0)]
            median[arm] = statistics.median(window) if window else None
        both = median["td3bc"] is not None and median["prdc"] is not None
        ratios.append(median["td3bc"] / median["prdc"] if both else None)
    return ratios


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+", type=Path, help="D4RL-format files named <task>.hdf5")
    parser.add_argument("--steps", type=int, default=100000, help="gradient steps per run")
    parser.add_argument("--slice", type=float, default=10.0, help="seconds per turn")
    parser.add_argument("--out", type=Path, required=True, help="where the runs are kept")
    args = parser.parse_args()
    executable = shutil.which("prdc-train")
    lines = [
        f"`whole_run.py --steps {args.steps} --slice {args.slice:g}`",
        "",
        "| file | TD3+BC wall s | PRDC wall s | PRDC / TD3+BC (wall) | TD3+BC CPU s | PRDC CPU s | PRDC / TD3+BC (CPU) |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for path in args.files:
        times = one_file(executable, path.resolve(), args.steps, args.slice, args.out / path.stem)
        base, prdc = times["td3bc"], times["prdc"]
        lines.append(
            f"| {path.stem} | {base['wall_s']:.0f} | {prdc['wall_s']:.0f} | "
            f"{prdc['wall_s'] / base['wall_s']:.3f} | {base['cpu_s']:.0f} | {prdc['cpu_s']:.0f} | "
            f"{prdc['cpu_s'] / base['cpu_s']:.3f} |"
        )
        print(lines[-1], flush=True)
    names = [
        f"{low * args.steps / 1000:g}-{high * args.steps / 1000:g}k"
        for low, high in zip(STRETCHES, STRETCHES[1:])
    ]
    lines += [
        "",
        "PRDC's step / TD3+BC's, median logged rates per stretch of steps (windows with a stop left out):",
        "",
        "| file | " + " | ".join(names) + " |",
        "| --- |" + " ---: |" * len(names),
    ]
    for path in args.files:
        ratios = stretch_ratios(args.out / path.stem, args.steps)
        cells = ("-" if ratio is None else f"{ratio:.2f}" for ratio in ratios)
        lines.append(f"| {path.stem} | " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
    (args.out / "whole_run.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
