"""Kernel data: what the truck's runtime needs, as plain arrays plus JSON. Never pickle.

The format (array names, shapes, meaning) is :mod:`adt.sideslip.kernel_format`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from adt.atomic import write_atomic
from adt.errors import KernelDataError
from adt.sideslip import ARRAYS, JSON_NAME, NPZ_NAME, SideslipRuntime, decode, encode, with_header


@dataclass(frozen=True)
class KernelData:
    """Arrays (see ``adt.sideslip.kernel_format.ARRAYS``) and JSON-serialisable metadata."""

    arrays: dict[str, np.ndarray]
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        missing = sorted(set(ARRAYS) - set(self.arrays))
        if missing:
            raise KernelDataError(f"kernel data lacks {', '.join(missing)}")

    def full_metadata(self) -> dict[str, Any]:
        """The metadata with the format header first."""
        return with_header(self.metadata)

    def to_bytes(self) -> dict[str, bytes]:
        """{'kernel.npz': ..., 'kernel.json': ...}, ready for the registry."""
        return encode(self.arrays, self.metadata)

    def save(self, folder: str | Path) -> tuple[Path, Path]:
        """Write ``kernel.npz`` and ``kernel.json`` into ``folder``, each atomically; returns
        both paths."""
        out = Path(folder)
        paths = []
        for name, data in self.to_bytes().items():
            write_atomic(out / name, data)
            paths.append(out / name)
        return paths[0], paths[1]

    @classmethod
    def from_bytes(cls, files: dict[str, bytes]) -> KernelData:
        """Inverse of :meth:`to_bytes`, checked."""
        try:
            npz, meta = files[NPZ_NAME], files[JSON_NAME]
        except KeyError as exc:
            raise KernelDataError(f"kernel data needs {NPZ_NAME} and {JSON_NAME}") from exc
        arrays, metadata = decode(npz, meta)
        return cls(arrays, metadata)

    def runtime(self) -> SideslipRuntime:
        """The numpy runtime on these arrays (what the controller will run)."""
        return SideslipRuntime(self.arrays, self.full_metadata())
