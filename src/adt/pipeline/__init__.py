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
    from adt.pipeline.can_source import read_can_source
    from adt.pipeline.dataset import Dataset, DatasetMetadata, load_dataset, write_dataset
    from adt.pipeline.ingestion import FileTask, IngestResult, ingest, ingest_file
    from adt.pipeline.mcap.reader import read_mcap
    from adt.pipeline.site import RetrainingPolicy, SiteConfig, load_site, load_site_file
    from adt.pipeline.state_estimation import estimate

_EXPORTS = {
    "Dataset": "adt.pipeline.dataset",
    "DatasetMetadata": "adt.pipeline.dataset",
    "FileTask": "adt.pipeline.ingestion",
    "IngestResult": "adt.pipeline.ingestion",
    "RetrainingPolicy": "adt.pipeline.site",
    "SiteConfig": "adt.pipeline.site",
    "estimate": "adt.pipeline.state_estimation",
    "ingest": "adt.pipeline.ingestion",
    "ingest_file": "adt.pipeline.ingestion",
    "load_dataset": "adt.pipeline.dataset",
    "load_site": "adt.pipeline.site",
    "load_site_file": "adt.pipeline.site",
    "read_can_source": "adt.pipeline.can_source",
    "read_mcap": "adt.pipeline.mcap.reader",
    "write_dataset": "adt.pipeline.dataset",
}

__all__ = [
    "Dataset",
    "DatasetMetadata",
    "FileTask",
    "IngestResult",
    "RetrainingPolicy",
    "SiteConfig",
    "estimate",
    "ingest",
    "ingest_file",
    "load_dataset",
    "load_site",
    "load_site_file",
    "read_can_source",
    "read_mcap",
    "write_dataset",
]

__getattr__, __dir__ = attach(__name__, _EXPORTS)
