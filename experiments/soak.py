"""``comap-sim soak``: fly adversarial scenarios (:mod:`common.adversarial`) and judge the online layer.

Each run: scenario ``index`` of a family, pre-planned (the GA, :func:`experiments.runs.preplan`),
flown in the in-process simulator with the real agent and the joint trajectory correction
(:func:`experiments.sim_safety.factory_for`), its run report built, then judged by named invariant
checks. A check returns :class:`Violation`\\ s (the check, what it is about, a detail string); none is
a pass. The checks read only the report, the scenario and the pre-plan's numbers (:class:`Preplan`),
so each can be tested on a hand-made report:

- ``dropped``: every pre-planned area and every found key target ends in a terminal state. With the
  report's task ledger (``report["ledger"]["tasks"]``): its state must be terminal for its kind (area
  ``mapped``/``abandoned``, key target ``measured``/``unmeasurable``/``unfound``, ring
  ``surveyed``/``abandoned``), ``abandoned`` and ``unmeasurable`` need a reason, a found key target is
  not ``unfound``, and a pre-planned area or a found key target missing from the ledger is dropped.
  Without a ledger: an area no vehicle mapped (``by`` null or coverage 0) is dropped unless an
  ``area_abandoned`` event with a reason names it; a found key target (``found_by`` set) with no
  ``measured_by`` is dropped unless an ``unmeasurable`` event with a reason names it.
- ``makespan``: ``makespan_s <= 1.5 * B``, ``B = max over vehicles v of B_v``, ``B_v`` = ``T_v`` (the
  flight time of v's pre-planned route) plus ``max(0, added_s)`` of each of v's "inserted" events, where
  a ``relaunched`` event at ``t`` first raises ``B_v`` to ``t`` if it is below: what the pre-plan said
  plus what the agents themselves valued each inserted task at (a relaunch logs the whole
  home-orbit-home flight as its ``added_s``, and its global bid is ``t`` plus that flight: the vehicle
  is sent out at ``t``, not at the start). Removals do not lower ``B``.
- ``safety``: the report's ``safety_violations`` is 0 (one violation per episode, obstacle or pair).
- ``unmeasured``: every found key target is measured, or ``unmeasurable`` with a reason (the ledger's
  state, else an ``unmeasurable`` event); a ledger ``measured`` with no orbit in the flown tracks is a
  violation; and the reason is checked independently (:func:`key_target_reason_fault`): ``plan_error``
  is never one; ``no_capable_vehicle`` is wrong if a vehicle carries a sensor of the target;
  ``obstructed`` / ``keep_out`` are wrong if :func:`clear_orbit` finds some vehicle carrying one of the
  target's sensors a circle of radius >= its turn radius, at an altitude the scenario flies at, from
  every point of which the target is within its sensing range, keeping ``R^s`` + ``ORBIT_MARGIN_M``
  from every obstacle; ``beyond_endurance`` is wrong if :func:`spare_endurance` finds a capable vehicle
  whose flight left time to fly out from its start, orbit and back.
  In ``dropped``, an area ``abandoned`` for ``no_capable_vehicle`` or ``keep_out`` is checked the same
  way (:func:`area_reason_fault`).
- ``loop``: no vehicle logs ``relaunched`` for the same task more than ``RELAUNCH_LIMIT`` times, and
  no task gets more than one ``plan_error`` event.
- ``slow``: the run stayed within its budget. :func:`run_soak` flies each run in a child process of its
  own with ``budget_cpu_s`` of CPU (``DEFAULT_BUDGET_CPU_S``; the kernel's ``RLIMIT_CPU`` stops it) and
  ``budget_wall_s`` of wall time (``DEFAULT_BUDGET_WALL_FACTOR`` x the CPU budget; the parent kills it);
  a run over either is status ``slow`` with one ``slow`` violation naming the scenario, and the soak
  goes on. A soak never stalls on one run.

A scenario the validator refuses (``ScenarioError``) or the pre-plan refuses (another ``ComapError``,
e.g. infeasible within endurance) is counted as ``refused`` with the message; any other exception
while planning, flying or judging is counted as ``crashed`` with its last line (a finding, not the
end of the soak). :func:`run_soak` runs many, :func:`soak_table` sums them per family,
:func:`soak_markdown` / :func:`write_soak_section` write the ``## Soak`` section of
``docs/EXPERIMENTS.md``.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import platform
import resource
import signal
import time
import traceback
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Point as ShapelyPoint
from shapely.geometry import Polygon as ShapelyPolygon

from common.adversarial import FAMILIES, adversarial_scenario, family_doc
from common.errors import ComapError, ScenarioError
from common.keepout import KEEP_OUT_MARGIN_M, keep_out_for
from common.plan import Plan
from common.types import Area, KeyTarget, Scenario, Vehicle
from companion.params import Profile
from experiments.runs import preplan
from experiments.sim_safety import factory_for, replace_section
from sitl_mock.fleetsim import FleetSim, SimParams, clearance_matrix
from sitl_mock.report import build_report, jsonable

__all__ = [
    "CHECKS",
    "CHECK_NAMES",
    "DEFAULT_BUDGET_CPU_S",
    "DEFAULT_BUDGET_WALL_FACTOR",
    "DEFAULT_GENERATIONS",
    "MAKESPAN_FACTOR",
    "ORBIT_MARGIN_M",
    "RELAUNCH_LIMIT",
    "SECTION_TITLE",
    "UNCONFIRMED_REASONS",
    "VIOLATION_NAMES",
    "Preplan",
    "SoakRun",
    "Violation",
    "area_reason_fault",
    "check_dropped",
    "check_loop",
    "check_makespan",
    "check_safety",
    "check_unmeasured",
    "clear_orbit",
    "key_target_reason_fault",
    "spare_endurance",
    "judge",
    "keep_out_distance_m",
    "makespan_bound_s",
    "run_soak",
    "soak_job",
    "soak_markdown",
    "soak_plan",
    "soak_scenario",
    "soak_table",
    "totals_line",
    "write_soak_section",
]

SECTION_TITLE = "## Soak"
MAKESPAN_FACTOR = 1.5
RELAUNCH_LIMIT = 2
ORBIT_MARGIN_M = 5.0
DEFAULT_GENERATIONS = 40
"""GA generations of a soak run's pre-plan: on these scenarios 40 find the same makespan as 100 in
most runs, and the invariants compare the flight with its own pre-plan."""
DEFAULT_BUDGET_CPU_S = 120.0
"""CPU seconds one run may take (pre-plan, flight, report, judging): ~20x a typical run (2-6 s), ~4x the
dearest seen; a run over it is killed and counted ``slow``."""
DEFAULT_BUDGET_WALL_FACTOR = 5.0
"""A run's wall budget is this many times its CPU budget: on a machine shared by other work a run gets
a fraction of a core; a run blocked without using CPU is killed by it."""
SLOW = "slow"

TERMINAL_STATES: dict[str, frozenset[str]] = {
    "area": frozenset({"mapped", "abandoned"}),
    "key_target": frozenset({"measured", "unmeasurable", "unfound"}),
    "ring": frozenset({"surveyed", "abandoned"}),
}
NEEDS_REASON = frozenset({"abandoned", "unmeasurable"})


# ---- judging ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Violation:
    """One broken invariant: ``check`` (its name), ``subject`` (a task, vehicle or pair id), ``detail``."""

    check: str
    subject: str
    detail: str

    def __str__(self) -> str:
        return f"{self.check} {self.subject}: {self.detail}"


@dataclass(frozen=True)
class Preplan:
    """What the checks need of the pre-plan: each vehicle's planned flight time and the areas planned."""

    flight_time_s: Mapping[str, float]
    areas: frozenset[str]
    keep_out_entries: tuple[tuple[str, int, str, float], ...] = ()
    """(vehicle, line index, kind, metres inside) of each pre-planned line that enters the vehicle's
    keep-out of the scenario's known hazards (``common.keepout.keep_out_for``)."""

    @classmethod
    def of(cls, plan: Plan, scenario: Scenario) -> Preplan:
        area_ids = {a.id for a in scenario.areas}
        planned = {t for vp in plan.vehicles.values() for t in vp.tasks if t in area_ids}
        return cls({vid: float(vp.flight_time_s) for vid, vp in plan.vehicles.items()}, frozenset(planned),
                   keep_out_entries(plan, scenario))


