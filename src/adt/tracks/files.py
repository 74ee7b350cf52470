"""Tracks from names and files: the built-in ``haul-road`` and ``test``, a CSV of points
(x,y [m] or lat,lon [deg]), a GPX or GeoJSON route (:mod:`adt.tracks.routes`)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from adt.errors import TrackError
from adt.tracks.routes import read_route, to_enu
from adt.tracks.track import (
    MAX_COORDINATE,
    MAX_SPEED,
    Track,
    haul_road,
    test_track,
    track_from_points,
)


def track_from_csv(path: Path, default_speed: float = 4.5, closed: bool | None = None,
                   origin: tuple[float, float] | None = None) -> Track:
    """A user track from a CSV with header ``x,y`` and optional ``v`` [m, m, m/s], or a
    route with header ``lat,lon`` (or ``latitude,longitude``) [WGS84 deg] and optional ``v``
    (projected to local ENU, see :mod:`adt.tracks.routes`). ``closed`` forces a loop (True)
    or an open road (False); None: closed when the ends meet
    (:data:`adt.tracks.track.CLOSE_TOLERANCE`)."""
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            header = [h.strip().lower() for h in (reader.fieldnames or [])]
            geo = next(((a, b) for a, b in (("lat", "lon"), ("latitude", "longitude"),
                                            ("lat", "lng")) if a in header and b in header),
                       None)
            cx, cy = geo if geo is not None else ("x", "y")
            if geo is None and ("x" not in header or "y" not in header):
                raise TrackError(f"{path}: header must name columns x and y (metres) or lat "
                                 f"and lon (degrees), got {header}")
            rows = []
            for line_no, row in enumerate(reader, start=2):
                row = {k.strip().lower(): v for k, v in row.items() if k is not None}
                try:
                    vals = [float(row[cx]), float(row[cy])]
                    v_text = row.get("v")
                    vals.append(float(v_text) if v_text not in (None, "") else default_speed)
                except (TypeError, ValueError):
                    raise TrackError(f"{path} (line {line_no}): not a number: {row}") from None
                if not all(math.isfinite(a) for a in vals):
                    raise TrackError(f"{path} (line {line_no}): NaN or infinite value")
                if geo is not None and not (abs(vals[0]) <= 90 and abs(vals[1]) <= 180):
                    raise TrackError(f"{path} (line {line_no}): latitude must be within +-90 "
                                     "and longitude within +-180 deg")
                if max(abs(vals[0]), abs(vals[1])) > MAX_COORDINATE:
                    raise TrackError(f"{path} (line {line_no}): coordinate beyond "
                                     f"{MAX_COORDINATE:g} m")
                if not 0 < vals[2] <= MAX_SPEED:
                    raise TrackError(f"{path} (line {line_no}): speed must be in (0, "
                                     f"{MAX_SPEED:g}] m/s, got {vals[2]:g}")
                rows.append(vals)
    except OSError as exc:
        raise TrackError(f"{path}: cannot read track file: {exc.strerror}") from exc
    except UnicodeDecodeError:
        raise TrackError(f"{path}: not a text CSV file") from None
    except csv.Error as exc:  # a NUL byte, a field past the csv module's size limit
        raise TrackError(f"{path}: not a readable CSV file: {exc}") from None
    if len(rows) < 3:
        raise TrackError(f"{path}: a track needs at least 3 points, got {len(rows)}")
    pts = np.array(rows)
    if geo is not None:
        x, y = to_enu(pts[:, 0], pts[:, 1], origin, str(path))
        pts = np.column_stack([x, y, pts[:, 2]])
    return track_from_points(path.stem, pts[:, 0], pts[:, 1], pts[:, 2], closed, str(path),
                             first_line=2)


def load_track(spec: str, seed: int = 0, length: float | None = None,
               closed: bool | None = None, origin: tuple[float, float] | None = None) -> Track:
    """``haul-road``, ``test`` (random from ``seed``, ``length`` m), a CSV path (x,y [m] or
    lat,lon [deg]), or a GPX / GeoJSON route [deg]; routes are projected to local ENU about
    ``origin`` (lat, lon [deg]; default: the first point). ``closed`` forces loop or road."""
    if spec == "haul-road":
        return haul_road()
    if spec == "test":
        return test_track(seed, length or 1500.0)
    path = Path(spec)
    suffix = path.suffix.lower()
    if suffix in (".gpx", ".geojson", ".json"):
        return read_route(path, closed=closed, origin=origin)
    if suffix == ".csv" or path.exists():
        if not path.is_file():
            raise TrackError(f"{path}: track file not found")
        return track_from_csv(path, closed=closed, origin=origin)
    raise TrackError(f"unknown track '{spec}': use haul-road, test, a CSV file (x,y[,v] or "
                     "lat,lon[,v]), a GPX or a GeoJSON route")
