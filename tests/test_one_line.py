"""An exception becomes one line for a user in one way everywhere (adt.errors)."""

from __future__ import annotations

from adt.errors import ConfigError, first_line, one_line


def test_first_line_keeps_only_the_first_line_and_cuts_it() -> None:
    assert first_line(ValueError("bad value\n  traceback detail")) == "bad value"
    cut = first_line(ValueError("x" * 500), limit=40)
    assert len(cut) == 40 and cut.endswith("...")
    assert first_line(ValueError("  \n")) == "ValueError"


def test_one_line_names_foreign_exceptions_and_lets_ours_speak() -> None:
    assert one_line(ValueError("bad value\nmore")) == "ValueError: bad value"
    assert one_line(KeyError()) == "KeyError"
    assert one_line(ConfigError("site.toml: key 'x' unknown")) == "site.toml: key 'x' unknown"
