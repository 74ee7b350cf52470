"""adt.pipeline: recordings (MCAP, CAN logs) to clean, versioned datasets.

Readers are adapters at the edge (:mod:`~adt.pipeline.mcap.reader`,
:mod:`~adt.pipeline.can_source` over :mod:`adt.pipeline.can`); the site map
(:mod:`~adt.pipeline.site`) says which field is which quantity; cleaning
(:mod:`~adt.pipeline.segments`, :mod:`~adt.pipeline.state_estimation`, with the EKF and RTS
smoother of :mod:`adt.estimation`) never sees a file; :mod:`~adt.pipeline.dataset` writes and
loads the result; :func:`~adt.pipeline.ingestion.ingest` runs it all.

Public names are loaded on first use, so importing one submodule stays cheap.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from adt.lazy import attach

if TYPE_CHECKING:
    from adt.pipeline.can.dbc import load_dbc
    from adt.pipeline.can.pgn import with_source_address
    from adt.pipeline.can_source import read_can_source
    from adt.pipeline.dataset import (
        METADATA_FILE,
        Dataset,
        DatasetMetadata,
        file_sha256,
        load_dataset,
        verify_dataset,
        write_dataset,
    )
    from adt.pipeline.ingestion import FileResult, FileTask, IngestResult, ingest, ingest_file
    from adt.pipeline.mcap.reader import read_mcap
    from adt.pipeline.mcap.rosbag2 import BAG_METADATA, bag_sha256, bag_split_files, is_rosbag2
    from adt.pipeline.site import (
        RetrainingPolicy,
        SiteConfig,
        known_sites,
        load_site,
        load_site_file,
    )
    from adt.pipeline.state_estimation import estimate

_EXPORTS = {
    "BAG_METADATA": "adt.pipeline.mcap.rosbag2",
    "Dataset": "adt.pipeline.dataset",
    "DatasetMetadata": "adt.pipeline.dataset",
    "FileResult": "adt.pipeline.ingestion",
    "FileTask": "adt.pipeline.ingestion",
    "IngestResult": "adt.pipeline.ingestion",
    "METADATA_FILE": "adt.pipeline.dataset",
    "RetrainingPolicy": "adt.pipeline.site",
    "SiteConfig": "adt.pipeline.site",
    "bag_sha256": "adt.pipeline.mcap.rosbag2",
    "estimate": "adt.pipeline.state_estimation",
    "file_sha256": "adt.pipeline.dataset",
    "ingest": "adt.pipeline.ingestion",
    "ingest_file": "adt.pipeline.ingestion",
    "is_rosbag2": "adt.pipeline.mcap.rosbag2",
    "known_sites": "adt.pipeline.site",
    "load_dataset": "adt.pipeline.dataset",
    "load_dbc": "adt.pipeline.can.dbc",
    "load_site": "adt.pipeline.site",
    "load_site_file": "adt.pipeline.site",
    "read_can_source": "adt.pipeline.can_source",
    "read_mcap": "adt.pipeline.mcap.reader",
    "bag_split_files": "adt.pipeline.mcap.rosbag2",
    "verify_dataset": "adt.pipeline.dataset",
    "with_source_address": "adt.pipeline.can.pgn",
    "write_dataset": "adt.pipeline.dataset",
}

__all__ = [
    "BAG_METADATA",
    "METADATA_FILE",
    "Dataset",
    "DatasetMetadata",
    "FileResult",
    "FileTask",
    "IngestResult",
    "RetrainingPolicy",
    "SiteConfig",
    "bag_sha256",
    "bag_split_files",
    "estimate",
    "file_sha256",
    "ingest",
    "ingest_file",
    "is_rosbag2",
    "known_sites",
    "load_dataset",
    "load_dbc",
    "load_site",
    "load_site_file",
    "read_can_source",
    "read_mcap",
    "verify_dataset",
    "with_source_address",
    "write_dataset",
]

__getattr__, __dir__ = attach(__name__, _EXPORTS)
