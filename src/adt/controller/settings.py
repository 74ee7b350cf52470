"""Settings of the LTV-MPC (frozen pydantic models).

Defaults are the paper's Table I (Shahirpour et al., "Gray-Box MPC for ADTs via GP learning
of sideslip"); angles are stored in radians, the degree values of Table I in the comments.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

Linearisation = Literal["operating_point", "trajectory"]
"""Where the model is linearised: at the current (delay-compensated) operating point for the
whole horizon, as the paper does, or stage by stage along the previous solution's trajectory
shifted by one sample."""
QpSolverName = Literal["osqp", "active-set"]
"""How a step's QP is solved: OSQP on the sparse form (ADMM, to a tolerance) or DAQP's dual
active set on the condensed form (exact, warm-started from the last active set)."""

SlipHold = Literal["constant", "velocity", "decay", "ratio"]
"""How the kinematic-slip MPC holds the measured sideslip over its horizon
(:class:`adt.controller.models.KinematicSlipPrediction`): ``constant`` in eq. (2) as written
(the paper's literal reading), ``velocity`` in the velocity direction only, ``decay`` fading
to zero with ``slip_decay_s``, ``ratio`` as a fraction of the articulation. Why ``decay``
is the default: docs/decisions/0001-prediction-models.md."""

ControllerName = Literal["kinematic", "kinematic-slip", "graybox"]

Weight = Annotated[float, Field(ge=0, le=1e9)]
"""One diagonal weight of Q or R (the defaults are 0 to 100)."""


#: The QP's iteration budget per step by linearisation when ``osqp_max_iter`` is None:
#: along the trajectory 150 tracks as an unbounded solve under EKF feedback (its cap's last
#: iterates are within tolerance); at the one operating point the plans need up to ~4000 and
#: 150 loses to the kinematic MPC (docs/decisions/0011-articulation-rate-feedback.md).
DEFAULT_ITERATION_CAP: dict[str, int] = {"trajectory": 150, "operating_point": 4000}
#: The QP's iteration budget while a run's first solves settle, with the default caps.
DEFAULT_COLD_CAP = 4000


class MpcSettings(BaseModel):
    """Everything the LTV-MPC needs besides the vehicle parameters."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    Ts: float = Field(0.3, gt=0, le=10, description="sample time [s] (Table I)")
    N: int = Field(20, ge=2, le=200, description="horizon length [samples] (Table I)")
    q_diag: tuple[Weight, Weight, Weight, Weight, Weight, Weight] = Field(
        (100.0, 100.0, 0.0, 0.0, 0.0, 0.0),
        description="state weights Q on [x1, y1, psi1, phi, omega, vx] (Table I)",
    )
    r_diag: tuple[Weight, Weight] = Field(
        (1.0, 10.0),
        description="input-rate weights R on [v_d, omega_d]; Table I's (1, 1) lets the gray-box "
        "MPC's exact plans flip omega_d's sign from one call to the next (rms change 0.18 "
        "rad/s per call against the kinematic MPC's 0.04) and makes its closed loop amplify "
        "rounding; 10 on omega_d removes that (docs/decisions/0013-active-set-qp.md)",
    )
    state_regularisation: float = Field(
        1e-6, ge=0, le=1e6,
        description="tiny weight added to every state so P keeps a fixed pattern"
    )
    phi_max: float = Field(
        math.radians(42.0), gt=0, lt=math.pi / 2, description="|phi| bound [rad] (42 deg), soft"
    )
    omega_d_max: float = Field(
        math.radians(12.0), gt=0, le=math.pi, description="|omega_d| bound [rad/s] (12 deg/s)"
    )
    v_d_max: float = Field(8.0, gt=0, le=50, description="|v_d| bound [m/s] (Table I)")
    v_d_min: float = Field(
        0.0, ge=-50, le=50,
        description="lowest speed command [m/s]: forward driving only by default"
    )
    slack_quadratic: float = Field(
        1e5, gt=0, le=1e12, description="quadratic weight on the phi-bound slack [1/rad^2]"
    )
    slack_linear: float = Field(
        1e4, ge=0, le=1e12,
        description="linear (exact-penalty) weight on the phi-bound slack [1/rad]"
    )
    linearisation: Linearisation = Field(
        "trajectory", description="linearisation point; 'trajectory' measured better"
    )
    delay_compensation: bool = Field(
        True, description="predict the state over the dead time with the commands already sent"
    )
    dead_time: float | None = Field(
        None, ge=0, le=5, description="dead time the MPC compensates [s]; None: the params' T_d"
    )
    delay_substep: float = Field(
        0.25, ge=1e-3, le=5, description="RK4 step over the dead-time prediction [s]"
    )
    slip_hold: SlipHold = Field(
        "decay", description="how the kinematic-slip MPC holds the measured alpha"
    )
    slip_decay_s: float = Field(
        0.5, gt=0, le=60, description="time constant of slip_hold='decay' [s] (T_omega)"
    )
    slip_ratio_phi_eps: float = Field(
        math.radians(3.0), gt=0, le=1, description="regularisation of slip_hold='ratio' [rad]"
    )
    omega_feedback_gain: float = Field(
        0.2, gt=0, le=1,
        description="the MPC starts from the steering actuator's predicted articulation rate "
        "moved by this share toward the measured one per call (1: the measured rate as it "
        "is; adt.controller.actuator): 0.2 leaves 0.22 of an estimate's white noise and "
        "follows a model error within about 1.5 s "
        "(docs/decisions/0011-articulation-rate-feedback.md)",
    )
    cautious: bool = Field(
        False, description="graybox: add the trusted share of the measured model error "
        "(docs/decisions/0005-cautious-mpc.md)"
    )
    cautious_fit_s: float = Field(
        15.0, gt=0, le=3600, description="memory of the cautious model-error fit [s]"
    )
    cautious_trust: float = Field(
        0.5, ge=0, le=1, description="share of the fitted model error the cautious MPC uses"
    )
    qp_solver: QpSolverName = Field(
        "active-set",
        description="the QP's solver: 'active-set' (DAQP on the condensed QP: exact, a few "
        "active-set changes per step, so a step's p99 stays near its median) or 'osqp' "
        "(ADMM on the sparse QP, to osqp_eps_abs / osqp_eps_rel; its early-stopped iterates "
        "lean toward the last plan) (docs/decisions/0013-active-set-qp.md); the caps count "
        "either solver's iterations",
    )
    osqp_eps_abs: float = Field(1e-4, gt=0, le=1, description="OSQP absolute tolerance")
    osqp_eps_rel: float = Field(1e-4, gt=0, le=1, description="OSQP relative tolerance")
    osqp_max_iter: int | None = Field(
        None, ge=10, le=1_000_000,
        description="iteration budget of one step's QP (the cap; what happens there: "
        "cap_residual_factor); None: by linearisation (iteration_cap), 150 along the "
        "trajectory, where it tracks as an unbounded solve under EKF feedback, 4000 at the "
        "operating point, whose plans need them "
        "(docs/decisions/0011-articulation-rate-feedback.md)",
    )
    cold_iteration_cap: int | None = Field(
        None, ge=10, le=1_000_000,
        description="the QP's iteration budget until a solve first converges within the "
        "warm cap (a run's first steps: the cold start and the engagement's transient need "
        "several hundred; held to the warm cap the MPC lags behind for seconds, "
        "docs/decisions/0011-articulation-rate-feedback.md); never below the warm cap; "
        "None: 4000 with the default warm cap, the warm cap itself when osqp_max_iter is "
        "given (a budget given holds on every step)",
    )
    step_budget_ms: float | None = Field(
        None, gt=0, le=10_000,
        description="time budget of one step's QP solve [ms] (OSQP's time limit), a cap like "
        "osqp_max_iter; None: none (a time cap makes a closed loop depend on the machine)",
    )
    cap_residual_factor: float = Field(
        10.0, ge=1, le=1e6,
        description="a QP stopped at its cap uses its last iterate when the primal and the "
        "dual residual are within this factor of OSQP's stopping tolerances "
        "(eps_abs + eps_rel x the norms); otherwise the step uses the shifted previous plan",
    )
    osqp_polish: bool = Field(False, description="OSQP solution polishing")
    osqp_check_termination: int = Field(
        10, ge=1, le=10_000, description="OSQP checks convergence every n iterations"
    )
    osqp_adaptive_rho_interval: int = Field(
        25, ge=1, le=10_000,
        description="OSQP rho update interval [iterations]; fixed, because OSQP's automatic "
        "choice depends on measured times and makes closed loops irreproducible",
    )

    @property
    def cold_cap(self) -> int:
        """The QP's iteration budget until a solve converges within :attr:`iteration_cap`:
        ``cold_iteration_cap`` (at least the warm cap), or its default
        (:data:`DEFAULT_COLD_CAP` with the default warm cap; the warm cap itself when
        ``osqp_max_iter`` is given)."""
        if self.cold_iteration_cap is not None:
            return max(self.cold_iteration_cap, self.iteration_cap)
        if self.osqp_max_iter is not None:
            return self.osqp_max_iter
        return max(DEFAULT_COLD_CAP, self.iteration_cap)

    def with_budget(self, max_iter: int, step_budget_ms: float | None,
                    cap_residual_factor: float) -> MpcSettings:
        """These settings with another QP budget (``osqp_max_iter``, ``step_budget_ms`` [ms]
        or None, ``cap_residual_factor``), validated like them."""
        return MpcSettings.model_validate({
            **self.model_dump(), "osqp_max_iter": max_iter,
            "step_budget_ms": step_budget_ms, "cap_residual_factor": cap_residual_factor})

    @property
    def iteration_cap(self) -> int:
        """The QP's iteration budget per step: ``osqp_max_iter``, or the linearisation's
        default (:data:`DEFAULT_ITERATION_CAP`)."""
        if self.osqp_max_iter is not None:
            return self.osqp_max_iter
        return DEFAULT_ITERATION_CAP[self.linearisation]

    @model_validator(mode="after")
    def _check_bounds(self) -> MpcSettings:
        if self.v_d_min >= self.v_d_max:
            raise ValueError(f"v_d_min ({self.v_d_min}) must be below v_d_max ({self.v_d_max})")
        if self.v_d_min < -self.v_d_max:
            raise ValueError(f"v_d_min ({self.v_d_min}) must be >= -v_d_max ({-self.v_d_max})")
        return self
