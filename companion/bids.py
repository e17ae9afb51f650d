"""Valuation and bids (docs/agent.md "Valuation (eqs. 3-5)"): what a task is worth to this vehicle
(its insertion cost into the plan ahead, cached per plan and leg, or into a standby flight out of a
finished vehicle), the ring surveys' deadline, the reasons a task cannot be flown, and the bid the
auction asks for. Functions of the :class:`~companion.agent.Agent` they act on (bound as its methods)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from common.errors import PlanError
from common.lines import Line
from common.messages import TaskInfo
from common.orbits import OrbitAt
from common.plan import Progress, VehiclePlan, navigation_line
from common.types import Vec3
from common.valuation import (
    Bid,
    Remaining,
    can_sense,
    current_leg_extra_s,
    detour_start,
    held_bid,
    held_extra_s,
    insertion_bid,
    insertion_extra_s,
    leg_extra_times_s,
    make_bid,
    remaining_plan,
    unable,
    value_insertion,
)
from companion.ledger import ledger_reason
from companion.rings import over_deadline, ring_area_id, ring_needed, ring_reach_m

if TYPE_CHECKING:
    from companion.agent import Agent


def same_task(a: TaskInfo, b: TaskInfo) -> bool:
    """The cached costs of ``a`` hold for ``b`` (the same description; usually the same object)."""
    return a is b or (a.position_m == b.position_m and a.survey_radius_m == b.survey_radius_m
                      and a.survey_time_s == b.survey_time_s)


def valuation(agent: Agent, task: TaskInfo) -> Bid:
    """This vehicle's bid for ``task`` now (eqs. 3-5): held tasks against the plan without them.

    Only a fresh insertion valuation (and the ``E`` of a held task whose in-leg is being flown)
    needs the remaining plan from the vehicle's pose; everything else is cached per plan, and the
    remaining time ``P`` is the plan's length ahead over the speed (the remaining plan's own). An
    optional task (a ring survey) that would end after :meth:`deadline_s` is ``+inf``."""
    agent.stats.valuations += 1
    barred = agent._barred(task.task_id)
    if barred is not None:
        return unable(barred)
    if task.area_lines_m is not None:
        return agent._area_valuation(task)
    view = agent.own_view(task)
    if agent.paused is not None and (agent._released_on_pause or view.task_id not in agent._held()):
        return unable("operator")
    if agent._finished:
        return agent._standby_valuation(view)
    if not view.optional:
        return agent._valuation(view)
    if view.task_id not in agent.plan.point_tasks:
        too_late = agent._orbit_too_late(view, agent.flown_s + agent.plan.remaining_time_s(agent._progress))
        if too_late is not None:
            return too_late
    if view.task_id not in agent.plan.point_tasks and agent._ring_nearer_peer(view) is not None:
        return unable("reach", agent.flown_s + agent.plan.remaining_time_s(agent._progress))
    return agent._ring_worth(view, agent._valuation(view))


def orbit_too_late(agent: Agent, task: TaskInfo, plan_s: float) -> Bid | None:
    """``+inf`` (reason ``deadline``) if the orbit of optional ``task`` alone, after ``plan_s`` of
    flight, already ends after :meth:`deadline_s`: a whole lap's entry pose is its exit pose, so no
    leg gets shorter and the orbit's time is a lower bound of ``E`` (most vehicles, most of the
    time, need cost no leg to say no). None if it might fit."""
    if (task.optional and plan_s + task.survey_time_s > agent.deadline_s(task.task_id)
            and not agent._ring_is_needed(task)):
        return unable("deadline", plan_s)
    return None


def ring_is_needed(agent: Agent, task: TaskInfo) -> bool:
    """Ring ``task``'s area needs it to count as mapped (``companion.rings.ring_needed``), and
    ``rings.needed_past_deadline``: worth flying past the deadline."""
    if not (task.optional and agent.params.rings.needed_past_deadline):
        return False
    hit = agent._ring_needs.get(task.task_id)
    if hit is None:
        aid = ring_area_id(task.task_id, agent.areas)
        hit = agent._ring_needs[task.task_id] = ring_needed(task, agent.areas.get(aid) if aid else None)
    return hit


def ring_nearer_peer(agent: Agent, task: TaskInfo) -> str | None:
    """A peer not lost and not seen unable to fly ring ``task``, in radio reach or the ring found
    less than ``rings.reach_wait_s`` ago, that can map its area and whose ring's swath reaches more
    than ``rings.reach_tolerance_m`` nearer the obstacle than this vehicle's
    (``companion.rings.ring_reach_m``): the ring is that peer's to fly."""
    aid = ring_area_id(task.task_id, agent.areas)
    area = agent.areas.get(aid) if aid else None
    if area is None or task.keep_clear_m <= 0.0:
        return None
    rp = agent.params.rings
    mine = ring_reach_m(task, agent.vehicle, rp.clearance_m)
    unable_ = agent.auction.unable_holders(task.task_id)
    waiting = agent._now - task.discovered_at_s < rp.reach_wait_s
    for pid in sorted(agent.peers):
        v = agent.peers[pid].vehicle
        if (pid in agent.lost_peers or pid in unable_ or not area.mappable_by(v)
                or not (waiting or agent.in_contact(pid))):
            continue
        if ring_reach_m(task, v, rp.clearance_m) < mine - rp.reach_tolerance_m:
            return pid
    return None


