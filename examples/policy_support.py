r"""How far a finished run's policy strays from the dataset's actions.

For ``--states`` dataset states :math:`s_i` drawn with ``--seed``, with :math:`a_i` the
dataset's action there and :math:`d` the action size, it prints

.. math::

    \text{mse} = \frac{1}{n\,d}\sum_{i=1}^{n}\|\pi(s_i) - a_i\|^2,

with :math:`\pi` the policy the run evaluates (BCQ's and BEAR's pick among sampled
actions), and the fraction of the policy's action components beyond
:data:`SATURATED` in magnitude: a tanh policy driven to the bound :math:`\pm 1` by
its critic has almost no gradient left from either term of its loss, and stays.
When the run's loss holds a behaviour VAE (BCQ, BEAR, SPOT) it also prints
SPOT's estimate of :math:`-\log\hat\pi_\beta(a \mid s)`, the negative ELBO of
:func:`~prdc_torchrl.objectives.spot.vae_negative_elbo` (10 latent draws, the run's
:math:`\beta` for SPOT, else SPOT's default 0.5), averaged over the states, for three
actions: the policy's, the dataset's, and uniformly random ones. A VAE that tells data
from other actions rates the dataset's low and the random ones high; a policy rated
near the dataset's is one the regulariser sees as supported.

Run it on run directories of ``prdc-train`` or ``prdc-reproduce``::

    python examples/policy_support.py runs/reproduce/locomotion/hopper-medium-expert-v2/spot/seed_0

Each run is restored from its last checkpoint (:func:`~prdc_torchrl.experiments.job.restore_run`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from tensordict import TensorDict


SATURATED = 0.99
"""An action component beyond this magnitude counts as at the bound of [-1, 1]."""


def support(loss, policy, observation: torch.Tensor, action: torch.Tensor, *, seed: int) -> dict[str, float]:
    """The mse of the policy's actions to ``action``, their saturated fraction, and the VAE's
    negative ELBOs when it has one."""
    from prdc_torchrl.objectives import SPOTLoss
    from prdc_torchrl.objectives.spot import vae_negative_elbo

    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        acted = policy(TensorDict(observation=observation, batch_size=observation.shape[:1]))
        pi = acted.get(loss.tensor_keys.action)
        found = {
            "mse": (pi - action).pow(2).mean().item(),
            "saturated": (pi.abs() > SATURATED).float().mean().item(),
        }
        if getattr(loss, "vae_network", None) is None:
            return found
        beta = loss.beta if isinstance(loss, SPOTLoss) else 0.5
        uniform = torch.rand(action.shape, generator=generator) * 2 - 1
        torch.manual_seed(seed)
        with loss.vae_network_params.to_module(loss.vae_network):
            for name, candidate in (("policy", pi), ("dataset", action), ("uniform", uniform)):
                found[f"neg_elbo_{name}"] = vae_negative_elbo(
                    loss.vae_network, observation, candidate, beta=beta, num_samples=10
                ).mean().item()
    return found


def main(argv: list[str] | None = None) -> list[dict[str, float]]:
    from tensordict.nn import set_interaction_type
    from torchrl.envs.utils import ExplorationType

    from prdc_torchrl.experiments.job import acting_policy, restore_run

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", type=Path, nargs="+", metavar="run_dir")
    parser.add_argument("--states", type=int, default=4096, help="dataset states to compare at")
    parser.add_argument("--seed", type=int, default=0, help="draws the states and the random actions")
    args = parser.parse_args(argv)
    reports = []
    for run_dir in args.run_dirs:
        trainer, run = restore_run(run_dir)
        loss = trainer.loss_module
        buffer = trainer.dataset_buffer
        rows = torch.randint(len(buffer), (args.states,), generator=torch.Generator().manual_seed(args.seed))
        batch = buffer.storage[rows]
        with set_interaction_type(ExplorationType.DETERMINISTIC):
            found = support(loss, acting_policy(loss), batch.get("observation"),
                            batch.get(loss.tensor_keys.action), seed=args.seed)
        line = f"{run['algorithm']} on {run['task']}, seed {run['seed']}, step {trainer.collected_frames}: "
        line += f"mse(pi(s), a) {found['mse']:.4f}, {found['saturated']:.1%} of its action components at +-1"
        if "neg_elbo_policy" in found:
            line += (f"; VAE negative ELBO: policy {found['neg_elbo_policy']:.4f}, dataset "
                     f"{found['neg_elbo_dataset']:.4f}, uniform {found['neg_elbo_uniform']:.4f}")
        print(f"{line} ({len(rows)} dataset states)")
        reports.append(found)
    return reports


if __name__ == "__main__":
    main()
