"""`adt models list | show | alias | history`, human and ``--json`` output, and errors."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from adt.registry import ModelMetadata, Registry
from cli_runner import Result, run, run_json

Make = Callable[..., ModelMetadata]


@pytest.fixture
def filled(registry: Registry, make_metadata: Make) -> Registry:
    registry.register({"weights.bin": b"one"}, make_metadata())
    registry.register({"weights.bin": b"two"}, make_metadata(site="south", parent_version=1))
    registry.set_alias("v1", "production", who="alice")
    return registry


def _run(registry: str, *args: str) -> Result:
    return run("models", *args, "--registry", registry)


def _json(registry: str, *args: str) -> dict[str, Any]:
    result = _run(registry, *args, "--json")
    assert result.code == 0, result.stderr
    payload: dict[str, Any] = result.json()
    return payload


def _one_line_error(result: Result) -> str:
    """The message of a one-line ``error: ...`` and exit 2 (an AdtError, not a crash)."""
    assert result.code == 2, (result.code, result.stderr)
    assert result.stderr.startswith("error: ") and result.stderr.count("\n") == 1, \
        result.stderr
    return result.stderr.removeprefix("error: ").rstrip("\n")


def test_list_json(filled: Registry) -> None:
    payload = _json(filled.location, "list")
    assert list(payload) == ["models"]
    assert [m["version"] for m in payload["models"]] == ["v1", "v2"]
    assert payload["models"][0]["aliases"] == ["production"]
    assert payload["models"][1]["metadata"]["parent_version"] == 1
    assert set(payload["models"][0]["files"]) == {"weights.bin"}


def test_list_human(filled: Registry) -> None:
    result = _run(filled.location, "list")
    assert result.code == 0
    assert "v1" in result.stdout and "production" in result.stdout and "south" in result.stdout


def test_show_by_alias(filled: Registry) -> None:
    payload = _json(filled.location, "show", "production")
    assert payload["model"]["version"] == "v1"
    assert payload["model"]["metadata"]["validation_metrics"]["alpha_mae_deg"] == 0.12
    human = _run(filled.location, "show", "2")
    assert human.code == 0 and "v2" in human.stdout and "weights.bin" in human.stdout
    assert "3 B, sha256" in human.stdout  # each artifact's size: b"two"
    assert payload["model"]["sizes"] == {"weights.bin": 3}


def test_alias_then_history(filled: Registry) -> None:
    payload = _json(filled.location, "alias", "v2", "production", "--who", "bob")
    assert payload["model"]["version"] == "v2"
    assert payload["model"]["aliases"] == ["production"]
    history = _json(filled.location, "history", "production")
    assert history["alias"] == "production"
    assert [(h["from"], h["to"], h["who"]) for h in history["history"]] == [
        (None, "v1", "alice"),
        ("v1", "v2", "bob"),
    ]
    served = filled.location.startswith("http")
    assert [h["token"] for h in history["history"]] == ["admin" if served else None] * 2
    assert history["history"][0]["at"].endswith("Z")
    human = _run(filled.location, "history", "production")
    assert human.code == 0 and "bob" in human.stdout


def test_help_has_examples() -> None:
    for command in ("list", "show", "alias", "history"):
        result = run("models", command, "--help", expect=0)
        assert f"Example: adt models {command}" in result.stdout


@pytest.mark.parametrize(
    ("args", "error"),
    [
        (("show", "v9"), "no model 'v9' in {where} (have v1..v2; aliases: production)"),
        (("alias", "v9", "production"), "no model 'v9' in {where}"),
        (("alias", "v1", "v2"), "'v2'"),
        (("history", "staging"), "'staging'"),
    ],
)
def test_errors_are_adt_errors(filled: Registry, args: tuple[str, ...], error: str) -> None:
    assert error.format(where=filled.location) in _one_line_error(_run(filled.location, *args))


def test_missing_registry_is_not_created(tmp_path: Path) -> None:
    result = _run(str(tmp_path / "none"), "list", "--json")
    assert result.code == 0 and result.json() == {"models": []}
    assert not (tmp_path / "none").exists()
    line = _one_line_error(_run(str(tmp_path / "none"), "show", "v1"))
    assert str(tmp_path / "none") in line and "no model registry" in line
    assert not (tmp_path / "none").exists()


def test_home_option_and_env(filled: Registry, backing: Registry, tmp_path: Path) -> None:
    home = Path(backing.location).parent
    assert Path(backing.location) == home / "registry"
    listed = run("models", "list", "--json", "--home", str(home), expect=0).json()
    assert [m["version"] for m in listed["models"]] == ["v1", "v2"]
    listed = run("models", "list", "--json", "--home", str(tmp_path / "other"),
                 env={"ADT_REGISTRY": filled.location}, expect=0).json()
    assert [m["version"] for m in listed["models"]] == ["v1", "v2"]


def test_main_unknown_model_exits_2_with_one_line(filled: Registry) -> None:
    captured = _run(filled.location, "show", "v9")
    assert captured.code == 2
    assert captured.stdout == ""
    assert captured.stderr == (
        f"error: no model 'v9' in {filled.location} (have v1..v2; aliases: production)\n"
    )


@pytest.mark.parametrize("command", [["models", "list"], ["models", "show", "v1"],
                                     ["models", "verify"], ["models", "history", "production"],
                                     ["models", "alias", "v1", "production"]])
def test_a_location_that_is_no_registry_exits_2(tmp_path: Path, command: list[str]) -> None:
    """Reads as writes: a regular file, another URL scheme, a home that is a file."""
    a_file = tmp_path / "a-file"
    a_file.write_text("not a registry")
    cases = [(("--registry", str(a_file)), "a file, not a folder"),
             (("--registry", "ftp://example.org/registry"), "not a registry location"),
             (("--home", str(a_file)), "is a file, not a folder")]
    for options, says in cases:
        code, out, err = run(*command, *options)
        assert code == 2 and says in err and out == "", (command, options, err)
        assert len(err.strip().splitlines()) == 1


def test_a_fresh_home_still_lists_nothing(tmp_path: Path) -> None:
    assert run_json("models", "list", home=tmp_path / "new-home") == {"models": []}
