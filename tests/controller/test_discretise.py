"""ZOH discretisation: the batched exponential against scipy, the affine model against RK4."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from adt.controller.discretise import expm_batched, zoh_affine
from adt.controller.models import KinematicPrediction, Sideslip, linearise
from adt.vehicle.kinematic import slip_rhs
from adt.vehicle.params import KinematicParams
from numerics import assert_within, expm_bounds, gamma

P = KinematicParams()
pytestmark = pytest.mark.numerics


def _squarings(M: np.ndarray) -> int:
    """expm_batched's squarings for the stack M (n, m, m): one number for all (theta 0.5)."""
    norm = float(np.max(np.abs(M).sum(-1)))
    return max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0


def _expm_bound(Mk: np.ndarray, squarings: int) -> float:
    """|expm_batched(Mk) - scipy's| per element: ||e^M|| (truncation + 2 rounding) of
    numerics.expm_bounds (scipy's Pade 13 is accurate to rounding: Al-Mohy and Higham 2009;
    its rounding is taken as large as ours)."""
    trunc, rounding = expm_bounds(Mk, squarings)
    return float(np.linalg.norm(scipy.linalg.expm(Mk), np.inf)) * (trunc + 2 * rounding)


def _zoh_errors(A: np.ndarray, B: np.ndarray, c: np.ndarray, dt: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """zoh_affine's error against the exact discretisation: per stage (n,) a bound on every
    element of its scaled exponential (_expm_bound on M = [[A, [B c] / scale] dt; 0]), and
    the column scales (n, 3) it multiplies [Bd cd] by."""
    G = np.concatenate([B, c[:, :, None]], axis=2)
    scale = np.maximum(np.max(np.abs(G), axis=1), 1e-300)
    Ms = np.zeros((A.shape[0], 9, 9))
    Ms[:, :6, :6], Ms[:, :6, 6:] = A * dt, G / scale[:, None, :] * dt
    sq = _squarings(Ms)
    return np.array([_expm_bound(Ms[k], sq) for k in range(A.shape[0])]), scale


def _rk4_error(M: np.ndarray, z0: np.ndarray, t: float, n: int) -> np.ndarray:
    """|RK4 - exact| (m,) of z' = M z over t in n steps, and the loop's rounding: RK4 of a
    linear ODE is the matrix power T4(h M)^n, so its truncation error is computed as
    |T4^n z0 - e^(t M) z0| (the matrices' own rounding, ~ n gamma_m, is far below it), and
    each step's s + h/6 (...) rounds by gamma_8 (|s| + h |k|) (kept, not amplified:
    ||T4|| ~ 1 over these steps)."""
    h = t / n
    X = h * M
    T4 = np.eye(M.shape[0]) + X + X @ X / 2 + X @ X @ X / 6 + X @ X @ X @ X / 24
    want = scipy.linalg.expm(t * M) @ z0
    got = np.linalg.matrix_power(T4, n) @ z0
    scale = np.abs(want) + h * np.abs(M) @ np.abs(want)
    return np.abs(got - want) + n * gamma(8) * scale + n * gamma(M.shape[0]) * np.abs(want)


def _rk4(f, x, t, n):  # type: ignore[no-untyped-def]
    h = t / n
    for _ in range(n):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def _stages(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.column_stack([
        rng.uniform(-50, 50, n), rng.uniform(-50, 50, n), rng.uniform(-np.pi, np.pi, n),
        rng.uniform(-0.7, 0.7, n), rng.uniform(-0.2, 0.2, n), rng.uniform(0.5, 8.0, n),
    ])
    u = np.column_stack([rng.uniform(0, 8, n), rng.uniform(-0.2, 0.2, n)])
    return x, u


def test_expm_batched_matches_scipy_per_stage() -> None:
    rng = np.random.default_rng(1)
    M = rng.normal(size=(20, 9, 9)) * np.linspace(0.01, 3.0, 20)[:, None, None]
    E = expm_batched(M)
    sq = _squarings(M)
    for k in range(20):
        assert_within(E[k], scipy.linalg.expm(M[k]), _expm_bound(M[k], sq), f"stage {k}")


def test_zoh_of_linearised_model_matches_scipy_expm() -> None:
    x, u = _stages(20)
    z = np.zeros(20)
    f, A, B = linearise(P, Sideslip(z, z, None, True), x, u)
    c = f - np.einsum("nij,nj->ni", A, x) - np.einsum("nij,nj->ni", B, u)
    Ad, Bd, cd = zoh_affine(A, B, c, 0.3)
    # zoh_affine exponentiates M with [B c] scaled to unit columns (exact in the limit: the
    # columns enter linearly) and scales back; scipy takes M as it is. Each within its
    # _expm_bound, the scaled one's times the column scale
    G = np.concatenate([B, c[:, :, None]], axis=2)
    scale = np.maximum(np.max(np.abs(G), axis=1), 1e-300)  # (n, 3)
    Ms = np.zeros((20, 9, 9))
    Ms[:, :6, :6], Ms[:, :6, 6:] = A * 0.3, G / scale[:, None, :] * 0.3
    sq = _squarings(Ms)
    for k in range(20):
        M = np.zeros((9, 9))
        M[:6, :6], M[:6, 6:8], M[:6, 8] = A[k], B[k], c[k]
        E = scipy.linalg.expm(M * 0.3)
        ours = _expm_bound(Ms[k], sq) * (1 + gamma(2))
        theirs = float(np.linalg.norm(E, np.inf)) * expm_bounds(M * 0.3, _squarings(
            M[None] * 0.3))[1]
        assert_within(Ad[k], E[:6, :6], ours + theirs, f"Ad {k}")
        assert_within(Bd[k], E[:6, 6:8], ours * scale[k, :2] + theirs, f"Bd {k}")
        assert_within(cd[k], E[:6, 8], ours * scale[k, 2] + theirs, f"cd {k}")


def test_zoh_affine_matches_fine_rk4_of_the_affine_ode() -> None:
    x, u = _stages(5, seed=2)
    z = np.zeros(5)
    f, A, B = linearise(P, Sideslip(z, z, None, True), x, u)
    c = f - np.einsum("nij,nj->ni", A, x) - np.einsum("nij,nj->ni", B, u)
    Ad, Bd, cd = zoh_affine(A, B, c, 0.3)
    e_b, scale = _zoh_errors(A, B, c, 0.3)
    rng = np.random.default_rng(3)
    for k in range(5):
        x0 = x[k] + rng.normal(scale=0.1, size=6)
        got = Ad[k] @ x0 + Bd[k] @ u[k] + cd[k]
        want = _rk4(lambda s, k=k: A[k] @ s + B[k] @ u[k] + c[k], x0, 0.3, 300)
        # RK4's error on this linear ODE (_rk4_error), the ZOH's (_zoh_errors) times the
        # inputs (x0, u / scale_B, 1 / scale_c), and the sum Ad x0 + Bd u + cd's 14 roundings
        M = np.zeros((9, 9))
        M[:6, :6], M[:6, 6:8], M[:6, 8] = A[k], B[k], c[k]
        terms = np.abs(Ad[k]) @ np.abs(x0) + np.abs(Bd[k]) @ np.abs(u[k]) + np.abs(cd[k])
        zoh = e_b[k] * (np.abs(x0).sum() + scale[k, :2] @ np.abs(u[k]) + scale[k, 2])
        bound = (_rk4_error(M, np.concatenate([x0, u[k], [1.0]]), 0.3, 300)[:6]
                 + zoh + gamma(14) * terms)
        assert_within(got, want, bound, f"stage {k}")


def test_discrete_model_predicts_the_nonlinear_step_from_its_linearisation_point() -> None:
    """At the linearisation point only the second-order terms over one Ts remain."""
    x, u = _stages(10, seed=4)
    model = KinematicPrediction()
    ss = model.sideslip(x, np.zeros(10))
    f, A, B = linearise(P, ss, x, u)
    c = f - np.einsum("nij,nj->ni", A, x) - np.einsum("nij,nj->ni", B, u)
    Ad, Bd, cd = zoh_affine(A, B, c, 0.3)
    e_b, scale = _zoh_errors(A, B, c, 0.3)
    for k in range(10):
        lin = Ad[k] @ x[k] + Bd[k] @ u[k] + cd[k]
        nonlin = _rk4(lambda s, k=k: slip_rhs(P, s, u[k], 0.0), x[k], 0.3, 100)
        # phi, omega, vx obey linear ODEs: the ZOH is exact there in reals, so only RK4's
        # error on them (_rk4_error), the ZOH's own (_zoh_errors) and the sum's remain
        M3 = np.zeros((4, 4))
        M3[0, 1] = 1.0
        M3[1, 1], M3[1, 3] = -1 / P.T_omega, P.k_omega * u[k, 1] / P.T_omega
        M3[2, 2], M3[2, 3] = -1 / P.T_v, P.k_v * u[k, 0] / P.T_v
        terms = np.abs(Ad[k]) @ np.abs(x[k]) + np.abs(Bd[k]) @ np.abs(u[k]) + np.abs(cd[k])
        zoh = e_b[k] * (np.abs(x[k]).sum() + scale[k, :2] @ np.abs(u[k]) + scale[k, 2])
        bound = (_rk4_error(M3, np.array([x[k, 3], x[k, 4], x[k, 5], 1.0]), 0.3, 100)[:3]
                 + zoh + gamma(14) * terms[3:])
        assert_within(lin[3:], nonlin[3:], bound, f"stage {k}")
        # position and yaw: only second-order terms in the yaw and speed change remain
        dist = np.hypot(*(nonlin[:2] - x[k, :2]))
        dpsi = abs(nonlin[2] - x[k, 2]) + abs(nonlin[3] - x[k, 3])
        assert np.hypot(*(lin[:2] - nonlin[:2])) <= 0.1 * dist * dpsi + 0.01 * dist * abs(
            nonlin[5] - x[k, 5]) + 1e-4
        dv = abs(nonlin[5] - x[k, 5])
        assert abs(lin[2] - nonlin[2]) <= 0.1 * dpsi**2 + 0.05 * dpsi * dv + 1e-4
