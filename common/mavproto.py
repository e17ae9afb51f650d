"""MAVLink protocols as pure state machines: no sockets, no clock, no pymavlink.

Messages are plain data (:class:`Msg`: a MAVLink message name and its fields, as pymavlink names
them); the transport (``mavlink_io``) converts them to and from pymavlink's codec and stamps the
source ids. Every machine is driven the same way::

    m = MissionUploader(items, target_system=1)
    while not m.done:
        for out in m.poll(now):      # what to send now (first call: the opening message)
            link.send(out)
        for msg in link.receive():
            m.feed(msg, now)         # react to what arrived
    m.result                          # a typed result: status, ack code, counters

Time is an argument (``now``, seconds on any monotonic scale the caller picks). A machine resends
its last message when ``timeout_s`` passes without an answer, at most ``retries`` times in a row;
any progress (the next request, an item, an ack) resets the count. Machines:

- :class:`MissionUploader` ``MISSION_COUNT`` -> answers ``MISSION_REQUEST_INT`` (and legacy
  ``MISSION_REQUEST``) with ``MISSION_ITEM_INT`` -> ``MISSION_ACK``;
- :class:`MissionDownloader` ``MISSION_REQUEST_LIST`` -> ``MISSION_COUNT`` -> ``MISSION_REQUEST_INT``
  per item -> ``MISSION_ITEM_INT`` -> our ``MISSION_ACK``;
- :class:`MissionClearer` ``MISSION_CLEAR_ALL`` -> ``MISSION_ACK``;
- :class:`SetCurrent` ``MISSION_SET_CURRENT`` -> ``MISSION_CURRENT`` with that seq;
- :class:`SetCurrentThrough` the same, done when ``MISSION_CURRENT`` shows any item from that seq up to
  the next navigation item (a DO item set current runs at once);
- :class:`CommandSender` ``COMMAND_LONG`` (confirmation counts resends) or ``COMMAND_INT`` ->
  ``COMMAND_ACK`` (``IN_PROGRESS`` keeps waiting without resending);
- :class:`TelemetryTracker` folds telemetry messages into a frozen :class:`Telemetry`.

Unknown or malformed input (a message missing a field, a stray sequence number) is counted in
``ignored`` and dropped, never raised.

These are every machine of the ground station (``mavlink_io.client``) and the companion
(``companion.autopilot_link``); both drive them through :class:`Machine`. The vehicle side of the
mission protocol is the mock autopilot's (``sitl_mock.mission_server``): it answers on pymavlink's
message objects, which ``common`` does not import.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum, IntEnum
from typing import Any, Protocol

# --------------------------------------------------------------------------------------------- data


@dataclass(frozen=True)
class Msg:
    """One MAVLink message as plain data. ``src_*`` are filled in by the transport on receipt."""

    name: str
    fields: Mapping[str, Any] = field(default_factory=dict)
    src_system: int = 0
    src_component: int = 0

    def __getitem__(self, key: str) -> Any:
        return self.fields[key]

    def get(self, key: str, default: Any = None) -> Any:
        return self.fields.get(key, default)


class MavFrame(IntEnum):
    GLOBAL = 0
    LOCAL_NED = 1
    MISSION = 2
    GLOBAL_RELATIVE_ALT = 3
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6
    GLOBAL_TERRAIN_ALT = 10
    GLOBAL_TERRAIN_ALT_INT = 11


# The float-coordinate frame numbers and their _INT twins mean the same thing (INTEROP.md).
_FRAME_CANON = {0: 5, 3: 6, 10: 11}


def canonical_frame(frame: int) -> int:
    """The ``_INT`` twin of a global frame (0 -> 5, 3 -> 6, 10 -> 11); other frames unchanged."""
    return _FRAME_CANON.get(int(frame), int(frame))


# Ids of the messages an autopilot streams or sends on request (MAV_CMD_SET_MESSAGE_INTERVAL,
# MAV_CMD_REQUEST_MESSAGE): the mock autopilot answers for these, the companion asks for them.
MESSAGE_IDS: Mapping[str, int] = {
    "HEARTBEAT": 0,
    "SYS_STATUS": 1,
    "SYSTEM_TIME": 2,
    "GPS_RAW_INT": 24,
    "ATTITUDE": 30,
    "LOCAL_POSITION_NED": 32,
    "GLOBAL_POSITION_INT": 33,
    "MISSION_CURRENT": 42,
    "VFR_HUD": 74,
    "BATTERY_STATUS": 147,
    "AUTOPILOT_VERSION": 148,
    "HOME_POSITION": 242,
    "EXTENDED_SYS_STATE": 245,
}


class MavCmd(IntEnum):
    NAV_WAYPOINT = 16
    NAV_LOITER_UNLIM = 17
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    DO_SET_MODE = 176
    DO_CHANGE_SPEED = 178
    DO_REPOSITION = 192
    DO_SET_CAM_TRIGG_DIST = 206
    COMPONENT_ARM_DISARM = 400
    REQUEST_AUTOPILOT_CAPABILITIES = 520
    REQUEST_MESSAGE = 512
    SET_MESSAGE_INTERVAL = 511


class MissionType(IntEnum):
    MISSION = 0
    FENCE = 1
    RALLY = 2
    ALL = 255


class MavMissionResult(IntEnum):
    ACCEPTED = 0
    ERROR = 1
    UNSUPPORTED_FRAME = 2
    UNSUPPORTED = 3
    NO_SPACE = 4
    INVALID = 5
    INVALID_PARAM1 = 6
    INVALID_PARAM2 = 7
    INVALID_PARAM3 = 8
    INVALID_PARAM4 = 9
    INVALID_PARAM5_X = 10
    INVALID_PARAM6_Y = 11
    INVALID_PARAM7 = 12
    INVALID_SEQUENCE = 13
    DENIED = 14
    OPERATION_CANCELLED = 15


class MavResult(IntEnum):
    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6
    COMMAND_LONG_ONLY = 7
    COMMAND_INT_ONLY = 8
    COMMAND_UNSUPPORTED_MAV_FRAME = 9


class MissionStatus(Enum):
    """How a mission transfer ended (ack codes folded into the categories a caller acts on)."""

    OK = "ok"
    TIMEOUT = "timeout"  # no answer after every retry
    ERROR = "error"  # MAV_MISSION_ERROR (generic, or busy)
    UNSUPPORTED_FRAME = "unsupported_frame"
    UNSUPPORTED = "unsupported"  # a command the vehicle does not know
    NO_SPACE = "no_space"
    INVALID = "invalid"  # INVALID and INVALID_PARAM1..7; ``ack_code`` says which
    INVALID_SEQUENCE = "invalid_sequence"
    DENIED = "denied"
    CANCELLED = "cancelled"
    PROTOCOL_ERROR = "protocol_error"  # the peer broke the protocol (e.g. accepted too early)


_MISSION_STATUS = {
    MavMissionResult.ACCEPTED: MissionStatus.OK,
    MavMissionResult.ERROR: MissionStatus.ERROR,
    MavMissionResult.UNSUPPORTED_FRAME: MissionStatus.UNSUPPORTED_FRAME,
    MavMissionResult.UNSUPPORTED: MissionStatus.UNSUPPORTED,
    MavMissionResult.NO_SPACE: MissionStatus.NO_SPACE,
    MavMissionResult.INVALID_SEQUENCE: MissionStatus.INVALID_SEQUENCE,
    MavMissionResult.DENIED: MissionStatus.DENIED,
    MavMissionResult.OPERATION_CANCELLED: MissionStatus.CANCELLED,
}


def mission_status(ack_code: int) -> MissionStatus:
    """The :class:`MissionStatus` of a ``MISSION_ACK.type`` value (unknown codes are ``ERROR``)."""
    if MavMissionResult.INVALID <= ack_code <= MavMissionResult.INVALID_PARAM7:
        return MissionStatus.INVALID
    try:
        return _MISSION_STATUS[MavMissionResult(ack_code)]
    except ValueError:
        return MissionStatus.ERROR


class CommandStatus(Enum):
    ACCEPTED = "accepted"
    TEMPORARILY_REJECTED = "temporarily_rejected"
    DENIED = "denied"
    UNSUPPORTED = "unsupported"
    FAILED = "failed"
    CANCELLED = "cancelled"
    COMMAND_LONG_ONLY = "command_long_only"
    COMMAND_INT_ONLY = "command_int_only"
    UNSUPPORTED_FRAME = "unsupported_frame"
    TIMEOUT = "timeout"


_COMMAND_STATUS = {
    MavResult.ACCEPTED: CommandStatus.ACCEPTED,
    MavResult.TEMPORARILY_REJECTED: CommandStatus.TEMPORARILY_REJECTED,
    MavResult.DENIED: CommandStatus.DENIED,
    MavResult.UNSUPPORTED: CommandStatus.UNSUPPORTED,
    MavResult.FAILED: CommandStatus.FAILED,
    MavResult.CANCELLED: CommandStatus.CANCELLED,
    MavResult.COMMAND_LONG_ONLY: CommandStatus.COMMAND_LONG_ONLY,
    MavResult.COMMAND_INT_ONLY: CommandStatus.COMMAND_INT_ONLY,
    MavResult.COMMAND_UNSUPPORTED_MAV_FRAME: CommandStatus.UNSUPPORTED_FRAME,
}


def command_status(result: int) -> CommandStatus:
    """The :class:`CommandStatus` of a final ``COMMAND_ACK.result`` (unknown codes are ``FAILED``)."""
    try:
        return _COMMAND_STATUS.get(MavResult(result), CommandStatus.FAILED)
    except ValueError:
        return CommandStatus.FAILED


@dataclass(frozen=True)
class MissionItem:
    """One ``MISSION_ITEM_INT``: x/y are latitude/longitude in degrees * 1e7 in global frames."""

    seq: int
    command: int
    frame: int = MavFrame.GLOBAL_RELATIVE_ALT_INT
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    current: int = 0
    autocontinue: int = 1
    mission_type: int = MissionType.MISSION

    def __post_init__(self) -> None:
        for name in ("seq", "command", "frame", "x", "y", "current", "autocontinue", "mission_type"):
            object.__setattr__(self, name, int(getattr(self, name)))  # plain ints, not IntEnum members

    @property
    def lat_deg(self) -> float:
        return self.x / 1e7

    @property
    def lon_deg(self) -> float:
        return self.y / 1e7

    @property
    def params(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)

    def to_fields(self, target_system: int, target_component: int) -> dict[str, Any]:
        """The fields of the ``MISSION_ITEM_INT`` that carries this item."""
        return {
            "target_system": target_system, "target_component": target_component,
            "seq": self.seq, "frame": int(self.frame), "command": int(self.command),
            "current": self.current, "autocontinue": self.autocontinue,
            "param1": self.param1, "param2": self.param2, "param3": self.param3, "param4": self.param4,
            "x": self.x, "y": self.y, "z": self.z, "mission_type": int(self.mission_type),
        }

    @classmethod
    def from_msg(cls, msg: Msg) -> MissionItem:
        """From a ``MISSION_ITEM_INT`` or a legacy ``MISSION_ITEM`` (float degrees in x/y)."""
        f = msg.fields
        x, y = f["x"], f["y"]
        frame = int(f["frame"])
        if msg.name == "MISSION_ITEM" and canonical_frame(frame) in (5, 6, 11):
            x, y = round(float(x) * 1e7), round(float(y) * 1e7)
        return cls(
            seq=int(f["seq"]), command=int(f["command"]), frame=frame,
            param1=float(f["param1"]), param2=float(f["param2"]),
            param3=float(f["param3"]), param4=float(f["param4"]),
            x=int(x), y=int(y), z=float(f["z"]), current=int(f.get("current", 0)),
            autocontinue=int(f.get("autocontinue", 1)), mission_type=int(f.get("mission_type", 0)),
        )


# ------------------------------------------------------------------------------ the common machine


@dataclass(frozen=True)
class Timing:
    """Resend after ``timeout_s`` of silence, at most ``retries`` times in a row without progress.

    ``adaptive``: resend after the measured round trip instead (RFC 6298: ``srtt + 4 rttvar``,
    clamped to ``[min_timeout_s, timeout_s]``, samples only from answers to first transmissions),
    and give up after the same patience as the fixed rule, ``timeout_s * (retries + 1)`` without
    progress, however many resends that allows. On a fast link this recovers a lost message in a
    few round trips instead of a whole ``timeout_s``.
    """

    timeout_s: float = 1.0
    retries: int = 5
    adaptive: bool = False
    min_timeout_s: float = 0.05


DEFAULT_TIMING = Timing()


class Machine(Protocol):
    """What a driving loop needs of a protocol machine (every :class:`_Exchange`, and a link's own waits)."""

    done: bool

    def poll(self, now: float) -> list[Msg]: ...

    def feed(self, msg: Msg, now: float) -> None: ...


class _Exchange:
    """Shared plumbing: outbox, one resend timer, a retry budget reset by progress, counters."""

    def __init__(self, *, target_system: int, target_component: int, timing: Timing,
                 own_system: int | None) -> None:
        if timing.timeout_s <= 0 or timing.retries < 0:
            raise ValueError(f"timing must have timeout_s > 0 and retries >= 0, got {timing}")
        self.target_system = target_system
        self.target_component = target_component
        self.timing = timing
        self.own_system = own_system
        self.done = False
        self.started_s: float | None = None
        self.finished_s: float | None = None
        self.timeouts = 0  # resends caused by our own timer
        self.transmissions = 0  # every message handed to poll's caller
        self.ignored = 0  # received messages that did not fit the exchange
        self._outbox: list[Msg] = []
        self._last: Msg | None = None
        self._deadline_s = math.inf
        self._retries_used = 0
        self._sent_s: float | None = None  # when the last first transmission left
        self._resent = False
        self._progress_s = 0.0
        self.srtt_s: float | None = None
        self._rttvar_s = 0.0

    # --- driving
    def poll(self, now: float) -> list[Msg]:
        """Messages to send now; starts the exchange on the first call, resends on timeout."""
        if self.started_s is None:
            self.started_s = self._progress_s = now
            self._start(now)
        elif not self.done and now >= self._deadline_s:
            self._on_timeout(now)
        out, self._outbox = self._outbox, []
        self.transmissions += len(out)
        return out

    def feed(self, msg: Msg, now: float) -> None:
        """Hand over one received message (anything; what does not belong here is ignored)."""
        if self.done or self.started_s is None or not self._from_target(msg):
            return
        try:
            handled = self._handle(msg, now)
        except (KeyError, TypeError, ValueError):
            handled = False  # malformed: counted, dropped
        if not handled:
            self.ignored += 1

    def next_deadline(self) -> float:
        """When the next resend is due (``inf`` when done or not waiting): lets a loop sleep."""
        return math.inf if self.done else self._deadline_s

    # --- for subclasses
    def _start(self, now: float) -> None:
        raise NotImplementedError

    def _handle(self, msg: Msg, now: float) -> bool:
        raise NotImplementedError

    def _give_up(self, now: float) -> None:
        raise NotImplementedError

    def seed_rtt(self, estimate: tuple[float, float] | None) -> None:
        """Start from a round-trip estimate ``(srtt_s, rttvar_s)`` of an earlier exchange on the same link
        (as TCP caches a route's metrics), instead of ``timeout_s`` until the first sample: a new exchange
        recovers its first lost message in a round trip, not in a whole ``timeout_s``."""
        if (estimate is not None and self.srtt_s is None
                and all(math.isfinite(v) and v >= 0 for v in estimate)):
            self.srtt_s, self._rttvar_s = float(estimate[0]), float(estimate[1])

    def rtt_estimate(self) -> tuple[float, float] | None:
        """``(srtt_s, rttvar_s)`` measured so far (None before the first sample): :meth:`seed_rtt`'s input."""
        return None if self.srtt_s is None else (self.srtt_s, self._rttvar_s)

    def rto_s(self) -> float:
        """The resend timeout in force now."""
        t = self.timing
        if not t.adaptive or self.srtt_s is None:
            return t.timeout_s
        rto = self.srtt_s + max(4.0 * self._rttvar_s, t.min_timeout_s)
        return min(max(rto, t.min_timeout_s), t.timeout_s)

    def _send(self, msg: Msg, now: float, *, remember: bool = True, resend: bool = False) -> None:
        self._outbox.append(msg)
        if remember:
            self._last = msg
        if not resend:
            self._sent_s, self._resent = now, False
        else:
            self._resent = True
        self._deadline_s = now + self.rto_s()

    def _progress(self, now: float) -> None:
        self._retries_used = 0
        self._progress_s = now
        if self._sent_s is not None and not self._resent:  # Karn: no samples from resent messages
            r = max(now - self._sent_s, 0.0)
            if self.srtt_s is None:
                self.srtt_s, self._rttvar_s = r, r / 2.0
            else:
                self._rttvar_s = 0.75 * self._rttvar_s + 0.25 * abs(self.srtt_s - r)
                self.srtt_s = 0.875 * self.srtt_s + 0.125 * r

    def _on_timeout(self, now: float) -> None:
        t = self.timing
        if t.adaptive:
            exhausted = now - self._progress_s >= t.timeout_s * (t.retries + 1) - 1e-9
        else:
            exhausted = self._retries_used >= t.retries
        if exhausted or self._last is None:
            self._give_up(now)
            self._finish(now)
            return
        self._retries_used += 1
        self.timeouts += 1
        self._send(self._resend_message(self._last), now, resend=True)

    def _resend_message(self, last: Msg) -> Msg:
        return last

    def _finish(self, now: float) -> None:
        self.done = True
        self.finished_s = now
        self._deadline_s = math.inf

    def _elapsed(self) -> float:
        if self.started_s is None or self.finished_s is None:
            return 0.0
        return self.finished_s - self.started_s

    def _from_target(self, msg: Msg) -> bool:
        if msg.src_system and self.target_system and msg.src_system != self.target_system:
            return False
        target = msg.fields.get("target_system")
        return not (self.own_system is not None and target not in (None, 0, self.own_system))

    def _targets(self) -> dict[str, int]:
        return {"target_system": self.target_system, "target_component": self.target_component}


# --------------------------------------------------------------------------------- mission transfer


@dataclass(frozen=True)
class MissionResult:
    """The end of one mission transfer (upload, download or clear)."""

    status: MissionStatus
    ack_code: int | None = None  # MAV_MISSION_RESULT of the deciding MISSION_ACK, if one came
    items: tuple[MissionItem, ...] = ()  # download: what arrived; upload: what was sent
    count: int = 0  # items in the mission
    requested: int = 0  # upload: distinct items the vehicle asked for
    timeouts: int = 0
    transmissions: int = 0
    elapsed_s: float = 0.0
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.status is MissionStatus.OK

    @property
    def all_items_sent(self) -> bool:
        """Upload: every item went out at least once (a lost final ack leaves this true)."""
        return self.requested == self.count


class MissionUploader(_Exchange):
    """Write a mission to the vehicle (MAVLink mission protocol, upload).

    Answers every ``MISSION_REQUEST_INT`` / ``MISSION_REQUEST`` with the asked ``MISSION_ITEM_INT``,
    duplicates included (that is how the vehicle says an item was lost). On silence it resends the
    last message (``MISSION_COUNT`` or the last item). An ``INVALID_SEQUENCE`` ack is the vehicle
    seeing a stale resend and is not fatal; any other error ack ends the upload with its status.
    """

    def __init__(self, items: Sequence[MissionItem], *, target_system: int, target_component: int = 1,
                 mission_type: int = MissionType.MISSION, timing: Timing = DEFAULT_TIMING,
                 own_system: int | None = None) -> None:
        super().__init__(target_system=target_system, target_component=target_component, timing=timing,
                         own_system=own_system)
        for i, item in enumerate(items):
            if item.seq != i:
                raise ValueError(f"mission items must be numbered 0..n-1; item {i} has seq {item.seq}")
        self.items = tuple(items)
        self.mission_type = int(mission_type)
        self._requested: set[int] = set()
        self._highest = -1
        self.result: MissionResult | None = None

    def _start(self, now: float) -> None:
        count = Msg("MISSION_COUNT", {**self._targets(), "count": len(self.items),
                                      "mission_type": self.mission_type})
        self._send(count, now)

    def _handle(self, msg: Msg, now: float) -> bool:
        if msg.name in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if int(msg.get("mission_type", 0)) != self.mission_type:
                return False
            seq = int(msg["seq"])
            if not 0 <= seq < len(self.items):
                return False
            if seq > self._highest:
                self._highest = seq
                self._progress(now)
            self._requested.add(seq)
            item = self.items[seq]
            fields = item.to_fields(self.target_system, self.target_component)
            self._send(Msg("MISSION_ITEM_INT", fields), now)
            return True
        if msg.name == "MISSION_ACK":
            if int(msg.get("mission_type", 0)) != self.mission_type:
                return False
            code = int(msg["type"])
            if code == MavMissionResult.ACCEPTED:
                if len(self._requested) == len(self.items):
                    self._end(MissionStatus.OK, now, code)
                else:
                    self._end(MissionStatus.PROTOCOL_ERROR, now, code,
                              f"accepted after {len(self._requested)} of {len(self.items)} items")
                return True
            if code == MavMissionResult.INVALID_SEQUENCE:
                return True  # a stale resend crossed a request; the vehicle keeps asking
            refused = f"vehicle refused: {_enum_name(MavMissionResult, code)}"
            self._end(mission_status(code), now, code, refused)
            return True
        return False

    def _give_up(self, now: float) -> None:
        detail = f"no answer after {self.timing.retries} retries"
        self.result = self._result(MissionStatus.TIMEOUT, None, detail)

    def _end(self, status: MissionStatus, now: float, code: int | None, detail: str = "") -> None:
        self._finish(now)
        self.result = self._result(status, code, detail)

    def _result(self, status: MissionStatus, code: int | None, detail: str) -> MissionResult:
        return MissionResult(status=status, ack_code=code, items=self.items, count=len(self.items),
                             requested=len(self._requested), timeouts=self.timeouts,
                             transmissions=self.transmissions, elapsed_s=self._elapsed(), detail=detail)


class MissionDownloader(_Exchange):
    """Read the vehicle's mission: ``MISSION_REQUEST_LIST``, then each item in turn, then our ack."""

    def __init__(self, *, target_system: int, target_component: int = 1,
                 mission_type: int = MissionType.MISSION, timing: Timing = DEFAULT_TIMING,
                 own_system: int | None = None) -> None:
        super().__init__(target_system=target_system, target_component=target_component, timing=timing,
                         own_system=own_system)
        self.mission_type = int(mission_type)
        self.count: int | None = None
        self._items: list[MissionItem] = []
        self.result: MissionResult | None = None

    def _start(self, now: float) -> None:
        self._send(Msg("MISSION_REQUEST_LIST", {**self._targets(), "mission_type": self.mission_type}), now)

    def _request(self, seq: int, now: float) -> None:
        self._send(Msg("MISSION_REQUEST_INT", {**self._targets(), "seq": seq,
                                               "mission_type": self.mission_type}), now)

    def _handle(self, msg: Msg, now: float) -> bool:
        if int(msg.get("mission_type", 0)) != self.mission_type:
            return False
        if msg.name == "MISSION_COUNT":
            if self.count is not None:
                return int(msg["count"]) == self.count  # a duplicate count: our first request was lost
            self.count = int(msg["count"])
            self._progress(now)
            if self.count == 0:
                self._complete(now)
            else:
                self._request(0, now)
            return True
        if msg.name in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            if self.count is None or int(msg["seq"]) != len(self._items):
                return False  # an unasked or repeated item
            self._items.append(MissionItem.from_msg(msg))
            self._progress(now)
            if len(self._items) == self.count:
                self._complete(now)
            else:
                self._request(len(self._items), now)
            return True
        if msg.name == "MISSION_ACK":
            code = int(msg["type"])
            if code == MavMissionResult.ACCEPTED:
                return False  # not ours to receive in a download
            self._finish(now)
            self.result = self._result(mission_status(code), code,
                                       f"vehicle refused: {_enum_name(MavMissionResult, code)}")
            return True
        return False

    def _complete(self, now: float) -> None:
        ack = Msg("MISSION_ACK", {**self._targets(), "type": MavMissionResult.ACCEPTED.value,
                                  "mission_type": self.mission_type})
        self._send(ack, now, remember=False)
        self._finish(now)
        self.result = self._result(MissionStatus.OK, None, "")

    def _give_up(self, now: float) -> None:
        got = "no count" if self.count is None else f"{len(self._items)} of {self.count} items"
        self.result = self._result(MissionStatus.TIMEOUT, None, f"{got} after {self.timing.retries} retries")

    def _result(self, status: MissionStatus, code: int | None, detail: str) -> MissionResult:
        return MissionResult(status=status, ack_code=code, items=tuple(self._items), count=self.count or 0,
                             timeouts=self.timeouts, transmissions=self.transmissions,
                             elapsed_s=self._elapsed(), detail=detail)


class MissionClearer(_Exchange):
    """Delete the vehicle's mission: ``MISSION_CLEAR_ALL`` until a ``MISSION_ACK``."""

    def __init__(self, *, target_system: int, target_component: int = 1,
                 mission_type: int = MissionType.MISSION, timing: Timing = DEFAULT_TIMING,
                 own_system: int | None = None) -> None:
        super().__init__(target_system=target_system, target_component=target_component, timing=timing,
                         own_system=own_system)
        self.mission_type = int(mission_type)
        self.result: MissionResult | None = None

    def _start(self, now: float) -> None:
        self._send(Msg("MISSION_CLEAR_ALL", {**self._targets(), "mission_type": self.mission_type}), now)

    def _handle(self, msg: Msg, now: float) -> bool:
        if msg.name != "MISSION_ACK" or int(msg.get("mission_type", 0)) != self.mission_type:
            return False
        code = int(msg["type"])
        self._finish(now)
        self.result = MissionResult(status=mission_status(code), ack_code=code, timeouts=self.timeouts,
                                    transmissions=self.transmissions, elapsed_s=self._elapsed())
        return True

    def _give_up(self, now: float) -> None:
        self.result = MissionResult(status=MissionStatus.TIMEOUT, timeouts=self.timeouts,
                                    transmissions=self.transmissions, elapsed_s=self._elapsed(),
                                    detail=f"no ack after {self.timing.retries} retries")


@dataclass(frozen=True)
class SetCurrentResult:
    ok: bool
    seq: int
    timeouts: int = 0
    elapsed_s: float = 0.0


class SetCurrent(_Exchange):
    """Make ``seq`` the current mission item: ``MISSION_SET_CURRENT`` until ``MISSION_CURRENT`` shows it."""

    def __init__(self, seq: int, *, target_system: int, target_component: int = 1,
                 timing: Timing = DEFAULT_TIMING, own_system: int | None = None) -> None:
        super().__init__(target_system=target_system, target_component=target_component, timing=timing,
                         own_system=own_system)
        self.seq = int(seq)
        self.result: SetCurrentResult | None = None

    def _start(self, now: float) -> None:
        self._send(Msg("MISSION_SET_CURRENT", {**self._targets(), "seq": self.seq}), now)

    def _handle(self, msg: Msg, now: float) -> bool:
        if msg.name != "MISSION_CURRENT" or int(msg["seq"]) != self.seq:
            return False
        self._finish(now)
        self.result = SetCurrentResult(True, self.seq, self.timeouts, self._elapsed())
        return True

    def _give_up(self, now: float) -> None:
        self.result = SetCurrentResult(False, self.seq, self.timeouts, self._elapsed())


class SetCurrentThrough(SetCurrent):
    """``MISSION_SET_CURRENT seq``, done when ``MISSION_CURRENT`` shows any item from ``seq`` to ``nav_seq``
    (setting a DO item current runs it at once and the autopilot reports the next navigation item)."""

    def __init__(self, seq: int, nav_seq: int, **kw: Any) -> None:
        super().__init__(seq, **kw)
        self.nav_seq = max(int(nav_seq), int(seq))

    def _handle(self, msg: Msg, now: float) -> bool:
        if msg.name == "MISSION_CURRENT" and self.seq <= int(msg["seq"]) <= self.nav_seq:
            msg = Msg(msg.name, {**msg.fields, "seq": self.seq}, msg.src_system, msg.src_component)
        return super()._handle(msg, now)


# --------------------------------------------------------------------------------------- commands


@dataclass(frozen=True)
class CommandResult:
    command: int
    status: CommandStatus
    result_code: int | None = None  # MAV_RESULT of the final COMMAND_ACK, if one came
    progress: int | None = None  # last IN_PROGRESS percentage (255: unknown)
    result_param2: int = 0
    timeouts: int = 0
    elapsed_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.status is CommandStatus.ACCEPTED


NAN7 = (math.nan,) * 7


class CommandSender(_Exchange):
    """Send one command until its ``COMMAND_ACK``.

    ``COMMAND_LONG`` by default (each resend increments ``confirmation``); ``COMMAND_INT`` when
    ``frame`` is given (params 5/6 become the integer x/y, e.g. lat/lon * 1e7, param 7 z). An
    ``IN_PROGRESS`` ack stops the resends and waits up to ``in_progress_timeout_s`` after the last
    progress report for the final ack.
    """

    def __init__(self, command: int, params: Sequence[float] = (0.0,) * 7, *, target_system: int,
                 target_component: int = 1, frame: int | None = None, timing: Timing = DEFAULT_TIMING,
                 in_progress_timeout_s: float = 10.0, own_system: int | None = None) -> None:
        super().__init__(target_system=target_system, target_component=target_component, timing=timing,
                         own_system=own_system)
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        if len(p) != 7:
            raise ValueError(f"a command takes at most 7 params, got {len(params)}")
        self.command = int(command)
        self.params = tuple(p)
        self.frame = frame
        self.in_progress_timeout_s = in_progress_timeout_s
        self.confirmation = 0
        self.progress: int | None = None
        self.result: CommandResult | None = None

    def _message(self) -> Msg:
        p = self.params
        if self.frame is None:
            fields: dict[str, Any] = {**self._targets(), "command": self.command,
                                      "confirmation": self.confirmation}
            fields.update({f"param{i + 1}": p[i] for i in range(7)})
            return Msg("COMMAND_LONG", fields)
        x = 0 if math.isnan(p[4]) else round(p[4])
        y = 0 if math.isnan(p[5]) else round(p[5])
        return Msg("COMMAND_INT", {**self._targets(), "command": self.command, "frame": int(self.frame),
                                   "current": 0, "autocontinue": 0, "param1": p[0], "param2": p[1],
                                   "param3": p[2], "param4": p[3], "x": x, "y": y, "z": p[6]})

    def _start(self, now: float) -> None:
        self._send(self._message(), now)

    def _resend_message(self, last: Msg) -> Msg:
        if self.frame is None:
            self.confirmation = min(self.confirmation + 1, 255)
        return self._message()

    def _handle(self, msg: Msg, now: float) -> bool:
        if msg.name != "COMMAND_ACK" or int(msg["command"]) != self.command:
            return False
        code = int(msg["result"])
        if code == MavResult.IN_PROGRESS:
            self.progress = int(msg.get("progress", 255))
            self._last = None  # no more resends: wait for the final ack
            self._deadline_s = now + self.in_progress_timeout_s
            return True
        self._finish(now)
        self.result = CommandResult(self.command, command_status(code), code, self.progress,
                                    int(msg.get("result_param2", 0)), self.timeouts, self._elapsed())
        return True

    def _give_up(self, now: float) -> None:
        self.result = CommandResult(self.command, CommandStatus.TIMEOUT, None, self.progress, 0,
                                    self.timeouts, self._elapsed())


# ---------------------------------------------------------------------------------------- PX4 modes

PX4_MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
                  7: "STABILIZED", 8: "RATTITUDE", 9: "SIMPLE", 10: "TERMINATION"}
