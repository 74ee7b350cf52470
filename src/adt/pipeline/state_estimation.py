"""From per-quantity series to the dataset's rows: segments, EKF, RTS smoother, resampling.

This is the signal and state logic; it never sees a file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from adt.estimation import PSI, SENSORS, STATE_NAMES, Measurements, rts_smooth, run_ekf
from adt.geodetic import to_local_en
from adt.numeric import FloatArray, wrap_angle
from adt.pipeline.segments import find_segments
from adt.pipeline.site import Origin, SiteConfig
from adt.pipeline.source_signals import Series, SourceSignals
from adt.vehicle import KinematicParams

#: Estimate columns in dataset order; each has a ``<name>_std`` partner.
ESTIMATES = STATE_NAMES
TRUTH_COLUMNS = {"truth_alpha": "alpha", "truth_vy": "vy", "truth_phi": "phi",
                 "truth_omega": "omega", "truth_vx": "vx"}


@dataclass
class EstimateReport:
    """What cleaning did to one file."""

    gaps: int = 0
    standstills: int = 0
    segments: int = 0
    segments_dropped_short: int = 0
    rows: int = 0
    rows_dropped: int = 0
    ekf_steps: int = 0
    updates: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SENSORS, 0))
    outliers: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SENSORS, 0))
    origin: tuple[float, float, float] | None = None
    lever_arm: tuple[float, float] = (0.0, 0.0)


def resolve_frame(
    src: SourceSignals, site: SiteConfig
) -> tuple[tuple[float, float, float], tuple[float, float]]:
    """(ENU origin (lat, lon, alt), lever arm (x, y) [m]) for ``src`` under ``site``."""
    g = site.gnss
    lever = (g.lever_arm_x, g.lever_arm_y)
    if g.use_recording_metadata and src.lever_arm is not None:
        lever = src.lever_arm
    first = (float(src.signals["latitude"].values[0]),
             float(src.signals["longitude"].values[0]), 0.0)
    if g.use_recording_metadata and src.origin is not None and g.origin != "first-fix":
        return src.origin, lever
    if isinstance(g.origin, Origin):
        return (g.origin.latitude, g.origin.longitude, g.origin.altitude), lever
    return first, lever


def _pair(a: Series, b: Series) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Samples of two quantities sent together (lat/lon, v_east/v_north), matched in time."""
    if a.t.shape == b.t.shape and np.array_equal(a.t, b.t):
        return a.t, a.values, b.values
    t, ia, ib = np.intersect1d(a.t, b.t, assume_unique=False, return_indices=True)
    return t, a.values[ia], b.values[ib]


def _window(t: FloatArray, lo: float, hi: float) -> slice:
    return slice(int(np.searchsorted(t, lo, "left")), int(np.searchsorted(t, hi, "right")))


def estimate(
    src: SourceSignals, site: SiteConfig, params: KinematicParams
) -> tuple[dict[str, FloatArray], EstimateReport]:
    """Segment, filter, smooth and resample one source.

    Returns the dataset columns of this source (``segment`` numbered from 0) and a report.
    """
    rep = EstimateReport()
    cl = site.cleaning
    sig = src.signals
    required = {q: s for q, s in sig.items() if site.signals[q].required}
    seg = find_segments(required, sig["wheel_speed"], cl.gap_s, cl.standstill_speed,
                        cl.standstill_min_s, cl.min_segment_s)
    rep.gaps, rep.standstills = seg.gaps, seg.standstills
    rep.segments_dropped_short = seg.dropped_short
    origin, lever = resolve_frame(src, site)
    rep.origin, rep.lever_arm = origin, lever
    t_fix, lat, lon = _pair(sig["latitude"], sig["longitude"])
    east, north = to_local_en(lat, lon, origin)
    t_vel, ve, vn = _pair(sig["vel_east"], sig["vel_north"])
    pos = Series(t_fix, np.column_stack([east, north]))
    vel = Series(t_vel, np.column_stack([ve, vn]))
    parts: list[dict[str, FloatArray]] = []
    for lo, hi in seg.segments:
        cols, dropped = _segment(src, site, params, lo, hi, pos, vel, lever, rep)
        rep.rows_dropped += dropped
        if cols is not None and cols["t"].size:
            cols["segment"] = np.full(cols["t"].size, len(parts), dtype=np.int64)
            parts.append(cols)
    rep.segments = len(parts)
    if not parts:
        return {}, rep
    out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    rep.rows = int(out["t"].size)
    return out, rep


def _segment(
    src: SourceSignals, site: SiteConfig, params: KinematicParams, lo: float, hi: float,
    pos: Series, vel: Series, lever: tuple[float, float], rep: EstimateReport,
) -> tuple[dict[str, FloatArray] | None, int]:
    sig = src.signals

    def cut(s: Series) -> tuple[FloatArray, FloatArray]:
        w = _window(s.t, lo, hi)
        return s.t[w] - lo, s.values[w]

    m = Measurements(
        t0=lo, yaw_rate=cut(sig["yaw_rate"]), articulation=cut(sig["articulation"]),
        wheel_speed=cut(sig["wheel_speed"]), heading=cut(sig["heading"]),
        gnss_position=cut(pos), gnss_velocity=cut(vel), lever_arm=lever,
    )
    if any(getattr(m, name)[0].size == 0 for name in SENSORS):
        return None, 0
    trace = run_ekf(params, m, site.ekf)
    rep.ekf_steps += int(trace.t.size)
    for name, count in trace.updates.items():
        rep.updates[name] += count
    for name, count in trace.outliers.items():
        rep.outliers[name] += count
    xs, sd = rts_smooth(params, trace)
    cl = site.cleaning
    hz = cl.resample_hz
    grid_all = np.arange(math.ceil(lo * hz), math.floor(hi * hz) + 1) / hz
    keep = (grid_all >= lo + cl.settle_s) & (grid_all <= hi - cl.settle_s)
    grid = grid_all[keep]
    t_steps = trace.t + lo
    cols: dict[str, FloatArray] = {"t": grid}
    for j, name in enumerate(ESTIMATES):
        v = np.interp(grid, t_steps, xs[:, j])
        if j == PSI:
            v = wrap_angle(v)
        cols[name] = v
    for j, name in enumerate(ESTIMATES):
        cols[f"{name}_std"] = np.interp(grid, t_steps, sd[:, j])
    finite = np.all([np.isfinite(v) for v in cols.values()], axis=0)
    truth = src.truth
    if truth is not None and all(v in truth for v in TRUTH_COLUMNS.values()):
        tt = truth["t"]
        for col, name in TRUTH_COLUMNS.items():
            cols[col] = (np.interp(grid, tt, truth[name], left=np.nan, right=np.nan)
                         if tt.size else np.full(grid.size, np.nan))
    dropped = int(grid_all.size - grid.size) + int((~finite).sum())
    if not finite.all():
        cols = {k: v[finite] for k, v in cols.items()}
    return cols, dropped
