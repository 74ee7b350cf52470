"""Compiled kernels of the MPC's hot path (numba, cached on disk like the dynamic truck's).

- :func:`linearise_discretise`: eq. (2) and its analytic Jacobians at every stage (the
  compiled twin :func:`adt.vehicle.kinematic_compiled.slip_linearise_into`), the affine term
  of a non-equilibrium linearisation point and the exact ZOH discretisation, in one call.
  The discretisation is the algorithm of :func:`adt.controller.discretise.zoh_affine` (same
  column scaling, same number of squarings for the whole stack, Taylor order 9 by Horner)
  on the structure of the augmented matrix: its last three rows are zero, so the
  exponential's are ``[0 I]`` and only the top six rows are computed.
- :func:`rk4_delay`: the RK4 prediction over the dead time (eq. 2 by
  :func:`adt.vehicle.kinematic_compiled.slip_rhs_into`), the compiled path of
  :func:`adt.controller.delay.predict_over_delay`.

The numpy implementations stay the reference; ``tests/controller/test_fast_path.py`` checks
that these agree with them to rounding.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from adt.numeric import FloatArray
from adt.vehicle import slip_linearise_into, slip_rhs_into

_THETA = 0.5
_ORDER = 9
# eq. (2)'s structure (see adt.controller.qp.AD_PATTERN): row i of A is nonzero only in
# columns _XLO[i].._XHI[i]; row i of expm(A t) only in _ELO[i].._EHI[i] (x1' and y1' do not
# depend on x1, y1; nothing depends on them)
_XLO = np.array([2, 2, 3, 4, 4, 5])
_XHI = np.array([5, 5, 5, 4, 4, 5])
_ELO = np.array([0, 1, 2, 3, 4, 5])
_EHI = np.array([5, 5, 5, 4, 4, 5])


@numba.njit(cache=True)
def linearise_discretise(  # pragma: no cover - compiled; tested against the numpy reference
    xbar: FloatArray, ubar: FloatArray, alpha: FloatArray, alpha_yaw: FloatArray,
    grad: FloatArray, has_grad: bool, yaw_same: bool, l1: float, l2: float,
    k_omega: float, T_omega: float, k_v: float, T_v: float, dt: float,
    sx: float, sy: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(Ad (n, 6, 6), Bd (n, 6, 2), cd (n, 6)) of eq. (2) linearised at (xbar (n, 6),
    ubar (n, 2)) with sideslip ``alpha`` (n,) (gradient ``grad`` (n, 3) when ``has_grad``)
    and ``alpha_yaw`` (n,) in the yaw row (used when not ``yaw_same``, as a parameter),
    discretised with ZOH over ``dt``; cd is in the frame shifted by (sx, sy)."""
    n = xbar.shape[0]
    A = np.zeros((n, 6, 6))
    G = np.zeros((n, 6, 3))  # [B c]
    f = np.empty(6)
    b41 = k_omega / T_omega
    b50 = k_v / T_v
    for k in range(n):
        if has_grad:
            gphi = grad[k, 0]
            gom = grad[k, 1]
            gv = grad[k, 2]
        else:
            gphi = 0.0
            gom = 0.0
            gv = 0.0
        Ak = A[k]
        slip_linearise_into(xbar[k], ubar[k], alpha[k], alpha_yaw[k], gphi, gom, gv,
                            yaw_same, l1, l2, k_omega, T_omega, k_v, T_v, f, Ak)
        G[k, 4, 1] = b41
        G[k, 5, 0] = b50
        # c = f - A xbar - B ubar
        for i in range(6):
            s = 0.0
            for j in range(6):
                s += Ak[i, j] * xbar[k, j]
            c = f[i] - s
            c -= G[k, i, 0] * ubar[k, 0] + G[k, i, 1] * ubar[k, 1]
            G[k, i, 2] = c
    # scale [B c] to unit columns, multiply by dt; one number of squarings for the stack
    scale = np.empty((n, 3))
    norm = 0.0
    for k in range(n):
        for j in range(3):
            m = 0.0
            for i in range(6):
                v = abs(G[k, i, j])
                if v > m:
                    m = v
            scale[k, j] = max(m, 1e-300)
        for i in range(6):
            r = 0.0
            for j in range(6):
                A[k, i, j] *= dt
                r += abs(A[k, i, j])
            for j in range(3):
                G[k, i, j] = G[k, i, j] / scale[k, j] * dt
                r += abs(G[k, i, j])
            if r > norm:
                norm = r
    squarings = 0
    if norm > _THETA:
        squarings = max(0, math.ceil(math.log2(norm / _THETA)))
    fac = 1.0 / 2.0**squarings
    Ad = np.empty((n, 6, 6))
    Bd = np.empty((n, 6, 2))
    cd = np.empty((n, 6))
    X = np.zeros((6, 9))
    E = np.zeros((6, 9))
    T = np.zeros((6, 9))
    for k in range(n):
        for i in range(6):
            for j in range(6):
                X[i, j] = A[k, i, j] * fac
            for j in range(3):
                X[i, 6 + j] = G[k, i, j] * fac
        # Horner: E = I + X (I + X/2 (I + X/3 (...))), top six rows of the 9 x 9
        for i in range(6):
            for j in range(9):
                E[i, j] = X[i, j] * (1.0 / _ORDER)
            E[i, i] += 1.0
        # the sums skip the terms that are zero by the model's structure (adding an exact
        # zero changes no sum): X[i, m] = 0 outside m in [_XLO[i], _XHI[i]], E[i, m] = 0
        # for m < _ELO[i] (and row 0's m = 1), so entries left of _ELO[i] stay zero
        for jj in range(_ORDER - 1, 0, -1):
            inv = 1.0 / jj
            for i in range(6):
                for j in range(_ELO[i], 9):
                    s = 0.0
                    for m in range(_XLO[i], _XHI[i] + 1):
                        s += X[i, m] * E[m, j]
                    if j >= 6:
                        s += X[i, j]
                    T[i, j] = s * inv
                T[i, i] += 1.0
            E[:, :] = T
        for _ in range(squarings):
            for i in range(6):
                for j in range(_ELO[i], 9):
                    s = 0.0
                    for m in range(_ELO[i], _EHI[i] + 1):
                        s += E[i, m] * E[m, j]
                    if j >= 6:
                        s += E[i, j]
                    T[i, j] = s
            E[:, :] = T
        for i in range(6):
            for j in range(6):
                Ad[k, i, j] = E[i, j]
            Bd[k, i, 0] = E[i, 6] * scale[k, 0]
            Bd[k, i, 1] = E[i, 7] * scale[k, 1]
            cd[k, i] = E[i, 8] * scale[k, 2]
        # the frame shifted by (sx, sy): cd - shift + Ad shift
        for i in range(6):
            v = cd[k, i]
            if i == 0:
                v -= sx
            elif i == 1:
                v -= sy
            cd[k, i] = v + (Ad[k, i, 0] * sx + Ad[k, i, 1] * sy)
    return Ad, Bd, cd


