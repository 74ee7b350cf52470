"""Zero-order-hold discretisation of affine models, batched over the horizon.

For ``dx/dt = A x + B u + c`` with ``u`` held over ``dt``, the exact discrete model is
``x+ = Ad x + Bd u + cd`` with ``[[Ad, Bd, cd], [0, I, 0], [0, 0, 1]] = expm(M dt)``,
``M = [[A, B, c], [0, 0, 0]]``. The matrix exponential is computed for a whole stack at once
with a Taylor series and scaling and squaring (numpy only, no Python loop over stages).
"""

from __future__ import annotations

import math

import numpy as np

from adt.numeric import FloatArray

_THETA = 0.5  # scale until the inf-norm is below this; Taylor order 9 then errs < 3e-10
_ORDER = 9


def expm_batched(M: FloatArray) -> FloatArray:
    """Matrix exponential of a stack ``M`` (n, m, m); returns (n, m, m)."""
    M = np.asarray(M, dtype=float)
    norm = float(np.max(np.sum(np.abs(M), axis=-1))) if M.size else 0.0
    squarings = max(0, math.ceil(math.log2(norm / _THETA))) if norm > _THETA else 0
    X = M * (1.0 / 2.0**squarings)
    eye = np.eye(M.shape[-1])
    # Horner: E = I + X (I + X/2 (I + X/3 (...)))
    E = X * (1.0 / _ORDER)
    E += eye
    for j in range(_ORDER - 1, 0, -1):
        E = X @ E
        E *= 1.0 / j
        E += eye
    for _ in range(squarings):
        E = E @ E
    return E


def zoh_affine(
    A: FloatArray, B: FloatArray, c: FloatArray, dt: float | FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Exact ZOH discretisation of ``dx/dt = A x + B u + c``.

    A : (n, nx, nx), B : (n, nx, nu), c : (n, nx), dt : scalar or (n,) [s].
    Returns Ad (n, nx, nx), Bd (n, nx, nu), cd (n, nx).
    """
    A = np.asarray(A, dtype=float)
    n, nx, _ = A.shape
    nu = B.shape[-1]
    m = nx + nu + 1
    dts = np.reshape(np.asarray(dt, dtype=float), (-1, 1, 1))
    # [Bd cd] is linear in [B c]: scale those columns to unit size so that only A sets the
    # number of squarings (c grows with the unwrapped yaw of the linearisation point)
    G = np.concatenate([B, np.asarray(c, dtype=float)[:, :, None]], axis=2)
    scale = np.maximum(np.max(np.abs(G), axis=1, keepdims=True), 1e-300)
    M = np.zeros((n, m, m))
    M[:, :nx, :nx] = A
    M[:, :nx, nx:] = G / scale
    M *= dts
    E = expm_batched(M)
    Gd = E[:, :nx, nx:] * scale
    return E[:, :nx, :nx], Gd[:, :, :nu], Gd[:, :, nu]
