r"""Continuous BCQ (Fujimoto et al., "Off-Policy Deep Reinforcement Learning without
Exploration", ICML 2019) as a TorchRL loss module; TorchRL ships none.

Its behaviour model is :class:`~prdc_torchrl.modules.ConditionalVAE` and its
perturbation network is :func:`~prdc_torchrl.modules.bcq.make_bcq_perturbation`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import dispatch, TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey, unravel_key

from prdc_torchrl.modules.vae import ConditionalVAE
from prdc_torchrl.objectives._common import BehaviourVAE, TwinCriticLoss, VAEKeys
from prdc_torchrl.objectives.functional import soft_clipped_value, vae_terms

__all__ = ["BCQLoss", "BCQPolicy"]


class BCQLoss(BehaviourVAE, TwinCriticLoss):
    r"""Continuous BCQ (Fujimoto et al., ICML 2019) as a TorchRL loss module.

    Three losses, one per optimiser: the behaviour VAE :math:`G_\omega`, the
    critics :math:`Q_{\theta_e}` (twin by default) and the perturbation network
    :math:`\xi_\phi(s, a)`, which moves a VAE sample by at most :math:`\Phi h`
    per dimension (:math:`h` the action box's half-width) inside the box. The
    critics and the perturbation network have targets :math:`\theta'_e, \phi'`;
    the VAE has none.

    *Behaviour model.* With :math:`(\tilde a, \mu, \sigma) = G_\omega(s, a)`,

    .. math::

        \mathcal{L}_\text{VAE} = \frac{1}{d}\|\tilde a - a\|^2
        + \frac{1}{2} \cdot \Big(-\frac{1}{2\,d_z}\sum_{l}
        \big(1 + \log\sigma_l^2 - \mu_l^2 - \sigma_l^2\big)\Big),

    the reconstruction MSE and half the KL to :math:`\mathcal{N}(0, I)`, both
    averaged over their dimensions, as in the official code.

    *Critic.* :math:`K` = ``num_samples_target`` VAE samples :math:`\tilde a_k
    \sim G_\omega(s')` are perturbed by the target network, :math:`a'_k =
    \xi_{\phi'}(s', \tilde a_k)`, and scored with the soft clipped double-Q of
    :func:`~prdc_torchrl.objectives.functional.soft_clipped_value` (mixed per sample,
    then maximised over the samples, the official order):

    .. math::

        y = r + \gamma (1 - \text{terminated}) \max_k \Big[\lambda \min_e
        Q_{\theta'_e}(s', a'_k) + (1 - \lambda) \max_e Q_{\theta'_e}(s', a'_k)\Big],
        \qquad
        \mathcal{L}_Q = \sum_e \big(Q_{\theta_e}(s, a) - y\big)^2,

    averaged over the batch, :math:`\gamma` being the TD(0) estimator's
    (:meth:`make_value_estimator`).

    *Perturbation.* One VAE sample :math:`\tilde a \sim G_\omega(s)` per state,

    .. math::

        \mathcal{L}_\xi = -Q_{\theta_1}\big(s, \xi_\phi(s, \tilde a)\big),

    the deterministic policy gradient through the first critic only.

    *Acting* (:meth:`policy`): ``num_samples_act`` VAE samples per state are
    perturbed with :math:`\xi_\phi` and the one with the largest
    :math:`Q_{\theta_1}` is taken.

    Each loss reaches only its own parameters (VAE samples carry no gradient, the
    perturbation loss uses detached critics).

    :class:`~prdc_torchrl.trainers.BCQStepper` steps the three in the official order
    (sfujim/BCQ ``continuous_BCQ/BCQ.py``, ``BCQ.train``), then the
    :class:`~torchrl.objectives.SoftUpdate` of both targets (``tau=0.005``). The
    official schedule and where this module departs from the official code are in
    ``docs/hyperparameters.md``.

    Args:
        actor_network (TensorDictModule): the perturbation network
            :math:`\xi_\phi`, reading the observation entries and
            ``tensor_keys.action`` (a candidate action) and writing the perturbed
            action to ``tensor_keys.action``, e.g.
            :func:`~prdc_torchrl.modules.bcq.make_bcq_perturbation`.
        qvalue_network (TensorDictModule or list of TensorDictModule): one Q
            network reading the observation entries and ``tensor_keys.action`` and
            writing ``tensor_keys.state_action_value`` (``[..., 1]``). A single
            module is duplicated ``num_qvalue_nets`` times with resampled weights
            (TorchRL's convention); a list is stacked as is. The first is
            :math:`Q_{\theta_1}`.
        vae_network (ConditionalVAE): the behaviour model, reading
            ``tensor_keys.observation``; its action box must be the perturbation
            network's.

    Keyword Args:
        num_qvalue_nets (int, optional): the number of critics. Defaults to ``2``
            (sfujim/BCQ, ``continuous_BCQ/BCQ.py``, class ``Critic``).
        num_samples_target (int, optional): VAE samples per next state in the
            critic target. Defaults to ``10`` (sfujim/BCQ,
            ``continuous_BCQ/BCQ.py``: the next state is repeated 10 times).
        num_samples_act (int, optional): VAE samples per state when acting.
            Defaults to ``10`` (sfujim/BCQ ``BCQ.py`` at ``05c07fc``, "updated to match
            latest version of paper"; 100 since ``254cfc8``).
        lmbda (float, optional): the weight :math:`\lambda` of the critics'
            minimum in the target. Defaults to ``0.75`` (sfujim/BCQ,
            ``continuous_BCQ/main.py``, ``--lmbda``).
        loss_function (str, optional): the critic regression loss. Defaults to
            ``"l2"`` (official ``F.mse_loss``).
        reduction (str, optional): ``"mean"`` (default), ``"sum"`` or ``"none"``
            over the batch for the three losses; diagnostics are batch means.
        deactivate_vmap (bool, optional): evaluate the critics in a Python loop
            instead of :func:`torch.vmap`. Defaults to ``False``.

    Examples:
        >>> from torch import nn
        >>> from torchrl.objectives import SoftUpdate
        >>> from prdc_torchrl.modules import make_qvalue
        >>> from prdc_torchrl.modules.bcq import make_bcq_perturbation
        >>> xi = make_bcq_perturbation(3, 2, normalizer=None, num_cells=(8,))
        >>> critic = make_qvalue(3, 2, normalizer=None, hidden=(8,))
        >>> loss = BCQLoss(xi, critic, ConditionalVAE(3, 2, num_cells=(8,)))
        >>> target_updater = SoftUpdate(loss, tau=0.005)
        >>> data = TensorDict(
        ...     observation=torch.randn(8, 3), action=torch.rand(8, 2) * 2 - 1,
        ...     next=TensorDict(observation=torch.randn(8, 3), reward=torch.ones(8, 1),
        ...         done=torch.zeros(8, 1, dtype=torch.bool),
        ...         terminated=torch.zeros(8, 1, dtype=torch.bool), batch_size=[8]),
        ...     batch_size=[8],
        ... )
        >>> sorted(k for k in loss(data).keys() if k.startswith("loss_"))
        ['loss_actor', 'loss_qvalue', 'loss_vae']
        >>> loss.policy()(data.exclude("action"))["action"].shape
        torch.Size([8, 2])
    """

    @dataclass
    class _AcceptedKeys(TwinCriticLoss._AcceptedKeys, VAEKeys):
        """Maintains default values for all configurable tensordict keys: the base loss's
        and :class:`~prdc_torchrl.objectives._common.VAEKeys`'s ``observation``."""

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = ["loss_vae", "loss_qvalue", "loss_actor", "recon_loss", "kl_loss",
                "pred_value", "target_value", "q_actor"]

    def __init__(
        self,
        actor_network: TensorDictModule,
        qvalue_network: TensorDictModule | list[TensorDictModule],
        vae_network: ConditionalVAE,
        *,
        num_qvalue_nets: int = 2,
        num_samples_target: int = 10,
        num_samples_act: int = 10,
        lmbda: float = 0.75,
        loss_function: str = "l2",
        reduction: str | None = None,
        deactivate_vmap: bool = False,
    ) -> None:
        super().__init__()
        self.convert_to_functional(actor_network, "actor_network", create_target_params=True)
        self._init_critics(
            qvalue_network, num_qvalue_nets, create_target_params=True,
            loss_function=loss_function, reduction=reduction, deactivate_vmap=deactivate_vmap,
        )
        self.convert_to_functional(vae_network, "vae_network")
        self.num_samples_target = num_samples_target
        self.num_samples_act = num_samples_act
        self.lmbda = lmbda

    def _state_keys(self) -> list[NestedKey]:
        return [self.tensor_keys.observation, *super()._state_keys()]

    def perturbed_samples(
        self,
        tensordict: TensorDictBase,
        num_samples: int,
        actor_params: TensorDictBase | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        r"""Draws VAE candidates (without gradient) and perturbs them.

        Args:
            tensordict (TensorDictBase): the states, of batch shape ``batch``.
            num_samples (int): candidates per state.
            actor_params (TensorDictBase, optional): the perturbation network's
                parameters. Defaults to ``actor_network_params``.

        Returns:
            The perturbed actions and the VAE samples, both of shape
            ``[num_samples, *batch, action_dim]``.
        """
        if actor_params is None:
            actor_params = self.actor_network_params
        observation = tensordict.get(self.tensor_keys.observation)
        with torch.no_grad(), self.vae_network_params.to_module(
            self.vae_network, preserve_module_state=False
        ):
            sampled, _ = self.vae_network.sample(observation, num_samples)
        inputs = tensordict.select(*self._observation_keys(self.actor_network), strict=False)
        inputs = inputs.expand(num_samples, *inputs.batch_size)
        inputs.set(self.tensor_keys.action, sampled)
        with actor_params.to_module(self.actor_network, preserve_module_state=False):
            perturbed = self.actor_network(inputs).get(self.tensor_keys.action)
        return perturbed, sampled

    def first_q(
        self, tensordict: TensorDictBase, action: torch.Tensor, params: TensorDictBase
    ) -> torch.Tensor:
        r""":math:`Q_{\theta_1}` ``[n, *batch]`` at actions ``[n, *batch, d]``, from ``params[0]``.

        Args:
            tensordict (TensorDictBase): the states.
            action (torch.Tensor): the actions, samples leading.
            params (TensorDictBase): stacked critic parameters; only the first is used.
        """
        inputs = tensordict.select(*self._observation_keys(self.qvalue_network), strict=False)
        inputs = inputs.expand(action.shape[0], *inputs.batch_size)
        inputs.set(self.tensor_keys.action, action)
        with params[0].to_module(self.qvalue_network, preserve_module_state=False):
            q = self.qvalue_network(inputs).get(self.tensor_keys.state_action_value)
        return q.squeeze(-1)

    def vae_loss(
        self, tensordict: TensorDictBase
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        r"""The behaviour VAE's reconstruction MSE plus half its KL term.

        Returns:
            The loss and a dictionary with the detached per-sample
            ``"recon_loss"`` and ``"kl_loss"`` (before the factor 1/2).
        """
        observation = tensordict.get(self.tensor_keys.observation)
        action = tensordict.get(self.tensor_keys.action)
        with self.vae_network_params.to_module(self.vae_network, preserve_module_state=False):
            recon_loss, kl = vae_terms(self.vae_network, observation, action)
        loss = self._reduce_loss(recon_loss + 0.5 * kl, tensordict)
        return loss, {"recon_loss": recon_loss.detach(), "kl_loss": kl.detach()}

    def qvalue_loss(
        self, tensordict: TensorDictBase
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        r"""The critics' loss against the soft clipped double-Q target.

        Returns:
            The loss and a dictionary with the detached ``"pred_value"``
            (``[num_qvalue_nets, *batch]``) and ``"target_value"`` (``batch``).
        """
        with torch.no_grad():
            next_td = tensordict.get("next")
            next_action, _ = self.perturbed_samples(
                next_td, self.num_samples_target, self.target_actor_network_params
            )
            next_q = self._ensemble_q(next_td, next_action, self.target_qvalue_network_params)
        return self.critic_loss(tensordict, soft_clipped_value(next_q, self.lmbda))

    def actor_loss(
        self, tensordict: TensorDictBase
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        r"""The perturbation network's loss :math:`-Q_{\theta_1}(s, \xi_\phi(s, \tilde a))`.

        Returns:
            The loss and a dictionary with the detached per-sample ``"q_actor"``.
        """
        action, _ = self.perturbed_samples(tensordict, 1)
        q_actor = self.first_q(tensordict, action, self.qvalue_network_params.detach()).squeeze(0)
        return self._reduce_loss(-q_actor, tensordict), {"q_actor": q_actor.detach()}

    def policy(self, num_samples: int | None = None) -> BCQPolicy:
        r"""The acting policy, always with this loss's current parameters.

        Args:
            num_samples (int, optional): candidates per state. Defaults to
                ``num_samples_act``.
        """
        return BCQPolicy(self, self.num_samples_act if num_samples is None else num_samples)

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        r"""Computes the three losses and the diagnostics for one batch.

        All three use the current parameters; a stepper following the official
        order calls the three methods in turn instead, stepping in between.

        Returns:
            A TensorDict with ``loss_vae``, ``loss_qvalue`` and ``loss_actor`` and
            the detached batch means ``recon_loss``, ``kl_loss``, ``pred_value``,
            ``target_value`` and ``q_actor``.
        """
        loss_vae, vae_metadata = self.vae_loss(tensordict)
        loss_qvalue, q_metadata = self.qvalue_loss(tensordict)
        loss_actor, actor_metadata = self.actor_loss(tensordict)
        diagnostics = {**vae_metadata, **q_metadata, **actor_metadata}
        return TensorDict(
            loss_vae=loss_vae,
            loss_qvalue=loss_qvalue,
            loss_actor=loss_actor,
            **{
                name: self._reduce_loss(value, tensordict, reduction="mean")
                for name, value in diagnostics.items()
            },
        )


class BCQPolicy(TensorDictModuleBase):
    r"""BCQ's acting rule with the current parameters of a :class:`BCQLoss`.

    For each state, ``num_samples`` VAE samples are perturbed by
    :math:`\xi_\phi` and the candidate with the largest :math:`Q_{\theta_1}` is
    written to ``tensor_keys.action``. The parameters are swapped into the
    loss's networks at every call, so the policy follows the optimisers without
    being rebuilt. The choice is random (VAE samples) whatever the exploration
    type.

    Args:
        loss (BCQLoss): the loss whose networks and parameters act.
        num_samples (int): candidates per state.
    """

    def __init__(self, loss: BCQLoss, num_samples: int) -> None:
        super().__init__()
        self.loss = loss
        self.num_samples = num_samples
        keys = loss.tensor_keys
        self.in_keys = list(
            dict.fromkeys(
                unravel_key(key)
                for key in (
                    keys.observation,
                    *loss._observation_keys(loss.actor_network),
                    *loss._observation_keys(loss.qvalue_network),
                )
            )
        )
        self.out_keys = [unravel_key(keys.action)]

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        loss = self.loss
        candidates, _ = loss.perturbed_samples(tensordict, self.num_samples)
        q1 = loss.first_q(tensordict, candidates, loss.qvalue_network_params)
        best = q1.argmax(0)
        index = best.unsqueeze(0).unsqueeze(-1).expand(1, *best.shape, candidates.shape[-1])
        tensordict.set(loss.tensor_keys.action, candidates.gather(0, index).squeeze(0))
        return tensordict
