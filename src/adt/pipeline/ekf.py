"""Extended Kalman filter over one segment: asynchronous updates, chi-square gating.

Every distinct measurement time is one filter step: predict from the previous step (one
Euler step of :mod:`adt.pipeline.ekf_model`, ``F = I + A dt``, ``Q = diag(q) dt``), record
the prior, apply each measurement taken at that time (sensors at their own rates), record
the posterior. The stored steps are what :func:`adt.pipeline.smoother.rts_smooth` needs.

Two backends compute the same equations:

* ``fast`` (default): the loop compiled with numba (:mod:`adt.pipeline._ekf_kernel`),
  sensor-specific updates (unit H rows, 2x2 innovations inverted in closed form). This is
  the hot path of ``adt ingest``: filterpy's per-call overhead (tens of microseconds per
  predict/update, ``deepcopy(z)`` on every update) alone would exceed the time budget.
* ``filterpy``: :class:`filterpy.kalman.ExtendedKalmanFilter`, wrapped carefully: explicit
  column ``z`` (m, 1) and ``R`` (m, m), ``predict``/``update`` called separately (never its
  ``predict_update``, whose recorded prior is wrong), priors recorded here. About 5x slower
  (per-call overhead, Joseph form); the tests check that both agree.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import NDArray
from scipy.stats import chi2

from adt.pipeline._ekf_kernel import ekf_loop
from adt.pipeline.ekf_model import (
    NS,
    PHI,
    PSI,
    VX,
    gnss_position_model,
    gnss_velocity_model,
    process_jacobian,
    process_rhs,
)
from adt.pipeline.site import EkfSettings
from adt.vehicle.params import KinematicParams

FloatArray = NDArray[np.float64]

SENSORS = ("yaw_rate", "articulation", "wheel_speed", "heading", "gnss_position",
           "gnss_velocity")
_YAW, _ART, _WHEEL, _HDG, _POS, _VEL = range(6)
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


def _noise(st: EkfSettings) -> tuple[FloatArray, FloatArray]:
    q = np.array([st.q_position, st.q_position, st.q_psi, st.q_phi, st.q_omega, st.q_vx,
                  st.q_alpha])
    r = np.array([st.yaw_rate_std, st.articulation_std, st.wheel_speed_std, st.heading_std,
                  st.gnss_position_std, st.gnss_velocity_std]) ** 2
    return q, r


def run_ekf(p: KinematicParams, m: Measurements, settings: EkfSettings) -> EkfTrace:
    """Filter one segment with the backend ``settings.backend`` names."""
    if settings.backend == "filterpy":
        return _run_filterpy(p, m, settings)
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
    q, r = _noise(st)
    updates = np.zeros(6, dtype=np.int64)
    outliers = np.zeros(6, dtype=np.int64)
    if n_steps:
        ekf_loop(
            t_ev, c_ev, v_ev, initial_state(m), np.diag(np.asarray(st.initial_std) ** 2), q, r,
            float(chi2.ppf(st.gate_probability, 1)), float(chi2.ppf(st.gate_probability, 2)),
            p.l1, p.l2, m.lever_arm[0], m.lever_arm[1], st.max_consecutive_outliers,
            xs_prior, xs_post, ps_post, updates, outliers,
        )
    return EkfTrace(m.t0, t_steps, xs_prior, None, xs_post, ps_post, q,
                    dict(zip(SENSORS, updates.tolist(), strict=True)),
                    dict(zip(SENSORS, outliers.tolist(), strict=True)))


MeasFn = Callable[[FloatArray], FloatArray]


def _wrap_residual(a: FloatArray, b: FloatArray) -> FloatArray:
    y = np.subtract(a, b)
    y[0, 0] = (y[0, 0] + math.pi) % _TWO_PI - math.pi
    return y


def _filterpy_model(
    p: KinematicParams, code: int, lever: tuple[float, float], yaw_rate: float
) -> tuple[MeasFn, MeasFn, Callable[[FloatArray, FloatArray], FloatArray]]:
    """(Hx, HJacobian, residual) for sensor ``code``; state and results are columns."""
    if code == _POS:
        return (lambda xc: gnss_position_model(xc[:, 0], lever)[0][:, None],
                lambda xc: gnss_position_model(xc[:, 0], lever)[1], np.subtract)
    if code == _VEL:
        r = np.float64(yaw_rate)
        return (lambda xc: gnss_velocity_model(xc[:, 0], lever, r)[0][:, None],
                lambda xc: gnss_velocity_model(xc[:, 0], lever, r)[1], np.subtract)
    if code == _YAW:
        return (lambda xc: process_rhs(p, xc[:, 0])[PSI:PSI + 1, None],
                lambda xc: process_jacobian(p, xc[:, 0])[PSI:PSI + 1, :], np.subtract)
    i = {_ART: PHI, _WHEEL: VX, _HDG: PSI}[code]
    hrow = np.zeros((1, NS))
    hrow[0, i] = 1.0
    return (lambda xc: xc[i:i + 1, :], lambda xc: hrow,
            _wrap_residual if code == _HDG else np.subtract)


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
    q, r = _noise(st)
    gates = {1: float(chi2.ppf(st.gate_probability, 1)), 2: float(chi2.ppf(st.gate_probability, 2))}
    ekf = _FilterpyEkf(p)
    ekf.x = initial_state(m)[:, None]
    ekf.P = np.diag(np.asarray(st.initial_std) ** 2)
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
        if code == _YAW:
            last_r = float(v_ev[j, 0])
        dim = 2 if code in (_POS, _VEL) else 1
        zc = v_ev[j, :dim].reshape(dim, 1)  # always a column: a 1-D z broadcasts silently
        R = np.eye(dim) * r[code]
        hx, hj, resid = _filterpy_model(p, code, m.lever_arm, last_r)
        H = hj(ekf.x)
        y = resid(zc, hx(ekf.x))
        S = H @ ekf.P @ H.T + R
        d2 = float((y.T @ np.linalg.solve(S, y))[0, 0])
        if d2 > gates[dim] and streak[code] < st.max_consecutive_outliers:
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
