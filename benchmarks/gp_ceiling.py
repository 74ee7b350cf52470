"""How well can any GP alpha = g(phi, omega, vx) predict the `test` drive? (the v_y ceiling)

    python benchmarks/gp_ceiling.py [--test-seed 1] [--test-duration 300] [--train-duration 800]

The paper's v_y targets on `test` (error mean < 2 %, max < 7 % over |v_y| >= 0.3 m/s) are a
statement about the three inputs as much as about the training data. This script separates
the two, on the truth at 10 Hz of simulated drives (no EKF):
1. trained on haul-road (the paper's experiment), validated on `test`;
2. trained on `test` itself, five contiguous blocks, each predicted by a model fitted on the
   other four (block cross-validation: the best a model from other data of the same drive does);
3. trained on `test` itself and evaluated on the same rows (in-sample: no generalisation at
   all, only how far the three inputs determine alpha along that drive);
4. the same in-sample fit with the inputs taken ``--lag`` seconds before each label: if that
   fits better, alpha trails the static map (the truck's lateral and yaw dynamics), which
   no g(phi, omega, vx) of the current state can follow;
5. the lagged model (``GpSettings.sideslip_lag_s``, alpha' = (g - alpha) / T) trained on
   haul-road, its prediction filtered along the test drive (what ``adt validate`` scores).
Rows 1-4 use the paper's static map (``sideslip_lag_s=0``). Both hyperparameter presets,
the metrics of ``adt validate``.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from adt.gp_training import GpSettings, SideslipGP
from adt.gp_training.lag import follow_lag_by_group
from adt.gp_training.validation import compute_metrics
from adt.simulator.recording import simulate_drive
from adt.tracks.files import load_track

RATE_STEP = 10  # plant steps (10 ms) per sample: 10 Hz like the datasets
PLANT_DT = 0.01  # s, the simulator's step
MAX_LAG = 0.5  # s: the first rows skipped, so every lag compares the same rows


def _drive(name: str, seconds: float, seed: int, lag: float = 0.0
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(z (n, 3), alpha (n,), v_y (n,), z_lagged (n, 3), t (n,)) at 10 Hz after the first
    MAX_LAG seconds; z_lagged is z ``lag`` [s] (0 <= lag <= MAX_LAG) before each label."""
    track = load_track(name, seed=seed, length=seconds * 5.6 + 100.0)
    tr = simulate_drive(track, seconds, seed=seed).trace
    rows = np.arange(round(MAX_LAG / PLANT_DT), tr.t.shape[0], RATE_STEP)

    def z_at(r: np.ndarray) -> np.ndarray:
        return np.column_stack([tr.phi[r], tr.omega[r], tr.vx[r]])

    return (z_at(rows), tr.alpha[rows], tr.vy[rows], z_at(rows - round(lag / PLANT_DT)),
            tr.t[rows])


def _row(label: str, pred: np.ndarray, alpha: np.ndarray, z: np.ndarray, vy: np.ndarray) -> str:
    m = compute_metrics(alpha, pred, None, z[:, 2], vy)
    return (f"{label:44s} {m.alpha.mean_deg:7.3f} {m.alpha_small.mean_deg:9.3f} "
            f"{m.alpha.max_deg:7.2f} {m.vy.err_mean_pct:8.2f} {m.vy.err_max_pct:8.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--test-seed", type=int, default=1)
    ap.add_argument("--test-duration", type=float, default=300.0)
    ap.add_argument("--train-duration", type=float, default=800.0)
    ap.add_argument("--blocks", type=int, default=5)
    ap.add_argument("--lag", type=float, default=0.25, help="input lag of row 4 [s]")
    ap.add_argument("--model-lag", type=float, default=0.3,
                    help="sideslip_lag_s of the lagged models of row 5 [s]")
    a = ap.parse_args()
    if not 0.0 <= a.lag <= MAX_LAG:
        ap.error(f"--lag must be in [0, {MAX_LAG}] s, got {a.lag}")
    t0 = time.perf_counter()
    z_h, a_h, _, _, t_h = _drive("haul-road", a.train_duration, 0)
    z_t, a_t, vy_t, z_l, t_t = _drive("test", a.test_duration, a.test_seed, a.lag)
    n = a_t.shape[0]
    print(f"test drive: seed {a.test_seed}, {a.test_duration:g} s, {n} rows, "
          f"{int((np.abs(vy_t) >= 0.3).sum())} with |v_y| >= 0.3 m/s, alpha up to "
          f"{math.degrees(np.abs(a_t).max()):.1f} deg; haul-road: {a.train_duration:g} s, seed 0")
    print(f"{'model':44s} {'MAE':>7} {'MAE<10':>9} {'max':>7} {'vy mean':>8} {'vy max':>8}"
          "\n" f"{'':44s} {'[deg]':>7} {'[deg]':>9} {'[deg]':>7} {'[%]':>8} {'[%]':>8}")
    print(_row("alpha = 0 (kinematic)", np.zeros(n), a_t, z_t, vy_t))
    for preset in ("paper", "learn"):
        settings = GpSettings(hyperparameters=preset, sideslip_lag_s=0.0)
        on_haul = SideslipGP(settings).fit_arrays(z_h, a_h).predict(z_t)
        print(_row(f"{preset}: trained on haul-road", on_haul, a_t, z_t, vy_t))
        cv = np.empty(n)
        for b in range(a.blocks):
            held = np.zeros(n, dtype=bool)
            held[b * n // a.blocks:(b + 1) * n // a.blocks] = True
            cv[held] = SideslipGP(settings).fit_arrays(z_t[~held], a_t[~held]).predict(z_t[held])
        print(_row(f"{preset}: test itself, {a.blocks}-block cross-validation", cv, a_t, z_t,
                   vy_t))
        own = SideslipGP(settings).fit_arrays(z_t, a_t).predict(z_t)
        print(_row(f"{preset}: test itself, in-sample", own, a_t, z_t, vy_t), flush=True)
        lagged = SideslipGP(settings).fit_arrays(z_l, a_t).predict(z_l)
        print(_row(f"{preset}: in-sample, inputs {a.lag:g} s earlier", lagged, a_t, z_t, vy_t),
              flush=True)
    for preset in ("paper", "learn"):
        lagged_settings = GpSettings(hyperparameters=preset, sideslip_lag_s=a.model_lag)
        g = SideslipGP(lagged_settings).fit_arrays(z_h, a_h, t_h).predict(z_t)
        pred = follow_lag_by_group(g, t_t, np.zeros(n, dtype=np.int64), a.model_lag)
        print(_row(f"{preset}, lag model {a.model_lag:g} s: trained on haul-road", pred, a_t,
                   z_t, vy_t), flush=True)
    print(f"\n{time.perf_counter() - t0:.0f} s in all")


if __name__ == "__main__":
    main()
