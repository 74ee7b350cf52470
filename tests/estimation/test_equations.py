"""The numpy predict / update equations and their compiled twins (estimation.compiled), equal."""

from __future__ import annotations

import numpy as np
import pytest

from adt.estimation import compiled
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
from numerics import assert_within, gamma, solve_rel_bound

P = KinematicParams()
ST = EkfSettings()
LEVER = (-0.8, 0.4)

pytestmark = pytest.mark.numerics

# The compiled twins do the numpy equations' operations in another order (and sin/cos from
# another library), so each agrees with the exact step only to a rounding bound, computed
# below from the step's actual terms (first order). A chain of steps carries an earlier
# step's difference on through the later steps' Jacobian: B_k = sum_i |J_(i+1..k)| 2 b_i,
# J by central differences of the numpy chain (its error is second order in the step).


def _update_rounding(x: np.ndarray, cov: np.ndarray, y: np.ndarray, H: np.ndarray, r: float,
                     z: np.ndarray | None) -> np.ndarray:
    """One evaluation's rounding bound on (x+ (7,), P+ (7, 7)) of ``gated_update`` (forced),
    flattened (56,): PH^T (7-term sums) gamma_7 |P||H^T|, S = H PH^T + r gamma_8 (|H||PH^T|
    + r), K = PH^T S^-1 with S's solve (or 2 x 2 inverse) within numerics.solve_rel_bound,
    x + K y and P - K PH^T^T (m + 1 terms); y = z - h(x) and H by <= 16 roundings of terms
    bounded by |z| + |H||x| + |lever| (1 + |yaw rate|) (``z`` None: y and H are given to
    both paths)."""
    m = H.shape[0]
    dH = np.zeros_like(H) if z is None else gamma(16) * np.abs(H)
    dy = np.zeros(m) if z is None else gamma(16) * (np.abs(z) + np.abs(H) @ np.abs(x)
                                                    + np.abs(LEVER).sum() * 1.5)
    pht = cov @ H.T
    dpht = gamma(7) * (np.abs(cov) @ np.abs(H.T)) + np.abs(cov) @ dH.T
    S = H @ pht + r * np.eye(m)
    dS = (gamma(8) * (np.abs(H) @ np.abs(pht) + r) + np.abs(H) @ dpht + dH @ np.abs(pht))
    Si = np.linalg.inv(S)
    K = pht @ Si
    dK = ((dpht + np.abs(K) @ dS) @ np.abs(Si) + gamma(m + 1) * (np.abs(pht) @ np.abs(Si))
          + solve_rel_bound(S) * np.abs(K))
    bx = gamma(m + 1) * (np.abs(x) + np.abs(K) @ np.abs(y)) + dK @ np.abs(y) + np.abs(K) @ dy
    bP = (gamma(2 * m) * (np.abs(cov) + np.abs(K) @ np.abs(pht.T)) + dK @ np.abs(pht.T)
          + np.abs(K) @ dpht.T)
    return np.concatenate([bx, bP.ravel()])


def _predict_rounding(x: np.ndarray, cov: np.ndarray, dt: float) -> np.ndarray:
    """One evaluation's rounding bound on (x (7,), P (7, 7)) of ``predict``, flattened: F's
    rows 0-2 are eq. (2)'s Jacobian times dt (<= 16 roundings over the row's terms), F P F^T
    two 7-term sums (gamma_14 |F||P||F^T|), the symmetrising and the noise 2 roundings more;
    x + f dt one rounding after f's 16."""
    F = transition(P, x, dt)
    den = P.l2 + P.l1 * np.cos(x[3])
    vx, om = abs(x[5]), abs(x[4])
    row = np.zeros(7)
    row[:2] = (vx + 1.0) * dt
    row[2] = (vx * (1 + P.l1 / den) + P.l2 * om * P.l1 / den + P.l2 + 1.0) / den * dt
    dF = gamma(16) * row[:, None] * (np.eye(7) != F)
    f = np.array([vx, vx, (vx + P.l2 * om) / den, om, 0, 0, 0])
    bx = gamma(16) * f * dt + gamma(1) * (np.abs(x) + f * dt)
    aF, aP = np.abs(F), np.abs(cov)
    bP = (gamma(16) * aF @ aP @ aF.T + dF @ aP @ aF.T + aF @ aP @ dF.T
          + gamma(2) * np.abs(F @ cov @ F.T))
    return np.concatenate([bx, bP.ravel()])


