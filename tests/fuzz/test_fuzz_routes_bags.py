"""The route and bag parsers, mutated or made up: route files (GPX, GeoJSON, lat,lon CSV), a
rosbag2 folder's metadata.yaml, and site field paths (parsed, and walked through decoded
messages). Each gives a result or an AdtError, never another exception."""

from __future__ import annotations

import contextlib
import json
import math
from typing import Any

import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from adt.errors import AdtError, ConfigError
from adt.pipeline.fieldpath import extract, parse_path
from adt.pipeline.ingestion import read_source
from adt.pipeline.site import SignalMap, load_site
from adt.tracks.files import load_track

FUZZ = settings.get_profile("adt-fuzz")

_NUM = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-200, 200).map(lambda f: f"{f:.7f}"),
    st.sampled_from(["", "x", "1e400", "-91", "181", "0", "nan", "9" * 400, "&amp;", "\x00"]),
)


def _ring(n: int, r: float = 1e-3) -> list[tuple[float, float]]:
    return [(-23.36 + r * math.sin(k / 3), 119.73 + r * math.cos(k / 3)) for k in range(n)]


@st.composite
def _gpx(draw: Any) -> str:
    kind = draw(st.sampled_from(["trk", "rte", "text", "two"]))
    if kind == "text":
        return draw(st.text(max_size=300))
    tag = "trkpt" if kind != "rte" else "rtept"
    pts = []
    for lat, lon in _ring(draw(st.integers(0, 12)), draw(st.sampled_from([0.0, 1e-9, 1e-4,
                                                                           1e-2, 5.0]))):
        a = draw(st.one_of(st.just(repr(lat)), _NUM))
        b = draw(st.one_of(st.just(repr(lon)), _NUM))
        pts.append(f'<{tag} lat="{a}" lon="{b}"/>')
    body = "".join(pts)
    if kind == "rte":
        inner = f"<rte>{body}</rte>"
    else:
        inner = f"<trk><trkseg>{body}</trkseg></trk>" * (2 if kind == "two" else 1)
    text = f'<gpx xmlns="http://www.topografix.com/GPX/1/1">{inner}</gpx>'
    if draw(st.booleans()):
        i = draw(st.integers(0, len(text)))
        text = text[:i] + draw(st.text(max_size=10)) + text[i + draw(st.integers(0, 5)):]
    return text


_JSON = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-(2**70), 2**70), st.floats(),
              st.text(max_size=8)),
    lambda inner: st.one_of(st.lists(inner, max_size=5),
                            st.dictionaries(st.sampled_from(["type", "coordinates", "features",
                                                             "geometry", "geometries", "x"]),
                                            inner, max_size=4)),
    max_leaves=30,
)


@st.composite
def _geojson(draw: Any) -> str:
    kind = draw(st.sampled_from(["line", "json", "text", "deep"]))
    if kind == "text":
        return draw(st.text(max_size=200))
    if kind == "deep":
        return "[" * draw(st.integers(1, 100_000))
    if kind == "json":
        return json.dumps(draw(_JSON))
    coords: list[Any] = [[lon, lat] for lat, lon in _ring(draw(st.integers(0, 10)))]
    for _ in range(draw(st.integers(0, 3))):
        if coords:
            coords[draw(st.integers(0, len(coords) - 1))] = draw(_JSON)
    geom = {"type": draw(st.sampled_from(["LineString", "MultiLineString", "Point"])),
            "coordinates": coords}
    return json.dumps({"type": "Feature", "geometry": geom}, allow_nan=True)


@FUZZ
@given(text=_gpx())
def test_gpx_loads_or_is_refused(seeds: Any, text: str) -> None:
    path = seeds.scratch / "route.gpx"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    with contextlib.suppress(AdtError):
        load_track(str(path))


@FUZZ
@given(text=_geojson())
def test_geojson_loads_or_is_refused(seeds: Any, text: str) -> None:
    path = seeds.scratch / "route.geojson"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    with contextlib.suppress(AdtError):
        load_track(str(path))


