"""Safe orbits of key targets (docs/agent.md "Safe orbits"): the agent's orbit of a target moved or
resized to keep R^s from the known obstacles (:func:`common.orbits.safe_orbit`, cached per task and
altitude), the orbits in the plan checked again when an obstacle becomes known, and a held target that
no vehicle known could orbit safely declared unmeasurable. Functions of the :class:`~companion.agent.Agent`
they act on (bound as its methods)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from common.messages import TaskInfo
from common.orbits import OrbitAt, SafeOrbit, safe_orbit
from common.plan import Progress, VehiclePlan
from common.safety import ObstacleSet
from common.types import Vehicle
from common.valuation import can_sense, orbit_altitude_m, orbit_args
from companion.correction import tight_turn_extra_m

if TYPE_CHECKING:
    from companion.agent import Agent


def orbit_altitudes(v: Vehicle, plan: VehiclePlan | None) -> list[float]:
    """The orbit altitudes ``v`` flies at: its start's and its plan's navigation legs'."""
    zs = [orbit_altitude_m(v.start_m[2])]
    if plan is not None:
        zs += [orbit_altitude_m(plan.lines[i].start_m[2]) for i in plan.navigation_legs()]
    return zs


def orbit_at(agent: Agent, task: TaskInfo) -> OrbitAt | None:
    """The safe orbit of key target ``task`` at an altitude (common.orbits.safe_orbit against the
    known obstacles, cached per task and altitude); None (the nominal orbit) for a ring survey, with
    safe orbits off, or while no obstacle is known."""
    if task.optional or not agent.params.safe_orbits or not (agent.known_obstacles or agent.no_fly_zones):
        return None
    if agent._obstacle_set is None:
        agent._obstacle_set = ObstacleSet.of(list(agent.known_obstacles.values()))
    obs = agent._obstacle_set
    geometry = (tuple(task.position_m), float(task.survey_radius_m), float(task.survey_time_s))

    def at(z_m: float) -> SafeOrbit | None:
        key = (task.task_id, *geometry, float(z_m))
        if key not in agent._orbits:
            agent._orbits[key] = safe_orbit(task.position_m, task.survey_radius_m, task.survey_time_s,
                                           agent.vehicle, obs, z_m, agent._orbit_params,
                                           agent.no_fly_keep_out)
        return agent._orbits[key]

    return at


def insertion_orbit(
    agent, plan: VehiclePlan, info: TaskInfo, leg: int, at: Progress | None,
) -> tuple[Sequence[float], float, float | None] | None:
    """``(centre, survey radius, altitude)`` to insert ``info`` into line ``leg`` of ``plan`` from
    ``at`` with: its safe orbit at the altitude it is inserted at (the valuation's), or the nominal
    one; None if there is no safe orbit there (event ``insert_failed``)."""
    orbit_at = agent._orbit_at(info)
    if orbit_at is None:
        return info.position_m, info.survey_radius_m, agent._orbit_altitude(info)
    z = plan.lines[leg].start_m[2]
    if at is not None:
        p = plan.normalise(at)
        if p.line_index == leg and p.along_m > 0.0:
            z = plan.position_at(p).z_m
    orbit = orbit_at(orbit_altitude_m(z))
    if orbit is None:
        agent._log("insert_failed", info.task_id, error="obstructed: no safe orbit at the leg's altitude")
        return None
    return orbit_args(orbit, info)


def obstructed(agent: Agent, orbit_at: OrbitAt) -> bool:
    """:func:`common.valuation.obstructed` of the remaining plan without building it: the altitudes
    of the navigation legs after the current line are kept per plan and line, the leg being flown
    is taken at the (interpolated) pose, as the valuation prices it."""
    p = agent.plan.normalise(agent._progress)
    k = p.line_index
    if agent._alts_key is None or agent._alts_key[0] is not agent.plan or agent._alts_key[1] != k:
        agent._alts_key = (agent.plan, k)
        agent._alts_ahead = frozenset(orbit_altitude_m(agent.plan.lines[i].start_m[2])
                                     for i in agent.plan.navigation_legs() if i > k)
    zs = set(agent._alts_ahead)
    if agent.plan.lines[k].kind == "navigation":
        here = agent.remaining().pose if agent.params.exact_pose else agent.plan.position_at(p)
        zs.add(orbit_altitude_m(here.z_m))
    return all(orbit_at(z) is None for z in zs)


