"""A careless user's day: a DBC with a wrong factor ingests with a warning and a failed
quality, --strict refuses it, training refuses it, and accepting the warnings still never
registers the absurd model it gives."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from adt.pipeline.can import default_dbc_path
from cli_runner import run, run_json


@pytest.fixture(scope="module")
def careless(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    home = tmp_path_factory.mktemp("careless")
    rec, blf = home / "d.mcap", home / "d.blf"
    run("simulate", "--duration", "150", "--out", str(rec), "--can-log", str(blf), "--quiet",
        home=home, expect=0)
    dbc = Path(default_dbc_path()).read_text()
    good = "SG_ WheelBasedVehicleSpeed : 8|16@1+ (0.00390625,0)"
    assert good in dbc
    wrong = home / "wrong.dbc"  # wheel speed x10: a plausible slip of a decimal
    wrong.write_text(dbc.replace(good, "SG_ WheelBasedVehicleSpeed : 8|16@1+ (0.0390625,0)"))
    ingested = run("ingest", str(blf), "--dbc", str(wrong), "--json", home=home)
    return {"home": home, "blf": blf, "wrong": wrong, "ingested": ingested}


def test_wrong_factor_warns_and_fails_quality(careless: dict[str, Any]) -> None:
    home, proc = careless["home"], careless["ingested"]
    assert proc.code == 0, proc.stderr
    assert "wheel speed is 10x the GNSS speed" in proc.stderr
    out = proc.json()
    meta = json.loads((Path(out["dataset"]) / "metadata.json").read_text())
    assert meta["quality"]["status"] == "fail"
    assert any("wheel-speed factor" in r for r in meta["quality"]["reasons"])
    strict = run("ingest", str(careless["blf"]), "--dbc", str(careless["wrong"]), "--strict",
                 "--out", str(home / "strict"), home=home, expect=2)
    assert "plausibility" in strict.stderr
    assert not (home / "strict").exists()


def test_training_refuses_and_never_registers_the_absurd_model(
    careless: dict[str, Any]
) -> None:
    home, ds = careless["home"], careless["ingested"].json()["id"]
    refused = run("train", "--data", ds, "--max-points", "300", home=home, expect=2)
    assert "failed its quality checks" in refused.stderr
    assert "--accept-quality-warnings" in refused.stderr
    forced = run("train", "--data", ds, "--max-points", "300", "--accept-quality-warnings",
                 home=home, expect=2)
    assert "no better than alpha = 0" in forced.stderr or "not registered" in forced.stderr
    listed = run_json("models", "list", home=home)
    assert listed["models"] == []
    assert not list((home / "runs").glob("train-*"))  # no run folder kept (none if no runs/)


def test_the_right_dbc_gives_a_trusted_dataset(careless: dict[str, Any]) -> None:
    home = careless["home"]
    proc = run("ingest", str(careless["blf"]), "--json", "--out", str(home / "good"),
               home=home, expect=0)
    assert "warning" not in proc.stderr
    meta = json.loads((home / "good" / "metadata.json").read_text())
    assert meta["quality"]["status"] == "ok" and meta["quality"]["reasons"] == []
