"""TorchRL's own checks of TD3BCLoss, run against PRDCLoss.

Written in the image of TorchRL's ``TestTD3BC`` (test/objectives/test_ddpg.py of
pytorch/rl): the same mock networks and data and the same assertions, with one
change, the construction: each test builds the neighbour index over its own data
with a huge beta, so that PRDC is TD3+BC, and passes it to PRDCLoss where TorchRL
builds a TD3BCLoss. No ``set_keys`` is added: the keys follow the networks' in_keys.
"""

import contextlib
import itertools
from copy import deepcopy

import pytest
import torch
from tensordict import TensorDict, assert_allclose_td
from tensordict.nn import (
    NormalParamExtractor,
    ProbabilisticTensorDictModule,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
    TensorDictSequential,
)
from torch import nn
from torchrl.data import Bounded
from torchrl.data.postprocs.postprocs import MultiStep
from torchrl.modules import MLP, Actor, TanhNormal, ValueOperator
from torchrl.objectives import SoftUpdate, ValueEstimators

from prdc_torchrl import NearestNeighborTransform, PRDCLoss

OBS, ACT = 3, 4


def prdc(actor, qvalue, data, **kwargs):
    """PRDCLoss where TorchRL's test builds TD3BCLoss: the index over ``data``, beta 1e6."""
    observation_key = actor.in_keys[0]
    data = data.reshape(-1).select(observation_key, "action")
    neighbors = NearestNeighborTransform(beta=1e6, observation_key=observation_key).build(data)
    return PRDCLoss(actor, qvalue, neighbors=neighbors, **kwargs)


def mock_actor(in_keys=None, dropout=0.0):
    spec = Bounded(-torch.ones(ACT), torch.ones(ACT), (ACT,))
    module = nn.Sequential(nn.Linear(OBS, OBS), nn.Dropout(dropout), nn.Linear(OBS, ACT))
    return Actor(spec=spec, module=module, in_keys=in_keys)


class TwoInputQ(nn.Module):
    def __init__(self):
        super().__init__()
        self.linear = nn.Linear(OBS + ACT, 1)

    def forward(self, obs, act):
        return self.linear(torch.cat([obs, act], -1))


def mock_value(observation_key="observation", out_keys=None):
    return ValueOperator(TwoInputQ(), in_keys=[observation_key, "action"], out_keys=out_keys)


def mock_data(batch=8, observation_key="observation", reward_key="reward", done_key="done",
              terminated_key="terminated"):
    return TensorDict(
        {
            observation_key: torch.randn(batch, OBS),
            "action": torch.randn(batch, ACT).clamp(-1, 1),
            "next": {
                observation_key: torch.randn(batch, OBS),
                reward_key: torch.randn(batch, 1),
                done_key: torch.zeros(batch, 1, dtype=torch.bool),
                terminated_key: torch.zeros(batch, 1, dtype=torch.bool),
            },
        },
        batch_size=[batch],
    )


def sequence_data(batch=8, steps=4):
    states = torch.randn(batch, steps + 1, OBS)
    return TensorDict(
        {
            "observation": states[:, :steps],
            "action": torch.randn(batch, steps, ACT).clamp(-1, 1),
            "next": {
                "observation": states[:, 1:],
                "reward": torch.randn(batch, steps, 1),
                "done": torch.zeros(batch, steps, 1, dtype=torch.bool),
                "terminated": torch.zeros(batch, steps, 1, dtype=torch.bool),
            },
            "collector": {"mask": torch.ones(batch, steps, 1, dtype=torch.bool)},
        },
        batch_size=[batch, steps],
        names=[None, "time"],
    )


@contextlib.contextmanager
def unchanged(td):
    before = td.clone()
    yield
    assert_allclose_td(td, before, intersection=True, msg="the loss modified its input")


def grads_are_zero(params):
    return all(p.grad is None or (p.grad == 0).all() for p in params.values(True, True))


