"""Exact GP regression in torch (float64): Cholesky, log marginal likelihood, L-BFGS learning.

Written on torch directly rather than GPyTorch: the model is one kernel and one Cholesky, so
the whole method fits in a page we control exactly (float64 throughout, our jitter policy,
our noise floor, our error messages), with one dependency less and no settings contexts to get
right. Torch gives the gradients of the marginal likelihood.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import scipy.optimize
import torch
from torch import Tensor

from adt.errors import FitError
from adt.gp_training.data import FloatArray
from adt.gp_training.kernel import se_ard

DTYPE = torch.float64
SMALL = 2500  # rows up to which the hyperparameter search runs torch on one thread
JITTERS = (0.0, 1e-10, 1e-8, 1e-6, 1e-4)  # relative to the mean of the diagonal


@dataclass(frozen=True)
class Hyper:
    """Kernel hyperparameters: length_scales (3,) in standardised units; variances [rad^2]."""

    length_scales: FloatArray
    signal_variance: float
    noise_variance: float


def cholesky(K: Tensor, what: str = "kernel matrix") -> tuple[Tensor, float]:
    """Lower Cholesky factor of ``K`` (n, n), retrying with growing diagonal jitter.

    Returns (L, jitter added). Raises FitError with advice when every try fails.
    """
    scale = float(K.diagonal().mean())
    eye = torch.eye(K.shape[0], dtype=K.dtype)
    for rel in JITTERS:
        L, info = torch.linalg.cholesky_ex(K + (rel * scale) * eye if rel else K)
        if int(info) == 0:
            return L, rel * scale
    raise FitError(
        f"the {what} ({K.shape[0]}x{K.shape[0]}) is not positive definite even with "
        f"jitter {JITTERS[-1] * scale:.3g}; raise the noise floor (noise_std_min), lower "
        "max_points or the inducing points, or check the data for duplicated rows"
    )


def neg_log_marginal_likelihood(x: FloatArray, y: FloatArray, hyper: Hyper) -> float:
    """-log p(y | x, hyper) / n for standardised inputs x (n, d) and centred labels y (n,)."""
    return _nll_and_grad(_theta(hyper), _pairwise_sq(torch.as_tensor(x, dtype=DTYPE)),
                         torch.as_tensor(y, dtype=DTYPE))[0]


def _theta(hyper: Hyper) -> np.ndarray:
    """The optimiser's parameters (log l, log sigma_F, log sigma_n) of ``hyper``."""
    return np.concatenate([np.log(hyper.length_scales),
                           [0.5 * math.log(hyper.signal_variance),
                            0.5 * math.log(hyper.noise_variance)]])


def _pairwise_sq(x: Tensor) -> Tensor:
    """Per-dimension squared differences (d, n, n) of the rows of x (n, d)."""
    diff = x.T[:, :, None] - x.T[:, None, :]
    return diff * diff


def _nll_and_grad(theta: np.ndarray, R: Tensor, y: Tensor) -> tuple[float, np.ndarray]:
    """-log p(y) / n and its gradient in theta = (log l (d,), log sigma_F, log sigma_n).

    R (d, n, n) are the squared input differences; the gradient is analytic,
    0.5 tr((K^-1 - a a^T) dK/dtheta) / n, which costs one Cholesky and one inverse (torch's
    autograd through the Cholesky is several times slower).
    """
    d, n = R.shape[0], R.shape[1]
    th = torch.as_tensor(theta, dtype=DTYPE)
    inv_l2 = torch.exp(-2.0 * th[:d])
    sf2, sn2 = torch.exp(2.0 * th[d]), torch.exp(2.0 * th[d + 1])
    Kf = sf2 * torch.exp(-0.5 * torch.einsum("j,jab->ab", inv_l2, R))
    K = Kf + sn2 * torch.eye(n, dtype=DTYPE)
    L, info = torch.linalg.cholesky_ex(K)
    if int(info) != 0:
        return math.inf, np.zeros_like(theta)
    a = torch.cholesky_solve(y[:, None], L)[:, 0]
    nll = (0.5 * float(y @ a) + float(torch.log(L.diagonal()).sum())) / n
    M = torch.cholesky_inverse(L)
    M.sub_(torch.outer(a, a))
    MK = M * Kf
    grad = np.empty(d + 2)
    grad[:d] = (0.5 * inv_l2 * torch.einsum("ab,jab->j", MK, R)).numpy() / n
    grad[d] = float(MK.sum()) / n
    grad[d + 1] = float(M.diagonal().sum() * sn2) / n
    return nll + 0.5 * math.log(2 * math.pi), grad


