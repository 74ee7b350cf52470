"""Issue 12's figures: a simulated drive written as a rosbag2 folder (standard ROS 2 messages,
3 split .mcap files) and as a GNSS + can_msgs/Frame bag, ingested; alpha and phi RMSE against
the simulator's truth [deg]. Run: ``.venv/bin/python benchmarks/ros2_bags.py [seconds]``."""

from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parents[1] / "tests"))  # the bag writer of the tests
from adt.pipeline.can import read_can_file
from adt.pipeline.ingestion import read_source
from adt.pipeline.site import load_site, parse_site
from adt.pipeline.state_estimation import estimate
from adt.simulator.can_writer import write_can_log
from adt.simulator.recording import simulate_drive
from adt.tracks.files import load_track
from adt.vehicle.params import KinematicParams
from ros2_bags import ros2_site_text, write_rosbag2

EPOCH_S = 1_767_225_600.0


def _rmse(est: np.ndarray, t_rel: np.ndarray, tt: np.ndarray, truth: np.ndarray) -> float:
    """RMSE [deg] of an estimate [rad] at ``t_rel`` against the truth at ``tt`` [s]."""
    return math.degrees(math.sqrt(float(np.mean((est - np.interp(t_rel, tt, truth)) ** 2))))


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 150.0
    for track in ("haul-road", "test"):
        rec = simulate_drive(load_track(track, seed=2, length=seconds * 5.5 + 100.0), seconds,
                             seed=3)
        with tempfile.TemporaryDirectory() as tmp:
            root = Path(tmp)
            bag = write_rosbag2(root / "std", rec, splits=3)
            write_can_log(root / "bus.blf", rec.streams, seed=1)
            fr = read_can_file(root / "bus.blf")
            frames = [(float(t) - EPOCH_S, int(i), bytes(d[:n])) for t, i, d, n in
                      zip(fr.timestamp, fr.arbitration_id, fr.data, fr.length, strict=True)]
            can_bag = write_rosbag2(root / "can", rec, splits=2, can_frames=frames,
                                    sensors=False)
            cases = [(f"rosbag2 std msgs, {a}", bag, parse_site(ros2_site_text(a), "ros2"))
                     for a in ("position[name=articulation_joint]", "position[1]")]
            cases.append(("rosbag2 GNSS + can_msgs/Frame", can_bag, load_site()))
            for label, folder, site in cases:
                t0 = time.perf_counter()
                src = read_source(str(folder), site, None)
                cols, rep = estimate(src, site, KinematicParams())
                wall = time.perf_counter() - t0
                t_rel = cols["t"] - EPOCH_S
                ra, rp = (_rmse(cols[n], t_rel, rec.truth.t, rec.truth.fields[n])
                          for n in ("alpha", "phi"))
                print(f"{track:9s} {seconds:.0f} s  {label:45s} alpha RMSE {ra:.3f}"
                      f" deg  phi RMSE {rp:.3f} deg  segments {rep.segments}  "
                      f"read+estimate {wall:.2f} s")


if __name__ == "__main__":
    main()