@FUZZ
@given(header=st.sampled_from(["lat,lon", "lat,lon,v", "latitude,longitude", "lat", "lon,lat"]),
       rows=st.lists(st.lists(_NUM, min_size=0, max_size=4).map(",".join), max_size=10),
       ring=st.integers(0, 10), closed=st.sampled_from([None, True, False]))
def test_route_csv_loads_or_is_refused(seeds: Any, header: str, rows: list[str], ring: int,
                                       closed: bool | None) -> None:
    good = [f"{a!r},{b!r}" for a, b in _ring(ring)]
    path = seeds.scratch / "route.csv"
    path.write_text(header + "\n" + "\n".join(good + rows) + "\n", encoding="utf-8",
                    errors="surrogatepass")
    with contextlib.suppress(AdtError):
        load_track(str(path), closed=closed)


_YAML_VALUES = st.one_of(
    _JSON, st.sampled_from(["mcap", "sqlite3", "", "FILE", "MESSAGE", "../x", "/etc/passwd",
                            "drive.mcap", "nope.mcap", "a.db3"]),
)


@st.composite
def _metadata(draw: Any) -> str:
    kind = draw(st.sampled_from(["edit", "text", "anchors"]))
    if kind == "text":
        return draw(st.text(max_size=300))
    if kind == "anchors":  # an alias bomb
        n = draw(st.integers(1, 9))
        lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
        lines += [f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]" for k in range(1, n)]
        return "\n".join(lines) + "\n"
    info: dict[str, Any] = {"version": 8, "storage_identifier": "mcap",
                            "relative_file_paths": ["drive.mcap"], "compression_format": "",
                            "compression_mode": ""}
    for _ in range(draw(st.integers(1, 3))):
        key = draw(st.sampled_from([*info, "files", "duration"]))
        if draw(st.booleans()):
            info[key] = draw(_YAML_VALUES)
        else:
            info.pop(key, None)
    doc: Any = {"rosbag2_bagfile_information": info}
    if draw(st.integers(0, 9)) == 0:
        doc = draw(_JSON)
    return yaml.safe_dump(doc)


@FUZZ
@given(text=_metadata())
def test_rosbag2_metadata_reads_or_is_refused(seeds: Any, text: str) -> None:
    folder = seeds.scratch / "bag"
    if not folder.is_dir():
        folder.mkdir()
        (folder / "drive.mcap").write_bytes(seeds.mcap)
    (folder / "metadata.yaml").write_text(text, encoding="utf-8", errors="surrogatepass")
    with contextlib.suppress(AdtError):
        read_source(str(folder), load_site(), None)


_PATH = st.one_of(
    st.text(max_size=30),
    st.lists(st.sampled_from(["a", "b", "angle", "timestamp", "sec", ".", "[", "]", "[0]",
                              "[99999999999]", "[name=a]", "[name=]", "=", "1", "'", '"',
                              "x[name='a']"]), max_size=8).map("".join),
)


@FUZZ
@given(path=_PATH, msgs=st.lists(_JSON, max_size=5))
def test_field_paths_parse_and_walk_or_are_refused(path: str, msgs: list[Any]) -> None:
    try:
        steps = parse_path(path)
    except ConfigError:
        return
    got = extract(msgs, steps)  # never raises: misses are counted
    assert got.values.shape == (len(msgs),)


@FUZZ
@given(path=_PATH)
def test_field_paths_through_a_recording(seeds: Any, path: str) -> None:
    base = load_site()
    try:
        sm = SignalMap.model_validate({"mcap": {"topic": "/articulation", "field": path,
                                                "unit": "rad"}})
    except ValueError:
        return  # pydantic's ValidationError: the site loader makes it a ConfigError
    site = base.model_copy(update={"signals": {**base.signals, "articulation": sm}})
    file = seeds.scratch / "paths.mcap"
    if not file.is_file():
        file.write_bytes(seeds.mcap)
    with contextlib.suppress(AdtError):
        read_source(str(file), site, None)
