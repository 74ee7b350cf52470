"""Route files as people have them, written for tests: an out-and-back road with a racket
turning loop (:func:`racket`, local ENU [m]), as GPX or GeoJSON about :data:`ORIGIN`."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pymap3d

#: The routes' origin, latitude and longitude [deg].
ORIGIN = (-23.36, 119.73)


def racket(straight: float = 120.0, r: float = 15.0, ds: float = 2.0) -> np.ndarray:
    """Out along a road, a racket-shaped turning loop, back along the same points [m]."""
    pts = [(0.0, 0.0)]
    x = y = h = 0.0
    for length, k in ((straight, 0.0), (r * math.radians(60), -1 / r),
                      (r * math.radians(300), 1 / r), (r * math.radians(60), -1 / r),
                      (straight, 0.0)):
        n = max(1, round(length / ds))
        for _ in range(n):
            d = length / n
            if k:
                h2 = h + k * d
                x += (math.sin(h2) - math.sin(h)) / k
                y -= (math.cos(h2) - math.cos(h)) / k
                h = h2
            else:
                x += d * math.cos(h)
                y += d * math.sin(h)
            pts.append((x, y))
    return np.array(pts)


def latlon(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ENU points ``p`` [m] about :data:`ORIGIN` as latitudes, longitudes [deg]."""
    lat, lon, _ = pymap3d.enu2geodetic(p[:, 0], p[:, 1], 0.0, *ORIGIN, 0.0)
    return np.asarray(lat), np.asarray(lon)


def write_gpx(path: Path, p: np.ndarray, kind: str = "trk") -> Path:
    """``p`` (ENU [m]) as a GPX track (``kind`` "trk") or route ("rte") at ``path``."""
    lat, lon = latlon(p)
    tag = "trkpt" if kind == "trk" else "rtept"
    pts = "".join(f'<{tag} lat="{a:.9f}" lon="{b:.9f}"><ele>520</ele></{tag}>\n'
                  for a, b in zip(lat, lon, strict=True))
    body = f"<trk><name>haul</name><trkseg>\n{pts}</trkseg></trk>" if kind == "trk" else \
        f"<rte><name>haul</name>\n{pts}</rte>"
    path.write_text('<?xml version="1.0" encoding="UTF-8"?>\n<gpx version="1.1" creator="survey"'
                    f' xmlns="http://www.topografix.com/GPX/1/1">{body}</gpx>\n')
    return path


def write_geojson(path: Path, p: np.ndarray) -> Path:
    """``p`` (ENU [m]) as a GeoJSON LineString (and a stray Point feature) at ``path``."""
    lat, lon = latlon(p)
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "haul"}, "geometry": {
            "type": "LineString", "coordinates": [[b, a, 520.0] for a, b in
                                                  zip(lat.tolist(), lon.tolist(), strict=True)]}},
        {"type": "Feature", "properties": {}, "geometry": {"type": "Point",
                                                            "coordinates": [lon[0], lat[0]]}}]}
    path.write_text(json.dumps(doc))
    return path

