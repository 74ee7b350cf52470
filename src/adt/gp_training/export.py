"""Kernel data: what the controller's runtime needs, as plain arrays plus JSON. Never pickle.

The format (array names, shapes, meaning) is defined by :mod:`adt.controller.sideslip`.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from adt.controller.sideslip import (
    ARRAYS,
    JSON_NAME,
    KERNEL_FORMAT,
    KERNEL_FORMAT_VERSION,
    NPZ_NAME,
    SideslipRuntime,
)
from adt.errors import KernelDataError


@dataclass(frozen=True)
class KernelData:
    """Arrays (see ``adt.controller.sideslip.ARRAYS``) and JSON-serialisable metadata."""

    arrays: dict[str, np.ndarray]
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        missing = sorted(set(ARRAYS) - set(self.arrays))
        if missing:
            raise KernelDataError(f"kernel data lacks {', '.join(missing)}")

    def full_metadata(self) -> dict[str, Any]:
        """The metadata with the format header first."""
        return {"format": KERNEL_FORMAT, "format_version": KERNEL_FORMAT_VERSION,
                **{k: v for k, v in self.metadata.items()
                   if k not in ("format", "format_version")}}

    def to_bytes(self) -> dict[str, bytes]:
        """{'kernel.npz': ..., 'kernel.json': ...}, ready for the registry."""
        buf = io.BytesIO()
        arrays: dict[str, Any] = {k: np.asarray(v, dtype=np.float64)
                                  for k, v in self.arrays.items() if k in ARRAYS}
        np.savez_compressed(buf, **arrays)
        meta = json.dumps(self.full_metadata(), indent=2, sort_keys=False) + "\n"
        return {NPZ_NAME: buf.getvalue(), JSON_NAME: meta.encode("utf-8")}

    def save(self, folder: str | Path) -> tuple[Path, Path]:
        """Write ``kernel.npz`` and ``kernel.json`` into ``folder``; returns both paths."""
        out = Path(folder)
        out.mkdir(parents=True, exist_ok=True)
        paths = []
        for name, data in self.to_bytes().items():
            (out / name).write_bytes(data)
            paths.append(out / name)
        return paths[0], paths[1]

    @classmethod
    def from_bytes(cls, files: dict[str, bytes]) -> KernelData:
        """Inverse of :meth:`to_bytes` (checked by the runtime's loader)."""
        try:
            npz, meta = files[NPZ_NAME], files[JSON_NAME]
        except KeyError as exc:
            raise KernelDataError(f"kernel data needs {NPZ_NAME} and {JSON_NAME}") from exc
        rt = SideslipRuntime.from_bytes(npz, meta)  # validates
        with np.load(io.BytesIO(npz), allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
        return cls(arrays, rt.metadata)

    def runtime(self) -> SideslipRuntime:
        """The numpy runtime on these arrays (what the controller will run)."""
        return SideslipRuntime(self.arrays, self.full_metadata())
