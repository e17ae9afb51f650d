"""One simulated vehicle: model (1) flown by ``common.guidance`` under PX4-like modes. Pure, no I/O.

A :class:`VehicleSim` is stepped on simulated time (``step(dt_s, link_t_s)``; or several at once
with :func:`step_fleet`, which makes one vectorised guidance and kinematics call for the whole
fleet). Commands are plain methods that return a :class:`Result` (the MAVLink layer turns it into
a COMMAND_ACK). What happened is appended to :attr:`VehicleSim.events` for the caller to drain.

Positions are local ENU metres (origin of the scenario); home is the vehicle's start projected to
the ground. ``link_t_s`` is the clock on which external inputs (GCS and companion heartbeats,
offboard setpoints) are judged fresh; in a pure simulation it is the simulated time.

Behaviour (see ``docs/sitl.md``):

- spawns landed and disarmed at home, heading the scenario's start heading;
- take-off: a multirotor climbs vertically at ``MPC_TKO_SPEED``; a fixed-wing is launched at
  cruise speed and climbs straight ahead, pitch-limited; then Hold;
- Hold: a multirotor decelerates and hovers (speed 0); a fixed-wing loiters on a circle of
  ``NAV_LOITER_RAD`` (at least 1.1 turn radii);
- Mission: waypoints followed with L1 guidance along the segment from the previous waypoint,
  reached within the acceptance radius (item param2, else ``NAV_ACC_RAD``) and the altitude
  acceptance; loiter items orbit; DO items are stepped over (speed changes and camera trigger
  distance take effect); a mission that starts on the ground takes off first;
- RTL: climb to ``RTL_RETURN_ALT``, fly home, descend to ``RTL_DESCEND_ALT``, wait
  ``RTL_LAND_DELAY``, land; Land: a multirotor descends vertically, a fixed-wing spirals down;
- Offboard: position setpoints (hover or orbit there), velocity setpoints; refused without a
  fresh setpoint; Hold when setpoints stop for ``COM_OF_LOSS_T``;
- battery drains linearly over the airframe's endurance while flying; failsafes for GCS link
  loss, companion link loss and low battery.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common import guidance
from common.kinematics import OMEGA, PHI, Limits
from common.kinematics import step as kin_step
from common.types import Vec3, Vehicle
from sitl_mock.params import ParamTable

# MAV_CMD numbers of mission items this vehicle executes
NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TURNS = 18
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_LOITER_TO_ALT = 31
NAV_DELAY = 93
DO_JUMP = 177
DO_CHANGE_SPEED = 178
DO_SET_CAM_TRIGG_DIST = 206
MIN_CAMERA_TRIGGER_DISTANCE_M = 0.5  # a shorter (denormal, 1e-40) distance is refused, not looped on
MAX_CAMERA_TRIGGERS_PER_STEP = 50  # triggers emitted in one step at most, whatever the distance

NAV_COMMANDS = frozenset(
    {
        NAV_WAYPOINT,
        NAV_LOITER_UNLIM,
        NAV_LOITER_TURNS,
        NAV_LOITER_TIME,
        NAV_RETURN_TO_LAUNCH,
        NAV_LAND,
        NAV_TAKEOFF,
        NAV_LOITER_TO_ALT,
        NAV_DELAY,
    }
)
DO_COMMANDS = frozenset({DO_JUMP, DO_CHANGE_SPEED, DO_SET_CAM_TRIGG_DIST})
# DO / camera / gimbal items accepted in a mission and stepped over without effect
IGNORED_COMMANDS = frozenset(
    {179, 183, 189, 195, 197, 201, 203, 205, 214, 530, 531, 532, 1000, 2000, 2001, 2003, 2004, 2500, 2501}
)
MISSION_COMMANDS = NAV_COMMANDS | DO_COMMANDS | IGNORED_COMMANDS

GRAVITY_M_S2 = 9.80665


class Mode(enum.Enum):
    HOLD = "hold"
    MISSION = "mission"
    RTL = "rtl"
    LAND = "land"
    TAKEOFF = "takeoff"
    OFFBOARD = "offboard"


class Landed(enum.IntEnum):
    """MAV_LANDED_STATE."""

    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class MissionState(enum.IntEnum):
    """MISSION_STATE of MISSION_CURRENT."""

    NO_MISSION = 1
    NOT_STARTED = 2
    ACTIVE = 3
    PAUSED = 4
    COMPLETE = 5


class Result(enum.IntEnum):
    """MAV_RESULT."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


@dataclass(frozen=True)
class NavItem:
    """A mission item in the local frame. ``position_m`` None: where the vehicle is when it gets there."""

    command: int
    position_m: Vec3 | None = None
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    autocontinue: bool = True


@dataclass(frozen=True)
class Setpoint:
    """An offboard setpoint in the local ENU frame; None where the sender masks a field out."""

    position_m: Vec3 | None = None
    velocity_m_s: Vec3 | None = None
    yaw_rad: float | None = None  # ENU heading


@dataclass(frozen=True)
class Event:
    t_s: float
    kind: str
    data: dict[str, Any] = field(default_factory=dict)


@dataclass
class _Act:
    """The current primitive behaviour."""

    kind: str  # ground | climb | goto | hold | orbit | land | velocity | descend
    a: Vec3 = (0.0, 0.0, 0.0)
    b: Vec3 = (0.0, 0.0, 0.0)
    radius_m: float = 0.0
    direction: float = -1.0
    acc_m: float = 0.0
    alt_acc_m: float = 0.0
    duration_s: float = math.inf  # hold / orbit time once on station
    hold_s: float = 0.0  # goto: hold this long at the waypoint
    ahead: tuple[Vec3, ...] = ()  # goto: the next waypoints (turn anticipation along the path)
    turns: float = math.inf
    on_station_s: float | None = None
    swept_rad: float = 0.0
    last_bearing: float | None = None
    vertical: bool = False
    velocity: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float | None = None
    done: bool = False


_FS_ACTIONS = {1: Mode.HOLD, 2: Mode.RTL, 3: Mode.LAND}

