"""The compiled twins (numba): the ``fast`` EKF backend's loop, and the RTS recursion.

Same equations as :mod:`adt.estimation.equations` (the predict step of :func:`ekf_loop`
and :func:`update1` / :func:`update2` are tested equal to ``predict`` and
``gated_update``) and as the filterpy backend of :mod:`adt.estimation.filter`: one Euler
step per distinct measurement time (``F = I + A dt``, ``Q = diag(q) dt``), then each
measurement at that time as its own update, chi-square gated. Sensor codes as
:data:`adt.estimation.models.SENSORS`: 0 yaw rate, 1 articulation, 2 wheel speed,
3 heading, 4 GNSS position (2-D), 5 GNSS velocity (2-D).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from adt.numeric import FloatArray
from adt.vehicle import kinematic_rows_into, yaw_rate_terms

_NS = 7


@numba.njit(cache=True)
def _symmetrize(P: FloatArray) -> None:  # pragma: no cover - compiled
    for i in range(_NS):
        for j in range(i + 1, _NS):
            v = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = v
            P[j, i] = v


@numba.njit(cache=True, inline="always")
def process_into(
    x: FloatArray, l1: float, l2: float, f: FloatArray, A: FloatArray
) -> None:  # pragma: no cover - compiled
    """dx/dt into f[0:4] and the nonzeros of df/dx into A (7, 7) (zeroed by the caller) of
    the 7-state process (:func:`adt.estimation.models.process_rhs` and
    :func:`~adt.estimation.models.process_jacobian`): eq. (2)'s rows from its compiled twin,
    alpha = x[6] [rad] in the velocity direction and the yaw equation, its column the
    twin's sideslip partials; omega, vx and alpha random walks (zero rows)."""
    da0, da1, da2 = kinematic_rows_into(x, x[6], x[6], 0.0, 0.0, 0.0, False, l1, l2, f, A)
    A[0, 6] = da0
    A[1, 6] = da1
    A[2, 6] = da2


@numba.njit(cache=True, inline="always")
def transition_into(
    x: FloatArray, dt: float, l1: float, l2: float, F: FloatArray, f: FloatArray
) -> None:  # pragma: no cover - compiled
    """F = I + A(x) dt of the 7-state process (see :func:`adt.estimation.models.transition`)
    for the step dt [s], and dx/dt at x into f[0:4] (``f`` (>= 4,) scratch otherwise)."""
    F[:, :] = 0.0
    process_into(x, l1, l2, f, F)
    for i in range(4):
        for j in range(_NS):
            F[i, j] *= dt
    for i in range(_NS):
        F[i, i] += 1.0


@numba.njit(cache=True)
def _predict_cov(
    F: FloatArray, P: FloatArray, q: FloatArray, dt: float, tmp: FloatArray, out: FloatArray
) -> None:  # pragma: no cover - compiled
    """out = sym(F P F^T) + diag(q) dt (``out`` may be ``P``); leaves F P in ``tmp``."""
    for a in range(_NS):
        for b in range(_NS):
            acc = 0.0
            for c in range(_NS):
                acc += F[a, c] * P[c, b]
            tmp[a, b] = acc
    for a in range(_NS):
        for b in range(_NS):
            acc = 0.0
            for c in range(_NS):
                acc += tmp[a, c] * F[b, c]
            out[a, b] = acc
    _symmetrize(out)
    for i in range(_NS):
        out[i, i] += q[i] * dt


