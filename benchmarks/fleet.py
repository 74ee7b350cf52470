"""Benchmark of the fleet jobs on both executors: ingest, a closed-loop sweep, Ray's overhead.

    python benchmarks/fleet.py                          # 8 x 20 min recordings, 12 cases
    python benchmarks/fleet.py --minutes 60             # the issue's 8 one-hour recordings
    python benchmarks/fleet.py --files 4 --minutes 5 --case-seconds 30   # a quick look

One run, one process (the driver), one local Ray with 2 CPUs started once (its start is
timed apart). The targets:
1. ingest of ``--files`` recordings of ``--minutes``: Ray with 2 workers >= 1.7x faster than
   with 1, within 10 % of the local process pool with 2 jobs; peak RSS per worker about one
   file's (a fresh process ingesting one file, VmHWM);
2. a 12-case sweep (1 model x 2 tracks x 3 seeds x 2 sites, ``--case-seconds`` each): Ray with
   2 workers >= 1.7x faster than serial;
3. overhead: a 10 s recording through Ray (running, workers warm) at most 1 s more than
   locally in this process; the first use of a fresh worker (cold) is printed too.
Each configuration runs ``--repeat`` times, interleaved, and the best wall time counts (this
machine is shared: the load average and the 2-process ceiling of a pure loop are printed).
Ray's workers are warmed before the timed runs (a cluster's workers stay up between jobs);
the cold figures say what a first job pays. Recordings are simulated once into ``--cache``.
Prints a table, then the report as JSON.
``--gp-costs`` instead times the GP's fit against support points and rows (docs/scale.md).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

_ADT = str(Path(sys.executable).with_name("adt"))


def _hwm_mib(pid: int | str) -> float:
    """Peak RSS (VmHWM) of a process [MiB], 0 when it is gone."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def _pids(match: Callable[[int, bytes], bool]) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as fh:
                ppid = int(fh.read().rsplit(b")", 1)[1].split()[1])
            with open(f"/proc/{entry}/cmdline", "rb") as fh:
                cmd = fh.read()
        except (OSError, IndexError, ValueError):
            continue
        if match(ppid, cmd):
            out.append(int(entry))
    return out


def _children() -> list[int]:
    me = os.getpid()
    return _pids(lambda ppid, _cmd: ppid == me)


def _ray_workers() -> list[int]:
    return _pids(lambda _ppid, cmd: cmd.startswith(b"ray::"))


class PeakSampler:
    """The largest VmHWM among this process's children while it runs (pool workers)."""

    def __init__(self) -> None:
        self.peak = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(0.1):
            for pid in _children():
                self.peak = max(self.peak, _hwm_mib(pid))

    def __enter__(self) -> PeakSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def simulate(folder: Path, n: int, minutes: float) -> list[Path]:
    """``n`` haul-road drives of ``minutes`` (seeds 10, 11, ...), two at a time, cached."""
    folder.mkdir(parents=True, exist_ok=True)
    todo = []
    paths = []
    for k in range(n):
        path = folder / f"haul-{minutes:g}min-seed{10 + k}.mcap"
        paths.append(path)
        if not path.exists():
            todo.append([_ADT, "simulate", "--track", "haul-road", "--duration",
                         str(minutes * 60), "--seed", str(10 + k), "--out", str(path),
                         "--quiet"])
    with ThreadPoolExecutor(2) as pool:
        list(pool.map(lambda cmd: subprocess.run(cmd, check=True), todo))
    return paths


def _burn(_: int) -> float:
    x = 0
    for i in range(3_000_000):
        x += i
    return float(x)


def cpu_ceiling() -> float:
    """What 2 processes get done against 1 on a pure-Python loop right now (2.0 on 2 idle
    cores; less when other jobs hold a core): the ceiling of every 2-worker speed-up here."""
    from concurrent.futures import ProcessPoolExecutor

    walls = {}
    for n in (1, 2):
        t0 = time.perf_counter()
        with ProcessPoolExecutor(n) as pool:
            list(pool.map(_burn, range(4)))
        walls[n] = time.perf_counter() - t0
    return round(walls[1] / walls[2], 2)


