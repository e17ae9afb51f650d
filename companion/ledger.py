"""The task ledger (docs/agent.md "Task ledger and invariants"): giving a point task back to the
market and why, the watchdog of each task taken, the verdict that no vehicle of the fleet can fly a
task, the areas abandoned when a plan drops them, and the endurance guard. Functions of the
:class:`~companion.agent.Agent` they act on (bound as its methods)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from common.agent_io import OwnState
from common.plan import Progress, VehiclePlan, orbit_radius_m
from common.safety import ObstacleSet
from common.valuation import can_sense
from companion.faults import finite

if TYPE_CHECKING:
    from companion.agent import Agent


# a valuation's reason (common.valuation.unable, companion.rings) as the task ledger's reason code
_LEDGER_REASONS = {"sensor": "no_capable_vehicle", "endurance": "beyond_endurance", "finished": "recalled",
                   "no_leg": "plan_error", "behind": "plan_error", "relaunch_limit": "watchdog"}
# a bid's reasons that do not pass as the vehicle flies on (a ring's deadline, no leg ahead, can)
_LASTING = frozenset({"sensor", "endurance", "finished"})


def ledger_reason(reason: str) -> str:
    """The ledger's reason code (docs/agent.md "Task ledger and invariants") for a bid's reason."""
    return _LEDGER_REASONS.get(reason, reason)


def areas_ahead(plan: VehiclePlan, progress: Progress) -> set[str]:
    """Areas (not point tasks) with a mapping line at or after ``progress``."""
    k = plan.normalise(progress).line_index
    return {str(ln.task) for ln in plan.lines[k:]
            if ln.kind == "mapping" and ln.task is not None and ln.task not in plan.point_tasks}


@dataclass(frozen=True)
class Watch:
    """The watchdog of one point task: taken at ``since_s`` of flight, to be measured within ``budget_s``."""

    since_s: float
    budget_s: float


def release(agent: Agent, tid: str, reason: str, **data: object) -> bool:
    """Give held point task ``tid`` back to the market (event ``released``): it is held at ``+inf``
    until an able vehicle claims it, this vehicle never bids for it again, and its orbit leaves the
    plan. True if the task is out of the plan."""
    if (tid in agent.released and agent._barred(tid) is not None) or tid in agent._completed:
        return tid not in agent.plan.point_tasks
    agent.released[tid] = reason
    agent._watch.pop(tid, None)
    agent._locked.discard(tid)
    agent._urgent = True
    agent._log("released", tid, reason=reason, **data)
    agent.auction.release(tid, agent._now)
    if tid in agent.plan.point_tasks and tid not in agent._skip and len(agent.plan.task_lines(tid)) == 1:
        return agent._remove(tid, reason)
    return tid not in agent.plan.point_tasks


def failure_reason(agent: Agent, tid: str) -> str:
    """``obstructed`` if the orbit ``tid`` asks for passes within ``R^s`` of a known obstacle (the
    trajectory correction cuts such an orbit), else ``plan_error``."""
    info = agent.auction.task(tid)
    if info is None or not agent.known_obstacles:
        return "plan_error"
    info = agent.own_view(info)
    r = orbit_radius_m(agent.vehicle, info.survey_radius_m)
    a = np.linspace(0.0, 2.0 * math.pi, 72, endpoint=False)
    x, y, z = (float(c) for c in info.position_m)
    alt = float(agent.plan.xyz_at(agent._progress)[2]) if info.keep_clear_m <= 0.0 else z
    ring = np.column_stack([x + r * np.cos(a), y + r * np.sin(a), np.full(a.shape, alt)])
    clear = ObstacleSet.of(list(agent.known_obstacles.values())).clearance(ring)
    return "obstructed" if float(np.min(clear)) < agent.vehicle.safety_radius_m else "plan_error"


def watch_task(agent: Agent, tid: str, remaining_s: float, extra_s: float) -> None:
    """Start the watchdog of ``tid`` as it is taken (kept while it stays held): its budget is
    ``(1 + watchdog_slack) x (remaining_s + extra_s) + watchdog_margin_s`` of flight."""
    if tid in agent._watch or not agent.params.watchdog:
        return
    extra = extra_s if math.isfinite(extra_s) else 0.0
    budget = (1.0 + agent.params.watchdog_slack) * (remaining_s + extra) + agent.params.watchdog_margin_s
    agent._watch[tid] = Watch(agent.flown_s, budget)


def watchdog(agent: Agent) -> None:
    """Release (reason ``watchdog``) each watched task not measured within its budget."""
    for tid in sorted(agent._watch):
        w = agent._watch[tid]
        if tid in agent._completed or tid not in agent.plan.point_tasks:
            if tid in agent._completed:
                del agent._watch[tid]
            continue
        spent = agent.flown_s - w.since_s
        if spent <= w.budget_s or (agent.auction.is_locked(tid) and tid in agent._started):
            continue
        agent._log("watchdog", tid, extra_s=spent, budget_s=w.budget_s)
        agent._release(tid, "watchdog")


def check_unmeasurable(agent: Agent) -> None:
    """A point task this vehicle holds at ``+inf`` that every vehicle of the fleet able to sense
    it has been seen unable to fly (holding it at ``+inf``) is given up (event ``unmeasurable``):
    it leaves the market, and nobody is sent for it again."""
    if not agent._fleet_known:
        return  # the fleet it knows may not be the whole fleet
    for tid in agent.auction.held_tasks():
        if tid in agent.unmeasurable or agent.auction.price(tid) != math.inf or agent._optional(tid):
            continue
        info = agent.auction.task(tid)
        if info is None:
            continue
        fleet = [agent.vehicle, *(p.vehicle for p in agent.peers.values())]
        capable = {v.id for v in fleet if can_sense(v, info)}
        if not capable <= agent.auction.unable_holders(tid) | {agent.id}:
            continue
        mine = agent._barred(tid)
        if agent.id not in capable:
            mine = "no_capable_vehicle"
        elif mine is None:
            mine = agent._unable_now.get(tid)
            if mine not in _LASTING:
                continue  # valued afresh next cycle: this vehicle may still fly it
        assert mine is not None
        reason = "no_capable_vehicle" if not capable else ledger_reason(mine)
        agent.unmeasurable[tid] = reason
        agent._watch.pop(tid, None)
        agent._log("unmeasurable", tid, reason=reason, vehicles=sorted(capable))
        agent.auction.give_up(tid, agent._now)


def abandon_areas(agent: Agent, before: VehiclePlan, before_at: Progress, reason: str) -> None:
    """Areas whose mapping lines were ahead in ``before`` (at ``before_at``), none of them flown yet,
    and none of them ahead in the plan now: log ``area_abandoned`` (once per area)."""
    was = areas_ahead(before, before_at)
    if not was:
        return
    now = areas_ahead(agent.plan, agent._progress)
    for aid in sorted(was - now - agent._area_started - set(agent.abandoned_areas)):
        why = reason
        if why == "keep_out" and not agent._near_keep_out(before, aid):
            why = "skipped_line"  # passed over by a re-join far ahead: no detour cuts its lines
        agent.abandoned_areas[aid] = why
        agent._log("area_abandoned", aid, reason=why)


def held_area_lines(agent: Agent) -> dict[str, int]:
    """Area tasks this vehicle holds (won on the market, not done, none of their lines flown yet) ->
    how many of their mapping lines are at or after the progress: what :func:`guard_held_areas`
    compares against."""
    out = dict.fromkeys(sorted(set(agent._area_held) - agent._completed - agent._area_started), 0)
    if not out:
        return out
    k = agent.plan.normalise(agent._progress).line_index
    for ln in agent.plan.lines[k:]:
        if ln.kind == "mapping" and ln.task in out:
            out[str(ln.task)] += 1
    return out


def guard_held_areas(agent: Agent, before: dict[str, int]) -> None:
    """The ledger's guard on area tasks (the plan holds what the market says this vehicle holds): a
    held area task, none of its lines flown, whose mapping lines were ahead in ``before``
    (:func:`held_area_lines` earlier in the same step, so the vehicle has not flown them since) and
    that the plan now holds none of, while no step said where it went (given back, lost to another
    bidder, handed over or on, released, abandoned) and the market still names this vehicle its
    holder, is laid again before the way home (``lines_dropped`` {lines}, then ``inserted``): a plan
    change that takes out an area's lines never completes it with nothing flown."""
    if not before:
        return
    now = held_area_lines(agent)
    for aid, n in sorted(before.items()):
        if n <= 0 or now.get(aid, -1) != 0:
            continue  # none ahead before, or no longer held (an exit that said so), or lines left
        if aid in agent.released or aid in agent.abandoned_areas or aid in agent.handed_over:
            continue
        info = agent.auction.task(aid)
        if info is None or info.area_lines_m is None or agent.auction.holder(aid) != agent.id:
            continue  # another vehicle holds it: its lines are its to fly
        agent._log("lines_dropped", aid, lines=n)
        agent._trim_pending.pop(aid, None)
        agent._insert_area_into(info, agent.plan)
        if aid in agent.released:  # they cannot be laid (released plan_error): the market's again
            agent._area_held.pop(aid, None)
            agent._area_locked.discard(aid)


