"""The one message schema of the comap mesh (STYLE.md 5): frozen dataclasses, compact JSON on the wire.

Every message carries an envelope: ``sender`` (vehicle or ground-station id), ``seq`` (a sender-local
sequence number, increasing), ``sent_s`` (the sender's fleet time at sending) and ``version`` (the
schema version, :data:`SCHEMA_VERSION`). On the wire a message is one JSON object
``{"type": <name>, "version": 1, "sender": ..., "seq": ..., "sent_s": ..., <fields>}``.

- Floats are JSON numbers; ``+inf`` / ``-inf`` (prices and bids only: an unable holder's price is
  ``+inf``, a locked task's ``-inf``) travel as the strings ``"inf"`` / ``"-inf"``; NaN never travels.
- Tuples are JSON arrays; ``frozenset[str]`` a sorted array; nested values are objects.
- Decoding is strict: unknown type, other schema version, missing or extra field, wrong type,
  (a field with a default, added to the schema later, may be missing: the default is used),
  NaN, infinity where it is not allowed, bad UTF-8 or JSON, oversize input: each raises a typed
  :class:`MessageError`. :class:`Decoder` counts and drops them instead (a service never crashes on
  what the radio brings).

::

    ComapError
     +-- MessageError
          +-- MalformedMessage       (not JSON, wrong shape, wrong field type, bad value)
          +-- UnknownMessageType     (a "type" this build does not know)
          +-- UnsupportedVersion     (a schema version this build does not speak)

Messages: :class:`VehicleState`, :class:`PlanSummary`, :class:`TaskAnnouncement`,
:class:`ObstacleReport`, :class:`MarketState`, :class:`Claim`, :class:`Grant`, :class:`Release`,
:class:`Reject`, :class:`Ack`, :class:`PrePlan`, :class:`Command`. The auction's protocol is
described in ``docs/auction.md``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import types
import typing
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal, Union, get_args, get_origin

from common.errors import ComapError
from common.types import KeyTarget, Vec3

SCHEMA_VERSION = 1
MAX_MESSAGE_BYTES = 1 << 20  # 1 MiB: anything larger is refused before parsing

TaskStatus = Literal["open", "locked", "done", "abandoned"]
TASK_STATUSES: tuple[TaskStatus, ...] = ("open", "locked", "done", "abandoned")
CommandKind = Literal["start", "hold", "resume", "return"]

_INF = {"inf": True}  # field metadata: this float may be +inf / -inf


class MessageError(ComapError):
    """A byte string that is not a valid comap message."""


class MalformedMessage(MessageError):
    """Not JSON, not an object, a missing / extra / mistyped field, or a forbidden value."""


class UnknownMessageType(MessageError):
    """A ``type`` this build does not know (a newer peer, or garbage)."""


class UnsupportedVersion(MessageError):
    """A schema ``version`` this build does not speak."""


# ----------------------------------------------------------------------------------------------- values


@dataclass(frozen=True)
class TaskInfo:
    """A key target as the fleet knows it once found: what a bidder needs to value it.

    The last three fields extend the schema (defaults: a key target) for a **ring survey** (docs/agent.md
    "Ring surveys"): an orbit round an obstacle that stands at ``position_m`` to map what detours round
    it left unmapped. ``area_lines`` marks an **area task** instead: what a lost vehicle left of an
    area (``position_m``: the first line's start, ``survey_time_s``: their mapping time).
    ``keep_clear_m`` > 0: the obstacle's radius; each vehicle then orbits at
    ``keep_clear_m`` + its own ``R^s`` + a clearance (``survey_radius_m`` is the discoverer's radius, for
    information). ``survey_laps``: the orbit lasts at least this many laps of the radius the vehicle
    flies (``survey_time_s`` is a minimum). ``optional``: worth flying only by a vehicle that still
    finishes before the fleet does (its bid is ``+inf`` otherwise), and never carried by a courier.
    """

    task_id: str
    position_m: Vec3
    sensors: frozenset[str]
    survey_radius_m: float
    survey_time_s: float
    discovered_by: str
    discovered_at_s: float
    survey_laps: float = 0.0
    keep_clear_m: float = 0.0
    optional: bool = False
    # an **area task** (docs/agent.md "Losing a member"): the mapping lines a lost vehicle left of area
    # ``task_id`` and that vehicle's swath; None: a point task
    area_lines: tuple[float, ...] | None = None  # x0, y0, x1, y1 of each line, one after the other
    area_swath_m: float | None = None

    @staticmethod
    def from_key_target(target: KeyTarget, discovered_by: str, discovered_at_s: float) -> TaskInfo:
        p = target.position_m
        return TaskInfo(target.id, (float(p[0]), float(p[1]), float(p[2])), frozenset(target.sensors),
                        float(target.survey_radius_m), float(target.survey_time_s), discovered_by,
                        float(discovered_at_s))


@dataclass(frozen=True)
class TaskRecord:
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
    price_s: float = field(metadata=_INF)
    status: TaskStatus = "open"

    @property
    def stamp(self) -> tuple[int, int]:
        return (self.epoch, self.rev)


@dataclass(frozen=True)
class ClaimRecord:
    """``claimant`` asks the holder of ``(task_id, origin, epoch)`` for the task at ``bid_s``.

    ``t_s`` is the claimant's fleet time when it (re)issued the claim: claims expire, and a newer claim
    of the same claimant replaces its older one (``bid_s = +inf`` withdraws).
    """

    task_id: str
    origin: str
    epoch: int
    claimant: str
    bid_s: float = field(metadata=_INF)
    t_s: float = 0.0


@dataclass(frozen=True)
class PlanLeg:
    """One remaining waypoint of a plan with the time the vehicle expects to pass it."""

    position_m: Vec3
    t_s: float
    kind: Literal["navigation", "mapping", "maneuver"]
    task: str | None


# --------------------------------------------------------------------------------------------- messages


@dataclass(frozen=True)
class VehicleState:
    """``vehicle/<id>/state``: pose, velocity and the vehicle's time, a few Hz."""

    sender: str
    seq: int
    sent_s: float
    t_s: float
    position_m: Vec3
    velocity_m_s: Vec3
    heading_rad: float
    pitch_rad: float
    version: int = SCHEMA_VERSION
    safety_radius_m: float | None = None  # the sender's R^s (optional: peers without it are judged by own)
    paused: bool | None = None  # True: the operator is in command of the sender (it flies no plan; optional)


@dataclass(frozen=True)
class PlanSummary:
    """``vehicle/<id>/plan``: the remaining plan, on change (time-aligned for neighbours' safety checks)."""

    sender: str
    seq: int
    sent_s: float
    plan_rev: int
    tasks: tuple[str, ...]
    legs: tuple[PlanLeg, ...]
    remaining_time_s: float
    flown_time_s: float
    version: int = SCHEMA_VERSION
    # losing a member (optional): when the sender last heard each peer (fleet time), and the peers it
    # holds lost (docs/agent.md "Losing a member")
    heard: tuple[str, ...] | None = None
    heard_s: tuple[float, ...] | None = None  # one per ``heard``
    lost: tuple[str, ...] | None = None


@dataclass(frozen=True)
class TaskAnnouncement:
    """``vehicle/<id>/detections``: a key target found by ``sender`` (discovery)."""

    sender: str
    seq: int
    sent_s: float
    task: TaskInfo
    version: int = SCHEMA_VERSION


@dataclass(frozen=True)
class ObstacleReport:
    """``vehicle/<id>/detections``: an obstacle sensed by ``sender``."""

    sender: str
    seq: int
    sent_s: float
    obstacle_id: str
    center_m: Vec3
    radius_m: float
    height_m: float | None
    seen_s: float
    version: int = SCHEMA_VERSION


@dataclass(frozen=True)
class MarketState:
    """``vehicle/<id>/market``: the sender's whole market belief (gossip; relayed by merging).

    ``records``: the latest record the sender knows of every chain of every task (held or not), so
    the market spreads multi-hop; ``claims``: the best live claim it knows per chain; ``tasks``: the
    description of every task it lists, so a vehicle that never heard the discovery can bid.
    """

    sender: str
    seq: int
    sent_s: float
    records: tuple[TaskRecord, ...]
    claims: tuple[ClaimRecord, ...]
    tasks: tuple[TaskInfo, ...]
    version: int = SCHEMA_VERSION


@dataclass(frozen=True)
class Claim:
    """``auction/<task>``: ``sender`` bids ``claim.bid_s`` for a task and asks holder ``to`` for it."""

    sender: str
    seq: int
    sent_s: float
    to: str
    claim: ClaimRecord
    version: int = SCHEMA_VERSION


@dataclass(frozen=True)
class Grant:
    """``auction/<task>``: the holder hands the task over: ``record`` is epoch + 1 with holder ``to``."""

    sender: str
    seq: int
    sent_s: float
    to: str
    record: TaskRecord
    version: int = SCHEMA_VERSION


@dataclass(frozen=True)
class Release:
    """``auction/<task>``: the holder gives up a chain (``record.status == "abandoned"``).

    Sent when two discoverers' chains meet: the chain that loses the deterministic order is
    released in favour of ``superseded_by`` (the winning chain's origin). Empty: the holder gave the
    task up (no vehicle of the fleet can fly it; ``Auction.give_up``).
    """

    sender: str
    seq: int
    sent_s: float
    record: TaskRecord
    superseded_by: str
    version: int = SCHEMA_VERSION


@dataclass(frozen=True)
class Reject:
    """``auction/<task>``: the holder (or anyone who knows better) refuses a claim.

    ``record`` is the refuser's current record of the claimed chain, so the claimant learns the fresh
    holder, epoch and price at once.
    """

    sender: str
    seq: int
    sent_s: float
    to: str
    record: TaskRecord
    reason: str
    version: int = SCHEMA_VERSION


@dataclass(frozen=True)
class Ack:
    """``auction/<task>``: the new holder confirms it accepted ``(task_id, origin, epoch)``."""

    sender: str
    seq: int
    sent_s: float
    to: str
    task_id: str
    origin: str
    epoch: int
    version: int = SCHEMA_VERSION


@dataclass(frozen=True)
class PrePlan:
    """``gcs/plan``: the ground station's pre-plan; ``plan_json`` is the plan file (common.plan's format)."""

    sender: str
    seq: int
    sent_s: float
    plan_id: str
    plan_json: str
    version: int = SCHEMA_VERSION


@dataclass(frozen=True)
class Command:
    """``gcs/command``: start, hold, resume or return; ``target`` one vehicle id, or None for all."""

    sender: str
    seq: int
    sent_s: float
    command: CommandKind
    target: str | None
    version: int = SCHEMA_VERSION


Msg = Union[  # noqa: UP007 (a runtime alias used in isinstance checks and annotations)
    VehicleState, PlanSummary, TaskAnnouncement, ObstacleReport, MarketState, Claim, Grant, Release,
    Reject, Ack, PrePlan, Command,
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
}
_TYPE_NAME: dict[type[Any], str] = {cls: name for name, cls in MESSAGE_TYPES.items()}
_ENVELOPE = ("version", "sender", "seq", "sent_s")


def type_name(msg: Msg) -> str:
    """The wire ``type`` of a message."""
    return _TYPE_NAME[type(msg)]


def recipient(msg: Msg) -> str | None:
    """The addressee of an addressed message, None for a broadcast."""
    return getattr(msg, "to", None)


# ------------------------------------------------------------------------------------------------ codec


class _Fields:
    """Resolved type hints and inf-permission of one dataclass (cached)."""

    cache: ClassVar[dict[type[Any], _Fields]] = {}

    def __init__(self, cls: type[Any]) -> None:
        hints = typing.get_type_hints(cls)
        self.names = tuple(f.name for f in dataclasses.fields(cls))
        self.optional = {f.name for f in dataclasses.fields(cls)
                         if f.default is not dataclasses.MISSING and f.name != "version"}
        self.none_default = {f.name for f in dataclasses.fields(cls)
                             if f.default is None and f.name in self.optional}
        self.hints = {n: hints[n] for n in self.names}
        self.inf_ok = {f.name for f in dataclasses.fields(cls) if f.metadata.get("inf")}

    @classmethod
    def of(cls, klass: type[Any]) -> _Fields:
        if klass not in cls.cache:
            cls.cache[klass] = _Fields(klass)
        return cls.cache[klass]


def _enc(value: Any, hint: Any, inf_ok: bool) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _enc_obj(value)
    if isinstance(value, float) or (isinstance(value, int) and hint is float):
        v = float(value)
        if math.isnan(v):
            raise MalformedMessage("NaN cannot be sent")
        if math.isinf(v):
            if not inf_ok:
                raise MalformedMessage("infinity is only allowed in prices and bids")
            return "inf" if v > 0 else "-inf"
        return v
    if isinstance(value, frozenset):
        return sorted(value)
    if isinstance(value, tuple):
        if get_origin(hint) is not tuple and type(None) in get_args(hint):
            hint = _optional_of(hint)  # ``tuple[...] | None``: its tuple's arguments, not the union's
        args = get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return [_enc(v, args[0], inf_ok) for v in value]
        return [_enc(v, a, inf_ok) for v, a in zip(value, args, strict=False)]
    return value


def _enc_obj(obj: Any) -> dict[str, Any]:
    meta = _Fields.of(type(obj))
    return {n: _enc(getattr(obj, n), meta.hints[n], n in meta.inf_ok) for n in meta.names}


def _optional_of(hint: Any) -> Any:
    """The one type of ``X | None`` (a union of more than one type is not in the schema)."""
    inner = [a for a in get_args(hint) if a is not type(None)]
    if len(inner) != 1:
        raise _Mismatch
    return inner[0]


@functools.cache
def _fast_enc(hint: Any, inf_ok: bool) -> Callable[[Any], Any]:  # noqa: C901 - one case per type
    """An encoder of ``hint`` built once per type, giving what :func:`_enc` gives; anything it does not
    expect raises (:func:`encode` then runs :func:`_enc_obj`, which says what is wrong)."""
    origin = get_origin(hint)
    isfinite = math.isfinite
    if hint is float:
        def number(v: Any) -> Any:
            t = type(v)
            if t is not float and t is not int:
                raise _Mismatch
            x = float(v)
            if not isfinite(x):
                if inf_ok and x == x:
                    return "inf" if x > 0 else "-inf"
                raise _Mismatch
            return x
        return number
    if hint in (str, int, bool) or origin is Literal:
        def plain(v: Any) -> Any:
            t = type(v)
            if t is not str and t is not int and t is not bool:
                raise _Mismatch
            return v
        return plain
    if origin in (Union, types.UnionType):
        one = _fast_enc(_optional_of(hint), inf_ok)
        return lambda v: None if v is None else one(v)
    if origin is frozenset:
        def fset(v: Any) -> list[Any]:
            if type(v) is not frozenset:
                raise _Mismatch
            return sorted(v)
        return fset
    if origin is tuple:
        args = get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            item = _fast_enc(args[0], inf_ok)

            def variadic(v: Any) -> list[Any]:
                if type(v) is not tuple:
                    raise _Mismatch
                return [item(x) for x in v]
            return variadic
        items = tuple(_fast_enc(a, inf_ok) for a in args)
        n = len(items)

        def fixed(v: Any) -> list[Any]:
            if type(v) is not tuple or len(v) != n:
                raise _Mismatch
            return [f(x) for f, x in zip(items, v, strict=True)]
        return fixed
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        meta = _Fields.of(hint)
        cls: Any = hint
        fields: list[tuple[str, Callable[[Any], Any]]] = []

        def obj(v: Any) -> dict[str, Any]:
            if type(v) is not cls:
                raise _Mismatch
            if not fields:  # built on first use (a dataclass may name a later one)
                fields.extend((n, _fast_enc(meta.hints[n], n in meta.inf_ok)) for n in meta.names)
            d = v.__dict__
            return {n: f(d[n]) for n, f in fields}
        return obj
    raise _Mismatch


def encode(msg: Msg) -> bytes:
    """A message as compact UTF-8 JSON. Raises :class:`MalformedMessage` on NaN or misplaced infinity."""
    name = _TYPE_NAME.get(type(msg))
    if name is None:
        raise UnknownMessageType(f"not a comap message: {type(msg).__name__}")
    try:
        kind: Any = type(msg)  # a class is hashable (functools.cache's key)
        body = _fast_enc(kind, False)(msg)
    except Exception:  # noqa: BLE001 - anything the fast path does not take: the checking encoder
        body = _enc_obj(msg)
    out = {"type": name, "version": body.pop("version")}
    # an optional field left at None is not written: a peer whose schema predates the field still
    # decodes the message (the decoder takes a missing optional field as its default)
    meta = _Fields.of(type(msg))
    out.update((k, v) for k, v in body.items() if not (v is None and k in meta.none_default))
    return json.dumps(out, separators=(",", ":"), allow_nan=False, ensure_ascii=False).encode("utf-8")


def _fail(path: str, what: str) -> MalformedMessage:
    return MalformedMessage(f"{path}: {what}")


def _dec(raw: Any, hint: Any, path: str, inf_ok: bool) -> Any:
    origin = get_origin(hint)
    if hint is str:
        if not isinstance(raw, str):
            raise _fail(path, f"expected a string, got {type(raw).__name__}")
        return raw
    if hint is bool:
        if not isinstance(raw, bool):
            raise _fail(path, f"expected a boolean, got {type(raw).__name__}")
        return raw
    if hint is int:
        if not isinstance(raw, int) or isinstance(raw, bool):
            raise _fail(path, f"expected an integer, got {type(raw).__name__}")
        return raw
    if hint is float:
        if isinstance(raw, str) and inf_ok and raw in ("inf", "-inf"):
            return math.inf if raw == "inf" else -math.inf
        if not isinstance(raw, (int, float)) or isinstance(raw, bool):
            raise _fail(path, f"expected a number, got {type(raw).__name__}")
        v = float(raw)
        if not math.isfinite(v):
            raise _fail(path, "not a finite number")
        return v
    if hint is type(None):
        if raw is not None:
            raise _fail(path, "expected null")
        return None
    if origin in (Union, types.UnionType):
        args = get_args(hint)
        if raw is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        if len(inner) != 1:
            raise _fail(path, "unsupported union in schema")
        return _dec(raw, inner[0], path, inf_ok)
    if origin is Literal:
        allowed = get_args(hint)
        if not isinstance(raw, str) or raw not in allowed:
            raise _fail(path, f"must be one of {list(allowed)}, got {raw!r}")
        return raw
    if origin is frozenset:
        if not isinstance(raw, list):
            raise _fail(path, "expected an array")
        (arg,) = get_args(hint)
        return frozenset(_dec(v, arg, f"{path}[{i}]", inf_ok) for i, v in enumerate(raw))
    if origin is tuple:
        if not isinstance(raw, list):
            raise _fail(path, "expected an array")
        args = get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_dec(v, args[0], f"{path}[{i}]", inf_ok) for i, v in enumerate(raw))
        if len(raw) != len(args):
            raise _fail(path, f"expected {len(args)} items, got {len(raw)}")
        pairs = enumerate(zip(raw, args, strict=True))
        return tuple(_dec(v, a, f"{path}[{i}]", inf_ok) for i, (v, a) in pairs)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        if not isinstance(raw, dict):
            raise _fail(path, "expected an object")
        return _dec_obj(raw, hint, path)
    raise _fail(path, f"unsupported schema type {hint!r}")  # pragma: no cover (a schema bug)


