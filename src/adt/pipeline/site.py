"""Site configuration: which source field or DBC signal is which quantity, and how to clean.

A site file is TOML, read with :mod:`tomllib` into the frozen pydantic models below. The
built-in ``default`` site (``adt/data/sites/default.toml``) matches what ``adt simulate``
writes, on the MCAP side and on the CAN side.
"""

from __future__ import annotations

import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Literal, get_args

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from adt.errors import ConfigError
from adt.estimation import EkfSettings
from adt.vehicle import GroundParams, VehicleParams

Unit = Literal["deg", "rad", "km/h", "m/s", "deg/s", "rad/s"]
HeadingConvention = Literal["enu", "compass"]
TimeSource = Literal["auto", "header", "log"]

#: A quantity a site maps.
Quantity = Literal[
    "articulation",
    "wheel_speed",
    "yaw_rate",
    "latitude",
    "longitude",
    "vel_east",
    "vel_north",
    "heading",
]
#: The quantities a site maps, in the order the EKF thinks of them.
QUANTITIES: tuple[str, ...] = get_args(Quantity)

#: SI unit each quantity ends up in (latitude/longitude stay in degrees until ENU).
SI_UNIT: dict[str, str] = {
    "articulation": "rad",
    "wheel_speed": "m/s",
    "yaw_rate": "rad/s",
    "latitude": "deg",
    "longitude": "deg",
    "vel_east": "m/s",
    "vel_north": "m/s",
    "heading": "rad",
}

_FROZEN = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)  # a site is finite
#: A truck's id: ``adt.registry.layout.TRUCK_PATTERN`` (pipeline may not import registry;
#: a test keeps the two equal).
_TRUCK_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9\-_.]{0,63}")


class McapField(BaseModel):
    """A field of an MCAP topic: a path into the decoded message (:mod:`adt.pipeline.fieldpath`:
    ``a.b``, ``position[0]``, ``position[name=joint]``; a quaternion gives its yaw [rad])."""

    model_config = _FROZEN

    topic: str = Field(min_length=1, description="MCAP channel topic")
    field: str = Field(min_length=1, max_length=500,
                       description="path into the message: dots, [N], [name=VALUE]")
    unit: Unit = Field(description="unit of the field's values")
    convention: HeadingConvention = Field(
        "enu", description="heading only: 'enu' (CCW from east) or 'compass' (CW from north)"
    )
    time: TimeSource = Field(
        "auto", description="'header': header.stamp, 'log': the log time, 'auto': the stamp "
        "where the messages have one")

    @field_validator("field")
    @classmethod
    def _path(cls, v: str) -> str:
        from adt.pipeline.fieldpath import parse_path

        try:
            parse_path(v)
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        return v

    @property
    def source(self) -> str:
        """``topic.field``, as error messages name it."""
        return f"{self.topic}.{self.field}"


class CanSignal(BaseModel):
    """A signal of a DBC message."""

    model_config = _FROZEN

    message: str = Field(min_length=1, description="DBC message name")
    signal: str = Field(min_length=1, description="DBC signal name")
    unit: Unit = Field(description="unit of the signal's physical value")
    convention: HeadingConvention = Field("enu", description="heading only, see McapField")

    @property
    def source(self) -> str:
        """``Message.Signal``, the name the CAN decoder takes."""
        return f"{self.message}.{self.signal}"


class SignalMap(BaseModel):
    """Where one quantity comes from, per source kind."""

    model_config = _FROZEN

    mcap: McapField | None = None
    can: CanSignal | None = None
    required: bool = Field(True, description="a gap in it splits segments; absent is an error")


class TruthMap(BaseModel):
    """The simulator's truth channel (optional in a file)."""

    model_config = _FROZEN

    topic: str = "/truth/state"


class Origin(BaseModel):
    """A geodetic origin of the local ENU frame."""

    model_config = _FROZEN

    latitude: float = Field(ge=-90, le=90, description="[deg]")
    longitude: float = Field(ge=-180, le=180, description="[deg]")
    altitude: float = Field(0.0, ge=-12_000, le=10_000,
                            description="[m] (the deepest trench to above the highest peak)")


