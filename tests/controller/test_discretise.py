"""ZOH discretisation: the batched exponential against scipy, the affine model against RK4."""

from __future__ import annotations

import numpy as np
import scipy.linalg

from adt.controller.discretise import expm_batched, zoh_affine
from adt.controller.models import KinematicPrediction, Sideslip, linearise
from adt.vehicle.kinematic import slip_rhs
from adt.vehicle.params import KinematicParams

P = KinematicParams()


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
    for k in range(20):
        np.testing.assert_allclose(E[k], scipy.linalg.expm(M[k]), rtol=1e-9, atol=1e-10)


def test_zoh_of_linearised_model_matches_scipy_expm() -> None:
    x, u = _stages(20)
    z = np.zeros(20)
    f, A, B = linearise(P, Sideslip(z, z, None, True), x, u)
    c = f - np.einsum("nij,nj->ni", A, x) - np.einsum("nij,nj->ni", B, u)
    Ad, Bd, cd = zoh_affine(A, B, c, 0.3)
    for k in range(20):
        M = np.zeros((9, 9))
        M[:6, :6], M[:6, 6:8], M[:6, 8] = A[k], B[k], c[k]
        E = scipy.linalg.expm(M * 0.3)
        np.testing.assert_allclose(Ad[k], E[:6, :6], atol=1e-10)
        np.testing.assert_allclose(Bd[k], E[:6, 6:8], atol=1e-10)
        np.testing.assert_allclose(cd[k], E[:6, 8], atol=1e-10)


def test_zoh_affine_matches_fine_rk4_of_the_affine_ode() -> None:
    x, u = _stages(5, seed=2)
    z = np.zeros(5)
    f, A, B = linearise(P, Sideslip(z, z, None, True), x, u)
    c = f - np.einsum("nij,nj->ni", A, x) - np.einsum("nij,nj->ni", B, u)
    Ad, Bd, cd = zoh_affine(A, B, c, 0.3)
    rng = np.random.default_rng(3)
    for k in range(5):
        x0 = x[k] + rng.normal(scale=0.1, size=6)
        got = Ad[k] @ x0 + Bd[k] @ u[k] + cd[k]
        want = _rk4(lambda s, k=k: A[k] @ s + B[k] @ u[k] + c[k], x0, 0.3, 300)
        np.testing.assert_allclose(got, want, atol=1e-9)


def test_discrete_model_predicts_the_nonlinear_step_from_its_linearisation_point() -> None:
    """At the linearisation point only the second-order terms over one Ts remain."""
    x, u = _stages(10, seed=4)
    model = KinematicPrediction()
    ss = model.sideslip(x, np.zeros(10))
    f, A, B = linearise(P, ss, x, u)
    c = f - np.einsum("nij,nj->ni", A, x) - np.einsum("nij,nj->ni", B, u)
    Ad, Bd, cd = zoh_affine(A, B, c, 0.3)
    for k in range(10):
        lin = Ad[k] @ x[k] + Bd[k] @ u[k] + cd[k]
        nonlin = _rk4(lambda s, k=k: slip_rhs(P, s, u[k], 0.0), x[k], 0.3, 100)
        # phi, omega, vx obey linear ODEs: exact
        np.testing.assert_allclose(lin[3:], nonlin[3:], atol=1e-9)
        # position and yaw: only second-order terms in the yaw and speed change remain
        dist = np.hypot(*(nonlin[:2] - x[k, :2]))
        dpsi = abs(nonlin[2] - x[k, 2]) + abs(nonlin[3] - x[k, 3])
        assert np.hypot(*(lin[:2] - nonlin[:2])) <= 0.1 * dist * dpsi + 0.01 * dist * abs(
            nonlin[5] - x[k, 5]) + 1e-4
        dv = abs(nonlin[5] - x[k, 5])
        assert abs(lin[2] - nonlin[2]) <= 0.1 * dpsi**2 + 0.05 * dpsi * dv + 1e-4
