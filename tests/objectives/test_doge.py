"""Known-answer tests of DOGELoss: hand-set linear networks whose losses are computed on paper."""

import math

import pytest
import torch
from helpers import Critic, make_actor, make_mlp_actor
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.objectives import SoftUpdate, TD3Loss, ValueEstimators

from prdc_torchrl.modules.doge import make_distance_network
from prdc_torchrl.objectives.doge import DOGELoss

KEYS = dict(
    observation="observation", action="action", state_action_value="state_action_value",
    reward="reward", done="done", terminated="terminated", distance="distance",
)
RENAMED = dict(
    observation="obs", action="act", state_action_value="q",
    reward="rew", done="end", terminated="term", distance="g",
)

# One-dimensional states and actions.
STATES = [-1.0, 0.0, 1.0, 2.0]
ACTIONS = [0.2, 0.5, -0.3, 0.0]
PI_WEIGHT, PI_BIAS = 0.5, 0.1  # pi(s) = 0.5 s + 0.1
Q1 = ([1.0, 2.0], 0.5)  # Q1(s, a) = s + 2 a + 0.5
Q2 = ([-3.0, 4.0], 1.0)  # never used by the actor loss
G = ([0.5, 1.5], 0.2)  # g(s, a) = 0.5 s + 1.5 a + 0.2


class Linear2(nn.Module):
    """f(s, a) = w . (s, a) + b, set by hand."""

    def __init__(self, weight, bias) -> None:
        super().__init__()
        self.linear = nn.Linear(len(weight), 1)
        with torch.no_grad():
            self.linear.weight.copy_(torch.tensor([weight]))
            self.linear.bias.fill_(bias)

    def forward(self, observation, action):
        return self.linear(torch.cat([observation, action], -1))


def hand_module(weight, bias, out_key) -> TensorDictModule:
    return TensorDictModule(Linear2(weight, bias), ["observation", "action"], [out_key])


def reaches(grad) -> bool:
    return grad is not None and bool(grad.abs().sum() > 0)


def make_data(keys=KEYS, batch=None, act_dim=1) -> TensorDict:
    if batch is None:
        observation = torch.tensor(STATES).unsqueeze(-1)
        action = torch.tensor(ACTIONS).unsqueeze(-1)
    else:
        gen = torch.Generator().manual_seed(123)
        observation = torch.randn(batch, 1, generator=gen)
        action = torch.rand(batch, act_dim, generator=gen) * 2 - 1
    n = observation.shape[0]
    return TensorDict(
        {
            keys["observation"]: observation,
            keys["action"]: action,
            "next": TensorDict(
                {
                    keys["observation"]: observation + 0.5,
                    keys["reward"]: torch.linspace(-1.0, 1.0, n).unsqueeze(-1),
                    keys["done"]: (torch.arange(n) % 3 == 0).unsqueeze(-1),
                    keys["terminated"]: (torch.arange(n) % 3 == 0).unsqueeze(-1),
                },
                batch_size=[n],
            ),
        },
        batch_size=[n],
    )


def hand_doge(pi_bias=PI_BIAS, **kwargs) -> DOGELoss:
    loss = DOGELoss(
        make_actor(1, 1, weight=PI_WEIGHT, bias=pi_bias),
        [hand_module(*q, "state_action_value") for q in (Q1, Q2)],
        hand_module(*G, "distance"),
        bounds=(-1.0, 1.0),
        **kwargs,
    )
    SoftUpdate(loss, tau=0.005)
    return loss


