"""The mock autopilot's I/O: its endpoints (UDP, TCP, serial), the simulated clock and a background thread.

:class:`MockFleet` runs any number of :class:`~sitl_mock.autopilot.Autopilot` in one thread: it
steps every vehicle together (one vectorised call) on simulated time, ``speed_factor`` times wall
time, and between steps reads every endpoint without blocking. :class:`MockAutopilot` is the
one-vehicle case. Both start with ``start()`` and end with ``stop()`` (or ``with``)::

    with MockAutopilot(vehicle, connect="udpout:127.0.0.1:14540", speed_factor=20) as ap:
        ...                                   # MAVSDK: await drone.connect("udpin://127.0.0.1:14540")

Endpoints are link strings (:func:`mavlink_io.link.parse_link`, the bytes through
:mod:`mavlink_io.transport`): ``udpout:HOST:PORT`` sends to that address from an ephemeral port and
answers whatever comes back there (as PX4 SITL sends to 14540); ``udpin:HOST:PORT`` binds that
address and sends to every peer heard from in the last 10 s (port 0 binds a free port, see
:meth:`MockFleet.addresses`); ``tcpin:HOST:PORT`` listens and serves every client connected;
``tcp:HOST:PORT`` connects to a server; ``serial:DEVICE[:BAUD]`` (or ``DEVICE,BAUD``) is a serial
port, e.g. one side of a pseudo-terminal pair, as a flight controller's USB or telemetry port.
Vehicles given the same endpoint share it (distinct system ids, replies routed by
``target_system``); ``base_port=B`` gives vehicle ``i`` (0-based scenario index, system id ``i + 1``)
its own socket on port ``B + i`` for every network endpoint given (a serial port has no port number:
all the vehicles given it share it).

Time: telemetry rates, ``time_boot_ms`` and SYSTEM_TIME follow simulated time. Freshness of what
arrives (GCS and companion heartbeats, offboard setpoints, mission-protocol timeouts) is judged on
a *link clock* that advances by the smaller of simulated and wall time, so a ground station that
paces itself on wall time (MAVSDK) is not declared lost at 20x, and one on simulated time is not
either. A heartbeat also goes out at least once per wall second.

Input that is not valid MAVLink 2 (random bytes, bad CRC, truncated frames) is counted in
``stats["malformed"]``. With a signing key, unsigned or wrongly signed frames, replays (a timestamp
not newer than the last of its stream: link id, system id, component id, whatever address it comes
from) and frames more than 60 s older than the endpoint's clock or newest accepted timestamp are
refused (:class:`mavlink_io.signing.SigningGuard`, one per endpoint), counted in
``stats["signing_rejected"]`` and by reason in ``stats["signing_<reason>"]``; telemetry then goes
only to the peers that sent a correctly signed message in the last 10 s (an unsigned listener gets
nothing: ``stats["unsigned_peers_skipped"]``). Nothing that arrives can stop the loop.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import select
import socket
import struct
import threading
import time
import traceback
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, BinaryIO

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from common.types import Origin, Scenario, Vehicle  # noqa: E402
from mavlink_io.codec import GuardedMAVLink  # noqa: E402
from mavlink_io.link import LinkSpec, LinkSpecError, parse_link  # noqa: E402
from mavlink_io.loop import ThreadedLoop  # noqa: E402
from mavlink_io.signing import SigningGuard, signing_timestamp  # noqa: E402
from mavlink_io.transport import Peer, Transport, open_transport  # noqa: E402
from sitl_mock.autopilot import Autopilot  # noqa: E402
from sitl_mock.pacing import Pacer, report_seconds  # noqa: E402
from sitl_mock.vehicle import step_fleet  # noqa: E402

PEER_TIMEOUT_S = 10.0
HELD_TIME_PERIOD_WALL_S = 0.05  # SYSTEM_TIME while the clock is held by a slow companion (pacing)
HELD_WAIT_WALL_S = 0.02  # longest wait on the sockets while held (a companion's report ends it)


EndpointError = LinkSpecError  # a malformed endpoint string, or one that cannot be opened


def parse_endpoint(text: str, default_port: int | None = None) -> LinkSpec:
    """An endpoint string (:func:`mavlink_io.link.parse_link`); the port may be left out only when
    ``default_port`` is given (``--base-port``)."""
    return parse_link(text, default_port)


def signing_key_from(text: str) -> bytes:
    """A 32-byte signing key from 64 hex digits, or the SHA-256 of a passphrase (as MAVProxy does)."""
    t = text.strip()
    if re.fullmatch(r"[0-9a-fA-F]{64}", t):
        return bytes.fromhex(t)
    return hashlib.sha256(t.encode()).digest()


class _Socket:
    """One endpoint (a transport), the autopilots it serves, and (signing) its guard and the peers
    that have sent a correctly signed message."""

    def __init__(self, spec: LinkSpec, guard: SigningGuard | None = None) -> None:
        self.spec = spec
        self.transport: Transport = open_transport(spec, reuse_address=True, buffer_bytes=1 << 20)
        self.autopilots: list[Autopilot] = []
        self.parsers: dict[Peer, Any] = {}
        self.guard = guard
        self.signed_peers: dict[Peer, float] = {}  # peer -> wall (monotonic) of its last signed message

    @property
    def address(self) -> tuple[str, int]:
        return self.transport.local_address

    def destinations(self, wall: float) -> list[Peer]:
        peers = self.transport.peers(PEER_TIMEOUT_S)
        if self.guard is None:
            return peers
        return [p for p in peers if wall - self.signed_peers.get(p, -math.inf) <= PEER_TIMEOUT_S]


class MockFleet(ThreadedLoop):
    thread_name = "comap-sitl"

    """Several mock autopilots in one thread (see the module docstring).

    ``vehicles``: in system-id order (system id ``first_system_id + index``). ``connect`` /
    ``listen``: endpoint strings (one or a list). ``params``: initial parameter values for every
    vehicle. ``dt_s``: simulation step. ``record_track``: keep each vehicle's flown track
    (``autopilot.sim.track``) for inspection.
    """

    def __init__(
        self,
        vehicles: Sequence[Vehicle],
        *,
        origin: Origin | None = None,
        connect: str | Sequence[str] | None = None,
        listen: str | Sequence[str] | None = None,
        base_port: int | None = None,
        speed_factor: float = 1.0,
        dt_s: float = 0.1,
        signing_key: bytes | None = None,
        tlog: str | os.PathLike[str] | None = None,
        params: Mapping[str, float] | None = None,
        first_system_id: int = 1,
        system_ids: Sequence[int] | None = None,
        record_track: bool = False,
        signing_clock: Any = time.time,
        pace_lead_s: float | None = None,
    ) -> None:
        if not vehicles:
            raise ValueError("no vehicles to simulate")
        if not (speed_factor > 0 and math.isfinite(speed_factor)):
            raise ValueError(f"speed factor must be > 0, got {speed_factor}")
        if not dt_s > 0:
            raise ValueError(f"dt must be > 0, got {dt_s}")
        if signing_key is not None and len(signing_key) != 32:
            raise ValueError("signing key must be 32 bytes")
        self.speed_factor = float(speed_factor)
        self.dt_s = float(dt_s)
        self.signing_key = signing_key
        self.signing_clock = signing_clock
        self.epoch_unix_s = time.time()
        ids = (
            list(system_ids)
            if system_ids is not None
            else [first_system_id + i for i in range(len(vehicles))]
        )
        if len(ids) != len(vehicles) or len(set(ids)) != len(ids):
            raise ValueError("need one distinct system id per vehicle")
        self._guards: list[SigningGuard] = []

        def next_signing_ts() -> int:  # the clock, or the newest timestamp accepted (MAVLink 2)
            return max([signing_timestamp(self.signing_clock())] + [g.newest + 1 for g in self._guards])

        self.autopilots = [
            Autopilot(
                v, sid, origin, params, signing_key, self.epoch_unix_s, record_track, next_signing_ts
            )
            for v, sid in zip(vehicles, ids, strict=True)
        ]
        conn = [connect] if isinstance(connect, str) else list(connect or [])
        lst = [listen] if isinstance(listen, str) else list(listen or [])
        if not conn and not lst:
            conn = ["udpout:127.0.0.1:14540"]
        self._sockets: list[_Socket] = []
        self._by_ap: dict[int, list[_Socket]] = {id(ap): [] for ap in self.autopilots}
        shared: dict[LinkSpec, _Socket] = {}
        try:
            for text in conn + lst:
                for ap in self.autopilots:
                    idx = ap.system_id - 1  # vehicle i (0-based) has system id i + 1 and port base + i
                    spec = parse_endpoint(text, None if base_port is None else base_port + idx)
                    if base_port is not None and spec.is_network:
                        spec = spec.with_port(base_port + idx)
                    s = shared.get(spec)
                    if s is None:
                        guard = (SigningGuard(signing_key, clock=lambda: self.signing_clock())
                                 if signing_key is not None else None)
                        s = _Socket(spec, guard)
                        if guard is not None:
                            self._guards.append(guard)
                        shared[spec] = s
                        self._sockets.append(s)
                    s.autopilots.append(ap)
                    self._by_ap[id(ap)].append(s)
        except Exception:
            for s in self._sockets:
                s.transport.close()
            raise
        self._tlog: BinaryIO | None = open(tlog, "ab") if tlog is not None else None  # noqa: SIM115
        self.lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self.stats: dict[str, float] = {
            "datagrams_in": 0,
            "bytes_in": 0,
            "messages_in": 0,
            "malformed": 0,
            "signing_rejected": 0,
            "signing_bad_signature": 0,
            "signing_replay": 0,
            "signing_stale": 0,
            "signing_unsigned": 0,
            "unsigned_peers_skipped": 0,
            "messages_out": 0,
            "bytes_out": 0,
            "unsendable": 0,
            "send_errors": 0,
            "steps": 0,
            "lag_resets": 0,
            "errors": 0,
            "pace_holds": 0,
            "pace_hold_wall_ms": 0,
        }
        self.last_error = ""  # traceback of the last internal error (counted in stats["errors"])
        self.sim_time_s = 0.0
        self.link_time_s = 0.0
        self._last_wall_beat = -math.inf
        # the simulated clock held by slow companions (sitl_mock.pacing); None: it runs at speed_factor
        self.pacer = Pacer(float(pace_lead_s)) if pace_lead_s else None
        self._held_time_sent = -math.inf

    # ------------------------------------------------------------------ construction helpers
    @classmethod
    def from_scenario(
        cls, scenario: Scenario, vehicle_ids: Sequence[str] | None = None, **kwargs: Any
    ) -> MockFleet:
        """Vehicles of ``scenario`` (all, or those named) with system ids 1..N in scenario order."""
        order = [v.id for v in scenario.vehicles]
        wanted = order if vehicle_ids is None else list(vehicle_ids)
        for vid in wanted:
            if vid not in order:
                raise KeyError(f"scenario {scenario.name} has no vehicle {vid!r} (has {', '.join(order)})")
        chosen = [scenario.vehicle(vid) for vid in order if vid in wanted]
        ids = [order.index(v.id) + 1 for v in chosen]
        kwargs.setdefault("origin", scenario.origin)
        return cls(chosen, system_ids=ids, **kwargs)

    # ------------------------------------------------------------------ access
    def autopilot(self, key: str | int) -> Autopilot:
        """By vehicle id or system id."""
        for ap in self.autopilots:
            if ap.vehicle_id == key or ap.system_id == key:
                return ap
        raise KeyError(key)

    def addresses(self) -> list[tuple[str, str, int]]:
        """``(endpoint, host, local_port)`` for every socket (ports actually bound)."""
        return [(str(s.spec), *s.address) for s in self._sockets]

    def endpoints_of(self, key: str | int) -> list[tuple[str, int]]:
        """Local addresses of the sockets serving one vehicle."""
        return [s.address for s in self._by_ap[id(self.autopilot(key))]]

    # ------------------------------------------------------------------ lifecycle (ThreadedLoop)
    def _release(self) -> None:
        for s in self._sockets:
            s.transport.close()
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None

    # ------------------------------------------------------------------ loop
    def _run(self, duration_s: float | None = None) -> None:
        wall0 = time.monotonic()
        sim_wall0 = wall0
        last_wall = wall0
        last_sim = 0.0
        sims = [ap.sim for ap in self.autopilots]
        prev_now = wall0
        while self._running.is_set():
            now = time.monotonic()
            if duration_s is not None and now - wall0 >= duration_s:
                break
            target = (now - sim_wall0) * self.speed_factor
            if self.pacer is not None:
                bound = self.pacer.bound(now)
                if bound < target and self.sim_time_s + self.dt_s > bound + 1e-12:
                    # a companion is behind: the clock waits for it (no backlog builds up meanwhile);
                    # its next report (or its timeout) ends the wait
                    self._hold(now, now - prev_now)
                    sim_wall0 = now - self.sim_time_s / self.speed_factor
                    prev_now = now
                    self._wait_and_drain(HELD_WAIT_WALL_S)
                    continue
                target = min(target, bound)
            steps = 0
            with self.lock:
                while self.sim_time_s + self.dt_s <= target + 1e-12 and self._running.is_set():
                    self.sim_time_s += self.dt_s
                    wall = time.monotonic()
                    self.link_time_s += max(0.0, min(wall - last_wall, self.sim_time_s - last_sim))
                    last_wall, last_sim = wall, self.sim_time_s
                    try:
                        step_fleet(sims, self.dt_s, self.link_time_s)
                    except Exception:  # a bug must not kill the loop; it is counted
                        self._error()
                    self.stats["steps"] += 1
                    beat = wall - self._last_wall_beat >= 1.0
                    if beat:
                        self._last_wall_beat = wall
                    for ap in self.autopilots:
                        self._send(ap, ap.outgoing(self.link_time_s, beat), None, None, wall)
                    steps += 1
                    if steps >= 50:
                        break
                behind = target - self.sim_time_s
                if behind > max(1.0, 5 * self.dt_s) * self.speed_factor:
                    # cannot keep up: drop the backlog rather than spiral (counted)
                    sim_wall0 = now - self.sim_time_s / self.speed_factor
                    self.stats["lag_resets"] += 1
            prev_now = now
            next_step_wall = sim_wall0 + (self.sim_time_s + self.dt_s) / self.speed_factor
            timeout = max(0.0, min(next_step_wall - time.monotonic(), 0.05))
            self._wait_and_drain(timeout)

    def _hold(self, wall: float, waited_s: float) -> None:
        """One loop of the clock held by a slow companion (counted): the autopilots still tell their
        time (SYSTEM_TIME, and a heartbeat each wall second), so a companion's clock waits too."""
        with self.lock:
            self.stats["pace_holds"] += 1
            self.stats["pace_hold_wall_ms"] += round(1e3 * max(0.0, waited_s))
            beat = wall - self._last_wall_beat >= 1.0
            if beat:
                self._last_wall_beat = wall
            if beat or wall - self._held_time_sent >= HELD_TIME_PERIOD_WALL_S:
                self._held_time_sent = wall
                for ap in self.autopilots:
                    self._send(ap, [ap.system_time()] + ([ap.heartbeat()] if beat else []), None, None, wall)

    def _wait_and_drain(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for input on any endpoint (a TCP server's clients come and go, so
        the descriptors are gathered each time), then read every endpoint that has some."""
        by_fd: dict[int, _Socket] = {}
        for s in self._sockets:
            s.transport.flush()
            for fd in s.transport.filenos():
                by_fd[fd] = s
        if by_fd:
            try:
                ready, _, _ = select.select(list(by_fd), [], [], timeout_s)
            except (OSError, ValueError):  # a descriptor closed under us: read everything once
                ready = list(by_fd)
        else:
            time.sleep(timeout_s)
            ready = []
        down = [s for s in self._sockets if not s.transport.filenos()]  # a stream to reopen
        for s in dict.fromkeys([by_fd[fd] for fd in ready if fd in by_fd] + down):
            self._drain(s)

    def _drain(self, s: _Socket) -> None:
        datagram = s.transport.datagram
        for addr, data in s.transport.read(256):
            wall = time.monotonic()
            self.stats["datagrams_in"] += 1
            self.stats["bytes_in"] += len(data)
            parser = s.parsers.get(addr)
            if parser is None:
                if s.guard is not None:
                    parser = GuardedMAVLink(s.guard)
                else:
                    parser = mavlink.MAVLink(None)
                    parser.robust_parsing = True
                if len(s.parsers) > 4096:  # a flood from many addresses: forget the parsers, not the guard
                    s.parsers.clear()
                s.parsers[addr] = parser
            if datagram:
                # a UDP datagram carries whole frames: what a truncated one left behind must not
                # swallow the next datagram's frames (a stream keeps it: the rest is on its way)
                if parser.buf_len() > 0:
                    self.stats["malformed"] += 1
                self._reset(parser)
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception:
                self.stats["malformed"] += 1
                self._reset(parser)
                continue
            with self.lock:
                for m in msgs:
                    self._dispatch(s, m, addr, wall)

    @staticmethod
    def _reset(parser: Any) -> None:
        parser.buf = bytearray()
        parser.buf_index = 0
        parser.expected_length = mavlink.HEADER_LEN_V1 + 2
        parser.have_prefix_error = False

    def _dispatch(self, s: _Socket, msg: Any, addr: Peer, wall: float) -> None:
        if msg.get_type() == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            if "signature" in reason.lower() or "unsigned" in reason.lower():
                self.stats["signing_rejected"] += 1
                data = bytes(getattr(msg, "data", b""))
                if len(data) > 2 and data[0] == 0xFD and not data[2] & 1:
                    self.stats["signing_unsigned"] += 1
                self._signing_stats()
            else:
                self.stats["malformed"] += 1
            return
        if s.guard is not None:  # a correctly signed message: this peer may have telemetry
            s.signed_peers[addr] = wall
            if len(s.signed_peers) > 4096:
                s.signed_peers = {p: t for p, t in s.signed_peers.items() if wall - t <= PEER_TIMEOUT_S}
        if self._tlog is not None:
            self._record(msg.get_msgbuf())
        self.stats["messages_in"] += 1
        if self.pacer is not None and msg.get_type() == "TIMESYNC" and int(getattr(msg, "tc1", 1)) == 0:
            self._pace_report(s, msg, wall)
        ts = getattr(msg, "target_system", None)
        for ap in s.autopilots:
            if ts not in (None, 0) and ts != ap.system_id:
                continue
            try:
                out = ap.handle(msg, self.link_time_s)
            except Exception:  # malformed field values and the like: count, drop, keep flying
                self._error()
                continue
            self._send(ap, out, s, addr, wall)

    def _pace_report(self, s: _Socket, msg: Any, wall: float) -> None:
        """A companion's TIMESYNC request: the fleet time it has caught up with (sitl_mock.pacing), for
        the vehicle of its system id (every vehicle of the socket if none has it)."""
        assert self.pacer is not None
        aps = [ap for ap in s.autopilots if ap.system_id == msg.get_srcSystem()] or s.autopilots
        t = report_seconds(getattr(msg, "ts1", 0), self.epoch_unix_s)
        if t is None:
            return
        for ap in aps:
            self.pacer.report(ap.system_id, t, wall)

    def _send(
        self, ap: Autopilot, msgs: list[Any], only: _Socket | None, addr: Peer | None, wall: float
    ) -> None:
        if not msgs:
            return
        sockets = [only] if only is not None else self._by_ap[id(ap)]
        for m in msgs:
            try:
                frame = ap.encode(m)
            except Exception:
                self._error()
                continue
            if self._tlog is not None:
                self._record(frame)
            for s in sockets:
                dests = [addr] if addr is not None else s.destinations(wall)
                if not dests:
                    self.stats["unsendable"] += 1
                    if s.guard is not None and s.transport.peers(PEER_TIMEOUT_S):
                        self.stats["unsigned_peers_skipped"] += 1
                for d in dests:
                    if s.transport.write(frame, d):
                        self.stats["messages_out"] += 1
                        self.stats["bytes_out"] += len(frame)
                    else:
                        self.stats["send_errors"] += 1

    def _signing_stats(self) -> None:
        for k in ("bad_signature", "replay", "stale"):
            self.stats[f"signing_{k}"] = sum(g.stats[k] for g in self._guards)

    def _error(self) -> None:
        self.stats["errors"] += 1
        self.last_error = traceback.format_exc()

    def _record(self, frame: bytes | bytearray) -> None:
        assert self._tlog is not None
        self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(frame))


class MockAutopilot(MockFleet):
    """One mock autopilot (system id ``system_id``); see :class:`MockFleet` for the arguments."""

    def __init__(self, vehicle: Vehicle, *, system_id: int = 1, **kwargs: Any) -> None:
        super().__init__([vehicle], system_ids=[system_id], **kwargs)

    @property
    def ap(self) -> Autopilot:
        return self.autopilots[0]


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port that is free right now (for tests and examples)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def free_udp_block(n: int, host: str = "127.0.0.1", tries: int = 200) -> int:
    """A base port B such that UDP ports B .. B + n - 1 are free right now (``comap-sitl --base-port``).

    B is the kernel's pick of a free port, so two runs at once on one machine do not race for the
    same block."""
    for _ in range(tries):
        base = free_udp_port(host)
        if base + n > 65535:
            continue
        socks: list[socket.socket] = []
        try:
            for k in range(n):
                t = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(t)
                t.bind((host, base + k))
            return base
        except OSError:
            continue
        finally:
            for t in socks:
                t.close()
    raise RuntimeError(f"no block of {n} free UDP ports found")


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free right now (for tests and examples)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def tlog_frames(path: str | os.PathLike[str]) -> list[tuple[float, bytes]]:
    """Read a ``.tlog`` back: ``(unix_s, frame)`` pairs."""
    data = Path(path).read_bytes()
    out: list[tuple[float, bytes]] = []
    i = 0
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    while i + 8 < len(data):
        (us,) = struct.unpack(">Q", data[i : i + 8])
        i += 8
        # frame length from the header
        if data[i] == 0xFD:
            n = 10 + data[i + 1] + 2 + (13 if data[i + 2] & 1 else 0)
        elif data[i] == 0xFE:
            n = 6 + data[i + 1] + 2
        else:
            break
        out.append((us / 1e6, data[i : i + n]))
        i += n
    return out
