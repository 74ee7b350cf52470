"""Calibrated uncertainty of the frozen default model: its target, one run.

    .venv/bin/python benchmarks/calibration.py

Builds in a temporary workspace (library calls, seeded) the default model from 800 s of
haul-road (seed 0, truth labels; `train_model` calibrates its std and measures its domain
on the held-out last quarter), then prints the 95 % band's coverage, raw and calibrated,
and the share of rows outside the domain, on held-out haul-road (seeds 1, 2) and on the
test drive (seed 1), and the test drive's coverage inside and outside the domain.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from adt.gp_training.data import gather
from adt.gp_training.export import KernelData
from adt.gp_training.settings import GpSettings
from adt.gp_training.train import train_model
from adt.gp_training.validation import (
    Z95,
    predict_samples,
    predicted_alpha,
    predicted_std,
    validate_samples,
)
from adt.pipeline.dataset import load_dataset
from adt.pipeline.ingestion import ingest
from adt.pipeline.site import load_site
from adt.simulator.mcap_writer import write_recording_mcap
from adt.simulator.recording import simulate_drive
from adt.tracks.files import load_track


def _dataset(root: Path, track: str, seconds: float, seed: int) -> Any:
    site = load_site("default")
    trk = load_track(track, seed=seed, length=seconds * 5.5 + 100.0)
    path = root / f"{track}-{seed}.mcap"
    write_recording_mcap(simulate_drive(trk, seconds, seed=seed, params=site.vehicle_params()),
                         path)
    res = ingest([str(path)], site, datasets_root=root / "datasets")
    assert res.dataset is not None
    return load_dataset(res.dataset)


def main() -> None:
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="adt-calibration-") as tmp:
        root = Path(tmp)
        haul = _dataset(root, "haul-road", 800.0, 0)
        held = {"haul-road seed 1": _dataset(root, "haul-road", 300.0, 1),
                "haul-road seed 2": _dataset(root, "haul-road", 300.0, 2),
                "test seed 1": _dataset(root, "test", 300.0, 1)}
        kernel = train_model([haul], GpSettings()).kernel
        rt = kernel.runtime()
        raw = KernelData(kernel.arrays, {k: v for k, v in kernel.metadata.items()
                                         if k not in ("std_calibration", "domain")}).runtime()
        cal = kernel.metadata["calibration"]
        print(f"built in {time.perf_counter() - t0:.0f} s; std_calibration "
              f"{kernel.metadata['std_calibration']}; domain radius "
              f"{kernel.metadata['domain']['radius']:.3f}; on the {cal['rows']} held-out "
              f"training rows: coverage raw {cal['coverage_95_raw']:.3f}, calibrated "
              f"{cal['coverage_95']:.3f}, outside {cal['outside_share_held_out']:.3f}")
        print("\n95 % band coverage (raw / calibrated), median band half-width [deg], "
              "share outside the domain")
        for name, data in held.items():
            s = gather(data, "truth")
            r, c = validate_samples(raw, s), validate_samples(rt, s)
            g, std = predict_samples(rt, s.z)
            half = np.degrees(Z95 * np.median(predicted_std(rt, s, std)))
            print(f"  {name:17} {r.model.calibration_95:.3f} / {c.model.calibration_95:.3f}  "
                  f"{half:.3f}  {c.outside_domain_share:.3f}")
            err = np.abs(predicted_alpha(rt, s, g) - s.alpha)
            inside = Z95 * predicted_std(rt, s, std) >= err
            out = np.asarray(rt.outside(s.z))
            if out.any():
                print(f"  {'':17} inside the domain {inside[~out].mean():.3f} "
                      f"({(~out).sum()} rows), outside {inside[out].mean():.3f} "
                      f"({out.sum()} rows)")
    print(f"\n{time.perf_counter() - t0:.0f} s in all")


if __name__ == "__main__":
    main()
