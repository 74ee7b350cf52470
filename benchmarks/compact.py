"""The truck's artifact size against the std it keeps: the candidates of decision 0010, one run.

    .venv/bin/python benchmarks/compact.py

Builds in a temporary workspace (library calls, seeded) the default model as
`benchmarks/calibration.py` does (800 s of haul-road, seed 0, default GpSettings: 2000 support
points, paper hyperparameters) with the dense variance factor, calibrated on the held-out last
quarter as `adt train` does. Then, per candidate form of the variance factor (the same
calibration coefficients; `compact_variance`'s rows: recalibrated, as `adt train` stores it),
prints the download (kernel.npz + kernel.json) [MB], the largest relative change of the
calibrated std against the dense factor's on the held-out rows and on held-out haul-road
seeds 1 and 2, whether the mean is bit for bit the same, the 95 % band's coverage on those
drives, and the time of one batch of 256 variance queries [ms] (best of 7, one thread).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from calibration import _dataset

from adt.gp_training.calibration import calibrate_kernel
from adt.gp_training.compact import compact_variance, low_rank_factor
from adt.gp_training.data import SideslipSamples, gather
from adt.gp_training.export import KernelData
from adt.gp_training.model import SideslipGP
from adt.gp_training.settings import GpSettings
from adt.gp_training.validation import split_rows, validate_samples
from adt.sideslip import SideslipRuntime


def _size(kernel: KernelData) -> float:
    return sum(len(b) for b in kernel.to_bytes().values()) / 1e6


def _packed_triangle_mb(var_neg: np.ndarray) -> float:
    """kernel.npz with the lower triangle of var_neg packed in float32 (a format not
    adopted; measured for the table)."""
    import io

    tri = var_neg[np.tril_indices(var_neg.shape[0])].astype(np.float32)
    buf = io.BytesIO()
    np.savez_compressed(buf, tri=tri)
    return len(buf.getvalue()) / 1e6


def _query_ms(rt: SideslipRuntime, z: np.ndarray) -> float:
    """The best of 7 timings of 10 batches of 256 variance queries, per batch [ms] (the best:
    a shared machine's other work only adds)."""
    rt.variance(z[:256])
    best = float("inf")
    for _ in range(7):
        t0 = time.perf_counter()
        for _ in range(10):
            rt.variance(z[:256])
        best = min(best, (time.perf_counter() - t0) / 10 * 1e3)
    return best


def _row(name: str, size_mb: float, rt: SideslipRuntime, dense: SideslipRuntime,
         drives: dict[str, SideslipSamples]) -> None:
    worst, cover, same = [], [], True
    for s in drives.values():
        worst.append(float(np.abs(rt.predictive_std(s.z) / dense.predictive_std(s.z) - 1).max()))
        cover.append(validate_samples(rt, s).model.calibration_95 or float("nan"))
        same &= bool(np.array_equal(rt.mean(s.z), dense.mean(s.z)))
    z = next(iter(drives.values())).z
    print(f"| {name} | {size_mb:.3f} | " + " / ".join(f"{w:.1e}" for w in worst)
          + f" | {'yes' if same else 'no'} | " + " / ".join(f"{c:.3f}" for c in cover)
          + f" | {_query_ms(rt, z):.2f} |")


def main() -> None:
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="adt-compact-") as tmp:
        root = Path(tmp)
        haul = _dataset(root, "haul-road", 800.0, 0)
        samples = gather([haul], None)
        split = split_rows(samples, 0.25, 0)
        train, test = samples.take(split.train), samples.take(split.test)
        drives = {"held-out quarter": test,
                  "haul-road seed 1": gather(_dataset(root, "haul-road", 300.0, 1), "truth"),
                  "haul-road seed 2": gather(_dataset(root, "haul-road", 300.0, 2), "truth")}
        model = SideslipGP(GpSettings()).fit_samples(train)
        dense_k = calibrate_kernel(model.export(), test, train)
        dense = dense_k.runtime()
        meta = dense_k.metadata
        a = {k: np.asarray(v, dtype=np.float64) for k, v in dense_k.arrays.items()}
        n = a["support"].shape[0]
        print(f"built in {time.perf_counter() - t0:.0f} s: {n} support points, calibrated "
              f"on {len(test)} held-out rows")
        print("\n| variance factor | download [MB] | max rel. change of the calibrated std "
              "(" + " / ".join(drives) + ") | mean bit for bit | coverage 95 % ("
              + " / ".join(drives) + ") | 256 variances [ms] |")
        print("| --- | --- | --- | --- | --- | --- |")
        _row(f"dense L^-1 ({n} x {n}, float64; format 1)", _size(dense_k), dense, dense, drives)
        f32 = KernelData({**a, "var_neg": a["var_neg"].astype(np.float32),
                          "var_pos": a["var_pos"].astype(np.float32)}, meta)
        _row("dense L^-1, float32", _size(f32), f32.runtime(), dense, drives)
        tri_mb = _packed_triangle_mb(a["var_neg"]) + _size(dense_k) - len(
            dense_k.to_bytes()["kernel.npz"]) / 1e6
        print(f"| packed lower triangle, float32 (not a format: size only) | {tri_mb:.3f} | "
              "- | - | - | - |")
        rt0 = SideslipRuntime(a, dense_k.full_metadata())
        kk = np.ascontiguousarray(rt0.kernel_vector(rt0.support).T)
        for tol in (1e-1, 1e-2, 1e-3, 1e-5):
            low = low_rank_factor(kk, a["var_neg"], a["var_pos"], rt0.signal_variance, tol)
            p = low.factor.shape[0]
            for dtype in (np.float64, np.float32):
                k = KernelData({**a, "var_neg": low.factor.astype(dtype),
                                "var_pos": np.zeros((0, n), dtype)}, meta)
                _row(f"rank {p} (tolerance {tol:g} at the support), {dtype.__name__}",
                     _size(k), k.runtime(), dense, drives)
        stored = calibrate_kernel(compact_variance(model.export(), train.z), test, train)
        vf: dict[str, Any] = stored.metadata["variance_factor"]
        _row(f"**as `adt train` stores it**: rank {vf['rank']}, {vf['dtype']}, "
             "recalibrated", _size(stored), stored.runtime(), dense, drives)
        print(f"\nstored variance_factor: {vf}")
    print(f"\n{time.perf_counter() - t0:.0f} s in all")


if __name__ == "__main__":
    main()
