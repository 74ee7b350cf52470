"""Kernel data (``kernel.npz`` + ``kernel.json``) and dataset metadata, mutated: the loaders
give a result or an AdtError (KernelDataError, DatasetError)."""

from __future__ import annotations

import io
import json
import zipfile
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adt.errors import AdtError
from adt.pipeline.dataset import load_dataset
from adt.sideslip import SideslipRuntime
from adt.sideslip.kernel_format import decode, encode

FUZZ = settings.get_profile("adt-fuzz")

#: Findings in files this suite's owner does not maintain, tolerated here so that the fuzzers
#: go on looking for others: (file under src/adt, exception type). Each has a strict xfail
#: test below; when it passes, the finding is fixed: remove it from here.
KNOWN_FINDINGS: set[tuple[str, str]] = set()


def _known(exc: BaseException) -> bool:
    """Whether ``exc`` is a known finding: raised (last adt frame) in a listed file."""
    tb = exc.__traceback__
    last = None
    while tb is not None:
        name = tb.tb_frame.f_code.co_filename.replace("\\", "/")
        if "/src/adt/" in name:
            last = name.split("/src/adt/", 1)[1]
        tb = tb.tb_next
    return (last, type(exc).__name__) in KNOWN_FINDINGS

_JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats()
    | st.text(max_size=10),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                max_size=4),
    max_leaves=10,
)
_LITERALS = st.sampled_from(["1" + "0" * 400, "1e400", "-1e999", "NaN", "Infinity", "9" * 5000,
                             "[" * 100_000 + "]" * 100_000, '{"a":' * 5000 + "1" + "}" * 5000,
                             "", "null", "[]", '"x"', "\ud800"])


@st.composite
def _json_doc(draw: Any, base: dict[str, Any]) -> bytes:
    """``base`` with keys dropped or values replaced, a literal json.dumps cannot write
    spliced in, or something else altogether (bytes, other JSON)."""
    kind = draw(st.sampled_from(["edit", "literal", "other", "bytes"]))
    if kind == "bytes":
        return draw(st.binary(max_size=200))
    if kind == "other":
        return json.dumps(draw(_JSON)).encode()
    doc = json.loads(json.dumps(base))
    for _ in range(draw(st.integers(1, 3))):
        target = doc
        path = draw(st.lists(st.integers(0, 50), max_size=3))
        for step in path:  # walk into nested objects and lists
            keys = list(target) if isinstance(target, dict) else list(range(len(target))) \
                if isinstance(target, list) else []
            if not keys or not isinstance(target[keys[step % len(keys)]], dict | list):
                break
            target = target[keys[step % len(keys)]]
        if isinstance(target, dict) and target:
            key = sorted(target)[draw(st.integers(0, len(target) - 1))]
            if draw(st.booleans()):
                del target[key]
            else:
                target[key] = draw(_JSON) if kind == "edit" else "@@LIT@@"
        elif isinstance(target, list) and target:
            target[draw(st.integers(0, len(target) - 1))] = draw(_JSON)
    text = json.dumps(doc)
    if kind == "literal":
        text = text.replace('"@@LIT@@"', draw(_LITERALS))
    return text.encode("utf-8", "surrogatepass")


def _arrays(n: int = 4) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {"support": rng.normal(size=(n, 3)), "weights": rng.normal(size=n),
            "mean": np.array(0.0), "length_scales": np.ones(3),
            "signal_variance": np.array(1.0), "noise_variance": np.array(1e-3),
            "input_offset": np.zeros(3), "input_scale": np.ones(3), "var_neg": np.eye(n),
            "var_pos": np.zeros((0, n)), "box_min": -np.ones(3), "box_max": np.ones(3)}


_KERNEL = encode(_arrays(), {"sideslip_lag_s": 0.3})
_NPZ, _META = _KERNEL["kernel.npz"], _KERNEL["kernel.json"]


