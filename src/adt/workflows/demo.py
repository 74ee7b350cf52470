"""The whole chain on built-in data: the library behind ``adt demo``.

Simulate ``haul-road`` and ``test``, ingest both, train on haul-road, validate on test, run
the three MPCs on haul-road. Everything lands under ``<root>`` (its own registry included),
so a demo never touches a team's registry.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from adt.errors import ConfigError


@dataclass(frozen=True)
class DemoResult:
    """What the demo computed: open-loop metrics per data set, closed-loop per controller."""

    version: str
    report: Path
    open_loop: dict[str, dict[str, float | None]]
    controllers: dict[str, dict[str, float | bool]]


def run_demo(
    root: Path,
    haul_seconds: float = 300.0,
    test_seconds: float = 200.0,
    seed: int = 0,
    say: Callable[[str], None] = lambda _msg: None,
) -> DemoResult:
    """Run the chain under ``root``; ``say`` gets one line per step."""
    from adt.evaluation import evaluate, write_report
    from adt.gp_training import GpSettings, train_model, validate_model
    from adt.pipeline import ingest, load_dataset, load_site
    from adt.registry import open_registry
    from adt.simulator import simulate_drive, write_recording_mcap
    from adt.tracks import load_track
    from adt.workflows.registration import register_version, trained_version

    if haul_seconds < 60.0 or test_seconds < 20.0:
        raise ConfigError("the demo needs at least 60 s of haul-road and 20 s of test driving")
    site = load_site("default")
    params = site.vehicle_params()
    files: dict[str, Path] = {}
    for name, seconds, s in (("haul-road", haul_seconds, seed), ("test", test_seconds, seed + 1)):
        say(f"simulating {seconds:g} s on {name}")
        track = load_track(name, seed=s, length=seconds * 5.5 + 100.0)
        files[name] = root / f"{name}.mcap"
        write_recording_mcap(simulate_drive(track, seconds, seed=s, params=params), files[name])
    datasets = {}
    for name, path in files.items():
        say(f"ingesting {path.name} (EKF + RTS smoother)")
        res = ingest([str(path)], site, datasets_root=root / "datasets")
        if res.dataset is None:
            raise RuntimeError(f"demo recording {path} was rejected: {res.rejected}")
        datasets[name] = load_dataset(res.dataset)
    say("training the sideslip GP on haul-road (the paper's hyperparameters)")
    settings = GpSettings()
    trained = train_model([datasets["haul-road"]], settings)
    version = register_version(open_registry(root / "registry"), trained_version(
        trained, settings, [datasets["haul-road"].id], site="default",
        extra={"made_by": "adt demo"}))
    say(f"registered {version.name}; validating on test")
    runtime = trained.kernel.runtime()
    val = validate_model(runtime, [datasets["test"]], plot_dir=root / "validation")
    say("closed loop: kinematic, kinematic-slip and gray-box MPC on haul-road")
    track = load_track("haul-road")
    result = evaluate(track, sideslip_model=runtime, plant_params=params)
    report = write_report(result, root / "report", track)
    controllers: dict[str, dict[str, float | bool]] = {
        n: {"lat_err_max_m": m.lat_err_max_m, "lat_err_mean_m": m.lat_err_mean_m,
            "lat_err_rms_m": m.lat_err_rms_m, "solve_ms_median": m.solve_ms_median,
            "completed": m.completed}
        for n, m in result.metrics.items()
    }
    return DemoResult(
        version=version.name, report=report,
        open_loop={"haul-road held-out": trained.test_metrics.headline(),
                   "test": val.headline()},
        controllers=controllers,
    )
