"""The kinematic family: right-hand sides against the paper's equations, Jacobians against
central finite differences."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from adt.vehicle import (
    GrayBoxModel,
    KinematicModel,
    KinematicParams,
    KinematicSlipModel,
    articulation_for_curvature,
    turning_radius,
)

P = KinematicParams()

finite = st.floats(allow_nan=False, allow_infinity=False)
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


MODELS = [KinematicModel(P), KinematicSlipModel(P, alpha=0.07), GrayBoxModel(P, g=smooth_g)]


def _fd(f, x: np.ndarray, eps: float = 1e-6) -> np.ndarray:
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
    for m in MODELS:
        A, B = m.jacobians(x, u)
        assert _rel(A, _fd(lambda xx, m=m: m.rhs(xx, u), x)) < 1e-6, m.name
        assert _rel(B, _fd(lambda uu, m=m: m.rhs(x, uu), u)) < 1e-6, m.name


def test_kinematic_matches_eq1() -> None:
    x = np.array([1.0, 2.0, 0.3, 0.4, 0.05, 4.0])
    u = np.array([5.0, 0.1])
    f = KinematicModel(P).rhs(x, u)
    den = P.l2 + P.l1 * np.cos(0.4)
    assert np.allclose(f[:2], [4 * np.cos(0.3), 4 * np.sin(0.3)])
    assert np.isclose(f[2], (np.sin(0.4) * 4 + P.l2 * 0.05) / den)
    assert np.allclose(f[3:], [0.05, (-0.05 + 0.1) / 0.5, (-4 + 5) / 1.25])


def test_slip_rotates_velocity_and_turns_more() -> None:
    x = np.array([0.0, 0.0, 0.0, 0.3, 0.0, 4.0])
    u = np.zeros(2)
    f0 = KinematicModel(P).rhs(x, u)
    f1 = KinematicSlipModel(P, alpha=0.1).rhs(x, u)
    assert np.isclose(np.arctan2(f1[1], f1[0]), 0.1)
    assert f1[2] > f0[2]


def test_batch_equals_pointwise() -> None:
    rng = np.random.default_rng(0)
    xs = rng.normal(size=(7, 6)) * [10, 10, 1, 0.4, 0.1, 1] + [0, 0, 0, 0, 0, 4]
    us = rng.normal(size=(7, 2)) * 0.1 + [4, 0]
    m = MODELS[2]
    A, B = m.jacobians(xs, us)
    for i in range(7):
        Ai, Bi = m.jacobians(xs[i], us[i])
        assert np.allclose(A[i], Ai) and np.allclose(B[i], Bi)
        assert np.allclose(m.rhs(xs, us)[i], m.rhs(xs[i], us[i]))


def test_articulation_for_curvature_inverts_turning_radius() -> None:
    for phi in (0.05, 0.3, 0.7, -0.5):
        r = turning_radius(P, phi)
        assert np.isclose(articulation_for_curvature(P, 1.0 / r), phi)
