"""Small tracks and an analytic sideslip for the controller tests."""

from __future__ import annotations

import numpy as np
import pytest

from adt.tracks.track import SPACING, Track


def _from_curvature(name: str, pieces: list[tuple[float, float]], speed: float,
                    closed: bool = False) -> Track:
    """A track from (length [m], curvature [1/m]) pieces, sampled every SPACING m."""
    total = sum(p[0] for p in pieces)
    n = round(total / SPACING)
    s = np.linspace(0.0, total, n + 1)
    edges = np.cumsum([0.0] + [p[0] for p in pieces])
    k = np.array([pieces[min(np.searchsorted(edges, si, side="right") - 1, len(pieces) - 1)][1]
                  for si in s])
    ds = np.diff(s)
    h = np.concatenate([[0.0], np.cumsum(0.5 * (k[1:] + k[:-1]) * ds)])
    hm = 0.5 * (h[1:] + h[:-1])
    x = np.concatenate([[0.0], np.cumsum(np.cos(hm) * ds)])
    y = np.concatenate([[0.0], np.cumsum(np.sin(hm) * ds)])
    if closed:
        x[-1], y[-1] = x[0], y[0]
    return Track(name, s, x, y, h, k, np.full(s.size, speed), closed=closed)


@pytest.fixture(scope="session")
def circle_track() -> Track:
    """A closed circle of radius 30 m, driven left at 3 m/s."""
    r = 30.0
    return _from_curvature("circle", [(2 * np.pi * r, 1.0 / r)], 3.0, closed=True)


@pytest.fixture(scope="session")
def s_track() -> Track:
    """An open S-curve: 15 m straight, 60 deg left and right on 25 m radii, 25 m straight."""
    arc = np.radians(60.0) * 25.0
    return _from_curvature(
        "s-curve", [(15.0, 0.0), (arc, 1 / 25.0), (arc, -1 / 25.0), (25.0, 0.0)], 4.5
    )


@pytest.fixture(scope="session")
def straight_track() -> Track:
    """An open straight of 120 m at 4 m/s."""
    return _from_curvature("straight", [(120.0, 0.0)], 4.0)


class AnalyticSideslip:
    """alpha = -c1 sin(phi) vx^2 - c2 omega vx with its gradient, and a training box."""

    def __init__(self, c1: float = 0.01, c2: float = 0.02,
                 lo: tuple[float, float, float] = (-0.8, -0.4, 0.0),
                 hi: tuple[float, float, float] = (0.8, 0.4, 6.0)) -> None:
        self.c1, self.c2 = c1, c2
        self.lo, self.hi = np.array(lo), np.array(hi)

    def mean_and_gradient(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        phi, om, v = z[:, 0], z[:, 1], z[:, 2]
        a = -self.c1 * np.sin(phi) * v**2 - self.c2 * om * v
        g = np.stack([-self.c1 * np.cos(phi) * v**2, -self.c2 * v,
                      -2 * self.c1 * np.sin(phi) * v - self.c2 * om], axis=1)
        return a, g

    def clamp(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        zc = np.clip(z, self.lo, self.hi)
        return zc, np.any(zc != z, axis=1)


@pytest.fixture
def analytic_sideslip() -> AnalyticSideslip:
    """The analytic sideslip model."""
    return AnalyticSideslip()


@pytest.fixture
def narrow_sideslip() -> AnalyticSideslip:
    """The same model with a box too small for any real drive (every query clamped)."""
    return AnalyticSideslip(lo=(-0.01, -0.01, 0.0), hi=(0.01, 0.01, 1.0))


@pytest.fixture(scope="session")
def reverse_track() -> Track:
    """Three 90 deg reverse curves of 20 m radius at 5 m/s (hard for a held sideslip)."""
    arc = np.radians(90.0) * 20.0
    return _from_curvature(
        "reverse", [(10.0, 0.0), (arc, 1 / 20.0), (arc, -1 / 20.0), (arc, 1 / 20.0),
                    (40.0, 0.0)], 5.0
    )
