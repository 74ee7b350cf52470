"""The kernel-data format: ``kernel.npz`` (plain float arrays) plus ``kernel.json``.

One module for the writer (``gp_training``'s export) and the reader (the runtime). Arrays:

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
var_pos             (q, n)     (exact GP: var_neg = L^-1, q = 0; SGPR: Lu^-1, LB^-1 Lu^-1;
                               low rank: var_neg = F (p << n), q = 0, float32 or float64)
box_min, box_max    (3,)       the training inputs' range
==================  =========  ====================================================

``kernel.json`` holds at least ``format`` and ``format_version``, and optionally
``sideslip_lag_s`` [s] (see :mod:`adt.sideslip.lag`), ``variance_scale`` (> 0, default 1),
``std_calibration`` (:class:`StdCalibration`'s fields: the calibrated predictive std) and
``domain`` (:class:`Domain`'s fields: the training domain beyond the box) and
``variance_factor`` (format 2: how ``var_neg`` was made compact, see
:func:`read_variance_factor`). Files without ``std_calibration`` and ``domain`` keep the raw
std and the box as their domain. Format 2 (written since the compact variance factor) may
store ``var_neg`` and ``var_pos`` in float32, every other array is float64; format 1 files
load as before. The reader checks every declared shape
and dtype before it decompresses anything, so a crafted file cannot make it allocate more
than :data:`MAX_ELEMENTS` numbers; it never unpickles.
"""

from __future__ import annotations

import io
import json
import math
import tokenize
import zipfile
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from adt.errors import KernelDataError

KERNEL_FORMAT = "adt.sideslip-kernel"
KERNEL_FORMAT_VERSION = 2
NPZ_NAME = "kernel.npz"
JSON_NAME = "kernel.json"
MAX_ELEMENTS = 50_000_000
"""The most numbers all arrays together may declare (400 MB of float64; an exact GP on
5000 points needs 25 M)."""

#: the arrays that may be stored in float32 (format 2): the variance factors, never the mean's
FACTORS = ("var_neg", "var_pos")
VARIANCE_FACTOR_KIND = "low-rank"

#: name -> number of dimensions ("n" rows must agree between support, weights, var_*).
ARRAYS: dict[str, int] = {
    "support": 2, "weights": 1, "mean": 0, "length_scales": 1, "signal_variance": 0,
    "noise_variance": 0, "input_offset": 1, "input_scale": 1, "var_neg": 2, "var_pos": 2,
    "box_min": 1, "box_max": 1,
}


def check_arrays(arrays: Mapping[str, np.ndarray], where: str = "kernel data") -> None:
    """Raise :class:`KernelDataError` unless ``arrays`` are complete, finite, of consistent
    shapes and non-degenerate hyperparameters (sigma_F^2 > 0, s^2 >= 0, scales > 0)."""
    missing = sorted(set(ARRAYS) - set(arrays))
    if missing:
        raise KernelDataError(f"{where}: missing array(s) {', '.join(missing)}")
    for name, ndim in ARRAYS.items():
        a = arrays[name]
        if a.ndim != ndim or not np.all(np.isfinite(a)):
            raise KernelDataError(f"{where}: '{name}' must be a finite {ndim}-d array, "
                                  f"got shape {a.shape}")
    _check_shapes({k: arrays[k].shape for k in ARRAYS}, where)
    if np.any(arrays["length_scales"] <= 0) or np.any(arrays["input_scale"] <= 0):
        raise KernelDataError(f"{where}: length scales and input scales must be > 0")
    if not float(arrays["signal_variance"]) > 0.0 or not float(arrays["noise_variance"]) >= 0.0:
        raise KernelDataError(f"{where}: signal variance must be > 0 and noise variance >= 0, "
                              f"got {float(arrays['signal_variance'])!r} and "
                              f"{float(arrays['noise_variance'])!r}")


def _check_shapes(shapes: Mapping[str, tuple[int, ...]], where: str) -> None:
    for name, ndim in ARRAYS.items():
        if len(shapes[name]) != ndim:
            raise KernelDataError(f"{where}: '{name}' must be a {ndim}-d array, "
                                  f"got shape {shapes[name]}")
    n = shapes["support"][0]
    ok = (
        n > 0 and shapes["support"][1] == 3 and shapes["weights"] == (n,)
        and shapes["var_neg"][1] == n and shapes["var_pos"][1] == n
        and all(shapes[k] == (3,) for k in
                ("length_scales", "input_offset", "input_scale", "box_min", "box_max"))
    )
    if not ok:
        raise KernelDataError(f"{where}: inconsistent shapes "
                              + ", ".join(f"{k}={shapes[k]}" for k in ARRAYS))


