"""With --json, stdout holds the one JSON object whatever else the process prints while the
command runs: Ray's driver prints a dead worker's ``(raylet)`` lines with
``print(..., file=sys.stdout)`` from a thread of its own; a thread that prints the same way
stands in for it here, and a real Ray run checks the CLI's output parses."""

from __future__ import annotations

import json
from pathlib import Path

from cli_runner import run

CHATTER = """
import sys, threading, time
from adt.cli._common import JSON_STREAMS
def chatter():  # as ray._private.worker.print_to_stdstream: sys.stdout at call time
    while not JSON_STREAMS:  # Ray starts inside the command
        time.sleep(0.0005)
    while True:
        print("(raylet) A worker died or was killed while executing a task",
              file=sys.stdout, flush=True)
        time.sleep(0.001)
threading.Thread(target=chatter, daemon=True).start()
"""


def test_prints_from_other_threads_go_to_stderr(tmp_path: Path) -> None:
    # the console script in a process of its own: stdout stays on stderr while it exits
    done = run("models", "list", "--json", "--home", str(tmp_path / "h"), prelude=CHATTER,
               timeout=120, expect=0)
    assert done.json() == {"models": []}  # one JSON object, nothing else
    assert "(raylet)" in done.stderr


def test_an_error_under_json_is_one_object_on_stdout(tmp_path: Path) -> None:
    done = run("ingest", "/dev/zero", "--json", "--home", str(tmp_path / "h"), expect=2)
    doc = done.json()
    assert doc["exit_code"] == 2 and "/dev/zero" in json.dumps(doc)
