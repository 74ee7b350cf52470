"""adt.simulator: what writes recordings. The simulated drive (:mod:`~adt.simulator.recording`:
the dynamic truck driven by :mod:`~adt.simulator.driver` along a track, measured by
:mod:`~adt.simulator.sensors`) and its writers: MCAP (:mod:`~adt.simulator.mcap_writer`) and
CAN logs with background traffic (:mod:`~adt.simulator.can_writer`). The pipeline only reads.

Public names are loaded on first use (importing one submodule stays cheap).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from adt.lazy import attach

if TYPE_CHECKING:
    from adt.simulator.can_writer import SIM_START_TIME, write_can_log
    from adt.simulator.driver import HUMAN_VARIATION, STEADY, DriverSettings, PurePursuitDriver
    from adt.simulator.mcap_writer import write_recording_mcap
    from adt.simulator.recording import Recording, simulate_drive
    from adt.simulator.sensors import SensorSampler, SensorSettings, SensorStream

_EXPORTS = {
    "DriverSettings": "adt.simulator.driver",
    "HUMAN_VARIATION": "adt.simulator.driver",
    "PurePursuitDriver": "adt.simulator.driver",
    "Recording": "adt.simulator.recording",
    "SIM_START_TIME": "adt.simulator.can_writer",
    "STEADY": "adt.simulator.driver",
    "SensorSampler": "adt.simulator.sensors",
    "SensorSettings": "adt.simulator.sensors",
    "SensorStream": "adt.simulator.sensors",
    "simulate_drive": "adt.simulator.recording",
    "write_can_log": "adt.simulator.can_writer",
    "write_recording_mcap": "adt.simulator.mcap_writer",
}

__all__ = [
    "HUMAN_VARIATION",
    "SIM_START_TIME",
    "STEADY",
    "DriverSettings",
    "PurePursuitDriver",
    "Recording",
    "SensorSampler",
    "SensorSettings",
    "SensorStream",
    "simulate_drive",
    "write_can_log",
    "write_recording_mcap",
]

__getattr__, __dir__ = attach(__name__, _EXPORTS)
