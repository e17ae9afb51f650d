"""A seeded network-fault proxy for live runs: UDP (MAVLink) and TCP (Zenoh) relays that drop, delay,
duplicate and partition, reproducibly.

There is no netem on the machines this runs on, so the faults are made in user space: each *route*
listens on a local port and relays to a target, and the participant is pointed at the route's port
instead of the target's (``comap-companion --mavlink udpout:127.0.0.1:ROUTE`` to reach its autopilot,
``--zenoh-connect tcp/127.0.0.1:ROUTE`` to reach a peer).

- **UDP** (datagrams, both directions): each datagram is dropped with probability ``loss``, sent twice
  with probability ``duplicate``, and delayed by ``delay_s`` plus a uniform ``[0, jitter_s)`` (so
  jitter reorders). One upstream socket per client, so the target tells clients apart.
- **TCP** (a byte stream, both directions): a stream cannot lose bytes, so a loss is what TCP makes
  of one, a retransmission: a chunk is held ``retransmit_s`` more with probability ``loss`` (again
  for each further loss drawn, doubling), in order; ``delay_s`` and ``jitter_s`` delay every chunk,
  never reordering. ``duplicate`` does not apply.
- **Partitions** (:class:`Partition`, ``START:END[:G1/G2/...]``, in the clock's seconds): from START
  to END a route whose two ends are in different groups (or every route, without groups) carries
  nothing: UDP datagrams are dropped; TCP connections are reset at once and new ones are refused (the
  peers see the link go down, and reconnect after END).

Seeded: every route and direction draws from its own ``random.Random(f"{seed}:{route}:{direction}")``,
so the n-th datagram of a route meets the same fate in every run with the same seed, whatever the
other routes carry. Delays are wall seconds (the network's time); partition windows are on the
``clock`` given (the fleet's simulated seconds in the launcher, ``--speed-factor`` times wall seconds
from the start in the CLI).

::

    comap-faultproxy --udp 14550=127.0.0.1:14540 --tcp 7450=127.0.0.1:7447 --loss 0.2 --delay 0.02 \\
        --duplicate 0.01 --partition 300:420 --speed-factor 40 --seed 1

    proxy = FaultProxy(seed=1, clock=lambda: mock.sim_time_s,
                       partitions=[Partition.parse("300:420:U1,U2/U3,U4")])
    port = proxy.add_udp("mav-U1", ("127.0.0.1", 14541), Faults(loss=0.2))
    port = proxy.add_tcp("mesh-U1-U3", ("127.0.0.1", 7448), Faults(loss=0.2), ends=("U1", "U3"))
    proxy.start(); ...; proxy.stop(); proxy.stats["mesh-U1-U3"]
"""

from __future__ import annotations

import argparse
import contextlib
import heapq
import itertools
import math
import random
import select
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import FrameType
from typing import Any

from mavlink_io.loop import ThreadedLoop

__all__ = ["FaultProxy", "Faults", "Partition", "fate", "main"]

MAX_UDP_CLIENTS = 256
MAX_TCP_BUFFER_BYTES = 16 << 20
READ_BYTES = 65535


class FaultSpecError(ValueError):
    """A fault option that cannot be used (the message names it)."""


