"""NearestNeighborTransform: exactness against a float64 oracle, building, errors, state."""

import os
import subprocess
import sys
import threading

import pytest
import torch
from helpers import as_td, trajectory_data, count_backend_queries
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorStorage
from torchrl.envs import ObservationNorm

from prdc_torchrl import NearestNeighborTransform, dataset_normalizer


def oracle(transform, observation, action, data_obs, data_act):
    """Float64 brute force over the keys, by explicit differences."""
    keys = transform.make_keys(data_obs, data_act)
    queries = transform.make_keys(observation, action)
    sq = (queries[:, None, :] - keys[None, :, :]).pow(2).sum(-1)
    return sq.sqrt().sort(dim=-1, stable=True)


def random_data(n, obs_dim, act_dim, seed):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, obs_dim, generator=g), torch.rand(n, act_dim, generator=g) * 2 - 1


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


@pytest.mark.parametrize("state_candidates", [0, 16])
def test_keys_built_in_place_are_the_formula_bit_for_bit(state_candidates):
    # The keys are computed in place, column block by column block: a bit of difference
    # from the formula would change which of two near-equal rows is nearest.
    obs, act = random_data(500, 5, 3, seed=2)
    obs = obs * 3 + 1
    norm = dataset_normalizer(obs)
    transform = NearestNeighborTransform(
        beta=2.7, normalizer=norm, state_candidates=state_candidates
    ).build(as_td(obs, act))
    states = (obs.double() - norm.loc.double()) / norm.scale.double()
    formula = torch.cat([2.7 * states, act.double()], -1)
    assert torch.equal(transform._index.keys, formula)
    assert torch.equal(transform.make_keys(obs[:7], act[:7]), formula[:7])


def test_query_before_build_raises_naming_the_transform():
    transform = NearestNeighborTransform(beta=1.0)
    with pytest.raises(RuntimeError, match="NearestNeighborTransform.*before the index is built"):
        transform.query(torch.zeros(1, 2), torch.zeros(1, 1))


@pytest.mark.parametrize("obs_dim,act_dim", [(3, 1), (2, 2)])
def test_query_of_wrong_width_raises(obs_dim, act_dim):
    transform = NearestNeighborTransform(beta=1.0).build(as_td(torch.zeros(4, 2), torch.zeros(4, 1)))
    with pytest.raises(ValueError, match="NearestNeighborTransform.*widths"):
        transform.query(torch.zeros(1, obs_dim), torch.zeros(1, act_dim))


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
@pytest.mark.parametrize("key", ["observation", "action"])
def test_nonfinite_dataset_raises(bad, key):
    # Checked by the data's extremes first (no temporary of the data's size): each kind
    # of non-finite value, in either array, must still be found.
    data = {"observation": torch.zeros(5, 2), "action": torch.zeros(5, 1)}
    data[key][3, -1] = bad
    with pytest.raises(ValueError, match=rf"NearestNeighborTransform: 1 dataset rows of '{key}' .* NaN or inf .*\[3\]"):
        NearestNeighborTransform(beta=1.0).build(as_td(data["observation"], data["action"]))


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
    """The same index without and with ``size`` state candidates."""
    norm = dataset_normalizer(obs)
    make = lambda n: NearestNeighborTransform(  # noqa: E731
        beta=2.0, normalizer=norm, k=k, k_mode=k_mode, backend=backend, state_candidates=n
    ).build(as_td(obs, act)).wait()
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
    assert 3 not in shortcut._index.candidates.lists[0].tolist()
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
    assert [width for width, _ in shortcut._index.candidates.stages] == [8, 16]
    calls = count_backend_queries(shortcut)
    got = shortcut.query(obs[:1], torch.tensor([[1.0]]), torch.tensor([0]))
    assert got["index"].tolist() == [15]
    assert calls == []


