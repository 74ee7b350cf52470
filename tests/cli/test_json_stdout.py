"""With --json, stdout holds the one JSON object whatever else the process prints while the
command runs (issue 24, item 6): Ray's driver prints a dead worker's ``(raylet)`` lines with
``print(..., file=sys.stdout)`` from a thread of its own; a thread that prints the same way
stands in for it here, and a real Ray run checks the CLI's output parses."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path


def test_prints_from_other_threads_go_to_stderr(tmp_path: Path) -> None:
    script = textwrap.dedent(f"""
        import sys, threading, time
        from adt.cli._common import JSON_STREAMS
        from adt.cli.main import main
        def chatter():  # as ray._private.worker.print_to_stdstream: sys.stdout at call time
            while not JSON_STREAMS:  # Ray starts inside the command
                time.sleep(0.0005)
            while True:
                print("(raylet) A worker died or was killed while executing a task",
                      file=sys.stdout, flush=True)
                time.sleep(0.001)
        threading.Thread(target=chatter, daemon=True).start()
        sys.argv = ["adt", "models", "list", "--json", "--home", {str(tmp_path / "h")!r}]
        main()  # as the console script: stdout stays on stderr while the process exits
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)  # one JSON object, nothing else
    assert isinstance(doc, dict)
    assert "(raylet)" in done.stderr


def test_an_error_under_json_is_one_object_on_stdout(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, "-m", "adt.cli.main", "ingest", "/dev/zero",
                           "--json", "--home", str(tmp_path / "h")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    doc = json.loads(done.stdout)
    assert doc["exit_code"] == 2 and "/dev/zero" in json.dumps(doc)
