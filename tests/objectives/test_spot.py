"""Known-answer tests of SPOTLoss: hand-set linear networks whose losses are computed on paper."""

import math

import pytest
import torch
from helpers import Critic, make_actor, make_mlp_actor
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.objectives import SoftUpdate, TD3Loss, ValueEstimators

from prdc_torchrl.modules.vae import ConditionalVAE
from prdc_torchrl.objectives.spot import SPOTLoss

KEYS = dict(
    observation="observation", action="action", state_action_value="state_action_value",
    reward="reward", done="done", terminated="terminated",
)
RENAMED = dict(
    observation="obs", action="act", state_action_value="q",
    reward="rew", done="end", terminated="term",
)

# One-dimensional states, two-dimensional actions.
STATES = [-1.0, 0.0, 1.0, 2.0]
ACTIONS = [[0.2, -0.4], [0.5, 0.1], [-0.3, 0.9], [0.0, 0.0]]
PI_WEIGHT, PI_BIAS = 0.5, 0.1  # pi(s) = (0.5 s + 0.1, 0.5 s + 0.1)
Q1 = ([1.0, 2.0, -1.0], 0.5)  # Q1(s, a) = s + 2 a_1 - a_2 + 0.5
Q2 = ([-3.0, 0.0, 4.0], 1.0)  # never used by the actor loss
LATENT_MEAN, LATENT_LOG_STD = [0.3, -0.2], [-0.5, 0.4]
DECODER = ([[0.7, 0.0, 0.0], [-0.2, 0.0, 0.0]], [0.1, -0.3])  # ignores the latent


def linear(weight, bias) -> nn.Linear:
    weight = torch.tensor(weight)
    layer = nn.Linear(weight.shape[1], weight.shape[0])
    with torch.no_grad():
        layer.weight.copy_(weight)
        layer.bias.copy_(torch.tensor(bias))
    return layer


class LinearCritic(nn.Module):
    def __init__(self, weight, bias) -> None:
        super().__init__()
        self.linear = linear([weight], [bias])

    def forward(self, observation, action):
        return self.linear(torch.cat([observation, action], -1))


def hand_critics(keys=KEYS) -> list[TensorDictModule]:
    return [
        TensorDictModule(
            LinearCritic(*q), [keys["observation"], keys["action"]], [keys["state_action_value"]]
        )
        for q in (Q1, Q2)
    ]


def hand_vae() -> ConditionalVAE:
    """Encoder: a constant latent mean and log std; decoder: u(s) = tanh(0.7 s + 0.1, -0.2 s - 0.3)
    whatever the latent."""
    vae = ConditionalVAE(1, 2, latent_dim=2, num_cells=())
    with torch.no_grad():
        vae.encoder[0].weight.zero_()
        vae.encoder[0].bias.copy_(torch.tensor(LATENT_MEAN + LATENT_LOG_STD))
        vae.decoder[0].weight.copy_(torch.tensor(DECODER[0]))
        vae.decoder[0].bias.copy_(torch.tensor(DECODER[1]))
    return vae


def reaches(grad) -> bool:
    return grad is not None and bool(grad.abs().sum() > 0)


def make_data(keys=KEYS, batch=None) -> TensorDict:
    if batch is None:
        observation, action = torch.tensor(STATES).unsqueeze(-1), torch.tensor(ACTIONS)
    else:
        gen = torch.Generator().manual_seed(123)
        observation = torch.randn(batch, 1, generator=gen)
        action = torch.rand(batch, 2, generator=gen)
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


def hand_spot(**kwargs) -> SPOTLoss:
    actor = make_actor(1, 2, weight=PI_WEIGHT, bias=PI_BIAS)
    loss = SPOTLoss(actor, hand_critics(), hand_vae(), bounds=(-1.0, 1.0), **kwargs)
    SoftUpdate(loss, tau=0.005)
    return loss


