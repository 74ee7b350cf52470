"""`adt rollouts`: the training service's staged rollouts (a candidate on a site's canary
trucks first), over its URL or on the workspace's own database."""

from __future__ import annotations

from typing import Annotated, Any

import typer

from adt.cli._common import JsonOption, emit_list, emit_model, stderr
from adt.cli.service import MAX_JOB_ID, HomeOption, UrlOption, _service
from adt.errors import ConfigError

rollouts_app = typer.Typer(
    rich_markup_mode=None, name="rollouts", no_args_is_help=True,
    help="Staged rollouts: a candidate that passed the gate runs on a site's canary trucks "
    "(site-NAME-canary) until their telemetry decides.\n\n"
    "Example: adt rollouts list --registry http://depot:8765")

RolloutArg = Annotated[int, typer.Argument(help="rollout id", min=1, max=MAX_JOB_ID)]
WhoOption = Annotated[str | None, typer.Option(
    "--who", help="who acts, for the alias history (default: the token's name)")]


def _line(r: Any) -> str:
    fig = r.figures
    verdict = ""
    if "change_pct" in fig:
        verdict = (f"  {fig['metric']} {fig['canary']:.4g} vs {fig['incumbent']:.4g} "
                   f"({fig['change_pct']:+.1f} %)")
    elif r.state == "active":
        verdict = (f"  {fig.get('canary_drives', 0)} of {fig.get('needed', r.drives)} "
                   "canary drives")
    return (f"{r.id}\t{r.site}\t{r.state}\t{r.candidate} (incumbent {r.incumbent or '-'})\t"
            f"{','.join(r.trucks)}{verdict}")


@rollouts_app.command("list")
def list_rollouts(
    site: Annotated[str | None, typer.Option(help="only this site's")] = None,
    state: Annotated[str | None, typer.Option(
        help="active | promoted | rolled_back | stopped")] = None,
    registry: UrlOption = None, home: HomeOption = None, json_out: JsonOption = False,
) -> None:
    """Rollouts, oldest first: id, site, state, candidate and incumbent, canary trucks, the
    figures that decided (or how many canary drives are in).

    Example: adt rollouts list --state active --registry http://depot:8765
    """
    if state not in (None, "active", "promoted", "rolled_back", "stopped"):
        raise ConfigError(f"--state {state}: use active, promoted, rolled_back or stopped")
    emit_list("rollouts", _service(home, registry).rollouts(site=site, state=state), _line,
              json_out)


@rollouts_app.command("show")
def show_rollout(rollout: RolloutArg, registry: UrlOption = None, home: HomeOption = None,
                 json_out: JsonOption = False) -> None:
    """One rollout: its trucks, the comparison's metric and margin, its state, the figures.

    Example: adt rollouts show 3
    """
    emit_model(_service(home, registry).rollout(rollout), json_out)


@rollouts_app.command("start")
def start_rollout(
    site: Annotated[str, typer.Option(help="the site")],
    version: Annotated[str, typer.Option(help="the registered version to try (v7)")],
    truck: Annotated[list[str] | None, typer.Option(
        help="a canary truck (repeat; default: the site policy's canary_trucks)")] = None,
    who: WhoOption = None, registry: UrlOption = None, home: HomeOption = None,
    json_out: JsonOption = False,
) -> None:
    """Put a registered version on a site's canary trucks by hand (an admin's act; no
    gate): judged by the site's policy like a retrain's candidate.

    Example: adt rollouts start --site quarry-a --version v7 --truck T07 --truck T12
    """
    r = _service(home, registry).start_rollout(site, version, list(truck or []) or None,
                                               who=who)
    if not json_out:
        stderr.print(f"rollout {r.id}: {r.candidate} on {r.canary_alias} for "
                     f"{', '.join(r.trucks)}", highlight=False, markup=False)
    emit_model(r, json_out)


@rollouts_app.command("stop")
def stop_rollout(rollout: RolloutArg, who: WhoOption = None, registry: UrlOption = None,
                 home: HomeOption = None, json_out: JsonOption = False) -> None:
    """End an active rollout: its canary trucks go back to the incumbent (an admin's act).

    Example: adt rollouts stop 3
    """
    r = _service(home, registry).stop_rollout(rollout, who=who)
    if not json_out:
        stderr.print(f"rollout {r.id}: {r.state}", highlight=False, markup=False)
    emit_model(r, json_out)


@rollouts_app.command("promote")
def promote_rollout(rollout: RolloutArg, who: WhoOption = None, registry: UrlOption = None,
                    home: HomeOption = None, json_out: JsonOption = False) -> None:
    """End an active rollout by moving site-NAME to its candidate now, whatever the figures
    say so far (an admin's act; they are kept with it).

    Example: adt rollouts promote 3
    """
    r = _service(home, registry).promote_rollout(rollout, who=who)
    if not json_out:
        stderr.print(f"rollout {r.id}: {r.state}", highlight=False, markup=False)
    emit_model(r, json_out)


def register(app: typer.Typer) -> None:
    """Add ``adt rollouts``."""
    app.add_typer(rollouts_app, name="rollouts")
