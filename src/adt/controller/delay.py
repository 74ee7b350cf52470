"""Dead-time compensation: the commands already sent, and the state they lead to.

The plant applies a command sent at ``t_s`` from ``t_s + T_d`` on (the dead time acts before
the actuator lags). At an MPC call at ``t`` the commands sent in ``(t - T_d - Ts, t)`` still
decide the motion up to ``t + T_d``; the controller keeps them and predicts the state at
``t + T_d`` with its own model, so its first optimised input acts on the state it was
optimised for. All three MPCs use the same compensation (each with its own model).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from adt.controller.compiled import rk4_delay
from adt.controller.models import PredictionModel
from adt.numeric import FloatArray
from adt.vehicle import KinematicParams, slip_rhs

_EPS = 1e-9


class CommandBuffer:
    """The commands sent to the plant with their send times [s]."""

    def __init__(self, t0: float, u0: FloatArray, keep: float = 3.0) -> None:
        self._keep = keep
        self._q: deque[tuple[float, float, float]] = deque()
        self.reset(t0, u0)

    def reset(self, t0: float, u0: FloatArray) -> None:
        """Forget everything; ``u0`` (2,) counts as sent long before ``t0``."""
        self._q.clear()
        self._q.append((-math.inf, float(u0[0]), float(u0[1])))
        self._t_last = t0

    def push(self, t: float, u: FloatArray) -> None:
        """Record ``u`` (2,) [m/s, rad/s] sent at ``t`` [s]."""
        self._q.append((float(t), float(u[0]), float(u[1])))
        while len(self._q) > 2 and self._q[1][0] < t - self._keep:
            self._q.popleft()

    @property
    def last(self) -> FloatArray:
        """The latest command sent (2,)."""
        _, v, w = self._q[-1]
        return np.array([v, w])

    def segments(self, t: float, dead_time: float) -> list[tuple[float, float, float]]:
        """The plant's inputs over ``[t, t + dead_time]``: (duration [s], v_d, omega_d)."""
        if dead_time <= 0.0:
            return []
        return self.applied(t, t + dead_time, dead_time)

    def applied(self, start: float, end: float,
                dead_time: float) -> list[tuple[float, float, float]]:
        """The plant's inputs over ``[start, end]`` [s] when a command sent at ``t_s`` acts
        from ``t_s + dead_time`` on: (duration [s], v_d, omega_d), oldest first."""
        out: list[tuple[float, float, float]] = []
        b = math.inf  # when the next (later) command takes over
        for ts, v, w in reversed(self._q):
            a = ts + dead_time
            lo, hi = max(a, start), min(b, end)
            if hi - lo > _EPS:
                out.append((hi - lo, v, w))
            if a <= start:
                break
            b = a
        out.reverse()
        return out


def substeps(
    segments: list[tuple[float, float, float]], substep: float = 0.25
) -> list[tuple[float, float, float, float]]:
    """The RK4 steps over the segments: (h [s], v_d, omega_d, tau at the step's start [s])."""
    out: list[tuple[float, float, float, float]] = []
    tau = 0.0
    for dur, vd, wd in segments:
        n = max(1, math.ceil(dur / substep - 1e-9))
        h = dur / n
        for _ in range(n):
            out.append((h, vd, wd, tau))
            tau += h
    return out


def predict_over_delay(
    p: KinematicParams,
    x: FloatArray,
    steps: list[tuple[float, float, float, float]],
    alpha: FloatArray,
    alpha_yaw: FloatArray,
    compiled: bool = True,
) -> FloatArray:
    """The state (6,) after the RK4 ``steps`` (from :func:`substeps`) from x (6,).

    ``alpha``, ``alpha_yaw`` (n_steps,) [rad]: the sideslip in the velocity direction and in
    the yaw equation, held over each step (the model's values at the step's start time,
    queried by the caller in one batch with the horizon's points). ``compiled``: eq. (2) by
    the compiled :func:`adt.controller.compiled.rk4_delay` (default), else by the numpy
    reference :func:`adt.vehicle.kinematic.slip_rhs` (same result to rounding).
    """
    if compiled:
        return rk4_delay(np.asarray(x, dtype=np.float64),
                         np.array(steps, dtype=np.float64).reshape(-1, 4),
                         np.ascontiguousarray(alpha, dtype=np.float64),
                         np.ascontiguousarray(alpha_yaw, dtype=np.float64),
                         p.l1, p.l2, p.k_omega, p.T_omega, p.k_v, p.T_v)
    s = np.array(x, dtype=float)
    for (h, vd, wd, _), a, ay in zip(steps, alpha.tolist(), alpha_yaw.tolist(), strict=True):
        u = np.array([vd, wd])
        k1 = slip_rhs(p, s, u, a, ay)
        k2 = slip_rhs(p, s + 0.5 * h * k1, u, a, ay)
        k3 = slip_rhs(p, s + 0.5 * h * k2, u, a, ay)
        k4 = slip_rhs(p, s + h * k3, u, a, ay)
        s = s + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return s


def predict_with_model(
    p: KinematicParams,
    model: PredictionModel,
    x: FloatArray,
    segments: list[tuple[float, float, float]],
    substep: float = 0.25,
) -> tuple[FloatArray, int]:
    """:func:`predict_over_delay` with the model's sideslip at the measured state x (6,) at
    each step's start time; returns the state (6,) and the out-of-domain query count."""
    steps = substeps(segments, substep)
    if not steps:
        return np.asarray(x, dtype=float).copy(), 0
    pts = np.repeat(np.asarray(x, dtype=float)[None, :], len(steps), axis=0)
    ss = model.sideslip(pts, np.array([st[3] for st in steps]))
    return predict_over_delay(p, x, steps, ss.alpha, ss.alpha_yaw), ss.out_of_domain