def random_doge(keys=KEYS, seed=0, estimator_first=False) -> DOGELoss:
    torch.manual_seed(seed)
    obs, act = keys["observation"], keys["action"]
    loss = DOGELoss(
        make_mlp_actor(1, 2, obs_key=obs, act_key=act),
        TensorDictModule(Critic(1, 2), [obs, act], [keys["state_action_value"]]),
        make_distance_network(
            1, 2, normalizer=None, hidden=(8,), observation_key=obs, action_key=act,
            distance_key=keys["distance"],
        ),
        num_negatives=3,
        bounds=(-1.0, 1.0),
    )
    SoftUpdate(loss, tau=0.005)
    if estimator_first:  # the keys must then be forwarded to the existing estimator
        loss.make_value_estimator(ValueEstimators.TD0)
    if keys is not KEYS:  # the networks read the observation through their own in_keys
        loss.set_keys(**{k: v for k, v in keys.items() if k != "observation"})
    return loss


def constraint_on_paper(pi_bias) -> float:
    """mean_s [g(s, pi(s)) - g(s, a)] = 1.5 mean_s (pi(s) - a)."""
    return 1.5 * sum(PI_WEIGHT * s + pi_bias - a for s, a in zip(STATES, ACTIONS)) / 4


def test_distance_targets_are_euclidean_distances_to_the_batch_action():
    # Two states with 2-D dataset actions and two hand-built negatives each.
    data = TensorDict(
        observation=torch.tensor([[0.0], [1.0]]),
        action=torch.tensor([[0.0, 0.0], [1.0, -1.0]]),
        batch_size=[2],
    )
    negatives = torch.tensor(
        [[[0.3, 0.4], [1.0, -1.0]], [[-1.2, 0.5], [-0.2, -1.5]]]
    )  # [N=2, batch=2, 2]
    # targets: |(0.3, 0.4)| = 0.5, |(-1.2, 0.5)| = 1.3; 0 and |(-1.2, -0.5)| = 1.3
    targets = [[0.5, 0.0], [1.3, 1.3]]
    g_weight, g_bias = [0.5, 1.0, -2.0], 0.1
    loss = DOGELoss(
        make_actor(1, 2),
        TensorDictModule(Critic(1, 2), ["observation", "action"], ["state_action_value"]),
        hand_module(g_weight, g_bias, "distance"),
        bounds=(-1.0, 1.0),
    )
    value, meta = loss.distance_loss(data, negative_action=negatives)
    errors = []
    for j in range(2):
        for i in range(2):
            s, (a1, a2) = data["observation"][i, 0].item(), negatives[j, i].tolist()
            g = g_weight[0] * s + g_weight[1] * a1 + g_weight[2] * a2 + g_bias
            errors.append((g - targets[j][i]) ** 2)
    torch.testing.assert_close(value, torch.tensor(sum(errors) / 4))
    torch.testing.assert_close(meta["distance_target"], torch.tensor((0.5 + 0.0 + 1.3 + 1.3) / 4))


@pytest.mark.parametrize("bounds", [(-1.0, 1.0), (0.0, 2.0)])
def test_negatives_are_uniform_on_the_action_box_enlarged_one_and_a_half_times(bounds):
    loss = hand_doge(num_negatives=4000)
    loss.min_action.fill_(bounds[0])
    loss.max_action.fill_(bounds[1])
    torch.manual_seed(0)
    negatives = loss.sample_negative_actions(torch.zeros(5, 1))
    assert negatives.shape == (4000, 5, 1)
    center, half = (bounds[0] + bounds[1]) / 2, (bounds[1] - bounds[0]) / 2
    unit = (negatives - center) / (1.5 * half)  # uniform on [-1, 1] if the box is right
    assert unit.min() >= -1.0 and unit.max() <= 1.0
    assert unit.min() < -0.99 and unit.max() > 0.99
    torch.testing.assert_close(unit.mean(), torch.tensor(0.0), atol=0.02, rtol=0)


