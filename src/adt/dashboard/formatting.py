"""How the pages write times, durations, sizes and numbers (Jinja2 filters); SI inside,
shown as the keys say (``_deg``: degrees, ``_m``: metres, ``_pct``: percent)."""

from __future__ import annotations

import math
from datetime import UTC, datetime
from typing import Any


def parse_time(value: str | datetime | None) -> datetime | None:
    """An ISO 8601 string or a datetime as an aware UTC datetime (naive: UTC); None stays."""
    if value is None or value == "":
        return None
    when = value if isinstance(value, datetime) else datetime.fromisoformat(str(value))
    return when.replace(tzinfo=UTC) if when.tzinfo is None else when.astimezone(UTC)


def when(value: str | datetime | None) -> str:
    """``2026-12-19 01:45:37Z`` (UTC, to the second), or an empty string."""
    got = parse_time(value)
    return "" if got is None else got.strftime("%Y-%m-%d %H:%M:%SZ")


def seconds_between(start: str | datetime | None, end: str | datetime | None = None,
                    now: datetime | None = None) -> float | None:
    """[s] from ``start`` to ``end`` (None: to ``now``, default the current time); None
    without a start."""
    a = parse_time(start)
    if a is None:
        return None
    b = parse_time(end) or now or datetime.now(UTC)
    return max(0.0, (b - a).total_seconds())


def duration(seconds: float | None) -> str:
    """``0.4 s``, ``12 s``, ``3 min 05 s``, ``2 h 10 min``; empty for None."""
    if seconds is None:
        return ""
    if seconds < 10:
        return f"{seconds:.1f} s"
    if seconds < 60:
        return f"{seconds:.0f} s"
    minutes, sec = divmod(round(seconds), 60)
    if minutes < 60:
        return f"{minutes} min {sec:02d} s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min"


def size(n: int | None) -> str:
    """Bytes as ``812 B``, ``4.2 KiB``, ``1.3 MiB``, ``2.0 GiB``."""
    if n is None:
        return ""
    value = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{int(value)} B" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1024
    return f"{value:.1f} TiB"  # pragma: no cover  (unreachable: GiB returns)


def num(value: Any, digits: int = 4) -> str:
    """A number with ``digits`` significant digits (``—`` for None, NaN as ``nan``); other
    values as text."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        return f"{value:.{digits}g}"
    return str(value)


def short(text: Any, limit: int = 120) -> str:
    """``text`` cut to ``limit`` characters (an ellipsis where cut)."""
    s = "" if text is None else str(text)
    return s if len(s) <= limit else s[: limit - 1] + "…"


FILTERS = {"when": when, "duration": duration, "size": size, "num": num, "short": short}
