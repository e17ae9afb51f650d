"""The one message schema of the comap mesh: typed ``msgspec`` structs, MessagePack on the wire.

Each message type is defined once, below, as a frozen :class:`msgspec.Struct`; the same definition
encodes it, decodes it and validates it on decoding (field types, finite numbers, the allowed words
of a status or a command, a non-empty sender, ``seq >= 0``): there is no other codec. The wire
format is documented in ``docs/mesh.md``; in short, a message is the MessagePack array

    [SCHEMA_VERSION, [tag, sender, seq, sent_s, <the type's fields in order>]]

with the type's integer ``tag`` (:data:`MESSAGE_TAGS`) first and nested values (records, claims,
task descriptions, plan legs) arrays of their fields in order too. Trailing fields still at their
default are not written, so a peer whose schema predates a field added at the end with a default
decodes the message; decoding fills in the default.

- Floats are IEEE doubles. NaN never travels; ``+inf`` / ``-inf`` only in prices and bids (an unable
  holder's price is ``+inf``, a locked task's ``-inf``).
- Tuples and ``frozenset[str]`` (sorted) are arrays; ``None`` is nil.
- Decoding is strict: another schema version, unknown tag, missing or extra field, wrong type, NaN,
  infinity where it is not allowed, bad UTF-8 or MessagePack, oversize input: each raises a typed
  :class:`MessageError` naming the message type and the field (``market_state.records[0].price_s:
  ...``). :class:`Decoder` counts and drops them instead (a service never crashes on what the radio
  brings). :func:`encode` refuses what a receiver would refuse.

::

    ComapError
     +-- MessageError
          +-- MalformedMessage       (not MessagePack, wrong shape, wrong field type, bad value)
          +-- UnknownMessageType     (a tag this build does not know)
          +-- UnsupportedVersion     (a schema version this build does not speak)

Messages: :class:`VehicleState`, :class:`PlanSummary`, :class:`TaskAnnouncement`,
:class:`ObstacleReport`, :class:`MarketState`, :class:`Claim`, :class:`Grant`, :class:`Release`,
:class:`Reject`, :class:`Ack`, :class:`PrePlan`, :class:`Command`, :class:`PlanRelay`. The auction's
protocol is described in ``docs/auction.md``.
"""

from __future__ import annotations

import math
import numbers
import re
import types
from collections import Counter
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import msgspec

from common.errors import ComapError
from common.limits import MAX_PLAN_COORD_M, MAX_PLAN_SPEED_M_S
from common.types import KeyTarget

SCHEMA_VERSION = 2  # 1 was the JSON wire format (docs/mesh.md)
MAX_MESSAGE_BYTES = 1 << 20  # 1 MiB: anything larger is refused before parsing

TaskStatus = Literal["open", "locked", "done", "abandoned"]
TASK_STATUSES: tuple[TaskStatus, ...] = ("open", "locked", "done", "abandoned")
CommandKind = Literal["start", "hold", "resume", "return", "land", "relaunch"]

# Every float on the wire is finite and within a range its unit gives (a bound refuses NaN too): no
# position beyond the local frame, no speed no airframe flies, no time past the year 2286. A price or
# bid may also be +inf / -inf (NaN and other values beyond the time range are refused after decoding).
MAX_COORD_M = MAX_PLAN_COORD_M  # 1e7 m: a position, a radius, a height
MAX_SPEED_M_S = MAX_PLAN_SPEED_M_S  # 1000 m/s
MAX_TIME_S = 1e10  # s: fleet time may be Unix time (GPS)
MAX_ANGLE_RAD = 1e4
MAX_NUMBER = 1e12  # any other float (a lap count)

