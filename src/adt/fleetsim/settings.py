"""What a simulated fleet is: trucks, sites, days, the ground changes, and how long each
drive and recording is (a frozen pydantic model, checked at the edge)."""

from __future__ import annotations

import re

from pydantic import BaseModel, ConfigDict, Field, model_validator

from adt.errors import ConfigError

#: A simulated site's name: what ``site-NAME`` (an alias, lower case) allows.
SITE_NAME = re.compile(r"[a-z][a-z0-9\-]{0,40}")
_CHANGE = re.compile(r"(?P<site>[^:@]+):(?P<ground>[^:@]+)@(?P<day>[0-9]{1,3})")


class GroundChange(BaseModel):
    """From day ``day`` on, site ``site`` drives on ``ground``'s ground and load (a site
    file's name: ``soft-ground``, or one of the workspace)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    site: str
    ground: str = Field(min_length=1, max_length=64)
    day: int = Field(ge=1, le=365)


def parse_change(text: str) -> GroundChange:
    """``SITE:GROUND@DAY`` (``A:soft-ground@2``; the site's name in lower case)."""
    m = _CHANGE.fullmatch(text.strip())
    if m is None:
        raise ConfigError(f"--change {text!r}: use SITE:GROUND@DAY (A:soft-ground@2)")
    return GroundChange(site=m["site"].lower(), ground=m["ground"], day=int(m["day"]))


def site_names(text: str) -> list[str]:
    """``A,B`` -> ``["a", "b"]`` (alias names are lower case), each checked."""
    names = [s.strip().lower() for s in text.split(",") if s.strip()]
    if not names:
        raise ConfigError("--sites: give at least one site (A,B)")
    bad = [n for n in names if not SITE_NAME.fullmatch(n)]
    if bad:
        raise ConfigError(f"--sites: invalid site name {bad[0]!r}: a letter, then letters, "
                          "digits or '-' (at most 41)")
    if len(set(names)) != len(names):
        raise ConfigError("--sites: a site is named twice")
    return names


class FleetSettings(BaseModel):
    """One simulated fleet.

    Trucks ``T01``, ``T02``, ... are spread over ``sites`` in turn. Each day every truck
    drives ``drives_per_day`` drives of ``drive_s`` [s] (the gray-box MPC with EKF
    feedback on the dynamic truck, on a stretch of ``track`` that moves along it drive by
    drive, every truck of a site on the same stretch), then uploads one recording of
    ``record_s`` [s]. Day 0 makes each site's first model from one recording of
    ``bootstrap_s`` [s]. The service's policy for each site is written from the drift and
    canary fields below; ``canary_share`` of a site's trucks (at least one) are its canary.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    trucks: int = Field(ge=1, le=100)
    sites: list[str] = Field(min_length=1, max_length=10)
    days: int = Field(ge=1, le=60)
    changes: list[GroundChange] = Field(default_factory=list)
    seed: int = Field(0, ge=0, le=2**31 - 1)
    worse_candidate: bool = False
    """the drifting site's retrained candidate is not promoted by the service; an admin's
    act puts that candidate with its alpha tripled on the canary instead"""
    ground: str = Field("default", description="every site's ground before a change")
    track: str = "haul-road"
    drives_per_day: int = Field(6, ge=1, le=100)
    drive_s: float = Field(30.0, ge=10.0, le=3600.0)
    record_s: float = Field(150.0, ge=30.0, le=3600.0)
    bootstrap_s: float = Field(240.0, ge=30.0, le=7200.0)
    drift_drives: int = Field(3, ge=1, le=100)
    drift_discrepancy_rad: float = Field(0.010, gt=0, le=0.5)
    drift_min_minutes: float | None = Field(
        None, ge=0, le=600, description="default: 80 % of a day's recordings of the site's "
        "trucks, so that a drift's retrain waits for all of them")
    canary_share: float = Field(2.0 / 3.0, gt=0, le=1)
    canary_drives: int | None = Field(None, ge=1, le=1000,
                                      description="default: two per canary truck")
    canary_metric: str = "discrepancy_rms_rad"
    canary_margin_pct: float = Field(10.0, ge=0, lt=100)
    gate_laps: float = Field(1.0, ge=0.05, le=10)
    gate_margin_pct: float = Field(2.0, ge=0, lt=100)
    worse_factor: float = Field(3.0, gt=1.0, le=100.0)

    @model_validator(mode="after")
    def _consistent(self) -> FleetSettings:
        for s in self.sites:
            if not SITE_NAME.fullmatch(s):
                raise ValueError(f"invalid site name {s!r}")
        if len(set(self.sites)) != len(self.sites):
            raise ValueError("a site is named twice")
        if self.trucks < len(self.sites):
            raise ValueError(f"{self.trucks} truck(s) for {len(self.sites)} sites: every "
                             "site needs one")
        for c in self.changes:
            if c.site not in self.sites:
                raise ValueError(f"--change names site {c.site!r}, which is none of "
                                 f"{', '.join(self.sites)}")
            if c.day > self.days:
                raise ValueError(f"--change on day {c.day} of a {self.days}-day run")
        if self.worse_candidate and not self.changes:
            raise ValueError("--worse-candidate needs a --change (a site that drifts)")
        return self

    def truck_ids(self) -> list[str]:
        """``T01``, ``T02``, ..."""
        return [f"T{i + 1:02d}" for i in range(self.trucks)]

    def site_of(self) -> dict[str, str]:
        """Each truck's site (in turn)."""
        return {t: self.sites[i % len(self.sites)] for i, t in enumerate(self.truck_ids())}

    def canary_trucks(self, site: str) -> list[str]:
        """The site's canary trucks: its first ``canary_share`` (at least one)."""
        at = [t for t, s in self.site_of().items() if s == site]
        n = max(1, int(len(at) * self.canary_share + 1e-9))
        return at[:n]

    def ground_on(self, site: str, day: int) -> str:
        """The ground ``site`` drives on during ``day`` (0: the bootstrap)."""
        ground = self.ground
        for c in sorted(self.changes, key=lambda c: c.day):
            if c.site == site and c.day <= day:
                ground = c.ground
        return ground

    def drift_min_minutes_of(self, site: str) -> float:
        """Driving [min] a drift's retrain waits for."""
        if self.drift_min_minutes is not None:
            return self.drift_min_minutes
        trucks = sum(1 for s in self.site_of().values() if s == site)
        return round(0.8 * trucks * self.record_s / 60.0, 3)

    def canary_drives_of(self, site: str) -> int:
        """Ended canary drives before the comparison."""
        return self.canary_drives or 2 * len(self.canary_trucks(site))