@pytest.mark.parametrize("k", [1, 2])
def test_state_candidates_tie_across_stages_goes_to_the_lowest_row(k):
    # Row 15's list is rows 15, 14, ..., 0 (states (15 - i) / 64), then the far rows
    # 16-19. Rows 12 (first stage) and 3 (second stage) tie for the query
    # (3^2 + 16^2 = 12^2 + 11^2, in 64ths; exact in float64); every other row is 2
    # away in action. The second stage merges the first stage's nearest with the rows
    # it adds: it must keep row 3, the lower, for k = 1, and both in row order for 2.
    obs = torch.cat([(15 - torch.arange(16.0)) / 64, 5.0 + torch.arange(4.0)]).unsqueeze(-1)
    act = torch.full((20, 1), -1.0)
    act[12], act[3] = 1.0 - 16 / 64, 1.0 - 11 / 64
    transform = NearestNeighborTransform(
        beta=1.0, k=k, backend="kdtree", state_candidates=16
    ).build(as_td(obs, act)).wait()
    assert [width for width, _ in transform._index.candidates.stages] == [8, 16]
    assert transform._index.candidates.lists[15, :8].tolist() == list(range(15, 7, -1))
    calls = count_backend_queries(transform)
    got = transform.query(obs[15:16], torch.tensor([[1.0]]), torch.tensor([15]))
    assert calls == []
    assert got["index"].tolist() == [[3, 12][k - 1]]


def test_state_candidates_longer_than_the_dataset_list_every_row():
    # A dataset of 3 rows and lists of 8: the first stage was 8 wide against lists of
    # 3 rows, and a query given its row raised.
    obs, act = torch.tensor([[0.0], [1.0], [2.0]]), torch.tensor([[0.0], [1.0], [0.0]])
    transform = NearestNeighborTransform(beta=1.0, state_candidates=8).build(as_td(obs, act))
    calls = count_backend_queries(transform)
    # Row 0: row 1 is nearer (17 against 25, squared); row 1: all three at 1, the lowest.
    got = transform.query(obs, torch.tensor([[5.0], [0.0], [0.0]]), torch.arange(3))
    assert got["index"].tolist() == [1, 0, 2]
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
    assert not (shortcut._index.candidates.radius > 0).any()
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


# ---------------------------------------------------------------- ties and duplicates
def planted_ties(seed=0):
    """Rows whose keys tie exactly: copies of one key at scattered rows, and pairs of
    keys symmetric about the query (same state, actions -0.5 and +0.5)."""
    g = torch.Generator().manual_seed(seed)
    states = torch.arange(40.0).repeat_interleave(3).unsqueeze(-1)
    actions = torch.tensor([[-0.5], [0.5], [0.9]]).repeat(40, 1)
    order = torch.randperm(120, generator=g)
    obs, act = states[order], actions[order]
    copies = torch.randperm(120, generator=g)[:30]
    obs[copies], act[copies] = obs[copies[0]].clone(), act[copies[0]].clone()
    return obs, act


def lowest_row_oracle(transform, obs, act, q_obs, q_act, k):
    """The k nearest rows in the order (distance, row), by exact float64 arithmetic:
    the keys are small integers and halves, so every distance is exact."""
    keys = transform.make_keys(obs, act)
    queries = transform.make_keys(q_obs, q_act)
    sq = (queries[:, None, :] - keys[None, :, :]).pow(2).sum(-1)
    return sq.sort(dim=-1, stable=True).indices[:, :k]


def forced(transform, path):
    """The adaptive engine, forced down one path."""
    engine = transform._index.engine
    target = engine.tree if path == "tree" else engine.scan
    engine.search = lambda queries, k, bound=None: target.search(queries, k, bound)
    return transform


@pytest.mark.parametrize("engine", ["kdtree", "torch", "adaptive:tree", "adaptive:scan"])
@pytest.mark.parametrize("state_candidates", [0, 4])
@pytest.mark.parametrize("k", [1, 3])
def test_exact_ties_go_to_the_lowest_row_whichever_engine_runs(engine, state_candidates, k):
    # Before, the kd-tree broke ties in its own traversal order and the scan by row, so
    # the adaptive engine's answer depended on which path the machine's load chose.
    obs, act = planted_ties()
    backend, _, path = engine.partition(":")
    transform = NearestNeighborTransform(
        beta=1.0, backend=backend, k=k, state_candidates=state_candidates, chunk_size=64
    ).build(as_td(obs, act))
    if path:
        forced(transform, path)
    rows = torch.arange(120)
    q_act = torch.zeros(120, 1)  # equidistant from the -0.5 and +0.5 actions of each state
    expected = lowest_row_oracle(transform, obs, act, obs, q_act, k)
    got = transform.query(obs, q_act, rows if state_candidates else None)
    assert torch.equal(got["index"], expected[:, k - 1])