Metres = Annotated[float, msgspec.Meta(ge=-MAX_COORD_M, le=MAX_COORD_M)]
Speed = Annotated[float, msgspec.Meta(ge=-MAX_SPEED_M_S, le=MAX_SPEED_M_S)]
Seconds = Annotated[float, msgspec.Meta(ge=-MAX_TIME_S, le=MAX_TIME_S)]
Angle = Annotated[float, msgspec.Meta(ge=-MAX_ANGLE_RAD, le=MAX_ANGLE_RAD)]
Finite = Annotated[float, msgspec.Meta(ge=-MAX_NUMBER, le=MAX_NUMBER)]
Price = float  # a price or a bid in seconds, or +inf / -inf (checked after decoding)
Vec3M = tuple[Metres, Metres, Metres]
Vec3V = tuple[Speed, Speed, Speed]
Id = Annotated[str, msgspec.Meta(min_length=1)]


class MessageError(ComapError):
    """A byte string that is not a valid comap message."""


class MalformedMessage(MessageError):
    """Not MessagePack, not a message frame, a missing / extra / mistyped field, or a forbidden value."""


class UnknownMessageType(MessageError):
    """A type tag this build does not know (a newer peer, or garbage)."""


class UnsupportedVersion(MessageError):
    """A schema ``version`` this build does not speak."""


class _Value(msgspec.Struct, frozen=True, array_like=True):
    """A value of the schema: immutable, hashable, an array of its fields on the wire."""


class _Message(_Value, frozen=True):
    """What every message carries first: ``sender`` (vehicle or ground-station id), ``seq`` (a
    sender-local sequence number, increasing) and ``sent_s`` (the sender's fleet time at sending)."""

    sender: Id
    seq: Annotated[int, msgspec.Meta(ge=0)]
    sent_s: Seconds


# ----------------------------------------------------------------------------------------------- values


class TaskInfo(_Value, frozen=True):
    """A key target as the fleet knows it once found: what a bidder needs to value it.

    The last three fields extend the schema (defaults: a key target) for a **ring survey** (docs/agent.md
    "Ring surveys"): an orbit round an obstacle that stands at ``position_m`` to map what detours round
    it left unmapped. ``area_lines_m`` marks an **area task** instead: what a lost vehicle left of an
    area (``position_m``: the first line's start, ``survey_time_s``: their mapping time).
    ``keep_clear_m`` > 0: the obstacle's radius; each vehicle then orbits at
    ``keep_clear_m`` + its own ``R^s`` + a clearance (``survey_radius_m`` is the discoverer's radius, for
    information). ``survey_laps``: the orbit lasts at least this many laps of the radius the vehicle
    flies (``survey_time_s`` is a minimum). ``optional``: worth flying only by a vehicle that still
    finishes before the fleet does (its bid is ``+inf`` otherwise), and never carried by a courier.
    """

    task_id: str
    position_m: Vec3M
    sensors: frozenset[str]
    survey_radius_m: Metres
    survey_time_s: Seconds
    discovered_by: str
    discovered_at_s: Seconds
    survey_laps: Finite = 0.0
    keep_clear_m: Metres = 0.0
    optional: bool = False
    # an **area task** (docs/agent.md "Losing a member"): the mapping lines a lost vehicle left of area
    # ``task_id`` and that vehicle's swath; None: a point task
    area_lines_m: tuple[Metres, ...] | None = None  # x0, y0, x1, y1 of each line, one after the other
    area_swath_m: Metres | None = None

    @staticmethod
    def from_key_target(target: KeyTarget, discovered_by: str, discovered_at_s: float) -> TaskInfo:
        p = target.position_m
        return TaskInfo(target.id, (float(p[0]), float(p[1]), float(p[2])), frozenset(target.sensors),
                        float(target.survey_radius_m), float(target.survey_time_s), discovered_by,
                        float(discovered_at_s))


