"""Closed-loop metrics of one run (what ``adt evaluate`` reports per controller)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict

from adt.controller import MpcSettings
from adt.evaluation.closed_loop import RunLog

_PHI_TOL = math.radians(0.5)  # plant articulation beyond the bound that counts as violated


class ControllerMetrics(BaseModel):
    """Tracking quality, solver timing and fault counts of one controller's run.

    Lateral error: signed distance of the front axle from the reference path [m]; solve
    times are the whole MPC call (delay prediction, linearisation, discretisation, QP update
    and solve) [ms] of wall time, ``solve_cpu_ms_*`` of this thread's CPU time (what the
    call costs when the machine is shared); ``qp_ms_*`` the QP solver's own solve time [ms].
    ``qp_iterations_*``: the QP solver's iterations per step (median, p99, max; active-set
    changes or OSQP's ADMM iterations, ``MpcSettings.qp_solver``);
    ``capped_steps``: QPs stopped at their iteration or time budget (``MpcSettings``'s
    ``osqp_max_iter``, ``step_budget_ms``), of which ``capped_last_iterate_steps`` used the
    last iterate (residuals within ``cap_residual_factor`` of the tolerances) and
    ``capped_shifted_plan_steps`` the shifted previous plan;
    ``infeasible_steps``: QPs that ended neither solved nor at the cap (infeasible, non
    convex, a non-finite answer), each of which used the shifted previous plan;
    ``nan_state_steps``: non-finite feedback, a safe command sent; ``fallback_steps``: the
    steps that sent no plan of their own (infeasible, capped beyond the tolerance, non-finite
    feedback); ``out_of_domain_steps``: calls with a sideslip query clamped to the model's
    box; ``out_of_domain_share`` [0-1]: the share of the run's time (logged plant samples)
    whose state lay outside the model's stored training domain (box and support distance;
    an adapted model's as it was at the end) when ``outside_domain`` is given, else the
    clamped calls' share of the MPC steps for the gray box and None for the others.
    ``constraint_violations``: plant samples with |phi| above the bound (0.5 deg
    tolerance) plus commands outside the input bounds. ``omega_d_change_rms``: the rms
    change of the articulation-rate command from one MPC call to the next [rad/s] (a
    steering actuator's wear; a controller that flips its command every call shows here).
    """

    model_config = ConfigDict(frozen=True)

    controller: str
    completed: bool
    diverged: bool
    lat_err_max_m: float
    lat_err_mean_m: float
    lat_err_rms_m: float
    lat_err_p95_m: float
    heading_err_max_deg: float
    solve_ms_median: float
    solve_ms_p99: float
    solve_cpu_ms_median: float
    solve_cpu_ms_p99: float
    qp_ms_median: float
    qp_ms_p99: float
    qp_iterations_median: float
    qp_iterations_p99: float
    qp_iterations_max: float
    capped_steps: int
    capped_last_iterate_steps: int
    capped_shifted_plan_steps: int
    mpc_steps: int
    infeasible_steps: int
    nan_state_steps: int
    fallback_steps: int
    out_of_domain_steps: int
    out_of_domain_queries: int
    out_of_domain_share: float | None
    omega_d_change_rms: float
    constraint_violations: int
    phi_max_deg: float
    slack_max_deg: float
    alpha_max_deg: float
    distance_m: float
    sim_s: float
    wall_s: float
    realtime_factor: float


def _share(mask: NDArray[np.bool_]) -> float:
    return float(np.count_nonzero(mask)) / mask.size if mask.size else 0.0


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else math.nan


def compute_metrics(log: RunLog, settings: MpcSettings,
                    outside_domain: NDArray[np.bool_] | None = None) -> ControllerMetrics:
    """Metrics of a :class:`RunLog` under the bounds of ``settings``; ``outside_domain``
    (one per logged plant sample): whether its state lay outside the model's domain."""
    e = np.abs(np.asarray(log.lateral_error, dtype=float))
    he = np.abs(np.asarray(log.heading_error, dtype=float))
    solved_ms = np.asarray(
        [m for m, nan in zip(log.step_ms, log.nan_state, strict=True) if not nan], dtype=float
    )
    cpu_ms = np.asarray(
        [m for m, nan in zip(log.step_cpu_ms, log.nan_state, strict=True) if not nan],
        dtype=float,
    )
    qp_ms = np.asarray(
        [m for m, nan in zip(log.qp_ms, log.nan_state, strict=True) if not nan], dtype=float
    )
    its = np.asarray(log.iterations, dtype=float)
    state = np.asarray(log.state, dtype=float).reshape(-1, 6)
    phi = np.abs(state[:, 3]) if state.size else np.zeros(0)
    u = np.asarray(log.u, dtype=float).reshape(-1, 2)
    tol = 1e-9
    input_viol = int(np.count_nonzero(
        (u[:, 0] > settings.v_d_max + tol) | (u[:, 0] < settings.v_d_min - tol)
        | (np.abs(u[:, 1]) > settings.omega_d_max + tol)
    ))
    phi_viol = int(np.count_nonzero(phi > settings.phi_max + _PHI_TOL))
    capped = np.asarray(log.capped, dtype=bool)
    actions = np.asarray(log.cap_action, dtype=str)
    n_capped = int(np.count_nonzero(capped))
    capped_plan = int(np.count_nonzero(capped & (actions == "shifted-plan")))
    infeasible = int(sum(1 for ok, cap, nan in zip(log.solved, log.capped, log.nan_state,
                                                   strict=True)
                         if not ok and not cap and not nan))
    nan_steps = int(sum(log.nan_state))
    s = np.asarray(log.s, dtype=float)
    return ControllerMetrics(
        controller=log.controller,
        completed=log.completed,
        diverged=log.diverged,
        lat_err_max_m=float(e.max()) if e.size else math.nan,
        lat_err_mean_m=float(e.mean()) if e.size else math.nan,
        lat_err_rms_m=float(np.sqrt(np.mean(e * e))) if e.size else math.nan,
        lat_err_p95_m=_pct(e, 95),
        heading_err_max_deg=math.degrees(float(he.max())) if he.size else math.nan,
        solve_ms_median=_pct(solved_ms, 50),
        solve_ms_p99=_pct(solved_ms, 99),
        solve_cpu_ms_median=_pct(cpu_ms, 50),
        solve_cpu_ms_p99=_pct(cpu_ms, 99),
        qp_ms_median=_pct(qp_ms, 50),
        qp_ms_p99=_pct(qp_ms, 99),
        qp_iterations_median=_pct(its, 50),
        qp_iterations_p99=_pct(its, 99),
        qp_iterations_max=float(its.max()) if its.size else math.nan,
        capped_steps=n_capped,
        capped_last_iterate_steps=n_capped - capped_plan,
        capped_shifted_plan_steps=capped_plan,
        mpc_steps=len(log.t_mpc),
        infeasible_steps=infeasible,
        nan_state_steps=nan_steps,
        fallback_steps=infeasible + capped_plan + nan_steps,
        out_of_domain_steps=int(np.count_nonzero(np.asarray(log.out_of_domain) > 0)),
        out_of_domain_queries=int(np.sum(log.out_of_domain)),
        omega_d_change_rms=(float(np.sqrt(np.mean(np.diff(u[:, 1]) ** 2)))
                            if u.shape[0] > 1 else math.nan),
        out_of_domain_share=(
            _share(np.asarray(outside_domain, dtype=bool)) if outside_domain is not None
            else _share(np.asarray(log.out_of_domain) > 0) if log.controller == "graybox"
            else None),
        constraint_violations=input_viol + phi_viol,
        phi_max_deg=math.degrees(float(phi.max())) if phi.size else math.nan,
        slack_max_deg=math.degrees(float(max(log.slack, default=0.0))),
        alpha_max_deg=math.degrees(float(np.max(np.abs(log.alpha)))) if log.alpha else math.nan,
        distance_m=float(s[-1] - s[0]) if s.size else 0.0,
        sim_s=log.sim_s,
        wall_s=log.wall_s,
        realtime_factor=log.sim_s / log.wall_s if log.wall_s > 0 else math.inf,
    )