def check_metadata(metadata: Mapping[str, Any]) -> float:
    """Check ``kernel.json``'s header; returns its sideslip lag [s] (0 when absent)."""
    fmt = metadata.get("format")
    ver = metadata.get("format_version")
    if (fmt != KERNEL_FORMAT or isinstance(ver, bool) or not isinstance(ver, int)
            or ver > KERNEL_FORMAT_VERSION):
        raise KernelDataError(f"{JSON_NAME}: format {fmt!r} version {ver!r} is not "
                              f"{KERNEL_FORMAT!r} <= {KERNEL_FORMAT_VERSION}")
    lag = metadata.get("sideslip_lag_s", 0.0)
    if (isinstance(lag, bool) or not isinstance(lag, int | float)
            or not 0.0 <= lag < 1e6):  # also refuses NaN and integers too big for a float
        raise KernelDataError(f"{JSON_NAME}: sideslip_lag_s must be a number >= 0, got {lag!r}")
    return float(lag)


STD_CALIBRATION_KIND = "abs-mean-latent"
DOMAIN_KIND = "support-distance"


@dataclass(frozen=True)
class StdCalibration:
    """Calibrated std of g [rad]: ``std0 + per_abs_mean |g(z)| + per_latent_std sqrt(v(z))``
    (std0 [rad], the two factors dimensionless, v the latent variance [rad^2]), fitted so
    that 95 % of held-out errors lie inside +- 1.96 std (``kernel.json``'s
    ``std_calibration``)."""

    std0: float
    per_abs_mean: float
    per_latent_std: float

    def as_json(self) -> dict[str, Any]:
        """The ``std_calibration`` object of ``kernel.json``."""
        return {"kind": STD_CALIBRATION_KIND, "std0": self.std0,
                "per_abs_mean": self.per_abs_mean, "per_latent_std": self.per_latent_std}


@dataclass(frozen=True)
class Domain:
    """The training domain: standardised inputs within ``radius`` of a support point
    ((z - input_offset) / input_scale, dimensionless), and inside the box (``kernel.json``'s
    ``domain``). Beyond the radius the calibrated std grows by (distance / radius)^2."""

    radius: float

    def as_json(self) -> dict[str, Any]:
        """The ``domain`` object of ``kernel.json``."""
        return {"kind": DOMAIN_KIND, "radius": self.radius, "units": "standardised"}


def _number(obj: Mapping[str, Any], key: str, where: str, *, positive: bool) -> float:
    v = obj.get(key)
    # compared before any conversion: a 400-digit JSON integer would overflow a float
    if (isinstance(v, bool) or not isinstance(v, int | float)
            or not ((0 < v <= 1e6) if positive else (0 <= v <= 1e6))):
        raise KernelDataError(f"{JSON_NAME}: {where}.{key} must be a finite number "
                              f"{'>' if positive else '>='} 0, got {v!r}")
    return float(v)


def read_variance_scale(metadata: Mapping[str, Any]) -> float:
    """``kernel.json``'s ``variance_scale`` (1 when absent), checked: a number in (0, 1e6]."""
    vs = metadata.get("variance_scale", 1.0)
    if (isinstance(vs, bool) or not isinstance(vs, int | float)
            or not 0.0 < vs <= 1e6):  # also refuses NaN and integers too big for a float
        raise KernelDataError(f"{JSON_NAME}: variance_scale must be a number in (0, 1e6], "
                              f"got {vs!r}")
    return float(vs)


def read_calibration(metadata: Mapping[str, Any]) -> tuple[StdCalibration | None,
                                                             Domain | None]:
    """``kernel.json``'s ``std_calibration`` and ``domain`` (None where absent), checked."""
    cal = dom = None
    c = metadata.get("std_calibration")
    if c is not None:
        if not isinstance(c, dict) or c.get("kind") != STD_CALIBRATION_KIND:
            raise KernelDataError(f"{JSON_NAME}: std_calibration must be an object of kind "
                                  f"{STD_CALIBRATION_KIND!r}")
        cal = StdCalibration(_number(c, "std0", "std_calibration", positive=True),
                             _number(c, "per_abs_mean", "std_calibration", positive=False),
                             _number(c, "per_latent_std", "std_calibration", positive=False))
    d = metadata.get("domain")
    if d is not None:
        if not isinstance(d, dict) or d.get("kind") != DOMAIN_KIND:
            raise KernelDataError(f"{JSON_NAME}: domain must be an object of kind "
                                  f"{DOMAIN_KIND!r}")
        dom = Domain(_number(d, "radius", "domain", positive=True))
    return cal, dom


def read_variance_factor(metadata: Mapping[str, Any],
                         shapes: Mapping[str, tuple[int, ...]]) -> dict[str, Any] | None:
    """``kernel.json``'s ``variance_factor`` (None where absent: the factor is dense), checked
    against the arrays' ``shapes``: ``{"kind": "low-rank", "rank": p, "of": n, "dtype":
    "float32" | "float64", "tolerance", "max_change", "checked_at"}``, with ``var_neg`` (p, n)
    and ``var_pos`` empty. The tolerance and the largest change are relative to the latent
    variance at the points it was checked at (dimensionless)."""
    vf = metadata.get("variance_factor")
    if vf is None:
        return None
    n = shapes["support"][0]
    if (not isinstance(vf, dict) or vf.get("kind") != VARIANCE_FACTOR_KIND
            or vf.get("dtype") not in ("float32", "float64")):
        raise KernelDataError(f"{JSON_NAME}: variance_factor must be an object of kind "
                              f"{VARIANCE_FACTOR_KIND!r} with a dtype float32 or float64")
    rank, of = vf.get("rank"), vf.get("of")
    if (isinstance(rank, bool) or not isinstance(rank, int) or rank != shapes["var_neg"][0]
            or of != n or shapes["var_pos"][0] != 0):
        raise KernelDataError(f"{JSON_NAME}: variance_factor's rank {rank!r} of {of!r} does "
                              f"not match var_neg {shapes['var_neg']} and var_pos "
                              f"{shapes['var_pos']} on {n} support points")
    for key in ("tolerance", "max_change"):
        _number(vf, key, "variance_factor", positive=False)
    return dict(vf)


