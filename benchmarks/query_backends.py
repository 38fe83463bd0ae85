"""Neighbour-search backends of NearestNeighborTransform: query time, build, memory, exactness.

What is timed: ``NearestNeighborTransform.query(observation, action)`` for one batch
of 256 queries (the whole call: key construction, the search, the gathers of the
neighbour's action/observation, the output TensorDict). Queries use dataset states;
their actions follow three regimes (see ``_common.regime_actions``):

- near: the dataset action of the same row + N(0, 0.1^2), clipped to [-1, 1];
- mid:  + N(0, 0.3^2), clipped;
- far:  uniform in [-1, 1].

Every configuration sees the same 256 queries in each repetition; the order of the
configurations rotates between repetitions; the table reports medians.

Every transform is built with the search options of ``prdc-train``'s composed PRDC
config (``_common.search_defaults``: beta, k, chunk size, threads, ...), changed only
where its name says. Configurations: ``kdtree`` with ``kdtree_workers=1`` (the
config's) and ``-1`` (the official code's); ``torch`` (the brute-force scan, default
``chunk_size``) with ``torch_threads`` 1 and 2; ``auto`` (on the CPU the ``adaptive``
engine: the tree or the scan, whichever has cost less per query lately); these five
with ``state_candidates=0``; ``kdtree sc=K`` with ``state_candidates=K`` (16, 32);
``auto sc=32 (default)``, the config as it is; the same with ``kdtree_workers=-1``,
``torch_threads=-1`` ("all cores": ``auto``'s tree and scan then run on every
core); and ``auto sc=16``. Configurations with ``sc``
are queried with each query's dataset row (``query(obs, act, index)``, as the PRDC
loss does with a ``TensorDictReplayBuffer``); the build of the lists is timed.
``auto`` keeps one cost history per regime (in training the regime drifts over
thousands of steps, while this loop changes it at every call).

Exactness: on a subsample of queries per regime, every configuration's index is
compared with a float64 brute-force oracle written here (explicit differences, no
GEMM). An index that differs is accepted only as an exact tie (same float64
distance).

Memory: at N=2M, M=37 (AntMaze-sized keys: obs 29 + act 8), for each backend (and
``kdtree`` with ``state_candidates=16``, ``auto`` with 16 and 32) the
build time, the resident-set growth (retained after build, and the peak during it,
from /proc/self/status) and the bytes of the arrays the index holds (each array
counted once, however many parts share it).

``--memory-only N OBS ACT`` runs the memory section alone at other sizes; the
peak is also given as a multiple of the bytes of a D4RL file's own arrays of N
transitions (float32 observations, next observations, actions, rewards; bool
terminals and timeouts).

Run: ``python benchmarks/query_backends.py [--quick] [--threads N] [--memory-only N OBS ACT]``.
"""

from __future__ import annotations

import argparse
import copy
import gc
import time

import numpy as np
import torch

from _common import (
    BATCH,
    REGIMES,
    add_threads_option,
    dataset_normalizer,
    machine_line,
    median,
    print_table,
    regime_actions,
    rss_bytes,
    search_defaults,
    set_threads,
    synthetic_dataset,
)

from prdc_torchrl import NearestNeighborTransform  # noqa: E402  (after _common: sys.path)
from prdc_torchrl.transforms._search.brute_force import BruteForceSearch  # noqa: E402
from prdc_torchrl.transforms._search.kdtree import KDTreeSearch  # noqa: E402


def peak_rss_reset() -> None:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def peak_rss() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    return -1


def oracle(keys64: torch.Tensor, queries64: torch.Tensor, rows: int = 8192):
    """Float64 brute force: nearest key index and distance, by explicit differences."""
    best_d = torch.full((queries64.shape[0],), float("inf"), dtype=torch.float64)
    best_i = torch.zeros(queries64.shape[0], dtype=torch.int64)
    for start in range(0, keys64.shape[0], rows):
        chunk = keys64[start : start + rows]
        d = (queries64.unsqueeze(1) - chunk.unsqueeze(0)).pow(2).sum(-1)
        m, i = d.min(-1)
        better = m < best_d
        best_d = torch.where(better, m, best_d)
        best_i = torch.where(better, i + start, best_i)
    return best_i, best_d.sqrt()


