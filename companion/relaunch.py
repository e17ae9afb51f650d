"""Relaunch (docs/agent.md "Task ledger and invariants"): a finished vehicle holding a task it can
fly is sent out again for it (``home -> orbit -> home``, or a taken-over area's lines), once the ground
station approved it where an approval is needed; a task waiting too long for one goes back to the
market. Functions of the :class:`~companion.agent.Agent` they act on (bound as its methods)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from common.errors import PlanError
from common.messages import Command as GcsCommand
from common.messages import TaskInfo
from common.plan import Progress, VehiclePlan, insert_point_task

if TYPE_CHECKING:
    from companion.agent import Agent


def approve(agent: Agent, msg: GcsCommand) -> None:
    """A ground-station ``relaunch``: this finished vehicle may be sent out again once (event
    ``relaunch_approved``). Ignored (``relaunch_approval_ignored`` {reason}) without
    ``allow_relaunch``, after a ground-station return, and while the vehicle flies its mission: an
    approval is for a vehicle whose plan is over."""
    why = None
    if not agent.params.allow_relaunch:
        why = "relaunch_not_allowed"
    elif agent._recalled:
        why = "recalled"
    elif not agent._finished:
        why = "on_mission"
    if why is not None:
        agent._log("relaunch_approval_ignored", agent.id, reason=why, sender=msg.sender)
        return
    if agent._approved:
        return  # a repeat of the same approval
    agent._approved = True
    agent._urgent = True  # reconcile now: what waited goes
    agent._log("relaunch_approved", agent.id, sender=msg.sender, tasks=sorted(agent._awaiting),
              waited_s=round(agent._now - min(agent._awaiting.values()), 3) if agent._awaiting else 0.0)


def approval_timeouts(agent: Agent) -> None:
    """A task that waited ``approval_wait_s`` for the ground station's approval of a relaunch goes
    back to the market (``released``, reason ``not_approved``): it is not stranded on a vehicle
    that cannot go."""
    if not agent._awaiting:
        return
    held = agent._held()
    for tid in sorted(agent._awaiting):
        since = agent._awaiting[tid]
        if tid not in held or not agent._finished or agent._recalled:
            del agent._awaiting[tid]
        elif agent._now - since >= agent.params.approval_wait_s:
            del agent._awaiting[tid]
            agent._release(tid, "not_approved", waited_s=round(agent._now - since, 3))
    if not agent._awaiting:
        agent._awaiting_said = False


def relaunch_blocked(agent: Agent) -> bool:
    """Finished and on the ground after flying, and relaunch is not allowed."""
    own = agent._own
    return (not agent.params.allow_relaunch and agent._was_airborne and own is not None
            and not own.airborne)


def standing_by(agent: Agent) -> bool:
    """Finished, on the ground after flying, and free to be sent out again (relaunch allowed, not
    recalled, not paused)."""
    own = agent._own
    return (agent._finished and agent._was_airborne and own is not None and not own.airborne
            and agent.params.allow_relaunch and not agent._recalled and agent.paused is None)


def settle_held(agent: Agent, held: set[str]) -> None:
    """Nothing held waits on what will not happen, flying or finished: an area task asking for lines
    this vehicle mapped itself (taken over while it was thought lost, and won back), or that its
    member mapped (its newest plan lists it ``mapped``, or shows every line flown), is done
    (``mapped_area`` {flown_before}); one won and not laid yet whose member flies it itself
    (:func:`companion.takeover.origin_flies`) goes back to it (``given_back``); a key target whose
    orbit it locked but never flew, now that it is on the ground, goes back to the market
    (``released``) for the others."""
    landed = agent._finished and agent._was_airborne and agent._own is not None and not agent._own.airborne
    for tid in sorted(held - agent._completed):
        info = agent.auction.task(tid)
        if info is None:
            continue
        status = agent.auction.status(tid)
        if info.area_lines_m is not None and status == "open" and agent._area_flown(tid):
            if tid in agent._area_held:  # laid in the plan already: its lines ahead are cut, then done
                agent._trim_area(tid, (), info.area_swath_m or agent.vehicle.swath_width_m, done=True)
                continue
            agent.auction.complete(tid, agent._now)  # already mapped: done, nobody flies it again
            agent._completed.add(tid)
            agent._urgent = True
            by = agent.id if agent._flew_own_area(tid) else agent._taken_from(tid)
            agent._log("mapped_area", tid, flown_before=True, by=by)
        elif (info.area_lines_m is not None and status == "open" and tid not in agent._area_held
              and tid not in agent.released):
            pid = agent._origin_flies(tid)  # won, not laid yet: its origin flies it, it goes back
            if pid is not None and agent.auction.give_up(tid, agent._now):
                agent._log("given_back", tid, to=pid)
        elif landed and status == "locked" and info.area_lines_m is None:
            agent._release(tid, "recalled" if agent._recalled else "vehicle_lost")


def relaunch(agent: Agent, held: set[str]) -> bool:
    """A finished vehicle that holds a task it can fly is sent out again: its plan becomes
    ``home -> orbit -> home`` (more held tasks are inserted into it as usual). True if it went."""
    if agent._recalled:
        return False
    for tid in sorted(held - agent._completed):
        info = agent.auction.task(tid)
        if info is None or agent.auction.status(tid) != "open" or agent._barred(tid) is not None:
            continue
        if info.area_lines_m is not None:
            if agent._relaunch_area(info):
                return True
            continue
        info = agent.own_view(info)
        bid = agent._standby_valuation(info)
        if not bid.able or bid.leg_index is None:
            continue
        if agent.params.relaunch_needs_approval and not agent._approved:
            agent._awaiting.setdefault(tid, agent._now)  # on the ground until the ground station says go
            continue
        standby = agent.standby_plan()
        orbit = agent._insertion_orbit(standby, info, bid.leg_index, None)
        if orbit is None:
            agent._release(tid, "obstructed")  # no safe orbit to go out for: another vehicle's may be
            continue
        centre, radius, altitude = orbit
        try:
            new = insert_point_task(
                standby, agent.vehicle, tid, centre, radius, info.survey_time_s, bid.leg_index, None,
                step_m=agent.params.step_m, n_entry=agent.params.n_entry, altitude_m=altitude,
            )
        except PlanError as exc:
            agent.stats.plan_errors += 1
            agent._log("insert_failed", tid, error=str(exc))
            agent._release(tid, "plan_error")
            continue
        if len(new.task_lines(tid)) != 1:  # a flight out that cannot measure it: none
            agent.stats.plan_errors += 1
            agent._log("plan_error", tid, error=f"{len(new.task_lines(tid))} orbit lines in the relaunch")
            agent._release(tid, "plan_error")
            continue
        if agent._departure_held(new):
            return False  # on the ground until the way out is clear; tried again next step
        agent._begin_relaunch(tid)
        agent._order[tid] = max(agent._order.values(), default=0) + 1
        agent._set_plan(new)
        agent.stats.insertions += 1
        agent._log("relaunched", tid, bid_s=bid.value_s, extra_s=bid.extra_s, added_s=new.flight_time_s,
                  relaunches=agent._relaunches[tid])
        agent._log("inserted", tid, leg=0, bid_s=bid.value_s, extra_s=bid.extra_s,
                  added_s=new.flight_time_s)
        agent._watch.pop(tid, None)  # a new flight out: its own budget (bounded by max_relaunches)
        agent._watch_task(tid, 0.0, bid.extra_s)
        return True
    if agent._awaiting and not agent._awaiting_said:
        agent._awaiting_said = True
        agent._log("relaunch_awaiting_approval", agent.id, tasks=sorted(agent._awaiting),
                  wait_s=agent.params.approval_wait_s)
    return False


def standby(agent: Agent) -> VehiclePlan:
    """:meth:`standby_plan`, one object (area bids are cached against the plan they price); a new one
    each step while the vehicle is in the air (it starts where the vehicle is)."""
    airborne = agent._own is not None and agent._own.airborne
    if agent._standby_plan is None or (airborne and agent._standby_s != agent._now):
        agent._standby_plan = agent.standby_plan()
        agent._standby_s = agent._now
    return agent._standby_plan


def relaunch_area(agent: Agent, info: TaskInfo) -> bool:
    """A finished vehicle holding an area task (a lost member's lines) is sent out again for it: its
    plan becomes ``home -> lines -> home`` (event ``relaunched`` {task_kind: area}). True if it went."""
    aid = info.task_id
    if agent._area_flown(aid):
        return False
    extra, block = agent._area_cost_of(info, agent._standby())
    if not block or not math.isfinite(extra):
        return False
    if agent.params.relaunch_needs_approval and not agent._approved:
        agent._awaiting.setdefault(aid, agent._now)  # on the ground until the ground station says go
        return False
    new = agent._with_area(info, agent._standby())
    if new is None or agent._departure_held(new):
        return False  # on the ground until the way out is clear; tried again next step
    agent._begin_relaunch(aid)
    agent._log("relaunched", aid, task_kind="area", extra_s=extra, relaunches=agent._relaunches[aid])
    return agent._insert_area_into(info, agent._standby())


def begin_relaunch(agent: Agent, tid: str) -> None:
    """A finished vehicle goes out again for task ``tid``: one relaunch counted, the approval spent
    (one approval, one relaunch), no longer finished, couriering or flying a path of its own, its
    progress at the start of the plan it is about to get (it may still be on the ground this step)."""
    agent._relaunches[tid] += 1
    agent.released.pop(tid, None)  # given back as it landed early, won again: its own task once more
    agent._approved = False
    agent._awaiting.clear()
    agent._awaiting_said = False
    agent._finished = False
    agent._finished_at = None
    agent._courier = None
    agent._away = None
    agent._was_airborne = False
    agent._progress = Progress(0, 0.0)
    agent._fix_t = None
