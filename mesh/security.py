"""Message authentication on the mesh: identities, Ed25519-signed envelopes, authorisation, replay refusal.

Every participant of a fleet has its own identity (docs/security.md): each vehicle (named by its vehicle
id), the ground station (``gcs``) and each vehicle's sensor source (``sensor:<vehicle id>``: a perception
node, or the mock's world, which holds every sensor identity). ``comap-gcs keys init`` makes them: one
private identity file per identity (0600) and one **trust file** (``trust.json``: the fleet's members,
their roles and public keys), the fleet's trust root, given to everybody.

The envelope, put around the encoded ``common.messages`` frame (the MessagePack bytes, signed as they
are) by the mesh adapter (``ZenohBus``, ``MemoryBus`` with ``wire=True``) and checked before anything
reaches the agent::

    b"CMS1" | u8 len(name) | name (UTF-8) | u64 seq (big-endian) | Ed25519 signature (64) | payload

The signature covers ``b"CMS1" | u16 len(key) | key | u8 len(name) | name | seq | payload``: a message is
bound to the key it was published on. ``seq`` is the sender's clock in microseconds since the epoch, kept
strictly increasing (``max(last + 1, now)``), so it keeps increasing across restarts of the sender.

A message is accepted (:meth:`Channel.open`, then :meth:`Channel.check_message` once decoded) only if,
in this order; else it is dropped and counted under the reason (:data:`REASONS`):

``unsigned``            no envelope at all (an outsider, or a participant run ``--insecure``)
``malformed_envelope``  an envelope that does not parse (truncated, bad name)
``unknown_identity``    the name is not a member of the trust file
``bad_signature``       the signature does not verify with that member's public key
``unauthorised``        the member may not publish on this key (:meth:`TrustStore.may_publish`), or the
                        message does not belong to it there (a vehicle's messages carry its own id as
                        ``sender`` on the key ``common.keys.key_for`` names; the ground station sends only
                        the pre-plan and commands; a sensor source only detections on its vehicle's key,
                        with a sender that is no vehicle of the fleet)
``replay``              ``seq`` already seen from that member, older than its reorder window, or further
                        than ``max_skew_s`` from the receiver's clock (a recording played back later)

Authorisation is derived from the membership: a vehicle ``V`` publishes under ``vehicle/V/*`` and
``auction/*``; the ground station under ``gcs/plan`` and ``gcs/command``; ``sensor:V`` under
``vehicle/V/detections`` only.

A relayed plan (``PlanRelay`` on ``vehicle/R/relay``: vehicle R forwards vehicle V's plan) is sealed by R
like any message, and carries V's own signature of the plan as V sent it (``seal``: V's envelope ``seq``
and signature, kept from the envelope this channel opened, :meth:`Channel.seal_relay`); it is accepted only
if that signature verifies with V's key over the plan on V's plan key and the plan is V's there
(:meth:`Channel.relay_fault`). Nothing is ever signed again in another's name.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import struct
import sys
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
from cryptography.hazmat.primitives.serialization import Encoding, NoEncryption, PrivateFormat, PublicFormat

from common import keys
from common.messages import (
    Command,
    Msg,
    ObstacleReport,
    PlanRelay,
    PrePlan,
    RelaySeal,
    TaskAnnouncement,
    encode,
)

__all__ = [
    "GCS_ID", "INSECURE_WARNING", "MAGIC", "REASONS", "SENSOR_PREFIX", "Channel", "Credentials",
    "KeyFileError",
    "Member", "Rejected", "TrustStore", "add_security_arguments", "fleet_identities", "identity_file_name",
    "init_keys", "load_channel", "open_envelope", "rejected_summary", "seal_envelope", "security_from_args",
    "sensor_id",
]

MAGIC = b"CMS1"
SIG_BYTES = 64
GCS_ID = "gcs"
SENSOR_PREFIX = "sensor:"
ROLES = ("vehicle", "gcs", "sensor")
REASONS = ("unsigned", "malformed_envelope", "unknown_identity", "bad_signature", "unauthorised", "replay")
TRUST_FILE = "trust.json"
RELAY_KEPT = 4  # signed plans kept per member for relays (the newest is what a relay carries)
FORMAT = "comap-trust/1"
ID_FORMAT = "comap-identity/1"


class KeyFileError(ValueError):
    """A trust or identity file that cannot be used (names the file and the field)."""


class Rejected(Exception):
    """A message refused by :class:`Channel`; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


