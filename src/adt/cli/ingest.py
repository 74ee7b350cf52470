"""``adt ingest``: recordings (MCAP, rosbag2 bags, CAN logs) to a clean, versioned dataset."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from adt.cli import _executor_options as ex
from adt.cli._common import JsonOption, Workspace, emit_json, help_summary, stderr
from adt.cli._ranges import MAX_JOBS
from adt.cli._stages import Stages
from adt.errors import ConfigError, DatasetError

if TYPE_CHECKING:
    from adt.pipeline import FileResult, SiteConfig

_EXAMPLE = """
Example:

  adt ingest haul.mcap haul.blf --site default --jobs 2 --json
  adt ingest bags/haul_2026-03-02 bags/old_humble_bag_0.db3 --site-file ros2-truck.toml
  adt ingest day/*.mcap --executor ray --ray-address ray://head:10001
"""


def _site(site: str | None, site_file: Path | None, sites_dir: Path) -> SiteConfig:
    from adt.pipeline import load_site, load_site_file

    if site is not None and site_file is not None:
        raise ConfigError("give --site or --site-file, not both")
    if site_file is not None:
        return load_site_file(site_file)
    return load_site(site or "default", sites_dir)


def ingest_command(
    files: Annotated[list[Path], typer.Argument(
        metavar="FILE", help="MCAP files, rosbag2 bag folders (MCAP or SQLite storage), .db3 "
        "files and CAN logs (.blf .asc .log .trc .csv, optionally .gz)")],
    site: Annotated[str | None, typer.Option(help="site name: <home>/sites/NAME.toml or built in")]
    = None,
    site_file: Annotated[Path | None, typer.Option(help="site TOML file")] = None,
    dbc: Annotated[Path | None, typer.Option(help="DBC for CAN logs (default: shipped)")]
    = None,
    out: Annotated[Path | None, typer.Option(help="dataset folder (default: "
                                             "<home>/datasets/<id>)")] = None,
    jobs: Annotated[int | None, typer.Option(
        help="files in parallel (default: 1 locally, every CPU on Ray)", min=1,
        max=MAX_JOBS)] = None,
    executor: ex.Executor = "local",
    ray_address: ex.RayAddress = None,
    strict: Annotated[bool, typer.Option("--strict", help="any rejected file fails the run")]
    = False,
    json_out: JsonOption = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="no stage lines or summary")] = False,
    home: Annotated[Path | None, typer.Option(help="workspace (default: $ADT_HOME or .adt)")]
    = None,
) -> None:
    """Read recordings, estimate sideslip with an EKF + RTS smoother, write a dataset.

    Inputs: MCAP files; rosbag2 bag folders (metadata.yaml and its split files, MCAP or SQLite
    storage); a .db3 file alone (read as its folder's bag when the folder's metadata.yaml
    lists it); CAN logs decoded with --dbc. The site (--site, --site-file) says which topic
    field or DBC signal is which quantity. Each file's warnings (a truncated file, a duplicate
    input) and rejections are printed on stderr, one line each; a file that lacks signals is
    refused naming all of them and the file's topics.
    """
    from adt.pipeline import ingest
    from adt.workflows import executor_for  # the command's imports, when it runs

    ws = Workspace.resolve(home)
    cfg = _site(site, site_file, ws.home / "sites")
    stages = Stages("ingest", enabled=not (json_out or quiet))

    def step(res: FileResult) -> None:
        q = res.quality
        stages(f"{Path(res.path).name}: " + (f"{q.rows} rows, {q.segments} segment(s)"
                                              if q is not None and res.rejection is None
                                              else "rejected (reason below)"))

    site_dbc = Path(cfg.dbc) if cfg.dbc else None
    stages(f"reading {len(files)} input(s) with site '{cfg.name}' ({executor} executor)")
    with executor_for(executor, jobs=jobs, ray_address=ray_address) as pool:
        result = ingest([str(f) for f in files], cfg, executor=pool, dbc=dbc or site_dbc,
                        out=out, datasets_root=ws.home / "datasets", strict=strict,
                        progress=step)
    for w in result.warnings:
        stderr.print(f"warning: {w}", highlight=False, markup=False, soft_wrap=True)
    for r in result.rejected:
        stderr.print(f"rejected: {r.reason}", highlight=False, markup=False, soft_wrap=True)
    if result.dataset is None:
        raise DatasetError(f"every input file was rejected ({len(result.rejected)}); "
                           "no dataset written",
                           details={"rejected": [r.model_dump() for r in result.rejected],
                                    "warnings": result.warnings})
    payload = {
        "dataset": str(result.dataset),
        "id": result.id,
        "created": result.created,
        "rows": result.rows,
        "segments": result.segments,
        "files": result.files,
        "rejected": [r.model_dump() for r in result.rejected],
        "warnings": result.warnings,
        "outliers_gated": result.metadata.quality.outliers_gated if result.metadata else 0,
    }
    if json_out:
        emit_json(payload)
    elif not quiet:
        verb = "wrote" if result.created else "reused"
        stderr.print(f"{verb} {result.dataset}: {result.rows} rows, {result.segments} "
                     f"segment(s) from {len(result.files)} file(s), "
                     f"{len(result.rejected)} rejected", highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    """Add ``adt ingest``."""
    app.command(
        name="ingest", short_help=help_summary(ingest_command.__doc__),
        help=(ingest_command.__doc__ or "") + _EXAMPLE,
    )(ingest_command)
