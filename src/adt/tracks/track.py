"""Tracks: the reference paths the truck drives and the MPC tracks.

- ``haul-road``: the training route, a closed loop of curves of several radii in both
  directions with straights, reference speed 4-5 m/s (slower in tight curves).
- ``test``: a random road from a seed, with curves tight enough that the articulation
  reference exceeds 50 deg; it keeps generating road, so any length exists.
- a CSV file with header ``x,y`` and optional ``v`` [m, m, m/s], or ``lat,lon[,v]``;
- a GPX track or route, a GeoJSON ``LineString`` (:mod:`adt.tracks.routes`);
  :func:`adt.tracks.files.load_track` resolves a name or a file.

Paths are built from a curvature profile with clothoid transitions and resampled every
``SPACING`` metres along the arc length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from adt.errors import TrackError
from adt.numeric import FloatArray

SPACING = 0.25  # m between path samples
_TRANSITION = 6.0  # m: shortest clothoid between constant-curvature pieces
_TRANSITION_MAX = 16.0  # m: longest clothoid
_TRANSITION_PER_CURVATURE = 110.0  # m of clothoid per 1/m of curvature change
_ACCEL = 0.3  # m/s^2 allowed by the speed profile


@dataclass(frozen=True)
class Track:
    """A reference path sampled along its arc length.

    Arrays (n,): ``s`` [m], ``x``, ``y`` [m], ``heading`` [rad, unwrapped], ``curvature``
    [1/m], ``speed`` [m/s]. ``closed`` loops wrap around at ``length``.
    """

    name: str
    s: FloatArray
    x: FloatArray
    y: FloatArray
    heading: FloatArray
    curvature: FloatArray
    speed: FloatArray
    closed: bool

    @property
    def length(self) -> float:
        """Arc length [m] (for a closed loop, one lap)."""
        return float(self.s[-1])

    def _wrap(self, s: float | FloatArray) -> FloatArray:
        s = np.asarray(s, dtype=float)
        return np.mod(s, self.length) if self.closed else np.clip(s, 0.0, self.length)

    def at(
        self, s: float | FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """(x, y, heading, curvature, speed) at arc length(s) ``s`` [m], interpolated."""
        s_raw = np.asarray(s, dtype=float)
        sw = self._wrap(s_raw)
        laps = np.floor_divide(s_raw, self.length) if self.closed else np.zeros_like(s_raw)
        turn = self.heading[-1] - self.heading[0]
        h = np.interp(sw, self.s, self.heading) + laps * turn
        return (
            np.interp(sw, self.s, self.x),
            np.interp(sw, self.s, self.y),
            h,
            np.interp(sw, self.s, self.curvature),
            np.interp(sw, self.s, self.speed),
        )

    def project(
        self, x: float, y: float, s_hint: float | None = None, window: float = 30.0
    ) -> tuple[float, float]:
        """Arc length [m] of the nearest path point and the signed lateral error [m]
        (positive when the point is left of the path). With ``s_hint`` only a window of
        ``window`` m around it is searched (and ``s`` keeps counting laps)."""
        if s_hint is None:
            idx = np.arange(self.s.size)
        else:
            n_lo = math.floor((s_hint - window) / SPACING)
            idx_raw = np.arange(n_lo, n_lo + int(2 * window / SPACING) + 1)
            if self.closed:
                idx = np.mod(idx_raw, self.s.size - 1)
            else:
                idx = np.clip(idx_raw, 0, self.s.size - 1)
        dx = self.x[idx] - x
        dy = self.y[idx] - y
        k = int(np.argmin(dx * dx + dy * dy))
        i = int(idx[k])
        # refine on the segments on both sides of the nearest sample
        best = (math.inf, 0.0, 0.0)
        for j0 in (i - 1, i):
            j0c, j1c = self._seg(j0)
            if j0c is None or j1c is None:
                continue
            ax, ay = self.x[j0c], self.y[j0c]
            bx, by = self.x[j1c], self.y[j1c]
            ex, ey = bx - ax, by - ay
            ll = ex * ex + ey * ey
            tt = min(max(((x - ax) * ex + (y - ay) * ey) / ll, 0.0), 1.0) if ll > 0 else 0.0
            px, py = ax + tt * ex, ay + tt * ey
            d2 = (x - px) ** 2 + (y - py) ** 2
            if d2 < best[0]:
                lat = (ex * (y - ay) - ey * (x - ax)) / math.sqrt(ll) if ll > 0 else 0.0
                best = (d2, float(self.s[j0c] + tt * SPACING), lat)
        s_found = best[1]
        if s_hint is not None and self.closed:
            # keep counting laps: choose the lap whose s is nearest the hint
            lap = round((s_hint - s_found) / self.length)
            s_found += lap * self.length
        return s_found, best[2]

    def _seg(self, j0: int) -> tuple[int | None, int | None]:
        n = self.s.size
        if self.closed:
            m = n - 1  # last sample repeats the first
            return j0 % m, (j0 % m) + 1
        if j0 < 0 or j0 + 1 >= n:
            return None, None
        return j0, j0 + 1


def _speed_profile(curvature: FloatArray, v_max: float, v_min: float, closed: bool) -> FloatArray:
    """v_max on gentle curves, down to v_min in tight ones, with acceleration limits."""
    k = np.abs(curvature)
    # 5 m/s at radius >= 30 m, 4 m/s at radius <= 10 m
    frac = np.clip((k - 1 / 30) / (1 / 10 - 1 / 30), 0.0, 1.0)
    v = v_max - frac * (v_max - v_min)
    reps = 3 if closed else 1
    vv = np.tile(v, reps)
    ds = SPACING
    for _ in range(2):
        for i in range(1, vv.size):
            vv[i] = min(vv[i], math.sqrt(vv[i - 1] ** 2 + 2 * _ACCEL * ds))
        for i in range(vv.size - 2, -1, -1):
            vv[i] = min(vv[i], math.sqrt(vv[i + 1] ** 2 + 2 * _ACCEL * ds))
    return vv[v.size : 2 * v.size] if closed else vv


def _transition_lengths(pieces: list[tuple[float, float]]) -> list[float]:
    """Clothoid length [m] after each piece (the last wraps to the first).

    Long enough that the articulation the curvature change asks for can be reached at the
    steering's rate limit (about ``_TRANSITION_PER_CURVATURE`` m per 1/m of curvature
    change), at least ``_TRANSITION`` m, and short enough to leave each piece 2 m of its
    own curvature.
    """
    n = len(pieces)
    ramps = []
    for i in range(n):
        dk = abs(pieces[(i + 1) % n][1] - pieces[i][1])
        ramps.append(0.0 if dk == 0 else min(max(dk * _TRANSITION_PER_CURVATURE, _TRANSITION),
                                             _TRANSITION_MAX))
    for i in range(n):
        room = max(pieces[i][0] - 2.0, 0.0)
        used = 0.5 * (ramps[i - 1] + ramps[i])
        if used > room:
            f = room / used
            ramps[i - 1] *= f
            ramps[i] *= f
    return ramps


def _curvature_profile(pieces: list[tuple[float, float]]) -> tuple[FloatArray, FloatArray]:
    """Piecewise-linear curvature knots from (length [m], curvature [1/m]) pieces, with a
    clothoid between pieces of different curvature (:func:`_transition_lengths`)."""
    ramps = _transition_lengths(pieces)
    knots_s = [0.0]
    knots_k = [pieces[0][1]]
    s = 0.0
    prev_ramp = 0.0  # tracks start on a straight, so nothing ramps into the first piece
    for i, (length, k) in enumerate(pieces):
        k_next = pieces[i + 1][1] if i + 1 < len(pieces) else pieces[0][1]
        ramp = ramps[i]
        s += length - ramp / 2 - prev_ramp / 2
        prev_ramp = ramp
        knots_s.append(s)
        knots_k.append(k)
        s += ramp
        knots_s.append(s)
        knots_k.append(k_next)
    return np.array(knots_s), np.array(knots_k)


def _integrate(
    knots_s: FloatArray, knots_k: FloatArray, x0: float = 0.0, y0: float = 0.0, h0: float = 0.0
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    s = np.arange(0.0, knots_s[-1] + 1e-9, SPACING)
    k = np.interp(s, knots_s, knots_k)
    # heading by the trapezoidal rule, position by the midpoint heading per sample
    h = h0 + np.concatenate([[0.0], np.cumsum(0.5 * (k[1:] + k[:-1]) * SPACING)])
    hm = 0.5 * (h[1:] + h[:-1])
    x = x0 + np.concatenate([[0.0], np.cumsum(np.cos(hm) * SPACING)])
    y = y0 + np.concatenate([[0.0], np.cumsum(np.sin(hm) * SPACING)])
    return s, x, y, h, k


# The haul road: (straight before [m], radius [m], turn [deg], left positive). Net +360 deg.
_HAUL_ROAD = [
    (50.0, 35.0, 90.0),
    (25.0, 12.0, 75.0),
    (15.0, 30.0, -30.0),
    (20.0, 7.5, 150.0),
    (30.0, 25.0, 60.0),
    (20.0, 9.0, -90.0),
    (10.0, 20.0, 105.0),
]
_CLOSING_STRAIGHTS = (2, 4)  # pieces whose straights absorb the closure error


def _arcs_to_pieces(
    arcs: list[tuple[float, float, float]], extra: dict[int, float]
) -> list[tuple[float, float]]:
    pieces: list[tuple[float, float]] = []
    for i, (straight, radius, turn) in enumerate(arcs):
        length = straight + extra.get(i, 0.0)
        if length > 0:
            pieces.append((length, 0.0))
        pieces.append((abs(math.radians(turn)) * radius, math.copysign(1.0 / radius, turn)))
    return pieces


def haul_road() -> Track:
    """The closed training route (about 700 m, 2.5 min a lap at 4-5 m/s)."""
    final = 40.0  # closing straight after the last curve

    def end_point(extra: dict[int, float]) -> FloatArray:
        pieces = [*_arcs_to_pieces(_HAUL_ROAD, extra), (final, 0.0)]
        ks, kk = _curvature_profile(pieces)
        _, x, y, _, _ = _integrate(ks, kk)
        return np.array([x[-1], y[-1]])

    base = end_point({})
    # closure error is linear in the two straights' lengths: solve for their extensions
    cols = []
    for i in _CLOSING_STRAIGHTS:
        cols.append(end_point({i: 1.0}) - base)
    ext = np.linalg.solve(np.stack(cols, axis=1), -base)
    extra = {i: float(e) for i, e in zip(_CLOSING_STRAIGHTS, ext, strict=True)}
    pieces = [*_arcs_to_pieces(_HAUL_ROAD, extra), (final, 0.0)]
    ks, kk = _curvature_profile(pieces)
    s, x, y, h, k = _integrate(ks, kk)
    x[-1], y[-1] = x[0], y[0]
    v = _speed_profile(k, 5.0, 4.0, closed=True)
    return Track("haul-road", s, x, y, h, k, v, closed=True)


def test_track(seed: int = 0, length: float = 1500.0) -> Track:
    """A random open road (seeded): straights and curves of 5-35 m radius in both
    directions, 4-5 m/s. A longer ``length`` extends the same road (stable prefix)."""
    if seed < 0:
        raise TrackError(f"the test track's seed must be >= 0, got {seed}")
    if not 0 < length <= MAX_TEST_LENGTH:
        raise TrackError(f"the test track's length must be in (0, {MAX_TEST_LENGTH:g}] m, "
                         f"got {length:g}")
    rng = np.random.default_rng(seed)
    pieces: list[tuple[float, float]] = [(30.0, 0.0)]
    total = 30.0
    sign = 1.0
    while total < length + 50.0:
        straight = float(rng.uniform(8.0, 35.0))
        tight = rng.random() < 0.2
        radius = float(rng.uniform(5.0, 6.5) if tight else rng.uniform(9.0, 35.0))
        turn = math.radians(float(rng.uniform(45.0, 120.0)))
        # tight curves turn further, so their clothoids fit (the road's switchbacks)
        ramp = min(max(_TRANSITION_PER_CURVATURE / radius, _TRANSITION), _TRANSITION_MAX)
        turn = max(turn, (ramp + 2.0) / radius)
        sign = -sign if rng.random() < 0.7 else sign
        pieces.append((straight, 0.0))
        pieces.append((turn * radius, sign / radius))
        total += straight + turn * radius
    pieces.append((60.0, 0.0))
    ks, kk = _curvature_profile(pieces)
    s, x, y, h, k = _integrate(ks, kk)
    keep = s <= length
    v = _speed_profile(k, 5.0, 4.0, closed=False)
    return Track(
        "test", s[keep], x[keep], y[keep], h[keep], k[keep], v[keep], closed=False
    )


MAX_COORDINATE = 1e7
"""Largest |x|, |y| of a CSV track point [m] (beyond it the path is surely not metres)."""
MAX_TEST_LENGTH = 2e5
"""The longest random test road [m] (10 h of driving at 5 m/s)."""
MAX_SPEED = 20.0
"""The fastest reference speed a route may ask for [m/s] (72 km/h; a loaded ADT tops out
near 55 km/h)."""
MAX_TRACK_LENGTH = 1e6
"""Longest CSV track [m] (4 M samples at ``SPACING``)."""
MIN_TRACK_LENGTH = 1.0
"""Shortest CSV track [m]."""


CLOSE_TOLERANCE = 1.0
"""A track whose last point is this close to its first [m] (heading on within 90 deg) is a
closed loop unless told otherwise."""
CUSP_ANGLE = math.radians(150.0)
"""A turn sharper than this between two consecutive segments is a reversal in place: the
path is ambiguous there (which way does the truck go on?), and refused."""


def track_from_points(name: str, x_in: FloatArray, y_in: FloatArray, v_in: FloatArray,
                      closed: bool | None = None, where: str = "<track>",
                      first_line: int | None = None) -> Track:
    """A track through points ``x_in``, ``y_in`` [m] with speeds ``v_in`` [m/s], resampled
    every ``SPACING`` m. The path may use the same road twice (out and back, figure eights):
    progress along it resolves which pass is meant. Refused with one line (``where`` names
    the file, ``first_line`` the first point's line or None for point numbers): repeated
    points, reversals in place (:data:`CUSP_ANGLE`), a length out of range."""

    def at(i: int) -> str:
        return f"line {i + first_line}" if first_line is not None else f"point {i + 1}"

    pts = np.column_stack([x_in, y_in, v_in]).astype(np.float64)
    if len(pts) < 3:
        raise TrackError(f"{where}: a track needs at least 3 points, got {len(pts)}")
    if not np.isfinite(pts).all():
        raise TrackError(f"{where}: NaN or infinite coordinate")
    if np.abs(pts[:, :2]).max() > MAX_COORDINATE:
        raise TrackError(f"{where}: coordinate beyond {MAX_COORDINATE:g} m")
    bad_v = np.flatnonzero(~((pts[:, 2] > 0) & (pts[:, 2] <= MAX_SPEED)))
    if bad_v.size:
        i = int(bad_v[0])
        raise TrackError(f"{where} ({at(i)}): speed must be in (0, {MAX_SPEED:g}] m/s, got "
                         f"{pts[i, 2]:g}")
    seg_v = np.diff(pts[:, :2], axis=0)
    seg = np.hypot(seg_v[:, 0], seg_v[:, 1])
    if np.any(seg < 1e-6):
        i = int(np.argmax(seg < 1e-6))
        raise TrackError(f"{where} ({at(i + 1)}): repeats the point before it")
    ends = float(np.hypot(*(pts[-1, :2] - pts[0, :2])))
    if closed is None:
        d_end, d_start = seg_v[-1], seg_v[0]
        on = float(np.dot(d_end, d_start)) > 0  # heading on within 90 deg
        closed = ends <= CLOSE_TOLERANCE and on and len(pts) > 3
    if closed and ends > 1e-6:
        if ends > 100.0 * CLOSE_TOLERANCE:
            raise TrackError(f"{where}: closed = true but the ends are {ends:.1f} m apart")
        pts = np.vstack([pts, pts[:1]])  # close the loop on the first point
        seg_v = np.diff(pts[:, :2], axis=0)
        seg = np.hypot(seg_v[:, 0], seg_v[:, 1])
    nxt = np.vstack([seg_v[1:], seg_v[:1]]) if closed else seg_v[1:]  # a loop's join too
    prv = seg_v if closed else seg_v[:-1]
    turn = np.arctan2(nxt[:, 0] * prv[:, 1] - nxt[:, 1] * prv[:, 0],
                      np.sum(nxt * prv, axis=1))
    cusp = np.abs(turn) > CUSP_ANGLE
    if cusp.any():
        i = (int(np.argmax(cusp)) + 1) % (len(pts) - 1 if closed else len(pts))
        raise TrackError(f"{where} ({at(i)}): the path turns back on itself there (a "
                         f"{math.degrees(float(np.abs(turn[cusp]).max())):.0f}-deg reversal; "
                         "add the "
                         "turning loop the truck drives)")
    s_raw = np.concatenate([[0.0], np.cumsum(seg)])
    if not MIN_TRACK_LENGTH <= s_raw[-1] <= MAX_TRACK_LENGTH:
        raise TrackError(f"{where}: the track is {s_raw[-1]:.6g} m long; a track is "
                         f"{MIN_TRACK_LENGTH:g} to {MAX_TRACK_LENGTH:g} m")
    s = np.arange(0.0, s_raw[-1], SPACING)
    s = np.append(s, s_raw[-1]) if s_raw[-1] - s[-1] > 1e-9 else s
    x = np.interp(s, s_raw, pts[:, 0])
    y = np.interp(s, s_raw, pts[:, 1])
    v = np.interp(s, s_raw, pts[:, 2])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    # resample uniformly so that SPACING holds for the projection window
    su = np.arange(0.0, s[-1] + 1e-9, SPACING)
    x, y, v = np.interp(su, s, x), np.interp(su, s, y), np.interp(su, s, v)
    if closed:
        x[-1], y[-1] = x[0], y[0]
    dx, dy = np.gradient(x), np.gradient(y)
    h = np.unwrap(np.arctan2(dy, dx))
    k = np.gradient(h) / SPACING
    return Track(name, su, x, y, h, k, v, closed=bool(closed))
