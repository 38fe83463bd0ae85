r"""AWAC (Nair et al., "Accelerating Online Reinforcement Learning with Offline
Datasets", 2020) as a TorchRL loss module, in the variant of CORL
(tinkoff-ai/CORL, ``algorithms/offline/awac.py``), whose D4RL scores the PRDC paper
reports.

Its actor is :func:`~prdc_torchrl.modules.awac.make_awac_actor`.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import (
    dispatch,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
    TensorDictModuleBase,
)

from prdc_torchrl.objectives._common import TwinCriticLoss

__all__ = ["AWACLoss", "AWACPolicy", "awac_weights"]


def awac_weights(
    advantage: torch.Tensor, awac_lambda: float = 1.0, exp_adv_max: float = 100.0
) -> torch.Tensor:
    r"""CORL's AWAC weights :math:`\min(\exp(A / \lambda), w_\max)`.

    Clipped from above only and not normalised over the batch, as in
    tinkoff-ai/CORL, ``algorithms/offline/awac.py`` (``torch.clamp_max`` of the
    exponential). An overflowing exponential is clipped too, so a weight is never
    infinite.

    Args:
        advantage (torch.Tensor): the advantages :math:`A(s, a)`.
        awac_lambda (float, optional): the temperature :math:`\lambda`. Defaults to
            ``1.0`` (CORL's ``TrainConfig.awac_lambda``).
        exp_adv_max (float, optional): the clip :math:`w_\max`. Defaults to
            ``100.0`` (CORL's ``AdvantageWeightedActorCritic(exp_adv_max=100.0)``).

    Examples:
        >>> awac_weights(torch.tensor([0.0, 1000.0, -float("inf")]))
        tensor([  1., 100.,   0.])
    """
    return torch.clamp_max(torch.exp(advantage / awac_lambda), exp_adv_max)


class AWACLoss(TwinCriticLoss):
    r"""AWAC (Nair et al., 2020) in CORL's offline variant, as a TorchRL loss module.

    Two losses, one per optimiser: the twin critics :math:`Q_{\theta_e}` (with
    targets :math:`Q_{\theta'_e}`) and the Gaussian actor :math:`\pi`. Every
    action sampled from :math:`\pi` for a critic is clamped to the action box,
    :math:`\hat a = \operatorname{clip}(a),\ a \sim \pi(\cdot \mid s)`.

    *Critic.* With :math:`\hat a' \sim \pi(\cdot \mid s')` from the *current*
    actor (CORL has no target actor),

    .. math::

        y = r + \gamma (1 - \text{terminated}) \min_e Q_{\theta'_e}(s', \hat a'),
        \qquad
        \mathcal{L}_Q = \sum_e \big(Q_{\theta_e}(s, a) - y\big)^2,

    averaged over the batch, :math:`\gamma` being the TD(0) estimator's
    (:meth:`make_value_estimator`).

    *Actor.* Over the dataset pairs :math:`(s, a)`, with the current critics and
    one sample :math:`\hat a_\pi \sim \pi(\cdot \mid s)`,

    .. math::

        A(s, a) = \min_e Q_{\theta_e}(s, a) - \min_e Q_{\theta_e}(s, \hat a_\pi),
        \qquad
        w = \min\big(e^{A(s, a) / \lambda},\ w_\max\big),
        \qquad
        \mathcal{L}_\pi = -\,\operatorname{sg}[w] \log \pi(a \mid s),

    averaged over the batch (:func:`awac_weights`: clipped from above, not
    normalised). The critic loss reaches only the critics and the actor loss
    only the actor.

    :class:`~prdc_torchrl.trainers.AWACStepper` steps the critics, then the actor, then
    the :class:`~torchrl.objectives.SoftUpdate` of the critic targets (``tau=0.005``),
    in CORL's order (``AdvantageWeightedActorCritic.update``). CORL's schedule and where
    this module departs from CORL are in ``docs/hyperparameters.md``.

    Args:
        actor_network (ProbabilisticTensorDictSequential): the policy, e.g.
            :func:`~prdc_torchrl.modules.awac.make_awac_actor`. The loss calls its
            ``get_dist``; ``log_prob`` of the dataset action must be the joint
            log-density (an :class:`~torchrl.modules.IndependentNormal`; a per-
            dimension one is summed over the last dimension).
        qvalue_network (TensorDictModule or list of TensorDictModule): one Q
            network reading the observation entries and ``tensor_keys.action`` and
            writing ``tensor_keys.state_action_value`` (``[..., 1]``). A single
            module is duplicated ``num_qvalue_nets`` times with resampled weights
            (TorchRL's convention); a list is stacked as is.

    Keyword Args:
        num_qvalue_nets (int, optional): the number of critics. Defaults to ``2``
            (CORL's ``critic_1``, ``critic_2``).
        awac_lambda (float, optional): the temperature :math:`\lambda`. Defaults to
            ``1.0`` (CORL's ``TrainConfig.awac_lambda``). CORL's D4RL configs
            (``configs/offline/awac/...``) use ``0.3333`` on every HalfCheetah,
            Hopper and Walker2d dataset and ``0.1`` on AntMaze, Adroit (pen, door,
            hammer, relocate) and Maze2d.
        exp_adv_max (float, optional): the weight clip :math:`w_\max`. Defaults to
            ``100.0`` (CORL's ``AdvantageWeightedActorCritic``).
        action_low (float or torch.Tensor, optional): the lower bound sampled
            actions are clamped to. Defaults to ``-1.0`` (CORL's
            ``Actor(min_action=-1.0)``).
        action_high (float or torch.Tensor, optional): the upper bound. Defaults to
            ``1.0`` (CORL's ``Actor(max_action=1.0)``).
        loss_function (str, optional): the critic regression loss. Defaults to
            ``"l2"`` (CORL's ``mse_loss``).
        reduction (str, optional): ``"mean"`` (default), ``"sum"`` or ``"none"``
            over the batch for the two losses; diagnostics are batch means.
        deactivate_vmap (bool, optional): evaluate the critics in a Python loop
            instead of :func:`torch.vmap`. Defaults to ``False``.

    Examples:
        >>> from torchrl.objectives import SoftUpdate
        >>> from prdc_torchrl.modules import make_qvalue
        >>> from prdc_torchrl.modules.awac import make_awac_actor
        >>> actor = make_awac_actor(3, 2, normalizer=None, num_cells=(8,))
        >>> critic = make_qvalue(3, 2, normalizer=None, hidden=(8,))
        >>> loss = AWACLoss(actor, critic, awac_lambda=0.3333)
        >>> target_updater = SoftUpdate(loss, tau=0.005)
        >>> data = TensorDict(
        ...     observation=torch.randn(8, 3), action=torch.rand(8, 2) * 2 - 1,
        ...     next=TensorDict(observation=torch.randn(8, 3), reward=torch.ones(8, 1),
        ...         done=torch.zeros(8, 1, dtype=torch.bool),
        ...         terminated=torch.zeros(8, 1, dtype=torch.bool), batch_size=[8]),
        ...     batch_size=[8],
        ... )
        >>> sorted(k for k in loss(data).keys() if k.startswith("loss_"))
        ['loss_actor', 'loss_qvalue']
        >>> loss.policy()(data.exclude("action"))["action"].shape
        torch.Size([8, 2])
    """

    out_keys = [
        "loss_qvalue",
        "loss_actor",
        "pred_value",
        "target_value",
        "advantage",
        "weights",
        "log_prob",
    ]

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        qvalue_network: TensorDictModule | list[TensorDictModule],
        *,
        num_qvalue_nets: int = 2,
        awac_lambda: float = 1.0,
        exp_adv_max: float = 100.0,
        action_low: float | torch.Tensor = -1.0,
        action_high: float | torch.Tensor = 1.0,
        loss_function: str = "l2",
        reduction: str | None = None,
        deactivate_vmap: bool = False,
    ) -> None:
        super().__init__()
        # CORL has no target actor: the critic target samples the current policy.
        self.convert_to_functional(actor_network, "actor_network")
        self._init_critics(
            qvalue_network, num_qvalue_nets, create_target_params=True,
            loss_function=loss_function, reduction=reduction, deactivate_vmap=deactivate_vmap,
        )
        self.awac_lambda = awac_lambda
        self.exp_adv_max = exp_adv_max
        low = torch.as_tensor(action_low, dtype=torch.get_default_dtype())
        high = torch.as_tensor(action_high, dtype=torch.get_default_dtype())
        if (low >= high).any():
            raise ValueError("action_low must be strictly lower than action_high.")
        self.register_buffer("action_low", low.clone())
        self.register_buffer("action_high", high.clone())

    def _dist(self, tensordict: TensorDictBase):
        # Must run with the wanted parameters swapped into ``self.actor_network``.
        return self.actor_network.get_dist(
            tensordict.select(*self.actor_network.in_keys, strict=False)
        )

    @torch.no_grad()
    def policy_sample(self, tensordict: TensorDictBase) -> torch.Tensor:
        r"""One action :math:`\operatorname{clip}(a),\ a \sim \pi(\cdot \mid s)` per state.

        Drawn from the current actor, without gradient, clamped to
        ``[action_low, action_high]`` as CORL's ``Actor.forward``.
        """
        with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
            dist = self._dist(tensordict)
        action = dist.rsample() if dist.has_rsample else dist.sample()
        return torch.maximum(torch.minimum(action, self.action_high), self.action_low)

    def qvalue_loss(
        self, tensordict: TensorDictBase
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        r"""The critics' TD(0) loss against the clipped double-Q target.

        Returns:
            The loss and the detached ``"pred_value"`` (``[num_qvalue_nets, *batch]``)
            and ``"target_value"`` (``batch``).
        """
        with torch.no_grad():
            next_td = tensordict.get("next")
            next_q = self._ensemble_q(
                next_td, self.policy_sample(next_td), self.target_qvalue_network_params
            )
        return self.critic_loss(tensordict, next_q.min(0).values)

    def actor_loss(
        self, tensordict: TensorDictBase
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        r"""The advantage-weighted log-likelihood of the dataset actions.

        Returns:
            The loss and a dictionary with the detached per-sample
            ``"advantage"``, ``"weights"`` and ``"log_prob"``.
        """
        action = tensordict.get(self.tensor_keys.action)
        with torch.no_grad():
            policy_action = self.policy_sample(tensordict)
            params = self.qvalue_network_params
            value = self._ensemble_q(tensordict, policy_action, params).min(0).values
            q_data = self._ensemble_q(tensordict, action, params).min(0).values
            advantage = q_data - value
            weights = awac_weights(advantage, self.awac_lambda, self.exp_adv_max)
        with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
            log_prob = self._dist(tensordict).log_prob(action)
        if log_prob.shape == action.shape:
            log_prob = log_prob.sum(-1)
        loss = self._reduce_loss(-weights * log_prob, tensordict)
        metadata = {"advantage": advantage, "weights": weights, "log_prob": log_prob.detach()}
        return loss, metadata

    def policy(self) -> AWACPolicy:
        r"""The acting policy, always with this loss's current actor parameters."""
        return AWACPolicy(self)

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        r"""Computes both losses and the diagnostics for one batch.

        Both use the parameters as they are now; a stepper that follows CORL's
        order calls :meth:`qvalue_loss` and :meth:`actor_loss` one after the other
        instead, stepping in between.

        Returns:
            A TensorDict with ``loss_qvalue`` and ``loss_actor`` and the detached
            batch means ``pred_value``, ``target_value``, ``advantage``,
            ``weights`` and ``log_prob``.
        """
        loss_qvalue, q_metadata = self.qvalue_loss(tensordict)
        loss_actor, actor_metadata = self.actor_loss(tensordict)
        diagnostics = {**q_metadata, **actor_metadata}
        return TensorDict(
            loss_qvalue=loss_qvalue,
            loss_actor=loss_actor,
            **{
                name: self._reduce_loss(value, tensordict, reduction="mean")
                for name, value in diagnostics.items()
            },
        )


class AWACPolicy(TensorDictModuleBase):
    r"""The actor of an :class:`AWACLoss`, run with the loss's current parameters.

    The parameters are swapped into the actor at every call. Under
    :func:`~tensordict.nn.set_exploration_type` ``DETERMINISTIC`` (the
    evaluator's) it writes the mean, unclamped, as CORL evaluates; under
    ``RANDOM`` a sample.

    Args:
        loss (AWACLoss): the loss whose actor and parameters act.
    """

    def __init__(self, loss: AWACLoss) -> None:
        super().__init__()
        self.loss = loss
        self.in_keys = list(loss.actor_network.in_keys)
        self.out_keys = list(loss.actor_network.out_keys)

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        loss = self.loss
        with loss.actor_network_params.to_module(loss.actor_network, preserve_module_state=False):
            return loss.actor_network(tensordict)
