"""The truck side of the registry: fetch a model version into a verified cache, offline too.

:func:`fetch_kernel` resolves a reference (``production``, ``site-pit-3``, ``v3``) on an
``adt serve`` URL or in a registry folder and returns the bytes of ``kernel.npz`` and
``kernel.json``, each checked against its sha256 before it is returned. With a cache folder,
artifacts are kept there by their sha256 (``objects/ab/abcd...``, written to a temporary file,
fsynced and renamed only once verified, so a partial download never looks whole) and each
resolution is remembered (``refs/<key>.json``, with the server's ETag, so that the next
resolution of the same reference is a conditional request answered 304 while the version
is unchanged: a warm truck's poll moves ~200 bytes). If the server cannot be reached, the newest
cached version of that reference whose files verify is used, with an
:class:`OfflineModelWarning`; if there is none, :class:`~adt.errors.RegistryError`. A server
that answers but not as a registry does (not JSON, a field of the wrong type, a redirect: a
captive portal, a proxy's login page) counts as unusable, the same as unreachable. Each
request (the resolution, each download) has a total deadline, ``timeout_s``: a server that
trickles its answer a byte at a time is cut off there. Every local failure (a cache folder
that cannot be made or written) is a one-line :class:`~adt.errors.RegistryError`.

Standard library only plus :mod:`adt.errors`, :mod:`adt.atomic`, the one HTTP transport
(:mod:`adt.http_transport`) and, of the registry, only its wire format and layout
(:mod:`adt.registry.layout`); no web framework, no pydantic.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import sqlite3
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from adt.atomic import write_atomic
from adt.errors import (
    IntegrityError,
    ModelNotFoundError,
    RegistryError,
    RegistryUnreachableError,
)
from adt.http_transport import Transport
from adt.registry.layout import (
    ALIAS_PATTERN,
    FILE_NAME_PATTERN,
    MAX_OBJECT_BYTES,
    MAX_VERSION,
    OBJECTS_DIR,
    SHA256_PATTERN,
    TOKEN_ENV,
    TRUCK_PATTERN,
    TRUCK_QUERY,
    VERSION_PATTERN,
    artifact_rows,
    connect_read_only,
    index_path,
    is_url,
    object_path,
    object_url,
    served_error,
    version_number,
    version_url,
)

#: Largest version description read [bytes].
MAX_JSON_BYTES = 16 << 20
#: How many past resolutions of one reference the cache remembers.
REMEMBERED = 20

__all__ = ["FetchedKernel", "OfflineModelWarning", "fetch_kernel", "is_url"]


class OfflineModelWarning(UserWarning):
    """The registry could not be reached; a verified cached version is used instead."""


class _UnusableAnswerError(RegistryUnreachableError):
    """The server answered, but not as a registry does: treated as unreachable."""

    def __init__(self, where: str, reason: str) -> None:
        super().__init__(f"{where}: {reason}", reason)


@dataclass(frozen=True)
class FetchedKernel:
    """What :func:`fetch_kernel` found: the version, its verified bytes, and how."""

    source: str
    ref: str
    number: int
    files: dict[str, str]
    data: dict[str, bytes] = field(repr=False)
    offline: bool = False
    offline_reason: str | None = None

    @property
    def version(self) -> str:
        """``v{number}``."""
        return f"v{self.number}"


def fetch_kernel(
    source: str | Path,
    ref: str,
    names: tuple[str, ...],
    *,
    cache: str | Path | None = None,
    token: str | None = None,
    timeout_s: float = 10.0,
    truck: str | None = None,
) -> FetchedKernel:
    """The verified bytes of artifacts ``names`` of the version ``ref`` names at ``source``
    (an ``http(s)://`` URL or a registry folder); ``timeout_s``: the total deadline of each
    request [s] (the resolution, each download); ``truck``: the truck's id, sent with the
    resolution (``?truck=``) so that a training service answers a canary truck its canary
    (a folder has no rollouts: there it changes nothing). See the module's description."""
    if (isinstance(timeout_s, bool) or not isinstance(timeout_s, int | float)
            or not 0.0 < timeout_s <= 3600.0):
        raise RegistryError(f"invalid timeout_s {timeout_s!r}: give seconds in (0, 3600]")
    if not isinstance(ref, str) or not (VERSION_PATTERN.fullmatch(ref)
                                        or ALIAS_PATTERN.fullmatch(ref)):
        raise RegistryError(f"invalid model reference {ref!r}: expected v<N>, <N> or an alias")
    if truck is not None and (not isinstance(truck, str)
                              or not TRUCK_PATTERN.fullmatch(truck)):
        raise RegistryError(f"invalid truck id {truck!r}: use 1-64 of A-Z a-z 0-9 - _ .")
    store = _Cache(Path(cache)) if cache is not None else None
    if not is_url(source):
        return _from_folder(Path(source), ref, names, store)
    url = str(source).rstrip("/")
    client = _Client(url, token if token is not None else os.environ.get(TOKEN_ENV),
                     timeout_s)
    try:
        try:
            path = version_url(ref)
            if truck is not None:
                path = f"{path}?{TRUCK_QUERY}={truck}"  # the pattern needs no quoting
            known = _latest(store, url, ref, names)
            raw, etag = client.get_version(path, None if known is None else known.get("etag"))
            if raw is None and known is not None:  # 304: the version the cache holds
                number, files, sizes = known["number"], known["files"], dict[str, int]()
            else:
                try:
                    number, files, sizes = _parse_version(raw, url)
                except _UnreadableVersionError as exc:
                    raise _UnusableAnswerError(f"{url}{path}", str(exc)) from None
            _require(files, names, number, url)
            data = {}
            for name in names:
                digest = files[name]
                cached = store.get(digest) if store is not None else None
                if cached is None:
                    cached = client.get_object(digest, sizes.get(name, MAX_OBJECT_BYTES))
                    if store is not None:
                        store.put(digest, cached)
                data[name] = cached
        finally:
            client.close()
    except RegistryUnreachableError as exc:
        return _offline(url, ref, names, store, exc.reason,
                        unusable=isinstance(exc, _UnusableAnswerError))
    if store is not None and raw is not None:  # a 304 leaves the record as it was
        store.remember(url, ref, number, {n: files[n] for n in names}, etag)
    return FetchedKernel(url, ref, number, {n: files[n] for n in names}, data)


def _latest(store: _Cache | None, url: str, ref: str, names: tuple[str, ...]
            ) -> dict[str, Any] | None:
    """The latest remembered resolution of ``ref`` at ``url`` if it names ``names`` (its
    ETag makes the next resolution conditional), else None."""
    recalled = store.recalled(url, ref) if store is not None else []
    if not recalled or any(n not in recalled[0]["files"] for n in names):
        return None
    return recalled[0]


def _offline(url: str, ref: str, names: tuple[str, ...], store: _Cache | None,
             reason: str, *, unusable: bool) -> FetchedKernel:
    state, cannot = ("unusable", "cannot use") if unusable else ("unreachable", "cannot reach")
    if store is None:
        raise RegistryError(f"{cannot} the registry at {url} ({reason}) and no cache "
                            "was given to fall back on")
    for entry in store.recalled(url, ref):
        files = entry["files"]
        data = {name: store.get(files[name]) for name in names if name in files}
        if len(data) == len(names) and all(v is not None for v in data.values()):
            when = time.strftime("%Y-%m-%d %H:%M:%SZ", time.gmtime(entry["fetched_at"]))
            note = (f"registry {url} {state} ({reason}): using the cached "
                    f"v{entry['number']} for {ref!r} (resolved {when})")
            warnings.warn(note, OfflineModelWarning, stacklevel=3)
            return FetchedKernel(url, ref, int(entry["number"]), dict(files),
                                 {k: v for k, v in data.items() if v is not None},
                                 offline=True, offline_reason=note)
    raise RegistryError(f"{cannot} the registry at {url} ({reason}) and {store.root} "
                        f"holds no verified version of {ref!r}")


def _require(files: dict[str, str], names: tuple[str, ...], number: int, where: str) -> None:
    missing = [n for n in names if n not in files]
    if missing:
        raise RegistryError(f"v{number} at {where} has no {', '.join(missing)}")


class _UnreadableVersionError(RegistryError):
    """A version description with a missing field or one of the wrong type."""


def _is_int(value: Any, low: int, high: int) -> bool:
    """An int (a bool is not one) in ``low..high``."""
    return type(value) is int and low <= value <= high


def _parse_version(raw: Any, where: str) -> tuple[int, dict[str, str], dict[str, int]]:
    """(number, files, sizes) of a version's JSON, every field of its exact type."""
    if not isinstance(raw, dict):
        raise _UnreadableVersionError(f"{where}: version description is not a JSON object")
    number: Any = raw.get("number")
    files: Any = raw.get("files")
    sizes: Any = raw.get("sizes", {})
    if not _is_int(number, 1, MAX_VERSION):
        raise _UnreadableVersionError(f"{where}: version number {number!r} is not an integer >= 1")
    if not (isinstance(files, dict) and all(
            isinstance(k, str) and FILE_NAME_PATTERN.fullmatch(k) and isinstance(v, str)
            and SHA256_PATTERN.fullmatch(v) for k, v in files.items())):
        raise _UnreadableVersionError(f"{where}: version files are not file name -> sha256")
    if not (isinstance(sizes, dict) and all(
            isinstance(k, str) and k in files and _is_int(v, 0, MAX_OBJECT_BYTES)
            for k, v in sizes.items())):
        raise _UnreadableVersionError(f"{where}: version sizes are not file name -> bytes")
    return number, files, sizes


# -- a registry folder, read-only -------------------------------------------------------


def _from_folder(root: Path, ref: str, names: tuple[str, ...],
                 store: _Cache | None) -> FetchedKernel:
    """Resolve in a registry folder's index (read-only) and read the objects, verified."""
    index = index_path(root)
    if not index.is_file():
        raise RegistryError(f"no model registry at {root}")
    try:
        conn = connect_read_only(index)
    except sqlite3.Error as exc:
        raise RegistryError(f"cannot open the registry index {index}: {exc}") from None
    try:
        number = version_number(conn, ref)
        rows = [] if number is None else artifact_rows(conn, number)
    except sqlite3.Error as exc:
        raise RegistryError(f"cannot read the registry index {index}: {exc}") from None
    finally:
        conn.close()
    if number is None or not rows:
        raise ModelNotFoundError(f"no model {ref!r} in {root}")
    files = {name: digest for name, digest, _ in rows}
    _require(files, names, number, str(root))
    data = {}
    for name in names:
        try:
            path = object_path(root / OBJECTS_DIR, files[name])
        except ValueError:
            raise IntegrityError(f"artifact {name!r} of v{number}: the index names no sha256 "
                                 f"({files[name]!r}) in {index}") from None
        try:
            blob = path.read_bytes()
        except OSError:
            raise IntegrityError(f"artifact {name!r} of v{number} is missing ({path})") from None
        if hashlib.sha256(blob).hexdigest() != files[name]:
            raise IntegrityError(f"artifact {name!r} of v{number} was changed: sha256 "
                                 f"mismatch ({path})")
        if store is not None:
            store.put(files[name], blob)
        data[name] = blob
    return FetchedKernel(str(root), ref, number, {n: files[n] for n in names}, data)


# -- the HTTP client ----------------------------------------------------------------------


class _Client:
    """GETs to a served registry through the one :class:`~adt.http_transport.Transport`, no
    retries: a server that cannot be reached is :class:`RegistryUnreachableError`, and so is
    its 5xx, so that the cache is used."""

    def __init__(self, url: str, token: str | None, timeout_s: float) -> None:
        self.url = url
        self._transport = Transport(url, token=token, timeout_s=timeout_s, retries=0,
                                    deadline_s=timeout_s)

    def close(self) -> None:
        self._transport.close()

    def _get(self, path: str, limit: int, accept: str = "application/json"
             ) -> tuple[bytes, dict[str, str]]:
        status, data, headers = self._transport.request("GET", path, None, {"Accept": accept},
                                                        limit=limit)
        if status >= 500:
            raise RegistryUnreachableError(f"HTTP {status} from {self.url}{path}",
                                           f"HTTP {status}")
        if status != 200:
            raise self._refusal(status, data, headers, path)
        return data, headers

    def _refusal(self, status: int, data: bytes, headers: dict[str, str],
                 path: str) -> RegistryError:
        """A registry's refusal (its JSON error answer), or, for anything else (a redirect,
        a proxy's page), an unusable server."""
        message, kind = served_error(data, self.url)
        if not kind or not headers.get("content-type", "").startswith("application/json"):
            raise _UnusableAnswerError(f"{self.url}{path}", f"HTTP {status} that is no registry's "
                                  f"answer ({_content_type(headers)})")
        if status == 404:
            return ModelNotFoundError(message)
        if status in (401, 403):
            return RegistryError(f"{self.url}: {message}")
        return RegistryError(message)

    def get_version(self, path: str, etag: str | None) -> tuple[Any, str | None]:
        """(the JSON at ``path``, its ETag), or (None, ``etag``) where the server answers 304
        to ``If-None-Match: etag`` (the version the client has)."""
        headers = {"Accept": "application/json"}
        if etag is not None:
            headers["If-None-Match"] = etag
        status, data, got = self._transport.request("GET", path, None, headers,
                                                     limit=MAX_JSON_BYTES)
        if status == 304 and etag is not None:
            return None, etag
        if status >= 500:
            raise RegistryUnreachableError(f"HTTP {status} from {self.url}{path}",
                                           f"HTTP {status}")
        if status != 200:
            raise self._refusal(status, data, got, path)
        try:
            return json.loads(data), got.get("etag")
        except (ValueError, RecursionError):
            raise _UnusableAnswerError(f"{self.url}{path}", "answer is not JSON "
                                       f"({_content_type(got)})") from None

    def get_object(self, digest: str, size: int) -> bytes:
        data, _ = self._get(object_url(digest), max(size, 0), "*/*")
        if hashlib.sha256(data).hexdigest() != digest:
            raise IntegrityError(f"object {digest} from {self.url}: sha256 mismatch")
        return data


def _content_type(headers: dict[str, str]) -> str:
    return headers.get("content-type", "no content type").split(";")[0].strip()[:60]


# -- the cache ----------------------------------------------------------------------------


class _Cache:
    """Objects by sha256 and remembered resolutions, every write atomic."""

    def __init__(self, root: Path) -> None:
        self.root = root
        if root.exists() and not root.is_dir():
            raise RegistryError(f"model cache {root} is not a folder")
        try:
            root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RegistryError(f"cannot make the model cache {root}: "
                                f"{exc.strerror or exc}") from None

    def _write(self, path: Path, data: bytes) -> None:
        """``write_atomic``, its failure (a full disk, no permission) one line."""
        try:
            write_atomic(path, data)
        except OSError as exc:
            raise RegistryError(f"cannot write the model cache {self.root} ({path.name}): "
                                f"{exc.strerror or exc}") from None

    def _object(self, digest: str) -> Path:
        return object_path(self.root / OBJECTS_DIR, digest)

    def get(self, digest: str) -> bytes | None:
        """The cached bytes of ``digest`` if present and intact (a damaged file is removed)."""
        path = self._object(digest)
        try:
            data = path.read_bytes()
        except OSError:
            return None
        if hashlib.sha256(data).hexdigest() != digest:
            with contextlib.suppress(OSError):
                path.unlink()
            return None
        return data

    def put(self, digest: str, data: bytes) -> None:
        """Keep verified ``data`` under its sha256."""
        if hashlib.sha256(data).hexdigest() != digest:
            raise IntegrityError(f"refusing to cache bytes that do not hash to {digest}")
        path = self._object(digest)
        if path.is_file():
            return
        self._write(path, data)

    def _ref_file(self, url: str, ref: str) -> Path:
        key = hashlib.sha256(f"{url}\0{ref}".encode()).hexdigest()[:32]
        return self.root / "refs" / f"{key}.json"

    def recalled(self, url: str, ref: str) -> list[dict[str, Any]]:
        """Past resolutions of ``ref`` at ``url``, the latest first (unreadable: none)."""
        try:
            raw = json.loads(self._ref_file(url, ref).read_bytes())
            entries = raw["entries"] if raw.get("source") == url and raw.get("ref") == ref \
                else []
        except (OSError, ValueError, KeyError, AttributeError, TypeError):
            return []
        good = []
        for entry in entries if isinstance(entries, list) else []:
            try:
                number, files, _ = _parse_version(entry, str(self.root))
                fetched_at = entry["fetched_at"]
            except (RegistryError, KeyError):
                continue
            if type(fetched_at) not in (int, float) or not math.isfinite(fetched_at):
                continue
            etag = entry.get("etag")
            good.append({"number": number, "files": files, "fetched_at": fetched_at,
                         "etag": etag if isinstance(etag, str) and len(etag) <= 200 else None})
        return sorted(good, key=lambda e: -e["fetched_at"])

    def remember(self, url: str, ref: str, number: int, files: dict[str, str],
                 etag: str | None = None) -> None:
        """Record that ``ref`` at ``url`` resolved to ``number`` now (``etag``: the server's
        ETag of that answer, for the next conditional resolution)."""
        entries = [e for e in self.recalled(url, ref) if e["number"] != number]
        entries.insert(0, {"number": number, "files": files, "fetched_at": time.time(),
                           "etag": etag})
        doc = {"source": url, "ref": ref, "entries": entries[:REMEMBERED]}
        self._write(self._ref_file(url, ref), json.dumps(doc, indent=1).encode())
