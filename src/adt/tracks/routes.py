"""Surveyed routes as tracks: GPX tracks or routes and GeoJSON ``LineString`` (WGS84 degrees),
projected into the local ENU frame of the first point (or a given origin).

The projection of the truck onto the route follows its progress along it
(:meth:`~adt.tracks.track.Track.project` with a hint), so a route that uses the same road
out and back, or crosses itself, is a valid track. Bad files get one line naming the file
and the place.
"""

from __future__ import annotations

import json
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from adt.errors import TrackError
from adt.geodetic import to_local_en
from adt.numeric import FloatArray
from adt.tracks.track import Track, track_from_points

MAX_ROUTE_BYTES = 64 << 20
"""Largest route file read [bytes]."""
MAX_ROUTE_POINTS = 2_000_000
"""Most points of one route."""
MAX_ROUTE_EXTENT = 200e3
"""Farthest a route point may lie from the ENU origin [m] (the flat frame's range)."""
DEFAULT_SPEED = 4.5
"""Reference speed of a route without speeds [m/s]."""


def to_enu(lat: FloatArray, lon: FloatArray, origin: tuple[float, float] | None,
           where: str) -> tuple[FloatArray, FloatArray]:
    """East, north [m] of points ``lat``, ``lon`` [deg] about ``origin`` (lat, lon [deg];
    default the first point), on the WGS84 ellipsoid at zero height."""
    lat0, lon0 = origin if origin is not None else (float(lat[0]), float(lon[0]))
    if not (abs(lat0) <= 90 and abs(lon0) <= 180):
        raise TrackError(f"{where}: origin ({lat0}, {lon0}) is not a latitude/longitude")
    e, n = to_local_en(lat, lon, (lat0, lon0, 0.0))
    far = np.hypot(e, n) > MAX_ROUTE_EXTENT
    if far.any():
        i = int(np.argmax(far))
        raise TrackError(f"{where} (point {i + 1}): more than {MAX_ROUTE_EXTENT / 1e3:g} km "
                         "from the origin (one route is one site)")
    return e, n


def _read_text(path: Path) -> bytes:
    try:
        size = path.stat().st_size
        if size > MAX_ROUTE_BYTES:
            raise TrackError(f"{path}: larger than {MAX_ROUTE_BYTES >> 20} MiB")
        return path.read_bytes()
    except FileNotFoundError:
        raise TrackError(f"{path}: track file not found") from None
    except OSError as exc:
        raise TrackError(f"{path}: cannot read track file: {exc.strerror or exc}") from None


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _latlon(p: Path, el: ET.Element, k: int) -> tuple[float, float]:
    try:
        lat, lon = float(el.attrib["lat"]), float(el.attrib["lon"])
    except KeyError as exc:
        raise TrackError(f"{p} (point {k + 1}): no '{exc.args[0]}' attribute") from None
    except ValueError:
        raise TrackError(f"{p} (point {k + 1}): lat/lon is not a number") from None
    if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180):
        raise TrackError(f"{p} (point {k + 1}): lat {lat}, lon {lon} is not a position")
    return lat, lon


def gpx_points(path: Path) -> FloatArray:
    """(n, 2) lat, lon [deg] of a GPX file's one track (its segments in order) or one route."""
    raw = _read_text(path)
    if re.search(rb"<!(DOCTYPE|ENTITY)", raw[:1 << 16] + raw[-(1 << 16):]) or b"<!ENTITY" in raw:
        raise TrackError(f"{path}: GPX with a DOCTYPE or entities is refused")
    try:
        root = ET.fromstring(raw)
    except ET.ParseError as exc:
        line, col = exc.position
        raise TrackError(f"{path} (line {line}, column {col}): not valid XML") from None
    if _local(root.tag) != "gpx":
        raise TrackError(f"{path}: not a GPX file (root element <{_local(root.tag)}>)")
    tracks = [c for c in root if _local(c.tag) == "trk"]
    routes = [c for c in root if _local(c.tag) == "rte"]
    found = len(tracks) + len(routes)
    if found != 1:
        raise TrackError(f"{path}: holds {len(tracks)} track(s) and {len(routes)} route(s); "
                         "a route file must hold exactly one")
    if tracks:
        pts = [e for seg in tracks[0] if _local(seg.tag) == "trkseg"
               for e in seg if _local(e.tag) == "trkpt"]
    else:
        pts = [e for e in routes[0] if _local(e.tag) == "rtept"]
    if len(pts) > MAX_ROUTE_POINTS:
        raise TrackError(f"{path}: more than {MAX_ROUTE_POINTS} points")
    return np.array([_latlon(path, e, k) for k, e in enumerate(pts)],
                    dtype=np.float64).reshape(-1, 2)