def test_actor_loss_equals_the_hand_computed_value():
    alpha, lmbda, threshold = 2.5, 4.0, 0.1
    loss, meta = hand_doge(
        alpha=alpha, lmbda_init=lmbda, constraint_threshold=threshold
    ).actor_loss(make_data())
    pis = [PI_WEIGHT * s + PI_BIAS for s in STATES]
    q = [s + 2 * pi + 0.5 for s, pi in zip(STATES, pis)]
    q_mean, q_abs = sum(q) / 4, sum(abs(x) for x in q) / 4
    constraint = constraint_on_paper(PI_BIAS)
    expected = -alpha / q_abs * q_mean + lmbda * (constraint - threshold)
    torch.testing.assert_close(loss, torch.tensor(expected))
    torch.testing.assert_close(meta["constraint"].mean(), torch.tensor(constraint))
    torch.testing.assert_close(meta["q_weight"], torch.tensor(alpha / q_abs))
    g_data = sum(0.5 * s + 1.5 * a + 0.2 for s, a in zip(STATES, ACTIONS)) / 4
    torch.testing.assert_close(meta["distance_data"], torch.tensor(g_data))


def test_q_weight_is_detached():
    loss = hand_doge(alpha=2.5, lmbda_init=1.0)
    loss.distance_network_params.zero_()  # g = 0: only the Q term drives the actor
    weight, bias = [p for p in loss.actor_network_params.values(True, True) if p.requires_grad]
    grad_bias = torch.autograd.grad(loss.actor_loss(make_data())[0], bias)[0]
    pis = [PI_WEIGHT * s + PI_BIAS for s in STATES]
    q_abs = sum(abs(s + 2 * pi + 0.5) for s, pi in zip(STATES, pis)) / 4
    torch.testing.assert_close(grad_bias, torch.tensor([-2.5 * 2.0 / q_abs]))


@pytest.mark.parametrize(
    "pi_bias,violated", [(PI_BIAS, True), (-0.5, False)], ids=["violated", "satisfied"]
)
def test_multiplier_step_is_the_official_dual_update(pi_bias, violated):
    lmbda, lr, threshold = 5.0, 3e-4, 0.05
    loss = hand_doge(pi_bias=pi_bias, lmbda_init=lmbda, constraint_threshold=threshold)
    constraint = constraint_on_paper(pi_bias)
    assert (constraint > threshold) == violated
    dual = torch.optim.SGD([loss.lmbda], lr=lr)
    value, meta = loss.lmbda_loss(make_data())
    value.backward()
    dual.step()
    torch.testing.assert_close(meta["constraint"], torch.tensor(constraint))
    expected = lmbda + lr * lmbda * (constraint - threshold)
    torch.testing.assert_close(loss.lmbda.detach(), torch.tensor(expected))
    assert (loss.lmbda.item() > lmbda) == violated


def test_multiplier_is_clipped_to_its_bounds_before_use():
    loss = hand_doge(lmbda_init=1.0, lmbda_bounds=(1.0, 100.0))
    with torch.no_grad():
        loss.lmbda.fill_(0.2)  # below the bound, as a dual step could leave it
    loss.actor_loss(make_data())
    assert loss.lmbda.item() == 1.0
    with torch.no_grad():
        loss.lmbda.fill_(250.0)
    _, meta = loss.lmbda_loss(make_data())
    assert loss.lmbda.item() == 100.0 and meta["lmbda"].item() == 100.0


def test_critic_loss_matches_td3loss_bit_for_bit():
    doge = hand_doge()  # DOGE's defaults must be the official TD3 critic: l2, 0.2, 0.5
    td3 = TD3Loss(
        make_actor(1, 1, weight=PI_WEIGHT, bias=PI_BIAS),
        [hand_module(*q, "state_action_value") for q in (Q1, Q2)],
        bounds=(-1.0, 1.0), loss_function="l2", policy_noise=0.2, noise_clip=0.5,
    )
    SoftUpdate(td3, tau=0.005)
    results = []
    for loss in (doge, td3):
        loss.make_value_estimator(ValueEstimators.TD0, gamma=0.9)
        torch.manual_seed(3)
        critic_loss = td3.value_loss if loss is td3 else loss.qvalue_loss  # TorchRL's name, ours
        results.append(critic_loss(make_data()))
    (doge_loss, doge_meta), (td3_loss, td3_meta) = results
    assert torch.equal(doge_loss, td3_loss)
    for key in ("pred_value", "target_value", "next_state_value", "td_error"):
        assert torch.equal(doge_meta[key], td3_meta[key]), key


