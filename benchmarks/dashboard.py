"""The web UI's target: every page rendered by the server in under 300 ms for a registry of
500 versions and a service of 10 000 jobs (and 4000 drives' telemetry of 40 trucks).

Builds a workspace fast (the registry through ``LocalRegistry.register`` with tiny kernel
data; the service's jobs, their logs, recordings and events written straight into its
SQLite database, as finished jobs so that the service runs none), starts ``adt serve
--service`` on it (its own process, 127.0.0.1, a free port), and times each page: one
keep-alive client, ``--warmup`` requests then ``--repeat`` timed ones, median and p99 of the
time to the last byte [ms]. The peer is the JSON API's answer of the same data where there
is one (the ratio: page / API).

    python benchmarks/dashboard.py [--versions 500] [--jobs 10000] [--trucks 40]
        [--drives 100] [--repeat 40]
"""

from __future__ import annotations

import argparse
import http.client
import json
import random
import shutil
import tempfile
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
from served import Served, free_port  # benchmarks/served.py: adt serve --service, started

from adt.registry import LocalRegistry, ModelMetadata
from adt.service.db import ServiceDb
from adt.service.rollouts import RolloutStore
from adt.service.telemetry import TelemetryStore, parse_report
from adt.sideslip.kernel_format import encode
from adt.sideslip.telemetry import DriveTelemetry

TARGET_MS = 300.0
SITES = ("quarry-a", "quarry-b", "pit-3", "north", "mud")


def kernel_files(seed: int) -> dict[str, bytes]:
    """Kernel data of an exact GP on 4 points (tiny, but what a truck could load)."""
    rng = np.random.default_rng(seed)
    n = 4
    arrays = {"support": rng.uniform(-1, 1, (n, 3)), "weights": rng.normal(0, 0.05, n),
              "mean": np.array(0.0), "length_scales": np.ones(3),
              "signal_variance": np.array(1.0), "noise_variance": np.array(1e-3),
              "input_offset": np.zeros(3), "input_scale": np.ones(3),
              "var_neg": np.tril(rng.normal(size=(n, n))), "var_pos": np.zeros((0, n)),
              "box_min": -np.ones(3), "box_max": np.ones(3)}
    return encode(arrays, {"sideslip_lag_s": 0.3})


def metrics(rng: random.Random) -> dict[str, float]:
    mae = rng.uniform(0.02, 0.2)
    return {"alpha_mae_deg": mae, "alpha_median_deg": 0.7 * mae, "alpha_p95_deg": 2.5 * mae,
            "alpha_max_deg": 6 * mae, "alpha_small_mae_deg": mae, "vy_err_mean_pct": 8.0,
            "vy_err_max_pct": 40.0, "calibration_95": 0.95, "outside_domain_share": 0.01,
            "zero_alpha_mae_deg": 0.6}


def closed_loop(rng: random.Random) -> dict[str, Any]:
    return {"lat_err_rms_m": rng.uniform(0.003, 0.01), "lat_err_mean_m": 0.002,
            "lat_err_max_m": 0.03, "completed": True}


