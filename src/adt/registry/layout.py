"""The registry's wire format and folder layout, shared by every client of it.

What a registry folder, a served registry and their clients (the local store, the HTTP
backend, the server, the truck's fetch in :mod:`adt.sideslip.fetch`) must agree on: the names
and their patterns, the bearer-token variable, the folder layout (``index.sqlite3`` and
``objects/ab/abcdef...``), the index queries that resolve a reference, the API paths, and how
a server names itself in its error messages.

Standard library plus :mod:`adt.errors` only: the truck side imports it (tested in
``tests/test_layering.py``).
"""

from __future__ import annotations

import json
import re
import sqlite3
from pathlib import Path
from urllib.parse import quote

from adt.errors import InvalidNameError

#: Environment variable with the bearer token a client sends to a served registry.
TOKEN_ENV = "ADT_REGISTRY_TOKEN"
#: How a server names its registry in messages; a client puts the server's URL there.
SERVED_NAME = "<served registry>"
#: The largest artifact a registry stores, serves or a truck fetches [bytes].
MAX_OBJECT_BYTES = 1 << 30
#: Name of the SQLite index inside a registry folder.
INDEX_FILE = "index.sqlite3"
#: Folder of the artifact objects inside a registry folder (``objects/ab/abcdef...``).
OBJECTS_DIR = "objects"
#: Prefix of every path of the HTTP API.
API_PREFIX = "/v1"

#: An alias: lower case, starts with a letter, at most 64 characters.
ALIAS_PATTERN = re.compile(r"[a-z][a-z0-9\-_.]{0,63}")
#: An artifact file name: one path component, no leading dot, at most 128 characters.
FILE_NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9\-_.]{0,127}")
#: A version reference: ``v3`` or ``3``.
VERSION_PATTERN = re.compile(r"v?([0-9]{1,18})")
#: The largest version number (what :data:`VERSION_PATTERN`'s 18 digits can name; fits
#: SQLite's 64-bit integers).
MAX_VERSION = 10**18 - 1
#: A sha256 digest as stored in the index and naming an object.
SHA256_PATTERN = re.compile(r"[0-9a-f]{64}")
#: A truck's id (``T07``, ``truck-17``): what a truck names itself by when it resolves a
#: model (``?truck=``) and reports telemetry.
TRUCK_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9\-_.]{0,63}")
#: The query parameter of a truck's resolve: a served training service answers a truck of
#: a site's canary with the canary's version.
TRUCK_QUERY = "truck"


def is_url(location: str | Path | None) -> bool:
    """True if ``location`` is an ``http://`` or ``https://`` URL (not a folder)."""
    return isinstance(location, str) and location.lower().startswith(("http://", "https://"))


# -- names ------------------------------------------------------------------------------
# Nothing a user types ever becomes a path inside the registry folder (artifacts are stored
# by their sha256), but names are still checked strictly so that they stay safe to print, to
# use as file names when a version is exported, and to tell apart from version numbers.


def validate_alias(name: str) -> str:
    """Return ``name`` if it is a valid alias, else raise :class:`InvalidNameError`.

    Aliases match ``[a-z][a-z0-9-_.]{0,63}`` and are never a version reference (``v3``).
    """
    if not isinstance(name, str) or ALIAS_PATTERN.fullmatch(name) is None:
        raise InvalidNameError(
            f"invalid alias {name!r}: use 1-64 characters of a-z, 0-9, '-', '_', '.', "
            "starting with a letter"
        )
    if VERSION_PATTERN.fullmatch(name) is not None:
        raise InvalidNameError(f"invalid alias {name!r}: it reads as a version number")
    return name


def validate_file_name(name: str) -> str:
    """Return ``name`` if it is a safe artifact file name, else raise :class:`InvalidNameError`.

    One path component of ``A-Z a-z 0-9 - _ .``, not starting with a dot: no ``/``, ``\\``,
    ``..``, absolute paths, NUL or other control characters.
    """
    if not isinstance(name, str) or FILE_NAME_PATTERN.fullmatch(name) is None:
        raise InvalidNameError(
            f"invalid artifact file name {name!r}: use 1-128 characters of A-Z, a-z, 0-9, "
            "'-', '_', '.', not starting with a dot (no folders)"
        )
    return name


