"""The k-center cover."""

from __future__ import annotations

import numpy as np
import pytest

from adt.gp_training.selection import cover, k_center


def _covering_radius(x: np.ndarray, idx: np.ndarray) -> float:
    d = ((x[:, None, :] - x[idx][None, :, :]) ** 2).sum(-1)
    return float(np.sqrt(d.min(axis=1).max()))


def test_k_center_covers_better_than_the_first_rows() -> None:
    rng = np.random.default_rng(0)
    dense = rng.normal(0, 0.1, (1800, 3))  # straight driving: many near-equal rows
    sparse = rng.uniform(-3, 3, (200, 3))  # the cornering rows
    x = np.vstack([dense, sparse])
    idx = k_center(x, 100)
    assert len(set(idx.tolist())) == 100
    assert _covering_radius(x, idx) < 0.5 * _covering_radius(x, np.arange(100))
    assert (idx >= 1800).sum() > 50  # most picks where the data is spread out


@pytest.mark.numerics
def test_k_center_is_deterministic_and_nested() -> None:
    x = np.random.default_rng(1).normal(size=(500, 3))
    # exact: the same selection (indices) each time, and its first 20 are the 20-point one
    np.testing.assert_array_equal(k_center(x, 40), k_center(x, 40))
    np.testing.assert_array_equal(k_center(x, 40)[:20], k_center(x, 20))


def test_cover_takes_every_row_when_few_and_respects_the_cap() -> None:
    x = np.random.default_rng(2).normal(size=(50, 3))
    np.testing.assert_array_equal(cover(x, 100, np.random.default_rng(0)), np.arange(50))
    big = np.random.default_rng(3).normal(size=(5000, 3))
    idx = cover(big, 30, np.random.default_rng(0), candidate_cap=1000)
    assert idx.shape == (30,) and np.all(np.diff(idx) > 0)
