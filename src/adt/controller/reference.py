"""The MPC's reference x* from a track and its speed profile, indexed by time along the path.

At each call the current front-axle position is projected onto the path (arc length s0);
the reference for a time ``t`` ahead is the path point reached by driving the speed profile
from s0 for ``t`` seconds. Closed tracks wrap (s keeps counting laps), open tracks stop at
their end. The heading reference is unwrapped relative to the current yaw.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from adt.numeric import FloatArray, wrap_angle
from adt.vehicle import KinematicParams, articulation_for_curvature


class TrackLike(Protocol):
    """What the controller needs of a track (``adt.tracks.track.Track`` has it)."""

    @property
    def name(self) -> str:
        """Track name."""
        ...

    @property
    def s(self) -> FloatArray:
        """Arc length of the samples (n,) [m]."""
        ...

    @property
    def x(self) -> FloatArray:
        """x of the samples (n,) [m]."""
        ...

    @property
    def y(self) -> FloatArray:
        """y of the samples (n,) [m]."""
        ...

    @property
    def speed(self) -> FloatArray:
        """Reference speed (n,) [m/s]."""
        ...

    @property
    def closed(self) -> bool:
        """Whether the track is a loop."""
        ...

    @property
    def length(self) -> float:
        """Arc length [m] (one lap of a closed track)."""
        ...

    def at(self, s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray,
                                        FloatArray]:
        """(x, y, heading, curvature, speed) at arc lengths s [m]."""
        ...

    def project(self, x: float, y: float, s_hint: float | None = None,
                window: float = 30.0) -> tuple[float, float]:
        """(arc length [m], signed lateral error [m], left positive) of a point."""
        ...


@dataclass(frozen=True)
class Horizon:
    """The reference over a horizon: ``x_ref`` (N, 6), ``s`` (N,) [m] and the projection of
    the current position: ``s0`` [m], ``lateral_error`` [m]."""

    x_ref: FloatArray
    s: FloatArray
    s0: float
    lateral_error: float


class TrackReference:
    """Time-indexed reference along ``track`` for the kinematic state."""

    def __init__(self, track: TrackLike, params: KinematicParams | None = None) -> None:
        self.track = track
        self.params = params or KinematicParams()
        s = np.asarray(track.s, dtype=float)
        v = np.maximum(np.asarray(track.speed, dtype=float), 0.05)
        dt = np.diff(s) * 2.0 / (v[1:] + v[:-1])
        self._s = s
        self._T = np.concatenate([[0.0], np.cumsum(dt)])
        self.lap_time = float(self._T[-1])
        self._s_hint: float | None = 0.0

    def reset(self, s_hint: float | None = 0.0) -> None:
        """A new run near arc length ``s_hint`` [m] (None: search the whole track)."""
        self._s_hint = s_hint

    def time_at(self, s: FloatArray) -> FloatArray:
        """Time [s] to drive the speed profile from s = 0 to s [m] (laps counted)."""
        s = np.asarray(s, dtype=float)
        L = self.track.length
        if self.track.closed:
            laps = np.floor(s / L)
            return laps * self.lap_time + np.interp(s - laps * L, self._s, self._T)
        return np.interp(s, self._s, self._T)

    def s_at(self, T: FloatArray) -> FloatArray:
        """Arc length [m] reached at profile time T [s] (the inverse of ``time_at``)."""
        T = np.asarray(T, dtype=float)
        if self.track.closed:
            laps = np.floor(T / self.lap_time)
            return laps * self.track.length + np.interp(T - laps * self.lap_time, self._T,
                                                        self._s)
        return np.interp(T, self._T, self._s)

    def project(self, x: float, y: float) -> tuple[float, float]:
        """(s [m], lateral error [m]) of a point, tracking laps between calls."""
        s0, e = self.track.project(float(x), float(y), s_hint=self._s_hint)
        if not self.track.closed:
            s0 = min(max(s0, 0.0), self.track.length)
        self._s_hint = s0
        return s0, e

    def horizon(self, x: FloatArray, t_ahead: FloatArray) -> Horizon:
        """The reference at ``t_ahead`` (N,) [s] from now, for the current state x (6,).

        Columns: x1, y1 [m], psi1 [rad] (path heading, unwrapped near x's yaw), phi [rad]
        (steady articulation of the path curvature), omega = 0, vx (profile speed) [m/s].
        """
        s0, e = self.project(float(x[0]), float(x[1]))
        s = self.s_at(self.time_at(np.asarray(s0)) + np.asarray(t_ahead, dtype=float))
        px, py, h, k, v = self.track.at(s)
        h = np.asarray(h, dtype=float)
        h = h + (float(x[2]) + wrap_angle(h[0] - float(x[2])) - h[0])
        out = np.zeros((s.size, 6))
        out[:, 0] = px
        out[:, 1] = py
        out[:, 2] = h
        out[:, 3] = articulation_for_curvature(self.params, np.asarray(k))
        out[:, 5] = v
        return Horizon(out, s, s0, e)