def sensor_id(vehicle_id: str) -> str:
    """The identity name of ``vehicle_id``'s sensor source."""
    return SENSOR_PREFIX + vehicle_id


def identity_file_name(name: str) -> str:
    """The file an identity's private key is written to (``sensor:U1`` -> ``sensor-U1.identity.json``)."""
    return name.replace(":", "-") + ".identity.json"


def _b64(b: bytes) -> str:
    return base64.b64encode(b).decode("ascii")


def _unb64(s: object, where: str, n: int) -> bytes:
    try:
        raw = base64.b64decode(str(s), validate=True)
    except (ValueError, TypeError) as exc:
        raise KeyFileError(f"{where}: not base64 ({exc})") from None
    if len(raw) != n:
        raise KeyFileError(f"{where}: {len(raw)} bytes, expected {n}")
    return raw


# --------------------------------------------------------------------------------------- membership
@dataclass(frozen=True)
class Member:
    """One identity of the trust file."""

    name: str
    role: str  # "vehicle" | "gcs" | "sensor"
    vehicle: str | None  # the vehicle id (vehicle and sensor roles)
    public_key: bytes  # raw Ed25519, 32 bytes


@dataclass
class TrustStore:
    """The fleet's members and what each may publish (see the module docstring)."""

    fleet: str
    members: dict[str, Member]
    _keys: dict[str, Ed25519PublicKey] = field(default_factory=dict, repr=False)
    _may: dict[tuple[str, str], bool] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self._keys = {n: Ed25519PublicKey.from_public_bytes(m.public_key) for n, m in self.members.items()}
        self.vehicles = frozenset(m.vehicle for m in self.members.values()
                                  if m.role == "vehicle" and m.vehicle)

    def public_key(self, name: str) -> Ed25519PublicKey | None:
        return self._keys.get(name)

    def allowed(self, name: str) -> list[str]:
        """The key expressions ``name`` may publish on (empty for a non-member)."""
        m = self.members.get(name)
        if m is None:
            return []
        if m.role == "vehicle" and m.vehicle:
            return [f"{keys.fleet_prefix(self.fleet)}/vehicle/{m.vehicle}/*", keys.all_auctions(self.fleet)]
        if m.role == "gcs":
            return [keys.gcs_plan(self.fleet), keys.gcs_command(self.fleet)]
        if m.role == "sensor" and m.vehicle:
            return [keys.vehicle_detections(self.fleet, m.vehicle)]
        return []

    def may_publish(self, name: str, key: str) -> bool:
        hit = self._may.get((name, key))
        if hit is None:
            if len(self._may) > 8192:
                self._may.clear()
            hit = self._may[(name, key)] = self._may_publish(name, key)
        return hit

    def _may_publish(self, name: str, key: str) -> bool:
        try:
            parsed = keys.parse(key)
        except keys.KeyNameError:
            return False
        m = self.members.get(name)
        if m is None or parsed.fleet != self.fleet:
            return False
        if m.role == "vehicle":
            return parsed.kind == "auction" or (parsed.kind == "vehicle" and parsed.name == m.vehicle)
        if m.role == "gcs":
            return parsed.kind == "gcs"
        if m.role == "sensor":
            return parsed.kind == "vehicle" and parsed.name == m.vehicle and parsed.topic == "detections"
        return False

    def message_fault(self, name: str, key: str, msg: Msg) -> str | None:
        """Why ``msg`` on ``key`` does not belong to member ``name`` (None: it does)."""
        m = self.members.get(name)
        if m is None:
            return "not a member"
        if m.role == "sensor":
            if not isinstance(msg, TaskAnnouncement | ObstacleReport):
                return f"a sensor source sends detections, not {type(msg).__name__}"
            if msg.sender in self.vehicles:
                return f"a sensor source cannot speak as vehicle {msg.sender}"
            own = keys.vehicle_detections(self.fleet, m.vehicle or "")
            return None if key == own else "not its vehicle's key"
        if m.role == "gcs" and not isinstance(msg, PrePlan | Command):
            return f"the ground station sends the pre-plan and commands, not {type(msg).__name__}"
        if m.role == "vehicle" and isinstance(msg, PrePlan | Command):
            return f"a vehicle cannot send {type(msg).__name__}"
        expect = m.vehicle if m.role == "vehicle" else m.name
        if msg.sender != expect:
            return f"sender {msg.sender!r} is not {expect!r}"
        try:
            want = keys.key_for(self.fleet, msg)
        except keys.KeyNameError as exc:
            return str(exc)
        return None if want == key else f"{type(msg).__name__} belongs on {want}"

    # ---- files ----
    def to_json(self) -> dict[str, Any]:
        return {"format": FORMAT, "fleet": self.fleet, "members": {
            n: {"role": m.role, "vehicle": m.vehicle, "public_key": _b64(m.public_key)}
            for n, m in sorted(self.members.items())}}

    @staticmethod
    def from_json(data: object, where: str = "trust file") -> TrustStore:
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise KeyFileError(f"{where}: format: expected {FORMAT!r}")
        fleet = data.get("fleet")
        try:
            keys.check_chunk(str(fleet), "fleet")
        except keys.KeyNameError as exc:
            raise KeyFileError(f"{where}: fleet: {exc}") from None
        raw = data.get("members")
        if not isinstance(raw, dict) or not raw:
            raise KeyFileError(f"{where}: members: expected a non-empty mapping")
        members: dict[str, Member] = {}
        for name, d in raw.items():
            w = f"{where}: members.{name}"
            if not isinstance(d, dict) or d.get("role") not in ROLES:
                raise KeyFileError(f"{w}.role: expected one of {list(ROLES)}")
            veh = d.get("vehicle")
            if d["role"] != "gcs" and not (isinstance(veh, str) and veh):
                raise KeyFileError(f"{w}.vehicle: a {d['role']} names its vehicle id")
            members[str(name)] = Member(str(name), d["role"], veh if d["role"] != "gcs" else None,
                                        _unb64(d.get("public_key"), f"{w}.public_key", 32))
        return TrustStore(str(fleet), members)

    @staticmethod
    def load(path: str | os.PathLike[str]) -> TrustStore:
        p = Path(path)
        try:
            data = json.loads(p.read_text())
        except OSError as exc:
            raise KeyFileError(f"{p}: {exc.strerror or exc}") from None
        except ValueError as exc:
            raise KeyFileError(f"{p}: not JSON ({exc})") from None
        return TrustStore.from_json(data, str(p))


