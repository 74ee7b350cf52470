"""Register a model adapted while driving (``adt evaluate --adapt --register``)."""

from __future__ import annotations

from typing import Any

from adt.errors import ConfigError
from adt.gp_training.export import KernelData
from adt.registry import ModelMetadata, ModelVersion, Registry
from adt.registry.objects import sha256_hex
from adt.sideslip.adapt import AdaptiveSideslip


def register_adapted(registry: Registry, model: AdaptiveSideslip, parent: str | None,
                     drive: dict[str, Any]) -> ModelVersion:
    """Store ``model`` (:meth:`AdaptiveSideslip.export`) as a new ordinary kernel-data
    version whose lineage names its parent version and the drive it learnt on (``drive``:
    JSON facts such as track, site, feedback). It can then go through ``adt retrain``'s gate
    like any candidate. A version with the very same files (the same deterministic drive
    again) is given back instead of stored twice."""
    if parent is None:
        raise ConfigError("an adapted model needs the registered model it started from")
    if model.n == 0:
        raise ConfigError(f"nothing was learnt from {parent} on this drive (the labels agreed "
                          "with it): no new version")
    parent_version = registry.resolve(parent)
    arrays, meta = model.export({"parent": parent_version.name, "drive": drive})
    files = KernelData(arrays, meta).to_bytes()
    digests = {name: sha256_hex(data) for name, data in files.items()}
    for existing in registry.list():  # the same drive again gives back the same version
        if existing.files == digests:
            return existing
    pm = parent_version.metadata
    metadata = ModelMetadata(
        dataset_ids=list(pm.dataset_ids), site=drive.get("site", pm.site),
        method=f"{pm.method}+online-residual", hyperparameters=dict(pm.hyperparameters),
        labels="online-ekf", parent_version=parent_version.number,
        extra={**{k: pm.extra[k] for k in ("settings",) if k in pm.extra},
               **{k: meta[k] for k in ("domain", "std_calibration", "calibration")
                  if k in meta},
               "adapted_from": parent_version.name, "drive": drive,
               "adaptation": meta["adaptation"],
               "variance_scale": meta.get("variance_scale", 1.0)},
    )
    return registry.register(files, metadata)
