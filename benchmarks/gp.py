"""Benchmark of the sideslip GP: our fit vs scikit-learn, the numpy runtime, the sparse GP.

    python benchmarks/gp.py [--quick]

Side by side in one run, on the synthetic sideslip data (``adt.gp_training.synthetic``):
1. exact GP with learned hyperparameters at n = 1000, 2000, 5000 support points (the same
   k-center selection for both) vs scikit-learn's GaussianProcessRegressor with
   ConstantKernel * RBF(ARD) + WhiteKernel: fit seconds, ratio, held-out MAE [deg].
   scikit-learn runs as it is by default (one L-BFGS-B run on all n points from its initial
   kernel, ``n_restarts_optimizer=0``), on the same standardised inputs, with the same
   bounds (noise at least 0.2 deg) and BLAS limited to one thread, like ours: on the 2 shared
   cores here two threads made both several times slower. Ours:
   ``GpSettings(hyperparameters='learn', mirror=False, sideslip_lag_s=0)``, else defaults
   (2 L-BFGS starts on a 200-point cover, then damped Newton steps on nested covers growing
   3x up to all n points, the posterior on all n). Times are the best of 3 fits at n <= 1000 (both),
   single fits above; the machine's load average is printed, as other jobs share it;
2. the runtime's mean + gradient at 2000 support points: one query and a 20-point horizon;
3. SGPR on one million rows (in a child process, for its peak RSS): seconds, peak memory,
   held-out MAE against the exact GP.
Needs scikit-learn (the ``bench`` extra).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time
import timeit
import warnings
from typing import Any

import numpy as np

from adt.gp_training import GpSettings, SideslipGP
from adt.gp_training.data import gather
from adt.gp_training.selection import cover
from adt.gp_training.synthetic import synthetic_dataset

NOISE_MIN = math.radians(0.2)


def _data(n_train: int, n_test: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    tr = gather(synthetic_dataset(n_train, seed=1, segments=16))
    te = gather(synthetic_dataset(n_test, seed=2, segments=4, phi_max_deg=50.0))
    return tr.z, tr.alpha, te.z, te.alpha


def _mae_deg(pred: np.ndarray, truth: np.ndarray) -> float:
    return float(np.degrees(np.abs(pred - truth)).mean())


def _sklearn_fit(z: np.ndarray, y: np.ndarray) -> tuple[float, Any, float, np.ndarray, np.ndarray]:
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
    from threadpoolctl import threadpool_limits

    off, sc = z.mean(axis=0), z.std(axis=0)
    m = float(y.mean())
    kernel = (ConstantKernel(float(np.var(y)), (1e-6, 10.0))
              * RBF(np.ones(3), (1e-2, 1e3))
              + WhiteKernel(4 * NOISE_MIN**2, (NOISE_MIN**2, 1.0)))
    gpr = GaussianProcessRegressor(kernel, n_restarts_optimizer=0, random_state=0)
    t0 = time.perf_counter()
    with warnings.catch_warnings(), threadpool_limits(1):  # the noise at its floor is
        warnings.simplefilter("ignore", ConvergenceWarning)  # expected, as in ours
        gpr.fit((z - off) / sc, y - m)
    dt = time.perf_counter() - t0
    return dt, gpr, m, off, sc


def bench_exact(sizes: list[int], z: np.ndarray, y: np.ndarray, zt: np.ndarray,
                yt: np.ndarray) -> SideslipGP:
    print("## exact GP, learned hyperparameters: ours vs scikit-learn (same points)")
    print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    print(f"{'n':>6} {'ours s':>8} {'sklearn s':>10} {'ratio':>7} {'ours MAE deg':>13} "
          f"{'sklearn MAE deg':>16}")
    gp2000: SideslipGP | None = None
    for n in sizes:
        off, sc = z.mean(axis=0), z.std(axis=0)
        idx = cover((z - off) / sc, n, np.random.default_rng(0))
        zs, ys = z[idx], y[idx]
        repeats = 3 if n <= 1000 else 1  # the best of 3 for both where a fit takes seconds
        ours = math.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            gp = SideslipGP(GpSettings(hyperparameters="learn", mirror=False, sideslip_lag_s=0.0,
                                       max_points=n)
                            ).fit_arrays(zs, ys)
            ours = min(ours, time.perf_counter() - t0)
        mae = _mae_deg(gp.predict(zt), yt)
        sk_s = math.inf
        for _ in range(repeats):
            dt, gpr, m, o2, s2 = _sklearn_fit(zs, ys)
            sk_s = min(sk_s, dt)
        sk_mae = _mae_deg(gpr.predict((zt - o2) / s2) + m, yt)
        print(f"{n:>6} {ours:>8.2f} {sk_s:>10.2f} {sk_s / ours:>6.1f}x {mae:>13.4f} "
              f"{sk_mae:>16.4f}", flush=True)
        if gp2000 is None or n == 2000:
            gp2000 = gp
    assert gp2000 is not None
    return gp2000


def bench_runtime(gp: SideslipGP, z: np.ndarray, y: np.ndarray) -> None:
    if gp.support_.shape[0] != 2000:  # time the runtime at 2000 support points in any case
        gp = SideslipGP(GpSettings(hyperparameters="paper", mirror=False, sideslip_lag_s=0.0,
                                   max_points=2000)
                        ).fit_arrays(z, y)
    rt = gp.export().runtime()
    rng = np.random.default_rng(3)
    lo, hi = rt.box
    z1 = rng.uniform(lo, hi)
    z20 = rng.uniform(lo, hi, (20, 3))
    reps = 2000
    t1 = min(timeit.repeat(lambda: rt.mean_and_gradient(z1), number=reps, repeat=5)) / reps
    t20 = min(timeit.repeat(lambda: rt.mean_and_gradient(z20), number=reps // 4,
                            repeat=5)) / (reps // 4)
    tv = min(timeit.repeat(lambda: rt.variance(z1), number=200, repeat=3)) / 200
    print(f"## runtime mean+gradient at {rt.n_support} support points: "
          f"1 point {t1 * 1e6:.1f} us, 20 points {t20 * 1e6:.1f} us "
          f"(variance, 1 point: {tv * 1e6:.0f} us)")


def sparse_child(n_rows: int) -> None:
    """Fit SGPR on ``n_rows`` rows; print one JSON line (run in a child for its peak RSS)."""
    z, y, zt, yt = _data(n_rows, 20_000)
    t0 = time.perf_counter()
    gp = SideslipGP(GpSettings(method="sparse", hyperparameters="learn", mirror=False,
                               sideslip_lag_s=0.0)
                    ).fit_arrays(z, y)
    dt = time.perf_counter() - t0
    print(json.dumps({"seconds": dt, "mae_deg": _mae_deg(gp.predict(zt), yt),
                      "inducing": gp.support_.shape[0], "peak_gib": _peak_rss_gib()}))


def _peak_rss_gib() -> float:
    """This process's peak resident memory [GiB]: VmHWM (reset at exec, unlike ru_maxrss,
    which a child inherits from the parent it was forked from)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 2**20
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def bench_sparse(n_rows: int, exact: SideslipGP) -> None:
    out = subprocess.run([sys.executable, __file__, "--sparse-child", str(n_rows)],
                         capture_output=True, text=True, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    peak_gib = res["peak_gib"]
    _, _, zt, yt = _data(1000, 20_000)
    print(f"## sparse (SGPR, {res['inducing']} inducing) on {n_rows:,} rows: "
          f"{res['seconds']:.1f} s, peak RSS {peak_gib:.2f} GiB, held-out MAE "
          f"{res['mae_deg']:.4f} deg vs exact (n={exact.support_.shape[0]}) "
          f"{_mae_deg(exact.predict(zt), yt):.4f} deg")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="n = 500, 1000; sparse on 1e5 rows")
    ap.add_argument("--sparse-child", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.sparse_child:
        sparse_child(args.sparse_child)
        return
    sizes = [500, 1000] if args.quick else [1000, 2000, 5000]
    z, y, zt, yt = _data(40_000, 10_000)
    gp = bench_exact(sizes, z, y, zt, yt)
    bench_runtime(gp, z, y)
    bench_sparse(100_000 if args.quick else 1_000_000, gp)


if __name__ == "__main__":
    main()
