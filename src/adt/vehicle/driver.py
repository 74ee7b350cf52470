"""A pure-pursuit driver that follows a track on the dynamic truck to collect data.

Not the MPC: a human-like driver with preview. The curvature to a look-ahead point on the path
is turned into an articulation target with the kinematic steady-state relation, and the
articulation rate is commanded proportionally to the articulation error (rate-limited, as the
hydraulic steering is). The look-ahead grows with speed, and the target is taken ahead by the
actuators' dead time and lag so the delay does not make the driver weave.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from adt.vehicle.kinematic import articulation_for_curvature
from adt.vehicle.params import KinematicParams
from adt.vehicle.tracks import Track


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


class PurePursuitDriver:
    """Commands ``(v_d [m/s], omega_d [rad/s])`` from the truck's front-axle pose.

    The driver predicts its pose ``preview_time`` ahead (constant speed and yaw rate), takes
    the path curvature there as feed-forward articulation and corrects it with the predicted
    lateral and heading errors.
    """

    def __init__(
        self, track: Track, params: KinematicParams, settings: DriverSettings | None = None
    ) -> None:
        self.track = track
        self.params = params
        self.settings = settings or DriverSettings()
        self.s = 0.0
        self._s_pred = 0.0

    def command(
        self, x: float, y: float, psi: float, phi: float, vx: float, yaw_rate: float = 0.0
    ) -> tuple[float, float]:
        """Commands for the current front-axle pose [m, m, rad], articulation [rad], speed
        [m/s] and yaw rate [rad/s]."""
        st = self.settings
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
        _, _, h_ref, _, _ = self.track.at(self._s_pred)
        _, _, _, k_ff, _ = self.track.at(self._s_pred + 0.5 * v * tp)
        e_psi = math.remainder(psi_p - float(h_ref), math.tau)
        phi_ff = float(articulation_for_curvature(self.params, k_ff))
        phi_target = phi_ff - st.lateral_gain * lat - st.heading_gain * e_psi
        phi_target = min(max(phi_target, -st.phi_max), st.phi_max)
        omega_d = min(max(st.gain * (phi_target - phi), -st.rate_max), st.rate_max)
        _, _, _, _, v_ref = self.track.at(self.s + self.params.T_v * vx)
        return float(v_ref), omega_d
