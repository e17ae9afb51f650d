"""The scenario's value objects: frozen, typed, SI units with the unit in the name, radians inside.

These are the contract every end reads (``SCENARIO.md``). They are built and validated by
:mod:`common.scenario`; constructing one directly skips validation, so only tests and generators do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from common.camera import Camera

Vec3 = tuple[float, float, float]
Vec2 = tuple[float, float]


@dataclass(frozen=True)
class Origin:
    """WGS84 position of the local ENU frame's (0, 0, 0)."""

    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0


@dataclass(frozen=True)
class Region:
    """The mission region: x in [0, width_m], y in [0, height_m]."""

    width_m: float
    height_m: float


@dataclass(frozen=True)
class Vehicle:
    """One UAV: its start pose (mission start and end; home is its ground projection) and capabilities."""

    id: str
    start_m: Vec3
    start_heading_rad: float
    speed_m_s: float
    max_turn_rate_rad_s: float
    max_pitch_rate_rad_s: float
    pitch_min_rad: float
    pitch_max_rad: float
    sensing_range_m: float
    comm_range_m: float
    safety_radius_m: float
    swath_width_m: float
    sensors: frozenset[str]
    endurance_s: float
    airframe: str | None = None
    kind: str = "fixed_wing"  # "fixed_wing" | "multirotor" (from the airframe profile)
    camera: Camera | None = None  # a survey camera: swath_width_m is then its footprint (common.scenario)
    front_overlap: float = 0.6  # of consecutive photos along a line (a camera's trigger distance)

    def trigger_distance_m(self, altitude_m: float) -> float | None:
        """Distance between photos on a mapping line flown at ``altitude_m`` above the ground (None
        without a camera)."""
        return None if self.camera is None else self.camera.trigger_distance_m(altitude_m, self.front_overlap)

    @property
    def turn_radius_m(self) -> float:
        """Minimum horizontal turn radius rho = V / phi'_max."""
        return self.speed_m_s / self.max_turn_rate_rad_s

    @property
    def home_m(self) -> Vec3:
        """Home on the ground below the start pose."""
        return (self.start_m[0], self.start_m[1], 0.0)


@dataclass(frozen=True)
class Area:
    """An area target: a simple polygon (convex or not, with optional holes: ground not to be mapped)
    to cover with mapping lines at ``altitude_m``."""

    id: str
    polygon_m: tuple[Vec2, ...]  # counter-clockwise after validation
    altitude_m: float
    sensors: frozenset[str]
    overlap: float = 0.2
    holes_m: tuple[tuple[Vec2, ...], ...] = ()  # each clockwise after validation, inside the polygon
    gsd_cm_px: float | None = None  # the target GSD the altitude was derived from (a camera's), if given
    ring_m: tuple[float, float, float] | None = None
    """``(cx, cy, keep_clear)``: the area is flown as one orbit round ``(cx, cy)`` (an obstacle's axis
    whose radius is ``keep_clear``) rather than in lines, each vehicle at its own radius
    (``common.coverage.ring_radius_m``): a follow-up maps the ground beside an obstacle this way."""
    ring_solid: Obstacle | None = None
    """The solid a ring keeps clear of, when it is not a vertical cylinder of radius ``keep_clear`` at
    every altitude: a sphere, or a cylinder from the ground to ``height_m`` (its radius ``keep_clear``,
    round ``(cx, cy)``). Its keep-out at the area's altitude is then narrower (``common.coverage.
    keep_out_radius_m``), and so is each vehicle's orbit."""

    def mappable_by(self, vehicle: Vehicle) -> bool:
        return bool(self.sensors & vehicle.sensors)


@dataclass(frozen=True)
class NoFlyZone:
    """A known no-fly zone: a simple polygon (optional holes) no vehicle may enter, at any altitude.
    The pre-plan keeps every path ``R^s`` (plus a margin) out of it (``common.keepout``)."""

    id: str
    polygon_m: tuple[Vec2, ...]  # counter-clockwise after validation
    holes_m: tuple[tuple[Vec2, ...], ...] = ()


@dataclass(frozen=True)
class KeyTarget:
    """Hidden truth: a point that needs a close-in measurement (an orbit) by one vehicle."""

    id: str
    position_m: Vec3
    sensors: frozenset[str]
    survey_radius_m: float = 80.0
    survey_time_s: float = 60.0


@dataclass(frozen=True)
class Obstacle:
    """Hidden truth: a sphere, or a vertical cylinder from the ground to ``height_m``."""

    id: str
    center_m: Vec3
    radius_m: float
    height_m: float | None = None

    @property
    def is_cylinder(self) -> bool:
        return self.height_m is not None


@dataclass(frozen=True)
class LaunchParams:
    """How vehicles that share a launch site take off (the scenario's optional ``launch`` section;
    ``common.launch`` computes the schedule)."""

    margin_m: float = 20.0  # starts closer than max(R^s_i, R^s_j) + margin share a site
    spacing_s: float = 10.0  # least time between two departures from one site
    climb_rate_m_s: float = 1.5  # a multirotor's take-off climb rate (PX4's MPC_TKO_SPEED default)


@dataclass(frozen=True)
class Scenario:
    """A whole scenario file, validated."""

    name: str
    region: Region
    vehicles: tuple[Vehicle, ...]
    areas: tuple[Area, ...]
    key_targets: tuple[KeyTarget, ...] = ()
    obstacles: tuple[Obstacle, ...] = ()
    seed: int = 0
    origin: Origin = field(default_factory=Origin)
    version: int = 1
    launch: LaunchParams = field(default_factory=LaunchParams)
    no_fly: tuple[NoFlyZone, ...] = ()
    """Known no-fly zones (the file's ``no_fly``): the pre-plan keeps out of them."""
    known_obstacles: tuple[Obstacle, ...] = ()
    """Obstacles known before take-off (the file's ``known_obstacles``): the pre-plan keeps ``R^s``
    from them. They are real, so a parsed scenario's ``obstacles`` (the world) holds them too, last."""

    def vehicle(self, vehicle_id: str) -> Vehicle:
        for v in self.vehicles:
            if v.id == vehicle_id:
                return v
        raise KeyError(vehicle_id)

    def area(self, area_id: str) -> Area:
        for a in self.areas:
            if a.id == area_id:
                return a
        raise KeyError(area_id)


def wrap_angle_rad(a: float) -> float:
    """Wrap to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
