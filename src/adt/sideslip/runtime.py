"""The sideslip runtime: GP mean, variance and gradient from kernel data, numpy only.

This is what runs on the truck's computer. The kernel data's format is
:mod:`adt.sideslip.kernel_format`.

>>> import numpy as np
>>> from adt.sideslip import SideslipRuntime
>>> arrays = {"support": np.zeros((1, 3)), "weights": np.array([0.05]), "mean": np.array(0.0),
...           "length_scales": np.ones(3), "signal_variance": np.array(1.0),
...           "noise_variance": np.array(1e-3), "input_offset": np.zeros(3),
...           "input_scale": np.ones(3), "var_neg": np.eye(1), "var_pos": np.zeros((0, 1)),
...           "box_min": -np.ones(3), "box_max": np.ones(3)}
>>> rt = SideslipRuntime(arrays, {"format": "adt.sideslip-kernel", "format_version": 1})
>>> round(float(rt.mean([0.0, 0.0, 0.0])), 3)  # alpha [rad] at phi = omega = vx = 0
0.05
>>> rt.mean([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]).shape
(2,)
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adt.errors import KernelDataError
from adt.numeric import FloatArray
from adt.sideslip.fetch import fetch_kernel
from adt.sideslip.kernel_format import (
    ARRAYS,
    JSON_NAME,
    NPZ_NAME,
    Domain,
    StdCalibration,
    check_arrays,
    check_metadata,
    decode,
    read_calibration,
    read_variance_scale,
)

CACHED_ROWS = 256  # batches up to this size reuse preallocated work arrays


@dataclass(frozen=True)
class KernelTerms:
    """The posterior mean as a sum of exponentials in scaled inputs (what a compiled
    evaluator needs): alpha(z) = ``prior_mean`` + sum_i ``weights``_i exp(``log_coefficient``_i
    + u . s_i - |u|^2 / 2), u = (z - ``offset``) * ``inv_scale`` (z = (phi [rad], omega
    [rad/s], vx [m/s])), s_i = ``support_scaled`` (n, 3); d alpha / dz = inv_scale * sum_i
    k_i w_i (s_i - u). ``box`` (lo (3,), hi (3,)) is the training box the runtime clamps to.
    Read-only copies."""

    offset: FloatArray
    inv_scale: FloatArray
    support_scaled: FloatArray
    log_coefficient: FloatArray
    weights: FloatArray
    prior_mean: float
    box: tuple[FloatArray, FloatArray]


class _Registry(Protocol):
    def resolve(self, ref: str) -> Any: ...
    def read(self, version: Any, name: str) -> bytes: ...


class SideslipRuntime:
    """alpha = g(phi, omega, vx) from kernel data: mean, variance, gradient, calibrated std,
    training domain.

    Parameters
    ----------
    arrays, metadata
        The kernel data as :mod:`adt.sideslip.kernel_format` decodes it; usually built by
        :meth:`from_registry`, :meth:`from_files` or :meth:`from_bytes` instead.

    Notes
    -----
    Every method takes ``z``, (3,) or (b, 3) of (phi [rad], omega [rad/s], vx [m/s]), and
    returns alpha-like values in rad (variances in rad^2). The methods work in preallocated
    arrays (no allocation of size n per call): one instance must not be shared between
    threads. Returned arrays are always new.

    Examples
    --------
    A registered model, as the truck loads it (``cache`` keeps a verified copy for offline
    starts)::

        rt = SideslipRuntime.from_registry("https://registry.site:8080", "production",
                                           cache="/var/cache/adt")
        alpha = rt.mean([0.3, 0.1, 8.0])        # rad at phi, omega, vx
        alpha, grad = rt.mean_and_gradient(z)   # d alpha / d (phi, omega, vx)

    See the module's example for one built from arrays.
    """

    def __init__(self, arrays: Mapping[str, np.ndarray], metadata: Mapping[str, Any]) -> None:
        a = {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items() if k in ARRAYS}
        check_arrays(a)
        self.lag_s = check_metadata(metadata)
        """the sideslip's lag behind g [s] (0: alpha = g, the paper's static map)"""
        self.metadata: dict[str, Any] = dict(metadata)
        """``kernel.json`` as loaded"""
        self.version: str | None = None
        """the registry version it was loaded from (``v3``), if any"""
        self.source: str | None = None
        """the registry (folder or URL) it was loaded from, if any"""
        self.offline = False
        """True if the registry was unreachable and a verified cached version is used"""
        self.offline_reason: str | None = None
        """why it runs offline (the warning's text), or None"""
        self.support: FloatArray = a["support"]
        self.prior_mean = float(a["mean"])
        self.signal_variance = float(a["signal_variance"])
        self.noise_variance = float(a["noise_variance"])
        self.box: tuple[FloatArray, FloatArray] = (a["box_min"], a["box_max"])
        self.length_scales: FloatArray = a["length_scales"]
        """ARD length scales in standardised input units"""
        self.input_scale: FloatArray = a["input_scale"]
        """the standardisation's scales (phi [rad], omega [rad/s], vx [m/s])"""
        self.variance_scale = read_variance_scale(self.metadata)
        """calibration factor of the predictive variance (``kernel.json``'s
        ``variance_scale``, 1 when absent): see :meth:`predictive_std`"""
        cal, dom = read_calibration(self.metadata)
        self.std_calibration: StdCalibration | None = cal
        """the calibrated std's map (``kernel.json``'s ``std_calibration``), or None"""
        self.domain: Domain | None = dom
        """the training domain beyond the box (``kernel.json``'s ``domain``), or None"""
        self._sup_std = (self.support - a["input_offset"]) / a["input_scale"]
        self._sup_sq = (self._sup_std**2).sum(axis=1)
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
        arrays, metadata = decode(npz, meta)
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
    def from_registry(
        cls,
        registry: _Registry | str | Path,
        ref: str,
        *,
        cache: str | Path | None = None,
        token: str | None = None,
        timeout_s: float = 10.0,
        truck: str | None = None,
    ) -> SideslipRuntime:
        """From a registry version.

        Parameters
        ----------
        registry
            A registry object, a registry folder, or the ``http(s)://`` URL of an
            ``adt serve``.
        ref
            ``v3``, ``3`` or an alias (``production``).
        cache
            A folder where the artifacts are kept by sha256, verified before every use;
            when the server cannot be reached, the newest verified cached version of ``ref``
            is used, with an :class:`~adt.sideslip.fetch.OfflineModelWarning`, and
            :attr:`offline` is True.
        token
            The bearer token for a served registry (default ``$ADT_REGISTRY_TOKEN``).
        timeout_s
            The bound on each request [s].
        truck
            This truck's id (``T07``): a served training service answers a truck of a
            site's canary (``site-NAME-canary``) the canary's version when ``ref`` is
            ``site-NAME``, and the incumbent to every other truck. Sent to a served
            registry only (a folder or registry object has no rollouts).

        Returns
        -------
        SideslipRuntime
            With :attr:`version` and :attr:`source` set.

        Raises
        ------
        adt.errors.RegistryError
            Without a usable version (none served, none cached, or one that fails its
            sha256).
        """
        if not isinstance(registry, str | Path):
            version = registry.resolve(ref)
            rt = cls.from_bytes(registry.read(version, NPZ_NAME),
                                registry.read(version, JSON_NAME))
            rt.version = str(version.name)
            rt.source = str(getattr(registry, "location", registry))
            return rt
        fetched = fetch_kernel(registry, ref, (NPZ_NAME, JSON_NAME), cache=cache, token=token,
                               timeout_s=timeout_s, truck=truck)
        rt = cls.from_bytes(fetched.data[NPZ_NAME], fetched.data[JSON_NAME])
        rt.version, rt.source = fetched.version, fetched.source
        rt.offline, rt.offline_reason = fetched.offline, fetched.offline_reason
        return rt

    @property
    def n_support(self) -> int:
        """Number of support (or inducing) points."""
        return int(self._w.shape[0])

    def kernel_terms(self) -> KernelTerms:
        """The mean's terms in scaled inputs, for a compiled evaluator (:class:`KernelTerms`:
        the same sum :meth:`mean_and_gradient` computes)."""
        def ro(a: FloatArray) -> FloatArray:
            out = np.array(a, dtype=np.float64)
            out.flags.writeable = False
            return out

        return KernelTerms(
            offset=ro(self._offset), inv_scale=ro(self._inv_cscale),
            support_scaled=ro(self._xaT[:3].T), log_coefficient=ro(self._xaT[3]),
            weights=ro(self._w), prior_mean=self.prior_mean,
            box=(ro(self.box[0]), ro(self.box[1])))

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

    def raw_std(self, z: ArrayLike) -> FloatArray:
        """Uncalibrated std [rad]: sqrt(variance + s^2), () for z (3,), (b,) for z (b, 3)."""
        return np.asarray(np.sqrt(self.variance(z) + self.noise_variance))

    def predictive_std(self, z: ArrayLike) -> FloatArray:
        """Calibrated std [rad] of a prediction of g, () for z (3,), (b,) for z (b, 3).

        With a ``std_calibration``: std0 + per_abs_mean |g(z)| + per_latent_std sqrt(v(z)),
        times (distance / radius)^2 beyond the ``domain``'s radius ("unsure" outside it);
        without: sqrt(variance + s^2) (the raw std). Either times sqrt(variance_scale)."""
        cal = self.std_calibration
        if cal is None:
            return np.asarray(np.sqrt(self.variance_scale) * self.raw_std(z))
        std = (cal.std0 + cal.per_abs_mean * np.abs(self.mean(z))
               + cal.per_latent_std * np.sqrt(self.variance(z)))
        if self.domain is not None:
            std = std * np.maximum(1.0, self.support_distance(z) / self.domain.radius) ** 2
        return np.asarray(np.sqrt(self.variance_scale) * std)

    def support_distance(self, z: ArrayLike) -> FloatArray:
        """Distance of z to the nearest support point in standardised inputs
        ((z - input_offset) / input_scale, dimensionless): () for (3,), (b,) for (b, 3)."""
        zz = np.asarray(z, dtype=np.float64)
        u = (np.atleast_2d(zz) - self._offset) / self.input_scale
        if u.ndim != 2 or u.shape[1] != 3:
            raise ValueError(f"z must have shape (3,) or (b, 3), got {zz.shape}")
        d2 = (u**2).sum(axis=1)[:, None] - 2.0 * (u @ self._sup_std.T) + self._sup_sq
        d = np.sqrt(np.maximum(d2.min(axis=1), 0.0))
        return np.asarray(d[0]) if zz.ndim == 1 else d

    def outside(self, z: ArrayLike) -> NDArray[np.bool_]:
        """Whether z lies outside the training domain: outside the box, or (with a stored
        ``domain``) farther than its radius from every support point: () or (b,)."""
        out = self.clamp(z)[1]
        if self.domain is None:
            return out
        return np.asarray(out | (self.support_distance(z) > self.domain.radius))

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


def _batch(z: FloatArray) -> FloatArray:
    if z.ndim != 2 or z.shape[1] != 3:
        raise ValueError(f"z must have shape (3,) or (b, 3), got {z.shape}")
    return z