@dataclass(frozen=True)
class Credentials:
    """One identity's private key."""

    name: str
    fleet: str
    private_key: Ed25519PrivateKey

    @property
    def public_bytes(self) -> bytes:
        return self.private_key.public_key().public_bytes(Encoding.Raw, PublicFormat.Raw)

    def to_json(self) -> dict[str, Any]:
        raw = self.private_key.private_bytes(Encoding.Raw, PrivateFormat.Raw, NoEncryption())
        return {"format": ID_FORMAT, "name": self.name, "fleet": self.fleet, "private_key": _b64(raw)}

    @staticmethod
    def generate(name: str, fleet: str) -> Credentials:
        return Credentials(name, fleet, Ed25519PrivateKey.generate())

    @staticmethod
    def load(path: str | os.PathLike[str]) -> Credentials:
        p = Path(path)
        try:
            data = json.loads(p.read_text())
        except OSError as exc:
            raise KeyFileError(f"{p}: {exc.strerror or exc}") from None
        except ValueError as exc:
            raise KeyFileError(f"{p}: not JSON ({exc})") from None
        if not isinstance(data, dict) or data.get("format") != ID_FORMAT:
            raise KeyFileError(f"{p}: format: expected {ID_FORMAT!r}")
        for f in ("name", "fleet"):
            if not isinstance(data.get(f), str) or not data[f]:
                raise KeyFileError(f"{p}: {f}: expected a non-empty string")
        raw = _unb64(data.get("private_key"), f"{p}: private_key", 32)
        return Credentials(data["name"], data["fleet"], Ed25519PrivateKey.from_private_bytes(raw))


