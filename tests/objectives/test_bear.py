"""Known-answer tests of BEAR-QL's loss."""

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.modules import ProbabilisticActor, TanhDelta, TanhNormal, ValueOperator
from torchrl.objectives import SoftUpdate, ValueEstimators

from prdc_torchrl.modules import ConditionalVAE
from prdc_torchrl.objectives import BEARLoss, bear_mmd, soft_clipped_value

OBS, ACT = 3, 2
KEYS = dict(
    observation="observation",
    action="action",
    state_action_value="state_action_value",
    reward="reward",
    done="done",
    terminated="terminated",
)
RENAMED = dict(
    observation="obs",
    action="act",
    state_action_value="q",
    reward="rew",
    done="end",
    terminated="term",
)


class Critic(nn.Module):
    def __init__(self, obs_dim: int = OBS, act_dim: int = ACT) -> None:
        super().__init__()
        self.net = nn.Linear(obs_dim + act_dim, 1)

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([observation, action], -1))


def linear(weight, bias) -> nn.Linear:
    weight = torch.tensor(weight)
    layer = nn.Linear(weight.shape[1], weight.shape[0])
    with torch.no_grad():
        layer.weight.copy_(weight)
        layer.bias.copy_(torch.tensor(bias))
    return layer


def make_bear(keys=KEYS, seed: int = 0, **kwargs) -> BEARLoss:
    torch.manual_seed(seed)
    actor = ProbabilisticActor(
        TensorDictModule(
            nn.Sequential(nn.Linear(OBS, 2 * ACT), NormalParamExtractor()),
            [keys["observation"]],
            ["loc", "scale"],
        ),
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
    )
    critic = ValueOperator(
        Critic(),
        in_keys=[keys["observation"], keys["action"]],
        out_keys=[keys["state_action_value"]],
    )
    loss = BEARLoss(actor, critic, ConditionalVAE(OBS, ACT, num_cells=(8,)), **kwargs)
    SoftUpdate(loss, tau=0.005)
    return loss


def make_data(keys=KEYS, batch: int = 6) -> TensorDict:
    gen = torch.Generator().manual_seed(123)
    return TensorDict(
        {
            keys["observation"]: torch.randn(batch, OBS, generator=gen),
            keys["action"]: torch.rand(batch, ACT, generator=gen) * 2 - 1,
            "next": TensorDict(
                {
                    keys["observation"]: torch.randn(batch, OBS, generator=gen),
                    keys["reward"]: torch.randn(batch, 1, generator=gen),
                    # a termination, a truncation, and running steps
                    keys["done"]: (torch.arange(batch) % 3 < 2).unsqueeze(-1),
                    keys["terminated"]: (torch.arange(batch) % 3 == 0).unsqueeze(-1),
                },
                [batch],
            ),
        },
        [batch],
    )


def make_deterministic_bear(vae: ConditionalVAE | None = None, **kwargs) -> BEARLoss:
    """1-d BEAR whose policy is a = tanh(s) and whose critics are two fixed lines."""
    actor = ProbabilisticActor(
        TensorDictModule(linear([[1.0]], [0.0]), ["observation"], ["param"]),
        in_keys=["param"],
        distribution_class=TanhDelta,
    )
    critics = [
        ValueOperator(Critic(1, 1), in_keys=["observation", "action"]),
        ValueOperator(Critic(1, 1), in_keys=["observation", "action"]),
    ]
    # Q1(s, a) = s + 2a, Q2(s, a) = -s + a + 0.5
    critics[0].module.net = linear([[1.0, 2.0]], [0.0])
    critics[1].module.net = linear([[-1.0, 1.0]], [0.5])
    if vae is None:
        vae = ConditionalVAE(1, 1, num_cells=())
    loss = BEARLoss(actor, critics, vae, **kwargs)
    SoftUpdate(loss, tau=0.005)
    return loss


def q1(s, a):
    return s + 2 * a


def q2(s, a):
    return -s + a + 0.5


@pytest.mark.parametrize("kernel", ["laplacian", "gaussian"])
def test_mmd_of_identical_samples_is_the_sqrt_of_the_stabiliser(kernel):
    x = torch.randn(4, 3, 2)
    torch.testing.assert_close(bear_mmd(x, x, kernel=kernel), torch.full((3,), 1e-3))


