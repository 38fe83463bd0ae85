r"""Why a PRDC run on lineworld goes left: the actor's force field at every (s, a).

PRDC's actor minimises :math:`-\lambda Q_1(s, a) + (a - \hat a(s, a))^2` at
:math:`a = \pi(s)`, where :math:`\hat a` is the action of the dataset pair nearest to
:math:`(\beta z(s), a)`. Its descent direction in the action,

.. math::

    f(s, a) = \lambda \, \partial_a Q_1(s, a) - 2\,(a - \hat a(s, a)),
    \qquad \lambda = \alpha / \operatorname{mean}_s |Q_1(s, \pi(s))|,

is what pushes :math:`\pi(s)` up or down. For every dataset state where the policy goes
left (:math:`\pi(s) < 0`), the script compares the per-state actor loss
:math:`L_s(a) = -\lambda Q_1(s, a) + (a - \hat a(s, a))^2` at :math:`\pi(s)` with its
minimum over :math:`a \ge 0`:

- *the loss prefers left*: no :math:`a \ge 0` has a lower loss, so the critic and the
  constraint together want the policy where it is;
- *held behind a barrier*: some :math:`a \ge 0` has a lower loss, but :math:`f \le 0`
  somewhere between :math:`\pi(s)` and 0, so gradient descent on the action cannot get
  there. The critic is trained on the dataset's actions only (:math:`\pm 1` on
  lineworld), so its slope between them is an interpolation, and the constraint pulls
  towards -1 with a force of up to 2 until :math:`a` crosses 0;
- *free to move right*: a lower loss at some :math:`a \ge 0` and :math:`f > 0` all the
  way to 0; such states are still turning.

Run it on a finished ``prdc-train`` run directory of a lineworld task::

    python examples/lineworld_diagnosis.py runs/lineworld-hard/prdc/seed_0

It also reads the runs of ``prdc-reproduce lineworld``. It restores the run's last
checkpoint (it adds ``force.png`` to the directory and changes nothing else), prints
the summary and writes ``<run>/force.png``: the sign of :math:`f` over states and actions,
with :math:`\pi(s)` drawn over it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from tensordict import TensorDict

ACTIONS = torch.linspace(-1.0, 1.0, 81)


def load_run(run_dir: Path) -> tuple:
    """The PRDC run's trainer restored from its checkpoint, and its ``run.json``."""
    from prdc_torchrl.experiments.job import restore_run

    trainer, run = restore_run(run_dir)
    if run["algorithm"] != "prdc":
        raise ValueError(f"{run_dir} is a {run['algorithm']} run; the force field is PRDC's.")
    return trainer, run


def force_field(loss, states: torch.Tensor) -> dict[str, torch.Tensor]:
    r"""The policy, :math:`\lambda`, and :math:`f` and :math:`L_s(a)` on ``states x ACTIONS``."""
    from prdc_torchrl.experiments.job import policy_function

    keys = loss.tensor_keys
    policy = policy_function(loss.actor_network)(states)
    grid_states = states.repeat_interleave(len(ACTIONS), 0)
    grid_actions = ACTIONS.repeat(len(states)).unsqueeze(-1).requires_grad_(True)

    def q1(observation, action):
        td = TensorDict({keys.observation: observation, keys.action: action}, batch_size=action.shape[:1])
        with loss.qvalue_network_params[0].to_module(loss.qvalue_network):
            return loss.qvalue_network(td).get(keys.state_action_value).squeeze(-1)

    with torch.no_grad():
        lmbd = loss.alpha / q1(states, policy).abs().mean()
    q = q1(grid_states, grid_actions)
    (dq_da,) = torch.autograd.grad(q.sum(), grid_actions)
    found = loss.neighbors.query(grid_states, grid_actions.detach())
    nn_action = found.get(loss.neighbors.tensor_keys.action)
    actions = grid_actions.detach()
    shape = (len(states), len(ACTIONS))
    return {
        "policy": policy.squeeze(-1),
        "lmbd": lmbd,
        "force": (lmbd * dq_da - 2.0 * (actions - nn_action)).squeeze(-1).reshape(shape),
        "actor_loss": (-lmbd * q.detach() + (actions - nn_action).pow(2).squeeze(-1)).reshape(shape),
    }


def classify(field: dict[str, torch.Tensor]) -> dict[str, list[int]]:
    """Sorts the rows where the policy goes left; see the module docstring."""
    found = {"prefers_left": [], "held": [], "moving_right": []}
    right = ACTIONS >= 0
    for row, action in enumerate(field["policy"].tolist()):
        if action >= 0:
            continue
        # The loss at pi(s) itself, from the grid point nearest to it.
        here = field["actor_loss"][row, (ACTIONS - action).abs().argmin()]
        path = (ACTIONS >= action) & ~right
        if field["actor_loss"][row, right].min() >= here:
            found["prefers_left"].append(row)
        elif (field["force"][row, path] <= 0).any():
            found["held"].append(row)
        else:
            found["moving_right"].append(row)
    return found


def plot(field, states, path: Path, title: str) -> None:
    from matplotlib.figure import Figure

    figure = Figure(figsize=(7, 3.6), layout="constrained")
    axis = figure.subplots()
    extent = (float(states[0]), float(states[-1]), -1.0, 1.0)
    image = axis.imshow(
        field["force"].sign().T.numpy(), origin="lower", aspect="auto", extent=extent,
        cmap="coolwarm_r", vmin=-1, vmax=1, interpolation="nearest",
    )
    axis.plot(states.squeeze(-1).tolist(), field["policy"].tolist(), color="black", lw=1.5, label="π(s)")
    axis.set_xlabel("state")
    axis.set_ylabel("action")
    axis.set_title(title, fontsize=9)
    colorbar = figure.colorbar(image, ax=axis, ticks=[-1, 1])
    colorbar.ax.set_yticklabels(["pushed down", "pushed up"])
    axis.legend(loc="lower right", fontsize=8)
    figure.savefig(path, dpi=90)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    args = parser.parse_args(argv)
    trainer, run = load_run(args.run_dir)
    loss = trainer.loss_module
    states = trainer.dataset_buffer.storage[0 : len(trainer.dataset_buffer)].get(
        loss.tensor_keys.observation
    ).unique(dim=0)
    field = force_field(loss, states)
    found = classify(field)
    left = int((field["policy"] < 0).sum())
    print(
        f"{args.run_dir} at step {trainer.collected_frames}: lambda {float(field['lmbd']):.3f}; "
        f"the policy goes left at {left} of {len(states)} dataset states"
    )
    print(f"  the loss prefers left: {len(found['prefers_left'])} states")
    print(f"  held behind a barrier: {len(found['held'])} states")
    print(f"  free to move right: {len(found['moving_right'])} states")
    title = f"PRDC actor's push on {run['task']}, seed {run['seed']}, step {trainer.collected_frames}"
    plot(field, states, args.run_dir / "force.png", title)
    print(f"force field: {args.run_dir / 'force.png'}")
    return found


if __name__ == "__main__":
    main()
