"""``adt models show``'s domain rows from a registered model's calibration record."""

from adt.cli.models import _domain_rows


def test_domain_rows_state_radius_and_shares() -> None:
    rows = dict(_domain_rows({
        "domain": {"kind": "support-distance", "radius": 0.739, "units": "standardised"},
        "calibration": {"outside_share_train": 0.0, "outside_share_held_out": 0.0005,
                        "coverage_95_raw": 1.0, "coverage_95": 0.95}}))
    assert "0.739" in rows["domain"]
    assert rows["outside domain: train / held-out rows"] == "0.0 % / 0.1 %"
    assert rows["95 % band on held-out rows: raw / calibrated"] == "100.0 % / 95.0 %"


def test_old_models_name_the_box() -> None:
    assert "box" in dict(_domain_rows({}))["domain"]
