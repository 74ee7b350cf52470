"""A pure-pursuit driver that follows a track on the dynamic truck to collect data.

Not the MPC: a human-like driver with preview. The curvature to a look-ahead point on the path
is turned into an articulation target with the kinematic steady-state relation, and the
articulation rate is commanded proportionally to the articulation error (rate-limited, as the
hydraulic steering is). The look-ahead grows with speed, and the target is taken ahead by the
actuators' dead time and lag so the delay does not make the driver weave.

A human does not drive two laps alike: with :class:`DriverVariation` the driver's line (a
lateral offset from the centre line), speed and steering briskness wander slowly and
smoothly with time, seeded, so a recording covers more of the (phi, omega, vx) space than
one repeated trajectory would.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from adt.tracks import Track
from adt.vehicle import KinematicParams, articulation_for_curvature


@dataclass(frozen=True)
class DriverSettings:
    """Preview-driver gains and limits."""

    preview_time: float = 1.2
    """how far ahead the driver predicts its own pose [s] (about dead time + steering lag)"""
    lateral_gain: float = 0.15
    """articulation correction per metre of lateral error [rad/m]"""
    heading_gain: float = 1.0
    """articulation correction per radian of heading error [-]"""
    gain: float = 0.8
    """articulation-rate command per articulation error [1/s]"""
    rate_max: float = math.radians(12.0)
    """articulation-rate command limit [rad/s]"""
    phi_max: float = math.radians(43.0)
    """largest articulation the driver asks for [rad]"""


@dataclass(frozen=True)
class DriverVariation:
    """How much the driver's line, speed and briskness wander (0 everywhere: identical laps).

    Each is a smooth random signal of time (a sum of sinusoids with periods between
    ``period_min`` and ``period_max``, random phases), scaled to the given amplitude."""

    line: float = 0.0
    """amplitude of the lateral offset from the centre line [m], left positive"""
    speed: float = 0.0
    """amplitude of the relative speed change [-] (0.1: +-10 %)"""
    briskness: float = 0.0
    """amplitude of the relative change of the articulation-rate gain [-]"""
    period_min: float = 15.0
    """shortest period of the wander [s]"""
    period_max: float = 80.0
    """longest period of the wander [s]"""

    def __post_init__(self) -> None:
        if not (0.0 <= self.speed < 1.0 and 0.0 <= self.briskness < 1.0 and self.line >= 0.0):
            raise ValueError("DriverVariation: need line >= 0 and speed, briskness in [0, 1), "
                             f"got {self.line}, {self.speed}, {self.briskness}")
        if not 0.0 < self.period_min <= self.period_max:
            raise ValueError("DriverVariation: need 0 < period_min <= period_max, got "
                             f"{self.period_min}, {self.period_max}")

    @property
    def is_steady(self) -> bool:
        """No wander at all: every lap alike."""
        return self.line == 0.0 and self.speed == 0.0 and self.briskness == 0.0


STEADY = DriverVariation()
"""No wander: every lap alike."""

HUMAN_VARIATION = DriverVariation(line=0.8, speed=0.12, briskness=0.5)
"""What `adt simulate` and `simulate_drive` drive with by default: a driver who aims up to
0.8 m either side of the centre line (on top of the corner cutting every preview driver
does), drives up to 12 % faster or slower than the profile and steers between 0.5x and 1.5x
as briskly. (`PurePursuitDriver` itself defaults to no variation.)"""


class _Wander:
    """A smooth, seeded random signal of time in [-1, 1]: a normalised sum of sinusoids."""

    def __init__(self, rng: np.random.Generator, period_min: float, period_max: float,
                 terms: int = 4) -> None:
        self._w = math.tau / rng.uniform(period_min, period_max, terms)
        self._p = rng.uniform(0.0, math.tau, terms)
        self._a = rng.uniform(0.5, 1.0, terms)
        self._a /= self._a.sum()

    def __call__(self, t: float) -> float:
        return float(np.dot(self._a, np.sin(self._w * t + self._p)))


class PurePursuitDriver:
    """Commands ``(v_d [m/s], omega_d [rad/s])`` from the truck's front-axle pose.

    The driver predicts its pose ``preview_time`` ahead (constant speed and yaw rate), takes
    the path curvature there as feed-forward articulation and corrects it with the predicted
    lateral and heading errors. ``variation`` (seeded by ``seed``) makes the line, speed and
    briskness wander with the time ``t`` passed to :meth:`command`.
    """

    def __init__(
        self, track: Track, params: KinematicParams, settings: DriverSettings | None = None,
        variation: DriverVariation | None = None, seed: int = 0,
    ) -> None:
        self.track = track
        self.params = params
        self.settings = settings or DriverSettings()
        self.variation = variation or STEADY
        self.s = 0.0
        self._s_pred = 0.0
        rng = np.random.default_rng([seed, 0xD81E])
        v = self.variation
        self._line, self._speed, self._brisk = (
            _Wander(rng, v.period_min, v.period_max) for _ in range(3))

    def command(
        self, x: float, y: float, psi: float, phi: float, vx: float, yaw_rate: float = 0.0,
        *, t: float,
    ) -> tuple[float, float]:
        """Commands for the current front-axle pose [m, m, rad], articulation [rad], speed
        [m/s] and yaw rate [rad/s] at time ``t`` [s] (which the variation wanders with)."""
        st = self.settings
        var = self.variation
        self.s, _ = self.track.project(x, y, s_hint=self.s)
        tp = st.preview_time
        v = max(vx, 0.0)
        # predicted pose: arc at the current yaw rate
        psi_p = psi + yaw_rate * tp
        if abs(yaw_rate) > 1e-6:
            xp = x + v / yaw_rate * (math.sin(psi_p) - math.sin(psi))
            yp = y - v / yaw_rate * (math.cos(psi_p) - math.cos(psi))
        else:
            xp, yp = x + v * tp * math.cos(psi), y + v * tp * math.sin(psi)
        self._s_pred, lat = self.track.project(xp, yp, s_hint=self.s + v * tp)
        lat -= var.line * self._line(t)
        _, _, h_ref, _, _ = self.track.at(self._s_pred)
        _, _, _, k_ff, _ = self.track.at(self._s_pred + 0.5 * v * tp)
        e_psi = math.remainder(psi_p - float(h_ref), math.tau)
        phi_ff = float(articulation_for_curvature(self.params, k_ff))
        phi_target = phi_ff - st.lateral_gain * lat - st.heading_gain * e_psi
        phi_target = min(max(phi_target, -st.phi_max), st.phi_max)
        gain = st.gain * (1.0 + var.briskness * self._brisk(t))
        omega_d = min(max(gain * (phi_target - phi), -st.rate_max), st.rate_max)
        _, _, _, _, v_ref = self.track.at(self.s + self.params.T_v * vx)
        return float(v_ref) * (1.0 + var.speed * self._speed(t)), omega_d
