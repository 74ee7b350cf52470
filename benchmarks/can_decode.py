"""CAN decoding speed: python-can + cantools per frame vs adt's fast BLF reader + numpy.

Writes a simulated-like BLF log (all sensor messages at their rates, smooth synthetic
signals, background J1939 traffic to about 1500 frames/s), then times, in one run:

- python-can's BLFReader alone vs ``read_blf_fast`` alone;
- the reference chain (BLFReader, then cantools ``decode_message`` for every frame the DBC
  knows, matched by PGN) vs ``read_blf_fast`` + ``decode_frames`` (the site's 9 signals,
  and every DBC signal), and vs ``decode_can_log`` (what ``adt ingest`` runs: the file read
  and decoded block by block, only the decoded signals kept);
- then, each in a fresh process, the peak RSS of decoding the 9 site signals whole-file
  (``read_blf_fast`` + ``decode_frames``) and streamed (``decode_can_log``).

Usage: ``python benchmarks/can_decode.py [--minutes 60] [--bus-load 1500] [--keep F.blf]``
(``--keep`` reuses an existing file of that name instead of writing it again).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np
from cantools.database.can import Database
from numpy.typing import NDArray

from adt.pipeline.can import (
    MessageMatcher,
    decode_all_signals,
    decode_can_log_report,
    decode_frames,
    load_dbc,
    read_blf_fast,
)
from adt.simulator import write_can_log

SITE_SIGNALS = [
    "WheelBasedVehicleSpeed",
    "YawRate",
    "ArticulationAngle",
    "ArticulationRate",
    "Latitude",
    "Longitude",
    "Heading",
    "VelEast",
    "VelNorth",
]


@dataclass(frozen=True)
class Stream:
    topic: str
    t: NDArray[np.float64]
    fields: dict[str, NDArray[np.float64]] = field(default_factory=dict)


def synthetic_streams(duration: float) -> list[Stream]:
    """Smooth synthetic sensor streams at the rates of docs/interfaces.md [SI]."""

    def at(rate: float) -> NDArray[np.float64]:
        return np.arange(0.0, duration, 1.0 / rate)

    t50, t100, t10 = at(50), at(100), at(10)
    heading = 0.02 * t10
    return [
        Stream("/wheel_speed", t50, {"speed": 4.5 + 0.5 * np.sin(t50 / 30.0)}),
        Stream("/imu/yaw_rate", t100, {"yaw_rate": 0.2 * np.sin(t100 / 15.0)}),
        Stream("/articulation", t50, {"angle": 0.6 * np.sin(t50 / 15.0)}),
        Stream(
            "/gnss/fix",
            t10,
            {
                "latitude": -23.5 + 2e-6 * np.sin(t10 / 50.0),
                "longitude": 133.1 + 2e-6 * np.cos(t10 / 50.0),
            },
        ),
        Stream("/gnss/heading", t10, {"heading": np.mod(heading + np.pi, 2 * np.pi) - np.pi}),
        Stream(
            "/gnss/velocity",
            t10,
            {"v_east": 4.5 * np.cos(heading), "v_north": 4.5 * np.sin(heading)},
        ),
    ]


def timed(fn: Callable[[], int]) -> tuple[float, int]:
    start = time.perf_counter()
    count = fn()
    return time.perf_counter() - start, count


def python_can_read(path: Path) -> int:
    with can.BLFReader(path) as reader:
        return sum(1 for _ in reader)


def reference_chain(path: Path) -> int:
    """python-can reader, then cantools decode_message for each frame the DBC knows."""
    db = load_dbc()
    matcher = MessageMatcher(db)
    cache: dict[tuple[int, bool], int | None] = {}
    decode = db.decode_message
    n = 0
    with can.BLFReader(path) as reader:
        for msg in reader:
            n += 1
            key = (msg.arbitration_id, msg.is_extended_id)
            if key not in cache:
                cache[key] = matcher.reference_frame_id(*key)
            frame_id = cache[key]
            if frame_id is not None and not msg.is_error_frame and not msg.is_remote_frame:
                decode(frame_id, bytes(msg.data), decode_choices=False)
    return n


def ours_site(path: Path, db: Database) -> int:
    frames = read_blf_fast(path)
    decode_frames(frames, db, SITE_SIGNALS)
    return len(frames)


def ours_streamed(path: Path, db: Database, signals: list[str]) -> int:
    return decode_can_log_report(path, db, signals).quality.frames_read


def _peak_mib() -> float:
    """This process's peak RSS (VmHWM: unlike ru_maxrss, not inherited from the parent
    across fork + exec)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def child_memory(mode: str, path: Path) -> None:
    """Decode the site signals one way; print seconds and peak RSS (JSON line)."""
    db = load_dbc()
    start = time.perf_counter()
    if mode == "whole":
        ours_site(path, db)
    else:
        ours_streamed(path, db, SITE_SIGNALS)
    seconds = time.perf_counter() - start
    peak = _peak_mib()
    print(json.dumps({"seconds": seconds, "peak_rss_mib": peak}))


