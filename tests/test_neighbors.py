"""NearestNeighborTransform: exactness against a float64 oracle, building, errors, state."""

import pytest
import torch
from conftest import count_backend_queries
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorStorage
from torchrl.envs import ObservationNorm

from prdc_torchrl import NearestNeighborTransform, dataset_normalizer
from prdc_torchrl.neighbors import _AdaptiveIndex, _TorchIndex


def oracle(transform, observation, action, data_obs, data_act):
    """Float64 brute force over the keys, by explicit differences."""
    keys = transform.make_keys(data_obs, data_act)
    queries = transform.make_keys(observation, action)
    sq = (queries[:, None, :] - keys[None, :, :]).pow(2).sum(-1)
    return sq.sqrt().sort(dim=-1, stable=True)


def random_data(n, obs_dim, act_dim, seed):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, obs_dim, generator=g), torch.rand(n, act_dim, generator=g) * 2 - 1


def trajectory_data(n, obs_dim, act_dim, seed):
    """Slowly drifting states and smooth actions, with many near neighbours."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.cumsum(0.05 * torch.randn(n, obs_dim, generator=g), 0)
    act = torch.tanh(torch.cumsum(0.1 * torch.randn(n, act_dim, generator=g), 0))
    return obs, act


def as_td(obs, act):
    return TensorDict(observation=obs, action=act, batch_size=[obs.shape[0]])


@pytest.mark.parametrize("backend", ["kdtree", "torch", "auto"])
@pytest.mark.parametrize("make_data", [random_data, trajectory_data])
@pytest.mark.parametrize("k", [1, 2, 4])
@pytest.mark.parametrize("k_mode", ["kth", "mean"])
def test_backend_returns_same_neighbour_as_float64_oracle(backend, make_data, k, k_mode):
    obs, act = make_data(1000, 5, 3, seed=k)
    # chunk_size 97 puts chunk boundaries all over the data.
    transform = NearestNeighborTransform(
        beta=2.0, normalizer=dataset_normalizer(obs), k=k, k_mode=k_mode,
        backend=backend, chunk_size=97,
    ).build(as_td(obs, act))
    q_obs = obs[::7] + 0.3 * torch.randn_like(obs[::7])
    q_act = torch.rand(q_obs.shape[0], 3) * 2 - 1
    out = transform.query(q_obs, q_act)
    dist, idx = oracle(transform, q_obs, q_act, obs, act)
    torch.testing.assert_close(out["distance"].squeeze(-1).double(), dist[:, 0].float().double())
    unique = (dist[:, k] - dist[:, k - 1]) > 1e-9  # no exact tie at the k-th place
    if k_mode == "kth":
        assert torch.equal(out["index"][unique], idx[unique, k - 1])
        assert torch.equal(out["action"], act[out["index"]])
    else:
        unique &= (dist[:, 1] - dist[:, 0]) > 1e-9
        assert torch.equal(out["index"][unique], idx[unique, 0])
        torch.testing.assert_close(out["action"][unique], act[idx[unique, :k]].mean(1))
    assert torch.equal(out["observation"], obs[out["index"]])


def test_torch_backend_rescores_every_block_float32_cannot_rule_out():
    # 40 keys at float32-indistinguishable distances ~1 from a far query, one per block
    # of 64 rows, spread over chunks; the true nearest is the last of them. Keeping one
    # block, or one chunk's best, on float32 values would miss it.
    far = torch.full((1, 3), 300.0, dtype=torch.float64)
    obs = far + 50 + torch.randn(40 * 64, 3, dtype=torch.float64)
    obs[::64] = far
    obs[::64, 0] += 1.0 - torch.arange(40, dtype=torch.float64) * 1e-10
    act = torch.zeros(obs.shape[0], 1, dtype=torch.float64)
    transform = NearestNeighborTransform(beta=1.0, backend="torch", chunk_size=256)
    transform.build(as_td(obs, act))
    out = transform.query(far, torch.zeros(1, 1, dtype=torch.float64))
    assert out["index"].tolist() == [39 * 64]


@pytest.mark.parametrize("rescore", [2**22, 64])
def test_torch_backend_breaks_exact_ties_by_lowest_row(rescore, monkeypatch):
    # 300 copies of the nearest key over 5 blocks; rescore=64 re-scores one block at a
    # time, so the running top-k is merged across slices.
    monkeypatch.setattr(_TorchIndex, "_RESCORE", rescore)
    obs = 5 + torch.rand(1000, 2, dtype=torch.float64)
    copies = torch.randperm(1000)[:300].sort().values
    obs[copies] = 0.5
    act = torch.zeros(1000, 1, dtype=torch.float64)
    transform = NearestNeighborTransform(beta=1.0, backend="torch", k=3, chunk_size=128)
    transform.build(as_td(obs, act))
    out = transform.query(torch.zeros(1, 2, dtype=torch.float64), torch.zeros(1, 1, dtype=torch.float64))
    assert out["index"].tolist() == [copies[2].item()]


def test_torch_backend_resolves_planted_near_tie_that_float32_argmin_gets_wrong():
    # Two keys far from the origin whose squared distances to the query differ by
    # ~1e-7 relative: below float32 resolution of ||q||^2 - 2 q.x + ||x||^2.
    far = torch.full((1, 4), 300.0, dtype=torch.float64)
    query = far.clone()
    near = far + torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=torch.float64)
    nearer = far + torch.tensor([[0.0, 0.99999995, 0.0, 0.0]], dtype=torch.float64)
    obs = torch.cat([near, nearer] * 1 + [far + 10 * torch.randn(200, 4, dtype=torch.float64)])
    act = torch.zeros(obs.shape[0], 1, dtype=torch.float64)
    transform = NearestNeighborTransform(beta=1.0, backend="torch").build(as_td(obs, act))
    out = transform.query(query, torch.zeros(1, 1, dtype=torch.float64))
    assert out["index"].tolist() == [1]


def test_kdtree_and_torch_agree_on_trajectory_data():
    obs, act = trajectory_data(3000, 11, 3, seed=0)
    data = as_td(obs, act)
    norm = dataset_normalizer(obs)
    kd = NearestNeighborTransform(beta=2.0, normalizer=norm, backend="kdtree").build(data)
    bf = NearestNeighborTransform(beta=2.0, normalizer=norm, backend="torch", chunk_size=512)
    bf.build(data)
    q_act = act[::10] + 0.2 * torch.randn_like(act[::10])
    a, b = kd.query(obs[::10], q_act), bf.query(obs[::10], q_act)
    assert torch.equal(a["index"], b["index"])
    torch.testing.assert_close(a["distance"], b["distance"])


def set_costs(index, costs):
    """Hands ``_AdaptiveIndex`` its per-size-class costs per query, all just measured."""
    index.cost = {c: dict(paths) for c, paths in costs.items()}
    index.age = {c: dict.fromkeys(paths, 0) for c, paths in costs.items()}


def adaptive_transform(monkeypatch, tree_cost, scan_cost):
    """An "auto" CPU index whose measured costs per query are set by hand."""
    obs, act = trajectory_data(2000, 5, 3, seed=3)
    transform = NearestNeighborTransform(beta=2.0, normalizer=dataset_normalizer(obs))
    transform.build(as_td(obs, act))
    index = transform._index
    assert isinstance(index, _AdaptiveIndex)
    set_costs(index, {index.size_class(64): {"tree": tree_cost, "scan": scan_cost}})
    used = {"tree": [], "scan": []}
    for part in ("tree", "scan"):
        search = getattr(index, part).search

        def counting(queries, *args, search=search, part=part, **kwargs):
            used[part].append(queries.shape[0])
            return search(queries, *args, **kwargs)

        monkeypatch.setattr(getattr(index, part), "search", counting)
    return transform, obs, act, used


def test_auto_cpu_index_sends_far_queries_to_the_scan_once_the_tree_costs_more(monkeypatch):
    transform, obs, act, used = adaptive_transform(monkeypatch, tree_cost=2e-3, scan_cost=1e-3)
    q_act = torch.rand(64, 3) * 2 - 1
    out = transform.query(obs[:64], q_act)
    assert used == {"tree": [], "scan": [64]}
    _, idx = oracle(transform, obs[:64], q_act, obs, act)
    assert torch.equal(out["index"], idx[:, 0])


def test_auto_cpu_index_keeps_the_tree_while_it_costs_less(monkeypatch):
    transform, obs, act, used = adaptive_transform(monkeypatch, tree_cost=1e-5, scan_cost=1e-3)
    transform.query(obs[:64], act[:64])
    assert used == {"tree": [64], "scan": []}


def test_auto_cpu_index_measures_the_other_path_again_after_refresh_times_its_ratio(monkeypatch):
    # The scan is estimated twice as costly: it is tried again after 2 * _REFRESH calls,
    # so that a change of regime is noticed.
    transform, obs, act, used = adaptive_transform(monkeypatch, tree_cost=1e-5, scan_cost=2e-5)
    monkeypatch.setattr(_AdaptiveIndex, "_DECAY", 1.0)  # keep the tree's estimate as set
    calls = 2 * _AdaptiveIndex._REFRESH
    for _ in range(calls + 1):
        transform.query(obs[:64], act[:64])
    assert len(used["tree"]) == calls and used["scan"] == [64]


def test_auto_cpu_index_tries_each_thread_count_once_then_keeps_the_cheapest(monkeypatch):
    obs, act = trajectory_data(2000, 5, 3, seed=3)
    transform = NearestNeighborTransform(
        beta=2.0, normalizer=dataset_normalizer(obs), kdtree_workers=2, torch_threads=2
    ).build(as_td(obs, act))
    index = transform._index
    assert set(index.cost[index.size_class(256)]) == {"tree", "tree x2", "scan", "scan x2"}
    taken = []
    run = index._run
    monkeypatch.setattr(index, "_run", lambda name, *a, **kw: taken.append(name) or run(name, *a, **kw))
    transform.query(obs[:64], act[:64])
    transform.query(obs[:64], act[:64])
    assert taken == ["tree", "tree x2"]  # the scans were measured at build time
    index.cost[index.size_class(64)] = {"tree": 1e-6, "tree x2": 2e-6, "scan": 1e-3, "scan x2": 1e-3}
    transform.query(obs[:64], act[:64])
    assert taken[-1] == "tree"


def test_auto_cpu_index_measures_both_costs():
    obs, act = trajectory_data(2000, 5, 3, seed=3)
    transform = NearestNeighborTransform(beta=2.0, normalizer=dataset_normalizer(obs))
    transform.build(as_td(obs, act))
    index = transform._index
    assert index.cost[index.size_class(256)]["scan"] > 0  # calibrated at build time
    assert index.cost[index.size_class(256)]["tree"] == 0
    transform.query(obs[:64], act[:64])
    assert index.cost[index.size_class(64)]["tree"] > 0


def test_auto_cpu_index_keeps_costs_per_call_size():
    # A scan's cost is mostly per chunk: its cost per query on a call of 4 queries says
    # nothing of one on 256 (in training, 7 queries cost the scan 11 ms, the tree 2).
    obs, act = trajectory_data(2000, 5, 3, seed=3)
    transform = NearestNeighborTransform(beta=2.0, normalizer=dataset_normalizer(obs))
    transform.build(as_td(obs, act))
    index = transform._index
    small, large = index.size_class(4), index.size_class(256)
    set_costs(index, {small: {"tree": 1e-5, "scan": 1e-3}, large: {"tree": 1e-3, "scan": 1e-5}})
    taken = []
    run = index._run
    index._run = lambda name, *a, **kw: taken.append(name) or run(name, *a, **kw)
    transform.query(obs[:4], act[:4])
    transform.query(obs[:256], act[:256])
    assert taken == ["tree", "scan"]


def test_auto_cpu_index_starts_a_new_call_size_from_the_nearest_measured_one():
    obs, act = trajectory_data(2000, 5, 3, seed=3)
    transform = NearestNeighborTransform(beta=2.0, normalizer=dataset_normalizer(obs))
    transform.build(as_td(obs, act))
    index = transform._index
    set_costs(index, {index.size_class(4): {"tree": 1e-5, "scan": 1e-3}})
    index._class_costs(index.size_class(16))
    assert index.cost[index.size_class(16)] == {"tree": 1e-5, "scan": 1e-3}
    assert [index.size_class(n) for n in (1, 2, 3, 4, 5, 256, 10**6)] == [0, 1, 2, 2, 3, 8, 8]


def test_torch_backend_restores_the_callers_thread_count():
    obs, act = trajectory_data(500, 5, 3, seed=3)
    transform = NearestNeighborTransform(beta=2.0, backend="torch", torch_threads=2)
    transform.build(as_td(obs, act))
    seen = []
    scan = transform._index._scan_all
    transform._index._scan_all = lambda q: (seen.append(torch.get_num_threads()), scan(q))[1]
    transform.query(obs[:8], act[:8])
    assert seen == [2] and torch.get_num_threads() == 1


@pytest.mark.parametrize("k", [1, 3])
def test_auto_scan_within_the_list_bound_skips_far_chunks_and_stays_exact(k, monkeypatch):
    obs, act = trajectory_data(4000, 4, 2, seed=6)
    transform = NearestNeighborTransform(
        beta=2.0, normalizer=dataset_normalizer(obs), k=k, state_candidates=8, chunk_size=128
    ).build(as_td(obs, act))
    index = transform._index
    # Every search to the scan, whatever its size.
    set_costs(index, {c: {"tree": 1.0, "scan": 1e-9} for c in range(index._LARGEST_CLASS + 1)})
    scanned = []
    scan_near = index.scan._scan_near
    monkeypatch.setattr(index.scan, "_scan_near", lambda *a: scanned.append(scan_near(*a)) or scanned[-1])
    rows = torch.arange(0, 4000, 13)
    q_act = torch.rand(rows.shape[0], 2, generator=torch.Generator().manual_seed(1)) * 2 - 1
    got = transform.query(obs[rows], q_act, rows)
    dist, idx = oracle(transform, obs[rows], q_act, obs, act)
    unique = (dist[:, k] - dist[:, k - 1]) > 1e-9
    assert torch.equal(got["index"][unique], idx[unique, k - 1])
    owners = scanned[0][0]
    chunks = index.scan.keys32.shape[0]
    assert 0 < owners.shape[0] < chunks * owners.unique().shape[0] / 2  # most (chunk, query) pairs skipped


def _columns(*values):
    return torch.tensor(values, dtype=torch.float64).expand(300, -1).clone()


# 0.1 rounds up in float32. At 2**25 the float32 spacing is 4: 2**25 + 1 rounds down and
# 2**25 + 3 up, and x - 1 rounds back to x, so rounding outwards must step past it.
@pytest.mark.parametrize("obs", [
    0.1 + 1e-9 * torch.arange(300, dtype=torch.float64).unsqueeze(1).repeat(1, 3),
    _columns(2.0**25 + 1, 2.0**25 + 3, -(2.0**25) - 1),
])
def test_scan_boxes_contain_their_keys_after_rounding_to_float32(obs):
    act = torch.zeros(300, 1, dtype=torch.float64)
    keys = torch.cat([obs, act], -1)
    scan = _TorchIndex(keys, 64, 1, torch.arange(300))
    low, high = scan.boxes
    for chunk, part in enumerate(keys.split(64)):
        assert (low[chunk].double() <= part.amin(0)).all() and (high[chunk].double() >= part.amax(0)).all()


def test_query_before_build_raises_naming_the_transform():
    transform = NearestNeighborTransform(beta=1.0)
    with pytest.raises(RuntimeError, match="NearestNeighborTransform.*before the index is built"):
        transform.query(torch.zeros(1, 2), torch.zeros(1, 1))


@pytest.mark.parametrize("obs_dim,act_dim", [(3, 1), (2, 2)])
def test_query_of_wrong_width_raises(obs_dim, act_dim):
    transform = NearestNeighborTransform(beta=1.0).build(as_td(torch.zeros(4, 2), torch.zeros(4, 1)))
    with pytest.raises(ValueError, match="NearestNeighborTransform.*widths"):
        transform.query(torch.zeros(1, obs_dim), torch.zeros(1, act_dim))


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_nonfinite_dataset_raises(bad):
    obs = torch.zeros(5, 2)
    obs[3, 1] = bad
    with pytest.raises(ValueError, match=r"NearestNeighborTransform: 1 dataset rows .* NaN or inf .*\[3\]"):
        NearestNeighborTransform(beta=1.0).build(as_td(obs, torch.zeros(5, 1)))


def test_nonfinite_query_raises():
    transform = NearestNeighborTransform(beta=1.0).build(as_td(torch.zeros(4, 2), torch.zeros(4, 1)))
    with pytest.raises(ValueError, match="NearestNeighborTransform: the query holds NaN"):
        transform.query(torch.zeros(1, 2), torch.full((1, 1), float("nan")))


def test_builds_from_prebuilt_storage_that_never_called_extend():
    # D4RLExperienceReplay and MinariExperienceReplay wrap a filled TensorStorage.
    obs, act = random_data(50, 3, 2, seed=1)
    rb = ReplayBuffer(storage=TensorStorage(as_td(obs, act)), batch_size=8)
    transform = NearestNeighborTransform(beta=1.0).attach(rb)
    out = transform.query(obs[17:18], act[17:18])
    assert out["index"].tolist() == [17]
    assert len(transform) == 50


def test_index_follows_writes_to_the_buffer():
    obs, act = random_data(20, 3, 2, seed=2)
    rb = ReplayBuffer(storage=LazyTensorStorage(100), batch_size=4)
    rb.extend(as_td(obs, act))
    transform = NearestNeighborTransform(beta=1.0).attach(rb)
    new_obs, new_act = torch.full((1, 3), 9.0), torch.full((1, 2), 0.5)
    rb.extend(as_td(new_obs, new_act))
    out = transform.query(new_obs, new_act)
    assert out["index"].tolist() == [20]
    assert torch.equal(out["distance"], torch.zeros(1, 1))


def test_sampled_batch_passes_through_unchanged():
    obs, act = random_data(30, 3, 2, seed=3)
    data = as_td(obs, act)
    rb = ReplayBuffer(storage=LazyTensorStorage(30), batch_size=10)
    rb.extend(data)
    NearestNeighborTransform(beta=1.0).attach(rb)
    batch, info = rb.sample(return_info=True)
    assert set(batch.keys()) == {"observation", "action"}
    assert torch.equal(batch["observation"], obs[info["index"]])
    assert torch.equal(batch["action"], act[info["index"]])
    assert torch.equal(rb.storage[0:30]["observation"], obs)


def test_policy_writes_neighbour_of_policy_action_into_samples():
    obs, act = random_data(40, 2, 1, seed=4)
    policy = TensorDictModule(torch.nn.Linear(2, 1), ["observation"], ["action"])
    rb = ReplayBuffer(storage=LazyTensorStorage(40), batch_size=16)
    rb.extend(as_td(obs, act))
    transform = NearestNeighborTransform(beta=0.5, policy=policy).attach(rb)
    batch = rb.sample()
    with torch.no_grad():
        expected = transform.query(batch["observation"], policy.module(batch["observation"]))
    assert torch.equal(batch["nn", "index"], expected["index"])
    assert torch.equal(batch["nn", "action"], expected["action"])
    assert not batch["nn", "action"].requires_grad
    # The policy's own parameters are not part of the transform's state.
    assert not any("weight" in key for key in transform.state_dict())


def test_state_dict_round_trip_rebuilds_identical_index():
    obs, act = trajectory_data(300, 3, 2, seed=5)
    data = as_td(obs, act)
    source = NearestNeighborTransform(
        beta=7.5, normalizer=dataset_normalizer(obs), k=2, k_mode="mean", backend="torch"
    ).build(data)
    restored = NearestNeighborTransform(
        beta=1.0, normalizer=ObservationNorm(
            loc=torch.zeros(3), scale=torch.ones(3), in_keys=["observation"], standard_normal=True
        ),
    )
    restored.load_state_dict(source.state_dict())
    restored.build(data)
    assert (restored.beta, restored.k, restored.k_mode, restored.backend) == (7.5, 2, "mean", "torch")
    q_act = torch.rand(30, 2) * 2 - 1
    a, b = source.query(obs[:30], q_act), restored.query(obs[:30], q_act)
    assert torch.equal(a["index"], b["index"]) and torch.equal(a["action"], b["action"])


def test_dataset_normalizer_uses_population_std_plus_1e3_as_official_code():
    obs = torch.tensor([[1.0, 5.0], [3.0, 5.0], [5.0, 5.0]])
    norm = dataset_normalizer(obs)
    torch.testing.assert_close(norm.loc, torch.tensor([3.0, 5.0]))
    # NumPy's std (ddof=0) of 1, 3, 5 is sqrt(8/3), not the sample std 2.
    torch.testing.assert_close(norm.scale, torch.tensor([(8 / 3) ** 0.5 + 1e-3, 1e-3]))


def test_set_keys_renames_query_output():
    transform = NearestNeighborTransform(beta=1.0).build(as_td(torch.zeros(3, 1), torch.zeros(3, 1)))
    transform.set_keys(action="nn_act", distance=("stats", "d"))
    out = transform.query(torch.zeros(1, 1), torch.zeros(1, 1))
    assert "nn_act" in out.keys() and ("stats", "d") in out.keys(True)
    with pytest.raises(ValueError, match="not a settable key"):
        transform.set_keys(bogus="x")


def test_k_larger_than_dataset_raises():
    with pytest.raises(ValueError, match="k=4 neighbours requested"):
        NearestNeighborTransform(beta=1.0, k=4).build(as_td(torch.zeros(3, 1), torch.zeros(3, 1)))


# ---------------------------------------------------------------- state candidates
def shortcut_pair(obs, act, size, k=1, k_mode="kth", backend="kdtree"):
    norm = dataset_normalizer(obs)
    make = lambda n: NearestNeighborTransform(  # noqa: E731
        beta=2.0, normalizer=norm, k=k, k_mode=k_mode, backend=backend, state_candidates=n
    ).build(as_td(obs, act))
    return make(0), make(size)


@pytest.mark.parametrize("backend", ["kdtree", "torch"])
@pytest.mark.parametrize("k,k_mode", [(1, "kth"), (3, "kth"), (3, "mean")])
@pytest.mark.parametrize("noise", [0.02, 0.3, 2.0])
@pytest.mark.parametrize("size", [8, 32])  # one stage; stages of 8, 16 and 32 rows
def test_state_candidates_return_the_backends_neighbours(backend, k, k_mode, noise, size):
    obs, act = trajectory_data(2000, 4, 2, seed=3)
    plain, shortcut = shortcut_pair(obs, act, size, k, k_mode, backend)
    rows = torch.arange(0, 2000, 5)
    g = torch.Generator().manual_seed(5)
    q_act = (act[rows] + noise * torch.randn(rows.shape[0], 2, generator=g)).clamp(-1, 1)
    expected = plain.query(obs[rows], q_act)
    got = shortcut.query(obs[rows], q_act, rows)
    dist, idx = oracle(plain, obs[rows], q_act, obs, act)
    unique = (dist[:, k] - dist[:, k - 1]) > 1e-9
    assert torch.equal(got["index"][unique], expected["index"][unique])
    assert torch.equal(got["distance"], expected["distance"])
    torch.testing.assert_close(got["action"], expected["action"], rtol=0, atol=0)


def test_state_candidates_skip_the_backend_for_queries_near_their_own_row():
    obs, act = trajectory_data(2000, 4, 2, seed=3)
    _, shortcut = shortcut_pair(obs, act, 16)
    calls = count_backend_queries(shortcut)
    rows = torch.arange(0, 2000, 5)
    shortcut.query(obs[rows], act[rows] + 1e-3, rows)
    assert sum(calls) < rows.shape[0] // 4


def test_state_candidates_fall_back_when_the_neighbour_is_off_the_list():
    # Row 0's own action is far from the query; the nearest key is row 3, whose state
    # is the farthest from row 0's, so it is not on row 0's 2-row list.
    obs = torch.tensor([[0.0], [0.1], [0.2], [0.3], [5.0]])
    act = torch.tensor([[-1.0], [-1.0], [-1.0], [1.0], [0.0]])
    plain, shortcut = shortcut_pair(obs, act, 2)
    assert 3 not in shortcut._shortcut.lists[0].tolist()
    query = (obs[:1], torch.tensor([[1.0]]), torch.tensor([0]))
    assert plain.query(*query[:2])["index"].tolist() == [3]
    assert shortcut.query(*query)["index"].tolist() == [3]


def test_state_candidates_whole_list_settles_what_its_first_stage_cannot():
    # Rows 0-15 have nearby states, rows 16-19 far ones. Row 15, the only one of the
    # near rows with action +1, is 16th on row 0's list: past the first stage (8 rows,
    # certified by row 8's state distance), within the whole list (certified by row
    # 16's, far away).
    obs = torch.cat([torch.arange(16) * 0.01, 5.0 + torch.arange(4.0)]).unsqueeze(-1)
    act = torch.full((20, 1), -1.0)
    act[15] = 1.0
    _, shortcut = shortcut_pair(obs, act, 16)
    assert [width for width, _ in shortcut._shortcut.stages] == [8, 16]
    calls = count_backend_queries(shortcut)
    got = shortcut.query(obs[:1], torch.tensor([[1.0]]), torch.tensor([0]))
    assert got["index"].tolist() == [15]
    assert calls == []


def test_state_candidates_search_in_full_when_the_index_names_another_state():
    obs, act = trajectory_data(500, 3, 1, seed=4)
    plain, shortcut = shortcut_pair(obs, act, 8)
    calls = count_backend_queries(shortcut)
    wrong = torch.arange(10) + 250  # rows whose states are not the queries'
    got = shortcut.query(obs[:10], act[:10], wrong)
    assert sum(calls) == 10
    assert torch.equal(got["index"], plain.query(obs[:10], act[:10])["index"])


def test_state_candidates_never_certify_states_repeated_beyond_the_list():
    obs = torch.tensor([[0.0], [0.0], [0.0], [1.0], [1.0], [1.0]])  # two states, 3 rows each
    act = torch.tensor([[-1.0], [0.0], [1.0], [-1.0], [0.0], [1.0]])
    _, shortcut = shortcut_pair(obs, act, 2)
    assert not (shortcut._shortcut.radius > 0).any()
    calls = count_backend_queries(shortcut)
    assert shortcut.query(obs[:1], torch.tensor([[0.9]]), torch.tensor([0]))["index"].tolist() == [2]
    assert calls == [1]


@pytest.mark.parametrize(
    "index", [torch.tensor([0.0, 1.0]), torch.tensor([0]), torch.tensor([0, 99])]
)
def test_query_rejects_an_index_that_is_not_one_dataset_row_per_query(index):
    obs, act = random_data(20, 2, 1, seed=0)
    _, shortcut = shortcut_pair(obs, act, 4)
    with pytest.raises(ValueError, match="NearestNeighborTransform: index"):
        shortcut.query(obs[:2], act[:2], index)


def test_state_candidates_fewer_than_k_raise():
    with pytest.raises(ValueError, match="state_candidates"):
        NearestNeighborTransform(beta=1.0, k=4, state_candidates=2)


def test_kdtree_search_within_a_bound_too_small_still_finds_the_neighbours():
    obs, act = random_data(300, 3, 2, seed=6)
    transform = NearestNeighborTransform(beta=2.0, backend="kdtree", k=2).build(as_td(obs, act))
    keys = transform.make_keys(obs[:20] + 0.1, act[:20])
    expected = transform._index.search(keys, 2)
    got = transform._index.search(keys, 2, torch.zeros(20, dtype=torch.float64))
    assert torch.equal(got[1], expected[1]) and torch.equal(got[0], expected[0])


def test_state_candidate_lists_built_in_blocks_equal_one_pass(monkeypatch):
    from prdc_torchrl.neighbors import _StateCandidates

    obs, act = trajectory_data(300, 3, 1, seed=7)
    _, one_pass = shortcut_pair(obs, act, 8)
    monkeypatch.setattr(_StateCandidates, "_BUILD_BLOCK", 7)
    _, blocked = shortcut_pair(obs, act, 8)
    assert torch.equal(blocked._shortcut.radius, one_pass._shortcut.radius)
    assert torch.equal(blocked._shortcut.lists, one_pass._shortcut.lists)
