"""Each algorithm's pipeline: short runs, stepper state, BEAR's warm start, CQL's losses."""

import copy
import csv
import math
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from helpers import transitions
from prdc_torchrl import dataset_normalizer
from prdc_torchrl.config import CONFIG_DIR, register_configs
from prdc_torchrl.experiments.job import train

register_configs()

ALGORITHMS = ("bc", "bear", "iql", "cql", "td3bc", "td3", "prdc", "bcq", "awac", "spot", "doge")
SHORT = [
    "task=lineworld-superhard", "trainer.total_steps=20", "trainer.steps_per_batch=10",
    "trainer.eval_interval=20", "trainer.eval_episodes=1", "trainer.eval_max_steps=5",
    "trainer.progress_bar=false", "trainer.batch_size=64",
]
# Small networks for the tests that only check bookkeeping.
TINY = {
    "bc": ["network.hidden=[16]"],
    "bear": ["network.hidden=[16]", "network.vae_hidden=[16]", "optim.warmup_steps=3"],
    "iql": ["network.hidden=[16]", "optim.actor_cosine_steps=10"],
    "cql": ["network.hidden=[16]", "loss.with_lagrange=true"],
    "td3bc": ["network.hidden=[16]"],
    "td3": ["network.hidden=[16]"],
    "prdc": ["network.hidden=[16]"],
    "bcq": ["network.hidden=[16]", "network.vae_hidden=[16]"],
    "awac": ["network.hidden=[16]"],
    "spot": ["network.hidden=[16]", "network.vae_hidden=[16]", "optim.vae_steps=2"],
    "doge": ["network.hidden=[16]", "network.distance_hidden=[16]", "optim.distance_steps=2"],
}
TRAIN_METRICS = {
    "bc": {"loss_bc"},
    "bear": {"loss_vae", "loss_qvalue", "q_pred", "loss_actor", "mmd", "alpha", "loss_alpha",
             "q_actor"},
    "iql": {"loss_value", "loss_qvalue", "loss_actor"},
    "cql": {"loss_qvalue", "loss_cql", "loss_actor", "loss_alpha", "entropy", "alpha"},
    "td3bc": {"loss_qvalue", "q_pred", "loss_actor", "bc_loss", "lmbd", "state_action_value_actor"},
    "td3": {"loss_qvalue", "q_pred", "loss_actor", "state_action_value_actor"},
    "prdc": {"loss_qvalue", "q_pred", "loss_actor", "dc_loss", "lmbd", "nn_distance", "q_actor"},
    "bcq": {"loss_vae", "loss_qvalue", "loss_actor", "recon_loss", "kl_loss", "q_pred", "q_actor"},
    "awac": {"loss_qvalue", "loss_actor", "advantage", "weights", "log_prob"},
    "spot": {"loss_vae", "recon_loss", "kl_loss", "loss_qvalue", "q_pred", "loss_actor", "neg_log_beta", "q_actor"},
    "doge": {"loss_qvalue", "q_pred", "loss_distance", "distance_target", "distance_negative", "loss_actor",
             "loss_lmbda", "lmbda", "constraint", "distance_actor", "distance_data", "q_actor", "q_weight"},
}
NO_CLIP = SimpleNamespace(clip_norm=None, clip_grad_norm=True)


def composed(*overrides):
    with initialize_config_dir(version_base="1.3", config_dir=str(CONFIG_DIR)):
        return compose("config", overrides=list(overrides))


def train_metrics(run_dir):
    """The csv logger's ``train/`` scalars: {name: [(step, value), ...]}."""
    metrics = {}
    for path in Path(run_dir, "logs").glob("*/scalars/train/*.csv"):
        with path.open() as handle:
            metrics[path.stem] = [(int(float(r[0])), float(r[1])) for r in csv.reader(handle)]
    return metrics


def synthetic_pipeline(algorithm, *overrides, seed=0):
    """Networks, loss and stepper of ``algorithm`` on 64 random 3-d transitions."""
    g = torch.Generator().manual_seed(1)
    data = transitions(torch.randn(64, 3, generator=g), torch.rand(64, 2, generator=g) * 2 - 1)
    cfg = composed(f"algorithm={algorithm}", *TINY[algorithm], *overrides)
    normalizer = dataset_normalizer(data["observation"])
    torch.manual_seed(seed)
    networks = instantiate(cfg.network)(3, 2, normalizer)
    from prdc_torchrl.data import make_replay_buffer

    loss = instantiate(cfg.loss)(networks, make_replay_buffer(data), normalizer)
    return data, loss, instantiate(cfg.optim)(loss)


def assert_same_state(a, b):
    if isinstance(a, torch.Tensor):
        assert torch.equal(a, b)
    elif isinstance(a, dict):
        assert a.keys() == b.keys()
        for key in a:
            assert_same_state(a[key], b[key])
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert_same_state(x, y)
    else:
        assert a == b