def test_laplacian_mmd_uses_l1_distance_over_two_sigma():
    x = torch.tensor([[[0.0, 0.0]], [[1.0, 2.0]]])  # 2 samples, batch 1, d = 2
    y = torch.tensor([[[0.0, 0.0]], [[3.0, 0.0]]])

    def k(d):
        return math.exp(-d / 4.0)  # sigma = 2

    kxx = (k(0) + k(3) + k(3) + k(0)) / 4
    kyy = (k(0) + k(3) + k(3) + k(0)) / 4
    kxy = (k(0) + k(3) + k(3) + k(4)) / 4
    expected = math.sqrt(kxx + kyy - 2 * kxy + 1e-6)
    mmd = bear_mmd(x, y, kernel="laplacian", sigma=2.0)
    torch.testing.assert_close(mmd, torch.tensor([expected]))


def test_gaussian_mmd_uses_squared_distance_over_two_sigma():
    x = torch.tensor([[[0.0, 0.0]], [[1.0, 2.0]]])
    y = torch.tensor([[[0.0, 0.0]], [[3.0, 0.0]]])

    def k(d2):
        return math.exp(-d2 / 4.0)  # sigma = 2, not sigma ** 2

    kxx = (k(0) + k(5) + k(5) + k(0)) / 4
    kyy = (k(0) + k(9) + k(9) + k(0)) / 4
    kxy = (k(0) + k(9) + k(5) + k(8)) / 4
    expected = math.sqrt(kxx + kyy - 2 * kxy + 1e-6)
    mmd = bear_mmd(x, y, kernel="gaussian", sigma=2.0)
    torch.testing.assert_close(mmd, torch.tensor([expected]))


def test_soft_clipped_value_mixes_per_sample_before_max_over_samples():
    # nets x samples x batch; mixing after the max would give 2.5, swapping lambda 3.25
    q = torch.tensor([[[0.0], [4.0], [1.0]], [[2.0], [1.0], [1.0]]])
    torch.testing.assert_close(soft_clipped_value(q, 0.75), torch.tensor([1.75]))


def test_vae_loss_is_recon_mse_plus_half_kl_averaged_over_latent_dims():
    vae = ConditionalVAE(1, 1, latent_dim=2, num_cells=(), action_low=-2.0, action_high=2.0)
    # (mean_1, mean_2, log_std_1, log_std_2) from (s, a)
    vae.encoder = linear([[0.5, 0.0], [-1.0, 0.3], [0.0, 0.2], [0.1, 0.0]], [0.1, 0.0, -1.0, 0.5])
    vae.decoder = linear([[0.8, 0.0, 0.0]], [0.3])  # independent of z: no sampling noise
    loss = make_deterministic_bear(vae)
    obs, act = [1.0, -2.0], [0.5, -1.5]
    data = TensorDict(
        observation=torch.tensor(obs).unsqueeze(-1),
        action=torch.tensor(act).unsqueeze(-1),
        batch_size=[2],
    )
    recon, kl = [], []
    for s, a in zip(obs, act):
        means = [0.5 * s + 0.1, -s + 0.3 * a]
        log_stds = [0.2 * a - 1.0, 0.1 * s + 0.5]
        recon.append((2 * math.tanh(0.8 * s + 0.3) - a) ** 2)
        terms = [-0.5 * (1 + 2 * ls - m**2 - math.exp(ls) ** 2) for m, ls in zip(means, log_stds)]
        kl.append(sum(terms) / 2)
    expected = sum(recon) / 2 + 0.5 * sum(kl) / 2
    torch.testing.assert_close(loss.vae_loss(data)[0], torch.tensor(expected))


def test_mmd_compares_pre_tanh_values_of_actor_and_vae():
    vae = ConditionalVAE(1, 1, latent_dim=1, num_cells=())
    vae.decoder = linear([[0.0, 0.0]], [-1.0])  # every VAE sample is tanh(-1)
    loss = make_deterministic_bear(vae, mmd_sigma=2.0)  # every actor sample is tanh(s)
    data = TensorDict(observation=torch.tensor([[2.0]]), batch_size=[1])
    # a single point per side: k(x, x) = k(y, y) = 1, and |2 - (-1)| = 3 before tanh
    expected = math.sqrt(2 - 2 * math.exp(-3 / 4.0) + 1e-6)
    _, metadata = loss.actor_loss(data)
    torch.testing.assert_close(metadata["mmd"], torch.tensor([expected]))


