"""The VAE's sampling distribution: a Gaussian mixture fitted to the training codes (ours).

The decoder is trained on ``Q(x) + delta``, ``delta ~ N(0, cI)``, at the codes of the training
shapes. However well the regulariser pulls those codes toward ``N(0, I)``, sampling is only
sound where the decoder was trained. So after training the codes of the training set are
fitted by a Gaussian mixture (EM, full covariances) of at most ``K`` components and at most
one per :data:`CODES_PER_COMPONENT` codes, and each component's covariance gets the training
noise ``cI`` added: the mixture then describes the very inputs the decoder
saw. ``z ~ prior`` draws a component, then ``mu_k + T L_k eps`` (``T``: the temperature).

How ``L_k`` is stored: with ``rank == 0`` as the full Cholesky factor (``K Z^2`` floats; every
checkpoint written before the rank), with ``rank = r`` as probabilistic PCA (Tipping & Bishop
1999): ``Sigma_k ~ W_k W_k^T + s_k^2 I`` from the top ``r`` eigenpairs of the fitted covariance,
``s_k^2`` the mean of the others (``K Z r`` floats). A component of ``n_k <= r`` codes has a
sample covariance of rank below ``r``, so there the low-rank form loses nothing but the spread
of the added noise. An unfitted prior (``fitted == 0``, checkpoints written before it) is the
paper's ``N(0, I)``. See docs/training.md "The VAE's prior".

The parameters are buffers of :class:`CodePrior`, so they live in the checkpoint's weights and
follow the model across devices and DDP ranks.
"""

from __future__ import annotations

import math

import torch
from torch import nn


CODES_PER_COMPONENT = 6
"""A dataset of ``n`` codes fills at most ``n // 6`` components. On GRASS's 1,777 training chairs
1-NNA kept improving down to 256 components (about 7 codes each) and got worse at 512 (3.5 each),
the samples drifting toward copies (docs/generation.md)."""