def one_file_peak(path: Path, out: Path) -> float:
    """VmHWM [MiB] of a fresh process that ingests ``path`` alone."""
    code = ("import sys; from adt.pipeline.ingestion import ingest; "
            "from adt.pipeline.site import load_site; "
            "ingest([sys.argv[1]], load_site(), out=sys.argv[2]); "
            "print(open('/proc/self/status').read().split('VmHWM:')[1].split()[0])")
    proc = subprocess.run([sys.executable, "-c", code, str(path), str(out)], check=True,
                          capture_output=True, text=True)
    return int(proc.stdout.split()[-1]) / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", type=int, default=8)
    ap.add_argument("--minutes", type=float, default=20.0, help="length of each recording")
    ap.add_argument("--case-seconds", type=float, default=120.0, help="simulated s per case")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/adt-bench-fleet"))
    ap.add_argument("--repeat", type=int, default=2, help="timed runs of each (best kept)")
    ap.add_argument("--gp-costs", action="store_true",
                    help="only the GP's fit cost against data size (for docs/scale.md)")
    a = ap.parse_args()
    if a.gp_costs:
        print(json.dumps(gp_costs(), indent=2))
        return

    import logging
    import shutil
    import tempfile

    import ray

    from adt.gp_training.settings import GpSettings
    from adt.pipeline import ingest
    from adt.pipeline.dataset import load_dataset
    from adt.pipeline.site import load_site
    from adt.registry import open_registry
    from adt.workflows.executor import LocalExecutor, RayExecutor
    from adt.workflows.registration import train_and_register
    from adt.workflows.sweep import plan_sweep, run_sweep

    t_all = time.perf_counter()
    rec = simulate(a.cache, a.files, a.minutes)
    short = simulate(a.cache / "short", 1, 10.0 / 60.0)[0]
    site = load_site()
    report: dict[str, Any] = {"files": a.files, "minutes": a.minutes, "cpus": os.cpu_count(),
                              "load_avg_start": os.getloadavg()[0],
                              "cpu_ceiling_start": cpu_ceiling()}
    tmp = Path(tempfile.mkdtemp(prefix="adt-bench-fleet-"))
    try:
        report["one_file_peak_rss_mib"] = round(one_file_peak(rec[0], tmp / "one"), 1)

        def ingest_timed(ex: Any, files: list[Path], tag: str) -> float:
            t0 = time.perf_counter()
            res = ingest([str(f) for f in files], site, executor=ex, out=tmp / tag)
            wall = time.perf_counter() - t0
            if res.rejected:
                sys.exit(f"rejected: {res.rejected[0].reason}")
            shutil.rmtree(tmp / tag)
            return wall

        t0 = time.perf_counter()
        ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
                 logging_level=logging.WARNING)
        report["ray_start_s"] = round(time.perf_counter() - t0, 2)
        ray1, ray2 = RayExecutor(jobs=1), RayExecutor(jobs=2)

        # 3. overhead on a 10 s recording: cold (fresh worker), then warm, vs this process
        ingest_timed(LocalExecutor(1), [short], "warm-local")  # imports and JIT of this process
        cold = ingest_timed(ray1, [short], "cold")
        local_short = statistics.median(
            ingest_timed(LocalExecutor(1), [short], f"l{k}") for k in range(3))
        ray_short = statistics.median(ingest_timed(ray1, [short], f"r{k}") for k in range(3))
        report["overhead_10s"] = {"local_s": round(local_short, 3),
                                  "ray_warm_s": round(ray_short, 3),
                                  "ray_cold_s": round(cold, 3),
                                  "ray_warm_extra_s": round(ray_short - local_short, 3),
                                  "ray_cold_extra_s": round(cold - local_short, 3)}
        ray2.map(_warm, [0, 1])  # both Ray workers have imported the pipeline

        # 1. ingest of the recordings
        ing: dict[str, Any] = {}
        walls: dict[str, list[float]] = {}
        for rep in range(a.repeat):  # interleaved, best of: others' load comes and goes
            for name, ex in (("local_1", LocalExecutor(1)), ("local_2", LocalExecutor(2)),
                             ("ray_1", ray1), ("ray_2", ray2)):
                with PeakSampler() as sampler:
                    wall = ingest_timed(ex, rec, name)
                walls.setdefault(name, []).append(wall)
                peak = sampler.peak if name == "local_2" else (
                    max((_hwm_mib(p) for p in _ray_workers()), default=0.0)
                    if name.startswith("ray") else report["one_file_peak_rss_mib"])
                best = min(walls[name])
                ing[name] = {"wall_s": round(best, 2),
                             "walls_s": [round(w, 2) for w in walls[name]],
                             "x_real_time": round(a.files * a.minutes * 60 / best, 1),
                             "peak_rss_per_worker_mib": round(
                                 max(peak, ing.get(name, {}).get("peak_rss_per_worker_mib", 0)),
                                 1)}
                print(f"ingest {name} ({rep + 1}): {wall:.1f} s, load {os.getloadavg()[0]:.2f}",
                      file=sys.stderr, flush=True)
        ing["ray_2_vs_ray_1"] = round(ing["ray_1"]["wall_s"] / ing["ray_2"]["wall_s"], 2)
        ing["ray_2_vs_local_2"] = round(ing["ray_2"]["wall_s"] / ing["local_2"]["wall_s"], 3)
        ing["local_2_vs_local_1"] = round(ing["local_1"]["wall_s"] / ing["local_2"]["wall_s"],
                                          2)
        report["ingest"] = ing

        # 2. the 12-case sweep with a model trained on the first recording
        ds = ingest([str(rec[0])], site, executor=LocalExecutor(1), out=tmp / "ds")
        assert ds.dataset is not None
        reg = tmp / "registry"
        train_and_register(open_registry(reg), [load_dataset(ds.dataset)], GpSettings(),
                           alias="production")
        cases = plan_sweep(["v1"], ["haul-road", "test"], [0, 1, 2], ["default", "soft-ground"],
                           registry=str(reg), duration=a.case_seconds)
        sw: dict[str, Any] = {"cases": len(cases), "case_seconds": a.case_seconds}
        results = {}
        for rep in range(a.repeat):
            for name, ex in (("serial", LocalExecutor(1)), ("local_2", LocalExecutor(2)),
                             ("ray_2", ray2)):
                t0 = time.perf_counter()
                res = run_sweep(cases, ex)
                wall = time.perf_counter() - t0
                prev = sw.get(name, {"walls_s": []})["walls_s"]
                sw[name] = {"wall_s": round(min([wall, *prev]), 2),
                            "walls_s": [*prev, round(wall, 2)], "failed": len(res.failures)}
                results[name] = [r.metrics for r in res.results]
                print(f"sweep {name} ({rep + 1}): {wall:.1f} s, load "
                      f"{os.getloadavg()[0]:.2f}", file=sys.stderr, flush=True)
        sw["ray_2_vs_serial"] = round(sw["serial"]["wall_s"] / sw["ray_2"]["wall_s"], 2)
        sw["local_2_vs_serial"] = round(sw["serial"]["wall_s"] / sw["local_2"]["wall_s"], 2)
        sw["identical"] = results["ray_2"] == results["serial"] == results["local_2"]
        report["sweep"] = sw
        ray.shutdown()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    report["load_avg_end"] = os.getloadavg()[0]
    report["cpu_ceiling_end"] = cpu_ceiling()
    report["wall_s"] = round(time.perf_counter() - t_all, 1)
    _print(report)
    print(json.dumps(report, indent=2))


