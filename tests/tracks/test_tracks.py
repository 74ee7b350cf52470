"""Tracks: built-in routes, CSV tracks and their bad-input messages, projection."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from adt.errors import TrackError
from adt.tracks.files import load_track
from adt.vehicle import KinematicParams, articulation_for_curvature


def test_haul_road_is_a_closed_loop_of_several_radii() -> None:
    t = load_track("haul-road")
    assert t.closed
    assert math.hypot(t.x[-1] - t.x[0], t.y[-1] - t.y[0]) < 1e-9
    assert t.heading[-1] - t.heading[0] == pytest.approx(2 * math.pi, abs=1e-3)
    k = t.curvature
    assert k.max() > 1 / 8 and k.min() < -1 / 10  # tight curves in both directions
    assert t.speed.min() >= 4.0 and t.speed.max() <= 5.0
    phi = np.degrees(articulation_for_curvature(KinematicParams(), np.abs(k)))
    assert 38.0 < phi.max() < 45.0


@pytest.mark.numerics
def test_test_track_is_seeded_extensible_and_harder() -> None:
    a = load_track("test", seed=4, length=800.0)
    b = load_track("test", seed=4, length=1600.0)
    c = load_track("test", seed=5, length=800.0)
    n = a.s.size
    # exact: a longer track extends the same draws and the same cumulative sums
    assert np.array_equal(a.x, b.x[:n]) and np.array_equal(a.y, b.y[:n])
    assert not np.array_equal(a.x, c.x[:n])
    phi = np.degrees(articulation_for_curvature(KinematicParams(), np.abs(b.curvature)))
    assert phi.max() > 50.0


def test_projection_gives_signed_lateral_error_and_counts_laps() -> None:
    t = load_track("haul-road")
    s, lat = t.project(10.0, 1.0)
    assert s == pytest.approx(10.0) and lat == pytest.approx(1.0)
    s, lat = t.project(10.0, -0.5, s_hint=t.length + 12.0)
    assert s == pytest.approx(t.length + 10.0) and lat == pytest.approx(-0.5)


def _csv(tmp_path: Path, text: str) -> str:
    p = tmp_path / "track.csv"
    p.write_text(text)
    return str(p)


def test_csv_track_round_trip(tmp_path: Path) -> None:
    theta = np.linspace(0, math.pi, 40)
    rows = "\n".join(f"{20 * math.cos(a):.4f},{20 * math.sin(a):.4f},3.5" for a in theta)
    t = load_track(_csv(tmp_path, "x,y,v\n" + rows + "\n"))
    assert t.length == pytest.approx(math.pi * 20, rel=0.01)
    assert np.allclose(t.speed, 3.5)
    assert not t.closed


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("a,b\n1,2\n", "header must name columns x and y"),
        ("x,y\n0,0\n1,nan\n2,0\n", "line 3"),
        ("x,y\n0,0\n1,0\n", "at least 3 points"),
        ("x,y\n0,0\n1,0\n2,0\n1,0\n3,0\n", "turns back on itself"),
        ("x,y\n0,0\n1,0\n1,0\n2,0\n", "repeats the point before it"),
        ("x,y\n0,0\n1,zero\n2,0\n", "not a number"),
    ],
)
def test_bad_csv_gets_one_line_error(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(TrackError, match=message) as info:
        load_track(_csv(tmp_path, text))
    assert "\n" not in str(info.value)
    assert "track.csv" in str(info.value)


def test_unknown_track_name() -> None:
    with pytest.raises(TrackError, match="unknown track"):
        load_track("moon")
