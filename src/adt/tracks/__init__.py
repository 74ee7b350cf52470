"""adt.tracks: the reference paths the truck drives and the MPC tracks.

:class:`~adt.tracks.track.Track` and the built-in ``haul-road`` and ``test`` roads;
:mod:`~adt.tracks.routes` reads GPX and GeoJSON routes; :func:`~adt.tracks.files.load_track`
resolves a name or a file.

Public names are loaded on first use (importing one submodule stays cheap).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from adt.lazy import attach

if TYPE_CHECKING:
    from adt.tracks.files import load_track, track_from_csv
    from adt.tracks.routes import read_route
    from adt.tracks.track import Track, haul_road, test_track, track_from_points

_EXPORTS = {
    "Track": "adt.tracks.track",
    "haul_road": "adt.tracks.track",
    "load_track": "adt.tracks.files",
    "read_route": "adt.tracks.routes",
    "test_track": "adt.tracks.track",
    "track_from_csv": "adt.tracks.files",
    "track_from_points": "adt.tracks.track",
}

__all__ = [
    "Track",
    "haul_road",
    "load_track",
    "read_route",
    "test_track",
    "track_from_csv",
    "track_from_points",
]

__getattr__, __dir__ = attach(__name__, _EXPORTS)
