"""Eq. (2) and the prediction models on it: right-hand sides against the paper's equations,
Jacobians (through each model's sideslip) against central finite differences."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adt.controller.models import (
    GrayBoxPrediction,
    KinematicPrediction,
    KinematicSlipPrediction,
    PredictionModel,
    linearise,
)
from adt.vehicle import (
    KinematicParams,
    articulation_for_curvature,
    slip_jacobians,
    slip_rhs,
    slip_sideslip_partials,
    turning_radius,
    yaw_rate,
)

P = KinematicParams()
TAU = 0.7  # [s] after the measurement

states = st.tuples(
    st.floats(-100, 100), st.floats(-100, 100), st.floats(-np.pi, np.pi),
    st.floats(-0.8, 0.8), st.floats(-0.3, 0.3), st.floats(0.0, 8.0),
)
inputs = st.tuples(st.floats(0.0, 8.0), st.floats(-0.25, 0.25))


def smooth_g(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A smooth stand-in for a learned sideslip function: value and gradient."""
    phi, om, vx = z[..., 0], z[..., 1], z[..., 2]
    a = 0.02 * np.sin(phi) * vx**2 + 0.1 * om * vx + 0.01 * np.tanh(phi * om)
    d = np.stack(
        [
            0.02 * np.cos(phi) * vx**2 + 0.01 * om / np.cosh(phi * om) ** 2,
            0.1 * vx + 0.01 * phi / np.cosh(phi * om) ** 2,
            0.04 * np.sin(phi) * vx + 0.1 * om,
        ],
        axis=-1,
    )
    return a, d


