"""Fixtures of the registry tests: a fresh registry in tmp_path and metadata to register."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from adt.registry import ModelMetadata, Registry


@pytest.fixture
def registry(tmp_path: Path) -> Registry:
    return Registry(tmp_path / "registry")


@pytest.fixture
def make_metadata() -> Callable[..., ModelMetadata]:
    def make(**overrides: Any) -> ModelMetadata:
        fields: dict[str, Any] = {
            "dataset_ids": ["ds-haul-road"],
            "site": "north",
            "method": "exact",
            "hyperparameters": {"sigma_f": 1.0, "noise": 0.001, "length_scales": [6.0] * 3},
            "labels": "truth",
            "validation_metrics": {"alpha_mae_deg": 0.12, "alpha_max_deg": 0.9},
            "git_commit": None,
        }
        fields.update(overrides)
        return ModelMetadata(**fields)

    return make
