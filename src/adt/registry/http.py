"""The HTTP backend of :class:`~adt.registry.base.Registry`: a client of ``adt serve``.

Standard library only (``http.client``), one keep-alive connection per thread. Every call is
safe to repeat, so connection failures are retried with back-off: uploads are named by their
sha256 and a registration carries a request id that the server remembers, so a retried
registration after a server crash registers once.
"""

from __future__ import annotations

import builtins
import http.client
import json
import ssl
import threading
import time
import uuid
from typing import Any
from urllib.parse import quote, urlsplit

from pydantic import BaseModel, TypeAdapter, ValidationError

from adt.errors import (
    ArtifactNotFoundError,
    IntegrityError,
    InvalidNameError,
    ModelNotFoundError,
    RegistryError,
    RegistryNotFoundError,
)
from adt.registry.base import Registry, check_registration
from adt.registry.metadata import AliasMove, ModelMetadata, ModelVersion
from adt.registry.names import validate_alias, validate_file_name, validate_ref
from adt.registry.objects import sha256_hex

#: The server's name for itself in messages (see ``adt.registry.server.SERVED_NAME``).
_SERVED_NAME = "<served registry>"
#: Largest JSON answer read [bytes].
MAX_JSON_ANSWER = 64 << 20


class RegistryAccessError(RegistryError, PermissionError):
    """The server refused the token (missing, unknown, or its role does not allow this)."""


class RegistryUnreachableError(RegistryError, ConnectionError):
    """The registry server could not be reached (after the retries)."""


_ERRORS: dict[str, type[RegistryError]] = {
    cls.__name__: cls
    for cls in (ModelNotFoundError, ArtifactNotFoundError, InvalidNameError, IntegrityError,
                RegistryError, RegistryNotFoundError)
}
_MODELS = TypeAdapter(list[ModelVersion])
_MOVES = TypeAdapter(list[AliasMove])
_ALIASES = TypeAdapter(dict[str, int])


