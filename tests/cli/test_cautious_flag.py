"""``adt evaluate --cautious``: refused without the graybox controller, in one line."""

from __future__ import annotations

from pathlib import Path

from cli_runner import run


def test_cautious_without_graybox_is_a_one_line_usage_error(tmp_path: Path) -> None:
    proc = run("evaluate", "--controllers", "kinematic", "--cautious", "--duration", "3",
               home=tmp_path, expect=2)
    assert "--cautious" in proc.stderr and "graybox" in proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