def test_derived_defaults_follow_their_sources():
    cql = composed("algorithm=cql", "optim.actor_lr=2e-4", "optim.critic_lr=5e-4").optim
    assert (cql.alpha_lr, cql.alpha_prime_lr) == (2e-4, 5e-4)
    iql = composed("algorithm=iql", "trainer.total_steps=123").optim
    assert iql.actor_cosine_steps == 123


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_twenty_steps_on_lineworld_log_finite_train_losses(algorithm, tmp_path):
    # BEAR: warm start for 10 steps, then the full objective with the dual step; SPOT:
    # the VAE alone for 10 steps, then the actor and critics; DOGE: the distance function
    # during the first 10 steps.
    extra = {"bear": ["optim.warmup_steps=10"], "spot": ["optim.vae_steps=10"],
             "doge": ["optim.distance_steps=10"]}.get(algorithm, [])
    cfg = composed(f"algorithm={algorithm}", *SHORT, *extra, "logger=csv", "trainer.log_interval=0")
    summary = train(cfg, tmp_path, algorithm)
    assert summary["steps"] == 20 and math.isfinite(summary["final_score"])
    metrics = train_metrics(tmp_path)
    assert set(metrics) == TRAIN_METRICS[algorithm]
    for name, values in metrics.items():
        assert values and all(math.isfinite(v) for _, v in values), name


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_stepper_state_dict_round_trip_continues_exactly(algorithm):
    data, loss, stepper = synthetic_pipeline(algorithm)
    for i in range(3):
        torch.manual_seed(i)
        stepper.step(NO_CLIP, data)

    _, resumed_loss, resumed = synthetic_pipeline(algorithm, seed=1)
    _, fresh_loss, fresh = synthetic_pipeline(algorithm, seed=1)
    for other in (resumed_loss, fresh_loss):
        other.load_state_dict(loss.state_dict())
    state = copy.deepcopy(stepper.state_dict())
    resumed.load_state_dict(state)
    assert_same_state(resumed.state_dict(), stepper.state_dict())
    assert resumed.update_counter == 3

    for this in (stepper, resumed, fresh):
        torch.manual_seed(3)
        this.step(NO_CLIP, data)
    assert_same_state(resumed_loss.state_dict(), loss.state_dict())
    assert_same_state(resumed.state_dict(), stepper.state_dict())
    # Without the optimiser states (and counters), the same step lands elsewhere.
    actor = loss.actor_network_params.flatten_keys()
    fresh_actor = fresh_loss.actor_network_params.flatten_keys()
    assert any(not torch.equal(actor[k], fresh_actor[k]) for k in actor.keys())


def test_bear_warmup_actor_step_ignores_the_critics_and_keeps_alpha():
    def actor_after_one_step(warmup_steps, critic_scale):
        data, loss, stepper = synthetic_pipeline("bear", f"optim.warmup_steps={warmup_steps}")
        with torch.no_grad():
            for params in (loss.qvalue_network_params, loss.target_qvalue_network_params):
                for value in params.values(True, True):
                    if value.is_floating_point():
                        value.mul_(critic_scale)
        torch.manual_seed(0)
        stepper.step(NO_CLIP, data)
        metrics = stepper.pop_metrics()
        return loss.actor_network_params.flatten_keys(), loss.log_alpha.detach().clone(), metrics

    def same(a, b):
        return all(torch.equal(a[k], b[k]) for k in a.keys())

    warm_a, alpha_a, metrics = actor_after_one_step(1, 1.0)
    warm_b, alpha_b, _ = actor_after_one_step(1, 3.0)
    assert same(warm_a, warm_b)
    assert alpha_a == alpha_b == 0.0
    # alpha = 1 during the warm start, so the actor loss is the MMD itself.
    assert torch.allclose(metrics["loss_actor"], metrics["mmd"])
    assert "q_actor" not in metrics and "loss_alpha" not in metrics

    full_a, alpha_full, _ = actor_after_one_step(0, 1.0)
    full_b, _, _ = actor_after_one_step(0, 3.0)
    assert not same(full_a, full_b)
    assert alpha_full != 0.0


def test_each_cql_loss_reaches_only_its_own_optimizers_parameters():
    # CQLStepper backpropagates the sum of the losses once.
    data, loss, stepper = synthetic_pipeline("cql")
    groups = {
        name: [p for g in opt.param_groups for p in g["params"] if p.requires_grad]
        for name, opt in stepper.optimizers.items()
    }
    batch = data.clone(False)
    td_loss, _ = loss.q_loss(batch)
    cql_loss, _ = loss.cql_loss(batch)
    actor_loss, actor_meta = loss.actor_loss(batch)
    alpha_loss, _ = loss.alpha_loss(actor_meta, mask_tensordict=batch)
    alpha_prime_loss, _ = loss.alpha_prime_loss(batch)
    owners = {"qvalue": td_loss + cql_loss, "actor": actor_loss, "alpha": alpha_loss,
              "alpha_prime": alpha_prime_loss}
    assert set(owners) == set(groups)
    for owner, value in owners.items():
        for name, params in groups.items():
            grads = torch.autograd.grad(value, params, retain_graph=True, allow_unused=True)
            touched = any(g is not None and bool(g.ne(0).any()) for g in grads)
            assert touched == (name == owner), (owner, name)


@pytest.mark.parametrize("algorithm", ["awac", "bcq", "bear", "doge", "spot", "prdc"])
def test_each_loss_declares_the_networks_torchrl_converts(algorithm, recwarn):
    # TorchRL warns for each parameter set a loss class does not declare; the shared
    # bases once dropped the declarations of BCQ's, BEAR's and SPOT's VAE.
    synthetic_pipeline(algorithm)
    assert not [w for w in recwarn if "part of the annotations" in str(w.message)]
