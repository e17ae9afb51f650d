"""The inbox and the ground station (docs/agent.md "One step", 2): every message read, checked
(:mod:`companion.faults`) and counted and dropped if bad, then sent where it belongs (the market to the
auction, neighbours' states, plans and obstacles recorded, the ground station's commands obeyed), and
the operator taking command of the vehicle. Functions of the :class:`~companion.agent.Agent` they act
on (bound as its methods)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from common.agent_io import Command, Hold, Land, ReturnHome, SeenObstacle
from common.messages import Command as GcsCommand
from common.messages import Msg, ObstacleReport, PlanRelay, PlanSummary, PrePlan, VehicleState
from companion.faults import ALL_TYPES, MARKET_TYPES, message_fault
from companion.ledger import areas_ahead

if TYPE_CHECKING:
    from companion.agent import Agent


# flight modes that take the vehicle home or down: an override into one gives its key targets away
RECALL_MODES = frozenset({"AUTO.RTL", "AUTO.LAND", "AUTO.PRECLAND"})


def read_inbox(agent: Agent, inbox: Sequence[object]) -> list[Command]:
    commands: list[Command] = []
    for raw in inbox:
        agent.stats.messages_in += 1
        msg: object = raw
        if isinstance(raw, bytes | bytearray | memoryview | str):
            msg = agent._decoder.decode(raw)
            if msg is None:
                agent._malformed("decode", agent._decoder.last_error or "")
                continue
        if not isinstance(msg, ALL_TYPES):
            agent._malformed("type", type(raw).__name__)
            continue
        try:
            fault = message_fault(msg)
            if fault is not None:
                agent._malformed(fault, f"{type(msg).__name__} from {getattr(msg, 'sender', '?')}")
                continue
            if msg.sender == agent.id:
                continue
            commands.extend(agent._dispatch(msg))
        except Exception as exc:  # noqa: BLE001 - nothing from the radio may crash the agent
            agent._malformed("error", f"{type(exc).__name__}: {exc}")
    return commands


def malformed(agent: Agent, reason: str, detail: str) -> None:
    agent.stats.malformed[reason] += 1
    agent.stats.last_malformed = f"{reason}: {detail}"


def dispatch(agent: Agent, msg: Msg) -> list[Command]:
    if msg.sender != agent.id and (msg.sender in agent.peers or not agent._fleet_known) \
            and not isinstance(msg, PrePlan | GcsCommand):
        agent._last_heard[msg.sender] = agent._now
    if isinstance(msg, MARKET_TYPES):
        agent.auction.on_message(msg, agent._now)
    elif isinstance(msg, VehicleState):
        cur = agent.neighbours.get(msg.sender)
        if cur is None or msg.t_s >= cur.t_s:
            agent.neighbours[msg.sender] = msg
        agent._heard_at[msg.sender] = agent._now
    elif isinstance(msg, PlanSummary):
        cur_plan = agent.neighbour_plans.get(msg.sender)
        if cur_plan is None or (msg.plan_rev, msg.sent_s) >= (cur_plan.plan_rev, cur_plan.sent_s):
            agent.neighbour_plans[msg.sender] = msg
    elif isinstance(msg, PlanRelay):
        agent._relayed_plan(msg)
    elif isinstance(msg, ObstacleReport):
        if msg.obstacle_id not in agent.known_obstacles:
            ob = SeenObstacle(msg.obstacle_id, msg.center_m, msg.radius_m, msg.height_m)
            agent.known_obstacles[msg.obstacle_id] = ob
            agent.obstacle_sources[msg.obstacle_id] = msg.sender
            agent._obstacles_changed()
            agent._log("heard_obstacle", msg.obstacle_id, source=msg.sender)
    elif isinstance(msg, GcsCommand):
        return agent._gcs(msg)
    else:
        agent.stats.ignored += 1
    return []


def gcs(agent: Agent, msg: GcsCommand) -> list[Command]:
    if msg.target is not None and msg.target != agent.id:
        return []
    agent._log("gcs_command", msg.command, sender=msg.sender)
    if msg.command == "relaunch":
        agent._approve(msg)
        return []
    if msg.command == "hold" and not agent._finished:
        agent.holding = True
        agent._last_plan_s = -math.inf  # neighbours hear of the hold (loiter_track) at once
        return [Hold("ground station")]
    if msg.command == "resume" and agent.paused is not None:
        if msg.target != agent.id:
            return []  # the operator took this vehicle over: only a resume naming it hands it back
        agent._log("operator_resume", agent.id, mode=agent.paused)
        agent.paused = None
        agent.holding = False
        agent._released_on_pause = False
        agent._urgent = True  # re-price what it still holds now
        if not agent._finished:
            agent._plan_changed = True  # a fresh FollowPath from here
        return []
    if msg.command == "resume" and agent.holding and not agent._finished:
        agent.holding = False
        agent._plan_changed = True  # a fresh FollowPath from here
    if msg.command in ("return", "land") and not agent._recalled:
        was_finished = agent._finished
        agent._finished = agent._recalled = True
        agent._approved = False
        agent._log("finished", agent.id, flight_time_s=agent.flown_s, reason=f"gcs {msg.command}")
        if not was_finished:
            agent._drop_plan("recalled")
        agent._landing = msg.command == "land"
        agent._last_plan_s = -math.inf  # neighbours hear of the flight home (or its end) at once
        return [Land("ground station") if msg.command == "land" else ReturnHome("ground station")]
    return []


def operator_override(agent: Agent, now: float, mode: str) -> None:
    """The operator (or the autopilot's failsafe) took the vehicle into ``mode``: the agent stops
    commanding it (every command of :meth:`step` is dropped until a ground-station ``resume``), bids
    for nothing new and, returning or landing, gives its held key targets back to the market
    (``released``, reason ``recalled``) so others can win them. docs/companion.md."""
    agent._now = max(agent._now, float(now))
    if agent.paused is not None:
        return
    agent.paused = mode
    agent._log("operator_override", agent.id, mode=mode)
    if mode in RECALL_MODES:
        agent._released_on_pause = True
        for tid in sorted(agent._held()):
            if agent.auction.release(tid, agent._now):
                agent._log("released", tid, reason="recalled")
        ahead = areas_ahead(agent.plan, agent._progress) - set(agent.abandoned_areas)
        agent._hand_areas_on(ahead, "recalled")
    agent._urgent = True
