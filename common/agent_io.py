"""The seam between the companion's pure agent and its world (the in-process simulator or the live service).

``Agent.step(now, observations, inbox) -> (commands, outbox)``:

- ``observations``: an :class:`Observations` — the vehicle's own state as its autopilot reports it and
  what its sensors saw this cycle (key targets and obstacles within ``R^p``);
- ``inbox``: mesh messages (``common.messages``) received since the last step;
- ``commands``: a list of :data:`Command` values for the autopilot adapter (in simulation applied to
  the vehicle model directly; live, turned into MAVLink: a mission upload + set-current for
  :class:`FollowPath`, OFFBOARD position setpoints for :class:`Setpoint`, RTL for :class:`ReturnHome`);
- ``outbox``: mesh messages to publish (the bus decides who hears them).

All values are frozen, pure data in SI units, local ENU frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Union

from common.lines import Line
from common.types import Vec3


@dataclass(frozen=True)
class OwnState:
    """The vehicle's own state, as its autopilot reports it."""

    t_s: float
    position_m: Vec3
    heading_rad: float
    pitch_rad: float
    speed_m_s: float
    battery_frac: float = 1.0
    airborne: bool = True
    mode: str | None = None  # the autopilot's flight mode (None: not known, e.g. in the simulator)
    armed: bool | None = None


@dataclass(frozen=True)
class SeenKeyTarget:
    """A key target inside the sensing range this cycle."""

    id: str
    position_m: Vec3
    sensors: frozenset[str]
    survey_radius_m: float
    survey_time_s: float


@dataclass(frozen=True)
class SeenObstacle:
    """An obstacle inside the sensing range this cycle (sphere, or cylinder 0..height_m)."""

    id: str
    center_m: Vec3
    radius_m: float
    height_m: float | None = None


@dataclass(frozen=True)
class Observations:
    own: OwnState
    key_targets: tuple[SeenKeyTarget, ...] = ()
    obstacles: tuple[SeenObstacle, ...] = ()


@dataclass(frozen=True)
class FollowPath:
    """Fly these lines in order from the first (replaces whatever was being flown).

    ``revision`` increases with every new path, so an adapter can skip re-sending an unchanged one.
    Live, this is a mission upload followed by set-current, without stopping the vehicle.
    """

    lines: tuple[Line, ...]
    revision: int


@dataclass(frozen=True)
class Setpoint:
    """Fly towards this position now (OFFBOARD); used by the trajectory correction."""

    position_m: Vec3
    heading_rad: float | None = None


@dataclass(frozen=True)
class ReturnHome:
    """Return to launch (mission over, or a failsafe)."""

    reason: str = "mission complete"


@dataclass(frozen=True)
class Land(ReturnHome):
    """Land where the vehicle is (the operator's ``comap-gcs fleet land``): a :class:`ReturnHome` that
    ends on the spot. An autopilot link sends its land mode; the in-process simulator, which lands
    vehicles only at home, flies it as a return."""

    reason: str = "ground station land"


@dataclass(frozen=True)
class Hold:
    """Hold position (loiter) and report: e.g. obstacles leave no gap."""

    reason: str = ""


@dataclass(frozen=True)
class Event:
    """Something the run report's ``events`` list records (found_key_target, won, lost, ...)."""

    t_s: float
    vehicle: str
    kind: str
    id: str
    data: dict[str, object] = field(default_factory=dict)


Command = Union[FollowPath, Setpoint, ReturnHome, Hold]  # noqa: UP007