def build_registry(root: Path, n: int) -> LocalRegistry:
    """``n`` versions over :data:`SITES`, every fifth a retrain's candidate with its gate's
    comparison; production and each site's alias moved along, a canary for two sites."""
    reg = LocalRegistry(root)
    rng = random.Random(0)
    files = [kernel_files(s) for s in range(8)]
    for k in range(1, n + 1):
        site = SITES[k % len(SITES)]
        extra: dict[str, Any] = {"settings": {"method": "exact", "max_points": 500 + k,
                                              "seed": 0, "hyperparameters": "paper"},
                                 "training_key": f"{k:064x}"}
        if k % 5 == 0:
            extra["retrain"] = {"promoted": k % 10 == 0, "reason": "gate figures",
                                "margin_pct": 2.0, "baseline": f"v{k - 1}", "comparison": {
                                    "candidate": {**metrics(rng), **closed_loop(rng)},
                                    "incumbent": {**metrics(rng), **closed_loop(rng)}}}
        meta = ModelMetadata(
            dataset_ids=[f"ds-{rng.getrandbits(64):016x}" for _ in range(3)], site=site,
            method="exact" if k % 3 else "sparse", labels="truth" if k % 2 else "ekf",
            validation_metrics=metrics(rng), parent_version=k - 1 if k > 1 else None,
            description=f"{site} model {k}", tags={"stage": rng.choice(["ci", "canary", "prod"])},
            extra=extra, git_commit=None)
        reg.register(files[k % len(files)], meta, who="bench")
        if k % 10 == 0:
            reg.set_alias(f"v{k}", "production", who="lead")
        if k % 4 == 0:
            reg.set_alias(f"v{k}", f"site-{site}", who=f"adt service (job {k})")
        if k % 7 == 0 and site in SITES[:2]:
            reg.set_alias(f"v{k}", f"site-{site}-canary", who="lead")
    return reg


