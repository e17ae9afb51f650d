"""A MAVLink 2 endpoint over UDP: framing, optional signing, ``.tlog`` recording, malformed input counted.

``udpin:HOST:PORT`` binds and answers whoever sent to it (several vehicles may share the port: each
system id's address is remembered and messages with a ``target_system`` go there);
``udpout:HOST:PORT`` sends to that address from an ephemeral port. ``udpin://HOST:PORT`` (MAVSDK's
spelling) is accepted too.
"""

from __future__ import annotations

import os
import select
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Any, BinaryIO, Literal

from common.errors import ComapError
from common.mavproto import Msg
from mavlink_io.codec import MAVLink, from_pymavlink, to_pymavlink

GCS_SYSTEM_ID = 245
MAV_COMP_ID_MISSIONPLANNER = 190
SIGNING_EPOCH_UNIX_S = 1420070400  # MAVLink 2 signing timestamps count 10 us from 2015-01-01


class LinkSpecError(ComapError, ValueError):
    """A link specification (``udpin:HOST:PORT``) that cannot be used."""


@dataclass(frozen=True)
class LinkSpec:
    mode: Literal["udpin", "udpout"]
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.mode}:{self.host}:{self.port}"


def parse_link(spec: str) -> LinkSpec:
    """``udpin:HOST:PORT`` / ``udpout:HOST:PORT`` (or ``udpin://...``) -> :class:`LinkSpec`."""
    text = spec.strip()
    mode, sep, rest = text.partition(":")
    if not sep or mode not in ("udpin", "udpout"):
        raise LinkSpecError(f"link {spec!r}: must be udpin:HOST:PORT or udpout:HOST:PORT")
    rest = rest.removeprefix("//")
    host, sep, port_text = rest.rpartition(":")
    if not sep or not host:
        raise LinkSpecError(f"link {spec!r}: missing HOST:PORT")
    try:
        port = int(port_text)
    except ValueError:
        raise LinkSpecError(f"link {spec!r}: port {port_text!r} is not a number") from None
    if not 0 <= port <= 65535 or (mode == "udpout" and port == 0):
        raise LinkSpecError(f"link {spec!r}: port {port} out of range")
    return LinkSpec(mode, host, port)  # type: ignore[arg-type]


def signing_timestamp(now_unix_s: float | None = None) -> int:
    """MAVLink 2 signing timestamp (10 us units since 2015-01-01) for a Unix time."""
    t = time.time() if now_unix_s is None else now_unix_s
    return int(max(t - SIGNING_EPOCH_UNIX_S, 0.0) * 100_000)


def _setup_signing(mav: Any, key: bytes, link_id: int, sign_outgoing: bool,
                   allow_unsigned: Callable[[Any, int], bool] | None) -> None:
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = sign_outgoing
    mav.signing.allow_unsigned_callback = allow_unsigned
    mav.signing.link_id = link_id
    mav.signing.timestamp = signing_timestamp()


def _unsigned_v2_frames(data: bytes) -> list[bytes] | None:
    """``data`` cut into MAVLink 2 frames if it is exactly a run of whole unsigned ones, else None (then
    pymavlink's parser takes the datagram: MAVLink 1, signed frames, garbage, a frame cut short)."""
    out: list[bytes] = []
    i, n = 0, len(data)
    while i < n:
        if data[i] != 0xFD or i + 12 > n or data[i + 2] != 0:  # marker; incompat flags (1 = signed)
            return None
        size = 12 + data[i + 1]  # header 10, payload, CRC 2
        if i + size > n:
            return None
        out.append(data[i:i + size])
        i += size
    return out