PX4_AUTO_SUB_MODES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND",
                      8: "FOLLOW_TARGET", 9: "PRECLAND", 10: "VTOL_TAKEOFF"}


def decode_px4_mode(custom_mode: int) -> str:
    """PX4's ``custom_mode = (main << 16) | (sub << 24)`` as a name: ``AUTO.MISSION``, ``OFFBOARD``."""
    main = (int(custom_mode) >> 16) & 0xFF
    sub = (int(custom_mode) >> 24) & 0xFF
    name = PX4_MAIN_MODES.get(main)
    if name is None:
        return f"UNKNOWN({int(custom_mode)})"
    if name == "AUTO" and sub in PX4_AUTO_SUB_MODES:
        return f"AUTO.{PX4_AUTO_SUB_MODES[sub]}"
    return name


def px4_mode(name: str) -> tuple[int, int]:
    """``(main, sub)`` of a PX4 mode name (``AUTO.MISSION`` -> ``(4, 4)``); ``ValueError`` if unknown."""
    main_name, _, sub_name = name.upper().partition(".")
    mains = {v: k for k, v in PX4_MAIN_MODES.items()}
    subs = {v: k for k, v in PX4_AUTO_SUB_MODES.items()}
    if main_name not in mains or (sub_name and (main_name != "AUTO" or sub_name not in subs)):
        raise ValueError(f"unknown PX4 flight mode {name!r}")
    return mains[main_name], subs.get(sub_name, 0)


