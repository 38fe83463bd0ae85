r"""The PRDC loss: TD3+BC with the behaviour-cloning target replaced by a dataset neighbour."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torchrl.objectives import TD3BCLoss

from prdc_torchrl.objectives._common import policy_and_first_q, with_keys
from prdc_torchrl.objectives._torchrl import priority_weight

__all__ = ["NeighborSearch", "PRDCLoss", "search"]


class NeighborSearch(Protocol):
    """Anything with :meth:`NearestNeighborTransform.query`'s signature and output.

    ``query`` returns a TensorDict whose ``tensor_keys.action`` and
    ``tensor_keys.distance`` entries hold the neighbour action and the distance;
    ``index`` holds the batch rows' dataset positions when the batch has them.
    """

    tensor_keys: object

    def query(
        self, observation: torch.Tensor, action: torch.Tensor, index: torch.Tensor | None = None
    ) -> TensorDictBase:
        ...


@torch.compiler.disable
def search(
    neighbors: NeighborSearch,
    observation: torch.Tensor,
    action: torch.Tensor,
    index: torch.Tensor | None,
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""The neighbour actions and distances of ``neighbors.query``, outside any compiled graph.

    The exact search branches on data and changes its work from call to call, so
    :func:`torch.compile` runs it as one opaque eager step instead of tracing it
    (a compiled update breaks its graph here and nowhere else in this package).
    """
    found = neighbors.query(observation, action, index)
    keys = neighbors.tensor_keys
    return found.get(keys.action), found.get(keys.distance)


