"""The controller's worst case: QP iterations, capped steps, step times and tracking of the
kinematic and gray-box MPCs for four trained models, one run.

    .venv/bin/python benchmarks/mpc_worst_case.py [--quick] [--set KEY=VALUE ...] [--json OUT]
        [--sites ...] [--feedback ...] [--linearisations ...] [--models SECONDS:SEED ...]

Builds in a temporary workspace (library calls, seeded, truth labels, default
``GpSettings``: 2000 support points, lagged 0.3 s) the models of issue 25: 800 s of
simulated ``haul-road`` with seeds 0, 1 and 2, and 600 s with seed 7. Then one lap of
haul-road for each model on the default site and on ``soft-ground``, with truth and with EKF
feedback (``adt evaluate --feedback ekf``: the online EKF on simulated sensors), under both
linearisations (trajectory, operating point); the kinematic MPC does not depend on the
model, so it runs once per case. ``--set`` overrides ``MpcSettings`` (e.g. ``--set
osqp_max_iter=4000 --set omega_feedback_gain=1`` for the settings before
docs/decisions/0011-articulation-rate-feedback.md). ``--quick``: 200 s of training drives
(seeds 0 and 7 only) and 60 s closed loops, a smoke run.

Prints one row per closed loop: lateral error max / mean [m], QP iterations median / p99 /
max, the steps that hit the cap (last iterate + shifted plan), step median / p99 [ms] of
wall and of this thread's CPU time (the machine is shared: CPU time is what a step costs),
p99 over median, infeasible steps and the rms change of omega_d between calls [rad/s]
(``dwd rms``); then per case whether the gray box beat the
kinematic MPC in max and mean.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from adapt import _dataset  # benchmarks/adapt.py: a simulated drive, ingested

from adt.atomic import write_atomic
from adt.controller.settings import MpcSettings
from adt.evaluation.comparison import evaluate
from adt.evaluation.ekf_feedback import EkfFeedback
from adt.evaluation.metrics import ControllerMetrics
from adt.evaluation.settings import ClosedLoopSettings
from adt.gp_training.settings import GpSettings
from adt.gp_training.train import train_model
from adt.pipeline.site import load_site
from adt.sideslip import SideslipRuntime
from adt.tracks.files import load_track

MODELS = ((800.0, 0), (800.0, 1), (800.0, 2), (600.0, 7))
QUICK_MODELS = ((200.0, 0), (200.0, 7))
SITES = ("default", "soft-ground")
FEEDBACK = ("truth", "ekf")
LINEARISATIONS = ("trajectory", "operating_point")


def train_models(models: tuple[tuple[float, int], ...]) -> dict[str, SideslipRuntime]:
    """The default model trained on each (seconds, seed) of haul-road, by name."""
    out: dict[str, SideslipRuntime] = {}
    with tempfile.TemporaryDirectory(prefix="adt-bench-worst-") as tmp:
        for seconds, seed in models:
            ds = _dataset(Path(tmp), "haul-road", seconds, seed, "default")
            out[f"{seconds:.0f} s seed {seed}"] = train_model([ds], GpSettings()).kernel.runtime()
    return out


def _row(m: ControllerMetrics) -> dict[str, Any]:
    return {
        "lat_max_m": m.lat_err_max_m, "lat_mean_m": m.lat_err_mean_m,
        "it_median": m.qp_iterations_median, "it_p99": m.qp_iterations_p99,
        "it_max": m.qp_iterations_max, "capped": m.capped_steps,
        "capped_last_iterate": m.capped_last_iterate_steps,
        "capped_shifted_plan": m.capped_shifted_plan_steps,
        "step_median_ms": m.solve_ms_median, "step_p99_ms": m.solve_ms_p99,
        "cpu_median_ms": m.solve_cpu_ms_median, "cpu_p99_ms": m.solve_cpu_ms_p99,
        "infeasible": m.infeasible_steps, "completed": m.completed,
        "constraint_violations": m.constraint_violations, "steps": m.mpc_steps,
        "omega_d_change_rms": m.omega_d_change_rms,
    }


def run_case(site: str, feedback: str, settings: MpcSettings, controllers: list[str],
             model: SideslipRuntime | None, duration: float | None) -> dict[str, Any]:
    """One lap (or ``duration`` s) of haul-road on ``site`` for ``controllers``."""
    vp = load_site(site).vehicle_params()
    res = evaluate(load_track("haul-road"), controllers, sideslip_model=model,
                   settings=settings, plant_params=vp,
                   feedback=(lambda: EkfFeedback(vp)) if feedback == "ekf" else "truth",
                   closed_loop=ClosedLoopSettings(duration=duration))
    return {n: _row(m) for n, m in res.metrics.items()}


def sweep(models: dict[str, SideslipRuntime], settings: dict[str, Any],
          duration: float | None, sites: tuple[str, ...] = SITES,
          feedback: tuple[str, ...] = FEEDBACK,
          linearisations: tuple[str, ...] = LINEARISATIONS) -> list[dict[str, Any]]:
    """Every case's rows: the kinematic MPC once per (site, feedback, linearisation), the
    gray box per model."""
    rows: list[dict[str, Any]] = []
    for site in sites:
        for fb in feedback:
            for lin in linearisations:
                st = MpcSettings(**{**settings, "linearisation": lin})
                case = {"site": site, "feedback": fb, "linearisation": lin,
                        "solver": st.qp_solver}
                kin = run_case(site, fb, st, ["kinematic"], None, duration)["kinematic"]
                rows.append({**case, "model": "-", "controller": "kinematic", **kin})
                for name, rt in models.items():
                    gray = run_case(site, fb, st, ["graybox"], rt, duration)["graybox"]
                    rows.append({**case, "model": name, "controller": "graybox", **gray,
                                 "beats_kinematic": gray["lat_max_m"] < kin["lat_max_m"]
                                 and gray["lat_mean_m"] < kin["lat_mean_m"]})
                print(f"done: {site} {fb} {lin}", file=sys.stderr, flush=True)
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    """The rows as a fixed-width table."""
    head = (f"{'site':11s} {'fb':5s} {'lin':9s} {'solver':10s} {'model':13s} {'ctrl':9s}"
            f" {'lat max':>8s}"
            f" {'mean':>7s} {'it med':>6s} {'p99':>6s} {'max':>6s} {'capped':>9s}"
            f" {'step med':>8s} {'p99':>6s} {'cpu med':>7s} {'p99':>6s} {'p99/med':>7s}"
            f" {'inf':>4s} {'dwd rms':>7s} {'beats':>5s}")
    lines = [head]
    for r in rows:
        lin = "traj" if r["linearisation"] == "trajectory" else "op.point"
        capped = f"{r['capped_last_iterate']}+{r['capped_shifted_plan']}"
        beats = "" if "beats_kinematic" not in r else ("yes" if r["beats_kinematic"] else "NO")
        lines.append(
            f"{r['site']:11s} {r['feedback']:5s} {lin:9s} {r['solver']:10s} {r['model']:13s}"
            f" {r['controller']:9s}"
            f" {r['lat_max_m']:8.3f} {r['lat_mean_m']:7.4f} {r['it_median']:6.0f}"
            f" {r['it_p99']:6.0f} {r['it_max']:6.0f} {capped:>9s}"
            f" {r['step_median_ms']:8.3f} {r['step_p99_ms']:6.2f} {r['cpu_median_ms']:7.3f}"
            f" {r['cpu_p99_ms']:6.2f} {r['cpu_p99_ms'] / r['cpu_median_ms']:7.2f}"
            f" {r['infeasible']:4d} {r['omega_d_change_rms']:7.3f} {beats:>5s}")
    return "\n".join(lines)


def _parse_set(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--set {item}: give KEY=VALUE (an MpcSettings field)")
        out[key] = json.loads(value)
    MpcSettings(**out)  # a bad key or value fails here, before any training
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="two 200 s models and 60 s closed loops (a smoke run)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="an MpcSettings override (JSON value), repeatable")
    ap.add_argument("--json", help="also write the rows here")
    ap.add_argument("--sites", nargs="+", choices=SITES, default=list(SITES))
    ap.add_argument("--feedback", nargs="+", choices=FEEDBACK, default=list(FEEDBACK))
    ap.add_argument("--linearisations", nargs="+", choices=LINEARISATIONS,
                    default=list(LINEARISATIONS))
    ap.add_argument("--models", nargs="+", metavar="SECONDS:SEED",
                    help="the training drives (default: 800:0 800:1 800:2 600:7)")
    args = ap.parse_args(argv)
    overrides = _parse_set(args.set)
    t0 = time.perf_counter()
    chosen = (tuple((float(m.split(":")[0]), int(m.split(":")[1])) for m in args.models)
              if args.models else QUICK_MODELS if args.quick else MODELS)
    models = train_models(chosen)
    st = MpcSettings(**overrides)
    print(f"models: {', '.join(models)} of haul-road (truth labels, default GpSettings, "
          f"{next(iter(models.values())).n_support} support points), trained in "
          f"{time.perf_counter() - t0:.0f} s; MPC settings: cap "
          f"{st.osqp_max_iter or 'by linearisation (MpcSettings.iteration_cap)'} iterations, "
          f"solver {st.qp_solver}, "
          f"omega_feedback_gain {getattr(st, 'omega_feedback_gain', 'absent')}"
          + (f", overrides {overrides}" if overrides else ""), flush=True)
    rows = sweep(models, overrides, 60.0 if args.quick else None, tuple(args.sites),
                 tuple(args.feedback), tuple(args.linearisations))
    print(table(rows))
    gray = [r for r in rows if r["controller"] == "graybox"]
    ekf = [r for r in gray if r["feedback"] == "ekf"]
    print(f"gray box beats kinematic in max and mean: {sum(r['beats_kinematic'] for r in gray)}"
          f" of {len(gray)}; EKF rows with iteration p99 <= 150: "
          f"{sum(r['it_p99'] <= 150 for r in ekf)} of {len(ekf)}; infeasible steps: "
          f"{sum(r['infeasible'] for r in rows)}; total {time.perf_counter() - t0:.0f} s")
    if args.json:
        write_atomic(Path(args.json), json.dumps({"settings": overrides, "rows": rows},
                                                indent=1).encode())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