@numba.njit(cache=True)
def rk4_delay(  # pragma: no cover - compiled; tested against the numpy reference
    x: FloatArray, steps: FloatArray, alpha: FloatArray, alpha_yaw: FloatArray,
    l1: float, l2: float, k_omega: float, T_omega: float, k_v: float, T_v: float,
) -> FloatArray:
    """The state (6,) after the RK4 ``steps`` (n, 4) = (h [s], v_d [m/s], omega_d [rad/s],
    tau [s]) from x (6,), sideslip ``alpha`` / ``alpha_yaw`` (n,) [rad] held over each step."""
    s = x.copy()
    k1 = np.empty(6)
    k2 = np.empty(6)
    k3 = np.empty(6)
    k4 = np.empty(6)
    tmp = np.empty(6)
    for i in range(steps.shape[0]):
        h = steps[i, 0]
        vd = steps[i, 1]
        wd = steps[i, 2]
        a = alpha[i]
        ay = alpha_yaw[i]
        slip_rhs_into(s, vd, wd, a, ay, l1, l2, k_omega, T_omega, k_v, T_v, k1)
        for j in range(6):
            tmp[j] = s[j] + 0.5 * h * k1[j]
        slip_rhs_into(tmp, vd, wd, a, ay, l1, l2, k_omega, T_omega, k_v, T_v, k2)
        for j in range(6):
            tmp[j] = s[j] + 0.5 * h * k2[j]
        slip_rhs_into(tmp, vd, wd, a, ay, l1, l2, k_omega, T_omega, k_v, T_v, k3)
        for j in range(6):
            tmp[j] = s[j] + h * k3[j]
        slip_rhs_into(tmp, vd, wd, a, ay, l1, l2, k_omega, T_omega, k_v, T_v, k4)
        for j in range(6):
            s[j] = s[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    return s
