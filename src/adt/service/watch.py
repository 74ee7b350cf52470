"""A watched drop folder: ``<root>/<site>/<file or bag folder>`` taken into the service once
complete, the same as a push (copied into the store; the original is left as it is).

An entry is complete when what it holds (each file's size and modification time; a bag
folder only once its ``metadata.yaml`` is there) has not changed over two scans at least
``settle_s`` apart. Names starting with a dot are ignored (partial copies by convention).
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

from adt.errors import AdtError, one_line
from adt.pipeline import BAG_METADATA
from adt.service.records import Recording
from adt.service.runner import TrainingService

log = logging.getLogger(__name__)

#: How long an entry must stay unchanged before it is taken [s].
SETTLE_S = 2.0
#: Time between scans [s].
POLL_S = 1.0

Signature = tuple[tuple[str, int, int], ...]


def _signature(entry: Path) -> Signature | None:
    """What an entry holds (relative name, size [bytes], mtime [ns]); None while it cannot be
    taken yet (a folder without ``metadata.yaml``, something that vanished)."""
    try:
        if entry.is_dir():
            if not (entry / BAG_METADATA).is_file():
                return None
            files = sorted(p for p in entry.rglob("*") if p.is_file())
            return tuple((str(p.relative_to(entry)), p.stat().st_size, p.stat().st_mtime_ns)
                         for p in files)
        st = entry.stat()
        return ((entry.name, st.st_size, st.st_mtime_ns),)
    except FileNotFoundError:
        return None


class DropFolder:
    """Watches ``root`` for ``service``; :meth:`scan` once, or :meth:`start` a thread."""

    def __init__(self, root: Path, service: TrainingService, *, settle_s: float = SETTLE_S,
                 poll_s: float = POLL_S) -> None:
        self.root, self.service = root, service
        self.settle_s, self.poll_s = settle_s, poll_s
        self._seen: dict[Path, tuple[Signature, float]] = {}
        self._done: dict[Path, Signature] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def scan(self) -> list[Recording]:
        """Take every entry that is complete now; the recordings new to the service."""
        now = time.monotonic()
        taken: list[Recording] = []
        if not self.root.is_dir():
            return taken
        for site_dir in sorted(p for p in self.root.iterdir() if p.is_dir()):
            if site_dir.name.startswith("."):
                continue
            for entry in sorted(site_dir.iterdir()):
                if entry.name.startswith("."):
                    continue
                rec = self._consider(site_dir.name, entry, now)
                if rec is not None:
                    taken.append(rec)
        return taken

    def _consider(self, site: str, entry: Path, now: float) -> Recording | None:
        sig = _signature(entry)
        if sig is None or self._done.get(entry) == sig:
            return None
        first = self._seen.get(entry)
        if first is None or first[0] != sig:
            self._seen[entry] = (sig, now)
            return None
        if now - first[1] < self.settle_s:
            return None
        self._done[entry] = sig
        self._seen.pop(entry, None)
        try:
            self.service.check_site(site)
            path, sha256, size, kind = self.service.store.adopt(entry)
            rec, created = self.service.keep(path, site=site, name=entry.name, kind=kind,
                                             sha256=sha256, size=size, source="drop",
                                             who="drop folder")
        except (AdtError, OSError) as exc:
            reason = f"{entry}: {one_line(exc)}"
            log.warning("drop folder: %s", reason)
            self.service.record_event("recording.refused", site,
                                      {"name": entry.name, "path": str(entry),
                                       "reason": reason, "who": "drop folder"})
            return None
        return rec if created else None

    def start(self) -> None:
        """Scan every ``poll_s`` seconds on a thread of its own."""
        self._thread = threading.Thread(target=self._run, name="adt-drop-folder", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.poll_s):
            try:
                self.scan()
            except OSError as exc:  # the folder itself went away: said, and tried again
                log.warning("drop folder %s: %s", self.root, one_line(exc))

    def stop(self) -> None:
        """Stop the thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(10.0)
