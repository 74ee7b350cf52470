"""Site TOML files and track CSV files, mutated or made up: the loaders give a result or an
AdtError (ConfigError, TrackError)."""

from __future__ import annotations

import contextlib
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from adt.errors import AdtError
from adt.pipeline.site import load_site, load_site_file
from adt.tracks.files import load_track

FUZZ = settings.get_profile("adt-fuzz")

_TOML_VALUES = st.one_of(
    st.sampled_from(["1e400", "-1e400", "nan", "inf", "-inf", "0", "-0.0", "1" + "0" * 400,
                     "true", '"x"', '""', "[]", "{}", "[1, 2]", '{ a = 1 }', '"recording"',
                     '"first-fix"', "1979-05-27", "0x7FFFFFFFFFFFFFFF", "9" * 30,
                     '{ latitude = 95, longitude = 0 }', '"default"', '"\\u0000"']),
    st.integers(1, 3000).map(lambda d: "[" * d + "1" + "]" * d),
    st.integers(1, 3000).map(lambda d: "{ a = " * d + "1" + " }" * d),
    st.integers(-(2**70), 2**70).map(str),
    st.floats().map(lambda f: repr(f).replace("nan", "nan").replace("inf", "inf")),
    st.text(max_size=20).map(lambda t: '"' + t.replace("\\", "\\\\").replace('"', '\\"') + '"'),
)


@st.composite
def _site_text(draw: Any, base: str) -> str:
    """The built-in site with values replaced, lines dropped or added, or cut."""
    lines = base.splitlines()
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["value", "drop", "add", "cut", "junk"]))
        if op == "value" and "=" in lines[i]:
            key = lines[i].split("=", 1)[0]
            lines[i] = f"{key}= {draw(_TOML_VALUES)}"
        elif op == "drop":
            del lines[i]
        elif op == "add":
            key = draw(st.sampled_from(["extends", "name", "dbc", "gap_s", "resample_hz",
                                        "mcap", "can", "required", "origin", "q_phi", "x"]))
            lines.insert(i, f"{key} = {draw(_TOML_VALUES)}")
        elif op == "cut":
            lines = lines[:i]
        elif op == "junk":
            lines[i] = draw(st.text(max_size=40))
        if not lines:
            lines = [""]
    return "\n".join(lines) + "\n"


@FUZZ
@given(data=st.data(), by_name=st.booleans())
def test_site_file_loads_or_is_refused(seeds: Any, mutate: Any, data: Any,
                                       by_name: bool) -> None:
    text = data.draw(st.one_of(_site_text(seeds.site_toml), st.text(max_size=200)))
    folder = seeds.scratch / "sites"
    folder.mkdir(exist_ok=True)
    path = folder / "fuzz.toml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        if by_name:
            load_site("fuzz", folder)
        else:
            load_site_file(path)
    except AdtError:
        pass


_CELL = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-1e3, 1e3).map(str),
    st.integers(-(2**70), 2**70).map(str),
    st.sampled_from(["", " ", "nan", "1e400", "1e300", "-1e300", "1e-300", "x", '"1"', "0",
                     "9" * 400, "\x00", "1,2", '"', "\r"]),
    st.text(max_size=8),
)


@st.composite
def _track_csv(draw: Any) -> str:
    header = draw(st.sampled_from(["x,y", "x,y,v", " x , y ", "y,x,v", "x", "a,b", "x,y,v,w",
                                   ""]))
    kind = draw(st.sampled_from(["line", "cells", "text"]))
    if kind == "text":
        return header + "\n" + draw(st.text(max_size=300))
    rows: list[str] = []
    n = draw(st.integers(0, 12))
    scale = draw(st.sampled_from([1e-9, 1e-3, 0.1, 1.0, 10.0, 1e4, 1e7, 1e150, 1e300]))
    for k in range(n):
        if kind == "line":
            rows.append(f"{k * scale!r},{(k % 3) * scale!r}")
        else:
            rows.append(",".join(draw(_CELL) for _ in range(draw(st.integers(0, 4)))))
    return header + "\n" + "\n".join(rows) + ("\n" if draw(st.booleans()) else "")


@FUZZ
@given(text=_track_csv())
def test_track_csv_loads_or_is_refused(seeds: Any, text: str) -> None:
    path = seeds.scratch / "track.csv"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    with contextlib.suppress(AdtError):
        load_track(str(path))