LOOKAHEAD_WAYPOINTS = 3
"""Waypoints beyond the current one a vehicle steers along (turn anticipation)."""
LOOKAHEAD_TURN_RADII = 0.6
"""Look-ahead along the waypoints' path: ``max(0.6 turn radii, 2 s of flight, 5 m)``; on a turn at
the minimum radius the aim point then asks for exactly the maximum turn rate."""


def _point_along(pts: Sequence[Vec3], s_m: float) -> tuple[Vec3, bool]:
    """The point ``s_m`` (horizontal distance) along the polyline ``pts`` from its first vertex, and
    whether that is past its end (then the last vertex)."""
    for p, q in zip(pts[:-1], pts[1:], strict=True):
        d = math.hypot(q[0] - p[0], q[1] - p[1])
        if s_m < d:
            f = max(s_m, 0.0) / d
            return (p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1]), p[2] + f * (q[2] - p[2])), False
        s_m -= d
    return pts[-1], True


class VehicleSim:
    """A simulated PX4-like vehicle flying model (1). See the module docstring for its behaviour."""

    def __init__(
        self, vehicle: Vehicle, params: ParamTable | None = None, record_track: bool = False
    ) -> None:
        self.vehicle = vehicle
        self.params = params if params is not None else ParamTable()
        self.multirotor = vehicle.kind == "multirotor"
        self.limits = Limits.of(vehicle)
        self.home_m: Vec3 = vehicle.home_m
        self.state = np.array([self.home_m[0], self.home_m[1], 0.0, vehicle.start_heading_rad, 0.0])
        self.speed_m_s = 0.0
        self.cruise_m_s = vehicle.speed_m_s
        self.turn_rate_rad_s = 0.0
        self.pitch_rate_rad_s = 0.0
        self.climb_rate_m_s = 0.0
        self.time_s = 0.0
        self.armed = False
        self.mode = Mode.HOLD
        self.landed = Landed.ON_GROUND
        self.battery = 1.0
        self.energy_used_s = 0.0
        self.mission: list[NavItem] = []
        self.current_seq = 0
        self.mission_started = False
        self.mission_complete = False
        self.events: list[Event] = []
        self.track: list[tuple[float, ...]] | None = [] if record_track else None
        self.camera_trigger_dist_m = 0.0
        self.camera_dist_acc_m = 0.0
        self.camera_triggers: list[tuple[float, Vec3]] = []
        self.distance_m = 0.0
        self._act = _Act("ground")
        self._phase = ""  # sub-phase of multi-step modes (mission takeoff, RTL)
        self._jump_left: dict[int, int] = {}
        self._setpoint: Setpoint | None = None
        self._setpoint_link_t: float = -math.inf
        self._gcs_link_t: float | None = None
        self._obc_link_t: float | None = None
        self._fs_gcs = False
        self._fs_obc = False
        self._fs_battery = 0
        self._landed_at_s: float | None = None
        self._leg_from: Vec3 | None = None
        self._last_link_t = 0.0

    # ------------------------------------------------------------------ read-outs
    @property
    def position_m(self) -> Vec3:
        return (float(self.state[0]), float(self.state[1]), float(self.state[2]))

    @property
    def heading_rad(self) -> float:
        return float(self.state[PHI])

    @property
    def pitch_rad(self) -> float:
        return float(self.state[OMEGA])

    @property
    def airborne(self) -> bool:
        return self.landed != Landed.ON_GROUND

    @property
    def turn_radius_m(self) -> float:
        return self.vehicle.turn_radius_m

    def velocity_enu_m_s(self) -> Vec3:
        """Ground velocity (east, north, up)."""
        phi, w = float(self.state[PHI]), float(self.state[OMEGA])
        v = self.speed_m_s
        return (
            v * math.cos(w) * math.cos(phi),
            v * math.cos(w) * math.sin(phi),
            v * math.sin(w) + self.climb_rate_m_s,
        )

    def roll_rad(self) -> float:
        """Bank angle of a coordinated turn at the current turn rate."""
        return math.atan2(self.speed_m_s * self.turn_rate_rad_s, GRAVITY_M_S2)

    def mission_state(self) -> MissionState:
        if not self.mission:
            return MissionState.NO_MISSION
        if self.mission_complete:
            return MissionState.COMPLETE
        if not self.mission_started:
            return MissionState.NOT_STARTED
        return MissionState.ACTIVE if self.mode == Mode.MISSION else MissionState.PAUSED

    # ------------------------------------------------------------------ inputs
    def _emit(self, kind: str, **data: Any) -> None:
        self.events.append(Event(self.time_s, kind, data))

    def drain_events(self) -> list[Event]:
        out, self.events = self.events, []
        return out

    def note_gcs(self, link_t_s: float) -> None:
        """A GCS heartbeat arrived."""
        self._gcs_link_t = link_t_s
        self._fs_gcs = False

    def note_companion(self, link_t_s: float) -> None:
        """A companion (onboard computer) heartbeat arrived."""
        self._obc_link_t = link_t_s
        self._fs_obc = False

    def arm(self, force: bool = False) -> Result:
        if self.armed:
            return Result.ACCEPTED
        if self.airborne and not force:
            return Result.DENIED
        if self.battery <= self.params["BAT_CRIT_THR"] and not force:
            return Result.DENIED
        self.armed = True
        self._landed_at_s = None
        self._emit("armed")
        if self.mode == Mode.MISSION:
            self._start_mission_flight()
        elif self.mode == Mode.TAKEOFF:
            self._begin_takeoff(None)
        return Result.ACCEPTED

    def disarm(self, force: bool = False) -> Result:
        if not self.armed:
            return Result.ACCEPTED
        if self.airborne and not force:
            return Result.DENIED
        self._disarm()
        return Result.ACCEPTED

    def _disarm(self) -> None:
        self.armed = False
        if self.airborne:  # forced in the air: it falls; the mock puts it on the ground below
            self.state[2] = 0.0
            self._touchdown()
        self.speed_m_s = 0.0
        self._emit("disarmed")

    def takeoff(self, altitude_m: float | None = None) -> Result:
        """Take off to ``altitude_m`` above home (default ``MIS_TAKEOFF_ALT``), then Hold."""
        if not self.armed:
            return Result.DENIED
        self._set_mode(Mode.TAKEOFF)
        self._begin_takeoff(altitude_m)
        return Result.ACCEPTED

    def set_mode(self, mode: Mode) -> Result:
        """Switch flight mode (DO_SET_MODE)."""
        if mode == Mode.OFFBOARD:
            if not self._setpoint_fresh(self._last_link_t):
                return Result.DENIED
            if not self.airborne:
                return Result.TEMPORARILY_REJECTED
            self._set_mode(Mode.OFFBOARD)
            self._act = _Act("hold")  # replaced by the setpoint on the next step
            self._apply_setpoint()
            return Result.ACCEPTED
        if mode == Mode.MISSION:
            if not self.mission:
                return Result.DENIED
            self._set_mode(Mode.MISSION)
            if self.armed:
                self._start_mission_flight()
            return Result.ACCEPTED
        if mode == Mode.TAKEOFF:
            if not self.armed:
                self._set_mode(Mode.TAKEOFF)
                return Result.ACCEPTED
            return self.takeoff(None)
        if mode == Mode.HOLD:
            self._set_mode(Mode.HOLD)
            self._hold_here()
            return Result.ACCEPTED
        if mode == Mode.RTL:
            if not self.airborne:
                return Result.DENIED
            self._set_mode(Mode.RTL)
            self._begin_rtl()
            return Result.ACCEPTED
        if mode == Mode.LAND:
            self._set_mode(Mode.LAND)
            if self.airborne:
                self._begin_land(None)
            return Result.ACCEPTED
        return Result.UNSUPPORTED

    def land(self) -> Result:
        return self.set_mode(Mode.LAND)

    def return_to_launch(self) -> Result:
        return self.set_mode(Mode.RTL)

    def hold(self) -> Result:
        return self.set_mode(Mode.HOLD)

    def start_mission(self, first_seq: int | None = None) -> Result:
        if first_seq is not None and not self.set_current(first_seq):
            return Result.DENIED
        return self.set_mode(Mode.MISSION)

    def reposition(
        self, target_m: Vec3, speed_m_s: float | None = None, radius_m: float | None = None
    ) -> Result:
        """Fly to ``target_m`` and hold there (DO_REPOSITION; switches to Hold)."""
        if not self.airborne:
            return Result.DENIED
        if speed_m_s is not None and speed_m_s > 0:
            self.set_speed(speed_m_s)
        self._set_mode(Mode.HOLD)
        self._hold_at(target_m, radius_m, approach_from=self.position_m)
        return Result.ACCEPTED

    def set_speed(self, speed_m_s: float) -> Result:
        """Change the cruise speed, clamped to the model's speed (and the fixed-wing minimum)."""
        v = self.vehicle.speed_m_s
        if not math.isfinite(speed_m_s) or speed_m_s < 0:
            self.cruise_m_s = v
            return Result.ACCEPTED
        low = 0.0 if self.multirotor else v * self.params["FW_AIRSPD_MIN_F"]
        self.cruise_m_s = min(max(speed_m_s, low, 0.1), v)
        return Result.ACCEPTED

    def set_camera_trigger_distance(self, distance_m: float, trigger_now: bool = False) -> bool:
        """Trigger the camera every ``distance_m`` flown (0 stops); ``False`` (nothing changed) for a
        distance that is not a number, negative, or below MIN_CAMERA_TRIGGER_DISTANCE_M."""
        usable = distance_m == 0.0 or distance_m >= MIN_CAMERA_TRIGGER_DISTANCE_M
        if not (math.isfinite(distance_m) and usable):
            return False
        self.camera_trigger_dist_m = float(distance_m)
        self.camera_dist_acc_m = 0.0
        if trigger_now:
            self._trigger_camera()
        return True

    def set_mission(self, items: Sequence[NavItem], current_seq: int | None = None) -> None:
        """Install a mission, starting at ``current_seq`` (the uploaded item marked current, as PX4's
        mission manager takes it) or else at item 0. While flying one the vehicle keeps flying and turns
        to that item at once: the old index means nothing in a new mission (kept, it could land on the
        new mission's RTL item and send the vehicle home)."""
        flying = self.mode == Mode.MISSION and self.armed and self.airborne and self._phase == "items"
        self.mission = list(items)
        self._jump_left = {}
        self.mission_complete = False
        start = current_seq if current_seq is not None and 0 <= current_seq < len(self.mission) else 0
        if not self.mission:
            self.current_seq = 0
            self.mission_started = False
            if self.mode == Mode.MISSION:
                self._set_mode(Mode.HOLD)
                self._hold_here()
        elif flying:
            self.current_seq = start
            self._leg_from = self.position_m
            self._enter_item()
        else:
            self.current_seq = start
            self.mission_started = False
        self._emit("mission_current", seq=self.current_seq)

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current item (MISSION_SET_CURRENT); in flight the vehicle turns to it."""
        if not 0 <= seq < len(self.mission):
            return False
        self.current_seq = seq
        self.mission_complete = False
        self._jump_left = {}
        # flying the items, or holding where a finished mission left it (a finished vehicle sent out
        # again with a new mission): the vehicle turns to the new current item, as PX4 does
        if self.mode == Mode.MISSION and self.armed and self.airborne and self._phase in ("items", ""):
            self._phase = "items"
            self._leg_from = self.position_m
            self._enter_item()
        self._emit("mission_current", seq=seq)
        return True

    def offboard_setpoint(self, sp: Setpoint, link_t_s: float) -> None:
        self._setpoint = sp
        self._setpoint_link_t = link_t_s
        self._last_link_t = max(self._last_link_t, link_t_s)
        if self.mode == Mode.OFFBOARD:
            self._apply_setpoint()

    # ------------------------------------------------------------------ internals: modes
    def _setpoint_fresh(self, link_t_s: float) -> bool:
        return self._setpoint is not None and link_t_s - self._setpoint_link_t <= self.params["COM_OF_LOSS_T"]

    def _set_mode(self, mode: Mode) -> None:
        if mode != self.mode:
            self.mode = mode
            self._emit("mode", mode=mode.value)
        self._phase = ""

    def switch_distance_m(self) -> float:
        """A fixed-wing's waypoint switch distance (PX4 NPFG: ``NPFG_SW_DST_MLT`` x the track error
        bound ``V x NPFG_PERIOD x NPFG_DAMPING``); 0 for a multirotor."""
        if self.multirotor:
            return 0.0
        p = self.params
        return p["NPFG_SW_DST_MLT"] * self.cruise_m_s * p["NPFG_PERIOD"] * p["NPFG_DAMPING"]

    def acceptance_radius_m(self, item_radius_m: float = 0.0) -> float:
        """Horizontal acceptance radius of a waypoint: the item's (``param2``, else ``NAV_ACC_RAD``), at
        least the switch distance for a fixed-wing (PX4 ``Navigator::get_acceptance_radius``)."""
        acc = item_radius_m if math.isfinite(item_radius_m) and item_radius_m > 0 else 0.0
        acc = acc or self.params["NAV_ACC_RAD"]
        return max(acc, self.switch_distance_m())

    def _alt_acc(self) -> float:
        return self.params["NAV_MC_ALT_RAD"] if self.multirotor else self.params["NAV_FW_ALT_RAD"]

    def _loiter_radius(self, radius_m: float | None = None) -> tuple[float, float]:
        r = (
            radius_m
            if radius_m is not None and math.isfinite(radius_m) and radius_m != 0
            else (self.params["NAV_LOITER_RAD"])
        )
        direction = -1.0 if r >= 0 else 1.0  # positive: clockwise seen from above
        return max(abs(r), 1.1 * self.turn_radius_m), direction

    def _begin_takeoff(self, altitude_m: float | None) -> None:
        alt = (
            altitude_m
            if altitude_m is not None and math.isfinite(altitude_m)
            else self.params["MIS_TAKEOFF_ALT"]
        )
        alt = max(alt, 1.0)
        x, y, _ = self.position_m
        self._act = _Act("climb", a=self.position_m, b=(x, y, alt), vertical=self.multirotor)
        self.landed = Landed.TAKEOFF
        self._landed_at_s = None
        if self.speed_m_s <= 0 and not self.multirotor:
            self.speed_m_s = self.cruise_m_s  # launched
        self._emit("takeoff_started", altitude_m=alt)

    def _hold_here(self) -> None:
        if not self.airborne:
            self._act = _Act("ground")
            return
        if self.multirotor:
            self._hold_at(self.position_m, None, approach_from=None)
            return
        r, d = self._loiter_radius(None)
        x, y, z = self.position_m
        phi = self.heading_rad
        # centre beside the vehicle so it is already on the circle, turning the loiter's way
        self._hold_at((x - d * r * math.sin(phi), y + d * r * math.cos(phi), z), None, approach_from=None)

    def _hold_at(
        self, target: Vec3, radius_m: float | None, approach_from: Vec3 | None, duration_s: float = math.inf
    ) -> None:
        r, d = self._loiter_radius(radius_m)
        if self.multirotor:
            self._act = _Act("hold", a=approach_from or self.position_m, b=target, duration_s=duration_s)
        else:
            self._act = _Act(
                "orbit",
                b=target,
                radius_m=r,
                direction=d,
                duration_s=duration_s,
                acc_m=max(self.params["NAV_ACC_RAD"], 0.1 * r),
            )

    def _begin_land(self, at_xy: tuple[float, float] | None) -> None:
        x, y, z = self.position_m
        tx, ty = at_xy if at_xy is not None else (x, y)
        r, d = self._loiter_radius(1.2 * self.turn_radius_m)
        self._act = _Act(
            "land",
            a=self.position_m,
            b=(tx, ty, 0.0),
            radius_m=r,
            direction=d,
            acc_m=self.params["NAV_ACC_RAD"],
        )
        self.landed = Landed.LANDING

    def _begin_rtl(self) -> None:
        self._phase = "rtl_climb"
        self._rtl_next()

    def _rtl_next(self) -> None:
        """Advance the RTL sequence: climb, return, descend, delay, land."""
        x, y, z = self.position_m
        hx, hy, hz = self.home_m
        ret_alt = max(z, hz + self.params["RTL_RETURN_ALT"])
        if self._phase == "rtl_climb":
            self._phase = "rtl_return"
            if self.multirotor and z < ret_alt - self._alt_acc():
                self._act = _Act("climb", a=self.position_m, b=(x, y, ret_alt), vertical=True)
                self._phase = "rtl_climb_done"
                return
        if self._phase == "rtl_climb_done":
            self._phase = "rtl_return"
        if self._phase == "rtl_return":
            self._act = _Act(
                "goto", a=(x, y, z), b=(hx, hy, ret_alt), acc_m=self.params["NAV_ACC_RAD"], alt_acc_m=math.inf
            )
            self._phase = "rtl_return_wait"
            return
        if self._phase == "rtl_return_wait":
            self._emit("home_reached")
            desc = hz + self.params["RTL_DESCEND_ALT"]
            self._phase = "rtl_descend"
            target_z = min(z, desc)
            self._hold_at((hx, hy, target_z), None, approach_from=self.position_m, duration_s=0.0)
            self._act.alt_acc_m = self._alt_acc()
            return
        if self._phase == "rtl_descend":
            delay = self.params["RTL_LAND_DELAY"]
            self._phase = "rtl_delay"
            if delay != 0:
                self._act.duration_s = math.inf if delay < 0 else delay
                self._act.on_station_s = self.time_s
                self._act.done = False
                return
        if self._phase == "rtl_delay":
            self._phase = "rtl_land"
            self._begin_land((hx, hy))

    def _start_mission_flight(self) -> None:
        self.mission_started = True
        if self.mission_complete:
            self._hold_here()
            return
        if not self.airborne:
            first_alt = None
            for item in self.mission[self.current_seq :]:
                if item.command in NAV_COMMANDS and item.position_m is not None:
                    first_alt = item.position_m[2] - self.home_m[2]
                    break
            alt = self.params["MIS_TAKEOFF_ALT"]
            if first_alt is not None and self.mission[self.current_seq].command == NAV_TAKEOFF:
                alt = first_alt
            self._phase = "takeoff"
            self._begin_takeoff(alt)
            return
        self._phase = "items"
        self._leg_from = self.position_m
        self._enter_item()

    def _enter_item(self) -> None:
        """Set up the behaviour for the current item, stepping over DO items."""
        for _ in range(10000):
            if self.current_seq >= len(self.mission):
                self._finish_mission()
                return
            item = self.mission[self.current_seq]
            if item.command in NAV_COMMANDS:
                self._begin_nav(item)
                return
            self._do_item(item)
        self._finish_mission()

    def _advance(self) -> None:
        self._emit("item_reached", seq=self.current_seq)
        item = self.mission[self.current_seq] if self.current_seq < len(self.mission) else None
        if item is not None and item.position_m is not None:
            self._leg_from = item.position_m
        else:
            self._leg_from = self.position_m
        self.current_seq += 1
        if self.current_seq < len(self.mission):
            self._emit("mission_current", seq=self.current_seq)
        self._enter_item()

    def _do_item(self, item: NavItem) -> None:
        seq = self.current_seq
        if item.command == DO_JUMP:
            target = int(item.param1)
            repeat = int(item.param2)
            left = self._jump_left.setdefault(seq, repeat)
            if 0 <= target < len(self.mission) and (left != 0):
                if left > 0:
                    self._jump_left[seq] = left - 1
                self.current_seq = target
                self._emit("mission_current", seq=target)
                return
        elif item.command == DO_CHANGE_SPEED:
            if item.param2 > 0:
                self.set_speed(item.param2)
            elif item.param2 in (-2.0,):
                self.set_speed(-1.0)
        elif item.command == DO_SET_CAM_TRIGG_DIST:
            self.set_camera_trigger_distance(item.param1, trigger_now=item.param3 >= 1)
        self._emit("item_reached", seq=seq)
        self.current_seq = seq + 1
        if self.current_seq < len(self.mission):
            self._emit("mission_current", seq=self.current_seq)

    def _item_target(self, item: NavItem) -> Vec3:
        x, y, z = self.position_m
        return item.position_m if item.position_m is not None else (x, y, z)

    def _begin_nav(self, item: NavItem) -> None:
        cmd = item.command
        target = self._item_target(item)
        if cmd == NAV_WAYPOINT:
            acc = self.acceptance_radius_m(item.param2)
            self._act = _Act(
                "goto", a=self._leg_from or self.position_m, b=target, acc_m=acc, alt_acc_m=self._alt_acc()
            )
            self._act.hold_s = item.param1 if item.param1 > 0 else 0.0
            if self._act.hold_s == 0.0:
                self._act.ahead = self._waypoints_ahead()
        elif cmd == NAV_TAKEOFF:
            x, y, _ = self.position_m
            self._act = _Act("climb", a=self.position_m, b=(x, y, target[2]), vertical=self.multirotor)
        elif cmd in (NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME, NAV_LOITER_TO_ALT):
            duration = math.inf
            turns = math.inf
            if cmd == NAV_LOITER_TIME:
                duration = max(item.param1, 0.0)
            elif cmd == NAV_LOITER_TURNS:
                turns = max(item.param1, 0.0)
            elif cmd == NAV_LOITER_TO_ALT:
                duration = 0.0
            radius = item.param2 if cmd == NAV_LOITER_TO_ALT else item.param3
            if self.multirotor and cmd != NAV_LOITER_TURNS:
                self._act = _Act("hold", a=self._leg_from or self.position_m, b=target, duration_s=duration)
                self._act.alt_acc_m = self._alt_acc()
            else:
                r, d = self._loiter_radius(radius)
                self._act = _Act(
                    "orbit",
                    b=target,
                    radius_m=r,
                    direction=d,
                    duration_s=duration,
                    turns=turns,
                    acc_m=max(self.params["NAV_ACC_RAD"], 0.1 * r),
                    alt_acc_m=self._alt_acc(),
                )
        elif cmd == NAV_DELAY:
            self._act = _Act("hold", a=self.position_m, b=self.position_m, duration_s=max(item.param1, 0.0))
            if not self.multirotor:
                self._hold_at(self.position_m, None, None, duration_s=max(item.param1, 0.0))
        elif cmd == NAV_RETURN_TO_LAUNCH:
            # as PX4: the mission is finished here (MISSION_CURRENT reports COMPLETE at this item)
            # and the vehicle switches to Return mode
            self._emit("item_reached", seq=self.current_seq)
            if not self.mission_complete:
                self.mission_complete = True
                self._emit("mission_complete")
            self._set_mode(Mode.RTL)
            self._begin_rtl()
        elif cmd == NAV_LAND:
            if (
                item.position_m is not None
                and math.dist(target[:2], self.position_m[:2]) > self.params["NAV_ACC_RAD"]
            ):
                x, y, z = self.position_m
                self._act = _Act(
                    "goto",
                    a=self.position_m,
                    b=(target[0], target[1], z),
                    acc_m=self.params["NAV_ACC_RAD"],
                    alt_acc_m=math.inf,
                )
                self._phase = "items_land_approach"
            else:
                self._begin_land((target[0], target[1]))
                self._phase = "items_land"

    def _waypoints_ahead(self, n: int = LOOKAHEAD_WAYPOINTS) -> tuple[Vec3, ...]:
        """Positions of up to ``n`` waypoints flown straight after the current one (the position
        setpoint triplet's "next", extended): DO items in between are stepped over; a jump, another
        NAV item or a waypoint with a hold time ends the look-ahead."""
        out: list[Vec3] = []
        for item in self.mission[self.current_seq + 1 :]:
            if len(out) >= n:
                break
            if item.command == NAV_WAYPOINT and item.position_m is not None:
                out.append(item.position_m)
                if item.param1 > 0:
                    break
            elif item.command in NAV_COMMANDS or item.command == DO_JUMP or not item.autocontinue:
                break
        return tuple(out)

    def _finish_mission(self) -> None:
        if not self.mission_complete:
            self.mission_complete = True
            self.current_seq = len(self.mission) - 1 if self.mission else 0
            self._emit("mission_complete")
            self._emit("mission_current", seq=self.current_seq)
        if self.airborne and self._act.kind not in ("land",):
            self._hold_here()

    def _apply_setpoint(self) -> None:
        sp = self._setpoint
        if sp is None:
            return
        if sp.position_m is not None:
            act = self._act
            if self.multirotor:
                if act.kind == "hold" and act.b == sp.position_m:
                    act.yaw_rad = sp.yaw_rad
                    return
                self._act = _Act("hold", a=self.position_m, b=sp.position_m, yaw_rad=sp.yaw_rad)
            else:
                if act.kind == "orbit" and act.b == sp.position_m:
                    return
                self._hold_at(sp.position_m, None, None)
        elif sp.velocity_m_s is not None:
            self._act = _Act("velocity", velocity=sp.velocity_m_s, yaw_rad=sp.yaw_rad)

    def _touchdown(self) -> None:
        self.landed = Landed.ON_GROUND
        self.state[2] = 0.0
        self.state[OMEGA] = 0.0
        self.speed_m_s = 0.0
        self.climb_rate_m_s = 0.0
        self._act = _Act("ground")
        self._landed_at_s = self.time_s
        self._emit("landed")
        if self.mode == Mode.MISSION and self.mission_started and not self.mission_complete:
            self.mission_complete = True
            self._emit("item_reached", seq=self.current_seq)
            self._emit("mission_complete")
        self._phase = ""

    def _trigger_camera(self) -> None:
        self.camera_triggers.append((self.time_s, self.position_m))
        self._emit("camera_trigger", seq=len(self.camera_triggers) - 1, position_m=self.position_m)

    # ------------------------------------------------------------------ stepping
    def request(
        self, dt_s: float
    ) -> tuple[int, float, float, float, float, float, float, float, float, float, float, Vec3 | None]:
        """This step's guidance request: ``(mode, ax, ay, bx, by, radius, dir, course, z_target, speed, l1,
        direct)``. ``direct`` (a multirotor hovering, taking off or landing): speed 0 in model (1) and
        this ENU velocity applied directly instead."""
        act = self._act
        x, y, z = float(self.state[0]), float(self.state[1]), float(self.state[2])
        hd = float(self.state[PHI])
        cruise = self.cruise_m_s
        l1 = max(1.5 * self.turn_radius_m, 2.0 * cruise, 5.0)
        kind = act.kind
        none = (guidance.NONE, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, z, 0.0, l1)
        if kind == "ground":
            return (*none, None)
        if kind == "climb":
            bz = act.b[2]
            if act.vertical:
                rate = (
                    self.params["MPC_TKO_SPEED"]
                    if self.landed == Landed.TAKEOFF
                    else self.params["MPC_Z_V_AUTO_UP"]
                )
                dz = bz - z
                vr = max(-self.params["MPC_Z_V_AUTO_DN"], min(rate, dz / max(dt_s, 1e-6)))
                return (guidance.HEADING, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, hd, z, 0.0, l1, (0.0, 0.0, vr))
            return (guidance.HEADING, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, hd, bz, cruise, l1, None)
        if kind == "goto":
            ax, ay, az = act.a
            bx, by, bz = act.b
            seg = math.hypot(bx - ax, by - ay)
            # look ahead along the path through this and the next waypoints: the aim point is
            # ``look`` further along it than the vehicle's projection on the current leg, at most the
            # last known waypoint (a waypoint inside the turning circle is then circled towards until
            # passed along-track, which accepts it: no loops)
            look = max(LOOKAHEAD_TURN_RADII * self.turn_radius_m, 2.0 * cruise, 5.0)
            d_xy = math.hypot(bx - x, by - y)
            if self.multirotor and d_xy <= act.acc_m and abs(bz - z) > act.alt_acc_m:
                # over the waypoint but not at its altitude: climb or descend on the spot, turning
                # towards the next leg (a multirotor does not circle to change altitude)
                p = self.params
                vr = max(-p["MPC_Z_V_AUTO_DN"], min(p["MPC_Z_V_AUTO_UP"], bz - z))
                nxt = act.ahead[0] if act.ahead else None
                course = hd if nxt is None or math.dist(nxt[:2], act.b[:2]) < 1.0 else math.atan2(
                    nxt[1] - by, nxt[0] - bx)
                creep = min(1.0, d_xy) / max(d_xy, 1e-9)
                return (guidance.HEADING, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, course, z, 0.0, l1,
                        ((bx - x) * creep, (by - y) * creep, vr))
            along = ((x - ax) * (bx - ax) + (y - ay) * (by - ay)) / seg if seg > 1e-6 else 0.0
            pts = (act.a, act.b, *act.ahead)
            aim, _ = _point_along(pts, min(max(along, 0.0), seg) + look)
            return (guidance.AIM, ax, ay, aim[0], aim[1], 0.0, 0.0, 0.0, aim[2], cruise, look, None)
        if kind == "orbit":
            return (
                guidance.ORBIT,
                0.0,
                0.0,
                act.b[0],
                act.b[1],
                act.radius_m,
                act.direction,
                0.0,
                act.b[2],
                cruise,
                l1,
                None,
            )
        if kind == "hold":  # multirotor: approach and hover
            bx, by, bz = act.b
            d = math.hypot(bx - x, by - y)
            acc = self.params["MPC_ACC_HOR"]
            v = min(cruise, math.sqrt(2.0 * acc * d), self.speed_m_s + acc * dt_s)
            if d < 1.0:  # on station: hover, creep the last metre and move vertically (multirotor)
                dz = bz - z
                vr = max(-self.params["MPC_Z_V_AUTO_DN"], min(self.params["MPC_Z_V_AUTO_UP"], dz))
                creep = min(1.0, d) / max(d, 1e-9)
                yaw = act.yaw_rad if act.yaw_rad is not None else hd
                return (
                    guidance.HEADING,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    yaw,
                    z,
                    0.0,
                    l1,
                    ((bx - x) * creep, (by - y) * creep, vr),
                )
            return (guidance.POINT, 0.0, 0.0, bx, by, 0.0, 0.0, 0.0, bz, v, l1, None)
        if kind == "land":
            bx, by, _ = act.b
            if self.multirotor:
                d = math.hypot(bx - x, by - y)
                if d >= 1.0 and z > 0.5:  # get over the landing point first
                    acc = self.params["MPC_ACC_HOR"]
                    v = min(cruise, math.sqrt(2.0 * acc * d), self.speed_m_s + acc * dt_s)
                    return (guidance.POINT, 0.0, 0.0, bx, by, 0.0, 0.0, 0.0, z, max(v, 0.5), l1, None)
                rate = (
                    self.params["MPC_Z_V_AUTO_DN"]
                    if z > self.params["MPC_LAND_ALT2"]
                    else (self.params["MPC_LAND_SPEED"])
                )
                return (
                    guidance.HEADING,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    hd,
                    z,
                    0.0,
                    l1,
                    (bx - x, by - y, -rate),
                )
            return (
                guidance.ORBIT,
                0.0,
                0.0,
                bx,
                by,
                act.radius_m,
                act.direction,
                0.0,
                -5.0,
                cruise,
                l1,
                None,
            )
        if kind == "velocity":
            ve, vn, vu = act.velocity
            vh = math.hypot(ve, vn)
            course = math.atan2(vn, ve) if vh > 0.1 else (act.yaw_rad if act.yaw_rad is not None else hd)
            if self.multirotor:
                v = min(vh, cruise, self.speed_m_s + self.params["MPC_ACC_HOR"] * dt_s)
                if v < 0.2:
                    return (
                        guidance.HEADING,
                        0.0,
                        0.0,
                        0.0,
                        0.0,
                        0.0,
                        0.0,
                        course,
                        z,
                        0.0,
                        l1,
                        (0.0, 0.0, vu),
                    )
            else:
                v = cruise
            return (guidance.HEADING, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, course, z + vu * 3.0, v, l1, None)
        return (*none, None)

    def apply(
        self,
        new_state: np.ndarray,
        controls: np.ndarray,
        speed_m_s: float,
        direct: Vec3 | None,
        dt_s: float,
        link_t_s: float,
    ) -> None:
        """Take the stepped state and update progress, battery, failsafes and events."""
        old = self.state
        self.time_s += dt_s
        self._last_link_t = link_t_s
        if direct is not None:
            new_state = new_state.copy()
            new_state[0] = float(old[0]) + direct[0] * dt_s
            new_state[1] = float(old[1]) + direct[1] * dt_s
            new_state[2] = max(0.0, float(old[2]) + direct[2] * dt_s)
            new_state[OMEGA] = 0.0
            self.climb_rate_m_s = direct[2]
        else:
            self.climb_rate_m_s = 0.0
        if self.airborne and self._act.kind != "land" and new_state[2] < 0.0:
            new_state = new_state.copy()
            new_state[2] = 0.0
        step_dist = math.hypot(float(new_state[0] - old[0]), float(new_state[1] - old[1]))
        self.state = np.asarray(new_state, dtype=float)
        self.speed_m_s = speed_m_s
        self.turn_rate_rad_s = float(controls[0])
        self.pitch_rate_rad_s = float(controls[1])
        self.distance_m += step_dist
        if self.camera_trigger_dist_m > 0 and self.airborne:
            self.camera_dist_acc_m += step_dist
            due = int(self.camera_dist_acc_m // self.camera_trigger_dist_m)
            self.camera_dist_acc_m -= due * self.camera_trigger_dist_m
            for _ in range(min(due, MAX_CAMERA_TRIGGERS_PER_STEP)):  # bounded whatever the distance
                self._trigger_camera()
        if self.armed:
            rate = 1.0 if self.airborne else 0.05
            self.energy_used_s += rate * dt_s
            self.battery = max(0.0, 1.0 - self.energy_used_s / self.vehicle.endurance_s)
        self._progress()
        if self.landed == Landed.TAKEOFF and self._act.kind != "climb":
            # the take-off was cut short by another mode or the mission (PX4 reports TAKEOFF only
            # while the setpoint is a take-off): airborne from here on
            self.landed = Landed.IN_AIR
            self._emit("takeoff_complete", altitude_m=self.position_m[2])
        self._failsafes(link_t_s)
        if self.armed and not self.airborne and self._landed_at_s is not None:
            delay = self.params["COM_DISARM_LAND"]
            if delay > 0 and self.time_s - self._landed_at_s >= delay:
                self._disarm()
        if self.track is not None:
            s = self.state
            self.track.append(
                (
                    self.time_s,
                    float(s[0]),
                    float(s[1]),
                    float(s[2]),
                    float(s[3]),
                    float(s[4]),
                    self.speed_m_s,
                    self.turn_rate_rad_s,
                    self.pitch_rate_rad_s,
                    float(self.airborne),
                    float(self.current_seq),
                )
            )

    def _progress(self) -> None:
        act = self._act
        x, y, z = self.position_m
        kind = act.kind
        if kind == "climb":
            if z >= act.b[2] - (0.05 if act.vertical else min(1.0, self._alt_acc())):
                self._climb_done()
        elif kind == "goto":
            ax, ay, _ = act.a
            bx, by, bz = act.b
            seg = math.hypot(bx - ax, by - ay)
            # reached within the acceptance radius, or passed: along-track beyond it (PX4 accepts a
            # waypoint it has flown past instead of circling back to it)
            passed = seg > 1e-6 and (x - ax) * (bx - ax) + (y - ay) * (by - ay) >= seg * seg
            if (math.hypot(bx - x, by - y) <= act.acc_m or passed) and abs(bz - z) <= act.alt_acc_m:
                if act.hold_s > 0:
                    self._hold_at(act.b, None, act.a, duration_s=act.hold_s)
                    self._act.on_station_s = self.time_s
                    self._act.last_bearing = math.atan2(y - act.b[1], x - act.b[0])
                    return
                self._goto_done()
        elif kind in ("hold", "orbit"):
            base = kind
            if act.on_station_s is None:
                if base == "hold":
                    on = math.hypot(act.b[0] - x, act.b[1] - y) < 0.5 and abs(act.b[2] - z) < max(
                        act.alt_acc_m, 0.3
                    )
                else:
                    r = math.hypot(x - act.b[0], y - act.b[1])
                    on = abs(r - act.radius_m) <= act.acc_m and abs(act.b[2] - z) <= max(act.alt_acc_m, 1.0)
                if on:
                    act.on_station_s = self.time_s
                    act.last_bearing = math.atan2(y - act.b[1], x - act.b[0])
            else:
                if base == "orbit" and act.last_bearing is not None:
                    brg = math.atan2(y - act.b[1], x - act.b[0])
                    d = (brg - act.last_bearing + math.pi) % (2 * math.pi) - math.pi
                    act.swept_rad += abs(d)
                    act.last_bearing = brg
                elapsed = self.time_s - act.on_station_s
                if (elapsed >= act.duration_s or act.swept_rad >= 2 * math.pi * act.turns) and not act.done:
                    act.done = True
                    self._station_done()
        elif kind == "land" and (z <= 0.05 if self.multirotor else z <= 0.5):
            self._touchdown()

    def _climb_done(self) -> None:
        if self.landed == Landed.TAKEOFF:
            self.landed = Landed.IN_AIR
            self._emit("takeoff_complete", altitude_m=self.position_m[2])
        if self.mode == Mode.TAKEOFF:
            self._set_mode(Mode.HOLD)
            self._hold_here()
        elif self.mode == Mode.MISSION and self._phase == "takeoff":
            self._phase = "items"
            self._leg_from = self.position_m
            if (
                self.mission
                and self.current_seq < len(self.mission)
                and (self.mission[self.current_seq].command == NAV_TAKEOFF)
            ):
                self._advance()
            else:
                self._enter_item()
        elif self.mode == Mode.MISSION and self._phase == "items":
            self._advance()
        elif self._phase.startswith("rtl"):
            self._rtl_next()
        else:
            self._hold_here()

    def _goto_done(self) -> None:
        if self._phase.startswith("rtl"):
            self._rtl_next()
        elif self.mode == Mode.MISSION and self._phase == "items_land_approach":
            item = self.mission[self.current_seq]
            t = self._item_target(item)
            self._phase = "items_land"
            self._begin_land((t[0], t[1]))
        elif self.mode == Mode.MISSION and self._phase == "items":
            self._advance()
        else:
            self._hold_here()

    def _station_done(self) -> None:
        if self._phase.startswith("rtl"):
            self._rtl_next()
        elif self.mode == Mode.MISSION and self._phase == "items":
            self._advance()

    def _failsafes(self, link_t_s: float) -> None:
        if self.mode == Mode.OFFBOARD and not self._setpoint_fresh(link_t_s):
            self._set_mode(Mode.HOLD)
            self._hold_here()
            self._emit("failsafe", reason="offboard_lost", action="hold")
        if not (self.armed and self.airborne):
            return
        p = self.params
        act = int(p["NAV_DLL_ACT"])
        if (
            act in _FS_ACTIONS
            and self._gcs_link_t is not None
            and not self._fs_gcs
            and link_t_s - self._gcs_link_t > p["COM_DL_LOSS_T"]
        ):
            self._fs_gcs = True
            self._failsafe("gcs_link_lost", _FS_ACTIONS[act])
        act = int(p["COM_OBC_LOSS_ACT"])
        if (
            act in _FS_ACTIONS
            and self._obc_link_t is not None
            and not self._fs_obc
            and link_t_s - self._obc_link_t > p["COM_OBC_LOSS_T"]
        ):
            self._fs_obc = True
            self._failsafe("companion_link_lost", _FS_ACTIONS[act])
        bat_act = int(p["COM_LOW_BAT_ACT"])
        if self._fs_battery < 1 and self.battery <= p["BAT_LOW_THR"]:
            self._fs_battery = 1
            self._emit("failsafe", reason="battery_low", action="warn")
        if self._fs_battery < 2 and self.battery <= p["BAT_CRIT_THR"]:
            self._fs_battery = 2
            if bat_act in (1, 3):
                self._failsafe("battery_critical", Mode.RTL)
            elif bat_act == 2:
                self._failsafe("battery_critical", Mode.LAND)
            else:
                self._emit("failsafe", reason="battery_critical", action="warn")
        if self._fs_battery < 3 and self.battery <= p["BAT_EMERGEN_THR"]:
            self._fs_battery = 3
            if bat_act == 3:
                self._failsafe("battery_emergency", Mode.LAND)

    def _failsafe(self, reason: str, mode: Mode) -> None:
        if mode == Mode.RTL and self.mode == Mode.RTL:
            return
        if mode == Mode.LAND and self.mode == Mode.LAND:
            return
        self._emit("failsafe", reason=reason, action=mode.value)
        self.set_mode(mode)

    def step(self, dt_s: float, link_t_s: float | None = None) -> None:
        """Advance this vehicle alone by ``dt_s`` of simulated time."""
        step_fleet([self], dt_s, self.time_s + dt_s if link_t_s is None else link_t_s)


def step_fleet(sims: Sequence[VehicleSim], dt_s: float, link_t_s: float) -> None:
    """Advance every vehicle by ``dt_s`` with one vectorised guidance and kinematics call."""
    n = len(sims)
    if n == 0:
        return
    reqs = [s.request(dt_s) for s in sims]
    arr = np.array([r[:11] for r in reqs], dtype=float)
    states = np.stack([s.state for s in sims])
    limits = Limits(
        speed_m_s=arr[:, 9],
        max_turn_rate_rad_s=np.array([s.vehicle.max_turn_rate_rad_s for s in sims]),
        max_pitch_rate_rad_s=np.array([s.vehicle.max_pitch_rate_rad_s for s in sims]),
        pitch_min_rad=np.array([s.vehicle.pitch_min_rad for s in sims]),
        pitch_max_rad=np.array([s.vehicle.pitch_max_rad for s in sims]),
    )
    req = guidance.Request(
        mode=arr[:, 0].astype(np.int64),
        a_xy=arr[:, 1:3],
        b_xy=arr[:, 3:5],
        radius_m=arr[:, 5],
        direction=arr[:, 6],
        course_rad=arr[:, 7],
        z_target_m=arr[:, 8],
        speed_m_s=arr[:, 9],
        l1_m=arr[:, 10],
    )
    u = guidance.controls(states, req, limits)
    new = kin_step(states, u, dt_s, limits)
    for i, s in enumerate(sims):
        s.apply(new[i], u[i], float(arr[i, 9]), reqs[i][11], dt_s, link_t_s)
