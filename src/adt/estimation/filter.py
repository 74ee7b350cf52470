"""Extended Kalman filter over one segment: asynchronous updates, chi-square gating.

Every distinct measurement time is one filter step: predict from the previous step (one
Euler step of :mod:`adt.estimation.models`, ``F = I + A dt``, ``Q = diag(q) dt``), record
the prior, apply each measurement taken at that time (sensors at their own rates), record
the posterior. The stored steps are what :func:`adt.estimation.smoother.rts_smooth` needs.

Three backends compute the same equations:

* ``fast`` (default): the loop compiled with numba (:mod:`adt.estimation.compiled`),
  sensor-specific updates (unit H rows, 2x2 innovations inverted in closed form). This is
  the hot path of ``adt ingest``: filterpy's per-call overhead (tens of microseconds per
  predict/update, ``deepcopy(z)`` on every update) alone would exceed the time budget.
* ``filterpy``: :class:`filterpy.kalman.ExtendedKalmanFilter`, wrapped carefully: explicit
  column ``z`` (m, 1) and ``R`` (m, m), ``predict``/``update`` called separately (never its
  ``predict_update``, whose recorded prior is wrong), priors recorded here. About 5x slower
  (per-call overhead, Joseph form); the tests check that both agree.
* ``numpy``: the online filter (:class:`adt.estimation.online.OnlineEkf`, the python
  reference of the compiled loop's equations) stepped over the events; slowest, for tests.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import NDArray

from adt.estimation.compiled import ekf_loop
from adt.estimation.equations import gates
from adt.estimation.models import (
    DIRECT_STATE,
    GNSS_POSITION,
    GNSS_VELOCITY,
    HEADING,
    NS,
    PSI,
    SENSOR_DIM,
    SENSORS,
    YAW_RATE,
    gnss_position_model,
    gnss_velocity_model,
    initial_covariance,
    measurement_variances,
    process_jacobian,
    process_noise,
    process_rhs,
)
from adt.estimation.online import OnlineEkf
from adt.estimation.settings import EkfSettings
from adt.numeric import FloatArray
from adt.vehicle import KinematicParams

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, eq=False)
class Measurements:
    """One segment's measurements, times [s] relative to the segment's ``t0``.

    Each entry is (t (n,), values (n,) or (n, 2)): ``yaw_rate`` [rad/s], ``articulation``
    [rad], ``wheel_speed`` [m/s], ``heading`` [rad, ENU], ``gnss_position`` (n, 2) antenna
    east/north [m], ``gnss_velocity`` (n, 2) antenna v_east/v_north [m/s].
    """

    t0: float
    yaw_rate: tuple[FloatArray, FloatArray]
    articulation: tuple[FloatArray, FloatArray]
    wheel_speed: tuple[FloatArray, FloatArray]
    heading: tuple[FloatArray, FloatArray]
    gnss_position: tuple[FloatArray, FloatArray]
    gnss_velocity: tuple[FloatArray, FloatArray]
    lever_arm: tuple[float, float]


@dataclass(frozen=True, eq=False)
class EkfTrace:
    """The stored EKF steps (n steps).

    t : (n,) [s] relative to ``t0``; x_prior, x_post : (n, 7); P_prior, P_post : (n, 7, 7).
    Step 0's prior is the initial state. psi1 is kept unwrapped. The ``fast`` backend does
    not store ``P_prior`` (None: 140 MB less per hour of data); the smoother
    recomputes it from ``P_post`` and ``q`` exactly as the filter did.
    """

    t0: float
    t: FloatArray
    x_prior: FloatArray
    P_prior: FloatArray | None
    x_post: FloatArray
    P_post: FloatArray
    q: FloatArray
    updates: dict[str, int] = field(default_factory=dict)
    outliers: dict[str, int] = field(default_factory=dict)


def _events(m: Measurements) -> tuple[FloatArray, NDArray[np.int64], FloatArray]:
    """All samples sorted by (time, sensor): t (n,), sensor code (n,), values (n, 2)."""
    ts, codes, vals = [], [], []
    for code, name in enumerate(SENSORS):
        t, v = getattr(m, name)
        v2 = np.zeros((t.shape[0], 2))
        if v.ndim == 1:
            v2[:, 0] = v
        else:
            v2[:] = v
        ts.append(t)
        codes.append(np.full(t.shape[0], code, dtype=np.int64))
        vals.append(v2)
    t_all = np.concatenate(ts)
    c_all = np.concatenate(codes)
    order = np.lexsort((c_all, t_all))
    return t_all[order], c_all[order], np.concatenate(vals)[order]


def initial_state(m: Measurements) -> FloatArray:
    """A first guess (7,) from each sensor's first sample (alpha = 0, omega = 0)."""
    psi = float(m.heading[1][0])
    lx, ly = m.lever_arm
    e, n = (float(v) for v in m.gnss_position[1][0])
    c, s = math.cos(psi), math.sin(psi)
    return np.array([e - (c * lx - s * ly), n - (s * lx + c * ly), psi,
                     float(m.articulation[1][0]), 0.0, float(m.wheel_speed[1][0]), 0.0])


