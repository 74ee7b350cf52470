"""Online adaptation, prequential validation and calibration: issue 15's targets, one run.

    .venv/bin/python benchmarks/adapt.py

Builds in a temporary workspace (library calls, seeded): the default model from 800 s of
haul-road (seed 0, truth labels), the retrained model from 150 s of soft-ground (seed 0),
held-out drives (soft-ground 300 s seed 1, test 300 s seed 1, haul-road 300 s seed 2). Then:
1. closed loop, EKF feedback, soft ground, two laps of haul-road: frozen, --adapt, retrained;
   RMS lateral error per lap; haul-road one lap frozen vs --adapt (max / mean);
2. prequential alpha MAE (learning from the EKF's labels, scored against the truth) on the
   held-out soft-ground drive, beside the frozen and the retrained models;
3. test (seed 1): v_y error mean / max, frozen and prequential-adapted;
4. calibration: 95 % band coverage of the frozen model on held-out haul-road (raw, and with
   a variance scale fitted on another held-out haul-road drive), of the adapted on test;
5. cost: gray-box MPC step with --adapt (median, p99) and the learning time per step.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import tempfile
import time
from pathlib import Path

import numpy as np

from adt.controller.ekf_feedback import EkfFeedback
from adt.controller.evaluate import evaluate
from adt.controller.settings import ClosedLoopSettings
from adt.gp_training.data import gather
from adt.gp_training.settings import GpSettings
from adt.gp_training.train import train_model
from adt.gp_training.validation import (
    calibrate_variance_scale,
    validate_prequential,
    validate_samples,
)
from adt.pipeline.dataset import load_dataset
from adt.pipeline.ingest import ingest
from adt.pipeline.mcap_writer import write_recording_mcap
from adt.pipeline.site import load_site
from adt.sideslip import SideslipRuntime
from adt.sideslip.adapt import AdaptSettings
from adt.vehicle.recording import simulate_drive
from adt.vehicle.tracks import load_track


def _dataset(root: Path, track: str, seconds: float, seed: int, site: str):  # type: ignore[no-untyped-def]
    s = load_site(site)
    trk = load_track(track, seed=seed, length=seconds * 5.5 + 100.0)
    path = root / f"{track}-{site}-{seed}.mcap"
    write_recording_mcap(simulate_drive(trk, seconds, seed=seed, params=s.vehicle_params()),
                         path)
    res = ingest([str(path)], s, datasets_root=root / "datasets")
    assert res.dataset is not None
    return load_dataset(res.dataset)


def _laps(res, track) -> tuple[float, float, float, float, float, float]:  # type: ignore[no-untyped-def]
    log = res.logs["graybox"]
    s, e = np.asarray(log.s), np.abs(np.asarray(log.lateral_error))
    lap1, lap2 = s < track.length, s >= track.length
    rms = [float(np.sqrt(np.mean(e[m] ** 2))) if m.any() else float("nan") for m in (lap1, lap2)]
    return (rms[0], rms[1], float(e.max()), float(e.mean()), float(np.median(log.step_ms)),
            float(np.percentile(log.step_ms, 99)))


def main() -> None:
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="adt-adapt-") as tmp:
        root = Path(tmp)
        haul = _dataset(root, "haul-road", 800.0, 0, "default")
        soft = _dataset(root, "haul-road", 150.0, 0, "soft-ground")
        soft1 = _dataset(root, "haul-road", 300.0, 1, "soft-ground")
        test1 = _dataset(root, "test", 300.0, 1, "default")
        haul1 = _dataset(root, "haul-road", 300.0, 1, "default")
        haul2 = _dataset(root, "haul-road", 300.0, 2, "default")
        v1 = train_model([haul], GpSettings()).kernel.runtime()
        v2 = train_model([soft], GpSettings()).kernel.runtime()
        print(f"built in {time.perf_counter() - t0:.0f} s; default model {v1.n_support} "
              f"points, retrained {v2.n_support}")
        track = load_track("haul-road")
        print("\n1. closed loop, --feedback ekf, haul-road (RMS lap 1 / lap 2, max, mean [m]; "
              "MPC step median / p99 [ms])")
        for site, laps in (("soft-ground", 2.0), ("default", 1.0)):
            params = load_site(site).vehicle_params()
            for name, model, adapt in (("frozen", v1, None), ("--adapt", v1, AdaptSettings()),
                                       ("retrained", v2, None)):
                if site == "default" and name == "retrained":
                    continue
                res = evaluate(track, ["graybox"], sideslip_model=model, plant_params=params,
                               feedback=lambda p=params: EkfFeedback(p),
                               closed_loop=ClosedLoopSettings(laps=laps), adapt=adapt)
                r = _laps(res, track)
                extra = ""
                if adapt is not None:
                    st = res.adaptation["graybox"]
                    n_steps = len(res.logs["graybox"].step_ms)
                    extra = (f"  learning {1e3 * st.learn_s / n_steps:.3f} ms/step, "
                             f"{st.labels_taken}/{st.labels_seen} labels, "
                             f"{st.support_points} points")
                print(f"  {site:11} {name:9} {r[0]:.3f} / {r[1]:.3f}  max {r[2]:.2f} "
                      f"mean {r[3]:.3f}  step {r[4]:.2f} / {r[5]:.2f}{extra}", flush=True)
        print("\n2.-3. open loop (alpha MAE [deg], v_y mean / max [%], 95 % coverage)")
        for label, data in (("soft-ground seed 1", soft1), ("test seed 1", test1)):
            truth, ekf = gather(data, "truth"), gather(data, "ekf")
            pre = validate_prequential(v1, truth, learn_alpha=ekf.alpha)
            rows = [("frozen default", pre.frozen), ("adapted (prequential)", pre.adapted)]
            if data is soft1:
                rows.append(("retrained on soft", validate_samples(v2, truth)))
            for name, vr in rows:
                m = vr.model
                print(f"  {label:18} {name:22} {m.alpha.mean_deg:.3f}  "
                      f"{m.vy.err_mean_pct:.2f} / {m.vy.err_max_pct:.1f}  "
                      f"{m.calibration_95:.3f}", flush=True)
        print("\n4. calibration of the frozen default model on held-out haul-road (seed 2)")
        h2 = gather(haul2, "truth")
        raw = validate_samples(v1, h2).model.calibration_95
        scale = calibrate_variance_scale(v1, gather(haul1, "truth"))
        cal = SideslipRuntime(_arrays(v1), {**v1.metadata, "variance_scale": scale})
        cov = validate_samples(cal, h2).model.calibration_95
        print(f"  raw {raw:.3f}; variance_scale {scale:.3g} fitted on haul-road seed 1: "
              f"{cov:.3f}")
    print(f"\n{time.perf_counter() - t0:.0f} s in all")


def _arrays(rt: SideslipRuntime) -> dict[str, np.ndarray]:
    return {"support": rt.support, "weights": rt._w, "mean": np.asarray(rt.prior_mean),
            "length_scales": rt.length_scales, "signal_variance": np.asarray(rt.signal_variance),
            "noise_variance": np.asarray(rt.noise_variance), "input_offset": rt._offset,
            "input_scale": rt.input_scale, "var_neg": rt._var_neg, "var_pos": rt._var_pos,
            "box_min": rt.box[0], "box_max": rt.box[1]}


if __name__ == "__main__":
    main()