class TaskRecord(_Value, frozen=True):
    """One vehicle's belief about one ownership chain of a task (see docs/auction.md).

    A chain is started by one discoverer (``origin``); ``epoch`` counts hand-overs (and the final
    abandon), ``rev`` counts the holder's own updates within an epoch (price, lock, done). Records of
    one chain are totally ordered by ``(epoch, rev)`` because each has exactly one writer: the holder
    of ``epoch`` writes its revs and the record of ``epoch + 1`` (a grant or an abandon).
    """

    task_id: str
    origin: str
    epoch: int
    rev: int
    holder: str | None
    price_s: Price
    status: TaskStatus = "open"

    @property
    def stamp(self) -> tuple[int, int]:
        return (self.epoch, self.rev)


class ClaimRecord(_Value, frozen=True):
    """``claimant`` asks the holder of ``(task_id, origin, epoch)`` for the task at ``bid_s``.

    ``t_s`` is the claimant's fleet time when it (re)issued the claim: claims expire, and a newer claim
    of the same claimant replaces its older one (``bid_s = +inf`` withdraws).
    """

    task_id: str
    origin: str
    epoch: int
    claimant: str
    bid_s: Price
    t_s: Seconds = 0.0


class PlanLeg(_Value, frozen=True):
    """One remaining waypoint of a plan with the time the vehicle expects to pass it."""

    position_m: Vec3M
    t_s: Seconds
    kind: Literal["navigation", "mapping", "maneuver"]
    task: str | None


# --------------------------------------------------------------------------------------------- messages


class VehicleState(_Message, frozen=True, tag=1):
    """``vehicle/<id>/state``: pose, velocity and the vehicle's time, a few Hz."""

    t_s: Seconds
    position_m: Vec3M
    velocity_m_s: Vec3V
    heading_rad: Angle
    pitch_rad: Angle
    safety_radius_m: Metres | None = None  # the sender's R^s (optional: peers without it are judged by own)
    paused: bool | None = None  # True: the operator is in command of the sender (it flies no plan; optional)
    # what the ground station's monitor shows (optional; absent from senders that do not know it)
    mode: str | None = None  # the autopilot's flight mode, e.g. "AUTO.MISSION"
    armed: bool | None = None
    airborne: bool | None = None
    battery_frac: Finite | None = None  # 0..1 from the sender (the schema bounds only its magnitude)
    task: Id | None = None  # the task (area or key target) of the line being flown
    progress_frac: Finite | None = None  # plan flown / (flown + remaining), 0..1
    peers: tuple[Id, ...] | None = None  # vehicles heard within contact_timeout_s (in radio reach)
    # True: finished, it holds a task and waits on the ground for the ground station's ``relaunch``
    # (optional; last, so the array on the wire only grows)
    awaiting_approval: bool | None = None


class PlanSummary(_Message, frozen=True, tag=2):
    """``vehicle/<id>/plan``: the remaining plan, on change (time-aligned for neighbours' safety checks)."""

    plan_rev: int
    tasks: tuple[str, ...]
    legs: tuple[PlanLeg, ...]
    remaining_time_s: Seconds
    flown_time_s: Seconds
    # losing a member (optional): when the sender last heard each peer (fleet time), and the peers it
    # holds lost (docs/agent.md "Losing a member")
    heard: tuple[Id, ...] | None = None
    heard_s: tuple[Seconds, ...] | None = None  # one per ``heard``
    lost: tuple[Id, ...] | None = None
    # (optional) the sender's pre-planned areas it has mapped itself, every line of them flown: a
    # survivor that took one over while it thought the sender lost drops what it has not flown of it
    mapped: tuple[Id, ...] | None = None
    # (optional) one per ``lost``: the latest the sender knows anyone heard that peer; its verdict
    # stands on the silence since (a receiver that knows of a later hearing judges for itself)
    lost_s: tuple[Seconds, ...] | None = None
    # (optional) the peers whose plan the sender holds a copy of, and when each copy was sent (one per
    # ``copies``): a neighbour holding a newer copy of a silent peer relays it (:class:`PlanRelay`)
    copies: tuple[Id, ...] | None = None
    copies_s: tuple[Seconds, ...] | None = None


