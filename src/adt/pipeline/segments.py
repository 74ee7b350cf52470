"""Split a recording into segments: cut at gaps in required signals and at standstill."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from adt.numeric import FloatArray
from adt.pipeline.source_signals import Series


@dataclass(frozen=True)
class Segmentation:
    """Segments as (start, end) [s, epoch] and the reasons counted."""

    segments: list[tuple[float, float]]
    gaps: int
    standstills: int
    dropped_short: int


def _gap_intervals(t: FloatArray, gap_s: float) -> list[tuple[float, float]]:
    d = np.diff(t)
    k = np.flatnonzero(d > gap_s)
    return [(float(t[i]), float(t[i + 1])) for i in k]


def _standstill_intervals(
    speed: Series, threshold: float, min_s: float
) -> list[tuple[float, float]]:
    slow = np.abs(speed.values) < threshold
    if not slow.any():
        return []
    edges = np.diff(np.concatenate([[0], slow.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1
    out = []
    for a, b in zip(starts, ends, strict=True):
        ta, tb = float(speed.t[a]), float(speed.t[b])
        if tb - ta >= min_s:
            out.append((ta, tb))
    return out


def _subtract(
    span: tuple[float, float], cuts: Iterable[tuple[float, float]]
) -> list[tuple[float, float]]:
    """``span`` minus the union of ``cuts`` (closed intervals)."""
    out: list[tuple[float, float]] = []
    lo, hi = span
    cur = lo
    for a, b in sorted(cuts):
        if b <= cur:
            continue
        if a > cur:
            out.append((cur, min(a, hi)))
        cur = max(cur, b)
        if cur >= hi:
            break
    if cur < hi:
        out.append((cur, hi))
    return [(a, b) for a, b in out if b > a]


def find_segments(
    required: dict[str, Series],
    speed: Series,
    gap_s: float,
    standstill_speed: float,
    standstill_min_s: float,
    min_segment_s: float,
) -> Segmentation:
    """Intervals where every required signal has no gap longer than ``gap_s`` [s] and the
    truck does not stand (``|speed| < standstill_speed`` [m/s] for ``standstill_min_s``
    [s] or more); intervals shorter than ``min_segment_s`` [s] are dropped."""
    if not required or any(len(s) == 0 for s in required.values()):
        return Segmentation([], 0, 0, 0)
    lo = max(float(s.t[0]) for s in required.values())
    hi = min(float(s.t[-1]) for s in required.values())
    if hi <= lo:
        return Segmentation([], 0, 0, 0)
    gaps = [g for s in required.values() for g in _gap_intervals(s.t, gap_s)]
    stands = _standstill_intervals(speed, standstill_speed, standstill_min_s)
    parts = _subtract((lo, hi), gaps + stands)
    kept = [(a, b) for a, b in parts if b - a >= min_segment_s]
    return Segmentation(kept, len(gaps), len(stands), len(parts) - len(kept))
