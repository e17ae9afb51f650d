"""The companion's autopilot seam over MAVLink: telemetry in as :class:`~common.agent_io.OwnState`, the
agent's commands out as MAVLink (ARCHITECTURE.md "Seams", ``AutopilotLink``).

::

    link = MavlinkAutopilotLink(UdpLink("udpout:127.0.0.1:14540", system_id=1, component_id=191),
                                vehicle, scenario.origin, target_system=1, speed_factor=40)
    link.wait_heartbeat(timeout_s=30)           # blocking, start-up only
    link.start(first_lines)                     # optional: upload, arm, take off, AUTO.MISSION (blocking)
    while running:
        link.poll(wait_s=0.005)                 # non-blocking I/O: read, feed the machines, resend, stream
        own = link.own_state(now)               # None until a position arrived
        link.apply(commands)                    # queue; the protocol runs in later polls

Commands (``common.agent_io``):

- :class:`FollowPath` -> a mission upload of those lines (``common.mission.mission_from_lines``:
  ``DO_CHANGE_SPEED``, waypoints, camera on/off, RTL) and then ``MISSION_SET_CURRENT`` to the item after
  the first waypoint (the first line starts where the vehicle is on its path). PX4 and the mock keep
  flying the old mission during an upload, so the vehicle never stops. Revision 0 is the pre-plan:
  it is uploaded only if it differs from what this link uploaded last, and the current item is left
  alone (the ground station may have started the mission already). A newer path supersedes one that
  is still waiting; an upload that fails is retried (``upload_tries``).
- :class:`Setpoint` -> ``SET_POSITION_TARGET_GLOBAL_INT`` (position, optional yaw) streamed every
  ``setpoint_period_s`` of wall time, and ``DO_SET_MODE OFFBOARD`` once the first one is out; a later
  ``FollowPath`` switches back to ``AUTO.MISSION`` after its upload.
- :class:`ReturnHome` -> ``AUTO.RTL`` (:class:`Land`, a ``ReturnHome`` on the spot, -> ``AUTO.LAND``);
  :class:`Hold` -> ``AUTO.LOITER`` (all stop a setpoint stream). Commands take effect in the order
  given, as on the in-memory link: a path commanded before a ``ReturnHome`` whose upload is still
  waiting is dropped, and one whose upload (or current item) completes after it no longer switches
  the vehicle back to ``AUTO.MISSION`` nor relaunches it (``paths_after_return``); only a path
  commanded after the return does.

The operator in command: the link watches the flight mode of the autopilot's ``HEARTBEAT`` (PX4's
custom mode, ``common.mavproto.decode_px4_mode``). A change it did not make -- not the mode it last
commanded, not ``AUTO.MISSION`` (the plan's own mode: the ground station starting or continuing it), not
one the autopilot takes by itself after the companion's (take-off -> loiter, return -> land or loiter,
land -> loiter, offboard -> loiter once its setpoints stopped, mission -> return/land/loiter once the
mission is complete), seen while airborne and still in force ``override_grace_s`` seconds of the
autopilot's clock later (``/ speed_factor`` in wall time, at least ``MIN_GRACE_WALL_S``) --
is the operator's (or the autopilot's failsafe): the link **pauses** (:attr:`paused`), drops what it was
sending (uploads, mode changes, setpoints, a relaunch), ignores every later command, and hands the mode
to :meth:`pop_override` once. Only :meth:`resume` (a ground-station ``resume``) ends the pause.

Relaunch: a path (revision > 0) uploaded to a vehicle that has flown and is on the ground arms it and
takes off again only with ``allow_relaunch``; otherwise the upload stays on the ground (``relaunch_refused``).

Shared launch sites: with a :attr:`~MavlinkAutopilotLink.takeoff_gate` (the companion's: is the site
clear, ``common.launch.site_clear`` on what the mesh says) a take-off -- the first one of :meth:`start`
after its slot, and a relaunch -- waits disarmed on the ground while the gate says no (``takeoff_held``
in the log and the stats, ``takeoff_hold_ms`` the longest wait). :attr:`~MavlinkAutopilotLink.on_poll`,
if set, is called after every :meth:`poll` (the companion publishes its state and hears the mesh while
:meth:`start` blocks).

Frames: positions come from ``GLOBAL_POSITION_INT`` and are turned into the scenario's ENU frame
(``common.frames`` around the scenario origin; z is the height above the origin's altitude, as
``common.mission`` writes altitudes) -- not the autopilot's home-centred local frame. Setpoints go the
other way in ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT`` (z above home).

Time: the protocol machines (resends, patience) run on wall time, as the mock's and PX4's link
clocks do; :meth:`fleet_time` is the fleet's clock from the autopilot's ``SYSTEM_TIME`` (``unix``: GPS
time on a real vehicle, boot wall time + simulated time on the mock; ``boot``: ``time_boot_ms``),
extrapolated between samples at ``speed_factor``, at most ``max_extrapolation_s`` (3 fleet seconds)
past the latest (:func:`extrapolated_s`). The link sends its own heartbeat as an onboard
controller (type 18) once per wall second, which arms the autopilot's companion-loss failsafe
(``COM_OBC_LOSS_ACT``).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from common.agent_io import Command, FollowPath, Hold, Land, OwnState, ReturnHome, Setpoint
from common.frames import enu_to_geodetic, geodetic_to_enu
from common.lines import Line
from common.mavproto import (
    MAV_AUTOPILOT_INVALID,
    MAV_STATE_ACTIVE,
    MESSAGE_IDS,
    CommandSender,
    CommandStatus,
    LandedState,
    Machine,
    MavCmd,
    MissionItem,
    MissionState,
    MissionUploader,
    Msg,
    SetCurrent,
    SetCurrentThrough,
    Telemetry,
    TelemetryTracker,
    Timing,
    set_mode_params,
)
from common.mission import MissionOptions, mission_from_lines, mission_waypoints_enu, missions_match
from common.types import Origin, Vehicle
from mavlink_io.link import UdpLink

__all__ = [
    "AutopilotLink", "LinkError", "MAV_COMP_ID_ONBOARD_COMPUTER", "MavlinkAutopilotLink", "StartOptions",
    "JoinLimits", "caught_up_s", "densify_lines", "extrapolated_s", "first_seq_after_start", "is_orbit",
    "join_limits", "leg_at_position", "seq_at_position",
]

MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_COMP_ID_ONBOARD_COMPUTER = 191
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
POSITION_YAW_MASK = 0b0000_1001_1111_1000  # use x, y, z and yaw (2552, as MAVSDK sends)
POSITION_MASK = POSITION_YAW_MASK | 0b0000_0100_0000_0000  # ignore yaw too
LINK_TIMING = Timing(timeout_s=1.0, retries=5, adaptive=True, min_timeout_s=0.05)


PROGRESS_PERIOD_WALL_S = 0.25  # a progress report at least this often (wall), a new one at every step
PROGRESS_HOLD_WALL_S = 3.0  # an upload holds the caught-up time back at most this long (wall)


MAX_EXTRAPOLATION_S = 3.0  # fleet seconds the clock runs on past the autopilot's latest time sample


def extrapolated_s(sample_s: float, sample_wall_s: float, wall_s: float, speed_factor: float,
                   cap_s: float = MAX_EXTRAPOLATION_S) -> float:
    """The fleet time now from the autopilot's latest ``SYSTEM_TIME`` (``sample_s``, read at
    ``sample_wall_s``): run on at ``speed_factor`` x wall time, but at most ``cap_s`` past the sample.
    A companion the machine starved reads its socket late: extrapolated without a bound, its first
    look at the clock after the stall jumps the whole stall x the speed factor ahead of its vehicle
    (the time never goes back, so its steps and the states it publishes would carry a time the
    telemetry it holds is seconds older than); the newer samples waiting in the socket move it on."""
    return sample_s + min(max(0.0, wall_s - sample_wall_s) * speed_factor, cap_s)


def caught_up_s(applied_s: float, job_fleet_s: float | None, job_wall_s: float | None, wall_s: float,
                hold_wall_s: float = PROGRESS_HOLD_WALL_S) -> float:
    """The fleet time the companion has caught up with: its latest step's commands applied
    (``applied_s``), or, while a path commanded at ``job_fleet_s`` is still on its way to the autopilot
    (the upload runs one round trip per item), that time: the vehicle still flies the old mission. An
    upload stuck longer than ``hold_wall_s`` wall seconds (resends on a lossy link) holds it no longer."""
    if job_fleet_s is None or job_wall_s is None or wall_s - job_wall_s > hold_wall_s:
        return applied_s
    return min(applied_s, job_fleet_s)


class LinkError(Exception):
    """The autopilot did not answer, or refused a start-up step."""


class AutopilotLink(Protocol):
    """The agent's autopilot, as the companion service drives it: :class:`MavlinkAutopilotLink` over
    MAVLink, ``companion.memory_link.MemoryAutopilotLink`` in the simulator. ``apply`` queues the agent's
    commands and ``poll`` carries them out (uploads, current item, modes, setpoints); ``paused``,
    ``pop_override`` and ``resume``: the operator in command (module docstring)."""

    @property
    def paused(self) -> bool: ...

    def poll(self, wait_s: float = 0.0) -> None: ...

    def own_state(self, t_s: float) -> OwnState | None: ...

    def apply(self, commands: Sequence[Command]) -> None: ...

    def fleet_time(self) -> float | None: ...

    def pop_override(self) -> str | None: ...

    def resume(self) -> None: ...


@dataclass(frozen=True)
class StartOptions:
    """The start-up sequence of :meth:`MavlinkAutopilotLink.start`."""

    timeout_s: float = 30.0  # wall seconds for each waiting step
    arm_tries: int = 10  # arming is retried while TEMPORARILY_REJECTED (pre-arm checks)
    min_rel_alt_m: float = 5.0  # airborne: IN_AIR, or this high above home
    site_hold_s: float = 1800.0  # fleet seconds a take-off may wait for a busy launch site (takeoff_gate)


# the modes an autopilot takes by itself after one the companion commanded (not the operator's doing)
FOLLOWS_OWN_MODE: dict[str, frozenset[str]] = {
    "AUTO.TAKEOFF": frozenset({"AUTO.LOITER"}),
    "AUTO.RTL": frozenset({"AUTO.LAND", "AUTO.LOITER"}),
    "AUTO.LAND": frozenset({"AUTO.LOITER"}),
}
AFTER_MISSION = frozenset({"AUTO.RTL", "AUTO.LAND", "AUTO.LOITER"})  # once the mission is complete
MIN_GRACE_WALL_S = 0.3  # an override is judged no sooner than this (wall) after it is seen

NAV_COMMANDS = frozenset({16, 17, 18, 19, 20, 21, 22, 31})  # waypoint, loiters, RTL, land, takeoff


def densify_lines(lines: Sequence[Line], spacing_m: float) -> list[Line]:
    """Curved lines (orbits, Dubins legs) as straight pieces of about ``spacing_m`` along their path, so
    the mission's waypoints follow the curve (an autopilot flies straight between waypoints)."""
    out: list[Line] = []
    for line in lines:
        if line.path_m is None or len(line.path_m) < 3 or line.length_m <= spacing_m:
            out.append(line)
            continue
        pts = np.asarray(line.path_m, dtype=float)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        n = max(2, math.ceil(s[-1] / spacing_m))
        at = np.linspace(0.0, s[-1], n + 1)
        q = np.stack([np.interp(at, s, pts[:, k]) for k in range(3)], axis=1)
        q[0], q[-1] = line.start_m, line.end_m
        for a, b in zip(q[:-1], q[1:], strict=True):
            d = b - a
            heading = math.atan2(float(d[1]), float(d[0]))
            out.append(Line(line.kind, line.task, (float(a[0]), float(a[1]), float(a[2])),
                            (float(b[0]), float(b[1]), float(b[2])), heading, heading))
    return out


