"""Physical plausibility and cross-sensor consistency of one recording, per segment.

Every check works on the raw signals in SI (before the EKF), inside each segment's time
window, and with robust statistics (quantiles, medians, least squares over moving samples)
so that sensor noise and the sideslip itself never trip it. What trips it are the mistakes
of a site mapping or a DBC: a wrong sign, factor, unit or axis. Each failed check names the
likely cause. Thresholds and the reasoning behind them: ``docs/decisions/0003-plausibility.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict

from adt.geodetic import to_local_en
from adt.numeric import FloatArray
from adt.pipeline.source_signals import Series, SourceSignals
from adt.vehicle import KinematicParams, yaw_rate

MAX_SPEED = 25.0  # [m/s] 90 km/h: far above any ADT (about 55 km/h loaded)
MAX_YAW_RATE = 1.5  # [rad/s]
JOINT_MARGIN = math.radians(5.0)  # [rad] beyond the joint stop
MAX_LEVER_ARM = 20.0  # [m]
MOVING = 1.0  # [m/s] the consistency checks use samples faster than this
TURNING = 0.03  # [rad/s] the yaw-rate checks use samples turning faster than this
MIN_SAMPLES = 30  # a consistency check with fewer usable samples is skipped
SPEED_RATIO = (0.9, 1.1)  # wheel speed / GNSS speed (tyre slip and radius: a few %)
RATE_SLOPE = (0.7, 1.4)  # gyro yaw rate against heading rate
KINEMATIC_SLOPE = (0.6, 1.6)  # gyro yaw rate against eq. (1c)
VELOCITY_SLOPE = (0.8, 1.25)  # GNSS velocity against the change of position
MIN_SIGN_AGREEMENT = 0.8  # share of samples where two yaw rates have the same sign
MIN_CORRELATION = 0.5
RATE_SPAN = 1.0  # [s] rates are differences over this span
ARTICULATION_SLOPE = (0.95, 1.15)  # gyro against eq. (2c) with the GNSS-measured sideslip
HEADING_OFFSET = math.radians(3.0)  # [rad] course over ground minus heading, straight driving
HEADING_OFFSET_CURVING = math.radians(6.0)  # [rad] the same when too few samples are straight
STRAIGHT = math.radians(5.0)  # [rad] |articulation| below this counts as driving straight


class Check(BaseModel):
    """One check of one segment: ``ok``, ``fail`` (with the likely cause) or ``skipped``."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str
    segment: int | None  # None: the whole file (metadata checks)
    status: Literal["ok", "fail", "skipped"]
    value: float | None = None
    reason: str = ""


def check_recording(
    src: SourceSignals,
    segments: Sequence[tuple[float, float]],
    params: KinematicParams,
    phi_max: float,
    lever_arm: tuple[float, float],
    origin: tuple[float, float, float] | None,
) -> list[Check]:
    """All checks of one recording: its metadata once, then each segment's time window
    ``segments`` [(t0, t1) in s since the epoch]. ``phi_max`` is the joint stop [rad];
    ``lever_arm`` [m] and ``origin`` (lat [deg], lon [deg], alt [m]) are what the
    ingestion used."""
    out = _metadata_checks(lever_arm, origin)
    for k, (lo, hi) in enumerate(segments):
        sig = {q: _window(s, lo, hi) for q, s in src.signals.items()}
        out += _range_checks(k, sig, phi_max)
        out += _consistency_checks(k, sig, params, lever_arm)
    return out


def failures(checks: Sequence[Check]) -> list[str]:
    """One line per failed check (empty: the recording is plausible)."""
    return [c.reason for c in checks if c.status == "fail"]