def test_each_loss_reaches_only_its_own_parameters():
    loss = random_doge()
    data = make_data(batch=6, act_dim=2)
    groups = {
        name: [
            p for p in getattr(loss, f"{name}_network_params").values(True, True)
            if p.requires_grad
        ]
        for name in ("actor", "qvalue", "distance")
    }
    groups["lmbda"] = [loss.lmbda]
    out = loss(data)
    losses = {
        "qvalue": [loss.qvalue_loss(data)[0], out["loss_qvalue"]],
        "distance": [loss.distance_loss(data)[0], out["loss_distance"]],
        "actor": [loss.actor_loss(data)[0], out["loss_actor"]],
        "lmbda": [loss.lmbda_loss(data)[0], out["loss_lmbda"]],
    }
    flat = [p for params in groups.values() for p in params]
    for owner, values in losses.items():
        for value in values:
            grads = iter(torch.autograd.grad(value, flat, retain_graph=True, allow_unused=True))
            for name, params in groups.items():
                reached = [reaches(next(grads)) for _ in params]
                assert any(reached) if name == owner else not any(reached), (owner, name)
    for key in ("lmbda", "constraint", "distance_actor", "distance_data", "q_actor", "q_weight"):
        assert not out[key].requires_grad, key


def test_forward_multiplier_loss_equals_lmbda_loss():
    loss = hand_doge(lmbda_init=3.0, constraint_threshold=0.05)
    torch.testing.assert_close(loss(make_data())["loss_lmbda"], loss.lmbda_loss(make_data())[0])


def test_input_batch_is_left_unchanged():
    loss = random_doge()
    data = make_data(batch=6, act_dim=2)
    before = data.clone()
    loss(data)
    loss.lmbda_loss(data)
    assert set(data.keys(True, True)) == set(before.keys(True, True))
    assert (data == before).all()


@pytest.mark.parametrize("estimator_first", [True, False])
def test_set_keys_renames_every_entry_end_to_end(estimator_first):
    reference = random_doge()
    renamed = random_doge(RENAMED, estimator_first=estimator_first)
    outs = []
    for loss, keys in ((reference, KEYS), (renamed, RENAMED)):
        torch.manual_seed(7)
        out = loss(make_data(keys, batch=6, act_dim=2))
        out["lmbda_loss"] = loss.lmbda_loss(make_data(keys, batch=6, act_dim=2))[0]
        outs.append(out.to_dict())
    torch.testing.assert_close(outs[1], outs[0])
    assert ("next", "rew") in renamed.in_keys and "act" in renamed.in_keys


def test_state_dict_round_trip_restores_networks_targets_and_multiplier():
    source, copy = random_doge(seed=0), random_doge(seed=1)
    with torch.no_grad():
        source.lmbda.fill_(math.pi)
        for target in source.target_qvalue_network_params.values(True, True):
            target.add_(0.5)  # targets that differ from the online networks
    state = source.state_dict()
    assert "lmbda" in state and any(key.startswith("distance_network_params") for key in state)
    copy.load_state_dict(state)
    for key, value in copy.state_dict().items():
        assert torch.equal(value, state[key]), key
    data = make_data(batch=6, act_dim=2)
    outs = []
    for loss in (source, copy):
        torch.manual_seed(5)
        outs.append(loss(data).to_dict())
    torch.testing.assert_close(outs[1], outs[0])


def test_in_keys_list_what_the_distance_network_reads():
    distance = make_distance_network(1, 1, normalizer=None, hidden=(4,), observation_key="raw_obs")
    loss = DOGELoss(
        make_actor(1, 1), hand_module(*Q1, "state_action_value"), distance, bounds=(-1.0, 1.0)
    )
    assert "raw_obs" in loss.in_keys and "observation" in loss.in_keys
