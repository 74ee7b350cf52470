"""The truck's telemetry: one drive's figures, the adaptation that reports its labels, the
bounded on-disk buffer across restarts, and what the truck-side modules load."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from adt.errors import ConfigError
from adt.gp_training import GpSettings, SideslipGP
from adt.gp_training.synthetic import sideslip, synthetic_dataset
from adt.sideslip import SideslipRuntime
from adt.sideslip.adapt import AdaptiveSideslip, AdaptSettings
from adt.sideslip.telemetry import DriveTelemetry, ReportingAdaptation
from adt.sideslip.telemetry_buffer import TelemetryBuffer


@pytest.fixture(scope="module")
def base() -> SideslipRuntime:
    settings = GpSettings(max_points=120, sideslip_lag_s=0.0)
    return SideslipGP(settings).fit(synthetic_dataset(1200, seed=4)).export().runtime()


def test_a_drive_reports_exact_figures_per_segment() -> None:
    t = DriveTelemetry("T07", "d000001", "quarry", "v3", model_ref="site-quarry")
    t.add_motion(20.0, 90.0)
    t.add_motion(math.nan, -5.0)  # nothing
    t.add_samples([True, False, False, False, True])
    for x in (0.01, -0.02, 0.01, 0.03):
        t.add_label(x, prequential=x / 2, learnt=1)
    t.add_label(None, refused=True)
    t.add_lateral_errors([0.1, -0.3, np.nan, 0.2])
    first = t.report(final=False)
    assert first["seq"] == 0 and not first["final"]
    assert first["time_s"] == 20.0 and first["distance_m"] == 90.0
    assert first["outside_share"] == pytest.approx(0.4)
    assert first["labels"] == 4 and first["labels_refused"] == 1
    assert first["labels_learnable"] == 4
    assert first["discrepancy_rms_rad"] == pytest.approx(math.sqrt(0.0015 / 4))
    # second half (0.01, 0.03) against the first (0.01, -0.02)
    assert first["discrepancy_trend_rad"] == pytest.approx(
        math.sqrt(0.0005) - math.sqrt(0.00025))
    assert first["prequential_rms_rad"] == pytest.approx(math.sqrt(0.0015 / 4) / 2)
    assert first["lat_err_rms_m"] == pytest.approx(math.sqrt(0.14 / 3))
    assert first["lat_err_max_m"] == pytest.approx(0.3)
    assert first["lat_err_mean_m"] == pytest.approx(0.2)
    second = t.report(final=True)  # the next segment starts afresh
    assert second["seq"] == 1 and second["final"] and second["labels"] == 0
    assert second["discrepancy_rms_rad"] is None and second["outside_share"] is None
    json.dumps(second, allow_nan=False)  # plain JSON, nothing non-finite
    with pytest.raises(ConfigError, match="truck id"):
        DriveTelemetry("T 07", "d1", "quarry", "v3")


def test_reporting_adaptation_counts_what_it_would_learn(base: SideslipRuntime) -> None:
    rng = np.random.default_rng(1)
    lo, hi = base.box
    z = rng.uniform(lo, hi, (80, 3))
    shifted = 1.4 * sideslip(z[:, 0], z[:, 1], z[:, 2])  # a new site's map
    settings = AdaptSettings(gate_window=10)
    t = DriveTelemetry("T01", "d000001", "mud", "v1")
    watched = ReportingAdaptation(base, t, settings)
    plain = AdaptiveSideslip(base, settings)
    for zi, yi in zip(z, shifted, strict=True):
        assert watched.observe(zi, float(yi)) == plain.observe(zi, float(yi))
    watched.observe(np.array([np.nan, 0.0, 1.0]), 0.0)  # refused, reported so
    r = t.report(final=True)
    assert r["labels"] == 80 and r["labels_refused"] == 1
    assert r["labels_learnable"] == plain.labels_taken > 0  # the same learning as without
    disc = shifted - base.mean(z)
    assert r["discrepancy_rms_rad"] == pytest.approx(float(np.sqrt(np.mean(disc**2))))
    # once learning, the adapted model predicts the labels better than the registered one
    assert r["prequential_rms_rad"] < r["discrepancy_rms_rad"]


def _report(truck: str, drive: str, seq: int = 0) -> dict:
    t = DriveTelemetry(truck, drive, "quarry", "v1")
    t.seq = seq
    t.add_motion(10.0, 40.0)
    return t.report(final=True)


def test_the_buffer_is_bounded_and_survives_a_restart(tmp_path: Path) -> None:
    buf = TelemetryBuffer(tmp_path / "tele", "T01", max_reports=5)
    drives = [buf.new_drive() for _ in range(7)]
    assert drives[:2] == ["d000001", "d000002"] and len(set(drives)) == 7
    for d in drives:
        buf.add(_report("T01", d))
    assert len(buf) == 5 and buf.dropped == 2  # the two oldest went
    assert [r["drive"] for _, r in buf.oldest()] == drives[2:]
    (buf.pending / ".tmp-d000099-00000000.json.x").write_bytes(b"{half")  # a cut write
    again = TelemetryBuffer(tmp_path / "tele", "T01", max_reports=5)  # the truck restarted
    assert len(again) == 5 and again.dropped == 2
    assert again.new_drive() == "d000008"  # drive numbers never repeat
    assert not list(again.pending.glob(".tmp-*"))
    got = again.oldest(limit=2)
    again.remove([p for p, _ in got], refused=1)
    assert len(again) == 3 and again.refused == 1
    with pytest.raises(ConfigError, match="not 'T02'"):
        TelemetryBuffer(tmp_path / "tele", "T02")
    with pytest.raises(ConfigError, match="report of truck"):
        again.add(_report("T09", "d000001"))


def test_an_unreadable_pending_report_is_dropped_not_sent(tmp_path: Path) -> None:
    buf = TelemetryBuffer(tmp_path / "tele", "T01")
    buf.add(_report("T01", "d000001"))
    (buf.pending / "d000000-00000000.json").write_bytes(b"not json")
    assert [r["drive"] for _, r in buf.oldest()] == ["d000001"]
    assert buf.dropped == 1 and len(buf) == 1


def test_truck_side_telemetry_loads_no_pydantic_or_heavy_package() -> None:
    code = ("import sys, adt.sideslip.telemetry, adt.sideslip.telemetry_buffer; "
            "print('\\n'.join(sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120).stdout.split()
    heavy = ("scipy", "numba", "osqp", "torch", "pydantic", "adt.pipeline", "adt.service")
    assert not [m for m in out if any(m == h or m.startswith(h + ".") for h in heavy)]
