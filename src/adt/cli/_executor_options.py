"""The executor options shared by the fleet commands (ingest, retrain, sweep)."""

from __future__ import annotations

from typing import Annotated

import typer

Executor = Annotated[str, typer.Option(
    "--executor", help="local (a process pool of --jobs) or ray (Ray tasks)")]
RayAddress = Annotated[str | None, typer.Option(
    "--ray-address", help="Ray cluster for --executor ray (default $RAY_ADDRESS; neither: a "
    "local Ray started for the run)")]
