"""The headline figures on short drives: what ``make test`` holds README's claims to.

:func:`headline_figures` runs :func:`adt.workflows.demo.run_demo` (300 s of haul-road, 200 s
of test, seed 0) and adds two measurements on its data: the ingested alpha's RMSE against
the truth, and the adapted model's gain on soft ground (prequential alpha MAE of the frozen
demo model over that of the model adapting from the EKF's labels, on 150 s of soft-ground
driving, seed 1). ``tests/test_headline.py`` bounds them; ``benchmarks/results.py --quick``
writes them to ``docs/results.json``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SOFT_SECONDS = 150.0
SOFT_SEED = 1


@dataclass(frozen=True)
class HeadlineFigures:
    """The demo's result plus the ingest and adaptation figures.

    ``figures``: flat key -> value, units in the key (``_m``, ``_deg``, ``_pct``, ``_x`` for
    a ratio); ``None`` where a metric had no rows. ``version``: the demo model's version.
    """

    figures: dict[str, float | None]
    version: str


def _ingest_rmse_deg(root: Path, source_name: str) -> float:
    """RMSE [deg] of the dataset's EKF + RTS alpha against its truth alpha."""
    from adt.pipeline import load_dataset

    for folder in sorted((root / "datasets").iterdir()):
        ds = load_dataset(folder)
        if [s.name for s in ds.metadata.sources] == [source_name]:
            err = ds.column("alpha") - ds.column("truth_alpha")
            return math.degrees(math.sqrt(float(np.mean(err**2))))
    raise FileNotFoundError(f"{root / 'datasets'}: no dataset of {source_name}")


def headline_figures(root: Path, say: Callable[[str], None] = lambda _msg: None
                     ) -> HeadlineFigures:
    """Run the demo under ``root`` and measure the headline figures (about 20 s)."""
    from adt.gp_training import gather, validate_prequential
    from adt.pipeline import ingest, load_dataset, load_site
    from adt.registry import open_registry
    from adt.sideslip import SideslipRuntime
    from adt.simulator import simulate_drive, write_recording_mcap
    from adt.tracks import load_track
    from adt.workflows.demo import run_demo

    demo = run_demo(root, say=say)
    fig: dict[str, float | None] = {}
    for name, metrics in demo.controllers.items():
        for key in ("lat_err_max_m", "lat_err_mean_m", "lat_err_rms_m"):
            fig[f"demo.{name}.{key}"] = float(metrics[key])
    for data, open_loop in demo.open_loop.items():
        prefix = "demo.heldout" if data.startswith("haul-road") else "demo.test"
        for key in ("alpha_mae_deg", "alpha_max_deg", "vy_err_mean_pct", "vy_err_max_pct",
                    "zero_alpha_mae_deg"):
            fig[f"{prefix}.{key}"] = open_loop[key]
    k, g = demo.controllers["kinematic"], demo.controllers["graybox"]
    fig["demo.graybox_over_kinematic.max_x"] = float(g["lat_err_max_m"]) / float(
        k["lat_err_max_m"])
    fig["demo.graybox_over_kinematic.mean_x"] = float(g["lat_err_mean_m"]) / float(
        k["lat_err_mean_m"])
    fig["ingest.haul_road.alpha_rmse_deg"] = _ingest_rmse_deg(root, "haul-road.mcap")

    say(f"adapting on {SOFT_SECONDS:g} s of soft ground")
    site = load_site("soft-ground")
    track = load_track("haul-road", seed=SOFT_SEED, length=SOFT_SECONDS * 5.5 + 100.0)
    path = root / "soft-ground.mcap"
    write_recording_mcap(simulate_drive(track, SOFT_SECONDS, seed=SOFT_SEED,
                                        params=site.vehicle_params()), path)
    res = ingest([str(path)], site, datasets_root=root / "soft-datasets")
    if res.dataset is None:
        raise RuntimeError(f"soft-ground recording {path} was rejected: {res.rejected}")
    soft = load_dataset(res.dataset)
    runtime = SideslipRuntime.from_registry(open_registry(root / "registry", create=False),
                                            demo.version)
    pre = validate_prequential(runtime, gather(soft, "truth"),
                               learn_alpha=gather(soft, "ekf").alpha)
    frozen, adapted = pre.frozen.model.alpha.mean_deg, pre.adapted.model.alpha.mean_deg
    if frozen is None or adapted is None:
        raise RuntimeError(f"soft-ground drive {path} has no rows to score alpha on")
    fig["adapt.soft_ground.frozen_alpha_mae_deg"] = frozen
    fig["adapt.soft_ground.adapted_alpha_mae_deg"] = adapted
    fig["adapt.soft_ground.gain_x"] = frozen / adapted
    return HeadlineFigures(figures=fig, version=demo.version)
