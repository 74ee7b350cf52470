"""Benchmark of the trucks' telemetry: many trucks posting at once, the server killed midway.

    python benchmarks/telemetry.py                       # 100 trucks, one batch a second, 60 s
    python benchmarks/telemetry.py --trucks 20 --seconds 20 --json

A fresh ``adt serve --service`` (one site, a ``truck`` token per truck named as the truck)
on 127.0.0.1 and a free port, its home in a temporary folder. Each truck is a thread (the
trucks split over ``--processes`` processes) with its own on-disk buffer and sender
(:class:`adt.sideslip.telemetry_buffer.TelemetryBuffer` and ``TelemetrySender``, what the
truck runs): once a second it writes one report (one segment of a drive of 10 segments) and
posts its pending reports. Halfway through, the server's process group is killed with
SIGKILL and started again; a truck whose post fails keeps its reports and sends them with
the next one. After the run each truck drains its buffer, and the stored reports are read
back through ``GET /v1/telemetry/drives`` (segments per drive) and the service database's
counts: "zero lost" means every (truck, drive, seq) sent is stored exactly once.

Prints the latency of a post (p50, p99, max [ms]), the failed posts (the outage), the
reports the server answered as duplicates (an answer lost to the kill), refused and left,
the check, and the load average beside them (the machine may be shared); ``--json`` prints
the report as JSON instead.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import tempfile
import threading
import time
import urllib.request
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from served import Served, free_port  # benchmarks/served.py: adt serve --service, started

SITE = "quarry"
#: Segments of one drive (the last one is final).
SEGMENTS = 10


def _truck(name: str, token: str, url: str, folder: Path, start: float, offset_s: float,
           seconds: int, out: dict[str, Any]) -> None:
    """One truck: a report a second, posted at once; then its buffer drained."""
    from adt.sideslip.telemetry import DriveTelemetry
    from adt.sideslip.telemetry_buffer import TelemetryBuffer, TelemetrySender

    buf = TelemetryBuffer(folder / name, name)
    sender = TelemetrySender(buf, url, token, timeout_s=10.0)
    lat: list[tuple[float, float]] = []  # (when, latency [s])
    errors: list[str] = []
    sent: dict[str, int] = {}
    acc = dup = ref = 0
    drive: DriveTelemetry | None = None

    def post() -> None:
        nonlocal acc, dup, ref
        while True:
            t0 = time.perf_counter()
            res = sender.send_batch()
            if res.error is not None:
                errors.append(res.error)
                return
            lat.append((time.time(), time.perf_counter() - t0))
            acc, dup, ref = acc + res.accepted, dup + res.duplicates, ref + res.refused
            if res.pending == 0:
                return

    for k in range(seconds):
        wait = start + offset_s + k - time.time()
        if wait > 0:
            time.sleep(wait)
        if drive is None:
            drive = DriveTelemetry(name, buf.new_drive(), SITE, "v1", model_ref=f"site-{SITE}")
        drive.add_motion(1.0, 8.0)
        drive.add_samples([False] * 49 + [True])
        for j in range(10):
            drive.add_label(0.01 + 0.001 * j, prequential=0.005)
        drive.add_lateral_errors([0.05, -0.08, 0.1])
        final = drive.seq == SEGMENTS - 1 or k == seconds - 1
        buf.add(drive.report(final=final))
        sent[drive.drive] = drive.seq  # reports of this drive so far
        if final:
            drive = None
        post()
    deadline = time.time() + 120
    while len(buf) and time.time() < deadline:
        post()
        if len(buf):
            time.sleep(0.5)
    sender.close()
    out.update(latencies_s=lat, errors=errors, sent=sent, accepted=acc, duplicates=dup,
               refused=ref, left=len(buf))


def _worker(trucks: list[tuple[str, str]], url: str, folder: str, start: float,
            seconds: int, n_all: int, first: int) -> dict[str, Any]:
    """Trucks ``trucks`` (name, token) as threads of this process; their figures."""
    outs: dict[str, dict[str, Any]] = {name: {} for name, _ in trucks}
    threads = [threading.Thread(target=_truck, args=(
        name, token, url, Path(folder), start, (first + i) / n_all, seconds, outs[name]))
        for i, (name, token) in enumerate(trucks)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return outs


def _cpu_s(pgid: int) -> float:
    """CPU time [s] used so far by the processes of process group ``pgid``."""
    total = 0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid:  # pgrp; then utime, stime at 11, 12
            total += int(fields[11]) + int(fields[12])
    return total / os.sysconf("SC_CLK_TCK")


def _get(url: str, token: str) -> Any:
    req = urllib.request.Request(url, headers={"Authorization": f"Bearer {token}"})
    with urllib.request.urlopen(req, timeout=30) as res:
        return json.loads(res.read())


def _percentile(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))] if s else float("nan")


def run(trucks: int, seconds: int, processes: int) -> dict[str, Any]:
    """The benchmark; its report."""
    from adt.registry.tokens import add_token
    from adt.service.telemetry import TelemetryStore

    with tempfile.TemporaryDirectory(prefix="adt-telemetry-bench-") as tmp:
        root = Path(tmp)
        home = root / "home"
        (home / "sites").mkdir(parents=True)
        (home / "sites" / f"{SITE}.toml").write_text(
            f'extends = "default"\nname = "{SITE}"\n')
        tokens = root / "tokens.json"
        names = [f"T{i:03d}" for i in range(trucks)]
        fleet = [(n, add_token(tokens, n, "truck")) for n in names]
        reader = add_token(tokens, "bench", "read")
        served = Served(home, tokens, free_port(), workers=1)
        per = [fleet[i::processes] for i in range(processes)]
        order = [n for chunk in per for n, _ in chunk]
        start = time.time() + 5.0  # the processes' start
        kill_at = start + seconds / 2.0
        load: list[float] = []
        outage_s = 0.0
        back_at = kill_at
        cpu_s = _cpu_s(served.proc.pid)  # its start, not the posts
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(processes, mp_context=ctx) as pool:
            firsts = [sum(len(c) for c in per[:i]) for i in range(processes)]
            futs = [pool.submit(_worker, chunk, served.url, str(root / "trucks"), start,
                                seconds, trucks, firsts[i])
                    for i, chunk in enumerate(per) if chunk]
            killed = False
            while not all(f.done() for f in futs):
                if not killed and time.time() >= kill_at:
                    cpu_s = _cpu_s(served.proc.pid) - cpu_s
                    t0 = time.perf_counter()
                    served.restart()
                    outage_s = time.perf_counter() - t0
                    back_at = time.time()
                    cpu_s -= _cpu_s(served.proc.pid)  # its start, not the posts
                    killed = True
                if start <= time.time() <= start + seconds:
                    load.append(os.getloadavg()[0])
                time.sleep(0.2)
            outs: dict[str, dict[str, Any]] = {}
            for f in futs:
                outs.update(f.result())
        assert sorted(order) == sorted(outs)
        # read back: segments per drive through the API, reports in the database
        stored: dict[tuple[str, str], int] = {}
        for n in names:
            doc = _get(f"{served.url}/v1/telemetry/drives?truck={n}&limit=10000", reader)
            for d in doc["drives"]:
                stored[(d["truck"], d["drive"])] = int(d["segments"])
        cpu_s += _cpu_s(served.proc.pid)
        served.stop()
        counts = TelemetryStore(home / "service" / "service.sqlite3").counts()
    sent = {(n, drv): k for n, o in outs.items() for drv, k in o["sent"].items()}
    total = sum(sent.values())
    missing = sum(max(0, k - stored.get(key, 0)) for key, k in sent.items())
    extra = (sum(max(0, v - sent.get(key, 0)) for key, v in stored.items())
             + max(0, counts["reports"] - total))
    timed = [x for o in outs.values() for x in o["latencies_s"]]
    lat = [x for _, x in timed]
    steady = [x for t, x in timed if t < kill_at or t > back_at + 10.0]
    errors = [e for o in outs.values() for e in o["errors"]]
    return {
        "trucks": trucks, "seconds": seconds, "processes": processes,
        "posts": len(lat) + len(errors), "posts_ok": len(lat), "posts_failed": len(errors),
        "failure_sample": sorted(set(errors))[:3],
        "latency_ms": {"p50": round(1000 * _percentile(lat, 0.50), 1),
                       "p99": round(1000 * _percentile(lat, 0.99), 1),
                       "max": round(1000 * max(lat, default=float("nan")), 1)},
        "latency_steady_ms": {"p50": round(1000 * _percentile(steady, 0.50), 1),
                              "p99": round(1000 * _percentile(steady, 0.99), 1),
                              "posts": len(steady)},
        "server_cpu_ms_per_post": round(1000 * cpu_s / max(1, len(lat)), 2),
        "reports_sent": total, "reports_stored": counts["reports"],
        "drives_sent": len(sent), "drives_stored": counts["drives"],
        "accepted": sum(o["accepted"] for o in outs.values()),
        "duplicates": sum(o["duplicates"] for o in outs.values()),
        "refused": sum(o["refused"] for o in outs.values()),
        "left_on_trucks": sum(o["left"] for o in outs.values()),
        "missing": missing, "extra": extra,
        "zero_lost": missing == 0 and extra == 0 and counts["reports"] == total,
        "restart_s": round(outage_s, 2),
        "load_avg_1min": {"mean": round(sum(load) / len(load), 2) if load else None,
                          "max": round(max(load), 2) if load else None,
                          "end": round(os.getloadavg()[0], 2)},
        "cpus": os.cpu_count(),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trucks", type=int, default=100, help="trucks posting at once")
    ap.add_argument("--seconds", type=int, default=60, help="how long each posts [s]")
    ap.add_argument("--processes", type=int, default=4, help="processes the trucks split over")
    ap.add_argument("--json", action="store_true", help="print the report as JSON")
    ns = ap.parse_args()
    if ns.trucks < 1 or ns.seconds < 2 or ns.processes < 1:
        ap.error("--trucks >= 1, --seconds >= 2 and --processes >= 1")
    r = run(ns.trucks, ns.seconds, min(ns.processes, ns.trucks))
    if ns.json:
        print(json.dumps(r, indent=1))
    else:
        la = r["load_avg_1min"]
        print(f"{r['trucks']} trucks x {r['seconds']} s, one batch a second, SIGKILL + "
              f"restart at {r['seconds'] / 2:g} s (back in {r['restart_s']} s)")
        print(f"posts           {r['posts']} ({r['posts_failed']} failed: the outage)")
        print(f"latency of a post  p50 {r['latency_ms']['p50']} ms, p99 "
              f"{r['latency_ms']['p99']} ms, max {r['latency_ms']['max']} ms")
        st = r["latency_steady_ms"]
        print(f"  away from the restart (before the kill, from 10 s after it is back): p50 "
              f"{st['p50']} ms, p99 {st['p99']} ms over {st['posts']} posts")
        print(f"server CPU      {r['server_cpu_ms_per_post']} ms per post (its starts not "
              "counted)")
        print(f"reports         sent {r['reports_sent']}, stored {r['reports_stored']}, "
              f"duplicates answered {r['duplicates']}, refused {r['refused']}, left on "
              f"trucks {r['left_on_trucks']}")
        print(f"zero lost       {'yes' if r['zero_lost'] else 'NO'} (missing {r['missing']}, "
              f"stored twice {r['extra']})")
        print(f"load average    1 min: mean {la['mean']}, max {la['max']} during the run, "
              f"{la['end']} at its end ({r['cpus']} cores)")
    if not r["zero_lost"]:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
