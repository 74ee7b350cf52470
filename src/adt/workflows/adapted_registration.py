"""Register a model adapted while driving (``adt evaluate --adapt --register``)."""

from __future__ import annotations

from typing import Any

from adt.errors import ConfigError
from adt.gp_training import KernelData
from adt.registry import ModelMetadata, ModelVersion, Registry, sha256_hex
from adt.sideslip import AdaptiveSideslip


def not_registrable(model: AdaptiveSideslip, *, completed: bool, diverged: bool) -> str | None:
    """Why a model adapted on a drive must not be registered, or None: the drive diverged or
    did not complete (what was learnt there came from a truck out of control), or the
    estimator was suspect at the end (its last labels were all refused)."""
    if diverged:
        return "the drive diverged: a model adapted on it is never registered"
    if not completed:
        return "the drive did not complete: a model adapted on it is never registered"
    if model.estimator_suspect:
        return (f"the estimator's last {model.refused_run} labels were all refused "
                f"({_refusals(model)}): a model adapted on it is never registered")
    if model.n == 0:
        return "nothing was learnt on this drive (the labels agreed with the model)"
    return None


def _refusals(model: AdaptiveSideslip) -> str:
    return ", ".join(f"{k} {v}" for k, v in model.labels_refused.items() if v) or "none"


def register_adapted(registry: Registry, model: AdaptiveSideslip, parent: str | None,
                     drive: dict[str, Any], *, completed: bool,
                     diverged: bool) -> ModelVersion:
    """Store ``model`` (:meth:`AdaptiveSideslip.export`) as a new ordinary kernel-data
    version whose lineage names its parent version and the drive it learnt on (``drive``:
    JSON facts such as track, site, feedback). It can then go through ``adt retrain``'s gate
    like any candidate. A version with the very same files (the same deterministic drive
    again) is given back instead of stored twice. Refused (:class:`ConfigError`) for a drive
    that diverged or did not complete (:func:`not_registrable`)."""
    if parent is None:
        raise ConfigError("an adapted model needs the registered model it started from")
    why = not_registrable(model, completed=completed, diverged=diverged)
    if why is not None and model.n > 0:
        raise ConfigError(f"{parent}: {why}")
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
               "labels_refused": dict(model.labels_refused),
               "adaptation": meta["adaptation"],
               "variance_scale": meta.get("variance_scale", 1.0)},
    )
    return registry.register(files, metadata)
