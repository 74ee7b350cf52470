"""The error hierarchy of adt.

Every error a user can cause derives from :class:`AdtError`; the CLI prints it as one line and
exits with code 2. Subclasses also derive from a built-in where that fits, so that library
users can catch them either way.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence


class AdtError(Exception):
    """Root of every error caused by bad input or usage (CLI exit code 2).

    ``details`` is extra JSON-serialisable context (for example the rejected files) that
    ``--json`` prints beside the message.
    """

    details: dict[str, object]

    def __init__(self, *args: object, details: dict[str, object] | None = None) -> None:
        super().__init__(*args)
        self.details = dict(details or {})


class ConfigError(AdtError, ValueError):
    """A setting, site file or parameter is invalid."""


class TrackError(AdtError, ValueError):
    """A track (built-in name or CSV file) cannot be used."""


class InputFileError(AdtError, ValueError):
    """An input file cannot be read; the message names the file and the place."""

    def __init__(self, path: str, where: str, reason: str) -> None:
        self.path = path
        self.where = where
        self.reason = reason
        place = f" ({where})" if where else ""
        super().__init__(f"{path}{place}: {reason}")


class SignalMissingError(AdtError, KeyError):
    """A signal that the configuration names is absent from a file."""

    def __init__(self, path: str, signal: str, source: str) -> None:
        self.path = path
        self.signal = signal
        self.source = source
        super().__init__(f"{path}: signal '{signal}' (configured as '{source}') not found")

    def __str__(self) -> str:  # KeyError quotes its argument; keep the plain line.
        return str(self.args[0])


class SignalsMissingError(SignalMissingError):
    """Every configured signal that one file lacks or cannot give, reported at once.

    ``missing`` holds one ``(quantity, source, why)`` per signal (``source`` is
    ``topic.field`` or ``Message.Signal``); ``topics`` maps each topic of the file to its
    type (empty for a CAN log). The message is one line: the file, each signal with why, then
    the file's topics (the first :data:`TOPICS_IN_MESSAGE`); ``details`` (what ``--json``
    prints) holds the lists whole.
    """

    TOPICS_IN_MESSAGE = 40

    def __init__(self, path: str, missing: Sequence[tuple[str, str, str]],
                 topics: Mapping[str, str] | None = None) -> None:
        self.path = path
        self.missing = [tuple(m) for m in missing]
        self.topics = dict(topics or {})
        quantity, source, _ = self.missing[0]
        self.signal, self.source = source, quantity  # as SignalMissingError names them
        n = len(self.missing)
        items = "; ".join(f"'{src}' ({q}): {why}" for q, src, why in self.missing)
        line = f"{path}: {n} of the site's signals cannot be read: {items}"
        if topics is not None:
            names = [f"{t} ({typ})" if typ else t for t, typ in self.topics.items()]
            shown = names[:self.TOPICS_IN_MESSAGE]
            more = f", ... ({len(names) - len(shown)} more)" if len(names) > len(shown) else ""
            line += (f"; the file's {len(names)} topic{'s' if len(names) != 1 else ''}: "
                     + (", ".join(shown) + more if names else "none"))
        AdtError.__init__(self, line, details={
            "missing": [{"quantity": q, "source": s, "reason": w} for q, s, w in self.missing],
            "topics": self.topics})


class RegistryError(AdtError):
    """The model registry refuses an operation (unknown version, changed artifact, bad name)."""


class ModelNotFoundError(RegistryError, LookupError):
    """A model reference (``v3``, ``3`` or an alias) names nothing in the registry."""


class IntegrityError(RegistryError):
    """A stored artifact no longer matches its recorded sha256."""


class DatasetError(AdtError, ValueError):
    """A dataset folder is missing, malformed or unusable for the requested step."""


class InvalidNameError(RegistryError, ValueError):
    """A model reference, alias or artifact file name is malformed or unsafe."""


class InvalidModelError(RegistryError, ValueError):
    """What is to be registered is no loadable model version: kernel data that does not
    decode, a non-finite metric."""


class ArtifactNotFoundError(RegistryError, LookupError):
    """A model version has no artifact of the requested name."""


class RegistryNotFoundError(RegistryError, FileNotFoundError):
    """No registry exists at the given folder (and creating one was not asked for)."""


class RegistryUnreachableError(RegistryError, ConnectionError):
    """A served registry could not be reached (after the retries); ``reason`` says why
    (``Connection refused``, ``timed out``, ``HTTP 503``)."""

    def __init__(self, message: str, reason: str | None = None) -> None:
        super().__init__(message)
        self.reason = reason if reason is not None else message


class FitError(AdtError, RuntimeError):
    """A model cannot be fitted (e.g. the kernel matrix is not positive definite)."""


class KernelDataError(AdtError, ValueError):
    """Kernel data (``kernel.npz`` / ``kernel.json``) is missing, malformed or of another format."""


def first_line(exc: BaseException, limit: int = 200) -> str:
    """The first line of ``exc``'s message, at most ``limit`` characters ("..." marks a cut);
    the exception's type name when the message is empty."""
    lines = str(exc).strip().splitlines()
    text = lines[0].strip() if lines else ""
    if not text:
        return type(exc).__name__
    return text if len(text) <= limit else text[: max(limit - 3, 1)] + "..."


def one_line(exc: BaseException, limit: int = 300) -> str:
    """``exc`` as one line for a user: an :class:`AdtError` speaks for itself, any other
    exception is named with its type (``"ValueError: bad value"``, or ``"ValueError"``)."""
    text = first_line(exc, limit)
    if isinstance(exc, AdtError) or text == type(exc).__name__:
        return text
    return f"{type(exc).__name__}: {text}"


class ServiceError(AdtError):
    """The training service: its database, a job or recording that does not exist."""


class JobNotFoundError(ServiceError, LookupError):
    """No job or recording of that id."""
