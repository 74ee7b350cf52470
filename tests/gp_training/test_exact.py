"""Exact GP pieces: the marginal likelihood's gradient, the Cholesky policy, the noise floor."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from adt.errors import AdtError, FitError
from adt.gp_training.exact import (
    DTYPE,
    Hyper,
    _bfgs_update,
    _fd_hessian,
    _minimise,
    _newton,
    _nll_and_grad,
    _pairwise_sq,
    cholesky,
    exact_posterior,
    learn_hyperparameters,
    neg_log_marginal_likelihood,
)
from numerics import assert_within, gamma, solve_rel_bound


def _toy(n: int = 80, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3))
    y = 0.05 * np.sin(x[:, 0]) + 0.01 * x[:, 1] * x[:, 2] + rng.normal(0, 0.003, n)
    return x, y - y.mean()


def test_analytic_gradient_matches_finite_differences() -> None:
    x, y = _toy()
    R, yt = _pairwise_sq(torch.as_tensor(x, dtype=DTYPE)), torch.as_tensor(y, dtype=DTYPE)
    theta = np.array([0.1, -0.3, 0.5, math.log(0.05), math.log(0.01)])
    _, grad = _nll_and_grad(theta, R, yt)
    fd = np.empty_like(theta)
    for j in range(theta.size):
        e = np.zeros_like(theta)
        e[j] = 1e-6
        fd[j] = (_nll_and_grad(theta + e, R, yt)[0] - _nll_and_grad(theta - e, R, yt)[0]) / 2e-6
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-7)


@pytest.mark.numerics
def test_nll_matches_the_closed_form() -> None:
    x, y = _toy(30)
    h = Hyper(np.array([1.0, 2.0, 0.5]), 0.01, 1e-4)
    d2 = (((x[:, None, :] - x[None, :, :]) / h.length_scales) ** 2).sum(-1)
    K = h.signal_variance * np.exp(-0.5 * d2) + h.noise_variance * np.eye(30)
    ref = 0.5 * y @ np.linalg.solve(K, y) + 0.5 * np.linalg.slogdet(K)[1]
    ref += 15 * math.log(2 * math.pi)
    # torch (Cholesky) against numpy (LU): each path's K errs by dK <= gamma_8 (1 + d2) |K|
    # (the exponent's sums, exp, the noise), its solve by numerics.solve_rel_bound; so
    # y^T K^-1 y by |a|^T dK |a| + solve_rel |y| . |a| (a = K^-1 y) and log det K by
    # sum |K^-1| * (dK + 30 gamma_90 |K|) (the factorisation's backward error, growth 30)
    a = np.linalg.solve(K, y)
    dK = gamma(8) * (1 + d2) * np.abs(K)
    quad = np.abs(a) @ dK @ np.abs(a) + solve_rel_bound(K) * np.abs(y) @ np.abs(a)
    logdet = float(np.sum(np.abs(np.linalg.inv(K)) * (dK + 30 * gamma(90) * np.abs(K))))
    one = (0.5 * quad + 0.5 * logdet + gamma(4) * (abs(ref) + 15 * math.log(2 * math.pi))) / 30
    assert_within(neg_log_marginal_likelihood(x, y, h), ref / 30, 2 * one, "nll")


def test_cholesky_adds_jitter_then_gives_advice() -> None:
    v = torch.ones(5, 1, dtype=DTYPE)
    L, jitter = cholesky(v @ v.T)  # rank one: needs jitter
    assert jitter > 0 and torch.isfinite(L).all()
    bad = -torch.eye(4, dtype=DTYPE)
    with pytest.raises(FitError, match="noise_std_min") as err:
        cholesky(bad)
    assert isinstance(err.value, AdtError) and isinstance(err.value, RuntimeError)


def test_learned_noise_respects_the_floor() -> None:
    x, y = _toy(120)
    floor = 0.02
    h = learn_hyperparameters(x, y, noise_std_min=floor, restarts=2, max_iter=40)
    assert math.sqrt(h.noise_variance) >= floor * (1 - 1e-9)  # exp(log floor): a few ulp
    post = exact_posterior(x, y, h)
    assert post.weights.shape == (120,)


def test_learning_fits_a_smooth_function() -> None:
    x, y = _toy(150, seed=1)
    h = learn_hyperparameters(x, y, noise_std_min=1e-3, restarts=2, max_iter=60)
    assert math.sqrt(h.noise_variance) < 0.01  # close to the true 0.003, far below std(y)
    assert h.length_scales[0] < 5.0  # phi-like input is relevant


def test_value_only_evaluation_above_f_max() -> None:
    x, y = _toy(60)
    R, yt = _pairwise_sq(torch.as_tensor(x, dtype=DTYPE)), torch.as_tensor(y, dtype=DTYPE)
    theta = np.array([0.1, -0.3, 0.5, math.log(0.05), math.log(0.01)])
    f, g = _nll_and_grad(theta, R, yt)
    f2, g2 = _nll_and_grad(theta, R, yt, f_max=f - 1.0)  # not below f_max: no gradient
    assert f2 == f and not g2.any() and g.any()


@pytest.mark.numerics
def test_bfgs_update_meets_the_secant_equation() -> None:
    H = np.diag([2.0, 1.0, 0.5])
    ds, dg = np.array([0.1, -0.2, 0.05]), np.array([0.05, -0.1, 0.04])
    H1 = _bfgs_update(H, ds, dg, first=True)
    # H1 ds = dg holds algebraically; in floats H1's entries err by gamma_12 of their terms
    # |H| + |Hs||Hs|^T / sHs + |dg||dg|^T / sy, each times the relative error of the
    # curvatures sy and sHs (3-term sums: cancellation |ds| . |dg| / sy), then the product
    Hs, sy = H @ ds, float(ds @ dg)
    sHs = float(ds @ Hs)
    Hs, sHs, Hsc = Hs * (sy / sHs), sy, H * (sy / sHs)
    terms = np.abs(Hsc) + np.outer(np.abs(Hs), np.abs(Hs)) / sHs + np.outer(np.abs(dg),
                                                                          np.abs(dg)) / sy
    cancel = 1 + float(np.abs(ds) @ np.abs(dg)) / sy + float(np.abs(ds) @ np.abs(H)
                                                             @ np.abs(ds)) / float(ds @ H @ ds)
    assert_within(H1 @ ds, dg, gamma(12) * cancel * terms @ np.abs(ds), "secant")
    assert np.all(np.linalg.eigvalsh(H1) > 0)
    assert _bfgs_update(H, ds, -dg, first=False) is H  # negative curvature: unchanged


def test_newton_from_a_subset_reaches_the_full_optimum() -> None:
    x, y = _toy(300, seed=2)
    xs, ys = torch.as_tensor(x, dtype=DTYPE), torch.as_tensor(y, dtype=DTYPE)
    bounds = [(math.log(0.01), math.log(1000.0))] * 3 + [(math.log(1e-3), 0.0)] * 2
    theta0 = np.array([0.0, 0.0, 0.0, math.log(0.05), math.log(0.01)])
    _, sub = _minimise(xs[:100], ys[:100], theta0, bounds, 60)
    f_full, _ = _minimise(xs, ys, sub, bounds, 200)
    H = _fd_hessian(xs[:100], ys[:100], sub)
    assert np.all(np.linalg.eigvalsh(H) > 0)
    theta, _, factor = _newton(xs, ys, sub, H, bounds, 8)
    assert factor > 0
    R = _pairwise_sq(xs)
    f_sub = _nll_and_grad(sub, R, ys)[0]
    f_newton = _nll_and_grad(theta, R, ys)[0]
    assert f_newton <= f_sub
    # within the stopping tolerance (0.05 nat in all) of L-BFGS run to convergence
    assert (f_newton - f_full) * 300 < 0.1