# --------------------------------------------------------------------------------------- envelope
def _signed_bytes(key: str, name: bytes, seq: int, payload: bytes) -> bytes:
    kb = key.encode("utf-8")
    return b"".join((MAGIC, struct.pack(">H", len(kb)), kb, bytes((len(name),)), name, struct.pack(">Q", seq),
                     payload))


def seal_envelope(cred: Credentials, key: str, seq: int, payload: bytes) -> bytes:
    """``payload`` on ``key`` in a signed envelope of ``cred`` with sequence number ``seq``."""
    name = cred.name.encode("utf-8")
    sig = cred.private_key.sign(_signed_bytes(key, name, seq, payload))
    return b"".join((MAGIC, bytes((len(name),)), name, struct.pack(">Q", seq), sig, payload))


def open_envelope(data: bytes) -> tuple[str, int, bytes, bytes]:
    """``(name, seq, signature, payload)`` of an envelope; :class:`Rejected` if it is none or malformed."""
    if not data.startswith(MAGIC):
        raise Rejected("unsigned")
    try:
        n = data[4]
        name = data[5:5 + n].decode("utf-8")
        off = 5 + n
        (seq,) = struct.unpack_from(">Q", data, off)
        sig = data[off + 8: off + 8 + SIG_BYTES]
    except (IndexError, UnicodeDecodeError, struct.error) as exc:
        raise Rejected("malformed_envelope", str(exc)) from None
    if not name or len(sig) != SIG_BYTES:
        raise Rejected("malformed_envelope", "truncated")
    return name, int(seq), sig, data[off + 8 + SIG_BYTES:]


@dataclass
class _Window:
    highest: int = -1
    recent: set[int] = field(default_factory=set)  # accepted seqs within the window of ``highest``
    order: deque[int] = field(default_factory=deque)  # the same, in arrival order (pruned from the left)


