"""The CLI end to end on short drives: simulate, ingest, train, validate, evaluate, models,
retrain (promoted on a new site's data, refused on a tiny dataset), and the error path."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ADT = [sys.executable, "-c", "from adt.cli.main import main; main()"]


def adt(*args: str, home: Path, expect: int = 0, env_columns: int | None = None
        ) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "ADT_HOME": str(home)}
    if env_columns is not None:
        env["COLUMNS"] = str(env_columns)
    env.pop("ADT_REGISTRY", None)
    proc = subprocess.run([*ADT, *args], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == expect, (args, proc.returncode, proc.stderr[-2000:])
    return proc


def adt_json(*args: str, home: Path) -> dict[str, Any]:
    out = adt(*args, "--json", home=home).stdout
    return json.loads(out)  # one JSON object on stdout, nothing else


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    home = tmp_path_factory.mktemp("adt-home")
    sims = {
        "haul": ("--track", "haul-road", "--duration", "150", "--seed", "0"),
        "soft": ("--track", "haul-road", "--duration", "150", "--seed", "5",
                 "--site", "soft-ground"),
        "tiny": ("--track", "haul-road", "--duration", "20", "--seed", "6",
                 "--site", "soft-ground"),
    }
    ids = {}
    for name, args in sims.items():
        out = home / f"{name}.mcap"
        sim = adt_json("simulate", *args, "--out", str(out), home=home)
        assert sim["out"] == str(out) and sim["messages"] > 0 and sim["alpha_max_deg"] > 0
        ing = adt_json("ingest", str(out), home=home)
        assert ing["rows"] > 0 and ing["rejected"] == [] and Path(ing["dataset"]).is_dir()
        ids[name] = ing["id"]
    tr = adt_json("train", "--data", ids["haul"], "--max-points", "500", "--alias",
                  "production", "--description", "haul-road baseline", "--tag", "stage=ci",
                  home=home)
    return {"home": home, "ids": ids, "train": tr}


def test_train_validate_models(workspace: dict[str, Any]) -> None:
    home, ids, tr = workspace["home"], workspace["ids"], workspace["train"]
    assert tr["version"] == "v1" and tr["alias"] == "production"
    assert tr["metrics"]["alpha_mae_deg"] < tr["metrics"]["zero_alpha_mae_deg"]
    val = adt_json("validate", "--model", "production", "--data", ids["soft"], home=home)
    for key in ("alpha_mae_deg", "alpha_max_deg", "vy_err_mean_pct", "vy_err_max_pct"):
        assert isinstance(val[key], float)
    assert val["in_sample"] == []
    own = adt("validate", "--model", "v1", "--data", ids["haul"], "--json", home=home)
    assert json.loads(own.stdout)["in_sample"] == [ids["haul"]]
    assert "in-sample" in own.stderr
    assert Path(val["plots"][0]).parent != Path(json.loads(own.stdout)["plots"][0]).parent
    again = adt_json("train", "--data", ids["haul"], "--max-points", "500", home=home)
    assert again["version"] == "v1"  # the same data and settings: the same version
    listed = adt_json("models", "list", home=home)
    assert listed["models"][0]["version"] == "v1"
    meta = listed["models"][0]["metadata"]
    assert meta["description"] == "haul-road baseline" and meta["tags"] == {"stage": "ci"}
    table = adt("models", "list", home=home, env_columns=200).stdout
    assert "lag 0.3 s" in table and "paper" in table and "haul-road baseline" in table
    shown = adt("models", "show", "v1", home=home).stdout
    assert "sideslip lag [s]" in shown and "0.3" in shown
    assert "production" in listed["models"][0]["aliases"]


def test_evaluate_json_and_report(workspace: dict[str, Any]) -> None:
    home = workspace["home"]
    ev = adt_json("evaluate", "--model", "v1", "--track", "haul-road", "--laps", "0.3",
                  home=home)
    assert set(ev["controllers"]) == {"kinematic", "kinematic-slip", "graybox"}
    for m in ev["controllers"].values():
        for key in ("lat_err_max_m", "lat_err_mean_m", "lat_err_rms_m", "solve_ms_median",
                    "solve_ms_p99", "infeasible_steps"):
            assert key in m
        assert m["completed"]
    report = Path(ev["report"])
    assert (report / "metrics.json").is_file() and (report / "lateral_error.png").is_file()


def test_retrain_promotes_on_new_site_and_refuses_tiny_data(workspace: dict[str, Any]) -> None:
    home, ids = workspace["home"], workspace["ids"]
    good = adt_json("retrain", "--site", "soft-ground", "--data", ids["soft"], "--max-points",
                    "500", home=home)
    assert good["promoted"], good["reason"]
    assert good["baseline"] == "v1"
    cand, inc = good["metrics"]["candidate"], good["metrics"]["incumbent"]
    assert cand["alpha_mae_deg"] < inc["alpha_mae_deg"]
    bad = adt_json("retrain", "--site", "soft-ground", "--data", ids["tiny"], "--max-points",
                   "500", home=home)
    assert not bad["promoted"] and "not promoted" in bad["reason"]
    assert bad["baseline"] == good["version"]
    p = adt("retrain", "--site", "soft-ground", "--data", ids["soft"], "--margin", "-5",
            home=home, expect=2)
    assert "--margin" in p.stderr
    shown = adt_json("models", "show", "site-soft-ground", home=home)
    assert shown["model"]["version"] == good["version"]
    hist = adt_json("models", "history", "site-soft-ground", home=home)
    assert len(hist["history"]) == 1


def test_errors_are_one_line_and_exit_2(workspace: dict[str, Any], tmp_path: Path) -> None:
    home = workspace["home"]
    p = adt("evaluate", "--model", "v99", "--track", "haul-road", home=home, expect=2)
    assert p.stderr.strip().count("\n") == 0 and "v99" in p.stderr
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n0,0\n1,nan\n2,0\n")
    p = adt("evaluate", "--track", str(bad), "--controllers", "kinematic", home=home, expect=2)
    assert "bad.csv" in p.stderr and "Traceback" not in p.stderr
    p = adt("ingest", str(tmp_path / "missing.mcap"), home=home, expect=2)
    assert "missing.mcap" in p.stderr
    before = len(adt_json("models", "list", home=home)["models"])
    p = adt("train", "--data", workspace["ids"]["haul"], "--alias", "bad name!", home=home,
            expect=2)
    assert "bad name!" in p.stderr
    assert len(adt_json("models", "list", home=home)["models"]) == before  # none registered
    p = adt("simulate", "--duration", "5", "--can-log", str(tmp_path / "x.xyz"), "--out",
            str(tmp_path / "x.mcap"), home=home, expect=2)
    assert "x.xyz" in p.stderr and not (tmp_path / "x.mcap").exists()
    p = adt("simulate", "--duration", "5", "--driver", "robot", "--out",
            str(tmp_path / "y.mcap"), home=home, expect=2)
    assert "robot" in p.stderr and not (tmp_path / "y.mcap").exists()
    steady = adt_json("simulate", "--duration", "5", "--driver", "steady", "--out",
                      str(tmp_path / "y.mcap"), home=home)
    assert steady["driver"] == "steady" and (tmp_path / "y.mcap").exists()


def test_evaluate_adapt_registers_only_what_was_learnt(workspace: dict[str, Any]) -> None:
    """On soft ground the gate opens, the model learns and --register stores it with its
    lineage; on its own ground with truth feedback nothing is learnt and nothing stored."""
    home = workspace["home"]
    soft = adt_json("evaluate", "--model", "v1", "--controllers", "graybox", "--feedback",
                    "ekf", "--site", "soft-ground", "--laps", "0.6", "--adapt", "--register",
                    home=home)
    learnt = soft["adaptation"]["graybox"]
    assert 0 < learnt["labels_taken"] <= learnt["labels_seen"]
    assert learnt["support_points"] > 0
    version = soft["adapted_version"]
    shown = adt_json("models", "show", version, home=home)["model"]["metadata"]
    assert shown["parent_version"] == 1 and shown["labels"] == "online-ekf"
    assert shown["extra"]["drive"]["site"] == "soft-ground"
    own = adt("evaluate", "--model", "v1", "--controllers", "graybox", "--laps", "0.3",
              "--adapt", "--register", home=home)
    assert "not registered: nothing was learnt" in own.stdout
    assert "adapted graybox: 0 of" in own.stdout
    listed = adt_json("models", "list", home=home)
    assert [m["version"] for m in listed["models"]].count(version) == 1
    assert version == max((m["version"] for m in listed["models"]),
                          key=lambda v: int(v[1:]))  # no version after the adapted one
    # the adapted version goes through retrain's gate like any candidate, nothing trained
    gate = adt_json("retrain", "--site", "soft-ground", "--data", workspace["ids"]["soft"],
                    "--candidate", version, "--from", "v1", home=home)
    assert gate["version"] == version and gate["baseline"] == "v1"
    assert "alpha MAE" in gate["reason"] and "closed-loop RMS" in gate["reason"]
    after = adt_json("models", "list", home=home)
    assert len(after["models"]) == len(listed["models"])  # no new version
    aliases = {m["version"]: m["aliases"] for m in after["models"]}
    assert ("site-soft-ground" in aliases[version]) == gate["promoted"]
    same = adt("retrain", "--site", "soft-ground", "--data", workspace["ids"]["soft"],
               "--candidate", "v1", "--from", "v1", home=home, expect=2)
    assert "is the incumbent itself" in same.stderr


def test_evaluate_adapt_never_registers_a_diverged_drive(workspace: dict[str, Any]) -> None:
    """On ice (mu 0.12) the EKF-fed gray-box loop diverges: the labels it made there are
    partly refused (beyond 15 deg) and --register stores nothing, saying why (issue 24)."""
    home = workspace["home"]
    (home / "sites").mkdir(exist_ok=True)
    (home / "sites" / "ice.toml").write_text('name = "ice"\nextends = "default"\n'
                                             "[ground]\nmu = 0.12\n")
    before = adt_json("models", "list", home=home)["models"]
    ice = adt_json("evaluate", "--model", "v1", "--controllers", "graybox", "--feedback",
                   "ekf", "--site", "ice", "--laps", "0.5", "--adapt", "--register", home=home)
    assert ice["controllers"]["graybox"]["diverged"]
    assert ice["adapted_version"] is None and "diverged" in ice["not_registered"]
    learnt = ice["adaptation"]["graybox"]
    assert learnt["labels_refused"]["alpha_bound"] > 0
    assert adt_json("models", "list", home=home)["models"] == before
    heavy = home / "sites" / "heavy.toml"
    heavy.write_text('name = "heavy"\nextends = "default"\n[vehicle]\nm2 = 1e30\n')
    p = adt("evaluate", "--model", "v1", "--controllers", "graybox", "--site", "heavy",
            home=home, expect=2)
    assert "heavy.toml" in p.stderr and "vehicle.m2" in p.stderr
    assert p.stderr.strip().count("\n") == 0


def test_models_show_tells_an_adapted_version_apart(workspace: dict[str, Any]) -> None:
    home = workspace["home"]
    soft = adt_json("evaluate", "--model", "v1", "--controllers", "graybox", "--feedback",
                    "ekf", "--site", "soft-ground", "--laps", "0.6", "--adapt", "--register",
                    home=home)
    listed = adt_json("models", "list", home=home)["models"]
    again = [m["version"] for m in listed if m["metadata"].get("labels") == "online-ekf"]
    assert again == [soft["adapted_version"]]  # the same drive again: the same version
    shown = adt("models", "show", soft["adapted_version"], home=home, env_columns=200).stdout
    assert "labels learnt" in shown and "points added to v1" in shown
    assert "adapted on" in shown and "soft-ground" in shown
    assert "sideslip lag [s]" in shown and "0.3" in shown  # the parent's settings
    assert "within" in shown  # the domain, carried over from the parent