def is_orbit(line: Line) -> bool:
    """A curved mapping line: a key target's orbit (an area's mapping lines are straight)."""
    if line.kind != "mapping" or line.path_m is None or len(line.path_m) < 3:
        return False
    pts = np.asarray(line.path_m, dtype=float)[:, :2]
    a, b = pts[0], pts[-1]
    ab = b - a
    n = float(np.hypot(ab[0], ab[1]))
    if n < 1e-9:
        return True
    off = np.abs(ab[0] * (pts[:, 1] - a[1]) - ab[1] * (pts[:, 0] - a[0])) / n
    return bool(off.max() > 1.0)


def first_seq_after_start(items: Sequence[MissionItem]) -> tuple[int, int]:
    """``(seq, nav_seq)``: the item to make current for a path flown from its first waypoint (the vehicle
    is there) -- the one right after it, maybe a DO item (camera on) -- and the navigation item the
    autopilot reports as current once it has run the DO items in between."""
    start = next((i for i, it in enumerate(items) if it.command == MavCmd.NAV_WAYPOINT), None)
    if start is None:
        return 0, 0
    seq = min(start + 1, len(items) - 1)
    nav = next((i for i in range(seq, len(items)) if items[i].command in NAV_COMMANDS), seq)
    return seq, nav


def seq_at_position(
    items: Sequence[MissionItem], origin: Origin, home_z_m: float, position_m: Sequence[float], *,
    reach_m: float = math.inf, margin_m: float = 0.0, last_leg: int | None = None,
    max_offset_m: float = math.inf, on_leg_m: float = 0.0,
) -> tuple[int, int]:
    """``(seq, nav_seq)`` as :func:`first_seq_after_start`, for a vehicle at ``position_m`` (scenario ENU)
    somewhere along the mission's waypoints: the leg (waypoint to waypoint) nearest to it horizontally,
    among the legs that start within ``reach_m`` of path from the first waypoint (how far it can have
    flown since the path was laid: a path crossing itself further on cannot capture it), is the one it
    flies; the item after that leg's first waypoint is made current. A leg with less than ``margin_m``
    of it left is taken as flown (the next one is current). Legs after ``last_leg`` (counted from 0 at
    the first waypoint) are not candidates: the vehicle is sent back rather than skip past there. A
    vehicle farther than ``max_offset_m`` from every candidate is not on the path: it flies it from its
    start (:func:`first_seq_after_start`). The *earliest* candidate leg within ``on_leg_m`` of the vehicle
    wins over a nearer later one: a vehicle in a turn between two mapping lines can be nearer to a line
    further on (lines closer than its turn diameter) than to the one it turns onto, and taking that
    one would leave the lines between unflown.

    An upload takes time (a few hundred round trips); the vehicle flies on meanwhile, so the item after
    the *first* waypoint can be well behind it when the upload is done -- turning back there is a loop.
    """
    wp_seq = [i for i, it in enumerate(items) if it.command == MavCmd.NAV_WAYPOINT]
    if len(wp_seq) < 2:
        return first_seq_after_start(items)
    pts = mission_waypoints_enu(items, origin, home_z_m)[:, :2]
    k = leg_at_position(pts, position_m, reach_m=reach_m, margin_m=margin_m, last_leg=last_leg,
                        max_offset_m=max_offset_m, on_leg_m=on_leg_m)
    if k is None:
        return first_seq_after_start(items)
    seq = wp_seq[k] + 1
    nav = next((i for i in range(seq, len(items)) if items[i].command in NAV_COMMANDS), seq)
    return seq, nav


