"""A run that starts from rest in a bend, under three QP budgets: the default (the cold
budget until a solve converges within the warm cap), the warm cap from the first step
(``cold_iteration_cap=150``) and unbounded (``osqp_max_iter=4000``); the kinematic MPC and
the gray box (default ``GpSettings``, 240 s of haul-road, seed 0), EKF feedback.

    .venv/bin/python benchmarks/mpc_engagement.py

The stretch is the last of a fleet day's six 30 s drives on haul-road
(:func:`adt.fleetsim.sites.drive_stretch`), 5/6 of the way round. Prints the lateral error
mean / max [m] and the first steps' QP iterations per case
(docs/decisions/0011-articulation-rate-feedback.md)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from adapt import _dataset  # benchmarks/adapt.py: a simulated drive, ingested

from adt.controller.mpc import LtvMpc, make_model
from adt.controller.settings import MpcSettings
from adt.evaluation.closed_loop import run_closed_loop
from adt.evaluation.ekf_feedback import EkfFeedback
from adt.evaluation.settings import ClosedLoopSettings
from adt.fleetsim.settings import FleetSettings
from adt.fleetsim.sites import drive_stretch
from adt.gp_training import GpSettings, train_model
from adt.pipeline.site import load_site
from adt.vehicle.truck import DynamicTruck

BUDGETS = {"default": MpcSettings(), "warm cap from the start": MpcSettings(cold_iteration_cap=150),
           "unbounded": MpcSettings(osqp_max_iter=4000)}


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="adt-bench-engage-") as tmp:
        runtime = train_model([_dataset(Path(tmp), "haul-road", 240.0, 0, "default")],
                              GpSettings()).kernel.runtime()
    fleet = FleetSettings(trucks=6, sites=["a", "b"], days=1)
    params = load_site("default").vehicle_params()
    bend = drive_stretch(fleet, fleet.drives_per_day)
    print(f"{'controller':10s} {'budget':24s} {'mean':>7s} {'max':>6s}  first iterations")
    for controller in ("kinematic", "graybox"):
        for name, st in BUDGETS.items():
            model = make_model(controller, st, runtime if controller == "graybox" else None)
            mpc = LtvMpc(params.kinematic(), model, st)
            log = run_closed_loop(bend, mpc, DynamicTruck(params, dt=0.01),
                                  ClosedLoopSettings(duration=fleet.drive_s),
                                  EkfFeedback(params, seed=6))
            err = np.abs(np.asarray(log.lateral_error))
            print(f"{controller:10s} {name:24s} {err.mean():7.3f} {err.max():6.2f}  "
                  f"{list(log.iterations[:8])}")


if __name__ == "__main__":
    main()
