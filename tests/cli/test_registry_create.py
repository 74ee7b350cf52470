"""A mistyped registry path is refused: a write command (train, retrain) or
`adt serve` given a --registry (or $ADT_REGISTRY) where no registry is refuses in one line and
exit 2 before any work, and creates nothing; the home's own registry and --create start one.
`adt serve` stops on Ctrl-C or SIGTERM with exit 0 and no error object (item 8), and its
start-up line is one line whatever the terminal's width."""

from __future__ import annotations

import json
import signal
import subprocess
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest

import cli_runner


@pytest.fixture
def adt() -> Any:
    """Run `adt ARGS --home HOME` (in this process, ``env`` added to the environment):
    (exit code, stdout, stderr)."""
    def run(*args: str, home: Path, env: dict[str, str] | None = None) -> tuple[int, str, str]:
        code, out, err = cli_runner.run(*args, "--home", str(home), env=env)
        return code, out, err

    return run


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A dataset of 40 s of haul-road on the default site."""
    from adt.pipeline import ingest
    from adt.pipeline.site import load_site
    from adt.simulator.mcap_writer import write_recording_mcap
    from adt.simulator.recording import simulate_drive
    from adt.tracks.files import load_track
    from adt.workflows.executor import LocalExecutor

    root = tmp_path_factory.mktemp("drive")
    rec = simulate_drive(load_track("haul-road", seed=1, length=400.0), 40.0, seed=1)
    write_recording_mcap(rec, root / "drive.mcap", site="default")
    res = ingest([str(root / "drive.mcap")], load_site(), executor=LocalExecutor(1),
                       out=root / "ds")
    assert res.dataset is not None
    return Path(res.dataset)


def _commands(data: Path) -> dict[str, list[str]]:
    return {
        "train": ["train", "--data", str(data), "--max-points", "200"],
        "retrain": ["retrain", "--site", "default", "--data", str(data), "--max-points", "200",
                    "--laps", "0.05"],
        "serve": ["serve", "--port", "0"],
    }


@pytest.mark.parametrize("command", ["train", "retrain", "serve"])
@pytest.mark.parametrize("where", ["missing", "empty folder", "file", "environment"])
def test_no_registry_there_is_refused_in_one_line(
    dataset: Path, tmp_path: Path, command: str, where: str, adt: Any
) -> None:
    home = tmp_path / "home"
    target = tmp_path / "regsitry"  # the typo the check is for
    args = _commands(dataset)[command]
    if where == "empty folder":
        target.mkdir()
    elif where == "file":
        target.write_text("not a registry")
    env = {"ADT_REGISTRY": str(target)} if where == "environment" else None
    if env is None:
        args = [*args, "--registry", str(target)]
    t0 = time.monotonic()
    code, out, err = adt(*args, "--json", home=home, env=env)
    assert code == 2, err
    what = {"missing": "no such folder", "environment": "no such folder",
            "empty folder": "the folder holds no registry index",
            "file": "a file, not a folder"}[where]
    line = (f"{target}: no model registry there ({what}); check --registry, or give --create "
            "to start a new one")
    assert err.splitlines() == [f"error: {line}"]
    assert json.loads(out) == {"error": line, "exit_code": 2}
    assert time.monotonic() - t0 < 30.0  # refused before any training (which takes minutes)
    assert not (target / "index.sqlite3").exists() and not (home / "registry").exists()
    assert target.exists() == (where in ("empty folder", "file"))


def test_create_starts_a_new_registry(dataset: Path, tmp_path: Path, adt: Any) -> None:
    home = tmp_path / "home"
    code, out, err = adt(*_commands(dataset)["train"], "--registry", str(tmp_path / "a"),
                         "--create", "--json", home=home)
    assert code == 0, err
    assert json.loads(out)["version"] == "v1"
    assert (tmp_path / "a" / "index.sqlite3").is_file()
    code, out, err = adt(*_commands(dataset)["retrain"], "--registry", str(tmp_path / "b"),
                         "--create", "--json", home=home)
    assert code == 0, err
    done = json.loads(out)
    assert done["version"] == "v1" and done["promoted"] and "no incumbent" in done["reason"]
    # the registry exists now: no --create needed, and the same data gives back v1
    code, out, err = adt(*_commands(dataset)["train"], "--registry", str(tmp_path / "a"),
                         "--json", home=home)
    assert code == 0 and json.loads(out)["version"] == "v1", err


def test_the_homes_own_registry_starts_without_create(
    dataset: Path, tmp_path: Path, adt: Any
) -> None:
    home = tmp_path / "home"
    code, _, err = adt(*_commands(dataset)["train"], "--json", home=home)
    assert code == 0, err
    assert (home / "registry" / "index.sqlite3").is_file()
    code, _, err = adt(*_commands(dataset)["train"], "--registry", str(home / "registry"),
                       "--json", home=home)
    assert code == 0, err


def _health(url: str, proc: subprocess.Popen[str]) -> dict[str, Any]:
    deadline = time.monotonic() + 60
    while True:
        try:
            with urllib.request.urlopen(url + "/v1/health", timeout=5) as r:
                return dict(json.loads(r.read()))
        except OSError:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "adt serve did not answer"
            time.sleep(0.05)


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM])
def test_serve_json_stops_cleanly_on_a_signal(tmp_path: Path, stop: signal.Signals) -> None:
    proc = cli_runner.start("serve", "--registry", str(tmp_path / "new"), "--create", "--port",
                            "0", "--json")
    assert proc.stdout is not None
    text = ""
    while True:  # the start-up object (indented JSON over several lines)
        line = proc.stdout.readline()
        assert line, proc.communicate()
        text += line
        try:
            info = json.loads(text)
            break
        except ValueError:
            continue
    assert info == {"url": info["url"], "registry": str(tmp_path / "new"), "read_only": True,
                    "service": False}
    assert _health(info["url"], proc) == {"status": "ok", "read_only": True}
    proc.send_signal(stop)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert out == ""  # no error object after the start-up one
    assert "error" not in err


def test_serve_start_up_line_is_one_line_and_ctrl_c_stops(tmp_path: Path) -> None:
    root = tmp_path / "a-registry-folder-with-a-name-long-enough-to-wrap-a-narrow-terminal"
    proc = cli_runner.start("serve", "--registry", str(root), "--create", "--port", "0",
                            env={"COLUMNS": "40"})
    assert proc.stderr is not None
    first = proc.stderr.readline().rstrip("\n")
    assert first.startswith(f"serving {root} at http://127.0.0.1:"), first
    assert first.endswith(" (read-only, open); Ctrl-C stops"), first
    url = first.split(" at ", 1)[1].split(" ", 1)[0]
    assert _health(url, proc)["status"] == "ok"
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert err.splitlines() == [f"stopped serving {root}"] and out == ""