@contextmanager
def _one_thread(n: int) -> Iterator[None]:
    """Run torch on one thread for matrices up to ``SMALL`` rows, then restore the setting.

    For such sizes one thread is as fast as several, and on a busy machine it avoids the
    stalls of threads waiting for each other (measured: 10x slower fits with 2 threads on 2
    shared cores).
    """
    old = torch.get_num_threads()
    if n <= SMALL and old > 1:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def _minimise(
    x: Tensor, y: Tensor, theta0: np.ndarray, bounds: list[tuple[float, float]], max_iter: int
) -> tuple[float, np.ndarray]:
    with _one_thread(x.shape[0]):
        R = _pairwise_sq(x)
        res = scipy.optimize.minimize(
            _nll_and_grad, theta0, args=(R, y), jac=True, method="L-BFGS-B", bounds=bounds,
            options={"maxiter": max_iter},
        )
    return float(res.fun), np.asarray(res.x)


def learn_hyperparameters(
    x: FloatArray,
    y: FloatArray,
    *,
    noise_std_min: float,
    restarts: int,
    max_iter: int,
    ladder: Sequence[np.ndarray] = (),
    ladder_iter: Sequence[int] = (),
    seed: int = 0,
) -> Hyper:
    """Maximise the log marginal likelihood of centred labels y (n,) at inputs x (n, d).

    L-BFGS-B (scipy) on the analytic gradient computed in torch. ``ladder`` are row index
    sets of growing size (nested covers of x): the restarts run on the first (all rows when
    empty), from length scales 1 and log-uniform draws in [0.2, 5]; the best start is then
    refined on each following set with ``ladder_iter`` iterations (the last set is typically
    all rows). Bounds: length scales in [0.01, 1000] (standardised units), the noise std at
    least ``noise_std_min`` [rad].
    """
    rng = np.random.default_rng(seed)
    xs = torch.as_tensor(x, dtype=DTYPE)
    ys = torch.as_tensor(y, dtype=DTYPE)
    d = x.shape[1]
    var_y = max(float(np.var(y)), noise_std_min**2 * 10)
    bounds = [(math.log(0.01), math.log(1000.0))] * d + [
        (math.log(noise_std_min), math.log(100.0 * math.sqrt(var_y) + 1.0)),
        (math.log(noise_std_min), math.log(math.sqrt(var_y) + noise_std_min)),
    ]
    steps = list(ladder) if ladder else [np.arange(x.shape[0])]
    xr, yr = xs[steps[0]], ys[steps[0]]
    best: tuple[float, np.ndarray] | None = None
    for r in range(restarts):
        ls0 = np.zeros(d) if r == 0 else rng.uniform(math.log(0.2), math.log(5.0), d)
        sn0 = max(0.1 * math.sqrt(var_y), 2.0 * noise_std_min)
        theta0 = np.concatenate([ls0, [0.5 * math.log(var_y), math.log(sn0)]])
        theta0 = np.clip(theta0, [b[0] for b in bounds], [b[1] for b in bounds])
        loss, theta = _minimise(xr, yr, theta0, bounds, max_iter)
        if math.isfinite(loss) and (best is None or loss < best[0]):
            best = (loss, theta)
    if best is None:
        raise FitError("the marginal likelihood could not be evaluated from any start; "
                       "raise noise_std_min or check the labels for outliers")
    theta = best[1]
    for rows, iters in zip(steps[1:], ladder_iter, strict=False):
        if iters <= 0:
            continue
        loss, theta_f = _minimise(xs[rows], ys[rows], theta, bounds, iters)
        if math.isfinite(loss):
            theta = theta_f
    return Hyper(np.exp(theta[:d]), float(np.exp(2 * theta[d])), float(np.exp(2 * theta[d + 1])))


@dataclass(frozen=True)
class ExactPosterior:
    """chol: lower Cholesky of K + s^2 I (n, n); weights: (K + s^2 I)^-1 (y - m) (n,)."""

    chol: Tensor
    weights: Tensor
    jitter: float


def exact_posterior(x: FloatArray, y: FloatArray, hyper: Hyper) -> ExactPosterior:
    """Posterior of the GP at standardised inputs x (n, d) with centred labels y (n,)."""
    xs = torch.as_tensor(x, dtype=DTYPE)
    ls = torch.as_tensor(hyper.length_scales, dtype=DTYPE)
    K = se_ard(xs, xs, ls, torch.tensor(hyper.signal_variance, dtype=DTYPE))
    K = K + hyper.noise_variance * torch.eye(x.shape[0], dtype=DTYPE)
    L, jitter = cholesky(K)
    w = torch.cholesky_solve(torch.as_tensor(y, dtype=DTYPE)[:, None], L)[:, 0]
    return ExactPosterior(L, w, jitter)