def set_mode_params(name: str) -> tuple[float, ...]:
    """``MAV_CMD_DO_SET_MODE`` params for a PX4 mode: custom-mode flag, main, sub."""
    main, sub = px4_mode(name)
    return (1.0, float(main), float(sub), 0.0, 0.0, 0.0, 0.0)


# --------------------------------------------------------------------------------------- telemetry


class LandedState(IntEnum):
    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class MissionState(IntEnum):
    UNKNOWN = 0
    NO_MISSION = 1
    NOT_STARTED = 2
    ACTIVE = 3
    PAUSED = 4
    COMPLETE = 5


MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAV_MODE_FLAG_SAFETY_ARMED = 128


@dataclass(frozen=True)
class Telemetry:
    """What one vehicle last told us. ``None`` until the message that carries a value arrives.

    Positions: WGS84 degrees and metres (AMSL and relative to home), and the autopilot's local frame
    turned from NED into ENU (x east, y north, z up). Attitude is NED (yaw from north, clockwise);
    :attr:`heading_enu_rad` is the project's heading (from +x towards +y).
    """

    system_id: int = 0
    last_heartbeat_s: float | None = None
    armed: bool = False
    flight_mode: str = "UNKNOWN"
    custom_mode: int = 0
    autopilot: int | None = None
    vehicle_type: int | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_amsl_m: float | None = None
    rel_alt_m: float | None = None
    local_enu_m: tuple[float, float, float] | None = None
    velocity_enu_m_s: tuple[float, float, float] | None = None
    roll_rad: float | None = None
    pitch_rad: float | None = None
    yaw_rad: float | None = None
    landed_state: LandedState = LandedState.UNDEFINED
    battery_voltage_v: float | None = None
    battery_remaining: float | None = None  # fraction 0..1
    mission_seq: int | None = None
    mission_total: int | None = None
    mission_state: MissionState = MissionState.UNKNOWN
    mission_item_reached: int | None = None
    home_lat_deg: float | None = None
    home_lon_deg: float | None = None
    home_alt_m: float | None = None
    gps_fix_type: int | None = None
    satellites: int | None = None

    @property
    def heading_enu_rad(self) -> float | None:
        if self.yaw_rad is None:
            return None
        return (math.pi / 2.0 - self.yaw_rad + math.pi) % (2.0 * math.pi) - math.pi

    def link_alive(self, now: float, timeout_s: float = 3.0) -> bool:
        """A heartbeat arrived within ``timeout_s`` (MAVSDK counts a link lost after 3 s)."""
        return self.last_heartbeat_s is not None and now - self.last_heartbeat_s <= timeout_s


