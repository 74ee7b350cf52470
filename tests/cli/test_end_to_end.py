"""The CLI end to end on short drives: simulate, ingest, train, validate, evaluate, models,
retrain (promoted on a new site's data, refused on a tiny dataset), and the error path.

The drives, datasets and v1 are built once per session (tests/conftest.py); each test that
writes works on its own copy of that workspace, so none depends on another's order."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from cli_runner import copy_home, run, run_json


@pytest.fixture
def workspace(cli_trained: dict[str, Any], tmp_path: Path) -> dict[str, Any]:
    """This test's own copy of the session's trained workspace."""
    return {**cli_trained, "home": copy_home(cli_trained["home"], tmp_path / "home")}


@pytest.fixture(scope="session")
def adapted(cli_trained: dict[str, Any], tmp_path_factory: pytest.TempPathFactory
            ) -> dict[str, Any]:
    """v1 adapted on soft ground (EKF labels, 0.6 laps) and registered, in a workspace of its
    own: ``home``, ``ids``, ``soft`` (evaluate's JSON)."""
    home = copy_home(cli_trained["home"], tmp_path_factory.mktemp("adt-adapted") / "home")
    soft = _adapt_on_soft_ground(home)
    return {"home": home, "ids": cli_trained["ids"], "soft": soft}


def _adapt_on_soft_ground(home: Path) -> Any:
    return run_json("evaluate", "--model", "v1", "--controllers", "graybox", "--feedback",
                    "ekf", "--site", "soft-ground", "--laps", "0.6", "--adapt", "--register",
                    home=home)


def test_simulate_and_ingest_report_what_they_wrote(cli_drives: dict[str, Any]) -> None:
    home = cli_drives["home"]
    for name, args in cli_drives["args"].items():
        sim, ing = cli_drives["sims"][name], cli_drives["ingests"][name]
        seconds = float(args[args.index("--duration") + 1])
        assert sim["out"] == str(home / f"{name}.mcap") and Path(sim["out"]).is_file()
        assert sim["messages"] > seconds  # every topic at >= 1 Hz, so more than 1 per second
        assert 0 < sim["alpha_max_deg"] < 15  # a sideslip, within the physical bound
        assert ing["rejected"] == [] and Path(ing["dataset"]).is_dir()
        assert Path(ing["dataset"]).name == ing["id"]
        # rows are a part of the drive at 10 Hz or more: between the seconds and 100 per s
        assert seconds <= ing["rows"] <= 100 * seconds, (name, ing["rows"])
    rows = {name: cli_drives["ingests"][name]["rows"] for name in cli_drives["args"]}
    assert rows["tiny"] < rows["soft"] and rows["tiny"] < rows["haul"]


def test_train_validate_models(workspace: dict[str, Any]) -> None:
    home, ids, tr = workspace["home"], workspace["ids"], workspace["train"]
    assert tr["version"] == "v1" and tr["alias"] == "production"
    assert 0 < tr["metrics"]["alpha_mae_deg"] < tr["metrics"]["zero_alpha_mae_deg"]
    val = run_json("validate", "--model", "production", "--data", ids["soft"], home=home)
    values = [val[k] for k in ("alpha_mae_deg", "alpha_max_deg", "vy_err_mean_pct",
                               "vy_err_max_pct")]
    assert all(math.isfinite(v) and v >= 0 for v in values), values
    assert 0 < val["alpha_mae_deg"] <= val["alpha_max_deg"] < 15
    assert val["vy_err_mean_pct"] <= val["vy_err_max_pct"]
    assert val["in_sample"] == []
    own = run("validate", "--model", "v1", "--data", ids["haul"], "--json", home=home,
              expect=0)
    assert own.json()["in_sample"] == [ids["haul"]]
    assert "in-sample" in own.stderr
    assert Path(val["plots"][0]).parent != Path(own.json()["plots"][0]).parent
    assert all(Path(p).is_file() for p in [*val["plots"], *own.json()["plots"]])
    again = run_json("train", "--data", ids["haul"], "--max-points", "500", home=home)
    assert again["version"] == "v1"  # the same data and settings: the same version
    listed = run_json("models", "list", home=home)
    assert [m["version"] for m in listed["models"]] == ["v1"]
    meta = listed["models"][0]["metadata"]
    assert meta["description"] == "haul-road baseline" and meta["tags"] == {"stage": "ci"}
    table = run("models", "list", home=home, env={"COLUMNS": "200"}, expect=0,
                process=True).stdout  # a terminal width: rich reads COLUMNS at import
    assert "lag 0.3 s" in table and "paper" in table and "haul-road baseline" in table
    shown = run("models", "show", "v1", home=home, expect=0).stdout
    assert "sideslip lag [s]" in shown and "0.3" in shown
    assert "production" in listed["models"][0]["aliases"]


def test_evaluate_json_and_report(workspace: dict[str, Any]) -> None:
    home = workspace["home"]
    ev = run_json("evaluate", "--model", "v1", "--track", "haul-road", "--laps", "0.3",
                  home=home)
    assert set(ev["controllers"]) == {"kinematic", "kinematic-slip", "graybox"}
    for name, m in ev["controllers"].items():
        assert m["completed"], name
        assert 0 <= m["lat_err_mean_m"] <= m["lat_err_rms_m"] <= m["lat_err_max_m"] < 2.0, m
        assert 0 < m["solve_ms_median"] <= m["solve_ms_p99"], m
        assert m["infeasible_steps"] == 0, m
    rms = {name: m["lat_err_rms_m"] for name, m in ev["controllers"].items()}
    # the paper's ordering: the sideslip taken into account tracks closer than without it
    assert rms["graybox"] < rms["kinematic"] and rms["kinematic-slip"] < rms["kinematic"], rms
    report = Path(ev["report"])
    assert (report / "lateral_error.png").is_file()
    stored = json.loads((report / "metrics.json").read_text())["controllers"]
    assert set(stored) == set(ev["controllers"])
    for name, m in ev["controllers"].items():  # the report holds the figures printed
        shared = set(m) & set(stored[name])
        assert {"lat_err_max_m", "lat_err_rms_m", "solve_ms_median"} <= shared, name
        assert {k: stored[name][k] for k in shared} == {k: m[k] for k in shared}, name


def test_retrain_promotes_on_new_site_and_refuses_tiny_data(workspace: dict[str, Any]) -> None:
    home, ids = workspace["home"], workspace["ids"]
    good = run_json("retrain", "--site", "soft-ground", "--data", ids["soft"], "--max-points",
                    "500", home=home)
    assert good["promoted"], good["reason"]
    assert good["baseline"] == "v1"
    cand, inc = good["metrics"]["candidate"], good["metrics"]["incumbent"]
    assert cand["alpha_mae_deg"] < inc["alpha_mae_deg"]
    bad = run_json("retrain", "--site", "soft-ground", "--data", ids["tiny"], "--max-points",
                   "500", home=home)
    assert not bad["promoted"] and "not promoted" in bad["reason"]
    assert bad["baseline"] == good["version"]
    p = run("retrain", "--site", "soft-ground", "--data", ids["soft"], "--margin", "-5",
            home=home, expect=2)
    assert "--margin" in p.stderr
    shown = run_json("models", "show", "site-soft-ground", home=home)
    assert shown["model"]["version"] == good["version"]
    hist = run_json("models", "history", "site-soft-ground", home=home)
    assert len(hist["history"]) == 1


def test_errors_are_one_line_and_exit_2(workspace: dict[str, Any], tmp_path: Path) -> None:
    home = workspace["home"]
    p = run("evaluate", "--model", "v99", "--track", "haul-road", home=home, expect=2)
    assert p.stderr.strip().count("\n") == 0 and "v99" in p.stderr
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n0,0\n1,nan\n2,0\n")
    p = run("evaluate", "--track", str(bad), "--controllers", "kinematic", home=home, expect=2)
    assert "bad.csv" in p.stderr and "Traceback" not in p.stderr
    p = run("ingest", str(tmp_path / "missing.mcap"), home=home, expect=2)
    assert "missing.mcap" in p.stderr
    before = len(run_json("models", "list", home=home)["models"])
    p = run("train", "--data", workspace["ids"]["haul"], "--alias", "bad name!", home=home,
            expect=2)
    assert "bad name!" in p.stderr
    assert len(run_json("models", "list", home=home)["models"]) == before  # none registered
    p = run("simulate", "--duration", "5", "--can-log", str(tmp_path / "x.xyz"), "--out",
            str(tmp_path / "x.mcap"), home=home, expect=2)
    assert "x.xyz" in p.stderr and not (tmp_path / "x.mcap").exists()
    p = run("simulate", "--duration", "5", "--driver", "robot", "--out",
            str(tmp_path / "y.mcap"), home=home, expect=2)
    assert "robot" in p.stderr and not (tmp_path / "y.mcap").exists()
    steady = run_json("simulate", "--duration", "5", "--driver", "steady", "--out",
                      str(tmp_path / "y.mcap"), home=home)
    assert steady["driver"] == "steady" and (tmp_path / "y.mcap").exists()


def test_evaluate_adapt_registers_only_what_was_learnt(adapted: dict[str, Any],
                                                       tmp_path: Path) -> None:
    """On soft ground the gate opens, the model learns and --register stores it with its
    lineage; on its own ground with truth feedback nothing is learnt and nothing stored."""
    home, soft = copy_home(adapted["home"], tmp_path / "home"), adapted["soft"]
    learnt = soft["adaptation"]["graybox"]
    assert 0 < learnt["labels_taken"] <= learnt["labels_seen"]
    assert 0 < learnt["support_points"] <= learnt["labels_taken"] + 500  # v1's <= 500 and more
    version = soft["adapted_version"]
    shown = run_json("models", "show", version, home=home)["model"]["metadata"]
    assert shown["parent_version"] == 1 and shown["labels"] == "online-ekf"
    assert shown["extra"]["drive"]["site"] == "soft-ground"
    own = run("evaluate", "--model", "v1", "--controllers", "graybox", "--laps", "0.3",
              "--adapt", "--register", home=home, expect=0)
    assert "not registered: nothing was learnt" in own.stdout
    assert "adapted graybox: 0 of" in own.stdout
    listed = run_json("models", "list", home=home)
    assert [m["version"] for m in listed["models"]].count(version) == 1
    assert version == max((m["version"] for m in listed["models"]),
                          key=lambda v: int(v[1:]))  # no version after the adapted one
    # the adapted version goes through retrain's gate like any candidate, nothing trained
    gate = run_json("retrain", "--site", "soft-ground", "--data", adapted["ids"]["soft"],
                    "--candidate", version, "--from", "v1", home=home)
    assert gate["version"] == version and gate["baseline"] == "v1"
    assert "alpha MAE" in gate["reason"] and "closed-loop RMS" in gate["reason"]
    after = run_json("models", "list", home=home)
    assert len(after["models"]) == len(listed["models"])  # no new version
    aliases = {m["version"]: m["aliases"] for m in after["models"]}
    assert ("site-soft-ground" in aliases[version]) == gate["promoted"]
    same = run("retrain", "--site", "soft-ground", "--data", adapted["ids"]["soft"],
               "--candidate", "v1", "--from", "v1", home=home, expect=2)
    assert "is the incumbent itself" in same.stderr


def test_evaluate_adapt_never_registers_a_diverged_drive(workspace: dict[str, Any]) -> None:
    """On ice (mu 0.12) the EKF-fed gray-box loop diverges: the labels it made there are
    partly refused (beyond 15 deg) and --register stores nothing, saying why."""
    home = workspace["home"]
    (home / "sites").mkdir(exist_ok=True)
    (home / "sites" / "ice.toml").write_text('name = "ice"\nextends = "default"\n'
                                             "[ground]\nmu = 0.12\n")
    before = run_json("models", "list", home=home)["models"]
    ice = run_json("evaluate", "--model", "v1", "--controllers", "graybox", "--feedback",
                   "ekf", "--site", "ice", "--laps", "0.5", "--adapt", "--register", home=home)
    assert ice["controllers"]["graybox"]["diverged"]
    assert ice["adapted_version"] is None and "diverged" in ice["not_registered"]
    learnt = ice["adaptation"]["graybox"]
    assert learnt["labels_refused"]["alpha_bound"] > 0
    assert run_json("models", "list", home=home)["models"] == before
    heavy = home / "sites" / "heavy.toml"
    heavy.write_text('name = "heavy"\nextends = "default"\n[vehicle]\nm2 = 1e30\n')
    p = run("evaluate", "--model", "v1", "--controllers", "graybox", "--site", "heavy",
            home=home, expect=2)
    assert "heavy.toml" in p.stderr and "vehicle.m2" in p.stderr
    assert p.stderr.strip().count("\n") == 0


def test_models_show_tells_an_adapted_version_apart(adapted: dict[str, Any],
                                                    tmp_path: Path) -> None:
    home = copy_home(adapted["home"], tmp_path / "home")
    again = _adapt_on_soft_ground(home)
    assert again["adapted_version"] == adapted["soft"]["adapted_version"]
    listed = run_json("models", "list", home=home)["models"]
    adapted_versions = [m["version"] for m in listed
                        if m["metadata"].get("labels") == "online-ekf"]
    assert adapted_versions == [again["adapted_version"]]  # the same drive: the same version
    shown = run("models", "show", again["adapted_version"], home=home,
                env={"COLUMNS": "200"}, expect=0).stdout
    assert "labels learnt" in shown and "points added to v1" in shown
    assert "adapted on" in shown and "soft-ground" in shown
    assert "sideslip lag [s]" in shown and "0.3" in shown  # the parent's settings
    assert "within" in shown  # the domain, carried over from the parent