Check = Callable[[Mapping[str, Any], Scenario, Preplan], list[Violation]]


def _events(report: Mapping[str, Any], kind: str) -> list[Mapping[str, Any]]:
    return [e for e in report.get("events", ()) if e.get("kind") == kind]


def _reasons(report: Mapping[str, Any], kind: str) -> dict[str, str]:
    """Task id -> the first non-empty ``reason`` of its events of ``kind``."""
    out: dict[str, str] = {}
    for e in _events(report, kind):
        reason = e.get("reason")
        if reason and str(e.get("id")) not in out:
            out[str(e["id"])] = str(reason)
    return out


def _ledger(report: Mapping[str, Any]) -> Mapping[str, Mapping[str, Any]] | None:
    ledger = report.get("ledger")
    if not isinstance(ledger, Mapping):
        return None
    tasks = ledger.get("tasks")
    return tasks if isinstance(tasks, Mapping) else None


def _found(report: Mapping[str, Any]) -> dict[str, Mapping[str, Any]]:
    return {kid: kt for kid, kt in report.get("key_targets", {}).items() if kt.get("found_by") is not None}


def _ledger_fault(entry: Mapping[str, Any]) -> str | None:
    kind, state, reason = entry.get("kind"), entry.get("state"), entry.get("reason")
    terminal = TERMINAL_STATES.get(str(kind))
    if terminal is None:
        return f"unknown ledger kind {kind!r} (state {state!r})"
    if state not in terminal:
        return f"ends {state!r}, not a terminal state of a {kind} ({', '.join(sorted(terminal))})"
    if state in NEEDS_REASON and not reason:
        return f"{state} without a reason"
    return None


def check_dropped(report: Mapping[str, Any], scenario: Scenario, pre: Preplan) -> list[Violation]:
    """``dropped``: every pre-planned area and every found key target ends in a terminal state (module
    docstring: from the ledger when the report has one, else from the areas, key targets and events)."""
    out: list[Violation] = []
    found = _found(report)
    tasks = _ledger(report)
    if tasks is not None:
        for aid in sorted(pre.areas):
            if aid not in tasks:
                out.append(Violation("dropped", aid, "pre-planned area missing from the ledger"))
        for kid in sorted(found):
            if kid not in tasks:
                out.append(Violation("dropped", kid, f"found by {found[kid]['found_by']}, not in the ledger"))
            elif tasks[kid].get("state") == "unfound":
                by, at = found[kid]["found_by"], found[kid].get("found_at_s")
                out.append(Violation("dropped", kid, f"ledger says unfound, but {by} sensed it at {at} s"))
        areas = {a.id: a for a in scenario.areas}
        for tid in sorted(tasks):
            fault = _ledger_fault(tasks[tid])
            entry = tasks[tid]
            if fault is None and entry.get("state") == "abandoned" and tid in areas:
                wrong = area_reason_fault(scenario, areas[tid], str(entry.get("reason")))
                fault = None if wrong is None else f"abandoned {entry.get('reason')}, but {wrong}"
            if fault is not None:
                out.append(Violation("dropped", tid, fault))
        return out
    abandoned = _reasons(report, "area_abandoned")
    areas = report.get("areas", {})
    tasks_of = {t for v in report.get("vehicles", {}).values() for t in v.get("tasks", ())}
    for aid in sorted(pre.areas):
        a = areas.get(aid)
        if a is None:
            out.append(Violation("dropped", aid, "pre-planned area missing from the report"))
            continue
        if (a.get("by") is None or float(a.get("coverage", 0.0)) <= 0.0) and aid not in abandoned:
            where = "in no vehicle's tasks" if aid not in tasks_of else "in a vehicle's tasks"
            out.append(Violation("dropped", aid, f"mapped by no vehicle (coverage {a.get('coverage')}, "
                                                 f"{where}), no area_abandoned event with a reason"))
    unmeasurable = _reasons(report, "unmeasurable")
    for kid in sorted(found):
        if found[kid].get("measured_by") is None and kid not in unmeasurable:
            by, at = found[kid]["found_by"], found[kid].get("found_at_s")
            out.append(Violation("dropped", kid, f"found by {by} at {at} s, never measured, no unmeasurable "
                                                 "event with a reason"))
    return out


def area_reason_fault(scenario: Scenario, area: Area, reason: str) -> str | None:
    """Why an area's ``abandoned`` ``reason`` does not hold (None: confirmed, or a reason no geometry can
    refute): ``no_capable_vehicle`` is wrong if a vehicle can map it; ``keep_out`` is wrong if no
    obstacle and no no-fly zone comes within reach of it (:func:`keep_out_reach_m` of its mappers' largest
    ``R^s + 2 x turn radius``, plus ``ORBIT_MARGIN_M``: farther, no detour round a keep-out cuts its
    lines)."""
    mappers = [v for v in scenario.vehicles if area.mappable_by(v)]
    if reason == "no_capable_vehicle":
        return f"{mappers[0].id} can map it" if mappers else None
    if reason == "keep_out" and mappers:
        reach_m = max(v.safety_radius_m + 2.0 * v.turn_radius_m for v in mappers) + ORBIT_MARGIN_M
        near = keep_out_distance_m(scenario, area)
        if near > reach_m:
            what = ("nothing to keep out of" if math.isinf(near)
                    else f"the nearest keep-out is {near:.0f} m away")
            return f"{what} (a detour cuts lines within {reach_m:.0f} m)"
    return None


