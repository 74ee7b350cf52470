"""The HTTP backend of :class:`~adt.registry.base.Registry`: a client of ``adt serve``.

Requests go through :class:`~adt.http_transport.Transport` (standard library, one
keep-alive connection per thread). Every call is safe to repeat, so connection failures are
retried with back-off: uploads are named by their sha256 and a registration carries a request
id that the server remembers, so a retried registration after a server crash registers once.
"""

from __future__ import annotations

import builtins
import json
import os
import uuid
from typing import Any

from pydantic import BaseModel, TypeAdapter, ValidationError

from adt.errors import (
    ArtifactNotFoundError,
    IntegrityError,
    InvalidNameError,
    ModelNotFoundError,
    RegistryError,
    RegistryNotFoundError,
    RegistryUnreachableError,
    first_line,
)
from adt.http_transport import Answer, Transport
from adt.registry.base import Registry
from adt.registry.layout import (
    API_PREFIX,
    TOKEN_ENV,
    alias_url,
    object_url,
    served_error,
    served_text,
    validate_alias,
    validate_ref,
    version_url,
)
from adt.registry.metadata import AliasMove, ModelMetadata, ModelVersion
from adt.registry.objects import sha256_hex

#: Largest JSON answer read [bytes].
MAX_JSON_ANSWER = 64 << 20

__all__ = ["HttpRegistry", "RegistryAccessError", "RegistryUnreachableError"]


class RegistryAccessError(RegistryError, PermissionError):
    """The server refused the token (missing, unknown, or its role does not allow this)."""


_ERRORS: dict[str, type[RegistryError]] = {
    cls.__name__: cls
    for cls in (ModelNotFoundError, ArtifactNotFoundError, InvalidNameError, IntegrityError,
                RegistryError, RegistryNotFoundError)
}
_MODELS = TypeAdapter(list[ModelVersion])
_MOVES = TypeAdapter(list[AliasMove])
_ALIASES = TypeAdapter(dict[str, int])
_VERSION = TypeAdapter(ModelVersion)


class HttpRegistry(Registry):
    """A registry served by ``adt serve`` at ``url`` (what ``open_registry("http(s)://...")``
    opens).

    Parameters
    ----------
    url : the server's base URL, ``http(s)://host[:port][/prefix]``.
    token : bearer token (default: ``$ADT_REGISTRY_TOKEN``, else none).
    timeout_s : socket timeout of one request [s].
    retries : how often a failed connection is retried (back-off 0.25 s doubling, max 2 s).
    """

    def __init__(
        self,
        url: str,
        *,
        token: str | None = None,
        timeout_s: float = 30.0,
        retries: int = 4,
    ) -> None:
        self._transport = Transport(
            url, token=token if token is not None else os.environ.get(TOKEN_ENV) or None,
            timeout_s=timeout_s, retries=retries)
        self.location = self._transport.url
        self.display_name = self.location

    def __repr__(self) -> str:
        return f"Registry({self.location!r})"

    @property
    def token(self) -> str | None:
        """The bearer token sent (None: none)."""
        return self._transport.token

    def close(self) -> None:
        """Close this thread's connection."""
        self._transport.close()

    def request(
        self,
        method: str,
        path: str,
        body: bytes | None = None,
        headers: dict[str, str] | None = None,
        *,
        limit: int = MAX_JSON_ANSWER,
    ) -> Answer:
        """(status, body, headers) of one request, retried on connection failures."""
        return self._transport.request(method, path, body, headers, limit=limit)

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
        message, kind = served_error(data, self.location, raw=True)
        message = message or f"HTTP {status} from {self.location}{path}"
        if status in (401, 403):
            return RegistryAccessError(f"{self.location}: {message}")
        cls = _ERRORS.get(kind, RegistryError)
        return cls(message)

    def _validated(self, adapter: TypeAdapter[Any], raw: Any, what: str) -> Any:
        try:
            return adapter.validate_python(raw)
        except ValidationError as exc:
            raise RegistryError(f"{self.location}: unreadable {what}: "
                                f"{first_line(exc)}") from None

    # -- the interface -------------------------------------------------------------------

    def exists(self) -> bool:
        """True if the server answers."""
        status, _, _ = self.request("GET", f"{API_PREFIX}/health")
        return status == 200

    def _register(self, files: dict[str, bytes], metadata: ModelMetadata,
                  request_id: str | None, who: str | None, token: str | None) -> ModelVersion:
        """Upload the objects the server lacks, then register them (once, even if retried);
        the server records this client's token (``token`` is ignored)."""
        digests = {name: sha256_hex(data) for name, data in sorted(files.items())}
        for name, digest in digests.items():
            path = object_url(digest)
            status, data, _ = self.request("HEAD", path)
            if status == 200:
                continue
            if status not in (404, 409):  # absent, or damaged there: upload it (again)
                raise self._failure(status, data, path)
            status, data, _ = self.request(
                "PUT", path, files[name], {"Content-Type": "application/octet-stream"})
            if status not in (200, 201):
                raise self._failure(status, data, path)
        body: dict[str, Any] = {
            "files": digests,
            "metadata": json.loads(metadata.model_dump_json()),
            "request_id": request_id or uuid.uuid4().hex,
        }
        if who is not None:
            body["who"] = who
        raw = self._json("POST", f"{API_PREFIX}/models", body)
        version: ModelVersion = self._validated(_VERSION, raw, "version")
        return version

    def resolve(self, ref: str) -> ModelVersion:
        """The version ``ref`` names, as the server resolves it now."""
        validate_ref(ref)
        raw = self._json("GET", version_url(ref))
        version: ModelVersion = self._validated(_VERSION, raw, "version")
        return version

    def _read(self, version: ModelVersion, name: str, digest: str) -> bytes:
        """Download the object ``digest`` (artifact ``name``); its sha256 is checked here."""
        size = version.sizes.get(name, MAX_JSON_ANSWER)
        path = object_url(digest)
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
        raw = self._json("GET", f"{API_PREFIX}/models")
        models: builtins.list[ModelVersion] = self._validated(
            _MODELS, raw.get("models") if isinstance(raw, dict) else None, "version list")
        return models

    def _set_alias(self, ref: str, name: str, who: str | None, only_if_at: int | str | None,
                   token: str | None) -> None:
        """Move alias ``name`` on the server (recorded with this client's token's name;
        ``token`` is ignored)."""
        self._json("PUT", alias_url(name),
                   {"ref": ref, "who": who, "only_if_at": only_if_at})

    def alias_history(self, name: str) -> builtins.list[AliasMove]:
        """Every move of alias ``name``, oldest first."""
        validate_alias(name)
        raw = self._json("GET", f"{alias_url(name)}/history")
        moves: builtins.list[AliasMove] = self._validated(_MOVES, raw, "alias history")
        return moves

    def aliases(self) -> dict[str, int]:
        """Every alias and the version number it points at now."""
        raw = self._json("GET", f"{API_PREFIX}/aliases")
        aliases: dict[str, int] = self._validated(_ALIASES, raw, "aliases")
        return aliases

    def verify(self) -> builtins.list[str]:
        """The server re-hashes every artifact; one line per problem."""
        raw = self._json("GET", f"{API_PREFIX}/verify")
        problems = raw.get("problems") if isinstance(raw, dict) else None
        if not isinstance(problems, builtins.list):
            raise RegistryError(f"{self.location}: unreadable verify report")
        return [served_text(str(p), self.location) for p in problems]
