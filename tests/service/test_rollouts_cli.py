"""`adt rollouts list|show|start|stop|promote` over a running service's API (its server on
127.0.0.1 and a free port): what an admin sees and does, and what a token without the admin
role may not do."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

import cli_runner
from adt.gp_training import GpSettings, SideslipGP
from adt.gp_training.synthetic import synthetic_dataset
from adt.parallel import LocalExecutor
from adt.registry import ModelMetadata
from service_home import ADMIN_TOKEN, READ_TOKEN, Running, make_home, running_service

POLICY = ("[retraining]\nmin_new_minutes = 525600\nlaps = 0.2\n"
          'canary_trucks = ["T01"]\ncanary_drives = 2\ncanary_margin_pct = 10\n')


@pytest.fixture
def run(tmp_path: Path) -> Iterator[Running]:
    home = make_home(tmp_path)
    (home / "sites" / "quarry.toml").write_text(
        'extends = "default"\nname = "quarry"\n' + POLICY)
    ex = LocalExecutor(1)
    try:
        with running_service(home, ex) as r:
            meta = ModelMetadata(method="exact", labels="truth", site="quarry", git_commit=None)
            for seed in (1, 2, 3):
                gp = SideslipGP(GpSettings(max_points=60, seed=seed))
                r.service.registry.register(
                    gp.fit(synthetic_dataset(500, seed=seed)).export().to_bytes(), meta)
            r.service.registry.set_alias("v1", "site-quarry", who="test")
            yield r
    finally:
        ex.close()


def _adt(run: Running, *args: str, token: str = ADMIN_TOKEN, expect: int = 0
         ) -> cli_runner.Result:
    return cli_runner.run(*args, "--registry", run.url, home=run.home,
                          env={"ADT_REGISTRY_TOKEN": token}, expect=expect)


def test_an_admin_starts_lists_shows_stops_and_promotes_rollouts(run: Running) -> None:
    started = _adt(run, "rollouts", "start", "--site", "quarry", "--version", "v2",
                   "--who", "lead", "--json").json()
    assert started["state"] == "active" and started["candidate"] == "v2"
    assert started["trucks"] == ["T01"] and started["incumbent"] == "v1"
    assert run.service.registry.aliases()["site-quarry-canary"] == 2

    listed = _adt(run, "rollouts", "list", "--json").json()["rollouts"]
    assert [(r["id"], r["state"]) for r in listed] == [(started["id"], "active")]
    text = _adt(run, "rollouts", "list").stdout
    assert text.split() == [str(started["id"]), "quarry", "active", "v2", "(incumbent",
                            "v1)", "T01", "0", "of", "2", "canary", "drives"], text
    shown = _adt(run, "rollouts", "show", str(started["id"]), "--json").json()
    assert shown["id"] == started["id"] and shown["canary_alias"] == "site-quarry-canary"

    # a reader may look but not act
    assert _adt(run, "rollouts", "list", "--json", token=READ_TOKEN).json()["rollouts"]
    refused = _adt(run, "rollouts", "stop", str(started["id"]), token=READ_TOKEN, expect=2)
    assert refused.stderr.strip().count("\n") == 0 and "admin" in refused.stderr
    assert run.service.fleet.store.rollout(started["id"]).state == "active"

    stopped = _adt(run, "rollouts", "stop", str(started["id"]), "--json").json()
    assert stopped["state"] == "stopped"
    assert run.service.registry.aliases()["site-quarry"] == 1
    assert run.service.registry.aliases()["site-quarry-canary"] == 1  # back to the incumbent

    second = _adt(run, "rollouts", "start", "--site", "quarry", "--version", "v3",
                  "--truck", "T05", "--json").json()
    assert second["trucks"] == ["T05"]
    promoted = _adt(run, "rollouts", "promote", str(second["id"]), "--who", "lead",
                    "--json").json()
    assert promoted["state"] == "promoted"
    assert run.service.registry.aliases()["site-quarry"] == 3
    assert "forced" in run.service.registry.alias_history("site-quarry")[-1].who

    states = _adt(run, "rollouts", "list", "--site", "quarry", "--json").json()["rollouts"]
    assert [r["state"] for r in states] == ["stopped", "promoted"]
    only = _adt(run, "rollouts", "list", "--state", "promoted", "--json").json()["rollouts"]
    assert [r["id"] for r in only] == [second["id"]]

    again = _adt(run, "rollouts", "stop", str(second["id"]), expect=2)
    assert "promoted already" in again.stderr
    missing = _adt(run, "rollouts", "show", "99", expect=2)
    assert "99" in missing.stderr
    bad = _adt(run, "rollouts", "list", "--state", "sideways", expect=2)
    assert "--state sideways" in bad.stderr
