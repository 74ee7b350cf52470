"""Stops: SIGTERM is handled like SIGINT (exit 143, one line, temporary
files removed, no half output), and a stop after the result was printed never kills the
process by the signal (exit 0 or 130, not -2). Real ``adt`` processes (``cli_runner.start``),
real signals."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

import cli_runner


def _wait_for(cond: object, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():  # type: ignore[operator]
            return True
        time.sleep(0.01)
    return False


def test_sigterm_while_writing_an_mcap_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "big.mcap"
    proc = cli_runner.start("simulate", "--duration", "600", "--out", str(out), "--quiet",
                            "--home", str(tmp_path / "h"))
    try:
        assert _wait_for(lambda: any(tmp_path.glob(".tmp-*")), 90), "no temporary file seen"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    assert err.strip().splitlines() == ["error: terminated"]
    assert not list(tmp_path.glob(".tmp-*")) and not out.exists()


@pytest.fixture(scope="module")
def small_mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("stops")
    out = root / "drive.mcap"
    cli_runner.run("simulate", "--duration", "40", "--out", str(out), "--quiet", "--home",
                   str(root / "h"), expect=0)
    return out


def test_sigint_after_the_result_is_printed_is_never_a_kill(
    tmp_path: Path, small_mcap: Path
) -> None:
    """SIGINT over and over once ``wrote ...`` is on stderr: the process ends with its own
    code (0, or 130 when the stop came before the command returned), never by the signal."""
    proc = cli_runner.start("ingest", str(small_mcap), "--home", str(tmp_path / "h"))
    assert proc.stderr is not None
    lines = []
    try:
        for line in proc.stderr:
            lines.append(line)
            if line.startswith("wrote "):
                break
        assert lines and lines[-1].startswith("wrote "), "".join(lines)
        while proc.poll() is None:
            os.kill(proc.pid, signal.SIGINT)
            time.sleep(0.002)
        rest = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=30)
    assert proc.returncode in (0, 130), (proc.returncode, rest)
    assert "Traceback" not in rest


def _evaluate(tmp_path: Path, mcap: Path) -> list[str]:
    return ["evaluate", "--controllers", "kinematic", "--duration", "20", "--out",
            str(tmp_path / "rep"), "--mcap", str(mcap), "--home", str(tmp_path / "h"),
            "--quiet"]


def test_sigint_late_in_evaluate_mcap_leaves_a_whole_run_or_nothing(tmp_path: Path) -> None:
    """SIGINT as soon as the report folder is in place (before or while the MCAP is
    written): both outputs are there, or neither."""
    mcap = tmp_path / "run.mcap"
    report = tmp_path / "rep"
    proc = cli_runner.start(*_evaluate(tmp_path, mcap))
    try:
        assert _wait_for(lambda: report.exists() or proc.poll() is not None, 120)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode in (0, 130), err
    assert report.exists() == mcap.exists(), (proc.returncode, err)
    assert not list(tmp_path.glob(".tmp-*"))


def test_evaluate_mcap_on_a_full_disk_removes_the_report(tmp_path: Path) -> None:
    disk = tmp_path / "disk"
    disk.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(disk)],
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {done.stderr.strip()}")
    try:
        mcap = disk / "run.mcap"
        run = cli_runner.run(*_evaluate(tmp_path, mcap))
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)
    assert run.code == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {mcap}: cannot write the MCAP")
    assert "No space left on device" in lines[0]
    assert not (tmp_path / "rep").exists()
