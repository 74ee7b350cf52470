"""The truck-side package loads nothing heavy."""

from __future__ import annotations

import subprocess
import sys

FORBIDDEN = ("scipy", "numba", "osqp", "torch", "pydantic", "adt.gp_training", "adt.controller",
             "adt.pipeline", "adt.registry")


def test_sideslip_imports_numpy_and_errors_only() -> None:
    code = ("import sys, adt.sideslip, adt.sideslip.runtime, adt.sideslip.lag, "
            "adt.sideslip.kernel_format; print('\\n'.join(sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120).stdout.split()
    loaded = [m for m in out if any(m == f or m.startswith(f + ".") for f in FORBIDDEN)]
    # of the registry, the wire format only (its package's __init__ loads nothing eagerly)
    assert sorted(loaded) == ["adt.registry", "adt.registry.layout"]
    assert "numpy" in out and "adt.errors" in out
