r"""Functions that several losses share: BEAR's MMD, the soft-clipped double Q of BEAR
and BCQ, and the behaviour VAE's loss terms of BCQ, BEAR and SPOT."""

from __future__ import annotations

import torch

__all__ = ["KERNELS", "bear_mmd", "soft_clipped_value", "vae_kl", "vae_terms"]

#: The MMD kernels of :func:`bear_mmd`.
KERNELS = ("laplacian", "gaussian")


def bear_mmd(
    x: torch.Tensor,
    y: torch.Tensor,
    *,
    kernel: str = "laplacian",
    sigma: float = 20.0,
) -> torch.Tensor:
    r"""The sampled MMD of BEAR between two sets of samples, per batch element.

    With :math:`x_{1..n}` and :math:`y_{1..m}` the samples of one batch element,

    .. math::

        \widehat{\mathrm{MMD}}(x, y) = \Big(\frac{1}{n^2}\sum_{i,i'} k(x_i, x_{i'})
        + \frac{1}{m^2}\sum_{j,j'} k(y_j, y_{j'})
        - \frac{2}{nm}\sum_{i,j} k(x_i, y_j) + 10^{-6}\Big)^{1/2},

    the biased (V-statistic, diagonal included) estimate of the official code,
    square-rooted with the same :math:`10^{-6}` so that its gradient is finite at
    zero. Identical sample sets therefore give :math:`10^{-3}`, not 0. The
    kernels are, as in the official code (note :math:`2\sigma`, not
    :math:`2\sigma^2`),

    .. math::

        k_\text{laplacian}(u, v) = \exp\Big(-\frac{\|u - v\|_1}{2\sigma}\Big),
        \qquad
        k_\text{gaussian}(u, v) = \exp\Big(-\frac{\|u - v\|_2^2}{2\sigma}\Big).

    Args:
        x (torch.Tensor): samples of shape ``[n, *batch, d]``.
        y (torch.Tensor): samples of shape ``[m, *batch, d]``.

    Keyword Args:
        kernel (str, optional): ``"laplacian"`` or ``"gaussian"``. Defaults to
            ``"laplacian"``.
        sigma (float, optional): the kernel bandwidth :math:`\sigma`. Defaults to
            ``20.0``.

    Returns:
        The estimate, of shape ``batch``.

    Examples:
        >>> x = torch.zeros(5, 3, 2)
        >>> bear_mmd(x, x)
        tensor([0.0010, 0.0010, 0.0010])
    """
    if kernel not in KERNELS:
        raise ValueError(f"kernel must be one of {KERNELS}, got {kernel!r}.")

    def mean_kernel(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        diff = a.unsqueeze(1) - b.unsqueeze(0)
        if kernel == "laplacian":
            dist = diff.abs().sum(-1)
        else:
            dist = diff.pow(2).sum(-1)
        return torch.exp(-dist / (2.0 * sigma)).mean((0, 1))

    squared = mean_kernel(x, x) + mean_kernel(y, y) - 2.0 * mean_kernel(x, y)
    return (squared + 1e-6).sqrt()


def soft_clipped_value(q: torch.Tensor, lmbda: float = 0.75) -> torch.Tensor:
    r"""BEAR's next-state value from ensemble Q-values at sampled next actions.

    .. math::

        V(s') = \max_{k} \Big[\lambda \min_{e} Q_e(s', a_k)
        + (1 - \lambda) \max_{e} Q_e(s', a_k)\Big],

    the soft clipped double-Q of BCQ, mixed per sampled action and maximised over
    the samples afterwards.

    Args:
        q (torch.Tensor): Q-values of shape ``[num_qvalue_nets, num_samples, *batch]``.
        lmbda (float, optional): the weight :math:`\lambda` of the ensemble minimum.
            Defaults to ``0.75``.

    Returns:
        The value, of shape ``batch``.

    Examples:
        >>> q = torch.tensor([[[0.0], [4.0]], [[2.0], [1.0]]])  # 2 nets, 2 samples
        >>> soft_clipped_value(q)
        tensor([1.7500])
    """
    mixed = lmbda * q.min(0).values + (1.0 - lmbda) * q.max(0).values
    return mixed.max(0).values


def vae_kl(mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    r"""The KL divergence of :math:`\mathcal{N}(\mu, \sigma^2)` from :math:`\mathcal{N}(0, I)`,
    averaged (not summed) over the latent dimensions, as the official BCQ, BEAR and SPOT
    codes do.

    .. math::

        \overline{\mathrm{KL}} = -\frac{1}{2L}\sum_{l=1}^{L}
        \big(1 + \log\sigma_l^2 - \mu_l^2 - \sigma_l^2\big).

    Examples:
        >>> vae_kl(torch.ones(3, 2), torch.ones(3, 2))  # (0 + 1) / 2 per dimension
        tensor([0.5000, 0.5000, 0.5000])
    """
    return -0.5 * (1 + std.pow(2).log() - mean.pow(2) - std.pow(2)).mean(-1)


def vae_terms(vae, observation: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    r"""The behaviour VAE's per-sample reconstruction MSE and KL term.

    With :math:`(\tilde a, \mu, \sigma) = G(s, a)`, the pair
    :math:`\big(\frac{1}{d}\|\tilde a - a\|^2,\ \overline{\mathrm{KL}}\big)`
    (:func:`vae_kl`); BCQ and BEAR minimise the first plus half the second, SPOT plus
    :math:`\beta` times it. ``vae`` runs with whatever parameters it holds.
    """
    recon, mean, std = vae(observation, action)
    return (recon - action).pow(2).mean(-1), vae_kl(mean, std)
