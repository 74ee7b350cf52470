"""`adt fleet simulate` against a served training service (127.0.0.1, a free port): a tiny
fleet (2 trucks at one site, 3 days of 2 short drives, the ground soft from day 2) whose
drift the service notices from the trucks' telemetry, retrains on the day's recordings and
puts on the canary; the JSON's shape, and the drives as functions of their tasks alone."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

import cli_runner
from adt.fleetsim.settings import FleetSettings, parse_change
from adt.fleetsim.truck import DriveOutcome, DriveTask, drive
from adt.parallel import LocalExecutor
from service_home import ADMIN_TOKEN, Running, make_home, running_service

ARGS = ("--trucks", "2", "--sites", "A", "--days", "3", "--change", "A:soft-ground@2",
        "--seed", "3", "--drives-per-day", "2", "--drive-seconds", "10",
        "--record-seconds", "30", "--bootstrap-seconds", "40", "--gate-laps", "0.05",
        "--jobs", "2")


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Running, Any]]:
    """The service, and the JSON of one simulated run against it."""
    home = make_home(tmp_path_factory.mktemp("fleet"))
    ex = LocalExecutor(2)
    try:
        with running_service(home, ex) as r:
            res = cli_runner.run("fleet", "simulate", *ARGS, "--registry", r.url, "--home",
                                 str(home), "--json", env={"ADT_REGISTRY_TOKEN": ADMIN_TOKEN},
                                 expect=0)
            yield r, res.json()
    finally:
        ex.close()


def test_the_timeline_shows_the_drift_its_retrain_and_the_canary(
        fleet: tuple[Running, Any]) -> None:
    run, doc = fleet
    assert doc["trucks"] == {"T01": "a", "T02": "a"}
    assert doc["canary_trucks"] == {"a": ["T01"]}
    kinds = [(e["day"], e["kind"]) for e in doc["timeline"]]
    assert kinds[:2] == [(0, "alias.moved"), (0, "retrain.decided")]  # the first model
    assert (2, "ground.changed") in kinds
    drift = next(e for e in doc["timeline"] if e["kind"] == "drift.detected")
    assert drift["day"] == 2 and drift["subject"]["rule"] == "discrepancy"
    assert drift["subject"]["median"] > 0.01  # the policy's threshold [rad]
    assert not any(k == "drift.detected" for d, k in kinds if d < 2)
    retrain = next(e for e in doc["timeline"] if e["kind"] == "retrain.triggered")
    assert retrain["day"] == 2 and retrain["round"] is None
    assert retrain["subject"]["trigger"] == "drift" and retrain["subject"]["datasets"] == 2
    started = next(e for e in doc["timeline"] if e["kind"] == "rollout.started")
    assert started["day"] == 2 and started["subject"]["trucks"] == ["T01"]
    # the service's own record agrees with what the timeline shows
    events = [e.kind for e in run.service.db.events_since(0) if e.site == "a"]
    assert events.count("drift.detected") == 1 and "rollout.started" in events
    # day 3: the canary truck ran the candidate, the other the incumbent until a decision
    day3 = [d for d in doc["drives"] if d["day"] == 3]
    cand = started["subject"]["candidate"]
    assert {d["version"] for d in day3 if d["truck"] == "T01"} == {cand}
    ended = [e for e in doc["timeline"] if e["kind"] in ("rollout.promoted",
                                                         "rollout.rolled_back")]
    if not ended:
        assert {d["version"] for d in day3 if d["truck"] == "T02"} == {"v1"}


def test_the_table_has_a_row_per_site_and_day_with_the_tracking_error(
        fleet: tuple[Running, Any]) -> None:
    _, doc = fleet
    rows = doc["table"]
    assert [(r["site"], r["day"], r["ground"]) for r in rows] == [
        ("a", 1, "default"), ("a", 2, "soft-ground"), ("a", 3, "soft-ground")]
    for r in rows:
        assert r["drives"] == 4 and sum(r["versions"].values()) == 4
        assert 0 < r["lat_err_mean_m"] <= r["lat_err_rms_m"] < 1.0
    assert rows[0]["versions"] == {"v1": 4}
    # soft ground: the model's labels disagree more than on the ground it was made on
    assert rows[1]["discrepancy_rms_rad"] > 1.5 * rows[0]["discrepancy_rms_rad"]
    assert len(doc["drives"]) == 12 and all(d["completed"] for d in doc["drives"])


def test_a_drive_is_a_function_of_its_task(fleet: tuple[Running, Any],
                                           tmp_path: Path) -> None:
    """Driven again here, in this process, with a fresh cache: the same figures bit for bit
    (the run is deterministic for a seed: what a drive is depends on its task alone)."""
    run, doc = fleet
    settings = FleetSettings.model_validate(doc["settings"])
    assert settings.changes == [parse_change("A:soft-ground@2")]
    seen = DriveOutcome.model_validate(
        next(d for d in doc["drives"] if (d["truck"], d["day"], d["round"]) == ("T02", 1, 2)))
    assert seen.version == "v1"
    run.service.registry.set_alias("v1", "site-a", who="test: the day-1 model again")
    seed = settings.seed  # the seed of (day 1, round 2, the second truck) as the run has it
    for p in (1, 2, 1):
        seed = (seed * 1_000_003 + p) % (2**31 - 1)
    again = drive(DriveTask(truck="T02", site="a", day=1, round=2, ground="default",
                            sites_dir=str(run.home / "sites"), url=run.url,
                            token=ADMIN_TOKEN, folder=str(tmp_path / "T02"),
                            settings=settings, seed=seed))
    keep = ("version", "lat_err_rms_m", "lat_err_mean_m", "discrepancy_rms_rad",
            "outside_share", "labels", "labels_learnable", "sim_s", "completed")
    assert {k: getattr(again, k) for k in keep} == {k: getattr(seen, k) for k in keep}


def test_bad_input_is_one_line_and_exit_2(tmp_path: Path) -> None:
    for args, needle in (
            (("--change", "A-soft@2"), "SITE:GROUND@DAY"),
            (("--change", "C:soft-ground@2"), "site 'c'"),
            (("--change", "A:soft-ground@9"), "day 9"),
            (("--sites", "A,A"), "named twice")):
        res = cli_runner.run("fleet", "simulate", "--registry", "http://127.0.0.1:9",
                             "--sites", "A,B", "--days", "3", *args, home=tmp_path, expect=2)
        assert needle in res.stderr and res.stderr.strip().count("\n") == 0, res.stderr