def _dec_obj(raw: dict[str, Any], cls: type[Any], path: str) -> Any:
    meta = _Fields.of(cls)
    missing = [n for n in meta.names if n not in raw and n not in meta.optional]
    extra = [k for k in raw if k not in meta.names]
    if missing:
        raise _fail(path or cls.__name__, f"missing field(s) {missing}")
    if extra:
        raise _fail(path or cls.__name__, f"unknown field(s) {extra}")
    prefix = f"{path}." if path else ""
    values = {n: _dec(raw[n], meta.hints[n], prefix + n, n in meta.inf_ok) for n in meta.names if n in raw}
    return cls(**values)


class _Mismatch(Exception):
    """The fast decoder met something it does not take: the checking decoder says what (or takes it)."""


@functools.cache
def _fast(hint: Any, inf_ok: bool) -> Callable[[Any], Any]:  # noqa: C901 - one case per schema type
    """A decoder of ``hint`` built once per type: the same checks as :func:`_dec` without the error
    paths (it raises :class:`_Mismatch`; :func:`decode` then runs :func:`_dec_obj` for the message)."""
    origin = get_origin(hint)
    isfinite = math.isfinite
    if hint in (str, bool, int):
        exact = hint

        def scalar(raw: Any) -> Any:
            if type(raw) is not exact:
                raise _Mismatch
            return raw
        return scalar
    if hint is float:
        def number(raw: Any) -> float:
            t = type(raw)
            if t is float:
                if not isfinite(raw):
                    raise _Mismatch
                return raw
            if t is int:
                return float(raw)
            if inf_ok and t is str and raw in ("inf", "-inf"):
                return math.inf if raw == "inf" else -math.inf
            raise _Mismatch
        return number
    if hint is type(None):
        def none(raw: Any) -> None:
            if raw is not None:
                raise _Mismatch
        return none
    if origin in (Union, types.UnionType):
        one = _fast(_optional_of(hint), inf_ok)
        nullable = type(None) in get_args(hint)

        def optional(raw: Any) -> Any:
            if raw is None and nullable:
                return None
            return one(raw)
        return optional
    if origin is Literal:
        allowed = frozenset(get_args(hint))

        def literal(raw: Any) -> Any:
            if type(raw) is not str or raw not in allowed:
                raise _Mismatch
            return raw
        return literal
    if origin is frozenset:
        (arg,) = get_args(hint)
        item = _fast(arg, inf_ok)

        def fset(raw: Any) -> frozenset[Any]:
            if type(raw) is not list:
                raise _Mismatch
            return frozenset(map(item, raw))
        return fset
    if origin is tuple:
        args = get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            item = _fast(args[0], inf_ok)

            def variadic(raw: Any) -> tuple[Any, ...]:
                if type(raw) is not list:
                    raise _Mismatch
                return tuple(map(item, raw))
            return variadic
        items = tuple(_fast(a, inf_ok) for a in args)
        n = len(items)
        if all(a is float for a in args) and not inf_ok:
            def floats(raw: Any) -> tuple[float, ...]:
                if type(raw) is not list or len(raw) != n:
                    raise _Mismatch
                out = tuple(float(v) if type(v) is int else v for v in raw)
                for v in out:
                    if type(v) is not float or not isfinite(v):
                        raise _Mismatch
                return out
            return floats

        def fixed(raw: Any) -> tuple[Any, ...]:
            if type(raw) is not list or len(raw) != n:
                raise _Mismatch
            return tuple(f(v) for f, v in zip(items, raw, strict=True))
        return fixed
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        meta = _Fields.of(hint)
        cls: Any = hint
        names = frozenset(meta.names)
        required = frozenset(n for n in meta.names if n not in meta.optional)
        fields: dict[str, Callable[[Any], Any]] = {}
        # plain frozen dataclasses (no __post_init__, no slots, defaults only by value) are filled directly
        dfields = dataclasses.fields(cls)
        direct = (not hasattr(cls, "__post_init__") and not hasattr(cls, "__slots__")
                  and all(f.default_factory is dataclasses.MISSING for f in dfields))
        defaults = {f.name: f.default for f in dfields if f.default is not dataclasses.MISSING}
        new = object.__new__

        def obj(raw: Any) -> Any:
            if type(raw) is not dict:
                raise _Mismatch
            keys = raw.keys()
            if not required <= keys or not keys <= names:
                raise _Mismatch
            if not fields:  # built on first use: a dataclass may name itself (or a later one)
                fields.update({n: _fast(meta.hints[n], n in meta.inf_ok) for n in meta.names})
            values = {k: fields[k](v) for k, v in raw.items()}
            if direct:  # what the generated __init__ does, without its per-field object.__setattr__
                out = new(cls)
                d = out.__dict__
                d.update(defaults)
                d.update(values)
                return out
            return cls(**values)
        return obj
    raise _Mismatch


