"""Zenoh key names of the comap mesh, all under ``comap/v1/<fleet>/`` (ARCHITECTURE.md "Zenoh key space").

::

    comap/v1/<fleet>/vehicle/<id>/state        VehicleState, a few Hz
    comap/v1/<fleet>/vehicle/<id>/plan         PlanSummary, on change
    comap/v1/<fleet>/vehicle/<id>/market       MarketState (gossip of market beliefs)
    comap/v1/<fleet>/vehicle/<id>/detections   TaskAnnouncement, ObstacleReport
    comap/v1/<fleet>/vehicle/<id>/alive        liveliness token
    comap/v1/<fleet>/vehicle/<id>/relay        PlanRelay (a silent peer's plan, as it sent it)
    comap/v1/<fleet>/auction/<task>            Claim, Grant, Release, Reject, Ack
    comap/v1/<fleet>/gcs/plan                  PrePlan
    comap/v1/<fleet>/gcs/command               Command

Ids are single key chunks: non-empty, no ``/``, no Zenoh wildcard or reserved characters.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.messages import (
    Ack,
    Claim,
    Command,
    Grant,
    MarketState,
    Msg,
    ObstacleReport,
    PlanRelay,
    PlanSummary,
    PrePlan,
    Reject,
    Release,
    TaskAnnouncement,
    VehicleState,
)

ROOT = "comap/v1"
_FORBIDDEN = set("/*$?#")
VEHICLE_TOPICS = ("state", "plan", "market", "detections", "alive", "relay")
GCS_TOPICS = ("plan", "command")


class KeyNameError(ValueError):
    """An id that cannot be a key chunk, or a key that is not a comap key."""


def check_chunk(name: str, what: str = "id") -> str:
    """``name`` if it is a valid single key chunk, else :class:`KeyNameError`."""
    if not name or any(c in _FORBIDDEN for c in name) or name.strip() != name:
        raise KeyNameError(f"{what} {name!r} cannot be a Zenoh key chunk (empty, spaces or one of '/*$?#')")
    return name


def fleet_prefix(fleet: str) -> str:
    return f"{ROOT}/{check_chunk(fleet, 'fleet')}"


def vehicle(fleet: str, vehicle_id: str, topic: str) -> str:
    if topic not in VEHICLE_TOPICS:
        raise KeyNameError(f"vehicle topic must be one of {VEHICLE_TOPICS}, got {topic!r}")
    return f"{fleet_prefix(fleet)}/vehicle/{check_chunk(vehicle_id, 'vehicle id')}/{topic}"


def vehicle_state(fleet: str, vehicle_id: str) -> str:
    return vehicle(fleet, vehicle_id, "state")


def vehicle_plan(fleet: str, vehicle_id: str) -> str:
    return vehicle(fleet, vehicle_id, "plan")


def vehicle_market(fleet: str, vehicle_id: str) -> str:
    return vehicle(fleet, vehicle_id, "market")


def vehicle_detections(fleet: str, vehicle_id: str) -> str:
    return vehicle(fleet, vehicle_id, "detections")


def liveliness(fleet: str, vehicle_id: str) -> str:
    return vehicle(fleet, vehicle_id, "alive")


def auction(fleet: str, task_id: str) -> str:
    return f"{fleet_prefix(fleet)}/auction/{check_chunk(task_id, 'task id')}"


def gcs_plan(fleet: str) -> str:
    return f"{fleet_prefix(fleet)}/gcs/plan"


def gcs_command(fleet: str) -> str:
    return f"{fleet_prefix(fleet)}/gcs/command"


def all_vehicles(fleet: str, topic: str) -> str:
    """Subscription expression for one topic of every vehicle (``.../vehicle/*/<topic>``)."""
    if topic not in VEHICLE_TOPICS:
        raise KeyNameError(f"vehicle topic must be one of {VEHICLE_TOPICS}, got {topic!r}")
    return f"{fleet_prefix(fleet)}/vehicle/*/{topic}"


def all_auctions(fleet: str) -> str:
    return f"{fleet_prefix(fleet)}/auction/*"


def everything(fleet: str) -> str:
    return f"{fleet_prefix(fleet)}/**"


def key_for(fleet: str, msg: Msg) -> str:
    """The key a message is published on."""
    if isinstance(msg, VehicleState):
        return vehicle_state(fleet, msg.sender)
    if isinstance(msg, PlanSummary):
        return vehicle_plan(fleet, msg.sender)
    if isinstance(msg, MarketState):
        return vehicle_market(fleet, msg.sender)
    if isinstance(msg, PlanRelay):
        return vehicle(fleet, msg.sender, "relay")
    if isinstance(msg, (TaskAnnouncement, ObstacleReport)):
        return vehicle_detections(fleet, msg.sender)
    if isinstance(msg, Claim):
        return auction(fleet, msg.claim.task_id)
    if isinstance(msg, (Grant, Release, Reject)):
        return auction(fleet, msg.record.task_id)
    if isinstance(msg, Ack):
        return auction(fleet, msg.task_id)
    if isinstance(msg, PrePlan):
        return gcs_plan(fleet)
    if isinstance(msg, Command):
        return gcs_command(fleet)
    raise KeyNameError(f"no key for {type(msg).__name__}")


@dataclass(frozen=True)
class ParsedKey:
    fleet: str
    kind: str  # "vehicle" | "auction" | "gcs"
    name: str | None  # vehicle id or task id; None for gcs keys
    topic: str | None  # vehicle or gcs topic; None for auction keys


def parse(key: str) -> ParsedKey:
    """Split a concrete comap key; :class:`KeyNameError` if it is not one."""
    parts = key.split("/")
    if len(parts) < 4 or "/".join(parts[:2]) != ROOT:
        raise KeyNameError(f"not a {ROOT}/ key: {key!r}")
    fleet, kind, rest = parts[2], parts[3], parts[4:]
    check_chunk(fleet, "fleet")
    if kind == "vehicle" and len(rest) == 2 and rest[1] in VEHICLE_TOPICS:
        return ParsedKey(fleet, kind, check_chunk(rest[0], "vehicle id"), rest[1])
    if kind == "auction" and len(rest) == 1:
        return ParsedKey(fleet, kind, check_chunk(rest[0], "task id"), None)
    if kind == "gcs" and len(rest) == 1 and rest[0] in GCS_TOPICS:
        return ParsedKey(fleet, kind, None, rest[0])
    raise KeyNameError(f"not a comap key: {key!r}")