def run_ekf(p: KinematicParams, m: Measurements, settings: EkfSettings) -> EkfTrace:
    """Filter one segment (SI, times relative to ``m.t0``) with ``settings.backend``."""
    if settings.backend == "filterpy":
        return _run_filterpy(p, m, settings)
    if settings.backend == "numpy":
        return _run_numpy(p, m, settings)
    return _run_fast(p, m, settings)


def _run_fast(p: KinematicParams, m: Measurements, st: EkfSettings) -> EkfTrace:
    t_ev, c_ev, v_ev = _events(m)
    step_of = np.concatenate([[0], np.cumsum(np.diff(t_ev) > 0.0)])
    n_steps = int(step_of[-1]) + 1 if t_ev.size else 0
    t_steps = np.empty(n_steps)
    t_steps[step_of] = t_ev
    xs_prior = np.empty((n_steps, NS))
    xs_post = np.empty((n_steps, NS))
    ps_post = np.empty((n_steps, NS, NS))
    q, r = process_noise(st), measurement_variances(st)
    updates = np.zeros(6, dtype=np.int64)
    outliers = np.zeros(6, dtype=np.int64)
    if n_steps:
        ekf_loop(
            t_ev, c_ev, v_ev, initial_state(m), initial_covariance(st), q, r, *gates(st), p.l1,
            p.l2, m.lever_arm[0], m.lever_arm[1], st.max_consecutive_outliers,
            xs_prior, xs_post, ps_post, updates, outliers,
        )
    return EkfTrace(m.t0, t_steps, xs_prior, None, xs_post, ps_post, q,
                    dict(zip(SENSORS, updates.tolist(), strict=True)),
                    dict(zip(SENSORS, outliers.tolist(), strict=True)))


def _run_numpy(p: KinematicParams, m: Measurements, st: EkfSettings) -> EkfTrace:
    t_ev, c_ev, v_ev = _events(m)
    ekf = OnlineEkf(p, st, m.lever_arm, initial_state(m))
    out_t: list[float] = []
    xp: list[FloatArray] = []
    pp: list[FloatArray] = []
    xq: list[FloatArray] = []
    pq: list[FloatArray] = []
    for j in range(t_ev.shape[0]):
        t, code = float(t_ev[j]), int(c_ev[j])
        if not out_t or t > out_t[-1]:
            if out_t:
                xq.append(ekf.x.copy())
                pq.append(ekf.P.copy())
                ekf.predict(t - out_t[-1])
            out_t.append(t)
            xp.append(ekf.x.copy())
            pp.append(ekf.P.copy())
        ekf.fuse_code(code, v_ev[j, :SENSOR_DIM[code]])
    if out_t:
        xq.append(ekf.x.copy())
        pq.append(ekf.P.copy())
    return EkfTrace(
        m.t0, np.array(out_t), np.array(xp).reshape(-1, NS), np.array(pp).reshape(-1, NS, NS),
        np.array(xq).reshape(-1, NS), np.array(pq).reshape(-1, NS, NS), process_noise(st),
        dict(ekf.updates), dict(ekf.outliers),
    )


MeasFn = Callable[[FloatArray], FloatArray]


def _wrap_residual(a: FloatArray, b: FloatArray) -> FloatArray:
    y = np.subtract(a, b)
    y[0, 0] = (y[0, 0] + math.pi) % _TWO_PI - math.pi
    return y


