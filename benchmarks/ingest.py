"""Benchmark of ``adt ingest``: a simulated hour (MCAP and BLF), seconds, x real time, RSS.

    python benchmarks/ingest.py                 # one hour of haul-road
    python benchmarks/ingest.py --minutes 5     # a short run
    python benchmarks/ingest.py --copies 4      # memory over 4 copies ingested in one run

Each measurement runs in a fresh process (its own peak RSS). The whole command is timed as
the user runs it (``adt ingest FILE --json``, start-up included), and in-process the same
ingestion of N copies of the MCAP reports the RSS after each file: it must not grow.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_ADT = str(Path(sys.executable).with_name("adt"))


def _rss_mib() -> float:
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def _peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def make_recording(folder: Path, minutes: float, track: str, bus_load: float) -> dict[str, Path]:
    """Simulate (or reuse) the drive as MCAP and BLF in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    stem = f"{track}-{minutes:g}min"
    mcap, blf = folder / f"{stem}.mcap", folder / f"{stem}.blf"
    if not (mcap.exists() and blf.exists()):
        subprocess.run(
            [_ADT, "simulate", "--track", track, "--duration", str(minutes * 60), "--seed", "3",
             "--out", str(mcap), "--can-log", str(blf), "--bus-load", str(bus_load), "--quiet"],
            check=True,
        )
    return {"mcap": mcap, "blf": blf}


def child(files: list[str], out_root: str) -> None:
    """In-process ingestion of each file as its own dataset; RSS after each (JSON line)."""
    from adt.pipeline.ingest import ingest
    from adt.pipeline.site import load_site

    site = load_site()
    rss = []
    t0 = time.perf_counter()
    for k, f in enumerate(files):
        res = ingest([f], site, out=Path(out_root) / f"d{k}")
        if res.rejected:
            raise SystemExit(f"rejected: {res.rejected[0].reason}")
        rss.append(round(_rss_mib(), 1))
    print(json.dumps({"seconds": time.perf_counter() - t0, "rss_after_each_mib": rss,
                      "peak_rss_mib": round(_peak_mib(), 1)}))


def accuracy(mcap_ds: Path, other_ds: Path) -> dict[str, float]:
    """RMSE of alpha [deg], phi [deg], vx [m/s] against the MCAP's /truth/state, for the
    dataset ``other_ds`` (its rows matched to the MCAP dataset's by time)."""
    import numpy as np

    from adt.pipeline.dataset import load_dataset

    ref, ds = load_dataset(mcap_ds), load_dataset(other_ds)
    k_ref = np.round(ref.column("t") * 1000).astype(np.int64)
    k = np.round(ds.column("t") * 1000).astype(np.int64)
    _, i_ref, i = np.intersect1d(k_ref, k, return_indices=True)

    def rmse(name: str, scale: float) -> float:
        err = ds.column(name)[i] - ref.column(f"truth_{name}")[i_ref]
        return round(float(np.sqrt(np.mean(err**2))) * scale, 4)

    deg = 180.0 / np.pi
    return {"alpha_rmse_deg": rmse("alpha", deg), "phi_rmse_deg": rmse("phi", deg),
            "vx_rmse_m_s": rmse("vx", 1.0), "rows_compared": int(i.size)}


def _cli(file: Path, home: Path) -> tuple[dict[str, float], Path]:
    t0 = time.perf_counter()
    proc = subprocess.run(
        ["/usr/bin/time", "-f", "%M", _ADT, "ingest", str(file), "--home", str(home), "--json"],
        check=True, capture_output=True, text=True,
    )
    wall = time.perf_counter() - t0
    peak_kib = float(proc.stderr.strip().splitlines()[-1])
    doc = json.loads(proc.stdout)
    return ({"seconds": round(wall, 2), "peak_rss_mib": round(peak_kib / 1024, 1),
             "rows": doc["rows"]}, Path(doc["dataset"]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--track", default="haul-road")
    ap.add_argument("--bus-load", type=float, default=1500.0, help="CAN frames/s in all")
    ap.add_argument("--copies", type=int, default=3, help="files in the memory-growth run")
    ap.add_argument("--workdir", type=Path, default=Path(tempfile.gettempdir()) / "adt-bench")
    ap.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    ap.add_argument("--out-root", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child, args.out_root)
        return
    files = make_recording(args.workdir, args.minutes, args.track, args.bus_load)
    duration = args.minutes * 60.0
    report: dict[str, object] = {"recording_s": duration, "track": args.track}
    with tempfile.TemporaryDirectory() as tmp:
        made: dict[str, Path] = {}
        for kind, f in files.items():
            res, made[kind] = _cli(f, Path(tmp) / kind)
            res["x_real_time"] = round(duration / res["seconds"], 1)
            report[f"adt_ingest_{kind}"] = res
        for kind in files:
            report[f"accuracy_{kind}"] = accuracy(made["mcap"], made[kind])
        copies = []
        for k in range(args.copies):
            c = Path(tmp) / f"copy{k}.mcap"  # distinct paths, same bytes
            shutil.copyfile(files["mcap"], c)
            copies.append(str(c))
        proc = subprocess.run(
            [sys.executable, __file__, "--child", *copies, "--out-root", str(Path(tmp) / "many")],
            check=True, capture_output=True, text=True,
        )
        report["copies_in_one_run"] = json.loads(proc.stdout.strip().splitlines()[-1])
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
