"""Routes as people have them: lat,lon CSV, GPX tracks/routes and GeoJSON, projected to local
ENU; an out-and-back road (the haul cycle) is a valid track and is driven in closed loop."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from adt.errors import TrackError
from adt.tracks.files import load_track
from route_files import ORIGIN, latlon, racket, write_geojson, write_gpx


@pytest.mark.parametrize("fmt", ["gpx-trk", "gpx-rte", "geojson", "csv"])
def test_out_and_back_route_projects_to_enu(tmp_path: Path, fmt: str) -> None:
    p = racket()
    if fmt.startswith("gpx"):
        f = write_gpx(tmp_path / "haul.gpx", p, fmt[4:])
    elif fmt == "geojson":
        f = write_geojson(tmp_path / "haul.geojson", p)
    else:
        lat, lon = latlon(p)
        rows = "".join(f"{a:.9f},{b:.9f},5.0\n" for a, b in zip(lat, lon, strict=True))
        f = tmp_path / "haul.csv"
        f.write_text("lat,lon,v\n" + rows)
    t = load_track(str(f))
    assert not t.closed  # the ends meet but head opposite ways: a road, not a loop
    length = float(np.sum(np.hypot(*np.diff(p, axis=0).T)))
    assert t.length == pytest.approx(length, rel=2e-3)
    assert (t.x[0], t.y[0]) == pytest.approx((0.0, 0.0), abs=1e-6)
    i = int(np.argmin(np.abs(t.s - 60.0)))
    assert (t.x[i], t.y[i]) == pytest.approx((60.0, 0.0), abs=0.05)  # east, in metres
    # progress decides the pass: the same point going out and coming back
    s_out, _ = t.project(60.0, 0.0, s_hint=55.0)
    s_back, _ = t.project(60.0, 0.0, s_hint=t.length - 55.0)
    assert s_out == pytest.approx(60.0, abs=0.3)
    assert s_back == pytest.approx(t.length - 60.0, abs=0.3)


def test_closed_loop_by_tolerance_and_forced(tmp_path: Path) -> None:
    ang = np.linspace(0.0, 2 * math.pi, 90)[:-1]
    ring = np.column_stack([40 * np.cos(ang), 40 * np.sin(ang)])
    ring = np.vstack([ring, ring[:1] + np.array([0.3, 0.0])])  # ends 0.3 m apart, heading on
    lat, lon = latlon(ring)
    f = tmp_path / "ring.csv"
    f.write_text("latitude,longitude\n" + "".join(f"{a:.9f},{b:.9f}\n"
                                                  for a, b in zip(lat, lon, strict=True)))
    assert load_track(str(f)).closed
    assert not load_track(str(f), closed=False).closed
    g = write_gpx(tmp_path / "open.gpx", racket())
    with pytest.raises(TrackError, match="turns back on itself"):
        load_track(str(g), closed=True)  # forced closed, the join is a reversal


def test_given_origin(tmp_path: Path) -> None:
    f = write_gpx(tmp_path / "haul.gpx", racket() + np.array([100.0, -50.0]))
    t = load_track(str(f), origin=ORIGIN)
    assert (t.x[0], t.y[0]) == pytest.approx((100.0, -50.0), abs=0.01)


@pytest.mark.parametrize(("text", "message"), [
    ("<gpx><trk><trkseg><trkpt lat='1' lon='2'/></trkseg></trk><trk/></gpx>",
     "holds 2 track"),
    ("<gpx><rte><rtept lat='x' lon='2'/></rte></gpx>", r"point 1\): lat/lon is not a number"),
    ("<gpx><rte><rtept lat='91' lon='2'/></rte></gpx>", "is not a position"),
    ("<gpx><trk>", "not valid XML"),
    ('<?xml version="1.0"?><!DOCTYPE lolz [<!ENTITY lol "lol">]><gpx/>', "DOCTYPE"),
    ("<kml/>", "not a GPX file"),
])
def test_bad_gpx_one_line(tmp_path: Path, text: str, message: str) -> None:
    f = tmp_path / "bad.gpx"
    f.write_text(text)
    with pytest.raises(TrackError, match=message) as info:
        load_track(str(f))
    assert "bad.gpx" in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize(("doc", "message"), [
    ({"type": "FeatureCollection", "features": []}, "holds 0 LineString"),
    ({"type": "MultiLineString", "coordinates": [[[0, 0], [1, 1]], [[2, 2], [3, 3]]]},
     "holds 2 LineString"),
    ({"type": "LineString", "coordinates": [[0, 0], [1, "x"], [2, 2]]}, r"position 2\)"),
    ({"type": "LineString", "coordinates": [[0, 0], [0, 95], [2, 2]]}, "not a longitude"),
    ({"type": "LineString", "coordinates": [[119.73, -23.36], [119.74, -23.36]]},
     "at least 3 points"),
])
def test_bad_geojson_one_line(tmp_path: Path, doc: object, message: str) -> None:
    f = tmp_path / "bad.geojson"
    f.write_text(json.dumps(doc))
    with pytest.raises(TrackError, match=message) as info:
        load_track(str(f))
    assert "bad.geojson" in str(info.value)


def test_out_and_back_route_in_closed_loop(tmp_path: Path) -> None:
    from adt.evaluation.comparison import evaluate

    t = load_track(str(write_gpx(tmp_path / "haul.gpx", racket())))
    res = evaluate(t, ["kinematic"])
    m = res.metrics["kinematic"]
    assert m.completed and not m.diverged
    log = res.logs["kinematic"]
    assert log.s[-1] >= t.length - 2.0  # drove out, round the loop and back
    assert m.lat_err_max_m < 4.0
