"""The frozen model's restated target on ``test``: v_y error mean <= 3 %, max <= 12 %,
alpha MAE <= 0.12 deg, for a model trained on 800 s of haul-road alone. One run.

    .venv/bin/python benchmarks/frozen_vy.py

Trains on 800 s of haul-road (seed 0, truth labels) with the default lag (0.3 s, the paper's
hyperparameters) and with longer lags and learned hyperparameters, validates each on the
held-out ``test`` drive (300 s, seed 1), and runs each in closed loop (gray-box MPC; haul-road
with truth and EKF feedback, ``test`` with truth feedback), so the open-loop gain is seen
beside what it costs the controller.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import tempfile
import time
from pathlib import Path

from adapt import _dataset  # benchmarks/adapt.py: the same drives

from adt.evaluation.comparison import evaluate
from adt.evaluation.ekf_feedback import EkfFeedback
from adt.evaluation.settings import ClosedLoopSettings
from adt.gp_training.data import gather
from adt.gp_training.settings import GpSettings
from adt.gp_training.train import train_model
from adt.gp_training.validation import validate_samples
from adt.tracks.files import load_track
from adt.vehicle.params import VehicleParams

CANDIDATES: tuple[tuple[str, GpSettings], ...] = (
    ("default (lag 0.3 s, paper)", GpSettings()),
    ("lag 0.4 s, paper", GpSettings(sideslip_lag_s=0.4)),
    ("lag 0.4 s, learned", GpSettings(sideslip_lag_s=0.4, hyperparameters="learn")),
    ("lag 0.45 s, learned", GpSettings(sideslip_lag_s=0.45, hyperparameters="learn")),
    ("lag 0.5 s, learned", GpSettings(sideslip_lag_s=0.5, hyperparameters="learn")),
)


def main() -> None:
    t0 = time.perf_counter()
    params = VehicleParams()
    with tempfile.TemporaryDirectory(prefix="adt-frozen-") as tmp:
        root = Path(tmp)
        haul = _dataset(root, "haul-road", 800.0, 0, "default")
        test = gather(_dataset(root, "test", 300.0, 1, "default"), "truth")
        print("model (800 s of haul-road)      test: alpha MAE [deg]  v_y mean / max [%]  |  "
              "closed loop RMS [m]: haul-road truth, haul-road EKF, test truth")
        for name, settings in CANDIDATES:
            rt = train_model([haul], settings).kernel.runtime()
            m = validate_samples(rt, test).model
            rms = []
            for track, fb in (("haul-road", "truth"), ("haul-road", "ekf"), ("test", "truth")):
                res = evaluate(load_track(track), ["graybox"], sideslip_model=rt,
                               plant_params=params,
                               feedback="truth" if fb == "truth" else (
                                   lambda: EkfFeedback(params)),
                               closed_loop=ClosedLoopSettings(laps=1.0))
                rms.append(res.metrics["graybox"].lat_err_rms_m)
            print(f"  {name:29} {m.alpha.mean_deg:.3f}  {m.vy.err_mean_pct:.2f} / "
                  f"{m.vy.err_max_pct:.1f}  |  {rms[0]:.3f}  {rms[1]:.3f}  {rms[2]:.3f}",
                  flush=True)
    print(f"{time.perf_counter() - t0:.0f} s in all")


if __name__ == "__main__":
    main()