class CodePrior(nn.Module):
    """A Gaussian mixture of at most ``K`` components over ``Z``-d codes, its covariances full
    (``rank`` 0, or ``rank >= Z``) or rank ``r`` plus isotropic; ``N(0, I)`` until :meth:`fit` runs."""

    def __init__(self, dim: int, components: int, rank: int = 0):
        super().__init__()
        self.rank = rank if 0 < rank < dim else 0
        self.register_buffer("weights", torch.full((components,), 1.0 / components))
        self.register_buffer("means", torch.zeros(components, dim))
        if self.rank:
            self.register_buffer("factors", torch.zeros(components, dim, self.rank))
            self.register_buffer("noise_std", torch.ones(components))
        else:
            self.register_buffer("scale_tril", torch.eye(dim).repeat(components, 1, 1))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.uint8))

    @property
    def is_fitted(self) -> bool:
        return bool(self.fitted)

    def fit(self, codes: torch.Tensor, noise_var: float, seed: int = 0, iterations: int = 100) -> "CodePrior":
        """Fit the mixture to ``codes (n, Z)`` (float64 EM); each covariance gets ``noise_var * I``.
        ``min(K, n // CODES_PER_COMPONENT)`` components are filled (at least one), the rest weigh 0."""
        dim = self.means.shape[1]
        if codes.ndim != 2 or codes.shape[1] != dim or codes.shape[0] < 2:
            raise ValueError(f"need at least 2 codes of dimension {dim}, got {tuple(codes.shape)}")
        k = max(1, min(self.weights.shape[0], codes.shape[0] // CODES_PER_COMPONENT))
        w, mu, cov = fit_mixture(codes.detach().double().cpu(), k, seed, iterations, reg=max(noise_var, 1e-6))
        self.weights.zero_()
        self.weights[:k] = w
        self.means.zero_()
        self.means[:k] = mu
        if self.rank:
            factors, noise_var_k = low_rank(cov, self.rank)
            self.factors.zero_()
            self.factors[:k] = factors
            self.noise_std.fill_(1.0)
            self.noise_std[:k] = noise_var_k.sqrt()
        else:
            self.scale_tril.copy_(torch.eye(dim).expand_as(self.scale_tril))
            self.scale_tril[:k] = torch.linalg.cholesky(cov)
        self.fitted.fill_(1)
        return self

    def sample(self, n: int, generator: torch.Generator, temperature: float = 1.0) -> torch.Tensor:
        """``(n, Z)`` codes on the CPU from ``generator``: the mixture's, or ``N(0, T^2 I)`` unfitted."""
        dim = self.means.shape[1]
        eps = torch.randn(n, dim, generator=generator)
        if not self.is_fitted:
            return temperature * eps
        comp = torch.multinomial(self.weights.cpu(), n, replacement=True, generator=generator)
        if self.rank:
            eps_r = torch.randn(n, self.rank, generator=generator)
            spread = (self.factors.cpu()[comp] @ eps_r[:, :, None])[:, :, 0] + self.noise_std.cpu()[comp, None] * eps
        else:
            spread = (self.scale_tril.cpu()[comp] @ eps[:, :, None])[:, :, 0]
        return self.means.cpu()[comp] + temperature * spread

    def component_covariances(self) -> torch.Tensor:
        """``(K, Z, Z)`` float64 covariance of every component, as it is sampled."""
        if self.rank:
            f = self.factors.double()
            eye = torch.eye(f.shape[1], dtype=f.dtype)
            return f @ f.transpose(1, 2) + self.noise_std.double()[:, None, None] ** 2 * eye
        tril = self.scale_tril.double()
        return tril @ tril.transpose(1, 2)

    def covariance(self) -> torch.Tensor:
        """``(Z, Z)`` covariance of the whole mixture (identity when unfitted), without forming
        the ``K`` component covariances of a low-rank prior."""
        w, mu = self.weights.double(), self.means.double()
        if self.rank:
            f = self.factors.double()
            iso = (w * self.noise_std.double() ** 2).sum() * torch.eye(f.shape[1], dtype=f.dtype)
            within = torch.einsum("k,kir,kjr->ij", w, f, f) + iso
        else:
            within = torch.einsum("k,kij->ij", w, self.component_covariances())
        centre = (w[:, None] * mu).sum(0)
        between = torch.einsum("k,ki,kj->ij", w, mu - centre, mu - centre)
        return within + between


def fit_mixture(
    x: torch.Tensor, k: int, seed: int, iterations: int, reg: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """EM for a full-covariance Gaussian mixture on ``x (n, d)``: weights, means, covariances.

    Starts from ``k`` seeded distinct points (k-means++ style spread) and stops when the mean
    log-likelihood improves by less than 1e-6 per point. ``reg * I`` is added to every covariance
    (it keeps them positive definite when a component holds fewer than ``d`` points).
    """
    n, d = x.shape
    eye = torch.eye(d, dtype=x.dtype)
    if k == 1:
        return torch.ones(1, dtype=x.dtype), x.mean(0, keepdim=True), (_cov(x, torch.ones(n, dtype=x.dtype)) + reg * eye)[None]
    g = torch.Generator().manual_seed(int(seed))
    centres = [x[torch.randint(n, (1,), generator=g)].squeeze(0)]
    for _ in range(1, k):  # k-means++: each new centre drawn by its squared distance to the others
        d2 = torch.cdist(x, torch.stack(centres)).min(1).values ** 2
        centres.append(x[torch.multinomial(d2 / d2.sum(), 1, generator=g)].squeeze(0))
    resp = torch.nn.functional.one_hot(torch.cdist(x, torch.stack(centres)).argmin(1), k).to(x.dtype)
    last = -math.inf
    for _ in range(iterations):
        nk = resp.sum(0) + 1e-10
        w = nk / n
        mu = (resp.T @ x) / nk[:, None]
        cov = torch.stack([_cov(x - mu[j], resp[:, j], centred=True) for j in range(k)]) + reg * eye
        logp = torch.distributions.MultivariateNormal(mu, covariance_matrix=cov).log_prob(x[:, None, :]) + w.log()
        ll = torch.logsumexp(logp, dim=1)
        resp = (logp - ll[:, None]).exp()
        if ll.mean().item() - last < 1e-6:
            break
        last = ll.mean().item()
    return w, mu, cov


def low_rank(cov: torch.Tensor, rank: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Probabilistic PCA of each ``(Z, Z)`` covariance in ``cov (k, Z, Z)``: factors ``W (k, Z, r)``
    and isotropic variances ``s^2 (k,)`` with ``W W^T + s^2 I`` the closest such model (maximum
    likelihood, Tipping & Bishop 1999): ``s^2`` the mean of the ``Z - r`` smallest eigenvalues,
    ``W = U_r (Lambda_r - s^2)^(1/2)``."""
    evals, evecs = torch.linalg.eigh(cov)  # ascending
    rest = evals[:, : -rank].mean(1)
    top = (evals[:, -rank:] - rest[:, None]).clamp_min(0.0)
    return evecs[:, :, -rank:] * top.sqrt()[:, None, :], rest


def _cov(x: torch.Tensor, r: torch.Tensor, centred: bool = False) -> torch.Tensor:
    """Weighted (biased) covariance of the rows of ``x`` with weights ``r``."""
    xc = x if centred else x - (r[:, None] * x).sum(0) / r.sum()
    return (r[:, None] * xc).T @ xc / r.sum()
