r"""BEAR-QL (Kumar et al., "Stabilizing Off-Policy Q-Learning via Bootstrapping Error
Reduction", NeurIPS 2019) as a TorchRL loss module; TorchRL ships none.

Its behaviour model is :class:`~prdc_torchrl.modules.ConditionalVAE`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import dispatch, ProbabilisticTensorDictSequential, TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torch.distributions import TransformedDistribution

from prdc_torchrl.modules.vae import ConditionalVAE
from prdc_torchrl.objectives._common import BehaviourVAE, TwinCriticLoss, VAEKeys
from prdc_torchrl.objectives.functional import KERNELS, bear_mmd, soft_clipped_value, vae_terms

__all__ = ["BEARLoss", "BEARPolicy"]

_ENSEMBLE_REDUCTIONS = ("min", "mean", "max")


class BEARLoss(BehaviourVAE, TwinCriticLoss):
    r"""BEAR-QL (Kumar et al., NeurIPS 2019) as a TorchRL loss module.

    Four losses, one per optimiser, with :math:`E` critics :math:`Q_e`, their targets
    :math:`Q'_e`, the policy :math:`\pi`, its target :math:`\pi'` and the behaviour VAE
    :math:`\hat\pi_\beta`:

    .. math::

        y = r + \gamma (1 - \text{terminated}) \max_k \Big[\lambda \min_e
        Q'_e(s', a'_k) + (1 - \lambda) \max_e Q'_e(s', a'_k)\Big],
        \quad a'_k \sim \pi'(\cdot \mid s'),
        \qquad
        \mathcal{L}_Q = \sum_e \big(Q_e(s, a) - y\big)^2,

    .. math::

        \mathcal{L}_\pi = -\operatorname*{red}_e \frac{1}{N}\sum_i Q_e(s, a_i)
        + \alpha\,\big(\widehat{\mathrm{MMD}}(u, \tilde u) - \varepsilon\big),
        \qquad
        \mathcal{L}_\alpha = -\alpha\,\big(\operatorname{sg}[\widehat{\mathrm{MMD}}]
        - \varepsilon\big),

    and the VAE's reconstruction MSE plus half its KL
    (:func:`~prdc_torchrl.objectives.functional.vae_terms`). :math:`K` =
    ``num_samples_target``, :math:`N` = ``num_samples_mmd_match``; :math:`a_i = c + h
    \tanh(u_i)` are reparameterised policy samples and :math:`\tilde u_j` the VAE's
    pre-tanh samples, the MMD (:func:`~prdc_torchrl.objectives.functional.bear_mmd`)
    comparing pre-tanh values; :math:`\operatorname{red}` is ``q_ensemble_reduction``;
    :math:`\alpha = e^{\log\alpha}` is detached in :math:`\mathcal{L}_\pi` and
    :math:`\log\alpha` is clamped to ``log_alpha_bounds`` before every use. Each loss
    reaches only its own parameters: ``loss.actor_network_params``,
    ``loss.qvalue_network_params``, ``loss.vae_network_params``, ``[loss.log_alpha]``.

    :meth:`warmup_actor_loss` is the MMD-only actor loss of the official warm start;
    the phase, the optimisers and the :class:`~torchrl.objectives.SoftUpdate` of the
    actor and critic targets (``tau=0.005``) are the trainer's
    (:class:`~prdc_torchrl.trainers.BEARStepper`). The official values and where this
    module departs from the official code (aviralkumar2907/BEAR ``algos.py``) and its
    D4RL port (rail-berkeley/d4rl_evaluations ``bear/``) are in
    ``docs/hyperparameters.md``.

    Args:
        actor_network (ProbabilisticTensorDictSequential): the tanh-Gaussian policy,
            e.g. a :class:`~torchrl.modules.ProbabilisticActor` with
            :class:`~torchrl.modules.TanhNormal`; its distribution must be a
            :class:`torch.distributions.TransformedDistribution`.
        qvalue_network (TensorDictModule or list of TensorDictModule): a Q network
            reading the observation entries and ``tensor_keys.action``, duplicated
            ``num_qvalue_nets`` times (a list is stacked as is).
        vae_network (ConditionalVAE): the behaviour model, reading
            ``tensor_keys.observation``; its action box must be the actor's.

    Keyword Args:
        num_qvalue_nets (int): critics. Defaults to ``2`` (official MuJoCo runs).
        num_samples_target (int): :math:`K`. Defaults to ``10`` (official, hard-coded).
        num_samples_mmd_match (int): :math:`N`. Defaults to ``5`` (official README).
        lmbda (float): :math:`\lambda`. Defaults to ``0.75`` (official, hard-coded).
        kernel (str): ``"laplacian"`` or ``"gaussian"``. Defaults to ``"laplacian"``
            (official ``main.py``).
        mmd_sigma (float): the kernel bandwidth. Defaults to ``20.0`` (official
            ``main.py --mmd_sigma``; the port's README for hopper and walker2d).
        epsilon (float): :math:`\varepsilon`. Defaults to ``0.05`` (official, hard-coded).
        alpha_init (float): the initial :math:`\alpha`. Defaults to ``1.0`` (the port's).
        log_alpha_bounds (tuple of float): the clamp of :math:`\log\alpha`. Defaults
            to ``(-5.0, 10.0)`` (official ``lagrange_thresh=10``).
        q_ensemble_reduction (str): ``"min"``, ``"mean"`` or ``"max"`` (official
            ``version`` 0, 2, 1). Defaults to ``"min"``.
        loss_function (str): the critic distance. Defaults to ``"l2"`` (official MSE).
        delay_actor (bool): the critic target samples a target actor. Defaults to
            ``True`` (official).
        delay_qvalue (bool): the critic target uses target critics. Defaults to
            ``True`` (official).
        reduction (str): ``"mean"`` (default), ``"sum"`` or ``"none"`` over the batch.
        deactivate_vmap (bool): loop over the critics instead of :func:`torch.vmap`.
            Defaults to ``False``.

    Examples:
        >>> from torch import nn
        >>> from tensordict.nn import NormalParamExtractor, TensorDictModule
        >>> from torchrl.modules import ProbabilisticActor, TanhNormal
        >>> from torchrl.objectives import SoftUpdate
        >>> from prdc_torchrl.modules import make_qvalue
        >>> actor = ProbabilisticActor(
        ...     TensorDictModule(
        ...         nn.Sequential(nn.Linear(3, 4), NormalParamExtractor()),
        ...         ["observation"], ["loc", "scale"],
        ...     ),
        ...     in_keys=["loc", "scale"], distribution_class=TanhNormal,
        ... )
        >>> critic = make_qvalue(3, 2, normalizer=None, hidden=(8,))
        >>> loss = BEARLoss(actor, critic, ConditionalVAE(3, 2, num_cells=(16,)))
        >>> target_updater = SoftUpdate(loss, tau=0.005)
        >>> data = TensorDict(
        ...     observation=torch.randn(8, 3), action=torch.rand(8, 2) * 2 - 1,
        ...     next=TensorDict(observation=torch.randn(8, 3), reward=torch.ones(8, 1),
        ...         done=torch.zeros(8, 1, dtype=torch.bool),
        ...         terminated=torch.zeros(8, 1, dtype=torch.bool), batch_size=[8]),
        ...     batch_size=[8],
        ... )
        >>> sorted(loss(data).keys())
        ['alpha', 'loss_actor', 'loss_alpha', 'loss_qvalue', 'loss_vae', 'mmd', 'q_actor']
    """

    @dataclass
    class _AcceptedKeys(TwinCriticLoss._AcceptedKeys, VAEKeys):
        """Maintains default values for all configurable tensordict keys: the base loss's
        and :class:`~prdc_torchrl.objectives._common.VAEKeys`'s ``observation``."""

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = ["loss_qvalue", "loss_actor", "loss_vae", "loss_alpha", "mmd", "alpha", "q_actor"]

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        qvalue_network: TensorDictModule | list[TensorDictModule],
        vae_network: ConditionalVAE,
        *,
        num_qvalue_nets: int = 2,
        num_samples_target: int = 10,
        num_samples_mmd_match: int = 5,
        lmbda: float = 0.75,
        kernel: str = "laplacian",
        mmd_sigma: float = 20.0,
        epsilon: float = 0.05,
        alpha_init: float = 1.0,
        log_alpha_bounds: tuple[float, float] = (-5.0, 10.0),
        q_ensemble_reduction: str = "min",
        loss_function: str = "l2",
        delay_actor: bool = True,
        delay_qvalue: bool = True,
        reduction: str | None = None,
        deactivate_vmap: bool = False,
    ) -> None:
        if kernel not in KERNELS:
            raise ValueError(f"kernel must be one of {KERNELS}, got {kernel!r}.")
        if q_ensemble_reduction not in _ENSEMBLE_REDUCTIONS:
            raise ValueError(
                f"q_ensemble_reduction must be one of {_ENSEMBLE_REDUCTIONS}, "
                f"got {q_ensemble_reduction!r}."
            )
        super().__init__()
        self.convert_to_functional(
            actor_network, "actor_network", create_target_params=delay_actor
        )
        self._init_critics(
            qvalue_network, num_qvalue_nets, create_target_params=delay_qvalue,
            loss_function=loss_function, reduction=reduction, deactivate_vmap=deactivate_vmap,
        )
        self.convert_to_functional(vae_network, "vae_network")
        self.num_samples_target = num_samples_target
        self.num_samples_mmd_match = num_samples_mmd_match
        self.lmbda = lmbda
        self.kernel = kernel
        self.mmd_sigma = mmd_sigma
        self.epsilon = epsilon
        self.log_alpha_bounds = log_alpha_bounds
        self.q_ensemble_reduction = q_ensemble_reduction
        device = next(iter(self.actor_network_params.values(True, True))).device
        self.log_alpha = nn.Parameter(torch.tensor(math.log(alpha_init), device=device))

    def _state_keys(self) -> list[NestedKey]:
        return [self.tensor_keys.observation, *super()._state_keys()]

    def _sample_policy(
        self, tensordict: TensorDictBase, num_samples: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        # Must run with the wanted parameters swapped into ``self.actor_network``.
        dist = self.actor_network.get_dist(
            tensordict.select(*self.actor_network.in_keys, strict=False)
        )
        if not isinstance(dist, TransformedDistribution):
            raise TypeError(
                "BEARLoss needs an actor whose distribution is a "
                f"TransformedDistribution (e.g. TanhNormal), got {type(dist).__name__}."
            )
        pre_tanh = dist.base_dist.rsample((num_samples,))
        action = pre_tanh
        for transform in dist.transforms:
            action = transform(action)
        return pre_tanh, action

    def _clamped_log_alpha(self) -> torch.Tensor:
        # The official code projects log_alpha right after the dual step; projecting
        # before every use hands the same value to all the losses of one call.
        with torch.no_grad():
            self.log_alpha.clamp_(*self.log_alpha_bounds)
        return self.log_alpha

    def qvalue_loss(
        self, tensordict: TensorDictBase
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        r"""The critic-ensemble loss against the soft clipped double-Q target.

        Returns:
            The loss and a dictionary with the detached ``"pred_value"``
            (``[num_qvalue_nets, *batch]``) and ``"target_value"`` (``batch``).
        """
        with torch.no_grad():
            next_td = tensordict.get("next")
            with self.target_actor_network_params.to_module(
                self.actor_network, preserve_module_state=False
            ):
                _, next_action = self._sample_policy(next_td, self.num_samples_target)
            next_q = self._ensemble_q(next_td, next_action, self.target_qvalue_network_params)
        return self.critic_loss(tensordict, soft_clipped_value(next_q, self.lmbda))

    def actor_loss(
        self, tensordict: TensorDictBase
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        r"""The actor's Lagrangian: ensemble Q at its samples and the weighted MMD.

        Returns:
            The loss and a dictionary with the detached per-sample ``"mmd"`` and
            ``"q_actor"`` (both of shape ``batch``), ``"mmd"`` being what
            :meth:`alpha_loss` needs.
        """
        observation = tensordict.get(self.tensor_keys.observation)
        with torch.no_grad(), self.vae_network_params.to_module(
            self.vae_network, preserve_module_state=False
        ):
            _, vae_pre_tanh = self.vae_network.sample(observation, self.num_samples_mmd_match)
        with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
            pre_tanh, action = self._sample_policy(tensordict, self.num_samples_mmd_match)
        mmd = bear_mmd(pre_tanh, vae_pre_tanh, kernel=self.kernel, sigma=self.mmd_sigma)
        q = self._ensemble_q(tensordict, action, self.qvalue_network_params.detach()).mean(1)
        if self.q_ensemble_reduction == "min":
            q_actor = q.min(0).values
        elif self.q_ensemble_reduction == "max":
            q_actor = q.max(0).values
        else:
            q_actor = q.mean(0)
        alpha = self._clamped_log_alpha().detach().exp()
        loss = -q_actor + alpha * (mmd - self.epsilon)
        metadata = {"mmd": mmd.detach(), "q_actor": q_actor.detach()}
        return self._reduce_loss(loss, tensordict), metadata

    def warmup_actor_loss(
        self, tensordict: TensorDictBase
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        r"""BEAR's warm-start actor loss :math:`\alpha\,\widehat{\mathrm{MMD}}`, with no Q term.

        The MMD is :meth:`actor_loss`'s (pre-tanh samples of the actor against
        pre-tanh samples of the VAE, :func:`bear_mmd`), weighted by the current
        (detached, clamped) multiplier as in the official warm start.

        Returns:
            The batch-mean loss and a dictionary with the detached per-sample ``"mmd"``.
        """
        observation = tensordict.get(self.tensor_keys.observation)
        with torch.no_grad(), self.vae_network_params.to_module(
            self.vae_network, preserve_module_state=False
        ):
            _, vae_pre_tanh = self.vae_network.sample(observation, self.num_samples_mmd_match)
        with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
            pre_tanh, _ = self._sample_policy(tensordict, self.num_samples_mmd_match)
        mmd = bear_mmd(pre_tanh, vae_pre_tanh, kernel=self.kernel, sigma=self.mmd_sigma)
        alpha = self._clamped_log_alpha().detach().exp()
        return self._reduce_loss(alpha * mmd, tensordict), {"mmd": mmd.detach()}

    def policy(self, num_samples: int = 10) -> BEARPolicy:
        r"""BEAR's acting rule with this loss's current parameters: ``num_samples``
        actions of the policy, the one with the largest :math:`Q_1`
        (aviralkumar2907/BEAR ``algos.py``, ``select_action``: 10 samples)."""
        return BEARPolicy(self, num_samples)

    def alpha_loss(
        self, mmd: torch.Tensor, tensordict: TensorDictBase | None = None
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        r"""The Lagrange-multiplier loss for the MMD of :meth:`actor_loss`.

        Args:
            mmd (torch.Tensor): the per-sample MMD (detached here).
            tensordict (TensorDictBase, optional): the batch, for loss masks.

        Returns:
            The loss and the detached ``"alpha"`` it weighs.
        """
        alpha = self._clamped_log_alpha().exp()
        loss = -alpha * (mmd.detach() - self.epsilon)
        return self._reduce_loss(loss, tensordict), {"alpha": alpha.detach()}

    def vae_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        r"""The behaviour VAE's reconstruction MSE plus half its KL term.

        Returns:
            The loss and the detached per-sample ``"recon_loss"`` and ``"kl_loss"``.
        """
        observation = tensordict.get(self.tensor_keys.observation)
        action = tensordict.get(self.tensor_keys.action)
        with self.vae_network_params.to_module(self.vae_network, preserve_module_state=False):
            recon_loss, kl = vae_terms(self.vae_network, observation, action)
        loss = self._reduce_loss(recon_loss + 0.5 * kl, tensordict)
        return loss, {"recon_loss": recon_loss.detach(), "kl_loss": kl.detach()}

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        r"""Computes the four losses and the diagnostics for one batch.

        Returns:
            A TensorDict with ``loss_qvalue``, ``loss_actor``, ``loss_vae`` and
            ``loss_alpha``, and the detached diagnostics ``alpha`` and the batch
            means ``mmd`` and ``q_actor``.
        """
        loss_qvalue, _ = self.qvalue_loss(tensordict)
        loss_actor, metadata = self.actor_loss(tensordict)
        return TensorDict(
            loss_qvalue=loss_qvalue,
            loss_actor=loss_actor,
            loss_vae=self.vae_loss(tensordict)[0],
            loss_alpha=self.alpha_loss(metadata["mmd"], tensordict)[0],
            mmd=self._reduce_loss(metadata["mmd"], tensordict, reduction="mean"),
            alpha=self.log_alpha.detach().exp(),
            q_actor=self._reduce_loss(metadata["q_actor"], tensordict, reduction="mean"),
        )


class BEARPolicy(TensorDictModuleBase):
    r"""BEAR's acting rule with the current parameters of a :class:`BEARLoss`.

    For each state, ``num_samples`` actions are drawn from the policy and the one with
    the largest :math:`Q_1` is written to ``tensor_keys.action``. The parameters are
    swapped into the loss's networks at every call, so the policy follows the
    optimisers without being rebuilt; the draw is random whatever the exploration type.

    Args:
        loss (BEARLoss): the loss whose networks and parameters act.
        num_samples (int): actions drawn per state.
    """

    def __init__(self, loss: BEARLoss, num_samples: int) -> None:
        super().__init__()
        self.loss = loss
        self.num_samples = num_samples
        keys = [*loss.actor_network.in_keys, *loss._observation_keys(loss.qvalue_network)]
        self.in_keys = list(dict.fromkeys(unravel_key(key) for key in keys))
        self.out_keys = [unravel_key(loss.tensor_keys.action)]

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        loss = self.loss
        with loss.actor_network_params.to_module(loss.actor_network, preserve_module_state=False):
            _, action = loss._sample_policy(tensordict, self.num_samples)
        q1 = loss._ensemble_q(tensordict, action, loss.qvalue_network_params)[0]
        best = q1.argmax(0)
        index = best.unsqueeze(0).unsqueeze(-1).expand(1, *best.shape, action.shape[-1])
        tensordict.set(loss.tensor_keys.action, action.gather(0, index).squeeze(0))
        return tensordict
