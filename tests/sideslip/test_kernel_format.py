"""The kernel-data reader refuses crafted files before allocating, and round-trips real ones."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest

from adt.errors import KernelDataError
from adt.sideslip.kernel_format import MAX_ELEMENTS, decode, encode


def _arrays(n: int = 4) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {"support": rng.normal(size=(n, 3)), "weights": rng.normal(size=n),
            "mean": np.array(0.0), "length_scales": np.ones(3),
            "signal_variance": np.array(1.0), "noise_variance": np.array(1e-3),
            "input_offset": np.zeros(3), "input_scale": np.ones(3), "var_neg": np.eye(n),
            "var_pos": np.zeros((0, n)), "box_min": -np.ones(3), "box_max": np.ones(3)}


def _with_member(npz: bytes, name: str, header_shape: tuple[int, ...], payload: bytes) -> bytes:
    """``npz`` with member ``name`` replaced by an .npy that declares ``header_shape``."""
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(npz)) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            if info.filename != name + ".npy":
                dst.writestr(info, src.read(info))
        head = io.BytesIO()
        np.lib.format.write_array_header_1_0(
            head, {"descr": "<f8", "fortran_order": False, "shape": header_shape})
        dst.writestr(name + ".npy", head.getvalue() + payload)
    return out.getvalue()


def test_roundtrip_keeps_arrays_and_metadata() -> None:
    files = encode(_arrays(), {"sideslip_lag_s": 0.3, "note": "x"})
    arrays, meta = decode(files["kernel.npz"], files["kernel.json"])
    np.testing.assert_array_equal(arrays["var_neg"], np.eye(4))
    assert meta["format"] == "adt.sideslip-kernel" and meta["sideslip_lag_s"] == 0.3


def test_huge_declared_array_is_refused_before_allocation() -> None:
    files = encode(_arrays(), {})
    n = 100_000  # var_neg (n, n) = 1e10 numbers: 80 GB if it were allocated
    npz = files["kernel.npz"]
    for name, shape in (("support", (n, 3)), ("weights", (n,)), ("var_neg", (n, n)),
                        ("var_pos", (0, n))):
        npz = _with_member(npz, name, shape, b"")
    assert n * n > MAX_ELEMENTS
    with pytest.raises(KernelDataError, match="declares"):
        decode(npz, files["kernel.json"])


def test_declared_shape_with_missing_payload_is_a_kernel_error() -> None:
    files = encode(_arrays(), {})
    npz = _with_member(files["kernel.npz"], "weights", (4,), b"\x00" * 8)
    with pytest.raises(KernelDataError, match="npz"):
        decode(npz, files["kernel.json"])


@pytest.mark.parametrize(("name", "value"), [("signal_variance", 0.0),
                                             ("noise_variance", -1e-3),
                                             ("length_scales", np.array([1.0, 0.0, 1.0]))])
def test_degenerate_hyperparameters_are_refused(name: str, value: object) -> None:
    arrays = _arrays()
    arrays[name] = np.asarray(value)
    with pytest.raises(KernelDataError, match="must be"):
        encode(arrays, {})


def test_object_dtype_is_refused_without_unpickling() -> None:
    files = encode(_arrays(), {})
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(files["kernel.npz"])) as src, \
            zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            if info.filename == "mean.npy":
                head = io.BytesIO()
                np.lib.format.write_array_header_1_0(
                    head, {"descr": "|O", "fortran_order": False, "shape": ()})
                dst.writestr(info.filename, head.getvalue() + b"\x80\x04N.")
            else:
                dst.writestr(info, src.read(info))
    with pytest.raises(KernelDataError, match="real numbers"):
        decode(out.getvalue(), files["kernel.json"])


@pytest.mark.parametrize("meta", [b'{"format": "adt.sideslip-kernel", "format_version": true}',
                                  b'{"format": "other", "format_version": 1}',
                                  b"[" * 100_000, b"\xff"])
def test_bad_metadata_is_a_kernel_error(meta: bytes) -> None:
    with pytest.raises(KernelDataError):
        decode(encode(_arrays(), {})["kernel.npz"], meta)