def no_grad_is_zero(params):
    return not any(p.grad is None or (p.grad == 0).all() for p in params.values(True, True))


def assert_losses_reach_their_own_networks(loss_fn, out):
    for key in (k for k in out.keys() if k.startswith("loss")):
        out[key].sum().backward(retain_graph=True)
        mine, other = ((loss_fn.actor_network_params, loss_fn.qvalue_network_params)
                       if key == "loss_actor" else
                       (loss_fn.qvalue_network_params, loss_fn.actor_network_params))
        assert grads_are_zero(other), key
        assert no_grad_is_zero(mine), key
        loss_fn.zero_grad()


@pytest.mark.parametrize("delay", [False, True])
@pytest.mark.parametrize("td_est", [*ValueEstimators, None])
@pytest.mark.parametrize("use_action_spec", [True, False])
@pytest.mark.parametrize("dropout", [0.0, 0.1])
def test_td3bc_losses(delay, td_est, use_action_spec, dropout):
    torch.manual_seed(0)
    actor, value, td = mock_actor(dropout=dropout), mock_value(), mock_data()
    spec = {"action_spec": actor.spec} if use_action_spec else {"bounds": (-1, 1)}
    loss_fn = prdc(actor, value, td, loss_function="l2", policy_noise=0.1, noise_clip=1.0,
                   alpha=6.0, delay_actor=delay, delay_qvalue=delay, **spec)
    if td_est in (ValueEstimators.GAE, ValueEstimators.MAGAE, ValueEstimators.VTrace):
        with pytest.raises(NotImplementedError):
            loss_fn.make_value_estimator(td_est)
        return
    if td_est is not None:
        loss_fn.make_value_estimator(td_est)
    with unchanged(td):
        out = loss_fn(td)
    assert grads_are_zero(loss_fn.qvalue_network_params)
    assert grads_are_zero(loss_fn.actor_network_params)
    assert_losses_reach_their_own_networks(loss_fn, out)
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    named = list(loss_fn.named_parameters())
    assert len({p for _, p in named}) == len(named)
    for name, p in named:
        if name.startswith("target_"):
            assert p.grad is None or p.grad.norm() == 0, name
        else:
            assert p.grad is not None and p.grad.norm() > 0, name


@pytest.mark.parametrize("delay", [False, True])
def test_td3bc_state_dict(delay):
    actor, value, td = mock_actor(), mock_value(), mock_data()
    first = prdc(actor, value, td, bounds=(-1, 1), delay_actor=delay, delay_qvalue=delay)
    second = prdc(actor, value, td, bounds=(-1, 1), delay_actor=delay, delay_qvalue=delay)
    second.load_state_dict(first.state_dict())


def common_layer_setup(batch=2, hidden=2, cells=4):
    common = TensorDictModule(MLP(num_cells=cells, in_features=OBS, depth=3, out_features=hidden),
                              in_keys=["obs"], out_keys=["hidden"])
    actor = ProbabilisticTensorDictSequential(
        common,
        TensorDictModule(MLP(num_cells=cells, in_features=hidden, depth=1, out_features=2 * ACT),
                         in_keys=["hidden"], out_keys=["param"]),
        TensorDictModule(NormalParamExtractor(), in_keys=["param"], out_keys=["loc", "scale"]),
        ProbabilisticTensorDictModule(in_keys=["loc", "scale"], out_keys=["action"],
                                      distribution_class=TanhNormal, return_log_prob=True),
    )
    head = MLP(in_features=hidden + ACT, num_cells=cells, depth=1, out_features=1)
    value = TensorDictSequential(
        common, TensorDictModule(head, in_keys=["hidden", "action"], out_keys=["state_action_value"]))
    td = TensorDict(
        {
            "obs": torch.randn(batch, OBS), "action": torch.randn(batch, ACT),
            "next": {"obs": torch.randn(batch, OBS), "reward": torch.randn(batch, 1),
                     "done": torch.zeros(batch, 1, dtype=torch.bool),
                     "terminated": torch.zeros(batch, 1, dtype=torch.bool)},
        },
        [batch],
    )
    return actor, value, common, td


