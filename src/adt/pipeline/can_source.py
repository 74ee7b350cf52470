"""CAN adapter: a CAN log decoded with a DBC into the site's quantities (SI).

The reading and vectorised decoding live in :mod:`adt.pipeline.can`; this module only maps
the site's ``Message.Signal`` names to quantities and converts units.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from adt.errors import ConfigError
from adt.pipeline.site import SiteConfig
from adt.pipeline.source_signals import ReadCounts, Series, SourceSignals, to_si

#: File suffixes read as CAN logs (optionally gzip-compressed).
CAN_SUFFIXES = (".blf", ".asc", ".log", ".trc", ".csv")


def is_can_log(path: str | Path) -> bool:
    """Whether ``path`` names a CAN log by its suffix (``.gz`` allowed)."""
    name = str(path).lower()
    if name.endswith(".gz"):
        name = name[:-3]
    return name.endswith(CAN_SUFFIXES)


def read_can_source(path: str | Path, site: SiteConfig, dbc: str | Path | None) -> SourceSignals:
    """Decode the site's CAN signals from ``path`` with ``dbc`` (None: the shipped DBC).

    Raises InputFileError / SignalMissingError (from the CAN readers) for bad input.
    """
    from adt.pipeline.can import decode_can_log_report

    wanted = {q: sm.can.source for q, sm in site.signals.items() if sm.can is not None}
    missing = [q for q, sm in site.signals.items() if sm.can is None and sm.required]
    if missing:
        raise ConfigError(f"site '{site.name}' maps no CAN signal for: {', '.join(missing)}")
    result = decode_can_log_report(path, dbc, wanted)
    q = result.quality
    counts = ReadCounts(read=q.frames_read, decoded=q.frames_decoded, unknown=q.frames_unknown,
                        malformed=q.frames_malformed)
    counts.warnings.extend(q.warnings)
    if q.frames_malformed:
        counts.warnings.append(f"{q.frames_malformed} frame(s) shorter than the DBC says "
                               f"(first: frame {q.first_malformed_frame}); skipped")
    signals: dict[str, Series] = {}
    for quantity, series in result.signals.items():
        sm = site.signals[quantity]
        assert sm.can is not None
        values = np.asarray(series.values, dtype=np.float64)
        signals[quantity] = Series(np.asarray(series.t, dtype=np.float64),
                                   to_si(quantity, values, sm.can.unit, sm.can.convention))
    return SourceSignals(str(path), "can", signals, counts)
