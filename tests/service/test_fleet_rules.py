"""The fleet's decisions as pure functions: a drift rule over the last drives, a canary's
verdict by its median and margin, and the bounded effect of one hostile drive."""

from __future__ import annotations

import pytest

from adt.errors import ConfigError
from adt.pipeline.site import _TRUCK_ID, RetrainingPolicy, parse_site
from adt.registry.layout import TRUCK_PATTERN
from adt.service.fleet_rules import canary_verdict, drift, median
from adt.service.telemetry import DriveFigures


def _drive(n: int, disc: float | None, *, outside: float = 0.0, labels: int = 30,
           lat: float = 0.1) -> DriveFigures:
    return DriveFigures(
        truck=f"T{n % 3}", drive=f"d{n}", site="quarry", model_version="v1", canary=False,
        segments=1, final=True, last_id=n, started_at="", ended_at="", time_s=20.0,
        distance_m=80.0, labels=labels, labels_refused=0, labels_learnable=0,
        discrepancy_rms_rad=disc, discrepancy_trend_rad=None, prequential_rms_rad=disc,
        outside_share=outside, lat_err_rms_m=lat, lat_err_mean_m=lat, lat_err_max_m=lat)


POLICY = RetrainingPolicy(drift_drives=3, drift_discrepancy_rad=0.01, drift_outside_share=0.3)


def test_drift_looks_at_the_last_drives_only() -> None:
    calm = [_drive(i, 0.006) for i in range(5)]
    assert drift(POLICY, calm) is None
    assert drift(POLICY, [*calm, _drive(5, 0.05)]) is None  # one hostile drive: no drift
    two = [*calm, _drive(5, 0.05), _drive(6, 0.02)]
    found = drift(POLICY, two)
    assert found is not None and found.rule == "discrepancy"
    assert found.median == pytest.approx(0.02) and found.drives == ["T1/d4", "T2/d5", "T0/d6"]
    assert "0.02 rad > 0.01 rad" in found.summary()
    # drives with too few labels do not count for the discrepancy; outside share counts
    thin = [_drive(i, 0.05, labels=3) for i in range(5)]
    assert drift(POLICY, thin) is None
    out = drift(POLICY, [_drive(i, None, outside=0.5) for i in range(3)])
    assert out is not None and out.rule == "outside_share"
    assert drift(RetrainingPolicy(), two) is None  # no rules: never


def test_a_canary_is_better_only_by_its_margin() -> None:
    inc = [_drive(i, 0.02) for i in range(3)]
    good = canary_verdict("discrepancy_rms_rad", 10.0, [_drive(i, 0.017) for i in range(3)],
                          inc)
    assert good is not None and good.better and good.change_pct == pytest.approx(-15.0)
    close = canary_verdict("discrepancy_rms_rad", 10.0, [_drive(i, 0.019) for i in range(3)],
                           inc)
    assert close is not None and not close.better  # 5 % better is not 10 %
    worse = canary_verdict("lat_err_rms_m", 0.0, [_drive(i, 0.0, lat=0.3) for i in range(3)],
                           inc)
    assert worse is not None and not worse.better and worse.change_pct == pytest.approx(200.0)
    assert canary_verdict("discrepancy_rms_rad", 5.0, [_drive(0, None)], inc) is None
    # one hostile canary drive of three cannot carry a worse canary
    mixed = [_drive(0, 0.03), _drive(1, 0.03), _drive(2, 0.0)]
    hostile = canary_verdict("discrepancy_rms_rad", 5.0, mixed, inc)
    assert hostile is not None and not hostile.better


def test_median() -> None:
    assert median([3.0, 1.0, 2.0]) == 2.0 and median([1.0, 4.0]) == 2.5
    with pytest.raises(ValueError):
        median([])


def test_the_policy_refuses_what_it_cannot_apply() -> None:
    assert _TRUCK_ID.pattern == TRUCK_PATTERN.pattern  # pipeline's copy of the truck id
    for table, msg in (("drift_drives = 3", "needs drift_discrepancy_rad"),
                       ('canary_trucks = ["T 1"]', "invalid truck id"),
                       ('canary_trucks = ["T1", "T1"]', "named twice"),
                       ('canary_metric = "speed"', "canary_metric")):
        with pytest.raises(ConfigError, match=msg):
            parse_site(f'extends = "default"\nname = "x"\n[retraining]\n{table}\n')