def transform(normalizer, **changes) -> NearestNeighborTransform:
    """A transform with the config's search options, ``changes`` applied."""
    return NearestNeighborTransform(normalizer=normalizer, **{**search_defaults(), **changes})


def make_configs(data, normalizer):
    builds = {}

    def timed_build(name, **changes):
        t0 = time.perf_counter()
        t = transform(normalizer, **changes).build(data).wait()
        builds[name] = time.perf_counter() - t0
        return t

    kd = timed_build("kdtree", backend="kdtree", state_candidates=0)
    th = timed_build("torch", backend="torch", state_candidates=0)
    auto = timed_build("auto", backend="auto", state_candidates=0)
    shortcuts = {size: timed_build(f"kdtree sc={size}", backend="kdtree", state_candidates=size)
                 for size in (16, 32)}
    default = timed_build("auto sc=32 (default)")
    assert default.resolved_backend() == "adaptive" and default.state_candidates == 32, default
    auto_all = timed_build("auto sc=32 all cores", kdtree_workers=-1, torch_threads=-1)
    auto_sc16 = timed_build("auto sc=16", state_candidates=16)

    def kd_query(workers):
        def q(obs, act, rows, regime):
            kd._index.engine.workers = workers
            return kd.query(obs, act)

        return q

    def torch_query(threads):
        def q(obs, act, rows, regime):
            th._index.engine.threads = threads
            return th.query(obs, act)

        return q

    def auto_query(t, with_rows):
        # One cost history per regime: in training the regime drifts over thousands of
        # steps, while this loop alternates regimes at every call.
        engine = t._index.engine
        histories = {}
        calibrated = copy.deepcopy((engine.cost, engine.age))

        def q(obs, act, rows, regime):
            engine.cost, engine.age = copy.deepcopy(histories.get(regime, calibrated))
            out = t.query(obs, act, rows if with_rows else None)
            histories[regime] = (engine.cost, engine.age)
            return out

        return q

    def sc_query(size):
        return lambda obs, act, rows, regime: shortcuts[size].query(obs, act, rows)

    configs = {
        "kdtree w=1": kd_query(1),
        "kdtree w=-1": kd_query(-1),
        "torch t=1": torch_query(1),
        "torch t=2": torch_query(2),
        "auto": auto_query(auto, False),
        **{f"kdtree sc={size}": sc_query(size) for size in shortcuts},
        "auto sc=32 (default)": auto_query(default, True),
        "auto sc=32 all cores": auto_query(auto_all, True),
        "auto sc=16": auto_query(auto_sc16, True),
    }
    return configs, builds


