"""``adt demo``: the whole chain on built-in defaults, from nothing, in minutes.

Simulate ``haul-road`` and ``test``, ingest both, train on haul-road, validate on test,
evaluate the three MPCs on haul-road, print one summary table. Every figure it prints is
computed in the run.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from adt.cli._common import Workspace, emit_json, stderr, stdout

_EXAMPLE = """
Example:

  adt demo --home /tmp/adt-demo
"""


def demo(
    haul_seconds: Annotated[float, typer.Option(help="seconds driven on haul-road")] = 300.0,
    test_seconds: Annotated[float, typer.Option(help="seconds driven on test")] = 200.0,
    seed: Annotated[int, typer.Option(help="seed of the drives")] = 0,
    home: Annotated[Path | None, typer.Option(help="workspace (ADT_HOME, ./.adt)")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="no progress output")] = False,
) -> None:
    """Simulate, ingest, train, validate and evaluate on built-in data; print the results."""
    from adt.controller.evaluate import evaluate
    from adt.controller.report import write_report
    from adt.gp_training.registration import headline_metrics, register_trained
    from adt.gp_training.settings import GpSettings
    from adt.gp_training.train import train_model
    from adt.gp_training.validation import validate_model
    from adt.pipeline.dataset import load_dataset
    from adt.pipeline.ingest import ingest
    from adt.pipeline.mcap_writer import write_recording_mcap
    from adt.pipeline.site import load_site
    from adt.registry import Registry
    from adt.vehicle.recording import simulate_drive
    from adt.vehicle.tracks import load_track

    ws = Workspace.resolve(home)
    root = ws.home / "demo"
    say = (lambda msg: None) if (quiet or json_out) else (
        lambda msg: stderr.print(f"[bold]demo[/bold] {msg}"))
    t_start = time.perf_counter()
    site = load_site("default", ws.home / "sites")
    params = site.vehicle_params()
    files: dict[str, Path] = {}
    for name, seconds, s in (("haul-road", haul_seconds, seed), ("test", test_seconds, seed + 1)):
        say(f"simulating {seconds:g} s on {name}")
        track = load_track(name, seed=s, length=seconds * 5.5 + 100.0)
        rec = simulate_drive(track, seconds, seed=s, params=params)
        files[name] = root / f"{name}.mcap"
        write_recording_mcap(rec, files[name])
    datasets: dict[str, Any] = {}
    for name, path in files.items():
        say(f"ingesting {path.name} (EKF + RTS smoother)")
        res = ingest([str(path)], site, datasets_root=ws.home / "datasets")
        if res.dataset is None:
            raise RuntimeError(f"demo recording {path} was rejected: {res.rejected}")
        datasets[name] = load_dataset(res.dataset)
    say("training the sideslip GP on haul-road (learned hyperparameters)")
    settings = GpSettings()
    trained = train_model([datasets["haul-road"]], settings)
    reg = Registry(ws.registry)
    version = register_trained(reg, trained, settings, [datasets["haul-road"].id],
                               site="default", extra={"made_by": "adt demo"})
    say(f"registered {version.name}; validating on test")
    val = validate_model(trained.kernel.runtime(), [datasets["test"]],
                         plot_dir=root / "validation")
    say("closed loop: kinematic, kinematic-slip and gray-box MPC on haul-road")
    track = load_track("haul-road")
    result = evaluate(track, sideslip_model=trained.kernel.runtime(), plant_params=params)
    report = write_report(result, root / "report", track)
    wall = time.perf_counter() - t_start
    open_loop = {"haul-road held-out": headline_metrics(trained.test_metrics),
                 "test": headline_metrics(val)}
    closed = {n: {"lat_err_max_m": m.lat_err_max_m, "lat_err_mean_m": m.lat_err_mean_m,
                  "lat_err_rms_m": m.lat_err_rms_m, "solve_ms_median": m.solve_ms_median,
                  "completed": m.completed} for n, m in result.metrics.items()}
    if json_out:
        emit_json({"report": str(report), "version": version.name, "open_loop": open_loop,
                   "controllers": closed, "wall_s": round(wall, 1)})
        return
    table = Table(title=f"adt demo ({wall:.0f} s): sideslip model {version.name}")
    for col in ("", "alpha MAE [deg]", "alpha max [deg]", "v_y err mean [%]",
                "v_y err max [%]"):
        table.add_column(col, justify="right" if col else "left")
    for name, m in open_loop.items():
        table.add_row(f"GP on {name}", *(f"{m.get(k, float('nan')):.2f}" for k in (
            "alpha_mae_deg", "alpha_max_deg", "vy_err_mean_pct", "vy_err_max_pct")))
    table.add_row("alpha = 0 on test", f"{open_loop['test']['zero_alpha_mae_deg']:.2f}", "",
                  f"{open_loop['test']['zero_vy_err_mean_pct']:.0f}", "")
    mpc = Table(title="MPC on haul-road (dynamic truck, one lap)")
    for col in ("controller", "lat err max [m]", "lat err mean [m]", "lat err RMS [m]",
                "solve median [ms]"):
        mpc.add_column(col, justify="left" if col == "controller" else "right")
    for name, m in closed.items():
        mpc.add_row(name, f"{m['lat_err_max_m']:.2f}", f"{m['lat_err_mean_m']:.3f}",
                    f"{m['lat_err_rms_m']:.3f}", f"{m['solve_ms_median']:.2f}")
    stdout.print(table)
    stdout.print(mpc)
    stdout.print(f"report: {report}")


def register(app: typer.Typer) -> None:
    """Add ``adt demo``."""
    app.command(help=(demo.__doc__ or "").split("\n\n")[0] + "\n" + _EXAMPLE)(demo)
