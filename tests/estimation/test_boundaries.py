"""adt.estimation knows no files, no MPC and no pipeline (checked in a fresh interpreter)."""

from __future__ import annotations

import subprocess
import sys


def test_estimation_imports_neither_pipeline_nor_controller() -> None:
    code = ("import adt.estimation.filter, adt.estimation.smoother, adt.estimation.online, sys\n"
            "print('\\n'.join(sys.modules))")
    mods = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, timeout=120).stdout.split()
    for banned in ("adt.pipeline", "adt.controller", "adt.gp_training", "adt.registry",
                   "adt.cli", "torch"):
        assert not any(m == banned or m.startswith(banned + ".") for m in mods), banned


def test_online_filter_needs_no_numba_nor_filterpy() -> None:
    code = "import adt.estimation.online, sys; print('\\n'.join(sys.modules))"
    mods = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, timeout=120).stdout.split()
    assert "numba" not in mods and "filterpy" not in mods
