"""The companion's mesh seam (ARCHITECTURE.md "Seams"): a publish/subscribe :class:`Bus` of typed messages.

Each participant (a vehicle's agent, the ground station) holds its own :class:`Bus` endpoint:

- ``publish(key, msg)``: send ``msg`` (a ``common.messages`` value) on ``key`` (``common.keys``);
- ``drain()``: every message received since the last call, oldest first (``receive()`` pops one).

:class:`MemoryBus` is the in-process medium of the fleet simulator. Restricted communication is a
property of the medium: a copy from sender ``s`` reaches receiver ``r`` only if, at send time, the two
are within ``min(R^c_s, R^c_r)`` of each other (positions are supplied by the simulator through
:meth:`MemoryBus.set_positions`; a node without a position, e.g. the ground station, hears and is heard
by everyone). On top of range it can lose, delay (fixed + uniform jitter, so messages may reorder) and
duplicate copies, each with a seeded ``numpy.random.Generator``, so a run is repeatable for a seed.
``wire=True`` sends every copy through the MessagePack codec (``common.messages.encode`` / ``decode``); an
endpoint given a :class:`mesh.security.Channel` (``endpoint(..., security=)``, with ``wire=True``) also
seals what it publishes and opens what it receives, exactly as :class:`~mesh.zenoh_bus.ZenohBus` does
(refusals counted in the channel's ``rejected`` and in ``stats.rejected``). The simulator runs without:
its participants are in one process.

Counting, per copy offered to a subscriber other than the sender (so ``sent + duplicated ==
delivered + dropped_out_of_range + dropped_loss + malformed + rejected + dropped_partition`` once
everything in flight has been drained)::

    published              publish() calls
    sent                   copies offered (one per subscriber other than the sender, matching the key)
    delivered              copies handed to a receiver by drain() / receive()
    dropped_out_of_range   copies not sent: receiver beyond min(R^c) at send time
    dropped_loss           copies lost by the loss model
    dropped_partition      copies not sent: ``MemoryBus.cut(sender, receiver)`` (a simulated partition;
                           in ``as_dict`` only when > 0)
    duplicated             extra copies made by the duplication model (delivered on top)
    malformed              copies that do not decode (wire mode)
    rejected               copies refused by the receiver's security channel
    publish_refused        publish() calls of a secured endpoint none of whose identities may
                           publish on the key, or a ``PlanRelay`` whose plan's own signature it
                           does not hold (nothing sent)
    bytes_published        wire mode: bytes put on the medium, once per publish() (the encoded
                           message, or its signed envelope for a secured endpoint); 0 otherwise
    bytes_sent             wire mode: those bytes times the copies offered (``sent``)

In wire mode :attr:`MemoryBus.bytes_by_type` also splits ``bytes_published`` by message type.

A Zenoh implementation of :class:`Bus` lives elsewhere; it has the same two calls.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Protocol, runtime_checkable

import numpy as np

from common.messages import Msg, PlanRelay, decode, encode, type_name
from mesh.security import Channel

__all__ = ["Bus", "BusStats", "MemoryBus", "MemoryEndpoint", "key_matches"]


@runtime_checkable
class Bus(Protocol):
    """One participant's view of the mesh."""

    def publish(self, key: str, msg: Msg) -> None:
        """Send ``msg`` on ``key``; who hears it is up to the medium."""
        ...

    def drain(self) -> list[Msg]:
        """Every message received since the last call, oldest first."""
        ...


@lru_cache(maxsize=4096)
def _match(expr: tuple[str, ...], key: tuple[str, ...]) -> bool:
    if not expr:
        return not key
    head = expr[0]
    if head == "**":
        return any(_match(expr[1:], key[i:]) for i in range(len(key) + 1))
    if not key:
        return False
    return (head == "*" or head == key[0]) and _match(expr[1:], key[1:])


def key_matches(expr: str, key: str) -> bool:
    """Whether the concrete ``key`` matches ``expr`` (Zenoh's ``*``: one chunk, ``**``: any number)."""
    return _match(tuple(expr.split("/")), tuple(key.split("/")))