def leg_at_position(
    pts_m: np.ndarray, position_m: Sequence[float], *, reach_m: float = math.inf, margin_m: float = 0.0,
    last_leg: int | None = None, max_offset_m: float = math.inf, on_leg_m: float = 0.0,
) -> int | None:
    """The leg (``pts_m[k]`` to ``pts_m[k + 1]``, horizontal) a vehicle at ``position_m`` flies on a path
    of waypoints, by the rules of :func:`seq_at_position` (which applies it to a mission's waypoints; the
    in-memory link, ``companion.memory_link``, to a path's); None: farther than ``max_offset_m`` from
    every candidate leg (the path is to be flown from its start)."""
    pts = np.asarray(pts_m, dtype=float)[:, :2]
    if len(pts) < 2:
        return None
    a, b = pts[:-1], pts[1:]
    seg = b - a
    length = np.linalg.norm(seg, axis=1)
    s0 = np.concatenate([[0.0], np.cumsum(length)[:-1]])
    cand = np.flatnonzero(s0 <= max(reach_m, 0.0))
    if last_leg is not None:
        cand = cand[cand <= max(last_leg, 0)]
    if len(cand) == 0:
        cand = np.array([0])
    x = np.asarray(position_m, dtype=float)[:2]
    den = np.where(length[cand] > 0, length[cand] ** 2, 1.0)
    t = np.clip(np.einsum("ij,ij->i", x - a[cand], seg[cand]) / den, 0.0, 1.0)
    d = np.linalg.norm(a[cand] + t[:, None] * seg[cand] - x, axis=1)
    # close to it and not flown to its end (a leg whose end the vehicle has just passed is close too)
    close = np.flatnonzero((d <= on_leg_m) & ((1.0 - t) * length[cand] > margin_m))
    j = int(close[0]) if len(close) else int(np.argmin(d))
    if float(d[j]) > max_offset_m:
        return None
    k = int(cand[j])
    if (1.0 - float(t[j])) * float(length[k]) <= margin_m and k + 1 < len(a) and (
            last_leg is None or k + 1 <= last_leg):
        k += 1
    return k


@dataclass(frozen=True)
class JoinLimits:
    """How :func:`leg_at_position` may place a vehicle on a path uploaded while it flew on."""

    reach_m: float
    margin_m: float
    max_offset_m: float
    on_leg_m: float


def join_limits(vehicle: Vehicle, first_line_m: float, elapsed_s: float, *, speed_m_s: float | None = None,
                speed_factor: float = 1.0) -> JoinLimits:
    """The limits for a path whose first line is ``first_line_m`` long, uploaded ``elapsed_s`` (fleet
    seconds) after it was commanded: the vehicle can be anywhere on the first line (the rest of the line
    being flown when the path was laid) or as far past its end as it can have flown since (plus the
    agent's step behind); a leg with less than a round trip's flight (a fixed wing: half a turn radius,
    where it switches to the next waypoint) left is taken as flown; the earliest leg within half a turn
    radius + 30 m wins over a nearer later one."""
    speed = speed_m_s or vehicle.speed_m_s
    flown_m = speed * (elapsed_s + 2.0)
    return JoinLimits(
        reach_m=float(first_line_m) + 1.3 * flown_m + 2.0 * vehicle.turn_radius_m,
        margin_m=max(speed * min(1.0, 0.02 * speed_factor),
                     0.5 * vehicle.turn_radius_m if vehicle.kind != "multirotor" else 2.0),
        max_offset_m=2.0 * vehicle.turn_radius_m + 50.0,
        on_leg_m=0.5 * vehicle.turn_radius_m + 30.0,
    )


@dataclass
class _PathJob:
    """A path to upload: the command, its items, failed tries so far, wall time it was commanded."""

    cmd: FollowPath
    items: tuple[MissionItem, ...]
    tries: int
    wall0: float
    fleet0: float | None = None  # fleet time it was commanded (None: no clock yet)


@dataclass
class _Launch:
    """Taking off again for a path uploaded on the ground (a relaunch): arm, take off, climb, mission."""

    revision: int
    alt_amsl_m: float
    need_rel_m: float
    state: str = "arm"
    cmd: CommandSender | None = None
    tries: int = 0
    not_before: float = -math.inf
    deadline: float = math.inf


# What the companion asks its autopilot to stream (Hz of the autopilot's clock; MAV_CMD_SET_MESSAGE_INTERVAL):
# position, velocity and attitude at 4 Hz are ample for an agent stepping once a second; the rest
# (heartbeat, status, landed state, mission progress, time) keep the autopilot's defaults. An autopilot's
# defaults are far higher (PX4's onboard link: tens of Hz), and with the mock at 40x every Hz costs the
# companion 40 decoded messages a wall second.
COMPANION_STREAM_RATES_HZ: dict[str, float] = {
    "GLOBAL_POSITION_INT": 4.0, "LOCAL_POSITION_NED": 4.0, "ATTITUDE": 4.0,
    "GPS_RAW_INT": 1.0, "VFR_HUD": 1.0,
}