def random_spot(keys=KEYS, seed=0, estimator_first=False) -> SPOTLoss:
    torch.manual_seed(seed)
    actor = make_mlp_actor(1, 2, obs_key=keys["observation"], act_key=keys["action"])
    critic = TensorDictModule(
        Critic(1, 2), [keys["observation"], keys["action"]], [keys["state_action_value"]]
    )
    loss = SPOTLoss(
        actor, critic, ConditionalVAE(1, 2, num_cells=(8,)), lambd=0.3, num_samples=2,
        bounds=(-1.0, 1.0),
    )
    SoftUpdate(loss, tau=0.005)
    if estimator_first:  # the keys must then be forwarded to the existing estimator
        loss.make_value_estimator(ValueEstimators.TD0)
    if keys is not KEYS:
        loss.set_keys(**keys)
    return loss


def kl_on_paper() -> float:
    return -0.5 * sum(
        1 + 2 * ls - m**2 - math.exp(2 * ls) for m, ls in zip(LATENT_MEAN, LATENT_LOG_STD)
    ) / 2


def neg_log_beta_on_paper(s, a, beta) -> float:
    u = (math.tanh(0.7 * s + 0.1), math.tanh(-0.2 * s - 0.3))
    return sum((ui - ai) ** 2 for ui, ai in zip(u, a)) / 2 + beta * kl_on_paper()


@pytest.mark.parametrize("num_samples", [1, 3])
def test_actor_loss_equals_the_hand_computed_value(num_samples):
    lambd, beta = 0.3, 0.5
    loss, meta = hand_spot(lambd=lambd, beta=beta, num_samples=num_samples).actor_loss(make_data())
    pis = [PI_WEIGHT * s + PI_BIAS for s in STATES]
    q = [s + 2 * pi - pi + 0.5 for s, pi in zip(STATES, pis)]
    reg = [neg_log_beta_on_paper(s, (pi, pi), beta) for s, pi in zip(STATES, pis)]
    q_mean, q_abs = sum(q) / 4, sum(abs(x) for x in q) / 4
    expected = -q_mean / q_abs + lambd * sum(reg) / 4
    torch.testing.assert_close(loss, torch.tensor(expected))
    torch.testing.assert_close(meta["neg_log_beta"], torch.tensor(sum(reg) / 4))
    torch.testing.assert_close(meta["q_actor"], torch.tensor(q_mean))


def test_without_q_normalisation_the_q_term_is_minus_mean_q():
    loss, meta = hand_spot(lambd=0.3, normalize_q=False).actor_loss(make_data())
    torch.testing.assert_close(loss, -meta["q_actor"] + 0.3 * meta["neg_log_beta"])


def test_vae_loss_equals_the_hand_computed_value():
    beta = 0.25
    loss, meta = hand_spot(beta=beta).vae_loss(make_data())
    expected = sum(neg_log_beta_on_paper(s, a, beta) for s, a in zip(STATES, ACTIONS)) / 4
    torch.testing.assert_close(loss, torch.tensor(expected))
    torch.testing.assert_close(meta["kl_loss"], torch.tensor(kl_on_paper()))


def test_critic_loss_matches_td3loss_bit_for_bit():
    spot = hand_spot()  # SPOT's defaults must be the official TD3 critic: l2, 0.2, 0.5
    td3 = TD3Loss(
        make_actor(1, 2, weight=PI_WEIGHT, bias=PI_BIAS), hand_critics(), bounds=(-1.0, 1.0),
        loss_function="l2", policy_noise=0.2, noise_clip=0.5,
    )
    SoftUpdate(td3, tau=0.005)
    for loss in (spot, td3):
        loss.make_value_estimator(ValueEstimators.TD0, gamma=0.9)
    results = []
    for loss in (spot, td3):
        torch.manual_seed(3)
        critic_loss = td3.value_loss if loss is td3 else loss.qvalue_loss  # TorchRL's name, ours
        results.append(critic_loss(make_data()))
    (spot_loss, spot_meta), (td3_loss, td3_meta) = results
    assert torch.equal(spot_loss, td3_loss)
    for key in ("pred_value", "target_value", "next_state_value", "td_error"):
        assert torch.equal(spot_meta[key], td3_meta[key]), key


def test_forward_returns_no_vae_loss():
    # A trainer summing every loss_* entry must not train the frozen VAE.
    out = random_spot()(make_data(batch=6))
    assert {key for key in out.keys() if key.startswith("loss")} == {"loss_actor", "loss_qvalue"}