def plan_valuation(agent: Agent, task: TaskInfo) -> Bid:
    tid = task.task_id
    if tid in agent.plan.point_tasks and tid not in agent._completed and tid not in agent._skip:
        if not can_sense(agent.vehicle, task):
            return unable("sensor", agent.flown_s + agent.plan.remaining_time_s(agent._progress))
        try:
            extra_s = agent._held_extra_s(tid)
            later_s = agent._later_s(tid)
        except PlanError:
            return unable("behind")
        total_s = agent.flown_s + agent.plan.remaining_time_s(agent._progress)
        return held_bid(extra_s, total_s, agent.vehicle, agent._vparams, later_s=later_s,
                        ground_s=agent.ground_s)
    if not can_sense(agent.vehicle, task):
        return unable("sensor")
    orbit_at = agent._orbit_at(task)
    if orbit_at is not None and agent._obstructed(orbit_at):
        agent._note_unable(tid)
        return unable("obstructed", agent.flown_s + agent.plan.remaining_time_s(agent._progress))
    refresh = agent.params.valuation_refresh_s
    if refresh <= 0.0:
        return value_insertion(agent.remaining(), agent.vehicle, task, agent.flown_s, agent._vparams,
                               orbit_at=orbit_at, ground_s=agent.ground_s)
    # E of a leg depends on that leg alone: the legs after the current line are costed once per
    # plan; the leg being flown (its E changes as it is flown) is costed again every ``refresh``
    plan_s = agent.flown_s + agent.plan.remaining_time_s(agent._progress)
    k = agent.plan.normalise(agent._progress).line_index
    best_e, best_leg = agent._best_ahead(task, k, orbit_at)
    if agent.plan.lines[k].kind == "navigation":
        cur = agent._leg_now.get(tid)
        # E of the leg being flown never falls as the leg is flown (from a pose further along,
        # the way to the orbit and on is at most the way from here less the stretch flown, and
        # the leg's own remaining length falls by exactly that): once it is above the best leg
        # ahead it stays there, and need not be costed again on this leg
        stale = (cur is None or cur[0] is not agent.plan or cur[1] != k or not same_task(cur[4], task)
                 or (agent._now - cur[2] >= refresh and cur[3] <= best_e))
        if stale or cur is None:
            e0 = current_leg_extra_s(agent.plan, agent.vehicle, agent._progress, task, agent._vparams,
                                     exact_pose=agent.params.exact_pose, orbit_at=orbit_at)
            cur = (agent.plan, k, agent._now, e0, task)
            agent._leg_now[tid] = cur
        if cur[3] <= best_e and math.isfinite(cur[3]):
            best_e, best_leg = cur[3], k
    if best_leg is None or not math.isfinite(best_e):
        return unable("no_leg", plan_s)
    return make_bid(best_e, plan_s, best_leg, agent.vehicle, agent._vparams, ground_s=agent.ground_s)