def build_service(home: Path, jobs: int) -> int:
    """``jobs`` finished jobs (4 ingests to 1 retrain) with recordings, logs and events,
    written in one transaction; the id of the last."""
    db = ServiceDb(home / "service" / "service.sqlite3")
    rng = random.Random(1)
    t0 = datetime(2026, 11, 1, tzinfo=UTC)
    job_rows, logs, events, recs = [], [], [], []
    for k in range(1, jobs + 1):
        site = SITES[(k // 5) % len(SITES)]  # each site: 4 ingests, then a retrain
        created = t0 + timedelta(minutes=3 * k)
        started, finished = created + timedelta(seconds=5), created + timedelta(seconds=65)
        if k % 5:
            sha = f"{rng.getrandbits(256):064x}"
            rec = f"rec-{sha[:16]}"
            ds = f"ds-{rng.getrandbits(64):016x}"
            failed = k % 23 == 0
            state = "failed" if failed else "succeeded"
            outputs = {} if failed else {"dataset": ds, "created": True, "rows": 20_000,
                                         "minutes": 33.3, "quality": "ok", "reason": None,
                                         "warnings": []}
            recs.append((rec, sha, site, f"drive-{k}.mcap", "file", 1 << 27, "push",
                         "rejected" if failed else "accepted", created.isoformat(), "depot",
                         None if failed else ds, "implausible wheel speed" if failed else None,
                         str(home / "service" / "recordings" / sha)))
            row = ("ingest", site, state, 1, json.dumps({"recording": rec}),
                   json.dumps(outputs), "implausible wheel speed" if failed else None,
                   created.isoformat(), started.isoformat(), finished.isoformat(), "depot",
                   f"ingest:{rec}")
            events.append(("recording.rejected" if failed else "recording.accepted",
                           finished.isoformat(), site, json.dumps({"recording": rec})))
        else:
            version = f"v{1 + k % 500}"
            outputs = {"version": version, "promoted": k % 10 == 0, "reason": "gate figures",
                       "alias": f"site-{site}", "baseline": "v1", "metrics": {
                           "candidate": {**metrics(rng), **closed_loop(rng)},
                           "incumbent": {**metrics(rng), **closed_loop(rng)}}}
            row = ("retrain", site, "succeeded", 1, json.dumps(
                {"datasets": [f"ds-{rng.getrandbits(64):016x}" for _ in range(4)],
                 "policy": {"min_new_minutes": 90.0, "datasets": "all", "track": "haul-road",
                            "laps": 1.0, "margin_pct": 2.0, "promote": True},
                 "trigger": "policy", "minutes": 133.2}), json.dumps(outputs), None,
                created.isoformat(), started.isoformat(), finished.isoformat(),
                "adt service (policy)", None)
            events.append(("retrain.decided", finished.isoformat(), site,
                           json.dumps({"job": k, "version": version})))
        job_rows.append(row)
        for n, line in enumerate(("attempt 1: started on the local executor", "working",
                                  "done")):
            logs.append((k, n, started.isoformat(), line))
    import sqlite3

    conn = sqlite3.connect(db.path)
    with conn:
        conn.executemany(
            "INSERT INTO jobs (kind, site, state, attempts, inputs, outputs, error, "
            "created_at, started_at, finished_at, who, key) VALUES "
            "(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", job_rows)
        conn.executemany("INSERT INTO job_log (job, n, at, line) VALUES (?, ?, ?, ?)", logs)
        conn.executemany("INSERT INTO events (kind, at, site, subject) VALUES (?, ?, ?, ?)",
                         events)
        conn.executemany(
            "INSERT INTO recordings (id, sha256, site, name, kind, size, source, state, "
            "received_at, who, dataset, reason, path) VALUES "
            "(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", recs)
    conn.close()
    (home / "sites").mkdir(parents=True, exist_ok=True)
    for site in SITES:
        (home / "sites" / f"{site}.toml").write_text(
            f'extends = "default"\nname = "{site}"\n[retraining]\nmin_new_minutes = 500000\n')
    return jobs


def build_fleet(home: Path, trucks: int, drives: int) -> int:
    """``drives`` ended drives of each of ``trucks`` trucks (reports made by the truck's
    :class:`DriveTelemetry`, stored by the service's :class:`TelemetryStore`), spread over
    the last weeks; an active rollout at the first site, a stopped one at the second. The
    number of drives."""
    db = home / "service" / "service.sqlite3"
    store = TelemetryStore(db)
    rng = random.Random(2)
    t0 = datetime(2026, 11, 1, tzinfo=UTC)
    reports = []
    for k in range(trucks):
        truck, site = f"truck-{k:03d}", SITES[k % len(SITES)]
        for n in range(drives):
            t = DriveTelemetry(truck, f"d{n:06d}", site, f"v{4 + 20 * (k % len(SITES))}",
                               model_ref=f"site-{site}")
            t.add_motion(900.0, 6000.0)
            t.add_samples([rng.random() < 0.03 for _ in range(50)])
            for _ in range(20):
                t.add_label(rng.gauss(0.0, 0.015), prequential=rng.gauss(0.0, 0.01))
            t.add_lateral_errors([rng.gauss(0.0, 0.15) for _ in range(10)])
            r = t.report(final=True)
            ended = t0 + timedelta(hours=6 * n + k * 0.1)
            r.update(started_at=(ended - timedelta(minutes=15)).isoformat(),
                     ended_at=ended.isoformat())
            reports.append(parse_report(r))
    for i in range(0, len(reports), 1000):
        store.add(reports[i:i + 1000], who="bench", received_at=t0.isoformat())
    rollouts = RolloutStore(db)
    for site, state in ((SITES[0], None), (SITES[1], "stopped")):
        got, _ = rollouts.start(site=site, alias=f"site-{site}", canary_alias=f"site-{site}-canary",
                              candidate=7, incumbent=4, trucks=["truck-000", "truck-005"],
                              drives=10, metric="discrepancy_rms_rad", margin_pct=5.0,
                              start_telemetry=store.last_id(), job=None, who="lead")
        if state is not None:
            rollouts.end(got.id, "stopped", reason="lead: stopped by an admin", figures={},
                         end_telemetry=store.last_id())
    return len(reports)


def timed(conn: http.client.HTTPConnection, path: str, warmup: int, repeat: int
          ) -> tuple[float, float, int]:
    """(median, p99) [ms] of GET ``path`` and the body's size [bytes]."""
    out = []
    size = 0
    for k in range(warmup + repeat):
        t = time.perf_counter()
        conn.request("GET", path)
        ans = conn.getresponse()
        body = ans.read()
        ms = (time.perf_counter() - t) * 1000.0
        if ans.status not in (200,):
            raise SystemExit(f"{path}: HTTP {ans.status}: {body[:200]!r}")
        if b"cannot be read" in body or b'class="badge failed" title=' in body:
            raise SystemExit(f"{path}: the page shows a site file it cannot read")
        size = len(body)
        if k >= warmup:
            out.append(ms)
    return float(np.median(out)), float(np.percentile(out, 99)), size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--versions", type=int, default=500)
    ap.add_argument("--jobs", type=int, default=10_000)
    ap.add_argument("--trucks", type=int, default=40)
    ap.add_argument("--drives", type=int, default=100, help="ended drives per truck")
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=40)
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="adt-bench-dashboard-"))
    proc = None
    try:
        home = root / "home"
        t = time.perf_counter()
        build_registry(home / "registry", args.versions)
        last = build_service(home, args.jobs)
        drives = build_fleet(home, args.trucks, args.drives)
        print(f"built {args.versions} versions, {args.jobs} jobs and {drives} drives of "
              f"{args.trucks} trucks in "
              f"{time.perf_counter() - t:.1f} s ({root})", flush=True)
        port = free_port()
        proc = Served(home, None, port, workers=1)
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
        mid = args.versions // 2
        pages = [
            ("overview", "/", None),
            ("sites", "/ui/sites", "/v1/sites"),
            ("site", f"/ui/sites/{SITES[0]}", f"/v1/sites/{SITES[0]}"),
            ("models", "/ui/models", "/v1/models"),
            ("models filtered", f"/ui/models?site={SITES[1]}&tag=stage%3Dcanary", "/v1/models"),
            ("models, last page", "/ui/models?page=5", "/v1/models"),
            ("version", f"/ui/models/v{mid}", f"/v1/models/v{mid}"),
            ("compare", f"/ui/compare?a=v{mid - 5}&b=v{mid}", None),
            ("aliases", "/ui/aliases", "/v1/aliases"),
            ("alias history", "/ui/aliases/production", "/v1/aliases/production/history"),
            ("jobs", "/ui/jobs", "/v1/jobs?limit=100"),
            ("jobs failed", "/ui/jobs?state=failed", "/v1/jobs?state=failed&limit=100"),
            ("jobs, older page", f"/ui/jobs?before={last // 2}", None),
            ("job", f"/ui/jobs/{last}", f"/v1/jobs/{last}"),
            ("job poll (JSON)", f"/ui/data/jobs/{last}", f"/v1/jobs/{last}/log"),
            ("events", "/ui/events", "/v1/events?since=0&limit=100"),
            ("trucks", "/ui/trucks", f"/v1/telemetry/drives?limit={min(drives, 5000)}"),
            ("trucks of a site", f"/ui/trucks?site={SITES[0]}",
             f"/v1/telemetry/drives?site={SITES[0]}"),
        ]
        print(f"\nserver-side rendering, {args.versions} versions, {args.jobs} jobs "
              f"(median and p99 of {args.repeat} requests, one keep-alive client; "
              f"target {TARGET_MS:.0f} ms)")
        print(f"{'page':<20} {'path':<44} {'median ms':>9} {'p99 ms':>8} {'KiB':>6} "
              f"{'API ms':>7} {'page/API':>8}  target")
        worst = 0.0
        for name, path, peer in pages:
            med, p99, size = timed(conn, path, args.warmup, args.repeat)
            worst = max(worst, p99)
            api = ratio = ""
            if peer is not None:
                pmed, _, _ = timed(conn, peer, args.warmup, args.repeat)
                api, ratio = f"{pmed:7.1f}", f"{med / pmed:8.2f}"
            verdict = "ok" if p99 < TARGET_MS else "OVER"
            print(f"{name:<20} {path:<44} {med:9.1f} {p99:8.1f} {size / 1024:6.0f} "
                  f"{api:>7} {ratio:>8}  {verdict}", flush=True)
        print(f"\nworst p99: {worst:.1f} ms (target {TARGET_MS:.0f} ms): "
              f"{'met' if worst < TARGET_MS else 'NOT met'}")
    finally:
        if proc is not None:
            proc.stop()
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