@numba.njit(cache=True)
def _cho_solve_into(A: FloatArray, B: FloatArray, L: FloatArray, X: FloatArray) -> None:
    """X = A^{-1} B for symmetric positive definite A (7, 7), B (7, 7), via Cholesky."""
    n = _NS
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        d = math.sqrt(s) if s > 0.0 else 1e-300
        L[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    for c in range(n):
        for i in range(n):  # forward: L y = b
            s = B[i, c]
            for k in range(i):
                s -= L[i, k] * X[k, c]
            X[i, c] = s / L[i, i]
        for i in range(n - 1, -1, -1):  # backward: L^T x = y
            s = X[i, c]
            for k in range(i + 1, n):
                s -= L[k, i] * X[k, c]
            X[i, c] = s / L[i, i]


@numba.njit(cache=True)
def _rts_mean_step(Ct: FloatArray, x_post_k: FloatArray, x_prior_next: FloatArray,
                   d: FloatArray, x_next: FloatArray) -> None:  # pragma: no cover - compiled
    """x_next <- x_post[k] + C (x_next - x_prior[k+1]), C^T given as ``Ct``; d: work."""
    for i in range(_NS):
        d[i] = x_next[i] - x_prior_next[i]
    for i in range(_NS):
        acc = x_post_k[i]
        for j in range(_NS):
            acc += Ct[j, i] * d[j]
        x_next[i] = acc


@numba.njit(cache=True)
def rts_model(
    t: FloatArray, x_prior: FloatArray, x_post: FloatArray, P_post: FloatArray,
    q: FloatArray, l1: float, l2: float, xs: FloatArray, var: FloatArray,
) -> None:  # pragma: no cover - compiled; tested against the generic smoother
    """RTS over a ``fast`` EKF trace: each prior covariance is recomputed from the
    posterior before it exactly as the filter computed it (so it need not be stored)."""
    n = t.shape[0]
    F = np.zeros((_NS, _NS))
    tmp = np.zeros((_NS, _NS))
    Pp = np.zeros((_NS, _NS))
    L = np.zeros((_NS, _NS))
    Ct = np.zeros((_NS, _NS))
    d = np.zeros(_NS)
    rhs = np.zeros(_NS)  # dx/dt scratch of transition_into
    x_next = x_post[n - 1].copy()
    P_next = P_post[n - 1].copy()
    for i in range(_NS):
        xs[n - 1, i] = x_next[i]
        var[n - 1, i] = P_next[i, i]
    for k in range(n - 2, -1, -1):
        dt = t[k + 1] - t[k]
        Pk = P_post[k]
        transition_into(x_post[k], dt, l1, l2, F, rhs)
        _predict_cov(F, Pk, q, dt, tmp, Pp)  # leaves F P_post[k] in tmp
        _cho_solve_into(Pp, tmp, L, Ct)  # C^T = Pp^{-1} F P_post[k]
        _rts_mean_step(Ct, x_post[k], x_prior[k + 1], d, x_next)
        for i in range(_NS):
            for j in range(_NS):
                Pp[i, j] = P_next[i, j] - Pp[i, j]
        for i in range(_NS):  # tmp = C (Ps - Pp)
            for j in range(_NS):
                acc = 0.0
                for a in range(_NS):
                    acc += Ct[a, i] * Pp[a, j]
                tmp[i, j] = acc
        for i in range(_NS):
            for j in range(_NS):
                acc = Pk[i, j]
                for a in range(_NS):
                    acc += tmp[i, a] * Ct[a, j]
                P_next[i, j] = acc
        for i in range(_NS):
            xs[k, i] = x_next[i]
            var[k, i] = P_next[i, i]


@numba.njit(cache=True)
def rts_means(
    t: FloatArray, x_prior: FloatArray, P_prior: FloatArray, x_post: FloatArray,
    P_post: FloatArray, l1: float, l2: float, xs: FloatArray,
) -> None:  # pragma: no cover - compiled; tested against the generic smoother
    """The RTS means only, over stored priors and posteriors (n, 7) / (n, 7, 7): half the
    work of :func:`rts_model` (no prior covariance recomputed, no smoothed covariance), for
    the fixed-lag smoother that re-runs every label period."""
    n = t.shape[0]
    F = np.zeros((_NS, _NS))
    B = np.zeros((_NS, _NS))
    L = np.zeros((_NS, _NS))
    Ct = np.zeros((_NS, _NS))
    d = np.zeros(_NS)
    rhs = np.zeros(_NS)  # dx/dt scratch of transition_into
    x_next = x_post[n - 1].copy()
    for i in range(_NS):
        xs[n - 1, i] = x_next[i]
    for k in range(n - 2, -1, -1):
        transition_into(x_post[k], t[k + 1] - t[k], l1, l2, F, rhs)
        Pk = P_post[k]
        # B = F P_post[k] with F = I + (rows 0-3 of) A dt: only those rows differ from P
        # (transition_into sets no other; the generic smoother test would catch one)
        for a in range(_NS):
            for b in range(_NS):
                B[a, b] = Pk[a, b]
        for a in range(4):
            for c in range(_NS):
                f = F[a, c] - (1.0 if a == c else 0.0)
                if f != 0.0:
                    for b in range(_NS):
                        B[a, b] += f * Pk[c, b]
        _cho_solve_into(P_prior[k + 1], B, L, Ct)  # C^T = P_prior^{-1} F P_post[k]
        _rts_mean_step(Ct, x_post[k], x_prior[k + 1], d, x_next)
        for i in range(_NS):
            xs[k, i] = x_next[i]


@numba.njit(cache=True)
def update1(
    x: FloatArray, P: FloatArray, h: FloatArray, y: float, r: float, gate: float,
    force: bool,
) -> bool:  # pragma: no cover - compiled; tested against equations.gated_update
    """Scalar update in place with row ``h`` (7,), innovation ``y``, variance ``r`` (SI);
    False if gated out."""
    ph = np.empty(_NS)
    for i in range(_NS):
        acc = 0.0
        for j in range(_NS):
            acc += P[i, j] * h[j]
        ph[i] = acc
    s = r
    for i in range(_NS):
        s += h[i] * ph[i]
    if y * y > gate * s and not force:
        return False
    for i in range(_NS):
        k = ph[i] / s
        x[i] += k * y
        for j in range(_NS):
            P[i, j] -= k * ph[j]
    return True


@numba.njit(cache=True)
def update2(
    x: FloatArray, P: FloatArray, H: FloatArray, y0: float, y1: float, r: float,
    gate: float, force: bool,
) -> bool:  # pragma: no cover - compiled; tested against equations.gated_update
    """Two-row update in place with ``H`` (2, 7), variance ``r`` on each row (SI); False
    if gated out."""
    pht = np.empty((_NS, 2))
    for i in range(_NS):
        a0 = 0.0
        a1 = 0.0
        for j in range(_NS):
            a0 += P[i, j] * H[0, j]
            a1 += P[i, j] * H[1, j]
        pht[i, 0] = a0
        pht[i, 1] = a1
    s00 = r
    s01 = 0.0
    s11 = r
    for i in range(_NS):
        s00 += H[0, i] * pht[i, 0]
        s01 += H[0, i] * pht[i, 1]
        s11 += H[1, i] * pht[i, 1]
    det = s00 * s11 - s01 * s01
    ia = s11 / det
    ib = -s01 / det
    idd = s00 / det
    d2 = y0 * (ia * y0 + ib * y1) + y1 * (ib * y0 + idd * y1)
    if d2 > gate and not force:
        return False
    for i in range(_NS):
        k0 = pht[i, 0] * ia + pht[i, 1] * ib
        k1 = pht[i, 0] * ib + pht[i, 1] * idd
        x[i] += k0 * y0 + k1 * y1
        for j in range(_NS):
            P[i, j] -= k0 * pht[j, 0] + k1 * pht[j, 1]
    return True


@numba.njit(cache=True)
def ekf_loop(
    t_ev: FloatArray, c_ev: NDArray[np.int64], v_ev: FloatArray, x0: FloatArray,
    P0: FloatArray, q: FloatArray, r: FloatArray, g1: float, g2: float, l1: float,
    l2: float, lx: float, ly: float, max_streak: int, xs_prior: FloatArray,
    xs_post: FloatArray, ps_post: FloatArray,
    updates: NDArray[np.int64], outliers: NDArray[np.int64],
) -> None:  # pragma: no cover - compiled; tested against the filterpy backend
    """Filter the sorted events; fills the (n_steps, ...) output arrays in place."""
    x = x0.copy()
    P = P0.copy()
    F = np.zeros((_NS, _NS))
    rhs = np.zeros(_NS)  # dx/dt scratch of transition_into
    tmp = np.zeros((_NS, _NS))
    h = np.zeros(_NS)
    H = np.zeros((2, _NS))
    streak = np.zeros(6, dtype=np.int64)
    two_pi = 2.0 * math.pi
    last_r = 0.0
    k = -1
    t_cur = 0.0
    for j in range(t_ev.shape[0]):
        t = t_ev[j]
        if k < 0 or t > t_cur:
            if k >= 0:
                xs_post[k] = x
                ps_post[k] = P
                dt = t - t_cur  # predict: equations.predict
                transition_into(x, dt, l1, l2, F, rhs)
                for i in range(4):
                    x[i] += rhs[i] * dt
                _predict_cov(F, P, q, dt, tmp, P)
            k += 1
            t_cur = t
            xs_prior[k] = x
        code = c_ev[j]
        z0 = v_ev[j, 0]
        z1 = v_ev[j, 1]
        force = streak[code] >= max_streak
        if code == 0:
            last_r = z0
            rate, h3, h4, h5, h6 = yaw_rate_terms(x[3], x[4], x[5], x[6], 0.0, 0.0, 0.0, l1, l2)
            h[:] = 0.0
            h[3] = h3
            h[4] = h4
            h[5] = h5
            h[6] = h6
            ok = update1(x, P, h, z0 - rate, r[0], g1, force)
        elif code <= 3:
            i = 3 if code == 1 else (5 if code == 2 else 2)
            y = z0 - x[i]
            if code == 3:
                y = (y + math.pi) % two_pi - math.pi
            h[:] = 0.0
            h[i] = 1.0
            ok = update1(x, P, h, y, r[code], g1, force)
        else:
            psi = x[2]
            c, sn = math.cos(psi), math.sin(psi)
            H[:, :] = 0.0
            if code == 4:
                y0 = z0 - (x[0] + c * lx - sn * ly)
                y1 = z1 - (x[1] + sn * lx + c * ly)
                H[0, 0] = 1.0
                H[1, 1] = 1.0
                H[0, 2] = -sn * lx - c * ly
                H[1, 2] = c * lx - sn * ly
            else:
                vx, al = x[5], x[6]
                ta = math.tan(al)
                bx = vx - last_r * ly
                by = vx * ta + last_r * lx
                ve, vn = c * bx - sn * by, sn * bx + c * by
                y0, y1 = z0 - ve, z1 - vn
                sec2 = 1.0 + ta * ta
                H[0, 2], H[1, 2] = -vn, ve
                H[0, 5], H[1, 5] = c - sn * ta, sn + c * ta
                H[0, 6], H[1, 6] = -sn * vx * sec2, c * vx * sec2
            ok = update2(x, P, H, y0, y1, r[code], g2, force)
        if ok:
            updates[code] += 1
            streak[code] = 0
        else:
            outliers[code] += 1
            streak[code] += 1
    if k >= 0:
        xs_post[k] = x
        ps_post[k] = P


@numba.njit(cache=True)
def rts_recursion(
    C: FloatArray, x_post: FloatArray, P_post: FloatArray, x_prior: FloatArray,
    P_prior: FloatArray, x_next: FloatArray, P_next: FloatArray, xs: FloatArray,
    var: FloatArray,
) -> None:  # pragma: no cover - compiled; tested against the closed-form linear case
    """Backward RTS over one block of m steps: gains C (m, 7, 7); posteriors of steps
    lo..lo+m-1 and priors of lo+1..lo+m; (x_next, P_next) the smoothed step lo+m (updated
    in place to step lo); writes xs (m, 7) and the smoothed variances var (m, 7)."""
    n = x_next.shape[0]
    m = C.shape[0]
    d = np.empty(n)
    dP = np.empty((n, n))
    tmp = np.empty((n, n))
    for k in range(m - 1, -1, -1):
        c = C[k]
        for i in range(n):
            d[i] = x_next[i] - x_prior[k, i]
        for i in range(n):
            acc = x_post[k, i]
            for j in range(n):
                acc += c[i, j] * d[j]
            x_next[i] = acc
        for i in range(n):
            for j in range(n):
                dP[i, j] = P_next[i, j] - P_prior[k, i, j]
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for a in range(n):
                    acc += c[i, a] * dP[a, j]
                tmp[i, j] = acc
        for i in range(n):
            for j in range(n):
                acc = P_post[k, i, j]
                for a in range(n):
                    acc += tmp[i, a] * c[j, a]
                P_next[i, j] = acc
        for i in range(n):
            xs[k, i] = x_next[i]
            var[k, i] = P_next[i, i]