class PRDCLoss(TD3BCLoss):
    r"""PRDC (Ran et al., ICML 2023): TD3+BC whose behaviour-cloning target is a dataset neighbour.

    The critic loss is :class:`~torchrl.objectives.TD3BCLoss`'s. The actor loss, for
    the states :math:`s` of the batch and :math:`\hat a` the action of the dataset
    pair nearest to :math:`(\beta z(s)) \oplus \pi(s)`, is

    .. math::

        \mathcal{L}_\pi = -\lambda\, Q_1(s, \pi(s)) + \|\pi(s) - \hat a\|^2,
        \qquad \lambda = \frac{\alpha}{\operatorname{mean}|Q_1(s, \pi(s))|}
        \text{ (detached)}.

    The actor runs once; the search takes :math:`\pi(s)` detached and the gradient
    flows through :math:`\pi(s)` in both terms. Under :func:`torch.compile` the search
    is one opaque step (:func:`search`). ``forward`` returns both losses; the official
    order steps the critic every call and the actor and the targets
    (:class:`~torchrl.objectives.SoftUpdate`, ``tau=0.005``) every second call, as
    :class:`~prdc_torchrl.trainers.TD3Stepper` does.

    Where it departs from ``TD3BCLoss``'s defaults: ``loss_function="l2"``, the MSE
    of the official code (LAMDA-RL/PRDC, built on sfujim/TD3_BC ``TD3_BC.py``:
    ``F.mse_loss``) where TorchRL defaults to ``"smooth_l1"``. The other defaults are
    already the paper's (appendix, "Full hyper-parameters setting of PRDC"):
    ``alpha=2.5``, ``policy_noise=0.2``, ``noise_clip=0.5``, twin critics, target
    actor and critics. ``policy_noise`` and ``noise_clip`` are absolute, the official
    values times ``max_action``, so they are the paper's with actions in
    :math:`[-1, 1]`.

    Keys: like ``TD3BCLoss``'s, they follow the networks' ``in_keys``. The search's
    state is the actor's ``in_key`` (``tensor_keys.observation``; ``set_keys`` names
    another, and must when the actor reads several entries).

    Args:
        actor_network (TensorDictModule): the deterministic actor, writing
            ``tensor_keys.action``.
        qvalue_network (TensorDictModule): the Q network, duplicated
            ``num_qvalue_nets`` times, writing ``tensor_keys.state_action_value``.

    Keyword Args:
        neighbors (NeighborSearch): the search, usually the
            :class:`~prdc_torchrl.NearestNeighborTransform` attached to the dataset's
            replay buffer; its beta, normaliser, backend and k are part of this
            module's ``state_dict``.
        loss_function (str): the critic's distance. Defaults to ``"l2"``.
        **kwargs: every other keyword of :class:`~torchrl.objectives.TD3BCLoss`
            (``action_spec`` or ``bounds``, ``alpha``, ``policy_noise``, ...).

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.objectives import SoftUpdate
        >>> from prdc_torchrl.modules import make_actor, make_qvalue
        >>> from prdc_torchrl import NearestNeighborTransform
        >>> actor = make_actor(2, 1, normalizer=None, hidden=(8,))
        >>> critic = make_qvalue(2, 1, normalizer=None, hidden=(8,))
        >>> data = TensorDict(
        ...     observation=torch.randn(8, 2), action=torch.rand(8, 1) * 2 - 1,
        ...     next=TensorDict(observation=torch.randn(8, 2), reward=torch.ones(8, 1),
        ...         done=torch.zeros(8, 1, dtype=torch.bool),
        ...         terminated=torch.zeros(8, 1, dtype=torch.bool), batch_size=[8]),
        ...     batch_size=[8],
        ... )
        >>> neighbors = NearestNeighborTransform(beta=2.0).build(data)
        >>> loss = PRDCLoss(actor, critic, neighbors=neighbors, bounds=(-1.0, 1.0))
        >>> target_updater = SoftUpdate(loss, tau=0.005)
        >>> out = loss(data)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_actor', 'loss_qvalue']
    """

    @dataclass
    class _AcceptedKeys(TD3BCLoss._AcceptedKeys):
        """Maintains default values for all configurable tensordict keys.

        Adds to :class:`~torchrl.objectives.TD3BCLoss`'s keys:

        Attributes:
            observation (NestedKey): the state handed to the search. Defaults to the
                actor's ``in_key`` (``"observation"`` when it reads several).
            index (NestedKey): the batch rows' dataset positions, which
                :class:`~torchrl.data.TensorDictReplayBuffer` writes; the search may
                use them to skip work. Optional in the batch. Defaults to ``"index"``.
        """

        observation: NestedKey = "observation"
        index: NestedKey = "index"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = [
        "loss_actor",
        "loss_qvalue",
        "dc_loss",
        "lmbd",
        "nn_distance",
        "q_actor",
        "pred_value",
        "next_state_value",
        "target_value",
    ]

    def __init__(
        self,
        actor_network: TensorDictModule,
        qvalue_network: TensorDictModule,
        *,
        neighbors: NeighborSearch,
        loss_function: str = "l2",
        **kwargs,
    ) -> None:
        super().__init__(actor_network, qvalue_network, loss_function=loss_function, **kwargs)
        self.neighbors = neighbors
        actor_keys = list(self.actor_network.in_keys)
        if len(actor_keys) == 1:
            self.set_keys(observation=actor_keys[0])

    def _set_in_keys(self) -> None:
        super()._set_in_keys()
        self._in_keys = with_keys(self._in_keys, self.tensor_keys.observation, self.tensor_keys.index)

    def actor_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        r"""The PRDC actor loss, with only :math:`Q_1` evaluated (``TD3BCLoss``
        evaluates every critic and keeps the first: the same numbers).

        Returns:
            the differentiable loss and the detached ``dc_loss``, ``lmbd``,
            ``nn_distance`` (mean :math:`d^\beta_\mathcal{D}`) and ``q_actor`` (mean
            :math:`Q_1(s, \pi(s))`).
        """
        observation = tensordict.get(self.tensor_keys.observation, None)
        if observation is None:
            raise KeyError(
                f"{type(self).__name__}: the batch has no {self.tensor_keys.observation!r} "
                "entry, the state the neighbour search reads (tensor_keys.observation); its "
                f"entries are {', '.join(sorted(map(str, tensordict.keys(True, True))))}. Name the state "
                "entry with loss.set_keys(observation=...)."
            )
        weights = priority_weight(self, tensordict)
        action, q_actor = policy_and_first_q(self, tensordict)
        nn_action, distance = search(
            self.neighbors, observation, action.detach(),
            tensordict.get(self.tensor_keys.index, None),
        )
        dc_loss = torch.nn.functional.mse_loss(action, nn_action)
        lmbd = self.alpha / q_actor.abs().mean().detach()
        loss = self._reduce_loss(-lmbd * q_actor + dc_loss, tensordict=tensordict, weights=weights)
        return loss, {
            "dc_loss": dc_loss.detach(),
            "lmbd": lmbd,
            "nn_distance": distance.mean(),
            "q_actor": q_actor.detach().mean(),
        }
