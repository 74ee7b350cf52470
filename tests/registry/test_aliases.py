"""Aliases: moves, the history of every move, and what an alias pointed at on a given day."""

from __future__ import annotations

import time
from collections.abc import Callable
from datetime import UTC, datetime, timedelta

import pytest

from adt.errors import ModelNotFoundError
from adt.registry import ModelMetadata, Registry

Make = Callable[..., ModelMetadata]


def _three_versions(registry: Registry, make_metadata: Make) -> None:
    for i in range(3):
        registry.register({"weights.bin": bytes([i])}, make_metadata())


def _tick() -> datetime:
    """A moment strictly between two alias moves (the clock has microsecond resolution)."""
    time.sleep(0.002)
    now = datetime.now(UTC)
    time.sleep(0.002)
    return now


def test_alias_moves_history_and_alias_at(registry: Registry, make_metadata: Make) -> None:
    _three_versions(registry, make_metadata)
    before = _tick()
    registry.set_alias("v1", "production", who="alice")
    after_first = _tick()
    registry.set_alias("3", "production", who="bob")
    after_second = _tick()
    registry.set_alias("v2", "production", who="carol")

    assert registry.resolve("production").number == 2
    history = registry.alias_history("production")
    assert [(m.from_version, m.to_version, m.who) for m in history] == [
        (None, 1, "alice"),
        (1, 3, "bob"),
        (3, 2, "carol"),
    ]
    assert all(m.alias == "production" and m.at.utcoffset() == timedelta(0) for m in history)
    assert before < history[0].at < after_first < history[1].at < after_second < history[2].at

    assert registry.alias_at("production", before) is None
    first = registry.alias_at("production", after_first)
    second = registry.alias_at("production", after_second)
    assert first is not None and first.number == 1
    assert second is not None and second.number == 3
    naive_utc = after_second.replace(tzinfo=None)
    assert registry.alias_at("production", naive_utc) == second
    latest = registry.alias_at("production", datetime.now(UTC) + timedelta(days=1))
    assert latest is not None and latest.number == 2


def test_aliases_are_independent(registry: Registry, make_metadata: Make) -> None:
    _three_versions(registry, make_metadata)
    registry.set_alias("1", "production")
    registry.set_alias("2", "site-north")
    registry.set_alias("2", "site-south.v2_b")
    assert registry.aliases() == {"production": 1, "site-north": 2, "site-south.v2_b": 2}
    assert registry.aliases_of(registry.resolve("2")) == ["site-north", "site-south.v2_b"]


def test_repeating_a_move_adds_no_history(registry: Registry, make_metadata: Make) -> None:
    _three_versions(registry, make_metadata)
    registry.set_alias("1", "production", who="alice")
    registry.set_alias("v1", "production", who="bob")
    assert [m.who for m in registry.alias_history("production")] == ["alice"]


def test_default_who_is_recorded(registry: Registry, make_metadata: Make) -> None:
    _three_versions(registry, make_metadata)
    registry.set_alias("1", "production")
    assert registry.alias_history("production")[0].who


def test_alias_to_unknown_version(registry: Registry, make_metadata: Make) -> None:
    _three_versions(registry, make_metadata)
    with pytest.raises(ModelNotFoundError, match=r"have v1\.\.v3"):
        registry.set_alias("v7", "production")
    with pytest.raises(ModelNotFoundError, match="no alias 'production'"):
        registry.alias_history("production")
    with pytest.raises(ModelNotFoundError):
        registry.alias_at("production", datetime.now(UTC))


def test_alias_of_an_alias(registry: Registry, make_metadata: Make) -> None:
    _three_versions(registry, make_metadata)
    registry.set_alias("3", "staging")
    registry.set_alias("staging", "production")
    assert registry.resolve("production").number == 3
    registry.set_alias("1", "staging")
    assert registry.resolve("production").number == 3  # aliases name versions, not aliases
