"""A MAVLink 2 endpoint on any transport: framing, optional signing, ``.tlog``, malformed input counted.

Link strings, as MAVProxy and MAVSDK users write them (:func:`parse_link`):

- ``udpin:HOST:PORT`` binds and answers whoever sends to it (several vehicles may share the port:
  each system id's address is remembered and messages with a ``target_system`` go there);
  ``udpout:HOST:PORT`` sends to that address from an ephemeral port. ``udp:`` is ``udpin:``.
- ``tcp:HOST:PORT`` connects to a TCP server (reconnecting if dropped); ``tcpin:HOST:PORT`` listens
  and serves every client that connects (``tcpout:`` is ``tcp:``).
- ``serial:DEVICE[:BAUD]`` or ``DEVICE[,BAUD]`` (``/dev/ttyACM0,921600``): a serial port, 57600 baud
  unless given.

``scheme://`` spellings (MAVSDK's ``udpin://0.0.0.0:14540``, ``serial:///dev/ttyACM0:57600``) are
accepted. An empty host is ``0.0.0.0`` for the listening kinds and ``127.0.0.1`` for the others.
The bytes move through :mod:`mavlink_io.transport`; signing and ``.tlog`` work the same on all.
"""

from __future__ import annotations

import os
import re
import struct
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace
from types import TracebackType
from typing import Any, BinaryIO, Literal

from common.errors import ComapError
from common.mavproto import Msg
from mavlink_io.codec import GuardedMAVLink, MAVLink, from_pymavlink, to_pymavlink
from mavlink_io.signing import SigningGuard, next_timestamp, signing_timestamp
from mavlink_io.transport import Peer, Transport, open_transport

GCS_SYSTEM_ID = 245
MAV_COMP_ID_MISSIONPLANNER = 190
MAV_AUTOPILOT_INVALID = 8  # the autopilot field of a heartbeat from a GCS or companion, not an autopilot
DEFAULT_BAUD = 57600
LINK_FORMS = ("udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, "
              "serial:DEVICE[:BAUD] or DEVICE,BAUD")
Mode = Literal["udpin", "udpout", "tcp", "tcpin", "serial"]
_SCHEMES: dict[str, Mode] = {"udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcp": "tcp",
                             "tcpout": "tcp", "tcpin": "tcpin", "serial": "serial"}
LISTENING = ("udpin", "tcpin")


class LinkSpecError(ComapError, ValueError):
    """A link specification (``udpin:HOST:PORT``, ``serial:/dev/ttyACM0:921600``...) that cannot be used."""


@dataclass(frozen=True)
class LinkSpec:
    """A parsed link string: ``mode`` with ``host``/``port`` (network) or ``device``/``baud`` (serial)."""

    mode: Mode
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.mode == "serial":
            return f"serial:{self.device}:{self.baud}"
        return f"{self.mode}:{self.host}:{self.port}"

    @property
    def is_network(self) -> bool:
        return self.mode != "serial"

    def with_port(self, port: int) -> LinkSpec:
        return replace(self, port=port)


def _serial_spec(spec: str, rest: str) -> LinkSpec:
    # DEVICE,BAUD or DEVICE:BAUD; a colon followed by something with a dot or dash is part of the
    # device's name (/dev/serial/by-path/pci-0000:00:14.0-usb-0:2:1.0)
    device, baud_text = rest, ""
    head, found, tail = rest.rpartition(",")
    if not found:
        head, found, tail = rest.rpartition(":")
        if found and not re.fullmatch(r"\s*\w+\s*", tail):
            found = ""
    if found and head:
        device, baud_text = head, tail.strip()
        if not baud_text:
            raise LinkSpecError(f"link {spec!r}: missing the baud rate after {device!r}")
    device = device.strip()
    if not device:
        raise LinkSpecError(f"link {spec!r}: missing the serial device (e.g. serial:/dev/ttyACM0:921600)")
    if not baud_text:
        return LinkSpec("serial", device=device, baud=DEFAULT_BAUD)
    try:
        baud = int(baud_text)
    except ValueError:
        raise LinkSpecError(f"link {spec!r}: baud rate {baud_text!r} is not a number") from None
    if baud <= 0:
        raise LinkSpecError(f"link {spec!r}: baud rate {baud} must be > 0")
    return LinkSpec("serial", device=device, baud=baud)