# -- metadata -----------------------------------------------------------------------------
def _metadata_checks(lever: tuple[float, float],
                     origin: tuple[float, float, float] | None) -> list[Check]:
    out = []
    if not all(math.isfinite(a) and abs(a) <= MAX_LEVER_ARM for a in lever):
        out.append(Check(name="lever_arm", segment=None, status="fail",
                         reason=f"lever arm ({lever[0]:g}, {lever[1]:g}) m is not within "
                         f"+-{MAX_LEVER_ARM:g} m: check lever_arm_x/lever_arm_y"))
    else:
        out.append(Check(name="lever_arm", segment=None, status="ok"))
    if origin is not None:
        lat, lon, alt = origin
        ok = (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)
              and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0)
        out.append(Check(name="origin", segment=None, status="ok" if ok else "fail",
                         reason="" if ok else f"ENU origin latitude {lat:g} / longitude "
                         f"{lon:g} deg is not on the earth: check the recording's origin"))
    return out


# -- ranges -------------------------------------------------------------------------------
def _range_checks(k: int, sig: dict[str, Series], phi_max: float) -> list[Check]:
    out = []
    limits = {
        "wheel_speed": (MAX_SPEED, "m/s", "check the wheel-speed factor and unit"),
        "vel_east": (MAX_SPEED, "m/s", "check the GNSS velocity's unit"),
        "vel_north": (MAX_SPEED, "m/s", "check the GNSS velocity's unit"),
        "yaw_rate": (MAX_YAW_RATE, "rad/s", "check the gyro's unit (deg/s vs rad/s)"),
        "articulation": (phi_max + JOINT_MARGIN, "rad",
                         "beyond the joint stop: check the articulation's factor and unit"),
    }
    for q, (limit, unit, cause) in limits.items():
        s = sig.get(q)
        if s is None or len(s) == 0:
            continue
        top = float(np.quantile(np.abs(s.values), 0.99))
        ok = top <= limit
        out.append(Check(name=f"{q}_range", segment=k, status="ok" if ok else "fail",
                         value=top, reason="" if ok else
                         f"segment {k}: {q} reaches {top:.3g} {unit} (99th percentile), more "
                         f"than {limit:.3g} {unit}: {cause}"))
    for q, limit in (("latitude", 90.0), ("longitude", 180.0)):
        s = sig.get(q)
        if s is None or len(s) == 0:
            continue
        top = float(np.max(np.abs(s.values)))
        ok = top <= limit
        out.append(Check(name=f"{q}_range", segment=k, status="ok" if ok else "fail",
                         value=top, reason="" if ok else
                         f"segment {k}: {q} reaches {top:.6g} deg: check its unit"))
    return out


# -- consistency --------------------------------------------------------------------------
def _consistency_checks(k: int, sig: dict[str, Series], p: KinematicParams,
                        lever: tuple[float, float] = (0.0, 0.0)) -> list[Check]:
    need = ("wheel_speed", "vel_east", "vel_north", "yaw_rate", "heading", "articulation",
            "latitude", "longitude")
    if any(q not in sig or len(sig[q]) < MIN_SAMPLES for q in need):
        return [Check(name="consistency", segment=k, status="skipped",
                      reason=f"segment {k}: too few samples for the consistency checks")]
    t = sig["vel_east"].t  # the GNSS epochs
    ve, vn = sig["vel_east"].values, _at(sig["vel_north"], t)
    gnss_speed = np.hypot(ve, vn)
    wheel = _at(sig["wheel_speed"], t)
    moving = gnss_speed > MOVING
    speed = _speed_ratio(k, wheel[moving], gnss_speed[moving])
    # eq. (1c) needs a speed: the wheel's unless it just failed, then the GNSS one
    v = sig["wheel_speed"] if speed.status != "fail" else Series(t, gnss_speed)
    velocity = _velocity_vs_position(k, sig)
    rate = _heading_rate(k, sig, moving)
    out = [speed, rate, _kinematic_rate(k, sig, v, p), velocity]
    if velocity.status == "fail" or not all(math.isfinite(a) for a in lever):
        return out  # the GNSS velocity (or where it is measured) is not to be trusted
    body = _axle_velocity(sig, lever)
    offset = _heading_offset(k, sig, body)
    out.append(offset)
    if offset.status == "ok" and rate.status != "fail":
        out.append(_articulation_scale(k, sig, body, p, offset.value or 0.0))
    return out