def _opt(value: float, unknown: float) -> float | None:
    return None if value == unknown else value


_DEGREE_RANGES = {"lat_deg": 90.0, "lon_deg": 180.0, "home_lat_deg": 90.0, "home_lon_deg": 180.0}


def _check_telemetry(changes: Mapping[str, Any]) -> None:
    """``ValueError`` if a telemetry update holds a number no vehicle reports: a non-finite float (one
    NaN pitch in an ATTITUDE would be every later step's pitch) or a latitude / longitude off the globe."""
    for key, value in changes.items():
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"{key}: {v}")
        limit = _DEGREE_RANGES.get(key)
        if limit is not None and not -limit <= value <= limit:
            raise ValueError(f"{key}: {value} is off the globe")


class TelemetryTracker:
    """Folds one vehicle's telemetry into a :class:`Telemetry` (read it at :attr:`value`)."""

    def __init__(self, system_id: int) -> None:
        self.value = Telemetry(system_id=system_id)
        self.ignored = 0

    def feed(self, msg: Msg, now: float) -> bool:
        """Take one message; ``True`` if it updated the telemetry."""
        if msg.src_system and msg.src_system != self.value.system_id:
            return False
        handler = getattr(self, "_on_" + msg.name.lower(), None)
        if handler is None:
            return False
        try:
            changes = handler(msg.fields, now)
            if changes:
                _check_telemetry(changes)
        except (KeyError, TypeError, ValueError):
            self.ignored += 1  # malformed, or a value no vehicle reports (NaN, a latitude of 214 deg)
            return False
        if not changes:
            return False
        # dataclasses.replace re-runs __init__ over every field (~60 us); a telemetry stream at 40x
        # brings ~1500 messages a second, so the new value is the old one's fields updated directly
        new = object.__new__(Telemetry)
        new.__dict__.update(self.value.__dict__)
        new.__dict__.update(changes)
        self.value = new
        return True

    @staticmethod
    def _on_heartbeat(f: Mapping[str, Any], now: float) -> dict[str, Any] | None:
        if int(f["type"]) == MAV_TYPE_GCS or int(f["autopilot"]) == MAV_AUTOPILOT_INVALID:
            return None  # another ground station or a non-autopilot component
        custom = int(f["custom_mode"])
        return {"last_heartbeat_s": now, "armed": bool(int(f["base_mode"]) & MAV_MODE_FLAG_SAFETY_ARMED),
                "custom_mode": custom, "flight_mode": decode_px4_mode(custom),
                "autopilot": int(f["autopilot"]), "vehicle_type": int(f["type"])}

    @staticmethod
    def _on_global_position_int(f: Mapping[str, Any], now: float) -> dict[str, Any]:
        return {"lat_deg": int(f["lat"]) / 1e7, "lon_deg": int(f["lon"]) / 1e7,
                "alt_amsl_m": int(f["alt"]) / 1000.0, "rel_alt_m": int(f["relative_alt"]) / 1000.0}

    @staticmethod
    def _on_local_position_ned(f: Mapping[str, Any], now: float) -> dict[str, Any]:
        return {"local_enu_m": (float(f["y"]), float(f["x"]), -float(f["z"])),
                "velocity_enu_m_s": (float(f["vy"]), float(f["vx"]), -float(f["vz"]))}

    @staticmethod
    def _on_attitude(f: Mapping[str, Any], now: float) -> dict[str, Any]:
        return {"roll_rad": float(f["roll"]), "pitch_rad": float(f["pitch"]), "yaw_rad": float(f["yaw"])}

    @staticmethod
    def _on_extended_sys_state(f: Mapping[str, Any], now: float) -> dict[str, Any]:
        state = int(f["landed_state"])
        return {"landed_state": LandedState(state) if state in LandedState._value2member_map_
                else LandedState.UNDEFINED}

    @staticmethod
    def _on_sys_status(f: Mapping[str, Any], now: float) -> dict[str, Any]:
        mv = int(f["voltage_battery"])
        pct = int(f["battery_remaining"])
        return {"battery_voltage_v": None if mv == 0xFFFF else mv / 1000.0,
                "battery_remaining": None if pct < 0 else pct / 100.0}

    @staticmethod
    def _on_battery_status(f: Mapping[str, Any], now: float) -> dict[str, Any]:
        pct = int(f["battery_remaining"])
        volts = [v for v in f.get("voltages", ()) if v != 0xFFFF]
        out: dict[str, Any] = {"battery_remaining": None if pct < 0 else pct / 100.0}
        if volts:
            out["battery_voltage_v"] = sum(volts) / 1000.0
        return out

    @staticmethod
    def _on_mission_current(f: Mapping[str, Any], now: float) -> dict[str, Any]:
        out: dict[str, Any] = {"mission_seq": int(f["seq"])}
        if "total" in f and int(f["total"]) != 0xFFFF:
            out["mission_total"] = int(f["total"])
        state = int(f.get("mission_state", 0))
        out["mission_state"] = MissionState(state) if state in MissionState._value2member_map_ \
            else MissionState.UNKNOWN
        return out

    @staticmethod
    def _on_mission_item_reached(f: Mapping[str, Any], now: float) -> dict[str, Any]:
        return {"mission_item_reached": int(f["seq"])}

    @staticmethod
    def _on_home_position(f: Mapping[str, Any], now: float) -> dict[str, Any]:
        return {"home_lat_deg": int(f["latitude"]) / 1e7, "home_lon_deg": int(f["longitude"]) / 1e7,
                "home_alt_m": int(f["altitude"]) / 1000.0}

    @staticmethod
    def _on_gps_raw_int(f: Mapping[str, Any], now: float) -> dict[str, Any]:
        sats = int(f["satellites_visible"])
        return {"gps_fix_type": int(f["fix_type"]), "satellites": _opt(sats, 255)}


