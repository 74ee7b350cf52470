"""What the GP reads from a dataset: a small Protocol, an in-memory dataset, and the label choice.

The pipeline's ``Dataset`` (``adt.pipeline.dataset``) is read through ``column(name)``; ``has``
falls back to asking for the column and ``id`` to ``metadata.id`` where it lacks them. Tests
and notebooks use :class:`ArrayDataset`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol, cast, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from adt.errors import DatasetError
from adt.numeric import FloatArray

#: Columns of each label source: inputs (phi, omega, vx) and the label alpha.
SOURCES: dict[str, tuple[str, str, str, str]] = {
    "truth": ("truth_phi", "truth_omega", "truth_vx", "truth_alpha"),
    "ekf": ("phi", "omega", "vx", "alpha"),
}


@runtime_checkable
class SideslipData(Protocol):
    """The part of a dataset the GP uses."""

    @property
    def id(self) -> str:
        """Dataset id (recorded in the model's metadata)."""
        ...

    def column(self, name: str) -> NDArray[np.generic]:
        """One column as a 1-D array."""
        ...

    def has(self, name: str) -> bool:
        """Whether the column exists."""
        ...


@dataclass(frozen=True)
class ArrayDataset:
    """An in-memory dataset: named 1-D columns of equal length."""

    columns: Mapping[str, NDArray[np.generic]]
    dataset_id: str = "in-memory"

    def __post_init__(self) -> None:
        lengths = {name: len(v) for name, v in self.columns.items()}
        if len(set(lengths.values())) > 1:
            raise DatasetError(f"columns of unequal length: {lengths}")

    @property
    def id(self) -> str:
        return self.dataset_id

    def column(self, name: str) -> NDArray[np.generic]:
        if name not in self.columns:
            raise DatasetError(f"dataset {self.dataset_id}: no column '{name}'")
        return np.asarray(self.columns[name])

    def has(self, name: str) -> bool:
        return name in self.columns

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0


def _has(ds: SideslipData, name: str) -> bool:
    try:
        return bool(ds.has(name))
    except AttributeError:  # a Dataset without has(): ask for the column
        try:
            ds.column(name)
        except (KeyError, DatasetError):
            return False
        return True


def dataset_id(ds: SideslipData) -> str:
    """``ds.id``, or ``ds.metadata.id`` (the pipeline's Dataset), or 'unnamed'."""
    ident = getattr(ds, "id", None)
    if ident is None:
        ident = getattr(getattr(ds, "metadata", None), "id", None)
    return str(ident) if ident is not None else "unnamed"


def resolve_labels(datasets: Sequence[SideslipData], labels: str | None) -> str:
    """The label source: ``labels`` if given, else 'truth' when every dataset has truth_alpha."""
    if labels is not None:
        if labels not in SOURCES:
            raise DatasetError(f"labels must be 'truth' or 'ekf', got '{labels}'")
        return labels
    return "truth" if all(_has(d, "truth_alpha") for d in datasets) else "ekf"


@dataclass(frozen=True)
class SideslipSamples:
    """Inputs, labels and provenance gathered from one or more datasets.

    z : ndarray (n, 3) [rad, rad/s, m/s]; alpha : ndarray (n,) [rad]; vx : (n,) [m/s];
    vy : (n,) [m/s] or None (truth_vy when the labels are truth); t : (n,) [s];
    group : (n,) int, index into ``groups`` (the 'dataset-id/segment' names).
    """

    z: FloatArray
    alpha: FloatArray
    vy: FloatArray | None
    t: FloatArray
    group: NDArray[np.int64]
    groups: tuple[str, ...]
    label_source: str
    dataset_ids: tuple[str, ...]

    def take(self, rows: NDArray[np.int64] | NDArray[np.bool_]) -> SideslipSamples:
        """The samples at ``rows`` (indices or a mask)."""
        return SideslipSamples(
            z=self.z[rows], alpha=self.alpha[rows],
            vy=None if self.vy is None else self.vy[rows], t=self.t[rows],
            group=self.group[rows], groups=self.groups, label_source=self.label_source,
            dataset_ids=self.dataset_ids,
        )

    def __len__(self) -> int:
        return int(self.alpha.shape[0])

    def mirrored(self) -> SideslipSamples:
        """These samples plus their mirror image (phi, omega, alpha, v_y negated).

        The truck is left-right symmetric, so alpha(-phi, -omega, vx) = -alpha(phi, omega,
        vx): a route that turns mostly one way still teaches both directions.
        """
        flip = np.array([-1.0, -1.0, 1.0])
        return SideslipSamples(
            z=np.concatenate([self.z, self.z * flip]),
            alpha=np.concatenate([self.alpha, -self.alpha]),
            vy=None if self.vy is None else np.concatenate([self.vy, -self.vy]),
            t=np.concatenate([self.t, self.t]),
            group=np.concatenate([self.group, self.group]),
            groups=self.groups, label_source=self.label_source, dataset_ids=self.dataset_ids,
        )


def gather(
    datasets: SideslipData | Sequence[SideslipData], labels: str | None = None
) -> SideslipSamples:
    """Read inputs and labels from the same source (truth or EKF) of every dataset.

    Rows with a non-finite input or label are dropped. With ``labels`` None (truth where the
    data has it), a dataset whose rows only partly have truth (recordings with and without
    ``/truth`` ingested together) is refused rather than silently cut to its truth rows.
    """
    seq: list[SideslipData]
    if hasattr(datasets, "column"):
        seq = [cast(SideslipData, datasets)]
    else:
        seq = list(cast(Sequence[SideslipData], datasets))
    if not seq:
        raise DatasetError("no dataset given")
    source = resolve_labels(seq, labels)
    cols = SOURCES[source]
    zs: list[FloatArray] = []
    alphas: list[FloatArray] = []
    vys: list[FloatArray | None] = []
    ts: list[FloatArray] = []
    grp: list[NDArray[np.int64]] = []
    groups: list[str] = []
    for ds in seq:
        missing = [c for c in cols if not _has(ds, c)]
        if missing:
            raise DatasetError(
                f"dataset {dataset_id(ds)}: labels '{source}' need column(s) "
                f"{', '.join(missing)}"
            )
        z = np.column_stack([np.asarray(ds.column(c), dtype=np.float64) for c in cols[:3]])
        a = np.asarray(ds.column(cols[3]), dtype=np.float64)
        n = a.shape[0]
        t = np.asarray(ds.column("t"), np.float64) if _has(ds, "t") else np.arange(n, dtype=float)
        seg = np.asarray(ds.column("segment")) if _has(ds, "segment") else np.zeros(n, np.int64)
        vy = None
        if source == "truth" and _has(ds, "truth_vy"):
            vy = np.asarray(ds.column("truth_vy"), dtype=np.float64)
        ok = np.isfinite(z).all(axis=1) & np.isfinite(a)
        untrue = 0
        if labels is None and source == "truth" and _has(ds, SOURCES["ekf"][3]):
            estimated = np.isfinite(np.asarray(ds.column(SOURCES["ekf"][3]), np.float64))
            untrue = int(np.count_nonzero(estimated & ~ok))
        if untrue:
            raise DatasetError(
                f"dataset {dataset_id(ds)}: {untrue} of {n} rows have no truth (recordings "
                "without /truth ingested with ones that have it); pass --labels ekf to train "
                "on every row, or --labels truth to use only the rows with truth")
        uniq, inv = np.unique(seg[ok], return_inverse=True)
        grp.append(inv.astype(np.int64) + len(groups))
        groups.extend(f"{dataset_id(ds)}/{u}" for u in uniq.tolist())
        zs.append(z[ok])
        alphas.append(a[ok])
        ts.append(t[ok])
        vys.append(None if vy is None else vy[ok])
    vy_all: FloatArray | None = None
    if all(v is not None for v in vys):
        vy_all = np.concatenate([v for v in vys if v is not None])
    out = SideslipSamples(
        z=np.concatenate(zs), alpha=np.concatenate(alphas), vy=vy_all, t=np.concatenate(ts),
        group=np.concatenate(grp), groups=tuple(groups), label_source=source,
        dataset_ids=tuple(dataset_id(d) for d in seq),
    )
    if len(out) == 0:
        raise DatasetError(f"dataset(s) {', '.join(out.dataset_ids)}: no finite rows")
    return out
