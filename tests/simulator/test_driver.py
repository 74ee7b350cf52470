"""The data-collection driver: laps alike without variation, a seeded human wander with it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from adt.simulator.driver import HUMAN_VARIATION, DriverVariation
from adt.simulator.mcap_writer import write_recording_mcap
from adt.simulator.recording import Recording, simulate_drive
from adt.tracks.files import load_track
from adt.tracks.track import Track

LAP_S = 125.0  # about one lap of haul-road at its 4-5 m/s profile
EVERY = 20  # plant steps (10 ms) between the samples compared


def _along(track: Track, rec: Recording) -> tuple[np.ndarray, ...]:
    """Distance along the track (laps unwrapped) [m], lateral error [m], phi [rad], vx [m/s]."""
    tr = rec.trace
    s, e, hint = [], [], 0.0
    for x, y in zip(tr.x1[::EVERY], tr.y1[::EVERY], strict=True):
        si, ei = track.project(float(x), float(y), s_hint=hint)
        hint = si
        s.append(si)
        e.append(ei)
    s_arr = np.asarray(s)
    laps = np.concatenate([[0], np.cumsum(np.diff(s_arr) < -0.5 * track.length)])
    return s_arr + laps * track.length, np.asarray(e), tr.phi[::EVERY], tr.vx[::EVERY]


def test_without_variation_the_laps_repeat() -> None:
    track = load_track("haul-road")
    s, _, phi, _ = _along(track, simulate_drive(track, 2.3 * LAP_S, seed=0,
                                                variation=DriverVariation()))
    grid = np.linspace(100.0, track.length - 20.0, 200)
    lap1, lap2 = np.interp(grid, s, phi), np.interp(grid + track.length, s, phi)
    assert np.abs(lap1 - lap2).max() < np.radians(1.0)


def test_human_variation_widens_what_a_drive_covers() -> None:
    track = load_track("haul-road")
    s_p, e_p, _, v_p = _along(track, simulate_drive(track, 2 * LAP_S, seed=0,
                                                    variation=DriverVariation()))
    s_h, e_h, _, v_h = _along(track, simulate_drive(track, 2 * LAP_S, seed=0,
                                                    variation=HUMAN_VARIATION))
    grid = np.linspace(50.0, min(s_p[-1], s_h[-1]) - 5.0, 400)
    # speed wanders by up to 12 % around the plain driver's at the same place
    rel = np.interp(grid, s_h, v_h) / np.interp(grid, s_p, v_p) - 1.0
    assert np.std(rel) > 0.03 and np.abs(rel).max() < 0.14
    # the line wanders by up to 0.8 m, so the driver stays on the road
    dev = np.interp(grid, s_h, e_h) - np.interp(grid, s_p, e_p)
    assert np.std(dev) > 0.15 and np.abs(dev).max() < 1.5


@pytest.mark.numerics
def test_variation_is_seeded() -> None:
    track = load_track("haul-road")
    a, b, c = (simulate_drive(track, 40.0, seed=s, variation=HUMAN_VARIATION) for s in (5, 5, 6))
    np.testing.assert_array_equal(a.trace.phi, b.trace.phi)  # exact: a rerun, same seed
    assert np.abs(a.trace.phi - c.trace.phi).max() > np.radians(1.0)


def test_steady_driver_ignores_the_seed() -> None:
    track = load_track("haul-road")
    a, b = (simulate_drive(track, 30.0, seed=s, variation=DriverVariation()) for s in (5, 6))
    np.testing.assert_array_equal(a.trace.phi, b.trace.phi)  # exact: the seed is not used


@pytest.mark.parametrize("bad", [{"speed": 1.0}, {"briskness": -0.1}, {"line": -1.0},
                                 {"period_min": 0.0}, {"period_min": 90.0}])
def test_impossible_variation_is_refused(bad: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="DriverVariation"):
        DriverVariation(**bad)


def test_the_recording_says_how_it_was_driven(tmp_path: Path) -> None:
    rec = simulate_drive(load_track("haul-road"), 3.0, seed=1)
    assert rec.variation == HUMAN_VARIATION
    write_recording_mcap(rec, tmp_path / "d.mcap")
    with open(tmp_path / "d.mcap", "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}["adt.recording"]
    assert meta["driver"] == "wander" and float(meta["driver_line"]) == HUMAN_VARIATION.line