def _chain_bound(steps: list, v0: np.ndarray, rounding: list) -> list[np.ndarray]:  # type: ignore[type-arg]
    """Two paths' bound (56,) after each step of a chain (``steps``: v (56,) -> v, numpy;
    ``rounding``: v -> one evaluation's bound (56,)), from the same v0."""
    vs = [v0]
    for st in steps:
        vs.append(st(vs[-1]))
    out = []
    for k in range(len(steps)):
        total = 2 * rounding[k](vs[k])
        for i in range(k):  # step i's difference carried through steps i + 1 .. k
            v = vs[i + 1]
            J = np.empty((v.size, v.size))
            for c in range(v.size):
                h = 1e-7 * max(abs(v[c]), 1e-3)
                e = np.zeros(v.size)
                e[c] = h
                hi, lo = v + e, v - e
                for st in steps[i + 1: k + 1]:
                    hi, lo = st(hi), st(lo)
                J[:, c] = (hi - lo) / (2 * h)
            total += np.abs(J) @ (2 * rounding[i](vs[i]))
        out.append(total)
    return out


def _pack(x: np.ndarray, cov: np.ndarray) -> np.ndarray:
    return np.concatenate([x, cov.ravel()])


def _update_step(code: int, z: np.ndarray, yaw_rate: float = 0.0):  # type: ignore[no-untyped-def]
    r = float(measurement_variances(ST)[code])

    def step(v: np.ndarray) -> np.ndarray:
        x, cov = v[:NS], v[NS:].reshape(NS, NS)
        y, H = innovation(P, code, x, z, LEVER, yaw_rate)
        return _pack(*gated_update(x, cov, y, H, r, 0.0, True)[:2])

    def bound(v: np.ndarray) -> np.ndarray:
        x, cov = v[:NS], v[NS:].reshape(NS, NS)
        y, H = innovation(P, code, x, z, LEVER, yaw_rate)
        return _update_rounding(x, cov, y, H, r, z)

    return step, bound


def _predict_step(dt: float):  # type: ignore[no-untyped-def]
    def step(v: np.ndarray) -> np.ndarray:
        return _pack(*predict(P, v[:NS], v[NS:].reshape(NS, NS), process_noise(ST), dt))

    def bound(v: np.ndarray) -> np.ndarray:
        return _predict_rounding(v[:NS], v[NS:].reshape(NS, NS), dt)

    return step, bound


