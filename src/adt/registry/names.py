"""Validation of the names a user gives the registry: model references, aliases, file names.

Nothing a user types ever becomes a path inside the registry folder (artifacts are stored by
their sha256), but names are still checked strictly so that they stay safe to print, to use as
file names when a version is exported, and to tell apart from version numbers.
"""

from __future__ import annotations

import re

from adt.errors import InvalidNameError

#: An alias: lower case, starts with a letter, at most 64 characters.
ALIAS_PATTERN = re.compile(r"[a-z][a-z0-9\-_.]{0,63}")
#: An artifact file name: one path component, no leading dot, at most 128 characters.
FILE_NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9\-_.]{0,127}")
#: A version reference: ``v3`` or ``3``.
VERSION_PATTERN = re.compile(r"v?([0-9]{1,18})")
#: A sha256 digest as stored in the index.
SHA256_PATTERN = re.compile(r"[0-9a-f]{64}")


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