def _enum_name(enum: type[IntEnum], code: int) -> str:
    try:
        return enum(code).name
    except ValueError:
        return str(code)


# ------------------------------------------------------------------------------------ MAVLink FTP
# FILE_TRANSFER_PROTOCOL carries a 251-byte payload: seq_number (uint16 LE), session, opcode, size,
# req_opcode, burst_complete, padding (uint8 each), offset (uint32 LE), data[239]. A reply carries
# the request's sequence number + 1 and its opcode in req_opcode; a NAK's data[0] is the error code.


class FtpOpcode(IntEnum):
    NONE = 0
    TERMINATE_SESSION = 1
    RESET_SESSIONS = 2
    LIST_DIRECTORY = 3
    OPEN_FILE_RO = 4
    READ_FILE = 5
    CREATE_FILE = 6
    WRITE_FILE = 7
    REMOVE_FILE = 8
    CREATE_DIRECTORY = 9
    REMOVE_DIRECTORY = 10
    OPEN_FILE_WO = 11
    TRUNCATE_FILE = 12
    RENAME = 13
    CALC_FILE_CRC32 = 14
    BURST_READ_FILE = 15
    ACK = 128
    NAK = 129


class FtpError(IntEnum):
    NONE = 0
    FAIL = 1
    FAIL_ERRNO = 2
    INVALID_DATA_SIZE = 3
    INVALID_SESSION = 4
    NO_SESSIONS_AVAILABLE = 5
    EOF = 6
    UNKNOWN_COMMAND = 7
    FILE_EXISTS = 8
    FILE_PROTECTED = 9
    FILE_NOT_FOUND = 10


