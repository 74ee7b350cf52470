"""Plant-plus-sensors speed as a multiple of real time, next to the same plant in pure Python.

    .venv/bin/python benchmarks/simulate.py [--seconds 600]

Prints a table: the compiled dynamic truck (RK4 at 10 ms, the preview driver, the sensor
models) against the same right-hand side evaluated by the Python interpreter
(``numba``'s ``py_func``), and the MCAP writing on top.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from tempfile import TemporaryDirectory

from adt.simulator.mcap_writer import write_recording_mcap
from adt.simulator.recording import simulate_drive
from adt.tracks.files import load_track
from adt.vehicle import truck as truck_module


def _drive(seconds: float) -> tuple[float, object]:
    t0 = time.perf_counter()
    rec = simulate_drive(load_track("haul-road"), seconds, seed=0)
    return time.perf_counter() - t0, rec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=600.0, help="simulated seconds")
    args = ap.parse_args()
    _drive(1.0)  # compile (or load the numba cache)
    wall, rec = _drive(args.seconds)

    # the same plant with the interpreter: swap in the pure-Python functions
    compiled = (truck_module._rk4, truck_module._derivatives, truck_module._fiala)
    truck_module._fiala = compiled[2].py_func  # type: ignore[attr-defined]
    truck_module._derivatives = compiled[1].py_func  # type: ignore[attr-defined]
    truck_module._rk4 = compiled[0].py_func  # type: ignore[attr-defined]
    py_seconds = min(args.seconds, 60.0)
    py_wall, _ = _drive(py_seconds)
    truck_module._rk4, truck_module._derivatives, truck_module._fiala = compiled

    with TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        n = write_recording_mcap(rec, Path(tmp) / "bench.mcap")  # type: ignore[arg-type]
        mcap_wall = time.perf_counter() - t0

    rows = [
        ("plant + driver + sensors (numba RK4, 10 ms)", args.seconds, wall),
        ("same, interpreted right-hand side", py_seconds, py_wall),
        (f"MCAP writing ({n} messages)", args.seconds, mcap_wall),
        ("plant + sensors + MCAP", args.seconds, wall + mcap_wall),
    ]
    print(f"{'what':48s} {'sim s':>8s} {'wall s':>8s} {'x real time':>12s}")
    for name, sim, w in rows:
        print(f"{name:48s} {sim:8.0f} {w:8.2f} {sim / w:12.0f}")
    ratio = (args.seconds / wall) / (py_seconds / py_wall)
    print(f"compiled / interpreted speed ratio: {ratio:.1f}x")


if __name__ == "__main__":
    main()
