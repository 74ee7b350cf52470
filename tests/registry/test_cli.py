"""`adt models list | show | alias | history`, human and ``--json`` output, and errors."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from adt.cli.models import models_app
from adt.errors import InvalidNameError, ModelNotFoundError, RegistryNotFoundError
from adt.registry import ModelMetadata, Registry

Make = Callable[..., ModelMetadata]
runner = CliRunner()


@pytest.fixture
def filled(registry: Registry, make_metadata: Make) -> Registry:
    registry.register({"kernel.npz": b"one"}, make_metadata())
    registry.register({"kernel.npz": b"two"}, make_metadata(site="south", parent_version=1))
    registry.set_alias("v1", "production", who="alice")
    return registry


def _run(registry: str, *args: str) -> Any:
    return runner.invoke(models_app, [*args, "--registry", registry])


def _json(registry: str, *args: str) -> dict[str, Any]:
    result = _run(registry, *args, "--json")
    assert result.exit_code == 0, result.output
    payload: dict[str, Any] = json.loads(result.stdout)
    return payload


def test_list_json(filled: Registry) -> None:
    payload = _json(filled.location, "list")
    assert list(payload) == ["models"]
    assert [m["version"] for m in payload["models"]] == ["v1", "v2"]
    assert payload["models"][0]["aliases"] == ["production"]
    assert payload["models"][1]["metadata"]["parent_version"] == 1
    assert set(payload["models"][0]["files"]) == {"kernel.npz"}


def test_list_human(filled: Registry) -> None:
    result = _run(filled.location, "list")
    assert result.exit_code == 0
    assert "v1" in result.stdout and "production" in result.stdout and "south" in result.stdout


def test_show_by_alias(filled: Registry) -> None:
    payload = _json(filled.location, "show", "production")
    assert payload["model"]["version"] == "v1"
    assert payload["model"]["metadata"]["validation_metrics"]["alpha_mae_deg"] == 0.12
    human = _run(filled.location, "show", "2")
    assert human.exit_code == 0 and "v2" in human.stdout and "kernel.npz" in human.stdout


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
    assert human.exit_code == 0 and "bob" in human.stdout


def test_help_has_examples() -> None:
    for command in ("list", "show", "alias", "history"):
        result = runner.invoke(models_app, [command, "--help"])
        assert result.exit_code == 0
        assert "Example: adt models" in result.stdout


@pytest.mark.parametrize(
    ("args", "error"),
    [
        (("show", "v9"), ModelNotFoundError),
        (("alias", "v9", "production"), ModelNotFoundError),
        (("alias", "v1", "v2"), InvalidNameError),
        (("history", "staging"), ModelNotFoundError),
    ],
)
def test_errors_are_adt_errors(filled: Registry, args: tuple[str, ...], error: type) -> None:
    result = _run(filled.location, *args)
    assert isinstance(result.exception, error)
    assert "\n" not in str(result.exception)


def test_missing_registry_is_not_created(tmp_path: Path) -> None:
    result = _run(str(tmp_path / "none"), "list", "--json")
    assert result.exit_code == 0 and json.loads(result.stdout) == {"models": []}
    assert not (tmp_path / "none").exists()
    result = _run(str(tmp_path / "none"), "show", "v1")
    assert isinstance(result.exception, RegistryNotFoundError)
    assert not (tmp_path / "none").exists()


def test_home_option_and_env(
    filled: Registry, backing: Registry, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("ADT_REGISTRY", raising=False)
    home = Path(backing.location).parent
    assert Path(backing.location) == home / "registry"
    result = runner.invoke(models_app, ["list", "--json", "--home", str(home)])
    assert result.exit_code == 0 and len(json.loads(result.stdout)["models"]) == 2
    monkeypatch.setenv("ADT_REGISTRY", filled.location)
    result = runner.invoke(models_app, ["list", "--json", "--home", str(tmp_path / "other")])
    assert result.exit_code == 0 and len(json.loads(result.stdout)["models"]) == 2


def test_main_unknown_model_exits_2_with_one_line(
    filled: Registry, capsys: pytest.CaptureFixture[str]
) -> None:
    from adt.cli.main import main

    with pytest.raises(SystemExit) as info:
        main(["models", "show", "v9", "--registry", filled.location])
    assert info.value.code == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == (
        f"error: no model 'v9' in {filled.location} (have v1..v2; aliases: production)\n"
    )
