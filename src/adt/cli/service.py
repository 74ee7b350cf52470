"""`adt push`, `adt jobs` and `adt sites`: the training service (`adt serve --service`) from
the command line, over its URL or on the workspace's own database."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from adt.cli._common import (
    JsonOption,
    Workspace,
    emit_json,
    emit_list,
    emit_model,
    help_summary,
    print_plain,
    stderr,
)
from adt.errors import ConfigError

if TYPE_CHECKING:
    from adt.service import Job

jobs_app = typer.Typer(
    rich_markup_mode=None, name="jobs", no_args_is_help=True,
    help="The training service's jobs: ingest per recording, retrain per site.\n\n"
    "Example: adt jobs list --registry http://depot:8765 --state failed")
sites_app = typer.Typer(
    rich_markup_mode=None, name="sites", no_args_is_help=True,
    help="The sites as the training service sees them: policy, recordings, datasets, model."
    "\n\nExample: adt sites show quarry-a --registry http://depot:8765")
submit_app = typer.Typer(rich_markup_mode=None, name="submit", no_args_is_help=True,
                         help="Queue a job by hand.\n\nExample: adt jobs submit retrain "
                         "--site quarry-a")

HomeOption = Annotated[Path | None, typer.Option(
    "--home", help="workspace of the service (default $ADT_HOME or ./.adt)")]
UrlOption = Annotated[str | None, typer.Option(
    "--registry", help="the service's http(s):// URL (default $ADT_REGISTRY; token: "
    "$ADT_REGISTRY_TOKEN); a folder or none: the home's own service database")]
#: Largest job id (SQLite's integer).
MAX_JOB_ID = (1 << 63) - 1
JobArgument = Annotated[int, typer.Argument(help="job id", min=1, max=MAX_JOB_ID)]
#: Exit status of ``adt jobs wait`` when a job failed or was cancelled.
EXIT_JOB_FAILED = 3


def _service(home: Path | None, registry: str | None) -> Any:
    """The service at the URL, else the home's database."""
    from adt.registry import TOKEN_ENV
    from adt.service import LocalService, ServiceClient

    ws = Workspace.resolve(home, registry)
    if ws.registry_is_url:
        return ServiceClient(str(ws.registry), os.environ.get(TOKEN_ENV) or None)
    return LocalService(ws.home, Path(ws.registry))


def _job_line(j: Any) -> str:
    what = j.inputs.get("recording") or f"{len(j.inputs.get('datasets', []))} dataset(s)"
    out = j.outputs.get("dataset") or j.outputs.get("version") or ""
    tail = f"  {j.error}" if j.error else (f"  -> {out}" if out else "")
    return f"{j.id}\t{j.kind}\t{j.site}\t{j.state}\t{what}{tail}"


def push(
    paths: Annotated[list[Path], typer.Argument(
        metavar="FILE_OR_BAG_FOLDER", help="recordings: MCAP files, CAN logs, rosbag2 bag "
        "folders (each bag goes up as one recording)")],
    site: Annotated[str, typer.Option(help="the site they were driven at")],
    registry: Annotated[str | None, typer.Option(
        help="the service's URL (default $ADT_REGISTRY; a token with the write role in "
        "$ADT_REGISTRY_TOKEN)")] = None,
    json_out: JsonOption = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="no line per recording")] = False,
) -> None:
    """Upload recordings to the training service (streamed; the server recomputes each
    sha256 and keeps nothing that does not match). A recording it holds already is
    recognised and not stored twice. Each new one gets an ingest job.

    Example: adt push day-12/*.mcap bags/haul_2026-03-02 --site quarry-a --registry http://depot:8765
    """
    from adt.registry import TOKEN_ENV
    from adt.service import ServiceClient

    url = registry or os.environ.get("ADT_REGISTRY", "")
    if not url.lower().startswith(("http://", "https://")):
        raise ConfigError("adt push needs the service's URL: give --registry http(s)://... "
                          "or set $ADT_REGISTRY")
    client = ServiceClient(url, os.environ.get(TOKEN_ENV) or None)
    receipts = []
    for path in paths:
        got = client.push(path, site)
        receipts.append(got)
        if not (quiet or json_out):
            r = got.recording
            what = (f"new, ingest job {got.job}" if got.created
                    else f"held already ({r.state})")
            stderr.print(f"{path}: {r.id} ({r.size} bytes, {what})", highlight=False,
                         markup=False, soft_wrap=True)
    if json_out:
        emit_json({"recordings": [r.model_dump(mode="json") for r in receipts]})


@jobs_app.command("list")
def list_jobs(
    state: Annotated[str | None, typer.Option(
        help="queued | running | succeeded | failed | cancelled")] = None,
    site: Annotated[str | None, typer.Option(help="only this site's")] = None,
    kind: Annotated[str | None, typer.Option(help="ingest | retrain")] = None,
    limit: Annotated[int, typer.Option(help="the newest N", min=1, max=10_000)] = 100,
    registry: UrlOption = None, home: HomeOption = None, json_out: JsonOption = False,
) -> None:
    """Jobs, oldest first: id, kind, site, state, input, result or error.

    Example: adt jobs list --state failed --registry http://depot:8765
    """
    if state not in (None, "queued", "running", "succeeded", "failed", "cancelled"):
        raise ConfigError(f"--state {state}: use queued, running, succeeded, failed or "
                          "cancelled")
    if kind not in (None, "ingest", "retrain"):
        raise ConfigError(f"--kind {kind}: use ingest or retrain")
    jobs = _service(home, registry).jobs(state=state, site=site, kind=kind, limit=limit)
    emit_list("jobs", jobs, _job_line, json_out)


