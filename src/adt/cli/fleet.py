"""``adt fleet simulate``: simulated trucks against a running training service, the loop
from telemetry to drift, retrain, canary and promotion as a timeline and a table."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Any

import typer

from adt.cli import _executor_options as ex
from adt.cli._common import JsonOption, emit_json, stderr, stdout
from adt.cli._ranges import MAX_JOBS
from adt.errors import ConfigError

fleet_app = typer.Typer(
    rich_markup_mode=None, name="fleet", no_args_is_help=True,
    help="A simulated fleet against the training service (adt serve --service).\n\n"
    "Example: adt fleet simulate --trucks 6 --sites A,B --days 4 --change A:soft-ground@2 "
    "--registry http://127.0.0.1:8765 --home /srv/adt")


def render(result: Any) -> str:
    """The timeline and the tracking table as text."""
    from adt.fleetsim import round_label

    lines = ["timeline:"]
    for e in result.timeline:
        lines.append(f"  day {e.day} {round_label(e.round):<8} {e.site or '-':<6} {e.text}")
    lines += ["", "tracking per site and day (means over the drives of each drive's figure):",
              f"  {'site':<6}{'day':>4}  {'ground':<13}{'drives':>6}  {'lat rms [m]':>11}"
              f"  {'lat mean [m]':>12}  {'disc [rad]':>10}  models"]
    for r in result.table:
        versions = ", ".join(f"{v} x{n}" for v, n in r.versions.items())

        def num(x: float | None, fmt: str) -> str:
            return "-" if x is None else format(x, fmt)

        lines.append(f"  {r.site:<6}{r.day:>4}  {r.ground:<13}{r.drives:>6}  "
                     f"{num(r.lat_err_rms_m, '.4f'):>11}  {num(r.lat_err_mean_m, '.4f'):>12}"
                     f"  {num(r.discrepancy_rms_rad, '.5f'):>10}  {versions}")
    lines += ["", "aliases: " + ", ".join(f"{k}=v{v}" for k, v in result.aliases.items()),
              f"wall time: {result.wall_s:.0f} s"]
    return "\n".join(lines)


@fleet_app.command("simulate")
def simulate(
    registry: Annotated[str, typer.Option(
        help="the training service's URL (adt serve --service); its token in "
        "$ADT_REGISTRY_TOKEN (write; admin with --worse-candidate)")],
    trucks: Annotated[int, typer.Option(help="trucks, spread over the sites in turn",
                                        min=1, max=100)] = 6,
    sites: Annotated[str, typer.Option(
        help="comma-separated site names (lower-cased: site-a); their files are written "
        "into the service's --home")] = "A,B",
    days: Annotated[int, typer.Option(help="days to drive", min=1, max=60)] = 4,
    change: Annotated[list[str] | None, typer.Option(
        help="SITE:GROUND@DAY: from that day the site drives on GROUND's ground (a site "
        "file: soft-ground); repeat")] = None,
    seed: Annotated[int, typer.Option(help="seed of everything simulated", min=0,
                                      max=2**31 - 1)] = 0,
    worse_candidate: Annotated[bool, typer.Option(
        "--worse-candidate", help="the drifting site's retrained candidate, its alpha "
        "tripled, goes on the canary by an admin's act instead (it must be rolled back)")]
    = False,
    drives_per_day: Annotated[int, typer.Option(help="drives of each truck a day", min=1,
                                                max=100)] = 6,
    drive_seconds: Annotated[float, typer.Option(help="simulated time of a drive [s]",
                                                 min=10.0, max=3600.0)] = 30.0,
    record_seconds: Annotated[float, typer.Option(
        help="each truck's recording of a day [s]", min=30.0, max=3600.0)] = 150.0,
    bootstrap_seconds: Annotated[float, typer.Option(
        help="the recording each site's first model is made of on day 0 [s]", min=30.0,
        max=7200.0)] = 240.0,
    gate_laps: Annotated[float, typer.Option(
        help="laps of the service's closed-loop gate on a retrain (a short run sees only "
        "the track's easy part)", min=0.05, max=10.0)] = 1.0,
    home: Annotated[Path | None, typer.Option(
        help="the service's workspace, whose sites/ gets the simulated sites' files "
        "(default $ADT_HOME or ./.adt)")] = None,
    jobs: Annotated[int, typer.Option(help="trucks driving at once", min=1,
                                      max=MAX_JOBS)] = 2,
    executor: ex.Executor = "local",
    ray_address: ex.RayAddress = None,
    json_out: JsonOption = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="no progress lines")] = False,
) -> None:
    """Drive simulated trucks for days against a running training service: each drive
    resolves site-NAME as its truck (a canary truck gets the canary) through the truck's
    cache, runs the gray-box MPC with EKF feedback on the dynamic truck and reports its
    telemetry; each day ends with every truck's recording pushed. A site whose ground
    changes (--change) drifts: the timeline shows what the service did about it (drift
    detected, retrain, canary, promotion or rollback) and the table the tracking error
    per site and day. The same seed on a fresh service gives the same run.

    Example: adt fleet simulate --trucks 6 --sites A,B --days 4 --change A:soft-ground@2
    --registry http://127.0.0.1:8765
    """
    from adt.fleetsim import FleetSettings, parse_change, simulate_fleet, site_names
    from adt.registry import TOKEN_ENV
    from adt.workflows import executor_for

    if not registry.lower().startswith(("http://", "https://")):
        raise ConfigError("adt fleet simulate needs the service's URL: --registry http(s)://")
    from pydantic import ValidationError

    try:
        settings = FleetSettings(
            trucks=trucks, sites=site_names(sites), days=days,
            changes=[parse_change(c) for c in change or []], seed=seed,
            worse_candidate=worse_candidate, drives_per_day=drives_per_day,
            drive_s=drive_seconds, record_s=record_seconds, bootstrap_s=bootstrap_seconds,
            gate_laps=gate_laps)
    except ValidationError as exc:
        msg = str(exc.errors()[0]["msg"]).removeprefix("Value error, ")
        raise ConfigError(f"adt fleet simulate: {msg}") from None
    ws_home = home or Path(os.environ.get("ADT_HOME", ".adt"))
    if not (ws_home / "sites").is_dir():
        (ws_home / "sites").mkdir(parents=True, exist_ok=True)

    def say(line: str) -> None:
        if not (quiet or json_out):
            stderr.print(line, highlight=False, markup=False, soft_wrap=True)

    with executor_for(executor, jobs=jobs, ray_address=ray_address) as pool:
        result = simulate_fleet(settings, registry, ws_home, pool,
                                token=os.environ.get(TOKEN_ENV) or None, progress=say)
    if json_out:
        emit_json(result.model_dump(mode="json"))
        return
    stdout.print(render(result), highlight=False, markup=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    """Add ``adt fleet``."""
    app.add_typer(fleet_app, name="fleet")
