"""The truck side of the registry: fetch a model version into a verified cache, offline too.

:func:`fetch_kernel` resolves a reference (``production``, ``site-pit-3``, ``v3``) on an
``adt serve`` URL or in a registry folder and returns the bytes of ``kernel.npz`` and
``kernel.json``, each checked against its sha256 before it is returned. With a cache folder,
artifacts are kept there by their sha256 (``objects/ab/abcd...``, written to a temporary file,
fsynced and renamed only once verified, so a partial download never looks whole) and each
resolution is remembered (``refs/<key>.json``). If the server cannot be reached, the newest
cached version of that reference whose files verify is used, with an
:class:`OfflineModelWarning`; if there is none, :class:`~adt.errors.RegistryError`.

Standard library only (``http.client``, ``sqlite3``) plus :mod:`adt.errors`: no web framework,
no pydantic.
"""

from __future__ import annotations

import contextlib
import hashlib
import http.client
import json
import os
import re
import sqlite3
import ssl
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote, urlsplit

from adt.atomic import write_atomic
from adt.errors import IntegrityError, ModelNotFoundError, RegistryError

#: Environment variable with the bearer token (as for the registry client).
TOKEN_ENV = "ADT_REGISTRY_TOKEN"
#: Largest version description read [bytes].
MAX_JSON_BYTES = 16 << 20
#: Largest artifact fetched [bytes].
MAX_OBJECT_BYTES = 1 << 30
#: How many past resolutions of one reference the cache remembers.
REMEMBERED = 20

_SHA256 = re.compile(r"[0-9a-f]{64}")
_FILE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9\-_.]{0,127}")
_VERSION = re.compile(r"v?([0-9]{1,18})")
_ALIAS = re.compile(r"[a-z][a-z0-9\-_.]{0,63}")


class OfflineModelWarning(UserWarning):
    """The registry could not be reached; a verified cached version is used instead."""


class _UnreachableError(Exception):
    """The server could not be reached (connection refused, timeout, reset)."""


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


def is_url(source: str | Path) -> bool:
    """True for an ``http(s)://`` URL."""
    return isinstance(source, str) and source.lower().startswith(("http://", "https://"))


def fetch_kernel(
    source: str | Path,
    ref: str,
    names: tuple[str, ...],
    *,
    cache: str | Path | None = None,
    token: str | None = None,
    timeout_s: float = 10.0,
) -> FetchedKernel:
    """The verified bytes of artifacts ``names`` of the version ``ref`` names at ``source``
    (an ``http(s)://`` URL or a registry folder); see the module's description."""
    if not isinstance(ref, str) or not (_VERSION.fullmatch(ref) or _ALIAS.fullmatch(ref)):
        raise RegistryError(f"invalid model reference {ref!r}: expected v<N>, <N> or an alias")
    store = _Cache(Path(cache)) if cache is not None else None
    if not is_url(source):
        return _from_folder(Path(source), ref, names, store)
    url = str(source).rstrip("/")
    client = _Client(url, token if token is not None else os.environ.get(TOKEN_ENV),
                     timeout_s)
    try:
        try:
            number, files, sizes = _parse_version(client.get_json(
                f"/v1/models/{quote(ref, safe='')}"), url)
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
    except _UnreachableError as exc:
        return _offline(url, ref, names, store, str(exc))
    if store is not None:
        store.remember(url, ref, number, {n: files[n] for n in names})
    return FetchedKernel(url, ref, number, {n: files[n] for n in names}, data)


def _offline(url: str, ref: str, names: tuple[str, ...], store: _Cache | None,
             reason: str) -> FetchedKernel:
    if store is None:
        raise RegistryError(f"cannot reach the registry at {url} ({reason}) and no cache "
                            "was given to fall back on")
    for entry in store.recalled(url, ref):
        files = entry["files"]
        data = {name: store.get(files[name]) for name in names if name in files}
        if len(data) == len(names) and all(v is not None for v in data.values()):
            when = time.strftime("%Y-%m-%d %H:%M:%SZ", time.gmtime(entry["fetched_at"]))
            note = (f"registry {url} unreachable ({reason}): using the cached "
                    f"v{entry['number']} for {ref!r} (resolved {when})")
            warnings.warn(note, OfflineModelWarning, stacklevel=3)
            return FetchedKernel(url, ref, int(entry["number"]), dict(files),
                                 {k: v for k, v in data.items() if v is not None},
                                 offline=True, offline_reason=note)
    raise RegistryError(f"cannot reach the registry at {url} ({reason}) and {store.root} "
                        f"holds no verified version of {ref!r}")


def _require(files: dict[str, str], names: tuple[str, ...], number: int, where: str) -> None:
    missing = [n for n in names if n not in files]
    if missing:
        raise RegistryError(f"v{number} at {where} has no {', '.join(missing)}")


def _parse_version(raw: Any, where: str) -> tuple[int, dict[str, str], dict[str, int]]:
    """(number, files, sizes) of a version's JSON, every field checked."""
    try:
        number, files, sizes = raw["number"], raw["files"], raw.get("sizes", {})
    except (TypeError, KeyError):
        raise RegistryError(f"{where}: unreadable version description") from None
    ok = (isinstance(number, int) and number >= 1 and isinstance(files, dict)
          and isinstance(sizes, dict)
          and all(isinstance(k, str) and _FILE_NAME.fullmatch(k) and isinstance(v, str)
                  and _SHA256.fullmatch(v) for k, v in files.items())
          and all(isinstance(v, int) and 0 <= v <= MAX_OBJECT_BYTES for v in sizes.values()))
    if not ok:
        raise RegistryError(f"{where}: unreadable version description")
    return number, files, sizes


