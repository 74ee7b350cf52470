"""README's headline claims as tests, on the demo's short drives (about 30 s in all).

One run of :func:`adt.workflows.headline.headline_figures` (the demo: 300 s of haul-road,
200 s of test, seed 0, plus 150 s of soft ground, seed 1) feeds every test here:

- the claim itself: on haul-road the gray-box MPC's max and mean lateral error are each at
  most half the kinematic MPC's (measured 0.26x and 0.17x);
- bounds a real regression breaks, each the value measured on the committed code with a 20 %
  margin (measured under two CPU dispatches, the figures agree to 0.03 %; the margin is
  for code changes that are meant to move them a little, not for noise);
- the figures ``docs/results.json`` holds (what README quotes) within their stated
  tolerances.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from adt.workflows.headline import HeadlineFigures, headline_figures

pytestmark = pytest.mark.xdist_group("headline")  # one worker computes the figures once

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results.json"
MARGIN = 1.2  # measured value x 1.2 (a figure that should stay low) or / 1.2 (a gain)


@pytest.fixture(scope="module")
def headline(tmp_path_factory: pytest.TempPathFactory) -> HeadlineFigures:
    return headline_figures(tmp_path_factory.mktemp("headline"))


def _f(h: HeadlineFigures, key: str) -> float:
    value = h.figures[key]
    assert value is not None, key
    return value


def test_graybox_mpc_halves_the_kinematic_mpcs_lateral_error(headline: HeadlineFigures
                                                            ) -> None:
    for stat in ("lat_err_max_m", "lat_err_mean_m"):
        kin, gray = _f(headline, f"demo.kinematic.{stat}"), _f(headline, f"demo.graybox.{stat}")
        assert gray <= 0.5 * kin, f"{stat}: gray-box {gray:.3f} m, kinematic {kin:.3f} m"
    # measured 0.512 m / 0.065 m
    assert _f(headline, "demo.graybox.lat_err_max_m") <= 0.512 * MARGIN
    assert _f(headline, "demo.graybox.lat_err_mean_m") <= 0.065 * MARGIN


def test_ingested_alpha_is_close_to_the_truth(headline: HeadlineFigures) -> None:
    # EKF + RTS alpha of the 300 s haul-road drive against /truth/state: measured 0.180 deg
    assert _f(headline, "ingest.haul_road.alpha_rmse_deg") <= 0.180 * MARGIN


def test_held_out_alpha_error(headline: HeadlineFigures) -> None:
    # the trained model on haul-road's held-out quarter: measured 0.038 deg; on test 0.092
    assert _f(headline, "demo.heldout.alpha_mae_deg") <= 0.038 * MARGIN
    assert _f(headline, "demo.test.alpha_mae_deg") <= 0.092 * MARGIN


def test_adapted_model_gains_on_soft_ground(headline: HeadlineFigures) -> None:
    # prequential alpha MAE on soft ground, frozen / adapting from the EKF's labels:
    # measured 0.390 / 0.248 deg = 1.57x; no learning at all would give 1.0x
    gain = _f(headline, "adapt.soft_ground.gain_x")
    assert gain >= 1.57 / MARGIN, f"gain {gain:.2f}x"


def test_quoted_figures_hold_within_their_tolerance(headline: HeadlineFigures) -> None:
    """Every quick figure of docs/results.json (README quotes them) is within its tolerance
    of what this code measures now; rerun ``benchmarks/results.py`` when one moves."""
    stored = json.loads(RESULTS.read_text(encoding="utf-8"))["figures"]
    quick = {k: v for k, v in stored.items() if v["quick"]}
    assert quick, f"{RESULTS}: no quick figures"
    moved = []
    for key, entry in quick.items():
        now = headline.figures[key]
        if entry["value"] is None or now is None:
            if entry["value"] != now:
                moved.append(f"{key}: {entry['value']} in {RESULTS.name}, now {now}")
            continue
        if abs(now - entry["value"]) > entry["tolerance"]:
            moved.append(f"{key}: {entry['value']:.4g} in {RESULTS.name} +- "
                         f"{entry['tolerance']:.2g}, now {now:.4g}")
    assert not moved, "figures moved (rerun benchmarks/results.py): " + "; ".join(moved)
