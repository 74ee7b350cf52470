"""The Ray executor against a real local Ray (2 CPUs, one per test process): ingest, retrain
of two sites and a sweep give the same results bit for bit as the local executor; a worker
that dies fails only its task; the CLI's --executor ray."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import cli_runner
from adt.workflows.executor import LocalExecutor, RayExecutor

pytestmark = [pytest.mark.usefixtures("ray_session"), pytest.mark.xdist_group("ray")]


def _run_cli(*args: str) -> tuple[int, dict[str, Any]]:
    done = cli_runner.run(*args, "--json")
    return done.code, done.json()


def test_ray_worker_death_fails_only_its_task() -> None:
    def crash_on_two(x: int) -> int:  # a local function: Ray pickles it by value
        if x == 2:
            os._exit(1)
        return x + 10

    ex = RayExecutor()
    assert ex.workers == 2
    outs = ex.map(crash_on_two, [0, 1, 2, 3])
    assert [o.value for o in outs] == [10, 11, None, 13]
    assert outs[2].failure is not None and "worker died" in outs[2].failure.reason
    ex.close()  # the session's Ray is not this executor's: it stays up
    import ray

    assert ray.is_initialized()


def test_ingest_is_the_same_on_ray_and_in_a_pool(
    site_drives: dict[str, Path], tmp_path: Path
) -> None:
    from adt.pipeline import ingest
    from adt.pipeline.dataset import load_dataset
    from adt.pipeline.site import load_site

    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap")
    files = [str(site_drives["default"]), str(bad), str(site_drives["test"])]
    local = ingest(files, load_site(), executor=LocalExecutor(1), out=tmp_path / "a")
    on_ray = ingest(files, load_site(), executor=RayExecutor(), out=tmp_path / "b")
    assert local.dataset is not None and on_ray.dataset is not None
    assert on_ray.rejected == local.rejected and len(local.rejected) == 1
    a, b = load_dataset(local.dataset), load_dataset(on_ray.dataset)
    assert a.metadata == b.metadata  # sources, quality report, id
    assert a.metadata.data_sha256 == b.metadata.data_sha256  # the Parquet file, byte for byte
    # exact: the same per-file work in another process (the Parquet's hash above too)
    assert np.array_equal(a.column("alpha"), b.column("alpha"), equal_nan=True)
    code, out = _run_cli("ingest", *files, "--executor", "ray", "--home",
                         str(tmp_path / "home"))
    assert code == 0 and out["id"] == local.id and len(out["rejected"]) == 1


def _datasets(site_drives: dict[str, Path], root: Path) -> dict[str, str]:
    from adt.pipeline import ingest
    from adt.pipeline.site import load_site

    out = {}
    for name, site in (("default", "default"), ("soft", "soft-ground")):
        res = ingest([str(site_drives[name])], load_site(site),
                           executor=LocalExecutor(1), out=root / name)
        out[site] = str(res.dataset)
    return out


def test_two_sites_retrain_alike_in_this_process_in_a_pool_and_on_ray(
    site_drives: dict[str, Path], tmp_path: Path
) -> None:
    """jobs 1 (this process), jobs 2 (a process pool) and Ray: the same metrics (==), the same
    kernel.json and kernel.npz bytes, the same version numbers, in the order the sites were
    given. The default max_points keeps every row of these drives, enough for a BLAS product
    to split over threads: without one thread per task (decision 0007) the kernel bytes
    differed between this process and Ray (with max_points=200 they happened to agree)."""
    from adt.gp_training.settings import GpSettings
    from adt.registry import open_registry
    from adt.workflows.fleet import SiteRetrainTask, data_by_site, retrain_sites

    order = ("soft-ground", "default")  # not by name: the order given
    ds = _datasets(site_drives, tmp_path)
    by_site = data_by_site(list(order), [ds["soft-ground"], ds["default"]])
    assert list(by_site) == list(order)
    assert by_site == {"default": [ds["default"]], "soft-ground": [ds["soft-ground"]]}
    results = {}
    for name, ex in (("jobs-1", LocalExecutor(1)), ("jobs-2", LocalExecutor(2)),
                     ("ray", RayExecutor())):
        reg = tmp_path / f"registry-{name}"
        tasks = [SiteRetrainTask(site=s, data=d, registry=str(reg),
                                 settings=GpSettings(), laps=0.1)
                 for s, d in by_site.items()]
        outs = retrain_sites(tasks, ex)
        assert all(o.result is not None for o in outs), [o.error for o in outs]
        registry = open_registry(reg)
        kernels = {}
        for o in outs:
            assert o.result is not None and o.result.promoted  # no incumbent: promoted
            version = registry.resolve(o.result.alias)
            assert version.name == o.result.version  # each site's own alias move
            kernels[o.site] = {f: registry.read(version, f) for f in version.files}
        assert [o.result.version for o in outs if o.result] == ["v1", "v2"], name
        assert set(registry.aliases()) == {"site-default", "site-soft-ground"}
        results[name] = ([o.result.model_dump() for o in outs if o.result], kernels)
    assert set(results["ray"][1][order[0]]) == {"kernel.json", "kernel.npz"}
    assert results["jobs-2"] == results["jobs-1"]
    assert results["ray"] == results["jobs-1"]


def test_sweep_is_the_same_on_ray_and_serially(
    site_drives: dict[str, Path], tmp_path: Path
) -> None:
    from adt.gp_training.settings import GpSettings
    from adt.pipeline.dataset import load_dataset
    from adt.registry import open_registry
    from adt.workflows.registration import train_and_register
    from adt.workflows.sweep import plan_sweep, run_sweep

    ds = _datasets(site_drives, tmp_path)
    reg = tmp_path / "registry"
    train_and_register(open_registry(reg), [load_dataset(ds["default"])],
                       GpSettings(max_points=200), alias="production")
    cases = plan_sweep(["v1"], ["haul-road", "test"], [0, 1], ["default"],
                       registry=str(reg), duration=6.0, controllers=("kinematic", "graybox"))
    assert len(cases) == 4
    done: list[str] = []
    serial = run_sweep(cases, LocalExecutor(1))
    on_ray = run_sweep(cases, RayExecutor(), on_done=lambda c, r, e: done.append(c.track))
    assert sorted(done) == ["haul-road", "haul-road", "test", "test"]
    assert not serial.failures and not on_ray.failures
    assert [r.metrics for r in on_ray.results] == [r.metrics for r in serial.results]
    assert on_ray.table()[0]["controller"] == "kinematic" and len(on_ray.table()) == 8
    home = tmp_path / "home"
    shutil.copytree(reg, home / "registry")
    report = tmp_path / "sweep.json"
    code, out = _run_cli("sweep", "--model", "production", "--track", "test",
                         "--seed", "0", "--seed", "1", "--duration", "6", "--executor", "ray",
                         "--home", str(home), "--out", str(report))
    assert code == 0 and out["executor"] == "ray" and out["cases"] == 2
    assert [r["model"] for r in out["rows"]] == ["v1", "v1"]  # the alias, resolved once
    assert json.loads(report.read_text()) == out
    rows = [r for r in serial.table() if r["track"] == "test" and r["controller"] == "graybox"]
    assert [r["lat_err_max_m"] for r in out["rows"]] == [r["lat_err_max_m"] for r in rows]
