"""The vehicle side of the MAVLink mission protocol as a pure state machine: ``feed(msg, now)`` and
``poll(now)`` return the messages to send; no sockets, no clock reads.

Upload (GCS -> vehicle): MISSION_COUNT, then for each item MISSION_REQUEST_INT -> MISSION_ITEM_INT
(or the legacy MISSION_ITEM), then MISSION_ACK. A request that gets no answer within ``timeout_s`` is
sent again, up to ``retries`` times; then the upload is abandoned with MISSION_ACK
OPERATION_CANCELLED. An item out of sequence is answered by re-requesting the expected one. A bad
item (unsupported command or frame, latitude/longitude out of range, NaN altitude) ends the upload
with the matching MAV_MISSION_RESULT. A second GCS that starts a transfer while one is running gets
MISSION_ACK DENIED. The last item arriving again after the final ACK (the ACK was lost) is
answered with the same ACK.

Download (vehicle -> GCS): MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT (or
MISSION_REQUEST) -> the item; the GCS's MISSION_ACK ends it. MISSION_COUNT is re-sent if no
request follows within ``timeout_s``. A request for an item that does not exist gets MISSION_ACK
INVALID_SEQUENCE.

Whatever the retries, a transfer without progress (an item accepted, an item requested) for
``transaction_timeout_s`` (5 s, PX4's ``MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT``) is abandoned
(an upload with MISSION_ACK OPERATION_CANCELLED) and the server is idle again: a ground station that
went away in the middle of a download or an upload cannot lock the others out. Items whose
parameters are infinite or denormal, or whose altitude is beyond ``MAX_ITEM_ALT_M``, are refused.

Clear: MISSION_CLEAR_ALL -> MISSION_ACK. Set current: MISSION_SET_CURRENT -> MISSION_CURRENT.
Every reply targets the requester's system and component.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Protocol

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from sitl_mock.vehicle import MISSION_COMMANDS, NAV_COMMANDS  # noqa: E402

ACCEPTED = mavlink.MAV_MISSION_ACCEPTED
ERROR = mavlink.MAV_MISSION_ERROR
UNSUPPORTED_FRAME = mavlink.MAV_MISSION_UNSUPPORTED_FRAME
UNSUPPORTED = mavlink.MAV_MISSION_UNSUPPORTED
NO_SPACE = mavlink.MAV_MISSION_NO_SPACE
INVALID_PARAM5_X = mavlink.MAV_MISSION_INVALID_PARAM5_X
INVALID_PARAM6_Y = mavlink.MAV_MISSION_INVALID_PARAM6_Y
INVALID_PARAM7 = mavlink.MAV_MISSION_INVALID_PARAM7
INVALID_SEQUENCE = mavlink.MAV_MISSION_INVALID_SEQUENCE
DENIED = mavlink.MAV_MISSION_DENIED
OPERATION_CANCELLED = mavlink.MAV_MISSION_OPERATION_CANCELLED

TYPE_MISSION, TYPE_FENCE, TYPE_RALLY, TYPE_ALL = 0, 1, 2, 255

GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})  # AMSL, relative, terrain; float and _INT numbers
MISSION_FRAME = 2
FENCE_COMMANDS = frozenset({5000, 5001, 5002, 5003, 5004})
TRANSACTION_TIMEOUT_S = 5.0  # PX4: MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT
MAX_ITEM_ALT_M = 100_000.0
FLT_MIN = 1.1754943508222875e-38
RALLY_COMMANDS = frozenset({5100})


@dataclass(frozen=True)
class RawItem:
    """A mission item as it travels (MISSION_ITEM_INT fields); ``x``/``y`` degE7 in global frames."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = TYPE_MISSION


class MissionStore(Protocol):
    """What the state machine needs from the vehicle."""

    def items(self, mission_type: int) -> list[RawItem]: ...

    def install(self, mission_type: int, items: list[RawItem]) -> int:
        """Take a complete upload; return a MAV_MISSION_RESULT (ACCEPTED to keep it)."""
        ...

    def clear(self, mission_type: int) -> None: ...

    def set_current(self, seq: int) -> bool: ...

    def current(self) -> tuple[int, int, int, int]:
        """``(seq, total, mission_state, mission_mode)`` for MISSION_CURRENT."""
        ...


def check_item(item: RawItem) -> int:
    """MAV_MISSION_RESULT for one item on its own."""
    if item.mission_type == TYPE_MISSION:
        allowed = MISSION_COMMANDS
    elif item.mission_type == TYPE_FENCE:
        allowed = FENCE_COMMANDS
    elif item.mission_type == TYPE_RALLY:
        allowed = RALLY_COMMANDS
    else:
        return UNSUPPORTED
    if item.command not in allowed:
        return UNSUPPORTED
    positional = item.command in NAV_COMMANDS or item.mission_type != TYPE_MISSION
    frames = GLOBAL_FRAMES if positional else GLOBAL_FRAMES | {MISSION_FRAME}
    if item.frame not in frames:
        return UNSUPPORTED_FRAME
    if item.frame in GLOBAL_FRAMES and positional:
        if not -90e7 <= item.x <= 90e7:
            return INVALID_PARAM5_X
        if not -180e7 <= item.y <= 180e7:
            return INVALID_PARAM6_Y
        if not math.isfinite(item.z) or abs(item.z) > MAX_ITEM_ALT_M:
            return INVALID_PARAM7
    for p in (item.param1, item.param2, item.param3, item.param4, item.z):
        if math.isinf(p) or (p != 0.0 and abs(p) < FLT_MIN):
            return mavlink.MAV_MISSION_INVALID
    return ACCEPTED