def memory_rows(path: Path) -> list[tuple[str, dict[str, float]]]:
    rows = []
    for mode, name in (
        ("whole", "read_blf_fast + decode_frames (whole file)"),
        ("streamed", "decode_can_log (streamed blocks)"),
    ):
        proc = subprocess.run(
            [sys.executable, __file__, "--child-memory", mode, str(path)],
            check=True,
            capture_output=True,
            text=True,
        )
        rows.append((name, json.loads(proc.stdout.strip().splitlines()[-1])))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--bus-load", type=float, default=1500.0, help="frames/s in all")
    parser.add_argument(
        "--keep", type=Path, default=None, help="write the BLF here and keep it (or reuse it)"
    )
    parser.add_argument("--child-memory", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child_memory:
        child_memory(args.child_memory[0], Path(args.child_memory[1]))
        return

    with tempfile.TemporaryDirectory() as tmp:
        path = args.keep or Path(tmp) / "bench.blf"
        duration = 60.0 * args.minutes
        if args.keep and path.exists():
            t_write, frames = 0.0, len(read_blf_fast(path))
            how = "reused"
        else:
            t_write, frames = timed(
                lambda: write_can_log(
                    path, synthetic_streams(duration), bus_load=args.bus_load, seed=0
                )
            )
            how = f"written in {t_write:.1f} s"
        size_mb = path.stat().st_size / 1e6
        print(
            f"log: {frames} frames, {duration:.0f} s, {frames / duration:.0f} frames/s, "
            f"{size_mb:.1f} MB, {how}"
        )
        db = load_dbc()
        all_names = [
            f"{m.name}.{sig.name}"
            for m in db.messages
            if not m.is_multiplexed()
            for sig in m.signals
        ]

        rows = [
            ("python-can BLFReader (read only)", timed(lambda: python_can_read(path))),
            ("adt read_blf_fast (read only)", timed(lambda: len(read_blf_fast(path)))),
            ("chain: python-can + cantools decode_message", timed(lambda: reference_chain(path))),
            (
                "adt: read_blf_fast + decode_frames (9 site signals)",
                timed(lambda: ours_site(path, db)),
            ),
            (
                "adt: read_blf_fast + decode_all_signals (70 signals)",
                timed(lambda: decode_all_signals(read_blf_fast(path), db).quality.frames_read),
            ),
            (
                "adt: decode_can_log, streamed (9 site signals)",
                timed(lambda: ours_streamed(path, db, SITE_SIGNALS)),
            ),
            (
                f"adt: decode_can_log, streamed ({len(all_names)} signals)",
                timed(lambda: ours_streamed(path, db, all_names)),
            ),
        ]
        memory = memory_rows(path)
    width = max(len(r[0]) for r in rows)
    print(f"\n{'step':<{width}}  {'s':>7}  {'frames/s':>11}  {'x ref':>6}")
    for k, (name, (seconds, count)) in enumerate(rows):
        ratio = (rows[0][1][0] if k < 2 else rows[2][1][0]) / seconds
        print(f"{name:<{width}}  {seconds:7.2f}  {count / seconds:11,.0f}  {ratio:6.1f}")
    print("\n'x ref': speed-up over python-can's reader (rows 1-2) or over the chain (rows 3-7)")
    width = max(len(r[0]) for r in memory)
    print(f"\n{'9 site signals, fresh process':<{width}}  {'s':>7}  {'peak RSS MiB':>12}")
    for name, res in memory:
        print(f"{name:<{width}}  {res['seconds']:7.2f}  {res['peak_rss_mib']:12.0f}")


if __name__ == "__main__":
    main()