FTP_PAYLOAD_BYTES = 251
FTP_HEADER_BYTES = 12
FTP_DATA_BYTES = FTP_PAYLOAD_BYTES - FTP_HEADER_BYTES


@dataclass(frozen=True)
class FtpPayload:
    """The decoded payload of one FILE_TRANSFER_PROTOCOL message."""

    seq: int
    opcode: int
    session: int = 0
    size: int = 0
    req_opcode: int = 0
    burst_complete: int = 0
    offset: int = 0
    data: bytes = b""

    def pack(self) -> list[int]:
        """The 251 payload bytes (data cut to 239, the rest zero)."""
        head = [self.seq & 0xFF, (self.seq >> 8) & 0xFF, self.session & 0xFF, self.opcode & 0xFF,
                self.size & 0xFF, self.req_opcode & 0xFF, self.burst_complete & 0xFF, 0,
                *(int(self.offset) >> s & 0xFF for s in (0, 8, 16, 24))]
        body = list(self.data[:FTP_DATA_BYTES])
        return head + body + [0] * (FTP_DATA_BYTES - len(body))

    @classmethod
    def unpack(cls, payload: Sequence[int] | bytes) -> FtpPayload:
        """From the payload bytes; ``ValueError`` if shorter than the 12-byte header. ``data`` is the
        first ``size`` bytes of the data area."""
        b = bytes(int(v) & 0xFF for v in payload)
        if len(b) < FTP_HEADER_BYTES:
            raise ValueError(f"FTP payload of {len(b)} bytes is shorter than its header")
        size = b[4]
        return cls(seq=b[0] | b[1] << 8, session=b[2], opcode=b[3], size=size, req_opcode=b[5],
                   burst_complete=b[6], offset=int.from_bytes(b[8:12], "little"),
                   data=b[FTP_HEADER_BYTES:FTP_HEADER_BYTES + size])

    @property
    def error(self) -> FtpError | None:
        """A NAK's error code (``FAIL`` for an unknown one); None for anything else."""
        if self.opcode != FtpOpcode.NAK:
            return None
        code = self.data[0] if self.data else FtpError.FAIL
        return FtpError(code) if code in FtpError._value2member_map_ else FtpError.FAIL