class MavlinkAutopilotLink:
    """The agent's autopilot over one MAVLink link (see the module docstring)."""

    def __init__(
        self, link: UdpLink, vehicle: Vehicle, origin: Origin, *, target_system: int,
        target_component: int = 1, speed_factor: float = 1.0, speed_m_s: float | None = None,
        timing: Timing = LINK_TIMING, heartbeat_period_s: float = 1.0, setpoint_period_s: float = 0.05,
        options: MissionOptions | None = None, time_source: str = "unix", upload_tries: int = 5,
        curve_spacing_m: float | None = None, exchange_budget_s: float = 0.03,
        start_options: StartOptions | None = None, allow_relaunch: bool = True,
        override_grace_s: float = 2.5, progress_reports: bool = False,
        max_extrapolation_s: float = MAX_EXTRAPOLATION_S,
    ) -> None:
        if time_source not in ("unix", "boot"):
            raise ValueError(f"time_source must be 'unix' or 'boot', got {time_source!r}")
        if not (math.isfinite(speed_factor) and speed_factor > 0):
            raise ValueError(f"speed_factor must be > 0, got {speed_factor}")
        self.link = link
        self.vehicle = vehicle
        self.origin = origin
        self.target_system = int(target_system)
        self.target_component = int(target_component)
        self.speed_factor = float(speed_factor)
        self.speed_m_s = speed_m_s
        self.timing = timing
        self.heartbeat_period_s = heartbeat_period_s
        self.setpoint_period_s = setpoint_period_s
        self.options = options or MissionOptions()  # adaptive curve waypoints (common.mission)
        self.curve_spacing_m = (max(0.8 * vehicle.turn_radius_m, 25.0) if curve_spacing_m is None
                                else float(curve_spacing_m))
        self.time_source = time_source
        self.upload_tries = int(upload_tries)
        self.exchange_budget_s = float(exchange_budget_s)
        self.start_options = start_options or StartOptions()
        self.tracker = TelemetryTracker(self.target_system)
        self.stats: Counter[str] = Counter()
        self.log: list[tuple[float, str, str]] = []  # (wall, what, detail) of commands and their outcomes
        self._next_heartbeat = -math.inf
        self._pos_cache: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
        self._time_sample: tuple[float, float] | None = None  # (autopilot seconds, wall at receipt)
        self._last_fleet_t = -math.inf
        # progress reports (TIMESYNC requests whose ts1 is the fleet time this link has caught up with:
        # an accelerated mock paces its clock by them, sitl_mock.pacing); the latest apply's fleet time
        self.progress_reports = bool(progress_reports)
        self.max_extrapolation_s = float(max_extrapolation_s)
        self._applied_t: float | None = None
        self._next_report = -math.inf
        self._last_report: float | None = None
        # mission job: pending path, running machine, what was uploaded
        self._pending: _PathJob | None = None
        self._upload: tuple[MissionUploader, _PathJob] | None = None
        self._set_current: tuple[SetCurrent, int] | None = None  # machine, revision
        self._launch: _Launch | None = None
        self._uploaded: tuple[MissionItem, ...] | None = None
        # the areas whose mapping lines the autopilot's mission holds (None: not known, e.g. rejoined)
        self._mission_areas: frozenset[str] | None = None
        self._flown = False  # the vehicle has been airborne (a path uploaded on the ground relaunches it)
        self._last_path_rev = -1  # the newest FollowPath revision commanded
        self._returned_rev = -1  # a ReturnHome came after every path up to this revision
        self.path_revision: int | None = None  # revision of the path the autopilot now flies
        # modes and setpoints
        self._mode_wanted: str | None = None
        self._mode_cmd: tuple[CommandSender, str] | None = None
        self._resume_mission = False  # a FollowPath must switch back to AUTO.MISSION (after Hold/Offboard)
        self._setpoint: Setpoint | None = None
        self._next_setpoint = -math.inf
        self._extra: list[Machine] = []
        self._rtt: tuple[float, float] | None = None  # the link's round trip, kept from exchange to exchange
        # the operator in command (module docstring)
        self.allow_relaunch = bool(allow_relaunch)
        self.override_grace_s = float(override_grace_s)
        self.paused = False
        self._override: str | None = None  # the override's mode, until popped
        self._commanded_mode: str | None = None  # the mode this link last asked for
        self._last_mode: str | None = None
        self._suspect: tuple[str, str, float] | None = None  # (from, to, wall seen): judged after the grace
        # shared launch sites (module docstring): may the vehicle leave the ground now? None: always
        self.takeoff_gate: Callable[[], bool] | None = None
        self.on_poll: Callable[[], None] | None = None
        self._held_since: float | None = None  # wall time a take-off began to wait for the gate

    # ------------------------------------------------------------------------------ I/O
    @staticmethod
    def _wall() -> float:
        return time.monotonic()

    @property
    def telemetry(self) -> Telemetry:
        return self.tracker.value

    def _machines(self) -> list[Machine]:
        out: list[Machine] = []
        if self._upload is not None:
            out.append(self._upload[0])
        if self._set_current is not None:
            out.append(self._set_current[0])
        if self._mode_cmd is not None:
            out.append(self._mode_cmd[0])
        if self._launch is not None and self._launch.cmd is not None:
            out.append(self._launch.cmd)
        out.extend(self._extra)
        return out

    def _exchanging(self) -> bool:
        return bool(self._pending or self._upload or self._set_current or self._mode_cmd
                    or (self._launch is not None and self._launch.cmd is not None))

    def _send(self, msg: Msg) -> None:
        try:
            self.link.send(msg)
        except Exception:  # noqa: BLE001 - a bad field is our bug; counted, never fatal
            self.stats["send_errors"] += 1

    def poll(self, wait_s: float = 0.0) -> None:
        """Read (waiting at most ``wait_s`` wall seconds for the first datagram), feed telemetry and the
        protocol machines, resend what is due, heartbeat, stream setpoints. Never raises on input.

        While a protocol exchange runs (an upload is one round trip per item) it goes on reading and
        answering for up to ``max(wait_s, exchange_budget_s)`` wall seconds, so an upload does not
        advance by one item per service loop (an agent step can take longer than a round trip)."""
        start = self._wall()
        self._poll_once(wait_s)
        deadline = start + max(wait_s, self.exchange_budget_s)
        while self._exchanging():
            left = deadline - self._wall()
            if left <= 0:
                break
            self._poll_once(min(0.002, left))
        if self.on_poll is not None:
            try:
                self.on_poll()
            except Exception:  # noqa: BLE001 - the companion's hook must not stop the link
                self.stats["on_poll_errors"] += 1

    def site_clear(self) -> bool:
        """The take-off gate's answer (True without one); a wait that begins is noted once
        (``takeoff_held``), its end measured (``takeoff_hold_ms``, the longest)."""
        try:
            clear = self.takeoff_gate is None or bool(self.takeoff_gate())
        except Exception:  # noqa: BLE001 - a failing gate holds the vehicle (counted), never crashes
            self.stats["takeoff_gate_errors"] += 1
            clear = False
        now = self._wall()
        if not clear and self._held_since is None:
            self._held_since = now
            self.stats["takeoff_held"] += 1
            self._note("takeoff_held", "the launch site is not clear")
        elif clear and self._held_since is not None:
            held_ms = round(1e3 * (now - self._held_since) * self.speed_factor)
            self.stats["takeoff_hold_ms"] = max(self.stats["takeoff_hold_ms"], held_ms)
            self._note("takeoff_released", f"site clear after {held_ms / 1e3:.1f} s (fleet)")
            self._held_since = None
        return clear

    def _poll_once(self, wait_s: float) -> None:
        now = self._wall()
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + self.heartbeat_period_s
            self._send(Msg("HEARTBEAT", {
                "type": MAV_TYPE_ONBOARD_CONTROLLER, "autopilot": MAV_AUTOPILOT_INVALID, "base_mode": 0,
                "custom_mode": 0, "system_status": MAV_STATE_ACTIVE, "mavlink_version": 3}))
        try:
            msgs = self.link.receive(max(wait_s, 0.0))
        except Exception:  # noqa: BLE001
            self.stats["receive_errors"] += 1
            msgs = []
        now = self._wall()
        machines = self._machines()
        for msg in msgs:
            if msg.src_system != self.target_system:
                continue
            self.stats["received"] += 1
            try:
                if msg.name == "SYSTEM_TIME":
                    self._on_system_time(msg, now)
                self.tracker.feed(msg, now)
                for m in machines:
                    m.feed(msg, now)
            except Exception:  # noqa: BLE001 - malformed fields: counted and dropped
                self.stats["bad_messages"] += 1
        if not self._flown and self.airborne():
            self._flown = True
        self._watch_mode(now)
        self._step_jobs(now)
        for m in self._machines():
            seed = getattr(m, "seed_rtt", None)
            if seed is not None:
                if m.started_s is None:  # type: ignore[attr-defined]
                    seed(self._rtt)
                else:
                    self._rtt = m.rtt_estimate() or self._rtt  # type: ignore[attr-defined]
            for out in m.poll(now):
                self._send(out)
        self._stream_setpoint(now)
        self._report_progress(now)

    def caught_up(self, wall_s: float) -> float | None:
        """The fleet time this link has caught up with (:func:`caught_up_s`), None before a step."""
        if self._applied_t is None:
            return None
        job = self._pending or (self._upload[1] if self._upload is not None else None)
        return caught_up_s(self._applied_t, None if job is None else job.fleet0,
                           None if job is None else job.wall0, wall_s, PROGRESS_HOLD_WALL_S)

    def _report_progress(self, wall: float) -> None:
        """A TIMESYNC request with the caught-up fleet time as ``ts1`` (nanoseconds of the autopilot's
        clock), when it moves on and at least every :data:`PROGRESS_PERIOD_WALL_S`."""
        if not self.progress_reports:
            return
        t = self.caught_up(wall)
        if t is None or (t == self._last_report and wall < self._next_report):
            return
        self._last_report, self._next_report = t, wall + PROGRESS_PERIOD_WALL_S
        self._send(Msg("TIMESYNC", {"tc1": 0, "ts1": int(t * 1e9)}))
        self.stats["progress_reports"] += 1
        if self._time_sample is not None:
            late_ms = round(1e3 * max(0.0, self._time_sample[0] - t))
            self.stats["behind_ms_max"] = max(self.stats["behind_ms_max"], late_ms)

    def _on_system_time(self, msg: Msg, wall: float) -> None:
        if self.time_source == "unix":
            us = int(msg["time_unix_usec"])
            if us <= 0:
                return
            t = us / 1e6
        else:
            t = int(msg["time_boot_ms"]) / 1e3
        self._time_sample = (t, wall)

    def fleet_time(self) -> float | None:
        """The fleet's clock (seconds) from the autopilot, never going backwards; None before SYSTEM_TIME."""
        if self._time_sample is None:
            return None
        t, wall = self._time_sample
        est = extrapolated_s(t, wall, self._wall(), self.speed_factor, self.max_extrapolation_s)
        self._last_fleet_t = max(self._last_fleet_t, est)
        return self._last_fleet_t

    # ------------------------------------------------------------------------------ the operator in command
    def _own_mode_change(self, prev: str, mode: str) -> bool:
        """A change to ``mode`` from ``prev`` that is not the operator's (see the module docstring)."""
        if mode in ("AUTO.MISSION", self._commanded_mode) or self._launch is not None:
            return True
        if self._mode_cmd is not None and self._mode_cmd[1] == mode:
            return True
        if mode in FOLLOWS_OWN_MODE.get(prev, frozenset()):
            return True
        if prev == "OFFBOARD" and mode == "AUTO.LOITER" and self._setpoint is None:
            return True  # the offboard failsafe after the companion stopped its setpoints
        return (prev == "AUTO.MISSION" and mode in AFTER_MISSION
                and self.telemetry.mission_state is MissionState.COMPLETE)

    def _watch_mode(self, now: float) -> None:
        mode = self.telemetry.flight_mode
        prev, self._last_mode = self._last_mode, mode
        if self.paused:
            return
        if (prev is not None and mode != prev and self.airborne() and not self._own_mode_change(prev, mode)
                and (self._suspect is None or self._suspect[1] != mode)):
            self._suspect = (prev, mode, now)
        if self._suspect is None:
            return
        was, sus, seen = self._suspect
        if mode != sus or self._own_mode_change(was, mode):
            self._suspect = None  # gone again, or explained (the mission's completion arrived late)
        elif now - seen >= max(self.override_grace_s / self.speed_factor, MIN_GRACE_WALL_S):
            self._suspect = None
            self._pause(mode)

    def _pause(self, mode: str) -> None:
        self.paused = True
        self._override = mode
        self.stats["operator_overrides"] += 1
        self._note("operator_override", mode)
        self._pending = None
        self._upload = None
        self._set_current = None
        self._launch = None
        self._mode_cmd = None
        self._mode_wanted = None
        self._setpoint = None
        self._resume_mission = False

    def pop_override(self) -> str | None:
        """The mode of an operator's override since the last call (once), else None."""
        mode, self._override = self._override, None
        return mode

    def resume(self) -> None:
        """End a pause (a ground-station ``resume``): the agent's next path is flown again."""
        if not self.paused:
            return
        self.paused = False
        self._override = None
        self._suspect = None
        self._commanded_mode = self._last_mode
        self.stats["operator_resumes"] += 1
        self._note("operator_resume", self._last_mode or "")

    # ------------------------------------------------------------------------------ telemetry
    def position_enu(self) -> tuple[float, float, float] | None:
        tel = self.telemetry
        if tel.lat_deg is None or tel.lon_deg is None or tel.alt_amsl_m is None:
            return None
        key = (tel.lat_deg, tel.lon_deg, tel.alt_amsl_m)
        if self._pos_cache is None or self._pos_cache[0] != key:
            x, y, _ = geodetic_to_enu(tel.lat_deg, tel.lon_deg, tel.alt_amsl_m, self.origin)
            self._pos_cache = (key, (float(x), float(y), tel.alt_amsl_m - self.origin.alt_m))
        return self._pos_cache[1]

    def airborne(self) -> bool:
        tel = self.telemetry
        if tel.landed_state in (LandedState.IN_AIR, LandedState.TAKEOFF, LandedState.LANDING):
            return True
        if tel.landed_state == LandedState.ON_GROUND:
            return False
        return tel.rel_alt_m is not None and tel.rel_alt_m > 1.0

    def own_state(self, t_s: float) -> OwnState | None:
        """The vehicle's state in the scenario's ENU frame at fleet time ``t_s`` (None: no position yet)."""
        pos = self.position_enu()
        if pos is None:
            return None
        tel = self.telemetry
        heading = tel.heading_enu_rad
        vel = tel.velocity_enu_m_s
        speed = math.sqrt(sum(v * v for v in vel)) if vel is not None else 0.0
        battery = tel.battery_remaining
        return OwnState(
            t_s=float(t_s), position_m=pos,
            heading_rad=float(heading) if heading is not None else self.vehicle.start_heading_rad,
            pitch_rad=float(tel.pitch_rad) if tel.pitch_rad is not None else 0.0,
            speed_m_s=float(speed), battery_frac=1.0 if battery is None else float(battery),
            airborne=self.airborne(),
            mode=None if tel.flight_mode == "UNKNOWN" else tel.flight_mode, armed=bool(tel.armed),
        )

    # ------------------------------------------------------------------------------ commands
    def _note(self, what: str, detail: str = "") -> None:
        self.log.append((self._wall(), what, detail))
        if len(self.log) > 2000:
            del self.log[:1000]

    def mission_items(self, lines: Sequence[Line]) -> tuple[MissionItem, ...]:
        # orbits (curved mapping lines: a key target's close-in) as pieces of ``curve_spacing_m``, so they
        # are flown as orbits; every other curve gets common.mission's adaptive waypoints (far fewer items:
        # an upload is one round trip per item)
        out: list[Line] = []
        for ln in lines:
            if is_orbit(ln):
                out.extend(densify_lines([ln], self.curve_spacing_m))
            else:
                out.append(ln)
        return mission_from_lines(out, self.vehicle, self.origin,
                                  self.options, speed_m_s=self.speed_m_s)

    def apply(self, commands: Sequence[Command]) -> None:
        """Queue the agent's commands; the MAVLink exchanges run in the following :meth:`poll` calls.
        While :attr:`paused` (the operator in command) every command is dropped (counted)."""
        self._applied_t = self.fleet_time()
        if self.paused:
            self.stats["paused_dropped"] += len(commands)
            return
        for cmd in commands:
            try:
                self._apply_one(cmd)
            except Exception as exc:  # noqa: BLE001 - e.g. a path that cannot become a mission
                self.stats["command_errors"] += 1
                self._note("command_error", f"{type(cmd).__name__}: {exc}")

    def _apply_one(self, cmd: Command) -> None:
        self.stats[type(cmd).__name__] += 1
        if isinstance(cmd, FollowPath):
            items = self.mission_items(cmd.lines)
            if cmd.revision == 0 and self._uploaded is not None and missions_match(self._uploaded, items):
                self.path_revision = 0
                return
            if cmd.revision > 0 and self.airborne():
                # the item after the first waypoint is marked current: an autopilot that takes it (PX4)
                # flies on from there at once instead of restarting the mission
                seq, _ = first_seq_after_start(items)
                items = tuple(replace(it, current=1) if it.seq == seq else it for it in items)
            if self._pending is not None:
                self.stats["paths_superseded"] += 1
            self._pending = _PathJob(cmd, items, 0, self._wall(), self._applied_t)
            self._last_path_rev = max(self._last_path_rev, cmd.revision)
        elif isinstance(cmd, Setpoint):
            if self._setpoint is None:
                self._next_setpoint = -math.inf
            self._setpoint = cmd
            if self.telemetry.flight_mode != "OFFBOARD":
                self._want_mode("OFFBOARD")
            self._resume_mission = True
        elif isinstance(cmd, ReturnHome):
            self._setpoint = None
            self._resume_mission = False
            self._returned_rev = self._last_path_rev
            if self._pending is not None:  # commanded before the return: not to be flown
                self._pending = None
                self.stats["paths_after_return"] += 1
            self._want_mode("AUTO.LAND" if isinstance(cmd, Land) else "AUTO.RTL")
        elif isinstance(cmd, Hold):
            self._setpoint = None
            self._resume_mission = True
            self._want_mode("AUTO.LOITER")

    def _want_mode(self, mode: str) -> None:
        if not self.paused:
            self._mode_wanted = mode

    def _step_jobs(self, now: float) -> None:
        # mission upload -> set current -> (back to AUTO.MISSION)
        if self._upload is not None and self._upload[0].done:
            m, job = self._upload
            cmd, items = job.cmd, job.items
            self._upload = None
            res = m.result
            if res is not None and res.ok:
                self._uploaded = items
                had_areas = self._mission_areas
                self._mission_areas = _mapped_areas(cmd.lines)
                self.stats["uploads_ok"] += 1
                self.stats["upload_wall_ms_max"] = max(self.stats["upload_wall_ms_max"],
                                                       round(1e3 * (now - job.wall0)))
                self.stats["upload_resends"] += int(res.timeouts)
                self._note("upload_done", f"rev {cmd.revision}: {len(items)} items in "
                           f"{now - job.wall0:.2f} s wall ({res.elapsed_s:.2f} s exchanging), "
                           f"{res.timeouts} resends")
                if cmd.revision > 0 and self.airborne():
                    seq, nav = self._current_for(job, now, had_areas)
                    self._note("uploaded", f"rev {cmd.revision}, {len(items)} items, current {seq}")
                    self._set_current = (SetCurrentThrough(seq, nav, **self._kw()), cmd.revision)
                elif cmd.revision > 0 and self._flown and cmd.revision <= self._returned_rev:
                    self.stats["paths_after_return"] += 1
                    self._note("path_after_return", f"rev {cmd.revision}: uploaded on the ground after a "
                               "return, not flown")
                    self.path_revision = cmd.revision
                elif cmd.revision > 0 and self._flown and not self.allow_relaunch:
                    self.stats["relaunch_refused"] += 1
                    self._note("relaunch_refused", f"rev {cmd.revision}: on the ground, relaunch not allowed")
                    self.path_revision = cmd.revision
                elif cmd.revision > 0 and self._flown:
                    self._note("uploaded", f"rev {cmd.revision}, {len(items)} items, on the ground: take off")
                    self._begin_launch(cmd, now)
                else:
                    self._note("uploaded", f"rev {cmd.revision}, {len(items)} items")
                    self.path_revision = cmd.revision
                    if cmd.revision > 0:
                        self._after_path(cmd.revision)
            else:
                self.stats["upload_failures"] += 1
                self._note("upload_failed", f"rev {cmd.revision}: {res.status.value if res else '?'}")
                if self._pending is None and job.tries + 1 < self.upload_tries:
                    self._pending = _PathJob(cmd, items, job.tries + 1, job.wall0, job.fleet0)
        if self._set_current is not None and self._set_current[0].done:
            sc, rev = self._set_current
            self._set_current = None
            ok = sc.result is not None and sc.result.ok
            self.stats["set_current_ok" if ok else "set_current_failures"] += 1
            self.path_revision = rev
            self._after_path(rev)
        self._step_launch(now)
        if (self._upload is None and self._set_current is None and self._launch is None
                and self._pending is not None):
            job, self._pending = self._pending, None
            self._upload = (MissionUploader(job.items, **self._kw()), job)
        # flight modes, one command at a time, the newest wish wins
        if self._mode_cmd is not None and self._mode_cmd[0].done:
            c, mode = self._mode_cmd
            self._mode_cmd = None
            status = c.result.status if c.result is not None else CommandStatus.TIMEOUT
            self.stats["mode_ok" if status is CommandStatus.ACCEPTED else "mode_failures"] += 1
            self._note("mode", f"{mode}: {status.value}")
        if self._mode_cmd is None and self._mode_wanted is not None:
            mode, self._mode_wanted = self._mode_wanted, None
            if mode == "OFFBOARD" and self._setpoint is not None and self._next_setpoint == -math.inf:
                self._mode_wanted = mode  # a setpoint must be out first
            else:
                sender = CommandSender(MavCmd.DO_SET_MODE, set_mode_params(mode), **self._kw())
                self._mode_cmd = (sender, mode)
                self._commanded_mode = mode

    def _after_path(self, revision: int) -> None:
        """A new path (revision > 0) is installed: it is to be flown, so an airborne vehicle in any other
        mode (held, offboard, returning: a finished vehicle sent out again) switches to AUTO.MISSION --
        unless a ReturnHome was commanded after this path (commands take effect in order)."""
        if revision <= self._returned_rev:
            self.stats["paths_after_return"] += 1
            self._note("path_after_return", f"rev {revision}: installed after a return, not flown")
            return
        self._setpoint = None
        self._resume_mission = False
        if self.airborne() and self.telemetry.flight_mode != "AUTO.MISSION":
            self._want_mode("AUTO.MISSION")

    def _current_for(self, job: _PathJob, now: float,
                     had_areas: frozenset[str] | None = None) -> tuple[int, int]:
        """The item to make current once ``job`` is uploaded: where the vehicle is on it now
        (:func:`seq_at_position`; it flew on during the upload), never past its first orbit or the first
        line of an area the mission before it did not hold (``had_areas``, :meth:`_first_new_leg`)."""
        pos = self.position_enu()
        if pos is None:
            return first_seq_after_start(job.items)
        elapsed_s = (now - job.wall0) * self.speed_factor
        lim = join_limits(self.vehicle, float(job.cmd.lines[0].length_m), elapsed_s,
                          speed_m_s=self.speed_m_s, speed_factor=self.speed_factor)
        return seq_at_position(job.items, self.origin, self.vehicle.home_m[2], pos, reach_m=lim.reach_m,
                               margin_m=lim.margin_m, last_leg=self._first_new_leg(job, had_areas),
                               max_offset_m=lim.max_offset_m, on_leg_m=lim.on_leg_m)

    def _first_new_leg(self, job: _PathJob, had_areas: frozenset[str] | None) -> int | None:
        """The leg (as :func:`seq_at_position` counts them) that ends where the path's first orbit starts,
        or the first mapping line of an area the autopilot's mission before this upload did not hold
        (``had_areas``; None: not known), whichever comes first after the first line: a vehicle that flew
        past it during the upload is sent back to fly it. The old mission never had those lines, so the
        vehicle cannot have flown them meanwhile (a key target skipped is never measured, an area taken
        over is left unmapped; the agent's progress waits there)."""
        first = next((ln for ln in job.cmd.lines[1:] if is_orbit(ln) or (
            had_areas is not None and ln.kind == "mapping" and ln.task is not None
            and ln.task not in had_areas)), None)
        if first is None:
            return None
        wps = mission_waypoints_enu(job.items, self.origin, self.vehicle.home_m[2])
        if len(wps) < 2:
            return None
        d = np.linalg.norm(wps - np.asarray(first.start_m, dtype=float), axis=1)
        j = int(np.argmin(d))
        return j - 1 if d[j] < 1.0 and j >= 1 else None

    # ------------------------------------------------------------------------------ relaunch
    def _begin_launch(self, cmd: FollowPath, now: float) -> None:
        first = cmd.lines[0]
        rel = first.start_m[2] - self.vehicle.home_m[2]
        need = min(self.start_options.min_rel_alt_m, 0.5 * rel)
        self._launch = _Launch(cmd.revision, self.origin.alt_m + first.start_m[2], need)
        self._setpoint = None
        self._resume_mission = False

    def _step_launch(self, now: float) -> None:
        job = self._launch
        if job is None or (job.cmd is not None and not job.cmd.done):
            return
        status = None
        if job.cmd is not None:
            status = job.cmd.result.status if job.cmd.result is not None else CommandStatus.TIMEOUT
            job.cmd = None
        opt = self.start_options
        if job.state == "arm":
            if status is None:
                if now >= job.not_before and self.site_clear():
                    job.cmd = CommandSender(MavCmd.COMPONENT_ARM_DISARM, (1.0, 0.0), **self._kw())
                return
            if status is CommandStatus.ACCEPTED:
                job.state = "takeoff"
                job.cmd = CommandSender(MavCmd.NAV_TAKEOFF, (-1.0, 0.0, 0.0, math.nan, math.nan, math.nan,
                                                             job.alt_amsl_m), **self._kw())
                return
            if status is CommandStatus.TEMPORARILY_REJECTED and job.tries + 1 < opt.arm_tries:
                job.tries += 1
                job.not_before = now + 0.5
                return
            return self._end_launch(f"arm: {status.value}")
        if job.state == "takeoff":
            if status is not CommandStatus.ACCEPTED:
                return self._end_launch(f"takeoff: {status.value if status else '?'}")
            job.state = "climb"
            job.deadline = now + opt.timeout_s
            return
        if job.state == "climb":
            tel = self.telemetry
            high = tel.rel_alt_m is not None and tel.rel_alt_m >= job.need_rel_m
            if tel.landed_state is LandedState.IN_AIR or high:
                self._want_mode("AUTO.MISSION")
                return self._end_launch("")
            if now > job.deadline:
                return self._end_launch(f"not airborne within {opt.timeout_s:g} s")

    def _end_launch(self, error: str) -> None:
        job = self._launch
        self._launch = None
        if job is None:
            return
        self.stats["launch_failures" if error else "launches"] += 1
        self._note("launch_failed" if error else "launched", error or f"rev {job.revision}")
        self.path_revision = job.revision

    def _stream_setpoint(self, now: float) -> None:
        sp = self._setpoint
        if sp is None or now < self._next_setpoint:
            return
        self._next_setpoint = now + self.setpoint_period_s
        x, y, z = sp.position_m
        if not all(math.isfinite(v) for v in (x, y, z)):
            self.stats["bad_setpoints"] += 1
            return
        lat, lon, _ = enu_to_geodetic(x, y, z, self.origin)
        yaw = math.nan if sp.heading_rad is None else math.pi / 2.0 - sp.heading_rad  # ENU heading -> NED yaw
        self._send(Msg("SET_POSITION_TARGET_GLOBAL_INT", {
            "time_boot_ms": 0, "target_system": self.target_system, "target_component": self.target_component,
            "coordinate_frame": MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            "type_mask": POSITION_MASK if sp.heading_rad is None else POSITION_YAW_MASK,
            "lat_int": round(float(lat) * 1e7), "lon_int": round(float(lon) * 1e7),
            "alt": float(z - self.vehicle.home_m[2]), "vx": 0.0, "vy": 0.0, "vz": 0.0,
            "afx": 0.0, "afy": 0.0, "afz": 0.0, "yaw": 0.0 if math.isnan(yaw) else yaw, "yaw_rate": 0.0,
        }))
        self.stats["setpoints_sent"] += 1

    def _kw(self) -> dict[str, Any]:
        return {"target_system": self.target_system, "target_component": self.target_component,
                "timing": self.timing, "own_system": self.link.system_id}

    @property
    def busy(self) -> bool:
        """A path or mode change is still being sent."""
        return bool(self._pending or self._upload or self._set_current or self._mode_cmd or self._mode_wanted
                    or self._launch)

    # ------------------------------------------------------------------------------ start-up (blocking)
    def _run(self, machine: Machine, limit_s: float) -> None:
        self._extra.append(machine)
        deadline = self._wall() + limit_s
        try:
            while not machine.done and self._wall() < deadline:
                self.poll(0.005)
        finally:
            self._extra.remove(machine)
            self.poll(0.0)

    def wait_heartbeat(self, timeout_s: float = 30.0) -> None:
        """Block until the autopilot's heartbeat (and a position) arrived; :class:`LinkError` otherwise."""
        deadline = self._wall() + timeout_s
        while self._wall() < deadline:
            self.poll(0.02)
            if self.telemetry.last_heartbeat_s is not None and self.position_enu() is not None:
                return
        raise LinkError(f"no heartbeat with a position from system {self.target_system} "
                        f"on {self.link.spec} within {timeout_s:g} s")

    def command(self, command: int, params: Sequence[float], limit_s: float = 10.0) -> CommandStatus:
        m = CommandSender(command, params, **self._kw())
        self._run(m, limit_s)
        return m.result.status if m.result is not None else CommandStatus.TIMEOUT

    def set_stream_rates(self, rates_hz: Mapping[str, float] | None = None,
                         limit_s: float = 5.0) -> dict[str, CommandStatus]:
        """Ask the autopilot to stream each message at its rate (Hz; 0 = off, MAVLink interval -1), one
        ``MAV_CMD_SET_MESSAGE_INTERVAL`` each; ``{name: result}``. A refusal is not an error: the
        autopilot keeps its own rate (counted in ``stats["stream_rate_refused"]``)."""
        out: dict[str, CommandStatus] = {}
        for name, hz in (COMPANION_STREAM_RATES_HZ if rates_hz is None else rates_hz).items():
            if name not in MESSAGE_IDS:
                raise ValueError(f"stream rate: unknown message {name!r} (known: {sorted(MESSAGE_IDS)})")
            if not (math.isfinite(hz) and hz >= 0.0):
                raise ValueError(f"stream rate of {name}: must be >= 0 Hz, got {hz}")
            interval_us = -1.0 if hz == 0.0 else 1e6 / hz
            status = self.command(MavCmd.SET_MESSAGE_INTERVAL, (float(MESSAGE_IDS[name]), interval_us),
                                  limit_s)
            out[name] = status
            self.stats["stream_rate_set" if status is CommandStatus.ACCEPTED else "stream_rate_refused"] += 1
        return out

    def upload(self, items: Sequence[MissionItem], limit_s: float = 30.0) -> None:
        m = MissionUploader(items, **self._kw())
        self._run(m, limit_s)
        if m.result is None or not m.result.ok:
            raise LinkError(f"mission upload failed: {m.result.status.value if m.result else 'timeout'}")
        self._uploaded = tuple(items)
        self.path_revision = 0

    def _start_areas(self, lines: Sequence[Line]) -> None:
        self._mission_areas = _mapped_areas(lines)

    def start(self, lines: Sequence[Line], options: StartOptions | None = None, *,
              takeoff_at_s: float | None = None) -> float:
        """Upload ``lines`` as the mission, arm, take off to the first line's altitude, wait until
        airborne, then AUTO.MISSION (like ``comap-gcs upload --start``). With ``takeoff_at_s`` (fleet
        time, :meth:`fleet_time`; a launch slot of ``common.launch``) the vehicle stays on the ground,
        disarmed, with the mission uploaded, until then. Blocking; :class:`LinkError`. Returns how late
        the take-off was for its slot (fleet seconds, 0 on time or without a slot)."""
        opt = options or StartOptions()
        self.upload(self.mission_items(lines), opt.timeout_s)
        self._start_areas(lines)
        late_s = 0.0
        if takeoff_at_s is not None:
            late_s = self.wait_until(takeoff_at_s)
            self.stats["launch_late_ms"] = round(1e3 * late_s)
            self._note("launch_slot", f"fleet time {takeoff_at_s:.1f}, late {late_s:.1f} s")
        deadline = self._wall() + opt.site_hold_s / self.speed_factor
        while not self.site_clear():  # a shared site still busy (a late start): wait on the ground
            if self._wall() > deadline:
                raise LinkError(f"the launch site was not clear within {opt.site_hold_s:g} s (fleet)")
            self.poll(0.02)
        for attempt in range(opt.arm_tries):
            status = self.command(MavCmd.COMPONENT_ARM_DISARM, (1.0, 0.0))
            if status is CommandStatus.ACCEPTED:
                break
            if status is not CommandStatus.TEMPORARILY_REJECTED or attempt == opt.arm_tries - 1:
                raise LinkError(f"arm: {status.value}")
            self._run(_Sleep(self._wall() + 0.5), 1.0)
        alt_amsl = self.origin.alt_m + lines[0].start_m[2]
        self._commanded_mode = "AUTO.TAKEOFF"
        status = self.command(MavCmd.NAV_TAKEOFF, (-1.0, 0.0, 0.0, math.nan, math.nan, math.nan, alt_amsl))
        if status is not CommandStatus.ACCEPTED:
            raise LinkError(f"takeoff: {status.value}")
        rel = lines[0].start_m[2] - self.vehicle.home_m[2]
        need = min(opt.min_rel_alt_m, 0.5 * rel)
        deadline = self._wall() + opt.timeout_s
        while True:
            self.poll(0.02)
            tel = self.telemetry
            high = tel.rel_alt_m is not None and tel.rel_alt_m >= need
            if tel.landed_state is LandedState.IN_AIR or high:
                break
            if self._wall() > deadline:
                raise LinkError(f"not airborne within {opt.timeout_s:g} s")
        status = self.command(MavCmd.DO_SET_MODE, set_mode_params("AUTO.MISSION"))
        if status is not CommandStatus.ACCEPTED:
            raise LinkError(f"AUTO.MISSION: {status.value}")
        return late_s

    def wait_until(self, fleet_t_s: float) -> float:
        """Poll (heartbeat, telemetry) until the fleet clock reads ``fleet_t_s`` (the autopilot's, else
        this machine's Unix time); returns how far past it the clock already was (0 if it waited)."""
        def clock() -> float:
            t = self.fleet_time()
            return time.time() if t is None else t

        late = clock() - fleet_t_s
        while clock() < fleet_t_s:
            self.poll(min(0.05, max((fleet_t_s - clock()) / self.speed_factor, 0.0)))
        return max(late, 0.0)

    def close(self) -> None:
        self.link.close()


def _mapped_areas(lines: Sequence[Line]) -> frozenset[str]:
    """The areas whose mapping lines ``lines`` hold."""
    return frozenset(ln.task for ln in lines if ln.kind == "mapping" and ln.task is not None)


class _Sleep:
    """A machine that is done at a wall time (lets :meth:`MavlinkAutopilotLink._run` wait while polling)."""

    def __init__(self, until: float) -> None:
        self.until = until
        self.done = False

    def poll(self, now: float) -> list[Msg]:
        self.done = now >= self.until
        return []

    def feed(self, msg: Msg, now: float) -> None:
        return None
