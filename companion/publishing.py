"""Publishing (docs/agent.md "One step", 7): the vehicle's state every ``state_period_s`` (with the
fields the ground station shows) and its remaining plan as time-stamped points on every change and every
``plan_period_s``; a finished vehicle still in the air broadcasts its flight home or the path it flies.
Functions of the :class:`~companion.agent.Agent` they act on (bound as its methods)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from common.agent_io import OwnState
from common.guidance import climb_pitch_rate, pursuit_turn_rate
from common.kinematics import Limits
from common.kinematics import step as kin_step
from common.messages import Msg, PlanLeg, PlanSummary, VehicleState
from common.plan import chord_distances
from common.types import Vec3
from companion import relay
from companion.correction import loiter_track
from companion.faults import finite

if TYPE_CHECKING:
    from companion.agent import Agent


def publish(agent: Agent, own: OwnState) -> list[Msg]:
    out: list[Msg] = []
    if agent._now - agent._last_state_s >= agent.params.state_period_s and finite(own.position_m):
        v = own.speed_m_s
        cw = math.cos(own.pitch_rad)
        vel: Vec3 = (v * cw * math.cos(own.heading_rad), v * cw * math.sin(own.heading_rad),
                     v * math.sin(own.pitch_rad))
        task, progress, peers = agent._monitor_fields()
        out.append(VehicleState(agent.id, agent._next_seq(), agent._now, own.t_s, own.position_m, vel,
                                own.heading_rad, own.pitch_rad,
                                safety_radius_m=float(agent.vehicle.safety_radius_m),
                                paused=True if agent.paused is not None else None,
                                awaiting_approval=True if agent._awaiting else None,
                                mode=own.mode, armed=own.armed, airborne=bool(own.airborne),
                                battery_frac=min(1.0, max(0.0, float(own.battery_frac))),
                                task=task, progress_frac=progress, peers=peers))
        agent._last_state_s = agent._now
    if agent._now - agent._last_plan_s >= agent.params.plan_period_s:
        out.append(agent.plan_summary(own))
        agent._last_plan_s = agent._now
    out.extend(agent._relays())
    return out


def monitor_fields(agent: Agent) -> tuple[str | None, float | None, tuple[str, ...]]:
    """The current task, the plan's progress and the peers in reach, for the ground station's view."""
    task: str | None = None
    progress: float | None = None
    if agent.plan.lines:
        k = min(agent.plan.normalise(agent._progress).line_index, len(agent.plan.lines) - 1)
        task = None if agent._finished else agent.plan.lines[k].task
        flown, left = agent.flown_s, agent.plan.remaining_time_s(agent._progress)
        progress = 1.0 if agent._finished else (flown / (flown + left) if flown + left > 0 else 0.0)
    peers = tuple(sorted(v for v in agent._heard_at if agent.in_contact(v)))
    return task, None if progress is None else min(1.0, max(0.0, progress)), peers


def mapped_own(agent: Agent) -> tuple[str, ...] | None:
    """The pre-planned areas this vehicle has mapped itself, every line flown (``PlanSummary.mapped``):
    a survivor that took one over on a false "lost" learns from it that nothing of it is left."""
    return tuple(sorted(a for a in agent.preplan.tasks if a in agent._area_started
                        and agent._flew_own_area(a))) or None


def lost_basis(agent: Agent) -> tuple[float, ...] | None:
    """``PlanSummary.lost_s``: for each peer this vehicle holds lost (sorted), the latest it knows anyone
    heard it: what its verdict stands on."""
    lost = agent.lost_peers
    return tuple(float(agent._heard_any.get(p, lost[p])) for p in sorted(lost)) or None


def held_copies(agent: Agent) -> tuple[tuple[str, ...] | None, tuple[float, ...] | None]:
    """``PlanSummary.copies`` / ``copies_s`` (:func:`companion.relay.copies`; None without relays)."""
    return relay.copies(agent) if agent.params.relay_plans else (None, None)


def plan_summary(agent: Agent, own: OwnState | None = None) -> PlanSummary:
    """The remaining plan as time-stamped points: here, within ``plan_horizon_s`` one at least every
    ``plan_sample_s`` and as many on turns as keep the chords between them within
    ``plan_chord_tol_m`` of the path (:func:`common.plan.chord_distances`), and every line end
    (expected times at the plan speed from now). A finished vehicle flying home (``own`` airborne)
    broadcasts that flight instead (:meth:`_return_legs`): its plan is flown, but it is still in the
    air, and neighbours must not take it for one flying straight on; one flying a path of its own
    (a courier's leg, a corrected flight home: :meth:`_correct_away`) broadcasts that path."""
    held, held_s = held_copies(agent)
    legs_home = agent._return_legs(own)
    if legs_home is not None:
        heard = sorted(agent._last_heard.items())
        return PlanSummary(agent.id, agent._next_seq(), agent._now, agent.revision, (), legs_home,
                           float(legs_home[-1].t_s - agent._now), agent.flown_s,
                           heard=tuple(h for h, _ in heard) or None,
                           heard_s=tuple(float(t) for _, t in heard) or None,
                           lost=tuple(sorted(agent.lost_peers)) or None, mapped=mapped_own(agent),
                           lost_s=lost_basis(agent), copies=held, copies_s=held_s)
    away = agent._away if agent._finished and own is not None and own.airborne else None
    plan, p = (agent.plan, agent._progress) if away is None else (away.plan, away.progress)
    prm = agent.params
    v = plan.speed_m_s
    d0 = plan.distance_m(p)
    ends = plan.cumulative_m[p.line_index + 1:]
    horizon = min(d0 + prm.plan_horizon_s * v, plan.length_m)
    samples = chord_distances(plan, d0, horizon, max_step_m=prm.plan_sample_s * v,
                              fine_step_m=prm.plan_fine_s * v, tolerance_m=prm.plan_chord_tol_m)
    dist = np.unique(np.concatenate([[d0], samples, ends]))
    dist = dist[dist >= d0]
    points = plan.points_at(dist).tolist()
    line_of = np.clip(plan.cumulative_m.searchsorted(dist, side="left") - 1, p.line_index,
                      len(plan.lines) - 1)
    line_of[0] = p.line_index
    times = (agent._now + (dist - d0) / v).tolist()
    lines = plan.lines
    legs = []
    for (x, y, z), t, li in zip(points, times, line_of.tolist(), strict=True):
        ln = lines[li]
        legs.append(PlanLeg((x, y, z), t, ln.kind, ln.task))
    legs = agent._off_plan_legs(own, away is not None) or legs
    tasks = tuple(t for t in dict.fromkeys(ln.task for ln in plan.lines[p.line_index:]) if t is not None)
    heard = sorted(agent._last_heard.items())
    return PlanSummary(agent.id, agent._next_seq(), agent._now, agent.revision, tasks, tuple(legs),
                       plan.remaining_time_s(p), agent.flown_s, heard=tuple(h for h, _ in heard) or None,
                       heard_s=tuple(float(t) for _, t in heard) or None,
                       lost=tuple(sorted(agent.lost_peers)) or None, mapped=mapped_own(agent),
                       lost_s=lost_basis(agent), copies=held, copies_s=held_s)


def off_plan_legs(agent: Agent, own: OwnState | None, flying_away: bool) -> list[PlanLeg] | None:
    """What an airborne vehicle that does not fly its plan broadcasts instead (None: it flies it):
    held by the ground station, or by its operator in a loiter mode, the circle the autopilot
    loiters on (``correction.loiter_track``); flown by its operator otherwise, or finished with no
    flight of its own to broadcast (landing where it is), where it is now, so that neighbours
    predict it straight on at its velocity (``neighbour_horizon_s``), not from a plan it has left."""
    if own is None or not own.airborne or not finite(own.position_m):
        return None
    mode = (own.mode or "").upper()
    loiter = agent.holding or (agent.paused is not None and ("LOITER" in mode or "HOLD" in mode))
    if not loiter and agent.paused is None and not (agent._finished and not flying_away):
        return None
    if not loiter:
        ahead_s = agent.corrector.params.neighbour_horizon_s
        v, cw = own.speed_m_s, math.cos(own.pitch_rad)
        vel = (v * cw * math.cos(own.heading_rad), v * cw * math.sin(own.heading_rad),
               v * math.sin(own.pitch_rad))
        return [PlanLeg((float(own.position_m[0] + k * vel[0]), float(own.position_m[1] + k * vel[1]),
                         float(own.position_m[2] + k * vel[2])), agent._now + k, "navigation", None)
                for k in (0.0, ahead_s)]
    ts, ps = loiter_track(own.position_m, own.heading_rad, own.speed_m_s,
                          agent.corrector.params.turn_radius_factor * agent.vehicle.turn_radius_m,
                          agent._now, agent.params.plan_horizon_s, agent._turn_rate_rad_s)
    return [PlanLeg((float(x), float(y), float(z)), float(t), "navigation", None)
            for (x, y, z), t in zip(ps.tolist(), ts.tolist(), strict=True)]


def return_legs(agent: Agent, own: OwnState | None) -> tuple[PlanLeg, ...] | None:
    """The flight home of a finished, airborne vehicle (not couriering, not landing where it is) as
    time-stamped points: model (1) flown from ``own`` by pursuit of the point above home
    (``common.guidance.pursuit_turn_rate``, the return-to-launch law) until it is there or
    ``plan_horizon_s`` is up, one point every ``plan_fine_s`` turning, every ``plan_sample_s``
    straight. None otherwise (the plan's own points are what it flies)."""
    if (own is None or not own.airborne or not agent._finished or agent._landing or agent._away is not None
            or agent._courier is not None or agent.paused is not None or not finite(own.position_m)):
        return None
    v = agent.vehicle
    lim = Limits.of(v)
    prm = agent.params
    speed, max_rate = float(v.speed_m_s), float(v.max_turn_rate_rad_s)
    fine = prm.plan_fine_s
    home = np.asarray(v.start_m, dtype=float)
    arrive_m = max(speed * fine, 2.0)
    state = np.array([*own.position_m, own.heading_rad, own.pitch_rad], dtype=float)

    def leg(xyz: Sequence[float] | np.ndarray, t: float) -> PlanLeg:
        return PlanLeg((float(xyz[0]), float(xyz[1]), float(xyz[2])), t, "navigation", None)

    legs = [leg(state, agent._now)]
    t, t_last, turning = agent._now, agent._now, False
    while t - agent._now < prm.plan_horizon_s:
        dx, dy = home[0] - state[0], home[1] - state[1]
        to_home = math.hypot(dx, dy)
        eta = (math.atan2(dy, dx) - state[3] + math.pi) % (2.0 * math.pi) - math.pi
        arc_rate = 2.0 * speed * math.sin(eta) / max(to_home, 1e-6)
        if abs(eta) < 0.5 * math.pi and abs(arc_rate) <= max_rate:
            # on the arc through home the pursuit law holds its rate: the rest is that arc, one
            # point as often as keeps its chords within plan_chord_tol_m (the altitude: straight
            # towards home's at the pitch limits)
            arc_s = (to_home if abs(eta) < 1e-9 else to_home * eta / math.sin(eta)) / speed
            radius = speed / max(abs(arc_rate), 1e-9)
            half = math.acos(max(-1.0, 1.0 - prm.plan_chord_tol_m / radius))
            step_s = min(max(2.0 * half * radius / speed, fine), prm.plan_sample_s)
            n = max(1, math.ceil(arc_s / step_s))
            flat = np.array([state[0], state[1], state[2], state[3], 0.0])
            up, down = speed * math.sin(float(v.pitch_max_rad)), speed * math.sin(-float(v.pitch_min_rad))
            for j in range(1, n + 1):
                tau = arc_s * j / n
                x, y = kin_step(flat, np.array([arc_rate, 0.0]), tau, lim)[:2]
                z = state[2] + min(max(home[2] - state[2], -down * tau), up * tau)
                legs.append(leg((x, y, z), t + tau))
            return tuple(legs)
        # turning onto that arc (or straight while home is inside the turning circle), as the
        # autopilot steps it
        rate = float(pursuit_turn_rate(state[:2], state[3], home[:2], speed, max_rate))
        pitch = float(climb_pitch_rate(state[2], state[4], home[2], speed, lim))
        if rate != 0.0 and not turning and t_last < t:
            legs.append(leg(state, t))  # where the straight run ends
        turning = rate != 0.0
        state = kin_step(state, np.array([rate, pitch]), fine, lim)
        t += fine
        there = math.hypot(state[0] - home[0], state[1] - home[1]) <= arrive_m  # checked after a step
        if there or turning or t - t_last >= prm.plan_sample_s - 1e-9:
            legs.append(leg(state, t))
            t_last = t
        if there:
            break
    return tuple(legs) if len(legs) > 1 else None
