"""The search engines on their own: the scan's exactness, the kd-tree under a bound,
the adaptive choice between them, the state candidates' build."""

import time

import pytest
import torch

from prdc_torchrl.transforms._search.adaptive import AdaptiveSearch
from prdc_torchrl.transforms._search.brute_force import BruteForceSearch
from prdc_torchrl.transforms._search.kdtree import KDTreeSearch
from prdc_torchrl.transforms._search.state_candidates import StateCandidates

from helpers import trajectory_data


# ------------------------------------------------------------------ brute-force scan
def test_scan_rescores_every_block_float32_cannot_rule_out():
    # 40 keys at float32-indistinguishable distances ~1 from a far query, one per block
    # of 64 rows, spread over chunks; the true nearest is the last of them. Keeping one
    # block, or one chunk's best, on float32 values would miss it.
    far = torch.full((1, 4), 300.0, dtype=torch.float64)
    keys = far + 50 + torch.randn(40 * 64, 4, dtype=torch.float64)
    keys[::64] = far
    keys[::64, 0] += 1.0 - torch.arange(40, dtype=torch.float64) * 1e-10
    _, ids = BruteForceSearch(keys, 256, 1).search(far, 1)
    assert ids.tolist() == [[39 * 64]]


@pytest.mark.parametrize("k", [1, 3])
@pytest.mark.parametrize("stored", ["in id order", "reversed"])
@pytest.mark.parametrize("rescore", [2**22, 64])
def test_scan_breaks_exact_ties_by_lowest_id(rescore, stored, k, monkeypatch):
    # 300 copies of the nearest key over 5 blocks; rescore=64 re-scores one block at a
    # time, so the running top-k is merged across slices. Stored reversed (as a leaf
    # order may), the lowest ids come in the last slice, after a tie already kept.
    monkeypatch.setattr(BruteForceSearch, "_RESCORE", rescore)
    keys = 5 + torch.rand(1000, 3, dtype=torch.float64)
    copies = torch.randperm(1000)[:300].sort().values
    keys[copies] = 0.5
    order = None if stored == "in id order" else torch.arange(999, -1, -1)
    scan = BruteForceSearch(keys, 128, 1, order)
    _, ids = scan.search(torch.zeros(1, 3, dtype=torch.float64), k)
    assert ids.tolist() == [copies[:k].tolist()]


def test_scan_resolves_planted_near_tie_that_float32_argmin_gets_wrong():
    # Two keys far from the origin whose squared distances to the query differ by
    # ~1e-7 relative: below float32 resolution of ||q||^2 - 2 q.x + ||x||^2.
    far = torch.full((1, 5), 300.0, dtype=torch.float64)
    near = far + torch.tensor([[1.0, 0.0, 0.0, 0.0, 0.0]], dtype=torch.float64)
    nearer = far + torch.tensor([[0.0, 0.99999995, 0.0, 0.0, 0.0]], dtype=torch.float64)
    keys = torch.cat([near, nearer, far + 10 * torch.randn(200, 5, dtype=torch.float64)])
    _, ids = BruteForceSearch(keys, 2048, 1).search(far, 1)
    assert ids.tolist() == [[1]]


def test_scan_restores_the_callers_thread_count():
    obs, act = trajectory_data(500, 5, 3, seed=3)
    scan = BruteForceSearch(torch.cat([obs, act], -1).double(), 2048, 2)
    seen = []
    scan_all = scan._scan_all
    scan._scan_all = lambda q: (seen.append(torch.get_num_threads()), scan_all(q))[1]
    scan.search(torch.zeros(8, 8, dtype=torch.float64), 1)
    assert seen == [2] and torch.get_num_threads() == 1


def _columns(*values):
    return torch.tensor(values, dtype=torch.float64).expand(300, -1).clone()