class HttpRegistry(Registry):
    """A registry served by ``adt serve`` at ``url`` (what ``Registry("http(s)://...")`` opens).

    Parameters
    ----------
    url : the server's base URL, ``http(s)://host[:port][/prefix]``.
    token : bearer token (default: none; ``open_registry`` reads ``$ADT_REGISTRY_TOKEN``).
    create : ignored (a server's registry always exists).
    timeout_s : socket timeout of one request [s].
    retries : how often a failed connection is retried (back-off 0.25 s doubling, max 2 s).
    """

    def __init__(
        self,
        url: str,
        *,
        token: str | None = None,
        create: bool = True,
        timeout_s: float = 30.0,
        retries: int = 4,
    ) -> None:
        import os

        from adt.registry.base import TOKEN_ENV

        parts = urlsplit(url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise RegistryError(f"invalid registry URL {url!r}: use http(s)://host[:port]")
        if parts.query or parts.fragment or parts.username:
            raise RegistryError(f"invalid registry URL {url!r}: no query, fragment or user")
        self.location = url.rstrip("/")
        self.display_name = self.location
        self._https = parts.scheme == "https"
        self._host = parts.hostname
        self._port = parts.port
        self._prefix = parts.path.rstrip("/")
        self.token = token if token is not None else os.environ.get(TOKEN_ENV) or None
        self.timeout_s = timeout_s
        self.retries = retries
        self._local = threading.local()

    def __repr__(self) -> str:
        return f"Registry({self.location!r})"

    # -- transport -----------------------------------------------------------------------

    def _connection(self) -> http.client.HTTPConnection:
        conn: http.client.HTTPConnection | None = getattr(self._local, "conn", None)
        if conn is None:
            if self._https:
                conn = http.client.HTTPSConnection(
                    self._host, self._port, timeout=self.timeout_s,
                    context=ssl.create_default_context())
            else:
                conn = http.client.HTTPConnection(self._host, self._port, timeout=self.timeout_s)
            self._local.conn = conn
        return conn

    def _drop_connection(self) -> None:
        conn = getattr(self._local, "conn", None)
        if conn is not None:
            conn.close()
        self._local.conn = None

    def close(self) -> None:
        """Close this thread's connection."""
        self._drop_connection()

    def request(
        self,
        method: str,
        path: str,
        body: bytes | None = None,
        headers: dict[str, str] | None = None,
        *,
        limit: int = MAX_JSON_ANSWER,
    ) -> tuple[int, bytes, dict[str, str]]:
        """(status, body, headers) of one request, retried on connection failures."""
        send = {"Accept": "application/json", **(headers or {})}
        if self.token:
            send["Authorization"] = f"Bearer {self.token}"
        delay = 0.25
        for attempt in range(self.retries + 1):
            conn = self._connection()
            try:
                conn.request(method, self._prefix + path, body=body, headers=send)
                response = conn.getresponse()
                length = response.getheader("content-length")
                if length is not None and length.isdigit() and int(length) > limit:
                    self._drop_connection()
                    raise RegistryError(f"{self.location}{path}: answer of {length} bytes is "
                                        f"larger than {limit}")
                data = response.read(limit + 1)
                if len(data) > limit:
                    self._drop_connection()
                    raise RegistryError(f"{self.location}{path}: answer larger than {limit}")
                if response.getheader("connection", "").lower() == "close":
                    self._drop_connection()
                return response.status, data, {k.lower(): v for k, v in response.getheaders()}
            except (OSError, http.client.HTTPException) as exc:
                self._drop_connection()
                if attempt == self.retries:
                    reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
                    raise RegistryUnreachableError(
                        f"cannot reach the registry at {self.location}: {reason}"
                    ) from None
                time.sleep(delay)
                delay = min(2.0 * delay, 2.0)
        raise AssertionError("unreachable")  # pragma: no cover

    def _json(self, method: str, path: str, payload: BaseModel | dict[str, Any] | None = None,
              ok: tuple[int, ...] = (200, 201)) -> Any:
        body = None
        headers = {}
        if payload is not None:
            body = (payload.model_dump_json().encode() if isinstance(payload, BaseModel)
                    else json.dumps(payload).encode())
            headers["Content-Type"] = "application/json"
        status, data, _ = self.request(method, path, body, headers)
        if status not in ok:
            raise self._failure(status, data, path)
        try:
            return json.loads(data)
        except ValueError:
            raise RegistryError(f"{self.location}{path}: answer is not JSON") from None

    def _failure(self, status: int, data: bytes, path: str) -> RegistryError:
        try:
            payload = json.loads(data)
            message = str(payload.get("error") or payload.get("detail") or "")
            kind = str(payload.get("type", ""))
        except (ValueError, AttributeError):
            message, kind = data[:200].decode("utf-8", "replace"), ""
        message = message.replace(_SERVED_NAME, self.location).splitlines()[0] if message else (
            f"HTTP {status} from {self.location}{path}")
        if status in (401, 403):
            return RegistryAccessError(f"{self.location}: {message}")
        cls = _ERRORS.get(kind, RegistryError)
        return cls(message)

    def _validated(self, adapter: TypeAdapter[Any], raw: Any, what: str) -> Any:
        try:
            return adapter.validate_python(raw)
        except ValidationError as exc:
            first = str(exc).splitlines()[0]
            raise RegistryError(f"{self.location}: unreadable {what}: {first}") from None

    # -- the interface -------------------------------------------------------------------

    def exists(self) -> bool:
        """True if the server answers."""
        status, _, _ = self.request("GET", "/v1/health")
        return status == 200

    def register(
        self,
        files: dict[str, bytes],
        metadata: ModelMetadata,
        *,
        request_id: str | None = None,
        who: str | None = None,
        token: str | None = None,
    ) -> ModelVersion:
        """Upload the objects the server lacks, then register them (once, even if retried)."""
        check_registration(files, metadata)
        digests = {name: sha256_hex(data) for name, data in sorted(files.items())}
        for name, digest in digests.items():
            status, data, _ = self.request("HEAD", f"/v1/objects/{digest}")
            if status == 200:
                continue
            if status not in (404, 409):  # absent, or damaged there: upload it (again)
                raise self._failure(status, data, f"/v1/objects/{digest}")
            status, data, _ = self.request(
                "PUT", f"/v1/objects/{digest}", files[name],
                {"Content-Type": "application/octet-stream"})
            if status not in (200, 201):
                raise self._failure(status, data, f"/v1/objects/{digest}")
        body: dict[str, Any] = {
            "files": digests,
            "metadata": json.loads(metadata.model_dump_json()),
            "request_id": request_id or uuid.uuid4().hex,
        }
        if who is not None:
            body["who"] = who
        raw = self._json("POST", "/v1/models", body)
        version: ModelVersion = self._validated(TypeAdapter(ModelVersion), raw, "version")
        return version

    def resolve(self, ref: str) -> ModelVersion:
        """The version ``ref`` names, as the server resolves it now."""
        validate_ref(ref)
        raw = self._json("GET", f"/v1/models/{quote(ref, safe='')}")
        version: ModelVersion = self._validated(TypeAdapter(ModelVersion), raw, "version")
        return version

    def read(self, version: ModelVersion, name: str) -> bytes:
        """Download artifact ``name`` of ``version``; its sha256 is checked here."""
        validate_file_name(name)
        digest = version.files.get(name)
        if digest is None:
            have = ", ".join(sorted(version.files)) or "none"
            raise ArtifactNotFoundError(f"{version.name} has no file {name!r} (has: {have})")
        size = version.sizes.get(name, MAX_JSON_ANSWER)
        path = f"/v1/objects/{digest}"
        status, data, _ = self.request("GET", path, None, {"Accept": "*/*"},
                                       limit=max(size, 1 << 16))
        if status == 404:
            raise IntegrityError(f"artifact {name!r} of {version.name} is missing "
                                 f"({self.location})")
        if status != 200:
            error = self._failure(status, data, path)
            if isinstance(error, IntegrityError):
                error = IntegrityError(f"artifact {name!r} of {version.name} was changed: "
                                       f"sha256 mismatch ({self.location})")
            raise error
        if sha256_hex(data) != digest:
            raise IntegrityError(f"artifact {name!r} of {version.name} was changed: sha256 "
                                 f"mismatch in transfer ({self.location})")
        return data

    def list(self) -> builtins.list[ModelVersion]:
        """Every version, oldest first."""
        raw = self._json("GET", "/v1/models")
        models: builtins.list[ModelVersion] = self._validated(
            _MODELS, raw.get("models") if isinstance(raw, dict) else None, "version list")
        return models

    def set_alias(
        self, ref: str, name: str, who: str | None = None, *, only_if_at: int | str | None = "any"
    ) -> None:
        """Move alias ``name`` on the server (recorded with this token's name)."""
        validate_alias(name)
        validate_ref(ref)
        if who is not None and (not who or "\n" in who):
            raise InvalidNameError(f"invalid 'who' {who!r}: give a non-empty single line")
        self._json("PUT", f"/v1/aliases/{quote(name, safe='')}",
                   {"ref": ref, "who": who, "only_if_at": only_if_at})

    def alias_history(self, name: str) -> builtins.list[AliasMove]:
        """Every move of alias ``name``, oldest first."""
        validate_alias(name)
        raw = self._json("GET", f"/v1/aliases/{quote(name, safe='')}/history")
        moves: builtins.list[AliasMove] = self._validated(_MOVES, raw, "alias history")
        return moves

    def aliases(self) -> dict[str, int]:
        """Every alias and the version number it points at now."""
        aliases: dict[str, int] = self._validated(_ALIASES, self._json("GET", "/v1/aliases"),
                                                  "aliases")
        return aliases

    def verify(self) -> builtins.list[str]:
        """The server re-hashes every artifact; one line per problem."""
        raw = self._json("GET", "/v1/verify")
        problems = raw.get("problems") if isinstance(raw, dict) else None
        if not isinstance(problems, builtins.list):
            raise RegistryError(f"{self.location}: unreadable verify report")
        return [str(p).replace(_SERVED_NAME, self.location) for p in problems]