def parse_link(spec: str, default_port: int | None = None) -> LinkSpec:
    """A link string (see the module docstring) -> :class:`LinkSpec`; :class:`LinkSpecError` naming the
    bad part otherwise. The port may be left out only when ``default_port`` is given."""
    text = spec.strip()
    if not text:
        raise LinkSpecError(f"link {spec!r}: empty; expected {LINK_FORMS}")
    if text.startswith("/"):  # MAVProxy's DEVICE[,BAUD]
        return _serial_spec(spec, text)
    scheme, sep, rest = text.partition(":")
    if not sep:
        raise LinkSpecError(f"link {spec!r}: expected {LINK_FORMS}")
    mode = _SCHEMES.get(scheme.lower())
    if mode is None:
        raise LinkSpecError(f"link {spec!r}: unknown link type {scheme!r}; expected {LINK_FORMS}")
    rest = rest.removeprefix("//")
    if mode == "serial":
        return _serial_spec(spec, rest)
    host, sep, port_text = rest.rpartition(":")
    if not sep:
        if default_port is None:
            raise LinkSpecError(f"link {spec!r}: missing the port ({mode}:HOST:PORT)")
        host, port_text = rest, str(default_port)
    if "/" in host or " " in host:
        raise LinkSpecError(f"link {spec!r}: host {host!r} is not a host name or address")
    host = host or ("0.0.0.0" if mode in LISTENING else "127.0.0.1")
    try:
        port = int(port_text)
    except ValueError:
        raise LinkSpecError(f"link {spec!r}: port {port_text!r} is not a number") from None
    if not 0 <= port <= 65535 or (port == 0 and mode not in LISTENING):
        raise LinkSpecError(f"link {spec!r}: port {port} out of range (1-65535"
                            f"{'; 0 = any free port' if mode in LISTENING else ''})")
    return LinkSpec(mode, host=host, port=port)


def _setup_signing(mav: Any, key: bytes, link_id: int, sign_outgoing: bool,
                   allow_unsigned: Callable[[Any, int], bool] | None) -> None:
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = sign_outgoing
    mav.signing.allow_unsigned_callback = allow_unsigned
    mav.signing.link_id = link_id
    mav.signing.timestamp = signing_timestamp()


def _v2_frames(data: bytes, signed_ok: bool) -> list[bytes] | None:
    """``data`` cut into MAVLink 2 frames if it is exactly a run of whole ones (signed ones only when
    ``signed_ok``), else None (then pymavlink's parser takes the datagram: MAVLink 1, garbage, a frame
    cut short)."""
    out: list[bytes] = []
    i, n = 0, len(data)
    while i < n:
        if data[i] != 0xFD or i + 12 > n or data[i + 2] & ~1:  # marker; incompat flags (1 = signed)
            return None
        size = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)  # header 10, payload, CRC 2, signature
        if (data[i + 2] & 1 and not signed_ok) or i + size > n:
            return None
        out.append(data[i:i + size])
        i += size
    return out


class PeerLock:
    """Which system, component and address this link accepts (``Link(..., lock_system=N)``).

    The first HEARTBEAT of system ``N`` from an autopilot (its ``autopilot`` field is not
    ``MAV_AUTOPILOT_INVALID``) locks that component and the address it came from; until then nothing of
    ``N`` is taken. After it, a message of another system, of another component of ``N`` or from
    another address is refused. ``relock_after_s``: a lock whose address has been silent that long
    (wall seconds) is released, so an autopilot that comes back on another address (a reboot on a new
    UDP port, a TCP client reconnecting) is found again; None keeps it for ever.
    """

    def __init__(self, system_id: int, relock_after_s: float | None = None) -> None:
        self.system_id = int(system_id)
        self.relock_after_s = relock_after_s
        self.component: int | None = None
        self.peer: Peer | None = None
        self.last_heard = -float("inf")
        self.locks = 0

    @property
    def locked(self) -> bool:
        return self.peer is not None

    def judge(self, msg: Msg, peer: Peer, now: float) -> str:
        """``""`` to accept ``msg`` from ``peer``, else the reason it is refused."""
        if msg.src_system != self.system_id:
            return "foreign_system"
        if (self.peer is not None and self.relock_after_s is not None
                and now - self.last_heard > self.relock_after_s):
            self.peer = self.component = None
        if self.peer is None:
            if msg.name != "HEARTBEAT" or msg.fields.get("autopilot") == MAV_AUTOPILOT_INVALID:
                return "before_lock"
            self.peer, self.component = peer, msg.src_component
            self.locks += 1
        elif peer != self.peer:
            return "foreign_address"
        elif msg.src_component != self.component:
            return "foreign_component"
        self.last_heard = now
        return ""


