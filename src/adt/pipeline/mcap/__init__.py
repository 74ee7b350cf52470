"""adt.pipeline.mcap: MCAP recordings and ROS 2 bags (MCAP or SQLite storage) read into
:class:`~adt.pipeline.source_signals.SourceSignals`.

Public names are loaded on first use (importing one submodule stays cheap).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from adt.lazy import attach

if TYPE_CHECKING:
    from adt.pipeline.mcap.reader import read_mcap, read_mcap_files
    from adt.pipeline.mcap.rosbag2 import bag_info, is_rosbag2, read_rosbag2

_EXPORTS = {
    "bag_info": "adt.pipeline.mcap.rosbag2",
    "is_rosbag2": "adt.pipeline.mcap.rosbag2",
    "read_mcap": "adt.pipeline.mcap.reader",
    "read_mcap_files": "adt.pipeline.mcap.reader",
    "read_rosbag2": "adt.pipeline.mcap.rosbag2",
}

__all__ = [
    "bag_info",
    "is_rosbag2",
    "read_mcap",
    "read_mcap_files",
    "read_rosbag2",
]

__getattr__, __dir__ = attach(__name__, _EXPORTS)
