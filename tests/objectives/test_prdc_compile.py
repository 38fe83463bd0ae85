"""PRDC under torch.compile: one compilation, graph breaks only at the search, eager's numbers.

Graph breaks and recompilations are Dynamo's, whatever backend compiles the graphs;
the default suite compiles with ``aot_eager`` (Dynamo and AOTAutograd, no C++ build),
and the ``slow`` test compiles with inductor, what ``torch.compile`` uses by default.
"""

import importlib.util
import inspect
import logging
import re
from contextlib import contextmanager
from pathlib import Path

import pytest
import torch
from helpers import make_critic, transitions
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.objectives import SoftUpdate

from prdc_torchrl import NearestNeighborTransform, PRDCLoss, dataset_normalizer
from prdc_torchrl.trainers import TD3Stepper, adam

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
PACKAGE = str(Path(inspect.getfile(PRDCLoss)).parents[1])


def load_example(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def pipeline(seed=0, n=256, batch=16):
    """A tiny PRDC pipeline: replay buffer with the index attached, loss, optimisers."""
    torch.manual_seed(seed)
    obs = torch.randn(n, 3)
    data = transitions(obs, torch.rand(n, 2) * 2 - 1, seed=seed)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(n), batch_size=batch)
    rb.extend(data)
    neighbors = NearestNeighborTransform(beta=2.0, normalizer=dataset_normalizer(obs)).attach(rb)
    actor = TensorDictModule(nn.Sequential(nn.Linear(3, 8), nn.ReLU(), nn.Linear(8, 2), nn.Tanh()),
                             ["observation"], ["action"])
    loss = PRDCLoss(actor, make_critic(3, 2), neighbors=neighbors, bounds=(-1.0, 1.0))
    loss.make_value_estimator(gamma=0.99)
    updater = SoftUpdate(loss, tau=0.005)
    actor_optim = adam(loss.actor_network_params.values(True, True), 3e-4)
    critic_optim = adam(loss.qvalue_network_params.values(True, True), 3e-4)
    return rb, loss, actor_optim, critic_optim, updater


class DynamoRecord(logging.Handler):
    """Dynamo's graph-break and recompilation log records, as they are emitted."""

    def __init__(self):
        super().__init__(logging.DEBUG)
        self.breaks, self.recompiles = [], []

    def emit(self, record):
        message = record.getMessage()
        site = re.search(r"Graph break .*in user code at (\S+):(\d+)", message)
        if site:
            self.breaks.append((site[1], int(site[2])))
        if message.startswith("Recompiling function"):
            self.recompiles.append(message.splitlines()[0])


@contextmanager
def dynamo_record():
    torch._dynamo.reset()
    record = DynamoRecord()
    # The artifact loggers of torch.compile's graph_breaks and recompiles logs.
    loggers = [logging.getLogger(name) for name in (
        "torch._dynamo.symbolic_convert.__graph_breaks", "torch._dynamo.guards.__recompiles")]
    torch._logging.set_logs(graph_breaks=True, recompiles=True)
    for logger in loggers:
        logger.addHandler(record)
    try:
        yield record
    finally:
        for logger in loggers:
            logger.removeHandler(record)
        torch._logging.set_logs()
        torch._dynamo.reset()


def search_call_line():
    """The line of PRDCLoss.actor_loss that calls the (compile-disabled) search."""
    lines, start = inspect.getsourcelines(PRDCLoss.actor_loss)
    (offset,) = [i for i, line in enumerate(lines) if "= search(" in line]
    return start + offset


@pytest.mark.parametrize("steps", [
    50, pytest.param(1000, marks=pytest.mark.slow),
])
def test_compiled_update_compiles_once_and_breaks_the_graph_only_at_the_search(steps):
    # Dynamo once traced into the search: a graph break on a data-dependent branch,
    # untraceable time.perf_counter, and a recompilation per batch size until the limit.
    rb, loss, actor_optim, critic_optim, updater = pipeline()
    update = torch.compile(load_example("minimal_loop").make_update(loss, actor_optim, critic_optim, updater),
                           backend="aot_eager")
    with dynamo_record() as record:
        for step in (1, 2):  # one critic-only step, one step with the actor: both paths compile
            update(rb.sample(), update_actor=step % 2 == 0)
        warm = list(record.recompiles)
        for step in range(3, steps + 3):
            update(rb.sample(), update_actor=step % 2 == 0)
    ours = {site for site in record.breaks if site[0].startswith(PACKAGE)}
    assert ours == {(inspect.getsourcefile(PRDCLoss), search_call_line())}
    assert record.recompiles == warm, record.recompiles[len(warm):]


def run_steps(compile_kwargs, steps=8):
    """prdc-train's stepper over a loss that loops over its critics (deactivate_vmap=True);
    its parameters and metrics after ``steps`` steps, and the recompilations after the
    first two (one step of each kind)."""
    rb, loss, actor_optim, critic_optim, updater = pipeline()
    loss.deactivate_vmap = True
    loss._make_vmap()
    stepper = TD3Stepper(loss, {"qvalue": critic_optim, "actor": actor_optim}, target_net_updater=updater)
    if compile_kwargs is not None:
        stepper.compile(**compile_kwargs)
    trainer = type("Trainer", (), {"clip_norm": None})()
    torch.manual_seed(1)  # the critic target's smoothing noise
    with dynamo_record() as record:
        for step in range(steps):
            stepper.step(trainer, rb.sample())
            if step == 1:
                warm = list(record.recompiles)
    return loss.state_dict(), stepper.pop_metrics(), record.recompiles[len(warm):]


# Tolerance: after 8 updates of the tiny networks, float32 parameters and metrics
# agree to 1e-5 relative and 1e-6 absolute.
TOLERANCE = dict(rtol=1e-5, atol=1e-6)


def assert_same_numbers(compiled, eager):
    (state, metrics, _), (eager_state, eager_metrics, _) = compiled, eager
    assert state.keys() == eager_state.keys() and metrics.keys() == eager_metrics.keys()
    for key, value in eager_state.items():
        if isinstance(value, torch.Tensor):
            torch.testing.assert_close(state[key], value, **TOLERANCE, msg=key)
    for key, value in eager_metrics.items():
        torch.testing.assert_close(metrics[key], value, **TOLERANCE, msg=key)


def test_compiled_stepper_gives_eager_numbers_and_compiles_once():
    # prdc-train's loss loops over its critics with TorchRL's pseudo-vmap, which edits a
    # global registry at every call: compiled as is, it recompiled at every step.
    compiled = run_steps({"backend": "aot_eager"})
    assert compiled[2] == [], compiled[2]
    assert_same_numbers(compiled, run_steps(None))


@pytest.mark.slow
def test_inductor_compiled_stepper_gives_eager_numbers(monkeypatch):
    # Inductor draws random numbers with its own generator unless told to fall back.
    monkeypatch.setattr(torch._inductor.config, "fallback_random", True)
    compiled = run_steps({})
    assert compiled[2] == [], compiled[2]
    assert_same_numbers(compiled, run_steps(None))
