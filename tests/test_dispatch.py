"""``make test``'s second pass really runs another CPU dispatch (tests/dispatch_env.py)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

import dispatch_env

pytestmark = pytest.mark.numerics

_PROBE = """
import numba, numpy, torch
print(numpy.show_config(mode="dicts")["SIMD Extensions"].get("found", []))
print(torch.backends.cpu.get_cpu_capability(), numba.config.CPU_NAME)
"""


@pytest.mark.skipif("NPY_DISABLE_CPU_FEATURES" in os.environ, reason="reads this CPU's own")
def test_the_second_dispatch_differs_from_the_default() -> None:
    env = dispatch_env.second_dispatch()
    core = dispatch_env.openblas_core()
    if core is not None and dispatch_env.older_openblas_core(core) is not None:
        assert env["OPENBLAS_CORETYPE"] != core
        assert dispatch_env.openblas_core({**os.environ, **env}) == env["OPENBLAS_CORETYPE"]
    out = subprocess.run([sys.executable, "-c", _PROBE], env={**os.environ, **env},
                         check=True, capture_output=True, text=True).stdout.splitlines()
    assert out[0] == "[]"  # nothing beyond numpy's baseline is left
    assert out[1] == "DEFAULT generic"


@pytest.mark.skipif(not {"OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES", "ATEN_CPU_CAPABILITY",
                         "NUMBA_CPU_NAME"} & set(os.environ), reason="the default dispatch")
def test_the_dispatch_in_the_environment_took_effect() -> None:
    """Under the second pass: each assignment of dispatch_env.py holds in this process."""
    if "OPENBLAS_CORETYPE" in os.environ:
        assert dispatch_env.openblas_core() == os.environ["OPENBLAS_CORETYPE"]
    if "NPY_DISABLE_CPU_FEATURES" in os.environ:
        off = set(os.environ["NPY_DISABLE_CPU_FEATURES"].replace(",", " ").split())
        assert not off & set(dispatch_env.numpy_found_features())
    if "ATEN_CPU_CAPABILITY" in os.environ:
        import torch

        assert torch.backends.cpu.get_cpu_capability() == "DEFAULT"
    if "NUMBA_CPU_NAME" in os.environ:
        import numba

        assert os.environ["NUMBA_CPU_NAME"] == numba.config.CPU_NAME