def keep_out_distance_m(scenario: Scenario, area: Area, step_m: float = 10.0) -> float:
    """The smallest distance from area ``area`` (its polygon sampled every ``step_m``, inside and on the
    boundary, at its altitude) to an obstacle's surface or a no-fly zone's polygon (inf: none)."""
    poly = ShapelyPolygon(area.polygon_m)
    best = math.inf
    for z in scenario.no_fly:
        best = min(best, float(poly.distance(ShapelyPolygon(z.polygon_m))))
    obstacles = [*scenario.obstacles, *scenario.known_obstacles]
    if obstacles:
        x0, y0, x1, y1 = poly.bounds
        xs, ys = np.meshgrid(np.arange(x0, x1 + step_m, step_m), np.arange(y0, y1 + step_m, step_m))
        pts = [(x, y) for x, y in zip(xs.ravel(), ys.ravel(), strict=True)
               if poly.contains(ShapelyPoint(x, y))]
        edge = poly.exterior
        n = max(4, int(edge.length / step_m))
        pts += [tuple(edge.interpolate(k * edge.length / n).coords[0]) for k in range(n)]
        xyz = np.array([(x, y, area.altitude_m) for x, y in pts], dtype=float)
        best = min(best, float(clearance_matrix(xyz, obstacles).min()))
    return best


def _bounds_s(report: Mapping[str, Any], pre: Preplan) -> dict[str, tuple[float, float]]:
    """Vehicle -> (its ``B_v``, the part of it spent waiting for a relaunch), in event order: its
    pre-plan's flight time, each inserted task's ``added_s`` on top, and a relaunch at ``t`` starts a new
    flight from home at ``t`` (``B_v`` is at least ``t`` before the relaunch's own ``added_s``): the global
    bid the vehicle took the task at, the mission time since the start plus the flight out and back."""
    out = {v: (t, 0.0) for v, t in pre.flight_time_s.items()}
    evs = [e for e in report.get("events", []) if e.get("kind") in ("inserted", "relaunched")]
    for e in sorted(evs, key=lambda e: (float(e.get("t") or 0.0), e.get("kind") != "relaunched")):
        vid = str(e.get("vehicle"))
        b, wait = out.get(vid, (0.0, 0.0))
        if e["kind"] == "relaunched":
            t = float(e.get("t") or 0.0)
            b, wait = max(b, t), wait + max(0.0, t - b)
        else:
            added = e.get("added_s")
            if isinstance(added, int | float) and math.isfinite(added):
                b += max(0.0, float(added))
        out[vid] = (b, wait)
    return out


def makespan_bound_s(report: Mapping[str, Any], pre: Preplan) -> tuple[float, str]:
    """``B`` of the ``makespan`` check (module docstring) and the vehicle that sets it."""
    bounds = _bounds_s(report, pre)
    if not bounds:
        return 0.0, ""
    best = max(sorted(bounds), key=lambda v: bounds[v][0])
    return bounds[best][0], best


def check_makespan(report: Mapping[str, Any], scenario: Scenario, pre: Preplan) -> list[Violation]:
    """``makespan``: the flown makespan is at most ``MAKESPAN_FACTOR`` x the bound ``B``."""
    bound, vid = makespan_bound_s(report, pre)
    makespan = float(report.get("makespan_s") or 0.0)
    if bound > 0.0 and makespan <= MAKESPAN_FACTOR * bound:
        return []
    planned = pre.flight_time_s.get(vid, 0.0)
    wait = _bounds_s(report, pre).get(vid, (0.0, 0.0))[1]
    waited = f" + {wait:.0f} s on the ground before a relaunch" if wait > 0.0 else ""
    ratio = makespan / bound if bound > 0 else math.inf
    return [Violation("makespan", vid or "-",
                      f"makespan {makespan:.0f} s > {MAKESPAN_FACTOR:g} x {bound:.0f} s (x{ratio:.2f}; "
                      f"bound set by {vid}: planned {planned:.0f} s{waited} + inserted "
                      f"{bound - planned - wait:.0f} s)")]


def keep_out_entries(plan: Plan, scenario: Scenario) -> tuple[tuple[str, int, str, float], ...]:
    """Each pre-planned line that enters its vehicle's keep-out (known obstacles and no-fly zones grown by
    ``R^s`` + ``KEEP_OUT_MARGIN_M``, less 1 m of tolerance): (vehicle, line index, kind, metres inside)."""
    out = []
    for vid, vp in sorted(plan.vehicles.items()):
        keep = keep_out_for(scenario, scenario.vehicle(vid), KEEP_OUT_MARGIN_M - 1.0)
        if keep is None:
            continue
        for k, ln in enumerate(vp.lines):
            pts = ln.points()
            if len(pts) > 1 and ln.length_m > 0.0 and keep.touches_path(pts):
                inside = float(keep.geometry.intersection(shapely.LineString(pts[:, :2])).length)
                out.append((vid, k, ln.kind, round(inside, 1)))
    return tuple(out)


def check_safety(report: Mapping[str, Any], scenario: Scenario, pre: Preplan) -> list[Violation]:
    """``safety``: no safety episode (obstacle, no-fly zone or vehicle-vehicle), and no pre-planned line
    inside its vehicle's keep-out of the known hazards."""
    plan_faults = [Violation("safety", f"{vid}/plan", f"line {k} ({kind}) enters the keep-out by {m:g} m")
                   for vid, k, kind, m in pre.keep_out_entries]
    episodes = list(report.get("safety_episodes", ()))
    out = [Violation("safety", f"{e['vehicle']}/{e['other']}", f"{e['t_start_s']:.1f}-{e['t_end_s']:.1f} s, "
                     f"{e['min_distance_m']:.1f} m < {e['limit_m']:g} m") for e in episodes]
    missing = int(report.get("safety_violations", 0)) - len(out)
    if missing > 0:
        out.append(Violation("safety", "-", f"{missing} more safety violations without episodes listed"))
    return plan_faults + out


def check_unmeasured(report: Mapping[str, Any], scenario: Scenario, pre: Preplan) -> list[Violation]:
    """``unmeasured``: every found key target measured, or unmeasurable with a reason; ``obstructed``
    confirmed by :func:`clear_orbit`; the ledger's ``measured`` confirmed by the flown orbit."""
    out: list[Violation] = []
    tasks = _ledger(report)
    events = _reasons(report, "unmeasurable")
    targets = {kt.id: kt for kt in scenario.key_targets}
    for kid, kt in sorted(_found(report).items()):
        entry = tasks.get(kid) if tasks is not None else None
        measured = kt.get("measured_by") is not None
        if entry is not None and entry.get("state") == "measured" and not measured:
            out.append(Violation("unmeasured", kid, "ledger says measured, but no vehicle flew its orbit"))
            continue
        if measured:
            continue
        if entry is not None:
            state, reason = entry.get("state"), entry.get("reason")
        else:
            state, reason = ("unmeasurable", events[kid]) if kid in events else (None, None)
        if state != "unmeasurable" or not reason:
            out.append(Violation("unmeasured", kid, f"found by {kt['found_by']} at {kt.get('found_at_s')} s, "
                                                    f"not measured, state {state or 'none'}, no reason"))
            continue
        if kid in targets:
            fault = key_target_reason_fault(report, scenario, targets[kid], str(reason))
            if fault is not None:
                out.append(Violation("unmeasured", kid, f"said {reason}, but {fault}"))
    return out


