"""The gray-box MPC with the real sideslip runtime (random kernel data)."""

from __future__ import annotations

import numpy as np

from adt.controller.models import GrayBoxPrediction
from adt.controller.mpc import LtvMpc
from adt.controller.settings import MpcSettings
from adt.sideslip import KERNEL_FORMAT, KERNEL_FORMAT_VERSION, SideslipRuntime
from adt.vehicle.params import KinematicParams


def _runtime(n: int = 60) -> SideslipRuntime:
    rng = np.random.default_rng(0)
    lo, hi = np.array([-0.7, -0.3, 0.5]), np.array([0.7, 0.3, 6.0])
    arrays = {
        "support": rng.uniform(lo, hi, size=(n, 3)), "weights": rng.normal(0, 1e-3, n),
        "mean": np.array(0.0), "length_scales": np.array([1.0, 1.0, 1.0]),
        "signal_variance": np.array(1.0), "noise_variance": np.array(1e-3),
        "input_offset": np.zeros(3), "input_scale": np.array([0.3, 0.1, 1.5]),
        "var_neg": np.zeros((n, n)), "var_pos": np.zeros((0, n)), "box_min": lo, "box_max": hi,
    }
    meta = {"format": KERNEL_FORMAT, "format_version": KERNEL_FORMAT_VERSION}
    return SideslipRuntime(arrays, meta)


def test_mpc_step_with_the_runtime_counts_out_of_domain_queries() -> None:
    rt = _runtime()
    model = GrayBoxPrediction(rt)
    x = np.array([[0.0, 0.0, 0.0, 0.1, 0.0, 4.0], [0.0, 0.0, 0.0, 0.9, 0.0, 4.0]])
    ss = model.sideslip(x, np.zeros(2))
    assert ss.out_of_domain == 1
    assert ss.grad is not None and ss.grad.shape == (2, 3)
    assert ss.grad[1, 0] == 0.0  # phi clamped: g(clamp(z)) does not change with phi there
    st = MpcSettings()
    mpc = LtvMpc(KinematicParams(), model, st)
    mpc.reset(0.0, np.array([4.0, 0.0]))
    x0 = x[0]
    ref = np.tile(x0, (st.N, 1))
    ref[:, 0] += 4.0 * mpc.horizon_times()
    res = mpc.step(0.0, x0, 0.0, ref)
    assert res.solved
    assert res.out_of_domain == 0