def _axle_velocity(sig: dict[str, Series], lever: tuple[float, float]
                   ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(t [s], vx [m/s], vy [m/s]) of the front axle in the front unit's frame at the GNSS
    epochs: the antenna's velocity turned by the heading, less the yaw rate times the lever
    arm ``lever`` (x, y [m], antenna relative to the front axle)."""
    t = sig["vel_east"].t
    ve, vn = sig["vel_east"].values, _at(sig["vel_north"], t)
    h = sig["heading"]
    psi = np.interp(t, h.t, np.unwrap(h.values))
    r = _at(sig["yaw_rate"], t)
    c, s = np.cos(psi), np.sin(psi)
    return t, c * ve + s * vn + r * lever[1], -s * ve + c * vn - r * lever[0]


def _heading_offset(k: int, sig: dict[str, Series],
                    body: tuple[FloatArray, FloatArray, FloatArray]) -> Check:
    """The heading against the GNSS course over ground, moving: their difference at the
    front axle is the front sideslip alpha (eq. 2a,b), a few degrees in curves (up to 15 on
    soft ground) but near zero when driving straight, so its circular mean over straight
    samples (|articulation| < 5 deg, where alpha stays below about 0.5 deg) is what a heading
    offset adds. Simulated drives give 0.03-0.13 deg there on firm and soft ground, hence the
    3 deg bound. With too few straight samples the mean over all moving ones is used, whose
    sideslip part reached 1.7 deg (soft ground, haul-road): there the bound is 6 deg."""
    name = "heading_vs_course"
    t, bx, by = body
    moving = np.hypot(bx, by) > MOVING
    straight = moving & (np.abs(_at(sig["articulation"], t)) < STRAIGHT)
    use, bound, where = straight, HEADING_OFFSET, "driving straight"
    if int(use.sum()) < MIN_SAMPLES:
        use, bound, where = moving, HEADING_OFFSET_CURVING, "moving"
    if int(use.sum()) < MIN_SAMPLES:
        return Check(name=name, segment=k, status="skipped")
    diff = np.arctan2(by[use], bx[use])
    mean = math.atan2(float(np.mean(np.sin(diff))), float(np.mean(np.cos(diff))))
    if abs(mean) <= bound:
        return Check(name=name, segment=k, status="ok", value=mean)
    return Check(name=name, segment=k, status="fail", value=mean,
                 reason=f"segment {k}: the GNSS course over ground differs from the heading "
                 f"by {math.degrees(mean):.1f} deg on average ({where}; more than "
                 f"{math.degrees(bound):.0f} deg): check the heading's offset and "
                 "convention, or the antenna's mounting")


def _articulation_scale(k: int, sig: dict[str, Series],
                        body: tuple[FloatArray, FloatArray, FloatArray], p: KinematicParams,
                        offset: float = 0.0) -> Check:
    """The gyro against eq. (2c) with the front sideslip the GNSS measures (course over
    ground minus heading at the front axle): psi1' = (v sin(phi + alpha) + l2 phi') /
    (l1 cos(phi) + l2). Without alpha (eq. 1c) the gyro reads 0.80-0.95x the model depending
    on the ground, too wide to see a 10 % factor; with it 1.035-1.045x on firm and soft
    ground (the rear axle's slip, which eq. 2 leaves out; 1.09x with a rear stiffness of 4
    per rad). A factor k on the articulation moves the slope to about 1.04 / k, so the band
    0.95-1.15 catches k >= 1.1 and k <= 0.9 on firm ground (docs/decisions/0003). The
    heading's offset [rad] that :func:`_heading_offset` measured (within its bound) is taken
    out of alpha first: 2 deg of it would otherwise move the slope by about 0.1."""
    name = "articulation_scale"
    t, bx, by = body
    alpha = np.arctan2(by, bx) - offset
    v = np.hypot(bx, by)
    art = sig["articulation"]
    phi = _at(art, t)
    phi_dot = _at(Series(art.t, _rate(art.t, art.values)), t)
    model = yaw_rate(p, phi, phi_dot, v, alpha)
    gyro = _at(sig["yaw_rate"], t)
    use = (v > MOVING) & (np.abs(model) > TURNING) & (np.abs(alpha) < math.radians(30.0))
    if int(use.sum()) < MIN_SAMPLES:
        return Check(name=name, segment=k, status="skipped")
    g, m = gyro[use], model[use]
    slope = float(np.dot(g, m) / np.dot(m, m))
    lo, hi = ARTICULATION_SLOPE
    if lo <= slope <= hi:
        return Check(name=name, segment=k, status="ok", value=slope)
    factor = 0.5 * (lo + hi) / slope
    return Check(name=name, segment=k, status="fail", value=slope,
                 reason=f"segment {k}: the gyro yaw rate is {slope:.3g}x eq. (2c) with the "
                 f"measured sideslip (expected {lo:g}-{hi:g}): the articulation reads about "
                 f"{factor:.2f}x what the yaw rate implies: check the articulation's factor "
                 "and unit in the DBC or site file (or the GNSS lever arm)")


def _speed_ratio(k: int, wheel: FloatArray, gnss: FloatArray) -> Check:
    name = "wheel_vs_gnss_speed"
    if wheel.size < MIN_SAMPLES:
        return Check(name=name, segment=k, status="skipped")
    ratio = float(np.median(wheel / gnss))
    lo, hi = SPEED_RATIO
    if lo <= ratio <= hi:
        return Check(name=name, segment=k, status="ok", value=ratio)
    cause = ("wheel speed runs backwards: check its sign" if ratio < 0 else
             "check the wheel-speed factor, unit or wheel radius in the DBC or site file")
    return Check(name=name, segment=k, status="fail", value=ratio,
                 reason=f"segment {k}: wheel speed is {ratio:.3g}x the GNSS speed: {cause}")


def _heading_rate(k: int, sig: dict[str, Series], moving: NDArray[np.bool_]) -> Check:
    name = "gyro_vs_heading_rate"
    h = sig["heading"]
    if len(h) < MIN_SAMPLES:
        return Check(name=name, segment=k, status="skipped")
    heading = np.unwrap(h.values)
    rate = _rate(h.t, heading)
    gyro = _at(sig["yaw_rate"], h.t)
    fast = _at(Series(sig["vel_east"].t, moving.astype(np.float64)), h.t) > 0.5
    use = fast & (np.abs(rate) > TURNING)
    return _compare_rates(k, name, gyro[use], rate[use], RATE_SLOPE,
                          "the GNSS heading's rate",
                          sign_cause="check the gyro's sign convention (or the heading's: "
                          "compass vs ENU) in the site file",
                          scale_cause="check the gyro's unit and factor, and that the "
                          "heading is a yaw angle (a quaternion component, e.g. orientation.z, "
                          "is not)",
                          shape_cause="is the heading a yaw angle? (a quaternion component, "
                          "e.g. orientation.z, is not)")


def _kinematic_rate(k: int, sig: dict[str, Series], speed: Series, p: KinematicParams
                    ) -> Check:
    """The gyro against eq. (1c): psi1' = (v sin(phi) + l2 phi') / (l1 cos(phi) + l2)."""
    name = "gyro_vs_articulation"
    art = sig["articulation"]
    phi = art.values
    phi_dot = _rate(art.t, phi)
    v = _at(speed, art.t)
    model = yaw_rate(p, phi, phi_dot, v)
    gyro = _at(sig["yaw_rate"], art.t)
    use = (np.abs(v) > MOVING) & (np.abs(model) > TURNING)
    return _compare_rates(k, name, gyro[use], model[use], KINEMATIC_SLOPE,
                          "the yaw rate that articulation, its rate and speed give (eq. 1c)",
                          sign_cause="check the articulation's sign convention (positive: "
                          "left turn) or the gyro's",
                          scale_cause="check the articulation's factor and unit",
                          shape_cause="check which signal is mapped to articulation")


def _compare_rates(k: int, name: str, gyro: FloatArray, ref: FloatArray,
                   slope_range: tuple[float, float], what: str, *, sign_cause: str,
                   scale_cause: str, shape_cause: str) -> Check:
    if gyro.size < MIN_SAMPLES:
        return Check(name=name, segment=k, status="skipped")
    agree = float(np.mean(np.sign(gyro) == np.sign(ref)))
    if agree < 1.0 - MIN_SIGN_AGREEMENT:
        return Check(name=name, segment=k, status="fail", value=agree,
                     reason=f"segment {k}: the gyro yaw rate and {what} disagree in sign "
                     f"({100 * (1 - agree):.0f} % of turning samples): {sign_cause}")
    corr = float(np.corrcoef(gyro, ref)[0, 1]) if np.std(gyro) > 0 and np.std(ref) > 0 else 0.0
    if agree < MIN_SIGN_AGREEMENT or corr < MIN_CORRELATION:
        return Check(name=name, segment=k, status="fail", value=corr,
                     reason=f"segment {k}: the gyro yaw rate does not follow {what} "
                     f"(correlation {corr:.2f}, same sign in {100 * agree:.0f} %): "
                     f"{shape_cause}")
    slope = float(np.dot(gyro, ref) / np.dot(ref, ref))
    lo, hi = slope_range
    if lo <= slope <= hi:
        return Check(name=name, segment=k, status="ok", value=slope)
    return Check(name=name, segment=k, status="fail", value=slope,
                 reason=f"segment {k}: the gyro yaw rate is {slope:.3g}x {what}: "
                 f"{scale_cause}")


def _velocity_vs_position(k: int, sig: dict[str, Series]) -> Check:
    """GNSS velocity against the change of GNSS position, per axis (east, north)."""
    name = "gnss_velocity_vs_position"
    lat, lon = sig["latitude"], sig["longitude"]
    t = lat.t
    lon_v = _at(lon, t)
    east, north = to_local_en(lat.values, lon_v, (float(lat.values[0]), float(lon_v[0]), 0.0))
    worst: tuple[float, str] | None = None
    for axis, pos in (("east", east), ("north", north)):
        d_pos = _rate(t, pos)
        vel = _at(sig[f"vel_{axis}"], t)
        use = np.abs(d_pos) > MOVING / 2
        if int(use.sum()) < MIN_SAMPLES:
            continue
        slope = float(np.dot(vel[use], d_pos[use]) / np.dot(d_pos[use], d_pos[use]))
        lo, hi = VELOCITY_SLOPE
        if not lo <= slope <= hi and (worst is None or abs(slope - 1) > abs(worst[0] - 1)):
            worst = (slope, axis)
    if worst is None:
        return Check(name=name, segment=k, status="ok")
    slope, axis = worst
    cause = ("its sign is flipped or the axes are swapped" if slope < 0.3 else
             "check its unit and factor")
    return Check(name=name, segment=k, status="fail", value=slope,
                 reason=f"segment {k}: GNSS velocity {axis} is {slope:.3g}x the change of "
                 f"position: {cause}")


# -- helpers ------------------------------------------------------------------------------
def _window(s: Series, lo: float, hi: float) -> Series:
    i, j = np.searchsorted(s.t, [lo, hi], side="left")
    return Series(s.t[i:j], s.values[i:j])


def _at(s: Series, t: FloatArray) -> FloatArray:
    return np.interp(t, s.t, s.values) if len(s) else np.full(t.shape, np.nan)


def _rate(t: FloatArray, v: FloatArray, span: float = RATE_SPAN) -> FloatArray:
    """dv/dt [per s] as the change over ``span`` seconds centred on each time (noise of
    10 Hz GNSS headings would swamp a one-step difference)."""
    if t.size < 2 or not t[-1] > t[0]:
        return np.zeros_like(v)
    half = 0.5 * span
    return (np.interp(t + half, t, v) - np.interp(t - half, t, v)) / span


# -- the same drive twice -------------------------------------------------------------------
SAME_DRIVE_OVERLAP = 0.8  # share of the shorter file's time span the other covers
SAME_DRIVE_SPEED = 0.02  # [m/s] median |vx difference| at common times
SAME_DRIVE_ARTICULATION = math.radians(0.1)  # [rad] median |phi difference| at common times


def same_drive(a: dict[str, FloatArray], b: dict[str, FloatArray]) -> str | None:
    """Why two files' dataset columns (``t`` [s], ``vx`` [m/s], ``phi`` [rad]) are one drive
    recorded twice (e.g. its MCAP and its own CAN log), or None. They are when the time spans
    overlap by at least 80 % of the shorter one and, at common times, speed agrees within
    0.02 m/s and articulation within 0.1 deg (medians). One 60 s drive as MCAP and as its CAN
    log agrees within 0.000 m/s and 0.001 deg; two drives of the same track at the same time
    with other seeds (the driver's wander) differ by 0.23 m/s and 0.63 deg: 10x margins."""
    ta, tb = a["t"], b["t"]
    if ta.size < MIN_SAMPLES or tb.size < MIN_SAMPLES:
        return None
    lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
    shorter = min(ta[-1] - ta[0], tb[-1] - tb[0])
    if not hi > lo or not shorter > 0 or (hi - lo) < SAME_DRIVE_OVERLAP * shorter:
        return None
    common = ta[(ta >= lo) & (ta <= hi)]
    if common.size < MIN_SAMPLES:
        return None
    d_v = float(np.median(np.abs(np.interp(common, ta, a["vx"])
                                 - np.interp(common, tb, b["vx"]))))
    d_phi = float(np.median(np.abs(np.interp(common, ta, a["phi"])
                                   - np.interp(common, tb, b["phi"]))))
    if not (d_v <= SAME_DRIVE_SPEED and d_phi <= SAME_DRIVE_ARTICULATION):
        return None
    return (f"overlap {100 * (hi - lo) / shorter:.0f} % in time and agree in speed within "
            f"{d_v:.3f} m/s and in articulation within {math.degrees(d_phi):.3f} deg "
            "(medians)")


def duplicate_drives(columns: Sequence[dict[str, FloatArray] | None]) -> dict[int, tuple[int, str]]:
    """Which files (by index; None: a rejected one) repeat another file's drive
    (:func:`same_drive`): index -> (the index kept, why). The file with more rows is kept
    (the first in input order when equal): a part of a drive gives way to the whole."""
    spans = [(c["t"][0], c["t"][-1]) if c is not None and c["t"].size else None
             for c in columns]
    order = sorted((i for i, c in enumerate(columns) if c is not None and spans[i]),
                   key=lambda i: -int(columns[i]["t"].size))  # type: ignore[index]
    kept: list[int] = []
    out: dict[int, tuple[int, str]] = {}
    for i in order:
        ci, si = columns[i], spans[i]
        assert ci is not None and si is not None
        for j in kept:
            cj, sj = columns[j], spans[j]
            assert cj is not None and sj is not None
            if sj[1] < si[0] or si[1] < sj[0]:
                continue
            why = same_drive(cj, ci)
            if why is not None:
                out[i] = (j, why)
                break
        else:
            kept.append(i)
    return out