UNCONFIRMED_REASONS = frozenset({"plan_error"})
"""Reasons that explain nothing: the system's own failure (an orbit the plan lost, a plan it could not
lay). A found key target ``unmeasurable`` for one of them is a violation of ``unmeasured``."""


def key_target_reason_fault(report: Mapping[str, Any], scenario: Scenario, target: KeyTarget,
                            reason: str) -> str | None:
    """Why ``reason`` does not hold for a found, unmeasured ``target`` (None: confirmed, or a reason
    no geometry can refute: ``watchdog``, ``recalled``, ``vehicle_lost``, ``out_of_radio_reach``):

    - ``plan_error`` (``UNCONFIRMED_REASONS``): never a reason;
    - ``no_capable_vehicle``: wrong if a vehicle carries one of its sensors;
    - ``obstructed`` / ``keep_out``: wrong if :func:`clear_orbit` finds a safe circle;
    - ``beyond_endurance``: wrong if some capable vehicle had the time (:func:`spare_endurance`).
    """
    if reason in UNCONFIRMED_REASONS:
        return "that is the planner's own failure, not a reason"
    capable = [v for v in scenario.vehicles if v.sensors & target.sensors]
    if reason == "no_capable_vehicle":
        if not capable:
            return None
        return f"{capable[0].id} carries {sorted(capable[0].sensors & target.sensors)[0]}"
    if reason in ("obstructed", "keep_out"):
        orbit = clear_orbit(scenario, target)
        return None if orbit is None else _orbit_text(orbit)
    if reason == "beyond_endurance":
        spare = spare_endurance(report, scenario, target)
        if spare is not None:
            vid, need_s, left_s = spare
            return (f"{vid} had {left_s:.0f} s of endurance left after its flight, and flying out from "
                    f"home, orbiting and back takes at most {need_s:.0f} s")
    return None


ENDURANCE_MARGIN_S = 60.0
"""The reserve an agent keeps (``AgentParams.endurance_margin_s``): a vehicle had time for a task if its
flight plus the task left this much of its endurance."""


def spare_endurance(report: Mapping[str, Any], scenario: Scenario,
                    target: KeyTarget) -> tuple[str, float, float] | None:
    """A capable vehicle that could have measured ``target`` within its endurance, as ``(vehicle, the
    time it needs, the endurance it had left)``, or None. What it needs is an upper bound: straight from
    its start to the target and back (the vehicle is home at the end of its flight, any other point of
    its route is no farther on a detour than home and back), plus the survey orbit's time (the target's
    ``survey_time_s``, the orbit at most ``survey_radius_m`` or the turn radius from it), plus two full
    turns; left is its endurance less its flight (``mission_time_s``) and ``ENDURANCE_MARGIN_S``."""
    flights = report.get("vehicles", {})
    best: tuple[str, float, float] | None = None
    for v in scenario.vehicles:
        if not v.sensors & target.sensors or v.id not in flights:
            continue
        flown_s = float(flights[v.id].get("mission_time_s") or 0.0)
        r = max(v.turn_radius_m, target.survey_radius_m)
        out_m = math.dist(v.start_m[:2], target.position_m[:2]) + r
        turns_s = 2.0 * 2.0 * math.pi * v.turn_radius_m / v.speed_m_s
        need_s = 2.0 * out_m / v.speed_m_s + target.survey_time_s + turns_s
        left_s = v.endurance_s - flown_s - ENDURANCE_MARGIN_S
        if need_s <= left_s and (best is None or left_s - need_s > best[2] - best[1]):
            best = (v.id, need_s, left_s)
    return best


def check_loop(report: Mapping[str, Any], scenario: Scenario, pre: Preplan) -> list[Violation]:
    """``loop``: at most ``RELAUNCH_LIMIT`` relaunches of one vehicle for one task, one plan_error a task."""
    out: list[Violation] = []
    relaunched = Counter((str(e.get("vehicle")), str(e.get("id"))) for e in _events(report, "relaunched"))
    for (vid, tid), n in sorted(relaunched.items()):
        if n > RELAUNCH_LIMIT:
            out.append(Violation("loop", tid, f"{vid} relaunched for it {n} times (limit {RELAUNCH_LIMIT})"))
    errors: dict[str, Counter[str]] = {}
    first: dict[str, str] = {}
    for e in _events(report, "plan_error"):
        tid = str(e.get("id"))
        errors.setdefault(tid, Counter())[str(e.get("vehicle"))] += 1
        first.setdefault(tid, str(e.get("error", "")))
    for tid, by in sorted(errors.items()):
        n = sum(by.values())
        if n > 1:
            who = ", ".join(f"{v} x{k}" for v, k in sorted(by.items()))
            out.append(Violation("loop", tid, f"plan_error {n} times ({who}): {first[tid]}"))
    return out


CHECKS: dict[str, Check] = {
    "dropped": check_dropped,
    "makespan": check_makespan,
    "safety": check_safety,
    "unmeasured": check_unmeasured,
    "loop": check_loop,
}
CHECK_NAMES = tuple(CHECKS)
VIOLATION_NAMES = (*CHECK_NAMES, SLOW)
"""The table's columns of violations: the checks of a flown run, then ``slow`` (a run over its budget)."""


def judge(report: Mapping[str, Any], scenario: Scenario, pre: Preplan) -> list[Violation]:
    """Every check's violations, in ``CHECK_NAMES`` order."""
    return [v for check in CHECKS.values() for v in check(report, scenario, pre)]


# ---- an independent look at "obstructed" ------------------------------------------------------------
def _flight_altitudes_m(scenario: Scenario, n: int = 5) -> np.ndarray:
    """``n`` altitudes spanning what the scenario flies at (starts and areas)."""
    z = [v.start_m[2] for v in scenario.vehicles] + [a.altitude_m for a in scenario.areas]
    return np.linspace(min(z), max(z), n) if max(z) > min(z) else np.array([min(z)])


