"""The shipped J1939 DBC and loading of user DBC files."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import cantools.database
from cantools.database.can import Database

from adt.errors import InputFileError, first_line

DEFAULT_DBC_NAME = "adt_j1939.dbc"


def default_dbc_path() -> Path:
    """Path of the DBC shipped with adt (``adt/data/adt_j1939.dbc``)."""
    return Path(str(resources.files("adt") / "data" / DEFAULT_DBC_NAME))


def load_dbc(dbc: str | Path | Database | None = None) -> Database:
    """Return a cantools database: ``dbc`` itself, the file it names, or the shipped DBC."""
    if isinstance(dbc, Database):
        return dbc
    path = default_dbc_path() if dbc is None else Path(dbc)
    try:
        db = cantools.database.load_file(str(path), database_format="dbc", strict=True)
    except OSError as exc:
        raise InputFileError(str(path), "", f"cannot open DBC: {exc.strerror or exc}") from exc
    except (cantools.database.UnsupportedDatabaseFormatError, ValueError) as exc:
        raise InputFileError(str(path), "", f"not a valid DBC: {first_line(exc)}") from exc
    if not isinstance(db, Database):
        raise InputFileError(str(path), "", "not a CAN database")
    return db