def parse_version_ref(ref: str) -> int | None:
    """The version number in ``ref`` (``"v3"`` or ``"3"`` -> 3), or None if it is no number."""
    match = VERSION_PATTERN.fullmatch(ref)
    return int(match.group(1)) if match else None


def validate_ref(ref: str) -> str:
    """Return ``ref`` if it is a version reference or a valid alias, else raise."""
    if not isinstance(ref, str):
        raise InvalidNameError(f"invalid model reference {ref!r}: expected a string")
    if parse_version_ref(ref) is not None or ALIAS_PATTERN.fullmatch(ref) is not None:
        return ref
    raise InvalidNameError(
        f"invalid model reference {ref!r}: expected v<N>, <N> or an alias name"
    )


# -- the folder -------------------------------------------------------------------------


def index_path(root: Path) -> Path:
    """The index file of the registry folder ``root`` (a folder without one holds no
    registry yet: it is made by the first write)."""
    return root / INDEX_FILE


def object_path(objects: Path, digest: str) -> Path:
    """Where the object with sha256 ``digest`` lives under the objects folder ``objects``
    (``ab/abcdef...``); ValueError unless ``digest`` is a sha256, so it stays inside."""
    if not isinstance(digest, str) or SHA256_PATTERN.fullmatch(digest) is None:
        raise ValueError(f"{digest!r} is not a sha256 hex digest")
    return objects / digest[:2] / digest


def connect_read_only(index: Path) -> sqlite3.Connection:
    """A read-only connection to the index file ``index`` (it must exist): the truck's."""
    return sqlite3.connect(f"file:{quote(str(index.resolve()))}?mode=ro", uri=True,
                           timeout=30.0)


def alias_target(conn: sqlite3.Connection, name: str) -> int | None:
    """The version number alias ``name`` points at in the index, or None if it is unset."""
    row = conn.execute("SELECT version FROM aliases WHERE name = ?", (name,)).fetchone()
    return None if row is None else int(row[0])


def version_number(conn: sqlite3.Connection, ref: str) -> int | None:
    """The number ``ref`` (``v3``, ``3`` or an alias) names in the index, or None if an
    alias is unset (a number is returned as is: whether that version exists is not checked)."""
    number = parse_version_ref(ref)
    return alias_target(conn, ref) if number is None else number


def artifact_rows(conn: sqlite3.Connection, number: int) -> list[tuple[str, str, int]]:
    """(file name, sha256, size in bytes) of every artifact of version ``number``, by name
    (empty: no such version)."""
    rows = conn.execute(
        "SELECT name, sha256, size FROM artifacts WHERE version = ? ORDER BY name", (number,)
    ).fetchall()
    return [(str(name), str(sha), int(size)) for name, sha, size in rows]


# -- the HTTP API -----------------------------------------------------------------------


def version_url(ref: str) -> str:
    """The API path of the version ``ref`` names (``/v1/models/production``)."""
    return f"{API_PREFIX}/models/{quote(ref, safe='')}"


def object_url(digest: str) -> str:
    """The API path of the object with sha256 ``digest``."""
    return f"{API_PREFIX}/objects/{digest}"


def alias_url(name: str) -> str:
    """The API path of alias ``name``."""
    return f"{API_PREFIX}/aliases/{quote(name, safe='')}"


def served_error(data: bytes, url: str, *, raw: bool = False) -> tuple[str, str]:
    """(message, kind) of a server's error answer ``{"error": ..., "type": ...}``: its first
    line, with the server's name for itself replaced by ``url``. An answer that is no such
    JSON gives ("", "") or, with ``raw``, its first 200 bytes as text (and no kind)."""
    try:
        payload = json.loads(data)
        message = str(payload.get("error") or payload.get("detail") or "")
        kind = str(payload.get("type", ""))
    except (ValueError, AttributeError):
        message, kind = (data[:200].decode("utf-8", "replace") if raw else ""), ""
    lines = message.replace(SERVED_NAME, url).splitlines()
    return (lines[0] if lines else ""), kind


def served_text(text: str, url: str) -> str:
    """``text`` from a server with its name for itself replaced by ``url``."""
    return text.replace(SERVED_NAME, url)

