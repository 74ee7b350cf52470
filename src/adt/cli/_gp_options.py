"""The GP options ``adt train`` and ``adt retrain`` share; defaults come from GpSettings."""

from __future__ import annotations

from typing import Annotated

import typer

from adt.gp_training import GpSettings

_D = GpSettings.model_fields

Hyperparameters = Annotated[str | None, typer.Option(
    help=f"paper | learn (default: {_D['hyperparameters'].default})")]
Method = Annotated[str | None, typer.Option(
    help=f"exact | sparse (default: {_D['method'].default})")]
MaxPoints = Annotated[int | None, typer.Option(
    help=f"support points of the exact GP (default: {_D['max_points'].default})",
    min=10, max=20_000)]
Labels = Annotated[str | None, typer.Option(
    help="truth | ekf (default: truth where the data has it)")]
SideslipLag = Annotated[float | None, typer.Option(
    help="seconds the sideslip trails g(phi, omega, vx); 0: the paper's static map "
         f"(default: {_D['sideslip_lag_s'].default:g} s)", min=0.0, max=2.0)]
