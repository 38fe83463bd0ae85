"""PRDCLoss: known answers, equivalence with TD3BCLoss, gradient isolation, keys, state."""

import pytest
import torch
from helpers import count_backend_queries, make_actor, make_critic, make_mlp_actor, transitions
from torchrl.objectives import SoftUpdate, TD3BCLoss

from prdc_torchrl import NearestNeighborTransform, PRDCLoss, dataset_normalizer

# States 0..3 with actions -1, -0.5, 0.5, 1 (1-d each).
HAND_OBS = torch.tensor([[0.0], [1.0], [2.0], [3.0]])
HAND_ACT = torch.tensor([[-1.0], [-0.5], [0.5], [1.0]])


def prdc(actor, critic, neighbors, **kwargs):
    loss = PRDCLoss(actor, critic, neighbors=neighbors, bounds=(-1.0, 1.0), **kwargs)
    SoftUpdate(loss, tau=0.005)
    return loss


def test_dc_loss_equals_hand_computed_mse_to_true_nearest_action():
    data = transitions(HAND_OBS, HAND_ACT)
    neighbors = NearestNeighborTransform(beta=1.0).build(data)
    loss = prdc(make_actor(1, 1, bias=0.4), make_critic(1, 1), neighbors)
    batch = data[torch.tensor([0, 3])]
    _, meta = loss.actor_loss(batch)
    # (0, 0.4): |(1,-0.5)| = sqrt(1 + 0.81) beats |(0,-1)| = 1.4 -> -0.5.
    # (3, 0.4): |(3, 1)| = 0.6 -> 1.0.
    expected = ((0.4 + 0.5) ** 2 + (0.4 - 1.0) ** 2) / 2
    torch.testing.assert_close(meta["dc_loss"], torch.tensor(expected))
    expected_distance = (torch.tensor(1.81).sqrt() + 0.6) / 2
    torch.testing.assert_close(meta["nn_distance"], expected_distance)


def test_dc_loss_is_zero_when_policy_pair_is_a_dataset_point():
    obs = torch.linspace(-2, 2, 9).unsqueeze(-1)
    act = 0.5 * obs - 0.25  # exactly what the actor below outputs
    data = transitions(obs, act)
    neighbors = NearestNeighborTransform(beta=2.0, normalizer=dataset_normalizer(obs)).build(data)
    loss = prdc(make_actor(1, 1, weight=0.5, bias=-0.25), make_critic(1, 1), neighbors)
    _, meta = loss.actor_loss(data)
    assert meta["dc_loss"] == 0
    assert meta["nn_distance"] == 0


def test_small_beta_borrows_action_from_another_state():
    data = transitions(HAND_OBS, HAND_ACT)
    actor = make_actor(1, 1, bias=0.45)  # closest dataset action: 0.5, at state 2
    batch = data[:1]  # state 0, whose own action is -1
    small = NearestNeighborTransform(beta=0.01).build(data)
    large = NearestNeighborTransform(beta=100.0).build(data)
    assert small.query(batch["observation"], torch.tensor([[0.45]]))["index"].tolist() == [2]
    assert large.query(batch["observation"], torch.tensor([[0.45]]))["index"].tolist() == [0]
    _, meta = prdc(actor, make_critic(1, 1), small).actor_loss(batch)
    torch.testing.assert_close(meta["dc_loss"], torch.tensor(0.05**2))


def paired_losses(obs_dim=3, act_dim=2, beta=1e6, n=64):
    torch.manual_seed(0)
    obs = torch.randn(n, obs_dim)  # unique states
    act = torch.rand(n, act_dim) * 2 - 1
    data = transitions(obs, act)
    actor, critic = make_mlp_actor(obs_dim, act_dim), make_critic(obs_dim, act_dim)
    neighbors = NearestNeighborTransform(beta=beta, normalizer=dataset_normalizer(obs)).build(data)
    prdc_loss = prdc(actor, critic, neighbors)
    td3bc = TD3BCLoss(actor, critic, bounds=(-1.0, 1.0), loss_function="l2")
    SoftUpdate(td3bc, tau=0.005)
    td3bc.load_state_dict(prdc_loss.state_dict(), strict=False)
    return prdc_loss, td3bc, data


def test_huge_beta_gives_exactly_td3bc_actor_loss():
    prdc_loss, td3bc, data = paired_losses()
    batch = data[torch.randperm(64)[:32]]
    ours, meta = prdc_loss.actor_loss(batch)
    theirs, their_meta = td3bc.actor_loss(batch)
    assert torch.equal(ours, theirs)
    assert torch.equal(meta["dc_loss"], their_meta["bc_loss"])