class TaskAnnouncement(_Message, frozen=True, tag=3):
    """``vehicle/<id>/detections``: a key target found by ``sender`` (discovery)."""

    task: TaskInfo


class ObstacleReport(_Message, frozen=True, tag=4):
    """``vehicle/<id>/detections``: an obstacle sensed by ``sender``."""

    obstacle_id: str
    center_m: Vec3M
    radius_m: Metres
    height_m: Metres | None
    seen_s: Seconds


class MarketState(_Message, frozen=True, tag=5):
    """``vehicle/<id>/market``: the sender's whole market belief (gossip; relayed by merging).

    ``records``: the latest record the sender knows of every chain of every task (held or not), so
    the market spreads multi-hop; ``claims``: the best live claim it knows per chain; ``tasks``: the
    description of every task it lists, so a vehicle that never heard the discovery can bid.
    """

    records: tuple[TaskRecord, ...]
    claims: tuple[ClaimRecord, ...]
    tasks: tuple[TaskInfo, ...]


class Claim(_Message, frozen=True, tag=6):
    """``auction/<task>``: ``sender`` bids ``claim.bid_s`` for a task and asks holder ``to`` for it."""

    to: str
    claim: ClaimRecord


class Grant(_Message, frozen=True, tag=7):
    """``auction/<task>``: the holder hands the task over: ``record`` is epoch + 1 with holder ``to``."""

    to: str
    record: TaskRecord


class Release(_Message, frozen=True, tag=8):
    """``auction/<task>``: the holder gives up a chain (``record.status == "abandoned"``).

    Sent when two discoverers' chains meet: the chain that loses the deterministic order is
    released in favour of ``superseded_by`` (the winning chain's origin). Empty: the holder gave the
    task up (no vehicle of the fleet can fly it; ``Auction.give_up``).
    """

    record: TaskRecord
    superseded_by: str


class Reject(_Message, frozen=True, tag=9):
    """``auction/<task>``: the holder (or anyone who knows better) refuses a claim.

    ``record`` is the refuser's current record of the claimed chain, so the claimant learns the fresh
    holder, epoch and price at once.
    """

    to: str
    record: TaskRecord
    reason: str


class Ack(_Message, frozen=True, tag=10):
    """``auction/<task>``: the new holder confirms it accepted ``(task_id, origin, epoch)``."""

    to: str
    task_id: str
    origin: str
    epoch: int


class PrePlan(_Message, frozen=True, tag=11):
    """``gcs/plan``: the ground station's pre-plan; ``plan_json`` is the plan file (common.plan's format)."""

    plan_id: str
    plan_json: str


class Command(_Message, frozen=True, tag=12):
    """``gcs/command``: start, hold, resume, return, land or relaunch (the approval of one relaunch of a
    landed vehicle); ``target`` one vehicle id, or None for all."""

    command: CommandKind
    target: str | None


class RelaySeal(_Value, frozen=True):
    """The signature a plan's own sender put on it (its signed envelope's ``seq`` and Ed25519
    ``signature``, docs/security.md), carried with a relayed copy so that the copy stays its words."""

    seq: Annotated[int, msgspec.Meta(ge=0)]
    signature: bytes


class PlanRelay(_Message, frozen=True, tag=13):
    """``vehicle/<id>/relay``: ``sender`` relays the newest plan it holds of a peer silent to it
    (docs/agent.md "Losing a member"): ``plan`` exactly as that peer sent it, and on a signed mesh the
    peer's own signature of it (``seal``; filled in by the sender's mesh adapter from the envelope it
    received, checked by the receiver's: docs/security.md "Relayed plans")."""

    plan: PlanSummary
    seal: RelaySeal | None = None


Msg = Union[  # noqa: UP007 (a runtime alias used in isinstance checks and annotations)
    VehicleState, PlanSummary, TaskAnnouncement, ObstacleReport, MarketState, Claim, Grant, Release,
    Reject, Ack, PrePlan, Command, PlanRelay,
]

