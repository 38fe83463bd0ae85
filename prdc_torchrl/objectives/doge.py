r"""DOGE (Li et al., "When Data Geometry Meets Deep Function: Generalizing Offline
Reinforcement Learning", ICLR 2023) as a TorchRL loss module; TorchRL ships none.

Its distance network is :func:`~prdc_torchrl.modules.doge.make_distance_network`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import dispatch, TensorDictModule
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.objectives import TD3Loss

from prdc_torchrl.objectives._common import TD3QValueLoss, policy_and_first_q, with_keys
from prdc_torchrl.objectives._torchrl import priority_weight

__all__ = ["DOGELoss"]


class DOGELoss(TD3QValueLoss, TD3Loss):
    r"""DOGE loss: TD3 whose actor is constrained by a learned distance to the data.

    Three networks are trained besides the multiplier :math:`\lambda`:

    - the critic, with exactly :class:`~torchrl.objectives.TD3Loss`'s ``value_loss``
      (twin Q, clipped double-Q target, target policy smoothing), which is the
      ``train_Q_pi`` of Facebear-ljx/DOGE, ``RL_algos/doge.py``;
    - the state-conditioned distance function :math:`g`, regressed onto the distance
      from uniformly drawn actions to the dataset action of the same state
      (:meth:`distance_loss`):

      .. math::

          \mathcal{L}_g = \operatorname{mean}_{(s, a) \in \mathcal{B}}\
          \frac{1}{N}\sum_{j=1}^{N}\big(g(s, \hat a_j) - \|\hat a_j - a\|_2\big)^2,
          \qquad \hat a_j \sim \mathcal{U}\big([c - \kappa h,\ c + \kappa h]\big),

      with :math:`c` and :math:`h` the centre and half-width of the action box and
      :math:`\kappa = 1.5`, i.e. :math:`\mathcal{U}([-1.5, 1.5]^d)` for the official
      box :math:`[-1, 1]^d`;
    - the actor, with the TD3+BC-normalised Q term and the Lagrangian of the
      constraint :math:`\Delta \le G` (:meth:`actor_loss`):

      .. math::

          \Delta = \operatorname{mean}_{s \in \mathcal{B}}
          \big[g(s, \pi(s)) - g(s, a)\big], \qquad
          \mathcal{L}_\pi = -\frac{\alpha}{\operatorname{mean}|Q_1(s, \pi(s))|}
          \operatorname{mean} Q_1(s, \pi(s)) + \lambda\,(\Delta - G),

      with :math:`g(s, a)`, the normaliser and :math:`\lambda` detached. The threshold
      is thus relative: :math:`g` at the policy's action must not exceed, on average,
      :math:`g` at the dataset's action plus :math:`G` (``lmbda_thre = 0``
      officially);
    - the multiplier, by the official dual step
      :math:`\lambda \leftarrow \operatorname{clip}(\lambda + \eta\lambda(\Delta - G),
      \lambda_{min}, \lambda_{max})` with :math:`\eta = 3\cdot10^{-4}`
      (``auto_lmbda_update``). That step is plain gradient descent with step
      :math:`\eta` on

      .. math::

          \mathcal{L}_\lambda = -\tfrac{1}{2}\lambda^2\,(\Delta - G)
          \quad (\Delta \text{ detached}),

      so :meth:`lmbda_loss` reproduces it with ``torch.optim.SGD([loss.lmbda],
      lr=3e-4)``; an adaptive optimiser (Adam) would change the dynamics. The clip is
      applied before every use of :math:`\lambda`.

    :class:`~prdc_torchrl.trainers.DOGEStepper` steps them in the official order
    (Facebear-ljx/DOGE ``RL_algos/doge.py``, ``learn``); ``forward`` evaluates the four
    losses at the same parameters. The official schedule and where this module departs
    from the official code are in ``docs/hyperparameters.md``.

    Args:
        actor_network (TensorDictModule): the deterministic actor; it reads the
            observation and writes ``tensor_keys.action``.
        qvalue_network (TensorDictModule or list of TensorDictModule): the Q network,
            duplicated ``num_qvalue_nets`` times (TD3's twin critic by default).
        distance_network (TensorDictModule): :math:`g`; it reads the observation and
            ``tensor_keys.action`` and writes ``tensor_keys.distance``.

    Keyword Args:
        alpha (float, optional): the Q weight :math:`\alpha`. Defaults to ``7.5``
            (Facebear-ljx/DOGE, ``train_distance_mujoco.py``, ``--alpha``);
            ``run_d4rl.sh`` uses ``17.5`` for hopper-medium, hopper-medium-replay and
            the random datasets, ``train_distance_antmaze.py`` defaults to ``5``.
        num_negatives (int, optional): the negatives :math:`N` per state. Defaults to
            ``20`` (``train_distance_mujoco.py`` and ``train_distance_antmaze.py``,
            ``--negative_samples``; the class default 256 is overridden by both).
        negative_scale (float, optional): :math:`\kappa`. Defaults to ``1.5``
            (``Network/Actor_Critic_net.py``, ``Distance.linear_distance``).
        lmbda_init (float, optional): the initial :math:`\lambda`. Defaults to ``5.0``
            (``train_distance_mujoco.py``, ``--initial_lmbda``; ``1.0`` on AntMaze).
        lmbda_bounds (tuple of float, optional): :math:`(\lambda_{min},
            \lambda_{max})`. Defaults to ``(1.0, 100.0)`` (both scripts'
            ``--lmbda_min 1``; ``lmbda_max=100.`` of ``RL_algos/doge.py``).
        constraint_threshold (float, optional): :math:`G`, added to the mean distance
            of the dataset actions. Defaults to ``0.0`` (``RL_algos/doge.py``,
            ``lmbda_thre=0.``).
        loss_function (str, optional): the critic's distance. Defaults to ``"l2"``,
            the ``nn.MSELoss`` of ``RL_algos/doge.py`` (TorchRL's default is
            ``"smooth_l1"``).
        **kwargs: every other keyword argument of :class:`~torchrl.objectives.TD3Loss`
            (``bounds`` or ``action_spec``, ``num_qvalue_nets=2``,
            ``policy_noise=0.2``, ``noise_clip=0.5``, ...); TorchRL's defaults of
            these three are those of ``RL_algos/doge.py``, whose action bound is 1.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.objectives import SoftUpdate
        >>> from prdc_torchrl.modules import make_actor, make_qvalue
        >>> from prdc_torchrl.modules.doge import make_distance_network
        >>> actor = make_actor(2, 1, normalizer=None, hidden=(8,))
        >>> critic = make_qvalue(2, 1, normalizer=None, hidden=(8,))
        >>> distance = make_distance_network(2, 1, normalizer=None, hidden=(8,))
        >>> loss = DOGELoss(actor, critic, distance, bounds=(-1.0, 1.0))
        >>> target_updater = SoftUpdate(loss, tau=0.005)
        >>> data = TensorDict(
        ...     observation=torch.randn(8, 2), action=torch.rand(8, 1) * 2 - 1,
        ...     next=TensorDict(observation=torch.randn(8, 2), reward=torch.ones(8, 1),
        ...         done=torch.zeros(8, 1, dtype=torch.bool),
        ...         terminated=torch.zeros(8, 1, dtype=torch.bool), batch_size=[8]),
        ...     batch_size=[8],
        ... )
        >>> dual = torch.optim.SGD([loss.lmbda], lr=3e-4)
        >>> lmbda_loss, meta = loss.lmbda_loss(data)
        >>> lmbda_loss.backward(); dual.step()
        >>> out = loss(data)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_actor', 'loss_distance', 'loss_lmbda', 'loss_qvalue']
    """

    @dataclass
    class _AcceptedKeys(TD3Loss._AcceptedKeys):
        """Maintains default values for all configurable tensordict keys.

        Adds to :class:`~torchrl.objectives.TD3Loss`'s keys (``action``,
        ``state_action_value``, ``priority``, ``reward``, ``done``, ``terminated``,
        ``priority_weight``; ``action`` is the dataset action, also the key the actor
        writes and the Q and distance networks read):

        Attributes:
            distance (NestedKey): where the distance network writes :math:`g(s, a)`.
                Defaults to ``"distance"``.
        """

        distance: NestedKey = "distance"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = [
        "loss_actor",
        "loss_qvalue",
        "loss_distance",
        "loss_lmbda",
        "lmbda",
        "constraint",
        "distance_actor",
        "distance_data",
        "distance_target",
        "q_actor",
        "q_weight",
        "pred_value",
        "next_state_value",
        "target_value",
    ]

    distance_network: TensorDictModule
    distance_network_params: TensorDictParams
    target_distance_network_params: TensorDictParams

    def __init__(
        self,
        actor_network: TensorDictModule,
        qvalue_network: TensorDictModule | list[TensorDictModule],
        distance_network: TensorDictModule,
        *,
        alpha: float = 7.5,
        num_negatives: int = 20,
        negative_scale: float = 1.5,
        lmbda_init: float = 5.0,
        lmbda_bounds: tuple[float, float] = (1.0, 100.0),
        constraint_threshold: float = 0.0,
        loss_function: str = "l2",
        **kwargs,
    ) -> None:
        if num_negatives < 1:
            raise ValueError(f"num_negatives must be at least 1, got {num_negatives}.")
        if not lmbda_bounds[0] <= lmbda_init <= lmbda_bounds[1]:
            raise ValueError(f"lmbda_init={lmbda_init} is outside lmbda_bounds={lmbda_bounds}.")
        super().__init__(actor_network, qvalue_network, loss_function=loss_function, **kwargs)
        self.convert_to_functional(distance_network, "distance_network")
        self.alpha = alpha
        self.num_negatives = num_negatives
        self.negative_scale = negative_scale
        self.lmbda_bounds = tuple(lmbda_bounds)
        self.constraint_threshold = constraint_threshold
        self.lmbda = nn.Parameter(
            torch.tensor(float(lmbda_init), device=self.max_action.device)
        )

    def _set_in_keys(self) -> None:
        super()._set_in_keys()
        self._in_keys = with_keys(self._in_keys, *map(unravel_key, self.distance_network.in_keys))

    def _clamped_lmbda(self) -> torch.Tensor:
        # The official code clips right after the dual step; clipping before every use
        # hands the same value to all the losses of one call. Clipping through ``.data``
        # leaves the autograd version counter alone, so graphs built earlier in the same
        # call stay valid; the value only changes after an optimiser step, which has
        # already invalidated them.
        self.lmbda.data.clamp_(*self.lmbda_bounds)
        return self.lmbda

    def _distance(
        self, tensordict: TensorDictBase, action: torch.Tensor, params: TensorDictBase
    ) -> torch.Tensor:
        r""":math:`g(s, a)` of shape ``action.shape[:-1]``; ``action`` may lead with extra dims."""
        action_key = unravel_key(self.tensor_keys.action)
        keys = [k for k in self.distance_network.in_keys if unravel_key(k) != action_key]
        inputs = tensordict.select(*keys, strict=False)
        if action.shape[:-1] != inputs.batch_size:
            inputs = inputs.expand(action.shape[:-1])
        inputs.set(action_key, action)
        with params.to_module(self.distance_network, preserve_module_state=False):
            return self.distance_network(inputs).get(self.tensor_keys.distance).squeeze(-1)

    @torch.no_grad()
    def policy_action(self, tensordict: TensorDictBase) -> torch.Tensor:
        r""":math:`\pi(s)` with the current actor parameters, without gradient."""
        actor_td = tensordict.select(*self.actor_network.in_keys, strict=False)
        with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
            return self.actor_network(actor_td).get(self.tensor_keys.action)

    def sample_negative_actions(self, action: torch.Tensor) -> torch.Tensor:
        r"""``num_negatives`` uniform draws per row, of shape ``[num_negatives, *action.shape]``.

        They are uniform on the action box enlarged ``negative_scale`` times about its
        centre, so that :math:`g` also learns how far actions outside the box are.
        """
        center = (self.max_action + self.min_action) / 2
        half_width = (self.max_action - self.min_action) / 2
        unit = torch.rand(
            self.num_negatives, *action.shape, device=action.device, dtype=action.dtype
        )
        return center + self.negative_scale * half_width * (2 * unit - 1)

    def distance_loss(
        self, tensordict: TensorDictBase, negative_action: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        r"""The regression of :math:`g` onto the distances of the negatives (:math:`\mathcal{L}_g`).

        Args:
            tensordict (TensorDictBase): the batch.
            negative_action (torch.Tensor, optional): the negatives, of shape
                ``[N, *batch, action_dim]``; drawn with
                :meth:`sample_negative_actions` when omitted.

        Returns:
            The loss and a dict of detached means ``distance_target``
            (:math:`\|\hat a_j - a\|`) and ``distance_negative``
            (:math:`g(s, \hat a_j)`).
        """
        action = tensordict.get(self.tensor_keys.action)
        if negative_action is None:
            negative_action = self.sample_negative_actions(action)
        target = (negative_action - action).norm(dim=-1).detach()
        pred = self._distance(tensordict, negative_action, self.distance_network_params)
        loss = self._reduce_loss((pred - target).pow(2).mean(0), tensordict)
        return loss, {
            "distance_target": self._reduce_loss(target.mean(0), tensordict, reduction="mean"),
            "distance_negative": self._reduce_loss(
                pred.detach().mean(0), tensordict, reduction="mean"
            ),
        }

    def _constraint(self, tensordict: TensorDictBase, policy_action: torch.Tensor) -> tuple[
        torch.Tensor, torch.Tensor
    ]:
        r"""Per row, :math:`g(s, \pi(s)) - g(s, a)` and :math:`g(s, a)` (detached)."""
        params = self.distance_network_params.detach()
        distance_actor = self._distance(tensordict, policy_action, params)
        with torch.no_grad():
            distance_data = self._distance(
                tensordict, tensordict.get(self.tensor_keys.action), params
            )
        return distance_actor - distance_data, distance_data

    def actor_loss(
        self, tensordict: TensorDictBase
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        r"""The DOGE actor loss :math:`\mathcal{L}_\pi` (see the class docstring).

        Only :math:`Q_1`, the critic the official loss uses, is evaluated.

        Returns:
            The differentiable loss and a dict of detached diagnostics: the per-row
            ``constraint`` :math:`g(s, \pi(s)) - g(s, a)` (shape ``batch``, what
            :meth:`lmbda_loss` needs) and the batch means ``distance_actor``,
            ``distance_data`` and ``q_actor``, and ``q_weight``
            (:math:`\alpha / \operatorname{mean}|Q_1|`).
        """
        weights = priority_weight(self, tensordict)
        policy_action, q_actor = policy_and_first_q(self, tensordict)
        q_weight = self.alpha / q_actor.abs().mean().detach()
        constraint, distance_data = self._constraint(tensordict, policy_action)
        lmbda = self._clamped_lmbda().detach()
        loss = self._reduce_loss(
            -q_weight * q_actor + lmbda * (constraint - self.constraint_threshold),
            tensordict=tensordict,
            weights=weights,
        )

        def mean(value: torch.Tensor) -> torch.Tensor:
            return self._reduce_loss(value.detach(), tensordict, reduction="mean")

        return loss, {
            "constraint": constraint.detach(),
            "distance_actor": mean(constraint + distance_data),
            "distance_data": mean(distance_data),
            "q_actor": mean(q_actor),
            "q_weight": q_weight,
        }

    def _lmbda_loss(self, constraint: torch.Tensor, tensordict: TensorDictBase) -> torch.Tensor:
        lmbda = self._clamped_lmbda()
        loss = -0.5 * lmbda.pow(2) * (constraint.detach() - self.constraint_threshold)
        return self._reduce_loss(loss, tensordict)

    def lmbda_loss(
        self, tensordict: TensorDictBase
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        r"""The multiplier's loss :math:`\mathcal{L}_\lambda`; only :math:`\lambda` gets a gradient.

        :math:`\Delta` is computed here with the current actor and distance network,
        without gradient, so that the multiplier can be stepped before the actor, as
        the official code does.

        Returns:
            The loss and a dict with the detached ``constraint`` (:math:`\Delta`) and
            ``lmbda`` (:math:`\lambda` before the step).
        """
        with torch.no_grad():
            constraint, _ = self._constraint(tensordict, self.policy_action(tensordict))
        loss = self._lmbda_loss(constraint, tensordict)
        return loss, {
            "constraint": self._reduce_loss(constraint, tensordict, reduction="mean"),
            "lmbda": self.lmbda.detach().clone(),
        }

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        r"""Computes the four losses and the diagnostics for one batch.

        Returns:
            A TensorDict with ``loss_qvalue``, ``loss_distance``, ``loss_actor`` and
            ``loss_lmbda``, and the detached ``lmbda``, ``q_weight`` and batch means
            ``constraint``, ``distance_actor``, ``distance_data``,
            ``distance_target``, ``q_actor``, ``pred_value``, ``next_state_value`` and
            ``target_value``.
        """
        loss_qvalue, value_meta = self.qvalue_loss(tensordict)
        loss_distance, distance_meta = self.distance_loss(tensordict)
        loss_actor, actor_meta = self.actor_loss(tensordict)
        constraint = actor_meta.pop("constraint")
        return TensorDict(
            loss_actor=loss_actor,
            loss_qvalue=loss_qvalue,
            loss_distance=loss_distance,
            loss_lmbda=self._lmbda_loss(constraint, tensordict),
            lmbda=self.lmbda.detach().clone(),
            constraint=self._reduce_loss(constraint, tensordict, reduction="mean"),
            distance_target=distance_meta["distance_target"],
            **actor_meta,
            **{
                key: value_meta[key].mean()
                for key in ("pred_value", "next_state_value", "target_value")
            },
        )