@dataclass(frozen=True)
class Faults:
    """What a route does to what it carries (see the module docstring)."""

    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    duplicate: float = 0.0
    retransmit_s: float = 0.2  # TCP: the hold of one lost chunk (Linux's minimum RTO)

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v < 1.0):
                raise FaultSpecError(f"{name} must be in [0, 1), got {v}")
        for name in ("delay_s", "jitter_s", "retransmit_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 60.0):
                raise FaultSpecError(f"{name} must be in [0, 60] s, got {v}")

    @property
    def none(self) -> bool:
        return self.loss == 0.0 and self.delay_s == 0.0 and self.jitter_s == 0.0 and self.duplicate == 0.0


@dataclass(frozen=True)
class Partition:
    """From ``start_s`` to ``end_s`` the groups cannot reach one another (no groups: nobody reaches
    anybody)."""

    start_s: float
    end_s: float
    groups: tuple[frozenset[str], ...] = field(default_factory=tuple)

    @classmethod
    def parse(cls, text: str, option: str = "--partition") -> Partition:
        """``START:END`` or ``START:END:A,B/C,D`` (seconds; members separated by commas, groups by ``/``)."""
        parts = text.strip().split(":", 2)
        if len(parts) < 2:
            raise FaultSpecError(f"{option} {text!r}: expected START:END[:A,B/C,D]")
        try:
            start, end = float(parts[0]), float(parts[1])
        except ValueError:
            raise FaultSpecError(f"{option} {text!r}: START and END must be numbers of seconds") from None
        if not (math.isfinite(start) and math.isfinite(end) and 0.0 <= start < end):
            raise FaultSpecError(f"{option} {text!r}: need 0 <= START < END")
        groups: tuple[frozenset[str], ...] = ()
        if len(parts) == 3:
            groups = tuple(frozenset(m.strip() for m in g.split(",") if m.strip())
                           for g in parts[2].split("/"))
            if len(groups) < 2 or any(not g for g in groups):
                raise FaultSpecError(f"{option} {text!r}: give at least two non-empty groups, "
                                     "e.g. U1,U2/U3,U4")
            seen: set[str] = set()
            for g in groups:
                if seen & g:
                    raise FaultSpecError(f"{option} {text!r}: {sorted(seen & g)[0]} is in two groups")
                seen |= g
        return cls(start, end, groups)

    def members(self) -> frozenset[str]:
        return frozenset().union(*self.groups) if self.groups else frozenset()

    def cuts(self, ends: tuple[str, str] | None, t_s: float) -> bool:
        """Whether a route between ``ends`` carries nothing at time ``t_s``."""
        if not self.start_s <= t_s < self.end_s:
            return False
        if not self.groups:
            return True
        if ends is None:
            return False
        ga = next((i for i, g in enumerate(self.groups) if ends[0] in g), None)
        gb = next((i for i, g in enumerate(self.groups) if ends[1] in g), None)
        return ga is not None and gb is not None and ga != gb


def fate(rng: random.Random, faults: Faults, stream: bool) -> list[float]:
    """The delays (wall seconds) of the copies of one packet: ``[]`` dropped, two entries duplicated.
    A stream (TCP) never drops: each loss drawn holds the chunk for a retransmission, doubling."""
    base = faults.delay_s + (rng.random() * faults.jitter_s if faults.jitter_s > 0 else 0.0)
    if stream:
        hold, rto = 0.0, faults.retransmit_s
        while faults.loss > 0 and rng.random() < faults.loss and rto < 30.0:
            hold += rto
            rto *= 2.0
        return [base + hold]
    if faults.loss > 0 and rng.random() < faults.loss:
        return []
    out = [base]
    if faults.duplicate > 0 and rng.random() < faults.duplicate:
        out.append(base + (rng.random() * faults.jitter_s if faults.jitter_s > 0 else 0.0))
    return out


def _stats() -> dict[str, int]:
    return {"packets": 0, "forwarded": 0, "dropped": 0, "duplicated": 0, "delayed": 0, "partitioned": 0,
            "bytes": 0, "connections": 0, "refused": 0, "resets": 0}


@dataclass
class _Route:
    name: str
    kind: str  # "udp" | "tcp"
    sock: socket.socket
    target: tuple[str, int]
    faults: Faults
    ends: tuple[str, str] | None
    rngs: dict[str, random.Random]
    stats: dict[str, int] = field(default_factory=_stats)
    clients: dict[tuple[str, int], socket.socket] = field(default_factory=dict)  # UDP: client -> upstream
    conns: list[_Conn] = field(default_factory=list)  # TCP


@dataclass
class _Conn:
    route: _Route
    down: socket.socket  # the client's side
    up: socket.socket  # the target's side
    out: dict[int, bytearray] = field(default_factory=dict)  # fileno -> bytes due and not yet sent
    last_due: dict[str, float] = field(default_factory=lambda: {"up": 0.0, "down": 0.0})
    closed: bool = False


class FaultProxy(ThreadedLoop):
    thread_name = "comap-faultproxy"

    """The relays (see the module docstring): ``add_udp`` / ``add_tcp`` before ``start()``."""

    def __init__(self, *, seed: int = 0, clock: Callable[[], float] | None = None,
                 partitions: Sequence[Partition] = (), host: str = "127.0.0.1") -> None:
        t0 = time.monotonic()
        self.clock = clock or (lambda: time.monotonic() - t0)
        self.seed = seed
        self.partitions = list(partitions)
        self.host = host
        self.routes: dict[str, _Route] = {}
        self._by_fd: dict[int, tuple[str, Any]] = {}
        self._queue: list[tuple[float, int, Callable[[], None]]] = []
        self._seq = itertools.count()
        self._lock = threading.Lock()
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self.errors = 0

    # ------------------------------------------------------------------ routes
    def _rngs(self, name: str) -> dict[str, random.Random]:
        return {d: random.Random(f"{self.seed}:{name}:{d}") for d in ("up", "down")}

    def _listen(self, kind: int, port: int) -> socket.socket:
        s = socket.socket(socket.AF_INET, kind)
        if kind == socket.SOCK_STREAM:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((self.host, port))
        if kind == socket.SOCK_STREAM:
            s.listen(64)
        s.setblocking(False)
        return s

    def add_udp(self, name: str, target: tuple[str, int], faults: Faults = Faults(), *,
                ends: tuple[str, str] | None = None, port: int = 0) -> int:
        """A UDP relay to ``target``; returns the port it listens on (``port`` 0: a free one)."""
        s = self._listen(socket.SOCK_DGRAM, port)
        r = _Route(name, "udp", s, target, faults, ends, self._rngs(name))
        self.routes[name] = r
        self._by_fd[s.fileno()] = ("udp-listen", r)
        return int(s.getsockname()[1])

    def add_tcp(self, name: str, target: tuple[str, int], faults: Faults = Faults(), *,
                ends: tuple[str, str] | None = None, port: int = 0) -> int:
        """A TCP relay to ``target``; returns the port it listens on."""
        s = self._listen(socket.SOCK_STREAM, port)
        r = _Route(name, "tcp", s, target, faults, ends, self._rngs(name))
        self.routes[name] = r
        self._by_fd[s.fileno()] = ("tcp-listen", r)
        return int(s.getsockname()[1])

    @property
    def stats(self) -> dict[str, dict[str, int]]:
        return {name: dict(r.stats) for name, r in self.routes.items()}

    def totals(self) -> dict[str, int]:
        out = _stats()
        for r in self.routes.values():
            for k, v in r.stats.items():
                out[k] += v
        return out

    def cut(self, route: _Route) -> bool:
        t = self.clock()
        return any(p.cuts(route.ends, t) for p in self.partitions)

    # ------------------------------------------------------------------ lifecycle (ThreadedLoop)
    def _release(self) -> None:
        for r in self.routes.values():
            for c in list(r.conns):
                self._close(c)
            for u in r.clients.values():
                u.close()
            r.sock.close()

    # ------------------------------------------------------------------ loop
    def _schedule(self, due: float, action: Callable[[], None]) -> None:
        heapq.heappush(self._queue, (due, next(self._seq), action))

    def _run(self, duration_s: float | None = None) -> None:
        t_end = None if duration_s is None else time.monotonic() + duration_s
        while self._running.is_set() and (t_end is None or time.monotonic() < t_end):
            try:
                self._once()
            except Exception:  # noqa: BLE001 - a relay must not die of one bad socket; counted
                self.errors += 1

    def _once(self) -> None:
        now = time.monotonic()
        while self._queue and self._queue[0][0] <= now:
            _, _, action = heapq.heappop(self._queue)
            action()
        for r in self.routes.values():  # a partition that began resets the route's TCP connections
            if r.kind == "tcp" and r.conns and self.cut(r):
                for c in list(r.conns):
                    r.stats["resets"] += 1
                    self._close(c)
        readers = list(self._by_fd)
        writers = [fd for r in self.routes.values() for c in r.conns for fd, buf in c.out.items() if buf]
        timeout = 0.02
        if self._queue:
            timeout = max(0.0, min(timeout, self._queue[0][0] - time.monotonic()))
        try:
            readable, writable, _ = select.select(readers, writers, [], timeout)
        except (OSError, ValueError):
            self._prune()
            return
        for fd in writable:
            self._flush_fd(fd)
        for fd in readable:
            entry = self._by_fd.get(fd)
            if entry is not None:
                self._readable(*entry)

    def _prune(self) -> None:
        for fd in list(self._by_fd):
            try:
                select.select([fd], [], [], 0)
            except (OSError, ValueError):
                self._by_fd.pop(fd, None)

    def _readable(self, what: str, obj: Any) -> None:
        if what == "udp-listen":
            self._udp_from_client(obj)
        elif what == "udp-up":
            self._udp_from_target(*obj)
        elif what == "tcp-listen":
            self._accept(obj)
        else:
            self._tcp_read(*obj)

    # ------------------------------------------------------------------ UDP
    def _pass(self, r: _Route, direction: str, n: int, send: Callable[[], None]) -> None:
        r.stats["packets"] += 1
        if self.cut(r):
            r.stats["partitioned"] += 1
            return
        delays = fate(r.rngs[direction], r.faults, stream=False)
        if not delays:
            r.stats["dropped"] += 1
            return
        if len(delays) > 1:
            r.stats["duplicated"] += 1
        now = time.monotonic()
        for d in delays:
            if d > 0:
                r.stats["delayed"] += 1
                self._schedule(now + d, send)
            else:
                send()
        r.stats["forwarded"] += 1
        r.stats["bytes"] += n

    def _udp_from_client(self, r: _Route) -> None:
        for _ in range(256):
            try:
                data, addr = r.sock.recvfrom(READ_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            up = r.clients.get(addr)
            if up is None:
                if len(r.clients) >= MAX_UDP_CLIENTS:
                    old_addr, old = next(iter(r.clients.items()))
                    self._by_fd.pop(old.fileno(), None)
                    old.close()
                    del r.clients[old_addr]
                up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                up.bind((self.host, 0))
                up.setblocking(False)
                r.clients[addr] = up
                self._by_fd[up.fileno()] = ("udp-up", (r, addr))

            def send(up: socket.socket = up, data: bytes = data) -> None:
                with contextlib.suppress(OSError):
                    up.sendto(data, r.target)

            self._pass(r, "up", len(data), send)

    def _udp_from_target(self, r: _Route, client: tuple[str, int]) -> None:
        up = r.clients.get(client)
        if up is None:
            return
        for _ in range(256):
            try:
                data = up.recv(READ_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP unreachable from a target not up yet
                return

            def send(data: bytes = data) -> None:
                with contextlib.suppress(OSError):
                    r.sock.sendto(data, client)

            self._pass(r, "down", len(data), send)

    # ------------------------------------------------------------------ TCP
    def _accept(self, r: _Route) -> None:
        try:
            down, _ = r.sock.accept()
        except (BlockingIOError, InterruptedError, OSError):
            return
        if self.cut(r):
            r.stats["refused"] += 1
            down.close()
            return
        up = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        up.settimeout(1.0)
        try:
            up.connect(r.target)
        except OSError:
            r.stats["refused"] += 1
            up.close()
            down.close()
            return
        for s in (up, down):
            s.setblocking(False)
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        c = _Conn(r, down, up, {down.fileno(): bytearray(), up.fileno(): bytearray()})
        r.conns.append(c)
        r.stats["connections"] += 1
        self._by_fd[down.fileno()] = ("tcp", (c, "up"))
        self._by_fd[up.fileno()] = ("tcp", (c, "down"))

    def _tcp_read(self, c: _Conn, direction: str) -> None:
        if c.closed:
            return
        src, dst = (c.down, c.up) if direction == "up" else (c.up, c.down)
        try:
            data = src.recv(READ_BYTES)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        r = c.route
        now = time.monotonic()
        due = max(c.last_due[direction], now + fate(r.rngs[direction], r.faults, stream=True)[0])
        c.last_due[direction] = due
        if not data:  # the peer closed: what is in flight arrives first, then the other side closes
            self._schedule(due, lambda: self._close(c))
            self._by_fd.pop(src.fileno(), None)
            return
        r.stats["packets"] += 1
        r.stats["bytes"] += len(data)
        if due > now:
            r.stats["delayed"] += 1
        fd = dst.fileno()

        def deliver() -> None:
            if c.closed:
                return
            buf = c.out[fd]
            buf += data
            r.stats["forwarded"] += 1
            if len(buf) > MAX_TCP_BUFFER_BYTES:
                r.stats["resets"] += 1
                self._close(c)
                return
            self._flush(c, dst)

        if due <= now:
            deliver()
        else:
            self._schedule(due, deliver)

    def _flush_fd(self, fd: int) -> None:
        entry = self._by_fd.get(fd)
        if entry is None or entry[0] != "tcp":
            return
        c, _ = entry[1]
        sock = c.up if c.up.fileno() == fd else c.down
        self._flush(c, sock)

    def _flush(self, c: _Conn, sock: socket.socket) -> None:
        if c.closed:
            return
        buf = c.out[sock.fileno()]
        if not buf:
            return
        try:
            n = sock.send(buf)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._close(c)
            return
        del buf[:n]

    def _close(self, c: _Conn) -> None:
        if c.closed:
            return
        c.closed = True
        for s in (c.down, c.up):
            try:
                fd = s.fileno()
            except OSError:
                fd = -1
            self._by_fd.pop(fd, None)
            with contextlib.suppress(OSError):
                s.close()
        if c in c.route.conns:
            c.route.conns.remove(c)


# ---------------------------------------------------------------------------------------------- CLI


def _route_arg(text: str, option: str) -> tuple[int, tuple[str, int]]:
    listen, sep, target = text.partition("=")
    host, hsep, port = target.rpartition(":")
    try:
        lp, tp = int(listen), int(port)
    except ValueError:
        raise FaultSpecError(f"{option} {text!r}: expected LISTEN_PORT=HOST:PORT") from None
    if not sep or not hsep or not host or not (0 <= lp <= 65535 and 1 <= tp <= 65535):
        raise FaultSpecError(f"{option} {text!r}: expected LISTEN_PORT=HOST:PORT (ports 1-65535)")
    return lp, (host, tp)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="comap-faultproxy", description=__doc__.split("\n\n")[0])
    p.add_argument("--udp", action="append", default=[], metavar="PORT=HOST:PORT",
                   help="relay UDP datagrams arriving on 127.0.0.1:PORT to HOST:PORT (repeatable)")
    p.add_argument("--tcp", action="append", default=[], metavar="PORT=HOST:PORT",
                   help="relay TCP connections to 127.0.0.1:PORT to HOST:PORT (repeatable)")
    p.add_argument("--loss", type=float, default=0.0, help="probability a datagram is dropped (TCP: held)")
    p.add_argument("--delay", type=float, default=0.0, metavar="S", help="wall seconds added to each packet")
    p.add_argument("--jitter", type=float, default=0.0, metavar="S", help="up to this much more, at random")
    p.add_argument("--duplicate", type=float, default=0.0, help="probability a datagram is sent twice")
    p.add_argument("--partition", action="append", default=[], metavar="START:END",
                   help="carry nothing from START to END (clock seconds, see --speed-factor; repeatable)")
    p.add_argument("--speed-factor", type=float, default=1.0, metavar="F",
                   help="partition windows are in F x wall seconds from the start (a fleet at F x)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S wall seconds")
    args = p.parse_args(argv)
    try:
        faults = Faults(loss=args.loss, delay_s=args.delay, jitter_s=args.jitter, duplicate=args.duplicate)
        parts = [Partition.parse(t) for t in args.partition]
        if not (math.isfinite(args.speed_factor) and args.speed_factor > 0):
            raise FaultSpecError(f"--speed-factor must be > 0, got {args.speed_factor}")
        udp = [_route_arg(t, "--udp") for t in args.udp]
        tcp = [_route_arg(t, "--tcp") for t in args.tcp]
        if not udp and not tcp:
            raise FaultSpecError("give at least one --udp or --tcp route")
        t0 = time.monotonic()
        proxy = FaultProxy(seed=args.seed, partitions=parts,
                           clock=lambda: (time.monotonic() - t0) * args.speed_factor)
        for lp, target in udp:
            proxy.add_udp(f"udp:{lp}", target, faults, port=lp)
        for lp, target in tcp:
            proxy.add_tcp(f"tcp:{lp}", target, faults, port=lp)
    except FaultSpecError as exc:
        print(f"comap-faultproxy: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"comap-faultproxy: cannot listen: {exc.strerror or exc}", file=sys.stderr)
        return 2
    stop = threading.Event()

    def _stop(signum: int, frame: FrameType | None) -> None:
        stop.set()
        proxy._running.clear()

    previous = {sig: signal.signal(sig, _stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    routes = ", ".join(f"{r.kind} {r.sock.getsockname()[1]} -> {r.target[0]}:{r.target[1]}"
                       for r in proxy.routes.values())
    print(f"comap-faultproxy: {routes}; loss {faults.loss:g}, delay {faults.delay_s:g} s, "
          f"duplicate {faults.duplicate:g}, seed {args.seed}", file=sys.stderr)
    try:
        proxy.run_forever(args.duration)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        t = proxy.totals()
        proxy.stop()
        print(f"comap-faultproxy: {t['packets']} packets, {t['forwarded']} forwarded, "
              f"{t['dropped']} dropped, {t['duplicated']} duplicated, {t['partitioned']} cut by partitions, "
              f"{t['resets']} resets",
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
