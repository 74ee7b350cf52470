"""The trucks' telemetry through the real server: sent in batches from the truck's buffer,
kept once per (truck, drive, seq) across resends and restarts of either side, refused
report by report when hostile, and the truck role that may read and report only."""

from __future__ import annotations

import http.client
import json
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import pytest

from adt.parallel import LocalExecutor
from adt.sideslip.telemetry import DriveTelemetry
from adt.sideslip.telemetry_buffer import TelemetryBuffer, TelemetrySender
from service_home import (
    ADMIN_TOKEN,
    READ_TOKEN,
    TRUCK_TOKEN,
    WRITE_TOKEN,
    make_home,
    running_service,
)


def _post(url: str, path: str, body: bytes, token: str, method: str = "POST"
          ) -> tuple[int, Any]:
    parts = urlsplit(url)
    conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=30)
    conn.request(method, path, body=body, headers={"Authorization": f"Bearer {token}",
                                                   "Content-Type": "application/json"})
    res = conn.getresponse()
    data = res.read()
    conn.close()
    return res.status, json.loads(data) if data else None


def _drive(buf: TelemetryBuffer, truck: str = "T01", site: str = "quarry",
           disc: float = 0.01, segments: int = 1) -> str:
    drive = buf.new_drive()
    t = DriveTelemetry(truck, drive, site, "v1", model_ref=f"site-{site}")
    for k in range(segments):
        t.add_motion(15.0, 60.0)
        t.add_samples([False] * 9 + [True])
        for _ in range(12):
            t.add_label(disc, prequential=disc)
        t.add_lateral_errors([0.1, -0.1])
        buf.add(t.report(final=k == segments - 1))
    return drive


def _good(truck: str = "T01", drive: str = "d000001", seq: int = 0) -> dict[str, Any]:
    t = DriveTelemetry(truck, drive, "quarry", "v1")
    t.seq = seq
    t.add_motion(10.0, 40.0)
    return t.report(final=True)


def test_reports_are_kept_once_across_resends_and_restarts(tmp_path: Path) -> None:
    home = make_home(tmp_path)
    buf = TelemetryBuffer(tmp_path / "truck", "T01")
    ex = LocalExecutor(1)
    try:
        with running_service(home, ex) as run:
            sender = TelemetrySender(buf, run.url, TRUCK_TOKEN)
            first = _drive(buf, segments=3)
            got = sender.flush()
            assert (got.accepted, got.duplicates, got.pending, got.error) == (3, 0, 0, None)
            # an answer lost on the way back: the truck sends the same reports again
            batch = [_good(drive=first, seq=s) for s in range(3)]
            status, doc = _post(run.url, "/v1/telemetry", json.dumps(
                {"reports": batch}).encode(), TRUCK_TOKEN)
            assert status == 200 and doc["duplicates"] == 3 and doc["accepted"] == 0
            (d,) = run.service.fleet.telemetry.drives(site="quarry")
            assert d.segments == 3 and d.labels == 36 and d.time_s == pytest.approx(45.0)
            assert d.discrepancy_rms_rad == pytest.approx(0.01)
            assert d.outside_share == pytest.approx(0.1)
            url = run.url
        # the server is down: the truck keeps its reports and drives on
        for _ in range(2):
            _drive(buf)
        down = TelemetrySender(buf, url, TRUCK_TOKEN, timeout_s=2.0).flush()
        assert down.error is not None and down.pending == 2
        buf = TelemetryBuffer(tmp_path / "truck", "T01")  # and the truck restarts too
        with running_service(home, ex) as run:
            back = TelemetrySender(buf, run.url, TRUCK_TOKEN).flush()
            assert (back.accepted, back.pending) == (2, 0)
            assert run.service.fleet.telemetry.counts() == {"reports": 5, "drives": 3}
            status, doc = _post(run.url, "/v1/telemetry/drives?site=quarry", b"",
                                READ_TOKEN, "GET")
            assert status == 200 and [x["drive"] for x in doc["drives"]] == [
                "d000001", "d000002", "d000003"]
    finally:
        ex.close()


def test_hostile_reports_are_refused_one_by_one(tmp_path: Path) -> None:
    ex = LocalExecutor(1)
    try:
        with running_service(make_home(tmp_path), ex) as run:
            bad_cases = {
                "nan": {**_good(drive="d1"), "time_s": float("nan")},
                "string number": {**_good(drive="d2"), "distance_m": "40"},
                "bool as int": {**_good(drive="d3"), "labels": True},
                "share above 1": {**_good(drive="d4"), "outside_share": 1.5},
                "extra key": {**_good(drive="d5"), "admin": True},
                "naive time": {**_good(drive="d6"), "started_at": "2026-01-01T00:00:00"},
                "other truck": _good(truck="T02", drive="d7"),
                "unknown site": {**_good(drive="d8"), "site": "nowhere"},
                "angle too big": {**_good(drive="d9"), "discrepancy_rms_rad": 4.0},
                "not an object": [1, 2, 3],
            }
            items = [json.loads(json.dumps(v).replace("NaN", "1e999")) if k == "nan" else v
                     for k, v in bad_cases.items()]
            items.append(_good(drive="d10"))
            status, doc = _post(run.url, "/v1/telemetry",
                                json.dumps({"reports": items}).encode(), TRUCK_TOKEN)
            assert status == 200, doc
            reasons = [r["reason"] for r in doc["results"]]
            assert [r["status"] for r in doc["results"]] == ["refused"] * 10 + ["accepted"]
            assert "time_s" in reasons[0] and "distance_m" in reasons[1]
            assert "labels" in reasons[2] and "outside_share" in reasons[3]
            assert "admin" in reasons[4] and "started_at" in reasons[5]
            assert "for truck 'T01' only" in reasons[6] and "unknown site" in reasons[7]
            # a drive runs one model: a later segment naming another version is refused
            other = {**_good(drive="d10", seq=1), "model_version": "v2"}
            status, doc = _post(run.url, "/v1/telemetry", json.dumps(
                {"reports": [other]}).encode(), WRITE_TOKEN)
            assert doc["results"][0]["status"] == "refused"
            # bounds on the whole request
            status, doc = _post(run.url, "/v1/telemetry", b"{" * 100_000, TRUCK_TOKEN)
            assert status == 422
            status, _ = _post(run.url, "/v1/telemetry", json.dumps(
                {"reports": [_good()] * 501}).encode(), TRUCK_TOKEN)
            assert status == 422
            status, doc = _post(run.url, "/v1/telemetry", b" " * (2 << 20), TRUCK_TOKEN)
            assert status == 413
            assert run.service.fleet.telemetry.counts() == {"reports": 1, "drives": 1}
    finally:
        ex.close()