# -- a registry folder, read-only -------------------------------------------------------


def _from_folder(root: Path, ref: str, names: tuple[str, ...],
                 store: _Cache | None) -> FetchedKernel:
    """Resolve in a registry folder's index (read-only) and read the objects, verified."""
    index = root / "index.sqlite3"
    if not index.is_file():
        raise RegistryError(f"no model registry at {root}")
    try:
        conn = sqlite3.connect(f"file:{quote(str(index.resolve()))}?mode=ro", uri=True,
                               timeout=30.0)
    except sqlite3.Error as exc:
        raise RegistryError(f"cannot open the registry index {index}: {exc}") from None
    try:
        match = _VERSION.fullmatch(ref)
        if match:
            number: int | None = int(match.group(1))
        else:
            row = conn.execute("SELECT version FROM aliases WHERE name = ?", (ref,)).fetchone()
            number = None if row is None else int(row[0])
        rows = [] if number is None else conn.execute(
            "SELECT name, sha256 FROM artifacts WHERE version = ?", (number,)).fetchall()
    except sqlite3.Error as exc:
        raise RegistryError(f"cannot read the registry index {index}: {exc}") from None
    finally:
        conn.close()
    if number is None or not rows:
        raise ModelNotFoundError(f"no model {ref!r} in {root}")
    files = {str(n): str(s) for n, s in rows}
    _require(files, names, number, str(root))
    data = {}
    for name in names:
        path = root / "objects" / files[name][:2] / files[name]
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
    """GETs on one keep-alive connection; connection failures raise :class:`_UnreachableError`."""

    def __init__(self, url: str, token: str | None, timeout_s: float) -> None:
        parts = urlsplit(url)
        if not parts.hostname or parts.query or parts.fragment or parts.username:
            raise RegistryError(f"invalid registry URL {url!r}: use http(s)://host[:port]")
        self.url = url
        self._prefix = parts.path.rstrip("/")
        self._headers = {"Authorization": f"Bearer {token}"} if token else {}
        if parts.scheme.lower() == "https":
            self._conn: http.client.HTTPConnection = http.client.HTTPSConnection(
                parts.hostname, parts.port, timeout=timeout_s,
                context=ssl.create_default_context())
        else:
            self._conn = http.client.HTTPConnection(parts.hostname, parts.port,
                                                    timeout=timeout_s)

    def close(self) -> None:
        self._conn.close()

    def _get(self, path: str, limit: int) -> tuple[int, bytes]:
        try:
            self._conn.request("GET", self._prefix + path, headers=self._headers)
            response = self._conn.getresponse()
            data = response.read(limit + 1)
        except (OSError, http.client.HTTPException) as exc:
            self._conn.close()
            raise _UnreachableError(getattr(exc, "strerror", None) or str(exc)
                               or type(exc).__name__) from None
        if len(data) > limit:
            self._conn.close()
            raise RegistryError(f"{self.url}{path}: answer larger than {limit} bytes")
        if response.status >= 500:
            raise _UnreachableError(f"HTTP {response.status}")
        if response.status != 200:
            raise self._refusal(response.status, data)
        return response.status, data

    def _refusal(self, status: int, data: bytes) -> RegistryError:
        try:
            message = str(json.loads(data).get("error", ""))
        except (ValueError, AttributeError):
            message = ""
        message = message.replace("<served registry>", self.url).splitlines()[0] if message \
            else f"HTTP {status}"
        if status == 404:
            return ModelNotFoundError(message)
        if status in (401, 403):
            return RegistryError(f"{self.url}: {message}")
        return RegistryError(message)

    def get_json(self, path: str) -> Any:
        _, data = self._get(path, MAX_JSON_BYTES)
        try:
            return json.loads(data)
        except ValueError:
            raise RegistryError(f"{self.url}{path}: answer is not JSON") from None

    def get_object(self, digest: str, size: int) -> bytes:
        _, data = self._get(f"/v1/objects/{digest}", max(size, 0))
        if hashlib.sha256(data).hexdigest() != digest:
            raise IntegrityError(f"object {digest} from {self.url}: sha256 mismatch")
        return data


# -- the cache ----------------------------------------------------------------------------


class _Cache:
    """Objects by sha256 and remembered resolutions, every write atomic."""

    def __init__(self, root: Path) -> None:
        self.root = root
        if root.exists() and not root.is_dir():
            raise RegistryError(f"model cache {root} is not a folder")

    def _object(self, digest: str) -> Path:
        return self.root / "objects" / digest[:2] / digest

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
        write_atomic(path, data)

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
                fetched_at = float(entry["fetched_at"])
            except (RegistryError, KeyError, TypeError, ValueError):
                continue
            good.append({"number": number, "files": files, "fetched_at": fetched_at})
        return sorted(good, key=lambda e: -e["fetched_at"])

    def remember(self, url: str, ref: str, number: int, files: dict[str, str]) -> None:
        """Record that ``ref`` at ``url`` resolved to ``number`` now."""
        entries = [e for e in self.recalled(url, ref) if e["number"] != number]
        entries.insert(0, {"number": number, "files": files, "fetched_at": time.time()})
        doc = {"source": url, "ref": ref, "entries": entries[:REMEMBERED]}
        write_atomic(self._ref_file(url, ref), json.dumps(doc, indent=1).encode())