def _vehicle_orbit(scenario: Scenario, target: KeyTarget, v: Vehicle, margin_m: float,
                   n_points: int = 72) -> dict[str, Any] | None:
    """The clearest circle for ``v`` (module docstring), or None. Candidates: for each altitude, radii
    from the turn radius to the horizontal sensing reach there, centres on rings round the target
    (out to the reach less the radius) in 24 directions; every circle sampled at ``n_points``."""
    tx, ty, tz = target.position_m
    rho, rp = v.turn_radius_m, v.sensing_range_m
    cand: list[np.ndarray] = []  # rows: cx, cy, z, r
    for z in _flight_altitudes_m(scenario):
        dz = z - tz
        if abs(dz) >= rp:
            continue
        reach = math.sqrt(rp * rp - dz * dz) * (1.0 - 1e-6)
        if reach < rho:
            continue
        radii = rho + (reach - rho) * np.array([0.0, 0.1, 0.25, 0.45, 0.7])
        for r in radii:
            ecc = np.linspace(0.0, reach - r, 8)
            ang = np.linspace(0.0, 2 * math.pi, 24, endpoint=False)
            e, a = np.meshgrid(ecc, ang)
            xs, ys = tx + (e * np.cos(a)).ravel(), ty + (e * np.sin(a)).ravel()
            cand.append(np.column_stack([xs, ys, np.full(xs.shape, z), np.full(xs.shape, r)]))
    if not cand:
        return None
    c = np.unique(np.round(np.concatenate(cand), 3), axis=0)
    if not scenario.obstacles and not scenario.no_fly:
        best = 0
        clearance = math.inf
    else:
        phi = np.linspace(0.0, 2 * math.pi, n_points, endpoint=False)
        pts = np.stack([c[:, None, 0] + c[:, None, 3] * np.cos(phi),
                        c[:, None, 1] + c[:, None, 3] * np.sin(phi),
                        np.broadcast_to(c[:, None, 2], (len(c), n_points))], axis=-1)  # (C, P, 3)
        low = np.full(len(c), math.inf)
        if scenario.obstacles:
            low = clearance_matrix(pts, scenario.obstacles).min(axis=(1, 2))  # (C,)
        for zone in scenario.no_fly:  # a no-fly zone counts as an obstacle's surface (0 inside it)
            poly = shapely.Polygon(zone.polygon_m, zone.holes_m)
            d = shapely.distance(poly, shapely.points(pts[:, :, :2].reshape(-1, 2))).reshape(len(c), n_points)
            low = np.minimum(low, d.min(axis=1))
        best = int(np.argmax(low))
        clearance = float(low[best])
        if clearance < v.safety_radius_m + margin_m:
            return None
    cx, cy, cz, cr = (float(x) for x in c[best])
    return {"vehicle": v.id, "center_m": [round(cx, 1), round(cy, 1)], "altitude_m": round(cz, 1),
            "radius_m": round(cr, 1), "clearance_m": round(clearance, 1),
            "safety_radius_m": v.safety_radius_m}


def clear_orbit(scenario: Scenario, target: KeyTarget,
                margin_m: float = ORBIT_MARGIN_M) -> dict[str, Any] | None:
    """A circle some vehicle able to measure ``target`` could survey it from safely, or None.

    A candidate is a horizontal circle of radius >= the vehicle's turn radius, at an altitude between
    the lowest and highest the scenario flies at (starts, areas), every point of which has the target
    within the vehicle's sensing range (3D) and keeps ``R^s + margin_m`` from every obstacle's surface
    and every no-fly zone. Sampled, not exhaustive: None means no sampled circle is clear, an orbit
    returned is a witness.
    """
    for v in scenario.vehicles:
        if v.sensors & target.sensors:
            orbit = _vehicle_orbit(scenario, target, v, margin_m)
            if orbit is not None:
                return orbit
    return None


def _orbit_text(o: Mapping[str, Any]) -> str:
    return (f"{o['vehicle']} could orbit centre ({o['center_m'][0]:.0f}, {o['center_m'][1]:.0f}) radius "
            f"{o['radius_m']:.0f} m at {o['altitude_m']:.0f} m, {o['clearance_m']:.0f} m from every obstacle "
            f"(R^s {o['safety_radius_m']:g} m)")


# ---- one run ----------------------------------------------------------------------------------------
@dataclass
class SoakRun:
    """One (family, index) run: ``status`` is ``flown``, ``refused``, ``crashed`` or ``slow`` (killed
    over its budget: one ``slow`` violation, nothing else known of it)."""

    family: str
    index: int
    seed: int
    scenario: str
    status: str
    reason: str = ""
    violations: list[Violation] = field(default_factory=list)
    makespan_s: float = math.nan
    bound_s: float = math.nan
    preplan_makespan_s: float = math.nan
    sim_time_s: float = math.nan
    time_capped: bool = False
    wall_s: float = 0.0
    cpu_s: float = 0.0  # this process's CPU time for the run: comparable on a busy machine
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def ratio(self) -> float:
        """makespan / B (the makespan check's bound)."""
        return self.makespan_s / self.bound_s if self.bound_s > 0 else math.nan

    @property
    def preplan_ratio(self) -> float:
        """makespan / the pre-plan's makespan."""
        return self.makespan_s / self.preplan_makespan_s if self.preplan_makespan_s > 0 else math.nan

    def by_check(self) -> dict[str, list[Violation]]:
        return {name: [v for v in self.violations if v.check == name] for name in VIOLATION_NAMES}

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["violations"] = [asdict(v) for v in self.violations]
        d["ratio"] = self.ratio
        d["preplan_ratio"] = self.preplan_ratio
        return dict(jsonable(d))


_COUNTED = ("inserted", "relaunched", "plan_error", "unmeasurable", "area_abandoned", "unable", "released",
            "correction_started", "found_key_target", "orbit_skipped", "trimmed", "lines_dropped")


def soak_plan(scenario: Scenario, generations: int = DEFAULT_GENERATIONS) -> Plan:
    """The pre-plan of a soak run (raises what the pre-plan raises)."""
    plan, _ = preplan(scenario, generations=generations)
    return plan


def soak_scenario(scenario: Scenario, *, family: str = "-", index: int = 0, seed: int = 0,
                  generations: int = DEFAULT_GENERATIONS, params: SimParams | None = None,
                  plan: Plan | None = None, profile: Profile | None = None) -> SoakRun:
    """Pre-plan (unless ``plan``), fly with correction, report and judge one scenario; never raises
    for a refused pre-plan or a crash (they become the run's status)."""
    t0 = _clock()
    run = SoakRun(family, index, seed, scenario.name, "flown")
    try:
        if plan is None:
            plan = soak_plan(scenario, generations)
    except ComapError as exc:
        run.status, run.reason = "refused", _first_line(exc)
        return _stamp(run, t0)
    except Exception as exc:  # a finding: counted, the soak goes on
        return _crashed(run, exc, t0)
    try:
        fac = factory_for(scenario, correction=True, profile=profile)
        res = FleetSim(scenario, plan, params=params, agent_factory=fac, agent_kind=fac.agent_kind).run()
        res.preplan = {"makespan_s": round(float(plan.makespan_s), 3)}
        report = build_report(res)
        pre = Preplan.of(plan, scenario)
        run.violations = judge(report, scenario, pre)
        run.bound_s, _ = makespan_bound_s(report, pre)
    except Exception as exc:  # a finding: counted, the soak goes on
        return _crashed(run, exc, t0)
    run.makespan_s = float(report["makespan_s"])
    run.preplan_makespan_s = float(plan.makespan_s)
    run.sim_time_s = float(report["sim_time_s"])
    run.time_capped = bool(report["time_capped"])
    kinds = Counter(str(e.get("kind")) for e in report["events"])
    run.counts = {k: kinds[k] for k in _COUNTED if kinds[k]}
    return _stamp(run, t0)