def test_vae_prior_latent_is_clipped_to_half():
    vae = ConditionalVAE(1, 1, latent_dim=1, num_cells=(), action_low=-2.0, action_high=2.0)
    vae.decoder = linear([[0.0, 1.0]], [0.0])  # pre-tanh value = z
    torch.manual_seed(0)
    action, pre_tanh = vae.sample(torch.zeros(500, 1), 2)
    assert pre_tanh.shape == (2, 500, 1)
    assert pre_tanh.abs().max() == 0.5
    torch.testing.assert_close(action, 2 * torch.tanh(pre_tanh))


def test_critic_target_is_lambda_mixed_ensemble_with_terminal_mask():
    loss = make_deterministic_bear()
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.9)
    s, a = torch.tensor([0.2, -0.4]), torch.tensor([0.3, 0.1])
    s_next, reward = torch.tensor([0.5, -1.0]), torch.tensor([1.0, 2.0])
    data = TensorDict(
        observation=s.unsqueeze(-1),
        action=a.unsqueeze(-1),
        next=TensorDict(
            observation=s_next.unsqueeze(-1),
            reward=reward.unsqueeze(-1),
            done=torch.tensor([[False], [True]]),
            terminated=torch.tensor([[False], [True]]),
            batch_size=[2],
        ),
        batch_size=[2],
    )
    a_next = torch.tanh(s_next)
    q_next = torch.stack([q1(s_next, a_next), q2(s_next, a_next)])
    value = 0.75 * q_next.min(0).values + 0.25 * q_next.max(0).values
    target = reward + 0.9 * torch.tensor([1.0, 0.0]) * value
    pred = torch.stack([q1(s, a), q2(s, a)])

    loss_qvalue, metadata = loss.qvalue_loss(data)

    torch.testing.assert_close(metadata["target_value"], target)
    torch.testing.assert_close(metadata["pred_value"], pred)
    torch.testing.assert_close(loss_qvalue, (pred - target).pow(2).sum(0).mean())


@pytest.mark.parametrize("reduction", ["min", "mean", "max"])
def test_actor_q_term_reduces_the_ensemble_at_policy_actions(reduction):
    loss = make_deterministic_bear(q_ensemble_reduction=reduction)
    s = torch.tensor([0.7, -0.3])
    data = TensorDict(observation=s.unsqueeze(-1), batch_size=[2])
    q = torch.stack([q1(s, torch.tanh(s)), q2(s, torch.tanh(s))])
    expected = {"min": q.min(0).values, "mean": q.mean(0), "max": q.max(0).values}[reduction]
    _, metadata = loss.actor_loss(data)
    torch.testing.assert_close(metadata["q_actor"], expected)


@pytest.mark.parametrize("epsilon", [0.0, 2.0])
def test_alpha_rises_when_mmd_exceeds_epsilon_and_falls_otherwise(epsilon):
    # the estimate lies in [1e-3, sqrt(2 + 1e-6)], so it exceeds 0 and never 2
    loss = make_bear(epsilon=epsilon)
    optim = torch.optim.SGD([loss.log_alpha], lr=0.1)
    out = loss(make_data())
    out["loss_alpha"].backward()
    optim.step()
    expected = 0.1 * 1.0 * (out["mmd"] - epsilon)  # log_alpha starts at 0
    torch.testing.assert_close(loss.log_alpha.detach(), expected)
    assert (loss.log_alpha > 0) == (epsilon == 0.0)


@pytest.mark.parametrize(("start", "clamped"), [(12.0, 10.0), (-6.0, -5.0)])
def test_log_alpha_is_clamped_to_official_bounds(start, clamped):
    loss = make_bear()
    with torch.no_grad():
        loss.log_alpha.fill_(start)
    out = loss(make_data())
    assert loss.log_alpha.item() == clamped
    torch.testing.assert_close(out["alpha"], torch.tensor(math.exp(clamped)))


