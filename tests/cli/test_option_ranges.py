"""Every numeric command-line option and every numeric field of a site file or of the
settings users set has a finite lower and upper bound, so that a value beyond is refused at
the boundary (exit 2, one line naming the option or the file and key) instead of running
unbounded work or undefined physics."""

from __future__ import annotations

import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import annotated_types as at
import pytest
import typer
from pydantic import BaseModel

import cli_runner
from adt.cli.main import app
from adt.controller.settings import MpcSettings
from adt.errors import ConfigError
from adt.estimation.settings import EkfSettings
from adt.evaluation.settings import ClosedLoopSettings
from adt.gp_training.settings import GpSettings
from adt.pipeline.site import SiteConfig, VehicleOverrides, load_site_file
from adt.simulator.sensors import SensorSettings
from adt.vehicle.params import VehicleParams

NUMBERS = (int, float)

#: Settings a user sets: a site file (and what it nests) and the settings models.
USER_MODELS: tuple[type[BaseModel], ...] = (
    SiteConfig, VehicleParams, MpcSettings, ClosedLoopSettings, GpSettings, EkfSettings,
    SensorSettings,
)

#: Fields without bounds of their own, and why. VehicleOverrides' fields are checked against
#: VehicleParams' ranges of the same name when the site is read (one home for those ranges);
#: the test below holds that VehicleParams bounds each of them.
DELEGATED: dict[type[BaseModel], type[BaseModel]] = {VehicleOverrides: VehicleParams}


# -- the command line --


def _commands(cmd: Any, path: tuple[str, ...] = ()) -> Iterator[tuple[str, Any]]:
    """(command path, command) for every command of the click group, sub-groups included."""
    for name, sub in getattr(cmd, "commands", {}).items():
        yield from _commands(sub, (*path, name))
    if not hasattr(cmd, "commands"):
        yield " ".join(path), cmd


def _number_type(annotation: Any) -> bool:
    """An int or float annotation, or a list of them (a repeated option)."""
    if annotation in NUMBERS:
        return True
    return typing.get_origin(annotation) in (list, tuple) and any(
        a in NUMBERS for a in typing.get_args(annotation))


def _unbounded_number(param: Any) -> bool:
    """A numeric option without both bounds: typer's own parameters (``min``/``max``) or
    click's (``IntRange``/``FloatRange``), whichever the installed typer builds."""
    descriptor = getattr(param, "type_descriptor", None)
    if descriptor is not None:
        if not _number_type(descriptor.validation_annotation):
            return False
        return param.min is None or param.max is None
    import click

    if isinstance(param.type, click.IntRange | click.FloatRange):
        return param.type.min is None or param.type.max is None
    return isinstance(param.type, click.types.IntParamType | click.types.FloatParamType)


def test_every_numeric_option_has_a_range() -> None:
    group = typer.main.get_command(app)
    commands = list(_commands(group))
    assert len(commands) > 10  # the walk reached the commands and the sub-groups' commands
    offenders = [f"{path} {param.opts[0]}" for path, cmd in commands for param in cmd.params
                 if _unbounded_number(param)]
    assert not offenders, "numeric options without min= and max=: " + ", ".join(offenders)


@pytest.mark.parametrize("args, option", [
    (("simulate", "--duration", "1e9"), "--duration"),
    (("sweep", "--seed", "0", "--seed", "-1"), "--seed"),
    (("train", "--max-points", "100000000"), "--max-points"),
    (("serve", "--max-upload-mb", "1e6"), "--max-upload-mb"),
])
def test_an_option_out_of_range_is_one_line_and_exit_2(args: tuple[str, ...],
                                                       option: str) -> None:
    code, _, err = cli_runner.run(*args)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and option in err
    assert "Traceback" not in err


# -- site files and settings --


def _leaves(annotation: Any) -> Iterator[Any]:
    """The leaf types of an annotation: unions, tuples and lists opened, ``Annotated`` kept."""
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated or origin is typing.Literal or origin is None:
        yield annotation
        return
    for arg in typing.get_args(annotation):
        if arg is not Ellipsis:
            yield from _leaves(arg)


def _bounds(metadata: list[Any]) -> tuple[bool, bool]:
    """(has a lower bound, has an upper bound) among pydantic/annotated_types constraints."""
    flat: list[Any] = []
    for m in metadata:
        flat.extend(getattr(m, "metadata", [m]))  # a FieldInfo inside Annotated
    low = any(isinstance(m, at.Ge | at.Gt) or (isinstance(m, at.Interval)
              and (m.ge is not None or m.gt is not None)) for m in flat)
    high = any(isinstance(m, at.Le | at.Lt) or (isinstance(m, at.Interval)
               and (m.le is not None or m.lt is not None)) for m in flat)
    return low, high


def _models(roots: tuple[type[BaseModel], ...]) -> list[type[BaseModel]]:
    """The models and every model their fields nest."""
    seen: list[type[BaseModel]] = []
    todo = list(roots)
    while todo:
        model = todo.pop(0)
        if model in seen:
            continue
        seen.append(model)
        for field in model.model_fields.values():
            todo.extend(leaf for leaf in _leaves(field.annotation)
                        if isinstance(leaf, type) and issubclass(leaf, BaseModel))
    return seen


def _unbounded_fields(model: type[BaseModel]) -> Iterator[str]:
    for name, field in model.model_fields.items():
        for leaf in _leaves(field.annotation):
            if typing.get_origin(leaf) is typing.Annotated:
                base, *extra = typing.get_args(leaf)
                bounded = all(_bounds(extra)) or all(_bounds(field.metadata))
            else:
                base, bounded = leaf, all(_bounds(field.metadata))
            if base in NUMBERS and not bounded:
                yield f"{model.__name__}.{name}"
                break


def test_every_numeric_setting_has_a_range() -> None:
    models = _models(USER_MODELS)
    assert VehicleOverrides in models and EkfSettings in models  # the walk reached them
    offenders = [name for model in models if model not in DELEGATED
                 for name in _unbounded_fields(model)]
    assert not offenders, "numeric settings without ge/gt and le/lt: " + ", ".join(offenders)


def test_delegated_fields_are_bounded_where_they_are_checked() -> None:
    for model, home in DELEGATED.items():
        for name in model.model_fields:
            assert name in home.model_fields, f"{model.__name__}.{name} has no range in {home}"
            assert all(_bounds(home.model_fields[name].metadata)), f"{home.__name__}.{name}"


def test_a_site_value_out_of_range_names_the_file_and_key(tmp_path: Path) -> None:
    site = tmp_path / "wide.toml"
    site.write_text('extends = "default"\nname = "wide"\n[cleaning]\nmin_segment_s = 1e9\n')
    with pytest.raises(ConfigError) as info:
        load_site_file(site)
    message = str(info.value)
    assert "\n" not in message
    assert str(site) in message and "cleaning.min_segment_s" in message
