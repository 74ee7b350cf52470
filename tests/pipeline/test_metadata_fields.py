"""``datasets verify`` checks every field of ``metadata.json`` against the data it describes:
an edit to any of them (rows, time span, columns, units, segments, the segment table, the
per-file quality, the totals) is a problem naming the field, and the dataset does not load."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

import cli_runner
from adt.errors import DatasetError
from adt.pipeline.dataset import METADATA_FILE, load_dataset, verify_dataset
from adt.pipeline.ingestion import ingest
from adt.pipeline.site import load_site

SITE = load_site("default")
Edit = Callable[[dict[str, Any]], None]


@pytest.fixture(scope="module")
def pristine(tmp_path_factory: pytest.TempPathFactory, sim_files: dict[str, Path]) -> Path:
    """One dataset of two files (haul and test drives): several segments and sources."""
    out = tmp_path_factory.mktemp("meta") / "ds"
    res = ingest([sim_files["haul.mcap"], sim_files["test.blf"]], SITE, out=out)
    assert res.dataset is not None and not res.rejected
    return res.dataset


@pytest.fixture()
def dataset(pristine: Path, tmp_path: Path) -> Path:
    import shutil

    return Path(shutil.copytree(pristine, tmp_path / pristine.name))


def _edit(folder: Path, edit: Edit) -> None:
    meta = json.loads((folder / METADATA_FILE).read_text())
    edit(meta)
    (folder / METADATA_FILE).write_text(json.dumps(meta, indent=2))


def test_a_fresh_dataset_records_its_span_and_segments(dataset: Path) -> None:
    assert verify_dataset(dataset) == []
    meta = json.loads((dataset / METADATA_FILE).read_text())
    t0, t1 = meta["time_span"]
    table = meta["segment_table"]
    assert len(table) == meta["segments"] >= 2
    assert sum(s["rows"] for s in table) == meta["rows"]
    assert {s["source"] for s in table} == {"haul.mcap", "test.blf"}
    assert table[0]["t_start"] >= t0 and max(s["t_end"] for s in table) == t1
    assert len(load_dataset(dataset)) == meta["rows"]


def _set(*keys: str | int, to: Callable[[Any], Any]) -> Edit:
    def edit(meta: dict[str, Any]) -> None:
        node = meta
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = to(node[keys[-1]])
    return edit


@pytest.mark.parametrize(("edit", "field"), [
    (_set("rows", to=lambda v: v + 1), "rows"),
    (_set("rows", to=lambda v: v - 1), "rows"),
    (_set("quality", "rows", to=lambda v: 10**12), "quality.rows"),
    (_set("segments", to=lambda v: v + 1), "segments"),
    (_set("quality", "segments", to=lambda v: v - 1), "quality.segments"),
    (_set("columns", to=lambda v: v[::-1]), "columns"),
    (_set("columns", to=lambda v: v[:-1]), "columns"),
    (_set("units", "vx", to=lambda v: "km/h"), "units"),
    (_set("time_span", 0, to=lambda v: v - 1.0), "time_span"),
    (_set("time_span", 1, to=lambda v: v + 3600.0), "time_span"),
    (_set("segment_table", 0, "rows", to=lambda v: v + 5), "segment_table[0]"),
    (_set("segment_table", 1, "t_end", to=lambda v: v + 0.1), "segment_table[1]"),
    (_set("segment_table", 0, "source", to=lambda v: "other.mcap"), "segment_table[0]"),
    (_set("segment_table", to=lambda v: v[:-1]), "segment_table"),
    (_set("quality", "files", 0, "rows", to=lambda v: v - 7), "quality.files[0].rows"),
    (_set("quality", "files", 1, "segments", to=lambda v: v + 1),
     "quality.files[1].segments"),
    (_set("quality", "files", 0, "path", to=lambda v: "/x/renamed.mcap"), "quality.files"),
    (_set("quality", "outliers_gated", to=lambda v: v + 1), "quality.outliers_gated"),
    (_set("quality", "status", to=lambda v: "fail"), "quality.status"),
    (_set("ekf", to=lambda v: {**v, "gate_probability": 0.5}), "ekf differs"),
])
def test_each_edited_field_is_named(dataset: Path, edit: Edit, field: str) -> None:
    _edit(dataset, edit)
    problems = verify_dataset(dataset)
    assert any(field in line and "metadata.json" in line for line in problems), problems
    with pytest.raises(DatasetError):
        load_dataset(dataset)


def test_datasets_verify_exits_2_after_the_row_count_was_edited(dataset: Path) -> None:
    """Once, `adt datasets verify` passed after metadata.json's rows edit."""
    home = dataset.parent / "home"
    (home / "datasets").mkdir(parents=True)
    target = home / "datasets" / dataset.name
    dataset.rename(target)
    ok = cli_runner.run_json("datasets", "verify", home=home)
    assert ok["ok"] and ok["problems"] == [], ok
    _edit(target, _set("rows", to=lambda v: v + 1000))
    report = cli_runner.run_json("datasets", "verify", home=home, expect=2)
    assert not report["ok"] and any("rows is" in p for p in report["problems"]), report
