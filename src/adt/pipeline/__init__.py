"""adt.pipeline: recordings (MCAP, CAN logs) to clean, versioned datasets.

Readers are adapters at the edge (:mod:`~adt.pipeline.mcap.reader`,
:mod:`~adt.pipeline.can_source` over :mod:`adt.pipeline.can`); the site map
(:mod:`~adt.pipeline.site`) says which field is which quantity; cleaning
(:mod:`~adt.pipeline.segments`, :mod:`~adt.pipeline.estimate`, with the EKF and RTS
smoother of :mod:`adt.estimation`) never sees a file; :mod:`~adt.pipeline.dataset` writes and
loads the result; :func:`~adt.pipeline.ingest.ingest` runs it all.

Public names are loaded on first use, so importing one submodule stays cheap.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_EXPORTS = {
    "Dataset": "adt.pipeline.dataset",
    "DatasetMetadata": "adt.pipeline.dataset",
    "load_dataset": "adt.pipeline.dataset",
    "write_dataset": "adt.pipeline.dataset",
    "SiteConfig": "adt.pipeline.site",
    "load_site": "adt.pipeline.site",
    "load_site_file": "adt.pipeline.site",
    "read_mcap": "adt.pipeline.mcap.reader",
    "read_can_source": "adt.pipeline.can_source",
    "estimate": "adt.pipeline.estimate",
    "ingest": "adt.pipeline.ingest",
    "ingest_file": "adt.pipeline.ingest",
    "FileTask": "adt.pipeline.ingest",
    "IngestResult": "adt.pipeline.ingest",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'adt.pipeline' has no attribute {name!r}")