@pytest.mark.parametrize("separate_losses", [False, True])
def test_td3bc_separate_losses(separate_losses):
    # The actor reads "obs": PRDCLoss once searched on its own "observation" key.
    torch.manual_seed(0)
    actor, value, common, td = common_layer_setup()
    loss_fn = prdc(actor, value, td, action_spec=Bounded(shape=(ACT,), low=-1, high=1),
                   loss_function="l2", separate_losses=separate_losses)
    out = loss_fn(td)
    for key in (k for k in out.keys() if k.startswith("loss")):
        out[key].sum().backward(retain_graph=True)
        if key == "loss_actor":
            assert grads_are_zero(loss_fn.qvalue_network_params)
            assert no_grad_is_zero(loss_fn.actor_network_params)
        else:
            assert grads_are_zero(loss_fn.actor_network_params)
            layers = list(loss_fn.qvalue_network_params.values(True, True))
            shared = len(list(common.parameters())) if separate_losses else 0
            assert all(p.grad is None or (p.grad == 0).all() for p in layers[:shared])
            assert not any(p.grad is None or (p.grad == 0).all() for p in layers[shared:])
        loss_fn.zero_grad()


@pytest.mark.parametrize("n", [1, 2, 3])
@pytest.mark.parametrize("delay", [False, True])
def test_td3bc_batcher(n, delay, gamma=0.9):
    torch.manual_seed(0)
    actor, value, td = mock_actor(), mock_value(), sequence_data()
    loss_fn = prdc(actor, value, td, action_spec=actor.spec, policy_noise=0.1, noise_clip=0.1,
                   alpha=0.1, delay_qvalue=delay, delay_actor=delay)
    ms_td = MultiStep(gamma=gamma, n_steps=n)(td.clone())
    torch.manual_seed(0)
    with unchanged(ms_td):
        loss_ms = loss_fn(ms_td)
    assert loss_fn.tensor_keys.priority in ms_td.keys()
    if delay:
        SoftUpdate(loss_fn, eps=0.5)
    with torch.no_grad():
        torch.manual_seed(0)
        loss = loss_fn(td)
    total = sum(v for k, v in loss.items() if k.startswith("loss_"))
    total_ms = sum(v for k, v in loss_ms.items() if k.startswith("loss_"))
    if n == 1:
        assert_allclose_td(td, ms_td.select(*td.keys(True, True)))
        assert abs(total - total_ms) < 1e-3
    else:
        with pytest.raises(AssertionError):
            assert_allclose_td(loss, loss_ms)
    total_ms.backward()
    for name, p in loss_fn.named_parameters():
        if name.startswith("target_"):
            assert p.grad is None or p.grad.norm() == 0, name
        else:
            assert p.grad is not None and p.grad.norm() > 0, name
    targets = [p.clone() for p in itertools.chain(
        loss_fn.target_actor_network_params.values(True, True),
        loss_fn.target_qvalue_network_params.values(True, True))]
    for p in loss_fn.parameters():
        if p.requires_grad:
            p.data += torch.randn_like(p)
    after = list(itertools.chain(loss_fn.target_actor_network_params.values(True, True),
                                 loss_fn.target_qvalue_network_params.values(True, True)))
    if delay:
        assert all((a == b).all() for a, b in zip(targets, after))
    else:
        assert not any((a == b).any() for a, b in zip(targets, after))
    # The loss holds the actor's own parameters: stepping them moves the policy.
    actor_params = set(actor.parameters())
    assert actor_params <= set(loss_fn.parameters())