def test_a_bare_loss_has_the_papers_mse_critic_not_torchrls_huber():
    # TD3BCLoss defaults to smooth_l1; a bare PRDCLoss inherited it.
    obs, act = torch.randn(64, 3), torch.rand(64, 2) * 2 - 1
    data = transitions(obs, act)
    data["next", "reward"] *= 10  # TD errors beyond 1, where Huber and MSE differ
    actor, critic = make_mlp_actor(3, 2), make_critic(3, 2)
    bare = PRDCLoss(actor, critic, neighbors=NearestNeighborTransform(beta=1.0).build(data), bounds=(-1.0, 1.0))
    losses = {}
    for name in ("l2", "smooth_l1"):
        td3bc = TD3BCLoss(actor, critic, bounds=(-1.0, 1.0), loss_function=name)
        td3bc.load_state_dict(bare.state_dict(), strict=False)
        torch.manual_seed(1)
        losses[name], _ = td3bc.qvalue_loss(data)
    torch.manual_seed(1)
    ours, _ = bare.qvalue_loss(data)
    assert torch.equal(ours, losses["l2"]) and not torch.equal(ours, losses["smooth_l1"])


def test_the_search_reads_the_state_the_actor_reads():
    # PRDCLoss read its own "observation" key; an actor reading "obs" broke it.
    data = transitions(HAND_OBS, HAND_ACT, obs_key="obs")
    neighbors = NearestNeighborTransform(beta=1.0, observation_key="obs").build(data)
    loss = prdc(make_actor(1, 1, bias=0.4, obs_key="obs"), make_critic(1, 1, obs_key="obs"), neighbors)
    assert loss.tensor_keys.observation == "obs" and "obs" in loss.in_keys and "index" in loss.in_keys
    _, meta = loss.actor_loss(data[torch.tensor([0, 3])])
    torch.testing.assert_close(meta["dc_loss"], torch.tensor(((0.4 + 0.5) ** 2 + (0.4 - 1.0) ** 2) / 2))


def test_a_missing_state_entry_is_named():
    # It surfaced as "'NoneType' object has no attribute 'shape'" inside the search.
    data = transitions(HAND_OBS, HAND_ACT)
    loss = prdc(make_actor(1, 1), make_critic(1, 1), NearestNeighborTransform(beta=1.0).build(data))
    loss.set_keys(observation="state")
    with pytest.raises(KeyError, match=r"no .state. entry.*set_keys\(observation="):
        loss.actor_loss(data)


def test_actor_loss_gives_no_critic_or_target_gradients():
    prdc_loss, _, data = paired_losses(beta=1.0)
    loss, _ = prdc_loss.actor_loss(data)
    loss.backward()
    assert all(p.grad is None for p in prdc_loss.qvalue_network_params.values(True, True))
    assert all(p.grad is None for p in prdc_loss.target_actor_network_params.values(True, True))
    assert all(p.grad is None for p in prdc_loss.target_qvalue_network_params.values(True, True))
    assert any(p.grad is not None and p.grad.abs().sum() > 0
               for p in prdc_loss.actor_network_params.values(True, True))


def test_qvalue_loss_gives_no_actor_or_target_gradients():
    prdc_loss, _, data = paired_losses(beta=1.0)
    loss, _ = prdc_loss.qvalue_loss(data)
    loss.backward()
    assert all(p.grad is None for p in prdc_loss.actor_network_params.values(True, True))
    assert all(p.grad is None for p in prdc_loss.target_actor_network_params.values(True, True))
    assert all(p.grad is None for p in prdc_loss.target_qvalue_network_params.values(True, True))


def test_losses_leave_the_input_batch_unchanged():
    prdc_loss, _, data = paired_losses(beta=1.0)
    before = data.clone()
    prdc_loss.actor_loss(data)
    prdc_loss.qvalue_loss(data)
    assert (data == before).all()
    assert set(data.keys(True)) == set(before.keys(True))


def test_diagnostics_are_detached_scalars():
    prdc_loss, _, data = paired_losses(beta=1.0)
    out = prdc_loss(data)
    for key in ("dc_loss", "lmbd", "nn_distance", "q_actor"):
        assert out[key].shape == () and not out[key].requires_grad, key
    assert out["loss_actor"].requires_grad and out["loss_qvalue"].requires_grad


def test_lambda_is_alpha_over_mean_abs_q():
    prdc_loss, _, data = paired_losses(beta=1.0)
    _, meta = prdc_loss.actor_loss(data)
    with prdc_loss.actor_network_params.to_module(prdc_loss.actor_network):
        pi = prdc_loss.actor_network(data.select("observation").clone())["action"]
    with prdc_loss.qvalue_network_params[0].to_module(prdc_loss.qvalue_network):
        q1 = prdc_loss.qvalue_network(data.select("observation").set("action", pi))["state_action_value"]
    torch.testing.assert_close(meta["lmbd"], 2.5 / q1.abs().mean())


