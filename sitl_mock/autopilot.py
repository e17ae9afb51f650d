"""A PX4-flavoured MAVLink 2 face for one :class:`~sitl_mock.vehicle.VehicleSim`. No sockets.

:class:`Autopilot` takes decoded pymavlink messages (``handle(msg, link_t_s)``) and returns the
replies; ``outgoing(link_t_s)`` returns what is due after a simulation step (telemetry streams on
simulated time, event messages, mission-protocol retries); ``encode(msg)`` frames one message with
this vehicle's system id, component id 1 and, with a key, a MAVLink 2 signature. The UDP plumbing
and the clock are in :mod:`sitl_mock.server`.

Emulated as PX4 does (INTEROP.md): heartbeat ``autopilot`` 12 with PX4 custom modes, the telemetry
MAVSDK expects, COMMAND_ACK targeted at the requester, PX4's bytewise INT32 parameter encoding, the
mission protocol (:mod:`sitl_mock.mission_server`) and offboard setpoints. MAVLink FTP requests get
a NAK at once (the mock has no files), as a PX4 without the requested file answers.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from common.mavproto import MESSAGE_IDS, FtpPayload, ftp_reply_without_files  # noqa: E402
from common.types import Origin, Vec3, Vehicle  # noqa: E402
from sitl_mock import params as P  # noqa: E402
from sitl_mock.geo import LocalFrame  # noqa: E402
from sitl_mock.mission_server import (  # noqa: E402
    ACCEPTED,
    GLOBAL_FRAMES,
    MAX_ITEM_ALT_M,
    TYPE_FENCE,
    TYPE_MISSION,
    TYPE_RALLY,
    MissionServer,
    RawItem,
)
from sitl_mock.vehicle import (  # noqa: E402
    NAV_COMMANDS,
    NAV_LAND,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    Event,
    Mode,
    NavItem,
    Result,
    Setpoint,
    VehicleSim,
)

AUTOPILOT_PX4 = 12
MAV_TYPE_FIXED_WING = 1
MAV_TYPE_QUADROTOR = 2
MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
COMPANION_COMPONENTS = range(191, 195)
CUSTOM_MODE_ENABLED = 1
SAFETY_ARMED = 128
FORCE_MAGIC = 21196

# PX4 main / sub modes
PX4_MAIN_AUTO, PX4_MAIN_OFFBOARD = 4, 6
PX4_SUB = {Mode.TAKEOFF: 2, Mode.HOLD: 3, Mode.MISSION: 4, Mode.RTL: 5, Mode.LAND: 6}
MODE_OF_SUB = {v: k for k, v in PX4_SUB.items()}

# MAV_CMD
CMD_NAV_RETURN_TO_LAUNCH = 20
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_DO_SET_MODE = 176
CMD_DO_CHANGE_SPEED = 178
CMD_DO_SET_HOME = 179
CMD_DO_REPOSITION = 192
CMD_DO_PAUSE_CONTINUE = 193
CMD_DO_SET_CAM_TRIGG_DIST = 206
CMD_DO_SET_MISSION_CURRENT = 224
CMD_MISSION_START = 300
CMD_COMPONENT_ARM_DISARM = 400
CMD_GET_HOME_POSITION = 410
CMD_SET_MESSAGE_INTERVAL = 511
CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520

CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # "PX4 1.15.0, official"

# sensors reported present, enabled and healthy in SYS_STATUS (MAV_SYS_STATUS_SENSOR)
SENSORS = (1 | 2 | 4 | 8 | 32 | 0x200000 | 0x2000000 | 0x10000000) | 0x8000 | 0x4000 | 0x1000
# gyro, accel, mag, abs pressure, GPS, AHRS, battery, prearm check; motor outputs, xy/z position control

DEFAULT_RATES_HZ: Mapping[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "GPS_RAW_INT": 2.0,
    "GLOBAL_POSITION_INT": 10.0,
    "LOCAL_POSITION_NED": 10.0,
    "ATTITUDE": 10.0,
    "BATTERY_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
    "MISSION_CURRENT": 1.0,
    "HOME_POSITION": 0.5,
    "SYSTEM_TIME": 1.0,
    "VFR_HUD": 2.0,
}
NAME_OF_ID = {v: k for k, v in MESSAGE_IDS.items()}

TYPE_MASK_POS = 0b111
TYPE_MASK_VEL = 0b111000
TYPE_MASK_YAW = 1 << 10


def px4_custom_mode(mode: Mode) -> int:
    if mode == Mode.OFFBOARD:
        return PX4_MAIN_OFFBOARD << 16
    return (PX4_MAIN_AUTO << 16) | (PX4_SUB[mode] << 24)


def _int(x: float, default: int = 0) -> int:
    """An integer from a command parameter (NaN, inf or junk -> ``default``)."""
    try:
        return int(x) if math.isfinite(x) else default
    except (TypeError, ValueError, OverflowError):
        return default


def _finite(x: float) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


FLT_MIN = 1.1754943508222875e-38  # the smallest normal float32: anything nearer 0 (not 0) is a denormal
MAX_COMMAND_SPEED_M_S = 1000.0  # DO_CHANGE_SPEED / DO_REPOSITION speeds beyond this are refused
MAX_TAKEOFF_ALT_M = 10_000.0  # NAV_TAKEOFF altitude above home
MAX_SETPOINT_OFFSET_M = 1e6  # offboard position setpoints farther than this from home are dropped
MAX_SETPOINT_SPEED_M_S = 1000.0  # offboard velocity setpoints faster than this are dropped
MAX_STREAM_RATE_HZ = 100.0  # SET_MESSAGE_INTERVAL: a shorter interval is served at this rate
POSITIONAL_COMMANDS = frozenset({CMD_NAV_TAKEOFF, CMD_NAV_LAND, CMD_DO_REPOSITION, CMD_DO_SET_HOME})
HANDLED_COMMANDS = frozenset({
    CMD_NAV_RETURN_TO_LAUNCH, CMD_NAV_LAND, CMD_NAV_TAKEOFF, CMD_DO_SET_MODE, CMD_DO_CHANGE_SPEED,
    CMD_DO_SET_HOME, CMD_DO_REPOSITION, CMD_DO_PAUSE_CONTINUE, CMD_DO_SET_CAM_TRIGG_DIST,
    CMD_DO_SET_MISSION_CURRENT, CMD_MISSION_START, CMD_COMPONENT_ARM_DISARM, CMD_GET_HOME_POSITION,
    CMD_SET_MESSAGE_INTERVAL, CMD_REQUEST_MESSAGE, CMD_REQUEST_AUTOPILOT_CAPABILITIES,
})


def _denormal(x: float) -> bool:
    return x != 0.0 and math.isfinite(x) and abs(x) < FLT_MIN


def _hostile(x: float) -> bool:
    """Infinite or denormal: never a meaningful command value (NaN is MAVLink's "unset", allowed)."""
    return math.isinf(x) or _denormal(x)


def command_values_ok(cmd: int, p: list[float], lat: float, lon: float, alt: float) -> bool:
    """PX4-style value checks before a handled command acts: no infinite or denormal parameter, a
    latitude / longitude in range where the command takes a position, and each command's own
    ranges. ``False``: MAV_RESULT_DENIED, nothing changed."""
    if any(_hostile(x) for x in (*p, lat, lon, alt)):
        return False
    lat_bad = _finite(lat) and not -90.0 <= lat <= 90.0
    lon_bad = _finite(lon) and not -180.0 <= lon <= 180.0
    alt_bad = _finite(alt) and abs(alt) > MAX_ITEM_ALT_M  # as a mission item's (8.9e36 m: no int32 mm)
    if cmd in POSITIONAL_COMMANDS and (lat_bad or lon_bad or alt_bad):
        return False
    p0, p1 = p[0], p[1]
    if cmd in (CMD_COMPONENT_ARM_DISARM, CMD_DO_PAUSE_CONTINUE):
        return p0 in (0.0, 1.0)
    if cmd == CMD_DO_CHANGE_SPEED:
        return _finite(p1) and (p1 in (-1.0, -2.0) or 0.0 <= p1 <= MAX_COMMAND_SPEED_M_S)
    if cmd == CMD_DO_REPOSITION:
        return not _finite(p0) or p0 == -1.0 or 0.0 <= p0 <= MAX_COMMAND_SPEED_M_S
    if cmd == CMD_DO_SET_CAM_TRIGG_DIST:
        return _finite(p0) and p0 >= 0.0
    if cmd in (CMD_DO_SET_MISSION_CURRENT, CMD_MISSION_START):
        return not _finite(p0) or p0 >= 0.0
    if cmd == CMD_SET_MESSAGE_INTERVAL:
        return _finite(p1) and p1 >= -1.0
    return True


@dataclass
class Counters:
    received: int = 0
    handled: int = 0
    ignored: int = 0  # valid MAVLink we do not act on (or not addressed to us)
    unknown_commands: int = 0
    rejected_commands: int = 0
    bad_params: int = 0
    ftp_replies: int = 0  # MAVLink FTP requests answered (there are no files: NAKs, see _ftp)


class Autopilot:
    """The MAVLink side of one simulated vehicle (see the module docstring).

    ``system_id``: 1..N. ``origin``: WGS84 of the local frame. ``param_overrides``: initial values
    by PX4 name. ``signing_key``: 32 bytes to sign what it sends (checking what arrives is done by
    the receiving parser, :mod:`sitl_mock.server`); ``signing_timestamp``: the least timestamp of
    the next signed frame (its clock, or a newer timestamp it accepted), as MAVLink 2 asks.
    ``epoch_unix_s``: Unix time of boot, so SYSTEM_TIME reads ``epoch + simulated time``.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        system_id: int,
        origin: Origin | None = None,
        param_overrides: Mapping[str, float] | None = None,
        signing_key: bytes | None = None,
        epoch_unix_s: float = 0.0,
        record_track: bool = False,
        signing_timestamp: Callable[[], int] | None = None,
    ) -> None:
        if not 1 <= system_id <= 254:
            raise ValueError(f"system id must be in 1..254, got {system_id}")
        self.system_id = system_id
        self.component_id = 1
        origin = origin if origin is not None else Origin()
        self.frame = LocalFrame(origin)
        self.origin = origin
        self.epoch_unix_s = epoch_unix_s
        overrides: dict[str, float] = {
            "MAV_SYS_ID": system_id,
            "MAV_TYPE": MAV_TYPE_QUADROTOR if vehicle.kind == "multirotor" else MAV_TYPE_FIXED_WING,
        }
        overrides.update(param_overrides or {})
        self.params = P.ParamTable(overrides)
        self.sim = VehicleSim(vehicle, self.params, record_track=record_track)
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=self.component_id)
        self.mav.robust_parsing = True
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = signing_timestamp() if signing_timestamp else 0
        self._signing_timestamp = signing_timestamp if signing_key is not None else None
        self.missions: dict[int, list[RawItem]] = {TYPE_MISSION: [], TYPE_FENCE: [], TYPE_RALLY: []}
        self.mission_server = MissionServer(self)
        self.rates_hz: dict[str, float] = dict(DEFAULT_RATES_HZ)
        self._next_due: dict[str, float] = dict.fromkeys(self.rates_hz, 0.0)
        self.counters = Counters()
        self._home_amsl_m = origin.alt_m + self.sim.home_m[2]
        self._last_heartbeat_s = -math.inf

    # ------------------------------------------------------------------ frames
    @property
    def vehicle_id(self) -> str:
        return self.sim.vehicle.id

    def to_global(self, p: Vec3) -> tuple[float, float, float]:
        """Local ENU -> ``(lat_deg, lon_deg, alt_amsl_m)`` (z is height above the origin's altitude)."""
        lat, lon, _ = self.frame.to_geodetic(p[0], p[1], p[2])
        return lat, lon, self.origin.alt_m + p[2]

    def to_local(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> Vec3:
        x, y, _ = self.frame.to_enu(lat_deg, lon_deg, alt_amsl_m)
        return (x, y, alt_amsl_m - self.origin.alt_m)

    def _alt_amsl(self, frame: int, alt: float) -> float:
        """Altitude of a global-frame item or command, AMSL."""
        if frame in (0, 5):
            return alt
        return self._home_amsl_m + alt  # 3/6 relative to home; 10/11 terrain (flat ground at home)

    def nav_item(self, it: RawItem) -> NavItem:
        """A mission item in the local frame (0/0 lat/lon on take-off, land and RTL: where the vehicle is)."""
        pos: Vec3 | None = None
        if it.command in NAV_COMMANDS and it.frame in GLOBAL_FRAMES:
            no_xy = (it.x == 0 and it.y == 0) and it.command in (NAV_TAKEOFF, NAV_LAND, NAV_RETURN_TO_LAUNCH)
            if it.command != NAV_RETURN_TO_LAUNCH:
                if no_xy:
                    x, y, _ = self.sim.position_m
                    pos = (
                        (x, y, self._alt_amsl(it.frame, it.z) - self.origin.alt_m)
                        if it.command == NAV_TAKEOFF
                        else None
                    )
                else:
                    pos = self.to_local(it.x / 1e7, it.y / 1e7, self._alt_amsl(it.frame, it.z))
        return NavItem(it.command, pos, it.param1, it.param2, it.param3, it.param4, bool(it.autocontinue))

    # ------------------------------------------------------------------ MissionStore
    def items(self, mission_type: int) -> list[RawItem]:
        return list(self.missions.get(mission_type, []))

    def install(self, mission_type: int, items: list[RawItem]) -> int:
        self.missions[mission_type] = list(items)
        if mission_type == TYPE_MISSION:
            current = next((i for i, it in enumerate(items) if it.current), None)
            self.sim.set_mission([self.nav_item(it) for it in items], current)
        return ACCEPTED

    def clear(self, mission_type: int) -> None:
        self.install(mission_type, [])

    def set_current(self, seq: int) -> bool:
        return self.sim.set_current(seq)

    def current(self) -> tuple[int, int, int, int]:
        sim = self.sim
        total = len(sim.mission)
        mode = 0 if not total else (1 if sim.mode == Mode.MISSION else 2)
        return (min(sim.current_seq, max(total - 1, 0)), total, int(sim.mission_state()), mode)

    # ------------------------------------------------------------------ encoding
    def encode(self, msg: Any) -> bytes:
        if self._signing_timestamp is not None:  # never behind the clock (a receiver refuses stale frames)
            self.mav.signing.timestamp = max(self.mav.signing.timestamp, self._signing_timestamp())
        return bytes(msg.pack(self.mav))

    # ------------------------------------------------------------------ input
    def addressed_to_me(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", None)
        if ts is not None and ts not in (0, self.system_id):
            return False
        tc = getattr(msg, "target_component", None)
        return tc is None or tc in (0, self.component_id)

    def handle(self, msg: Any, link_t_s: float) -> list[Any]:
        """React to one decoded message; returns the replies."""
        self.counters.received += 1
        name = msg.get_type()
        if name == "HEARTBEAT":
            if msg.type == MAV_TYPE_GCS:
                self.sim.note_gcs(link_t_s)
            elif msg.type == MAV_TYPE_ONBOARD_CONTROLLER or msg.get_srcComponent() in COMPANION_COMPONENTS:
                self.sim.note_companion(link_t_s)
            return []
        if name == "TIMESYNC":  # as PX4: a request (tc1 = 0) is answered with our time, ts1 echoed
            if int(msg.tc1) != 0:
                return []
            return [mavlink.MAVLink_timesync_message(int(self.sim.time_s * 1e9), int(msg.ts1))]
        if not self.addressed_to_me(msg):
            self.counters.ignored += 1
            return []
        self.counters.handled += 1
        if name.startswith("MISSION_"):
            out = self.mission_server.feed(msg, link_t_s)
            return out + self.event_messages()
        if name in ("COMMAND_LONG", "COMMAND_INT"):
            return self._command(msg, link_t_s)
        if name.startswith("PARAM_"):
            return self._param(msg)
        if name == "SET_POSITION_TARGET_LOCAL_NED":
            self._setpoint_local(msg, link_t_s)
            return []
        if name == "SET_POSITION_TARGET_GLOBAL_INT":
            self._setpoint_global(msg, link_t_s)
            return []
        if name == "FILE_TRANSFER_PROTOCOL":
            return self._ftp(msg)
        self.counters.handled -= 1
        self.counters.ignored += 1
        return []

    def _ack(self, msg: Any, command: int, result: int) -> Any:
        return mavlink.MAVLink_command_ack_message(
            command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )

    def _command(self, msg: Any, link_t_s: float) -> list[Any]:
        cmd = int(msg.command)
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        is_int = msg.get_type() == "COMMAND_INT"
        if is_int:
            frame = int(msg.frame)
            lat = msg.x / 1e7 if msg.x != 0 or msg.y != 0 else math.nan
            lon = msg.y / 1e7 if msg.x != 0 or msg.y != 0 else math.nan
            alt = float(msg.z)
        else:
            frame = 0
            lat, lon, alt = float(msg.param5), float(msg.param6), float(msg.param7)
        extra: list[Any] = []
        if cmd in HANDLED_COMMANDS and not command_values_ok(cmd, p, lat, lon, alt):
            self.counters.rejected_commands += 1
            return [self._ack(msg, cmd, Result.DENIED)]
        result = self._dispatch(cmd, p, frame, lat, lon, alt, extra, link_t_s)
        if result is None:
            self.counters.unknown_commands += 1
            result = Result.UNSUPPORTED
        elif result != Result.ACCEPTED:
            self.counters.rejected_commands += 1
        return [self._ack(msg, cmd, result), *extra, *self.event_messages()]

    def _target_local(self, frame: int, lat: float, lon: float, alt: float) -> Vec3:
        x, y, z = self.sim.position_m
        if _finite(lat) and _finite(lon):
            x, y, _ = self.to_local(lat, lon, self._home_amsl_m)
        if _finite(alt):
            z = self._alt_amsl(frame, alt) - self.origin.alt_m
        return (x, y, z)

    def _dispatch(
        self,
        cmd: int,
        p: list[float],
        frame: int,
        lat: float,
        lon: float,
        alt: float,
        extra: list[Any],
        link_t_s: float,
    ) -> Result | None:
        sim = self.sim
        if cmd == CMD_COMPONENT_ARM_DISARM:
            force = _int(p[1]) == FORCE_MAGIC
            return sim.arm(force) if _finite(p[0]) and p[0] >= 0.5 else sim.disarm(force)
        if cmd == CMD_NAV_TAKEOFF:
            rel = self._alt_amsl(frame if frame else 0, alt) - self._home_amsl_m if _finite(alt) else None
            if rel is not None and not 0.0 < rel <= MAX_TAKEOFF_ALT_M:
                return Result.DENIED
            return sim.takeoff(rel)
        if cmd == CMD_NAV_LAND:
            return sim.land()
        if cmd == CMD_NAV_RETURN_TO_LAUNCH:
            return sim.return_to_launch()
        if cmd == CMD_DO_SET_MODE:
            if not _int(p[0]) & CUSTOM_MODE_ENABLED:
                return Result.DENIED
            main, sub = _int(p[1]), _int(p[2])
            if main == PX4_MAIN_OFFBOARD:
                sim._last_link_t = max(sim._last_link_t, link_t_s)
                return sim.set_mode(Mode.OFFBOARD)
            if main == PX4_MAIN_AUTO and sub in MODE_OF_SUB:
                return sim.set_mode(MODE_OF_SUB[sub])
            return Result.DENIED
        if cmd == CMD_MISSION_START:
            first = _int(p[0]) if _finite(p[0]) and p[0] > 0 else None
            return sim.start_mission(first)
        if cmd == CMD_DO_REPOSITION:
            target = self._target_local(frame, lat, lon, alt)
            speed = p[0] if _finite(p[0]) and p[0] > 0 else None
            radius = p[2] if _finite(p[2]) and p[2] != 0 else None
            return sim.reposition(target, speed, radius)
        if cmd == CMD_DO_CHANGE_SPEED:
            return sim.set_speed(p[1] if _finite(p[1]) and p[1] > 0 else -1.0)
        if cmd == CMD_DO_SET_CAM_TRIGG_DIST:
            ok = sim.set_camera_trigger_distance(p[0], trigger_now=_finite(p[2]) and p[2] >= 1)
            return Result.ACCEPTED if ok else Result.DENIED
        if cmd == CMD_DO_SET_MISSION_CURRENT:
            ok = sim.set_current(_int(p[0])) if _finite(p[0]) else False
            extra.append(self.mission_current())
            return Result.ACCEPTED if ok else Result.DENIED
        if cmd == CMD_DO_PAUSE_CONTINUE:
            return sim.hold() if not (_finite(p[0]) and p[0] >= 0.5) else sim.set_mode(Mode.MISSION)
        if cmd == CMD_DO_SET_HOME:
            if _finite(p[0]) and p[0] >= 0.5:
                x, y, z = sim.position_m
            else:
                if not (_finite(lat) and _finite(lon) and _finite(alt)):
                    return Result.DENIED
                x, y, z = self.to_local(lat, lon, self._alt_amsl(frame, alt))
            sim.home_m = (x, y, z if not (_finite(p[0]) and p[0] >= 0.5) else 0.0)
            self._home_amsl_m = self.origin.alt_m + sim.home_m[2]
            extra.append(self.home_position())
            return Result.ACCEPTED
        if cmd == CMD_GET_HOME_POSITION:
            extra.append(self.home_position())
            return Result.ACCEPTED
        if cmd == CMD_SET_MESSAGE_INTERVAL:
            name = NAME_OF_ID.get(_int(p[0])) if _finite(p[0]) else None
            if name is None or name == "AUTOPILOT_VERSION":
                return Result.UNSUPPORTED
            us = p[1]
            if not _finite(us):
                return Result.DENIED
            if us < 0:
                self.rates_hz[name] = 0.0
            elif us == 0:
                self.rates_hz[name] = DEFAULT_RATES_HZ.get(name, 0.0)
            else:
                self.rates_hz[name] = min(1e6 / us, MAX_STREAM_RATE_HZ)
            self._next_due[name] = 0.0
            return Result.ACCEPTED
        if cmd == CMD_REQUEST_MESSAGE:
            name = NAME_OF_ID.get(_int(p[0])) if _finite(p[0]) else None
            if name is None:
                return Result.UNSUPPORTED
            extra.append(self.make(name))
            return Result.ACCEPTED
        if cmd == CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            extra.append(self.autopilot_version())
            return Result.ACCEPTED
        return None

    def _param(self, msg: Any) -> list[Any]:
        name = msg.get_type()
        table = self.params
        if name == "PARAM_REQUEST_LIST":
            return [self.param_value(n) for n in table.names()]
        if name == "PARAM_REQUEST_READ":
            pid = _param_id(msg.param_id)
            if msg.param_index >= 0:
                found = table.name_at(int(msg.param_index))
                if found is None:
                    self.counters.bad_params += 1
                    return []
                return [self.param_value(found)]
            if pid not in table:
                self.counters.bad_params += 1
                return []
            return [self.param_value(pid)]
        if name == "PARAM_SET":
            pid = _param_id(msg.param_id)
            if pid not in table:
                self.counters.bad_params += 1
                return []
            value = (
                P.decode(float(msg.param_value), int(msg.param_type))
                if table.is_int(pid)
                else float(msg.param_value)
            )
            try:
                table.set(pid, value)
            except (KeyError, ValueError):
                self.counters.bad_params += 1
            return [self.param_value(pid)]
        self.counters.ignored += 1
        return []

    def _ftp(self, msg: Any) -> list[Any]:
        """MAVLink FTP without files (no FTP capability bit is announced): every request is answered at
        once, a NAK (FileNotFound for a path, InvalidSession for a session, UnknownCommand for an opcode
        it does not know), so a ground station fetching parameters over FTP (MAVProxy) falls back to
        the parameter protocol without waiting for its FTP timeout."""
        try:
            request = FtpPayload.unpack(msg.payload)
        except (TypeError, ValueError):
            self.counters.ignored += 1
            return []
        reply = ftp_reply_without_files(request)
        if reply is None:
            self.counters.ignored += 1
            return []
        self.counters.ftp_replies += 1
        return [mavlink.MAVLink_file_transfer_protocol_message(
            0, msg.get_srcSystem(), msg.get_srcComponent(), reply.pack())]

    def _setpoint_local(self, msg: Any, link_t_s: float) -> None:
        mask = int(msg.type_mask)
        frame = int(msg.coordinate_frame)
        sim = self.sim
        hx, hy, hz = sim.home_m
        phi = sim.heading_rad
        pos: Vec3 | None = None
        vel: Vec3 | None = None
        if not mask & TYPE_MASK_POS and all(_finite(v) for v in (msg.x, msg.y, msg.z)):
            n, e, d = float(msg.x), float(msg.y), float(msg.z)
            if frame == 1:  # LOCAL_NED: from home
                pos = (hx + e, hy + n, hz - d)
            elif frame == 7:  # LOCAL_OFFSET_NED: from the vehicle
                x, y, z = sim.position_m
                pos = (x + e, y + n, z - d)
            elif frame in (8, 9):  # BODY: forward, right, down
                x, y, z = sim.position_m
                pos = (
                    x + n * math.cos(phi) + e * math.sin(phi),
                    y + n * math.sin(phi) - e * math.cos(phi),
                    z - d,
                )
            else:
                self.counters.ignored += 1
                return
        if not mask & TYPE_MASK_VEL and all(_finite(v) for v in (msg.vx, msg.vy, msg.vz)):
            n, e, d = float(msg.vx), float(msg.vy), float(msg.vz)
            if frame in (8, 9):
                vel = (n * math.cos(phi) + e * math.sin(phi), n * math.sin(phi) - e * math.cos(phi), -d)
            else:
                vel = (e, n, -d)
        yaw = None if mask & TYPE_MASK_YAW or not _finite(msg.yaw) else math.pi / 2 - float(msg.yaw)
        if pos is None and vel is None or not self._sane_setpoint(pos, vel):
            self.counters.ignored += 1
            return
        sim.offboard_setpoint(Setpoint(pos, vel if pos is None else None, yaw), link_t_s)

    def _setpoint_global(self, msg: Any, link_t_s: float) -> None:
        mask = int(msg.type_mask)
        pos: Vec3 | None = None
        vel: Vec3 | None = None
        if not mask & TYPE_MASK_POS and _finite(msg.alt):
            if not (-90e7 <= msg.lat_int <= 90e7 and -180e7 <= msg.lon_int <= 180e7):
                self.counters.ignored += 1
                return
            pos = self.to_local(
                msg.lat_int / 1e7, msg.lon_int / 1e7, self._alt_amsl(int(msg.coordinate_frame), msg.alt)
            )
        if not mask & TYPE_MASK_VEL and all(_finite(v) for v in (msg.vx, msg.vy, msg.vz)):
            vel = (float(msg.vy), float(msg.vx), -float(msg.vz))
        yaw = None if mask & TYPE_MASK_YAW or not _finite(msg.yaw) else math.pi / 2 - float(msg.yaw)
        if pos is None and vel is None or not self._sane_setpoint(pos, vel):
            self.counters.ignored += 1
            return
        self.sim.offboard_setpoint(Setpoint(pos, vel if pos is None else None, yaw), link_t_s)

    def _sane_setpoint(self, pos: Vec3 | None, vel: Vec3 | None) -> bool:
        """A setpoint within MAX_SETPOINT_OFFSET_M of home and MAX_SETPOINT_SPEED_M_S (PX4 drops others)."""
        hx, hy, hz = self.sim.home_m
        if pos is not None and math.dist(pos, (hx, hy, hz)) > MAX_SETPOINT_OFFSET_M:
            return False
        return vel is None or math.hypot(*vel) <= MAX_SETPOINT_SPEED_M_S

    # ------------------------------------------------------------------ output
    def outgoing(self, link_t_s: float, wall_heartbeat_due: bool = False) -> list[Any]:
        """Everything due now: event messages, telemetry streams (on simulated time), protocol retries."""
        out = self.event_messages()
        t = self.sim.time_s
        for name, hz in self.rates_hz.items():
            if hz <= 0:
                continue
            if t + 1e-9 >= self._next_due[name]:
                out.append(self.make(name))
                nxt = self._next_due[name] + 1.0 / hz
                self._next_due[name] = nxt if nxt > t else t + 1.0 / hz
        if wall_heartbeat_due and not any(m.get_type() == "HEARTBEAT" for m in out):
            out.append(self.heartbeat())
        out.extend(self.mission_server.poll(link_t_s))
        return out

    def event_messages(self) -> list[Any]:
        out: list[Any] = []
        beat = False
        for ev in self.sim.drain_events():
            out.extend(self._event_message(ev))
            if ev.kind in ("mode", "armed", "disarmed"):
                beat = True
        if beat:
            out.insert(0, self.heartbeat())
        return out

    def _event_message(self, ev: Event) -> list[Any]:
        k = ev.kind
        if k == "mission_current" or k == "mission_complete":
            return [self.mission_current()]
        if k == "item_reached":
            return [mavlink.MAVLink_mission_item_reached_message(int(ev.data["seq"]))]
        if k == "camera_trigger":
            return [mavlink.MAVLink_camera_trigger_message(self._unix_us(), int(ev.data["seq"]))]
        if k in ("landed", "takeoff_complete", "takeoff_started"):
            return [self.extended_sys_state()]
        if k == "failsafe":
            sev = (
                mavlink.MAV_SEVERITY_WARNING
                if ev.data.get("action") == "warn"
                else mavlink.MAV_SEVERITY_CRITICAL
            )
            text = f"Failsafe: {ev.data.get('reason')} -> {ev.data.get('action')}"
            return [mavlink.MAVLink_statustext_message(sev, text.encode()[:50], 0, 0)]
        return []

    def _unix_us(self) -> int:
        return int((self.epoch_unix_s + self.sim.time_s) * 1e6)

    def _boot_ms(self) -> int:
        return int(self.sim.time_s * 1000) & 0xFFFFFFFF

    def make(self, name: str) -> Any:
        """Build one telemetry message by name."""
        return getattr(self, _MAKERS[name])()

    def heartbeat(self) -> Any:
        sim = self.sim
        base = CUSTOM_MODE_ENABLED | (SAFETY_ARMED if sim.armed else 0)
        status = mavlink.MAV_STATE_ACTIVE if sim.armed else mavlink.MAV_STATE_STANDBY
        mav_type = MAV_TYPE_QUADROTOR if sim.multirotor else MAV_TYPE_FIXED_WING
        return mavlink.MAVLink_heartbeat_message(
            mav_type, AUTOPILOT_PX4, base, px4_custom_mode(sim.mode), status, 3
        )

    def global_position_int(self) -> Any:
        sim = self.sim
        lat, lon, alt = self.to_global(sim.position_m)
        ve, vn, vu = sim.velocity_enu_m_s()
        hdg = (math.degrees(math.pi / 2 - sim.heading_rad)) % 360.0
        return mavlink.MAVLink_global_position_int_message(
            self._boot_ms(),
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000),
            round((sim.position_m[2] - sim.home_m[2]) * 1000),
            _i16(vn * 100),
            _i16(ve * 100),
            _i16(-vu * 100),
            round(hdg * 100) % 36000,
        )

    def local_position_ned(self) -> Any:
        sim = self.sim
        x, y, z = sim.position_m
        hx, hy, hz = sim.home_m
        ve, vn, vu = sim.velocity_enu_m_s()
        return mavlink.MAVLink_local_position_ned_message(
            self._boot_ms(), y - hy, x - hx, -(z - hz), vn, ve, -vu
        )

    def attitude(self) -> Any:
        sim = self.sim
        yaw = (math.pi / 2 - sim.heading_rad + math.pi) % (2 * math.pi) - math.pi
        return mavlink.MAVLink_attitude_message(
            self._boot_ms(),
            sim.roll_rad(),
            sim.pitch_rad,
            yaw,
            0.0,
            sim.pitch_rate_rad_s,
            -sim.turn_rate_rad_s,
        )

    def _battery_numbers(self) -> tuple[int, int, int]:
        cells = int(self.params["BAT1_N_CELLS"])
        volts = cells * (3.5 + 0.7 * self.sim.battery)
        capacity_mah = self.params["BAT1_CAPACITY"]
        amps = capacity_mah / 1000.0 / (self.sim.vehicle.endurance_s / 3600.0) if self.sim.airborne else 0.5
        return int(volts * 1000), int(amps * 100), round(self.sim.battery * 100)

    def sys_status(self) -> Any:
        mv, ca, pct = self._battery_numbers()
        # a pack over 65.534 V (BAT1_N_CELLS up to 32) does not fit the uint16: UINT16_MAX, "not sent"
        return mavlink.MAVLink_sys_status_message(
            SENSORS, SENSORS, SENSORS, 200, mv if mv < 0xFFFF else 0xFFFF, ca, pct, 0, 0, 0, 0, 0, 0, 0, 0, 0
        )

    def gps_raw_int(self) -> Any:
        sim = self.sim
        lat, lon, alt = self.to_global(sim.position_m)
        cog = round((math.degrees(math.pi / 2 - sim.heading_rad) % 360.0) * 100) % 36000
        vh = sim.speed_m_s * math.cos(sim.pitch_rad)
        return mavlink.MAVLink_gps_raw_int_message(
            self._unix_us(),
            3,
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000),
            80,
            120,
            int(vh * 100),
            cog,
            14,
            round(alt * 1000),
            500,
            800,
            100,
            0,
            0,
        )

    def battery_status(self) -> Any:
        mv, ca, pct = self._battery_numbers()
        used_mah = int(self.params["BAT1_CAPACITY"] * (1.0 - self.sim.battery))
        left_s = int(self.sim.battery * self.sim.vehicle.endurance_s)
        state = (
            1
            if self.sim.battery > self.params["BAT_LOW_THR"]
            else (2 if self.sim.battery > self.params["BAT_CRIT_THR"] else 3)
        )
        # the pack voltage in cell 0; over UINT16_MAX - 1 mV, cell 0 holds 65534 and the rest follows in
        # cell 1 (the MAVLink rule for BATTERY_STATUS.voltages), and on in cell 2 past 131 V
        voltages: list[int] = []
        while mv >= 0xFFFF and len(voltages) < 9:
            voltages.append(0xFFFE)
            mv -= 0xFFFE
        voltages = [*voltages, min(mv, 0xFFFE)] + [0xFFFF] * (9 - len(voltages))
        return mavlink.MAVLink_battery_status_message(
            0, 0, 1, 32767, voltages, ca, used_mah, -1, pct, left_s, state, [0, 0, 0, 0], 0, 0
        )

    def home_position(self) -> Any:
        lat, lon, alt = self.to_global(self.sim.home_m)
        return mavlink.MAVLink_home_position_message(
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            self._unix_us(),
        )

    def extended_sys_state(self) -> Any:
        return mavlink.MAVLink_extended_sys_state_message(0, int(self.sim.landed))

    def mission_current(self) -> Any:
        seq, total, state, mode = self.current()
        return mavlink.MAVLink_mission_current_message(seq, total, state, mode)

    def system_time(self) -> Any:
        return mavlink.MAVLink_system_time_message(self._unix_us(), self._boot_ms())

    def vfr_hud(self) -> Any:
        sim = self.sim
        _, _, alt = self.to_global(sim.position_m)
        hdg = int(math.degrees(math.pi / 2 - sim.heading_rad) % 360.0)
        _, _, vu = sim.velocity_enu_m_s()
        thr = 0 if not sim.airborne else 55
        return mavlink.MAVLink_vfr_hud_message(sim.speed_m_s, sim.speed_m_s, hdg, thr, alt, vu)

    def autopilot_version(self) -> Any:
        uid = 0x434F4D4150000000 | self.system_id  # "COMAP" + sysid
        return mavlink.MAVLink_autopilot_version_message(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid, [0] * 18
        )

    def param_value(self, name: str) -> Any:
        t = self.params
        is_int = t.is_int(name)
        return mavlink.MAVLink_param_value_message(
            name.encode(),
            P.encode(t[name], is_int),
            P.MAV_PARAM_TYPE_INT32 if is_int else P.MAV_PARAM_TYPE_REAL32,
            len(t),
            t.index(name),
        )


_MAKERS = {
    "HEARTBEAT": "heartbeat",
    "SYS_STATUS": "sys_status",
    "SYSTEM_TIME": "system_time",
    "GPS_RAW_INT": "gps_raw_int",
    "ATTITUDE": "attitude",
    "LOCAL_POSITION_NED": "local_position_ned",
    "GLOBAL_POSITION_INT": "global_position_int",
    "MISSION_CURRENT": "mission_current",
    "VFR_HUD": "vfr_hud",
    "BATTERY_STATUS": "battery_status",
    "AUTOPILOT_VERSION": "autopilot_version",
    "HOME_POSITION": "home_position",
    "EXTENDED_SYS_STATE": "extended_sys_state",
}


def _i16(v: float) -> int:
    return max(-32768, min(32767, round(v)))


def _param_id(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].strip()
