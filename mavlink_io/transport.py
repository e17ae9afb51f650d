"""Byte transports under the MAVLink links: UDP (in / out), TCP (client / server) and serial ports.

Every transport is non-blocking and speaks bytes, not messages: ``filenos()`` for ``select``,
``read()`` -> ``[(peer, bytes), ...]`` (whatever is ready now), ``write(data, peer)``, ``peers()``
(where a message without a known destination goes) and ``close()``. A *peer* is an opaque key: the
sender's address for UDP, a connection number for a TCP server, a constant for a TCP client or a
serial port (one peer). ``datagram`` says whether one ``read`` chunk holds whole frames (UDP) or a
piece of a byte stream (TCP, serial) that the MAVLink parser must keep across reads.

Streams queue what the other side cannot take yet (up to :data:`TX_QUEUE_BYTES`, then new data is
dropped whole and counted in ``stats["dropped_bytes"]``), so a slow serial line never blocks the
caller. A TCP client whose connection drops, and a serial port that goes away (a flight controller
rebooting on USB re-enumerates its port), are reopened at most once per :data:`REOPEN_PERIOD_S`,
counted in ``stats["reopens"]``. A TCP server keeps every client that connects; one that hangs up
is dropped.

:func:`open_transport` builds the one a :class:`~mavlink_io.link.LinkSpec` names and raises
:class:`~mavlink_io.link.LinkSpecError` naming the link when it cannot be opened.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import socket
import time
from collections.abc import Hashable
from typing import TYPE_CHECKING, Any, ClassVar

if TYPE_CHECKING:
    from mavlink_io.link import LinkSpec

Peer = Hashable
TX_QUEUE_BYTES = 1 << 16
REOPEN_PERIOD_S = 1.0
READ_CHUNK_BYTES = 65535


def _stats() -> dict[str, int]:
    return {"bytes_in": 0, "bytes_out": 0, "dropped_bytes": 0, "send_errors": 0, "reopens": 0,
            "connections": 0}


class Transport:
    """The interface (see the module docstring); the subclasses below implement it."""

    datagram: ClassVar[bool] = False
    fixed: bool = True  # one peer (udpout, tcp, serial) rather than whoever talks to us

    def __init__(self, spec: LinkSpec) -> None:
        self.spec = spec
        self.stats = _stats()

    def filenos(self) -> list[int]:
        raise NotImplementedError

    def read(self, max_chunks: int = 256) -> list[tuple[Peer, bytes]]:
        raise NotImplementedError

    def write(self, data: bytes, peer: Peer) -> bool:
        raise NotImplementedError

    def peers(self, max_age_s: float | None = None) -> list[Peer]:
        raise NotImplementedError

    def flush(self) -> None:
        """Push queued stream bytes out (no-op for UDP)."""

    def close(self) -> None:
        raise NotImplementedError

    @property
    def local_address(self) -> tuple[str, int]:
        raise NotImplementedError

    def wait_readable(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` for input (just sleeps while a stream is down)."""
        fds = self.filenos()
        if not fds:
            if timeout_s > 0:
                time.sleep(timeout_s)
            return False
        try:
            ready, _, _ = select.select(fds, [], [], max(timeout_s, 0.0))
        except (OSError, ValueError):
            return False
        return bool(ready)


# ---------------------------------------------------------------------------------------------- UDP


