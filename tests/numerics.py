"""Rounding-error bounds for tests that compare two code paths (the one home of them).

Two paths that compute the same quantity in another order (a BLAS gemv against a gemm, a
SIMD loop against a scalar one, a compiled twin against its numpy reference) agree only to
rounding, and how closely depends on the kernel the CPU picks. A test therefore compares them
within an a-priori bound of float64 arithmetic that holds for every order of the operations
(Higham, *Accuracy and Stability of Numerical Algorithms*, 2nd ed., ch. 2-3 for sums and
products, ch. 9-10 for solves, ch. 10.3 for the exponential), computed from the actual sizes:
the number of terms ``n``, their total magnitude, a condition number. Each path lies within
``b`` of the exact value, so the two differ by at most ``2 b``.

Where two paths do the same operations in the same order (a rerun, a copy, the same call)
the tests keep exact equality and say so; ``make test`` reruns the tests marked
``numerics`` under another CPU dispatch (``tests/dispatch_env.py``) to hold both to it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

EPS = float(np.finfo(np.float64).eps)
"""2.2e-16: the spacing of float64 at 1; one ulp of x is at most EPS |x|"""
U = EPS / 2
"""the unit roundoff: fl(a op b) = (a op b)(1 + d) with |d| <= U for + - * / sqrt"""
FN = EPS
"""relative error of one float64 sin, cos, tan, exp, expm1, log, arctan: <= 1 ulp, i.e. EPS
relative (numpy's own accuracy tests hold its float64 ufuncs to 1 ulp on every dispatch,
``numpy/_core/tests/data/umath-validation-set-*.csv``; glibc's manual lists 1 ulp on x86_64)"""


def gamma(n: float) -> float:
    """Higham's gamma_n = n U / (1 - n U): the relative error of n chained roundings."""
    if n * U >= 1.0:
        raise ValueError(f"gamma_n needs n U < 1, got n = {n}")
    return n * U / (1.0 - n * U)


def sum_bound(n: int, scale: ArrayLike) -> NDArray[np.float64]:
    """|fl(sum) - sum| of ``n`` terms in any order and blocking: gamma_{n-1} sum |x_i|
    (``scale``)."""
    return gamma(max(n - 1, 0)) * np.asarray(scale, dtype=np.float64)


def dot_bound(n: int, scale: ArrayLike) -> NDArray[np.float64]:
    """|fl(a . b) - a . b| of an ``n``-term dot product in any order, FMA or not:
    gamma_n sum |a_i b_i| (``scale``)."""
    return gamma(n) * np.asarray(scale, dtype=np.float64)


def matmul_bound(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Elementwise |fl(a @ b) - a @ b| (batched like ``@``): gamma_k |a| @ |b|, k the inner
    dimension."""
    aa, bb = np.abs(np.asarray(a, dtype=np.float64)), np.abs(np.asarray(b, dtype=np.float64))
    k = bb.shape[-2] if bb.ndim > 1 else bb.shape[0]
    return gamma(k) * (aa @ bb)


def solve_rel_bound(A: ArrayLike) -> float:
    """Relative (inf-norm) forward error of a backward-stable solve of the n x n system A
    (LU with partial pivoting, Cholesky): first order, cond_inf(A) n gamma_{3n} (backward
    error |dA| <= gamma_{3n} |L||U| with the growth ||L||U|| <= n ||A|| taken for the small,
    well-scaled systems of these tests; Higham Thm. 9.4, 10.4)."""
    a = np.asarray(A, dtype=np.float64)
    n = a.shape[-1]
    return float(np.linalg.cond(a, np.inf)) * n * gamma(3 * n)


def expm_bounds(M: ArrayLike, squarings: int, order: int = 9) -> tuple[float, float]:
    """(truncation, rounding) relative inf-norm error bounds of the Taylor-``order`` scaling
    and squaring exponential of ``adt.controller.discretise`` (Horner after dividing M by
    N = 2^``squarings``, then N squarings), for one matrix M (m, m).

    * truncation, rigorous: T = e^X (I + F) with X = M / N, ||F|| <= e^||X|| ||R||,
      ||R|| <= ||X||^(order+1) / (order+1)! / (1 - ||X|| / (order+2)) (the series' tail);
      F commutes with e^X, so ||T^N - e^M|| <= ||e^M|| ((1 + ||F||)^N - 1).
    * rounding, first order (Higham 10.3): Horner's ``order`` stages of m-term products err
      by <= order gamma_{m+1} e^(2 ||X||) relative; squaring E_j -> E_j^2 doubles a relative
      error d and adds gamma_m, both times K_j = || |E_j|^2 || / ||E_j^2|| (the squaring's
      cancellation; E_j = e^(M / 2^j) from scipy).
    """
    import scipy.linalg

    m = np.asarray(M, dtype=np.float64)
    n_sq = 2**squarings
    x = float(np.linalg.norm(m, np.inf)) / n_sq
    tail = x ** (order + 1) / math.factorial(order + 1) / (1.0 - x / (order + 2))
    trunc = (1.0 + math.exp(x) * tail) ** n_sq - 1.0
    d = order * gamma(m.shape[-1] + 1) * math.exp(2.0 * x)
    for j in range(squarings, 0, -1):
        e = scipy.linalg.expm(m / 2.0**j)
        k = float(np.linalg.norm(np.abs(e) @ np.abs(e), np.inf)
                  / np.linalg.norm(e @ e, np.inf))
        d = k * (2.0 * d + gamma(m.shape[-1]))
    return trunc, d


def assert_within(actual: ArrayLike, desired: ArrayLike, bound: ArrayLike,
                  err_msg: str = "") -> None:
    """|actual - desired| <= bound elementwise (``bound`` broadcasts); NaN must meet NaN.
    The message names the worst element and its share of the bound."""
    a, d, b = np.broadcast_arrays(np.asarray(actual, dtype=np.float64),
                                  np.asarray(desired, dtype=np.float64),
                                  np.asarray(bound, dtype=np.float64))
    nan = np.isnan(a) | np.isnan(d)
    if not np.array_equal(np.isnan(a), np.isnan(d)):
        raise AssertionError(f"{err_msg}: NaN at different places")
    diff = np.where(nan, 0.0, np.abs(a - d))
    ratio = np.divide(diff, b, out=np.where(diff > 0, np.inf, 0.0), where=b > 0)
    if np.all(ratio <= 1.0):
        return
    i = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    raise AssertionError(
        f"{err_msg}: |actual - desired| exceeds its bound at {len(np.flatnonzero(ratio > 1))}"
        f" of {ratio.size} elements; worst at {tuple(int(j) for j in i)}: actual "
        f"{a[i]!r}, desired {d[i]!r}, difference "
        f"{diff[i]:.3e}, bound {b[i]:.3e} ({ratio[i]:.3g} x)")


def rts_bound(x_prior: NDArray[np.float64], P_prior: NDArray[np.float64],
              x_post: NDArray[np.float64], P_post: NDArray[np.float64],
              F: NDArray[np.float64], dF: ArrayLike = 0.0
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """How far two implementations of the RTS smoother over the same filter steps (n, d) /
    (n, d, d), F (n - 1, d, d), may differ: bounds (n, d) on the smoothed means and
    standard deviations.

    Step k: C = P_post F^T P_prior[k+1]^-1 (a d-term product, then a solve:
    solve_rel_bound), x_s = x_post + C (x_s[k+1] - x_prior[k+1]) and P_s = P_post + C (P_s[k+1]
    - P_prior[k+1]) C^T (d + 2 and 2d + 2 roundings over their terms); each path errs by
    that much, and the later step's difference comes back through |C| (and |C| . |C^T|).
    ``dF`` bounds a difference between the two paths' F. sd = sqrt(var) errs by
    min(sqrt(dv), dv / (2 sd)) + U sd.
    """
    n, d = x_post.shape
    bx, bv = np.zeros((n, d)), np.zeros((n, d, d))
    xs, Ps = x_post[-1].copy(), P_post[-1].copy()
    sd = np.empty((n, d))
    sd[-1] = np.sqrt(np.diag(Ps))
    dFa = np.broadcast_to(np.asarray(dF, dtype=np.float64), F.shape)
    for k in range(n - 2, -1, -1):
        Pp, Pk = P_prior[k + 1], P_post[k]
        ipp = np.abs(np.linalg.inv(Pp))
        C = np.linalg.solve(Pp, F[k] @ Pk).T
        dC = (solve_rel_bound(Pp) * np.abs(C)
              + (gamma(d) * np.abs(Pk) @ np.abs(F[k].T) + np.abs(Pk) @ dFa[k].T) @ ipp)
        r, M = xs - x_prior[k + 1], Ps - Pp
        own_x = (gamma(d + 2) * (np.abs(x_post[k]) + np.abs(C) @ (np.abs(xs)
                                                                    + np.abs(x_prior[k + 1])))
                 + dC @ np.abs(r))
        own_p = (gamma(2 * d + 2) * (np.abs(Pk) + np.abs(C) @ (np.abs(Ps) + np.abs(Pp))
                                     @ np.abs(C.T))
                 + 2 * dC @ np.abs(M) @ np.abs(C.T))
        bx[k] = 2 * own_x + np.abs(C) @ bx[k + 1]
        bv[k] = 2 * own_p + np.abs(C) @ bv[k + 1] @ np.abs(C.T)
        xs, Ps = x_post[k] + C @ r, Pk + C @ M @ C.T
        sd[k] = np.sqrt(np.clip(np.diag(Ps), 0.0, None))
    dv = np.diagonal(bv, axis1=1, axis2=2)
    dsd = np.minimum(np.sqrt(dv), dv / np.maximum(2 * sd, 1e-300)) + U * sd
    return bx, dsd


def follow_lag_bound(g: ArrayLike, dt: ArrayLike, lag_s: float, start: float,
                     closed_form: bool = True) -> NDArray[np.float64]:
    """One evaluation's rounding bound (n,) on ``adt.sideslip.follow_lag``'s alpha.

    * closed form (short inputs): e^-s_i (start + sum_{j<=i} gain_j g_j e^s_j) with s =
      cumsum(dt) / lag is i + 8 roundings and two library calls deep over terms of total
      size S_i = |start| e^-s_i + sum_j gain_j |g_j| e^(s_j - s_i); s_i itself errs by
      gamma_{i+1} s_i, so e^(s_j - s_i) by 2 gamma_{i+1} s_i relative.
    * loop (long inputs): a += gain (g - a) rounds by gamma_3 (|a| + gain |g - a|) + FN
      gain |g - a| (the gain's -expm1) per step, and (1 - gain) <= 1 carries it on.
    """
    gg = np.abs(np.asarray(g, dtype=np.float64))
    steps = np.asarray(dt, dtype=np.float64)
    s = np.cumsum(steps) / lag_s
    gain = -np.expm1(-steps / lag_s)
    n = gg.size
    if closed_form:
        out = np.empty(n)
        for i in range(n):
            S = abs(start) * math.exp(-s[i]) + float(
                np.sum(gain[: i + 1] * gg[: i + 1] * np.exp(s[: i + 1] - s[i])))
            out[i] = (gamma(i + 8) + 2 * FN + 2 * gamma(i + 1) * s[i]) * S
        return out
    out = np.empty(n)
    a, b = abs(start), 0.0
    for i in range(n):
        step = gamma(3) * (a + gain[i] * (gg[i] + a)) + FN * gain[i] * (gg[i] + a)
        b = (1 - gain[i]) * b + step
        a = max(a, gg[i])
        out[i] = b
    return out


def runtime_bounds(arrays: Mapping[str, NDArray[np.float64]], z: NDArray[np.float64],
                   solve_vs_inverse: bool = False
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """One evaluation's rounding bounds on a GP sideslip model's mean (b,), gradient (b, 3)
    and latent variance (b,) at z (b, 3), from its kernel data (``kernel.npz``'s arrays; the
    variance needs ``var_neg`` and ``var_pos``): whichever path computes them (the numpy
    runtime's batch or one-point path, torch's posterior).

    Every path builds k_i = sf^2 exp(xu_i . u - |u|^2 / 2 - |xu_i|^2 / 2) (u = z scaled by
    input scale and length scales, xu_i the support's) from a few-term dot product: its
    exponent errs by <= gamma_12 S_i, S_i = |xu_i| |u| + |u|^2 / 2 + |xu_i|^2 / 2 + |log sf^2|
    (the scaling's own roundings included), so k_i by r_i = gamma_12 S_i + 2 FN relative.
    The mean is an n-term dot product: gamma_{n+1} (|m0| + sum |k_i w_i|) + sum r_i |k_i w_i|
    (sum |k_i w_i| can be 1e4 x |mean|: the weights cancel). The gradient g_j = (sum k_i w_i
    xu_ij - u_j sum k_i w_i) / c_j likewise, with 3 more roundings. The variance sf^2 - |V k|^2
    (+ |V+ k|^2): (V k)_r errs by D_r = gamma_n (|V| |k|)_r + (|V| (r k))_r, and by
    gamma_n (|V| |L| |V| |k|)_r more where one path solves L v = k and another multiplies by
    V = L^-1 (``solve_vs_inverse``); |v|^2 then by 2 sum |v_r| D_r + gamma_n |v|^2.
    """
    a = {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()}
    c = a["input_scale"] * a["length_scales"]
    xu = (a["support"] - a["input_offset"]) / c
    u = (np.atleast_2d(z) - a["input_offset"]) / c
    n = xu.shape[0]
    sf2 = float(a["signal_variance"])
    s = (np.abs(u) @ np.abs(xu).T + 0.5 * (u**2).sum(1)[:, None]
         + 0.5 * (xu**2).sum(1)[None, :] + abs(math.log(sf2)))
    k = sf2 * np.exp(-0.5 * ((u[:, None, :] - xu[None, :, :]) ** 2).sum(-1))
    r = gamma(12) * s + 2 * FN
    kw = np.abs(k * a["weights"])
    mean = gamma(n + 1) * (abs(float(a["mean"])) + kw.sum(1)) + (r * kw).sum(1)
    rj = gamma(n) * (kw @ np.abs(xu)) + (r * kw) @ np.abs(xu)
    r3 = (gamma(n) * kw.sum(1) + (r * kw).sum(1))[:, None]
    grad = (rj + np.abs(u) * r3
            + gamma(3) * (kw @ np.abs(xu) + np.abs(u) * kw.sum(1)[:, None])) / c
    var = np.full(u.shape[0], gamma(2) * sf2)
    for name in ("var_neg", "var_pos"):
        v = a.get(name)
        if v is None or not v.size:
            continue
        vk = k @ v.T
        d = gamma(n) * (k @ np.abs(v).T) + (r * k) @ np.abs(v).T
        if solve_vs_inverse and name == "var_neg":
            d += gamma(n) * (((k @ np.abs(v).T) @ np.abs(np.linalg.inv(v)).T) @ np.abs(v).T)
        var = var + 2 * (np.abs(vk) * d).sum(1) + (gamma(n) + gamma(2)) * (vk**2).sum(1)
    return mean, grad, var


def poly_exp_bound(e: ArrayLike, squarings: int = 6, degree: int = 8) -> NDArray[np.float64]:
    """Relative error bound of ``adt.controller.graybox_compiled``'s exp(e) =
    p(e / 2^s)^(2^s), p the degree-d Taylor polynomial by Horner (FMA or not), for e >= -2^s
    (below, the term is at most e^(-2^s) and counted absolutely by the caller): the remainder
    |r|^(d+1) / (d+1)! e^|r| and Horner's gamma_2d, both 2^s-fold through the squarings,
    and the squarings' own roundings (2^s - 1) U."""
    r = np.maximum(np.asarray(e, dtype=np.float64), -(2.0**squarings)) / 2.0**squarings
    trunc = np.abs(r) ** (degree + 1) / math.factorial(degree + 1) * np.exp(np.abs(r))
    return 2.0**squarings * (trunc + gamma(2 * degree)) + (2.0**squarings - 1) * U