def gp_costs() -> dict[str, Any]:
    """Fit seconds of the exact GP (paper hyperparameters: one Cholesky on the k-center
    cover) against support points and rows, and of the sparse GP against rows."""
    from adt.gp_training import GpSettings, SideslipGP
    from adt.gp_training.data import gather
    from adt.gp_training.synthetic import synthetic_dataset

    out: dict[str, Any] = {"exact": [], "sparse": []}
    for rows, m in ((36_000, 1000), (36_000, 2000), (36_000, 4000), (360_000, 2000)):
        d = gather(synthetic_dataset(rows, seed=1, segments=16))
        t0 = time.perf_counter()
        gp = SideslipGP(GpSettings(max_points=m, mirror=False, sideslip_lag_s=0.0)
                        ).fit_arrays(d.z, d.alpha)
        fit = time.perf_counter() - t0
        size = sum(len(b) for b in gp.export().to_bytes().values())
        out["exact"].append({"rows": rows, "support": m, "fit_s": round(fit, 2),
                             "kernel_bytes": size})
        print(out["exact"][-1], file=sys.stderr, flush=True)
    for rows in (36_000, 360_000):
        d = gather(synthetic_dataset(rows, seed=1, segments=16))
        t0 = time.perf_counter()
        SideslipGP(GpSettings(method="sparse", mirror=False, sideslip_lag_s=0.0)
                   ).fit_arrays(d.z, d.alpha)
        out["sparse"].append({"rows": rows, "fit_s": round(time.perf_counter() - t0, 2)})
        print(out["sparse"][-1], file=sys.stderr, flush=True)
    return out


