"""Online adaptation, prequential validation and calibration: their targets, one run.

    .venv/bin/python benchmarks/adapt.py

Builds in a temporary workspace (library calls, seeded): the default model from 800 s of
haul-road (seed 0, truth labels), two models retrained on 150 s of soft-ground (seed 0): with
truth labels (what the simulator allows) and with the EKF's labels (what a real truck has),
and held-out drives (soft-ground 300 s seed 1, test 300 s seed 1). Then:
1. closed loop, EKF feedback, soft ground, two laps of haul-road: frozen, --adapt and the
   retrained models; RMS lateral error per lap; haul-road one lap frozen vs --adapt (max /
   mean); the MPC step (median, p99) and the learning time per control step (0.3 s);
2. prequential alpha MAE (learning from the EKF's labels, scored against the truth) on the
   held-out soft-ground drive, beside the frozen and the retrained models;
3. test (seed 1): v_y error mean / max, frozen and prequential-adapted; the 95 % band's
   coverage of each (the frozen model's std is its train-time calibration, the adapted
   model's its online one; the frozen model's own: ``benchmarks/calibration.py``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import tempfile
import time
from pathlib import Path

import numpy as np

from adt.evaluation.comparison import evaluate
from adt.evaluation.ekf_feedback import EkfFeedback
from adt.evaluation.settings import ClosedLoopSettings
from adt.gp_training.data import gather
from adt.gp_training.settings import GpSettings
from adt.gp_training.train import train_model
from adt.gp_training.validation import validate_prequential, validate_samples
from adt.pipeline.dataset import load_dataset
from adt.pipeline.ingestion import ingest
from adt.pipeline.site import load_site
from adt.sideslip.adapt import AdaptSettings
from adt.simulator.mcap_writer import write_recording_mcap
from adt.simulator.recording import simulate_drive
from adt.tracks.files import load_track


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
        v1 = train_model([haul], GpSettings()).kernel.runtime()
        v2 = train_model([soft], GpSettings()).kernel.runtime()
        v2e = train_model([soft], GpSettings(labels="ekf")).kernel.runtime()
        print(f"built in {time.perf_counter() - t0:.0f} s; default model {v1.n_support} "
              f"points, retrained {v2.n_support} (truth labels), {v2e.n_support} (EKF labels)")
        track = load_track("haul-road")
        print("\n1. closed loop, --feedback ekf, haul-road (RMS lap 1 / lap 2, max, mean [m]; "
              "MPC step median / p99 [ms])")
        for site, laps in (("soft-ground", 2.0), ("default", 1.0)):
            params = load_site(site).vehicle_params()
            for name, model, adapt in (("frozen", v1, None), ("--adapt", v1, AdaptSettings()),
                                       ("retrained, truth labels", v2, None),
                                       ("retrained, EKF labels", v2e, None)):
                if site == "default" and name.startswith("retrained"):
                    continue
                res = evaluate(track, ["graybox"], sideslip_model=model, plant_params=params,
                               feedback=lambda p=params: EkfFeedback(p),
                               closed_loop=ClosedLoopSettings(laps=laps), adapt=adapt)
                r = _laps(res, track)
                extra = ""
                if adapt is not None:
                    st = res.adaptation["graybox"]
                    n_steps = len(res.logs["graybox"].step_ms)
                    extra = (f"  learning {1e3 * st.learn_s / n_steps:.3f} ms/control step, "
                             f"{st.labels_taken}/{st.labels_seen} labels, "
                             f"{st.support_points} points")
                print(f"  {site:11} {name:23} {r[0]:.3f} / {r[1]:.3f}  max {r[2]:.2f} "
                      f"mean {r[3]:.3f}  step {r[4]:.2f} / {r[5]:.2f}{extra}", flush=True)
        print("\n2.-3. open loop (alpha MAE [deg], v_y mean / max [%], 95 % coverage)")
        for label, data in (("soft-ground seed 1", soft1), ("test seed 1", test1)):
            truth, ekf = gather(data, "truth"), gather(data, "ekf")
            pre = validate_prequential(v1, truth, learn_alpha=ekf.alpha)
            rows = [("frozen default", pre.frozen), ("adapted (prequential)", pre.adapted)]
            if data is soft1:
                rows.append(("retrained, truth labels", validate_samples(v2, truth)))
                rows.append(("retrained, EKF labels", validate_samples(v2e, truth)))
            for name, vr in rows:
                m = vr.model
                print(f"  {label:18} {name:23} {m.alpha.mean_deg:.3f}  "
                      f"{m.vy.err_mean_pct:.2f} / {m.vy.err_max_pct:.1f}  "
                      f"{m.calibration_95:.3f}", flush=True)
    print(f"\n{time.perf_counter() - t0:.0f} s in all")


if __name__ == "__main__":
    main()