def test_the_truck_role_reads_and_reports_but_never_writes(tmp_path: Path) -> None:
    ex = LocalExecutor(1)
    try:
        with running_service(make_home(tmp_path), ex) as run:
            body = json.dumps({"reports": [_good()]}).encode()
            assert _post(run.url, "/v1/telemetry", body, READ_TOKEN)[0] == 403
            assert _post(run.url, "/v1/telemetry", body, ADMIN_TOKEN)[0] == 200
            assert _post(run.url, "/v1/models", b"", TRUCK_TOKEN, "GET")[0] == 200
            status, doc = _post(run.url, "/v1/aliases/site-quarry", json.dumps(
                {"ref": "v1"}).encode(), TRUCK_TOKEN, "PUT")
            assert status == 403 and "(truck) may not write" in doc["error"]
            status, _ = _post(run.url, "/v1/jobs", json.dumps(
                {"kind": "retrain", "site": "quarry"}).encode(), TRUCK_TOKEN)
            assert status == 403
    finally:
        ex.close()


def test_the_trucks_are_summed_from_their_reports(tmp_path: Path) -> None:
    """Each truck once, the last heard from first, with the site and version of its newest
    report and its drives (an unended one counted apart)."""
    from adt.service.telemetry import TelemetryStore, parse_report

    store = TelemetryStore(tmp_path / "service.sqlite")
    reports = [_good("T01", "d1"), _good("T02", "d1"), _good("T01", "d2")]
    late = DriveTelemetry("T01", "d3", "pit", "v4", canary=True)
    late.add_motion(5.0, 20.0)
    reports.append(late.report(final=False))
    for k, r in enumerate(reports):
        store.add([parse_report(r)], who=r["truck"], received_at=f"2026-12-22T08:0{k}:00+00:00")
    t01, t02 = store.trucks()
    assert (t01.truck, t01.site, t01.model_version, t01.canary) == ("T01", "pit", "v4", True)
    assert (t01.drives, t01.ended_drives, t01.last_report_at) == (3, 2, "2026-12-22T08:03:00+00:00")
    assert (t02.truck, t02.site, t02.model_version, t02.drives) == ("T02", "quarry", "v1", 1)
    (only,) = store.trucks(site="quarry", limit=1)
    assert (only.truck, only.drives) == ("T01", 2)  # its quarry drives, newest quarry report
    assert store.trucks(site="nowhere") == []
    # the plot points are the drives' figures, read lighter
    points = store.points()
    full = store.drives(final=None)
    assert [(p.truck, p.drive, p.model_version, p.canary) for p in points] == [
        (d.truck, d.drive, d.model_version, d.canary) for d in full]
    for p, d in zip(points, full, strict=True):
        for key in ("discrepancy_rms_rad", "lat_err_rms_m", "outside_share"):
            assert getattr(p, key) == d.metric(key)
    assert [p.drive for p in store.points(site="quarry", limit=1)] == ["d2"]


def test_threads_storing_the_same_reports_at_once_keep_each_once(tmp_path: Path) -> None:
    from concurrent.futures import ThreadPoolExecutor

    from adt.service.telemetry import TelemetryStore, parse_report

    store = TelemetryStore(tmp_path / "service.sqlite3")
    reports = []
    for t in range(5):
        drive = DriveTelemetry(f"T{t:02d}", "d000001", "quarry", "v1")
        for _ in range(10):  # segments of drives not yet ended: any order is taken
            drive.add_motion(10.0, 40.0)
            reports.append(parse_report(drive.report(final=False)))

    def add(k: int) -> list[str]:
        mine = reports[k % 5 * 10:] + reports[:k % 5 * 10]  # each thread its own order
        return [r.status for r in store.add(mine, who="T", received_at="2026-01-01T00:00:00Z")]

    with ThreadPoolExecutor(8) as pool:
        got = [s for statuses in pool.map(add, range(8)) for s in statuses]
    assert got.count("accepted") == 50 and got.count("duplicate") == 7 * 50
    assert store.counts() == {"reports": 50, "drives": 5}
    drives = store.drives(final=None)
    assert len(drives) == 5
    assert all(d.segments == 10 and d.time_s == pytest.approx(100.0) for d in drives)
