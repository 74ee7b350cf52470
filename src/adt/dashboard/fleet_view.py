"""The trucks page's data, from the service's fleet: the trucks (site, version, last report,
drives), each drive's figures over time as plot series per truck, each site's medians, and
the rollouts of a canary with the figures that decided them."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from adt.dashboard.formatting import parse_time
from adt.pipeline import known_sites
from adt.service import DrivePoint, Rollout, TruckSummary

if TYPE_CHECKING:
    from adt.service import TrainingService

#: Most drives the plots draw (the newest), trucks the table lists, rollouts listed.
MAX_PLOTTED = 5000
MAX_TRUCKS = 500
MAX_ROLLOUTS = 50
#: The figures plotted per drive: (key, what the axis says, its title, factor from SI to
#: shown).
PLOTTED = (("discrepancy_rms_rad", "RMS [mrad]",
            "Discrepancy of the labels from the registered model (RMS per drive)", 1000.0),
           ("lat_err_rms_m", "RMS [m]", "Lateral error of the MPC (RMS per drive)", 1.0),
           ("outside_share", "share [%]", "Samples outside the model's trained domain", 100.0))


@dataclass(frozen=True)
class TrucksPage:
    """Everything the trucks page shows."""

    site: str
    """the site it is restricted to ('' for all)"""
    sites: list[str]
    trucks: list[TruckSummary]
    drives: int
    """drives plotted"""
    plot: dict[str, Any]
    """the plots' data (:func:`plot_data`)"""
    medians: list[tuple[str, dict[str, Any]]]
    """each site's medians over its model's last drives (``adt sites show``'s)"""
    rollouts: list[Rollout]


def _epoch(value: str) -> float | None:
    t = parse_time(value)
    return None if t is None else t.timestamp()


def plot_data(drives: list[DrivePoint]) -> dict[str, Any]:
    """The drives as plot series, one per truck: ``t`` (its drives' ends [s since 1970],
    ascending), each of :data:`PLOTTED` shown scaled (null where a drive had nothing to
    measure it by), and ``drives`` (each point's ``drive version``); the page's script
    aligns the trucks' series (``uPlot.join``)."""
    timed = sorted(((t, d) for d in drives if (t := _epoch(d.ended_at)) is not None),
                   key=lambda td: td[0])
    by_truck: dict[str, list[tuple[float, DrivePoint]]] = {}
    for t, d in timed:
        by_truck.setdefault(d.truck, []).append((t, d))
    series = []
    for truck in sorted(by_truck):
        own = by_truck[truck]
        sites = sorted({d.site for _, d in own})
        entry: dict[str, Any] = {
            "label": f"{truck} ({', '.join(sites)})", "t": [t for t, _ in own],
            "drives": [f"{d.drive} {d.model_version}{' canary' if d.canary else ''}"
                       for _, d in own]}
        for key, _, _, factor in PLOTTED:
            entry[key] = [None if (v := getattr(d, key)) is None or not math.isfinite(v)
                          else round(v * factor, 6) for _, d in own]
        series.append(entry)
    return {"series": series, "drives": len(timed),
            "metrics": [{"key": k, "label": label, "title": title}
                        for k, label, title, _ in PLOTTED]}


def trucks_page(service: TrainingService, site: str = "") -> TrucksPage:
    """The page of every truck, or of ``site``'s (a ConfigError if no such site)."""
    if site:
        service.check_site(site)
    fleet = service.fleet
    names = known_sites(service.paths.sites)
    drives = fleet.telemetry.points(site=site or None, limit=MAX_PLOTTED)
    shown = [site] if site else sorted({d.site for d in drives})
    return TrucksPage(
        site=site, sites=names,
        trucks=fleet.telemetry.trucks(site=site or None, limit=MAX_TRUCKS),
        drives=len(drives), plot=plot_data(drives),
        medians=[(s, fleet.site_fleet(s)["telemetry"]) for s in shown],
        rollouts=fleet.store.rollouts(site=site or None, limit=MAX_ROLLOUTS)[::-1])

