"""`adt fleet simulate --worse-candidate` against a served service: the drifting site's
retrained candidate, its alpha tripled, goes on the canary by an admin's act; the canary's
telemetry rolls it back, and no truck outside the canary ever runs it (2 trucks, soft ground
from day 1, 2 days of two 10 s drives)."""

from __future__ import annotations

from pathlib import Path

import cli_runner
from adt.parallel import LocalExecutor
from service_home import ADMIN_TOKEN, make_home, running_service


def test_a_worse_canary_is_rolled_back_and_runs_on_canary_trucks_only(tmp_path: Path) -> None:
    home = make_home(tmp_path)
    with LocalExecutor(2) as ex, running_service(home, ex) as run:
        doc = cli_runner.run(
            "fleet", "simulate", "--trucks", "2", "--sites", "A", "--days", "2",
            "--change", "A:soft-ground@1", "--worse-candidate", "--seed", "1",
            "--drives-per-day", "2", "--drive-seconds", "10", "--record-seconds", "30",
            "--bootstrap-seconds", "40", "--gate-laps", "0.05", "--registry", run.url,
            "--home", str(home), "--json", env={"ADT_REGISTRY_TOKEN": ADMIN_TOKEN},
            expect=0).json()
        worse = doc["worse_version"]
        assert worse is not None
        kinds = [(e["day"], e["kind"]) for e in doc["timeline"]]
        assert (1, "drift.detected") in kinds and (1, "worse.registered") in kinds
        assert (2, "rollout.rolled_back") in kinds and (2, "rollout.promoted") not in kinds
        ran = [d for d in doc["drives"] if d["version"] == worse]
        assert ran and {d["truck"] for d in ran} <= set(doc["canary_trucks"]["a"]) == {"T01"}
        assert doc["aliases"]["site-a"] == 1 and doc["aliases"]["site-a-canary"] == 1
        back = run.service.registry.alias_history("site-a-canary")[-1]
        assert back.to_version == 1 and "rolled back" in back.who
        (r,) = run.service.fleet.store.rollouts(site="a")
        assert r.state == "rolled_back" and r.figures["change_pct"] > 10