def best_ahead(
    agent, task: TaskInfo, line: int, orbit_at: OrbitAt | None = None,
) -> tuple[float, int | None]:
    """``(E in s, line index)`` of the cheapest navigation leg after ``line`` for ``task`` (``inf``,
    None: none). The legs are costed once per plan (later lines of the same plan need a subset),
    the best one found once per line (and again once a new obstacle is known: the orbits move)."""
    hit = agent._leg_costs.get(task.task_id)
    if hit is None or hit[0] is not agent.plan or line < hit[1] or not same_task(hit[5], task):
        legs_all = [i for i in agent.plan.navigation_legs() if i > line]
        whole = Remaining(agent.plan, 0, agent.plan.line_start_pose(0))
        legs, extra = leg_extra_times_s(whole, agent.vehicle, task, agent._vparams, only=legs_all,
                                        orbit_at=orbit_at)
        hit = (agent.plan, line, legs, extra, {}, task)
        agent._leg_costs[task.task_id] = hit
    best = hit[4].get(line)
    if best is None:
        legs, extra = hit[2], hit[3]
        ahead = legs > line
        best = (math.inf, None)
        if np.any(ahead):
            j = int(np.argmin(np.where(ahead, extra, np.inf)))
            best = (float(extra[j]), int(legs[j]))
        hit[4][line] = best
    return best


def plan_held_extra_s(agent: Agent, tid: str) -> float:
    """``E`` of a point task in the plan (:func:`held_extra_s`). While the vehicle has not reached
    the task's in-leg, the detour's lines and the direct leg are the full plan's, so ``E`` is
    computed once per plan; on the in-leg it is from the vehicle's pose (the remaining plan).
    ``PlanError`` if the orbit is not ahead."""
    line = agent.plan.normalise(agent._progress).line_index
    hit = agent._held_cache.get(tid)
    if hit is None or hit[0] is not agent.plan:
        idx = agent.plan.task_lines(tid)
        first = detour_start(agent.plan.lines, idx[0]) if len(idx) == 1 else -1
        hit = (agent.plan, first, None)
        agent._held_cache[tid] = hit
    plan, first, extra = hit
    if first <= line:
        return held_extra_s(agent.remaining(), agent.vehicle, tid, agent._vparams.method)
    if extra is None:
        whole = Remaining(plan, 0, plan.line_start_pose(0))
        extra = held_extra_s(whole, agent.vehicle, tid, agent._vparams.method)
        agent._held_cache[tid] = (plan, first, extra)
    return extra


def standby_plan(agent: Agent) -> VehiclePlan:
    """What a finished vehicle would fly: one zero-length navigation line at its start pose (home),
    into which a task is inserted as ``home -> orbit -> home``. One still in the air away from home
    (flying home, or back from a courier's flight) flies from where it is: its way home, into which
    a task is inserted as ``here -> orbit -> home`` (a plan from home would start where it is not).
    The same pose gives the same plan object (built once: every task valued from it shares it)."""
    v = agent.vehicle
    home: Vec3 = (float(v.start_m[0]), float(v.start_m[1]), float(v.start_m[2]))
    own = agent._own
    here: tuple[float, ...] | None = None
    if own is not None and own.airborne and math.dist(own.position_m[:2], home[:2]) > 2.0 * v.turn_radius_m:
        here = (*(float(x) for x in own.position_m[:3]), float(own.heading_rad), 0.0)
    key = (here, agent.plan.speed_m_s)
    hit = agent._standby_memo
    if hit is not None and hit[0] == key:
        return hit[1]
    if here is not None:
        way = navigation_line(here, (*home, v.start_heading_rad, 0.0), v, None, agent.params.step_m)
        plan = VehiclePlan(agent.id, (way,), agent.plan.speed_m_s)
    else:
        line = Line("navigation", None, home, home, v.start_heading_rad, v.start_heading_rad, None, 0.0)
        plan = VehiclePlan(agent.id, (line,), agent.plan.speed_m_s)
    agent._standby_memo = (key, plan)
    return plan


def standby_valuation(agent: Agent, task: TaskInfo) -> Bid:
    """A finished vehicle bids as if sent out again from home: ``E`` of ``home -> orbit -> home`` and
    ``P`` = the time since the start (its mission time grows from now on if it goes). ``E`` is
    computed once per standby plan, task and known obstacles (on the ground: once, until an obstacle
    is found); only ``P`` grows with the time on the ground."""
    if agent._recalled or agent._relaunch_blocked():
        return unable("finished")
    barred = agent._barred(task.task_id)
    if barred is not None:
        return unable(barred)
    if not can_sense(agent.vehicle, task):
        return unable("sensor")
    task = agent.own_view(task)
    too_late = agent._orbit_too_late(task, agent.flown_s)
    if too_late is not None:
        return too_late
    plan = agent.standby_plan()
    hit = agent._standby_costs.get(task.task_id)
    if hit is None or hit[0] is not plan or not same_task(hit[1], task):
        rem = remaining_plan(plan, agent.vehicle, Progress(0, 0.0), exact_pose=False)
        extra = insertion_extra_s(rem, agent.vehicle, task, agent._vparams, orbit_at=agent._orbit_at(task))
        hit = (plan, task, rem.plan.flight_time_s, extra)
        agent._standby_costs[task.task_id] = hit
    bid = insertion_bid(hit[3], float(agent.flown_s) + hit[2], agent.vehicle, agent._vparams,
                        ground_s=agent.ground_s)
    if bid.reason == "obstructed":
        agent._note_unable(task.task_id)
    return agent._ring_worth(task, bid)


