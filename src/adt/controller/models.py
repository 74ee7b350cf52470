"""The MPC's prediction models behind one interface, :class:`PredictionModel`.

Each model answers, for linearisation points ``x`` (n, 6) at ``tau`` (n,) [s] after the
measurement, which sideslip [rad] enters eq. (2) (:mod:`adt.vehicle.kinematic`): ``alpha``
in the velocity direction (x1', y1'), ``alpha_yaw`` in the yaw equation and their gradient
w.r.t. (phi, omega, vx) for the linearisation (:class:`Sideslip`).

- :class:`KinematicPrediction` (``kinematic``): alpha = 0 (eq. 1).
- :class:`KinematicSlipPrediction` (``kinematic-slip``): the measured alpha held as a
  parameter (eq. 2), as ``MpcSettings.slip_hold`` says; the default (``decay``, 0.5 s) and
  why the literal ``constant`` hold spins out: docs/decisions/0001-prediction-models.md.
- :class:`GrayBoxPrediction` (``graybox``): alpha = g(phi, omega, vx) from a sideslip model
  (eq. 6), its gradient in the Jacobian, queries clamped to the model's box and counted as
  out-of-domain; optionally lagged behind g.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from adt.controller.graybox_compiled import CompiledGrayBox
from adt.controller.settings import MpcSettings, SlipHold
from adt.numeric import FloatArray
from adt.sideslip import follow_lag
from adt.vehicle import KinematicParams, slip_jacobians, slip_rhs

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
    """What the MPC asks of a model; ``measure`` is called once per MPC call.

    ``depends_on_tau``: the sideslip depends on tau, not only on the point (when False the
    MPC queries the dead-time steps, which all sit at the measured state, once).
    """

    name: str
    depends_on_tau: bool

    def reset(self) -> None:
        """A new run: forget what earlier calls measured."""
        ...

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

    def reset(self) -> None:
        """Nothing to forget."""

    def measure(self, x: FloatArray, alpha: float) -> None:
        """Nothing to record."""

    def sideslip(self, x: FloatArray, tau: FloatArray) -> Sideslip:
        """Zero sideslip at every point."""
        z = np.zeros(x.shape[0])
        return Sideslip(z, z, None, True, 0, np.zeros(x.shape[0], dtype=bool))


_DEFAULTS = MpcSettings()  # the one source of the kinematic-slip defaults


class KinematicSlipPrediction:
    """Eq. (2) with the measured alpha held over the horizon as ``hold`` says.

    ``hold``, ``decay_s`` [s] and ``phi_eps`` [rad] are ``MpcSettings.slip_hold``,
    ``slip_decay_s`` and ``slip_ratio_phi_eps`` (defaults: theirs).
    """

    name = "kinematic-slip"
    depends_on_tau = True

    def __init__(self, hold: SlipHold = _DEFAULTS.slip_hold,
                 decay_s: float = _DEFAULTS.slip_decay_s,
                 phi_eps: float = _DEFAULTS.slip_ratio_phi_eps) -> None:
        self.hold = hold
        self.decay_s = decay_s
        self.phi_eps = phi_eps
        self._alpha = 0.0
        self._rho = 0.0

    @classmethod
    def from_settings(cls, settings: MpcSettings) -> KinematicSlipPrediction:
        """The variant the settings choose."""
        return cls(settings.slip_hold, settings.slip_decay_s, settings.slip_ratio_phi_eps)

    def reset(self) -> None:
        """Hold nothing (alpha = 0) until the first measurement."""
        self._alpha = 0.0
        self._rho = 0.0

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
    first step without a plan), the horizon's filter restarts at the measurement. Each
    point's gradient is g's scaled by its step's gain (the earlier points' share is left out
    of the linearisation).
    """

    name = "graybox"

    def __init__(self, model: SideslipModel,
                 box: tuple[FloatArray, FloatArray] | None = None,
                 lag_s: float | None = None, compiled: bool = True) -> None:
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
        # a plain SideslipRuntime: clamp, mean, gradient and lag in one compiled call
        # (adt.controller.graybox_compiled); the numpy path stays the reference
        self._fast = CompiledGrayBox.of(model) if compiled else None
        self._fast_target = type(self)._target is GrayBoxPrediction._target

    def reset(self) -> None:
        """Forget the measured alpha (0 until the first measurement)."""
        self._alpha_meas = 0.0

    def measure(self, x: FloatArray, alpha: float) -> None:
        """A lagged model starts from the measured alpha [rad] (non-finite: from 0); the
        static one does not use it."""
        self._alpha_meas = float(alpha) if np.isfinite(alpha) else 0.0

    def sideslip(self, x: FloatArray, tau: FloatArray) -> Sideslip:
        """g (or the lagged alpha) and its gradient at points x (n, 6), ``tau`` (n,) [s]
        after the measurement (nondecreasing for a lagged model)."""
        if self._fast is not None and self._fast_target and x.shape[0]:
            a, gr, out_c, n_c = self._fast.sideslip(
                x, tau, self.lag_s if self.depends_on_tau else 0.0, self._alpha_meas)
            return Sideslip(a, a, gr, True, n_c, out_c)
        if not self.depends_on_tau or x.shape[0] == 0:
            ss = self._static(x)
            if x.shape[0] == 0:
                return ss
            assert ss.grad is not None  # the static map always has a gradient
            a, gr = self._target(ss.alpha, ss.grad, x[:, 3:6], np.asarray(tau, dtype=float))
            if a is ss.alpha and gr is ss.grad:  # the plain gray box: nothing to rebuild
                return ss
            return Sideslip(a, a, gr, True, ss.out_of_domain, ss.outside)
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
        tau_f = np.asarray(tau, dtype=float)
        g, grad = self._target(g, grad, z, tau_f)
        dt = np.diff(tau_f, prepend=0.0)
        alpha, gain = follow_lag(g, dt, self.lag_s, self._alpha_meas)
        return Sideslip(alpha, alpha, grad * gain[:, None], True, n_out, outside)

    def _target(self, g: FloatArray, grad: FloatArray, z: FloatArray, tau: FloatArray
                ) -> tuple[FloatArray, FloatArray]:
        """The sideslip the prediction follows, from g (n,) [rad] and its gradient (n, 3) at
        z (n, 3) = (phi, omega, vx), ``tau`` (n,) [s]: g itself here;
        :mod:`adt.controller.cautious` corrects it."""
        return g, grad

    def _static(self, x: FloatArray) -> Sideslip:
        """g and its gradient at points x (n, 6), clamped to the box."""
        if self._fast is not None and x.shape[0]:
            a, gr, out_c, n_c = self._fast.sideslip(x, np.zeros(x.shape[0]), 0.0, 0.0)
            return Sideslip(a, a, gr, True, n_c, out_c)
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
    """f(x, u) (n, 6), A = df/dx (n, 6, 6), B = df/du (n, 6, 2) of eq. (2) with ``ss`` at
    x (n, 6), u (n, 2): the numpy reference (:mod:`adt.vehicle.kinematic`)."""
    a_yaw = None if ss.yaw_same else ss.alpha_yaw
    f = slip_rhs(p, x, u, ss.alpha, a_yaw)
    A, B = slip_jacobians(p, x, ss.alpha, ss.grad, a_yaw)
    return f, A, B