MESSAGE_TYPES: dict[str, type[Any]] = {
    "vehicle_state": VehicleState,
    "plan_summary": PlanSummary,
    "task_announcement": TaskAnnouncement,
    "obstacle_report": ObstacleReport,
    "market_state": MarketState,
    "claim": Claim,
    "grant": Grant,
    "release": Release,
    "reject": Reject,
    "ack": Ack,
    "preplan": PrePlan,
    "command": Command,
    "plan_relay": PlanRelay,
}
_TYPE_NAME: dict[type[Any], str] = {cls: name for name, cls in MESSAGE_TYPES.items()}
MESSAGE_TAGS: dict[str, int] = {name: cls.__struct_config__.tag for name, cls in MESSAGE_TYPES.items()}
_BY_TAG: dict[int, str] = {tag: name for name, tag in MESSAGE_TAGS.items()}


def type_name(msg: Msg) -> str:
    """The name of a message's type (``vehicle_state``, ...; its wire tag is :data:`MESSAGE_TAGS`)."""
    return _TYPE_NAME[type(msg)]


def recipient(msg: Msg) -> str | None:
    """The addressee of an addressed message, None for a broadcast."""
    return getattr(msg, "to", None)


# ------------------------------------------------------------------------------------------------ codec


class _Frame(msgspec.Struct, frozen=True, array_like=True, forbid_unknown_fields=True):
    version: int
    msg: Msg


class _Header(msgspec.Struct, frozen=True, array_like=True, forbid_unknown_fields=True):
    version: int
    body: msgspec.Raw


class _Tag(msgspec.Struct, frozen=True, array_like=True):  # the first item of a body; the rest unread
    tag: int


def _enc_hook(value: Any) -> Any:
    """numpy scalars (and other ``numbers``) travel as the plain int / float they stand for."""
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    raise TypeError(f"a {type(value).__name__} cannot be sent")


_ENCODER = msgspec.msgpack.Encoder(enc_hook=_enc_hook, order="deterministic")
_FRAME = msgspec.msgpack.Decoder(_Frame)
_HEADER = msgspec.msgpack.Decoder(_Header)
_TAG = msgspec.msgpack.Decoder(_Tag)
_BODY: dict[int, msgspec.msgpack.Decoder[Any]] = {
    MESSAGE_TAGS[name]: msgspec.msgpack.Decoder(cls) for name, cls in MESSAGE_TYPES.items()}


def encode(msg: Msg) -> bytes:
    """A message as its MessagePack frame. Raises :class:`MessageError` on anything a receiver would
    refuse (NaN, a misplaced infinity, an empty sender, a value of the wrong type, ...)."""
    name = _TYPE_NAME.get(type(msg))
    if name is None:
        raise UnknownMessageType(f"not a comap message: {type(msg).__name__}")
    try:
        data = _ENCODER.encode((SCHEMA_VERSION, msg))
    except Exception as exc:  # noqa: BLE001 - a value msgpack cannot carry (an int beyond 64 bits, ...)
        raise MalformedMessage(f"{name}: cannot be encoded: {exc}") from None
    decode(data)  # the receiver's checks, so that nothing leaves that a peer would drop
    return data


_AT = re.compile(r"^(?P<what>.*?)(?: - at `\$(?P<path>(?:\[\d+\])*)`)?$", re.S)
_OUT_OF_RANGE = re.compile(r"^Expected `float` [<>]= (?P<bound>-?[0-9.e+]+)$")
_SHORT = re.compile(r"^Expected `array` of at least length (?P<n>\d+), got (?P<got>\d+)$")


def _strip(hint: Any) -> Any:
    """``X`` of ``Annotated[X, ...]`` and of ``X | None``."""
    while True:
        origin = get_origin(hint)
        if origin is Annotated:
            hint = get_args(hint)[0]
        elif origin is Union or origin is types.UnionType:
            inner = [a for a in get_args(hint) if a is not type(None)]
            if len(inner) != 1:
                return hint
            hint = inner[0]
        else:
            return hint


