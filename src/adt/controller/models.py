"""The MPC's three prediction models behind one interface.

Each model answers, for linearisation points ``x`` (n, 6) at ``tau`` (n,) seconds after the
measurement, which sideslip [rad] enters eq. (2): ``alpha`` in the velocity direction
(x1', y1'), ``alpha_yaw`` in the yaw equation (psi1' = (sin(phi + alpha_yaw) vx + l2 omega) /
(l2 + l1 cos phi)) and their gradient w.r.t. (phi, omega, vx) for the linearisation.

- ``kinematic``: alpha = 0 (eq. 1).
- ``graybox``: alpha = g(phi, omega, vx) from a sideslip model (eq. 6), its gradient in the
  Jacobian; queries are clamped to the model's box and counted as out-of-domain. A lagged
  model (``lag_s`` > 0: alpha' = (g - alpha) / lag_s) starts from the measured alpha and
  follows g along the points in time order; each point's gradient is g's scaled by its
  step's gain (the earlier points' share is left out of the linearisation).
- ``kinematic-slip``: the measured alpha as a parameter (eq. 2). How it is held matters.

Why holding the measured alpha literally makes the kinematic-slip MPC spin out
------------------------------------------------------------------------------
On the dynamic truck alpha is not a parameter but a consequence of the articulation the MPC
itself commands: on ``haul-road`` corr(alpha, phi) = -0.96 and alpha ~ -0.01 vx^2 sin(phi)
(the front axle slides outward, more with speed). Held constant over the 6 s horizon:

1. *Which alpha.* It is measured at t, the horizon starts at the delay-compensated state at
   t + T_d and ends 6.5 s later; the plan changes phi over that time, the held alpha does
   not follow (staleness itself is small: alpha's autocorrelation over 0.5 s is 0.95).
2. *Where it enters eq. (2).* In the velocity direction a held alpha = -5 deg at 4.5 m/s
   predicts a sideways drift of vx sin(alpha) T = 2.4 m over the horizon; in the yaw
   equation sin(phi + alpha) it acts as an articulation offset, a phantom yaw rate
   vx sin(alpha) / (l1 + l2) = 0.08 rad/s once phi -> 0, i.e. another vx r T^2 / 2 = 6 m.
   Only positions are weighted, so the MPC counter-articulates hard against 8 m of
   predicted error that will not happen.
3. *How it feeds back.* The counter-articulation changes the true alpha (alpha follows phi
   with gain ~0.01 vx^2, 0.15-0.25 at 4-5 m/s); the next call measures the new alpha and
   holds it for another 6 s. The MPC's gain from the held alpha to its articulation command
   grows with the horizon (T and T^2 above); the plant's gain back grows with vx^2; with the
   phase lag of T_d + T_omega + the sideslip lag the loop oscillates at 4-5 m/s and spins
   out (measured: alpha -> 180 deg on ``haul-road`` after 80 s). A filtered alpha only adds
   lag. Treating an endogenous alpha as an exogenous constant is the error.

The fix (default ``slip_hold='decay'``, ``slip_decay_s = 0.5 s = T_omega``): the measured
alpha is held as what it is, the sideslip of the articulation the truck has now, and that
articulation is replaced by the MPC's own commands within the steering's response time. So
alpha enters eq. (2) fully at the measurement and fades as exp(-tau / 0.5 s) over the dead
time and the horizon (tau counted from the measurement): the first 0.5-1 s, where the
articulation is already fixed by the commands sent, see the measured sideslip; the far
horizon, which the plan shapes, sees the kinematic model. The predicted drift from a held
alpha is then bounded by vx alpha tau (0.2 m instead of 8 m), which breaks the loop. On
``haul-road`` (dynamic truck, truth feedback, trajectory linearisation) the variants give
max lateral error: constant spins out; velocity-only (alpha in x1', y1' but not in the yaw
equation) 2.55 m; ratio (alpha = rho phi with rho re-fitted from the measurement each call,
an online linear sideslip model) 3.4 m with a sustained oscillation (mean 1.1 m); decay
1.0 s 2.8 m, 2.0 s 3.8 m; decay 0.5 s 2.5 m (mean 0.46 m), the best and the only one that
beats the kinematic MPC (2.8 m) on both max and mean. Holding the full alpha through the
dead time and decaying only over the horizon was worse (3.0 m): even 0.5 s of a held
endogenous alpha feeds back. All variants stay available (``constant`` is the paper's
literal reading).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from adt.controller.settings import MpcSettings, SlipHold
from adt.sideslip import follow_lag
from adt.vehicle.kinematic import slip_jacobians, slip_rhs
from adt.vehicle.params import KinematicParams

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@runtime_checkable
class SideslipModel(Protocol):
    """A learned sideslip alpha = g(phi, omega, vx), e.g. ``SideslipRuntime``."""

    def mean_and_gradient(self, z: FloatArray) -> tuple[FloatArray, FloatArray]:
        """alpha (n,) [rad] and d alpha / dz (n, 3) for z (n, 3) = (phi, omega, vx)."""
        ...


@runtime_checkable
class ClampingSideslipModel(SideslipModel, Protocol):
    """A sideslip model that knows its training box."""

    def clamp(self, z: FloatArray) -> tuple[FloatArray, BoolArray]:
        """z clamped to the box (n, 3) and a mask (n,) of the points that were outside."""
        ...


@dataclass(frozen=True)
class Sideslip:
    """The sideslip the prediction uses at n points.

    ``alpha`` (n,) [rad] in the velocity direction, ``alpha_yaw`` (n,) [rad] in the yaw
    equation, ``grad`` (n, 3) d alpha / d(phi, omega, vx) or None (a parameter),
    ``yaw_same``: alpha_yaw is alpha (and shares its gradient); ``out_of_domain`` (int):
    queries clamped to the model's box; ``outside`` (n,) which ones (None: not recorded).
    """

    alpha: FloatArray
    alpha_yaw: FloatArray
    grad: FloatArray | None
    yaw_same: bool
    out_of_domain: int = 0
    outside: BoolArray | None = None  # (n,) which points were clamped, when known

    def split(self, n: int) -> tuple[Sideslip, Sideslip]:
        """The first n points and the rest (the out-of-domain count goes with the rest when
        it has any point, else with the first part)."""
        g0 = None if self.grad is None else self.grad[:n]
        g1 = None if self.grad is None else self.grad[n:]
        a_rest = self.alpha[n:]
        first = Sideslip(self.alpha[:n], self.alpha_yaw[:n], g0, self.yaw_same,
                         0 if a_rest.size else self.out_of_domain)
        rest = Sideslip(a_rest, self.alpha_yaw[n:], g1, self.yaw_same,
                        self.out_of_domain if a_rest.size else 0)
        return first, rest


class PredictionModel(Protocol):
    """What the MPC asks of a model; ``measure`` is called once per MPC call."""

    name: str

    def measure(self, x: FloatArray, alpha: float) -> None:
        """Record the measured state x (6,) and sideslip alpha [rad] of this call."""
        ...

    def sideslip(self, x: FloatArray, tau: FloatArray) -> Sideslip:
        """The sideslip at points x (n, 6), tau (n,) [s] after the measurement."""
        ...


class KinematicPrediction:
    """Eq. (1): alpha = 0."""

    name = "kinematic"
    depends_on_tau = False  # the sideslip is a function of the point alone

    def measure(self, x: FloatArray, alpha: float) -> None:
        """Nothing to record."""

    def sideslip(self, x: FloatArray, tau: FloatArray) -> Sideslip:
        """Zero sideslip at every point."""
        z = np.zeros(x.shape[0])
        return Sideslip(z, z, None, True, 0, np.zeros(x.shape[0], dtype=bool))


class KinematicSlipPrediction:
    """Eq. (2) with the measured alpha held over the horizon as ``hold`` says."""

    name = "kinematic-slip"
    depends_on_tau = True

    def __init__(self, hold: SlipHold = "velocity", decay_s: float = 1.0,
                 phi_eps: float = np.radians(3.0)) -> None:
        self.hold = hold
        self.decay_s = decay_s
        self.phi_eps = phi_eps
        self._alpha = 0.0
        self._rho = 0.0

    @classmethod
    def from_settings(cls, settings: MpcSettings) -> KinematicSlipPrediction:
        """The variant the settings choose."""
        return cls(settings.slip_hold, settings.slip_decay_s, settings.slip_ratio_phi_eps)

    def measure(self, x: FloatArray, alpha: float) -> None:
        """Hold alpha [rad] (a non-finite value holds 0) measured at state x (6,)."""
        a = float(alpha) if np.isfinite(alpha) else 0.0
        self._alpha = a
        phi = float(x[3]) if np.isfinite(x[3]) else 0.0
        self._rho = a * phi / (phi * phi + self.phi_eps**2)

    def sideslip(self, x: FloatArray, tau: FloatArray) -> Sideslip:
        """The held sideslip at points x (n, 6), tau (n,) [s]."""
        n = x.shape[0]
        if self.hold == "constant":
            a = np.full(n, self._alpha)
            return Sideslip(a, a, None, True)
        if self.hold == "velocity":
            return Sideslip(np.full(n, self._alpha), np.zeros(n), None, False)
        if self.hold == "decay":
            a = self._alpha * np.exp(-np.asarray(tau, dtype=float) / self.decay_s)
            return Sideslip(a, a, None, True)
        # ratio: alpha = rho phi, a linear sideslip model re-fitted at every call
        a = self._rho * x[:, 3]
        g = np.zeros((n, 3))
        g[:, 0] = self._rho
        return Sideslip(a, a, g, True)


class GrayBoxPrediction:
    """Eq. (6): alpha = g(phi, omega, vx) with its gradient, clamped to the model's box; with
    ``lag_s`` > 0 alpha' = (g - alpha) / lag_s instead, from the measured alpha.

    ``box`` (lo (3,), hi (3,)) is used when the model has no ``clamp`` of its own. The
    gradient of a clamped coordinate is zero (the derivative of g(clamp(z))). A lagged model
    filters the points of one call in order from the measurement (tau = 0): when the MPC
    queries the dead time and the horizon in two calls (operating-point linearisation, or the
    first step without a plan), the horizon's filter restarts at the measurement.
    """

    name = "graybox"

    def __init__(self, model: SideslipModel,
                 box: tuple[FloatArray, FloatArray] | None = None,
                 lag_s: float | None = None) -> None:
        self.model = model
        self.box = None if box is None else (np.asarray(box[0], float), np.asarray(box[1], float))
        # decided once: a runtime-checkable Protocol's isinstance costs ~50 us per call
        self._clamp = model.clamp if isinstance(model, ClampingSideslipModel) else None
        lag = float(getattr(model, "lag_s", 0.0)) if lag_s is None else float(lag_s)
        if not lag >= 0.0:
            raise ValueError(f"lag_s must be >= 0 s, got {lag}")
        self.lag_s = lag
        """the sideslip's lag behind g [s] (default: the model's own ``lag_s``, else 0)"""
        self.depends_on_tau = lag > 0.0  # a lagged alpha depends on the time since measuring
        self._alpha_meas = 0.0

    def measure(self, x: FloatArray, alpha: float) -> None:
        """A lagged model starts from the measured alpha [rad] (non-finite: from 0); the
        static one does not use it."""
        self._alpha_meas = float(alpha) if np.isfinite(alpha) else 0.0

    def sideslip(self, x: FloatArray, tau: FloatArray) -> Sideslip:
        """g (or the lagged alpha) and its gradient at points x (n, 6), ``tau`` (n,) [s]
        after the measurement (nondecreasing for a lagged model)."""
        if not self.depends_on_tau or x.shape[0] == 0:
            return self._static(x)
        # the dead-time points all repeat the measured state: query g once for them
        z = x[:, 3:6]
        equal = np.all(z == z[0], axis=1)  # all False when row 0 has a NaN
        same = z.shape[0] if equal.all() else max(int(np.argmin(equal)), 1)
        ss = self._static(x[same - 1:])
        assert ss.grad is not None  # the static map always has a gradient
        rows = np.maximum(np.arange(z.shape[0]) - (same - 1), 0)
        g, grad = ss.alpha[rows], ss.grad[rows]
        outside = None if ss.outside is None else ss.outside[rows]
        n_out = ss.out_of_domain + (same - 1) * int(ss.outside[0] if ss.outside is not None
                                                    else 0)
        dt = np.diff(np.asarray(tau, dtype=float), prepend=0.0)
        alpha, gain = follow_lag(g, dt, self.lag_s, self._alpha_meas)
        return Sideslip(alpha, alpha, grad * gain[:, None], True, n_out, outside)

    def _static(self, x: FloatArray) -> Sideslip:
        """g and its gradient at points x (n, 6), clamped to the box."""
        z = np.ascontiguousarray(x[:, 3:6])
        clipped: BoolArray | None = None
        outside: BoolArray | None = None
        if self._clamp is not None:
            zc, mask = self._clamp(z)
            zc = np.asarray(zc, dtype=float)
            outside = np.asarray(mask, dtype=bool).reshape(-1)
            if np.any(mask):
                clipped = zc != z
            z = zc
            n_out = int(np.count_nonzero(mask))
        elif self.box is not None:
            zc = np.clip(z, self.box[0], self.box[1])
            clipped = zc != z
            outside = np.any(clipped, axis=1)
            n_out = int(np.count_nonzero(outside))
            z = zc
        else:
            n_out = 0
            outside = np.zeros(z.shape[0], dtype=bool)
        alpha, grad = self.model.mean_and_gradient(z)
        alpha = np.asarray(alpha, dtype=float).reshape(-1)
        grad = np.asarray(grad, dtype=float).reshape(-1, 3)
        if clipped is not None and n_out:
            grad = np.where(clipped, 0.0, grad)
        return Sideslip(alpha, alpha, grad, True, n_out, outside)


def linearise(
    p: KinematicParams, ss: Sideslip, x: FloatArray, u: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """f(x, u) (n, 6), A = df/dx (n, 6, 6), B = df/du (n, 6, 2) of eq. (2) with ``ss``.

    Uses the analytic Jacobians of :mod:`adt.vehicle.kinematic`; when the yaw equation uses
    another alpha than the velocity direction its row comes from a second evaluation.
    """
    f = slip_rhs(p, x, u, ss.alpha)
    A, B = slip_jacobians(p, x, ss.alpha, ss.grad)
    if not ss.yaw_same:
        f_yaw = slip_rhs(p, x, u, ss.alpha_yaw)
        A_yaw, _ = slip_jacobians(p, x, ss.alpha_yaw, None)
        f[:, 2] = f_yaw[:, 2]
        A[:, 2, :] = A_yaw[:, 2, :]
    return f, A, B
