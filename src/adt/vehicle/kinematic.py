"""Kinematic (eq. 1), kinematic-slip (eq. 2) and gray-box (eq. 6) ADT models.

One right-hand side serves all three: the front-axle sideslip ``alpha`` is zero (kinematic),
a given parameter (kinematic-slip) or ``g(phi, omega, vx)`` (gray-box). Analytic Jacobians
include the path through ``g``.

State  ``x = [x1, y1, psi1, phi, omega, vx]``  [m, m, rad, rad, rad/s, m/s]
Input  ``u = [v_d, omega_d]``                   [m/s, rad/s]

All functions broadcast over leading axes: ``x`` (..., 6), ``u`` (..., 2), ``alpha`` (...),
``dalpha`` (..., 3) with the gradient of alpha with respect to (phi, omega, vx).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from adt.vehicle.params import KinematicParams

FloatArray = NDArray[np.float64]

STATE_NAMES = ("x1", "y1", "psi1", "phi", "omega", "vx")
STATE_UNITS = ("m", "m", "rad", "rad", "rad/s", "m/s")
INPUT_NAMES = ("v_d", "omega_d")
NX = 6
NU = 2

SideslipFunction = Callable[[FloatArray], tuple[FloatArray, FloatArray]]
"""``g(z) -> (alpha, dalpha_dz)`` for ``z`` (..., 3) = (phi [rad], omega [rad/s], vx [m/s]);
alpha (...) [rad], gradient (..., 3)."""


def slip_rhs(p: KinematicParams, x: FloatArray, u: FloatArray, alpha: FloatArray) -> FloatArray:
    """dx/dt of eq. (2) with front sideslip ``alpha`` [rad]; ``alpha = 0`` gives eq. (1)."""
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    psi, phi, om, vx = x[..., 2], x[..., 3], x[..., 4], x[..., 5]
    den = p.l2 + p.l1 * np.cos(phi)
    heading = psi + alpha
    out = np.empty(np.broadcast_shapes(x.shape, (*u.shape[:-1], NX)))
    out[..., 0] = vx * np.cos(heading)
    out[..., 1] = vx * np.sin(heading)
    out[..., 2] = (np.sin(phi + alpha) * vx + p.l2 * om) / den
    out[..., 3] = om
    out[..., 4] = (-om + p.k_omega * u[..., 1]) / p.T_omega
    out[..., 5] = (-vx + p.k_v * u[..., 0]) / p.T_v
    return out


def slip_jacobians(
    p: KinematicParams,
    x: FloatArray,
    alpha: FloatArray,
    dalpha: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """(df/dx (..., 6, 6), df/du (..., 6, 2)) of eq. (2).

    ``dalpha`` (..., 3) is d alpha / d(phi, omega, vx); ``None`` means alpha is a constant
    parameter (kinematic and kinematic-slip models). df/du does not depend on the state.
    """
    x = np.asarray(x, dtype=float)
    batch = x.shape[:-1]
    psi, phi, om, vx = x[..., 2], x[..., 3], x[..., 4], x[..., 5]
    alpha = np.broadcast_to(np.asarray(alpha, dtype=float), batch)
    if dalpha is None:
        g = np.zeros((*batch, 3))
    else:
        g = np.broadcast_to(np.asarray(dalpha, dtype=float), (*batch, 3))
    gphi, gom, gv = g[..., 0], g[..., 1], g[..., 2]

    heading = psi + alpha
    ch, sh = np.cos(heading), np.sin(heading)
    cpa, spa = np.cos(phi + alpha), np.sin(phi + alpha)
    den = p.l2 + p.l1 * np.cos(phi)
    num = spa * vx + p.l2 * om

    A = np.zeros((*batch, NX, NX))
    # x1' = vx cos(psi + alpha)
    A[..., 0, 2] = -vx * sh
    A[..., 0, 3] = -vx * sh * gphi
    A[..., 0, 4] = -vx * sh * gom
    A[..., 0, 5] = ch - vx * sh * gv
    # y1' = vx sin(psi + alpha)
    A[..., 1, 2] = vx * ch
    A[..., 1, 3] = vx * ch * gphi
    A[..., 1, 4] = vx * ch * gom
    A[..., 1, 5] = sh + vx * ch * gv
    # psi1' = (sin(phi + alpha) vx + l2 omega) / (l2 + l1 cos phi)
    A[..., 2, 3] = cpa * (1.0 + gphi) * vx / den + num * p.l1 * np.sin(phi) / den**2
    A[..., 2, 4] = (cpa * gom * vx + p.l2) / den
    A[..., 2, 5] = (cpa * gv * vx + spa) / den
    A[..., 3, 4] = 1.0
    A[..., 4, 4] = -1.0 / p.T_omega
    A[..., 5, 5] = -1.0 / p.T_v

    B = np.zeros((*batch, NX, NU))
    B[..., 4, 1] = p.k_omega / p.T_omega
    B[..., 5, 0] = p.k_v / p.T_v
    return A, B


class VehicleModel(Protocol):
    """What the MPC needs of a prediction model."""

    name: str

    def sideslip(self, x: FloatArray) -> tuple[FloatArray, FloatArray | None]:
        """alpha (...) [rad] and its gradient (..., 3) w.r.t. (phi, omega, vx), or None."""
        ...

    def rhs(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """dx/dt (..., 6)."""
        ...

    def jacobians(self, x: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        """df/dx (..., 6, 6) and df/du (..., 6, 2)."""
        ...


@dataclass(frozen=True)
class _SlipModelBase:
    params: KinematicParams

    def sideslip(self, x: FloatArray) -> tuple[FloatArray, FloatArray | None]:
        raise NotImplementedError

    def rhs(self, x: FloatArray, u: FloatArray) -> FloatArray:
        alpha, _ = self.sideslip(x)
        return slip_rhs(self.params, x, u, alpha)

    def jacobians(self, x: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        alpha, dalpha = self.sideslip(x)
        return slip_jacobians(self.params, x, alpha, dalpha)


@dataclass(frozen=True)
class KinematicModel(_SlipModelBase):
    """Eq. (1): the front axle does not slide (alpha = 0)."""

    name: str = "kinematic"

    def sideslip(self, x: FloatArray) -> tuple[FloatArray, FloatArray | None]:
        return np.zeros(np.shape(x)[:-1]), None


@dataclass(frozen=True)
class KinematicSlipModel(_SlipModelBase):
    """Eq. (2): a constant front sideslip ``alpha`` [rad] as a parameter."""

    alpha: float = 0.0
    name: str = "kinematic-slip"

    def sideslip(self, x: FloatArray) -> tuple[FloatArray, FloatArray | None]:
        return np.full(np.shape(x)[:-1], self.alpha), None


@dataclass(frozen=True)
class GrayBoxModel(_SlipModelBase):
    """Eq. (6): alpha = g(phi, omega, vx), with g returning its value and gradient."""

    g: SideslipFunction | None = None
    name: str = "graybox"

    def sideslip(self, x: FloatArray) -> tuple[FloatArray, FloatArray | None]:
        if self.g is None:
            raise ValueError("GrayBoxModel needs a sideslip function g")
        z = np.asarray(x, dtype=float)[..., 3:6]
        alpha, grad = self.g(z)
        return np.asarray(alpha, dtype=float), np.asarray(grad, dtype=float)


def turning_radius(p: KinematicParams, phi: float) -> float:
    """Steady kinematic radius of the front axle's path [m] at articulation ``phi`` [rad]."""
    return float((p.l1 * np.cos(phi) + p.l2) / np.sin(phi))


def articulation_for_curvature(p: KinematicParams, kappa: FloatArray) -> FloatArray:
    """Steady articulation [rad] whose kinematic front-axle path has curvature ``kappa`` [1/m].

    Solves ``sin(phi) = kappa (l2 + l1 cos(phi))`` in closed form.
    """
    k = np.asarray(kappa, dtype=float)
    # a sin(phi) + b cos(phi) = c with a = 1, b = -kappa l1, c = kappa l2
    b = -k * p.l1
    c = k * p.l2
    r = np.sqrt(1.0 + b * b)
    return np.arcsin(np.clip(c / r, -1.0, 1.0)) - np.arctan2(b, 1.0)