class Link:
    """Send and receive :class:`Msg` over one transport: UDP, TCP or serial (see the module docstring).

    ``connect_timeout_s``: how long a ``tcp:`` link waits for the server at opening.
    ``signing_key``: sign every frame and accept only frames signed with it that pass the MAVLink 2
    timestamp rule (:class:`mavlink_io.signing.SigningGuard`, one for every peer of the link;
    ``signing_clock`` is its Unix clock). ``lock_system``: accept only that system's autopilot
    (:class:`PeerLock`). Refused input is counted by reason in ``refused``.
    """

    def __init__(self, spec: str | LinkSpec, *, system_id: int = GCS_SYSTEM_ID,
                 component_id: int = MAV_COMP_ID_MISSIONPLANNER, signing_key: bytes | None = None,
                 link_id: int = 0, allow_unsigned: Callable[[Any, int], bool] | None = None,
                 tlog: str | os.PathLike[str] | None = None, connect_timeout_s: float = 5.0,
                 lock_system: int | None = None, relock_after_s: float | None = None,
                 signing_clock: Callable[[], float] = time.time) -> None:
        self.spec = spec if isinstance(spec, LinkSpec) else parse_link(spec)
        if signing_key is not None and len(signing_key) != 32:
            raise LinkSpecError(f"signing key must be 32 bytes, got {len(signing_key)}")
        self.system_id = system_id
        self.component_id = component_id
        # udpin: no SO_REUSEADDR, one owner per port
        self.transport: Transport = open_transport(self.spec, connect_timeout_s=connect_timeout_s)
        self._tx = MAVLink(None, system_id, component_id)
        self._signing = (signing_key, link_id, allow_unsigned)
        self.guard = SigningGuard(signing_key, clock=signing_clock) if signing_key is not None else None
        self._signing_clock = signing_clock
        if signing_key is not None:
            _setup_signing(self._tx, signing_key, link_id, True, allow_unsigned)
        self.lock = PeerLock(lock_system, relock_after_s) if lock_system is not None else None
        self.refused: Counter[str] = Counter()  # input refused by signing or the lock, by reason
        self._rx: dict[Peer, Any] = {}
        self._peers: dict[int, Peer] = {}  # system id -> peer (udpin, tcpin)
        try:
            self._tlog: BinaryIO | None = open(tlog, "ab") if tlog is not None else None  # noqa: SIM115
        except OSError:
            self.transport.close()
            raise
        self.sent = 0
        self.received = 0
        self.malformed = 0  # frames that failed CRC, length, signature, or are not MAVLink at all
        self.unsendable = 0  # messages dropped because no peer is known yet (or the stream is down)

    # --- plumbing
    @property
    def local_address(self) -> tuple[str, int]:
        return self.transport.local_address

    def fileno(self) -> int:
        fds = self.transport.filenos()
        return fds[0] if fds else -1

    def close(self) -> None:
        self.transport.close()
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None

    def __enter__(self) -> Link:
        return self

    def __exit__(self, t: type[BaseException] | None, e: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def _record(self, frame: bytes) -> None:
        if self._tlog is not None:
            self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(frame))

    def _parser(self, peer: Peer) -> Any:
        p = self._rx.get(peer)
        if p is None:
            if self.guard is not None:
                p = GuardedMAVLink(self.guard, self.system_id, self.component_id)
                p.signing.allow_unsigned_callback = self._signing[2]
            else:
                p = MAVLink(None, self.system_id, self.component_id)
                p.robust_parsing = True
            self._rx[peer] = p
        return p

    # --- messages
    def send(self, msg: Msg) -> None:
        """Frame and send ``msg`` (to its ``target_system``'s peer, or to every known peer)."""
        if self.guard is not None:  # never behind our clock, nor behind what we accepted (MAVLink 2)
            sig = self._tx.signing
            sig.timestamp = max(next_timestamp(sig.timestamp, self._signing_clock()), self.guard.newest + 1)
        buf = bytes(to_pymavlink(msg).pack(self._tx))
        self._tx.seq = (self._tx.seq + 1) % 256
        live = self.transport.peers()
        if not self.transport.fixed:  # udpin, tcpin: the peers MAVLink came from, still connected
            target = msg.fields.get("target_system", 0)
            if target and self._peers.get(target) in live:
                live = [self._peers[target]]
            else:
                live = [p for p in dict.fromkeys(self._peers.values()) if p in live]
        if not live:
            self.unsendable += 1
            return
        wrote = False
        for peer in live:
            wrote = self.transport.write(buf, peer) or wrote
        if not wrote:
            self.unsendable += 1
            return
        self.sent += 1
        self._record(buf)

    def receive(self, timeout_s: float = 0.0) -> list[Msg]:
        """Messages that arrive within ``timeout_s`` (wall seconds): waits for the first, takes all ready."""
        out: list[Msg] = []
        self.transport.flush()
        self.transport.wait_readable(timeout_s)
        chunks = self.transport.read()
        for peer, data in chunks:
            out.extend(self._decode(data, peer))
        if len(self._rx) > 64 and not self.transport.datagram:  # parsers of TCP clients long gone
            alive = set(self.transport.peers())
            self._rx = {p: v for p, v in self._rx.items() if p in alive}
        return out

    def _decode(self, data: bytes, peer: Peer) -> list[Msg]:
        parser = self._parser(peer)
        msgs: list[Any] | None = None
        datagram = self.transport.datagram
        signed = self.guard is not None
        frames = _v2_frames(data, signed) if datagram else None
        if frames is not None:
            # whole MAVLink 2 frames (what a UDP datagram from PX4 or the mock carries): decoded one by
            # one, without pymavlink's byte-at-a-time framing (~40 % of the receive cost at 40x); CRC,
            # length and signature are checked by decode as by the parser
            msgs = []
            for frame in frames:
                try:
                    msgs.append(parser.decode(bytearray(frame)))
                except Exception as exc:  # noqa: BLE001 - a bad CRC or length: counted, the rest taken
                    self.malformed += 1
                    if signed and "signature" in str(exc).lower():
                        self._refuse_signing(frame)
        if msgs is None:
            # a stream (TCP, serial) keeps a frame cut between two reads in the parser's buffer
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception:  # pymavlink raises bare MAVError / struct.error on some garbage
                self.malformed += 1
                if not datagram:
                    parser.buf = bytearray()
                    parser.buf_index = 0
                return []
        out = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.malformed += 1
                if signed and "signature" in str(getattr(m, "reason", "")).lower():
                    self._refuse_signing(bytes(getattr(m, "data", b"")))
                continue
            msg = from_pymavlink(m)
            if self.lock is not None:
                why = self.lock.judge(msg, peer, time.monotonic())
                if why:
                    self.refused[why] += 1
                    continue
            self.received += 1
            if not self.transport.fixed and msg.src_system:
                self._peers[msg.src_system] = peer
            self._record(m.get_msgbuf())
            out.append(msg)
        return out


    def _refuse_signing(self, frame: bytes) -> None:
        """Count a frame the signature check refused under its reason (unsigned, or the guard's)."""
        if len(frame) > 2 and frame[0] == 0xFD and not frame[2] & 1:
            self.refused["unsigned"] += 1
        else:
            self.refused["signing"] += 1  # the guard's counters say which: bad_signature, replay, stale

    @property
    def stats(self) -> dict[str, int]:
        """Counters: ``sent``, ``received``, ``malformed``, ``unsendable``, refused input by reason
        (``refused_<reason>``), the signature checks (``signing_<accepted|bad_signature|replay|stale>``)."""
        out = {"sent": self.sent, "received": self.received, "malformed": self.malformed,
               "unsendable": self.unsendable}
        for k, v in self.refused.items():
            if k != "signing":
                out[f"refused_{k}"] = v
        if self.guard is not None:
            for k, v in self.guard.stats.items():
                out[f"signing_{k}"] = v
        if self.lock is not None:
            out["locks"] = self.lock.locks
        return out


UdpLink = Link  # an alias: the same class serves every transport