def raw_from_message(msg: Any) -> RawItem:
    """A RawItem from MISSION_ITEM_INT, or from the legacy float MISSION_ITEM (degrees -> degE7)."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM" and msg.frame in GLOBAL_FRAMES:
        x = round(x * 1e7) if math.isfinite(x) else 0
        y = round(y * 1e7) if math.isfinite(y) else 0
    return RawItem(
        seq=int(msg.seq),
        frame=int(msg.frame),
        command=int(msg.command),
        current=int(msg.current),
        autocontinue=int(msg.autocontinue),
        param1=float(msg.param1),
        param2=float(msg.param2),
        param3=float(msg.param3),
        param4=float(msg.param4),
        x=int(x),
        y=int(y),
        z=float(msg.z),
        mission_type=int(getattr(msg, "mission_type", 0) or 0),
    )


@dataclass
class _Transfer:
    kind: str  # "upload" | "download"
    partner: tuple[int, int]
    mission_type: int
    count: int
    deadline_s: float
    retries_left: int
    items: list[RawItem]
    expected: int = 0  # upload: next seq to request
    progress_s: float = 0.0  # when it last moved on (started, an item accepted or requested)


class MissionServer:
    """See the module docstring. ``max_items`` bounds an upload (NO_SPACE beyond)."""

    def __init__(
        self, store: MissionStore, timeout_s: float = 1.0, retries: int = 5, max_items: int = 10000,
        transaction_timeout_s: float = TRANSACTION_TIMEOUT_S,
    ) -> None:
        self.store = store
        self.timeout_s = timeout_s
        self.transaction_timeout_s = transaction_timeout_s
        self.retries = retries
        self.max_items = max_items
        self.transfer: _Transfer | None = None
        self._last_done: tuple[tuple[int, int], int, int, int] | None = None  # partner, type, count, result
        self.counters = {"uploads": 0, "downloads": 0, "cancelled": 0, "rejected": 0, "retries": 0}

    # ---------------------------------------------------------------- helpers
    @staticmethod
    def _ack(partner: tuple[int, int], result: int, mission_type: int) -> Any:
        return mavlink.MAVLink_mission_ack_message(partner[0], partner[1], result, mission_type)

    def _request(self, t: _Transfer) -> Any:
        return mavlink.MAVLink_mission_request_int_message(
            t.partner[0], t.partner[1], t.expected, t.mission_type
        )

    def _count(self, t: _Transfer) -> Any:
        return mavlink.MAVLink_mission_count_message(t.partner[0], t.partner[1], t.count, t.mission_type)

    @staticmethod
    def item_message(partner: tuple[int, int], it: RawItem, legacy: bool = False) -> Any:
        if legacy:
            x: float = it.x / 1e7 if it.frame in GLOBAL_FRAMES else float(it.x)
            y: float = it.y / 1e7 if it.frame in GLOBAL_FRAMES else float(it.y)
            return mavlink.MAVLink_mission_item_message(
                partner[0],
                partner[1],
                it.seq,
                it.frame,
                it.command,
                it.current,
                it.autocontinue,
                it.param1,
                it.param2,
                it.param3,
                it.param4,
                x,
                y,
                it.z,
                it.mission_type,
            )
        return mavlink.MAVLink_mission_item_int_message(
            partner[0],
            partner[1],
            it.seq,
            it.frame,
            it.command,
            it.current,
            it.autocontinue,
            it.param1,
            it.param2,
            it.param3,
            it.param4,
            it.x,
            it.y,
            it.z,
            it.mission_type,
        )

    def _current_message(self) -> Any:
        seq, total, state, mode = self.store.current()
        return mavlink.MAVLink_mission_current_message(seq, total, state, mode)

    def _busy_with_other(self, partner: tuple[int, int]) -> bool:
        return self.transfer is not None and self.transfer.partner != partner

    # ---------------------------------------------------------------- input
    def feed(self, msg: Any, now: float) -> list[Any]:
        """Handle one mission-protocol message from ``(msg.get_srcSystem(), msg.get_srcComponent())``."""
        name = msg.get_type()
        partner = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        if name == "MISSION_COUNT":
            return self._on_count(partner, int(msg.count), mtype, now)
        if name in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._on_item(partner, msg, now)
        if name == "MISSION_REQUEST_LIST":
            return self._on_request_list(partner, mtype, now)
        if name in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            return self._on_request(partner, int(msg.seq), mtype, name == "MISSION_REQUEST", now)
        if name == "MISSION_ACK":
            t = self.transfer
            if t is not None and t.kind == "download" and t.partner == partner:
                self.transfer = None
                self.counters["downloads"] += 1
            return []
        if name == "MISSION_CLEAR_ALL":
            if self._busy_with_other(partner):
                return [self._ack(partner, DENIED, mtype)]
            self.transfer = None
            for ty in (TYPE_MISSION, TYPE_FENCE, TYPE_RALLY) if mtype == TYPE_ALL else (mtype,):
                self.store.clear(ty)
            return [self._ack(partner, ACCEPTED, mtype)]
        if name == "MISSION_SET_CURRENT":
            self.store.set_current(int(msg.seq))
            return [self._current_message()]
        return []

    def _on_count(self, partner: tuple[int, int], count: int, mtype: int, now: float) -> list[Any]:
        if self._busy_with_other(partner):
            self.counters["rejected"] += 1
            return [self._ack(partner, DENIED, mtype)]
        if mtype not in (TYPE_MISSION, TYPE_FENCE, TYPE_RALLY):
            return [self._ack(partner, UNSUPPORTED, mtype)]
        self.transfer = None
        if count > self.max_items:
            return [self._ack(partner, NO_SPACE, mtype)]
        if count <= 0:
            result = self.store.install(mtype, [])
            self._last_done = (partner, mtype, 0, result)
            return [self._ack(partner, result, mtype)]
        t = _Transfer("upload", partner, mtype, count, now + self.timeout_s, self.retries, [], progress_s=now)
        self.transfer = t
        return [self._request(t)]

    def _on_item(self, partner: tuple[int, int], msg: Any, now: float) -> list[Any]:
        t = self.transfer
        seq = int(msg.seq)
        if t is None or t.kind != "upload" or t.partner != partner:
            done = self._last_done
            if done is not None and done[0] == partner and seq == done[2] - 1:
                return [self._ack(partner, done[3], done[1])]  # our final ACK was lost
            return (
                []
                if t is not None
                else [self._ack(partner, ERROR, int(getattr(msg, "mission_type", 0) or 0))]
            )
        if seq != t.expected:
            return [self._request(t)]
        item = raw_from_message(msg)
        item = RawItem(**{**item.__dict__, "mission_type": t.mission_type})
        result = check_item(item)
        if result != ACCEPTED:
            self.transfer = None
            self.counters["rejected"] += 1
            return [self._ack(partner, result, t.mission_type)]
        t.items.append(item)
        t.expected += 1
        t.progress_s = now
        t.deadline_s = now + self.timeout_s
        t.retries_left = self.retries
        if t.expected < t.count:
            return [self._request(t)]
        self.transfer = None
        result = self.store.install(t.mission_type, t.items)
        self._last_done = (partner, t.mission_type, t.count, result)
        self.counters["uploads"] += 1
        return [self._ack(partner, result, t.mission_type)]

    def _on_request_list(self, partner: tuple[int, int], mtype: int, now: float) -> list[Any]:
        if self._busy_with_other(partner):
            return [self._ack(partner, DENIED, mtype)]
        items = self.store.items(mtype)
        t = _Transfer("download", partner, mtype, len(items), now + self.timeout_s, self.retries, list(items),
                      progress_s=now)
        self.transfer = t if items else None
        return [self._count(t)]

    def _on_request(
        self, partner: tuple[int, int], seq: int, mtype: int, legacy: bool, now: float
    ) -> list[Any]:
        t = self.transfer
        if t is not None and t.kind == "download" and t.partner == partner:
            items = t.items
            t.deadline_s = now + self.timeout_s
            t.retries_left = self.retries
            t.expected = seq + 1
            t.progress_s = now
        elif self._busy_with_other(partner):
            return [self._ack(partner, DENIED, mtype)]
        else:
            items = self.store.items(mtype)
        if not 0 <= seq < len(items):
            return [self._ack(partner, INVALID_SEQUENCE, mtype)]
        return [self.item_message(partner, items[seq], legacy)]

    # ---------------------------------------------------------------- time
    def poll(self, now: float) -> list[Any]:
        """Retries and timeouts due at ``now``."""
        t = self.transfer
        if t is None:
            return []
        stale = now - t.progress_s >= self.transaction_timeout_s
        if not stale and now < t.deadline_s:
            return []
        if stale or t.retries_left <= 0:
            self.transfer = None
            self.counters["cancelled"] += 1
            if t.kind == "upload":
                return [self._ack(t.partner, OPERATION_CANCELLED, t.mission_type)]
            return []
        t.retries_left -= 1
        t.deadline_s = now + self.timeout_s
        self.counters["retries"] += 1
        if t.kind == "upload":
            return [self._request(t)]
        if t.expected == 0:
            return [self._count(t)]
        return []  # download in progress: the GCS drives it; wait for its next request or ACK
