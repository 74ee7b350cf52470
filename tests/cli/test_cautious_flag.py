"""``adt evaluate --cautious``: refused without the graybox controller, in one line."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ADT = [sys.executable, "-c", "from adt.cli.main import main; main()"]


def test_cautious_without_graybox_is_a_one_line_usage_error(tmp_path: Path) -> None:
    env = {**os.environ, "ADT_HOME": str(tmp_path)}
    env.pop("ADT_REGISTRY", None)
    proc = subprocess.run([*ADT, "evaluate", "--controllers", "kinematic", "--cautious",
                           "--duration", "3"], capture_output=True, text=True, env=env,
                          timeout=120)
    assert proc.returncode == 2
    assert "--cautious" in proc.stderr and "graybox" in proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
