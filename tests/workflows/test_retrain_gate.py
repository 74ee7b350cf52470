"""The promotion gate's arithmetic and the change it reports."""

from __future__ import annotations

from adt.workflows.retrain import _better, change_text


def test_change_is_relative_and_signed() -> None:
    assert change_text(0.143, 0.310) == "-53.9 %"
    assert change_text(0.2, 0.1) == "+100.0 %"
    assert change_text(None, 0.1) == "n/a" and change_text(0.1, 0.0) == "n/a"


def test_gate_needs_strictly_more_than_the_margin() -> None:
    assert _better(0.97, 1.0, 2.0)
    assert not _better(0.98, 1.0, 2.0)  # exactly the margin: a tie never promotes
    assert not _better(0.985, 1.0, 2.0)
    assert change_text(0.985, 1.0) == "-1.5 %"  # and the text says why
    assert not _better(1.0, 1.0, 0.0)