def note_unable(agent: Agent, tid: str) -> None:
    """Event ``unable`` (reason ``obstructed``) the first time this vehicle finds no safe orbit for
    ``tid``."""
    agent._say_unable(tid, "obstructed")


def obstacles_changed(agent: Agent) -> None:
    """A new obstacle is known: orbits and the insertion costs priced with them are stale, and the
    orbits in the plan are checked again at the next step (:meth:`_recheck_orbits`)."""
    agent._obstacle_set = None
    agent._orbits.clear()
    agent._leg_costs.clear()
    agent._leg_now.clear()
    agent._standby_costs.clear()
    agent._orbits_stale = True


def could_orbit(agent: Agent, vehicle: Vehicle, altitudes: Iterable[float], info: TaskInfo) -> bool:
    """``vehicle`` carries a sensor for ``info`` and has a safe orbit of it at one of ``altitudes``."""
    if not can_sense(vehicle, info):
        return False
    obs = agent._obstacle_set or ObstacleSet.of(list(agent.known_obstacles.values()))
    keep = agent.no_fly_for(vehicle)
    return any(safe_orbit(info.position_m, info.survey_radius_m, info.survey_time_s, vehicle, obs, z,
                          agent._orbit_params, keep) is not None for z in sorted(set(altitudes)))


def measurable(agent: Agent, info: TaskInfo) -> bool:
    """Some vehicle this agent knows of (itself, and its fleet once :meth:`know_fleet` is called)
    could orbit key target ``info`` safely at an altitude it flies (its plan's navigation legs, its
    start). True while nothing known could make it unmeasurable (no obstacle nor no-fly zone known, or
    the fleet not known: another vehicle may be able)."""
    if (info.optional or not agent.params.safe_orbits or not (agent.known_obstacles or agent.no_fly_zones)
            or not agent._fleet_known):
        return True
    if agent._could_orbit(agent.vehicle, orbit_altitudes(agent.vehicle, agent.plan), info):
        return True
    return any(agent._could_orbit(p.vehicle, orbit_altitudes(p.vehicle, p.preplan), info)
               for p in agent.peers.values())


def declare_unmeasurable(agent: Agent, tid: str) -> None:
    """Event ``unmeasurable`` (reason ``obstructed``), once: no vehicle known can orbit ``tid``."""
    if tid not in agent.unmeasurable:
        agent.unmeasurable[tid] = "obstructed"
        agent._log("unmeasurable", tid, reason="obstructed")


def recheck_orbits(agent: Agent) -> None:
    """After a new obstacle is known: an orbit in the plan not yet started that now comes closer to a
    known obstacle than the correction keeps (``R^s`` + margin + its tight-turn margin) is taken out
    and inserted again with its safe orbit (none: it stays out, priced ``+inf``, reason
    ``obstructed``, for the market to hand over); a held key target that no vehicle known could orbit
    safely is ``unmeasurable``."""
    agent._orbits_stale = False
    if not agent.params.safe_orbits or not agent.known_obstacles:
        return
    cp = agent.params.correction_params
    if agent._obstacle_set is None:
        agent._obstacle_set = ObstacleSet.of(list(agent.known_obstacles.values()))
    obs = agent._obstacle_set
    need = agent.vehicle.safety_radius_m + cp.margin_m
    for tid in sorted(agent.plan.point_tasks - agent._completed - agent._skip - agent._started):
        info = agent.auction.task(tid)
        idx = agent.plan.task_lines(tid)
        if info is None or info.optional or len(idx) != 1:
            continue
        k = idx[0]
        a, b = float(agent.plan.cumulative_m[k]), float(agent.plan.cumulative_m[k + 1])
        s = np.linspace(a, b, max(2, math.ceil((b - a) / agent.params.step_m) + 1))
        extra = tight_turn_extra_m(agent.plan, s, agent.vehicle.turn_radius_m, cp)
        clear = np.min(obs.clearance(agent.plan.points_at(s)), axis=1) - need - extra
        if float(clear.min()) >= 0.0:
            continue
        if agent._remove(tid, "obstructed"):
            agent._insert(info)
    for tid in sorted(agent.auction.held_tasks()):
        info = agent.auction.task(tid)
        if info is None or info.optional or tid in agent._completed or tid in agent.plan.point_tasks:
            continue
        if not agent._measurable(info):
            agent._declare_unmeasurable(tid)