def later_s(agent: Agent, tid: str) -> float:
    """Extra time of the point tasks inserted after ``tid`` (sequential valuation, docs/agent.md)."""
    if not agent.params.sequential_prices:
        return 0.0
    mine = agent._order.get(tid, 0)
    total = 0.0
    for other in agent.plan.point_tasks - agent._completed - agent._skip - {tid}:
        if agent._order.get(other, 0) > mine:
            try:
                total += agent._held_extra_s(other)
            except PlanError:
                continue
    for aid, extra in agent._area_held.items():  # area tasks taken over later (losing a member)
        if aid not in agent._completed and agent._order.get(aid, 0) > mine:
            total += extra
    return total


def barred(agent: Agent, tid: str) -> str | None:
    """Why this vehicle bids ``+inf`` for ``tid`` whatever the geometry (None: it values it): it
    released the task before, or it is finished and was sent out for it ``max_relaunches`` times.
    A key target it released because it landed early (``vehicle_lost``) bars it only until it stands
    by on the ground (``Agent._standing_by``): from home it may be sent out for it like any vehicle."""
    why = agent.released.get(tid)
    if why == "vehicle_lost" and agent._standing_by():
        info = agent.auction.task(tid)
        if info is not None and info.area_lines_m is None:
            why = None  # given back as it landed early, not for want of ability: from home it may go
    if why is None and agent._finished and agent._relaunches[tid] >= agent.params.max_relaunches:
        why = "relaunch_limit"
    return why


def auction_bid(agent: Agent, task: TaskInfo) -> float:
    try:
        bid = agent.valuation(task)
    except Exception as exc:  # noqa: BLE001 - a bad task must not stop the market
        agent.stats.valuation_errors += 1
        agent._log("valuation_error", task.task_id, error=f"{type(exc).__name__}: {exc}")
        return math.inf
    if bid.able:
        agent._unable_now.pop(task.task_id, None)
    else:
        agent._unable_now[task.task_id] = bid.reason
        agent._say_unable(task.task_id, bid.reason)
    return bid.value_s


def say_unable(agent: Agent, tid: str, why: str) -> None:
    """Log ``unable`` (this vehicle valued ``tid`` and cannot fly it) once per task and reason."""
    reason = ledger_reason(why or "plan_error")
    if (tid, reason) in agent._unable_said:
        return
    agent._unable_said.add((tid, reason))
    agent._log("unable", tid, reason=reason, detail=why)


def deadline_s(agent: Agent, task_id: str | None = None) -> float:
    """When the fleet is expected to finish: the latest of the pre-plan's flight times x (1 +
    ``rings.deadline_slack``) and the neighbours' announced ones (flown + remaining; the slack is not
    put on these, or a ring flown on the slack would raise every other vehicle's deadline). An
    optional task that would make this vehicle finish later is not worth its time (companion.rings).

    With ``task_id``, an optional task's deadline never drops below the one it was last found worth
    flying by: a neighbour's announced finish counts the ring it holds, so when this vehicle won
    the ring from it, that neighbour's finish (and this deadline) fell, the ring was no longer worth
    this vehicle's time, and the two traded it back and forth (safety-s87)."""
    latest = agent._fleet_finish_s * (1.0 + agent.params.rings.deadline_slack)
    for ps in agent.neighbour_plans.values():
        latest = max(latest, ps.flown_time_s + ps.remaining_time_s)
    if task_id is not None:
        latest = max(latest, agent._ring_deadlines.get(task_id, -math.inf))
    return latest


def ring_worth(agent: Agent, task: TaskInfo, bid: Bid) -> Bid:
    """``bid`` for optional ``task`` against its deadline (:meth:`deadline_s`); a bid found worth
    flying latches that deadline for the task."""
    if agent._ring_is_needed(task):
        return bid
    deadline = agent.deadline_s(task.task_id)
    out = over_deadline(task, bid, deadline)
    if task.optional and out.able:
        agent._ring_deadlines[task.task_id] = deadline
    return out
