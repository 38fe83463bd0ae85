r"""SPOT (Wu et al., "Supported Policy Optimization for Offline Reinforcement Learning",
NeurIPS 2022) as a TorchRL loss module: TD3 whose actor is regularised by a VAE
density estimate of the behaviour policy; TorchRL ships none.

Its behaviour model is :class:`~prdc_torchrl.modules.ConditionalVAE`, whose defaults
are the architecture of thuml/SPOT, ``vae.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import dispatch, TensorDictModule
from tensordict.utils import NestedKey
from torchrl.objectives import TD3Loss

from prdc_torchrl.modules.vae import ConditionalVAE
from prdc_torchrl.objectives._common import BehaviourVAE, TD3QValueLoss, VAEKeys, policy_and_first_q, with_keys
from prdc_torchrl.objectives._torchrl import priority_weight
from prdc_torchrl.objectives.functional import vae_kl, vae_terms

__all__ = ["SPOTLoss", "vae_negative_elbo"]


def vae_negative_elbo(
    vae: ConditionalVAE,
    observation: torch.Tensor,
    action: torch.Tensor,
    *,
    beta: float = 0.5,
    num_samples: int = 1,
) -> torch.Tensor:
    r"""SPOT's estimate of :math:`-\log\hat\pi_\beta(a \mid s)`, one value per batch element.

    With :math:`(\mu, \sigma)` the encoding of :math:`(s, a)`, :math:`z_j = \mu + \sigma
    \epsilon_j` for :math:`j = 1..S` and :math:`D` the decoder,

    .. math::

        \ell(s, a) = \frac{1}{S\,d}\sum_{j=1}^{S}\|D(s, z_j) - a\|^2
        + \beta\,\overline{\mathrm{KL}}\big(\mathcal{N}(\mu, \sigma^2)\,\|\,\mathcal{N}(0, I)\big),

    the ``elbo_loss`` of thuml/SPOT, ``vae.py``. With the Gaussian decoder of standard
    deviation :math:`\sqrt{\beta/4}` of that file's ``elbo_estimator`` and a latent of
    size :math:`L = 2d` (the default), :math:`\ell = \frac{\beta}{2d}(-\mathrm{ELBO}) +`
    const, so it ranks actions as the negative ELBO does.

    Gradients flow to ``action`` through both the encoder input and the reconstruction
    target, and to whatever parameters ``vae`` holds when it is called.

    Examples:
        >>> vae = ConditionalVAE(3, 2, num_cells=(8,))
        >>> vae_negative_elbo(vae, torch.randn(5, 3), torch.zeros(5, 2), num_samples=4).shape
        torch.Size([5])
    """
    mean, std = vae.encode(observation, action)
    noise = torch.randn(num_samples, *std.shape, device=std.device, dtype=std.dtype)
    latent = mean + std * noise
    recon = vae.decode(observation.expand(num_samples, *observation.shape), latent)
    recon_error = (recon - action).pow(2).mean(-1).mean(0)
    return recon_error + beta * vae_kl(mean, std)


class SPOTLoss(BehaviourVAE, TD3QValueLoss, TD3Loss):
    r"""SPOT loss: TD3 with a density-based support regulariser on the actor.

    The critic loss is exactly :class:`~torchrl.objectives.TD3Loss`'s ``value_loss``
    (twin Q, clipped double-Q target, target policy smoothing with clipped noise), as
    in thuml/SPOT, ``SPOT.py`` (``SPOT_TD3.train``). Only the actor loss changes:

    .. math::

        \mathcal{L}_\pi = -\frac{\operatorname{mean} Q_1(s, \pi(s))}
        {\operatorname{mean}|Q_1(s, \pi(s))|\ \text{(detached)}}
        + \lambda \operatorname{mean} \ell(s, \pi(s)),

    with :math:`\ell` the VAE's negative-ELBO estimate (:func:`vae_negative_elbo`).
    Gradients reach the actor through :math:`Q_1` and through the VAE; the critic and
    the VAE parameters are used detached, because the official actor optimiser holds
    the actor's parameters only and the VAE is loaded, put in ``eval`` mode and never
    stepped again (thuml/SPOT, ``main.py``).

    :class:`~prdc_torchrl.trainers.SPOTStepper` pretrains the VAE with :meth:`vae_loss`,
    then steps the critic every call and the actor and the targets every second call
    (thuml/SPOT ``train_vae.py``, ``SPOT.py``). ``forward`` returns ``loss_actor`` and
    ``loss_qvalue`` only: a trainer that sums every ``loss_*`` entry must not keep
    training the frozen VAE. The official schedule and where this module departs from
    the official code are in ``docs/hyperparameters.md``.

    Args:
        actor_network (TensorDictModule): the deterministic actor; it reads the
            observation and writes ``tensor_keys.action``.
        qvalue_network (TensorDictModule or list of TensorDictModule): the Q network,
            duplicated ``num_qvalue_nets`` times (TD3's twin critic by default).
        vae_network (ConditionalVAE): the behaviour VAE, pretrained with
            :meth:`vae_loss`. Its defaults (750-750 ReLU layers, latent of size
            ``2 * action_dim``, log-std clamp ``[-4, 15]``, tanh-squashed decoder,
            prior samples clipped to ``0.5``) are thuml/SPOT's ``vae.py`` and
            ``train_vae.py`` (``--hidden_dim 750``, ``latent_dim = 2 * action_dim``).

    Keyword Args:
        lambd (float, optional): the weight :math:`\lambda` of the regulariser.
            Defaults to ``1.0`` (thuml/SPOT, ``main.py``, ``--lambd``); the tuned
            per-task values are in ``configs/offline/*.yml`` (0.05 to 1.0 on
            locomotion, 0.025 to 0.25 on AntMaze).
        beta (float, optional): the KL weight :math:`\beta`, in both the VAE
            pretraining loss and the regulariser. Defaults to ``0.5``
            (thuml/SPOT, ``main.py`` and ``train_vae.py``, ``--beta``).
        num_samples (int, optional): the latent draws :math:`S` of the regulariser.
            Defaults to ``1`` (thuml/SPOT, ``main.py``, ``--num_samples``).
        normalize_q (bool, optional): divide the Q term by the detached
            :math:`\operatorname{mean}|Q_1|`. Defaults to ``True`` (thuml/SPOT,
            ``main.py``: ``--without_Q_norm`` is off).
        loss_function (str, optional): the critic's distance. Defaults to ``"l2"``,
            the ``F.mse_loss`` of thuml/SPOT, ``SPOT.py`` (TorchRL's default is
            ``"smooth_l1"``).
        **kwargs: every other keyword argument of :class:`~torchrl.objectives.TD3Loss`
            (``bounds`` or ``action_spec``, ``num_qvalue_nets=2``,
            ``policy_noise=0.2``, ``noise_clip=0.5``, ...); TorchRL's defaults of
            these three are thuml/SPOT's (``SPOT.py``, ``main.py``).

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.objectives import SoftUpdate
        >>> from prdc_torchrl.modules import make_actor, make_qvalue
        >>> actor = make_actor(2, 1, normalizer=None, hidden=(8,))
        >>> critic = make_qvalue(2, 1, normalizer=None, hidden=(8,))
        >>> loss = SPOTLoss(actor, critic, ConditionalVAE(2, 1, num_cells=(8,)),
        ...                 lambd=0.1, bounds=(-1.0, 1.0))
        >>> target_updater = SoftUpdate(loss, tau=0.005)
        >>> data = TensorDict(
        ...     observation=torch.randn(8, 2), action=torch.rand(8, 1) * 2 - 1,
        ...     next=TensorDict(observation=torch.randn(8, 2), reward=torch.ones(8, 1),
        ...         done=torch.zeros(8, 1, dtype=torch.bool),
        ...         terminated=torch.zeros(8, 1, dtype=torch.bool), batch_size=[8]),
        ...     batch_size=[8],
        ... )
        >>> vae_loss, _ = loss.vae_loss(data)  # the pretraining phase
        >>> out = loss(data)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_actor', 'loss_qvalue']
    """

    @dataclass
    class _AcceptedKeys(TD3Loss._AcceptedKeys, VAEKeys):
        """Maintains default values for all configurable tensordict keys: the base loss's
        and :class:`~prdc_torchrl.objectives._common.VAEKeys`'s ``observation``."""

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = [
        "loss_actor",
        "loss_qvalue",
        "neg_log_beta",
        "q_actor",
        "pred_value",
        "next_state_value",
        "target_value",
    ]

    def __init__(
        self,
        actor_network: TensorDictModule,
        qvalue_network: TensorDictModule | list[TensorDictModule],
        vae_network: ConditionalVAE,
        *,
        lambd: float = 1.0,
        beta: float = 0.5,
        num_samples: int = 1,
        normalize_q: bool = True,
        loss_function: str = "l2",
        **kwargs,
    ) -> None:
        if num_samples < 1:
            raise ValueError(f"num_samples must be at least 1, got {num_samples}.")
        super().__init__(actor_network, qvalue_network, loss_function=loss_function, **kwargs)
        self.convert_to_functional(vae_network, "vae_network")
        self.lambd = lambd
        self.beta = beta
        self.num_samples = num_samples
        self.normalize_q = normalize_q

    def _set_in_keys(self) -> None:
        super()._set_in_keys()
        self._in_keys = with_keys(self._in_keys, self.tensor_keys.observation)

    def vae_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        r"""The behaviour VAE's pretraining loss on the dataset pairs :math:`(s, a)`.

        .. math::

            \mathcal{L}_\text{VAE} = \operatorname{mean}\Big(\frac{1}{d}\|\tilde a - a\|^2
            + \beta\,\overline{\mathrm{KL}}\Big),

        with :math:`\tilde a` decoded from one reparameterised latent sample: the loss of
        thuml/SPOT, ``train_vae.py`` (``F.mse_loss`` plus ``beta`` times the KL averaged
        over batch and latent dimensions).

        Returns:
            The loss and a dict of detached batch means ``recon_loss`` and ``kl_loss``.
        """
        observation = tensordict.get(self.tensor_keys.observation)
        action = tensordict.get(self.tensor_keys.action)
        with self.vae_network_params.to_module(self.vae_network, preserve_module_state=False):
            recon_loss, kl = vae_terms(self.vae_network, observation, action)
        loss = self._reduce_loss(recon_loss + self.beta * kl, tensordict)
        return loss, {
            "recon_loss": self._reduce_loss(recon_loss.detach(), tensordict, reduction="mean"),
            "kl_loss": self._reduce_loss(kl.detach(), tensordict, reduction="mean"),
        }

    def actor_loss(
        self, tensordict: TensorDictBase
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        r"""The SPOT actor loss (see the class docstring).

        Only :math:`Q_1`, the critic the official loss uses, is evaluated.

        Returns:
            The differentiable loss and a dict of detached batch means
            ``neg_log_beta`` (:math:`\ell(s, \pi(s))`) and ``q_actor``
            (:math:`Q_1(s, \pi(s))`).
        """
        weights = priority_weight(self, tensordict)
        action, q_actor = policy_and_first_q(self, tensordict)
        with self.vae_network_params.detach().to_module(
            self.vae_network, preserve_module_state=False
        ):
            neg_log_beta = vae_negative_elbo(
                self.vae_network,
                tensordict.get(self.tensor_keys.observation),
                action,
                beta=self.beta,
                num_samples=self.num_samples,
            )
        q_term = -q_actor
        if self.normalize_q:
            q_term = q_term / q_actor.abs().mean().detach()
        loss = self._reduce_loss(
            q_term + self.lambd * neg_log_beta, tensordict=tensordict, weights=weights
        )
        return loss, {
            "neg_log_beta": self._reduce_loss(neg_log_beta.detach(), tensordict, reduction="mean"),
            "q_actor": self._reduce_loss(q_actor.detach(), tensordict, reduction="mean"),
        }

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        r"""Computes the actor and critic losses and the diagnostics for one batch.

        Returns:
            A TensorDict with ``loss_actor``, ``loss_qvalue`` and the detached
            ``neg_log_beta``, ``q_actor``, ``pred_value``, ``next_state_value`` and
            ``target_value`` (batch means).
        """
        loss_actor, actor_meta = self.actor_loss(tensordict)
        loss_qvalue, value_meta = self.qvalue_loss(tensordict)
        return TensorDict(
            loss_actor=loss_actor,
            loss_qvalue=loss_qvalue,
            **actor_meta,
            **{
                key: value_meta[key].mean()
                for key in ("pred_value", "next_state_value", "target_value")
            },
        )