def geojson_points(path: Path) -> FloatArray:
    """(n, 2) lat, lon [deg] of a GeoJSON file's one ``LineString`` (a geometry, a Feature
    or a FeatureCollection; a MultiLineString of one line counts)."""
    raw = _read_text(path)
    try:
        doc = json.loads(raw)
    except (ValueError, RecursionError) as exc:
        where = f" (line {exc.lineno})" if isinstance(exc, json.JSONDecodeError) else ""
        raise TrackError(f"{path}{where}: not valid JSON") from None
    lines: list[Any] = []
    todo = [doc]
    while todo:
        g = todo.pop(0)
        if not isinstance(g, dict):
            continue
        kind = g.get("type")
        if kind == "FeatureCollection" and isinstance(g.get("features"), list):
            todo.extend(g["features"])
        elif kind == "Feature":
            todo.append(g.get("geometry"))
        elif kind == "GeometryCollection" and isinstance(g.get("geometries"), list):
            todo.extend(g["geometries"])
        elif kind == "LineString":
            lines.append(g.get("coordinates"))
        elif kind == "MultiLineString" and isinstance(g.get("coordinates"), list):
            lines.extend(g["coordinates"])
    if len(lines) != 1:
        raise TrackError(f"{path}: holds {len(lines)} LineString(s); a route file must hold "
                         "exactly one")
    coords = lines[0]
    if not isinstance(coords, list) or len(coords) > MAX_ROUTE_POINTS:
        raise TrackError(f"{path}: LineString coordinates must be a list of at most "
                         f"{MAX_ROUTE_POINTS} positions")
    out = np.empty((len(coords), 2))
    for k, c in enumerate(coords):
        ok = (isinstance(c, list) and len(c) in (2, 3)
              and all(isinstance(a, int | float) and not isinstance(a, bool) for a in c))
        if not ok:
            raise TrackError(f"{path} (position {k + 1}): not [lon, lat] or [lon, lat, alt]")
        lon, lat = float(c[0]), float(c[1])
        if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90
                and abs(lon) <= 180):
            raise TrackError(f"{path} (position {k + 1}): [{c[0]}, {c[1]}] is not a "
                             "longitude, latitude")
        out[k] = lat, lon
    return out


def read_route(path: str | Path, closed: bool | None = None,
               origin: tuple[float, float] | None = None,
               speed: float = DEFAULT_SPEED) -> Track:
    """A GPX (``.gpx``) or GeoJSON (``.geojson``, ``.json``) route as a :class:`Track` in
    local ENU [m] about ``origin`` (lat, lon [deg]; default the first point), driven at
    ``speed`` [m/s]. ``closed``: force a loop (True) or a road (False); None: a loop when the
    ends meet heading on."""
    p = Path(path)
    ll = gpx_points(p) if p.suffix.lower() == ".gpx" else geojson_points(p)
    if len(ll) < 3:
        raise TrackError(f"{p}: a track needs at least 3 points, got {len(ll)}")
    e, n = to_enu(ll[:, 0], ll[:, 1], origin, str(p))
    return track_from_points(p.stem, e, n, np.full(e.size, speed), closed, str(p))
