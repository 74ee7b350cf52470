"""Closed-loop spread over training drives: how much the gray-box MPC's gain depends on the data.

    python benchmarks/closed_loop.py [--seeds 0 1 2] [--duration 800] [--hyperparameters paper]
                                     [--sideslip-lag S]

For each seed: one `adt simulate` drive of haul-road (the seed also drives the simulated
driver's wander), `adt ingest`, then two models with `adt train`, one on the truth alpha labels
and one on the EKF's (`--labels ekf`), each run by `adt evaluate --controllers graybox` on
haul-road with truth feedback and with `--feedback ekf`. The white-box MPCs do not depend on
the data and run once per feedback. Prints max / mean |lateral error| [m] per run and the
gray-box / kinematic ratio of the max, then the median and worst ratio over the seeds.
Everything goes through the CLI in a temporary workspace, as a user would run it.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ADT = [sys.executable, "-m", "adt.cli.main"]


def _adt(home: Path, *args: str) -> dict[str, Any]:
    env = {**os.environ, "ADT_HOME": str(home)}
    proc = subprocess.run([*ADT, *args, "--json"], env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"adt {' '.join(args)} failed ({proc.returncode}): {proc.stderr.strip()}")
    result: dict[str, Any] = json.loads(proc.stdout)
    return result


def _lat(home: Path, feedback: str, controllers: str, model: str | None) -> dict[str, Any]:
    args = ["evaluate", "--track", "haul-road", "--controllers", controllers, "--quiet",
            "--feedback", feedback, "--out", str(home / f"report-{feedback}-{model}")]
    if model:
        args += ["--model", model]
    controllers_out: dict[str, Any] = _adt(home, *args)["controllers"]
    return controllers_out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--duration", type=float, default=800.0, help="training drive [s]")
    ap.add_argument("--hyperparameters", default="paper", choices=["paper", "learn"])
    ap.add_argument("--sideslip-lag", type=float, default=None,
                    help="adt train --sideslip-lag (default: adt train's default)")
    a = ap.parse_args()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="adt-bench-") as tmp:
        home = Path(tmp)
        white = {fb: _lat(home, fb, "kinematic,kinematic-slip", None) for fb in ("truth", "ekf")}
        for fb, c in white.items():
            print(f"white-box, feedback {fb}: kinematic {c['kinematic']['lat_err_max_m']:.2f} / "
                  f"{c['kinematic']['lat_err_mean_m']:.3f} m, kinematic-slip "
                  f"{c['kinematic-slip']['lat_err_max_m']:.2f} / "
                  f"{c['kinematic-slip']['lat_err_mean_m']:.3f} m")
        lag_text = (", the default --sideslip-lag" if a.sideslip_lag is None
                    else f", --sideslip-lag {a.sideslip_lag:g}")
        print(f"\ngray-box, trained on {a.duration:g} s of haul-road, "
              f"--hyperparameters {a.hyperparameters}{lag_text}: max / mean |lateral error| [m] "
              "(ratio of the max to the kinematic MPC's)")
        print(f"{'seed':>4}  {'labels':6}  {'truth feedback':>24}  {'--feedback ekf':>24}")
        ratios: dict[tuple[str, str], list[float]] = {}
        for seed in a.seeds:
            mcap = home / f"haul-{seed}.mcap"
            _adt(home, "simulate", "--track", "haul-road", "--duration", f"{a.duration:g}",
                 "--seed", str(seed), "--out", str(mcap), "--quiet")
            ds = _adt(home, "ingest", str(mcap), "--quiet")["id"]
            for labels in ("truth", "ekf"):
                lag = [] if a.sideslip_lag is None else ["--sideslip-lag", f"{a.sideslip_lag:g}"]
                version = _adt(home, "train", "--data", ds, "--labels", labels, "--quiet",
                               "--hyperparameters", a.hyperparameters, *lag)["version"]
                cells = []
                for fb in ("truth", "ekf"):
                    g = _lat(home, fb, "graybox", version)["graybox"]
                    r = g["lat_err_max_m"] / white[fb]["kinematic"]["lat_err_max_m"]
                    ratios.setdefault((labels, fb), []).append(r)
                    cells.append(f"{g['lat_err_max_m']:.2f} / {g['lat_err_mean_m']:.3f} ({r:.2f})")
                print(f"{seed:>4}  {labels:6}  {cells[0]:>24}  {cells[1]:>24}", flush=True)
        print("\nratio of the max over the seeds: median / worst")
        for (labels, fb), rs in ratios.items():
            print(f"  {labels:5} labels, {fb:5} feedback: {statistics.median(rs):.2f} / "
                  f"{max(rs):.2f}")
    print(f"\n{time.perf_counter() - t0:.0f} s in all")


if __name__ == "__main__":
    main()
