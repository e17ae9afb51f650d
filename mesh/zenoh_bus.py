"""The real mesh: :class:`ZenohBus`, the :class:`mesh.bus.Bus` of one participant over Eclipse Zenoh.

::

    cfg = ZenohConfig(listen=("tcp/127.0.0.1:7447",), connect=("tcp/127.0.0.1:7448",))
    with ZenohBus("U1", fleet="demo", config=cfg) as bus:     # declares the liveliness token of U1
        bus.publish(keys.vehicle_state("demo", "U1"), msg)    # common.messages MessagePack on the wire
        for key, msg in bus.drain_keyed(): ...                # or bus.drain() (the Bus protocol)
        bus.alive()                                           # vehicle ids whose token is alive

- **Config** (:class:`ZenohConfig`): peer mode with explicit ``listen`` / ``connect`` endpoints and
  multicast scouting **off** by default (INTEROP.md); ``mode="router"`` or ``"client"``, gossip, and
  a JSON5 file (``deploy/zenoh/*.json5``, loaded first, the explicit fields override it) for TLS,
  access control and the like.
- **Subscriptions**: everything under ``comap/v1/<fleet>/`` by default, from other sessions only
  (``Locality.REMOTE``: like :class:`~mesh.bus.MemoryBus`, a sender does not hear itself).
- **Callbacks stay short**: a subscriber callback only copies ``(key, bytes)`` into a bounded queue;
  decoding (``common.messages.Decoder``) happens in :meth:`drain`, in the caller's thread. Anything
  malformed is counted (``stats``, ``decoder.dropped``) and dropped; a callback never raises.
- **Liveliness**: the bus declares ``vehicle/<node_id>/alive`` (``announce=True``) and follows every
  vehicle's token (with history, so tokens that existed before we joined are seen): :meth:`alive`,
  and :meth:`pop_liveliness` for ``(vehicle id, True | False)`` changes. A peer that is killed is
  noticed in milliseconds; a hung one only at lease expiry (``transport/link/tx/lease``, 10 s).
- **Late joiners**: Zenoh keeps no history for subscribers; state a late joiner needs (the pre-plan)
  is served by a queryable (:meth:`serve`) and fetched with :meth:`query`.
- **Security** (``security=`` a :class:`mesh.security.Channel`, docs/security.md): every payload put
  on the mesh (published, or a queryable's reply) is sealed in a signed envelope of an identity
  allowed to publish on that key; every one received is opened (signature, authorisation, replay
  window, then the message's sender against its identity) before :meth:`drain_keyed` or
  :meth:`query` hands it on. Refused ones are counted in ``stats`` as ``rejected_<reason>`` and
  dropped. Liveliness tokens of identities that are no vehicle of the trust file are ignored.
  ``security=None`` is the unauthenticated mesh (the callers' ``--insecure``).
- **Close** it (``with``, or :meth:`close`): callback subscribers run on non-daemon threads and keep
  the interpreter alive otherwise.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import socket
import threading
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import zenoh

from common import keys
from common.messages import MAX_MESSAGE_BYTES, Decoder, Msg, PlanRelay, encode
from mesh.security import Channel

__all__ = ["ZenohBus", "ZenohConfig", "ZenohConfigError", "add_zenoh_arguments", "free_tcp_port", "full_mesh",
           "zenoh_config_from_args"]

MODES = ("peer", "client", "router")


class ZenohConfigError(ValueError):
    """A Zenoh configuration that cannot be used (bad mode, endpoint or config file)."""


def _check_endpoint(ep: str) -> str:
    proto, sep, rest = ep.partition("/")
    if not sep or not rest or proto not in ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream"):
        raise ZenohConfigError(f"zenoh endpoint must look like tcp/HOST:PORT, got {ep!r}")
    return ep


@dataclass(frozen=True)
class ZenohConfig:
    """How a session joins the mesh (see the module docstring)."""

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    gossip: bool | None = None  # None: Zenoh's default
    config_file: str | None = None  # JSON5, loaded first; the fields above override it
    extra: tuple[tuple[str, Any], ...] = field(default_factory=tuple)  # (json path, value) inserted last

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ZenohConfigError(f"zenoh mode must be one of {list(MODES)}, got {self.mode!r}")
        for ep in (*self.listen, *self.connect):
            _check_endpoint(ep)
        if self.config_file is not None and not Path(self.config_file).is_file():
            raise ZenohConfigError(f"zenoh config file {self.config_file!r} does not exist")

    def to_zenoh(self) -> zenoh.Config:
        try:
            cfg = zenoh.Config.from_file(self.config_file) if self.config_file else zenoh.Config()
        except Exception as exc:  # zenoh raises ZError on a bad file
            raise ZenohConfigError(f"zenoh config file {self.config_file!r}: {exc}") from exc
        cfg.insert_json5("mode", json.dumps(self.mode))
        if self.listen or not self.config_file:
            cfg.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        if self.connect or not self.config_file:
            cfg.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        cfg.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        if self.gossip is not None:
            cfg.insert_json5("scouting/gossip/enabled", json.dumps(self.gossip))
        for path, value in self.extra:
            cfg.insert_json5(path, json.dumps(value))
        return cfg


def add_zenoh_arguments(p: argparse.ArgumentParser) -> None:
    """The Zenoh options of every command that joins the mesh (``comap-companion``, ``comap-gcs serve``);
    :func:`zenoh_config_from_args` turns them into a :class:`ZenohConfig`."""
    p.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to (repeatable)")
    p.add_argument("--zenoh-mode", choices=MODES, default="peer")
    p.add_argument("--zenoh-config", default=None, metavar="FILE",
                   help="Zenoh JSON5 config (deploy/zenoh/*.json5), loaded first; options above override")
    p.add_argument("--multicast-scouting", action="store_true", help="turn Zenoh multicast scouting on")
    p.add_argument("--zenoh-gossip", choices=("on", "off"), default=None,
                   help="Zenoh gossip scouting (default: the config file's, else Zenoh's: on); off keeps "
                        "this peer on the links it is given (a fault proxy between peers is not bypassed)")


def zenoh_config_from_args(args: argparse.Namespace, default_listen: Sequence[str] = ()) -> ZenohConfig:
    """The :class:`ZenohConfig` of :func:`add_zenoh_arguments`' options (:class:`ZenohConfigError` if bad);
    ``default_listen`` when no endpoint and no config file is given (a server that must be reachable)."""
    listen = tuple(args.zenoh_listen)
    if not listen and not args.zenoh_connect and args.zenoh_config is None:
        listen = tuple(default_listen)
    gossip = getattr(args, "zenoh_gossip", None)
    return ZenohConfig(mode=args.zenoh_mode, listen=listen, connect=tuple(args.zenoh_connect),
                       multicast_scouting=args.multicast_scouting, config_file=args.zenoh_config,
                       gossip=None if gossip is None else gossip == "on")


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free right now (tests, the fleet launcher)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def full_mesh(ports: Sequence[int], host: str = "127.0.0.1") -> list[ZenohConfig]:
    """Peer configs for a full mesh on one machine: node ``i`` listens on ``ports[i]`` and connects to
    every earlier node (peers do not relay with gossip off, so everybody meets everybody)."""
    eps = [f"tcp/{host}:{p}" for p in ports]
    return [ZenohConfig(listen=(eps[i],), connect=tuple(eps[:i])) for i in range(len(eps))]


class ZenohBus:
    """One participant's :class:`~mesh.bus.Bus` over a Zenoh session (see the module docstring)."""

    def __init__(
        self, node_id: str, *, fleet: str, config: ZenohConfig | None = None,
        subscriptions: Sequence[str] | None = None, announce: bool = True, watch_liveliness: bool = True,
        max_queue: int = 50_000, session: zenoh.Session | None = None, security: Channel | None = None,
    ) -> None:
        self.node_id = keys.check_chunk(node_id, "node id")
        self.fleet = keys.check_chunk(fleet, "fleet")
        self.config = config or ZenohConfig()
        self.decoder = Decoder()
        self.security = security
        self.stats: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._queue: deque[tuple[str, bytes]] = deque()
        self._max_queue = int(max_queue)
        self._alive: set[str] = set()
        self._live_changes: list[tuple[str, bool]] = []
        self._publishers: dict[str, Any] = {}
        self._declared: list[Any] = []
        self._closed = False
        self._own_session = session is None
        try:
            self.session: zenoh.Session = (
                session if session is not None else zenoh.open(self.config.to_zenoh()))
        except ZenohConfigError:
            raise
        except Exception as exc:
            raise ZenohConfigError(f"cannot open a zenoh session: {exc}") from exc
        try:
            exprs = list(subscriptions) if subscriptions is not None else [keys.everything(self.fleet)]
            for expr in exprs:
                self._declared.append(self.session.declare_subscriber(
                    expr, self._on_sample, allowed_origin=zenoh.Locality.REMOTE))
            if watch_liveliness:
                self._declared.append(self.session.liveliness().declare_subscriber(
                    keys.all_vehicles(self.fleet, "alive"), self._on_liveliness, history=True))
            self.token = (self.session.liveliness().declare_token(keys.liveliness(self.fleet, self.node_id))
                          if announce else None)
        except Exception:
            self.close()
            raise

    # ------------------------------------------------------------------------------ callbacks
    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            data = sample.payload.to_bytes()
            key = str(sample.key_expr)
            with self._lock:
                self.stats["received"] += 1
                if len(data) > MAX_MESSAGE_BYTES:
                    self.stats["oversize"] += 1
                    return
                if len(self._queue) >= self._max_queue:
                    self._queue.popleft()
                    self.stats["overflow"] += 1
                self._queue.append((key, data))
        except Exception:  # noqa: BLE001 - a callback must never raise (Zenoh would print and swallow it)
            self.stats["callback_errors"] += 1

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        try:
            parsed = keys.parse(str(sample.key_expr))
            if parsed.kind != "vehicle" or parsed.name is None:
                return
            alive = sample.kind == zenoh.SampleKind.PUT
            if self.security is not None and parsed.name not in self.security.trust.vehicles:
                self.stats["liveliness_unknown"] += 1
                return
            with self._lock:
                if alive:
                    self._alive.add(parsed.name)
                else:
                    self._alive.discard(parsed.name)
                self._live_changes.append((parsed.name, alive))
        except Exception:  # noqa: BLE001
            self.stats["liveliness_errors"] += 1

    # ------------------------------------------------------------------------------ the Bus protocol
    def publish(self, key: str, msg: Msg) -> None:
        """Encode ``msg`` (``common.messages``) and put it on ``key``; failures are counted, not raised."""
        if self._closed:
            self.stats["publish_after_close"] += 1
            return
        if isinstance(msg, PlanRelay) and self.security is not None:
            sealed = self.security.seal_relay(msg)
            if sealed is None:  # no signature of the plan's member held: a relay nobody could verify
                self.stats["publish_unauthorised"] += 1
                return
            msg = sealed
        try:
            payload = encode(msg)
        except Exception:  # noqa: BLE001 - NaN or a non-message: the caller's bug, counted
            self.stats["encode_errors"] += 1
            return
        self.publish_raw(key, payload)

    def _seal(self, key: str, payload: bytes) -> bytes | None:
        if self.security is None:
            return payload
        sealed = self.security.seal(key, payload)
        if sealed is None:
            self.stats["publish_unauthorised"] += 1
        return sealed

    def _open(self, key: str, data: bytes) -> tuple[str | None, bytes | None]:
        """``(identity, payload)`` of received bytes (identity None when insecure; payload None: refused)."""
        if self.security is None:
            return None, data
        opened = self.security.open(key, data)
        if opened is None:
            self._sync_rejections()
            return None, None
        return opened

    def _sync_rejections(self) -> None:
        if self.security is not None:
            for reason, n in self.security.rejected.items():
                self.stats[f"rejected_{reason}"] = n

    def _accept(self, ident: str | None, key: str, msg: Msg) -> bool:
        if self.security is None or ident is None:
            return True
        ok = self.security.check_message(ident, key, msg)
        if not ok:
            self._sync_rejections()
        return ok

    def publish_raw(self, key: str, payload: bytes) -> None:
        """Put ``payload`` on ``key`` (sealed when secured; tests send garbage this way). A key none of
        this bus's identities may publish on is counted (``publish_unauthorised``) and not sent."""
        sealed = self._seal(key, payload)
        if sealed is None:
            return
        self.put_bytes(key, sealed)

    def put_bytes(self, key: str, payload: bytes) -> None:
        """Put exactly ``payload`` on ``key``, never sealed (the attack tests forge and replay this way)."""
        try:
            pub = self._publishers.get(key)
            if pub is None:
                if len(self._publishers) > 4096:
                    self._undeclare_publishers()
                pub = self._publishers[key] = self.session.declare_publisher(key)
            pub.put(payload)
            self.stats["published"] += 1
        except Exception:  # noqa: BLE001 - a bad key or a closing session
            self.stats["publish_errors"] += 1

    def drain_raw(self) -> list[tuple[str, bytes]]:
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
        return out

    def drain_keyed(self) -> list[tuple[str, Msg]]:
        """Every valid message received since the last call, with its key, oldest first."""
        out: list[tuple[str, Msg]] = []
        for key, data in self.drain_raw():
            ident, payload = self._open(key, data)
            if payload is None:
                continue
            msg = self.decoder.decode(payload)
            if msg is None:
                self.stats["malformed"] += 1
                continue
            if not self._accept(ident, key, msg):
                continue
            self.stats["delivered"] += 1
            out.append((key, msg))
        return out

    def drain(self) -> list[Msg]:
        return [m for _, m in self.drain_keyed()]

    # ------------------------------------------------------------------------------ liveliness
    def alive(self) -> frozenset[str]:
        """Vehicle ids whose liveliness token is alive (ours included when announced)."""
        with self._lock:
            return frozenset(self._alive)

    def pop_liveliness(self) -> list[tuple[str, bool]]:
        """``(vehicle id, alive)`` changes since the last call, in order."""
        with self._lock:
            out, self._live_changes = self._live_changes, []
        return out

    def query_alive(self, timeout_s: float = 1.0) -> frozenset[str]:
        """Ask the mesh now which tokens exist (a one-off, independent of the subscriber)."""
        out: set[str] = set()
        for reply in self.session.liveliness().get(keys.all_vehicles(self.fleet, "alive"), timeout=timeout_s):
            try:
                if reply.ok is not None:
                    parsed = keys.parse(str(reply.ok.key_expr))
                    if parsed.name is not None:
                        out.add(parsed.name)
            except Exception:  # noqa: BLE001
                self.stats["liveliness_errors"] += 1
        return frozenset(out)

    # ------------------------------------------------------------------------------ late joiners
    def serve(self, key: str, payload: Callable[[], bytes | None]) -> None:
        """Answer queries on ``key`` with ``payload()`` (None: no answer). For the pre-plan (``gcs/plan``)."""

        def on_query(query: zenoh.Query) -> None:
            try:
                data = payload()
                sealed = None if data is None else self._seal(key, data)
                if sealed is not None:
                    query.reply(key, sealed)
                self.stats["queries_answered"] += 1
            except Exception:  # noqa: BLE001
                self.stats["query_errors"] += 1

        self._declared.append(self.session.declare_queryable(key, on_query))

    def query(self, key: str, timeout_s: float = 2.0) -> list[Msg]:
        """Ask every queryable of ``key``; the valid messages among the replies (bad ones counted)."""
        out: list[Msg] = []
        for reply in self.session.get(key, timeout=timeout_s):
            try:
                sample = reply.ok
                if sample is None:
                    self.stats["query_errors"] += 1
                    continue
                rkey = str(sample.key_expr)
                ident, data = self._open(rkey, sample.payload.to_bytes())
                if data is None:
                    continue
                msg = self.decoder.decode(data)
            except Exception:  # noqa: BLE001
                self.stats["query_errors"] += 1
                continue
            if msg is None:
                self.stats["malformed"] += 1
            elif self._accept(ident, rkey, msg):
                out.append(msg)
        return out

    # ------------------------------------------------------------------------------ lifecycle
    def peers(self) -> list[str]:
        """Zenoh ids of the sessions this one is connected to."""
        try:
            return [str(z) for z in self.session.info.peers_zid()] + \
                [str(z) for z in self.session.info.routers_zid()]
        except Exception:  # noqa: BLE001
            return []

    def _undeclare_publishers(self) -> None:
        for pub in self._publishers.values():
            with contextlib.suppress(Exception):
                pub.undeclare()
        self._publishers.clear()

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._undeclare_publishers()
        token = getattr(self, "token", None)
        for ent in [*self._declared, *([token] if token is not None else [])]:
            with contextlib.suppress(Exception):
                ent.undeclare()
        self._declared.clear()
        if self._own_session:
            with contextlib.suppress(Exception):
                self.session.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> ZenohBus:
        return self

    def __exit__(self, t: type[BaseException] | None, e: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
