"""The models pages' data: the versions filtered, one version's facts (metrics, settings,
lineage, its retrain comparison with the closed-loop figures), two versions side by side."""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from adt.registry import ModelVersion

#: The metrics the versions table shows, in this order (those a version has).
METRIC_COLUMNS = ("alpha_mae_deg", "alpha_p95_deg", "alpha_max_deg", "vy_err_mean_pct",
                  "calibration_95")
#: The closed-loop figures of a retrain's comparison (the gray-box MPC on the site's track).
CLOSED_LOOP_KEYS = ("lat_err_rms_m", "lat_err_mean_m", "lat_err_max_m", "completed")
#: A dataset id as the pipeline makes it (also what may name a folder to read).
DATASET_ID = re.compile(r"ds-[0-9a-f]{16}")
#: Longest filter value taken from a query [characters].
MAX_FILTER = 100


@dataclass(frozen=True)
class VersionFilter:
    """What the versions table is narrowed to (empty: any). ``tag``: ``key`` or
    ``key=value``; ``q``: text in the description, tags, datasets, method or site."""

    site: str = ""
    method: str = ""
    labels: str = ""
    alias: str = ""
    tag: str = ""
    dataset: str = ""
    q: str = ""

    def active(self) -> bool:
        """Whether any filter is set."""
        return any(getattr(self, k) for k in self.__dataclass_fields__)

    def matches(self, version: ModelVersion, aliases: Sequence[str]) -> bool:
        """Whether ``version`` (with the ``aliases`` on it) passes every filter."""
        m = version.metadata
        if self.site and (m.site or "") != self.site:
            return False
        if self.method and m.method != self.method:
            return False
        if self.labels and m.labels != self.labels:
            return False
        if self.alias and self.alias not in aliases:
            return False
        if self.dataset and self.dataset not in m.dataset_ids:
            return False
        if self.tag:
            key, eq, value = self.tag.partition("=")
            if key not in m.tags or (eq and m.tags[key] != value):
                return False
        if self.q:
            hay = " ".join([m.description, m.method, m.site or "", *m.dataset_ids,
                            *(f"{k}={v}" for k, v in m.tags.items()), *aliases]).lower()
            if self.q.lower() not in hay:
                return False
        return True


@dataclass(frozen=True)
class VersionRow:
    """One row of the versions table."""

    version: ModelVersion
    aliases: list[str]
    metrics: dict[str, float | None]


def aliases_by_version(aliases: dict[str, int]) -> dict[int, list[str]]:
    """Version number -> the aliases on it, sorted."""
    out: dict[int, list[str]] = {}
    for name, number in sorted(aliases.items()):
        out.setdefault(number, []).append(name)
    return out


def version_rows(versions: Iterable[ModelVersion], aliases: dict[str, int],
                 flt: VersionFilter) -> list[VersionRow]:
    """The versions that pass ``flt``, newest first."""
    on = aliases_by_version(aliases)
    rows = []
    for v in versions:
        names = on.get(v.number, [])
        if flt.matches(v, names):
            vm = v.metadata.validation_metrics
            rows.append(VersionRow(v, names, {k: vm.get(k) for k in METRIC_COLUMNS}))
    rows.sort(key=lambda r: -r.version.number)
    return rows


def facets(versions: Sequence[ModelVersion], aliases: dict[str, int]) -> dict[str, list[str]]:
    """The values each filter can take (for the filter form's lists)."""
    return {
        "site": sorted({v.metadata.site for v in versions if v.metadata.site}),
        "method": sorted({v.metadata.method for v in versions}),
        "labels": sorted({v.metadata.labels for v in versions}),
        "alias": sorted(aliases),
        "tag": sorted({f"{k}={val}" for v in versions for k, val in v.metadata.tags.items()}),
    }


def flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts as ``a.b.c -> value`` (lists of numbers kept whole)."""
    if not isinstance(data, dict):
        return {prefix: data} if prefix else {}
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, dict) and value:
            out.update(flatten(value, name))
        else:
            out[name] = value
    return out


@dataclass(frozen=True)
class GateFigures:
    """A retrain's figures: candidate against incumbent, open loop then closed loop."""

    rows: list[tuple[str, Any, Any]]
    """(metric, candidate, incumbent or None)"""
    closed_loop: list[tuple[str, Any, Any]]


def gate_figures(metrics: dict[str, Any] | None) -> GateFigures | None:
    """A retrain's ``{"candidate": {...}, "incumbent": {...}}`` as table rows; None if none."""
    if not metrics or not isinstance(metrics.get("candidate"), dict):
        return None
    cand: dict[str, Any] = metrics["candidate"]
    got = metrics.get("incumbent")
    inc: dict[str, Any] = got if isinstance(got, dict) else {}
    keys = list(dict.fromkeys([*cand, *inc]))
    open_loop = [(k, cand.get(k), inc.get(k)) for k in keys if k not in CLOSED_LOOP_KEYS]
    closed = [(k, cand.get(k), inc.get(k)) for k in CLOSED_LOOP_KEYS if k in keys]
    return GateFigures(open_loop, closed)


@dataclass(frozen=True)
class VersionFacts:
    """What a version's page shows beside its plots."""

    version: ModelVersion
    aliases: list[str]
    settings: dict[str, Any]
    hyperparameters: dict[str, Any]
    calibration: dict[str, Any]
    retrain: dict[str, Any] | None
    gate: GateFigures | None
    lineage: dict[str, Any]
    children: list[int]
    datasets: list[tuple[str, bool]]
    """(dataset id, whether its folder is on this server: plots need it)"""
    other: dict[str, Any] = field(default_factory=dict)
    """the rest of ``extra``, flattened"""


