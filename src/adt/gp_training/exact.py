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
from adt.gp_training.covariance import se_ard
from adt.numeric import FloatArray

DTYPE = torch.float64
SMALL = 6000  # rows up to which torch runs on one thread (the search and the posterior)
LBFGS_FTOL = 1e-6  # relative; the Newton steps on the bigger covers refine further
MAX_STEP = 0.3  # largest Newton step of a log-hyperparameter
NAT_TOL = 0.05  # Newton refinement stops when the predicted gain in log p(y) is below [nat]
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
    for rel in JITTERS:
        if rel:
            Kj = K.clone()
            Kj.diagonal().add_(rel * scale)
        L, info = torch.linalg.cholesky_ex(Kj if rel else K)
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
    return diff.square_()


def _nll_and_grad(
    theta: np.ndarray, R: Tensor, y: Tensor, f_max: float = math.inf
) -> tuple[float, np.ndarray]:
    """-log p(y) / n and its gradient in theta = (log l (d,), log sigma_F, log sigma_n).

    R (d, n, n) are the squared input differences; the gradient is analytic,
    0.5 tr((K^-1 - a a^T) dK/dtheta) / n, which costs one Cholesky and one inverse (torch's
    autograd through the Cholesky is several times slower). Where the value is not below
    ``f_max`` the gradient is skipped (zeros): a rejected line-search point costs one
    Cholesky only. The kernel and the length-scale
    gradients are matrix-vector products with R viewed as (d, n^2); no (n, n, d) tensor.
    """
    d, n = R.shape[0], R.shape[1]
    inv_l2 = torch.as_tensor(np.exp(-2.0 * theta[:d]), dtype=DTYPE)
    sf2, sn2 = math.exp(2.0 * theta[d]), math.exp(2.0 * theta[d + 1])
    Rf = R.reshape(d, n * n)
    Kf = ((-0.5 * inv_l2)[None, :] @ Rf).view(n, n).exp_().mul_(sf2)
    K = Kf.clone()
    K.diagonal().add_(sn2)
    L, info = torch.linalg.cholesky_ex(K)
    if int(info) != 0:
        return math.inf, np.zeros_like(theta)
    c = torch.linalg.solve_triangular(L, y[:, None], upper=False)
    a = torch.linalg.solve_triangular(L.T, c, upper=True)[:, 0]
    nll = (0.5 * float(c.square().sum()) + float(torch.log(L.diagonal()).sum())) / n
    nll += 0.5 * math.log(2 * math.pi)
    if nll >= f_max:
        return nll, np.zeros_like(theta)
    M = torch.cholesky_inverse(L)
    if not M.is_contiguous():
        M = M.T  # symmetric: its transpose is the same matrix, in row-major order
    M.addr_(a, a, alpha=-1.0)
    trace = float(M.diagonal().sum())
    M.mul_(Kf)
    grad = np.empty(d + 2)
    grad[:d] = 0.5 * inv_l2.numpy() * (Rf @ M.reshape(-1)).numpy() / n
    grad[d] = float(M.sum()) / n
    grad[d + 1] = trace * sn2 / n
    return nll, grad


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
            options={"maxiter": max_iter, "ftol": LBFGS_FTOL},
        )
    return float(res.fun), np.asarray(res.x)


def _fd_hessian(x: Tensor, y: Tensor, theta: np.ndarray, h: float = 1e-4) -> np.ndarray:
    """Hessian (p, p) of the per-row -log p(y) in theta by central differences of the
    analytic gradient, made positive definite (eigenvalues clipped); 2p evaluations."""
    p = theta.shape[0]
    H = np.empty((p, p))
    with _one_thread(x.shape[0]):
        R = _pairwise_sq(x)
        for j in range(p):
            e = np.zeros(p)
            e[j] = h
            up, down = _nll_and_grad(theta + e, R, y)[1], _nll_and_grad(theta - e, R, y)[1]
            H[:, j] = (up - down) / (2 * h)
    H = 0.5 * (H + H.T)
    w, V = np.linalg.eigh(H)
    w = np.maximum(w, max(float(w.max()), 1e-12) * 1e-6)
    return np.asarray((V * w) @ V.T)


def _bfgs_update(H: np.ndarray, ds: np.ndarray, dg: np.ndarray, *, first: bool) -> np.ndarray:
    """BFGS update of the Hessian approximation H with step ds and gradient change dg;
    on the first step H is first scaled to the curvature dg . ds along ds. Skipped (H
    returned) where the curvature is not positive."""
    sy = float(ds @ dg)
    Hs = H @ ds
    sHs = float(ds @ Hs)
    if sy <= 1e-12 or sHs <= 1e-12:
        return H
    if first:
        H = H * (sy / sHs)
        Hs, sHs = Hs * (sy / sHs), sy
    return H - np.outer(Hs, Hs) / sHs + np.outer(dg, dg) / sy


