"""Site files and segmentation."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from adt.errors import ConfigError
from adt.pipeline.segments import find_segments
from adt.pipeline.site import QUANTITIES, load_site, load_site_file, parse_site
from adt.pipeline.source_signals import Series, to_si
from numerics import assert_within, gamma


def test_default_site_matches_the_simulator() -> None:
    site = load_site()
    assert set(site.signals) == set(QUANTITIES)
    assert site.signals["yaw_rate"].mcap is not None
    assert site.signals["yaw_rate"].mcap.source == "/imu/yaw_rate.yaw_rate"
    can = site.signals["heading"].can
    assert can is not None and can.source == "ADT_GNSS_HDG.Heading"
    assert can.convention == "compass" and can.unit == "deg"
    assert site.cleaning.resample_hz == 10.0 and site.cleaning.gap_s == 0.5


def test_site_file_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not valid TOML"):
        parse_site("name = ")
    with pytest.raises(ConfigError, match="signals missing for"):
        parse_site('name = "x"\n[signals.yaw_rate]\nrequired = true\n')
    f = tmp_path / "s.toml"
    f.write_text('[signals.speedo]\nrequired = true\n')
    with pytest.raises(ConfigError, match="unknown quantities: speedo"):
        load_site_file(f)
    with pytest.raises(ConfigError, match="unknown site"):
        load_site("mars")


@pytest.mark.numerics
def test_units_and_heading_convention() -> None:
    np.testing.assert_allclose(to_si("wheel_speed", np.array([36.0]), "km/h"), [10.0])
    np.testing.assert_allclose(to_si("yaw_rate", np.array([180.0]), "deg/s"), [math.pi])
    # compass 90 deg (east) is ENU yaw 0; compass 0 (north) is ENU pi/2
    # pi/2 - radians(compass), wrapped: <= 4 roundings of terms <= pi
    assert_within(to_si("heading", np.array([90.0, 0.0]), "deg", "compass"),
                  [0.0, math.pi / 2], gamma(4) * math.pi, "compass to ENU")
    with pytest.raises(ConfigError, match="does not fit"):
        to_si("wheel_speed", np.array([1.0]), "deg")


def test_segments_cut_at_gaps_and_standstill() -> None:
    t = np.arange(0.0, 60.0, 0.02)
    keep = ~((t > 20.0) & (t < 21.0))  # a 1 s hole in the yaw rate
    speed = np.where((t > 40.0) & (t < 45.0), 0.0, 4.0)
    req = {"yaw_rate": Series(t[keep], np.zeros(keep.sum())),
           "wheel_speed": Series(t, speed)}
    seg = find_segments(req, req["wheel_speed"], 0.5, 0.3, 2.0, 5.0)
    assert seg.gaps == 1 and seg.standstills == 1
    assert len(seg.segments) == 3
    (a0, b0), (a1, b1), (a2, _) = seg.segments
    assert a0 == 0.0 and b0 == pytest.approx(20.0, abs=0.03)
    assert a1 == pytest.approx(21.0, abs=0.03) and b1 == pytest.approx(40.0, abs=0.03)
    assert a2 == pytest.approx(45.0, abs=0.03)
    # a short standstill does not split; short pieces are dropped
    brief = find_segments(req, Series(t, np.where((t > 40) & (t < 41), 0.0, 4.0)),
                          0.5, 0.3, 2.0, 25.0)
    assert brief.standstills == 0 and len(brief.segments) == 1 and brief.dropped_short == 1