def test_every_engine_trains_lineworld_to_the_same_numbers():
    # Lineworld repeats each (state, action) key 100 times: ties at every query.
    from prdc_torchrl.algorithms.prdc import make_loss
    from prdc_torchrl.algorithms.td3 import make_networks, make_stepper
    from prdc_torchrl.data import make_replay_buffer
    from prdc_torchrl.envs.lineworld import make_lineworld_dataset

    class Trainer:
        clip_norm = None

    def train(backend):
        torch.manual_seed(0)
        data = make_lineworld_dataset("medium")
        buffer = make_replay_buffer(data)
        norm = dataset_normalizer(data["observation"])
        loss = make_loss(
            make_networks(1, 1, norm, hidden=(16, 16)), buffer, norm, alpha=2.5, beta=2.0,
            k=1, k_mode="kth", backend=backend, kdtree_workers=1, torch_threads=1,
            chunk_size=None, state_candidates=32, cache_dir=None, policy_noise=0.2, noise_clip=0.5,
            loss_function="l2", gamma=0.99, deactivate_vmap=True,
        )
        stepper = make_stepper(loss, actor_lr=3e-4, critic_lr=3e-4, policy_freq=2, tau=0.005)
        torch.manual_seed(1)
        for _ in range(40):
            stepper.step(Trainer(), buffer.sample(64))
        return loss.state_dict()

    reference = train("kdtree")
    for backend in ("torch", "adaptive"):
        other = train(backend)
        assert all(
            torch.equal(reference[key], other[key]) for key in reference if isinstance(reference[key], torch.Tensor)
        ), backend


def test_rows_with_identical_keys_are_indexed_once():
    from prdc_torchrl.envs.lineworld import make_lineworld_dataset

    data = make_lineworld_dataset("easy")
    transform = NearestNeighborTransform(beta=2.0, backend="kdtree").build(data)
    distinct = torch.unique(torch.cat([data["observation"], data["action"]], -1), dim=0).shape[0]
    assert transform._index.distinct == distinct < data.shape[0] // 10


@pytest.mark.parametrize("k_mode", ["kth", "mean"])
def test_duplicated_rows_count_as_neighbours_one_by_one(k_mode):
    # The official query(k=[k]) counts rows: three copies of the nearest key fill the
    # first three places, so the 3rd neighbour is still that key (the lowest rows first).
    obs = torch.tensor([[0.0], [5.0], [0.0], [0.0], [0.1]])
    act = torch.tensor([[0.0], [0.0], [0.0], [0.0], [0.0]])
    transform = NearestNeighborTransform(beta=1.0, backend="kdtree", k=3, k_mode=k_mode).build(as_td(obs, act))
    out = transform.query(torch.zeros(1, 1), torch.zeros(1, 1))
    assert out["index"].tolist() == ([3] if k_mode == "kth" else [0])
    k4 = NearestNeighborTransform(beta=1.0, backend="torch", k=4).build(as_td(obs, act))
    assert k4.query(torch.zeros(1, 1), torch.zeros(1, 1))["index"].tolist() == [4]


# ------------------------------------------------ lists built beside the training
def held_build(monkeypatch):
    """Holds every state-candidate build until the returned event is set."""
    import threading

    from prdc_torchrl.transforms._search.state_candidates import StateCandidates

    release, real = threading.Event(), StateCandidates._build

    def held(self, *args):
        release.wait(10)
        return real(self, *args)

    monkeypatch.setattr(StateCandidates, "_build", held)
    return release