MAX_LEVER_ARM = 20.0  # [m] an antenna on a 30-t truck is within a few metres of its axle


class GnssSettings(BaseModel):
    """Antenna lever arm and ENU origin."""

    model_config = _FROZEN

    lever_arm_x: float = Field(0.0, ge=-MAX_LEVER_ARM, le=MAX_LEVER_ARM,
                               description="antenna ahead of the front axle [m]")
    lever_arm_y: float = Field(0.0, ge=-MAX_LEVER_ARM, le=MAX_LEVER_ARM,
                               description="antenna left of the front axle [m]")
    origin: Origin | Literal["recording", "first-fix"] = Field(
        "recording", description="fixed origin, the recording's metadata, or the first fix"
    )
    use_recording_metadata: bool = Field(
        True, description="an MCAP adt.recording record overrides lever arm and origin"
    )


class CleaningSettings(BaseModel):
    """Segmentation and resampling."""

    model_config = _FROZEN

    gap_s: float = Field(0.5, gt=0, le=3600,
                         description="longest tolerated gap in a required signal [s]")
    standstill_speed: float = Field(0.3, ge=0, le=50,
                                    description="below this the truck stands [m/s]")
    standstill_min_s: float = Field(2.0, ge=0, le=86_400,
                                    description="standstill this long splits [s]")
    resample_hz: float = Field(10.0, gt=0, le=1000, description="output grid rate [Hz]")
    min_segment_s: float = Field(5.0, ge=0, le=86_400,
                                 description="shorter segments are dropped [s]")
    settle_s: float = Field(
        1.0, ge=0, le=3600, description="rows this close to a segment's ends are dropped [s]"
    )


class VehicleOverrides(BaseModel):
    """The site's truck where it differs from :class:`~adt.vehicle.params.VehicleParams`."""

    model_config = _FROZEN

    m1: float | None = Field(None, gt=0, description="front unit mass [kg]")
    m2: float | None = Field(None, gt=0, description="rear unit mass with its load [kg]")
    J2: float | None = Field(None, gt=0, description="rear unit yaw inertia [kg m^2]")