def _newton(
    x: Tensor, y: Tensor, theta: np.ndarray, H: np.ndarray, bounds: list[tuple[float, float]],
    steps: int,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Up to ``steps`` damped Newton steps on -log p(y | x) with a fixed Hessian ``H`` (from a
    smaller nested cover), rescaled after the first step to the curvature seen along it (the
    per-row curvature shrinks as the cover gets denser) and then BFGS-updated. Returns
    (theta, H, that first rescaling factor; 1 when there was no step).

    Parameters at a bound whose gradient points outwards stay there; each step halves its
    length until the likelihood improves (at most 4 times), else the refinement stops.
    One evaluation per accepted step: the cheap way to move from a subset's optimum to the
    optimum on all rows, where each evaluation costs a Cholesky and an inverse.
    """
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    with _one_thread(x.shape[0]):
        R = _pairwise_sq(x)
        f, g = _nll_and_grad(theta, R, y)
        if not math.isfinite(f):
            return theta, H, 1.0
        first = True
        factor = 1.0
        for _ in range(steps):
            free = ~(((theta <= lo + 1e-9) & (g > 0)) | ((theta >= hi - 1e-9) & (g < 0)))
            if not free.any():
                break
            step = np.zeros_like(theta)
            step[free] = -np.linalg.solve(H[np.ix_(free, free)], g[free])
            biggest = float(np.abs(step).max())
            if biggest > MAX_STEP:  # a trust region: the Hessian is only an estimate
                step *= MAX_STEP / biggest
            if -float(g @ step) * x.shape[0] < 2.0 * NAT_TOL:  # predicted gain below tol
                break
            t = 1.0
            for _halving in range(5):
                cand = np.clip(theta + t * step, lo, hi)
                fc, gc = _nll_and_grad(cand, R, y, f_max=f)
                if fc < f:
                    break
                t *= 0.5
            else:
                break
            ds, dg = cand - theta, gc - g
            theta, f, g = cand, fc, gc
            if first and float(ds @ dg) > 0:
                factor = float(ds @ dg) / float(ds @ H @ ds)
            H = _bfgs_update(H, ds, dg, first=first)
            first = False
    return theta, H, factor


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
    length_scale_min: float = 0.01,
) -> Hyper:
    """Maximise the log marginal likelihood of centred labels y (n,) at inputs x (n, d).

    ``ladder`` are row index sets of growing size (nested covers of x). The restarts run
    L-BFGS-B (scipy, analytic gradient in torch) on the first set (all rows when empty), from
    length scales 1 and log-uniform draws in [0.2, 5]. The best start is then refined on
    each following set by up to ``ladder_iter`` damped Newton steps (:func:`_newton`) with a
    Hessian from finite differences on the first set, rescaled and BFGS-updated on the way
    (the last set is typically all rows): a few evaluations on the big sets instead of an
    L-BFGS run there. Bounds: length scales in [``length_scale_min``, 1000] (standardised
    units), the noise std at least ``noise_std_min`` [rad].
    """
    rng = np.random.default_rng(seed)
    xs = torch.as_tensor(x, dtype=DTYPE)
    ys = torch.as_tensor(y, dtype=DTYPE)
    d = x.shape[1]
    var_y = max(float(np.var(y)), noise_std_min**2 * 10)
    ls_lo = math.log(length_scale_min)
    bounds = [(ls_lo, max(math.log(1000.0), ls_lo + 1.0))] * d + [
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
    rungs = [(rows, it) for rows, it in zip(steps[1:], ladder_iter, strict=False) if it > 0]
    if rungs:  # Newton steps on each bigger cover, the Hessian carried from rung to rung
        H = _fd_hessian(xr, yr, theta)
        factor = 1.0
        for rows, iters in rungs:  # pre-scaled by the curvature change seen one rung before
            theta, H, factor = _newton(xs[rows], ys[rows], theta, H * factor, bounds, iters)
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
    with _one_thread(x.shape[0]):
        K = se_ard(xs, xs, ls, torch.tensor(hyper.signal_variance, dtype=DTYPE))
        K.diagonal().add_(hyper.noise_variance)
        L, jitter = cholesky(K)
        c = torch.linalg.solve_triangular(L, torch.as_tensor(y, dtype=DTYPE)[:, None], upper=False)
        w = torch.linalg.solve_triangular(L.T, c, upper=True)[:, 0]
    return ExactPosterior(L, w, jitter)