def _warm(_: int) -> None:
    """Import what an ingest task needs (in a Ray worker; long enough for both to take one)."""
    import adt.pipeline.ingestion  # noqa: F401

    time.sleep(0.5)


def _print(r: dict[str, Any]) -> None:
    ing, sw, ov = r["ingest"], r["sweep"], r["overhead_10s"]
    print(f"{r['files']} recordings x {r['minutes']:g} min, {r['cpus']} CPUs, load average "
          f"{r['load_avg_start']:.2f} -> {r['load_avg_end']:.2f}; Ray start {r['ray_start_s']} s")
    print(f"2 processes vs 1 on a pure loop (the machine's ceiling now): "
          f"{r['cpu_ceiling_start']}x at the start, {r['cpu_ceiling_end']}x at the end")
    print(f"{'ingest':10} {'wall [s]':>9} {'x real time':>12} {'peak RSS/worker [MiB]':>22}")
    for k in ("local_1", "local_2", "ray_1", "ray_2"):
        print(f"{k:10} {ing[k]['wall_s']:>9} {ing[k]['x_real_time']:>12} "
              f"{ing[k]['peak_rss_per_worker_mib']:>22}")
    print(f"ray 2 vs 1 worker: {ing['ray_2_vs_ray_1']}x (target >= 1.7); ray 2 / local 2: "
          f"{ing['ray_2_vs_local_2']} (target <= 1.10); one file alone: "
          f"{r['one_file_peak_rss_mib']} MiB")
    print(f"sweep of {sw['cases']} cases x {sw['case_seconds']:g} s: serial "
          f"{sw['serial']['wall_s']} s, local 2 {sw['local_2']['wall_s']} s, ray 2 "
          f"{sw['ray_2']['wall_s']} s: {sw['ray_2_vs_serial']}x (target >= 1.7); identical: "
          f"{sw['identical']}")
    print(f"10 s recording: local {ov['local_s']} s, ray warm {ov['ray_warm_s']} s "
          f"(+{ov['ray_warm_extra_s']} s, target <= 1), ray cold {ov['ray_cold_s']} s "
          f"(+{ov['ray_cold_extra_s']} s)")
    print(f"{r['wall_s']} s in all")


if __name__ == "__main__":
    main()
