"""Radio islands (docs/agent.md "Radio islands"): a newly found key target left to its designated
sweeper out of reach, and the courier flight of a finished vehicle holding tasks it cannot fly to the
radio reach of an able vehicle's home. Functions of the :class:`~companion.agent.Agent` they act on
(bound as its methods)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from common.agent_io import Command, FollowPath, OwnState, ReturnHome
from common.errors import PlanError
from common.lines import Line
from common.messages import TaskInfo
from common.plan import Progress, VehiclePlan, navigation_line
from common.types import Vec3
from companion.correction import loiter_line
from companion.fleet import Sweep, able_peers, designated_sweeper, first_sweep, rendezvous_point
from companion.safe_orbits import orbit_altitudes

if TYPE_CHECKING:
    from companion.agent import Agent


@dataclass(frozen=True)
class Courier:
    peer: str
    until_s: float  # turn home at this time if nothing was handed over
    tasks: frozenset[str] = frozenset()  # what it carries: back once none of them is held any more


@dataclass
class Away:
    """What a finished, airborne vehicle flies as a path (a courier's leg out, a corrected flight
    home), tracked like the mission plan so the correction can keep judging it."""

    plan: VehiclePlan
    progress: Progress
    home: bool  # it ends above home (the vehicle lands there)


def defer(agent: Agent, info: TaskInfo) -> bool:
    """Leave a newly found target to its designated sweeper if that is another vehicle this one
    cannot hear (companion.fleet); True if left. The sweeper is the first able vehicle to pass within
    ``sweep_reach_frac`` of its ``R^p`` of the target in its pre-plan: on its area lines; or, with
    ``sweep_transit``, on its area lines or its navigation legs between tasks, when that first pass
    is by now (fleet time past its pre-plan time: it has been there, found the target and traded it
    in its own island) and not this vehicle (the first to pass never leaves a target to another)."""
    if not (agent.params.defer_to_sweeper and agent.peers):
        return False
    vehicles = {pid: p.vehicle for pid, p in agent.peers.items() if pid not in agent.lost_peers}
    vehicles[agent.id] = agent.vehicle
    frac = agent.params.sweep_reach_frac
    sweeps = {pid: sw for pid, sw in agent._sweeps.items() if pid not in agent.lost_peers}
    who = designated_sweeper(info, info.position_m, vehicles, sweeps, frac)
    if agent._transit_sweeps:
        transit = {pid: sw for pid, sw in agent._transit_sweeps.items() if pid not in agent.lost_peers}
        first = first_sweep(info, info.position_m, vehicles, transit, frac)
        if first is not None and first[1] == agent.id:
            return False
        if first is not None and first[1] != who and first[0] <= agent._now:
            who = first[1]
    if who is None or who == agent.id or agent.in_contact(who):
        return False
    agent.deferred[info.task_id] = who
    agent._deferred_info[info.task_id] = info
    agent._log("deferred", info.task_id, to=who)
    return True


def passes_ahead(agent: Agent, who: str, info: TaskInfo, since_s: float = -math.inf) -> bool:
    """Whether ``who``'s plan as it last broadcast it (``PlanSummary.legs``, its remaining waypoints)
    passes within ``sweep_reach_frac`` of its ``R^p`` of the target; True when no plan of it sent at or
    after ``since_s`` was heard (nothing says it will not; a plan is re-sent every ``plan_period_s``)."""
    ps = agent.neighbour_plans.get(who)
    peer = agent.peers.get(who)
    if ps is None or peer is None or ps.sent_s < since_s:
        return True
    if not ps.legs:
        return False
    pts = np.array([leg.position_m for leg in ps.legs], dtype=float).reshape(-1, 3)
    if len(pts) == 1:
        pts = np.vstack([pts, pts])
    sweep = Sweep(pts[:-1], pts[1:], np.zeros(len(pts) - 1), 1.0)
    reach = agent.params.sweep_reach_frac * peer.vehicle.sensing_range_m
    return sweep.first_pass_s(info.position_m, reach) is not None


def recheck_deferred(agent: Agent) -> None:
    """A target left to its sweeper that the market has meanwhile learnt (the sweeper, or anyone,
    announced it) is no longer left: the market holds it. One the market still does not know once the
    sweeper has been in reach for ``sweeper_heard_s`` (long enough for its gossip, which carries
    every task it knows, to have come in) and whose plan, as it broadcast it since, no longer passes
    the target (within ``sweep_reach_frac`` of its ``R^p``) goes on the market (event ``undeferred``,
    ``heard``): the sweeper flew past without finding it, or its way was laid elsewhere in flight."""
    if not agent.deferred:
        return
    known = set(agent.auction.known_tasks())
    for tid, who in sorted(agent.deferred.items()):
        if tid in known:
            del agent.deferred[tid]
            agent._deferred_heard.pop(tid, None)
            continue
        if not agent.in_contact(who):
            agent._deferred_heard.pop(tid, None)
            continue
        since = agent._deferred_heard.setdefault(tid, agent._now)
        if agent._now - since < agent.params.sweeper_heard_s or passes_ahead(
                agent, who, agent._deferred_info[tid], since):
            continue
        del agent.deferred[tid]
        agent._deferred_heard.pop(tid, None)
        agent.auction.on_discover(agent._deferred_info[tid], agent._now)
        agent._urgent = True
        agent._log("undeferred", tid, heard=who)


def stuck(agent: Agent) -> list[TaskInfo]:
    """Held tasks a finished vehicle cannot fly itself (no sensor, too little endurance, or given
    back: a released task stays held at ``+inf`` until an able vehicle claims it, and only its
    holder can grant it, so it is as stuck as any other while no able vehicle hears it)."""
    out = []
    for tid in agent.auction.held_tasks():
        info = agent.auction.task(tid)
        if (info is None or info.optional or tid in agent._completed or tid in agent.unmeasurable
                or agent.auction.status(tid) != "open"):
            continue
        if not agent._standby_valuation(info).able:
            out.append(info)
    return out


def courier_peers(agent: Agent, stuck: Sequence[TaskInfo]) -> dict[str, set[str]]:
    """Able peer -> the stuck tasks a courier flight to it would carry: a peer carrying one of a
    task's sensors, not seen unable to fly it (holding it at ``+inf``), with a safe orbit of it at an
    altitude it flies (against the obstacles known here), and not in contact: a peer in contact
    hears the task held at ``+inf`` and claims it if it can (the market hands it over), so one in
    contact that has not claimed it cannot fly it now."""
    out: dict[str, set[str]] = {}
    for info in stuck:
        unable = agent.auction.unable_holders(info.task_id)
        for p in able_peers(info, agent.peers.values()):
            pid = p.vehicle.id
            if pid in unable or agent.in_contact(pid):
                continue
            zs = orbit_altitudes(p.vehicle, p.preplan)
            if (agent.known_obstacles or agent.no_fly_zones) and not agent._could_orbit(p.vehicle, zs, info):
                continue
            out.setdefault(pid, set()).add(info.task_id)
    return out


def courier_step(agent: Agent, own: OwnState) -> list[Command]:
    """A finished vehicle holding tasks it cannot fly, out of reach of every able vehicle, flies to
    the radio reach of the nearest able vehicle's home and circles there until they are handed
    over (docs/agent.md, "Radio islands")."""
    stuck = agent._stuck()
    c = agent._courier
    if c is not None:
        handed = not {i.task_id for i in stuck} & c.tasks
        if handed or agent._now >= c.until_s:
            agent._courier = None
            agent._away = None
            agent._log("courier_back", c.peer, handed_over=handed)
            return [ReturnHome()]
        return []
    if not stuck or agent._recalled or agent._finished_at is None:
        return []
    if agent._now - agent._finished_at < agent.params.courier_wait_s:
        return []
    if any(agent.auction.claimed(i.task_id, agent._now) for i in stuck):
        return []  # an able vehicle in reach has claimed: the market is handing it over
    able = agent._courier_peers(stuck)
    v = agent.vehicle
    here: Vec3 = own.position_m if own.airborne else v.start_m
    heading = own.heading_rad if own.airborne else v.start_heading_rad
    options = sorted(
        (math.dist(here[:2], agent.peers[pid].vehicle.start_m[:2]), pid) for pid in able
        if pid not in agent._courier_tried
    )
    for _, pid in options:
        peer = agent.peers[pid].vehicle
        agent._courier_tried.add(pid)
        reach = agent.params.courier_reach_frac * min(v.comm_range_m, peer.comm_range_m)
        dest = rendezvous_point(here, peer.start_m, reach, v.start_m[2])
        if dest is None:
            continue  # already within its home's reach: it is away; nothing to fly to
        towards = math.atan2(peer.start_m[1] - dest[1], peer.start_m[0] - dest[0])
        try:
            line = navigation_line((*here, heading, 0.0), (*dest, towards, 0.0), v, None,
                                   agent.params.step_m)
        except (PlanError, ValueError) as exc:
            agent._log("courier_failed", pid, error=str(exc))
            continue
        if agent._departure_held(VehiclePlan(agent.id, (line,), v.speed_m_s)):
            agent._courier_tried.discard(pid)  # a take-off from the ground waits for the way out
            return []
        out_s = line.length_m / v.speed_m_s
        back_s = (1.2 * math.dist(dest, v.start_m) + 2.0 * math.pi * v.turn_radius_m) / v.speed_m_s
        left_s = v.endurance_s - agent.airborne_s - agent.params.endurance_margin_s - out_s - back_s
        loiter_s = min(agent.params.courier_loiter_s, left_s)
        if loiter_s <= 0.0:
            agent._log("courier_unable", pid, reason="endurance", left_s=left_s)
            continue
        agent._courier = Courier(pid, agent._now + out_s + loiter_s, frozenset(able[pid]))
        lines = (line, loiter(agent, line.end_m, line.end_heading_rad, loiter_s))
        agent._away = Away(VehiclePlan(agent.id, lines, v.speed_m_s), Progress(0, 0.0), home=False)
        agent.revision += 1
        agent._last_plan_s = -math.inf  # neighbours hear of the flight out at once
        agent._log("courier_out", pid, tasks=sorted(able[pid]), to_m=list(dest),
                  loiter_s=loiter_s)
        return [FollowPath(lines, agent.revision)]
    return []


def loiter(agent: Agent, start_m: Sequence[float], heading_rad: float, hold_s: float) -> Line:
    """A hold of ``hold_s`` (at most ``plan_horizon_s``: a longer one is laid again when flown,
    :func:`hold_here`, so an upload stays small) and one lap more, flown as a path
    (``correction.loiter_line``): a circle of ``turn_radius_factor`` turn radii, so what the vehicle
    flies while it waits is what it broadcasts, and is corrected like any flight."""
    v = agent.vehicle
    radius = agent.corrector.params.turn_radius_factor * v.turn_radius_m
    hold_s = min(max(hold_s, 0.0), agent.params.plan_horizon_s)
    return loiter_line(start_m, heading_rad, radius, hold_s * v.speed_m_s + 2.0 * math.pi * radius)


def hold_here(agent: Agent, own: OwnState, until_s: float) -> list[Command]:
    """Hold from where the vehicle is until ``until_s`` on a loiter path (:func:`loiter`)."""
    line = loiter(agent, own.position_m, own.heading_rad, until_s - agent._now)
    agent._away = Away(VehiclePlan(agent.id, (line,), agent.vehicle.speed_m_s), Progress(0, 0.0), home=False)
    agent.revision += 1
    agent._last_plan_s = -math.inf  # publish the hold this step
    return [FollowPath((line,), agent.revision)]
