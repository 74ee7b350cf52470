"""The truck's telemetry on disk until the depot has it: a bounded buffer and its sender.

:class:`TelemetryBuffer` keeps each report (:meth:`adt.sideslip.telemetry.DriveTelemetry.report`)
as one file in ``<folder>/pending/``, written atomically (a temporary file, fsynced,
renamed), named so that the oldest sorts first; ``<folder>/state.json`` (atomic too) holds
the truck's id, the next drive number and what was dropped or refused. It is bounded
(``max_reports``, ``max_bytes``): a report beyond the bound pushes out the oldest, counted
in ``dropped``. A truck that restarts finds its pending reports and its drive numbers
where it left them.

:class:`TelemetrySender` posts the oldest pending reports in batches to ``POST
/v1/telemetry`` with the truck's token, and removes a report only once the server has
answered for it (stored, a duplicate of one stored, or refused with a reason): a report
whose answer was lost is sent again, and the server keeps one of each (truck, drive,
seq). A server that cannot be reached leaves everything where it is for the next try.

Standard library plus :mod:`adt.atomic`, :mod:`adt.errors` and the one HTTP transport: this
runs on the truck.
"""

from __future__ import annotations

import contextlib
import json
import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from adt.atomic import TEMP_PREFIX, write_atomic
from adt.errors import ConfigError, RegistryError, RegistryUnreachableError
from adt.http_transport import Transport
from adt.registry.layout import API_PREFIX, TOKEN_ENV, TRUCK_PATTERN, served_error

#: The telemetry route of a served training service.
TELEMETRY_PATH = f"{API_PREFIX}/telemetry"
#: Most reports kept by default, and most bytes.
MAX_REPORTS = 10_000
MAX_BYTES = 32 << 20
#: Most reports, and most bytes of JSON, in one batch (the server's bounds are these).
BATCH_REPORTS = 200
BATCH_BYTES = 512 << 10
#: Largest answer read [bytes].
MAX_ANSWER_BYTES = 1 << 20
#: Largest one report [bytes] (a report is about 1 KiB).
MAX_REPORT_BYTES = 16 << 10


class TelemetryBuffer:
    """The pending reports of truck ``truck`` in ``folder`` (made if absent)."""

    def __init__(self, folder: str | Path, truck: str, *, max_reports: int = MAX_REPORTS,
                 max_bytes: int = MAX_BYTES) -> None:
        if not isinstance(truck, str) or not TRUCK_PATTERN.fullmatch(truck):
            raise ConfigError(f"invalid truck id {truck!r}: use 1-64 of A-Z a-z 0-9 - _ .")
        if max_reports < 1 or max_bytes < MAX_REPORT_BYTES:
            raise ConfigError(f"a telemetry buffer needs max_reports >= 1 and max_bytes >= "
                              f"{MAX_REPORT_BYTES}")
        self.folder = Path(folder)
        self.pending = self.folder / "pending"
        self.truck = truck
        self.max_reports, self.max_bytes = max_reports, max_bytes
        self._lock = threading.Lock()
        try:
            self.pending.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"cannot make the telemetry buffer {self.folder}: "
                              f"{exc.strerror or exc}") from None
        self._state = self._read_state()
        if self._state.get("truck", truck) != truck:
            raise ConfigError(f"{self.folder}: telemetry buffer of truck "
                              f"{self._state['truck']!r}, not {truck!r}")
        for stale in self.pending.glob(f"{TEMP_PREFIX}*"):  # a write cut by a crash
            with contextlib.suppress(OSError):
                stale.unlink()

    # -- state --------------------------------------------------------------------------

    def _read_state(self) -> dict[str, Any]:
        path = self.folder / "state.json"
        try:
            raw = json.loads(path.read_bytes())
        except FileNotFoundError:
            return {"truck": self.truck, "next_drive": 1, "dropped": 0, "refused": 0}
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{path}: unreadable telemetry state: {exc}") from None
        ok = (isinstance(raw, dict) and all(type(raw.get(k)) is int and raw[k] >= 0
                                            for k in ("next_drive", "dropped", "refused")))
        if not ok:
            raise ConfigError(f"{path}: unreadable telemetry state (fields of the wrong type)")
        return raw

    def _write_state(self) -> None:
        write_atomic(self.folder / "state.json", json.dumps(self._state).encode())

    @property
    def dropped(self) -> int:
        """Reports pushed out by the bound, ever."""
        return int(self._state["dropped"])

    @property
    def refused(self) -> int:
        """Reports the server refused (with a reason), ever."""
        return int(self._state["refused"])

    def new_drive(self) -> str:
        """A fresh drive id (``d000001``, ``d000002``, ...; never given twice, restarts
        included: the counter is written before the id is returned)."""
        with self._lock:
            n = int(self._state["next_drive"])
            self._state["next_drive"] = n + 1
            self._write_state()
        return f"d{n:06d}"

    # -- reports ------------------------------------------------------------------------

    def _files(self) -> list[Path]:
        return sorted(p for p in self.pending.glob("*.json")
                      if not p.name.startswith(TEMP_PREFIX))

    def add(self, report: dict[str, Any]) -> Path:
        """Keep one report (atomically); the oldest go when the bound is exceeded."""
        if report.get("truck") != self.truck:
            raise ConfigError(f"a report of truck {report.get('truck')!r} in the buffer of "
                              f"{self.truck!r}")
        drive, seq = str(report.get("drive", "")), report.get("seq")
        if not TRUCK_PATTERN.fullmatch(drive) or type(seq) is not int or seq < 0:
            raise ConfigError(f"a report needs a drive id and a seq >= 0, got {drive!r}, "
                              f"{seq!r}")
        data = json.dumps(report, sort_keys=True, allow_nan=False).encode()
        if len(data) > MAX_REPORT_BYTES:
            raise ConfigError(f"a telemetry report of {len(data)} bytes is larger than "
                              f"{MAX_REPORT_BYTES}")
        path = self.pending / f"{drive}-{seq:08d}.json"
        with self._lock:
            write_atomic(path, data)
            files = self._files()
            sizes = {p: p.stat().st_size for p in files}
            total = sum(sizes.values())
            drop = 0
            while files and (len(files) - drop > self.max_reports or total > self.max_bytes):
                victim = files[drop]
                total -= sizes[victim]
                with contextlib.suppress(FileNotFoundError):
                    victim.unlink()
                drop += 1
            if drop:
                self._state["dropped"] = self.dropped + drop
                self._write_state()
        return path

    def oldest(self, limit: int = BATCH_REPORTS, max_bytes: int = BATCH_BYTES
               ) -> list[tuple[Path, dict[str, Any]]]:
        """Up to ``limit`` of the oldest pending reports, at most ``max_bytes`` together
        (one unreadable file is removed and counted as dropped)."""
        out: list[tuple[Path, dict[str, Any]]] = []
        size = 0
        for path in self._files():
            try:
                data = path.read_bytes()
                report = json.loads(data)
            except FileNotFoundError:
                continue
            except (OSError, ValueError):
                with self._lock, contextlib.suppress(OSError):
                    path.unlink()
                    self._state["dropped"] = self.dropped + 1
                    self._write_state()
                continue
            if out and (len(out) >= limit or size + len(data) > max_bytes):
                break
            out.append((path, report))
            size += len(data)
        return out

    def remove(self, paths: list[Path], *, refused: int = 0) -> None:
        """Forget reports the server has answered for (``refused`` of them refused)."""
        with self._lock:
            for p in paths:
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()
            if refused:
                self._state["refused"] = self.refused + refused
                self._write_state()

    def __len__(self) -> int:
        return len(self._files())


