"""Site field paths into decoded messages (JSON dicts, ROS 2 CDR objects, protobuf messages).

Spelling (the site contract): dotted names, ``name[3]`` (or ``name.3``) for an element of an
array field at any depth, and ``position[name=articulation_joint]`` for the element of
``position`` at the index where the sibling array ``name`` holds that string (looked up per
message: publishers may reorder joints). A path that ends at a quaternion (an object with
``x``, ``y``, ``z``, ``w``) resolves to its yaw about the up axis (ENU, rad).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from adt.errors import ConfigError

MAX_PATH_STEPS = 32
"""Most steps (names, indices, lookups) in one field path."""

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_INDEX = re.compile(r"\[(\d{1,9})\]")
_LOOKUP = re.compile(r"\[([A-Za-z_][A-Za-z0-9_]*)=(?:\"([^\"\]]*)\"|'([^'\]]*)'|([^\]\"']*))\]")


@dataclass(frozen=True)
class Attr:
    """Step into a field by name."""

    name: str


@dataclass(frozen=True)
class Index:
    """Step into an array by position."""

    index: int


@dataclass(frozen=True)
class Lookup:
    """Step into an array at the index where sibling array ``key`` holds ``value``."""

    key: str
    value: str


Step = Attr | Index | Lookup


def parse_path(path: str) -> tuple[Step, ...]:
    """The steps of a site field path; raises :class:`ConfigError` naming the path."""
    steps: list[Step] = []
    i, n = 0, len(path)
    expect_name = True
    while i < n:
        if expect_name:
            m = _NAME.match(path, i)
            num = re.match(r"\d{1,9}(?=\.|\[|$)", path[i:])
            if m is not None:
                steps.append(Attr(m.group(0)))
                i = m.end()
            elif num is not None and steps:  # ``position.1``: an index after a dot
                steps.append(Index(int(num.group(0))))
                i += num.end()
            else:
                raise ConfigError(f"field '{path}': expected a field name at character {i + 1}")
            expect_name = False
        elif path[i] == ".":
            i += 1
            expect_name = True
        elif path[i] == "[":
            mi = _INDEX.match(path, i)
            ml = _LOOKUP.match(path, i) if mi is None else None
            if mi is not None:
                steps.append(Index(int(mi.group(1))))
                i = mi.end()
            elif ml is not None:
                value = next(g for g in ml.groups()[1:] if g is not None)
                steps.append(Lookup(ml.group(1), value))
                i = ml.end()
            else:
                raise ConfigError(f"field '{path}': bad bracket at character {i + 1} (use "
                                  "[N] or [name=VALUE])")
        else:
            raise ConfigError(f"field '{path}': unexpected '{path[i]}' at character {i + 1}")
        if len(steps) > MAX_PATH_STEPS:
            raise ConfigError(f"field '{path}': more than {MAX_PATH_STEPS} steps")
    if expect_name or not steps:
        raise ConfigError(f"field '{path}': ends where a field name is expected")
    return tuple(steps)


class PathMissError(LookupError):
    """A path step found nothing in a message (the text says where and what is there)."""


def field_names(obj: Any) -> list[str]:
    """The field names of a decoded message (dict keys, ROS 2 slots, protobuf fields)."""
    if isinstance(obj, dict):
        return [str(k) for k in obj]
    desc = getattr(obj, "DESCRIPTOR", None)
    if desc is not None and hasattr(desc, "fields"):
        return [f.name for f in desc.fields]
    slots = getattr(type(obj), "__slots__", None)
    if slots:
        return [s for s in slots if not s.startswith("_")]
    fields = getattr(type(obj), "__dataclass_fields__", None)  # rosbags' decoded messages
    if fields is not None:
        return list(fields)
    return sorted(k for k in getattr(obj, "__dict__", {}) if not k.startswith("_"))


def _attr(obj: Any, name: str) -> Any:
    if isinstance(obj, dict):
        if name in obj:
            return obj[name]
    elif not isinstance(obj, str | bytes | int | float | list | tuple) and name in field_names(obj):
        return getattr(obj, name)
    raise PathMissError(f"no field '{name}' (fields: {', '.join(field_names(obj)) or 'none'})")


def _is_array(obj: Any) -> bool:
    return (isinstance(obj, list | tuple | np.ndarray | bytes)
            or (hasattr(obj, "__len__") and hasattr(obj, "__getitem__")
                and not isinstance(obj, str | dict) and not hasattr(obj, "DESCRIPTOR")))


def _element(arr: Any, k: int, where: str) -> Any:
    if not _is_array(arr):
        raise PathMissError(f"'{where}' is not an array")
    if not 0 <= k < len(arr):
        raise PathMissError(f"'{where}' has {len(arr)} element(s), no index {k}")
    return arr[k]


def resolve(msg: Any, steps: Sequence[Step]) -> Any:
    """The value at ``steps`` in ``msg``; raises :class:`PathMissError` saying where it failed."""
    cur, parent, where = msg, None, ""
    for st in steps:
        if isinstance(st, Attr):
            parent, cur = cur, _attr(cur, st.name)
            where = f"{where}.{st.name}" if where else st.name
        elif isinstance(st, Index):
            cur = _element(cur, st.index, where)
            parent, where = None, f"{where}[{st.index}]"
        else:
            if parent is None:
                raise PathMissError(f"[{st.key}=...] must follow a field name")
            keys = _attr(parent, st.key)
            if not _is_array(keys):
                raise PathMissError(f"'{st.key}' is not an array")
            names = [str(k) for k in keys]
            if st.value not in names:
                raise PathMissError(f"'{st.key}' holds no '{st.value}' (holds: "
                               f"{', '.join(names[:20]) or 'nothing'})")
            cur = _element(cur, names.index(st.value), where)
            parent, where = None, f"{where}[{st.key}={st.value}]"
    return cur


def quaternion_parts(obj: Any) -> tuple[float, float, float, float] | None:
    """(x, y, z, w) when ``obj`` is a quaternion-shaped object, else None."""
    if isinstance(obj, int | float | str | bytes | list | tuple | np.ndarray):
        return None
    try:
        names = set(field_names(obj))
    except (TypeError, AttributeError):
        return None
    if not {"x", "y", "z", "w"} <= names:
        return None
    try:
        return tuple(float(_attr(obj, k)) for k in "xyzw")  # type: ignore[return-value]
    except (PathMissError, TypeError, ValueError, OverflowError):
        return None


def yaw_of(x: float, y: float, z: float, w: float) -> float:
    """Yaw [rad] about the up axis of the quaternion (x, y, z, w) (ENU, REP 103); NaN for a
    quaternion of zero or non-finite norm."""
    nrm = x * x + y * y + z * z + w * w
    if not (math.isfinite(nrm) and nrm > 1e-12):
        return math.nan
    return math.atan2(2.0 * (w * z + x * y), nrm - 2.0 * (y * y + z * z))


@dataclass
class Extracted:
    """One path over a batch of messages: values [field's unit, or rad for a quaternion's
    yaw], and what the path met (how many misses, the first miss's reason, quaternions, what
    the first value that is no number is: see :func:`kind_of`)."""

    values: NDArray[np.float64]
    misses: int
    first_miss: str | None
    quaternion: bool
    not_a_number: str | None = None


def kind_of(value: Any) -> str:
    """What a value that is no number is, for an error message: ``text``, ``an array of N``,
    ``a message with fields a, b``, ``null``."""
    if value is None:
        return "null"
    if isinstance(value, str):
        return "text"
    if _is_array(value):
        return f"an array of {len(value)}"
    names = field_names(value)
    if names:
        return f"a message with fields {', '.join(names[:12])}"
    return f"a {type(value).__name__}"


def extract(msgs: Sequence[Any], steps: Sequence[Step]) -> Extracted:
    """``steps`` resolved in every message: a number as float64, a quaternion as its yaw
    [rad]; NaN where the path misses (counted) or the value is no number."""
    out = np.empty(len(msgs))
    misses = 0
    first: str | None = None
    quat = False
    other: str | None = None
    for k, m in enumerate(msgs):
        try:
            v = resolve(m, steps)
        except PathMissError as exc:
            misses += 1
            first = first or str(exc)
            out[k] = np.nan
            continue
        if isinstance(v, bool):
            out[k] = float(v)
            continue
        try:
            out[k] = float(v)
            continue
        except (TypeError, ValueError, OverflowError):
            pass
        q = quaternion_parts(v)
        if q is not None:
            quat = True
            out[k] = yaw_of(*q)
        else:
            other = other or kind_of(v)
            out[k] = np.nan
    return Extracted(out, misses, first, quat, other)


def stamp_ns(msg: Any) -> int | None:
    """``header.stamp`` (sec, nanosec) of a message in ns, or None when it has none."""
    try:
        st = resolve(msg, (Attr("header"), Attr("stamp")))
        sec, nsec = resolve(st, (Attr("sec"),)), resolve(st, (Attr("nanosec"),))
        s, ns = int(sec), int(nsec)
    except (PathMissError, TypeError, ValueError, OverflowError):
        return None
    if not (0 <= ns < 1_000_000_000 and 0 <= s < 1 << 33):
        return None
    return s * 1_000_000_000 + ns