def _clock() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def _stamp(run: SoakRun, t0: tuple[float, float]) -> SoakRun:
    run.wall_s = time.perf_counter() - t0[0]
    run.cpu_s = time.process_time() - t0[1]
    return run


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return (text[0] if text else type(exc).__name__)[:300]


def _crashed(run: SoakRun, exc: BaseException, t0: tuple[float, float]) -> SoakRun:
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" at {Path(frames[-1].filename).name}:{frames[-1].lineno}" if frames else ""
    run.status, run.reason = "crashed", f"{type(exc).__name__}: {_first_line(exc)}{where}"
    return _stamp(run, t0)


def soak_job(family: str, index: int, seed: int = 0, generations: int = DEFAULT_GENERATIONS,
             profile: Profile | None = None) -> SoakRun:
    """Scenario ``index`` of ``family`` (seed ``seed``): generated, then :func:`soak_scenario`."""
    t0 = _clock()
    name = _name(family, index)
    try:
        scenario = adversarial_scenario(family, index, seed)
    except ScenarioError as exc:
        run = SoakRun(family, index, seed, name, "refused", reason=_first_line(exc))
        return _stamp(run, t0)
    except Exception as exc:
        return _crashed(SoakRun(family, index, seed, name, "crashed"), exc, t0)
    return soak_scenario(scenario, family=family, index=index, seed=seed, generations=generations,
                         profile=profile)


