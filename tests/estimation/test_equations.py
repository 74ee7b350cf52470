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


@pytest.mark.parametrize("seed", range(4))
def test_predict_matches_kernel(seed: int) -> None:
    x, cov = _case(seed)
    q, dt = process_noise(ST), 0.013
    xn, Pn = predict(P, x, cov, q, dt)
    xk, Pk = x.copy(), cov.copy()
    F = np.zeros((NS, NS))
    kernel.predict_into(xk, Pk, q, dt, P.l1, P.l2, F, np.zeros((NS, NS)))
    np.testing.assert_allclose(F, transition(P, x, dt), rtol=0, atol=1e-15)
    np.testing.assert_allclose(xk, xn, rtol=0, atol=1e-14)
    np.testing.assert_allclose(Pk, Pn, rtol=1e-13, atol=1e-15)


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
