"""Benchmark of ``adt ingest``: a simulated hour (MCAP and BLF), seconds, x real time, RSS.

    python benchmarks/ingest.py                 # one hour of haul-road
    python benchmarks/ingest.py --minutes 5     # a short run
    python benchmarks/ingest.py --copies 4      # memory over 4 copies ingested in one run

Each measurement runs in a fresh process (its own peak RSS). The whole command is timed as
the user runs it (``adt ingest FILE --json``, start-up included) for the MCAP and the BLF
recording, and in-process the same ingestion of N copies of each reports the RSS after each
file: it must not grow. Prints a table, then the whole report as JSON.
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
from typing import Any

_ADT = str(Path(sys.executable).with_name("adt"))


def _rss_mib() -> float:
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def _peak_mib() -> float:
    """This process's peak RSS (VmHWM: unlike ru_maxrss, not inherited from the parent
    across fork + exec)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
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
    from adt.pipeline.ingestion import ingest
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
    report: dict[str, Any] = {"recording_s": duration, "track": args.track}
    with tempfile.TemporaryDirectory() as tmp:
        made: dict[str, Path] = {}
        for kind, f in files.items():
            res, made[kind] = _cli(f, Path(tmp) / kind)
            res["x_real_time"] = round(duration / res["seconds"], 1)
            report[f"adt_ingest_{kind}"] = res
        for kind in files:
            report[f"accuracy_{kind}"] = accuracy(made["mcap"], made[kind])
        for kind, f in files.items():
            copies = []
            for k in range(args.copies):
                c = Path(tmp) / f"copy{k}{f.suffix}"  # distinct paths, same bytes
                shutil.copyfile(f, c)
                copies.append(str(c))
            proc = subprocess.run(
                [sys.executable, __file__, "--child", *copies,
                 "--out-root", str(Path(tmp) / f"many-{kind}")],
                check=True, capture_output=True, text=True,
            )
            report[f"copies_in_one_run_{kind}"] = json.loads(proc.stdout.strip().splitlines()[-1])
            for name in copies:
                Path(name).unlink()
    print_table(report, list(files), args.copies)
    print(json.dumps(report, indent=2))


def print_table(report: dict[str, Any], kinds: list[str], copies: int) -> None:
    """The report as a plain-text table."""
    minutes = float(report["recording_s"]) / 60.0
    print(f"adt ingest, {minutes:g} min of {report['track']} (one file, fresh process)")
    print(f"{'input':<6} {'seconds':>8} {'x real time':>12} {'peak RSS MiB':>13} {'rows':>8}"
          f" {'alpha RMSE deg':>15} {'phi RMSE deg':>13} {'vx RMSE m/s':>12}")
    for kind in kinds:
        r, a = report[f"adt_ingest_{kind}"], report[f"accuracy_{kind}"]
        print(f"{kind:<6} {r['seconds']:8.2f} {r['x_real_time']:12.1f} {r['peak_rss_mib']:13.1f}"
              f" {int(r['rows']):8d} {a['alpha_rmse_deg']:15.4f} {a['phi_rmse_deg']:13.4f}"
              f" {a['vx_rmse_m_s']:12.4f}")
    print(f"\n{copies} copies ingested in one process (each its own dataset)")
    print(f"{'input':<6} {'seconds':>8} {'peak RSS MiB':>13}  RSS after each file MiB")
    for kind in kinds:
        c = report[f"copies_in_one_run_{kind}"]
        after = ", ".join(f"{v:.0f}" for v in c["rss_after_each_mib"])
        print(f"{kind:<6} {c['seconds']:8.2f} {c['peak_rss_mib']:13.1f}  {after}")
    print()


if __name__ == "__main__":
    main()
