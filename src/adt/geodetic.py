"""Geodetic (WGS-84 latitude, longitude [deg], altitude [m]) to and from a local
east-north-up frame [m], through pymap3d: the one home of the projection (readers, routes,
the simulated GNSS)."""

from __future__ import annotations

import numpy as np
import pymap3d

from adt.numeric import FloatArray


def to_local_en(
    lat: FloatArray, lon: FloatArray, origin: tuple[float, float, float]
) -> tuple[FloatArray, FloatArray]:
    """East, north (n,) [m] of ``lat``, ``lon`` (n,) [deg] relative to ``origin``
    (lat [deg], lon [deg], alt [m]), on the origin's altitude (the ground is taken as a
    plane: altitude noise does not leak into east/north)."""
    e, n, _ = pymap3d.geodetic2enu(
        np.asarray(lat, dtype=float), np.asarray(lon, dtype=float),
        np.full(np.shape(lat), origin[2]), origin[0], origin[1], origin[2],
    )
    return np.asarray(e, dtype=float), np.asarray(n, dtype=float)


def from_local_enu(
    east: FloatArray, north: FloatArray, up: FloatArray, origin: tuple[float, float, float]
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Latitude, longitude [deg] and altitude [m] (n,) of local ``east``, ``north``, ``up``
    (n,) [m] about ``origin`` (lat [deg], lon [deg], alt [m])."""
    lat, lon, alt = pymap3d.enu2geodetic(east, north, up, origin[0], origin[1], origin[2])
    return np.asarray(lat), np.asarray(lon), np.asarray(alt)