def _fields(cls: type[Any]) -> list[tuple[str, Any]]:
    """``(name, type)`` of a struct's fields in wire order (after its tag, if it has one)."""
    return [(f.name, f.type) for f in msgspec.structs.fields(cls)]


def _where(cls: type[Any], indices: list[int]) -> tuple[str, Any]:
    """The field path (``records[0].price_s``) of a wire path (``[5][0][5]``) in ``cls``, and its type."""
    path, tagged = "", True
    hint: Any = cls
    for i in indices:
        hint = _strip(hint)
        if isinstance(hint, type) and issubclass(hint, msgspec.Struct):
            fields = _fields(hint)
            j = i - 1 if tagged else i
            tagged = False
            if j < 0:
                return path + ("." if path else "") + "<tag>", int
            if j >= len(fields):
                return path + f"[{i}]", None
            name, hint = fields[j]
            path += ("." if path else "") + name
        else:
            args = get_args(hint)
            if get_origin(hint) is tuple and not (len(args) == 2 and args[1] is Ellipsis):
                hint = args[i] if i < len(args) else None
            else:
                hint = args[0] if args else None
            path += f"[{i}]"
    return path, hint


def _explain(name: str, cls: type[Any], error: str) -> str:
    """msgspec's error (``Expected ... - at `$[5][0][5]```) with the message type and field names."""
    m = _AT.match(error)
    what, wire = (m.group("what"), m.group("path") or "") if m else (error, "")
    indices = [int(x) for x in re.findall(r"\[(\d+)\]", wire)]
    path, hint = _where(cls, indices)
    inner = _strip(hint) if indices else cls
    n = _SHORT.match(what)
    if n and isinstance(inner, type) and issubclass(inner, msgspec.Struct):  # trailing fields missing
        names = [f for f, _ in _fields(inner)]
        shift = 1 if inner is cls else 0  # the message's tag comes first
        have, need = int(n.group("got")) - shift, int(n.group("n")) - shift
        what = f"missing field(s) {names[max(have, 0):need]}"
    r = _OUT_OF_RANGE.match(what)
    if r:
        what = f"expected a finite number within +-{abs(float(r.group('bound'))):g}"
    where = f"{name}.{path}" if path else name
    return f"{where}: {what}"


def _check_prices(msg: Any) -> None:
    """NaN is no price, nor a finite price beyond the time range (infinities are): the one check
    the field types cannot say."""
    fields: list[tuple[str, float]] = []
    if isinstance(msg, MarketState):
        fields += [(f"records[{i}].price_s", r.price_s) for i, r in enumerate(msg.records)]
        fields += [(f"claims[{i}].bid_s", c.bid_s) for i, c in enumerate(msg.claims)]
    elif isinstance(msg, Claim):
        fields.append(("claim.bid_s", msg.claim.bid_s))
    elif isinstance(msg, Grant | Release | Reject):
        fields.append(("record.price_s", msg.record.price_s))
    for path, value in fields:
        if value != value:
            raise MalformedMessage(f"{type_name(msg)}.{path}: not a number (NaN)")
        if MAX_TIME_S < abs(value) < math.inf:
            raise MalformedMessage(f"{type_name(msg)}.{path}: expected +-inf or a number within "
                                   f"+-{MAX_TIME_S:g}")


def _reason(exc: Exception) -> str:
    if isinstance(exc, UnicodeDecodeError):
        return f"a string that is not UTF-8 ({exc.reason})"
    if isinstance(exc, RecursionError):
        return "nested too deeply"
    return str(exc) if isinstance(exc, msgspec.DecodeError) else f"{type(exc).__name__}: {exc}"


