"""pymavlink's generated MAVLink 2 codec (``common`` dialect), and :class:`~common.mavproto.Msg` <-> it.

The only module that imports pymavlink. ``MAVLINK20=1`` is set before the import, as INTEROP.md
requires, although the v2.0 dialect module frames MAVLink 2 regardless.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

from typing import Any  # noqa: E402

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from common.mavproto import Msg  # noqa: E402

MAVLinkMessage = mavlink2.MAVLink_message
MAVLink = mavlink2.MAVLink
MAVError = mavlink2.MAVError

_CLASSES: dict[str, type[Any]] = {}


def message_class(name: str) -> type[Any]:
    """The pymavlink class of a message name (``MISSION_ITEM_INT``); ``KeyError`` if there is none."""
    cls = _CLASSES.get(name)
    if cls is None:
        cls = getattr(mavlink2, f"MAVLink_{name.lower()}_message", None)
        if cls is None:
            raise KeyError(f"no MAVLink message named {name!r} in the common dialect")
        _CLASSES[name] = cls
    return cls


def _default(fieldtype: str, array_length: int) -> Any:
    if fieldtype == "char":
        return b""
    zero: Any = 0.0 if fieldtype in ("float", "double") else 0
    return [zero] * array_length if array_length else zero


def to_pymavlink(msg: Msg) -> Any:
    """A pymavlink message object for ``msg``; missing fields are zero (empty for strings)."""
    cls = message_class(msg.name)
    args = []
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    for fname, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        if fname in msg.fields:
            value = msg.fields[fname]
            if ftype == "char" and isinstance(value, str):
                value = value.encode()
            args.append(value)
        else:
            args.append(_default(ftype, lengths.get(fname, 0)))
    unknown = set(msg.fields) - set(cls.fieldnames)
    if unknown:
        raise KeyError(f"{msg.name} has no field(s) {sorted(unknown)}")
    return cls(*args)


def from_pymavlink(m: Any) -> Msg:
    """A :class:`Msg` with the fields of a decoded pymavlink message and its source ids."""
    fields = {name: getattr(m, name) for name in m.get_fieldnames()}
    return Msg(m.get_type(), fields, src_system=m.get_srcSystem(), src_component=m.get_srcComponent())


class GuardedMAVLink(mavlink2.MAVLink):
    """pymavlink's parser whose signature check is a :class:`mavlink_io.signing.SigningGuard`, shared by
    every peer of an endpoint (pymavlink's own keeps streams per parser and moves a stream's timestamp
    before it has checked the signature)."""

    def __init__(self, guard: Any, src_system: int = 0, src_component: int = 0) -> None:
        super().__init__(None, src_system, src_component)
        self.guard = guard
        self.robust_parsing = True
        self.signing.secret_key = guard.key
        self.signing.sign_outgoing = False

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:  # noqa: N803
        ok = bool(self.guard.check(msgbuf, srcSystem, srcComponent))
        if ok:
            ts = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
            self.signing.timestamp = max(self.signing.timestamp, ts)
        return ok