class RetrainingPolicy(BaseModel):
    """The ``[retraining]`` table of a site file: when the training service (``adt serve
    --service``) retrains the site by itself, on what, and what it may do with the result.
    Without the table a site is retrained only when asked (``adt jobs submit retrain``)."""

    model_config = _FROZEN

    min_new_minutes: float = Field(
        60.0, gt=0, le=525_600, description="retrain once this much newly accepted driving "
        "(rows of datasets no model of the site was trained or gated on) has come in [min]")
    datasets: Literal["all", "new"] = Field(
        "all", description="all the site's accepted datasets, or only the new ones")
    track: str = Field("haul-road", min_length=1, max_length=200,
                       description="the gate's closed-loop track (a name or a file)")
    laps: float = Field(1.0, ge=0.05, le=100, description="laps of the gate's closed loop")
    margin_pct: float = Field(2.0, ge=0, lt=100,
                              description="improvement the gate requires on both checks [%]")
    promote: bool = Field(True, description="a candidate that passes the gate moves "
                          "site-NAME by itself (production is always an admin's move), or "
                          "with canary_trucks goes to site-NAME-canary first")
    # -- the trucks' telemetry: drift rules (adt.service.fleet) --------------------------
    drift_drives: int = Field(
        0, ge=0, le=1000, description="the telemetry rules look at the site's last N ended "
        "drives on its model (0: no telemetry rules)")
    drift_discrepancy_rad: float | None = Field(
        None, gt=0, le=0.5, description="drift when the median over those drives of the "
        "label-minus-model discrepancy RMS is above this [rad]")
    drift_outside_share: float | None = Field(
        None, gt=0, le=1, description="drift when the median share of driving outside the "
        "model's domain over those drives is above this")
    drift_min_labels: int = Field(
        10, ge=1, le=1_000_000, description="a drive counts for the discrepancy rule with at "
        "least this many labels")
    drift_min_minutes: float = Field(
        5.0, ge=0, le=525_600, description="accepted driving recorded after a drift was "
        "detected that its retrain waits for [min]")
    # -- staged rollout: the canary ------------------------------------------------------
    canary_trucks: tuple[str, ...] = Field(
        (), max_length=100, description="trucks that run a candidate that passed the gate "
        "first (site-NAME-canary); empty: the candidate moves site-NAME at once")
    canary_drives: int = Field(
        10, ge=1, le=100_000, description="ended canary drives before the canary's telemetry "
        "is compared with the incumbent's")
    canary_metric: Literal["discrepancy_rms_rad", "prequential_rms_rad", "lat_err_rms_m",
                           "lat_err_mean_m", "outside_share"] = Field(
        "discrepancy_rms_rad", description="the per-drive figure compared (its median over "
        "the drives; lower is better)")
    canary_margin_pct: float = Field(
        5.0, ge=0, lt=100, description="the canary moves site-NAME when its median is lower "
        "than the incumbent's by this much [%], else it is rolled back")

    @field_validator("canary_trucks")
    @classmethod
    def _truck_ids(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        bad = [t for t in v if not _TRUCK_ID.fullmatch(t)]
        if bad:
            raise ValueError(f"invalid truck id {bad[0]!r}: use 1-64 of A-Z a-z 0-9 - _ .")
        if len(set(v)) != len(v):
            raise ValueError("a truck is named twice")
        return v

    @model_validator(mode="after")
    def _drift_rule(self) -> RetrainingPolicy:
        if self.drift_drives and self.drift_discrepancy_rad is None \
                and self.drift_outside_share is None:
            raise ValueError("drift_drives needs drift_discrepancy_rad or drift_outside_share")
        return self


class SiteConfig(BaseModel):
    """One site: the signal map, truth channel, GNSS, cleaning and EKF settings, and for
    simulation its ground and the truck's load."""

    model_config = _FROZEN

    name: str = "default"
    description: str = ""
    extends: str | None = Field(None, description="site whose settings this one starts from")
    dbc: str | None = Field(None, description="DBC file for CAN logs (default: the shipped one)")
    can_topics: tuple[str, ...] = Field(
        (), max_length=64,
        description="MCAP topics of CAN frames (id, data[, dlc, is_extended]) besides the "
        "can_msgs/msg/Frame channels, which are found by their schema")
    signals: dict[str, SignalMap] = Field(description="quantity -> where it comes from")
    truth: TruthMap | None = TruthMap()
    gnss: GnssSettings = GnssSettings()
    cleaning: CleaningSettings = CleaningSettings()
    ekf: EkfSettings = EkfSettings()
    ground: GroundParams = Field(default_factory=GroundParams, description="simulated road")
    vehicle: VehicleOverrides = Field(default_factory=VehicleOverrides)
    retraining: RetrainingPolicy | None = Field(
        None, description="the training service's policy (not part of a dataset's id)")

    def vehicle_params(self) -> VehicleParams:
        """The dynamic truck on this site's ground with this site's load."""
        over = {k: v for k, v in self.vehicle.model_dump().items() if v is not None}
        return VehicleParams(ground=self.ground, **over)

    @model_validator(mode="after")
    def _vehicle_in_range(self) -> SiteConfig:
        """The overrides within :class:`VehicleParams`' ranges (one home for them)."""
        try:
            self.vehicle_params()
        except ValidationError as exc:
            err = exc.errors()[0]
            where = ".".join(str(p) for p in err["loc"])
            raise ValueError(f"vehicle.{where} = {err.get('input')!r}: {err['msg']}") from None
        return self

    @model_validator(mode="after")
    def _all_quantities(self) -> SiteConfig:
        missing = [q for q in QUANTITIES if q not in self.signals]
        extra = [q for q in self.signals if q not in QUANTITIES]
        if extra:
            raise ValueError(f"unknown quantities: {', '.join(extra)} "
                             f"(known: {', '.join(QUANTITIES)})")
        if missing:
            raise ValueError(f"signals missing for: {', '.join(missing)}")
        return self


def _merge(base: dict[str, object], over: dict[str, object]) -> dict[str, object]:
    out = dict(base)
    for k, v in over.items():
        b = out.get(k)
        out[k] = _merge(b, v) if isinstance(b, dict) and isinstance(v, dict) else v
    return out


MAX_NESTING = 16
"""Deepest nesting of tables and arrays a site file may use (the models need 4)."""


def _raw(text: str, origin: str) -> dict[str, object]:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{origin}: not valid TOML: {exc}") from exc
    except RecursionError as exc:  # tomllib recurses on nested inline arrays and tables
        raise ConfigError(f"{origin}: not valid TOML: nested deeper than Python can "
                          "parse") from exc
    _check_depth(raw, origin)
    return raw


def _check_depth(raw: dict[str, object], origin: str) -> None:
    """Refuse nesting deeper than :data:`MAX_NESTING` (walked without recursion), so that
    merging and validation never recurse without bound."""
    todo: list[tuple[object, int, str]] = [(raw, 0, "")]
    while todo:
        value, depth, where = todo.pop()
        if depth > MAX_NESTING:
            raise ConfigError(f"{origin}: {where.lstrip('.')}: nested deeper than "
                              f"{MAX_NESTING} levels")
        if isinstance(value, dict):
            todo.extend((v, depth + 1, f"{where}.{k}") for k, v in value.items())
        elif isinstance(value, list):
            todo.extend((v, depth + 1, f"{where}[{i}]") for i, v in enumerate(value))


def parse_site(
    text: str, origin: str = "<site>", sites_dir: Path | None = None
) -> SiteConfig:
    """Parse a site file's TOML text; ``origin`` names it in errors. ``extends = "name"``
    starts from another site (looked up in ``sites_dir``, then the built-in ones)."""
    raw = _raw(text, origin)
    seen = {str(raw.get("name", origin))}
    while isinstance(raw.get("extends"), str):
        base_name = str(raw["extends"])
        if base_name in seen:
            raise ConfigError(f"{origin}: 'extends' loops back to site '{base_name}'")
        seen.add(base_name)
        base_text, base_origin = _site_text(base_name, sites_dir)
        base = _raw(base_text, base_origin)
        base.pop("name", None)
        base.pop("description", None)
        merged = _merge(base, {k: v for k, v in raw.items() if k != "extends"})
        if "extends" in base:
            merged["extends"] = base["extends"]
        else:
            merged.pop("extends", None)
        raw = merged
    try:
        return SiteConfig.model_validate(raw)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        msg = str(first["msg"]).removeprefix("Value error, ")
        raise ConfigError(f"{origin}: {where}: {msg}" if where else f"{origin}: {msg}") from exc


def load_site_file(path: str | Path, sites_dir: Path | None = None) -> SiteConfig:
    """Read a site TOML file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot read site file: {exc}") from exc
    return parse_site(text, str(p), sites_dir or p.parent)


def builtin_sites() -> list[str]:
    """Names of the sites shipped in ``adt/data/sites``."""
    root = resources.files("adt").joinpath("data", "sites")
    return sorted(f.name[:-5] for f in root.iterdir() if f.name.endswith(".toml"))


def known_sites(sites_dir: Path | None = None) -> list[str]:
    """Sites in ``sites_dir`` (a workspace's ``sites/`` folder) and the built-in ones."""
    local = sorted(p.stem for p in sites_dir.glob("*.toml")) if sites_dir else []
    return sorted(set(local) | set(builtin_sites()))


def _site_text(name: str, sites_dir: Path | None) -> tuple[str, str]:
    if sites_dir is not None and (sites_dir / f"{name}.toml").is_file():
        path = sites_dir / f"{name}.toml"
        try:
            return path.read_text(encoding="utf-8"), str(path)
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{path}: cannot read site file: {exc}") from exc
    if name not in builtin_sites():
        raise ConfigError(f"unknown site '{name}' (known: {', '.join(known_sites(sites_dir))})")
    res = resources.files("adt").joinpath("data", "sites", f"{name}.toml")
    return res.read_text(encoding="utf-8"), f"site '{name}'"


def load_site(name: str = "default", sites_dir: Path | None = None) -> SiteConfig:
    """A site by name: ``<sites_dir>/<name>.toml`` if there, else a built-in one."""
    text, origin = _site_text(name, sites_dir)
    return parse_site(text, origin, sites_dir)