def _diagnose(data: bytes) -> MessageError:
    """Why ``data`` is no valid message: the frame, the version, the tag, then the type's own fields."""
    if data[:1] == b"{":
        return UnsupportedVersion(f"a JSON message (schema version 1); this build speaks version "
                                  f"{SCHEMA_VERSION} (MessagePack)")
    try:
        header = _HEADER.decode(data)
    except Exception as exc:  # noqa: BLE001 - whatever the parser says of these bytes
        return MalformedMessage(f"not a message frame [version, body]: {_reason(exc)}")
    if header.version != SCHEMA_VERSION:
        return UnsupportedVersion(f"schema version {header.version} (this build speaks {SCHEMA_VERSION})")
    body = bytes(header.body)
    try:
        tag = _TAG.decode(body).tag
    except Exception as exc:  # noqa: BLE001
        return MalformedMessage(f"the body is no [tag, ...] array: {_reason(exc)}")
    name = _BY_TAG.get(tag)
    if name is None:
        return UnknownMessageType(f"unknown message type tag {tag}")
    try:
        _BODY[tag].decode(body)
    except msgspec.ValidationError as exc:
        return MalformedMessage(_explain(name, MESSAGE_TYPES[name], str(exc)))
    except Exception as exc:  # noqa: BLE001
        return MalformedMessage(f"{name}: {_reason(exc)}")
    return MalformedMessage(f"{name}: refused")  # pragma: no cover (the frame decoder and this agree)


def decode(data: bytes | bytearray | memoryview | str) -> Msg:
    """Parse one message. Raises :class:`MalformedMessage`, :class:`UnknownMessageType` or
    :class:`UnsupportedVersion`; never anything else."""
    raw = data.encode("utf-8", errors="replace") if isinstance(data, str) else bytes(data)
    if len(raw) > MAX_MESSAGE_BYTES:
        raise MalformedMessage(f"message of {len(raw)} bytes exceeds {MAX_MESSAGE_BYTES}")
    try:
        frame = _FRAME.decode(raw)
    except Exception:  # noqa: BLE001 - DecodeError, bad UTF-8, RecursionError, ...: say which and why
        raise _diagnose(raw) from None
    if frame.version != SCHEMA_VERSION:
        raise UnsupportedVersion(f"schema version {frame.version} (this build speaks {SCHEMA_VERSION})")
    _check_prices(frame.msg)
    return frame.msg


class Decoder:
    """Decode what the bus delivers; count and drop anything that is not a valid message.

    ``accepted`` counts good messages, ``dropped`` bad ones by exception class name, ``last_error`` keeps
    the latest reason (for a status line). Never raises on input.
    """

    def __init__(self) -> None:
        self.accepted = 0
        self.dropped: Counter[str] = Counter()
        self.last_error: str | None = None

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())

    def decode(self, data: bytes | bytearray | memoryview | str) -> Msg | None:
        try:
            msg = decode(data)
        except MessageError as exc:
            self.dropped[type(exc).__name__] += 1
            self.last_error = str(exc)
            return None
        except Exception as exc:  # noqa: BLE001 - defence in depth: nothing from the radio may crash us
            self.dropped["InternalError"] += 1
            self.last_error = f"{type(exc).__name__}: {exc}"
            return None
        self.accepted += 1
        return msg


__all__ = [
    "SCHEMA_VERSION", "MAX_MESSAGE_BYTES", "TaskStatus", "TASK_STATUSES", "CommandKind",
    "MessageError", "MalformedMessage", "UnknownMessageType", "UnsupportedVersion",
    "TaskInfo", "TaskRecord", "ClaimRecord", "PlanLeg",
    "VehicleState", "PlanSummary", "TaskAnnouncement", "ObstacleReport", "MarketState", "Claim", "Grant",
    "Release", "Reject", "Ack", "PrePlan", "Command", "PlanRelay", "RelaySeal", "Msg", "MESSAGE_TYPES",
    "MESSAGE_TAGS",
    "type_name", "recipient", "encode", "decode", "Decoder",
]