class UdpTransport(Transport):
    """``udpin`` binds HOST:PORT and answers every sender; ``udpout`` sends to HOST:PORT from an
    ephemeral port (and takes what comes back there)."""

    datagram = True

    def __init__(self, spec: LinkSpec, *, reuse_address: bool = False,
                 buffer_bytes: int | None = None) -> None:
        super().__init__(spec)
        self.fixed = spec.mode == "udpout"
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        try:
            if buffer_bytes:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, buffer_bytes)
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, buffer_bytes)
            if self.fixed:
                self.sock.bind(("0.0.0.0", 0))
                self.remote: tuple[str, int] | None = (socket.gethostbyname(spec.host), spec.port)
            else:
                if reuse_address:
                    self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self.sock.bind((spec.host, spec.port))
                self.remote = None
        except OSError:
            self.sock.close()
            raise
        self._heard: dict[tuple[str, int], float] = {}  # address -> monotonic time last heard

    def filenos(self) -> list[int]:
        return [self.sock.fileno()]

    def read(self, max_chunks: int = 256) -> list[tuple[Peer, bytes]]:
        out: list[tuple[Peer, bytes]] = []
        for _ in range(max_chunks):
            try:
                data, addr = self.sock.recvfrom(READ_CHUNK_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable surfaces here on Linux: the peer is not up yet
                break
            if self.remote is None:
                self._heard[addr] = time.monotonic()
            self.stats["bytes_in"] += len(data)
            out.append((addr, data))
        return out

    def write(self, data: bytes, peer: Peer) -> bool:
        try:
            self.sock.sendto(data, peer)  # type: ignore[call-overload]
        except OSError:
            self.stats["send_errors"] += 1
            return False
        self.stats["bytes_out"] += len(data)
        return True

    def peers(self, max_age_s: float | None = None) -> list[Peer]:
        if self.remote is not None:
            return [self.remote]
        if max_age_s is None:
            return list(self._heard)
        now = time.monotonic()
        return [a for a, t in self._heard.items() if now - t <= max_age_s]

    def close(self) -> None:
        self.sock.close()

    @property
    def local_address(self) -> tuple[str, int]:
        host, port = self.sock.getsockname()[:2]
        return str(host), int(port)


# ---------------------------------------------------------------------------------------------- streams


class _Stream:
    """One byte stream (a TCP connection or a serial port's descriptor) with a bounded send queue."""

    def __init__(self, fd: int, stats: dict[str, int], sock: socket.socket | None = None) -> None:
        self.fd = fd
        self.sock = sock
        self.stats = stats
        self.pending = bytearray()
        self.alive = True

    def _send(self, data: bytes | bytearray) -> int:
        if self.sock is not None:
            return self.sock.send(data)
        return os.write(self.fd, data)

    def flush(self) -> None:
        while self.pending and self.alive:
            try:
                n = self._send(self.pending)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.alive = False
                return
            self.stats["bytes_out"] += n
            del self.pending[:n]
            if n == 0:
                return

    def write(self, data: bytes) -> bool:
        if not self.alive:
            return False
        if len(self.pending) + len(data) > TX_QUEUE_BYTES:
            self.stats["dropped_bytes"] += len(data)  # whole frames only: the stream stays parseable
            return False
        self.pending += data
        self.flush()
        return self.alive

    def read(self, zero_is_eof: bool = True) -> bytes | None:
        """Bytes ready now (b"" if none); None when the other side is gone (a socket that reads 0
        bytes has been closed; a tty may read 0 bytes just for having none: ``zero_is_eof``)."""
        try:
            data = self.sock.recv(READ_CHUNK_BYTES) if self.sock is not None else os.read(self.fd,
                                                                                           READ_CHUNK_BYTES)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as exc:
            if exc.errno == errno.EAGAIN:
                return b""
            self.alive = False
            return None
        if not data:
            if not zero_is_eof:
                return b""
            self.alive = False  # EOF: the peer closed the connection
            return None
        self.stats["bytes_in"] += len(data)
        return data


class _OneStreamTransport(Transport):
    """A transport with at most one byte stream to one peer (a TCP client, a serial port): writes,
    peers and flush on that stream; a stream that dies on a write is taken down (``_down``)."""

    PEER: Peer
    _stream: _Stream | None

    def _down(self) -> None:
        raise NotImplementedError

    def write(self, data: bytes, peer: Peer) -> bool:
        if self._stream is None:
            return False
        ok = self._stream.write(data)
        if not self._stream.alive:
            self._down()
        return ok

    def peers(self, max_age_s: float | None = None) -> list[Peer]:
        return [self.PEER] if self._stream is not None else []

    def flush(self) -> None:
        if self._stream is not None:
            self._stream.flush()


class TcpClientTransport(_OneStreamTransport):
    """``tcp:HOST:PORT``: connects at once (refused = cannot be opened), reconnects when dropped."""

    PEER = "tcp"

    def __init__(self, spec: LinkSpec, *, connect_timeout_s: float = 5.0) -> None:
        super().__init__(spec)
        self.remote = (socket.gethostbyname(spec.host), spec.port)
        self._stream: _Stream | None = None
        self._connecting: socket.socket | None = None
        self._last_try = -float("inf")
        sock = socket.create_connection(self.remote, timeout=connect_timeout_s)
        self._up(sock)

    def _up(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._stream = _Stream(sock.fileno(), self.stats, sock)
        self.stats["connections"] += 1

    def _down(self) -> None:
        if self._stream is not None and self._stream.sock is not None:
            self._stream.sock.close()
        self._stream = None

    def _retry(self) -> None:
        """Reconnect without blocking: start a connect, finish it on a later call."""
        now = time.monotonic()
        if self._connecting is None:
            if now - self._last_try < REOPEN_PERIOD_S:
                return
            self._last_try = now
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.setblocking(False)
            err = s.connect_ex(self.remote)
            if err not in (0, errno.EINPROGRESS, errno.EALREADY, errno.EWOULDBLOCK):
                s.close()
                return
            self._connecting = s
        s = self._connecting
        _, writable, _ = select.select([], [s], [], 0)
        if not writable:
            if now - self._last_try > 5.0:
                s.close()
                self._connecting = None
            return
        self._connecting = None
        if s.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR) != 0:
            s.close()
            return
        self.stats["reopens"] += 1
        self._up(s)

    def filenos(self) -> list[int]:
        return [] if self._stream is None else [self._stream.fd]

    def read(self, max_chunks: int = 256) -> list[tuple[Peer, bytes]]:
        if self._stream is None:
            self._retry()
            return []
        self._stream.flush()
        out: list[tuple[Peer, bytes]] = []
        for _ in range(max_chunks):
            data = self._stream.read()
            if data is None:
                self._down()
                break
            if not data:
                break
            out.append((self.PEER, data))
        return out

    def close(self) -> None:
        self._down()
        if self._connecting is not None:
            self._connecting.close()
            self._connecting = None

    @property
    def local_address(self) -> tuple[str, int]:
        if self._stream is not None and self._stream.sock is not None:
            host, port = self._stream.sock.getsockname()[:2]
            return str(host), int(port)
        return "", 0


class TcpServerTransport(Transport):
    """``tcpin:HOST:PORT``: listens; every client that connects is a peer until it hangs up."""

    fixed = False

    def __init__(self, spec: LinkSpec) -> None:
        super().__init__(spec)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # rebind over TIME_WAIT
            self.sock.bind((spec.host, spec.port))
            self.sock.listen(8)
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        self._conns: dict[int, _Stream] = {}
        self._next = 0

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._next += 1
            self._conns[self._next] = _Stream(conn.fileno(), self.stats, conn)
            self.stats["connections"] += 1

    def _drop(self, key: int) -> None:
        s = self._conns.pop(key, None)
        if s is not None and s.sock is not None:
            s.sock.close()

    def filenos(self) -> list[int]:
        return [self.sock.fileno(), *(s.fd for s in self._conns.values())]

    def read(self, max_chunks: int = 256) -> list[tuple[Peer, bytes]]:
        self._accept()
        out: list[tuple[Peer, bytes]] = []
        for key, s in list(self._conns.items()):
            s.flush()
            for _ in range(max_chunks):
                data = s.read()
                if data is None:
                    self._drop(key)
                    break
                if not data:
                    break
                out.append((key, data))
        return out

    def write(self, data: bytes, peer: Peer) -> bool:
        s = self._conns.get(peer)  # type: ignore[call-overload]
        if s is None:
            return False
        ok = s.write(data)
        if not s.alive:
            self._drop(peer)  # type: ignore[arg-type]
        return ok

    def peers(self, max_age_s: float | None = None) -> list[Peer]:
        return list(self._conns)

    def flush(self) -> None:
        for s in self._conns.values():
            s.flush()

    def close(self) -> None:
        for key in list(self._conns):
            self._drop(key)
        self.sock.close()

    @property
    def local_address(self) -> tuple[str, int]:
        host, port = self.sock.getsockname()[:2]
        return str(host), int(port)


class SerialTransport(_OneStreamTransport):
    """``serial:DEVICE:BAUD``: pyserial opens and configures the port (raw, 8N1, the baud rate, an
    exclusive lock); reads and writes go to its descriptor without blocking (POSIX)."""

    PEER = "serial"

    def __init__(self, spec: LinkSpec) -> None:
        super().__init__(spec)
        self._port: Any = None
        self._stream: _Stream | None = None
        self._last_try = -float("inf")
        self._open()

    def _open(self) -> None:
        import serial  # pyserial: imported here so UDP/TCP users never need it

        port = serial.Serial(self.spec.device, self.spec.baud, timeout=0, write_timeout=0, exclusive=True)
        fd = port.fileno()
        os.set_blocking(fd, False)
        self._port = port
        self._stream = _Stream(fd, self.stats)
        self.stats["connections"] += 1

    def _down(self) -> None:
        if self._port is not None:
            with contextlib.suppress(OSError):
                self._port.close()
        self._port = None
        self._stream = None

    def _retry(self) -> None:
        now = time.monotonic()
        if now - self._last_try < REOPEN_PERIOD_S:
            return
        self._last_try = now
        try:
            self._open()
        except (OSError, ValueError):  # serial.SerialException is an OSError
            return
        self.stats["reopens"] += 1

    def filenos(self) -> list[int]:
        return [] if self._stream is None else [self._stream.fd]

    def read(self, max_chunks: int = 256) -> list[tuple[Peer, bytes]]:
        if self._stream is None:
            self._retry()
            return []
        stream = self._stream
        stream.flush()
        try:
            readable, _, _ = select.select([stream.fd], [], [], 0)
        except (OSError, ValueError):
            readable = [stream.fd]
        if not readable:
            return []
        out: list[tuple[Peer, bytes]] = []
        for i in range(max_chunks):
            # a raw tty (VMIN 0) reads 0 bytes when it has none: only "readable, yet nothing" at the
            # first read is a hang-up (a USB port unplugged, the far end of a pty closed)
            data = stream.read(zero_is_eof=i == 0)
            if data is None:
                self._down()
                break
            if not data:
                break
            out.append((self.PEER, data))
        return out

    def close(self) -> None:
        self._down()

    @property
    def local_address(self) -> tuple[str, int]:
        return self.spec.device, self.spec.baud


def open_transport(spec: LinkSpec, *, reuse_address: bool = False, buffer_bytes: int | None = None,
                   connect_timeout_s: float = 5.0) -> Transport:
    """The transport ``spec`` names; :class:`LinkSpecError` (naming the link) when it cannot be opened."""
    from mavlink_io.link import LinkSpecError

    try:
        if spec.mode in ("udpin", "udpout"):
            return UdpTransport(spec, reuse_address=reuse_address, buffer_bytes=buffer_bytes)
        if spec.mode == "tcp":
            return TcpClientTransport(spec, connect_timeout_s=connect_timeout_s)
        if spec.mode == "tcpin":
            return TcpServerTransport(spec)
        if spec.mode == "serial":
            return SerialTransport(spec)
    except ModuleNotFoundError as exc:
        raise LinkSpecError(f"link {spec}: serial links need pyserial ({exc})") from None
    except (OSError, ValueError) as exc:  # refused, unresolvable host, port in use, no such device
        text = getattr(exc, "strerror", None) or str(exc)
        raise LinkSpecError(f"link {spec}: cannot be opened: {text}") from exc
    raise LinkSpecError(f"link {spec}: unknown link type {spec.mode!r}")
