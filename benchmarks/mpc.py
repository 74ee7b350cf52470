"""Benchmark of the LTV-MPC: step time, a do-mpc comparison, the closed loop vs real time.

    .venv/bin/python benchmarks/mpc.py [--quick] [--no-dompc] [--json OUT]

Every gray-box row uses a trained model, built first in a temporary workspace (a few
seconds): 300 s of simulated ``haul-road`` (seed 0, truth labels), default ``GpSettings``
(2000 support points, lagged 0.3 s), and the same with ``--sideslip-lag 0`` (the paper's
static map). The output's first line says which.

1. One MPC step (delay prediction, linearise, discretise, QP update, solve) of the gray-box
   MPC, timed inside a closed loop on ``haul-road`` (realistic warm starts), the kinematic
   MPC right after it; both linearisations; the gray-box step median over the kinematic
   one (wall and CPU time), also with a 4000-point model (800 s of haul-road, seed 0,
   ``max_points=4000``); the static map, ``--adapt`` and ``--cautious``.
2. The same tracking task (haul-road, the dynamic truck, the same dead-time compensation)
   with do-mpc (CasADi + IPOPT, nonlinear MPC on the kinematic model): step time and
   lateral error beside the LTV-MPC's kinematic one.
3. The whole evaluation of haul-road with the three controllers (the gray box on the
   default model) as a multiple of real time, with each controller's tracking.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
from adapt import _dataset  # benchmarks/adapt.py: a simulated drive, ingested
from numpy.typing import NDArray

from adt.controller.delay import CommandBuffer, predict_with_model
from adt.controller.models import KinematicPrediction
from adt.controller.mpc import LtvMpc, MpcStep, make_model
from adt.controller.settings import MpcSettings
from adt.evaluation.closed_loop import RunLog, run_closed_loop
from adt.evaluation.comparison import evaluate
from adt.evaluation.ekf_feedback import EkfFeedback
from adt.evaluation.metrics import compute_metrics
from adt.evaluation.settings import ClosedLoopSettings
from adt.gp_training.settings import GpSettings
from adt.gp_training.train import train_model
from adt.sideslip import SideslipRuntime
from adt.sideslip.adapt import AdaptSettings
from adt.tracks.files import load_track
from adt.vehicle.params import KinematicParams, VehicleParams
from adt.vehicle.truck import DynamicTruck

FloatArray = NDArray[np.float64]


TRAIN_SECONDS = 300.0  # of haul-road driving (seed 0) for the benchmark's models
TRAIN_SEED = 0


def trained_models(seconds: float = TRAIN_SECONDS,
                   seed: int = TRAIN_SEED) -> tuple[SideslipRuntime, SideslipRuntime, str]:
    """The default model (lagged 0.3 s) and the paper's static map (lag 0), both with default
    ``GpSettings`` otherwise, trained on ``seconds`` of simulated haul-road (``seed``, truth
    labels) in a temporary workspace; and a line that says so."""
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="adt-bench-mpc-") as tmp:
        haul = _dataset(Path(tmp), "haul-road", seconds, seed, "default")
        lagged = train_model([haul], GpSettings()).kernel.runtime()
        static = train_model([haul], GpSettings(sideslip_lag_s=0.0)).kernel.runtime()
    about = (f"models: trained on {seconds:.0f} s of haul-road (seed {seed}, truth labels, "
             f"default GpSettings): {lagged.n_support} support points, lag {lagged.lag_s} s "
             f"(the default) and 0 s (static map), built in {time.perf_counter() - t0:.0f} s")
    return lagged, static, about


def large_model(points: int = 4000, seconds: float = 800.0,
                seed: int = TRAIN_SEED) -> SideslipRuntime:
    """The default model with ``points`` support points (``GpSettings.max_points``), trained
    on ``seconds`` of haul-road (a 300 s drive has fewer rows than 4000)."""
    with tempfile.TemporaryDirectory(prefix="adt-bench-mpc-") as tmp:
        haul = _dataset(Path(tmp), "haul-road", seconds, seed, "default")
        return train_model([haul], GpSettings(max_points=points)).kernel.runtime()


def _stats(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms)
    return {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)),
            "min_ms": float(a.min())}


def _closed(name: str, st: MpcSettings, sideslip: object | None, track_name: str,
            duration: float | None) -> RunLog:
    vp = VehicleParams()
    mpc = LtvMpc(vp.kinematic(), make_model(name, st, sideslip), st)  # type: ignore[arg-type]
    return run_closed_loop(load_track(track_name), mpc, DynamicTruck(vp),
                           ClosedLoopSettings(duration=duration))


# -- do-mpc --------------------------------------------------------------------------------
class DoMpcController:
    """do-mpc (CasADi + IPOPT, orthogonal collocation) on the kinematic model (eq. 1), with
    the same cost, bounds and dead-time compensation as :class:`LtvMpc`; duck-types the
    part of :class:`LtvMpc` that the closed loop uses."""

    name = "do-mpc"

    def __init__(self, params: KinematicParams, settings: MpcSettings) -> None:
        import do_mpc
        from casadi import cos, sin

        self.params = params
        self.settings = settings
        self.dead_time = params.T_d
        p = params
        model = do_mpc.model.Model("continuous")
        x1 = model.set_variable("_x", "x1")
        y1 = model.set_variable("_x", "y1")
        psi = model.set_variable("_x", "psi")
        phi = model.set_variable("_x", "phi")
        om = model.set_variable("_x", "omega")
        vx = model.set_variable("_x", "vx")
        vd = model.set_variable("_u", "v_d")
        wd = model.set_variable("_u", "omega_d")
        xr = model.set_variable("_tvp", "x_ref")
        yr = model.set_variable("_tvp", "y_ref")
        model.set_rhs("x1", vx * cos(psi))
        model.set_rhs("y1", vx * sin(psi))
        model.set_rhs("psi", (sin(phi) * vx + p.l2 * om) / (p.l2 + p.l1 * cos(phi)))
        model.set_rhs("phi", om)
        model.set_rhs("omega", (-om + p.k_omega * wd) / p.T_omega)
        model.set_rhs("vx", (-vx + p.k_v * vd) / p.T_v)
        model.setup()
        _ = (x1, y1)
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = settings.N
        mpc.settings.t_step = settings.Ts
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes"}
        q = settings.q_diag
        cost = q[0] * (model.x["x1"] - xr) ** 2 + q[1] * (model.x["y1"] - yr) ** 2
        mpc.set_objective(lterm=cost, mterm=cost)
        mpc.set_rterm(v_d=settings.r_diag[0], omega_d=settings.r_diag[1])
        mpc.bounds["lower", "_u", "v_d"] = settings.v_d_min
        mpc.bounds["upper", "_u", "v_d"] = settings.v_d_max
        mpc.bounds["lower", "_u", "omega_d"] = -settings.omega_d_max
        mpc.bounds["upper", "_u", "omega_d"] = settings.omega_d_max
        mpc.set_nl_cons("phi_up", model.x["phi"], ub=settings.phi_max, soft_constraint=True,
                        penalty_term_cons=settings.slack_quadratic)
        mpc.set_nl_cons("phi_lo", -model.x["phi"], ub=settings.phi_max, soft_constraint=True,
                        penalty_term_cons=settings.slack_quadratic)
        tvp = mpc.get_tvp_template()
        self._ref = np.zeros((settings.N, 6))

        def tvp_fun(t_now: float) -> object:
            for k in range(settings.N + 1):
                r = self._ref[max(k - 1, 0)] if k > 0 else self._ref[0]
                tvp["_tvp", k, "x_ref"] = r[0]
                tvp["_tvp", k, "y_ref"] = r[1]
            return tvp

        mpc.set_tvp_fun(tvp_fun)
        mpc.setup()
        self._mpc = mpc
        self._model = KinematicPrediction()
        self.buffer = CommandBuffer(0.0, np.zeros(2))
        self._started = False

    def reset(self, t0: float, u0: FloatArray) -> None:
        """A new run; u0 (2,) what the plant has been receiving."""
        self.buffer.reset(t0, u0)
        self._mpc.u0 = np.asarray(u0, dtype=float).reshape(2, 1)
        self._started = False

    def horizon_times(self) -> FloatArray:
        """Times [s] from now of x_1..x_N."""
        return self.dead_time + self.settings.Ts * np.arange(1, self.settings.N + 1,
                                                             dtype=np.float64)

    def step(self, t: float, x: FloatArray, alpha: float, x_ref: FloatArray) -> MpcStep:
        """One call (same compensation as LtvMpc)."""
        t0 = time.perf_counter()
        c0 = time.thread_time()
        x0, _ = predict_with_model(self.params, self._model, x,
                                   self.buffer.segments(t, self.dead_time))
        self._ref = x_ref
        x0c = x0.reshape(6, 1)
        if not self._started:
            self._mpc.x0 = x0c
            self._mpc.set_initial_guess()
            self._started = True
        u = np.asarray(self._mpc.make_step(x0c), dtype=float).ravel()
        stats = self._mpc.solver_stats
        ok = bool(stats.get("success", False))
        u = np.array([np.clip(u[0], self.settings.v_d_min, self.settings.v_d_max),
                      np.clip(u[1], -self.settings.omega_d_max, self.settings.omega_d_max)])
        self.buffer.push(t, u)
        dt = time.perf_counter() - t0
        N = self.settings.N
        return MpcStep(u=u, X=np.zeros((N, 6)), U=np.zeros((N, 2)), x0=x0, solved=ok,
                       fallback=not ok, status=str(stats.get("return_status", "")),
                       slack_max=0.0, out_of_domain=0, step_s=dt,
                       step_cpu_s=time.thread_time() - c0,
                       qp_s=float(stats.get("t_wall_total", dt)),
                       iterations=int(stats.get("iter_count", 0)))

    def safe_step(self, t: float, deceleration: float = 1.0) -> FloatArray:
        """Safe command on a non-finite state."""
        u = np.array([max(0.0, float(self.buffer.last[0]) - deceleration * self.settings.Ts),
                      0.0])
        self.buffer.push(t, u)
        return u


def _row(name: str, d: dict[str, Any]) -> str:
    cpu = d.get("cpu") or {}
    qp = d.get("qp") or {}
    vals = (d.get("median_ms"), d.get("p99_ms"), cpu.get("median_ms"), cpu.get("p99_ms"),
            qp.get("median_ms"))
    return f"{name:50s}" + "".join(f"{float(v):9.3f}" if v is not None else f"{'-':>9s}"
                                   for v in vals)


def table(out: dict[str, Any]) -> str:
    """The results side by side: step times [ms] (wall and this thread's CPU time), do-mpc
    beside the LTV-MPC, the evaluation as a multiple of real time."""
    lines = [f"machine load (1, 5, 15 min): {out.get('machine_load')}",
             str(out.get("models")),
             f"{'one MPC step [ms]':50s} wall med  wall p99   cpu med   cpu p99    qp med"]
    steps = out.get("step", {})
    assert isinstance(steps, dict)
    for k, v in steps.items():
        lines.append(_row(k, v) if isinstance(v, dict) else f"{k:50s} {v}")
        if isinstance(v, dict) and "learning_ms_per_step" in v:
            lines.append(f"{'    learning per control step (0.3 s)':50s}"
                         f"{v['learning_ms_per_step']:9.3f}   ({v['support_points_added']} "
                         "points learnt)")
    for key in ("graybox_over_kinematic_step", "graybox_over_kinematic_step_large"):
        ratio = out.get(key)
        if isinstance(ratio, dict):
            lines.append(f"gray-box step / kinematic step (trajectory, median, "
                         f"{ratio['support_points']} support points): "
                         f"{ratio['wall_median']:.2f}x wall, {ratio['cpu_median']:.2f}x cpu")
    dm = out.get("do_mpc")
    if isinstance(dm, dict):
        d, lt = dm["do_mpc"], dm["ltv_kinematic"]
        lines.append(_row("do-mpc (kinematic, IPOPT)", {**d["step"], "cpu": d["cpu"]}))
        lines.append(_row("LTV-MPC kinematic (same task)", {
            "median_ms": lt["step_median_ms"], "p99_ms": lt["step_p99_ms"],
            "cpu": {"median_ms": lt.get("cpu_median_ms"), "p99_ms": lt.get("cpu_p99_ms")}}))
        lines.append(f"{'do-mpc / LTV-MPC, median wall':38s}{out['do_mpc_speedup_median']:9.1f}x"
                     f"   lateral error max do-mpc {d['lat_err_max_m']:.3f} m, LTV-MPC "
                     f"{lt['lat_err_max_m']:.3f} m")
    for k, v in out.items():
        if k.startswith("evaluate/") and isinstance(v, dict):
            cpu = v.get("realtime_factor_cpu")
            cpu_txt = f", {cpu:.0f}x by CPU time" if cpu is not None else ""
            lines.append(f"{k:38s}{v['realtime_factor']:9.1f}x real time (wall {v['wall_s']:.2f} s"
                         f" for {v['sim_s']:.0f} s simulated{cpu_txt})")
            for name, m in v["controllers"].items():
                lines.append(f"    {name:34s} lat max {m['lat_err_max_m']:.3f} m, mean "
                             f"{m['lat_err_mean_m']:.4f} m, step med {m['solve_ms_median']:.3f}"
                             f" ms wall / {m['solve_cpu_ms_median']:.3f} ms cpu, "
                             f"{m['infeasible_steps']} infeasible, "
                             f"{m['out_of_domain_steps']} out of domain")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="40 s of driving instead of a lap")
    ap.add_argument("--no-dompc", action="store_true", help="skip the do-mpc comparison")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args(argv)
    duration = 40.0 if args.quick else None
    out: dict[str, object] = {"machine_load": os.getloadavg()}

    # the models every gray-box row uses (trained here, a few seconds)
    lagged, static, about = trained_models()
    out["models"] = about
    print(about, file=sys.stderr)

    # 1. step time of the gray-box MPC with the trained model (after a short warm-up run
    # that loads the compiled kernels, which a truck does once at start); the kinematic MPC
    # right after each, so the ratio is measured under the same load
    _closed("graybox", MpcSettings(), lagged, "haul-road", 1.5)
    steps: dict[str, object] = {}
    for lin in ("trajectory", "operating_point"):
        st = MpcSettings(linearisation=lin)
        log = _closed("graybox", st, lagged, "haul-road", duration)
        steps[f"graybox/{lin}"] = {**_stats(log.step_ms), "cpu": _stats(log.step_cpu_ms),
                                   "qp": _stats(log.qp_ms), "steps": len(log.step_ms)}
        log = _closed("kinematic", st, None, "haul-road", duration)
        steps[f"kinematic/{lin}"] = {**_stats(log.step_ms), "cpu": _stats(log.step_cpu_ms),
                                     "qp": _stats(log.qp_ms)}
    gray, kin = steps["graybox/trajectory"], steps["kinematic/trajectory"]
    assert isinstance(gray, dict) and isinstance(kin, dict)
    out["graybox_over_kinematic_step"] = {
        "wall_median": gray["median_ms"] / kin["median_ms"],
        "cpu_median": gray["cpu"]["median_ms"] / kin["cpu"]["median_ms"],
        "support_points": lagged.n_support}
    # the same ratio with 4000 support points (the support's growth, issue 25): the gray
    # box and the kinematic MPC alternately, twice, so both see the same load
    big = large_model()
    _closed("graybox", MpcSettings(), big, "haul-road", 1.5)
    st = MpcSettings()
    for rep in range(2):
        log = _closed("graybox", st, big, "haul-road", duration)
        steps[f"graybox/trajectory/{big.n_support}-points/{rep}"] = {
            **_stats(log.step_ms), "cpu": _stats(log.step_cpu_ms), "qp": _stats(log.qp_ms)}
        log = _closed("kinematic", st, None, "haul-road", duration)
        steps[f"kinematic/trajectory/beside-{big.n_support}/{rep}"] = {
            **_stats(log.step_ms), "cpu": _stats(log.step_cpu_ms), "qp": _stats(log.qp_ms)}
    g4 = [steps[f"graybox/trajectory/{big.n_support}-points/{r}"] for r in range(2)]
    k4 = [steps[f"kinematic/trajectory/beside-{big.n_support}/{r}"] for r in range(2)]
    out["graybox_over_kinematic_step_large"] = {
        "wall_median": float(np.median([g["median_ms"] for g in g4]))
        / float(np.median([k["median_ms"] for k in k4])),
        "cpu_median": float(np.median([g["cpu"]["median_ms"] for g in g4]))
        / float(np.median([k["cpu"]["median_ms"] for k in k4])),
        "support_points": big.n_support}
    log = _closed("graybox", MpcSettings(), static, "haul-road", duration)
    steps["graybox/trajectory/static-map"] = {
        **_stats(log.step_ms), "cpu": _stats(log.step_cpu_ms), "qp": _stats(log.qp_ms)}
    # --adapt (EKF feedback, the gate open throughout: the residual GP fills its budget, the
    # worst case of the cost) and --cautious, on the default (lagged) model
    vp = VehicleParams()
    cl = ClosedLoopSettings(duration=duration)
    res = evaluate(load_track("haul-road"), ["graybox"], sideslip_model=lagged,
                   feedback=lambda: EkfFeedback(vp), closed_loop=cl,
                   adapt=AdaptSettings(discrepancy_rms=0.0))
    log = res.logs["graybox"]
    learn = res.adaptation["graybox"]
    steps["graybox/trajectory/--adapt"] = {
        **_stats(log.step_ms), "cpu": _stats(log.step_cpu_ms), "qp": _stats(log.qp_ms),
        "learning_ms_per_step": 1e3 * learn.learn_s / max(len(log.step_ms), 1),
        "support_points_added": learn.support_points}
    log = _closed("graybox", MpcSettings(cautious=True), lagged, "haul-road", duration)
    steps["graybox/trajectory/--cautious"] = {
        **_stats(log.step_ms), "cpu": _stats(log.step_cpu_ms), "qp": _stats(log.qp_ms)}
    out["step"] = steps
    print(json.dumps({"step": steps}, indent=1), file=sys.stderr)

    # 2. do-mpc beside the LTV-MPC (kinematic model, same task)
    if not args.no_dompc:
        try:
            st = MpcSettings()
            vp = VehicleParams()
            dm = DoMpcController(vp.kinematic(), st)
            log = run_closed_loop(load_track("haul-road"), dm, DynamicTruck(vp),  # type: ignore[arg-type]
                                  ClosedLoopSettings(duration=duration))
            m = compute_metrics(log, st)
            ltv = compute_metrics(_closed("kinematic", st, None, "haul-road", duration), st)
            out["do_mpc"] = {
                "do_mpc": {"step": _stats(log.step_ms), "cpu": _stats(log.step_cpu_ms),
                           "lat_err_max_m": m.lat_err_max_m,
                           "lat_err_mean_m": m.lat_err_mean_m, "completed": m.completed,
                           "not_solved": m.infeasible_steps},
                "ltv_kinematic": {"step_median_ms": ltv.solve_ms_median,
                                  "step_p99_ms": ltv.solve_ms_p99,
                                  "cpu_median_ms": ltv.solve_cpu_ms_median,
                                  "cpu_p99_ms": ltv.solve_cpu_ms_p99,
                                  "lat_err_max_m": ltv.lat_err_max_m,
                                  "lat_err_mean_m": ltv.lat_err_mean_m},
            }
            out["do_mpc_speedup_median"] = float(np.median(log.step_ms)) / ltv.solve_ms_median
        except ImportError as exc:
            out["do_mpc"] = f"not available: {exc}"
        print(json.dumps({"do_mpc": out["do_mpc"]}, indent=1), file=sys.stderr)

    # 3. the whole evaluation of haul-road, three controllers, vs real time
    vp = VehicleParams()
    st = MpcSettings()
    track = load_track("haul-road")
    fields = ("lat_err_max_m", "lat_err_mean_m", "lat_err_rms_m", "lat_err_p95_m",
              "solve_ms_median", "solve_ms_p99", "solve_cpu_ms_median", "solve_cpu_ms_p99",
              "infeasible_steps", "out_of_domain_steps", "completed")
    for lin in ("trajectory", "operating_point"):
        st = MpcSettings(linearisation=lin)
        t0 = time.perf_counter()
        c0 = time.process_time()
        res = evaluate(track, sideslip_model=lagged, settings=st, plant_params=vp,
                       closed_loop=ClosedLoopSettings(duration=duration))
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0
        sim = sum(m.sim_s for m in res.metrics.values())
        out[f"evaluate/{lin}"] = {
            "wall_s": wall, "sim_s": sim, "realtime_factor": sim / wall, "cpu_s": cpu,
            "realtime_factor_cpu": sim / cpu,
            "controllers": {k: {f: getattr(m, f) for f in fields}
                            for k, m in res.metrics.items()},
        }
    print(json.dumps(out, indent=1, default=float))
    print(table(out), file=sys.stderr)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