def test_each_loss_reaches_only_its_own_networks():
    loss = random_spot()
    data = make_data(batch=6)
    groups = {
        name: [
            p for p in getattr(loss, f"{name}_network_params").values(True, True)
            if p.requires_grad
        ]
        for name in ("actor", "qvalue", "vae")
    }
    losses = {
        "actor": loss.actor_loss(data)[0],
        "qvalue": loss.qvalue_loss(data)[0],
        "vae": loss.vae_loss(data)[0],
    }
    flat = [p for params in groups.values() for p in params]
    for owner, value in losses.items():
        grads = iter(torch.autograd.grad(value, flat, allow_unused=True))
        for name, params in groups.items():
            reached = [reaches(next(grads)) for _ in params]
            assert any(reached) if name == owner else not any(reached), (owner, name)


def test_regulariser_gradient_reaches_the_actor_through_the_vae():
    loss = hand_spot(lambd=1.0, normalize_q=False)
    data = make_data()
    params = list(loss.actor_network_params.values(True, True))
    full = torch.autograd.grad(loss.actor_loss(data)[0], params)
    loss.lambd = 0.0
    q_only = torch.autograd.grad(loss.actor_loss(data)[0], params)
    assert any(not torch.allclose(f, q) for f, q in zip(full, q_only))


def test_input_batch_is_left_unchanged():
    loss = random_spot()
    data = make_data(batch=6)
    before = data.clone()
    loss(data)
    loss.vae_loss(data)
    assert set(data.keys(True, True)) == set(before.keys(True, True))
    assert (data == before).all()


@pytest.mark.parametrize("estimator_first", [True, False])
def test_set_keys_renames_every_entry_end_to_end(estimator_first):
    reference = random_spot()
    renamed = random_spot(RENAMED, estimator_first=estimator_first)
    outs = []
    for loss, keys in ((reference, KEYS), (renamed, RENAMED)):
        torch.manual_seed(7)
        out = loss(make_data(keys, batch=6))
        out["loss_vae"] = loss.vae_loss(make_data(keys, batch=6))[0]
        outs.append(out.to_dict())
    torch.testing.assert_close(outs[1], outs[0])
    assert ("next", "rew") in renamed.in_keys and "obs" in renamed.in_keys


def test_state_dict_round_trip_restores_every_network_and_target():
    source, copy = random_spot(seed=0), random_spot(seed=1)
    with torch.no_grad():
        for target in source.target_qvalue_network_params.values(True, True):
            target.add_(0.5)  # targets that differ from the online networks
    state = source.state_dict()
    assert any(key.startswith("vae_network_params") for key in state)
    assert any(key.startswith("target_actor_network_params") for key in state)
    copy.load_state_dict(state)
    for key, value in copy.state_dict().items():
        assert torch.equal(value, state[key]), key
    data = make_data(batch=6)
    outs = []
    for loss in (source, copy):
        torch.manual_seed(5)
        outs.append(loss(data).to_dict())
    torch.testing.assert_close(outs[1], outs[0])


def test_q_normaliser_is_detached():
    loss = hand_spot(lambd=0.0)
    weight, bias = [p for p in loss.actor_network_params.values(True, True) if p.requires_grad]
    grad_bias = torch.autograd.grad(loss.actor_loss(make_data())[0], bias)[0]
    # mean Q1(s, pi(s)) moves by +2 per unit of pi_1's bias and by -1 per unit of pi_2's;
    # the normaliser mean|Q1| is a constant of the gradient.
    pis = [PI_WEIGHT * s + PI_BIAS for s in STATES]
    q_abs = sum(abs(s + pi + 0.5) for s, pi in zip(STATES, pis)) / 4
    torch.testing.assert_close(grad_bias, torch.tensor([-2.0, 1.0]) / q_abs)


def test_in_keys_list_the_vae_observation_when_the_actor_reads_another_key():
    actor = make_actor(1, 2, obs_key="observation_norm")
    critic = TensorDictModule(Critic(1, 2), ["observation", "action"], ["state_action_value"])
    loss = SPOTLoss(actor, critic, ConditionalVAE(1, 2, num_cells=(4,)), bounds=(-1.0, 1.0))
    loss.set_keys(observation="raw_observation")
    assert "raw_observation" in loss.in_keys and "observation_norm" in loss.in_keys
