r"""What the hand-written losses share: the TD3 family's actor step and the twin-critic
plumbing of the losses built on :class:`~torchrl.objectives.LossModule` directly."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.objectives import LossModule
from torchrl.objectives.utils import dispatch_value_estimator, distance_loss, ValueEstimators
from torchrl.objectives.value import ValueEstimatorBase

from prdc_torchrl.objectives._torchrl import detached_qvalue_params, vmap_func

__all__ = ["BehaviourVAE", "TD3QValueLoss", "TwinCriticLoss", "VAEKeys", "policy_and_first_q", "with_keys"]


@dataclass
class VAEKeys:
    """The key of the losses with a behaviour VAE (BCQ, BEAR, SPOT), mixed into their keys.

    Attributes:
        observation (NestedKey): the observation given to the VAE. Defaults to
            ``"observation"``.
    """

    observation: NestedKey = "observation"


class BehaviourVAE:
    """What a loss with a behaviour VAE (BCQ, BEAR, SPOT) declares for TorchRL's
    ``convert_to_functional``."""

    vae_network: TensorDictModuleBase
    vae_network_params: TensorDictParams
    target_vae_network_params: TensorDictParams


class TD3QValueLoss:
    """The critic loss of :class:`~torchrl.objectives.TD3Loss`'s subclasses here (SPOT,
    DOGE) under the name every other loss gives it."""

    def qvalue_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        r""":class:`~torchrl.objectives.TD3Loss`'s ``value_loss``, with ``td_error`` detached."""
        loss, metadata = self.value_loss(tensordict)
        metadata["td_error"] = metadata["td_error"].detach()
        return loss, metadata


def with_keys(keys, *more) -> list:
    """``keys`` followed by those of ``more`` not among them, in a fixed order (a set's
    order of strings changes from process to process).

    Example:
        >>> with_keys(["observation", "action"], "index", "observation")
        ['observation', 'action', 'index']
    """
    return list(dict.fromkeys([*keys, *more]))


