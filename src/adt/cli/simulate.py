"""``adt simulate``: drive a track with the dynamic truck and write its recordings."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

from adt.cli._common import (
    JsonOption,
    Workspace,
    check_output_file,
    emit_json,
    help_summary,
    site_vehicle_params,
    stderr,
    stdout,
)
from adt.cli._ranges import MAX_SECONDS, MAX_SEED
from adt.cli._track_options import TRACK_HELP

_EXAMPLE = """
Example:

  adt simulate --track haul-road --duration 300 --seed 1 --out haul.mcap --can-log haul.blf
"""

#: Fastest the driver goes on the tracks [m/s] (5 m/s plus the human wander's 12 %), to size
#: a random track for a duration.
_TRACK_SPEED_MAX = 5.6




def simulate(
    track: Annotated[str, typer.Option(help=TRACK_HELP)]
    = "haul-road",
    duration: Annotated[
        float, typer.Option(help="seconds of driving", min=0.1, max=MAX_SECONDS)] = 120.0,
    seed: Annotated[
        int, typer.Option(help="seed for the random track, the driver's wander and sensor noise",
                          min=0, max=MAX_SEED)
    ] = 0,
    out: Annotated[Path, typer.Option(help="MCAP file to write")] = Path("sim.mcap"),
    can_log: Annotated[
        Path | None, typer.Option(help="also write the CAN side (.blf .asc .log .trc .csv)")
    ] = None,
    bus_load: Annotated[
        float,
        typer.Option(help="background J1939 traffic up to this many frames/s in all",
                     min=0.0, max=4000.0),  # MAX_BUS_LOAD: a 500 kbit/s bus at full load
    ] = 0.0,
    site: Annotated[str, typer.Option(help="site whose ground to drive on")] = "default",
    driver: Annotated[
        str,
        typer.Option(help="human (line, speed and briskness wander, seeded) | steady (every "
                     "lap alike)"),
    ] = "human",
    home: Annotated[Path | None, typer.Option(help="workspace (ADT_HOME, ./.adt)")] = None,
    json_out: JsonOption = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="no progress bar")] = False,
) -> None:
    """Drive the dynamic truck on a track and write sensor + /truth channels to MCAP."""
    from adt.errors import ConfigError
    from adt.simulator import HUMAN_VARIATION, STEADY, simulate_drive, write_recording_mcap
    from adt.tracks import load_track

    variations = {"human": HUMAN_VARIATION, "steady": STEADY}
    if driver not in variations:
        raise ConfigError(f"--driver must be human or steady, got '{driver}'")
    check_output_file(out)
    if can_log is not None:
        check_output_file(can_log, (".blf", ".asc", ".log", ".trc", ".csv"))
    params = site_vehicle_params(site, Workspace.resolve(home))
    length = duration * _TRACK_SPEED_MAX + 100.0
    trk = load_track(track, seed=seed, length=length)
    t0 = time.perf_counter()
    with Progress(
        TextColumn("simulate"), BarColumn(), TimeRemainingColumn(),
        console=stderr, disable=quiet or json_out, transient=True,
    ) as bar:
        task = bar.add_task("drive", total=1.0)
        rec = simulate_drive(
            trk, duration, seed=seed, params=params, variation=variations[driver],
            progress=lambda f: bar.update(task, completed=f),
        )
    messages = write_recording_mcap(rec, out, site=site)
    frames = 0
    if can_log is not None:
        from adt.simulator import write_can_log

        frames = write_can_log(can_log, rec.streams, bus_load=bus_load, seed=seed)
    payload = {
        "out": str(out),
        "can_log": str(can_log) if can_log else None,
        "track": trk.name,
        "site": site,
        "seed": seed,
        "driver": driver,
        "duration_s": duration,
        "messages": messages,
        "can_frames": frames,
        "alpha_max_deg": math.degrees(rec.alpha_max),
        "phi_max_deg": math.degrees(float(abs(rec.trace.phi).max())),
        "wall_s": round(time.perf_counter() - t0, 3),
    }
    if json_out:
        emit_json(payload)
    elif not quiet:
        stdout.print(
            f"wrote {out} ({messages} messages"
            + (f"; {can_log}: {frames} frames" if can_log else "")
            + f"), {duration:g} s on {trk.name}: max |alpha| {payload['alpha_max_deg']:.2f} deg"
        )


def register(app: typer.Typer) -> None:
    """Add ``adt simulate``."""
    app.command(
        short_help=help_summary(simulate.__doc__),
        help=(simulate.__doc__ or "") + _EXAMPLE,
    )(simulate)
