"""The package boundaries of DESIGN.md, checked in fresh interpreters."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest


def _modules_after(code: str) -> set[str]:
    out = subprocess.run(
        [sys.executable, "-c", code + "\nimport sys; print('\\n'.join(sys.modules))"],
        capture_output=True, text=True, check=True, timeout=120,
    ).stdout
    return set(out.split())


@pytest.mark.parametrize(
    "module",
    ["adt.controller", "adt.controller.evaluate", "adt.controller.closed_loop",
     "adt.controller.ekf_feedback", "adt.controller.report", "adt.registry"],
)
def test_runtime_side_never_imports_torch(module: str) -> None:
    assert "torch" not in _modules_after(f"import {module}")


def test_closed_loop_with_a_trained_model_runs_without_torch(tmp_path: Path) -> None:
    """Train and export kernel data, then block torch and run the gray-box closed loop."""
    code = """
import sys
class _Block:
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ImportError("torch blocked")
sys.meta_path.insert(0, _Block())
import numpy as np
from adt.sideslip import SideslipRuntime
from adt.controller.evaluate import evaluate
from adt.vehicle.tracks import load_track
from adt.controller.settings import ClosedLoopSettings
"""
    # build kernel data with the training side in a separate process, then load without torch
    build = f"""
import numpy as np
from pathlib import Path
from adt.gp_training.model import SideslipGP
from adt.gp_training.settings import GpSettings
rng = np.random.default_rng(0)
z = np.column_stack([rng.uniform(-0.7, 0.7, 300), rng.uniform(-0.2, 0.2, 300),
                     rng.uniform(3, 5, 300)])
a = -0.01 * z[:, 2] ** 2 * np.sin(z[:, 0])
gp = SideslipGP(GpSettings(hyperparameters="learn", max_points=200, restarts=1,
                            sideslip_lag_s=0.0)).fit_arrays(z, a)
gp.export().save(Path(r"{tmp_path}"))
"""
    subprocess.run([sys.executable, "-c", build], check=True, timeout=300)
    run = code + f"""
rt = SideslipRuntime.from_files(r"{tmp_path}/kernel.npz", r"{tmp_path}/kernel.json")
res = evaluate(load_track("haul-road"), ["graybox"], sideslip_model=rt,
               closed_loop=ClosedLoopSettings(duration=3.0))
assert res.metrics["graybox"].mpc_steps > 0
assert "torch" not in sys.modules
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", run], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("ok")


def test_pipeline_does_not_know_the_controller() -> None:
    mods = _modules_after("import adt.pipeline.ingest, adt.pipeline.dataset, adt.pipeline.site")
    assert not any(m.startswith("adt.controller") for m in mods)
    assert not any(m.startswith("adt.gp_training") for m in mods)