def test_each_loss_only_reaches_its_own_parameters():
    loss = make_bear()
    groups = {
        "actor": list(loss.actor_network_params.values(True, True)),
        "critic": list(loss.qvalue_network_params.values(True, True)),
        "vae": list(loss.vae_network_params.values(True, True)),
        "alpha": [loss.log_alpha],
    }
    groups = {name: [p for p in params if p.requires_grad] for name, params in groups.items()}
    owner = {
        "loss_actor": "actor",
        "loss_qvalue": "critic",
        "loss_vae": "vae",
        "loss_alpha": "alpha",
    }
    out = loss(make_data())
    flat = [p for params in groups.values() for p in params]
    for key, own in owner.items():
        grads = iter(torch.autograd.grad(out[key], flat, retain_graph=True, allow_unused=True))
        for name, params in groups.items():
            reached = [next(grads) is not None for _ in params]
            assert all(reached) if name == own else not any(reached), (key, name)
    for diagnostic in ("mmd", "alpha", "q_actor"):
        assert not out[diagnostic].requires_grad
    targets = [*loss.target_actor_network_params.values(True, True)]
    targets += [*loss.target_qvalue_network_params.values(True, True)]
    assert not any(p.requires_grad for p in targets)


def test_input_batch_is_left_unchanged():
    loss = make_bear()
    data = make_data()
    before = data.clone()
    loss(data)
    assert set(data.keys(True, True)) == set(before.keys(True, True))
    assert (data == before).all()


@pytest.mark.parametrize("estimator_first", [True, False])
def test_set_keys_renames_every_entry_end_to_end(estimator_first):
    reference = make_bear()
    renamed = make_bear(RENAMED)
    if estimator_first:  # the keys must then be forwarded to the existing estimator
        renamed.make_value_estimator(ValueEstimators.TD0)
    renamed.set_keys(**RENAMED)
    torch.manual_seed(7)
    expected = reference(make_data())
    torch.manual_seed(7)
    out = renamed(make_data(RENAMED))
    torch.testing.assert_close(out.to_dict(), expected.to_dict())
    assert ("next", "rew") in renamed.in_keys and "obs" in renamed.in_keys


def test_soft_update_moves_actor_and_critic_targets_only():
    loss = make_bear()
    updater = SoftUpdate(loss, tau=0.25)
    old = {
        name: getattr(loss, f"target_{name}_params").clone()
        for name in ("actor_network", "qvalue_network")
    }
    with torch.no_grad():
        for name in old:
            getattr(loss, f"{name}_params").apply_(lambda p: p.add_(1.0))
    updater.step()
    for name, target in old.items():
        torch.testing.assert_close(getattr(loss, f"target_{name}_params"), target + 0.25)
    assert "target_vae_network_params" not in dict(loss.named_children())


def test_state_dict_round_trip_restores_every_output():
    source = make_bear(seed=0)
    with torch.no_grad():
        source.log_alpha.fill_(0.3)
    source(make_data())  # builds the value estimator, which is saved too
    restored = make_bear(seed=1)
    restored.load_state_dict(source.state_dict())
    torch.manual_seed(3)
    expected = source(make_data())
    torch.manual_seed(3)
    torch.testing.assert_close(restored(make_data()).to_dict(), expected.to_dict())


def test_policy_acts_with_the_sampled_action_of_largest_first_critic():
    # Q1(s, a) = s + 2a grows with a: of the samples, the policy keeps the largest action.
    loss = make_deterministic_bear()
    torch.manual_seed(0)
    obs = torch.tensor([[0.3], [-0.2]])
    # A TanhDelta policy is deterministic: every sample is tanh(s), so the choice is it.
    out = loss.policy(num_samples=5)(TensorDict(observation=obs, batch_size=[2]))
    torch.testing.assert_close(out["action"], torch.tanh(obs))


def test_policy_picks_the_best_of_several_distinct_samples():
    loss = make_bear()
    data = make_data()
    policy = loss.policy(num_samples=7)
    torch.manual_seed(3)
    chosen = policy(data.select("observation").clone())["action"]
    torch.manual_seed(3)
    with loss.actor_network_params.to_module(loss.actor_network):
        _, samples = loss._sample_policy(data, 7)
    q1 = loss._ensemble_q(data, samples, loss.qvalue_network_params)[0]
    expected = samples.gather(0, q1.argmax(0)[None, :, None].expand(1, -1, samples.shape[-1]))[0]
    torch.testing.assert_close(chosen, expected)
    assert (q1.max(0).values > q1.min(0).values).all()  # the samples differ
