"""Benchmark of the fleet loop: ``adt fleet simulate`` against a fresh ``adt serve --service``.

    python benchmarks/fleet_loop.py            # 6 trucks, sites A,B, 4 days, A soft from day 2
    python benchmarks/fleet_loop.py --quick    # 2 trucks, site A, 3 days of two 10 s drives
    python benchmarks/fleet_loop.py --worse    # also the run with a worse-on-purpose canary

Each run starts the service (``--workers 2``) on a new workspace with an admin token, runs
the simulation with ``--json`` and checks the targets: the drift at A detected on the change's
day, a retrain on that day's recordings, the canary on two thirds of A's trucks from the next
day, ``site-A`` moved by the last day, B's alias never moved after its first model; with
``--worse``: the canary rolled back and no truck outside it ever ran the worse version.
Then A retrained by hand (``adt retrain`` on the datasets of A's final model, a fresh
registry, the service's gate settings) and both models driven on A's last-day drives again:
the ratio of their mean |lateral error|, within 15 % or not.
Prints one row per check and the wall times, then the report as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

from served import ADT, Served, free_port  # benchmarks/served.py: adt serve --service, started

FULL = ["--trucks", "6", "--sites", "A,B", "--days", "4", "--change", "A:soft-ground@2",
        "--seed", "0"]
QUICK = ["--trucks", "2", "--sites", "A", "--days", "3", "--change", "A:soft-ground@2",
         "--seed", "3", "--drives-per-day", "2", "--drive-seconds", "10",
         "--record-seconds", "30", "--bootstrap-seconds", "40", "--gate-laps", "0.05"]


def _serve(root: Path) -> tuple[Served, str]:
    """A fresh service on ``root`` (its log on stderr) and an admin token."""
    tokens = root / "tokens.json"
    got = subprocess.run([*ADT, "tokens", "add", "bench", "--role", "admin", "--tokens",
                          str(tokens), "--json"], check=True, capture_output=True, text=True)
    token = json.loads(got.stdout)["token"]
    (root / "home" / "sites").mkdir(parents=True)
    return Served(root / "home", tokens, free_port(), stderr=None), token


def _simulate(args: list[str], *, by_hand: bool = False
              ) -> tuple[dict[str, Any], float, dict[str, Any] | None]:
    """The simulation's report, its wall time and (``by_hand``) :func:`_by_hand`'s."""
    with tempfile.TemporaryDirectory(prefix="adt-fleet-bench-") as tmp:
        root = Path(tmp)
        served, token = _serve(root)
        url = served.url
        try:
            t0 = time.perf_counter()
            got = subprocess.run([*ADT, "fleet", "simulate", *args, "--registry", url,
                                  "--home", str(root / "home"), "--json"],
                                 env={**os.environ, "ADT_REGISTRY_TOKEN": token},
                                 capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if got.returncode != 0:
                raise SystemExit(f"adt fleet simulate: {got.stderr.strip()}")
            doc = json.loads(got.stdout)
            hand = _by_hand(root, url, token, doc) if by_hand else None
            return doc, wall, hand
        finally:
            served.stop()


def _redrive(doc: dict[str, Any], site: str, registry: str, ref: str, token: str | None,
             sites_dir: Path, folder: Path) -> list[float]:
    """Every drive of ``site``'s trucks on the last day again (same stretches, seeds and
    ground), each truck resolving ``ref`` from ``registry``: their mean |lateral error| [m]."""
    from adt.fleetsim.run import task_seed
    from adt.fleetsim.settings import FleetSettings
    from adt.fleetsim.truck import DriveTask, drive
    from adt.parallel import LocalExecutor

    s = FleetSettings.model_validate(doc["settings"])
    day = s.days
    tasks = [DriveTask(truck=t, site=site, day=day, round=r, ground=s.ground_on(site, day),
                       sites_dir=str(sites_dir), url=registry, token=token,
                       folder=str(folder / t), settings=s, seed=task_seed(s.seed, day, r, i),
                       ref=ref)
             for r in range(1, s.drives_per_day + 1)
             for i, (t, at) in enumerate(doc["trucks"].items()) if at == site]
    with LocalExecutor(2) as ex:
        outs = ex.map(drive, tasks)
    errs = []
    for task, o in zip(tasks, outs, strict=True):
        if o.value is None or o.value.lat_err_mean_m is None:
            raise SystemExit(f"{task.truck}'s drive {task.round} with {ref}: "
                             f"{o.failure.reason if o.failure else 'no lateral error'}")
        errs.append(o.value.lat_err_mean_m)
    return errs


def _by_hand(root: Path, url: str, token: str, doc: dict[str, Any], site: str = "a"
             ) -> dict[str, Any]:
    """The drifting site's model as the service made it (its alias at the end) against one
    retrained by hand (``adt retrain``, a fresh registry, the same datasets and gate
    settings as the service's retrain), both driven on the site's last-day drives."""
    import shutil
    from statistics import fmean

    from adt.fleetsim.settings import FleetSettings
    from adt.registry import open_registry

    s = FleetSettings.model_validate(doc["settings"])
    home = root / "home"
    served = open_registry(url, token=token).resolve(f"site-{site}")
    ids = sorted(served.metadata.dataset_ids)
    hand_home = root / "by-hand"
    shutil.copytree(home / "sites", hand_home / "sites")
    for ds in ids:
        shutil.copytree(home / "datasets" / ds, hand_home / "datasets" / ds)
    env = {k: v for k, v in os.environ.items() if k not in ("ADT_REGISTRY", "ADT_HOME")}
    t0 = time.perf_counter()
    got = subprocess.run([*ADT, "retrain", "--site", site, "--data", *ids, "--margin",
                          str(s.gate_margin_pct), "--track", s.track, "--laps",
                          str(s.gate_laps), "--home", str(hand_home), "--json"],
                         env=env, capture_output=True, text=True)
    if got.returncode != 0:
        raise SystemExit(f"adt retrain by hand: {got.stderr.strip()}")
    retrain_s = time.perf_counter() - t0
    hand_version = json.loads(got.stdout)["version"]
    hand_reg = hand_home / "registry"
    hand = open_registry(str(hand_reg)).resolve(hand_version)
    t0 = time.perf_counter()
    served_err = _redrive(doc, site, url, served.name, token, home / "sites",
                          root / "redrive-served")
    hand_err = _redrive(doc, site, str(hand_reg), hand.name, None, home / "sites",
                        root / "redrive-hand")
    ratio = fmean(served_err) / fmean(hand_err)
    return {"site": site, "served_version": served.name, "hand_version": hand.name,
            "datasets": ids, "same_artifacts": served.files == hand.files,
            "retrain_s": round(retrain_s, 1), "redrive_s": round(time.perf_counter() - t0, 1),
            "drives": len(served_err), "served_lat_err_mean_m": round(fmean(served_err), 4),
            "hand_lat_err_mean_m": round(fmean(hand_err), 4), "ratio": round(ratio, 4),
            "within_15_pct": abs(ratio - 1.0) <= 0.15}


def _first(doc: dict[str, Any], kind: str, site: str = "a") -> dict[str, Any] | None:
    return next((e for e in doc["timeline"] if e["kind"] == kind and e["site"] == site), None)


def _checks(doc: dict[str, Any], change_day: int, days: int) -> list[tuple[str, bool, str]]:
    drift = _first(doc, "drift.detected")
    retrain = _first(doc, "retrain.triggered")
    canary = _first(doc, "rollout.started")
    promoted = _first(doc, "rollout.promoted")
    a_trucks = [t for t, s in doc["trucks"].items() if s == "a"]
    b_moves = [e for e in doc["timeline"] if e["site"] == "b" and e["kind"] == "alias.moved"
               and e["day"] > 0]
    rows = [
        ("drift at A on the change's day", drift is not None and drift["day"] == change_day,
         "-" if drift is None else f"day {drift['day']}: {drift['text']}"),
        ("retrain on that day's recordings", retrain is not None
         and retrain["day"] == change_day and retrain["round"] is None,
         "-" if retrain is None else retrain["text"]),
        ("canary to 2/3 of A's trucks", canary is not None
         and len(canary["subject"]["trucks"]) == max(1, (2 * len(a_trucks)) // 3),
         "-" if canary is None else canary["text"]),
        ("site-A moved by the last day", promoted is not None and promoted["day"] <= days,
         "-" if promoted is None else f"day {promoted['day']}: {promoted['text']}"),
    ]
    if "b" in doc["trucks"].values():
        rows.append(("B's alias never moved after day 0", not b_moves, f"{len(b_moves)} moves"))
    return rows


def _worse_checks(doc: dict[str, Any]) -> list[tuple[str, bool, str]]:
    worse = doc["worse_version"]
    back = _first(doc, "rollout.rolled_back")
    outside = [d for d in doc["drives"] if d["version"] == worse
               and d["truck"] not in doc["canary_trucks"][d["site"]]]
    return [("worse canary rolled back", back is not None, "-" if back is None else back["text"]),
            ("no truck outside the canary ran it", worse is not None and not outside,
             f"{len(outside)} drives outside")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the tiny fleet of the tests")
    ap.add_argument("--worse", action="store_true", help="also a worse-on-purpose canary")
    ns = ap.parse_args()
    args = QUICK if ns.quick else FULL
    days = int(args[args.index("--days") + 1])
    change_day = int(args[args.index("--change") + 1].rsplit("@", 1)[1])
    report: dict[str, Any] = {"args": args}
    doc, wall, hand = _simulate(args, by_hand=True)
    checks = _checks(doc, change_day, days)
    if hand is not None:
        last = next((r for r in doc["table"] if r["site"] == hand["site"]
                     and r["day"] == days), None)
        checks.append((
            "A's last day within 15 % of by hand", hand["within_15_pct"],
            f"{hand['served_version']} {hand['served_lat_err_mean_m']} m vs by hand "
            f"{hand['hand_version']} {hand['hand_lat_err_mean_m']} m mean |lateral error| "
            f"over {hand['drives']} drives: ratio {hand['ratio']} (same artifacts: "
            f"{hand['same_artifacts']}; the fleet's own day {days}: "
            f"{None if last is None else last['lat_err_mean_m']} m)"))
        report["by_hand"] = hand
    report.update(wall_s=round(wall, 1), table=doc["table"], aliases=doc["aliases"])
    if ns.worse:
        worse_doc, worse_wall, _ = _simulate([*args, "--worse-candidate"])
        checks += _worse_checks(worse_doc)
        report["worse_wall_s"] = round(worse_wall, 1)
    truck_days = int(args[args.index("--trucks") + 1]) * days
    print(f"{'check':<38} {'ok':<4} figures")
    for name, ok, text in checks:
        print(f"{name:<38} {'yes' if ok else 'NO':<4} {text}")
    print(f"wall time {wall:.0f} s ({wall / truck_days:.1f} s per truck-day)")
    report["checks"] = [{"check": n, "ok": ok, "figures": t} for n, ok, t in checks]
    print(json.dumps(report, indent=1))
    if not all(ok for _, ok, _ in checks):
        raise SystemExit(1)


if __name__ == "__main__":
    main()