def decode(data: bytes | bytearray | memoryview | str) -> Msg:
    """Parse one message. Raises :class:`MalformedMessage`, :class:`UnknownMessageType` or
    :class:`UnsupportedVersion`; never anything else."""
    try:
        raw_bytes = data.encode("utf-8", errors="replace") if isinstance(data, str) else bytes(data)
        size = len(raw_bytes)
        if size > MAX_MESSAGE_BYTES:
            raise MalformedMessage(f"message of {size} bytes exceeds {MAX_MESSAGE_BYTES}")
        text = raw_bytes.decode("utf-8")
        obj = json.loads(text, parse_constant=_no_constant)
    except MessageError:
        raise
    except (UnicodeDecodeError, ValueError, RecursionError, TypeError) as exc:
        raise MalformedMessage(f"not JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise MalformedMessage("a message is a JSON object")
    name = obj.pop("type", None)
    if not isinstance(name, str):
        raise MalformedMessage("missing or non-string 'type'")
    cls = MESSAGE_TYPES.get(name)
    if cls is None:
        raise UnknownMessageType(f"unknown message type {name!r}")
    version = obj.get("version")
    if not isinstance(version, int) or isinstance(version, bool):
        raise MalformedMessage("missing or non-integer 'version'")
    if version != SCHEMA_VERSION:
        raise UnsupportedVersion(f"{name} version {version} (this build speaks {SCHEMA_VERSION})")
    try:
        try:
            schema: Any = cls
            msg = _fast(schema, False)(obj)
        except Exception:  # noqa: BLE001 - anything the fast path does not take: the checking decoder
            # names the field at fault (or takes the message)
            msg = _dec_obj(obj, cls, "")
    except RecursionError:
        raise MalformedMessage("nested too deeply") from None
    if not msg.sender:
        raise MalformedMessage("sender: must not be empty")
    if msg.seq < 0:
        raise MalformedMessage(f"seq: must be >= 0, got {msg.seq}")
    return typing.cast(Msg, msg)


def _no_constant(name: str) -> Any:
    raise MalformedMessage(f"JSON constant {name} is not allowed")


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
    "Release", "Reject", "Ack", "PrePlan", "Command", "Msg", "MESSAGE_TYPES",
    "type_name", "recipient", "encode", "decode", "Decoder",
]