def test_a_first_query_does_not_wait_for_the_state_candidate_lists(monkeypatch):
    # A first halfcheetah run waited 35 minutes for its lists before its first step.
    obs, act = trajectory_data(2000, 4, 2, seed=3)
    plain = NearestNeighborTransform(2.0, state_candidates=0).build(as_td(obs, act))
    release = held_build(monkeypatch)
    shortcut = NearestNeighborTransform(2.0, state_candidates=16).build(as_td(obs, act))
    rows = torch.arange(0, 2000, 7)
    q_act = (act[rows] + 0.05).clamp(-1, 1)
    before = shortcut.query(obs[rows], q_act, rows)  # answered while the lists are held
    assert not (shortcut._index.candidates.radius > 0).any()
    release.set()
    after = shortcut.wait().query(obs[rows], q_act, rows)
    expected = plain.query(obs[rows], q_act)
    for got in (before, after):
        assert torch.equal(got["index"], expected["index"])
        assert torch.equal(got["distance"], expected["distance"])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread priority is Linux's")
def test_the_list_build_runs_at_the_lowest_priority_so_it_does_not_slow_the_steps(monkeypatch):
    # At the training's priority, the build thread took CPU from the first steps on a
    # busy machine; at the lowest, it takes only what the training leaves.
    from prdc_torchrl.transforms._search.state_candidates import StateCandidates

    seen, real = [], StateCandidates._build

    def recording(self, *args):
        seen.append(os.getpriority(os.PRIO_PROCESS, threading.get_native_id()))
        return real(self, *args)

    monkeypatch.setattr(StateCandidates, "_build", recording)
    ours = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    obs, act = trajectory_data(300, 3, 1, seed=5)
    NearestNeighborTransform(2.0, state_candidates=8).build(as_td(obs, act)).wait()
    assert seen == [19]
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == ours  # the caller's is kept


EXIT_WHILE_BUILDING = """
import sys, threading, time
import torch
from prdc_torchrl import NearestNeighborTransform
from prdc_torchrl.transforms._search.state_candidates import StateCandidates, _Stopped

started = threading.Event()

def endless(self, *args):
    started.set()
    while not self._stopped:
        time.sleep(0.01)
    open(sys.argv[1], "w").write("stopped")
    raise _Stopped

StateCandidates._build = endless
g = torch.Generator().manual_seed(0)
obs, act = torch.randn(300, 3, generator=g), torch.rand(300, 1, generator=g)
from tensordict import TensorDict
NearestNeighborTransform(2.0, state_candidates=8).build(
    TensorDict({"observation": obs, "action": act}, batch_size=[300])
)
started.wait(30)
"""


def test_a_process_that_ends_while_the_lists_build_stops_the_build_first(tmp_path):
    # A run that ended while its lists were building exited 134 ("terminate called
    # without an active exception") after its summary: the daemon thread was still in
    # scipy or torch when the interpreter finalised.
    marker = tmp_path / "stopped"
    done = subprocess.run(
        [sys.executable, "-c", EXIT_WHILE_BUILDING, str(marker)], capture_output=True, text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert marker.read_text() == "stopped"


def test_rows_without_a_list_yet_bound_the_engine_by_their_own_key(monkeypatch):
    obs, act = trajectory_data(500, 3, 1, seed=4)
    release = held_build(monkeypatch)
    shortcut = NearestNeighborTransform(2.0, state_candidates=8, backend="kdtree").build(as_td(obs, act))
    bounds, search = [], shortcut._index.engine.search

    def recording(queries, k, bound=None, **kwargs):
        bounds.append(bound)
        return search(queries, k, bound, **kwargs)

    shortcut._index.engine.search = recording
    rows = torch.arange(10)
    got = shortcut.query(obs[rows], act[rows] + 0.01, rows)
    release.set()
    own = (shortcut.make_keys(obs[rows], act[rows] + 0.01) - shortcut.make_keys(obs[rows], act[rows])).norm(dim=-1)
    assert bounds[0] is not None and (bounds[0] <= own + 1e-12).all()
    assert (got["distance"].squeeze(-1) <= bounds[0] + 1e-12).all()


def test_a_rebuilt_index_stops_the_build_of_the_one_it_replaces(monkeypatch):
    obs, act = trajectory_data(500, 3, 1, seed=4)
    release = held_build(monkeypatch)
    data = as_td(obs, act)
    transform = NearestNeighborTransform(2.0, state_candidates=8).build(data)
    old = transform._index.candidates
    transform.build(data)
    release.set()
    transform.wait()
    old._thread.join(10)
    assert not old._thread.is_alive() and old.error is None
    assert (transform._index.candidates.radius > 0).all()
