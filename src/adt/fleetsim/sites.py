"""The simulated sites' files in the service's workspace, and the stretches of road the
trucks drive.

A simulated site's file extends the site of its ground (``default``, ``soft-ground``): the
simulated world drives on what the file says, and so does the service's gate, whose closed
loop runs on the site's ground. A ground change rewrites the file at the start of its day
(as a survey of the site would); the models and the trucks' telemetry know nothing of it,
and the drift rule is what notices.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from adt.atomic import write_atomic
from adt.fleetsim.settings import FleetSettings
from adt.pipeline import load_site
from adt.tracks import Track, load_track, track_from_points

#: Driving [min] that never comes in: the service retrains these sites on drift only.
NEVER_MIN = 525_600


def site_file(settings: FleetSettings, site: str, ground: str, *, promote: bool) -> str:
    """The TOML of a simulated site on ``ground``: its signals from the ground's site, the
    service's policy from the settings (telemetry rules, canary)."""
    trucks = ", ".join(f'"{t}"' for t in settings.canary_trucks(site))
    return (
        f'extends = "{ground}"\nname = "{site}"\n'
        f'description = "simulated by adt fleet simulate (ground: {ground})"\n\n'
        "[retraining]\n"
        f"min_new_minutes = {NEVER_MIN}\n"
        'datasets = "new"\n'
        f'track = "{settings.track}"\n'
        f"laps = {settings.gate_laps}\n"
        f"margin_pct = {settings.gate_margin_pct}\n"
        f"promote = {'true' if promote else 'false'}\n"
        f"drift_drives = {settings.drift_drives}\n"
        f"drift_discrepancy_rad = {settings.drift_discrepancy_rad}\n"
        f"drift_min_minutes = {settings.drift_min_minutes_of(site)}\n"
        f"canary_trucks = [{trucks}]\n"
        f"canary_drives = {settings.canary_drives_of(site)}\n"
        f'canary_metric = "{settings.canary_metric}"\n'
        f"canary_margin_pct = {settings.canary_margin_pct}\n")


def write_site(sites_dir: Path, settings: FleetSettings, site: str, ground: str, *,
               promote: bool = True) -> Path:
    """Write (atomically) and check the simulated site's file."""
    path = sites_dir / f"{site}.toml"
    write_atomic(path, site_file(settings, site, ground, promote=promote).encode())
    load_site(site, sites_dir)  # refuses a ground that is no site, naming it
    return path


def stretch(track: Track, s0: float, length: float) -> Track:
    """The open road of ``track`` from arc length ``s0`` [m] over ``length`` [m] (a closed
    track is followed round)."""
    s = np.arange(s0, s0 + length, 1.0)
    x, y, _, _, v = track.at(s)
    return track_from_points(f"{track.name}@{s0:.0f}m", x, y, v, closed=False)


def drive_stretch(settings: FleetSettings, round_: int) -> Track:
    """Where the trucks of a site drive in round ``round_`` (1, 2, ...): the track's
    start moved on by a share of its length each round, long enough for ``drive_s``."""
    track = load_track(settings.track)
    start = ((round_ - 1) * track.length / settings.drives_per_day) if track.closed else 0.0
    return stretch(track, start, 8.0 * settings.drive_s + 60.0)
