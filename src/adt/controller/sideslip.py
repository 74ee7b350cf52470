"""The sideslip runtime: GP mean, variance and gradient from kernel data, numpy only.

This module runs on the truck's computer: it imports neither torch nor ``adt.gp_training``
and defines the kernel-data format that ``gp_training`` writes.

Kernel data: ``kernel.npz`` (loaded with ``allow_pickle=False``) with

==================  =========  ====================================================
name                shape      meaning
==================  =========  ====================================================
support             (n, 3)     support / inducing points (phi [rad], omega [rad/s], vx [m/s])
weights             (n,)       alpha_w = (K + s^2 I)^-1 (y - m) (or the SGPR equivalent)
mean                ()         constant prior mean m [rad]
length_scales       (3,)       ARD length scales, in standardised input units
signal_variance     ()         sigma_F^2 [rad^2]
noise_variance      ()         s^2 [rad^2]
input_offset        (3,)       standardisation: z_std = (z - input_offset) / input_scale
input_scale         (3,)
var_neg             (p, n)     latent variance = sigma_F^2 - |var_neg k|^2 + |var_pos k|^2
var_pos             (q, n)     (exact GP: var_neg = L^-1, q = 0; SGPR: Lu^-1, LB^-1 Lu^-1)
box_min, box_max    (3,)       the training inputs' range
==================  =========  ====================================================

plus ``kernel.json`` with at least ``format`` and ``format_version``, and optionally
``sideslip_lag_s``: with a lag T > 0 [s] the model is alpha' = (g(phi, omega, vx) - alpha) / T
(the sideslip follows the static map g with a first-order lag, see :func:`follow_lag`);
without it (or 0) alpha = g, the paper's static map.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adt.errors import KernelDataError

FloatArray = NDArray[np.float64]

KERNEL_FORMAT = "adt.sideslip-kernel"
KERNEL_FORMAT_VERSION = 1
NPZ_NAME = "kernel.npz"
JSON_NAME = "kernel.json"
CACHED_ROWS = 256  # batches up to this size reuse preallocated work arrays
LAG_CLOSED_FORM_ROWS = 256  # follow_lag without a loop up to this many points

#: name -> number of dimensions ("n" rows must agree between support, weights, var_*).
ARRAYS: dict[str, int] = {
    "support": 2, "weights": 1, "mean": 0, "length_scales": 1, "signal_variance": 0,
    "noise_variance": 0, "input_offset": 1, "input_scale": 1, "var_neg": 2, "var_pos": 2,
    "box_min": 1, "box_max": 1,
}


class _Registry(Protocol):
    def resolve(self, ref: str) -> Any: ...
    def read(self, version: Any, name: str) -> bytes: ...


def _check(arrays: Mapping[str, np.ndarray], where: str) -> None:
    missing = sorted(set(ARRAYS) - set(arrays))
    if missing:
        raise KernelDataError(f"{where}: missing array(s) {', '.join(missing)}")
    for name, ndim in ARRAYS.items():
        a = arrays[name]
        if a.ndim != ndim or not np.all(np.isfinite(a)):
            raise KernelDataError(f"{where}: '{name}' must be a finite {ndim}-d array, "
                                  f"got shape {a.shape}")
    n = arrays["support"].shape[0]
    shapes_ok = (
        arrays["support"].shape[1] == 3 and arrays["weights"].shape == (n,)
        and arrays["var_neg"].shape[1] == n and arrays["var_pos"].shape[1] == n
        and all(arrays[k].shape == (3,) for k in
                ("length_scales", "input_offset", "input_scale", "box_min", "box_max"))
    )
    if not shapes_ok:
        raise KernelDataError(
            f"{where}: inconsistent shapes " +
            ", ".join(f"{k}={arrays[k].shape}" for k in ARRAYS)
        )
    if np.any(arrays["length_scales"] <= 0) or np.any(arrays["input_scale"] <= 0):
        raise KernelDataError(f"{where}: length scales and input scales must be > 0")


class SideslipRuntime:
    """alpha = g(phi, omega, vx) from kernel data: mean, variance, gradient, domain box.

    z is (3,) or (b, 3) of (phi [rad], omega [rad/s], vx [m/s]); alpha in rad. The methods
    work in preallocated arrays (no allocation of size n per call): one instance must not be
    shared between threads. Returned arrays are always new.
    """

    def __init__(self, arrays: Mapping[str, np.ndarray], metadata: Mapping[str, Any]) -> None:
        a = {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items() if k in ARRAYS}
        _check(a, "kernel data")
        fmt = metadata.get("format")
        ver = metadata.get("format_version")
        if fmt != KERNEL_FORMAT or not isinstance(ver, int) or ver > KERNEL_FORMAT_VERSION:
            raise KernelDataError(
                f"kernel.json: format {fmt!r} version {ver!r} is not "
                f"{KERNEL_FORMAT!r} <= {KERNEL_FORMAT_VERSION}"
            )
        self.metadata: dict[str, Any] = dict(metadata)
        lag = metadata.get("sideslip_lag_s", 0.0)
        if (isinstance(lag, bool) or not isinstance(lag, int | float)
                or not math.isfinite(lag) or lag < 0.0):
            raise KernelDataError(f"kernel.json: sideslip_lag_s must be a number >= 0, got {lag!r}")
        self.lag_s = float(lag)
        """the sideslip's lag behind g [s] (0: alpha = g, the paper's static map)"""
        self.support: FloatArray = a["support"]
        self.prior_mean = float(a["mean"])
        self.signal_variance = float(a["signal_variance"])
        self.noise_variance = float(a["noise_variance"])
        self.box: tuple[FloatArray, FloatArray] = (a["box_min"], a["box_max"])
        # z -> u = (z - offset) / (input_scale * length_scales);
        # k_i(z) = sf^2 exp(-|u - xu_i|^2 / 2) = exp(xa_i . [u, 1, -|u|^2 / 2]) with
        # xa_i = [xu_i, log sf^2 - |xu_i|^2 / 2, 1]: one matrix product and one exp per call,
        # never an overflow (the exponent is at most log sf^2). wx_i = w_i [xu_i, 1] gives
        # the gradient and the mean at once: sum_i k_i w_i (xu_i - u) and sum_i k_i w_i.
        self._offset = a["input_offset"]
        self._cscale = a["input_scale"] * a["length_scales"]
        self._inv_cscale = 1.0 / self._cscale
        xu = (self.support - self._offset) / self._cscale
        n = xu.shape[0]
        c = math.log(self.signal_variance) - 0.5 * (xu**2).sum(axis=1)
        self._xaT = np.ascontiguousarray(np.vstack([xu.T, c, np.ones(n)]))  # (5, n)
        self._w = np.ascontiguousarray(a["weights"])
        self._wx = np.ascontiguousarray(self._w[:, None] * np.column_stack([xu, np.ones(n)]))
        self._wxT = np.ascontiguousarray(self._wx.T)  # (4, n): row-major matvecs are fastest
        self._var_neg = np.ascontiguousarray(a["var_neg"])
        self._var_pos = np.ascontiguousarray(a["var_pos"])
        # preallocated work arrays: one point, and batches of up to _rows points
        self._buf = np.empty(n)
        self._u1 = np.ones(5)
        self._r = np.empty(4)
        self._rows = 0
        self._ubuf = np.empty((0, 5))
        self._ebuf = np.empty((0, n))
        self._rbuf = np.empty((0, 4))
        self._rb = self._rbuf

    # ---- loading ---------------------------------------------------------------------------
    @classmethod
    def from_bytes(cls, npz: bytes, meta: bytes) -> SideslipRuntime:
        """From the bytes of ``kernel.npz`` and ``kernel.json``."""
        try:
            with np.load(io.BytesIO(npz), allow_pickle=False) as f:
                arrays = {k: f[k] for k in f.files}
        except (ValueError, OSError, EOFError) as exc:
            raise KernelDataError(f"{NPZ_NAME}: not a readable npz file ({exc})") from exc
        try:
            metadata = json.loads(meta.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise KernelDataError(f"{JSON_NAME}: not valid JSON ({exc})") from exc
        if not isinstance(metadata, dict):
            raise KernelDataError(f"{JSON_NAME}: must hold a JSON object")
        return cls(arrays, metadata)

    @classmethod
    def from_files(cls, npz_path: str | Path, json_path: str | Path) -> SideslipRuntime:
        """From ``kernel.npz`` and ``kernel.json`` on disk."""
        try:
            npz, meta = Path(npz_path).read_bytes(), Path(json_path).read_bytes()
        except OSError as exc:
            raise KernelDataError(f"cannot read kernel data: {exc}") from exc
        return cls.from_bytes(npz, meta)

    @classmethod
    def from_registry(cls, registry: _Registry, ref: str) -> SideslipRuntime:
        """From a registry version (``v3``, ``3`` or an alias)."""
        version = registry.resolve(ref)
        return cls.from_bytes(registry.read(version, NPZ_NAME), registry.read(version, JSON_NAME))

    @property
    def n_support(self) -> int:
        """Number of support (or inducing) points."""
        return int(self._w.shape[0])

    # ---- evaluation ------------------------------------------------------------------------
    def _exp_part(self, z: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(k(z, support) (b, n), u (b, 3)) for a batch z (b, 3); k lies in a work array that
        the next batch call overwrites."""
        b = z.shape[0]
        if b > self._rows:  # grow the work arrays (kept up to CACHED_ROWS rows)
            ua = np.empty((b, 5))
            ua[:, 3] = 1.0
            ebuf, rbuf = np.empty((b, self._w.shape[0])), np.empty((b, 4))
            if b <= CACHED_ROWS:
                self._rows, self._ubuf, self._ebuf, self._rbuf = b, ua, ebuf, rbuf
        else:
            ua, ebuf, rbuf = self._ubuf[:b], self._ebuf[:b], self._rbuf[:b]
        self._rb = rbuf
        u = ua[:, :3]
        np.subtract(z, self._offset, out=u)
        np.multiply(u, self._inv_cscale, out=u)
        np.einsum("ij,ij->i", u, u, out=ua[:, 4])
        ua[:, 4] *= -0.5
        e = np.matmul(ua, self._xaT, out=ebuf)
        return np.exp(e, out=e), u

    def _one(self, z: FloatArray) -> FloatArray:
        """k(z, support) (n,) for one point z (3,), in the one-point work array; u is
        left in ``self._u1[:3]``."""
        if z.shape != (3,):
            raise ValueError(f"z must have shape (3,) or (b, 3), got {z.shape}")
        u1 = self._u1
        u = u1[:3]
        np.subtract(z, self._offset, out=u)
        np.multiply(u, self._inv_cscale, out=u)
        u1[4] = -0.5 * float(np.dot(u, u))
        e = np.dot(u1, self._xaT, out=self._buf)
        return np.exp(e, out=e)

    def kernel_vector(self, z: ArrayLike) -> FloatArray:
        """k(z, support): (n,) for z (3,), (b, n) for z (b, 3) (new arrays)."""
        zz = np.asarray(z, dtype=np.float64)
        if zz.ndim == 1:
            return self._one(zz).copy()
        return self._exp_part(_batch(zz))[0].copy()

    def mean(self, z: ArrayLike) -> FloatArray:
        """Posterior mean alpha [rad]: () for z (3,), (b,) for z (b, 3)."""
        zz = np.asarray(z, dtype=np.float64)
        if zz.ndim == 1:
            return np.asarray(self.prior_mean + float(np.dot(self._one(zz), self._w)))
        e, _ = self._exp_part(_batch(zz))
        return self.prior_mean + e @ self._w

    def variance(self, z: ArrayLike) -> FloatArray:
        """Latent posterior variance [rad^2] (no noise term): () for (3,), (b,) for (b, 3)."""
        zz = np.asarray(z, dtype=np.float64)
        kt = np.atleast_2d(self.kernel_vector(zz)).T
        v = self.signal_variance - ((self._var_neg @ kt) ** 2).sum(axis=0)
        if self._var_pos.shape[0]:
            v = v + ((self._var_pos @ kt) ** 2).sum(axis=0)
        v = np.maximum(v, 0.0)
        return np.asarray(v[0]) if zz.ndim == 1 else v

    def mean_and_gradient(self, z: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(alpha, d alpha / d z): ((), (3,)) for z (3,), ((b,), (b, 3)) for z (b, 3).

        The gradient is per (phi, omega, vx): [1, s, s/m].
        """
        zz = np.asarray(z, dtype=np.float64)
        if zz.ndim == 1:
            r = np.dot(self._wxT, self._one(zz), out=self._r)  # sum k w xu, sum k w
            g = self._u1[:3] * -r[3]
            g += r[:3]
            g *= self._inv_cscale
            return np.asarray(self.prior_mean + r[3]), g
        e, u = self._exp_part(_batch(zz))
        rb = np.matmul(e, self._wx, out=self._rb)
        gb = u * -rb[:, 3:4]
        gb += rb[:, :3]
        gb *= self._inv_cscale
        return self.prior_mean + rb[:, 3], gb

    def clamp(self, z: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
        """z clipped into the training box, and whether it was outside: ((3,), ()) or batched."""
        zz = np.asarray(z, dtype=np.float64)
        zc = np.clip(zz, self.box[0], self.box[1])
        return zc, np.asarray(np.any(zc != zz, axis=-1))


def follow_lag(target: ArrayLike, dt: ArrayLike, lag_s: float, start: float
               ) -> tuple[FloatArray, FloatArray]:
    """alpha (n,) [rad] of alpha' = (target - alpha) / lag_s, exact for a target held at its
    end value over each step (zero-order hold): alpha_i = alpha_{i-1} + gain_i (target_i -
    alpha_{i-1}), gain_i = 1 - exp(-dt_i / lag_s), from alpha = ``start`` [rad] before the
    first step. ``dt`` (n,) [s] >= 0 are the steps before each point; returns (alpha, gain)
    (gain: d alpha_i / d target_i). lag_s = 0: alpha = target.

    The hold takes each step's end value, which leads a ramping target by dt / 2: the
    effective lag is shorter than lag_s (0.25 s at 0.1 s steps, 0.175 s at the MPC's 0.3 s
    for lag_s = 0.3 s). The default lag was chosen with this discretisation; the exact
    first-order-hold version of 0.3 s closed the loop worse (haul-road, seed 0: 0.71 m
    against 0.59 m)."""
    g = np.asarray(target, dtype=np.float64).reshape(-1)
    steps = np.asarray(dt, dtype=np.float64).reshape(-1)
    if steps.shape != g.shape or not np.all(steps >= 0.0):
        raise ValueError("dt must be (n,) finite and >= 0 like target")
    if lag_s <= 0.0:
        return g.copy(), np.ones_like(g)
    gain = -np.expm1(-steps / lag_s)
    s = np.cumsum(steps) / lag_s
    if g.shape[0] <= LAG_CLOSED_FORM_ROWS and (s.size == 0 or s[-1] < 500.0):
        # alpha_i = e^-s_i (start + sum_{j <= i} gain_j g_j e^s_j), s_i = t_i / lag_s: no
        # Python loop for a horizon (e^500 is still far from overflowing)
        e = np.exp(s)
        return (float(start) + np.cumsum(gain * g * e)) / e, gain
    alpha = np.empty_like(g)
    a = float(start)
    for i, (gi, ki) in enumerate(zip(g.tolist(), gain.tolist(), strict=True)):
        a += ki * (gi - a)
        alpha[i] = a
    return alpha, gain


def _batch(z: FloatArray) -> FloatArray:
    if z.ndim != 2 or z.shape[1] != 3:
        raise ValueError(f"z must have shape (3,) or (b, 3), got {z.shape}")
    return z
