"""The ``--track`` option's help: every kind of track :func:`adt.tracks.files.load_track`
accepts, said once for the commands that drive one."""

from __future__ import annotations

TRACK_HELP = (
    "haul-road (the built-in closed loop), test (a random road from --seed), a CSV file with "
    "header x,y[,v] [m, m/s] or lat,lon[,v] [deg, m/s], a GPX track or route (.gpx), or a "
    "GeoJSON LineString (.geojson, .json); routes in degrees are projected to local ENU about "
    "their first point"
)
