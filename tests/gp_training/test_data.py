"""gather: labels from one source, and no silent loss of rows without truth."""

from __future__ import annotations

import numpy as np
import pytest

from adt.errors import DatasetError
from adt.gp_training.data import ArrayDataset, gather


def test_partly_true_dataset_is_refused_with_default_labels() -> None:
    n = 100
    rng = np.random.default_rng(0)
    cols = {name: rng.normal(size=n) for name in
            ("phi", "omega", "vx", "alpha", "truth_phi", "truth_omega", "truth_vx",
             "truth_alpha")}
    for name in ("truth_phi", "truth_omega", "truth_vx", "truth_alpha"):
        cols[name][60:] = np.nan  # the last 40 rows came from a CAN log: no truth
    mixed = ArrayDataset(cols, dataset_id="ds-mixed")
    with pytest.raises(DatasetError, match="40 of 100 rows have no truth"):
        gather(mixed)
    assert len(gather(mixed, "truth")) == 60  # asked for: the rows with truth
    assert len(gather(mixed, "ekf")) == 100
