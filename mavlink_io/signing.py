"""MAVLink 2 message signing: the key file, and the receiving side's timestamp rule.

A signed frame ends with 13 bytes: ``link_id`` (1), a 48-bit ``timestamp`` (10 us units since
2015-01-01 00:00 UTC) and the first 6 bytes of ``SHA-256(key + header + payload + CRC + link_id +
timestamp)``. :class:`SigningGuard` is what one endpoint (every peer of one socket, serial port or
TCP server) checks, in this order:

1. the signature, with the shared key (``bad_signature``; nothing else is learnt from such a frame, so
   a forged frame cannot move a stream's timestamp);
2. per stream ``(link_id, system id, component id)``, the timestamp must be greater than the last one
   accepted on that stream (``replay``): a frame recorded and sent again, from any address, is refused;
3. no frame more than :data:`MAX_AGE_S` (60 s) older than the endpoint's reference is accepted
   (``stale``): the reference is the larger of its own clock and the newest timestamp it has accepted,
   so a recording played back to an endpoint that never heard that stream is refused too.

Unsigned frames are refused by the link itself (``unsigned``). Senders stamp each frame with
``max(last + 1, now)`` (:func:`next_timestamp`) and adopt newer timestamps they accept, as the
MAVLink 2 specification asks, so a sender's clock running behind does not make its frames stale.

The key file (``--signing-key FILE`` of ``comap-companion``, ``comap-sitl`` and ``comap-gcs upload``):
64 hexadecimal digits (the 32-byte secret), surrounding white space ignored. Make one with
``python -c "import secrets; print(secrets.token_hex(32))" > mavlink.key; chmod 600 mavlink.key``.
"""

from __future__ import annotations

import hashlib
import re
import struct
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

from common.errors import ComapError

SIGNING_EPOCH_UNIX_S = 1420070400  # MAVLink 2 signing timestamps count 10 us from 2015-01-01
TICKS_PER_S = 100_000
MAX_AGE_S = 60.0
SIGNATURE_BLOCK_LEN = 13
MAX_KEY_FILE_BYTES = 4096

__all__ = ["MAX_AGE_S", "SigningGuard", "SigningKeyError", "next_timestamp", "read_signing_key",
           "signing_timestamp"]


class SigningKeyError(ComapError, ValueError):
    """A signing-key file that cannot be used (missing, unreadable, not 64 hex digits)."""


def signing_timestamp(now_unix_s: float | None = None) -> int:
    """MAVLink 2 signing timestamp (10 us units since 2015-01-01) for a Unix time (now if None)."""
    t = time.time() if now_unix_s is None else now_unix_s
    return int(max(t - SIGNING_EPOCH_UNIX_S, 0.0) * TICKS_PER_S)


def next_timestamp(last: int, now_unix_s: float | None = None) -> int:
    """The timestamp of the next frame a sender signs: never less than its clock, never repeated."""
    return max(last, signing_timestamp(now_unix_s))


def parse_signing_key(text: str, option: str = "--signing-key") -> bytes:
    """32 key bytes from 64 hex digits (white space around them ignored); :class:`SigningKeyError` else."""
    t = text.strip()
    if not re.fullmatch(r"[0-9a-fA-F]{64}", t):
        raise SigningKeyError(f"{option} must hold 64 hexadecimal digits (32 bytes), "
                              f"e.g. from: python -c \"import secrets; print(secrets.token_hex(32))\"")
    return bytes.fromhex(t)


def read_signing_key(path: str | Path, option: str = "--signing-key") -> bytes:
    """The 32-byte key in a key file (module docstring); :class:`SigningKeyError` naming the option
    and the file when it is missing, unreadable, too big or not 64 hex digits."""
    p = Path(path)
    try:
        if not p.is_file():
            raise SigningKeyError(f"{option} {p}: not a readable file (the key is read from a file "
                                  "holding 64 hexadecimal digits)")
        if p.stat().st_size > MAX_KEY_FILE_BYTES:
            raise SigningKeyError(f"{option} {p}: too big for a key file (64 hex digits expected)")
        raw = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"{option} {p}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError:
        raise SigningKeyError(f"{option} {p}: the file must hold 64 hexadecimal digits "
                              f"(32 bytes), not binary data") from None
    return parse_signing_key(text, f"{option} {p}: the file")


class SigningGuard:
    """The signature and timestamp check of one endpoint (module docstring).

    ``clock``: Unix seconds (``time.time``; a test can move it). ``stats``: ``accepted``,
    ``bad_signature``, ``replay``, ``stale``. ``newest``: the newest timestamp accepted.
    """

    def __init__(self, key: bytes, *, clock: Callable[[], float] = time.time,
                 max_age_s: float = MAX_AGE_S) -> None:
        if len(key) != 32:
            raise SigningKeyError(f"signing key must be 32 bytes, got {len(key)}")
        self.key = bytes(key)
        self.clock = clock
        self.max_age_ticks = int(max_age_s * TICKS_PER_S)
        self.streams: dict[tuple[int, int, int], int] = {}
        self.newest = 0
        self.stats: Counter[str] = Counter()

    def now_ticks(self) -> int:
        return signing_timestamp(self.clock())

    def check(self, frame: bytes | bytearray, src_system: int, src_component: int) -> bool:
        """Whether a signed frame (whole, signature block included) is accepted; updates the stream."""
        if len(frame) < SIGNATURE_BLOCK_LEN + 12:
            self.stats["bad_signature"] += 1
            return False
        link_id = frame[-SIGNATURE_BLOCK_LEN]
        lo, hi = struct.unpack("<IH", bytes(frame[-12:-6]))
        ts = lo | (hi << 32)
        digest = hashlib.sha256(self.key + bytes(frame[:-6])).digest()[:6]
        if digest != bytes(frame[-6:]):
            self.stats["bad_signature"] += 1
            return False
        stream = (link_id, src_system, src_component)
        last = self.streams.get(stream)
        if last is not None and ts <= last:
            self.stats["replay"] += 1
            return False
        if ts + self.max_age_ticks < max(self.now_ticks(), self.newest):
            self.stats["stale"] += 1
            return False
        self.streams[stream] = ts
        self.newest = max(self.newest, ts)
        self.stats["accepted"] += 1
        return True