def policy_and_first_q(loss, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
    r""":math:`\pi(s)`, with gradient, and :math:`Q_1(s, \pi(s))` of the detached first critic.

    The actor step of the TD3 family's losses here (PRDC, SPOT, DOGE): only the
    critic the official losses use is evaluated, and only the actor gets a gradient.
    """
    actor_td = tensordict.select(*loss.actor_network.in_keys, strict=False)
    with loss.actor_network_params.to_module(loss.actor_network, preserve_module_state=False):
        actor_td = loss.actor_network(actor_td)
    critic_td = actor_td.select(*loss.qvalue_network.in_keys, strict=False)
    with detached_qvalue_params(loss)[0].to_module(
        loss.qvalue_network, preserve_module_state=False
    ):
        q = loss.qvalue_network(critic_td).get(loss.tensor_keys.state_action_value)
    return actor_td.get(loss.tensor_keys.action), q.squeeze(-1)


class TwinCriticLoss(LossModule):
    r"""The critic ensemble of AWAC, BCQ and BEAR: TD(0) targets handed a next-state value.

    A subclass converts its own actor (and behaviour model) and calls
    :meth:`_init_critics`; its ``_AcceptedKeys`` extends this one's.
    :meth:`critic_loss` is
    :math:`\mathcal{L}_Q = \sum_e \big(Q_e(s, a) - y\big)^2` averaged over the batch
    (``loss_function="l2"``), with :math:`y = r + \gamma (1 - \text{terminated})\, V(s')`
    from the TD(0) estimator (:meth:`make_value_estimator`).
    """

    @dataclass
    class _AcceptedKeys:
        r"""Maintains default values for all configurable tensordict keys.

        The networks read their own ``in_keys``, at the root for the current state
        and under ``"next"`` for the next state.

        Attributes:
            action (NestedKey): the dataset action, also the key the Q networks read.
                Defaults to ``"action"``.
            state_action_value (NestedKey): where the Q networks write. Defaults to
                ``"state_action_value"``.
            reward (NestedKey): the reward, read under ``"next"``. Defaults to
                ``"reward"``.
            done (NestedKey): the end-of-trajectory flag, read under ``"next"``.
                Defaults to ``"done"``.
            terminated (NestedKey): the termination flag, read under ``"next"``, which
                masks the bootstrap. Defaults to ``"terminated"``.
        """

        action: NestedKey = "action"
        state_action_value: NestedKey = "state_action_value"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    default_value_estimator = ValueEstimators.TD0
    SUPPORTED_VALUE_ESTIMATORS = (ValueEstimators.TD0,)

    # TorchRL's convert_to_functional checks that the class declares what it creates.
    actor_network: TensorDictModuleBase
    qvalue_network: TensorDictModuleBase
    actor_network_params: TensorDictParams
    qvalue_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams
    target_qvalue_network_params: TensorDictParams

    def _init_critics(
        self,
        qvalue_network,
        num_qvalue_nets: int,
        *,
        create_target_params: bool,
        loss_function: str,
        reduction: str | None,
        deactivate_vmap: bool,
    ) -> None:
        self.convert_to_functional(
            qvalue_network, "qvalue_network", num_qvalue_nets,
            create_target_params=create_target_params,
        )
        self.num_qvalue_nets = num_qvalue_nets
        self.loss_function = loss_function
        self.reduction = "mean" if reduction is None else reduction
        self.deactivate_vmap = deactivate_vmap
        self._make_vmap()

    def _make_vmap(self) -> None:
        self._vmap_qvalue_networkN0 = vmap_func(
            self.qvalue_network,
            (None, 0),
            randomness=self.vmap_randomness,
            pseudo_vmap=self.deactivate_vmap,
        )

    def _observation_keys(self, module: TensorDictModuleBase) -> list[NestedKey]:
        """The entries ``module`` reads besides the action."""
        action = unravel_key(self.tensor_keys.action)
        return [key for key in module.in_keys if unravel_key(key) != action]

    def _state_keys(self) -> list[NestedKey]:
        """The state entries read at the root and under ``"next"``."""
        return [*self._observation_keys(self.actor_network), *self._observation_keys(self.qvalue_network)]

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = self.tensor_keys
        state_keys = self._state_keys()
        return list(
            {
                unravel_key(key)
                for key in (
                    keys.action,
                    ("next", keys.reward),
                    ("next", keys.done),
                    ("next", keys.terminated),
                    *state_keys,
                    *[("next", key) for key in state_keys],
                )
            }
        )

    def make_value_estimator(self, value_type: ValueEstimators = None, **hyperparams):
        r"""Builds the value estimator of the critic target; only TD(0) is supported.

        The next-state value is handed to the estimator directly, so it needs no
        value network. The discount is set here, e.g.
        ``loss.make_value_estimator(ValueEstimators.TD0, gamma=0.99)`` (TorchRL's
        default ``gamma=0.99`` is the official discount of AWAC, BCQ and BEAR).
        """
        if value_type is None:
            value_type = self.default_value_estimator
        if isinstance(value_type, ValueEstimatorBase) or (
            isinstance(value_type, type) and issubclass(value_type, ValueEstimatorBase)
        ):
            return LossModule.make_value_estimator(self, value_type, **hyperparams)
        dispatch_value_estimator(
            self,
            value_type,
            supported=self.SUPPORTED_VALUE_ESTIMATORS,
            tensor_keys={
                "reward": self.tensor_keys.reward,
                "done": self.tensor_keys.done,
                "terminated": self.tensor_keys.terminated,
            },
            value_network=None,
            **hyperparams,
        )
        return self

    def _ensemble_q(
        self, tensordict: TensorDictBase, action: torch.Tensor, params: TensorDictBase
    ) -> torch.Tensor:
        r"""Q-values ``[E, *lead, *batch]`` of every critic at actions ``[*lead, *batch, d]``.

        Leading sample dimensions of ``action`` expand the states along them.
        """
        inputs = tensordict.select(*self._observation_keys(self.qvalue_network), strict=False)
        lead = action.shape[: action.ndim - 1 - inputs.batch_dims]
        if lead:
            inputs = inputs.expand(*lead, *inputs.batch_size)
        inputs.set(self.tensor_keys.action, action)
        q = self._vmap_qvalue_networkN0(inputs, params).get(self.tensor_keys.state_action_value)
        return q.squeeze(-1)

    def critic_loss(
        self, tensordict: TensorDictBase, next_value: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        r"""The ensemble's loss against the TD(0) target of ``next_value`` (shape ``batch``).

        Returns:
            The loss and the detached ``"pred_value"`` (``[num_qvalue_nets, *batch]``)
            and ``"target_value"`` (``batch``).
        """
        with torch.no_grad():
            target = self.value_estimator.value_estimate(
                tensordict, next_value=next_value.unsqueeze(-1)
            ).squeeze(-1)
        pred = self._ensemble_q(
            tensordict, tensordict.get(self.tensor_keys.action), self.qvalue_network_params
        )
        loss = distance_loss(pred, target.expand_as(pred), self.loss_function).sum(0)
        metadata = {"pred_value": pred.detach(), "target_value": target}
        return self._reduce_loss(loss, tensordict), metadata
