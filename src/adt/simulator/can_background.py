"""Seeded background J1939 traffic (engine, transmission, brakes, body) for a busy bus.

Each entry sends one DBC message from one source address at a nominal period; the periods
are scaled together so that the background fills the requested load. Payloads come from a
small pool of smoothly varying, physically sensible values, each encoded once by cantools.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cantools.database.can import Database
from numpy.typing import NDArray

from adt.pipeline import with_source_address

POOL = 64
"""Distinct payloads per background message (cycled in order)."""


@dataclass(frozen=True)
class BackgroundSource:
    """One periodic background sender.

    message: DBC message name (None: a raw frame the DBC lacks); can_id: 29-bit ID sent;
    period_s: nominal period [s]; values: signal -> (centre, amplitude) in DBC units.
    """

    message: str | None
    can_id: int
    period_s: float
    values: tuple[tuple[str, float, float], ...] = ()


def _src(
    message: str, base_id: int, sa: int, period: float, *values: tuple[str, float, float]
) -> BackgroundSource:
    return BackgroundSource(message, with_source_address(base_id, sa), period, tuple(values))


BACKGROUND: tuple[BackgroundSource, ...] = (
    _src(
        "EEC1",
        0x0CF00400,
        0x00,
        0.02,
        ("EngineSpeed", 1500.0, 300.0),
        ("ActualEnginePercentTorque", 40.0, 30.0),
        ("DriversDemandEnginePercentTorque", 40.0, 30.0),
        ("EngineDemandPercentTorque", 40.0, 30.0),
        ("SourceAddressOfControllingDevice", 0.0, 0.0),
    ),
    _src(
        "EEC2",
        0x0CF00300,
        0x00,
        0.05,
        ("AccelPedalPosition1", 45.0, 30.0),
        ("EnginePercentLoadAtCurrentSpeed", 50.0, 30.0),
    ),
    _src(
        "ETC1",
        0x0CF00203,
        0x03,
        0.01,
        ("TransOutputShaftSpeed", 900.0, 400.0),
        ("TransInputShaftSpeed", 1450.0, 300.0),
        ("PercentClutchSlip", 2.0, 2.0),
    ),
    _src(
        "ETC2",
        0x18F00503,
        0x03,
        0.1,
        ("TransSelectedGear", 3.0, 1.0),
        ("TransActualGearRatio", 2.5, 1.0),
        ("TransCurrentGear", 3.0, 1.0),
    ),
    _src(
        "TSC1",
        0x0C000003,
        0x03,
        0.05,
        ("EngineRequestedSpeed", 1500.0, 300.0),
        ("EngineRequestedTorque", 40.0, 20.0),
    ),
    # the same PGN to the retarder (destination 0x0F), from the transmission
    BackgroundSource("TSC1", 0x0C000F03, 0.05, (("EngineRequestedTorque", 0.0, 10.0),)),
    _src("EBC1", 0x18F0010B, 0x0B, 0.1, ("BrakePedalPosition", 10.0, 10.0)),
    _src("EBC1", 0x18F0010B, 0xC8, 0.1, ("BrakePedalPosition", 10.0, 10.0)),
    _src(
        "ET1",
        0x18FEEE00,
        0x00,
        1.0,
        ("EngineCoolantTemp", 88.0, 4.0),
        ("EngineOilTemp", 95.0, 5.0),
        ("EngineFuelTemp", 45.0, 3.0),
        ("TurboOilTemp", 100.0, 5.0),
    ),
    _src("ET1", 0x18FEEE00, 0x01, 1.0, ("EngineCoolantTemp", 85.0, 4.0)),
    _src(
        "EFL_P1",
        0x18FEEF00,
        0x00,
        0.5,
        ("EngineOilPressure", 400.0, 80.0),
        ("EngineCoolantLevel", 95.0, 2.0),
        ("EngineOilLevel", 90.0, 2.0),
    ),
    _src(
        "LFE1",
        0x18FEF200,
        0x00,
        0.1,
        ("EngineFuelRate", 45.0, 20.0),
        ("EngineThrottleValve1Position", 50.0, 30.0),
    ),
    _src(
        "AMB",
        0x18FEF500,
        0x00,
        1.0,
        ("BarometricPressure", 98.0, 1.0),
        ("AmbientAirTemp", 18.0, 3.0),
        ("CabInteriorTemp", 21.0, 1.0),
        ("RoadSurfaceTemp", 25.0, 5.0),
    ),
    _src("AMB", 0x18FEF500, 0x21, 1.0, ("AmbientAirTemp", 18.5, 3.0)),
    _src(
        "VEP1",
        0x18FEF700,
        0x00,
        1.0,
        ("BatteryPotential", 27.6, 0.4),
        ("ChargingSystemPotential", 28.0, 0.3),
        ("AlternatorCurrent", 40.0, 10.0),
    ),
    _src("VEP1", 0x18FEF700, 0x21, 1.0, ("BatteryPotential", 27.4, 0.4)),
    _src("HOURS", 0x18FEE500, 0x00, 1.0, ("EngineTotalHoursOfOperation", 12345.0, 0.0)),
    # frames the shipped DBC lacks: DM1 (active diagnostic codes) and a proprietary group
    BackgroundSource(None, 0x18FECA00, 1.0),
    BackgroundSource(None, 0x18FF5021, 0.1),
)


def nominal_rate(sources: tuple[BackgroundSource, ...] = BACKGROUND) -> float:
    """Frames per second of ``sources`` at their nominal periods."""
    return float(sum(1.0 / s.period_s for s in sources))


def _pool(db: Database, source: BackgroundSource, rng: np.random.Generator) -> list[bytes]:
    if source.message is None:
        return [bytes(rng.integers(0, 256, 8, dtype=np.uint8)) for _ in range(POOL)]
    msg = db.get_message_by_name(source.message)
    wanted = {name: (c, a) for name, c, a in source.values}
    phase = np.linspace(0.0, 2.0 * np.pi, POOL, endpoint=False)
    out = []
    for k in range(POOL):
        values: dict[str, float] = {}
        for sig in msg.signals:
            centre, amp = wanted.get(sig.name, (0.0, 0.0))
            value = centre + amp * np.sin(phase[k] + rng.uniform(-0.3, 0.3))
            lo = sig.minimum if sig.minimum is not None else value
            hi = sig.maximum if sig.maximum is not None else value
            values[sig.name] = float(np.clip(value, lo, hi))
        out.append(bytes(msg.encode(values, scaling=True, padding=True, strict=True)))
    return out


def background_frames(
    db: Database, duration_s: float, rate_hz: float, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.uint32], list[bytes]]:
    """Background frames filling ``rate_hz`` frames/s over [0, duration_s).

    Returns send times (n,) [s from start], 29-bit IDs (n,) and payloads (n) in send order
    per source (not merged; the writer sorts).
    """
    if rate_hz <= 0 or duration_s <= 0:
        return np.zeros(0), np.zeros(0, np.uint32), []
    scale = rate_hz / nominal_rate()
    times: list[NDArray[np.float64]] = []
    ids: list[NDArray[np.uint32]] = []
    payloads: list[bytes] = []
    for source in BACKGROUND:
        period = source.period_s / scale
        pool = _pool(db, source, rng)
        start = rng.uniform(0.0, period)
        count = max(int(np.floor((duration_s - start) / period)) + 1, 0)
        jitter = rng.normal(0.0, 0.02 * period, count).clip(-0.2 * period, 0.2 * period)
        t = start + period * np.arange(count) + jitter
        t = t[(t >= 0.0) & (t < duration_s)]
        times.append(t)
        ids.append(np.full(t.shape[0], source.can_id, dtype=np.uint32))
        payloads.extend(pool[k % POOL] for k in range(t.shape[0]))
    return np.concatenate(times), np.concatenate(ids), payloads
