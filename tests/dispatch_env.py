"""The environment of ``make test``'s second pass: another CPU dispatch on this machine.

Prints ``NAME=value`` assignments (one line, no spaces inside a value) that switch every
numeric library the tests reach to an older code path than the one it picks here:

* ``OPENBLAS_CORETYPE``: numpy's and scipy's OpenBLAS run Sandybridge kernels (AVX, no FMA)
  where they would pick Haswell or newer; Nehalem (SSE4.2) where they already run Sandybridge;
  Prescott (SSE3) below that; ARMV8 on arm64. The core OpenBLAS picks is read from
  ``OPENBLAS_VERBOSE=2`` ("Core: Haswell"); no OpenBLAS (macOS Accelerate): no assignment.
* ``NPY_DISABLE_CPU_FEATURES``: every dispatchable SIMD feature numpy found on this CPU
  (``numpy.show_config(mode="dicts")["SIMD Extensions"]["found"]``), so numpy's ufuncs run
  their baseline build; on a CPU with nothing beyond the baseline: no assignment (numpy
  refuses to disable a baseline feature).
* ``ATEN_CPU_CAPABILITY=default``: torch's vectorised kernels without AVX2/AVX512.
* ``NUMBA_CPU_NAME=generic``: numba compiles the twins for a generic CPU (no FMA, no AVX).

Usage: ``env $(python tests/dispatch_env.py) python -m pytest -m numerics`` (the Makefile's
``test`` target); ``tests/test_dispatch.py`` checks that each assignment took effect.
"""

from __future__ import annotations

import os
import platform
import re
import subprocess
import sys

# x86 OpenBLAS cores, oldest first, as OPENBLAS_CORETYPE spells them
_X86_CORES = ["Prescott", "Core2", "Nehalem", "Sandybridge", "Haswell", "Zen", "SkylakeX",
              "Cooperlake", "SapphireRapids"]


def openblas_core(env: dict[str, str] | None = None) -> str | None:
    """The core OpenBLAS (numpy's) dispatches to under ``env``, or None without OpenBLAS."""
    run_env = {**(os.environ if env is None else env), "OPENBLAS_VERBOSE": "2"}
    out = subprocess.run([sys.executable, "-c", "import numpy"], env=run_env, check=True,
                         capture_output=True, text=True)
    m = re.search(r"Core: (\w+)", out.stdout + out.stderr)
    return m.group(1) if m else None


def older_openblas_core(core: str) -> str | None:
    """An OpenBLAS core older than ``core`` (whose kernels differ from it), or None."""
    if core in _X86_CORES:
        i = _X86_CORES.index(core)
        if i >= _X86_CORES.index("Haswell"):
            return "Sandybridge"
        return _X86_CORES[i - 1] if i > 0 else None
    if platform.machine().lower() in ("aarch64", "arm64") and core != "ARMV8":
        return "ARMV8"
    return None


def numpy_found_features() -> list[str]:
    """numpy's dispatchable SIMD features found on this CPU (beyond its baseline)."""
    import numpy as np

    simd = np.show_config(mode="dicts").get("SIMD Extensions", {})
    return list(simd.get("found", []))


def second_dispatch() -> dict[str, str]:
    """The assignments of the second pass for this CPU."""
    clean = {k: v for k, v in os.environ.items()
             if k not in ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES")}
    env: dict[str, str] = {}
    core = openblas_core(clean)
    older = older_openblas_core(core) if core else None
    if older:
        env["OPENBLAS_CORETYPE"] = older
    features = numpy_found_features()
    if features:
        env["NPY_DISABLE_CPU_FEATURES"] = ",".join(features)
    env["ATEN_CPU_CAPABILITY"] = "default"
    env["NUMBA_CPU_NAME"] = "generic"
    return env


if __name__ == "__main__":
    if "NPY_DISABLE_CPU_FEATURES" in os.environ:  # read what this CPU has, not what is left
        sys.exit("dispatch_env.py: run it without NPY_DISABLE_CPU_FEATURES set")
    print(" ".join(f"{k}={v}" for k, v in second_dispatch().items()))
