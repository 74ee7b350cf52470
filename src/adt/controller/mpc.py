"""The linear time-varying MPC of the paper's section IV.

Each call: take the articulation rate from the steering actuator's model corrected by the
measured one (:mod:`adt.controller.actuator`), compensate the dead time (predict the state
at ``t + T_d`` with the commands already sent), linearise the chosen model (analytic
Jacobians of :mod:`adt.vehicle`) at the operating point or along the previous solution
shifted by one sample, discretise every stage with ZOH at Ts (matrix exponential of the
whole horizon, with the affine term of a non-equilibrium linearisation point), update the
fixed-structure OSQP problem and solve it warm-started. A QP that is not solved falls back
to the previous plan, shifted; one stopped at its budget (``MpcSettings.osqp_max_iter``,
``step_budget_ms``) uses its last iterate when the residuals are within
``cap_residual_factor`` of the tolerances, else that same fallback.

Speed: the linearisation, discretisation and dead-time prediction run as compiled kernels
(:mod:`adt.controller.compiled`, no Python loop over stages; the numpy implementations are
the reference, ``LtvMpc(..., compiled=False)``); a model whose sideslip ignores tau is
queried once for the dead-time steps; the QP writes its new values in place.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from adt.controller.actuator import ArticulationRateObserver
from adt.controller.cautious import CautiousGrayBoxPrediction
from adt.controller.compiled import linearise_discretise
from adt.controller.condensed_qp import CondensedQp
from adt.controller.delay import CommandBuffer, predict_over_delay, substeps
from adt.controller.discretise import zoh_affine
from adt.controller.models import (
    GrayBoxPrediction,
    KinematicPrediction,
    KinematicSlipPrediction,
    PredictionModel,
    Sideslip,
    SideslipModel,
    linearise,
)
from adt.controller.qp import QpSolution, TrackingQp
from adt.controller.settings import ControllerName, MpcSettings
from adt.errors import ConfigError
from adt.numeric import FloatArray
from adt.vehicle import KinematicParams

NX, NU = 6, 2
_NO_GRAD = np.zeros((1, 3))
CAP_ACTIONS = ("last-iterate", "shifted-plan")
"""What a step whose QP stopped at its budget used: the last iterate (its residuals within
``cap_residual_factor`` of the tolerances) or the shifted previous plan (with no plan, the
last command)."""


@dataclass(frozen=True)
class MpcStep:
    """The outcome of one call.

    ``u`` (2,) the command sent [m/s, rad/s]; ``X`` (N, 6) predicted states at
    ``t + T_d + k Ts`` (k = 1..N), ``U`` (N, 2) the plan; ``x0`` (6,) the delay-compensated
    state; ``solved``: the QP was solved; ``fallback``: it gave no plan to use (not solved, or
    capped beyond the tolerance), so the shifted previous plan or, with no plan, the last
    command was sent; ``slack_max`` [rad]; ``out_of_domain``: sideslip
    queries clamped to the model's box; ``step_s`` wall time of the whole call [s],
    ``step_cpu_s`` its CPU time on this thread [s] (blind to other processes on a busy
    machine), ``qp_s`` OSQP's solve time [s], ``iterations``; ``capped``: the QP stopped at
    its iteration or time budget, ``cap_action`` what the step used then (:data:`CAP_ACTIONS`;
    ``""`` when not capped).
    """

    u: FloatArray
    X: FloatArray
    U: FloatArray
    x0: FloatArray
    solved: bool
    fallback: bool
    status: str
    slack_max: float
    out_of_domain: int
    step_s: float
    qp_s: float
    iterations: int
    step_cpu_s: float = 0.0
    capped: bool = False
    cap_action: str = ""


def _repeat_first(ss: Sideslip, n: int) -> Sideslip:
    """``ss`` (one point) repeated n times (the out-of-domain count is the caller's)."""
    g = None if ss.grad is None else np.repeat(ss.grad, n, axis=0)
    return Sideslip(np.repeat(ss.alpha, n), np.repeat(ss.alpha_yaw, n), g, ss.yaw_same, 0)


def make_model(name: ControllerName, settings: MpcSettings,
               sideslip: SideslipModel | None = None) -> PredictionModel:
    """The prediction model of a controller name (``graybox`` needs ``sideslip``; with
    ``settings.cautious`` it is :class:`CautiousGrayBoxPrediction`)."""
    if name == "kinematic":
        return KinematicPrediction()
    if name == "kinematic-slip":
        return KinematicSlipPrediction.from_settings(settings)
    if name == "graybox":
        if sideslip is None:
            raise ConfigError("the graybox controller needs a sideslip model")
        if settings.cautious:
            return CautiousGrayBoxPrediction.from_settings(sideslip, settings)
        return GrayBoxPrediction(sideslip)
    raise ConfigError(f"unknown controller '{name}': use kinematic, kinematic-slip or graybox")


class LtvMpc:
    """LTV-MPC for the front-axle tracking of the ADT.

    Parameters
    ----------
    params
        The kinematic model's parameters (Table I: lengths [m], lags [s], dead time [s]).
    model
        The prediction model (:func:`make_model`: kinematic, kinematic-slip or graybox).
    settings
        Horizon, sample time ``Ts`` [s], weights and bounds; default :class:`MpcSettings`.
    compiled
        The linearisation, discretisation and dead-time prediction run compiled
        (:mod:`adt.controller.compiled`, default) or as the numpy reference (same results to
        rounding).

    Notes
    -----
    Call :meth:`reset` before a run, then :meth:`step` every ``settings.Ts`` seconds with
    the reference from :meth:`horizon_times`; ``step`` returns the command u (2,):
    the speed command v_d [m/s] and the articulation-rate command omega_d [rad/s].

    Examples
    --------
    >>> import numpy as np
    >>> from adt.controller.mpc import LtvMpc, make_model
    >>> from adt.controller.settings import MpcSettings
    >>> from adt.vehicle import VehicleParams
    >>> settings = MpcSettings()
    >>> mpc = LtvMpc(VehicleParams().kinematic(), make_model("kinematic", settings), settings)
    >>> mpc.name
    'kinematic'
    """

    def __init__(self, params: KinematicParams, model: PredictionModel,
                 settings: MpcSettings | None = None, compiled: bool = True) -> None:
        self.params = params
        self.model = model
        self.settings = settings or MpcSettings()
        s = self.settings
        self.dead_time = params.T_d if s.dead_time is None else s.dead_time
        self._delay = self.dead_time if s.delay_compensation else 0.0
        self._qp: TrackingQp | CondensedQp = (
            CondensedQp(s) if s.qp_solver == "active-set" else TrackingQp(s))
        self._omega_observer = ArticulationRateObserver(
            params, self.dead_time, s.omega_feedback_gain, max_gap=4.0 * s.Ts)
        self._tau: FloatArray = self._delay + s.Ts * np.arange(s.N, dtype=np.float64)
        # (stage start times after the measurement [s])
        self.buffer = CommandBuffer(0.0, np.zeros(NU))
        self._plan_X: FloatArray | None = None
        self._plan_U: FloatArray | None = None
        self._plan_age = 0
        self._compiled = compiled
        # a model whose sideslip ignores tau (kinematic, graybox) is queried once for the
        # dead-time steps, which all sit at the measured state
        self._tau_dependent = bool(model.depends_on_tau)
        # the one operating point stands for the whole horizon: a gray box's lag (0.3 s)
        # has settled long before its end (N Ts = 6 s), so the point is queried there,
        # where alpha = g with g's whole gradient (at the first stage the lag would hold
        # the measured alpha over the horizon: measured 2.50 / 0.82 m max / mean against
        # 1.57 / 0.23 m, docs/decisions/0009-bounded-qp-and-operating-point.md); a
        # kinematic-slip hold keeps its first stage's value
        self._op_tau = self._tau[-1:] if isinstance(model, GrayBoxPrediction) else self._tau[:1]

    @property
    def name(self) -> str:
        """The model's name."""
        return self.model.name

    @property
    def qp(self) -> TrackingQp | CondensedQp:
        """The QP each step solves, in the form its solver takes (``MpcSettings.qp_solver``;
        it is solved through :meth:`step`)."""
        return self._qp

    def set_qp_budget(self, osqp_max_iter: int, step_budget_ms: float | None = None,
                      cap_residual_factor: float | None = None) -> None:
        """Change the QP's budget from the next step on (``MpcSettings``'s
        ``osqp_max_iter``, ``step_budget_ms`` [ms] or None, ``cap_residual_factor``, the
        current one when None); the plan and the warm start are kept."""
        s = self.settings
        factor = s.cap_residual_factor if cap_residual_factor is None else cap_residual_factor
        self._qp.set_budget(osqp_max_iter, step_budget_ms, factor)
        self.settings = self._qp.settings

    def reset(self, t0: float, u0: FloatArray) -> None:
        """Start a run at ``t0`` [s]; ``u0`` (2,) is what the plant has been receiving."""
        self.buffer.reset(t0, np.asarray(u0, dtype=float))
        self.model.reset()
        self._omega_observer.reset()
        self._plan_X = None
        self._plan_U = None
        self._plan_age = 0

    def horizon_times(self) -> FloatArray:
        """Times [s] from now of the predicted states x_1..x_N (N,)."""
        s = self.settings
        return self._delay + s.Ts * np.arange(1, s.N + 1, dtype=np.float64)

    # -- the call ----------------------------------------------------------------------
    def step(self, t: float, x: FloatArray, alpha: float, x_ref: FloatArray) -> MpcStep:
        """One MPC call: solve the QP from the measured state and send (record) the command.

        Parameters
        ----------
        t
            The call's time [s].
        x
            The measured state (6,): x1, y1 [m], psi1, phi [rad], omega [rad/s], vx [m/s].
        alpha
            The measured sideslip [rad] (used by kinematic-slip and a lagged gray box).
        x_ref
            The reference (N, 6) at :meth:`horizon_times`.

        Returns
        -------
        MpcStep
            The command ``u`` (v_d [m/s], omega_d [rad/s]), the plan, and how the QP went
            (solved, iterations, capped and what was sent instead, step time [s]).
        """
        t_start = time.perf_counter()
        c_start = time.thread_time()
        s = self.settings
        x = np.array(x, dtype=float)  # a copy: the articulation rate is replaced below
        if s.omega_feedback_gain < 1.0:
            x[4] = self._omega_observer.update(t, float(x[4]), self.buffer)
        self.model.measure(x, alpha)
        u_last = self.buffer.last
        steps = substeps(self.buffer.segments(t, self._delay), s.delay_substep)
        n_d = len(steps)
        x_meas = np.repeat(x[None, :], n_d, axis=0)
        tau_d = np.array([st[3] for st in steps])
        plan = self._shifted_plan() if s.linearisation == "trajectory" else None
        if plan is not None:
            # every linearisation point is known before the delay prediction: one batched
            # sideslip query for the dead-time steps and the N stages
            xbar, ubar = plan
            ss_all = None
            if n_d and not self._tau_dependent:
                # the dead-time steps all query the measured state: once is enough
                ss_all = self.model.sideslip(np.vstack([x[None, :], xbar]),
                                             np.concatenate([tau_d[:1], self._tau]))
                if ss_all.outside is None and ss_all.out_of_domain:
                    ss_all = None  # which point was outside is unknown: query them all
            if ss_all is not None:
                ss_1, ss = ss_all.split(1)
                # the count is the same as with n_d queries of the measured state
                n_first = int(ss_all.outside[0]) if ss_all.outside is not None else 0
                ss = Sideslip(ss.alpha, ss.alpha_yaw, ss.grad, ss.yaw_same,
                              ss_all.out_of_domain + (n_d - 1) * n_first)
                ss_d = _repeat_first(ss_1, n_d)
            else:
                ss_all = self.model.sideslip(np.vstack([x_meas, xbar]),
                                             np.concatenate([tau_d, self._tau]))
                ss_d, ss = ss_all.split(n_d)
            x0 = self._predict(x, steps, ss_d) if n_d else x
        else:
            ss_d = self.model.sideslip(x_meas, tau_d)
            x0 = self._predict(x, steps, ss_d) if n_d else x
            xbar, ubar = self._first_points(x0, u_last, x_ref)
            ss = self.model.sideslip(xbar, self._op_tau if xbar.shape[0] == 1
                                     else self._tau[: xbar.shape[0]])
        n_out = ss_d.out_of_domain + ss.out_of_domain
        # a frame at the start position keeps the QP well scaled
        origin = x0[:2].copy()
        shift = np.zeros(NX)
        shift[:2] = origin
        Ad, Bd, cd_local = self._discrete(ss, xbar, ubar, origin)
        if Ad.shape[0] == 1:
            Ad = np.broadcast_to(Ad, (s.N, NX, NX))
            Bd = np.broadcast_to(Bd, (s.N, NX, NU))
            cd_local = np.broadcast_to(cd_local, (s.N, NX))
        sol = self._qp.solve(x0 - shift, Ad, Bd, cd_local, x_ref - shift, u_last, origin)
        return self._finish(t, t_start, c_start, x0, sol, shift, n_out)

    def _discrete(self, ss: Sideslip, xbar: FloatArray, ubar: FloatArray,
                  origin: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(Ad, Bd, cd) of every stage (n, ...) in the frame at ``origin`` (2,): eq. (2)
        linearised at (xbar, ubar) with ``ss`` and discretised with ZOH at Ts (the compiled
        :func:`linearise_discretise`; ``compiled=False``: the numpy reference)."""
        p = self.params
        if not self._compiled:
            f, A, B = linearise(p, ss, xbar, ubar)
            c = f - np.einsum("nij,nj->ni", A, xbar) - np.einsum("nij,nj->ni", B, ubar)
            Ad, Bd, cd = zoh_affine(A, B, c, self.settings.Ts)
            shift = np.zeros(NX)
            shift[:2] = origin
            return Ad, Bd, cd - shift + np.einsum("nij,j->ni", Ad, shift)
        grad = ss.grad
        has_grad = grad is not None
        return linearise_discretise(
            np.ascontiguousarray(xbar), np.ascontiguousarray(ubar),
            np.ascontiguousarray(ss.alpha), np.ascontiguousarray(ss.alpha_yaw),
            np.ascontiguousarray(grad) if grad is not None else _NO_GRAD, has_grad,
            ss.yaw_same, p.l1, p.l2, p.k_omega, p.T_omega, p.k_v, p.T_v, self.settings.Ts,
            float(origin[0]), float(origin[1]),
        )

    def _predict(self, x: FloatArray, steps: list[tuple[float, float, float, float]],
                 ss_d: Sideslip) -> FloatArray:
        """The state at t + T_d (6,) after the RK4 ``steps`` with the dead-time sideslip."""
        return predict_over_delay(self.params, x, steps, ss_d.alpha, ss_d.alpha_yaw,
                                  compiled=self._compiled)

    def _shifted_plan(self) -> tuple[FloatArray, FloatArray] | None:
        """The previous plan moved to this call: stage k's (xbar, ubar) is the previous
        plan's (x_k, u_k) shifted by the plan's age (N, 6), (N, 2); None without a plan."""
        if self._plan_X is None or self._plan_U is None:
            return None
        N = self.settings.N
        a = self._plan_age
        if a == 1:  # the usual case: the plan's states as they are, its inputs moved by one
            U = self._plan_U
            return self._plan_X, np.concatenate([U[1:], U[-1:]])
        # the previous plan's x_{j} (j = 1..N) lies at its t + T_d + j Ts = now + T_d + (j - a) Ts
        Xfull = np.vstack([self._plan_X, np.repeat(self._plan_X[-1:], a, axis=0)])
        Ufull = np.vstack([self._plan_U, np.repeat(self._plan_U[-1:], a, axis=0)])
        xbar = Xfull[a - 1 : a - 1 + N]
        ubar = Ufull[a : a + N]
        return xbar, ubar

    def _first_points(self, x0: FloatArray, u_last: FloatArray,
                      x_ref: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(xbar (n, 6), ubar (n, 2)): the operating point (n = 1) or, without a plan to
        follow, the reference from the compensated state on (n = N)."""
        s = self.settings
        if s.linearisation == "operating_point":
            return x0[None, :], u_last[None, :]
        N = s.N
        xbar = np.empty((N, NX))
        ubar = np.empty((N, NU))
        xbar[0] = x0
        xbar[1:] = x_ref[: N - 1]
        ubar[:, 0] = np.append(x_ref[: N - 1, 5], x_ref[N - 2, 5])
        ubar[:, 1] = 0.0
        return xbar, ubar

    def _finish(self, t: float, t_start: float, c_start: float, x0: FloatArray,
                sol: QpSolution,
                shift: FloatArray, n_out: int) -> MpcStep:
        s = self.settings
        if sol.usable:
            X = sol.X + shift
            U = sol.U
            self._plan_X, self._plan_U, self._plan_age = X, U, 1
            u = U[0].copy()
            fallback = False
            slack = float(np.max(sol.slack))
        else:
            fallback = True
            slack = 0.0
            if self._plan_X is not None and self._plan_U is not None:
                a = min(self._plan_age, s.N - 1)
                u = self._plan_U[a].copy()
                X, U = self._plan_X, self._plan_U
                self._plan_age += 1
            else:
                u = self.buffer.last
                X = np.repeat(x0[None, :], s.N, axis=0)
                U = np.repeat(u[None, :], s.N, axis=0)
        u = self._clip(u)
        self.buffer.push(t, u)
        return MpcStep(
            u=u, X=X, U=U, x0=x0, solved=sol.solved, fallback=fallback, status=sol.status,
            slack_max=slack, out_of_domain=n_out, step_s=time.perf_counter() - t_start,
            qp_s=sol.solve_s, iterations=sol.iterations,
            step_cpu_s=time.thread_time() - c_start, capped=sol.capped,
            cap_action=(CAP_ACTIONS[1] if fallback else CAP_ACTIONS[0]) if sol.capped else "",
        )

    def _clip(self, u: FloatArray) -> FloatArray:
        s = self.settings
        return np.array([
            min(max(float(u[0]), s.v_d_min), s.v_d_max),
            min(max(float(u[1]), -s.omega_d_max), s.omega_d_max),
        ])

    def safe_step(self, t: float, deceleration: float = 1.0) -> FloatArray:
        """A safe command when the state is unusable: the speed command ramps down by
        ``deceleration`` [m/s^2], the articulation rate is zero; recorded as sent.
        Returns u (2,)."""
        s = self.settings
        v = max(s.v_d_min, float(self.buffer.last[0]) - deceleration * s.Ts)
        u = np.array([v, 0.0])
        self.buffer.push(t, u)
        if self._plan_U is not None:
            self._plan_age += 1
        return u