class UdpLink:
    """Send and receive :class:`Msg` over one UDP socket (see the module docstring)."""

    def __init__(self, spec: str | LinkSpec, *, system_id: int = GCS_SYSTEM_ID,
                 component_id: int = MAV_COMP_ID_MISSIONPLANNER, signing_key: bytes | None = None,
                 link_id: int = 0, allow_unsigned: Callable[[Any, int], bool] | None = None,
                 tlog: str | os.PathLike[str] | None = None) -> None:
        self.spec = spec if isinstance(spec, LinkSpec) else parse_link(spec)
        if signing_key is not None and len(signing_key) != 32:
            raise LinkSpecError(f"signing key must be 32 bytes, got {len(signing_key)}")
        self.system_id = system_id
        self.component_id = component_id
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        try:
            if self.spec.mode == "udpin":
                self._sock.bind((self.spec.host, self.spec.port))  # no SO_REUSEADDR: one owner per port
                self._fixed: tuple[str, int] | None = None
            else:
                self._sock.bind(("0.0.0.0", 0))
                self._fixed = (socket.gethostbyname(self.spec.host), self.spec.port)
        except OSError as exc:
            self._sock.close()
            raise LinkSpecError(f"link {self.spec}: {exc.strerror or exc}") from exc
        self._tx = MAVLink(None, system_id, component_id)
        self._signing = (signing_key, link_id, allow_unsigned)
        if signing_key is not None:
            _setup_signing(self._tx, signing_key, link_id, True, allow_unsigned)
        self._rx: dict[tuple[str, int], Any] = {}
        self._peers: dict[int, tuple[str, int]] = {}  # system id -> address (udpin)
        self._tlog: BinaryIO | None = open(tlog, "ab") if tlog is not None else None  # noqa: SIM115
        self.sent = 0
        self.received = 0
        self.malformed = 0  # frames that failed CRC, length, signature, or are not MAVLink at all
        self.unsendable = 0  # messages dropped because no peer address is known yet

    # --- plumbing
    @property
    def local_address(self) -> tuple[str, int]:
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    def fileno(self) -> int:
        return self._sock.fileno()

    def close(self) -> None:
        self._sock.close()
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None

    def __enter__(self) -> UdpLink:
        return self

    def __exit__(self, t: type[BaseException] | None, e: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def _record(self, frame: bytes) -> None:
        if self._tlog is not None:
            self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(frame))

    def _parser(self, addr: tuple[str, int]) -> Any:
        p = self._rx.get(addr)
        if p is None:
            p = MAVLink(None, self.system_id, self.component_id)
            p.robust_parsing = True
            key, link_id, allow = self._signing
            if key is not None:
                _setup_signing(p, key, link_id, False, allow)
            self._rx[addr] = p
        return p

    # --- messages
    def send(self, msg: Msg) -> None:
        """Frame and send ``msg`` (to its ``target_system``'s address, or to every known peer)."""
        buf = bytes(to_pymavlink(msg).pack(self._tx))
        self._tx.seq = (self._tx.seq + 1) % 256
        if self._fixed is not None:
            addrs = [self._fixed]
        else:
            target = msg.fields.get("target_system", 0)
            if target and target in self._peers:
                addrs = [self._peers[target]]
            else:
                addrs = list(dict.fromkeys(self._peers.values()))
        if not addrs:
            self.unsendable += 1
            return
        for addr in addrs:
            try:
                self._sock.sendto(buf, addr)
            except OSError:
                self.unsendable += 1
                continue
        self.sent += 1
        self._record(buf)

    def receive(self, timeout_s: float = 0.0) -> list[Msg]:
        """Messages that arrive within ``timeout_s`` (wall seconds): waits for the first, takes all ready."""
        out: list[Msg] = []
        try:
            ready, _, _ = select.select([self._sock], [], [], max(timeout_s, 0.0))
        except (OSError, ValueError):
            return out
        while ready:
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable on Linux surfaces here: the peer is not up yet
                break
            out.extend(self._decode(data, addr))
        return out

    def _decode(self, data: bytes, addr: tuple[str, int]) -> list[Msg]:
        parser = self._parser(addr)
        msgs: list[Any] | None = None
        frames = _unsigned_v2_frames(data) if self._signing[0] is None else None
        if frames is not None:
            # whole unsigned MAVLink 2 frames (what a UDP datagram from PX4 or the mock carries): decoded
            # one by one, without pymavlink's byte-at-a-time framing (~40 % of the receive cost at
            # 40x); CRC and length are checked by decode as by the parser
            msgs = []
            for frame in frames:
                try:
                    msgs.append(parser.decode(bytearray(frame)))
                except Exception:  # noqa: BLE001 - a bad CRC or length: counted, the rest still taken
                    self.malformed += 1
        if msgs is None:
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception:  # pymavlink raises bare MAVError / struct.error on some garbage
                self.malformed += 1
                return []
        out = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.malformed += 1
                continue
            msg = from_pymavlink(m)
            self.received += 1
            if self._fixed is None and msg.src_system:
                self._peers[msg.src_system] = addr
            self._record(m.get_msgbuf())
            out.append(msg)
        return out
