"""The QP: built once, updated; its solution satisfies the dynamics and the bounds."""

from __future__ import annotations

import numpy as np

from adt.controller.discretise import zoh_affine
from adt.controller.models import KinematicPrediction, linearise
from adt.controller.qp import TrackingQp
from adt.controller.settings import MpcSettings
from adt.vehicle.params import KinematicParams

P = KinematicParams()


def _problem(settings: MpcSettings, phi0: float, curvature: float):  # type: ignore[no-untyped-def]
    N = settings.N
    x0 = np.array([0.0, 0.0, 0.0, phi0, 0.0, 4.5])
    u = np.array([4.5, 0.0])
    ss = KinematicPrediction().sideslip(x0[None], np.zeros(1))
    f, A, B = linearise(P, ss, x0[None], u[None])
    c = f - np.einsum("nij,nj->ni", A, x0[None]) - np.einsum("nij,nj->ni", B, u[None])
    Ad, Bd, cd = zoh_affine(A, B, c, settings.Ts)
    Ad, Bd, cd = (np.repeat(a, N, axis=0) for a in (Ad, Bd, cd))
    t = settings.Ts * np.arange(1, N + 1)
    s = 4.5 * t
    ref = np.zeros((N, 6))
    if curvature == 0:
        ref[:, 0] = s
    else:
        ref[:, 0] = np.sin(s * curvature) / curvature
        ref[:, 1] = (1 - np.cos(s * curvature)) / curvature
    return x0, Ad, Bd, cd, ref, u


def _check(settings: MpcSettings, qp: TrackingQp, x0, Ad, Bd, cd, sol) -> None:  # type: ignore[no-untyped-def]
    assert sol.solved, sol.status
    X = np.vstack([x0, sol.X])
    for k in range(settings.N):
        pred = Ad[k] @ X[k] + Bd[k] @ sol.U[k] + cd[k]
        np.testing.assert_allclose(X[k + 1], pred, atol=5e-3)
    tol = 1e-3
    assert np.all(sol.U[:, 0] <= settings.v_d_max + tol)
    assert np.all(sol.U[:, 0] >= settings.v_d_min - tol)
    assert np.all(np.abs(sol.U[:, 1]) <= settings.omega_d_max + tol)
    assert np.all(sol.slack >= -tol)
    assert np.all(np.abs(sol.X[:, 3]) <= settings.phi_max + sol.slack + tol)


# These solves start cold (no previous solution to warm-start from): they get more than the
# closed loop's warm-started budget (MpcSettings.osqp_max_iter), whose cap the step-budget
# tests exercise.
COLD = MpcSettings(osqp_max_iter=4000)


def test_solution_satisfies_dynamics_and_bounds() -> None:
    st = COLD
    qp = TrackingQp(st)
    for curvature in (0.0, 1 / 15.0, -1 / 8.0):  # the last one needs phi at its bound
        x0, Ad, Bd, cd, ref, u = _problem(st, 0.0, curvature)
        sol = qp.solve(x0, Ad, Bd, cd, ref, u)
        _check(st, qp, x0, Ad, Bd, cd, sol)
    # the structure never changed: same number of nonzeros as at setup
    assert qp.constraint_matrix.nnz == qp._perm.size


def test_state_bound_is_soft_when_the_start_violates_it() -> None:
    st = COLD
    qp = TrackingQp(st)
    x0, Ad, Bd, cd, ref, u = _problem(st, np.radians(47.0), 1 / 8.0)
    sol = qp.solve(x0, Ad, Bd, cd, ref, u)
    _check(st, qp, x0, Ad, Bd, cd, sol)
    assert sol.slack.max() > 0.0  # phi cannot drop below 42 deg at once: the slack takes it


def test_tight_tracking_of_a_straight_needs_no_input_change() -> None:
    st = MpcSettings()
    qp = TrackingQp(st)
    x0, Ad, Bd, cd, ref, u = _problem(st, 0.0, 0.0)
    sol = qp.solve(x0, Ad, Bd, cd, ref, u)
    np.testing.assert_allclose(sol.U[:, 1], 0.0, atol=1e-3)
    np.testing.assert_allclose(sol.X[:, 1], 0.0, atol=1e-2)
