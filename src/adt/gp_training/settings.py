"""Settings of the sideslip GP fit (one frozen pydantic model, validated once at the boundary)."""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

#: The paper's hand-picked hyperparameters (section III-C): sigma_F = 1, noise variance 0.001,
#: all three length scales 6. Labels are in rad; see ``GpSettings.paper_length_scale_units``.
PAPER_SIGNAL_VARIANCE = 1.0
PAPER_NOISE_VARIANCE = 1e-3
PAPER_LENGTH_SCALE = 6.0

Method = Literal["exact", "sparse"]
Hyperparameters = Literal["paper", "learn"]
Labels = Literal["truth", "ekf"]
LengthScaleUnits = Literal["standardised", "degrees", "si"]


class GpSettings(BaseModel):
    """How to fit alpha = g(phi, omega, vx).

    Inputs z = (phi [rad], omega [rad/s], vx [m/s]); the label alpha [rad].
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    method: Method = Field(
        "exact",
        description="'exact': Cholesky GP on a selected subset; 'sparse': SGPR (Titsias) with "
        "inducing points on all rows",
    )
    hyperparameters: Hyperparameters = Field(
        "paper",
        description="'paper' (the default): sigma_F=1, noise variance 0.001, length scales 6 "
        "(in paper_length_scale_units); 'learn': maximise the log marginal likelihood "
        "(L-BFGS, restarts, noise floor). 'paper' generalises better beyond the training "
        "drive (the test drive and the closed loop), 'learn' fits closer inside it",
    )
    labels: Labels | None = Field(
        None,
        description="'truth' (truth_* columns), 'ekf' (estimated columns) or None: truth where "
        "the dataset has truth_alpha, else ekf. Inputs and labels come from the same source.",
    )
    max_points: int = Field(
        2000, ge=10, le=20_000,
        description="exact GP: support points chosen by k-center cover of the standardised "
        "inputs; sparse: points for learning the hyperparameters",
    )
    paper_length_scale_units: LengthScaleUnits = Field(
        "standardised",
        description="the units the paper's length scale 6 applies to: standardised inputs "
        "(z - mean) / std, degrees (deg, deg/s, m/s) or SI (rad, rad/s, m/s)",
    )
    noise_std_min: float = Field(
        math.radians(0.2), gt=0, le=1,
        description="lower bound on the learned noise std [rad] (0.2 deg; stops overfitting)",
    )
    length_scale_min: float = Field(
        0.01, gt=0, le=100.0,
        description="'learn': lower bound on the length scales, in standardised input units "
        "(a floor keeps the fit smooth where it must extrapolate)",
    )
    restarts: int = Field(
        2, ge=1, le=32,
        description="L-BFGS starts on the first (smallest) cover: length scales 1, then "
        "log-uniform draws",
    )
    restart_points: int = Field(
        200, ge=10, le=20_000,
        description="size of the k-center subset the restarts run on; the best start is then "
        "refined on nested covers growing by ladder_factor up to refine_points",
    )
    max_iter: int = Field(50, ge=1, le=10_000, description="L-BFGS iterations per start")
    refine_points: int = Field(
        5000, ge=10, le=20_000,
        description="size of the last k-center subset (of the support points) the "
        "hyperparameters are refined on (all of them up to this many); the posterior itself "
        "uses all support points",
    )
    refine_iter: int = Field(
        6, ge=0, le=100,
        description="damped Newton steps per refinement cover (each costs one Cholesky and "
        "one inverse of that size)",
    )
    ladder_factor: float = Field(
        3.0, ge=1.5, le=20.0, description="size ratio of consecutive refinement covers"
    )
    inducing_points: int = Field(
        300, ge=8, le=4000, description="sparse: number of inducing points (k-center)"
    )
    chunk_rows: int = Field(
        32_768, ge=256, le=262_144,
        description="sparse: rows per chunk when accumulating the SGPR terms"
    )
    candidate_cap: int = Field(
        30_000, ge=100, le=1_000_000,
        description="k-center runs on a random subsample of at most this many rows",
    )
    seed: int = Field(0, ge=0, le=2**32 - 1,
                      description="seed of the random subsampling and restarts")
    sideslip_lag_s: float = Field(
        0.3, ge=0.0, le=2.0,
        description="T > 0 [s] (default 0.3): alpha follows g(phi, omega, vx) with a "
        "first-order lag, alpha' = (g - alpha) / T; g is fitted to alpha + T dalpha/dt and "
        "the controller and validation filter it. 0: alpha = g, the paper's static map. "
        "The truck's sideslip trails the static map (its lateral and yaw dynamics): "
        "held-out haul-road driving fits 0.3-0.4 s best, and 0.3 s gave the better closed "
        "loop (README)",
    )
    mirror: bool = Field(
        True,
        description="train on the data and its mirror image (the truck is left-right "
        "symmetric: alpha(-phi, -omega, vx) = -alpha(phi, omega, vx))",
    )
