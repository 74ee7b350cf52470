"""The data-collection driver: laps alike without variation, a seeded human wander with it."""

from __future__ import annotations

import numpy as np

from adt.vehicle.driver import HUMAN_VARIATION, DriverVariation
from adt.vehicle.recording import Recording, simulate_drive
from adt.vehicle.tracks import Track, load_track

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


def test_variation_is_seeded() -> None:
    track = load_track("haul-road")
    a, b, c = (simulate_drive(track, 40.0, seed=s, variation=HUMAN_VARIATION) for s in (5, 5, 6))
    np.testing.assert_array_equal(a.trace.phi, b.trace.phi)
    assert np.abs(a.trace.phi - c.trace.phi).max() > np.radians(1.0)