def with_header(metadata: Mapping[str, Any]) -> dict[str, Any]:
    """``metadata`` with the format header first (what the writer stores)."""
    return {"format": KERNEL_FORMAT, "format_version": KERNEL_FORMAT_VERSION,
            **{k: v for k, v in metadata.items() if k not in ("format", "format_version")}}


def encode(arrays: Mapping[str, np.ndarray], metadata: Mapping[str, Any]) -> dict[str, bytes]:
    """``{'kernel.npz': ..., 'kernel.json': ...}`` for checked arrays and JSON metadata."""
    floats = {k: np.asarray(v, dtype=_dtype(k, v)) for k, v in arrays.items() if k in ARRAYS}
    check_arrays(floats)
    full = with_header(metadata)
    check_metadata(full)
    read_variance_scale(full)
    read_calibration(full)
    read_variance_factor(full, {k: v.shape for k, v in floats.items()})
    buf = io.BytesIO()
    np.savez_compressed(buf, **floats)  # type: ignore[arg-type]
    meta = json.dumps(full, indent=2, allow_nan=False) + "\n"
    return {NPZ_NAME: buf.getvalue(), JSON_NAME: meta.encode("utf-8")}


def _dtype(name: str, value: Any) -> type[np.floating[Any]]:
    """float32 for a variance factor given in float32, else float64."""
    return (np.float32 if name in FACTORS and getattr(value, "dtype", None) == np.float32
            else np.float64)


def decode(npz: bytes, meta: bytes) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """(arrays, metadata) from the bytes of ``kernel.npz`` and ``kernel.json``, checked."""
    try:
        metadata = json.loads(meta.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise KernelDataError(f"{JSON_NAME}: not valid JSON ({exc})") from exc
    if not isinstance(metadata, dict):
        raise KernelDataError(f"{JSON_NAME}: must hold a JSON object")
    check_metadata(metadata)
    read_variance_scale(metadata)
    read_calibration(metadata)
    arrays = _read_npz(npz)
    check_arrays(arrays)
    read_variance_factor(metadata, {k: v.shape for k, v in arrays.items()})
    return arrays, metadata


def _read_npz(npz: bytes) -> dict[str, np.ndarray]:
    try:
        with zipfile.ZipFile(io.BytesIO(npz)) as zf:
            members = {info.filename.removesuffix(".npy"): info for info in zf.infolist()
                       if info.filename.removesuffix(".npy") in ARRAYS}
            missing = sorted(set(ARRAYS) - set(members))
            if missing:
                raise KernelDataError(f"{NPZ_NAME}: missing array(s) {', '.join(missing)}")
            shapes = {}
            for name, info in members.items():
                with zf.open(info) as f:
                    shapes[name] = _npy_shape(f, name)
            _check_shapes(shapes, NPZ_NAME)
            total = sum(math.prod(s) for s in shapes.values())
            if total > MAX_ELEMENTS:
                raise KernelDataError(f"{NPZ_NAME}: declares {total} numbers, more than the "
                                      f"{MAX_ELEMENTS} a sideslip model may hold")
            arrays = {}
            for name, info in members.items():
                with zf.open(info) as f:
                    arrays[name] = np.lib.format.read_array(f, allow_pickle=False)
    except KernelDataError:
        raise
    except (zipfile.BadZipFile, zlib.error, tokenize.TokenError, ValueError, SyntaxError,
            OSError, EOFError, KeyError, NotImplementedError, RuntimeError) as exc:
        # tokenize, SyntaxError: a broken .npy header; NotImplementedError: a zip version or
        # compression zipfile does not read; RuntimeError: an encrypted member
        raise KernelDataError(f"{NPZ_NAME}: not a readable npz file ({exc})") from exc
    return {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()}


def _npy_shape(f: Any, name: str) -> tuple[int, ...]:
    """The shape an .npy member declares; refuses anything but a plain real-number dtype."""
    version = np.lib.format.read_magic(f)
    if version == (1, 0):
        shape, _, dtype = np.lib.format.read_array_header_1_0(f)
    elif version == (2, 0):
        shape, _, dtype = np.lib.format.read_array_header_2_0(f)
    else:
        raise KernelDataError(f"{NPZ_NAME}: '{name}' has .npy version {version}")
    if dtype.kind not in "fiu" or dtype.hasobject:
        raise KernelDataError(f"{NPZ_NAME}: '{name}' must hold real numbers, got dtype {dtype}")
    return tuple(int(d) for d in shape)