def _filterpy_model(
    p: KinematicParams, code: int, lever: tuple[float, float], yaw_rate: float
) -> tuple[MeasFn, MeasFn, Callable[[FloatArray, FloatArray], FloatArray]]:
    """(Hx, HJacobian, residual) for sensor ``code``; state and results are columns."""
    if code == GNSS_POSITION:
        return (lambda xc: gnss_position_model(xc[:, 0], lever)[0][:, None],
                lambda xc: gnss_position_model(xc[:, 0], lever)[1], np.subtract)
    if code == GNSS_VELOCITY:
        r = np.float64(yaw_rate)
        return (lambda xc: gnss_velocity_model(xc[:, 0], lever, r)[0][:, None],
                lambda xc: gnss_velocity_model(xc[:, 0], lever, r)[1], np.subtract)
    if code == YAW_RATE:
        return (lambda xc: process_rhs(p, xc[:, 0])[PSI:PSI + 1, None],
                lambda xc: process_jacobian(p, xc[:, 0])[PSI:PSI + 1, :], np.subtract)
    i = DIRECT_STATE[code]
    hrow = np.zeros((1, NS))
    hrow[0, i] = 1.0
    return (lambda xc: xc[i:i + 1, :], lambda xc: hrow,
            _wrap_residual if code == HEADING else np.subtract)


class _FilterpyEkf(ExtendedKalmanFilter):
    """filterpy's EKF with the nonlinear Euler step of the process as ``predict_x``."""

    x: FloatArray

    def __init__(self, p: KinematicParams) -> None:
        super().__init__(dim_x=NS, dim_z=1)
        self.params = p
        self.step_dt = 0.0

    def predict_x(self, u: object = 0) -> None:
        xv = self.x[:, 0]
        self.x = (xv + process_rhs(self.params, xv) * self.step_dt)[:, None]


def _run_filterpy(p: KinematicParams, m: Measurements, st: EkfSettings) -> EkfTrace:
    t_ev, c_ev, v_ev = _events(m)
    q, r = process_noise(st), measurement_variances(st)
    g1, g2 = gates(st)
    gate = {1: g1, 2: g2}
    ekf = _FilterpyEkf(p)
    ekf.x = initial_state(m)[:, None]
    ekf.P = initial_covariance(st)
    out_t: list[float] = []
    xp: list[FloatArray] = []
    pp: list[FloatArray] = []
    xq: list[FloatArray] = []
    pq: list[FloatArray] = []
    updates = [0] * 6
    outliers = [0] * 6
    streak = [0] * 6
    last_r = 0.0
    for j in range(t_ev.shape[0]):
        t, code = float(t_ev[j]), int(c_ev[j])
        if not out_t or t > out_t[-1]:
            if out_t:
                xq.append(ekf.x[:, 0].copy())
                pq.append(ekf.P.copy())
                ekf.step_dt = t - out_t[-1]
                ekf.F = np.eye(NS) + process_jacobian(p, ekf.x[:, 0]) * ekf.step_dt
                ekf.Q = np.diag(q * ekf.step_dt)
                ekf.predict()
            out_t.append(t)
            xp.append(ekf.x[:, 0].copy())  # the prior, recorded here (not by filterpy)
            pp.append(ekf.P.copy())
        if code == YAW_RATE:
            last_r = float(v_ev[j, 0])
        dim = SENSOR_DIM[code]
        zc = v_ev[j, :dim].reshape(dim, 1)  # always a column: a 1-D z broadcasts silently
        R = np.eye(dim) * r[code]
        hx, hj, resid = _filterpy_model(p, code, m.lever_arm, last_r)
        H = hj(ekf.x)
        y = resid(zc, hx(ekf.x))
        S = H @ ekf.P @ H.T + R
        d2 = float((y.T @ np.linalg.solve(S, y))[0, 0])
        if d2 > gate[dim] and streak[code] < st.max_consecutive_outliers:
            outliers[code] += 1
            streak[code] += 1
            continue
        streak[code] = 0
        ekf.dim_z = dim
        ekf.update(zc, hj, hx, R=R, residual=resid)
        updates[code] += 1
    if out_t:
        xq.append(ekf.x[:, 0].copy())
        pq.append(ekf.P.copy())
    return EkfTrace(
        m.t0, np.array(out_t), np.array(xp).reshape(-1, NS), np.array(pp).reshape(-1, NS, NS),
        np.array(xq).reshape(-1, NS), np.array(pq).reshape(-1, NS, NS), q,
        dict(zip(SENSORS, updates, strict=True)), dict(zip(SENSORS, outliers, strict=True)),
    )