def time_queries(data, configs, reps: dict, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    n = data.shape[0]
    obs_all, act_all = data["observation"], data["action"]
    times = {(r, c): [] for r in REGIMES for c in configs}
    names = list(configs)
    max_reps = max(reps.values())
    for rep in range(max_reps):
        for regime in REGIMES:
            idx = torch.randint(0, n, (BATCH,), generator=g)
            obs, own = obs_all[idx], act_all[idx]
            act = regime_actions(own, regime, g)
            order = names[rep % len(names) :] + names[: rep % len(names)]
            for name in order:
                if rep >= reps[name]:
                    continue
                t0 = time.perf_counter()
                configs[name](obs, act, idx, regime)
                times[(regime, name)].append(time.perf_counter() - t0)
    return times


def exactness(data, normalizer, configs, n_queries: int, seed: int = 2):
    g = torch.Generator().manual_seed(seed)
    beta = search_defaults()["beta"]
    obs_all, act_all = data["observation"], data["action"]
    # The oracle's keys, computed here in float64 (not with the transform's make_keys).
    loc = normalizer.loc.double()
    scale = normalizer.scale.double()
    keys64 = torch.cat([beta * (obs_all.double() - loc) / scale, act_all.double()], -1)
    rows = []
    for regime in REGIMES:
        idx = torch.randint(0, data.shape[0], (n_queries,), generator=g)
        obs, own = obs_all[idx], act_all[idx]
        act = regime_actions(own, regime, g)
        q64 = torch.cat([beta * (obs.double() - loc) / scale, act.double()], -1)
        ref_i, ref_d = oracle(keys64, q64)
        for name, fn in configs.items():
            out = fn(obs, act, idx, regime)
            got = out["index"].reshape(-1)
            same = got == ref_i
            got_d = (q64 - keys64[got]).pow(2).sum(-1).sqrt()
            ties = (~same) & (got_d == ref_d)
            rows.append(
                {
                    "regime": regime,
                    "config": name,
                    "queries": n_queries,
                    "same index": int(same.sum()),
                    "exact ties": int(ties.sum()),
                    "wrong": int((~same & ~ties).sum()),
                    "max |d - d_oracle| (f32 out)": float(
                        (out["distance"].reshape(-1).double() - ref_d).abs().max()
                    ),
                }
            )
    return rows


def _storage(array) -> tuple[int, int]:
    """(address, bytes) of a tensor's or an ndarray's memory, to count shared memory once."""
    if isinstance(array, torch.Tensor):
        return array.untyped_storage().data_ptr(), array.untyped_storage().nbytes()
    base = array
    while getattr(base, "base", None) is not None:
        base = base.base
    if isinstance(base, np.ndarray):
        return base.__array_interface__["data"][0], base.nbytes
    return array.__array_interface__["data"][0], array.nbytes


def held_arrays(t: NearestNeighborTransform) -> tuple[int, str]:
    """Bytes of the arrays the index holds (each memory block once) and their names."""
    index = t._index
    engine = index.engine
    parts = {"keys": index.keys}
    if index.duplicates is not None:
        for name in ("first_row", "members", "starts", "counts"):
            parts[f"duplicates.{name}"] = getattr(index.duplicates, name)
    # KDTreeSearch, BruteForceSearch, or AdaptiveSearch holding one of each.
    tree = engine if isinstance(engine, KDTreeSearch) else getattr(engine, "tree", None)
    scan = engine if isinstance(engine, BruteForceSearch) else getattr(engine, "scan", None)
    if tree is not None:
        parts["tree.keys"] = tree.keys
        parts["tree.data"], parts["tree.indices"] = tree.tree.data, tree.tree.indices
    if scan is not None:
        parts["scan.keys64"], parts["scan.keys32"] = scan.keys64, scan.keys32
        if scan.rows is not None:
            parts["scan.leaf order"] = scan.rows
    if index.candidates is not None:
        parts["candidates.lists"] = index.candidates.lists
        for i, (_, radius) in enumerate(index.candidates.stages):
            parts[f"candidates.radii{i}"] = radius
    seen, held, names = set(), 0, []
    for name, array in parts.items():
        address, size = _storage(array)
        if address in seen:
            continue
        seen.add(address)
        held += size
        names.append(name)
    return held, " + ".join(names)


def d4rl_bytes(n: int, obs_dim: int, act_dim: int) -> int:
    """Bytes of a D4RL file's own arrays for ``n`` transitions: float32 observations,
    next observations, actions and rewards, bool terminals and timeouts."""
    return n * ((2 * obs_dim + act_dim + 1) * 4 + 2)


def memory_child(backend: str, n: int, obs_dim: int, act_dim: int, state_candidates: int) -> dict:
    """Builds one index in this (fresh) process and measures it."""
    data = synthetic_dataset(n, obs_dim, act_dim, seed=3)
    normalizer = dataset_normalizer(data["observation"])
    g = torch.Generator().manual_seed(4)
    idx = torch.randint(0, n, (BATCH,), generator=g)
    obs = data["observation"][idx]
    act = regime_actions(data["action"][idx], "near", g)
    gc.collect()
    before = rss_bytes()
    peak_rss_reset()
    t0 = time.perf_counter()
    t = transform(normalizer, backend=backend, state_candidates=state_candidates).build(data).wait()
    build_s = time.perf_counter() - t0
    peak = peak_rss()
    after = rss_bytes()
    held, what = held_arrays(t)
    q_t = []
    for _ in range(5 if backend != "torch" else 1):
        t0 = time.perf_counter()
        t.query(obs, act, idx)
        q_t.append(time.perf_counter() - t0)
    return {
        "backend": backend + (f" sc={state_candidates}" if state_candidates else ""),
        "N": n,
        "M": obs_dim + act_dim,
        "build s": build_s,
        "RSS retained MiB": (after - before) / 2**20,
        "RSS peak MiB": (peak - before) / 2**20,
        "held arrays MiB": held / 2**20,
        "peak x D4RL arrays": (peak - before) / d4rl_bytes(n, obs_dim, act_dim),
        "held": what,
        "near query ms": median(q_t) * 1e3,
    }


def memory_section(n: int, obs_dim: int, act_dim: int, threads: int):
    """One fresh subprocess per backend, so that RSS deltas do not mix."""
    import json
    import subprocess
    import sys

    rows = []
    for backend, state_candidates in (
        ("kdtree", 0), ("kdtree", 16), ("torch", 0), ("auto", 0), ("auto", 16), ("auto", 32)
    ):
        out = subprocess.run(
            [sys.executable, __file__, "--memory-child", backend, str(n), str(obs_dim),
             str(act_dim), str(state_candidates), "--threads", str(threads)],
            check=True, capture_output=True, text=True,
        ).stdout
        rows.append(json.loads(out.strip().splitlines()[-1]))
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="small sizes: checks that the script runs")
    add_threads_option(parser)
    parser.add_argument("--memory-child", nargs=5, help=argparse.SUPPRESS)
    parser.add_argument("--memory-only", nargs=3, type=int, metavar=("N", "OBS", "ACT"),
                        help="only the memory section, at N keys of obs OBS + act ACT "
                        "(hopper-medium-expert: 2000000 11 3)")
    args = parser.parse_args(argv)
    threads = set_threads(args.threads)
    if args.memory_child:
        import json

        backend, n, o, a, sc = args.memory_child
        print(json.dumps(memory_child(backend, int(n), int(o), int(a), int(sc))))
        return
    if args.memory_only:
        n_mem, obs_dim, act_dim = args.memory_only
        print(machine_line())
        print(f"index build and memory at N={n_mem}, M={obs_dim + act_dim} (obs {obs_dim} + act {act_dim})")
        print_table(memory_section(n_mem, obs_dim, act_dim, threads))
        return
    if args.quick:
        n, n_mem, reps_kd, reps_torch, n_exact = 50_000, 100_000, 5, 3, 32
    else:
        n, n_mem, reps_kd, reps_torch, n_exact = 1_000_000, 2_000_000, 15, 3, 64
    defaults = search_defaults()
    print(machine_line())
    print(f"N={n}, M=23 (obs 17 + act 6), batch={BATCH}, torch threads {threads}; search "
          "options of the composed config: "
          + ", ".join(f"{k}={v}" for k, v in defaults.items()) + "\n")
    data = synthetic_dataset(n, 17, 6)
    normalizer = dataset_normalizer(data["observation"])
    configs, builds = make_configs(data, normalizer)
    print("build time: " + ", ".join(f"{k} {v:.2f} s" for k, v in builds.items()) + "\n")

    reps = {c: (reps_torch if c.startswith("torch") else reps_kd) for c in configs}
    times = time_queries(data, configs, reps)
    rows = []
    for name in configs:
        row = {"config": name, "reps": reps[name]}
        for regime in REGIMES:
            row[f"{regime} ms"] = median(times[(regime, name)]) * 1e3
        rows.append(row)
    print(f"query time per {BATCH}-batch (median over reps, ms)")
    print_table(rows)

    print(f"\nexactness vs float64 brute-force oracle ({n_exact} queries per regime)")
    ex = exactness(data, normalizer, configs, n_exact)
    print_table(ex)
    all_ok = all(r["wrong"] == 0 for r in ex)
    print(f"EXACTNESS: {'all configurations exact' if all_ok else 'MISMATCH FOUND'}")

    del data, configs
    gc.collect()
    print(f"\nindex build and memory at N={n_mem}, M=37 (obs 29 + act 8)")
    print("(each backend built in a fresh subprocess; the query is one near-regime batch)")
    print_table(memory_section(n_mem, 29, 8, threads))
    print("\n" + machine_line())


if __name__ == "__main__":
    main()