@dataclass
class BusStats:
    """Counters of a :class:`MemoryBus` (see the module docstring)."""

    published: int = 0
    sent: int = 0
    delivered: int = 0
    dropped_out_of_range: int = 0
    dropped_loss: int = 0
    duplicated: int = 0
    malformed: int = 0
    rejected: int = 0  # copies refused by a receiver's security channel
    publish_refused: int = 0  # publish() calls a secured sender may not make (nothing sent)
    bytes_published: int = 0  # wire mode: bytes put on the medium, once per publish()
    bytes_sent: int = 0  # wire mode: bytes of every copy offered
    dropped_partition: int = 0  # copies not sent: the bus's ``cut`` keeps sender and receiver apart

    def as_dict(self) -> dict[str, int]:
        extra = {"dropped_partition": self.dropped_partition} if self.dropped_partition else {}
        return {**extra,
            "published": self.published, "sent": self.sent, "delivered": self.delivered,
            "dropped_out_of_range": self.dropped_out_of_range, "dropped_loss": self.dropped_loss,
            "duplicated": self.duplicated, "malformed": self.malformed, "rejected": self.rejected,
            "publish_refused": self.publish_refused, "bytes_published": self.bytes_published,
            "bytes_sent": self.bytes_sent,
        }


class MemoryEndpoint:
    """A participant on a :class:`MemoryBus`; implements :class:`Bus`."""

    def __init__(
        self, bus: MemoryBus, node_id: str, comm_range_m: float, subscriptions: Sequence[str],
        security: Channel | None = None,
    ) -> None:
        self.bus = bus
        self.node_id = node_id
        self.comm_range_m = float(comm_range_m)
        self.subscriptions: list[str] = list(subscriptions)
        self.security = security
        self._queue: list[tuple[float, int, str, Msg | bytes]] = []  # (deliver_at_s, order, key, payload)

    def subscribe(self, key_expr: str) -> None:
        """Also receive messages on keys matching ``key_expr``."""
        self.subscriptions.append(key_expr)

    def wants(self, key: str) -> bool:
        return any(key_matches(e, key) for e in self.subscriptions)

    def publish(self, key: str, msg: Msg) -> None:
        self.bus._publish(self, key, msg)

    def publish_raw(self, key: str, payload: bytes) -> None:
        """Put ``payload`` on ``key`` as it is (sealed when secured; wire mode only), as
        :meth:`mesh.zenoh_bus.ZenohBus.publish_raw` does: how tests and the fuzzer send garbage."""
        if not self.bus.wire:
            raise ValueError("publish_raw needs wire=True (copies are bytes)")
        self.bus._publish(self, key, bytes(payload))

    def _pop_ready(self) -> Msg | None:
        while self._queue and self._queue[0][0] <= self.bus.now_s + 1e-12:
            _, _, key, payload = heapq.heappop(self._queue)
            ident: str | None = None
            if isinstance(payload, bytes) and self.security is not None:
                opened = self.security.open(key, payload)
                if opened is None:
                    self.bus.stats.rejected += 1
                    continue
                ident, payload = opened
            if isinstance(payload, bytes):
                try:
                    msg: Msg = decode(payload)
                except Exception:  # the codec raises typed MessageErrors; a bus never crashes on input
                    self.bus.stats.malformed += 1
                    continue
            else:
                msg = payload
            sec = self.security
            if ident is not None and sec is not None and not sec.check_message(ident, key, msg):
                self.bus.stats.rejected += 1
                continue
            self.bus.stats.delivered += 1
            return msg
        return None

    def receive(self) -> Msg | None:
        """The oldest message that has arrived, or None."""
        return self._pop_ready()

    def drain(self) -> list[Msg]:
        out: list[Msg] = []
        while (m := self._pop_ready()) is not None:
            out.append(m)
        return out

    @property
    def in_flight(self) -> int:
        """Copies queued for this endpoint (arrived or not yet)."""
        return len(self._queue)