# What an FTP server without a file system answers (as PX4's MavlinkFTP would with no files and no
# open session): names are not found, session operations have no session, writes are refused,
# ResetSessions and None succeed; anything else is an unknown command.
_NO_FILES_ERROR = {
    FtpOpcode.TERMINATE_SESSION: FtpError.INVALID_SESSION,
    FtpOpcode.LIST_DIRECTORY: FtpError.FILE_NOT_FOUND,
    FtpOpcode.OPEN_FILE_RO: FtpError.FILE_NOT_FOUND,
    FtpOpcode.READ_FILE: FtpError.INVALID_SESSION,
    FtpOpcode.CREATE_FILE: FtpError.FILE_PROTECTED,
    FtpOpcode.WRITE_FILE: FtpError.INVALID_SESSION,
    FtpOpcode.REMOVE_FILE: FtpError.FILE_NOT_FOUND,
    FtpOpcode.CREATE_DIRECTORY: FtpError.FILE_PROTECTED,
    FtpOpcode.REMOVE_DIRECTORY: FtpError.FILE_NOT_FOUND,
    FtpOpcode.OPEN_FILE_WO: FtpError.FILE_NOT_FOUND,
    FtpOpcode.TRUNCATE_FILE: FtpError.FILE_NOT_FOUND,
    FtpOpcode.RENAME: FtpError.FILE_NOT_FOUND,
    FtpOpcode.CALC_FILE_CRC32: FtpError.FILE_NOT_FOUND,
    FtpOpcode.BURST_READ_FILE: FtpError.INVALID_SESSION,
}
_ALWAYS_ACKED = (FtpOpcode.NONE, FtpOpcode.RESET_SESSIONS)