def test_actor_runs_once_per_actor_step_and_the_search_sees_its_action():
    # The search used to run the actor a second time, without gradient, for pi(s).
    data = transitions(HAND_OBS, HAND_ACT)
    neighbors = NearestNeighborTransform(beta=1.0).build(data)
    actor = make_actor(1, 1, bias=0.4)
    loss = prdc(actor, make_critic(1, 1), neighbors)
    calls, queried = [], []
    loss.actor_network.module.register_forward_hook(lambda *args: calls.append(1))
    query = neighbors.query
    neighbors.query = lambda obs, action, index=None: queried.append(action) or query(obs, action, index)
    loss.actor_loss(data)
    assert len(calls) == 1
    assert torch.equal(queried[0], torch.full((4, 1), 0.4)) and not queried[0].requires_grad


def test_set_keys_renames_work_end_to_end():
    data = transitions(HAND_OBS, HAND_ACT)
    renamed = transitions(HAND_OBS, HAND_ACT, obs_key="obs", act_key="act")
    plain = prdc(make_actor(1, 1, bias=0.4), make_critic(1, 1),
                 NearestNeighborTransform(beta=1.0).build(data))
    neighbors = NearestNeighborTransform(beta=1.0, observation_key="obs", action_key="act")
    neighbors.set_keys(action="a_hat", distance="d_hat").build(renamed)
    other = prdc(make_actor(1, 1, bias=0.4, obs_key="obs", act_key="act"),
                 make_critic(1, 1, obs_key="obs", act_key="act"), neighbors)
    other.set_keys(action="act", observation="obs")
    other.load_state_dict(plain.state_dict())
    _, meta_plain = plain.actor_loss(data)
    _, meta_other = other.actor_loss(renamed)
    assert torch.equal(meta_plain["dc_loss"], meta_other["dc_loss"])
    assert torch.equal(meta_plain["nn_distance"], meta_other["nn_distance"])
    torch.manual_seed(0)
    q_plain, _ = plain.qvalue_loss(data)
    torch.manual_seed(0)
    q_other, _ = other.qvalue_loss(renamed)
    assert torch.equal(q_plain, q_other)


def test_state_dict_round_trips_index_parameters_with_the_loss():
    obs = torch.randn(32, 3)
    data = transitions(obs, torch.rand(32, 2) * 2 - 1)
    source = prdc(make_mlp_actor(3, 2), make_critic(3, 2), NearestNeighborTransform(
        beta=7.5, normalizer=dataset_normalizer(obs), k=2, k_mode="mean", backend="torch").build(data))
    target = prdc(make_mlp_actor(3, 2), make_critic(3, 2), NearestNeighborTransform(
        beta=1.0, normalizer=dataset_normalizer(torch.zeros(2, 3))).build(data))
    target.load_state_dict(source.state_dict())
    t = target.neighbors
    assert (t.beta, t.k, t.k_mode, t.backend) == (7.5, 2, "mean", "torch")
    assert torch.equal(t.normalizer.loc, source.neighbors.normalizer.loc)
    for a, b in zip(source.target_qvalue_network_params.values(True, True),
                    target.target_qvalue_network_params.values(True, True)):
        assert torch.equal(a, b)
    torch.manual_seed(3)
    out_source = source(data)
    torch.manual_seed(3)
    out_target = target(data)
    assert torch.equal(out_source["loss_actor"], out_target["loss_actor"])


def test_actor_loss_hands_the_batch_index_to_the_search_and_keeps_its_value():
    g = torch.Generator().manual_seed(0)
    obs = torch.cumsum(0.05 * torch.randn(400, 2, generator=g), 0)
    act = torch.tanh(obs[:, :1])
    data = transitions(obs, act)
    norm = dataset_normalizer(obs)
    plain = NearestNeighborTransform(beta=2.0, normalizer=norm, state_candidates=0).build(data)
    shortcut = NearestNeighborTransform(beta=2.0, normalizer=norm, state_candidates=16).build(data)
    searched = count_backend_queries(shortcut)
    actor, critic = make_mlp_actor(2, 1), make_critic(2, 1)
    batch = data[::4].clone()
    batch.set("index", torch.arange(0, 400, 4))
    torch.manual_seed(2)  # the expanded twin critics are drawn at construction
    expected, _ = prdc(actor, critic, plain).actor_loss(batch)
    torch.manual_seed(2)
    got, _ = prdc(actor, critic, shortcut).actor_loss(batch)
    assert torch.equal(got, expected)
    assert sum(searched) < batch.shape[0]


def test_actor_loss_evaluates_only_the_first_critic():
    obs, act = torch.randn(16, 2), torch.rand(16, 1) * 2 - 1
    data = transitions(obs, act)
    neighbors = NearestNeighborTransform(beta=2.0).build(data)
    # With the ensemble looped (not vmapped), each critic evaluation is one forward call.
    prdc_loss = prdc(make_mlp_actor(2, 1), make_critic(2, 1), neighbors, deactivate_vmap=True)
    calls = []
    prdc_loss.qvalue_network.module.register_forward_hook(lambda *args: calls.append(1))
    prdc_loss.actor_loss(data[:8])
    assert len(calls) == 1