@st.composite
def _npz(draw: Any, mutate: Any) -> bytes:
    """The real npz with members replaced (other shapes, dtypes, values, headers), dropped,
    or its bytes mutated."""
    if draw(st.booleans()):
        return draw(mutate.bytes(_NPZ))
    arrays = dict(_arrays())
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(_NPZ)) as src, zipfile.ZipFile(out, "w") as dst:
        names = [i.filename for i in src.infolist()]
        victim = draw(st.sampled_from(names))
        for info in src.infolist():
            if info.filename != victim:
                dst.writestr(info, src.read(info))
                continue
            op = draw(st.sampled_from(["drop", "array", "header", "bytes"]))
            if op == "array":
                shape = tuple(draw(st.lists(st.integers(0, 6), max_size=3)))
                dtype = draw(st.sampled_from(["<f8", "<f4", "<i8", "<u1", "<c16", "|b1",
                                              "<M8[s]", "|S3", "<U2"]))
                values = draw(st.sampled_from([0.0, 1.0, -1.0, np.nan, np.inf, 1e308]))
                buf = io.BytesIO()
                np.save(buf, np.full(shape, values).astype(dtype), allow_pickle=False)
                dst.writestr(info.filename, buf.getvalue())
            elif op == "header":
                head = io.BytesIO()
                shape = tuple(draw(st.lists(st.sampled_from([0, 1, 3, 4, 2**31, 2**62]),
                                            max_size=3)))
                descr = draw(st.sampled_from(["<f8", "|O", "<f2", ">f8", "V8"]))
                np.lib.format.write_array_header_1_0(
                    head, {"descr": descr, "fortran_order": draw(st.booleans()),
                           "shape": shape})
                dst.writestr(info.filename, head.getvalue() + draw(st.binary(max_size=64)))
            elif op == "bytes":
                dst.writestr(info.filename, draw(mutate.bytes(src.read(info))))
    del arrays
    return out.getvalue()


@FUZZ
@given(data=st.data(), which=st.sampled_from(["meta", "npz", "both"]))
def test_kernel_data_loads_or_is_refused(mutate: Any, data: Any, which: str) -> None:
    meta = data.draw(_json_doc(json.loads(_META))) if which != "npz" else _META
    npz = data.draw(_npz(mutate)) if which != "meta" else _NPZ
    try:
        decode(npz, meta)
        runtime = SideslipRuntime.from_bytes(npz, meta)
        runtime.mean(np.zeros(3))
    except AdtError:
        pass
    except Exception as exc:
        if not _known(exc):
            raise


@FUZZ
@given(data=st.data())
def test_dataset_metadata_loads_or_is_refused(seeds: Any, dataset_copy: Any,
                                              data: Any) -> None:
    base = json.loads((seeds.dataset / "metadata.json").read_text())
    (dataset_copy / "metadata.json").write_bytes(data.draw(_json_doc(base)))
    try:
        load_dataset(dataset_copy)
    except AdtError:
        pass
    except Exception as exc:
        if not _known(exc):
            raise


# -- what the fuzzers found, kept as regression tests --
def _npz_with(name: str, payload: bytes, compress: bool = False) -> bytes:
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(_NPZ)) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            if info.filename == name:
                mode = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
                dst.writestr(info.filename, payload, compress_type=mode)
            else:
                dst.writestr(info, src.read(info))
    return out.getvalue()


def test_found_corrupt_deflate_member_is_a_kernel_error() -> None:
    npz = bytearray(_NPZ)
    npz[61] = 0  # the fuzzer's find: the first member's deflate stream, broken
    with pytest.raises(AdtError):
        decode(bytes(npz), _META)


def test_found_untokenizable_npy_header_is_a_kernel_error() -> None:
    head = b"{'descr': '<f8', 'fortran_order': False, 'shape': (4, 3), |"
    head = head.ljust(117) + b"\n"
    npz = _npz_with("support.npy", b"\x93NUMPY\x01\x00" + len(head).to_bytes(2, "little") + head)
    with pytest.raises(AdtError):
        decode(npz, _META)


def test_found_huge_lag_is_a_kernel_error() -> None:
    meta = b'{"format": "adt.sideslip-kernel", "format_version": 1, "sideslip_lag_s": 1' \
        + b"0" * 400 + b"}"
    with pytest.raises(AdtError):
        decode(_NPZ, meta)


def test_found_non_utf8_metadata_is_a_dataset_error(dataset_copy: Any) -> None:
    (dataset_copy / "metadata.json").write_bytes(b"\x80")
    with pytest.raises(AdtError):
        load_dataset(dataset_copy)


def test_found_unsupported_zip_version_is_a_kernel_error() -> None:
    """zipfile raises NotImplementedError for a member that needs a newer zip version."""
    npz = bytearray(_NPZ)
    central = npz.index(b"PK\x01\x02")
    npz[central + 6:central + 8] = (0xFFFF).to_bytes(2, "little")  # version needed to extract
    with pytest.raises(AdtError, match="not a readable npz file"):
        decode(bytes(npz), _META)
