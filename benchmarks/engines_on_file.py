"""The kd-tree against the scan on a real dataset file, the two paths of ``auto``.

For a D4RL-format file: the index ``prdc-train`` builds (the task's config: beta,
normaliser, ``backend=auto``; lists off, ``state_candidates=0``, since they are not
compared here), then batches of 256 queries at random dataset rows, their actions
from one of these regimes:

* ``initial``: the config's actor, freshly initialised (seed 0): the start of training;
* ``near`` / ``mid`` / ``far``: the rows' dataset actions perturbed as in
  ``_common.regime_actions`` (N(0, 0.1^2), N(0, 0.3^2), uniform);
* ``unbounded``: the rows' own keys, searched without a bound: what a calibration on
  dataset keys would time, against which ``auto``'s engine measures each path on
  real searches instead.

Each batch is searched by ``auto``'s two paths, the kd-tree and the scan, both under
the bound a query has before any list is built (its own row's distance, as the lists
give it at the latest), and their answers are checked to be equal. Printed: the
median ms per batch of each path and the mean distance to the neighbour (to place a
run's logged ``nn_distance`` among the regimes).

    python benchmarks/engines_on_file.py D/halfcheetah-medium-v2.hdf5 --reps 5
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import _common
import torch

from prdc_torchrl import NearestNeighborTransform


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file", type=Path, help="a D4RL-format file named <task>.hdf5")
    parser.add_argument("--reps", type=int, default=5, help="batches per regime")
    _common.add_threads_option(parser)
    args = parser.parse_args()
    _common.set_threads(args.threads)
    task, data, normalizer = _common.dataset_file(args.file)
    options = {**_common.search_defaults(task), "state_candidates": 0, "backend": "auto"}
    transform = NearestNeighborTransform(normalizer=normalizer, **options).build(data)
    index = transform._index
    engine = index.engine
    obs_dim = data["observation"].shape[-1]
    torch.manual_seed(0)  # the initial actor
    actor = _common.make_networks(obs_dim, data["action"].shape[-1], normalizer, task=task)["actor"]
    generator = torch.Generator().manual_seed(0)
    print(_common.machine_line())
    print(f"{task}: {data.shape[0]} transitions, keys of width {index.keys.shape[1]}, "
          f"beta {options['beta']}, {args.reps} batches of {_common.BATCH} per regime")
    rows_out = []
    for regime in ("initial", *_common.REGIMES, "unbounded"):
        times = {"tree": [], "scan": []}
        distances = []
        for _ in range(args.reps):
            rows = torch.randint(0, data.shape[0], (_common.BATCH,), generator=generator)
            if regime == "initial":
                with torch.no_grad():
                    action = actor(data[rows].select("observation"))["action"]
            elif regime == "unbounded":
                action = data["action"][rows]
            else:
                action = _common.regime_actions(data["action"][rows], regime, generator)
            queries = torch.cat([index.keys[rows, :obs_dim], action.to(torch.float64)], -1)
            bound = None if regime == "unbounded" else (queries - index.keys[rows]).norm(dim=-1)
            answers = {}
            for name, path in (("tree", engine.tree), ("scan", engine.scan)):
                start = time.perf_counter()
                answers[name] = path.search(queries, 1, bound)
                times[name].append((time.perf_counter() - start) * 1000)
            if not torch.equal(answers["tree"][1], answers["scan"][1]):
                raise SystemExit(f"{regime}: the tree and the scan disagree")
            distances.append(answers["tree"][0].mean().item())
        rows_out.append({
            "regime": regime,
            "tree ms": _common.median(times["tree"]),
            "scan ms": _common.median(times["scan"]),
            "mean distance": sum(distances) / len(distances),
        })
    _common.print_table(rows_out)


if __name__ == "__main__":
    main()
