"""Failure paths of the CLI: exit 2 with one line naming the place, exit 130 with
`error: interrupted` on Ctrl-C, nothing half-written or registered."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest

import cli_runner
from cli_runner import Result, run


def one_line_error(proc: Result) -> str:
    assert proc.code == 2, (proc.code, proc.stderr[-1500:])
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    return lines[0]


@pytest.mark.parametrize(("args", "expect"), [
    (("simulate", "--duration", "inf", "--out", "x.mcap"), "--duration"),
    (("simulate", "--duration", "nan", "--out", "x.mcap"), "--duration"),
    (("evaluate", "--controllers", ",", "--duration", "5"), "--controllers names none"),
    (("evaluate", "--controllers", "kinematic", "--duration", "inf"), "--duration"),
])
def test_bad_values_are_one_line(tmp_path: Path, args: tuple[str, ...], expect: str) -> None:
    assert expect in one_line_error(run(*args, home=tmp_path, cwd=tmp_path))


def test_too_long_an_output_name_is_one_line(tmp_path: Path) -> None:
    out = tmp_path / ("a" * 300 + ".mcap")
    line = one_line_error(run("simulate", "--duration", "5", "--out", str(out), home=tmp_path))
    assert "File name too long" in line


def test_a_full_disk_is_one_line_and_leaves_no_file(tmp_path: Path) -> None:
    def limit() -> None:  # files may not grow beyond 100 kB: what a full disk does
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, 100_000))

    out = tmp_path / "out"
    proc = run("simulate", "--duration", "60", "--out", str(out / "x.mcap"), home=tmp_path,
               process=True, preexec_fn=limit)  # the limit is the process's
    assert "File too large" in one_line_error(proc)
    assert list(out.iterdir()) == []


def test_closed_stdout_fails_before_any_work(tmp_path: Path) -> None:
    proc = cli_runner.start("models", "list", home=tmp_path, stdout=subprocess.DEVNULL,
                            preexec_fn=lambda: os.close(1))  # the process's own fd 1
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2
    assert "stdout is closed" in err
    assert not (tmp_path / "registry").exists()


def test_ctrl_c_prints_interrupted_exits_130_and_leaves_no_output(tmp_path: Path) -> None:
    out = tmp_path / "long.mcap"
    proc = cli_runner.start("simulate", "--duration", "20000", "--out", str(out), home=tmp_path,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(8.0)  # imports and numba's cache load, then the simulation runs
    assert proc.poll() is None
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    # promptly (a simulation step is milliseconds; 5 s leaves room for a loaded machine's
    # scheduling, measured 1.3 s at load 10), not after the 20000 s drive
    assert time.monotonic() - sent < 5.0
    assert proc.returncode == 130
    assert err.strip().splitlines()[-1] == "error: interrupted"
    assert list(tmp_path.iterdir()) == []


def test_datasets_verify_reports_a_changed_file(cli_drives: dict[str, Any],
                                               tmp_path: Path) -> None:
    home = cli_runner.copy_home(cli_drives["home"], tmp_path / "home")
    ok = cli_runner.run_json("datasets", "verify", home=home)
    assert ok == {"ok": True, "checked": len(cli_drives["ids"]), "problems": []}
    changed = cli_drives["ingests"]["haul"]
    data = home / Path(changed["dataset"]).relative_to(cli_drives["home"]) / "data.parquet"
    raw = bytearray(data.read_bytes())
    raw[100:300] = bytes(200)
    data.write_bytes(bytes(raw))
    report: dict[str, Any] = run("datasets", "verify", "--json", home=home, expect=2).json()
    assert not report["ok"] and report["checked"] == len(cli_drives["ids"])
    assert len(report["problems"]) == 1 and str(data) in report["problems"][0], report
    train = run("train", "--data", changed["id"], home=home)
    assert "was changed or cut" in one_line_error(train)


def test_json_errors_are_one_json_object_on_stdout(tmp_path: Path) -> None:
    proc = run("train", "--data", "nowhere", "--json", home=tmp_path, expect=2)
    assert proc.json() == {
        "error": f"nowhere: no dataset folder (nor id under {tmp_path / 'datasets'})",
        "exit_code": 2}
    usage = run("simulate", "--bogus", "--json", home=tmp_path, expect=2)
    assert "No such option" in usage.json()["error"]


def test_data_takes_several_values_after_one_flag(tmp_path: Path) -> None:
    proc = run("train", "--data", "first", "second", "--json", home=tmp_path)
    assert "first: no dataset folder" in proc.json()["error"]  # not "extra args"


def test_version() -> None:
    import adt

    proc = run("--version", expect=0)
    assert proc.stdout.strip() == f"adt {adt.__version__}"


def test_long_commands_name_their_stages_without_a_terminal(tmp_path: Path) -> None:
    proc = run("evaluate", "--controllers", "kinematic,kinematic-slip", "--duration", "3",
               "--out", str(tmp_path / "r"), home=tmp_path, expect=0)
    assert "closed loop of kinematic (1 of 2)" in proc.stderr
    assert "closed loop of kinematic-slip (2 of 2, about" in proc.stderr
    quiet = run("evaluate", "--controllers", "kinematic", "--duration", "3", "--json",
                "--out", str(tmp_path / "q"), home=tmp_path)
    assert "closed loop of" not in quiet.stderr  # --json: stderr stays quiet


def test_help_reads_cleanly() -> None:
    def helptext(*args: str) -> str:
        return run(*args, "--help", env={"COLUMNS": "100"}, expect=0).stdout

    train = helptext("train")
    assert "<bool>" not in train and "(default: 0.3 s)" in train
    assert "GpSettings" not in train
    retrain = helptext("retrain")
    prose = retrain.split("Example:")[0]
    assert all("  " not in line.strip() for line in prose.splitlines())  # no stray spaces
    ingest = helptext("ingest")
    assert "Usage: adt ingest [OPTIONS] {FILE}..." in ingest
    assert "\n    adt ingest haul.mcap" in ingest  # example lines kept apart
    assert "{ref}" not in helptext("models", "alias")


@pytest.mark.parametrize("value", ["1e12", "nan"])
def test_an_absurd_lever_arm_is_one_line(tmp_path: Path, value: str) -> None:
    site = tmp_path / "site.toml"
    site.write_text(f'extends = "default"\n[gnss]\nlever_arm_x = {value}\n')
    line = one_line_error(run("ingest", str(tmp_path / "x.mcap"), "--site-file", str(site),
                              home=tmp_path))
    assert str(site) in line and "gnss.lever_arm_x" in line


def test_no_controllers_is_one_line(tmp_path: Path) -> None:
    assert "--controllers names none" in one_line_error(
        run("evaluate", "--controllers", "", "--duration", "5", home=tmp_path, cwd=tmp_path))
