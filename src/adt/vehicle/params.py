"""Vehicle parameters: the paper's Table I plus the dynamic truck's physical values.

All values are SI. Physical values carry their source in the field description. Every value
has a range that keeps the physics defined and the simulation's work bounded (masses of a
1-t to a 400-t unit, friction 0.05-1.5, cornering stiffness 0.1-100 per rad, lags 0.01-60 s):
a site file beyond it is refused when it is read.
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field

GRAVITY = 9.81  # m/s^2


class KinematicParams(BaseModel):
    """Geometry and actuator model shared by the kinematic, kinematic-slip and gray-box models.

    Defaults are Table I of Shahirpour et al., "Gray-Box MPC for ADTs via GP learning of
    sideslip".
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    l1: float = Field(1.36, gt=0, le=20, description="front axle ahead of the joint [m] (Table I)")
    l2: float = Field(3.65, gt=0, le=20, description="rear axle behind the joint [m] (Table I)")
    T_v: float = Field(1.25, ge=0.01, le=60, description="speed lag time constant [s] (Table I)")
    k_v: float = Field(1.0, gt=0, le=10, description="speed gain [-] (Table I)")
    T_omega: float = Field(0.5, ge=0.01, le=60, description="articulation-rate lag [s] (Table I)")
    k_omega: float = Field(1.0, gt=0, le=10, description="articulation-rate gain [-] (Table I)")
    T_d: float = Field(0.5, ge=0, le=5,
        description="actuator dead time before both lags [s] (Table I)")


class GroundParams(BaseModel):
    """The road: friction and tyre stiffness, the part that differs between sites.

    Cornering stiffness is given per unit vertical load [1/rad]. Front: 2.5 per rad, large
    earthmover tyres on gravel, the value that reproduces the 5-10 deg front sideslip the
    paper's training data shows on 9-40 m curves at 4-5 m/s. Rear: 10 per rad for the
    tandem lumped into one equivalent axle: its two axles and the bogie's scrub moment make
    it laterally much stiffer than one axle, and with it the rear slip stays small, as in the
    paper's validated model where the front-axle sideslip is what the kinematic model misses
    (with 4 per rad the rear slip alone puts 0.02 rad/s of yaw-rate error into eq. 2).
    Haul-road friction 0.55 (dry compacted gravel, 0.5-0.65 in Wong, "Theory of Ground
    Vehicles", table 1.4 for gravel / dry earth).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    mu: float = Field(0.55, ge=0.05, le=1.5, description="tyre-road friction coefficient [-]")
    c_front: float = Field(2.5, ge=0.1, le=100,
        description="front cornering stiffness / Fz [1/rad]")
    c_rear: float = Field(10.0, ge=0.1, le=100, description="rear cornering stiffness / Fz [1/rad]")
    rolling_resistance: float = Field(
        0.03, ge=0, lt=0.5,
        description="rolling resistance coefficient [-] (2-4 % on maintained haul roads, "
        "Caterpillar Performance Handbook)",
    )

    @classmethod
    def soft(cls) -> GroundParams:
        """A wetter, softer site: lower friction and tyre stiffness."""
        return cls(mu=0.5, c_front=1.9, c_rear=8.0, rolling_resistance=0.06)


class VehicleParams(KinematicParams):
    """A loaded 30-t-class ADT (Volvo A30G / Bell B30E class) on a mine haul road.

    Masses: a loaded 30-t ADT weighs about 50 t, of which ~15 t rest on the front axle and
    ~35 t on the rear tandem (Volvo A30G spec sheet: 15.8 t / 35.9 t loaded axle loads).
    Yaw inertias from radii of gyration of about 1.5 m (front unit: cab, engine) and 2.2 m
    (rear unit: body and payload). Each unit's weight rests on its own axle (the joint carries
    no vertical load), so the tyre loads are fixed.
    """

    m1: float = Field(15000.0, ge=1000, le=200000,
        description="front unit mass [kg] (A30G loaded front axle)")
    m2: float = Field(35000.0, ge=1000, le=400000,
        description="rear unit mass [kg] (A30G loaded tandem)")
    J1: float = Field(34000.0, ge=100, le=1e8,
        description="front unit yaw inertia [kg m^2] (k = 1.5 m)")
    J2: float = Field(170000.0, ge=100, le=1e8,
        description="rear unit yaw inertia [kg m^2] (k = 2.2 m)")
    a1: float = Field(1.2, ge=0, le=20, description="front unit CoM ahead of the joint [m]")
    a2: float = Field(3.3, ge=0, le=20, description="rear unit CoM behind the joint [m]")
    phi_max: float = Field(
        math.radians(45.0), gt=0, lt=math.pi / 2,
        description="mechanical articulation stop [rad] (+-45 deg, typical for ADTs)",
    )
    drive_force_max: float = Field(
        0.6 * 50000.0 * GRAVITY, gt=0, le=1e7, description="traction limit of the driveline [N]"
    )
    brake_force_max: float = Field(
        0.5 * 50000.0 * GRAVITY, gt=0, le=1e7, description="service brake limit [N]"
    )
    ground: GroundParams = Field(default_factory=GroundParams)

    @property
    def mass(self) -> float:
        """Total mass [kg]."""
        return self.m1 + self.m2

    def kinematic(self) -> KinematicParams:
        """The subset the kinematic models use."""
        return KinematicParams(**{k: getattr(self, k) for k in KinematicParams.model_fields})
