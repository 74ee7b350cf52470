"""One convention for stage lines (adt.cli._stages): ``[   12.3 s] command: stage`` on stderr,
the same with or without a terminal, none under --json or --quiet; and the help texts that
say what a command reads (ingest's inputs, --track's kinds)."""

from __future__ import annotations

import doctest
import io
import re
from pathlib import Path

import pytest
from rich.console import Console

from adt.cli import _stages, demo, evaluate, ingest, retrain, train
from adt.cli._stages import Stages, stage_line
from cli_runner import Result, run

LINE = re.compile(r"^\[ {0,6}\d+\.\d s\] (\w+): \S")


def test_the_line_and_its_switch() -> None:
    assert stage_line("train", 12.34, "fitting") == "[   12.3 s] train: fitting"
    assert stage_line("evaluate", 4321.06, "x") == "[ 4321.1 s] evaluate: x"
    out = io.StringIO()
    ticks = iter([5.0, 5.25, 6.0])
    on = Stages("ingest", clock=lambda: next(ticks), console=Console(file=out, width=20))
    with on as say:
        say("a stage whose line is longer than the console is wide")
        say("next")
    assert out.getvalue().splitlines() == [
        "[    0.2 s] ingest: a stage whose line is longer than the console is wide",  # no wrap
        "[    1.0 s] ingest: next"]
    off = io.StringIO()
    Stages("ingest", enabled=False, console=Console(file=off))("quiet")
    assert off.getvalue() == ""


def test_the_docstring_example_runs() -> None:
    result = doctest.testmod(_stages)
    assert result.attempted > 0 and result.failed == 0


def test_every_long_command_prints_through_the_one_helper() -> None:
    for module in (ingest, demo, train, retrain, evaluate):
        assert module.Stages is _stages.Stages, module.__name__


def _run(*args: str, home: Path, tty: bool = False) -> Result:
    env = {"COLUMNS": "80"}
    if tty:
        env["TTY_COMPATIBLE"] = "1"  # rich: behave as on a terminal (live displays, colour)
        env["TTY_INTERACTIVE"] = "1"
    # on a terminal: a process, as rich reads TTY_INTERACTIVE when its consoles are made
    return run(*args, home=home, env=env, process=tty)


def test_evaluate_prints_stamped_lines_on_a_terminal_and_off_it(tmp_path: Path) -> None:
    args = ("evaluate", "--controllers", "kinematic", "--duration", "3", "--quiet")
    for tty in (False, True):
        proc = _run("evaluate", "--controllers", "kinematic", "--duration", "3",
                    "--out", str(tmp_path / f"r{tty}"), home=tmp_path, tty=tty)
        assert proc.code == 0, proc.stderr
        lines = [ln for ln in re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", proc.stderr).splitlines()
                 if ln.strip()]
        assert lines and all(LINE.match(ln) for ln in lines), lines
        assert {LINE.match(ln).group(1) for ln in lines} == {"evaluate"}  # type: ignore[union-attr]
        assert any("closed loop of kinematic (1 of 1)" in ln for ln in lines)
    quiet = _run(*args, "--out", str(tmp_path / "q"), home=tmp_path)
    assert quiet.code == 0 and quiet.stderr == ""


@pytest.mark.parametrize(("argv", "must"), [
    (["ingest", "--help"], ["rosbag2 bag folders", "SQLite", ".db3", "CAN logs"]),
    (["simulate", "--help"], ["haul-road", "test", "x,y[,v]", "lat,lon[,v]", "GPX", "GeoJSON"]),
    (["evaluate", "--help"], ["haul-road", "test", "x,y[,v]", "lat,lon[,v]", "GPX", "GeoJSON"]),
])
def test_help_says_what_is_read(argv: list[str], must: list[str]) -> None:
    text = " ".join(run(*argv, env={"COLUMNS": "200"}, expect=0).stdout.split())
    for word in must:
        assert word in text, word