class SmoothSideslip:
    """:func:`smooth_g` as a sideslip model (no box)."""

    def mean_and_gradient(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return smooth_g(z)


def _models() -> list[tuple[str, PredictionModel]]:
    """Every prediction model and kinematic-slip hold, measured at a turning state."""
    out: list[tuple[str, PredictionModel]] = [("kinematic", KinematicPrediction())]
    for hold in ("constant", "velocity", "decay", "ratio"):
        out.append((f"kinematic-slip/{hold}", KinematicSlipPrediction(hold)))  # type: ignore[arg-type]
    out.append(("graybox", GrayBoxPrediction(SmoothSideslip())))
    out.append(("graybox/lag", GrayBoxPrediction(SmoothSideslip(), lag_s=0.4)))
    for _, m in out:
        m.measure(np.array([0.0, 0.0, 0.1, 0.3, 0.02, 4.0]), 0.07)
    return out


MODELS = _models()


def _rhs(m: PredictionModel, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """dx/dt (6,) of eq. (2) with the model's sideslip at x (6,), TAU after measuring."""
    f, _, _ = linearise(P, m.sideslip(x[None, :], np.array([TAU])), x[None, :], u[None, :])
    return f[0]


def _jacobians(m: PredictionModel, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray,
                                                                           np.ndarray]:
    _, A, B = linearise(P, m.sideslip(x[None, :], np.array([TAU])), x[None, :], u[None, :])
    return A[0], B[0]


def _fd(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = eps
        cols.append((f(x + e) - f(x - e)) / (2 * eps))
    return np.stack(cols, axis=-1)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


@settings(max_examples=300, deadline=None)
@given(states, inputs)
def test_jacobians_match_finite_differences(xs: tuple, us: tuple) -> None:
    x, u = np.array(xs), np.array(us)
    for name, m in MODELS:
        A, B = _jacobians(m, x, u)
        assert _rel(A, _fd(lambda xx, m=m: _rhs(m, xx, u), x)) < 1e-6, name
        assert _rel(B, _fd(lambda uu, m=m: _rhs(m, x, uu), u)) < 1e-6, name


@settings(max_examples=100, deadline=None)
@given(states, inputs)
def test_reference_jacobians_match_finite_differences(xs: tuple, us: tuple) -> None:
    """slip_jacobians itself, with a state-dependent alpha and a separate yaw sideslip."""
    x, u = np.array(xs), np.array(us)

    def f(xx: np.ndarray, yaw: float | None) -> np.ndarray:
        return slip_rhs(P, xx, u, smooth_g(xx[3:6])[0], yaw)

    a, d = smooth_g(x[3:6])
    for yaw in (None, -0.04):
        A, B = slip_jacobians(P, x, a, d, yaw)
        assert _rel(A, _fd(lambda xx, yaw=yaw: f(xx, yaw), x)) < 1e-6
        assert _rel(B, _fd(lambda uu, yaw=yaw: slip_rhs(P, x, uu, a, yaw), u)) < 1e-6


@pytest.mark.numerics
def test_kinematic_matches_eq1() -> None:
    x = np.array([1.0, 2.0, 0.3, 0.4, 0.05, 4.0])
    u = np.array([5.0, 0.1])
    f = _rhs(KinematicPrediction(), x, u)
    den = P.l2 + P.l1 * np.cos(0.4)
    assert np.allclose(f[:2], [4 * np.cos(0.3), 4 * np.sin(0.3)])
    assert np.isclose(f[2], (np.sin(0.4) * 4 + P.l2 * 0.05) / den)
    assert np.allclose(f[3:], [0.05, (-0.05 + 0.1) / 0.5, (-4 + 5) / 1.25])
    np.testing.assert_array_equal(f, slip_rhs(P, x, u, 0.0))  # exact: the same call inside


def test_slip_rotates_velocity_and_turns_more() -> None:
    x = np.array([0.0, 0.0, 0.0, 0.3, 0.0, 4.0])
    u = np.zeros(2)
    slip = KinematicSlipPrediction("constant")
    slip.measure(x, 0.1)
    f0 = _rhs(KinematicPrediction(), x, u)
    f1 = _rhs(slip, x, u)
    assert np.isclose(np.arctan2(f1[1], f1[0]), 0.1)
    assert f1[2] > f0[2]


@pytest.mark.numerics
def test_yaw_sideslip_replaces_alpha_in_the_yaw_row_only() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(size=(5, 6)) * [10, 10, 1, 0.4, 0.1, 1] + [0, 0, 0, 0, 0, 4]
    u = rng.normal(size=(5, 2)) * 0.1 + [4, 0]
    a, ay = rng.normal(0, 0.05, 5), rng.normal(0, 0.05, 5)
    d = rng.normal(0, 0.2, (5, 3))
    f = slip_rhs(P, x, u, a, ay)
    A, _ = slip_jacobians(P, x, a, d, ay)
    f_a, f_y = slip_rhs(P, x, u, a), slip_rhs(P, x, u, ay)
    (A_a, _), (A_y, _) = slip_jacobians(P, x, a, d), slip_jacobians(P, x, ay, None)
    rows = [0, 1, 3, 4, 5]
    # exact: the rows that do not see alpha_yaw are the same formulas on the same numbers
    np.testing.assert_array_equal(f[:, rows], f_a[:, rows])
    np.testing.assert_array_equal(f[:, 2], f_y[:, 2])
    np.testing.assert_array_equal(A[:, rows], A_a[:, rows])
    np.testing.assert_array_equal(A[:, 2], A_y[:, 2])


def test_batch_equals_pointwise() -> None:
    rng = np.random.default_rng(0)
    xs = rng.normal(size=(7, 6)) * [10, 10, 1, 0.4, 0.1, 1] + [0, 0, 0, 0, 0, 4]
    us = rng.normal(size=(7, 2)) * 0.1 + [4, 0]
    m = GrayBoxPrediction(SmoothSideslip())
    f, A, B = linearise(P, m.sideslip(xs, np.zeros(7)), xs, us)
    a, d = smooth_g(xs[:, 3:6])
    for i in range(7):
        Ai, Bi = _jacobians(m, xs[i], us[i])
        assert np.allclose(A[i], Ai) and np.allclose(B[i], Bi)
        assert np.allclose(f[i], _rhs(m, xs[i], us[i]))
        # the numpy reference on one unbatched point
        Ar, Br = slip_jacobians(P, xs[i], a[i], d[i])
        assert np.allclose(A[i], Ar) and np.allclose(B[i], Br)
        assert np.allclose(f[i], slip_rhs(P, xs[i], us[i], a[i]))


def test_articulation_for_curvature_inverts_turning_radius() -> None:
    for phi in (0.05, 0.3, 0.7, -0.5):
        r = turning_radius(P, phi)
        assert np.isclose(articulation_for_curvature(P, 1.0 / r), phi)


def test_steady_yaw_rate_is_speed_over_turning_radius() -> None:
    """Eq. (1c) at a held articulation (omega = 0): psi1' = vx / R(phi)."""
    for phi in (0.05, 0.3, -0.5):
        r = turning_radius(P, phi)
        assert np.isclose(yaw_rate(P, phi, 0.0, 4.0), 4.0 / r)
        assert yaw_rate(P, phi, 0.0, 4.0) == yaw_rate(P, phi, 0.0, 4.0, 0.0)


@settings(max_examples=100, deadline=None)
@given(states, st.floats(-0.2, 0.2))
def test_sideslip_partials_match_finite_differences(xs: tuple, alpha: float) -> None:
    """d(x1', y1', psi1')/d alpha with alpha a parameter in all three rows."""
    x, u, h = np.array(xs), np.zeros(2), 1e-6
    fd = (slip_rhs(P, x, u, alpha + h) - slip_rhs(P, x, u, alpha - h))[:3] / (2 * h)
    assert _rel(slip_sideslip_partials(P, x, alpha), fd) < 1e-6