class MemoryBus:
    """The in-process medium: range-limited, optionally lossy, delayed and duplicating (seeded)."""

    def __init__(
        self, *, loss: float = 0.0, delay_s: float = 0.0, jitter_s: float = 0.0, duplicate: float = 0.0,
        rng: np.random.Generator | int | None = 0, wire: bool = False,
    ) -> None:
        for name, p in (("loss", loss), ("duplicate", duplicate)):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {p}")
        for name, v in (("delay_s", delay_s), ("jitter_s", jitter_s)):
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be >= 0, got {v}")
        self.loss = float(loss)
        self.delay_s = float(delay_s)
        self.jitter_s = float(jitter_s)
        self.duplicate = float(duplicate)
        self.wire = wire
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self.now_s = 0.0
        self.stats = BusStats()
        self.bytes_by_type: Counter[str] = Counter()  # wire mode: bytes_published by message type
        self._endpoints: dict[str, MemoryEndpoint] = {}
        self._positions: dict[str, tuple[float, float, float]] = {}
        self._order = itertools.count()
        # a simulated partition: cut(sender, receiver) True -> the copy is not sent (dropped_partition)
        self.cut: Callable[[str, str], bool] | None = None

    # ---- participants and world state --------------------------------------------------------------
    def endpoint(
        self, node_id: str, comm_range_m: float = math.inf, subscriptions: Sequence[str] = ("**",),
        security: Channel | None = None,
    ) -> MemoryEndpoint:
        """A new participant ``node_id`` with radio range ``comm_range_m`` (``inf``: unrestricted);
        ``security`` (needs ``wire=True``): its channel, sealing and opening every copy."""
        if security is not None and not self.wire:
            raise ValueError("a secured endpoint needs wire=True (envelopes are bytes)")
        if node_id in self._endpoints:
            raise ValueError(f"node {node_id!r} is already on the bus")
        if not comm_range_m >= 0.0:
            raise ValueError(f"comm_range_m must be >= 0, got {comm_range_m}")
        ep = MemoryEndpoint(self, node_id, comm_range_m, subscriptions, security)
        self._endpoints[node_id] = ep
        return ep

    @property
    def endpoints(self) -> Mapping[str, MemoryEndpoint]:
        return self._endpoints

    def set_position(self, node_id: str, position_m: Sequence[float]) -> None:
        self._positions[node_id] = (float(position_m[0]), float(position_m[1]), float(position_m[2]))

    def set_positions(self, positions: Mapping[str, Sequence[float]]) -> None:
        for k, p in positions.items():
            self.set_position(k, p)

    def advance(self, now_s: float) -> None:
        """Set the medium's clock: copies whose arrival time is ``<= now_s`` become receivable."""
        self.now_s = float(now_s)

    def in_range(self, a: str, b: str) -> bool:
        """Whether ``a`` and ``b`` can hear each other now: within ``min(R^c_a, R^c_b)``."""
        pa, pb = self._positions.get(a), self._positions.get(b)
        if pa is None or pb is None:
            return True
        reach = min(self._endpoints[a].comm_range_m, self._endpoints[b].comm_range_m)
        return math.dist(pa, pb) <= reach

    # ---- sending -----------------------------------------------------------------------------------
    def _publish(self, sender: MemoryEndpoint, key: str, msg: Msg | bytes) -> None:
        st = self.stats
        st.published += 1
        if isinstance(msg, PlanRelay) and sender.security is not None:
            sealed_relay = sender.security.seal_relay(msg)
            if sealed_relay is None:  # no signature of the plan's member held: nothing leaves
                st.publish_refused += 1
                return
            msg = sealed_relay
        payload: Msg | bytes = msg if isinstance(msg, bytes) else encode(msg) if self.wire else msg
        if sender.security is not None and isinstance(payload, bytes):
            sealed = sender.security.seal(key, payload)
            if sealed is None:  # none of its identities may publish here: nothing leaves
                st.publish_refused += 1
                return
            payload = sealed
        size = len(payload) if isinstance(payload, bytes) else 0
        if size:
            st.bytes_published += size
            self.bytes_by_type["raw" if isinstance(msg, bytes) else type_name(msg)] += size
        for rid, ep in self._endpoints.items():
            if ep is sender or not ep.wants(key):
                continue
            st.sent += 1
            st.bytes_sent += size
            if self.cut is not None and self.cut(sender.node_id, rid):
                st.dropped_partition += 1
                continue
            if not self.in_range(sender.node_id, rid):
                st.dropped_out_of_range += 1
                continue
            if self.loss > 0.0 and self.rng.random() < self.loss:
                st.dropped_loss += 1
                continue
            copies = 1
            if self.duplicate > 0.0 and self.rng.random() < self.duplicate:
                copies = 2
                st.duplicated += 1
            for _ in range(copies):
                delay = self.delay_s + (self.rng.uniform(0.0, self.jitter_s) if self.jitter_s > 0 else 0.0)
                heapq.heappush(ep._queue, (self.now_s + delay, next(self._order), key, payload))
