r"""The private TorchRL members this package relies on, each named here and nowhere else.

TorchRL 0.15 has no public form of them. :data:`PRIVATE_MEMBERS` lists them, and
``tests/objectives/test_torchrl_private.py`` fails with the member's name if a TorchRL
release renames or removes one, or changes what it returns.
"""

from __future__ import annotations

import importlib

import torchrl
from tensordict import TensorDictBase

__all__ = ["PRIVATE_MEMBERS", "detached_qvalue_params", "priority_weight", "use_vmap", "vmap_func"]

#: ``(module, owner, attribute)``: every private TorchRL member used by this package.
PRIVATE_MEMBERS = (
    ("torchrl.objectives.utils", None, "_vmap_func"),
    ("torchrl.objectives", "TD3Loss", "_cached_detach_qvalue_network_params"),
    ("torchrl.objectives", "TD3BCLoss", "_cached_detach_qvalue_network_params"),
    ("torchrl.objectives", "LossModule", "_maybe_get_priority_weight"),
    ("torchrl.objectives", "TD3Loss", "_make_vmap"),
    ("torchrl.objectives", "TD3BCLoss", "_make_vmap"),
)


def member(module: str, owner: str | None, name: str):
    """The member ``module.owner.name``, or an ImportError that names it."""
    found = importlib.import_module(module)
    path = module if owner is None else f"{module}.{owner}"
    if owner is not None:
        found = getattr(found, owner)
    try:
        return getattr(found, name)
    except AttributeError:
        raise ImportError(
            f"prdc_torchrl uses {path}.{name}, which TorchRL {torchrl.__version__} does not "
            "have (it was written against TorchRL 0.15); see prdc_torchrl/objectives/_torchrl.py."
        ) from None


#: TorchRL's ``_vmap_func``: :func:`torch.vmap` over stacked parameters, or a Python
#: loop with ``pseudo_vmap=True``.
vmap_func = member(*PRIVATE_MEMBERS[0])


def detached_qvalue_params(loss) -> TensorDictBase:
    """The critics' parameters, detached and cached per step, of a TD3-family loss."""
    return loss._cached_detach_qvalue_network_params


def priority_weight(loss, tensordict: TensorDictBase):
    """The prioritized-replay weights of a batch, or ``None`` (TorchRL's own choice)."""
    return loss._maybe_get_priority_weight(tensordict)


def use_vmap(loss) -> None:
    """Makes a loss evaluate its critic ensemble with :func:`torch.vmap`, not a loop.

    The two give the same numbers. Under :func:`torch.compile` only vmap compiles
    once: TorchRL's loop (``deactivate_vmap=True``) edits a global pytree registry at
    every call, which fails a guard and recompiles every step.
    """
    if getattr(loss, "deactivate_vmap", False):
        loss.deactivate_vmap = False
        loss._make_vmap()
