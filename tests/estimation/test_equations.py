"""The numpy predict / update equations and their compiled twins in the kernel, tested equal."""

from __future__ import annotations

import numpy as np
import pytest

from adt.estimation import kernel
from adt.estimation.equations import gated_update, gates, predict
from adt.estimation.models import (
    GNSS_POSITION,
    GNSS_VELOCITY,
    HEADING,
    NS,
    SENSORS,
    YAW_RATE,
    innovation,
    measurement_variances,
    process_noise,
    transition,
)
from adt.estimation.settings import EkfSettings
from adt.vehicle.params import KinematicParams

P = KinematicParams()
ST = EkfSettings()
LEVER = (-0.8, 0.4)


def _case(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.array([3.0, -2.0, 0.7, 0.3, 0.1, 4.5, 0.05]) + rng.normal(0, 0.2, NS)
    a = rng.normal(0, 0.3, (NS, NS))
    return x, a @ a.T + 0.05 * np.eye(NS)


def _kernel_run(x: np.ndarray, cov: np.ndarray, t_ev: np.ndarray, c_ev: np.ndarray,
                v_ev: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ekf_loop over the events, every sample forced in: (x_prior, x_post, P_post)."""
    n = np.unique(t_ev).size
    q, r = process_noise(ST), measurement_variances(ST)
    xs_prior, xs_post, ps_post = np.empty((n, NS)), np.empty((n, NS)), np.empty((n, NS, NS))
    upd, out = np.zeros(6, dtype=np.int64), np.zeros(6, dtype=np.int64)
    kernel.ekf_loop(t_ev, c_ev, v_ev, x, cov, q, r, *gates(ST), P.l1, P.l2, *LEVER, 0,
                    xs_prior, xs_post, ps_post, upd, out)
    return xs_prior, xs_post, ps_post


@pytest.mark.parametrize("seed", range(4))
def test_predict_matches_kernel(seed: int) -> None:
    """The kernel's predict step: two wheel-speed samples dt apart, the second forced in."""
    x, cov = _case(seed)
    dt = 0.013
    xs_prior, xs_post, ps_post = _kernel_run(
        x, cov, np.array([0.0, dt]), np.array([2, 2], dtype=np.int64),
        np.array([[4.6, 0.0], [4.4, 0.0]]))
    r = float(measurement_variances(ST)[2])
    y, H = innovation(P, 2, x, np.array([4.6]), LEVER, 0.0)
    x0, P0, _ = gated_update(x, cov, y, H, r, 0.0, True)
    np.testing.assert_allclose(xs_post[0], x0, rtol=0, atol=1e-14)
    np.testing.assert_allclose(transition(P, x0, dt)[:4, :], _fd_transition(x0, dt), atol=1e-7)
    xp, Pp = predict(P, x0, P0, process_noise(ST), dt)
    np.testing.assert_allclose(xs_prior[1], xp, rtol=0, atol=1e-14)
    y, H = innovation(P, 2, xp, np.array([4.4]), LEVER, 0.0)
    x1, P1, _ = gated_update(xp, Pp, y, H, r, 0.0, True)
    np.testing.assert_allclose(xs_post[1], x1, rtol=0, atol=1e-13)
    np.testing.assert_allclose(ps_post[1], P1, rtol=1e-12, atol=1e-15)


def _fd_transition(x: np.ndarray, dt: float) -> np.ndarray:
    """Rows x1..phi of d(x + f(x) dt)/dx by central differences."""
    cols = []
    for i in range(NS):
        d = np.zeros(NS)
        d[i] = 1e-6
        cols.append((predict(P, x + d, np.eye(NS), np.zeros(NS), dt)[0]
                     - predict(P, x - d, np.eye(NS), np.zeros(NS), dt)[0]) / 2e-6)
    return np.stack(cols, axis=-1)[:4, :]


@pytest.mark.parametrize("code", range(len(SENSORS)))
@pytest.mark.parametrize("scale", [0.1, 30.0])  # accepted, gated out
@pytest.mark.parametrize("force", [False, True])
def test_update_matches_kernel(code: int, scale: float, force: bool) -> None:
    """Every sensor's update: python (innovation + gated_update) against update1/update2."""
    x, cov = _case(code)
    r = float(measurement_variances(ST)[code])
    g1, g2 = gates(ST)
    _, H = innovation(P, code, x, np.zeros(2), LEVER, 0.2)
    S = H @ cov @ H.T + r * np.eye(H.shape[0])
    u = np.array([1.0, -0.6])[: H.shape[0]]
    y = scale * np.linalg.cholesky(S) @ (u / np.linalg.norm(u))  # y^T S^-1 y = scale^2
    xp, Pp, ok = gated_update(x, cov, y, H, r, g2 if H.shape[0] == 2 else g1, force)
    xk, Pk = x.copy(), cov.copy()
    if H.shape[0] == 2:
        okk = kernel.update2(xk, Pk, np.ascontiguousarray(H), y[0], y[1], r, g2, force)
    else:
        okk = kernel.update1(xk, Pk, np.ascontiguousarray(H[0]), y[0], r, g1, force)
    assert ok == okk == (force or scale < 1.0)
    np.testing.assert_allclose(xk, xp, rtol=0, atol=1e-12)
    np.testing.assert_allclose(Pk, Pp, rtol=1e-10, atol=1e-14)


def test_innovations_of_the_kernel_sensors() -> None:
    """The kernel's inline measurement models equal :func:`innovation` (one EKF step)."""
    x, cov = _case(7)
    q, r = process_noise(ST), measurement_variances(ST)
    g1, g2 = gates(ST)
    z = {YAW_RATE: [0.21], 1: [0.28], 2: [4.4], HEADING: [0.72 - 2 * np.pi],
         GNSS_POSITION: [2.3, -1.4], GNSS_VELOCITY: [3.0, 3.1]}
    t_ev = np.zeros(len(SENSORS))
    c_ev = np.arange(len(SENSORS), dtype=np.int64)
    v_ev = np.array([[*z[c], 0.0][:2] for c in range(len(SENSORS))])
    xs_prior, xs_post = np.empty((1, NS)), np.empty((1, NS))
    ps_post = np.empty((1, NS, NS))
    upd, out = np.zeros(6, dtype=np.int64), np.zeros(6, dtype=np.int64)
    kernel.ekf_loop(t_ev, c_ev, v_ev, x, cov, q, r, g1, g2, P.l1, P.l2, *LEVER, 99,
                    xs_prior, xs_post, ps_post, upd, out)
    xr, Pr = x.copy(), cov.copy()
    for c in range(len(SENSORS)):
        y, H = innovation(P, c, xr, np.array(z[c]), LEVER, z[YAW_RATE][0])
        xr, Pr, _ = gated_update(xr, Pr, y, H, float(r[c]), g2 if H.shape[0] == 2 else g1,
                                 True)
    np.testing.assert_allclose(xs_post[0], xr, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ps_post[0], Pr, rtol=1e-9, atol=1e-14)
