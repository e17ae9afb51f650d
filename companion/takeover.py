"""Areas taken over (docs/agent.md "Losing a member"): the unfinished lines of a lost member's areas
offered on the market, valued and laid into the plan, trimmed or given back when their member is heard
again, handed on when this vehicle stops early, and yielded to a member that flies its own. Functions
of the :class:`~companion.agent.Agent` they act on (bound as its methods)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from common.dubins import dubins2d_length_batch
from common.lines import Line
from common.messages import TaskInfo
from common.plan import Progress, VehiclePlan, navigation_line
from common.valuation import Bid, make_bid, sampled_path_along_m, unable
from companion.faults import num
from companion.ledger import areas_ahead
from companion.lost import band_block, segment_distances, segments, taken_over_at, unfinished_area_lines

if TYPE_CHECKING:
    from companion.agent import Agent


def plan_done_s(agent: Agent, pid: str) -> dict[str, float]:
    """Task -> when lost ``pid``'s own last broadcast plan would have it done (its last point on the
    task) plus ``lost_after_s``, for the tasks it had still ahead after now. Until then a peer that is
    only cut off (a split mesh) does the task itself and its ``done`` settles the fork when the mesh
    heals; a peer really lost loses the fleet that long at most."""
    ps = agent.neighbour_plans.get(pid)
    after = agent.params.lost_after_s or 0.0
    out: dict[str, float] = {}
    for leg in ps.legs if ps is not None else ():
        if leg.task is not None and leg.t_s + after > agent._now:
            out[leg.task] = max(out.get(leg.task, -math.inf), leg.t_s + after)
    return out


def taken_from(agent: Agent, aid: str) -> str | None:
    """The vehicle whose area task ``aid`` is, if it is a take-over (a survivor put it in the market
    for a member it found lost, not the member's own hand-on), else None."""
    rec, info = agent.auction.record(aid), agent.auction.task(aid)
    if rec is None or info is None or info.area_lines_m is None or info.discovered_by == rec.origin:
        return None
    return rec.origin


def taken_over_at_s(agent: Agent, pid: str) -> float:
    """The latest time another vehicle took over an area of ``pid`` (found it lost) in the market this
    vehicle knows (gossiped multi-hop); ``-inf``: none."""
    return taken_over_at(pid, agent.id, ((agent.auction.record(t), agent.auction.task(t))
                                         for t in agent.auction.known_tasks()))


def give_areas_back(agent: Agent, pid: str, lost_since: float | None = None) -> None:
    """``pid`` is heard again, or is not lost to this vehicle: the areas taken over from it that this
    vehicle holds and has flown no line of (a take-over is locked at its first mapping line) go back
    to it (their chains abandoned, their lines out of the plan, the way in left where the vehicle is)
    if its plan, heard within ``lost_after_s``, still has them ahead: it flies them. Its plan is the
    newer word: the take-over was laid from an older copy of it. One whose way in this vehicle has not
    entered goes back as well when that older copy has it ahead: ``pid``, seeing no lock, has kept
    it (it flies it or has mapped it), and held meanwhile it would price this vehicle's bids. Otherwise
    each waits for ``pid``'s first plan since it was found lost (``lost_since``): back if that plan has
    it ahead, done if it lists it mapped (``PlanSummary.mapped``), else this vehicle flies it. One
    locked (a line flown) is trimmed to what that plan leaves (``_trim_area``)."""
    after = agent.params.lost_after_s or math.inf
    ps = agent.neighbour_plans.get(pid)
    ahead = set(ps.tasks) if ps is not None and agent._now - ps.sent_s < after else set()
    copy_ahead = set(ps.tasks) if ps is not None else set()
    k = agent.plan.normalise(agent._progress).line_index
    for aid in sorted(set(agent._area_held) - agent._completed):
        if agent._taken_from(aid) != pid or aid in agent.preplan.tasks:
            continue
        span = agent._area_span(aid)
        entered = span is not None and k >= span[0]
        if aid not in agent._area_locked and aid not in agent.released and (
                aid in ahead or (not entered and aid in copy_ahead)):
            if agent.auction.give_up(aid, agent._now):
                agent._remove_area(aid)
                agent._log("given_back", aid, to=pid)
        elif lost_since is not None:
            # a plan of pid's sent before this vehicle locked the area cannot be a yield to that lock
            locked_s = agent._locked_s.get(aid, agent._now)
            agent._trim_pending[aid] = (pid, lost_since, min(agent._now, locked_s))


def origin_flies(agent: Agent, aid: str) -> str | None:
    """The origin of area task ``aid`` (its chain's origin; the task's discoverer is a taker: a
    take-over) when it flies the area itself: it is not lost to this vehicle and its plan, heard within
    ``lost_after_s``, has the area ahead. None otherwise, and for this vehicle's own pre-planned areas."""
    rec, info = agent.auction.record(aid), agent.auction.task(aid)
    if rec is None or info is None or info.area_lines_m is None:
        return None
    pid = rec.origin
    ps = agent.neighbour_plans.get(pid)
    after = agent.params.lost_after_s or math.inf
    if (pid == agent.id or info.discovered_by == pid or pid in agent.lost_peers or ps is None
            or agent._now - ps.sent_s >= after or aid not in ps.tasks or aid in agent.preplan.tasks):
        return None
    return pid


def give_back_to_flying_origins(agent: Agent) -> None:
    """An area taken over from a peer that flies it itself (:func:`origin_flies`) goes back to it if
    this vehicle has not entered it (``given_back``). Who took it over need not be who holds it when
    the origin is heard again (it may have changed hands while the origin was away), so this is judged
    on every step, not only when a lost peer rejoins; one won and not yet laid is judged before it is
    (:func:`companion.relaunch.settle_held`): a finished vehicle is not sent out for it."""
    for aid in sorted(set(agent._area_held) - agent._area_locked - agent._completed - agent._area_started):
        rec = agent.auction.record(aid)
        if rec is None or rec.holder != agent.id or aid in agent.released:
            continue
        pid = origin_flies(agent, aid)
        if pid is not None and agent.auction.give_up(aid, agent._now):
            agent._remove_area(aid)
            agent._log("given_back", aid, to=pid)


def area_task(agent: Agent, aid: str, band: Sequence[tuple[float, float, float, float]], swath_m: float,
               speed_m_s: float) -> TaskInfo | None:
    area = agent.areas.get(aid)
    if area is None or not band:
        return None
    length = sum(math.hypot(x1 - x0, y1 - y0) for x0, y0, x1, y1 in band)
    x0, y0 = band[0][0], band[0][1]
    return TaskInfo(aid, (float(x0), float(y0), float(area.altitude_m)), frozenset(area.sensors), 1.0,
                    length / max(speed_m_s, 1e-6), agent.id, agent._now,
                    area_lines_m=tuple(float(v) for seg in band for v in seg),
                    area_swath_m=float(swath_m))


def take_areas(agent: Agent, pid: str, untaken_only: bool = False) -> None:
    """Put what lost ``pid`` left of its areas in the market, held by this vehicle at its bid
    (``untaken_only``: only areas of which the market has no chain at all)."""
    peer = agent.peers.get(pid)
    if peer is None or peer.preplan is None or not agent.areas:
        return
    summary = agent._newest_copy(pid)  # its own or one relayed: the newest word of what it left
    if summary is None and math.isfinite(agent._taken_over_at(pid)):
        return  # never heard its plan: a survivor that had it put what it left in the market
    # its last state, if heard after that plan, says how far along it it got
    left = unfinished_area_lines(peer.preplan, summary, agent.areas, agent.neighbours.get(pid))
    for aid, band in left.items():
        if untaken_only and agent.auction.chains(aid):
            continue
        info = agent._area_task(aid, band, peer.vehicle.swath_width_m, peer.vehicle.speed_m_s)
        if info is not None and agent.auction.take_over_area(info, pid, agent._now):
            agent._log("area_taken_over", aid, origin=pid, lines=len(band))


def hand_areas_on(agent: Agent, ahead: set[str], reason: str) -> set[str]:
    """The vehicle stops early (landing, recall): the lines it has not flown of each area ahead go
    to the market, held by it at ``+inf`` (``released``), so any able vehicle's claim takes them."""
    handed: set[str] = set()
    if not agent.areas:
        return handed
    k = agent.plan.normalise(agent._progress).line_index
    for aid in sorted(ahead):
        if agent.auction.chains(aid):
            continue
        band = [(ln.start_m[0], ln.start_m[1], ln.end_m[0], ln.end_m[1])
                for ln in agent.plan.lines[k + 1:] if ln.kind == "mapping" and ln.task == aid]
        info = agent._area_task(aid, band, agent.vehicle.swath_width_m, agent.vehicle.speed_m_s)
        if info is None:
            continue
        agent.released[aid] = reason
        agent.auction.on_discover(info, agent._now)
        agent._area_held.pop(aid, None)
        handed.add(aid)
        agent._log("released", aid, reason=reason, task_kind="area", lines=len(band))
    return handed


def flew_own_area(agent: Agent, aid: str) -> bool:
    """Area ``aid`` is one of this vehicle's pre-planned areas and it has flown all of its lines (it
    started it, and nothing of it is ahead, handed on or abandoned): an area task of it (taken over
    while this vehicle was thought lost, from what it had broadcast before) asks for ground it mapped."""
    gone = (agent._area_held, agent.handed_over, agent.abandoned_areas, agent.released)
    return (aid in agent.preplan.tasks and aid in agent._area_started and not any(aid in g for g in gone)
            and aid not in areas_ahead(agent.plan, agent._progress))


def member_band(agent: Agent, task: TaskInfo) -> tuple[tuple[float, float, float, float], ...]:
    """The lines of area task ``task`` still to fly: its lines, less those this vehicle's own newest
    word from the member it was taken over from (its plan copy, and a later state:
    :func:`companion.lost.unfinished_area_lines`) shows flown. The taker laid the task from its own
    copy, which may be older: a survivor that heard the member later knows more of what it mapped.
    Its lines as they are for any other task, without a plan copy of the member, or with one sent
    after the take-over was made (the member may have heard of it and left the area to it: a plan
    without the area then says nothing of what it flew; the rules for a member heard again judge it).
    None at all when that copy, whenever it was sent, lists the area ``mapped``
    (``PlanSummary.mapped``): the member's own word that it flew every line of it itself."""
    band = segments(task.area_lines_m)
    origin = agent._taken_from(task.task_id)
    if origin is None or origin == agent.id:
        return band
    peer, summary = agent.peers.get(origin), agent._newest_copy(origin)
    if summary is not None and task.task_id in (summary.mapped or ()):
        return ()  # the member's own word, whenever it was sent: it mapped every line of it itself
    if (not band or peer is None or peer.preplan is None or summary is None or task.task_id not in agent.areas
            or summary.sent_s >= task.discovered_at_s):
        return band
    left = unfinished_area_lines(peer.preplan, summary, agent.areas, agent.neighbours.get(origin)
                                 ).get(task.task_id, ())
    if not left:
        return ()
    segs = np.array(band, dtype=float).reshape(-1, 4)
    mids = 0.5 * (segs[:, :2] + segs[:, 2:])
    ahead = segment_distances(mids, np.array(left, dtype=float).reshape(-1, 4)) <= MEMBER_LINE_M
    return tuple(seg for seg, k in zip(band, ahead, strict=True) if k)


MEMBER_LINE_M = 1.0  # a task's line this close to a line the member had still ahead is that line


def member_flew_area(agent: Agent, aid: str) -> bool:
    """Area task ``aid`` is a take-over whose every line this vehicle's newest word from its member
    shows flown (:func:`member_band`): the member mapped it (before it was lost, or since: it says so)."""
    info = agent.auction.task(aid)
    return (info is not None and info.area_lines_m is not None and agent._taken_from(aid) is not None
            and bool(segments(info.area_lines_m)) and not member_band(agent, info))


def area_flown(agent: Agent, aid: str) -> bool:
    """Area task ``aid`` asks for ground already mapped: this vehicle's own (:func:`flew_own_area`) or
    its member's before it was lost (:func:`member_flew_area`)."""
    return agent._flew_own_area(aid) or member_flew_area(agent, aid)


def area_cost_of(agent: Agent, task: TaskInfo, base: VehiclePlan | None = None
                  ) -> tuple[float, tuple[Line, ...]]:
    """``(E in s, block)``: the area task's lines for this airframe flown before the way home of
    ``base`` (the plan; a finished vehicle: its standby plan, ``home -> lines -> home``)."""
    plan = agent.plan if base is None else base
    n = len(plan.lines)
    hit = agent._area_cost.get(task.task_id)
    if hit is not None and hit[0] is plan and hit[1] == n:
        return hit[2], hit[3]
    area = agent.areas[task.task_id]
    home = plan.lines[-1]
    q0 = plan.line_start_pose(n - 1)
    block = band_block(area, agent.vehicle, member_band(agent, task), task.area_swath_m or 0.0, q0)
    extra = math.inf
    if block:
        first, last = block[0], block[-1]
        a = [[q0.x_m, q0.y_m, q0.heading_rad], [last.end_m[0], last.end_m[1], last.end_heading_rad]]
        b = [[first.start_m[0], first.start_m[1], first.start_heading_rad],
             [home.end_m[0], home.end_m[1], home.end_heading_rad]]
        legs = dubins2d_length_batch(np.array(a), np.array(b), agent.vehicle.turn_radius_m)
        extra_m = float(legs.sum()) + sum(ln.length_m for ln in block) - home.length_m
        extra = max(extra_m, 0.0) / plan.speed_m_s
    agent._area_cost[task.task_id] = (plan, n, extra, block)
    return extra, block


def area_valuation(agent: Agent, task: TaskInfo) -> Bid:
    """An area task's bid: the plan's time with the task's lines flown before the way home."""
    aid = task.task_id
    barred = agent._barred(aid)
    if barred is not None:
        return unable(barred)
    plan_s = agent.flown_s + agent.plan.remaining_time_s(agent._progress)
    area = agent.areas.get(aid)
    if area is None or not area.mappable_by(agent.vehicle):
        return unable("sensor")
    own = aid in areas_ahead(agent.plan, agent._progress) and aid not in agent.released
    if agent._area_flown(aid):
        return Bid(0.0, None, 0.0, plan_s)  # mapped already, by itself or its member: nothing to fly
    if aid in agent._area_held or (own and aid not in agent.handed_over):
        e = agent._area_held.get(aid, 0.0)  # its own lines still ahead: it holds what it flies anyway
        return make_bid(e, plan_s - e, len(agent.plan.lines) - 1, agent.vehicle, agent._vparams,
                        ground_s=agent.ground_s)
    owner = agent._taken_from(aid)
    if owner is not None and owner != agent.id and owner in agent.peers and owner not in agent.lost_peers:
        return unable("owner_alive", plan_s)  # taken over from a member this vehicle still counts on
    if agent._finished and agent.paused is None and not (agent._recalled or agent._relaunch_blocked()):
        extra, _ = agent._area_cost_of(task, agent._standby())  # sent out again: home -> lines -> home
        return make_bid(extra, agent.flown_s, 0, agent.vehicle, agent._vparams, ground_s=agent.ground_s)
    if agent._finished or agent.paused is not None:
        return unable("finished")
    if agent.plan.normalise(agent._progress).line_index >= len(agent.plan.lines) - 1:
        return unable("behind", plan_s)
    extra, _ = agent._area_cost_of(task)
    return make_bid(extra, plan_s, len(agent.plan.lines) - 1, agent.vehicle, agent._vparams,
                    ground_s=agent.ground_s)


def insert_area(agent: Agent, info: TaskInfo) -> bool:
    """Fly a won area task's lines (this airframe's, :func:`companion.lost.band_block`) before the
    way home: event ``inserted`` {kind: area}. Released if it cannot be laid. Not flown while it
    would take the plan past the endurance (several won at once): held at ``+inf``, others claim it."""
    bid = agent._area_valuation(info)
    if not math.isfinite(bid.value_s) and bid.reason == "endurance":
        return False
    return agent._insert_area_into(info, agent.plan)


def insert_area_into(agent: Agent, info: TaskInfo, plan: VehiclePlan) -> bool:
    """:meth:`_insert_area` before the way home of ``plan`` (the plan, or the standby plan)."""
    aid = info.task_id
    n = len(plan.lines)
    behind = plan is agent.plan and plan.normalise(agent._progress).line_index >= n - 1
    if aid not in agent.areas or behind:
        return agent._release(aid, "plan_error")
    new = agent._with_area(info, plan)
    if new is None:
        return agent._release(aid, "plan_error")
    extra, block = agent._area_cost_of(info, plan)
    before = plan.flight_time_s
    agent._set_plan(new)
    agent._area_held[aid] = extra
    agent._order[aid] = max(agent._order.values(), default=0) + 1
    agent._log("inserted", aid, task_kind="area", lines=len(block), bid_s=num(agent.auction.price(aid)),
              extra_s=extra, added_s=agent.plan.flight_time_s - before)
    return True


def with_area(agent: Agent, info: TaskInfo, plan: VehiclePlan) -> VehiclePlan | None:
    """``plan`` with area task ``info``'s lines for this airframe flown before its way home (None if
    they cannot be laid)."""
    extra, block = agent._area_cost_of(info, plan)
    if not block or not math.isfinite(extra):
        return None
    n, step = len(plan.lines), agent.params.step_m
    home = plan.lines[-1]
    q0 = plan.line_start_pose(n - 1)
    first, last = block[0], block[-1]
    lines = (*plan.lines[:n - 1],
             navigation_line(q0, (*first.start_m, first.start_heading_rad, 0.0), agent.vehicle,
                             info.task_id, step),
             *block,
             navigation_line((*last.end_m, last.end_heading_rad, 0.0),
                             (*home.end_m, home.end_heading_rad, 0.0), agent.vehicle, home.task, step))
    pitch = (*plan.start_pitch_rad[:n - 1], q0.pitch_rad, *(0.0,) * (len(block) + 1))
    return VehiclePlan(plan.vehicle_id, lines, plan.speed_m_s, plan.point_tasks, pitch)


def area_span(agent: Agent, aid: str) -> tuple[int, int] | None:
    """First and last index of the plan's lines of area ``aid`` (its way in included)."""
    idx = [i for i, ln in enumerate(agent.plan.lines) if ln.task == aid]
    return (idx[0], idx[-1]) if idx else None


def cut_area(agent: Agent, aid: str) -> bool:
    """Take the lines of area ``aid`` not yet entered out of the plan, one navigation leg joining
    what was before them to the end of the leg after them. A vehicle on its way into the area (the
    area's first line, a navigation leg) leaves that way where it is: the leg starts from there. False
    if nothing could be cut."""
    span = agent._area_span(aid)
    if span is None:
        return False
    i0, i1 = span
    p = agent.plan.normalise(agent._progress)
    k = p.line_index
    on_way_in = k == i0 and agent.plan.lines[i0].kind == "navigation"
    start = i0 if on_way_in else max(i0, k + 1)
    if start > i1 or i1 + 1 >= len(agent.plan.lines):
        return False
    out = agent.plan.lines[i1 + 1]
    if out.kind != "navigation" or holds_point_task(agent.plan, start, i1 + 1):
        return False
    sp = agent.plan.start_pitch_rad
    head: tuple[Line, ...] = ()
    if on_way_in:  # the way in is kept as far as it is flown; the new leg starts where the vehicle is
        here = agent.plan.position_at(p)
        head = (head_of_line(agent.plan.lines[i0], p.along_m, here),)
        q0: tuple[float, ...] = tuple(here)
    else:
        prev = agent.plan.lines[start - 1]
        q0 = (*prev.end_m, prev.end_heading_rad, 0.0)
    leg = navigation_line(q0, (*out.end_m, out.end_heading_rad, 0.0), agent.vehicle, out.task,
                          agent.params.step_m)
    lines = (*agent.plan.lines[:start], *head, leg, *agent.plan.lines[i1 + 2:])
    pitch = (*sp[:start], *sp[start:start + len(head)], q0[4] if on_way_in else 0.0, *sp[i1 + 2:])
    agent._set_plan(VehiclePlan(agent.plan.vehicle_id, lines, agent.plan.speed_m_s, agent.plan.point_tasks,
                               pitch))
    if on_way_in:
        agent._progress = Progress(start + 1, 0.0)
    return True


def head_of_line(line: Line, along_m: float, here: Sequence[float]) -> Line:
    """The first ``along_m`` metres of ``line``, ending at ``here`` (x, y, z, heading, ...): what of it
    was flown (its sampled path kept)."""
    pts = None
    sampled = sampled_path_along_m(line)
    if sampled is not None:
        path, s = sampled
        pts = np.vstack([path[s < along_m - 1e-6], np.asarray(here[:3], dtype=float)[None, :]])
        if len(pts) < 2:
            pts = None
    xyz = (float(here[0]), float(here[1]), float(here[2]))
    return Line(line.kind, line.task, line.start_m, xyz, line.start_heading_rad, float(here[3]), pts,
                max(min(along_m, line.length_m), 0.0))


def holds_point_task(plan: VehiclePlan, start: int, stop: int) -> bool:
    """Some line of ``plan.lines[start:stop]`` is a key target's (a point task inserted between an
    area's lines): splicing that stretch out would drop the target's orbit, so it is not cut."""
    return any(ln.task in plan.point_tasks for ln in plan.lines[start:stop])


def trim_area(
    agent: Agent, aid: str, band: Sequence[tuple[float, float, float, float]], swath_m: float,
    done: bool = False,
) -> bool:
    """Lay what is left ahead of area task ``aid`` again over the strips ``band`` (of a vehicle with
    swath ``swath_m``) less those this vehicle has flown of it: the member it was taken over from is
    heard again and has flown the rest meanwhile (a split mesh). Kept only if it is shorter."""
    span, area = agent._area_span(aid), agent.areas.get(aid)
    if span is None or area is None:
        return False
    i0, i1 = span
    k = agent.plan.normalise(agent._progress).line_index
    start = max(i0, k + 1)
    if start > i1 or i1 + 1 >= len(agent.plan.lines) or agent.plan.lines[i1 + 1].kind != "navigation" \
            or holds_point_task(agent.plan, start, i1 + 1):
        return False
    flown = [(ln.start_m[0], ln.start_m[1], ln.end_m[0], ln.end_m[1])
             for ln in agent.plan.lines[i0:start] if ln.kind == "mapping"]
    if flown:  # its own strips flown already are not flown again
        mids = np.array([[0.5 * (a + c), 0.5 * (b + d)] for a, b, c, d in band]).reshape(-1, 2)
        near = segment_distances(mids, np.array(flown, dtype=float)) <= 0.5 * agent.vehicle.swath_width_m
        band = [seg for seg, n in zip(band, near, strict=True) if not n]
    prev, out = agent.plan.lines[start - 1], agent.plan.lines[i1 + 1]
    step = agent.params.step_m
    q0 = (*prev.end_m, prev.end_heading_rad, 0.0)
    q1 = (*out.end_m, out.end_heading_rad, 0.0)
    block = band_block(area, agent.vehicle, band, swath_m, prev.end_m) if band else ()
    if block:
        a, b = block[0], block[-1]
        new: tuple[Line, ...] = (
            navigation_line(q0, (*a.start_m, a.start_heading_rad, 0.0), agent.vehicle, aid, step), *block,
            navigation_line((*b.end_m, b.end_heading_rad, 0.0), q1, agent.vehicle, out.task, step))
    else:
        new = (navigation_line(q0, q1, agent.vehicle, out.task, step),)
    if sum(ln.length_m for ln in new) >= sum(ln.length_m for ln in agent.plan.lines[start:i1 + 2]) - 1.0:
        return False
    lines = (*agent.plan.lines[:start], *new, *agent.plan.lines[i1 + 2:])
    sp = agent.plan.start_pitch_rad
    pitch = (*sp[:start], *(0.0,) * len(new), *sp[i1 + 2:])
    before = agent.plan.flight_time_s
    agent._set_plan(VehiclePlan(agent.plan.vehicle_id, lines, agent.plan.speed_m_s, agent.plan.point_tasks,
                               pitch))
    agent._log("trimmed", aid, lines=len([ln for ln in block if ln.kind == "mapping"]),
              saved_s=before - agent.plan.flight_time_s)
    if done and not block:
        # its owner says it mapped it all (``PlanSummary.mapped``): the task is done; not entered yet
        # (a relaunch for a member that was not lost) with nothing but the way home ahead, that way
        # is flown from here, not by the area
        agent.auction.complete(aid, agent._now)
        agent._completed.add(aid)
        agent._urgent = True
        rec = agent.auction.record(aid)
        agent._log("mapped_area", aid, by=None if rec is None else rec.origin)
        if k <= i0:  # once nothing but navigation is ahead (a key target held may leave it later)
            agent._home_when_clear = True
    return True


def remove_area(agent: Agent, aid: str) -> None:
    """An area task no longer held (granted to a better bidder before it was entered) leaves the plan."""
    agent._area_held.pop(aid, None)
    if aid not in agent._area_locked and agent._cut_area(aid):
        agent._log("removed", aid, task_kind="area")


def yield_areas(agent: Agent) -> None:
    """A pre-planned area another vehicle has started or finished (it took it over while it could not
    hear this one, from what this one had broadcast): its lines not yet entered leave the plan
    (``handed_over``). One taken over and not started goes back to this vehicle as soon as the taker
    hears it (:meth:`_give_areas_back`), so it is kept meanwhile."""
    for aid in sorted(areas_ahead(agent.plan, agent._progress) - set(agent._area_held)
                      - set(agent.handed_over)):
        rec = agent.auction.record(aid)
        if rec is None or rec.holder in (None, agent.id) or rec.status not in ("locked", "done"):
            continue
        agent.handed_over[aid] = rec.holder
        cut = agent._cut_area(aid)
        agent._log("handed_over", aid, to=rec.holder, cut=cut)


def execute_areas(agent: Agent) -> None:
    """An area task is locked once its way in is entered and complete once its lines are flown. A
    take-over (made on a "lost" verdict) is locked only once its first mapping line is entered: until
    then it goes back to its member if that member is heard again (:func:`give_areas_back`,
    :func:`give_back_to_flying_origins`), and the member, seeing no lock, flies it itself."""
    k = agent.plan.normalise(agent._progress).line_index
    for aid in sorted(set(agent._area_held) - agent._completed):
        span = agent._area_span(aid)
        if span is None:
            continue
        lock_at = span[0]
        if agent._taken_from(aid) is not None:
            lock_at = next((i for i in range(span[0], span[1] + 1)
                            if agent.plan.lines[i].kind == "mapping"), span[0])
        if aid not in agent._area_locked and k >= lock_at:
            if not agent.auction.lock(aid, agent._now):
                agent._log("lock_failed", aid, holder=agent.auction.holder(aid))
                agent._remove_area(aid)
                continue
            agent._area_locked.add(aid)
            agent._locked_s[aid] = agent._now
            agent._urgent = True
            agent._log("locked", aid, task_kind="area")
        if aid in agent._area_locked and k > span[1]:
            agent.auction.complete(aid, agent._now)
            agent._completed.add(aid)
            agent._urgent = True
            agent._log("mapped_area", aid)