# 0.1 rounds up in float32. At 2**25 the float32 spacing is 4: 2**25 + 1 rounds down and
# 2**25 + 3 up, and x - 1 rounds back to x, so rounding outwards must step past it.
# 2**25 and 2**25 + 2**-27 (float64's spacing there): their midpoint rounds to 2**25, so
# half their spread (2**-28) does not reach the upper one.
@pytest.mark.parametrize("obs", [
    0.1 + 1e-9 * torch.arange(300, dtype=torch.float64).unsqueeze(1).repeat(1, 3),
    _columns(2.0**25 + 1, 2.0**25 + 3, -(2.0**25) - 1),
    (2.0**25 + 2.0**-27 * (torch.arange(300, dtype=torch.float64) % 2)).unsqueeze(1).repeat(1, 3),
])
def test_scan_boxes_contain_their_keys_after_rounding_to_float32(obs):
    keys = torch.cat([obs, torch.zeros(300, 1, dtype=torch.float64)], -1)
    scan = BruteForceSearch(keys, 64, 1, torch.arange(300))
    centre, half = scan.boxes  # [width, chunks]
    for chunk, part in enumerate(keys.split(64)):
        # exact in float64: each key is within a factor of 2 of its centre, or both are 0
        assert ((part - centre[:, chunk].double()).abs() <= half[:, chunk].double()).all()


@pytest.mark.parametrize("k", [1, 3])
def test_scan_within_a_bound_skips_far_chunks_and_stays_exact(k, monkeypatch):
    obs, act = trajectory_data(4000, 4, 2, seed=6)
    keys = torch.cat([obs, act], -1).double()
    tree = KDTreeSearch(keys, 1)
    scan = BruteForceSearch(keys, 128, 1, torch.from_numpy(tree.tree.indices.astype("int64")))
    scanned = []
    scan_near = scan._scan_near
    monkeypatch.setattr(scan, "_scan_near", lambda *a: scanned.append(scan_near(*a)) or scanned[-1])
    queries = keys[::13] + 0.05 * torch.randn(keys[::13].shape, dtype=torch.float64)
    expected_d, expected_i = tree.search(queries, k)
    bound = expected_d[:, -1] * 1.5  # any upper bound on the k-th distance
    got_d, got_i = scan.search(queries, k, bound)
    assert torch.equal(got_i, expected_i) and torch.equal(got_d, expected_d)
    owners = scanned[0][0]
    chunks = scan.keys32.shape[0]
    assert 0 < owners.shape[0] < chunks * queries.shape[0] / 2  # most (chunk, query) pairs skipped


# ------------------------------------------------------------------ kd-tree
def test_kdtree_within_a_bound_too_small_still_finds_the_neighbours():
    g = torch.Generator().manual_seed(6)
    keys = torch.randn(300, 5, generator=g, dtype=torch.float64)
    tree = KDTreeSearch(keys, 1)
    queries = keys[:20] + 0.1
    expected = tree.search(queries, 2)
    got = tree.search(queries, 2, torch.zeros(20, dtype=torch.float64))
    assert torch.equal(got[1], expected[1]) and torch.equal(got[0], expected[0])


def test_kdtree_fetches_every_key_tied_with_the_kth_and_keeps_the_lowest_ids():
    # Eight keys at distance 1 from the origin (+-e_i), the tree's own order among them
    # is not the ids': the lowest ids must win.
    eye = torch.eye(4, dtype=torch.float64)
    keys = torch.cat([5 + torch.rand(50, 4, dtype=torch.float64), eye, -eye])
    tree = KDTreeSearch(keys, 1)
    for k in (1, 3):
        _, ids = tree.search(torch.zeros(1, 4, dtype=torch.float64), k)
        assert ids.tolist() == [list(range(50, 50 + k))]


# ------------------------------------------------------------------ adaptive
def slowed(engine, seconds_per_call=0.0, seconds_per_query=0.0):
    """Makes ``engine.search`` cost at least the given time, and counts its calls."""
    calls = []
    search = engine.search

    def slow(queries, *args, **kwargs):
        calls.append(queries.shape[0])
        time.sleep(seconds_per_call + seconds_per_query * queries.shape[0])
        return search(queries, *args, **kwargs)

    engine.search = slow
    return calls


def adaptive(n=2000, **kwargs):
    obs, act = trajectory_data(n, 5, 3, seed=3)
    keys = torch.cat([obs, act], -1).double()
    return AdaptiveSearch(keys, kwargs.get("workers", 1), 256, kwargs.get("threads", 1)), keys


# The simulated extra cost (50 ms a call) is far above a real call's on a loaded
# machine: at 10 ms, a test suite under load (average 5 on 2 cores) saw the scan
# chosen 5 times in 30 calls where the tree cost less.
def test_adaptive_moves_to_the_scan_when_the_tree_costs_clearly_more():
    index, keys = adaptive()
    tree_calls = slowed(index.tree, seconds_per_call=0.05)
    scan_calls = slowed(index.scan)
    queries = keys[:64] + 0.3
    expected = KDTreeSearch(keys, 1).search(queries, 1)
    for _ in range(30):
        got = index.search(queries, 1)
        assert torch.equal(got[1], expected[1]) and torch.equal(got[0], expected[0])
    assert len(scan_calls) > 25 and 0 < len(tree_calls) < 5