def _case(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.array([3.0, -2.0, 0.7, 0.3, 0.1, 4.5, 0.05]) + rng.normal(0, 0.2, NS)
    a = rng.normal(0, 0.3, (NS, NS))
    return x, a @ a.T + 0.05 * np.eye(NS)


def _compiled_run(x: np.ndarray, cov: np.ndarray, t_ev: np.ndarray, c_ev: np.ndarray,
                v_ev: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ekf_loop over the events, every sample forced in: (x_prior, x_post, P_post)."""
    n = np.unique(t_ev).size
    q, r = process_noise(ST), measurement_variances(ST)
    xs_prior, xs_post, ps_post = np.empty((n, NS)), np.empty((n, NS)), np.empty((n, NS, NS))
    upd, out = np.zeros(6, dtype=np.int64), np.zeros(6, dtype=np.int64)
    compiled.ekf_loop(t_ev, c_ev, v_ev, x, cov, q, r, *gates(ST), P.l1, P.l2, *LEVER, 0,
                    xs_prior, xs_post, ps_post, upd, out)
    return xs_prior, xs_post, ps_post


@pytest.mark.parametrize("seed", range(4))
def test_predict_matches_compiled(seed: int) -> None:
    """The compiled predict step: two wheel-speed samples dt apart, the second forced in."""
    x, cov = _case(seed)
    dt = 0.013
    xs_prior, xs_post, ps_post = _compiled_run(
        x, cov, np.array([0.0, dt]), np.array([2, 2], dtype=np.int64),
        np.array([[4.6, 0.0], [4.4, 0.0]]))
    r = float(measurement_variances(ST)[2])
    y, H = innovation(P, 2, x, np.array([4.6]), LEVER, 0.0)
    x0, P0, _ = gated_update(x, cov, y, H, r, 0.0, True)
    np.testing.assert_allclose(transition(P, x0, dt)[:4, :], _fd_transition(x0, dt), atol=1e-7)
    xp, Pp = predict(P, x0, P0, process_noise(ST), dt)
    y, H = innovation(P, 2, xp, np.array([4.4]), LEVER, 0.0)
    x1, P1, _ = gated_update(xp, Pp, y, H, r, 0.0, True)
    steps = [_update_step(2, np.array([4.6])), _predict_step(dt), _update_step(2, np.array([4.4]))]
    b_post0, b_prior1, b_post1 = _chain_bound([s for s, _ in steps], _pack(x, cov),
                                              [b for _, b in steps])
    assert_within(xs_post[0], x0, b_post0[:NS], "x after the first update")
    assert_within(xs_prior[1], xp, b_prior1[:NS], "x after the predict")
    assert_within(xs_post[1], x1, b_post1[:NS], "x after the second update")
    assert_within(ps_post[1], P1, b_post1[NS:].reshape(NS, NS), "P after the second update")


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
def test_update_matches_compiled(code: int, scale: float, force: bool) -> None:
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
        okk = compiled.update2(xk, Pk, np.ascontiguousarray(H), y[0], y[1], r, g2, force)
    else:
        okk = compiled.update1(xk, Pk, np.ascontiguousarray(H[0]), y[0], r, g1, force)
    assert ok == okk == (force or scale < 1.0)
    # the same x, P, y, H into both: two evaluations of one update, 2 x its rounding bound
    # (with no bound on y and H, which both receive; a gated-out sample leaves x, P as they
    # were, exactly)
    b = 2 * _update_rounding(x, cov, y, H, r, None) if ok else np.zeros(NS + NS * NS)
    assert_within(xk, xp, b[:NS], "x")
    assert_within(Pk, Pp, b[NS:].reshape(NS, NS), "P")


def test_innovations_of_the_compiled_sensors() -> None:
    """The compiled loop's measurement models equal :func:`innovation` (one EKF step)."""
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
    compiled.ekf_loop(t_ev, c_ev, v_ev, x, cov, q, r, g1, g2, P.l1, P.l2, *LEVER, 99,
                    xs_prior, xs_post, ps_post, upd, out)
    xr, Pr = x.copy(), cov.copy()
    for c in range(len(SENSORS)):
        y, H = innovation(P, c, xr, np.array(z[c]), LEVER, z[YAW_RATE][0])
        xr, Pr, _ = gated_update(xr, Pr, y, H, float(r[c]), g2 if H.shape[0] == 2 else g1,
                                 True)
    steps = [_update_step(c, np.array(z[c]), z[YAW_RATE][0]) for c in range(len(SENSORS))]
    b = _chain_bound([s for s, _ in steps], _pack(x, cov), [b for _, b in steps])[-1]
    assert_within(xs_post[0], xr, b[:NS], "x after the six updates")
    assert_within(ps_post[0], Pr, b[NS:].reshape(NS, NS), "P after the six updates")
