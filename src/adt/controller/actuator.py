"""The articulation rate the MPC starts from: the steering actuator's model, corrected by the
estimate.

omega is the steering actuator's state: omega' = (k_omega omega_d(t - T_d) - omega) / T_omega
(eq. 2), driven by commands the controller sent itself. An estimator that has no command
input (the EKF of :mod:`adt.estimation`, where omega is a random walk) gets omega by
differencing noisy articulation readings: 1.4 deg/s rms, 4 deg/s at worst on haul-road. Fed
to the MPC as it is, that noise makes plans ride the 12 deg/s rate bound with large and
jumping multipliers, which OSQP rebuilds over hundreds of iterations
(docs/decisions/0011-articulation-rate-feedback.md). :class:`ArticulationRateObserver`
predicts omega from its last value with the commands that acted since, and moves the
prediction toward the measured omega by a gain K per call: a complementary filter that
leaves K / sqrt(1 - (1 - K)^2 a^2) of the estimate's white noise (a = exp(-Ts / T_omega):
0.22 for K = 0.2, Ts = 0.3 s, T_omega = 0.5 s) and works off a model error with the time
constant of about Ts / K.
"""

from __future__ import annotations

import math

from adt.controller.delay import CommandBuffer
from adt.vehicle import KinematicParams


class ArticulationRateObserver:
    """omega [rad/s] from the actuator model and the measured omega.

    ``params``: the actuator's gain ``k_omega`` and lag ``T_omega`` [s]; ``dead_time`` [s]:
    how long a sent command takes to reach the actuator; ``gain`` K in (0, 1]: the share of
    the measured omega's deviation from the prediction taken per call (1: the measured omega
    as it is); ``max_gap`` [s]: a call later than this after the previous one starts afresh
    from the measured omega.
    """

    def __init__(self, params: KinematicParams, dead_time: float, gain: float,
                 max_gap: float) -> None:
        if not 0.0 < gain <= 1.0:
            raise ValueError(f"the observer gain must lie in (0, 1], got {gain}")
        self.k_omega = float(params.k_omega)
        self.T_omega = float(params.T_omega)
        self.dead_time = float(dead_time)
        self.gain = float(gain)
        self.max_gap = float(max_gap)
        self._t: float | None = None
        self._omega = 0.0

    def reset(self) -> None:
        """Forget the previous estimate (the next call takes the measured omega)."""
        self._t = None

    def predict(self, t: float, buffer: CommandBuffer) -> float | None:
        """The model's omega [rad/s] at ``t`` [s] from the last estimate and the commands in
        ``buffer`` that acted since; None without a usable last estimate."""
        if self._t is None or not 0.0 < t - self._t <= self.max_gap:
            return None
        omega = self._omega
        for h, _, wd in buffer.applied(self._t, t, self.dead_time):
            target = self.k_omega * wd
            omega = target + (omega - target) * math.exp(-h / self.T_omega)
        return omega

    def update(self, t: float, omega_meas: float, buffer: CommandBuffer) -> float:
        """The omega [rad/s] to start the call at ``t`` [s] from, given the measured omega
        [rad/s] and the commands sent so far; a non-finite measurement is returned as is
        (and forgets the estimate)."""
        if not math.isfinite(omega_meas):
            self._t = None
            return omega_meas
        pred = None if self.gain >= 1.0 else self.predict(t, buffer)
        omega = omega_meas if pred is None else pred + self.gain * (omega_meas - pred)
        self._t, self._omega = t, omega
        return omega