@pytest.mark.parametrize("td_est", [ValueEstimators.TD1, ValueEstimators.TD0, ValueEstimators.TDLambda])
def test_td3bc_tensordict_keys(td_est):
    actor = mock_actor()
    loss_fn = prdc(actor, mock_value(), mock_data(), action_spec=actor.spec)
    defaults = {"priority": "td_error", "state_action_value": "state_action_value", "action": "action",
                "reward": "reward", "done": "done", "terminated": "terminated"}
    with pytest.raises(ValueError):
        deepcopy(loss_fn).set_keys(unknown_key="test2")
    for key, value in defaults.items():
        assert getattr(loss_fn.tensor_keys, key) == value
    renamed = deepcopy(loss_fn)
    renamed.set_keys(**{key: "test1" for key in defaults})
    assert all(getattr(renamed.tensor_keys, key) == "test1" for key in defaults)
    loss_fn = prdc(actor, mock_value(out_keys=["state_action_value_test"]), mock_data(),
                   action_spec=actor.spec)
    mapping = {"state_action_value": ("value", "state_action_value_test"),
               "reward": ("reward", "reward_test"), "done": ("done", ("done", "test")),
               "terminated": ("terminated", ("terminated", "test"))}
    test_fn = deepcopy(loss_fn)
    test_fn.set_keys(**{key: new for key, (_, new) in mapping.items()})
    test_fn.make_value_estimator(td_est)
    for estimator_key, new in mapping.values():
        assert getattr(test_fn.value_estimator.tensor_keys, estimator_key) == new


@pytest.mark.parametrize(("spec", "bounds"), [(True, True), (True, False), (False, True), (False, False)])
def test_td3bc_constructor(spec, bounds):
    actor = mock_actor()
    kwargs = {"action_spec": actor.spec if spec else None, "bounds": (-1, 1) if bounds else None}
    if spec == bounds:
        with pytest.raises(ValueError, match="but not both"):
            prdc(actor, mock_value(), mock_data(), **kwargs)
    else:
        prdc(actor, mock_value(), mock_data(), **kwargs)


@pytest.mark.parametrize("observation_key", ["observation", "observation2"])
@pytest.mark.parametrize("reward_key", ["reward", "reward2"])
@pytest.mark.parametrize("done_key", ["done", "done2"])
@pytest.mark.parametrize("terminated_key", ["terminated", "terminated2"])
def test_td3bc_notensordict(observation_key, reward_key, done_key, terminated_key):
    # An actor that reads "observation2": the search reads it too, with no set_keys.
    torch.manual_seed(0)
    actor = mock_actor(in_keys=[observation_key])
    qvalue = mock_value(observation_key=observation_key, out_keys=["state_action_value"])
    td = mock_data(observation_key=observation_key, reward_key=reward_key, done_key=done_key,
                   terminated_key=terminated_key)
    loss = prdc(actor, qvalue, td, action_spec=actor.spec)
    loss.set_keys(reward=reward_key, done=done_key, terminated=terminated_key)
    kwargs = {
        observation_key: td.get(observation_key),
        f"next_{reward_key}": td.get(("next", reward_key)),
        f"next_{done_key}": td.get(("next", done_key)),
        f"next_{terminated_key}": td.get(("next", terminated_key)),
        f"next_{observation_key}": td.get(("next", observation_key)),
        "action": td.get("action"),
    }
    td = TensorDict(kwargs, td.batch_size).unflatten_keys("_")
    torch.manual_seed(0)
    out_td = loss(td)
    torch.manual_seed(0)
    out = loss(**kwargs)
    assert_allclose_td(TensorDict(dict(zip(loss.out_keys, out)), []), out_td)


def test_reset_parameters_recursive():
    loss_fn = prdc(mock_actor(), mock_value(), mock_data(), bounds=(-1, 1))
    params = {name: p for name, p in loss_fn.named_parameters()}
    with torch.no_grad():
        for p in params.values():
            p += 1000
    before = {name: p.clone() for name, p in params.items()}
    loss_fn.reset_parameters_recursive()
    for name, p in loss_fn.named_parameters():
        assert (p != before[name]).any(), name