def ftp_reply_without_files(request: FtpPayload) -> FtpPayload | None:
    """The answer of a server that has no files to a request (None for a reply, which is not
    answered). A request repeated with the same sequence number gets the same answer."""
    if request.opcode in (FtpOpcode.ACK, FtpOpcode.NAK):
        return None
    seq = (request.seq + 1) & 0xFFFF
    if request.opcode in _ALWAYS_ACKED:
        return FtpPayload(seq=seq, opcode=FtpOpcode.ACK, session=request.session, req_opcode=request.opcode)
    error = _NO_FILES_ERROR.get(request.opcode, FtpError.UNKNOWN_COMMAND)  # type: ignore[call-overload]
    return FtpPayload(seq=seq, opcode=FtpOpcode.NAK, session=request.session, size=1,
                      req_opcode=request.opcode, data=bytes([error]))


@dataclass(frozen=True)
class FtpResult:
    """The end of one FTP request: the reply (None on timeout) and how long it took."""

    request: FtpPayload
    reply: FtpPayload | None
    timeouts: int = 0
    elapsed_s: float = 0.0

    @property
    def acked(self) -> bool:
        return self.reply is not None and self.reply.opcode == FtpOpcode.ACK

    @property
    def error(self) -> FtpError | None:
        return None if self.reply is None else self.reply.error


class FtpRequester(_Exchange):
    """Send one FTP request (``OpenFileRO`` of ``path`` by default) until its ACK or NAK.

    A resend keeps the sequence number, as the FTP spec asks, so the server can repeat its answer.
    """

    def __init__(self, opcode: int = FtpOpcode.OPEN_FILE_RO, path: str = "", *, target_system: int,
                 target_component: int = 1, seq: int = 0, session: int = 0, offset: int = 0,
                 timing: Timing = DEFAULT_TIMING, own_system: int | None = None) -> None:
        super().__init__(target_system=target_system, target_component=target_component, timing=timing,
                         own_system=own_system)
        data = path.encode()[:FTP_DATA_BYTES]
        self.request = FtpPayload(seq=seq & 0xFFFF, opcode=int(opcode), session=session, size=len(data),
                                  offset=offset, data=data)
        self.result: FtpResult | None = None

    def _start(self, now: float) -> None:
        self._send(Msg("FILE_TRANSFER_PROTOCOL", {"target_network": 0, **self._targets(),
                                                  "payload": self.request.pack()}), now)

    def _handle(self, msg: Msg, now: float) -> bool:
        if msg.name != "FILE_TRANSFER_PROTOCOL":
            return False
        reply = FtpPayload.unpack(msg["payload"])
        if reply.opcode not in (FtpOpcode.ACK, FtpOpcode.NAK) or reply.req_opcode != self.request.opcode \
                or reply.seq != (self.request.seq + 1) & 0xFFFF:
            return False
        self._progress(now)
        self._finish(now)
        self.result = FtpResult(self.request, reply, self.timeouts, self._elapsed())
        return True

    def _give_up(self, now: float) -> None:
        self.result = FtpResult(self.request, None, self.timeouts, self._elapsed())
