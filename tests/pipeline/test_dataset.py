"""Dataset folders: columns, metadata, atomic writes, ids reused and never overwritten."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from adt.errors import DatasetError
from adt.pipeline.dataset import load_dataset
from adt.pipeline.ingestion import BASE_COLUMNS, ingest
from adt.pipeline.site import load_site

SITE = load_site()
TRUTH = ("truth_alpha", "truth_vy", "truth_phi", "truth_omega", "truth_vx")


def test_columns_and_metadata(sim_files: dict[str, Path], tmp_path: Path) -> None:
    res = ingest([sim_files["haul.mcap"], sim_files["test.blf"]], SITE,
                 datasets_root=tmp_path)
    assert res.dataset == tmp_path / res.id
    ds = load_dataset(res.dataset)
    assert ds.id == res.id == ds.metadata.id
    assert ds.table.column_names == [*BASE_COLUMNS, *TRUTH, "source", "time", "dataset"]
    # for data scientists: a timestamp, the file and dataset of each row, units everywhere
    assert str(ds.table.schema.field("time").type) == "timestamp[ns]"
    assert set(ds.column("source").tolist()) == {"haul.mcap", "test.blf"}
    assert set(ds.column("dataset").tolist()) == {res.id}
    assert ds.table.schema.field("phi_std").metadata == {b"unit": b"rad"}
    assert ds.metadata.units["truth_vy"] == "m/s" and ds.metadata.units["x1"] == "m"
    for name in ("x1", "y1", "psi1", "phi", "omega", "vx", "alpha"):
        assert ds.has(f"{name}_std")
    assert len(ds) == res.rows and res.segments == 2
    seg = ds.column("segment")
    assert set(seg.tolist()) == {0, 1}
    t = ds.column("t")
    assert np.allclose(np.diff(t[seg == 0]), 0.1)  # the 10 Hz grid
    # the CAN log has no truth: its truth columns are NaN
    assert np.isnan(ds.column("truth_alpha")[seg == 1]).all()
    assert np.isfinite(ds.column("truth_alpha")[seg == 0]).all()
    meta = json.loads((res.dataset / "metadata.json").read_text())
    src = meta["sources"]
    assert [s["name"] for s in src] == ["haul.mcap", "test.blf"]
    assert all(len(s["sha256"]) == 64 and s["size"] > 0 for s in src)
    q = meta["quality"]
    assert q["files"][0]["kind"] == "mcap" and q["files"][1]["kind"] == "can"
    assert q["files"][0]["signal_rates_hz"]["yaw_rate"] == pytest.approx(100.0, rel=1e-3)
    assert q["files"][1]["read"] >= q["files"][1]["decoded"] > 0
    assert meta["site"]["name"] == "default" and "q_alpha" in meta["ekf"]
    with pytest.raises(DatasetError, match="no column 'nope'"):
        ds.column("nope")


def test_same_inputs_same_id_reused(sim_files: dict[str, Path], tmp_path: Path) -> None:
    a = ingest([sim_files["haul.mcap"]], SITE, datasets_root=tmp_path)
    stamp = (a.dataset / "data.parquet").stat().st_mtime_ns
    b = ingest([sim_files["haul.mcap"]], SITE, datasets_root=tmp_path)
    assert a.created and not b.created and a.id == b.id
    assert (b.dataset / "data.parquet").stat().st_mtime_ns == stamp
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp left
    other = SITE.model_copy(update={"cleaning": SITE.cleaning.model_copy(
        update={"resample_hz": 5.0})})
    c = ingest([sim_files["haul.mcap"]], other, datasets_root=tmp_path)
    assert c.id != a.id
    with pytest.raises(DatasetError, match="not overwriting"):
        ingest([sim_files["haul.mcap"]], other, out=a.dataset)


def test_load_dataset_refuses_garbage(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="no dataset folder"):
        load_dataset(tmp_path / "missing")
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "metadata.json").write_text("{}")
    with pytest.raises(DatasetError, match="not dataset metadata"):
        load_dataset(tmp_path / "d")


def test_file_task_is_an_independent_picklable_task(sim_files: dict[str, Path]) -> None:
    """What a process pool (or Ray) ships: a task in, arrays and counts out."""
    import pickle

    from adt.pipeline.ingestion import FileTask, ingest_file
    from adt.vehicle.params import KinematicParams

    task = pickle.loads(pickle.dumps(FileTask(str(sim_files["haul.blf"]), SITE, None,
                                              KinematicParams())))
    res = pickle.loads(pickle.dumps(ingest_file(task)))
    assert res.rejection is None and res.quality is not None
    assert res.columns is not None and res.columns["alpha"].dtype == np.float64
    assert res.quality.kind == "can" and res.quality.segments == 1
