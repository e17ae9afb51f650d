"""Checks of what the radio brings (docs/agent.md "One step", 2): a message, a task description or a
broadcast plan that a faulty peer or a corrupted frame could send (NaN positions, a zero orbit radius,
an id that is no key chunk) is found here, so the agent counts and drops it instead of acting on it."""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from common import keys
from common.messages import (
    Ack,
    Claim,
    Grant,
    MarketState,
    Msg,
    ObstacleReport,
    PlanLeg,
    PlanRelay,
    PlanSummary,
    PrePlan,
    Reject,
    Release,
    TaskAnnouncement,
    TaskInfo,
    VehicleState,
)
from common.messages import Command as GcsCommand

# the mesh messages the agent reads: the market's (to the auction) and the rest
MARKET_TYPES = (MarketState, TaskAnnouncement, Claim, Grant, Release, Reject, Ack)
ALL_TYPES = (*MARKET_TYPES, VehicleState, PlanSummary, ObstacleReport, PrePlan, GcsCommand, PlanRelay)


def finite(v: Sequence[float], n: int = 3) -> bool:
    try:
        return len(v) == n and all(isinstance(x, int | float) and math.isfinite(x) for x in v)
    except TypeError:
        return False


def num(x: object) -> float | None:
    return float(x) if isinstance(x, int | float) and math.isfinite(x) else None


def chunk(name: object) -> bool:
    return isinstance(name, str) and valid_chunk(name)


@lru_cache(maxsize=4096)  # the same few ids in every message
def valid_chunk(name: str) -> bool:
    try:
        keys.check_chunk(name)
    except keys.KeyNameError:
        return False
    return True


def task_info_fault(t: TaskInfo) -> str | None:
    """Why a task description cannot be valued or flown (None: it can)."""
    if not chunk(t.task_id):
        return "task_id"
    if not finite(t.position_m):
        return "position_m"
    if not (isinstance(t.sensors, frozenset) and all(isinstance(s, str) for s in t.sensors)):
        return "sensors"
    r, s = num(t.survey_radius_m), num(t.survey_time_s)
    if r is None or r <= 0.0:
        return "survey_radius_m"
    if s is None or s < 0.0:
        return "survey_time_s"
    return None


def legs_fault(legs: Sequence[PlanLeg]) -> str | None:
    """What is wrong with a broadcast plan's legs (neighbours check their separation against them):
    each a finite ``(x, y, z)`` and time, in time order. One array for all legs (a plan has hundreds)."""
    if not legs:
        return None
    try:
        a = np.array([(*leg.position_m, leg.t_s) for leg in legs], dtype=float)
    except (TypeError, ValueError):
        return "plan.legs"
    if a.ndim != 2 or a.shape[1] != 4 or not bool(np.isfinite(a).all()):
        return "plan.legs"
    if bool((a[1:, 3] < a[:-1, 3]).any()):
        return "plan.legs.t_s"
    return None


def message_fault(msg: Msg) -> str | None:
    if not chunk(msg.sender):
        return "sender"
    tasks: tuple[TaskInfo, ...] = ()
    if isinstance(msg, TaskAnnouncement):
        tasks = (msg.task,)
    elif isinstance(msg, MarketState):
        tasks = msg.tasks
        if not all(chunk(r.task_id) for r in msg.records) or not all(chunk(c.task_id) for c in msg.claims):
            return "task_id"
    elif isinstance(msg, Claim):
        return None if chunk(msg.claim.task_id) else "task_id"
    elif isinstance(msg, Grant | Release | Reject):
        return None if chunk(msg.record.task_id) else "task_id"
    elif isinstance(msg, Ack):
        return None if chunk(msg.task_id) else "task_id"
    elif isinstance(msg, ObstacleReport):
        r = num(msg.radius_m)
        h = msg.height_m
        if not finite(msg.center_m) or r is None or r <= 0.0 or (h is not None and (num(h) or -1.0) <= 0.0):
            return "obstacle"
    elif isinstance(msg, VehicleState):
        if not (finite(msg.position_m) and finite(msg.velocity_m_s)):
            return "state"
        rs = msg.safety_radius_m
        if rs is not None and not ((num(rs) or -1.0) > 0.0):
            return "state.safety_radius_m"
    elif isinstance(msg, PlanSummary):
        return legs_fault(msg.legs)
    elif isinstance(msg, PlanRelay):
        if not chunk(msg.plan.sender) or msg.plan.sender == msg.sender:
            return "relay.plan.sender"
        return legs_fault(msg.plan.legs)
    for t in tasks:
        fault = task_info_fault(t)
        if fault is not None:
            return f"task.{fault}"
    return None