def near_keep_out(agent: Agent, plan: VehiclePlan, aid: str) -> bool:
    """Some mapping line of area ``aid`` in ``plan`` comes within a detour's reach (``R^s`` + two turn
    radii + the correction's margin) of a known obstacle: a keep-out may be what cut it."""
    if not agent.known_obstacles:
        return False
    v = agent.vehicle
    reach_m = v.safety_radius_m + 2.0 * v.turn_radius_m + agent.params.correction_params.margin_m
    obs = agent._obstacle_set or ObstacleSet.of(list(agent.known_obstacles.values()))
    for k, ln in enumerate(plan.lines):
        if ln.kind != "mapping" or ln.task != aid:
            continue
        a, b = float(plan.cumulative_m[k]), float(plan.cumulative_m[k + 1])
        pts = plan.points_at(np.linspace(a, b, max(2, math.ceil((b - a) / agent.params.step_m) + 1)))
        if float(np.min(obs.clearance(pts))) < reach_m:
            return True
    return False


def endurance_low(agent: Agent, own: OwnState) -> bool:
    """The flight home from here (straight x 1.2, plus a full turn) would leave less than
    ``endurance_margin_s`` of the endurance (``endurance_guard``)."""
    if not (agent.params.endurance_guard and own.airborne and finite(own.position_m)):
        return False
    v = agent.vehicle
    home_s = (1.2 * math.dist(own.position_m, v.start_m) + 2.0 * math.pi * v.turn_radius_m) / v.speed_m_s
    return agent.airborne_s + home_s > v.endurance_s - agent.params.endurance_margin_s


def drop_plan(agent: Agent, reason: str) -> None:
    """The vehicle stops before the end of its plan: its pre-planned areas whose lines it has all
    flown are stated mapped (``mapped_own_area``: the plan's end, which says so for a vehicle that
    finishes, is never reached), the areas ahead are abandoned and the point tasks it holds and has
    not flown are released (``reason``)."""
    for aid in sorted(a for a in agent.preplan.tasks if agent._flew_own_area(a)):
        agent._log("mapped_own_area", aid, reason=reason)
    ahead = areas_ahead(agent.plan, agent._progress) - set(agent.abandoned_areas)
    handed = agent._hand_areas_on(ahead, reason) if reason in ("vehicle_lost", "recalled") else set()
    for aid in sorted(ahead - handed):
        agent.abandoned_areas[aid] = reason
        agent._log("area_abandoned", aid, reason=reason)
    for tid in sorted(set(agent.auction.held_tasks()) - agent._completed - set(agent.released) - handed):
        agent._release(tid, reason)  # an orbit begun is not finished either: the vehicle turns home
