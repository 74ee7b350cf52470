"""A synthetic sideslip dataset that looks like the physics, for tests, benchmarks and demos.

Not the dynamic truck model: a closed-form stand-in. The steady part follows the lateral
acceleration of an articulated vehicle, alpha_ss ~ vx^2 sin(phi) / (l2 + l1 cos(phi)) / (c g),
the transient part grows with the articulation rate, so alpha reaches a few degrees at 4-5 m/s
and 40 deg articulation, like the paper's training data.
"""

from __future__ import annotations

import math

import numpy as np

from adt.gp_training.data import ArrayDataset
from adt.numeric import FloatArray

L1, L2, G = 1.36, 3.65, 9.81
STIFFNESS = 3.0  # c in the steady-state term [-]
TRANSIENT_GAIN = 0.15  # [s]: alpha_tr = gain * omega * vx / 5 m/s
SATURATION = 0.2  # [rad]: tyre saturation, alpha = a_s tanh(alpha_lin / a_s)


def sideslip(phi: FloatArray, omega: FloatArray, vx: FloatArray) -> FloatArray:
    """The synthetic truth alpha [rad] of (phi [rad], omega [rad/s], vx [m/s]), shapes (n,)."""
    steady = vx**2 * np.sin(phi) / (L2 + L1 * np.cos(phi)) / (STIFFNESS * G)
    transient = TRANSIENT_GAIN * omega * vx / 5.0 * (1.0 + 2.0 * np.abs(np.sin(phi)))
    lin = steady + transient
    return np.asarray(SATURATION * np.tanh(lin / SATURATION), dtype=np.float64)


def synthetic_dataset(
    n_rows: int,
    *,
    seed: int = 0,
    segments: int = 8,
    dt: float = 0.1,
    phi_max_deg: float = 43.0,
    speed: tuple[float, float] = (4.0, 5.0),
    label_noise_deg: float = 0.05,
    rate_scale: float = 1.0,
    dataset_id: str = "synthetic",
) -> ArrayDataset:
    """``n_rows`` rows over ``segments`` drives at ``dt`` [s] spacing.

    Each drive steers phi(t) as a sum of three slow sinusoids bounded by ``phi_max_deg``, the
    speed varies slowly within ``speed`` [m/s]; ``rate_scale`` speeds up the steering (a more
    dynamic drive, like the paper's test track). Columns: t, segment, truth_phi, truth_omega,
    truth_vx, truth_alpha (+ ``label_noise_deg`` white noise), truth_vy, and EKF-like estimates
    phi, omega, vx, alpha (truth plus measurement-like noise) with their ``_std`` columns.
    """
    rng = np.random.default_rng(seed)
    per = np.full(segments, n_rows // segments)
    per[: n_rows % segments] += 1
    cols: dict[str, list[FloatArray]] = {k: [] for k in (
        "t", "segment", "truth_phi", "truth_omega", "truth_vx", "truth_alpha", "truth_vy"
    )}
    t0 = 0.0
    for seg, n in enumerate(per):
        t = np.arange(n) * dt
        freqs = rng.uniform(0.01, 0.06, 3) * 2 * math.pi * rate_scale  # rad/s
        amps = rng.dirichlet(np.ones(3)) * math.radians(phi_max_deg) * rng.uniform(0.7, 1.0)
        phases = rng.uniform(0, 2 * math.pi, 3)
        arg = np.outer(t, freqs) + phases
        phi = np.sin(arg) @ amps
        omega = np.cos(arg) @ (amps * freqs)
        v_lo, v_hi = speed
        vx = v_lo + (v_hi - v_lo) * 0.5 * (1 + np.sin(0.013 * t * 2 * math.pi + rng.uniform(0, 6)))
        alpha = sideslip(phi, omega, vx)
        cols["t"].append(t0 + t)
        cols["segment"].append(np.full(n, seg, dtype=np.float64))
        cols["truth_phi"].append(phi)
        cols["truth_omega"].append(omega)
        cols["truth_vx"].append(vx)
        cols["truth_alpha"].append(alpha + rng.normal(0, math.radians(label_noise_deg), n))
        cols["truth_vy"].append(vx * np.tan(alpha))  # alpha = atan2(v_y, v_x)
        t0 += n * dt + 10.0
    out: dict[str, np.ndarray] = {k: np.concatenate(v) for k, v in cols.items()}
    out["segment"] = out["segment"].astype(np.int64)
    noise = {"phi": math.radians(0.3), "omega": math.radians(0.8), "vx": 0.05,
             "alpha": math.radians(0.3)}
    for name, std in noise.items():
        out[name] = out[f"truth_{name}"] + rng.normal(0, std, n_rows)
        out[f"{name}_std"] = np.full(n_rows, std)
    return ArrayDataset(out, dataset_id=dataset_id)
