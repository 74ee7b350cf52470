"""Plausibility sees the scale and offset errors a calibration gets wrong, and the same drive
arriving twice in two formats; each test states the boundary: what is caught, from which
size on (the 50 s simulated drives of the shared fixtures, haul-road and the test track)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from adt.pipeline.can import default_dbc_path
from adt.pipeline.ingestion import ingest
from adt.pipeline.mcap.reader import read_mcap
from adt.pipeline.plausibility import Check, check_recording, failures
from adt.pipeline.site import load_site
from adt.pipeline.source_signals import Series, SourceSignals

SITE = load_site("default")
PARAMS = SITE.vehicle_params()


@pytest.fixture(scope="module", params=["haul.mcap", "test.mcap"])
def source(request: pytest.FixtureRequest, sim_files: dict[str, Path]) -> SourceSignals:
    return read_mcap(sim_files[request.param], SITE)


def _checks(src: SourceSignals, q: str, f: Callable[[np.ndarray], np.ndarray]
            ) -> dict[str, Check]:
    sig = dict(src.signals)
    sig[q] = Series(sig[q].t, f(sig[q].values))
    w = sig["wheel_speed"].t
    out = check_recording(dataclasses.replace(src, signals=sig), [(w[0], w[-1])],
                          PARAMS.kinematic(), PARAMS.phi_max, src.lever_arm or (0.0, 0.0),
                          src.origin)
    return {c.name: c for c in out}


@pytest.mark.parametrize(("factor", "caught"), [
    (0.8, True), (0.9, True), (0.95, False), (1.0, False), (1.05, False), (1.12, True),
    (1.2, True), (1.25, True),
])
def test_articulation_scale_is_caught_from_10_percent(source: SourceSignals, factor: float,
                                                      caught: bool) -> None:
    """Against eq. (2c) with the GNSS-measured sideslip: 0.9 and 1.12 are caught, 0.95-1.05
    not (1.1 sits on the band's edge on firm ground: 0.923-0.95)."""
    c = _checks(source, "articulation", lambda v: factor * v)["articulation_scale"]
    assert c.status == ("fail" if caught else "ok"), c
    if caught:
        assert "check the articulation's factor" in c.reason
        reads = float(c.reason.split("reads about ")[1].split("x")[0])
        assert abs(reads - factor) < 0.08 * factor, c.reason  # it names the size too


@pytest.mark.parametrize(("offset_deg", "caught"), [
    (-90.0, True), (-10.0, True), (-5.0, True), (-2.0, False), (0.0, False), (2.0, False),
    (5.0, True), (10.0, True), (90.0, True), (180.0, True),
])
def test_heading_offset_is_caught_from_4_degrees(source: SourceSignals, offset_deg: float,
                                                 caught: bool) -> None:
    """Against the GNSS course over ground when driving straight: 5 deg is caught, 2 deg
    not (3 deg is the bound)."""
    checks = _checks(source, "heading", lambda v: v + math.radians(offset_deg))
    c = checks["heading_vs_course"]
    assert c.status == ("fail" if caught else "ok"), c
    assert c.value is not None and abs(math.degrees(c.value) + offset_deg
                                       - 360 * round((math.degrees(c.value) + offset_deg)
                                                     / 360)) < 0.5
    if caught:
        assert "check the heading's offset" in c.reason
        assert "articulation_scale" not in checks  # its sideslip would be the offset's
    else:
        assert checks["articulation_scale"].status == "ok"


def _dbc(tmp: Path, old: str, new: str) -> Path:
    text = default_dbc_path().read_text()
    assert old in text
    out = tmp / "truck.dbc"
    out.write_text(text.replace(old, new))
    return out


@pytest.mark.parametrize(("old", "new", "expect"), [
    ("ArticulationAngle : 0|16@1- (0.01,0)", "ArticulationAngle : 0|16@1- (0.012,0)",
     "the articulation reads about 1.2"),
    ("Heading : 0|16@1+ (0.01,0)", "Heading : 0|16@1+ (0.01,90)",
     "course over ground differs from the heading by 89.9 deg"),
])
def test_a_miscalibrated_dbc_flags_the_dataset(
    tmp_path: Path, sim_files: dict[str, Path], old: str, new: str, expect: str,
) -> None:
    """The probes: ArtAngle x1.2 and the heading offset by 90 deg ingested with
    exit 0 and no warning; now the dataset's quality fails with the cause (training refuses
    it)."""
    res = ingest([sim_files["haul.blf"]], SITE, dbc=_dbc(tmp_path, old, new),
                 out=tmp_path / "ds")
    assert res.metadata is not None
    quality = res.metadata.quality
    assert quality.status == "fail"
    assert any(expect in r for r in quality.reasons), quality.reasons
    assert any(expect in w for w in res.warnings)


def test_the_right_dbc_passes(tmp_path: Path, sim_files: dict[str, Path]) -> None:
    res = ingest([sim_files["haul.blf"]], SITE, out=tmp_path / "ds")
    assert res.metadata is not None and res.metadata.quality.status == "ok", res.warnings
    names = {c.name: c.status for c in res.metadata.quality.files[0].checks}
    assert names["articulation_scale"] == names["heading_vs_course"] == "ok"


def test_the_same_drive_in_two_formats_is_counted_once(
    tmp_path: Path, sim_files: dict[str, Path],
) -> None:
    """Its MCAP and its own CAN log in one run: the first is kept, the other rejected with
    the cause; the rows are those of one file."""
    one = ingest([sim_files["haul.mcap"]], SITE, out=tmp_path / "one")
    both = ingest([sim_files["haul.mcap"], sim_files["haul.blf"], sim_files["test.mcap"]],
                  SITE, out=tmp_path / "both")
    alone = ingest([sim_files["test.mcap"]], SITE, out=tmp_path / "alone")
    assert both.rows == one.rows + alone.rows
    assert [Path(f).name for f in both.files] == ["haul.mcap", "test.mcap"]
    (rej,) = both.rejected
    assert rej.path == str(sim_files["haul.blf"])
    assert f"the same drive as {sim_files['haul.mcap']}: overlap 100 % in time" in rej.reason
    assert "agree in speed within 0.0" in rej.reason
    assert any("not counted twice" in w for w in both.warnings)
    assert both.metadata is not None and both.metadata.quality.rejected == [rej]


def test_two_drives_at_the_same_time_are_not_one(tmp_path: Path) -> None:
    """The same track at the same time by another driver (seed): both kept."""
    from adt.simulator.mcap_writer import write_recording_mcap
    from adt.simulator.recording import simulate_drive
    from adt.tracks.files import load_track

    paths = []
    for seed in (3, 4):
        rec = simulate_drive(load_track("haul-road"), 40.0, seed=seed)
        paths.append(tmp_path / f"truck{seed}.mcap")
        write_recording_mcap(rec, paths[-1])
    res = ingest(paths, SITE, out=tmp_path / "ds")
    assert not res.rejected and len(res.files) == 2
    assert not failures([c for q in res.metadata.quality.files for c in q.checks]
                        ) if res.metadata else False
