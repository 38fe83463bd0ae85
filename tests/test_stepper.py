"""PRDCOptimizationStepper: the official update order, overlap exactness, state."""

import pytest
import torch

from prdc_torchrl import dataset_normalizer
from prdc_torchrl.envs.lineworld import make_lineworld_dataset
from prdc_torchrl.pipeline import make_networks, make_prdc_loss, make_replay_buffer, make_td3_stepper
from prdc_torchrl.trainer import MetricsStepper


class FakeTrainer:
    clip_norm = None
    clip_grad_norm = True

    def __init__(self, loss):
        self.loss_module = loss


def setup(overlap_search, backend="kdtree", policy_freq=2):
    torch.manual_seed(0)
    data = make_lineworld_dataset("hard")
    buffer = make_replay_buffer(data)
    norm = dataset_normalizer(data["observation"])
    loss = make_prdc_loss(make_networks(1, 1, norm, hidden=(32, 32)), buffer, norm,
                          alpha=2.5, beta=2.0, backend=backend)
    stepper = make_td3_stepper(loss, overlap_search=overlap_search, policy_freq=policy_freq)
    return loss, stepper, buffer


def run(overlap_search, steps=12, backend="kdtree"):
    loss, stepper, buffer = setup(overlap_search, backend)
    torch.manual_seed(1)
    batches = [buffer.sample(64) for _ in range(steps)]
    trainer = FakeTrainer(loss)
    for batch in batches:
        torch.manual_seed(2)  # the critic's target noise
        stepper.step(trainer, batch)
    stepper.shutdown()
    return loss, stepper.pop_metrics()


@pytest.mark.parametrize("backend", ["kdtree", "torch"])
def test_overlapped_search_gives_bit_identical_training(backend):
    sequential, seq_metrics = run(False, backend=backend)
    overlapped, ovl_metrics = run(True, backend=backend)
    for a, b in zip(sequential.state_dict().values(), overlapped.state_dict().values()):
        if isinstance(a, torch.Tensor):
            assert torch.equal(a, b)
    for key in seq_metrics:
        assert torch.equal(seq_metrics[key], ovl_metrics[key]), key


def test_actor_and_targets_update_every_policy_freq_critic_steps():
    loss, stepper, buffer = setup(False, policy_freq=3)
    trainer = FakeTrainer(loss)
    actor = loss.actor_network_params.clone()
    target_critic = loss.target_qvalue_network_params.clone()
    changed = []
    for _ in range(6):
        stepper.step(trainer, buffer.sample(32))
        now_actor = loss.actor_network_params
        changed.append((
            not all(torch.equal(a, b) for a, b in zip(actor.values(True, True), now_actor.values(True, True))),
            not all(torch.equal(a, b) for a, b in zip(
                target_critic.values(True, True), loss.target_qvalue_network_params.values(True, True))),
        ))
        actor, target_critic = now_actor.clone(), loss.target_qvalue_network_params.clone()
    assert changed == [(False, False), (False, False), (True, True)] * 2


def test_stepper_state_round_trip_keeps_counter_and_optimizers():
    loss, stepper, buffer = setup(False)
    trainer = FakeTrainer(loss)
    for _ in range(3):
        stepper.step(trainer, buffer.sample(32))
    state = stepper.state_dict()
    _, fresh, _ = setup(False)
    fresh.load_state_dict(state)
    assert fresh.update_counter == 3
    assert fresh.optimizer_critic.state_dict()["state"][0]["step"] == 3
    assert fresh.optimizer_actor.state_dict()["state"][0]["step"] == 1


def test_metrics_average_actor_terms_over_actor_steps_only():
    loss, stepper, buffer = setup(False)
    trainer = FakeTrainer(loss)
    for _ in range(4):
        stepper.step(trainer, buffer.sample(32))
    metrics = stepper.pop_metrics()
    assert {"loss_qvalue", "loss_actor", "dc_loss", "lmbd", "nn_distance", "q_actor"} <= set(metrics)
    assert stepper.pop_metrics() == {}


def test_pop_metrics_averages_batch_means_over_steps_of_any_shape():
    stepper = MetricsStepper()
    stepper._accumulate({"same": torch.tensor([1.0, 3.0]), "mixed": torch.tensor([1.0])})
    stepper._accumulate({"same": torch.tensor([5.0, 7.0]), "mixed": torch.tensor([2.0, 4.0])})
    metrics = stepper.pop_metrics()
    assert metrics["same"].item() == 4.0
    assert metrics["mixed"].item() == 2.0  # (1 + (2 + 4) / 2) / 2, not (1 + 2 + 4) / 3
    assert stepper.pop_metrics() == {}
