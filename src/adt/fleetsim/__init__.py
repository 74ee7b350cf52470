"""adt.fleetsim: a simulated fleet against a running training service (``adt fleet
simulate``): trucks that drive days on their sites with the model they resolve through the
cache, report telemetry and upload their recordings at the end of each day, and a site whose
ground changes on a given day; the service's drift, retrain, canary and promotion as they
happen, in a timeline and a table of tracking error per site and day.

Public names are loaded on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from adt.lazy import attach

if TYPE_CHECKING:
    from adt.fleetsim.run import round_label, simulate_fleet
    from adt.fleetsim.settings import FleetSettings, GroundChange, parse_change, site_names

_EXPORTS = {
    "FleetSettings": "adt.fleetsim.settings",
    "GroundChange": "adt.fleetsim.settings",
    "parse_change": "adt.fleetsim.settings",
    "round_label": "adt.fleetsim.run",
    "simulate_fleet": "adt.fleetsim.run",
    "site_names": "adt.fleetsim.settings",
}

__all__ = [
    "FleetSettings",
    "GroundChange",
    "parse_change",
    "round_label",
    "simulate_fleet",
    "site_names",
]

__getattr__, __dir__ = attach(__name__, _EXPORTS)
