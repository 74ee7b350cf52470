"""The fleet loop in the service, driven by reports made here (the simulated fleet drives
for real in tests/fleetsim): drift noticed by the policy's telemetry rule, the site waiting
for recordings and then retrained on those only; a canary answered to its trucks alone,
promoted or rolled back by its figures, which the alias history and the events keep; an
admin's stop and promote."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from adt.errors import ConfigError
from adt.gp_training import GpSettings, SideslipGP
from adt.gp_training.synthetic import synthetic_dataset
from adt.parallel import LocalExecutor
from adt.registry import ModelMetadata
from adt.sideslip import SideslipRuntime
from adt.sideslip.telemetry import DriveTelemetry
from adt.sideslip.telemetry_buffer import TelemetryBuffer, TelemetrySender
from service_home import ADMIN_TOKEN, Running, make_home, running_service

POLICY = ("[retraining]\nmin_new_minutes = 525600\nlaps = 0.2\nmargin_pct = 0\n"
          "drift_drives = 3\ndrift_discrepancy_rad = 0.01\ndrift_min_minutes = 0.3\n"
          'canary_trucks = ["T01"]\ncanary_drives = 2\ncanary_margin_pct = 10\n')


@pytest.fixture(scope="module")
def kernels() -> list[dict[str, bytes]]:
    """Three small models (their kernel files)."""
    out = []
    for seed in (1, 2, 3):
        gp = SideslipGP(GpSettings(max_points=80, seed=seed))
        out.append(gp.fit(synthetic_dataset(800, seed=seed)).export().to_bytes())
    return out


@pytest.fixture
def run(tmp_path: Path, kernels: list[dict[str, bytes]]) -> Iterator[Running]:
    home = make_home(tmp_path)
    (home / "sites" / "quarry.toml").write_text(
        'extends = "default"\nname = "quarry"\n' + POLICY)
    ex = LocalExecutor(2)
    try:
        with running_service(home, ex) as r:
            meta = ModelMetadata(method="exact", labels="truth", site="quarry", git_commit=None)
            for k in kernels:
                r.service.registry.register(k, meta)
            r.service.registry.set_alias("v1", "site-quarry", who="test")
            yield r
    finally:
        ex.close()


class Trucks:
    """Trucks that report drives of a given discrepancy, each through its own buffer."""

    def __init__(self, root: Path, url: str) -> None:
        self.root, self.url = root, url
        self.buffers: dict[str, TelemetryBuffer] = {}

    def drive(self, truck: str, version: str, disc: float, *, lat: float = 0.1) -> None:
        buf = self.buffers.setdefault(truck, TelemetryBuffer(self.root / truck, truck))
        t = DriveTelemetry(truck, buf.new_drive(), "quarry", version, model_ref="site-quarry")
        t.add_motion(20.0, 90.0)
        t.add_samples(np.zeros(50, dtype=bool))
        for k in range(15):
            t.add_label(disc * (1 if k % 2 else -1), prequential=disc)
        t.add_lateral_errors([lat, -lat])
        buf.add(t.report(final=True))
        got = TelemetrySender(buf, self.url, ADMIN_TOKEN).flush()
        assert got.error is None and got.accepted == 1, got


def _kinds(run: Running) -> list[str]:
    return [e.kind for e in run.service.db.events_since(0)]


def _wait_jobs(run: Running, timeout_s: float = 300.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        jobs = run.service.db.jobs()
        if jobs and all(j.state in ("succeeded", "failed", "cancelled") for j in jobs):
            time.sleep(0.3)
            if all(j.state in ("succeeded", "failed", "cancelled")
                   for j in run.service.db.jobs()):
                return
        time.sleep(0.2)
    raise AssertionError(f"jobs still open: {run.service.db.jobs()}")


def test_drift_waits_for_recordings_then_retrains_on_them(
        run: Running, tmp_path: Path, service_drives: dict[str, Path]) -> None:
    trucks = Trucks(tmp_path / "trucks", run.url)
    before = run.client.push(service_drives["quarry"], "quarry")  # received before the drift
    _wait_jobs(run)
    trucks.drive("T02", "v1", 0.006)
    trucks.drive("T02", "v1", 0.03)  # one hostile drive moves the median to its neighbour
    trucks.drive("T03", "v1", 0.006)
    assert "drift.detected" not in _kinds(run)
    for truck in ("T02", "T03", "T02"):
        trucks.drive(truck, "v1", 0.02)
    kinds = _kinds(run)
    assert kinds.count("drift.detected") == 1 and "site.waiting" in kinds
    ev = next(e for e in run.service.db.events_since(0) if e.kind == "drift.detected")
    assert ev.subject["rule"] == "discrepancy" and ev.subject["median"] == pytest.approx(0.02)
    assert "> 0.01 rad" in ev.subject["why"]
    (drift,) = run.service.fleet.store.drifts("quarry")
    assert drift.state == "waiting"
    trucks.drive("T03", "v1", 0.02)  # drifting on: still one drift
    assert _kinds(run).count("drift.detected") == 1
    status = run.client.site("quarry")
    assert status.fleet is not None and status.fleet["drift"]["state"] == "waiting"

    after = run.client.push(service_drives["mud"], "quarry")  # the first one since the drift
    _wait_jobs(run)
    (retrain,) = run.service.db.jobs(kind="retrain")
    assert retrain.inputs["trigger"] == "drift" and retrain.inputs["drift"] == drift.id
    rec = run.service.db.recording(after.recording.id)
    old = run.service.db.recording(before.recording.id)
    assert rec is not None and old is not None
    assert retrain.inputs["datasets"] == [rec.dataset] != [old.dataset]
    (drift,) = run.service.fleet.store.drifts("quarry")
    assert drift.state == "closed" and drift.job == retrain.id
    assert retrain.state == "succeeded", retrain.error
    # the candidate passed the gate (margin 0 against a model of synthetic data): a canary
    rollout = run.service.fleet.store.active("quarry")
    assert rollout is not None and rollout.job == retrain.id and rollout.trucks == ["T01"]
    assert run.service.registry.aliases()["site-quarry"] == 1  # not moved yet
    assert run.service.registry.aliases()["site-quarry-canary"] == int(rollout.candidate[1:])
    assert "rollout.started" in _kinds(run)


def _rollout(run: Running, version: str) -> int:
    import http.client
    from urllib.parse import urlsplit

    parts = urlsplit(run.url)
    conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=30)
    conn.request("POST", "/v1/rollouts", body=json.dumps(
        {"site": "quarry", "version": version, "who": "lead"}),
        headers={"Authorization": f"Bearer {ADMIN_TOKEN}"})
    res = conn.getresponse()
    doc = json.loads(res.read())
    assert res.status == 201, doc
    return int(doc["id"])


def test_a_canary_goes_to_its_trucks_only_and_is_judged_by_its_figures(
        run: Running, tmp_path: Path) -> None:
    trucks = Trucks(tmp_path / "trucks", run.url)
    first = _rollout(run, "v2")
    for truck, want in (("T01", "v2"), ("T02", "v1"), ("T09", "v1")):
        rt = SideslipRuntime.from_registry(run.url, "site-quarry", truck=truck,
                                           token=ADMIN_TOKEN, cache=tmp_path / truck)
        assert rt.version == want
    assert SideslipRuntime.from_registry(run.url, "site-quarry", token=ADMIN_TOKEN
                                         ).version == "v1"
    with pytest.raises(ConfigError, match="active already"):
        run.service.fleet.start("quarry", "v3", None, who="lead")
    trucks.drive("T02", "v1", 0.02)
    trucks.drive("T01", "v2", 0.005)
    assert run.service.fleet.store.rollout(first).state == "active"  # 1 of 2 canary drives
    trucks.drive("T01", "v2", 0.006)
    r = run.service.fleet.store.rollout(first)
    assert r.state == "promoted", r
    assert r.figures["canary"] == pytest.approx(0.0055)
    assert r.figures["incumbent"] == pytest.approx(0.02)
    assert run.service.registry.aliases()["site-quarry"] == 2
    move = run.service.registry.alias_history("site-quarry")[-1]
    assert move.to_version == 2 and "rollout 1 promoted" in move.who
    assert "canary discrepancy_rms_rad 0.0055 vs incumbent 0.02" in move.who
    # the canary ended: every truck resolves site-quarry as it is
    assert SideslipRuntime.from_registry(run.url, "site-quarry", truck="T01",
                                         token=ADMIN_TOKEN).version == "v2"

    worse = _rollout(run, "v3")
    trucks.drive("T01", "v3", 0.03)
    trucks.drive("T01", "v3", 0.04)
    r = run.service.fleet.store.rollout(worse)
    assert r.state == "rolled_back" and r.figures["change_pct"] > 0
    assert run.service.registry.aliases()["site-quarry"] == 2  # untouched
    assert run.service.registry.aliases()["site-quarry-canary"] == 2  # back to the incumbent
    back = run.service.registry.alias_history("site-quarry-canary")[-1]
    assert "rolled back" in back.who and "canary discrepancy_rms_rad 0.035" in back.who
    kinds = _kinds(run)
    assert kinds.count("rollout.promoted") == 1 and kinds.count("rollout.rolled_back") == 1

    stopped = _rollout(run, "v3")
    assert run.service.fleet.stop(stopped, who="lead").state == "stopped"
    forced = _rollout(run, "v1")
    r = run.service.fleet.promote(forced, who="lead")
    assert r.state == "promoted" and run.service.registry.aliases()["site-quarry"] == 1
    assert "forced" in run.service.registry.alias_history("site-quarry")[-1].who
    with pytest.raises(ConfigError, match="promoted already"):
        run.service.fleet.stop(forced, who="lead")
    shown = run.client.site("quarry").fleet
    assert shown is not None and shown["rollout"]["id"] == forced