def soak_cases(scenarios: int, families: Sequence[str]) -> list[tuple[str, int]]:
    """Run ``k`` is family ``families[k % F]``, index ``k // F``: N scenarios spread evenly."""
    return [(families[k % len(families)], k // len(families)) for k in range(scenarios)]


def run_soak(scenarios: int, families: Sequence[str] | None = None, *, seed: int = 0, jobs: int = 1,
             generations: int = DEFAULT_GENERATIONS,
             progress: Callable[[SoakRun], None] | None = None,
             budget_cpu_s: float | None = DEFAULT_BUDGET_CPU_S, budget_wall_s: float | None = None,
             job: Callable[[str, int, int, int], SoakRun] | None = None) -> list[SoakRun]:
    """``scenarios`` runs over ``families`` (default all, :func:`soak_cases`), up to ``jobs`` at once,
    each in a child process of its own within ``budget_cpu_s`` of CPU and ``budget_wall_s`` of wall
    time (default ``DEFAULT_BUDGET_WALL_FACTOR`` x the CPU budget); a run over either is killed and
    returned as status ``slow``. ``budget_cpu_s=None``: no budget, the runs in this process one after
    the other (``jobs`` ignored). ``job``: what one run is (default :func:`soak_job`). Runs come back
    in case order; ``progress`` sees each as it ends."""
    fams = list(families or FAMILIES)
    unknown = [f for f in fams if f not in FAMILIES]
    if unknown:
        raise ValueError(f"unknown families {unknown}; families: {', '.join(FAMILIES)}")
    for name, value in (("budget_cpu_s", budget_cpu_s), ("budget_wall_s", budget_wall_s)):
        if value is not None and not value > 0:
            raise ValueError(f"{name} must be > 0, got {value}")
    cases = soak_cases(scenarios, fams)
    run_one = job or soak_job
    if budget_cpu_s is None:
        runs: list[SoakRun] = []
        for fam, i in cases:
            runs.append(run_one(fam, i, seed, generations))
            if progress:
                progress(runs[-1])
        return runs
    wall_s = budget_wall_s if budget_wall_s is not None else DEFAULT_BUDGET_WALL_FACTOR * budget_cpu_s
    return _run_budgeted(cases, seed, generations, max(1, jobs), budget_cpu_s, wall_s, run_one, progress)


@dataclass
class _Child:
    k: int
    family: str
    index: int
    proc: Any  # multiprocessing's Process of the fork context
    conn: Connection
    started_s: float
    result: SoakRun | None = None


def _child_main(conn: Connection, run_one: Callable[[str, int, int, int], SoakRun], family: str, index: int,
                seed: int, generations: int, budget_cpu_s: float) -> None:
    """One run in a child: the kernel stops it (SIGXCPU, then SIGKILL) past ``budget_cpu_s`` of CPU."""
    soft = max(1, math.ceil(budget_cpu_s))
    resource.setrlimit(resource.RLIMIT_CPU, (soft, soft + 5))
    try:
        run = run_one(family, index, seed, generations)
    except BaseException as exc:  # noqa: BLE001 - a finding, sent back as a crash
        run = _crashed(SoakRun(family, index, seed, _name(family, index), "crashed"), exc, _clock())
    conn.send(run)
    conn.close()


def _name(family: str, index: int) -> str:
    return f"adv-{family.replace('_', '-')}-{index}"


def slow_run(family: str, index: int, seed: int, detail: str, wall_s: float, cpu_s: float) -> SoakRun:
    """The run of a child killed over its budget: status ``slow``, one ``slow`` violation."""
    name = _name(family, index)
    return SoakRun(family, index, seed, name, SLOW, reason=detail, violations=[Violation(SLOW, name, detail)],
                   wall_s=wall_s, cpu_s=cpu_s)


def _run_budgeted(cases: Sequence[tuple[str, int]], seed: int, generations: int, jobs: int,
                  budget_cpu_s: float, budget_wall_s: float, run_one: Callable[[str, int, int, int], SoakRun],
                  progress: Callable[[SoakRun], None] | None) -> list[SoakRun]:
    ctx = multiprocessing.get_context("fork")
    todo = list(enumerate(cases))[::-1]
    live: list[_Child] = []
    done: dict[int, SoakRun] = {}

    def finish(ch: _Child, run: SoakRun) -> None:
        live.remove(ch)
        ch.conn.close()
        ch.proc.join(5.0)
        if ch.proc.is_alive():
            ch.proc.kill()
            ch.proc.join()
        done[ch.k] = run
        if progress:
            progress(run)

    while todo or live:
        while todo and len(live) < jobs:
            k, (fam, i) = todo.pop()
            parent, child = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_child_main, daemon=True,
                               args=(child, run_one, fam, i, seed, generations, budget_cpu_s))
            proc.start()
            child.close()
            live.append(_Child(k, fam, i, proc, parent, time.perf_counter()))
        now = time.perf_counter()
        timeout = max(0.0, min(ch.started_s + budget_wall_s for ch in live) - now)
        wait([ch.conn for ch in live] + [ch.proc.sentinel for ch in live], timeout=min(timeout, 1.0))
        for ch in list(live):
            elapsed = time.perf_counter() - ch.started_s
            if ch.conn.poll():
                try:
                    finish(ch, ch.conn.recv())
                    continue
                except (EOFError, OSError):
                    pass  # died before it said anything: below
            if not ch.proc.is_alive():
                code = ch.proc.exitcode
                if code in (-signal.SIGXCPU, -signal.SIGKILL):
                    detail = f"over its CPU budget of {budget_cpu_s:g} s (killed)"
                    finish(ch, slow_run(ch.family, ch.index, seed, detail, elapsed, budget_cpu_s))
                else:
                    run = SoakRun(ch.family, ch.index, seed, _name(ch.family, ch.index), "crashed",
                                  reason=f"the run's process ended with exit code {code}", wall_s=elapsed)
                    finish(ch, run)
            elif elapsed >= budget_wall_s:
                ch.proc.kill()
                detail = f"over its wall budget of {budget_wall_s:g} s (killed)"
                finish(ch, slow_run(ch.family, ch.index, seed, detail, elapsed, 0.0))
    return [done[k] for k in range(len(cases))]


def progress_line(r: SoakRun) -> str:
    if r.status != "flown":  # refused, crashed, slow: the reason says it all
        return f"{r.scenario}: {r.status}: {r.reason}"
    per = Counter(v.check for v in r.violations)
    viol = ", ".join(f"{k} {per[k]}" for k in CHECK_NAMES if per[k]) or "no violation"
    return (f"{r.scenario}: {viol}; makespan {r.makespan_s:.0f} s (x{r.ratio:.2f} of B, "
            f"x{r.preplan_ratio:.2f} of the pre-plan), {r.sim_time_s:.0f} s simulated in {r.wall_s:.1f} s "
            f"({r.cpu_s:.1f} s CPU)")


# ---- summaries --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FamilyRow:
    family: str
    runs: int
    refused: int
    crashed: int
    runs_with: dict[str, int]  # check (VIOLATION_NAMES) -> flown or slow runs with at least one violation
    violations: dict[str, int]  # check -> violations
    worst_ratio: float
    worst_preplan_ratio: float
    wall_s: float
    cpu_s: float


def soak_table(runs: Sequence[SoakRun]) -> list[FamilyRow]:
    """One row per family (in ``FAMILIES`` order), then ``all``."""
    fams = [f for f in FAMILIES if any(r.family == f for r in runs)]
    fams += sorted({r.family for r in runs} - set(fams))

    def row(name: str, rs: Sequence[SoakRun]) -> FamilyRow:
        flown = [r for r in rs if r.status == "flown"]
        judged = [r for r in rs if r.status in ("flown", SLOW)]
        ratios = [r.ratio for r in flown if math.isfinite(r.ratio)]
        pre = [r.preplan_ratio for r in flown if math.isfinite(r.preplan_ratio)]
        return FamilyRow(
            name, len(rs), sum(r.status == "refused" for r in rs), sum(r.status == "crashed" for r in rs),
            {c: sum(1 for r in judged if r.by_check()[c]) for c in VIOLATION_NAMES},
            {c: sum(len(r.by_check()[c]) for r in judged) for c in VIOLATION_NAMES},
            max(ratios, default=math.nan), max(pre, default=math.nan), sum(r.wall_s for r in rs),
            sum(r.cpu_s for r in rs),
        )

    return [row(f, [r for r in runs if r.family == f]) for f in fams] + [row("all", runs)]


def _cell(row: FamilyRow, check: str) -> str:
    n, k = row.runs_with[check], row.violations[check]
    return "0" if k == 0 else f"{n} ({k})"


TABLE_HEADER = ("family", "runs", "refused", "crashed", *VIOLATION_NAMES, "worst makespan/B",
                "worst makespan/pre-plan", "wall s", "cpu s")


def _ratio(x: float) -> str:
    return "-" if math.isnan(x) else f"{x:.2f}"


def table_rows(rows: Sequence[FamilyRow]) -> list[tuple[str, ...]]:
    """The table's cells: a check's cell is ``runs with a violation (violations)``."""
    return [
        (r.family, str(r.runs), str(r.refused), str(r.crashed), *(_cell(r, c) for c in VIOLATION_NAMES),
         _ratio(r.worst_ratio), _ratio(r.worst_preplan_ratio), f"{r.wall_s:.0f}",
         f"{r.cpu_s:.0f}" if r.cpu_s > 0 else "-")
        for r in rows
    ]


def totals_line(runs: Sequence[SoakRun], elapsed_s: float | None = None) -> str:
    """One line: runs, refused, crashed, slow, violations per check."""
    total = soak_table(runs)[-1]
    slow = total.runs_with[SLOW]
    flown = total.runs - total.refused - total.crashed - slow
    n_viol = sum(total.violations.values())
    bad = sum(1 for r in runs if r.status in ("flown", SLOW) and r.violations)
    per = ", ".join(f"{c} {total.violations[c]}" for c in VIOLATION_NAMES)
    took = "" if elapsed_s is None else f"; {elapsed_s:.0f} s wall"
    return (f"soak: {total.runs} runs ({flown} flown, {total.refused} refused, {total.crashed} crashed, "
            f"{slow} slow): {n_viol} violations in {bad} runs ({per}){took}")


def soak_markdown(runs: Sequence[SoakRun], *, seed: int, generations: int, jobs: int, elapsed_s: float | None,
                  command: str, examples: int = 3, budget_cpu_s: float | None = DEFAULT_BUDGET_CPU_S,
                  budget_wall_s: float | None = None) -> str:
    """The ``## Soak`` section: what was run, the families, the invariants, the table, examples.
    ``elapsed_s``: the soak's wall time (None: not known, e.g. replayed from a ``--json`` file)."""
    rows = soak_table(runs)
    lines = [
        SECTION_TITLE,
        "",
        f"Generated by `{command}` (`experiments/soak.py`). Each run is scenario `index` of an adversarial "
        f"family (`common.adversarial.adversarial_scenario(family, index, seed={seed})`: the paper's shape, "
        "3-6 vehicles of the shipped airframes, 4-10 areas, key targets and obstacles, each family breaking "
        f"one comfort of `random_scenario` on purpose), pre-planned by the GA ({generations} generations), "
        "flown in the in-process simulator with the real agent and the joint trajectory correction, its "
        "run report judged by five invariants. `comap-sim soak` exits 0 whatever it finds: it measures. "
        + (f"Each run has a budget of {budget_cpu_s:g} s of CPU and "
           f"{budget_wall_s if budget_wall_s is not None else DEFAULT_BUDGET_WALL_FACTOR * budget_cpu_s:g} s "
           "of wall time (`--budget`, `--wall-budget`) in a process of its own; one over it is killed "
           "and counted `slow`." if budget_cpu_s is not None else "The runs had no budget (`--budget 0`)."),
        "",
        "Families (what each stresses):",
        "",
    ]
    lines += [f"- `{f}`: {family_doc(f)}" for f in FAMILIES]
    lines += [
        "",
        "Invariants (a run's violations of each; `experiments/soak.py` has the exact rules):",
        "",
        "- `dropped`: every pre-planned area and every found key target ends in a terminal state: from the "
        "report's task ledger when it has one (area `mapped`/`abandoned`, key target "
        "`measured`/`unmeasurable`/`unfound`, ring `surveyed`/`abandoned`; `abandoned` and `unmeasurable` "
        "with a reason); otherwise an area mapped by no vehicle without an `area_abandoned` event, or a "
        "found key target never measured without an `unmeasurable` event, is dropped. An area's reason is "
        "checked: `no_capable_vehicle` is wrong if a vehicle can map it, `keep_out` if no obstacle or "
        "no-fly zone comes within a detour's reach of it (the mappers' largest `R^s` + 2 turn radii + "
        f"{ORBIT_MARGIN_M:g} m).",
        f"- `makespan`: `makespan_s <= {MAKESPAN_FACTOR:g} * B`, `B = max over vehicles v of B_v`, `B_v` = "
        "`T_v` (v's pre-planned flight time) plus `max(0, added_s)` of each of v's inserted events, a "
        "`relaunched` event at `t` first raising `B_v` to `t`: the pre-plan plus what the agents valued "
        "each inserted task at (a relaunch's `added_s` is its whole flight, sent out at `t`).",
        "- `safety`: no safety episode (inside `R^s` of an obstacle's surface or of a no-fly zone, or a "
        "pair closer than the larger `R^s`), and no pre-planned line inside its vehicle's keep-out of the "
        "known hazards (no-fly zones and known obstacles grown by `R^s` + 11 m).",
        "- `unmeasured`: every found key target measured, or `unmeasurable` with a reason each checked "
        "independently: `plan_error` is never one (the planner's own failure); `no_capable_vehicle` is "
        "wrong if a vehicle carries its sensor; `obstructed` / `keep_out` are wrong if a vehicle carrying "
        "its sensor could fly a circle of radius >= its turn radius, at an altitude the scenario flies at, "
        f"seeing the target from every point (within `R^p`) and keeping `R^s` + {ORBIT_MARGIN_M:g} m from "
        "every obstacle and no-fly zone (sampled circles); `beyond_endurance` is wrong if a capable "
        "vehicle's flight left "
        f"time (less the agents' {ENDURANCE_MARGIN_S:g} s reserve) to fly from its start to the target, "
        "orbit it for its survey time and fly back, plus two full turns. Operational reasons (`watchdog`, "
        "`recalled`, `vehicle_lost`, `out_of_radio_reach`, `deadline`) are not refuted by geometry.",
        f"- `loop`: at most {RELAUNCH_LIMIT} `relaunched` of one vehicle for one task; at most one "
        "`plan_error` per task.",
        "- `slow`: the run ended within its CPU and wall budget (a run killed over it has no other "
        "verdict).",
        "",
        "A cell is `runs with a violation (violations)`; `refused`: the validator or the pre-plan refused "
        "the scenario; `crashed`: an exception while planning, flying or judging; `worst makespan/B`: the "
        "largest makespan over its bound `B` (`worst makespan/pre-plan`: over the pre-plan's makespan); "
        "`wall s` / `cpu s`: the runs' wall and CPU time, pre-plan included (on a busy machine the CPU time "
        "is what a run costs).",
        "",
        "| " + " | ".join(TABLE_HEADER) + " |",
        "|" + "---|" * len(TABLE_HEADER),
    ]
    for cells in table_rows(rows):
        lines.append("| " + " | ".join(cells) + " |")
    took = (f"Wall time {elapsed_s:.0f} s with {jobs} processes" if elapsed_s is not None else
            f"The runs took {sum(r.wall_s for r in runs):.0f} s of wall time together")
    cpu = sum(r.cpu_s for r in runs)
    took += f" ({cpu:.0f} s of CPU)" if cpu > 0 else ""
    lines += ["", f"{totals_line(runs)}. {took}, on {platform.processor() or platform.machine()} "
                  f"({os.cpu_count()} cores)."]
    shown: list[str] = []
    for check in VIOLATION_NAMES:
        vs = [(r, v) for r in runs if r.status in ("flown", SLOW) for v in r.violations if v.check == check]
        for r, v in vs[:examples]:
            about = r.scenario if v.subject == r.scenario else f"{r.scenario} {v.subject}"
            shown.append(f"- `{check}` {about}: {v.detail}")
    refusals = Counter((r.family, r.status, r.reason[:160]) for r in runs if r.status not in ("flown", SLOW))
    for (fam, status, reason), n in sorted(refusals.items()):
        shown.append(f"- {status} `{fam}` x{n}: {reason}")
    if shown:
        head = f"Examples (the first {examples} of each check, then every refusal and crash):"
        lines += ["", head, "", *shown]
    return "\n".join(lines) + "\n"


def write_soak_section(path: Path, text: str) -> Path:
    """Replace the ``## Soak`` section of ``path`` (up to the next ``## `` heading) or append it."""
    return replace_section(path, SECTION_TITLE, text)


def runs_jsonl(runs: Sequence[SoakRun]) -> str:
    """One JSON line per run (``comap-sim soak --json``)."""
    return "".join(json.dumps(r.to_json(), separators=(",", ":"), allow_nan=False) + "\n" for r in runs)


def runs_from_jsonl(text: str, source: str = "<jsonl>") -> list[SoakRun]:
    """The runs of :func:`runs_jsonl`'s text back (``comap-sim soak --replay``); ``ValueError`` naming the
    line for anything else."""
    runs = []
    names = {f.name for f in fields(SoakRun)}
    for k, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            d = json.loads(line)
            kept = {key: value for key, value in d.items() if key in names}
            kept["violations"] = [Violation(str(v["check"]), str(v["subject"]), str(v["detail"]))
                                  for v in d.get("violations", [])]
            for key in ("makespan_s", "bound_s", "preplan_makespan_s", "sim_time_s"):
                kept[key] = float(kept.get(key, math.nan))  # "nan" strings back to floats
            runs.append(SoakRun(**kept))
        except (ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{source}:{k}: not a soak run: {exc}") from None
    return runs