_SHOWN_EXTRA = {"settings", "retrain", "calibration", "domain", "std_calibration",
                "adapted_from", "drive", "training_key"}


def version_facts(version: ModelVersion, versions: Sequence[ModelVersion],
                  aliases: dict[str, int], datasets_dir: Path | None) -> VersionFacts:
    """The facts of ``version`` (``versions``: every version, for its children)."""
    m = version.metadata
    extra = m.extra
    retrain = extra.get("retrain") if isinstance(extra.get("retrain"), dict) else None
    lineage: dict[str, Any] = {"parent": m.parent_version}
    if "adapted_from" in extra:
        lineage["adapted from"] = extra["adapted_from"]
    if isinstance(extra.get("drive"), dict):
        lineage.update({f"drive.{k}": v for k, v in flatten(extra["drive"]).items()})
    if "training_key" in extra:
        lineage["training key"] = extra["training_key"]
    calibration = {f"{k}.{kk}" if kk else k: vv
                   for k in ("std_calibration", "domain", "calibration") if k in extra
                   for kk, vv in (flatten(extra[k]).items() if isinstance(extra[k], dict)
                                  else [("", extra[k])])}
    return VersionFacts(
        version=version,
        aliases=aliases_by_version(aliases).get(version.number, []),
        settings=flatten(extra.get("settings", {})),
        hyperparameters=dict(m.hyperparameters),
        calibration=calibration,
        retrain=retrain,
        gate=gate_figures(retrain.get("comparison") if retrain else None),
        lineage=lineage,
        children=[v.number for v in versions if v.metadata.parent_version == version.number],
        datasets=[(d, dataset_folder(datasets_dir, d) is not None) for d in m.dataset_ids],
        other={k: v for k, v in flatten({k: extra[k] for k in extra
                                         if k not in _SHOWN_EXTRA}).items()},
    )


def dataset_folder(datasets_dir: Path | None, dataset_id: str) -> Path | None:
    """The folder of dataset ``dataset_id`` under ``datasets_dir`` if it holds one (an id
    that is no dataset id names no folder)."""
    if datasets_dir is None or DATASET_ID.fullmatch(dataset_id) is None:
        return None
    folder = datasets_dir / dataset_id
    return folder if (folder / "metadata.json").is_file() else None


def plot_datasets(versions: Sequence[ModelVersion], datasets_dir: Path | None) -> list[str]:
    """The datasets the plots of ``versions`` can be drawn on: those of the first version's
    (then the others') held on this server, in their order, each once."""
    seen: list[str] = []
    for v in versions:
        validated = v.metadata.extra.get("validated_on")
        ids = [*(validated if isinstance(validated, list) else []), *v.metadata.dataset_ids]
        for d in ids:
            if isinstance(d, str) and d not in seen and dataset_folder(datasets_dir, d):
                seen.append(d)
    return seen


@dataclass(frozen=True)
class CompareRow:
    """One line of two versions side by side."""

    key: str
    a: Any
    b: Any
    delta: float | None
    """b - a for two numbers"""

    @property
    def differs(self) -> bool:
        """Whether the two values differ."""
        return bool(self.a != self.b)


def _rows(a: dict[str, Any], b: dict[str, Any]) -> list[CompareRow]:
    rows = []
    for key in dict.fromkeys([*a, *b]):
        va, vb = a.get(key), b.get(key)
        delta = None
        if isinstance(va, int | float) and isinstance(vb, int | float) \
                and not isinstance(va, bool) and not isinstance(vb, bool):
            delta = float(vb) - float(va)
        rows.append(CompareRow(key, va, vb, delta))
    return rows


def compare(a: ModelVersion, b: ModelVersion) -> list[tuple[str, list[CompareRow]]]:
    """``a`` and ``b`` side by side: facts, validation metrics, gate figures, settings and
    hyperparameters."""
    def facts(v: ModelVersion) -> dict[str, Any]:
        m = v.metadata
        return {"site": m.site, "method": m.method, "labels": m.labels,
                "created": m.created_at.isoformat(), "parent": m.parent_version,
                "datasets": ", ".join(m.dataset_ids), "description": m.description,
                "tags": ", ".join(f"{k}={x}" for k, x in sorted(m.tags.items())),
                "package": m.package_version}

    def gate(v: ModelVersion) -> dict[str, Any]:
        r = v.metadata.extra.get("retrain")
        cand = (r or {}).get("comparison", {}).get("candidate", {}) if isinstance(r, dict) \
            else {}
        return {k: cand[k] for k in CLOSED_LOOP_KEYS if k in cand}

    return [
        ("Facts", _rows(facts(a), facts(b))),
        ("Validation metrics", _rows(dict(a.metadata.validation_metrics),
                                     dict(b.metadata.validation_metrics))),
        ("Closed loop at its gate (gray-box MPC)", _rows(gate(a), gate(b))),
        ("Settings", _rows(flatten(a.metadata.extra.get("settings", {})),
                           flatten(b.metadata.extra.get("settings", {})))),
        ("Hyperparameters", _rows(dict(a.metadata.hyperparameters),
                                  dict(b.metadata.hyperparameters))),
    ]
