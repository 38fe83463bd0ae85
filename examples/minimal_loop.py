"""PRDC in a plain TorchRL loop, in the shape of TorchRL's sota scripts (td3_bc.py).

A replay buffer holding the dataset, the neighbour index attached to it, PRDCLoss, two
optimisers, and an ``update()`` that takes one critic step and, every second call,
one actor step and a soft target update; ``--compile`` wraps ``update`` in
``torch.compile``, as the sota scripts' ``compile.compile=True`` does.

Run: ``python examples/minimal_loop.py --steps 300`` (lineworld-superhard, generated)
or ``python examples/minimal_loop.py --data hopper-medium-v2.hdf5`` (a D4RL file).
One torch thread by default: these networks are small, and torch's default (one
thread per core) oversubscribes a machine whose cores are shared
(``benchmarks/threads.py`` measures it).
"""

from __future__ import annotations

import argparse

import torch
from tensordict import TensorDict
from torchrl.objectives import SoftUpdate

from prdc_torchrl import NearestNeighborTransform, PRDCLoss, dataset_normalizer
from prdc_torchrl.data import load_dataset, make_replay_buffer
from prdc_torchrl.modules import make_actor, make_qvalue
from prdc_torchrl.trainers import adam


def make_update(loss, actor_optim, critic_optim, target_updater):
    """The update function: a critic step, and with ``update_actor`` an actor step and
    a soft update of the targets (the official order, ``policy_freq = 2``)."""

    def update(batch: TensorDict, update_actor: bool) -> dict[str, torch.Tensor]:
        critic_loss, _ = loss.qvalue_loss(batch)
        critic_loss.backward()
        critic_optim.step()
        critic_optim.zero_grad(set_to_none=True)
        metrics = {"loss_qvalue": critic_loss.detach()}
        if update_actor:
            actor_loss, actor_metrics = loss.actor_loss(batch)  # dc_loss, lmbd, nn_distance, q_actor
            actor_loss.backward()
            actor_optim.step()
            actor_optim.zero_grad(set_to_none=True)
            target_updater.step()
            metrics.update(loss_actor=actor_loss.detach(), **actor_metrics)
        return metrics

    return update


def main(
    steps: int = 300,
    *,
    data: str | None = None,
    compile: bool = False,
    seed: int = 0,
    threads: int = 1,
    batch_size: int = 256,
    hidden: tuple[int, ...] = (256, 256),
) -> dict[str, float]:
    torch.set_num_threads(threads)
    torch.manual_seed(seed)

    # The dataset in a TensorDictReplayBuffer, whose samples carry each row's dataset
    # "index": the search answers most queries from its per-row state candidates.
    rb = make_replay_buffer(load_dataset(f"hdf5:{data}" if data else "lineworld:superhard"))
    norm = dataset_normalizer(rb)  # read from the buffer's storage
    neighbors = NearestNeighborTransform(beta=2.0, normalizer=norm).attach(rb)

    # The networks carry the normaliser; the loss evaluates the twin critics.
    obs_dim, act_dim = norm.loc.shape[-1], rb.storage[0]["action"].shape[-1]
    actor = make_actor(obs_dim, act_dim, normalizer=norm, hidden=hidden)
    critic = make_qvalue(obs_dim, act_dim, normalizer=norm, hidden=hidden)
    loss = PRDCLoss(actor, critic, neighbors=neighbors, bounds=(-1.0, 1.0))
    loss.make_value_estimator(gamma=0.99)
    target_updater = SoftUpdate(loss, tau=0.005)
    actor_optim = adam(loss.actor_network_params.values(True, True), lr=3e-4)
    critic_optim = adam(loss.qvalue_network_params.values(True, True), lr=3e-4)

    update = make_update(loss, actor_optim, critic_optim, target_updater)
    if compile:
        # The neighbour search runs eagerly between two compiled graphs.
        update = torch.compile(update)

    for step in range(1, steps + 1):
        metrics = update(rb.sample(batch_size), update_actor=step % 2 == 0)
    return {name: float(value) for name, value in metrics.items()}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--data", help="a D4RL-format HDF5 file (default: lineworld-superhard)")
    parser.add_argument("--compile", action="store_true", help="torch.compile the update")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args()
    result = main(args.steps, data=args.data, compile=args.compile, seed=args.seed, threads=args.threads)
    for name, value in result.items():
        print(f"{name:>12}: {value:+.4f}")
