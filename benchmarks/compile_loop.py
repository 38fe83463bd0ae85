"""PRDC compiled and eager against the official loop: training steps per second.

Three arms on one D4RL-format file, from the same weights, with ``--threads`` torch
threads each (default 1, ``prdc-train``'s):

- ``eager``: ``prdc-train``'s PRDC (the real ``OfflineTrainer`` and ``TD3Stepper`` over
  the composed config's loss, as in ``official_loop.py``'s ``OursArm``);
- ``compiled``: the same with ``TD3Stepper.compile()``, what ``prdc-train compile=true``
  runs (inductor, TorchRL's sota default mode on the CPU);
- ``official``: ``official_loop.py``'s re-creation of the official training loop.

The arms train in alternating segments of ``--segment`` steps, so that each sees the
same machine load and the same training phase. The first segment of the compiled arm
includes its compilation: the table gives it apart (``warm-up s``) and the steady
steps/s over the later segments. Run:
``python benchmarks/compile_loop.py --data /work/data/hopper-medium-expert-v2.hdf5``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from _common import add_threads_option, dataset_normalizer, machine_line, make_networks, print_table, set_threads
from official_loop import OfficialArm, OursArm

TASK = "hopper-medium-expert-v2"


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="a D4RL-format HDF5 file")
    parser.add_argument("--steps", type=int, default=20_000, help="training steps per arm")
    parser.add_argument("--segment", type=int, default=1000, help="steps per interleaved segment")
    parser.add_argument("--arms", nargs="*", default=["eager", "compiled", "official"])
    add_threads_option(parser)
    args = parser.parse_args(argv)
    threads = set_threads(args.threads)
    from prdc_torchrl.data import load_dataset

    data = load_dataset(f"hdf5:{args.data}")
    print(machine_line())
    print(f"{args.data}: N={data.shape[0]}; {args.steps} steps per arm in segments of "
          f"{args.segment}; torch threads {threads}", flush=True)
    normalizer = dataset_normalizer(data["observation"])
    torch.manual_seed(0)
    networks = make_networks(data["observation"].shape[-1], data["action"].shape[-1], normalizer, task=TASK)
    arms = {}
    for name in args.arms:
        if name == "official":
            reference = arms.get("eager") or OursArm("weights", data, normalizer, networks, 1, threads, TASK)
            arms[name] = OfficialArm(name, data, reference.loss, threads=threads, task=TASK)
        else:
            arms[name] = OursArm(name, data, normalizer, networks, search_threads=1, threads=threads, task=TASK)
            if name == "compiled":
                arms[name].stepper.compile()
    np.random.seed(0)
    segments = args.steps // args.segment
    times = {name: [] for name in arms}
    order = list(arms)
    for segment in range(segments):
        for name in order[segment % len(order):] + order[: segment % len(order)]:
            times[name].append(arms[name].run(args.segment))
        print(f"  segment {segment + 1}/{segments}: "
              + ", ".join(f"{n} {args.segment / t[-1]:.1f} st/s" for n, t in times.items()), flush=True)
    rows = []
    official = times.get("official")
    for name, t in times.items():
        row = {
            "arm": name,
            "steps": segments * args.segment,
            "st/s (all)": segments * args.segment / sum(t),
            "warm-up s (1st segment)": t[0],
            "st/s (segments 2+)": (segments - 1) * args.segment / sum(t[1:]) if segments > 1 else float("nan"),
        }
        if official is not None:
            row["x official (2+)"] = sum(official[1:]) / sum(t[1:]) if segments > 1 else float("nan")
        rows.append(row)
    print()
    print_table(rows)
    print(machine_line())
    return rows


if __name__ == "__main__":
    start = time.perf_counter()
    main()
    print(f"wall {time.perf_counter() - start:.0f} s")
