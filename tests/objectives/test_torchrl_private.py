"""The private TorchRL members this package uses: each one exists and does what we rely on.

If a TorchRL release renames one, the first test names it; prdc_torchrl/objectives/_torchrl.py
is the one place to change.
"""

import importlib

import pytest
import torch
from helpers import make_critic, make_mlp_actor, transitions
from tensordict import TensorDict
from torchrl.objectives import TD3BCLoss

from prdc_torchrl.objectives._torchrl import (
    PRIVATE_MEMBERS,
    detached_qvalue_params,
    member,
    priority_weight,
    use_vmap,
    vmap_func,
)


@pytest.mark.parametrize(("module", "owner", "name"), PRIVATE_MEMBERS, ids=lambda v: str(v))
def test_torchrl_still_has_the_private_member(module, owner, name):
    found = importlib.import_module(module)
    found = getattr(found, owner) if owner else found
    assert hasattr(found, name), (
        f"TorchRL renamed or removed {module}.{owner + '.' if owner else ''}{name}; "
        "prdc_torchrl/objectives/_torchrl.py names every private member the package uses."
    )


def test_a_missing_member_is_named_in_the_import_error():
    with pytest.raises(ImportError, match=r"torchrl.objectives.TD3Loss._gone, which TorchRL"):
        member("torchrl.objectives", "TD3Loss", "_gone")


def loss():
    return TD3BCLoss(make_mlp_actor(3, 2), make_critic(3, 2), bounds=(-1.0, 1.0), deactivate_vmap=True)


def test_detached_qvalue_params_are_the_critics_without_gradient():
    td3bc = loss()
    detached = detached_qvalue_params(td3bc)
    for ours, theirs in zip(detached.values(True, True), td3bc.qvalue_network_params.values(True, True)):
        assert torch.equal(ours, theirs) and not ours.requires_grad


def test_priority_weight_is_none_without_prioritized_samples():
    assert priority_weight(loss(), transitions(torch.randn(4, 3), torch.zeros(4, 2))) is None


def test_vmap_func_over_stacked_params_equals_a_loop_and_use_vmap_switches_to_it():
    td3bc = loss()
    data = transitions(torch.randn(5, 3), torch.rand(5, 2)).select("observation", "action")
    params = td3bc.qvalue_network_params
    vmapped = vmap_func(td3bc.qvalue_network, (None, 0))(data, params)["state_action_value"]
    for i in range(2):
        with params[i].to_module(td3bc.qvalue_network):
            torch.testing.assert_close(vmapped[i], td3bc.qvalue_network(data.clone())["state_action_value"])
    use_vmap(td3bc)
    assert td3bc.deactivate_vmap is False
    batch = TensorDict(observation=torch.randn(2, 5, 3), action=torch.rand(2, 5, 2), batch_size=[2, 5])
    assert td3bc._vmap_qvalue_network00(batch, params)["state_action_value"].shape == (2, 5, 1)
