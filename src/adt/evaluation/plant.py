"""What the closed loop drives: the plant interface, and a kinematic plant for tests.

``adt.vehicle.truck.DynamicTruck`` is the real plant. :class:`KinematicPlant` integrates
eq. (2) itself (RK4, dead time, the lags of the model) with a sideslip given as a function
of the state, so that controller tests can run on a plant whose model they know.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Protocol

import numpy as np

from adt.numeric import FloatArray
from adt.vehicle import KinematicParams, slip_rhs


class Plant(Protocol):
    """A simulated truck stepped at ``dt`` with commands through its dead time."""

    dt: float
    t: float

    def reset(self, x1: float, y1: float, psi1: float, phi: float = 0.0,
              vx: float = 0.0) -> None:
        """Steady pose at the front axle (x1, y1) [m], yaw [rad], phi [rad], speed [m/s]."""
        ...

    def step(self, v_d: float, omega_d: float) -> None:
        """Advance one dt with commands v_d [m/s], omega_d [rad/s]."""
        ...

    def kinematic_state(self) -> FloatArray:
        """[x1, y1, psi1, phi, omega, vx] (6,) at the front axle."""
        ...

    @property
    def alpha(self) -> float:
        """Front-axle sideslip [rad]."""
        ...


AlphaFunction = Callable[[FloatArray], float]
"""Steady sideslip [rad] of a state (6,)."""


class KinematicPlant:
    """Eq. (2) as a plant: RK4 at ``dt``, dead time ``T_d``, sideslip ``alpha_fn(x)``
    reached through a first-order lag ``alpha_lag`` [s] (0: instantaneous)."""

    def __init__(self, params: KinematicParams | None = None, dt: float = 0.01,
                 alpha_fn: AlphaFunction | None = None, alpha_lag: float = 0.0) -> None:
        self.params = params or KinematicParams()
        self.dt = dt
        self.alpha_fn = alpha_fn
        self.alpha_lag = alpha_lag
        self._delay_steps = round(self.params.T_d / dt)
        self.reset(0.0, 0.0, 0.0)

    def reset(self, x1: float, y1: float, psi1: float, phi: float = 0.0,
              vx: float = 0.0) -> None:
        """Steady pose (see :class:`Plant`)."""
        self.x = np.array([x1, y1, psi1, phi, 0.0, vx], dtype=float)
        self.t = 0.0
        self._alpha = self._target(self.x)
        self._queue: deque[tuple[float, float]] = deque(
            [(vx / self.params.k_v, 0.0)] * self._delay_steps
        )

    def _target(self, x: FloatArray) -> float:
        return 0.0 if self.alpha_fn is None else float(self.alpha_fn(x))

    @property
    def alpha(self) -> float:
        """Front-axle sideslip [rad]."""
        return self._alpha

    def kinematic_state(self) -> FloatArray:
        """The state (6,)."""
        return self.x.copy()

    def step(self, v_d: float, omega_d: float) -> None:
        """One dt with the command sent now (applied after the dead time)."""
        if self._delay_steps:
            self._queue.append((v_d, omega_d))
            v_d, omega_d = self._queue.popleft()
        u = np.array([v_d, omega_d])
        h = self.dt
        a = np.asarray(self._alpha)
        x = self.x
        k1 = slip_rhs(self.params, x, u, a)
        k2 = slip_rhs(self.params, x + 0.5 * h * k1, u, a)
        k3 = slip_rhs(self.params, x + 0.5 * h * k2, u, a)
        k4 = slip_rhs(self.params, x + h * k3, u, a)
        self.x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        target = self._target(self.x)
        if self.alpha_lag > 0.0:
            self._alpha += (target - self._alpha) * (1.0 - math.exp(-h / self.alpha_lag))
        else:
            self._alpha = target
        self.t += h