class Channel:
    """Seal what one participant publishes, open (verify, authorise, refuse replays) what it receives.

    ``credentials``: the identities this participant holds (one, or the mock world's every sensor
    source); :meth:`seal` signs with the one allowed to publish on the key. ``clock``: seconds since the
    epoch (``time.time``; tests pass their own). ``window_s``: how far out of order a member's messages
    may arrive; ``max_skew_s``: how far a ``seq`` may be from the receiver's clock. Thread-safe.
    """

    def __init__(self, trust: TrustStore, credentials: Sequence[Credentials] = (), *,
                 clock: Callable[[], float] = time.time, window_s: float = 2.0,
                 max_skew_s: float = 120.0) -> None:
        self.trust = trust
        self.credentials = list(credentials)
        for c in self.credentials:
            if c.name not in trust.members:
                raise KeyFileError(f"identity {c.name!r} is not a member of fleet {trust.fleet}'s trust file")
            if trust.members[c.name].public_key != c.public_bytes:
                raise KeyFileError(f"identity {c.name!r}: its key is not the one in the trust file "
                                   "(rotated? distribute the new trust file)")
        self.clock = clock
        self.window_us = int(window_s * 1e6)
        self.max_skew_us = int(max_skew_s * 1e6)
        self.rejected: Counter[str] = Counter()
        self.accepted = 0
        self.last_rejection = ""
        self._lock = threading.Lock()
        self._seq = 0
        self._windows: dict[str, _Window] = {}
        self._signer_for: dict[str, Credentials | None] = {}
        # member -> its latest signed plans opened here, (payload, seq, signature): what a relay of one
        # of them carries as the member's own signature (:meth:`seal_relay`)
        self._plans: dict[str, deque[tuple[bytes, int, bytes]]] = {}
        self._vehicle_member = {m.vehicle: n for n, m in trust.members.items()
                                if m.role == "vehicle" and m.vehicle}

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.credentials]

    def _next_seq(self) -> int:
        with self._lock:
            self._seq = max(self._seq + 1, int(self.clock() * 1e6))
            return self._seq

    def signer(self, key: str) -> Credentials | None:
        """The held identity allowed to publish on ``key`` (None: none is)."""
        if key not in self._signer_for:
            if len(self._signer_for) > 4096:
                self._signer_for.clear()
            self._signer_for[key] = next((c for c in self.credentials if self.trust.may_publish(c.name, key)),
                                         None)
        return self._signer_for[key]

    def seal(self, key: str, payload: bytes) -> bytes | None:
        """The envelope of ``payload`` on ``key`` (None: no held identity may publish there)."""
        cred = self.signer(key)
        if cred is None:
            return None
        return seal_envelope(cred, key, self._next_seq(), payload)

    def _reject(self, reason: str, detail: str) -> None:
        with self._lock:
            self.rejected[reason] += 1
            self.last_rejection = f"{reason}: {detail}"

    def open(self, key: str, data: bytes) -> tuple[str, bytes] | None:
        """``(member name, payload)`` of a received envelope, or None (counted in ``rejected``)."""
        try:
            name, seq, sig, payload = open_envelope(data)
            pub = self.trust.public_key(name)
            if pub is None:
                raise Rejected("unknown_identity", name)
            try:
                pub.verify(sig, _signed_bytes(key, name.encode("utf-8"), seq, payload))
            except InvalidSignature:
                raise Rejected("bad_signature", f"{name} on {key}") from None
            if not self.trust.may_publish(name, key):
                raise Rejected("unauthorised", f"{name} may not publish on {key}")
            self._admit(name, seq)
        except Rejected as r:
            where = r.reason in ("unsigned", "malformed_envelope")
            self._reject(r.reason, f"{r} ({key})" if where else str(r))
            return None
        if key.endswith("/plan") and self.trust.members[name].role == "vehicle":
            self._remember(name, payload, seq, sig)
        return name, payload

    def _remember(self, name: str, payload: bytes, seq: int, sig: bytes) -> None:
        with self._lock:
            kept = self._plans.setdefault(name, deque(maxlen=RELAY_KEPT))
            if not any(p == payload for p, _, _ in kept):
                kept.append((payload, seq, sig))

    def seal_relay(self, msg: PlanRelay) -> PlanRelay | None:
        """``msg`` with the relayed plan's own signature (``seal``), from the envelope its member sent it
        in and this channel opened (or a relay of it verified here); None when none is held: a relay
        that a receiver could not verify is not sent (docs/security.md "Relayed plans")."""
        name = self._vehicle_member.get(msg.plan.sender)
        if name is None:
            return None
        payload = encode(msg.plan)
        with self._lock:
            hit = next(((seq, sig) for p, seq, sig in self._plans.get(name, ()) if p == payload), None)
        if hit is None:
            return None
        return msgspec.structs.replace(msg, seal=RelaySeal(hit[0], hit[1]))

    def relay_fault(self, msg: PlanRelay) -> tuple[str, str] | None:
        """Why the plan relayed in ``msg`` is not its member's own signed words (reason, detail), or
        None: it carries a signature (``seal``) that verifies with that member's key over the plan on
        the member's own plan key, and the plan belongs to the member there (sender, key). Not checked
        for replay: a relayed plan is old by nature, and the agent keeps the newest copy it holds."""
        plan, seal = msg.plan, msg.seal
        name = self._vehicle_member.get(plan.sender)
        if name is None:
            return "unknown_identity", f"relayed plan of {plan.sender!r}"
        if seal is None:
            return "unsigned", f"relayed plan of {name} without its signature"
        try:
            inner = keys.key_for(self.trust.fleet, plan)
        except keys.KeyNameError as exc:
            return "unauthorised", f"relayed plan of {name}: {exc}"
        fault = self.trust.message_fault(name, inner, plan)
        if fault is not None or not self.trust.may_publish(name, inner):
            return "unauthorised", f"relayed plan of {name}: {fault or 'not its key'}"
        pub = self.trust.public_key(name)
        payload = encode(plan)
        try:
            if pub is None:
                raise InvalidSignature
            pub.verify(seal.signature, _signed_bytes(inner, name.encode("utf-8"), seal.seq, payload))
        except InvalidSignature:
            return "bad_signature", f"relayed plan of {name} by {msg.sender}"
        self._remember(name, payload, seal.seq, seal.signature)  # so it can be relayed on
        return None

    def _admit(self, name: str, seq: int) -> None:
        now_us = int(self.clock() * 1e6)
        if abs(seq - now_us) > self.max_skew_us:
            raise Rejected("replay", f"{name} seq {seq} is {(now_us - seq) / 1e6:+.0f} s off this clock")
        with self._lock:
            w = self._windows.setdefault(name, _Window())
            if seq <= w.highest - self.window_us or seq in w.recent:
                raise Rejected("replay", f"{name} seq {seq} already seen or too old")
            w.highest = max(w.highest, seq)
            w.recent.add(seq)
            w.order.append(seq)
            floor = w.highest - self.window_us
            while w.order and w.order[0] <= floor:
                w.recent.discard(w.order.popleft())
            self.accepted += 1

    def check_message(self, name: str, key: str, msg: Msg) -> bool:
        """Whether the decoded ``msg`` belongs to member ``name`` on ``key`` (else counted unauthorised);
        a :class:`PlanRelay` also only if its plan is its member's own signed words (:meth:`relay_fault`,
        counted under that reason)."""
        fault = self.trust.message_fault(name, key, msg)
        if fault is None and isinstance(msg, PlanRelay):
            relayed = self.relay_fault(msg)
            if relayed is not None:
                self._reject(*relayed)
                return False
        if fault is None:
            return True
        self._reject("unauthorised", f"{name} on {key}: {fault}")
        return False

    def stats(self) -> dict[str, int]:
        with self._lock:
            return {"accepted": self.accepted, **{f"rejected_{r}": self.rejected[r] for r in REASONS}}