@jobs_app.command("show")
def show_job(job: JobArgument,
             registry: UrlOption = None, home: HomeOption = None,
             json_out: JsonOption = False) -> None:
    """One job: state, attempts, inputs, outputs, error, timings.

    Example: adt jobs show 12
    """
    emit_model(_service(home, registry).job(job), json_out)


@jobs_app.command("logs")
def job_logs(job: JobArgument,
             registry: UrlOption = None, home: HomeOption = None,
             json_out: JsonOption = False) -> None:
    """A job's log lines.

    Example: adt jobs logs 12
    """
    lines = _service(home, registry).logs(job)
    if json_out:
        emit_json({"job": job, "lines": lines})
        return
    for line in lines:
        print_plain(line)


def _print_state(job: Job, json_out: bool) -> None:
    """A job after an action: its JSON, or one line of its state on stderr."""
    if json_out:
        emit_json(job.model_dump(mode="json"))
    else:
        stderr.print(f"job {job.id}: {job.state}", highlight=False, markup=False)


@jobs_app.command("cancel")
def cancel_job(job: JobArgument,
               registry: UrlOption = None, home: HomeOption = None,
               json_out: JsonOption = False) -> None:
    """Cancel a queued or running job (a running one's result is dropped when it ends).

    Example: adt jobs cancel 12
    """
    _print_state(_service(home, registry).cancel(job), json_out)


@jobs_app.command("retry")
def retry_job(job: JobArgument,
              registry: UrlOption = None, home: HomeOption = None,
              json_out: JsonOption = False) -> None:
    """Queue a failed or cancelled job again.

    Example: adt jobs retry 12
    """
    _print_state(_service(home, registry).retry(job), json_out)


@jobs_app.command("wait")
def wait_jobs(
    jobs: Annotated[list[int] | None, typer.Argument(
        metavar="[JOB...]", help="job ids (default: every queued or running job)", min=1,
        max=MAX_JOB_ID)] = None,
    timeout: Annotated[float, typer.Option(help="give up after [s]", min=0.1, max=7 * 86_400)]
    = 3600.0,
    registry: UrlOption = None, home: HomeOption = None, json_out: JsonOption = False,
) -> None:
    """Wait until the jobs end: exit 0 when all succeeded, 3 when one failed or was
    cancelled (named), 2 on timeout.

    Example: adt jobs wait 12 13 --timeout 600
    """
    from adt.service import wait_for

    svc = _service(home, registry)
    ids = list(jobs or [])
    if not ids:
        ids = [j.id for state in ("queued", "running") for j in svc.jobs(state=state)]
    done = wait_for(svc, ids, timeout) if ids else []
    bad = [j for j in done if j.state != "succeeded"]
    if json_out:
        emit_json({"jobs": [j.model_dump(mode="json") for j in done],
                   "failed": [j.id for j in bad]})
    else:
        for j in done:
            print_plain(_job_line(j))
    if bad:
        first = bad[0]
        if not json_out:
            stderr.print(f"job {first.id} ({first.kind}, {first.site}) {first.state}: "
                         f"{first.error or 'no reason given'}", highlight=False, markup=False,
                         soft_wrap=True)
        raise typer.Exit(EXIT_JOB_FAILED)


@submit_app.command("retrain")
def submit_retrain(
    site: Annotated[str, typer.Option(help="the site to retrain on its accepted recordings")],
    registry: UrlOption = None, home: HomeOption = None, json_out: JsonOption = False,
) -> None:
    """Queue a retrain of a site, gated as its policy says (defaults without one).

    Example: adt jobs submit retrain --site quarry-a
    """
    j = _service(home, registry).submit_retrain(site)
    if json_out:
        emit_json(j.model_dump(mode="json"))
    else:
        stderr.print(f"job {j.id}: retrain of {site} on {len(j.inputs['datasets'])} "
                     "dataset(s), queued", highlight=False, markup=False)


@sites_app.command("list")
def list_sites(registry: UrlOption = None, home: HomeOption = None,
               json_out: JsonOption = False) -> None:
    """Every site: its model, recordings, new driving, whether it has a policy.

    Example: adt sites list
    """
    emit_list("sites", _service(home, registry).sites(), _site_line, json_out)


def _site_line(s: Any) -> str:
    policy = "policy" if s.policy else "no policy"
    return (f"{s.name}\t{s.alias}={s.version or '-'}\t{s.accepted}/{s.recordings} "
            f"accepted\t{s.new_minutes:.1f} min new\t{policy}")


@sites_app.command("show")
def show_site(name: Annotated[str, typer.Argument(help="site name")],
              registry: UrlOption = None, home: HomeOption = None,
              json_out: JsonOption = False) -> None:
    """One site: policy, recordings, datasets, its site-NAME version, the last decision.

    Example: adt sites show quarry-a
    """
    emit_model(_service(home, registry).site(name), json_out)


def register(app: typer.Typer) -> None:
    """Add ``adt push``, ``adt jobs`` and ``adt sites``."""
    app.command("push", short_help=help_summary(push.__doc__), help=push.__doc__)(push)
    jobs_app.add_typer(submit_app, name="submit")
    app.add_typer(jobs_app, name="jobs")
    app.add_typer(sites_app, name="sites")

