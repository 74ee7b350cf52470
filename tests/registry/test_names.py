"""Names the registry refuses: nothing may escape the folder or pass for a version number."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adt.errors import InvalidNameError
from adt.registry import ModelMetadata, Registry, validate_alias, validate_file_name

Make = Callable[..., ModelMetadata]

BAD_FILE_NAMES = [
    "",
    ".",
    "..",
    "../escape",
    "a/b",
    "/etc/passwd",
    "a\\b",
    "C:\\x",
    "nul\x00byte",
    "line\nbreak",
    ".hidden",
    "x" * 129,
    "space name",
]
BAD_ALIASES = [
    "",
    "v3",
    "v12",
    "3",
    "Production",
    "-prod",
    "_prod",
    ".prod",
    "prod/../x",
    "a b",
    "a\x00",
    "p" * 65,
    "ünicode",
]


@pytest.mark.parametrize("name", BAD_FILE_NAMES)
def test_bad_file_names_are_refused(
    registry: Registry, make_metadata: Make, name: str
) -> None:
    with pytest.raises(InvalidNameError):
        registry.register({name: b"x"}, make_metadata())
    assert registry.list() == []


@pytest.mark.parametrize("name", BAD_ALIASES)
def test_bad_aliases_are_refused(registry: Registry, make_metadata: Make, name: str) -> None:
    registry.register({"weights.bin": b"x"}, make_metadata())
    with pytest.raises(InvalidNameError):
        registry.set_alias("v1", name)
    assert registry.aliases() == {}


@pytest.mark.parametrize("ref", ["../v1", "v1/..", "/abs", "V1", "-v1", "1.0", "prod\x00"])
def test_bad_refs_are_refused(registry: Registry, ref: str) -> None:
    with pytest.raises(InvalidNameError, match="invalid model reference"):
        registry.resolve(ref)


def test_good_names_pass() -> None:
    assert validate_alias("production") == "production"
    assert validate_alias("site-north_2.b") == "site-north_2.b"
    assert validate_alias("v") == "v"
    assert validate_alias("v2b") == "v2b"
    assert validate_file_name("kernel.npz") == "kernel.npz"
    assert validate_file_name("Fig_4-alpha.png") == "Fig_4-alpha.png"


def test_invalid_name_error_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="invalid alias"):
        validate_alias("v1")


@settings(max_examples=150, deadline=None)
@given(st.text(max_size=40))
def test_accepted_file_names_stay_inside(name: str) -> None:
    root = Path("/registry/objects")
    try:
        validate_file_name(name)
    except InvalidNameError:
        return
    resolved = (root / name).resolve()
    assert resolved.parent == root
    assert "/" not in name and "\\" not in name and "\x00" not in name
