"""The trajectory correction as the agent applies it (docs/agent.md "The step", 6): an area laid
again round the obstacles known on the way to it (:mod:`companion.relayout`), the joint correction
(:mod:`companion.correction`) of the plan or of a finished vehicle's own path, ring surveys started for
what a detour leaves unmapped (:mod:`companion.rings`), orbits a replacement cut short inserted again,
and a relaunch held while a neighbour crosses its departure. Functions of the
:class:`~companion.agent.Agent` they act on (bound as its methods)."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
import shapely

from common.agent_io import Command, FollowPath, Observations, OwnState, ReturnHome
from common.coverage import polygon_distance_m
from common.errors import GeometryError, PlanError
from common.keepout import KeepOut, direct_samples, route
from common.messages import TaskInfo
from common.plan import Progress, VehiclePlan, current_pose, locate_offset, replace_area_lines, route_round
from common.safety import ObstacleSet
from common.types import Area
from common.valuation import make_bid
from companion.agent_params import LOCATE_BEHIND_M
from companion.correction import departure_conflict, flight_plan
from companion.courier import Away
from companion.faults import finite
from companion.ledger import ledger_reason
from companion.relayout import area_block, best_layout, unsafe_length_m
from companion.rings import ring_task
from companion.skipped import clear_lines, skipped_lines, with_lines_before_home

if TYPE_CHECKING:
    from companion.agent import Agent


ORBIT_DONE_FRAC = 0.95
# after a flight home round the keep-out is refused (no better than the autopilot's return), the next
# try waits this long unless the keep-out changes: the search is costly and one second's move
# seldom opens a way the last one lacked
HOME_RETRY_S = 10.0
"""The fraction of an orbit's length that, flown, is its measurement (the run report counts 95 % of the
circle): an orbit left behind earlier is flown again (``AgentParams.max_orbit_reflies``)."""


def correct_trajectory(agent: Agent, now: float, observations: Observations) -> list[Command]:
    """Joint trajectory correction (Alg. 2, :mod:`companion.correction`; off with
    ``AgentParams(correction=False)``).

    The plan ahead is judged against ``known_obstacles`` and, time-aligned, against
    ``neighbour_plans``; while it is unsafe the plan is replaced every step by the optimiser's safe
    sequence, a Dubins path and the plan from the re-join point, and once a re-join is safe by the
    optimiser's first step, the Dubins path and the plan. Each replacement is flown as a new
    ``FollowPath`` (revision + 1) and published (``PlanSummary``) at once, so neighbours see it.
    """
    if not agent.params.correction or agent.holding or not finite(observations.own.position_m):
        return []
    relaid = agent._relayout()
    cmds: list[Command] = [] if relaid is None else [relaid]
    agent.corrector.optional_tasks = frozenset(t for t in agent.plan.point_tasks if agent._optional(t))
    try:
        out = agent.corrector.step(now, observations.own, agent.plan, agent._progress,
                                  list(agent.known_obstacles.values()), agent.neighbours,
                                  agent.neighbour_plans)
    except (PlanError, ValueError) as exc:  # a geometry it cannot lay: keep the plan, say so
        agent.stats.plan_errors += 1
        agent._log("correction_error", agent.id, error=f"{type(exc).__name__}: {exc}")
        return cmds
    for kind, ident, data in out.events:
        agent._log(kind, ident, **data)
        if kind == "correction_started":
            agent._correcting_for = ident
        if kind == "detour":
            agent._start_ring(ident, data.get("uncovered_mapping_m"), data.get("task"))
        elif kind == "correction_gave_up":
            agent._start_ring(ident, data.get("skipped_mapping_m"), data.get("task"))
        elif kind == "correction_done":
            agent._start_ring(str(data.get("cause")), data.get("skipped_mapping_m"), data.get("task"))
    if out.plan is None:
        return cmds
    # an area the replacement leaves out is abandoned for what the correction avoids: a keep-out,
    # or (a neighbour) a stretch of its lines skipped to keep the separation
    cause = agent._correcting_for
    why = "skipped_line" if cause is not None and cause in agent.peers else "keep_out"
    return [agent._fly(out.plan, out.progress, why, refly_lines=True)]


def departure_held(agent: Agent, plan: VehiclePlan) -> bool:
    """A relaunch from the ground waits while a neighbour's predicted track crosses its departure
    (:func:`companion.correction.departure_conflict`; event ``relaunch_held`` once per neighbour
    waited for): airborne, it could give way; on the ground it cannot."""
    own = agent._own
    if not agent.params.correction or own is None or own.airborne:
        return False
    hit = departure_conflict(agent.vehicle, plan, agent._now, agent.neighbours, agent.neighbour_plans,
                             agent.params.correction_params)
    if hit is None:
        agent._held_for = None
        return False
    if hit[0] != agent._held_for:
        agent._held_for = hit[0]
        agent._log("relaunch_held", hit[0], in_s=hit[1])
    return True


def correct_away(agent: Agent, now: float, observations: Observations) -> list[Command]:
    """The correction of a finished, airborne vehicle's flight (docs/safety.md "After the mission"):
    a courier's leg out, or the flight home, which is the autopilot's return-to-launch predicted by
    :meth:`_return_legs` until a correction replaces it by a path (flown as a ``FollowPath`` that
    ends above home, where the vehicle lands). Not while told to land, recalled by the operator
    (the ground station's return is flown as commanded), held or paused."""
    own = observations.own
    if (not agent.params.correction or agent.holding or agent.paused is not None or agent._landing
            or agent._recalled or not own.airborne or not finite(own.position_m)):
        return []
    away = agent._away
    if away is not None:
        pa, _ = locate_offset(away.plan, own.position_m, away.progress,
                              behind_m=LOCATE_BEHIND_M, ahead_m=agent.params.locate_ahead_m)
        if away.plan.distance_m(pa) > away.plan.distance_m(away.progress):
            away.progress = pa
        if away.plan.remaining_length_m(away.progress) <= agent.params.finish_tolerance_m:
            agent._away = None  # flown: a courier loiters on; home: the autopilot's return lands it
            if away.home:
                return [ReturnHome()]
            return [] if agent._courier is None else agent._hold_here(own, agent._courier.until_s)
        plan, progress, home = away.plan, away.progress, away.home
    elif agent._courier is not None:
        return []  # loitering at the rendezvous
    else:
        legs = agent._return_legs(own)
        flight = None if legs is None else flight_plan(agent.id, [lg.position_m for lg in legs],
                                                       agent.vehicle.speed_m_s, agent.vehicle.start_m)
        if flight is None:
            return []
        laid = home_path(agent, own, flight)
        if laid is not None:  # the autopilot's return would cross the keep-out: fly a path round it
            agent._log("home_laid", agent.id, length_m=round(laid.length_m, 1),
                       rtl_length_m=round(flight.length_m, 1))
            agent._away = Away(laid, Progress(0, 0.0), True)
            agent.revision += 1
            agent._last_plan_s = -math.inf  # publish the flight home this step
            return [FollowPath(laid.lines, agent.revision)]
        plan, progress, home = flight, Progress(0, 0.0), True
    try:
        out = agent.corrector.step(now, own, plan, progress, list(agent.known_obstacles.values()),
                                  agent.neighbours, agent.neighbour_plans)
    except (PlanError, ValueError) as exc:
        agent.stats.plan_errors += 1
        agent._log("correction_error", agent.id, error=f"{type(exc).__name__}: {exc}")
        return []
    for kind, ident, data in out.events:
        agent._log(kind, ident, **data)
    if out.plan is None:
        return []
    at = out.progress if out.progress is not None else out.plan.normalise(progress)
    agent._away = Away(out.plan, at, home)
    agent.revision += 1
    agent._last_plan_s = -math.inf  # publish the new flight this step
    k = agent._away.progress.line_index
    return [FollowPath(out.plan.lines[k:], agent.revision)]


def home_path(agent: Agent, own: OwnState, flight: VehiclePlan) -> VehiclePlan | None:
    """The flight home as a path round the vehicle's known keep-out (:meth:`Agent.home_keep_out`: the
    no-fly zones, the known and the found obstacles, ``R^s`` + ``KEEP_OUT_MARGIN_M`` as the pre-plan
    keeps) when ``flight``, the autopilot's return predicted from ``own``, enters it: the 3D Dubins
    path from the vehicle's pose to the point above home laid round it (:func:`common.keepout.route`),
    arriving on the bearing from here to home (it lands whatever its heading). None when the straight
    return stays clear (the autopilot's RTL is flown), or when the laid path would enter the keep-out
    no less deep than it."""
    keep = agent.home_keep_out()
    if keep is None or not keep.touches_path(flight.lines[0].points()):
        return None
    refused = agent._home_refused
    if refused is not None and refused[0] is keep and own.t_s < refused[1] + HOME_RETRY_S:
        return None
    laid = _lay_home(agent, own, flight, keep)
    agent._home_refused = None if laid is not None else (keep, own.t_s)
    return laid


def _lay_home(agent: Agent, own: OwnState, flight: VehiclePlan, keep: KeepOut) -> VehiclePlan | None:
    """:func:`home_path`'s search: the path round ``keep``, or None if it is no better than ``flight``."""
    v = agent.vehicle
    x, y, z = (float(c) for c in own.position_m)
    hx, hy, hz = (float(c) for c in v.start_m)
    q0 = (x, y, z, float(own.heading_rad), float(own.pitch_rad))
    q1 = (hx, hy, hz, math.atan2(hy - y, hx - x), 0.0)
    try:
        direct = direct_samples(np.array([q0]), np.array([q1]), v.turn_radius_m, v.pitch_min_rad,
                                v.pitch_max_rad)[0]
        routed = route(q0, q1, v.turn_radius_m, v.pitch_min_rad, v.pitch_max_rad, keep, direct=direct)
    except (GeometryError, ValueError):
        return None
    pts = direct if routed is None else routed.points_m
    laid = flight_plan(agent.id, pts.tolist(), v.speed_m_s, v.start_m)
    if laid is None:
        return None

    def depth(p: np.ndarray) -> float:
        return float(keep.geometry.intersection(shapely.LineString(np.asarray(p)[:, :2])).length)

    if keep.touches_path(pts) and depth(pts) >= depth(flight.lines[0].points()) - 1.0:
        return None
    return laid


def fly(agent: Agent, plan: VehiclePlan, progress: Progress | None, reason: str = "keep_out",
        refly_lines: bool = False) -> FollowPath:
    """Replace the plan by ``plan`` (``progress`` on it, or the current one normalised) and fly
    it: a new revision, published at once. With ``refly_lines`` (a correction's replacement) the
    mapping lines it passes over are flown again later (:func:`refly_skipped_lines`); an area whose
    lines it leaves out all the same is abandoned (``reason``)."""
    before, before_at = agent.plan, agent._progress
    at = progress if progress is not None else plan.normalise(agent._progress)
    if agent.no_fly_keep_out is not None:  # legs ahead round the no-fly zones (not the line being flown)
        plan = route_round(plan, agent.vehicle, agent.no_fly_keep_out,
                           at.line_index + (1 if at.along_m > 0.0 else 0))
    agent.plan = plan
    agent._progress = at
    agent._rem = None
    agent._disturbed |= before.point_tasks
    if refly_lines:
        agent._refly_skipped_lines(before, before_at)
    agent._abandon_areas(before, before_at, reason)
    agent._refly_skipped_orbits(before, before_at)
    agent.revision += 1
    agent._last_plan_s = -math.inf  # publish the new plan this step
    return FollowPath(agent.remaining().plan.lines, agent.revision)


def refly_skipped_orbits(agent: Agent, before: VehiclePlan, before_at: Progress) -> None:
    """Point task orbits (key targets and ring surveys) that were ahead in ``before`` (at
    ``before_at``, less than ``ORBIT_DONE_FRAC`` of them flown) and that the plan now in force leaves
    behind its progress or out (a correction re-joined past the orbit being flown, or past a ring it
    may skip): the stub flown of each becomes navigation,
    the orbit is inserted again ahead (event ``orbit_skipped``, then ``inserted``), at most
    ``max_orbit_reflies`` times per task; past that, or if it no longer fits, it is released."""
    if agent.params.max_orbit_reflies <= 0:
        return
    at = agent._progress.line_index
    done = agent._completed | agent._skip | set(agent.released) | set(agent.unmeasurable)
    skipped = []
    for tid in sorted(before.point_tasks - done):
        old = before.task_lines(tid)
        if len(old) != 1 or old[0] < before_at.line_index:
            continue
        k = old[0]
        length = float(before.lines[k].length_m)
        flown = before_at.along_m if k == before_at.line_index else 0.0
        if length > 0.0 and flown >= ORBIT_DONE_FRAC * length:
            continue
        if any(j >= at for j in agent.plan.task_lines(tid)):
            continue  # still ahead: not skipped
        skipped.append((tid, flown / length if length > 0.0 else 0.0))
    for tid, frac in skipped:
        agent._refly(tid, frac)


def refly_skipped_lines(agent: Agent, before: VehiclePlan, before_at: Progress) -> None:
    """Mapping lines ahead in ``before`` (at ``before_at``) that the plan now in force passes over
    (:func:`companion.skipped.skipped_lines`: a swath's length or more of a line the path ahead no
    longer covers) and that keep ``R^s`` + the correction's margin from every known obstacle (a
    keep-out does not cut them) are flown again before the way home (event ``lines_skipped`` {lines,
    skipped_m, reflown, count}, then ``inserted`` {task_kind: area}), at most ``max_orbit_reflies``
    times per area and only while the endurance allows; otherwise they stay unflown (``reflown`` 0,
    ``why``)."""
    if agent.params.max_orbit_reflies <= 0 or not agent.areas:
        return
    mine = [a.id for a in agent.areas.values() if a.mappable_by(agent.vehicle)]
    swath_m = agent.vehicle.swath_width_m
    found = skipped_lines(before, before_at, agent.plan, agent._progress, 0.5 * swath_m, swath_m, mine)
    if not found:
        return
    obs = agent._obstacle_set or ObstacleSet.of(list(agent.known_obstacles.values()))
    need = agent.vehicle.safety_radius_m + agent.params.correction_params.margin_m
    for aid, got in found.items():
        agent._line_reflies[aid] += 1
        n, count = len(got), agent._line_reflies[aid]
        skipped_m = round(sum(m for _, m in got), 1)
        lines = clear_lines([ln for ln, _ in got], obs, need, agent.params.step_m)
        laid = with_lines_before_home(agent.plan, agent._progress, agent.vehicle, aid, lines,
                                      agent.params.step_m)
        why = ("keep_out" if not lines else "max_reflies" if count > agent.params.max_orbit_reflies
               else None)
        if why is None and laid is not None:
            extra_s = laid[0].remaining_time_s(laid[1]) - agent.plan.remaining_time_s(agent._progress)
            plan_s = agent.flown_s + agent.plan.remaining_time_s(agent._progress)
            bid = make_bid(extra_s, plan_s, len(agent.plan.lines) - 1, agent.vehicle, agent._vparams,
                           ground_s=agent.ground_s)
            why = None if bid.able else ledger_reason(bid.reason or "endurance")
        if why is not None or laid is None:
            agent._log("lines_skipped", aid, lines=n, skipped_m=skipped_m, reflown=0, count=count,
                       why=why or "plan_error")
            continue
        agent.plan, agent._progress = laid
        agent._rem = None
        agent._log("lines_skipped", aid, lines=n, skipped_m=skipped_m, reflown=len(lines), count=count)
        agent._log("inserted", aid, task_kind="area", lines=len(lines), extra_s=extra_s, added_s=extra_s,
                   refly=True)


def refly(agent: Agent, tid: str, flown_frac: float) -> None:
    """The orbit of key target ``tid`` was left less than ``ORBIT_DONE_FRAC`` flown: its lines in
    the plan (the stub flown) become navigation leading on, and it is inserted again ahead (event
    ``orbit_skipped``, then ``inserted``), or released past ``max_orbit_reflies`` or if it no
    longer fits."""
    lines = list(agent.plan.lines)
    for i in range(len(lines) - 1, -1, -1):  # the stubs flown lead on to what follows them
        if lines[i].task == tid:
            nxt = lines[i + 1].task if i + 1 < len(lines) else None
            lines[i] = replace(lines[i], kind="navigation", task=nxt)
    agent._set_plan(replace(agent.plan, lines=tuple(lines), point_tasks=agent.plan.point_tasks - {tid}))
    agent._started.discard(tid)
    agent._started_at.pop(tid, None)
    agent._reflies[tid] += 1
    agent._log("orbit_skipped", tid, flown_frac=round(flown_frac, 3), count=agent._reflies[tid])
    info = agent.auction.task(tid)
    if info is None:
        return
    bid = agent.valuation(agent.own_view(info))
    if agent._reflies[tid] > agent.params.max_orbit_reflies or not bid.able:
        why = agent._failure_reason(tid) if bid.able else ledger_reason(bid.reason or "plan_error")
        agent._release(tid, why)
        return
    agent._watch.pop(tid, None)  # a new orbit: its own watchdog budget
    if not agent._insert(info) and tid not in agent.released:
        agent._release(tid, agent._failure_reason(tid))


def orbit_short(agent: Agent, tid: str, k: int) -> float | None:
    """The fraction of its survey flown, if the orbit of ``tid`` (line ``k``, now behind the
    progress), in a plan replaced since it was inserted, was less than ``ORBIT_DONE_FRAC`` of it:
    the line is shorter than the survey (a detour or re-join cut it), or the progress left it
    sooner than the survey time less one cycle (it ran ahead along the circle while the vehicle
    flew a detour inside it), else None."""
    info = agent.auction.task(tid)
    if (info is None or agent.params.max_orbit_reflies <= 0 or agent._optional(tid)
            or tid not in agent._disturbed):
        return None  # only a plan replacement (a correction's detour or re-join) cuts an orbit
    need_s = agent.own_view(info).survey_time_s
    if need_s <= 0.0:
        return None
    got_s = float(agent.plan.lines[k].length_m) / agent.plan.speed_m_s
    if tid in agent._started_at:
        got_s = min(got_s, agent._now - agent._started_at[tid] + agent.params.cycle_period_s)
    return got_s / need_s if got_s < ORBIT_DONE_FRAC * need_s else None


def relayout(agent: Agent) -> FollowPath | None:
    """On the way to an area whose planned lines pass inside ``R^s`` + margin of a known obstacle:
    lay it again if another layout flies clear enough to be worth it (companion.relayout), once per
    area and set of known obstacles. The new revision to fly, if the plan changed."""
    rp = agent.params.relayout
    if not (rp.enabled and agent.areas and agent.known_obstacles) or agent.corrector.active:
        return None
    p = agent.plan.normalise(agent._progress)
    block = area_block(agent.plan, p.line_index)
    if block is None:
        return None
    in_leg, end = block
    area = agent.areas.get(str(agent.plan.lines[in_leg + 1].task))
    if area is None or not area.mappable_by(agent.vehicle):
        return None
    key = (area.id, frozenset(agent.known_obstacles))
    if key in agent._relaid:
        return None
    agent._relaid.add(key)
    obs = ObstacleSet.of(list(agent.known_obstacles.values()))
    need = agent.vehicle.safety_radius_m + agent.params.correction_params.margin_m
    planned = agent.plan.lines[in_leg + 1:end + 1]
    if unsafe_length_m(planned, obs, need, rp.sample_step_m) <= 0.0:
        return None
    here = current_pose(agent.plan, agent.vehicle, p)
    out_leg = agent.plan.lines[end + 1]
    found = best_layout(area, agent.vehicle, (*here.xyz, here.heading_rad), planned,
                        (*out_leg.end_m, out_leg.end_heading_rad), obs, need, rp, agent.no_fly_keep_out)
    if found is None:
        return None
    try:
        new = replace_area_lines(agent.plan, agent.vehicle, in_leg, end, found.lines, p,
                                 step_m=agent.params.step_m)
    except PlanError as exc:
        agent.stats.plan_errors += 1
        agent._log("relayout_failed", area.id, error=str(exc))
        return None
    agent._log("relayout", area.id, sweep_angle_deg=found.sweep_angle_deg, unsafe_m=found.unsafe_m,
              planned_unsafe_m=found.planned_unsafe_m, gain_m=found.planned_score_m - found.score_m)
    return agent._fly(new, new.normalise(p), "skipped_line")


def start_ring(agent: Agent, obstacle_id: str, lost: object, area_id: object) -> None:
    """A detour (or an optimiser episode) round ``obstacle_id`` that left ``lost`` m of area
    ``area_id``'s mapping lines unmapped: start the ring survey round it for that area
    (companion.rings), once per area and obstacle."""
    rp = agent.params.rings
    ob = agent.known_obstacles.get(obstacle_id)
    if not (rp.enabled and ob is not None and isinstance(lost, float | int)
            and lost >= rp.min_uncovered_m):
        return
    # the area the event names is the one the conflict was on; a detour on the leg into it may have
    # cut the end of the area before, so the nearest of this vehicle's areas to the obstacle wins
    mine = dict.fromkeys([str(area_id), *(ln.task for ln in agent.preplan.lines if ln.kind == "mapping")])
    best: tuple[float, TaskInfo, Area] | None = None
    for aid in mine:
        area = agent.areas.get(str(aid))
        if area is None or not area.mappable_by(agent.vehicle):
            continue
        info = ring_task(area, ob, agent.vehicle, agent._now, rp)
        if info is None:
            continue
        d = polygon_distance_m(area.polygon_m, ob.center_m)
        if best is None or d < best[0]:
            best = (d, info, area)
    if best is None or best[1].task_id in agent.auction.known_tasks():
        return
    _, info, area = best
    agent._log("found_ring", info.task_id, obstacle=ob.id, area=area.id, uncovered_m=float(lost),
              radius_m=info.survey_radius_m)
    agent.auction.on_discover(info, agent._now)
    agent._urgent = True
