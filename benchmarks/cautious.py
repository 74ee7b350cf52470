"""``--cautious`` against the plain gray-box MPC: the targets, one run.

    .venv/bin/python benchmarks/cautious.py

Builds the default model from 800 s of haul-road (seed 0, truth labels) in a temporary
workspace, then runs the closed loop with EKF feedback on the haul-road track: soft-ground
site two laps, default site one lap, plain gray box and ``--cautious`` (and soft ground with
``--cautious --adapt``). Prints RMS lateral error per lap, max and mean [m], the MPC step's
wall time median / p99 [ms] and the correction's final slope [rad/rad].
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import tempfile
import time
from pathlib import Path

from adapt import _dataset, _laps  # benchmarks/adapt.py: the same models and metrics

from adt.controller.settings import MpcSettings
from adt.evaluation.comparison import evaluate
from adt.evaluation.ekf_feedback import EkfFeedback
from adt.evaluation.settings import ClosedLoopSettings
from adt.gp_training.settings import GpSettings
from adt.gp_training.train import train_model
from adt.pipeline.site import load_site
from adt.sideslip.adapt import AdaptSettings
from adt.tracks.files import load_track


def main() -> None:
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="adt-cautious-") as tmp:
        haul = _dataset(Path(tmp), "haul-road", 800.0, 0, "default")
        v1 = train_model([haul], GpSettings()).kernel.runtime()
    print(f"built in {time.perf_counter() - t0:.0f} s; default model {v1.n_support} points")
    track = load_track("haul-road")
    print("closed loop, --feedback ekf, haul-road (RMS lap 1 / lap 2, max, mean [m]; "
          "MPC step median / p99 [ms])")
    runs = (("soft-ground", 2.0, "plain", False, None),
            ("soft-ground", 2.0, "--cautious", True, None),
            ("soft-ground", 2.0, "--cautious --adapt", True, AdaptSettings()),
            ("default", 1.0, "plain", False, None),
            ("default", 1.0, "--cautious", True, None))
    for site, laps, name, cautious, adapt in runs:
        params = load_site(site).vehicle_params()
        res = evaluate(track, ["graybox"], sideslip_model=v1, plant_params=params,
                       settings=MpcSettings(cautious=cautious),
                       feedback=lambda p=params: EkfFeedback(p),
                       closed_loop=ClosedLoopSettings(laps=laps), adapt=adapt)
        r = _laps(res, track)
        print(f"  {site:11} {name:19} {r[0]:.3f} / {r[1]:.3f}  max {r[2]:.3f} "
              f"mean {r[3]:.3f}  step {r[4]:.2f} / {r[5]:.2f}", flush=True)
    print(f"{time.perf_counter() - t0:.0f} s in all")


if __name__ == "__main__":
    main()
