"""The default search's cost by how far the policy's actions lie from the data.

For a D4RL-format file: the index ``prdc-train`` builds (the task's config: beta,
normaliser, ``backend=auto``, the state-candidate lists, read from ``--cache`` or
built and waited for), then batches of 256 queries at random dataset rows, as a
PRDC actor update makes them, each with its row's dataset action plus N(0, sigma^2)
noise, clipped to [-1, 1], for each ``--sigma``. Printed per sigma: the mean distance
to the neighbour (a run's logged ``nn_distance`` is this, so a run's stretch can be
placed in the table), the median ms per batch, how many of its 256 queries the lists
left to the engine, and the engine's ms and paths (tree or scan) for them.

    python benchmarks/search_by_distance.py D/hopper-medium-v2.hdf5 --cache ~/.cache/prdc_torchrl/index
"""

from __future__ import annotations

import argparse
import collections
import time
from pathlib import Path

import _common
import torch

from prdc_torchrl import NearestNeighborTransform


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file", type=Path, help="a D4RL-format file named <task>.hdf5")
    parser.add_argument("--cache", type=Path, default=None,
                        help="the lists' cache directory (default: build them, and wait)")
    parser.add_argument("--sigma", type=float, nargs="+", default=[0.05, 0.1, 0.15, 0.2, 0.25, 0.3])
    parser.add_argument("--batches", type=int, default=50, help="timed batches per sigma")
    _common.add_threads_option(parser)
    args = parser.parse_args()
    _common.set_threads(args.threads)
    task, data, normalizer = _common.dataset_file(args.file)
    options = {**_common.search_defaults(task), "cache_dir": args.cache}
    transform = NearestNeighborTransform(normalizer=normalizer, **options).build(data).wait()
    engine = transform._index.engine
    calls = []
    run = engine._run

    def logged(name, queries, *args, **kwargs):
        start = time.perf_counter()
        result = run(name, queries, *args, **kwargs)
        calls.append((name, queries.shape[0], time.perf_counter() - start))
        return result

    engine._run = logged
    generator = torch.Generator().manual_seed(0)
    print(_common.machine_line())
    print(f"{task}: {data.shape[0]} transitions, beta {options['beta']}, lists "
          f"{transform.cache_status or 'built'}, {args.batches} batches of {_common.BATCH} per sigma")
    rows_out = []
    for sigma in args.sigma:
        times, distances = [], []
        for batch in range(args.batches + 5):  # 5 untimed: the engine's cost history
            if batch == 5:
                times, distances, calls[:] = [], [], []
            rows = torch.randint(0, data.shape[0], (_common.BATCH,), generator=generator)
            action = _common.perturbed_actions(data["action"][rows], sigma, generator)
            start = time.perf_counter()
            found = transform.query(data["observation"][rows], action, rows)
            times.append((time.perf_counter() - start) * 1000)
            distances.append(found["distance"].mean().item())
        paths = collections.Counter(name for name, _, _ in calls)
        rows_out.append({
            "sigma": sigma,
            "mean distance": sum(distances) / len(distances),
            "ms per batch": _common.median(times),
            "to the engine": sum(size for _, size, _ in calls) / len(times),
            "engine ms": 1000 * sum(seconds for _, _, seconds in calls) / len(times),
            "paths": " ".join(f"{name} {count}" for name, count in sorted(paths.items())),
        })
    _common.print_table(rows_out)


if __name__ == "__main__":
    main()