# --------------------------------------------------------------------------------------- key files
def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(path, 0o600)


def _write_public(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def fleet_identities(vehicles: Iterable[str], sensors: bool = True) -> list[tuple[str, str, str | None]]:
    """``(name, role, vehicle)`` of a fleet's identities: the ground station, each vehicle, each sensor."""
    out: list[tuple[str, str, str | None]] = [(GCS_ID, "gcs", None)]
    for v in vehicles:
        keys.check_chunk(v, "vehicle id")
        if v == GCS_ID or v.startswith(SENSOR_PREFIX):
            raise KeyFileError(f"vehicle id {v!r} collides with an identity name ({GCS_ID}, sensor:..)")
        out.append((v, "vehicle", v))
        if sensors:
            out.append((sensor_id(v), "sensor", v))
    return out


def init_keys(out_dir: str | os.PathLike[str], fleet: str, vehicles: Sequence[str], *, force: bool = False,
              rotate: Sequence[str] = ()) -> TrustStore:
    """Make (or, ``rotate``, renew some of) a fleet's identities in ``out_dir``: ``trust.json`` and one
    ``<name>.identity.json`` (0600) per identity. Refuses to overwrite existing files without ``force``;
    ``rotate`` renews only the named identities of an existing trust file and keeps the others."""
    keys.check_chunk(fleet, "fleet")
    if len(set(vehicles)) != len(vehicles) or not vehicles:
        raise KeyFileError(f"--vehicles: expected distinct vehicle ids, got {list(vehicles)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    idents = fleet_identities(vehicles)
    names = {n for n, _, _ in idents}
    trust_path = out / TRUST_FILE
    old: dict[str, Member] = {}
    if rotate:
        unknown = sorted(set(rotate) - names)
        if unknown:
            raise KeyFileError(f"--rotate: {', '.join(unknown)} is not an identity of this fleet")
        prev = TrustStore.load(trust_path)
        if prev.fleet != fleet:
            raise KeyFileError(f"{trust_path}: fleet {prev.fleet!r}, not {fleet!r}")
        old = prev.members
        renew = set(rotate) | (names - set(old))
    else:
        renew = names
        existing = [p for p in [trust_path, *(out / identity_file_name(n) for n in names)] if p.exists()]
        if existing and not force:
            raise KeyFileError(f"{existing[0]} exists: refusing to overwrite keys without --force")
    members: dict[str, Member] = {}
    for name, role, veh in idents:
        if name in renew:
            cred = Credentials.generate(name, fleet)
            _write_private(out / identity_file_name(name), json.dumps(cred.to_json(), indent=1) + "\n")
            members[name] = Member(name, role, veh, cred.public_bytes)
        else:
            members[name] = old[name]
    trust = TrustStore(fleet, members)
    _write_public(trust_path, json.dumps(trust.to_json(), indent=1) + "\n")
    return trust


def load_channel(*, fleet: str, names: Sequence[str], keys_dir: str | os.PathLike[str] | None = None,
                 identity: Sequence[str | os.PathLike[str]] = (), trust: str | os.PathLike[str] | None = None,
                 **kw: Any) -> Channel:
    """The :class:`Channel` of a participant: ``keys_dir`` (``trust.json`` and the identity files of
    ``names``), or explicit ``identity`` files and a ``trust`` file. :class:`KeyFileError` naming the file."""
    if keys_dir is not None:
        d = Path(keys_dir)
        trust_path: Path = d / TRUST_FILE if trust is None else Path(trust)
        ids = [Path(i) for i in identity] or [d / identity_file_name(n) for n in names]
    else:
        if trust is None or not identity:
            raise KeyFileError("give --keys DIR, or --identity FILE and --trust FILE")
        trust_path, ids = Path(trust), [Path(i) for i in identity]
    store = TrustStore.load(trust_path)
    if store.fleet != fleet:
        raise KeyFileError(f"{trust_path}: fleet {store.fleet!r}, but this participant is in fleet {fleet!r}")
    creds = [Credentials.load(p) for p in ids]
    for c, p in zip(creds, ids, strict=True):
        if c.fleet != fleet:
            raise KeyFileError(f"{p}: fleet {c.fleet!r}, not {fleet!r}")
    missing = [n for n in names if n not in {c.name for c in creds}]
    if missing:
        raise KeyFileError(f"no identity for {', '.join(missing)} among {', '.join(str(p) for p in ids)}")
    return Channel(store, creds, **kw)


def rejected_summary(stats: Mapping[str, int]) -> str:
    """``"3 replay, 1 unsigned"`` of a stats mapping's ``rejected_*`` counters ('' when none)."""
    parts = [f"{v} {k.removeprefix('rejected_')}" for k, v in sorted(stats.items())
             if k.startswith("rejected_") and v]
    return ", ".join(parts)


# --------------------------------------------------------------------------------------- command lines
INSECURE_WARNING = ("WARNING: --insecure: this participant neither signs nor checks mesh messages; anyone "
                    "who can reach the mesh can command, mislead or impersonate the fleet")


def add_security_arguments(p: argparse.ArgumentParser) -> None:
    """``--keys DIR`` | ``--identity FILE`` (repeatable) ``--trust FILE`` | ``--insecure``, for every command
    that joins the mesh; :func:`security_from_args` turns them into a :class:`Channel`."""
    g = p.add_argument_group("mesh security (docs/security.md)")
    g.add_argument("--keys", type=Path, default=None, metavar="DIR",
                   help="credentials directory of `comap-gcs keys init` (trust.json + this identity's file)")
    g.add_argument("--identity", action="append", type=Path, default=[], metavar="FILE",
                   help="this participant's identity file (repeatable); with --trust")
    g.add_argument("--trust", type=Path, default=None, metavar="FILE", help="the fleet's trust file")
    g.add_argument("--insecure", action="store_true",
                   help="join the mesh unauthenticated: sign nothing, accept everything (warns loudly)")


def security_from_args(args: argparse.Namespace, fleet: str, names: Sequence[str],
                       warn: Callable[[str], None] | None = None) -> Channel | None:
    """The :class:`Channel` of :func:`add_security_arguments`' options (None with ``--insecure``, after the
    warning); :class:`KeyFileError` naming the option when credentials are missing or unusable."""
    given = args.keys is not None or args.identity or args.trust is not None
    if args.insecure:
        if given:
            raise KeyFileError("--insecure and --keys/--identity/--trust exclude each other")
        (warn or (lambda s: print(s, file=sys.stderr)))(INSECURE_WARNING)
        return None
    if not given:
        raise KeyFileError("the mesh is authenticated: give --keys DIR (from `comap-gcs keys init`), or "
                           "--identity FILE --trust FILE; --insecure to join without (not recommended)")
    return load_channel(fleet=fleet, names=names, keys_dir=args.keys, identity=args.identity,
                        trust=args.trust)