def test_adaptive_keeps_the_tree_while_it_costs_clearly_less():
    index, keys = adaptive()
    tree_calls = slowed(index.tree)
    scan_calls = slowed(index.scan, seconds_per_call=0.05)
    for _ in range(30):
        index.search(keys[:64], 1)
    assert len(tree_calls) > 25 and len(scan_calls) < 5


def test_adaptive_measures_the_costlier_path_again_from_time_to_time():
    # So that a change of regime (queries moving near the data) is noticed.
    index, keys = adaptive()
    slowed(index.tree)
    scan_calls = slowed(index.scan, seconds_per_call=0.002)
    for _ in range(200):
        index.search(keys[:64], 1)
    assert 0 < len(scan_calls) < 40


def test_adaptive_measures_the_scan_on_bounded_searches_not_on_an_unbounded_calibration(monkeypatch):
    # A search given bounds skips most of the scan's chunks; an unbounded one at build
    # time scans them all. Timed, it made the scan look dearer than a tree that cost
    # several times a bounded scan, and kept the tree for the first tens of calls.
    search = BruteForceSearch.search

    def unbounded_is_slow(self, queries, k, bound=None):
        if bound is None:
            time.sleep(0.1)
        return search(self, queries, k, bound)

    monkeypatch.setattr(BruteForceSearch, "search", unbounded_is_slow)
    index, keys = adaptive()
    tree_calls = slowed(index.tree, seconds_per_call=0.02)
    scan_calls = slowed(index.scan)
    queries = keys[:64] + 0.3
    bound = KDTreeSearch(keys, 1).search(queries, 1)[0][:, 0] * 1.01
    for _ in range(30):
        index.search(queries, 1, bound)
    assert len(tree_calls) <= 2 and len(scan_calls) >= 28


def test_adaptive_chooses_per_call_size():
    # The scan costs per call, the tree per query: small calls go to the tree, large
    # ones to the scan.
    # The simulated costs are far apart (per query: tree 1 ms against scan 5 ms on calls
    # of 4, 1 ms against 0.08 ms on calls of 256), so that the real work of a loaded
    # machine cannot reorder them; at 0.2 ms and 5 ms it did (15 of 20 calls).
    index, keys = adaptive()
    tree_calls = slowed(index.tree, seconds_per_query=1e-3)
    scan_calls = slowed(index.scan, seconds_per_call=0.02)
    for _ in range(40):
        index.search(keys[:4], 1)
        index.search(keys[:256], 1)
    assert tree_calls.count(4) > 30 and scan_calls.count(256) > 30


# ------------------------------------------------------------------ state candidates
def test_state_candidate_lists_built_in_blocks_equal_one_pass(monkeypatch):
    obs, act = trajectory_data(300, 3, 1, seed=7)
    keys = torch.cat([2.0 * obs, act], -1).double()
    one_pass = StateCandidates(keys, obs.double(), 2.0, 8, 1)
    one_pass.wait()
    monkeypatch.setattr(StateCandidates, "_BUILD_BLOCK", 7)
    blocked = StateCandidates(keys, obs.double(), 2.0, 8, 1)
    blocked.wait()
    assert torch.equal(blocked.radius, one_pass.radius)
    assert torch.equal(blocked.lists, one_pass.lists)


def test_distinct_rows_with_one_projection_are_not_merged():
    # The duplicate check first compares one projection per row (weights 1 and 2 for
    # two columns): rows (1, 2) and (3, 1) share it, and are still distinct keys.
    from prdc_torchrl.transforms._search.index import _deduplicate

    keys = torch.tensor([[1.0, 2.0], [3.0, 1.0], [0.0, 0.0]], dtype=torch.float64)
    unique, duplicates = _deduplicate(keys)
    assert duplicates is None and torch.equal(unique, keys)
    repeated = torch.cat([keys, keys[:1]])
    unique, duplicates = _deduplicate(repeated)
    assert unique.shape[0] == 3 and duplicates.counts.tolist() == [2, 1, 1]