@dataclass(frozen=True)
class SendResult:
    """One :meth:`TelemetrySender.flush`: reports the server stored, already had, refused,
    still pending here, and the error that stopped it (None: the buffer was emptied)."""

    accepted: int
    duplicates: int
    refused: int
    pending: int
    error: str | None = None


class TelemetrySender:
    """Sends ``buffer``'s reports to the training service at ``url`` with ``token``
    (default ``$ADT_REGISTRY_TOKEN``; a token of the ``truck`` role names this truck)."""

    def __init__(self, buffer: TelemetryBuffer, url: str, token: str | None = None, *,
                 timeout_s: float = 10.0) -> None:
        self.buffer = buffer
        self._t = Transport(url, token=token if token is not None else os.environ.get(TOKEN_ENV),
                            timeout_s=timeout_s, retries=0, deadline_s=timeout_s)
        self.url = self._t.url

    def close(self) -> None:
        """Close this thread's connection."""
        self._t.close()

    def send_batch(self) -> SendResult:
        """Post one batch of the oldest reports; what the server answered."""
        batch = self.buffer.oldest()
        if not batch:
            return SendResult(0, 0, 0, 0)
        body = json.dumps({"reports": [r for _, r in batch]}, allow_nan=False).encode()
        try:
            status, data, _ = self._t.request(
                "POST", TELEMETRY_PATH, body, {"Content-Type": "application/json"},
                limit=MAX_ANSWER_BYTES)
        except (RegistryUnreachableError, RegistryError) as exc:
            return SendResult(0, 0, 0, len(self.buffer), str(exc))
        if status != 200:
            message, _ = served_error(data, self.url, raw=True)
            return SendResult(0, 0, 0, len(self.buffer),
                              f"{self.url}: HTTP {status}: {message or 'no reason given'}")
        try:
            results = json.loads(data)["results"]
            statuses = [str(r["status"]) for r in results]
        except (ValueError, KeyError, TypeError):
            return SendResult(0, 0, 0, len(self.buffer),
                              f"{self.url}: the telemetry answer is unreadable")
        if len(statuses) != len(batch):
            return SendResult(0, 0, 0, len(self.buffer),
                              f"{self.url}: answered {len(statuses)} of {len(batch)} reports")
        refused = statuses.count("refused")
        self.buffer.remove([p for p, _ in batch], refused=refused)
        return SendResult(statuses.count("accepted"), statuses.count("duplicate"), refused,
                          len(self.buffer))

    def flush(self, max_batches: int = 1000) -> SendResult:
        """Send batches until the buffer is empty, the server cannot be reached, or
        ``max_batches`` were sent; the totals."""
        acc = dup = ref = 0
        last = SendResult(0, 0, 0, len(self.buffer))
        for _ in range(max_batches):
            last = self.send_batch()
            acc, dup, ref = acc + last.accepted, dup + last.duplicates, ref + last.refused
            if last.error is not None or last.pending == 0:
                break
        return SendResult(acc, dup, ref, last.pending, last.error)
