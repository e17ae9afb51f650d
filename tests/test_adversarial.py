"""The soak's judge: adversarial scenario families (``common.adversarial``) really have their hazard,
the invariant checks (``experiments.soak``) catch hand-made violations and pass clean runs, and one tiny
scenario goes through the whole soak."""

from __future__ import annotations

import copy
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely

from common.adversarial import FAMILIES, GAS_TAG, adversarial_data, adversarial_scenario
from common.coverage import is_convex
from common.errors import ScenarioError
from common.scenario import obstacle_clearance_m, parse_scenario
from common.types import KeyTarget, Scenario, Vehicle
from experiments import sim_cli, soak
from experiments.runs import preplan
from experiments.soak import (
    CHECK_NAMES,
    MAKESPAN_FACTOR,
    Preplan,
    SoakRun,
    Violation,
    check_dropped,
    check_loop,
    check_makespan,
    check_safety,
    check_unmeasured,
    clear_orbit,
    keep_out_entries,
    makespan_bound_s,
    soak_markdown,
    soak_scenario,
    soak_table,
    totals_line,
    write_soak_section,
)

INDICES = (0, 1, 2)


# ---- geometry the tests compute for themselves -------------------------------------------------------
def _capable(sc: Scenario, tags: frozenset[str]) -> list[Vehicle]:
    return [v for v in sc.vehicles if v.sensors & tags]


def _boundary_distance_m(x: float, y: float, poly: tuple[tuple[float, float], ...]) -> float:
    best = math.inf
    for k in range(len(poly)):
        (ax, ay), (bx, by) = poly[k], poly[(k + 1) % len(poly)]
        dx, dy = bx - ax, by - ay
        t = min(1.0, max(0.0, ((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy)))
        best = min(best, math.hypot(x - ax - t * dx, y - ay - t * dy))
    return best


def _inside(x: float, y: float, poly: tuple[tuple[float, float], ...]) -> bool:
    return all((bx - ax) * (y - ay) - (by - ay) * (x - ax) > 0.0
               for (ax, ay), (bx, by) in zip(poly, poly[1:] + poly[:1], strict=True))


def _min_width_m(poly: tuple[tuple[float, float], ...]) -> float:
    """A convex polygon's width: the least, over its edges, of the farthest vertex from the edge's line."""
    p = np.asarray(poly, dtype=float)
    out = math.inf
    for k in range(len(p)):
        a, b = p[k], p[(k + 1) % len(p)]
        e = (b - a) / np.linalg.norm(b - a)
        out = min(out, float(np.max(np.abs((p[:, 0] - a[0]) * e[1] - (p[:, 1] - a[1]) * e[0]))))
    return out


def _circle_clearance_m(sc: Scenario, cx: float, cy: float, r: float, z: float) -> float:
    phi = np.linspace(0.0, 2 * math.pi, 360, endpoint=False)
    return min(obstacle_clearance_m((cx + r * math.cos(a), cy + r * math.sin(a), z), o)
               for a in phi for o in sc.obstacles)


def _escapes(sc: Scenario, v: Vehicle) -> bool:
    """A full-rate turn circle from the start (left or right) keeps R^s from every obstacle."""
    x, y, z = v.start_m
    h, rho = v.start_heading_rad, v.turn_radius_m
    for side in (1.0, -1.0):
        cx, cy = x - side * rho * math.sin(h), y + side * rho * math.cos(h)
        if not sc.obstacles or _circle_clearance_m(sc, cx, cy, rho, z) >= v.safety_radius_m:
            return True
    return False


# ---- each family's hazard -------------------------------------------------------------------------
def _in_keep_out(sc: Scenario) -> bool:
    for kt in sc.key_targets:
        rs = min(v.safety_radius_m for v in _capable(sc, kt.sensors))
        if any(0.0 < obstacle_clearance_m(kt.position_m, o) < rs for o in sc.obstacles):
            return True
    return False


def _orbit_crosses(sc: Scenario) -> bool:
    max_rs = max(v.safety_radius_m for v in sc.vehicles)
    for kt in sc.key_targets:
        if not sc.obstacles or min(obstacle_clearance_m(kt.position_m, o) for o in sc.obstacles) <= max_rs:
            continue
        x, y, _ = kt.position_m
        able = _capable(sc, kt.sensors)
        orbits = [(max(kt.survey_radius_m, v.turn_radius_m), v.safety_radius_m) for v in able]
        if all(_circle_clearance_m(sc, x, y, r, 120.0) < rs for r, rs in orbits):
            return True
    return False


def _on_edge(sc: Scenario, n: int = 2) -> bool:
    on = [kt for kt in sc.key_targets
          if any(_boundary_distance_m(*kt.position_m[:2], a.polygon_m) <= 1.0 for a in sc.areas)]
    return len(on) >= n


def _beyond_endurance(sc: Scenario) -> bool:
    long = [kt for kt in sc.key_targets if kt.survey_time_s > 60.0]
    if len(long) < 4:
        return False
    spread = max(math.dist(a.position_m, b.position_m) for a in long for b in long)
    endurance = max(v.endurance_s for v in _capable(sc, long[0].sensors))
    return sum(kt.survey_time_s for kt in long) > endurance and spread <= 800.0


def _one_far(sc: Scenario) -> bool:
    """A key target (tagged ``gas``) only one vehicle can measure, found far from that vehicle's start."""
    diag = math.hypot(sc.region.width_m, sc.region.height_m)
    for kt in sc.key_targets:
        able = _capable(sc, kt.sensors)
        far = len(able) == 1 and math.dist(able[0].start_m[:2], kt.position_m[:2]) >= 0.4 * diag
        if far and GAS_TAG in kt.sensors:
            return True
    return False


def _near_launch(sc: Scenario) -> bool:
    max_rs = max(v.safety_radius_m for v in sc.vehicles)
    gaps = [math.hypot(v.start_m[0] - o.center_m[0], v.start_m[1] - o.center_m[1]) - o.radius_m
            for v in sc.vehicles for o in sc.obstacles]
    return bool(gaps) and min(gaps) <= max_rs + 130.0


def _across_lines(sc: Scenario) -> bool:
    for o in sc.obstacles:
        for a in sc.areas:
            if not _inside(o.center_m[0], o.center_m[1], a.polygon_m):
                continue
            mappers = [v for v in sc.vehicles if a.mappable_by(v)]
            spacing = max(v.swath_width_m * (1.0 - a.overlap) for v in mappers)
            if o.radius_m + min(v.safety_radius_m for v in mappers) >= spacing:
                return True
    return False


def _thin(sc: Scenario) -> bool:
    thin = [a for a in sc.areas
            if _min_width_m(a.polygon_m) < min(v.swath_width_m for v in sc.vehicles if a.mappable_by(v))]
    return len(thin) >= math.ceil(len(sc.areas) / 2)


def _single_mapper(sc: Scenario) -> bool:
    return sum(1 for a in sc.areas if sum(a.mappable_by(v) for v in sc.vehicles) == 1) >= 2


def _known_hazards(sc: Scenario) -> bool:
    """No-fly zones and known towers, every tower inside an area, and an area drawn as a field."""
    shaped = any(a.holes_m or not is_convex(list(a.polygon_m)) for a in sc.areas)
    towers_in = all(any(_inside_any(o.center_m[0], o.center_m[1], a) for a in sc.areas)
                    for o in sc.known_obstacles)
    return bool(sc.no_fly) and bool(sc.known_obstacles) and towers_in and shaped


def _facing(sc: Scenario) -> bool:
    """Two starts 150-450 m apart, each headed within 45 degrees of the other's bearing."""
    for i, u in enumerate(sc.vehicles):
        for w in sc.vehicles[i + 1:]:
            dx, dy = w.start_m[0] - u.start_m[0], w.start_m[1] - u.start_m[1]
            bearing = math.atan2(dy, dx)
            off_u = abs(math.remainder(u.start_heading_rad - bearing, 2.0 * math.pi))
            off_w = abs(math.remainder(w.start_heading_rad - bearing - math.pi, 2.0 * math.pi))
            if 150.0 - 1.0 <= math.hypot(dx, dy) <= 450.0 + 1.0 and max(off_u, off_w) <= math.radians(45.0):
                return True
    return False


def _inside_any(x: float, y: float, area: Any) -> bool:
    return bool(shapely.Polygon(area.polygon_m, area.holes_m).contains(shapely.Point(x, y)))


def _islands(sc: Scenario) -> bool:
    """At launch the fleet splits into groups that hear within and never across (min of the two ranges)."""
    vs = sc.vehicles
    n = len(vs)
    hear = [[math.dist(a.start_m, b.start_m) <= min(a.comm_range_m, b.comm_range_m) for b in vs] for a in vs]
    group = list(range(n))
    for _ in range(n):
        for i in range(n):
            for j in range(n):
                if hear[i][j]:
                    group[i] = group[j] = min(group[i], group[j])
    groups = set(group)
    far = max(v.comm_range_m for v in vs)
    across = all(math.dist(vs[i].start_m, vs[j].start_m) > far
                 for i in range(n) for j in range(n) if group[i] != group[j])
    return len(groups) >= 2 and across


PROPERTIES = {
    "target_in_obstacle": _in_keep_out,
    "target_beside_obstacle": _orbit_crosses,
    "target_on_area_edge": _on_edge,
    "targets_beyond_endurance": _beyond_endurance,
    "target_one_far_airframe": _one_far,
    "obstacle_near_launch": _near_launch,
    "obstacle_across_lines": _across_lines,
    "radio_islands": _islands,
    "thin_tiny_areas": _thin,
    "single_mapper_area": _single_mapper,
    "known_hazards": _known_hazards,
    "facing_starts": _facing,
}


def test_every_family_has_a_property_test_and_a_docstring() -> None:
    assert set(PROPERTIES) | {"shared_launch", "mixed"} == set(FAMILIES)
    assert all((f.__doc__ or "").strip() for f in FAMILIES.values())


@pytest.mark.parametrize("family", sorted(set(FAMILIES) - {"shared_launch"}))
def test_family_scenarios_are_valid_deterministic_and_have_their_hazard(family: str) -> None:
    for i in INDICES:
        data = adversarial_data(family, i)
        assert adversarial_data(family, i) == data  # same (family, index, seed): same scenario
        sc = parse_scenario(copy.deepcopy(data))  # raises if the validator refuses it
        assert adversarial_scenario(family, i) == sc
        assert 3 <= len(sc.vehicles) <= 6 and len(sc.areas) >= 4 and sc.key_targets
        kinds = {v.kind for v in sc.vehicles}
        assert kinds == {"fixed_wing", "multirotor"}
        if family == "mixed":
            hazards = [name for name, has in PROPERTIES.items() if name != "target_on_area_edge" and has(sc)]
            assert len(hazards) + _on_edge(sc, 1) >= 2, (i, hazards)
        else:
            assert PROPERTIES[family](sc), (family, i)
        # no vehicle doomed at take-off: no start inside a keep-out, a clear turn circle from each
        max_rs = max(v.safety_radius_m for v in sc.vehicles)
        for v in sc.vehicles:
            assert all(obstacle_clearance_m(v.start_m, o) >= max_rs + 10.0 - 1.0 for o in sc.obstacles)
            assert _escapes(sc, v), (family, i, v.id)
    assert adversarial_data(family, 0) != adversarial_data(family, 1)
    assert adversarial_data(family, 0, seed=1) != adversarial_data(family, 0)


def test_shared_launch_puts_every_start_within_60_m_of_one_point() -> None:
    for i in INDICES:
        data = adversarial_data("shared_launch", i)
        xy = np.array([v["start"][:2] for v in data["vehicles"]], dtype=float)
        # the smallest disc holding every start (a fine grid round their centroid) has radius <= 60 m
        g = np.linspace(-60.0, 60.0, 241)
        cx, cy = np.meshgrid(xy[:, 0].mean() + g, xy[:, 1].mean() + g)
        far = np.max(np.hypot(cx[..., None] - xy[:, 0], cy[..., None] - xy[:, 1]), axis=-1)
        assert far.min() <= 60.5
        gaps = [math.dist(a, b) for k, a in enumerate(xy) for b in xy[k + 1:]]
        assert min(gaps) >= 8.0
        try:
            parse_scenario(data)
        except ScenarioError as exc:  # today's validator: starts closer than the safety radius
            assert all("closer than the safety radius" in f.message for f in exc.faults), exc


def test_target_in_obstacle_holds_truly_obstructed_targets_and_merely_awkward_ones() -> None:
    """The independent orbit search finds a safe offset orbit for a target beside a tower, none for a
    target under a dome: both kinds are drawn."""
    verdicts = set()
    for i in range(3):
        sc = adversarial_scenario("target_in_obstacle", i)
        for kt in sc.key_targets:
            rs = min(v.safety_radius_m for v in _capable(sc, kt.sensors))
            if any(obstacle_clearance_m(kt.position_m, o) < rs for o in sc.obstacles):
                verdicts.add(clear_orbit(sc, kt) is None)
    assert verdicts == {True, False}


# ---- the checks on hand-made reports ----------------------------------------------------------------
def _scenario(obstacles: list[dict[str, Any]] | None = None) -> Scenario:
    return parse_scenario({
        "name": "judge", "region": {"width": 2000, "height": 2000},
        "vehicles": [
            {"id": "U1", "airframe": "multirotor-b", "start": [100, 100, 100, 0]},
            {"id": "U2", "airframe": "fixed-wing-a", "start": [100, 400, 100, 0]},
        ],
        "areas": [{"id": "A1", "polygon": [[500, 500], [900, 500], [900, 900], [500, 900]], "altitude": 120,
                   "sensors": ["rgb"]}],
        "key_targets": [{"id": "D1", "position": [1000, 1000, 0], "sensors": ["thermal"],
                         "survey_radius": 60}],
        "obstacles": obstacles or [],
    })


PRE = Preplan({"U1": 1000.0, "U2": 800.0}, frozenset({"A1"}))


def _report(**changes: Any) -> dict[str, Any]:
    rep: dict[str, Any] = {
        "makespan_s": 1000.0,
        "vehicles": {"U1": {"tasks": ["A1", "D1"]}, "U2": {"tasks": []}},
        "areas": {"A1": {"by": "U1", "coverage": 0.98}},
        "key_targets": {"D1": {"found_by": "U2", "found_at_s": 300.0, "measured_by": "U1"}},
        "safety_violations": 0,
        "safety_episodes": [],
        "events": [],
    }
    rep.update(changes)
    return rep


def test_checks_pass_a_clean_run() -> None:
    sc = _scenario()
    for check in (check_dropped, check_makespan, check_safety, check_unmeasured, check_loop):
        assert check(_report(), sc, PRE) == []


def test_dropped_flags_an_area_nobody_mapped_and_a_found_target_never_measured() -> None:
    sc = _scenario()
    rep = _report(areas={"A1": {"by": None, "coverage": 0.0}},
                  key_targets={"D1": {"found_by": "U2", "found_at_s": 300.0, "measured_by": None}})
    assert [(v.check, v.subject) for v in check_dropped(rep, sc, PRE)] == [("dropped", "A1"),
                                                                           ("dropped", "D1")]
    # an event giving the reason makes them terminal (abandoned, unmeasurable)
    rep["events"] = [{"t": 5.0, "vehicle": "U1", "kind": "area_abandoned", "id": "A1", "reason": "keep_out"},
                     {"t": 6.0, "vehicle": "U2", "kind": "unmeasurable", "id": "D1",
                      "reason": "no_capable_vehicle"}]
    assert check_dropped(rep, sc, PRE) == []
    rep["events"][0]["reason"] = None  # without a reason it is not
    assert [v.subject for v in check_dropped(rep, sc, PRE)] == ["A1"]


def test_dropped_reads_the_ledger_when_there_is_one() -> None:
    sc = _scenario()

    def ledger(**states: tuple[str, str | None]) -> dict[str, Any]:
        kinds = {"A1": "area", "D1": "key_target", "ring-A1-O1": "ring"}
        return {"tasks": {tid: {"kind": kinds[tid], "state": st, "reason": why, "owners": []}
                          for tid, (st, why) in states.items()}, "counts": {}}

    clean = ledger(A1=("mapped", None), D1=("measured", None), **{"ring-A1-O1": ("surveyed", None)})
    assert check_dropped(_report(ledger=clean), sc, PRE) == []
    bad = ledger(A1=("assigned", None), D1=("unmeasurable", None),
                 **{"ring-A1-O1": ("abandoned", "watchdog")})
    got = check_dropped(_report(ledger=bad), sc, PRE)
    assert [v.subject for v in got] == ["A1", "D1"]
    assert "not a terminal state" in got[0].detail and "without a reason" in got[1].detail
    missing = ledger(A1=("mapped", None))  # the found D1 is not in it
    assert [v.subject for v in check_dropped(_report(ledger=missing), sc, PRE)] == ["D1"]
    unfound = ledger(A1=("mapped", None), D1=("unfound", None))  # but the report says U2 sensed it
    assert [v.subject for v in check_dropped(_report(ledger=unfound), sc, PRE)] == ["D1"]


def test_makespan_bound_is_the_plan_plus_what_was_inserted() -> None:
    sc = _scenario()
    events = [{"t": 10.0, "vehicle": "U2", "kind": "inserted", "id": "D1", "added_s": 300.0},
              {"t": 20.0, "vehicle": "U2", "kind": "inserted", "id": "D2", "added_s": -50.0},  # counts 0
              {"t": 30.0, "vehicle": "U1", "kind": "inserted", "id": "D3", "added_s": 50.0}]
    bound, vid = makespan_bound_s(_report(events=events), PRE)
    assert (bound, vid) == (1100.0, "U2")  # U2: 800 + 300 beats U1: 1000 + 50
    assert check_makespan(_report(events=events, makespan_s=MAKESPAN_FACTOR * 1100.0), sc, PRE) == []
    late = check_makespan(_report(events=events, makespan_s=1700.0), sc, PRE)
    assert [(v.check, v.subject) for v in late] == [("makespan", "U2")] and "x1.55" in late[0].detail


def test_a_relaunch_is_bounded_by_when_it_left_plus_its_flight() -> None:
    """A vehicle sent out again at t = 800 s for a 600 s flight out and back was valued at 1400 s (its
    global bid: the mission time since the start plus the flight): its bound is that, not its empty
    pre-plan plus 600 s."""
    sc = _scenario()
    events = [{"t": 800.0, "vehicle": "U1", "kind": "relaunched", "id": "D1", "added_s": 600.0},
              {"t": 800.0, "vehicle": "U1", "kind": "inserted", "id": "D1", "added_s": 600.0},
              {"t": 900.0, "vehicle": "U1", "kind": "inserted", "id": "D2", "added_s": 100.0}]
    pre = Preplan({"U1": 0.0, "U2": 800.0}, frozenset({"A1"}))
    assert makespan_bound_s(_report(events=events), pre) == (1500.0, "U1")  # 800 + 600 + 100
    assert check_makespan(_report(events=events, makespan_s=1500.0), sc, pre) == []
    late = check_makespan(_report(events=events, makespan_s=2300.0), sc, pre)
    assert "planned 0 s + 800 s on the ground before a relaunch + inserted 700 s" in late[0].detail
    # a relaunch before the plan it follows was due to end adds no wait
    early = [dict(e, t=100.0) for e in events[:2]]
    pre2 = Preplan({"U1": 300.0, "U2": 800.0}, frozenset({"A1"}))
    assert makespan_bound_s(_report(events=early), pre2) == (900.0, "U1")


def test_safety_flags_every_episode() -> None:
    episodes = [{"t_start_s": 10.0, "t_end_s": 12.0, "vehicle": "U1", "other": "O1", "min_distance_m": 20.0,
                 "limit_m": 25.0},
                {"t_start_s": 40.0, "t_end_s": 41.0, "vehicle": "U1", "other": "U2", "min_distance_m": 50.0,
                 "limit_m": 60.0}]
    got = check_safety(_report(safety_violations=2, safety_episodes=episodes), _scenario(), PRE)
    assert [v.subject for v in got] == ["U1/O1", "U1/U2"]


def test_safety_flags_a_preplanned_line_inside_a_known_hazards_keep_out() -> None:
    # a plan laid blind to a no-fly zone across its way out: the soak's safety check names the line
    blind = _scenario()
    plan, _ = preplan(blind, generations=5)
    data = {"name": "judge-nf", "region": {"width": 2000, "height": 2000},
            "vehicles": [{"id": v.id, "airframe": v.airframe,
                          "start": [*v.start_m, math.degrees(v.start_heading_rad)]} for v in blind.vehicles],
            "areas": [{"id": "A1", "polygon": [list(p) for p in blind.areas[0].polygon_m], "altitude": 120,
                       "sensors": ["rgb"]}],
            "no_fly": [{"id": "NF", "polygon": [[300, 250], [420, 250], [420, 700], [300, 700]]}]}
    sc = parse_scenario(data)
    entries = keep_out_entries(plan, sc)
    assert entries and all(m > 0.0 for *_, m in entries)
    pre = Preplan.of(plan, sc)
    got = check_safety(_report(safety_violations=0, safety_episodes=[]), sc, pre)
    assert {v.subject for v in got} == {f"{vid}/plan" for vid, *_ in entries}
    clean = _report(safety_violations=0, safety_episodes=[])
    assert check_safety(clean, blind, Preplan.of(plan, blind)) == []


def test_unmeasured_needs_a_reason_and_checks_obstructed_against_the_geometry() -> None:
    unmeasured = {"D1": {"found_by": "U2", "found_at_s": 300.0, "measured_by": None}}

    def said(reason: str) -> list[dict[str, Any]]:
        return [{"t": 9.0, "vehicle": "U2", "kind": "unmeasurable", "id": "D1", "reason": reason}]

    open_sky = _scenario()
    assert [v.subject for v in check_unmeasured(_report(key_targets=unmeasured), open_sky, PRE)] == ["D1"]
    explained = _report(key_targets=unmeasured, events=said("out_of_radio_reach"))
    assert check_unmeasured(explained, open_sky, PRE) == []
    # "obstructed" with nothing near: wrong, and the witness orbit is named
    got = check_unmeasured(_report(key_targets=unmeasured, events=said("obstructed")), open_sky, PRE)
    assert len(got) == 1 and "U1 could orbit" in got[0].detail
    # beside a tower (the thermal target's only carrier is U1, R^s 25 m): an offset orbit still sees it
    tower = _scenario([{"id": "O1", "center": [1060, 1000, 0], "radius": 50, "height": 260}])
    assert check_unmeasured(_report(key_targets=unmeasured, events=said("obstructed")), tower, PRE) != []
    # under a wide dome, 10 m above it: no circle within U1's 180 m sensing range keeps 25 m from it
    dome = _scenario([{"id": "O1", "center": [1000, 1000, 260], "radius": 250}])
    assert clear_orbit(dome, dome.key_targets[0]) is None
    assert check_unmeasured(_report(key_targets=unmeasured, events=said("obstructed")), dome, PRE) == []
    # a ledger's "measured" must be a flown orbit
    ledger = {"tasks": {"D1": {"kind": "key_target", "state": "measured", "reason": None, "owners": []}}}
    got = check_unmeasured(_report(key_targets=unmeasured, ledger=ledger), open_sky, PRE)
    assert len(got) == 1 and "no vehicle flew its orbit" in got[0].detail


def test_clear_orbit_keeps_the_sensor_on_the_target_and_the_vehicle_off_the_obstacles() -> None:
    sc = _scenario([{"id": "O1", "center": [1060, 1000, 0], "radius": 50, "height": 260}])
    kt: KeyTarget = sc.key_targets[0]
    o = clear_orbit(sc, kt)
    assert o is not None and o["vehicle"] == "U1"
    v = sc.vehicle("U1")
    cx, cy = o["center_m"]
    r, z = o["radius_m"], o["altitude_m"]
    assert r >= v.turn_radius_m - 0.1
    assert math.hypot(math.hypot(cx - 1000, cy - 1000) + r, z) <= v.sensing_range_m + 0.5
    assert _circle_clearance_m(sc, cx, cy, r, z) >= v.safety_radius_m


def test_loop_flags_repeated_relaunches_and_plan_errors() -> None:
    sc = _scenario()

    def ev(kind: str, vid: str, tid: str) -> dict[str, Any]:
        return {"t": 1.0, "vehicle": vid, "kind": kind, "id": tid, "error": "0 orbit lines of a point task"}

    twice = [ev("relaunched", "U1", "D1")] * 2 + [ev("plan_error", "U1", "D1"), ev("plan_error", "U2", "D2")]
    assert check_loop(_report(events=twice), sc, PRE) == []
    thrice = [ev("relaunched", "U1", "D1")] * 3 + [ev("plan_error", "U1", "D1"), ev("plan_error", "U2", "D1")]
    got = check_loop(_report(events=thrice), sc, PRE)
    assert [v.subject for v in got] == ["D1", "D1"]
    assert "relaunched for it 3 times" in got[0].detail and "plan_error 2 times" in got[1].detail


def test_table_counts_violations_per_family_and_check(tmp_path: Path) -> None:
    runs = [
        SoakRun("radio_islands", 0, 0, "adv-radio-islands-0", "flown", makespan_s=900.0, bound_s=1000.0,
                violations=[Violation("dropped", "A1", "x"), Violation("dropped", "D1", "y")]),
        SoakRun("radio_islands", 1, 0, "adv-radio-islands-1", "flown", makespan_s=1600.0, bound_s=1000.0,
                violations=[Violation("makespan", "U1", "z")]),
        SoakRun("shared_launch", 0, 0, "adv-shared-launch-0", "refused", reason="closer than R^s"),
    ]
    islands, shared, total = soak_table(runs)
    assert (islands.runs, islands.refused) == (2, 0)
    assert (islands.violations["dropped"], islands.runs_with["dropped"]) == (2, 1)
    assert islands.worst_ratio == pytest.approx(1.6) and shared.refused == 1 and total.runs == 3
    assert totals_line(runs).startswith("soak: 3 runs (2 flown, 1 refused, 0 crashed, 0 slow): 3 violations "
                                        "in 2 runs (dropped 2, makespan 1, safety 0, unmeasured 0, loop 0, "
                                        "slow 0)")
    out = tmp_path / "EXPERIMENTS.md"
    out.write_text("# Experiments\n\n## Soak\n\nSTALE TABLE\n\n## Later\n\nkept\n")
    text = soak_markdown(runs, seed=0, generations=40, jobs=1, elapsed_s=1.0, command="comap-sim soak")
    write_soak_section(out, text)
    doc = out.read_text()
    assert doc.count("## Soak") == 1 and "STALE" not in doc and doc.endswith("## Later\n\nkept\n")
    assert "| radio_islands | 2 | 0 | 0 | 1 (2) | 1 (1) | 0 | 0 | 0 | 0 | 1.60 | - |" in doc
    assert all(f"`{c}`" in doc for c in CHECK_NAMES)


# ---- end to end ------------------------------------------------------------------------------------
def test_soak_of_a_tiny_scenario_flies_it_and_finds_nothing_wrong() -> None:
    sc = parse_scenario({
        "name": "tiny", "region": {"width": 1200, "height": 900},
        "vehicles": [{"id": "U1", "airframe": "multirotor-a", "start": [100, 100, 100, 0]},
                     {"id": "U2", "airframe": "multirotor-b", "start": [100, 300, 100, 0]}],
        "areas": [{"id": "A1", "polygon": [[400, 300], [700, 300], [700, 600], [400, 600]], "altitude": 110,
                   "sensors": ["rgb"]}],
        "key_targets": [{"id": "D1", "position": [760, 450, 0], "sensors": ["rgb"], "survey_radius": 40,
                         "survey_time": 30}],
    })
    run = soak_scenario(sc, generations=10)
    assert run.status == "flown", run.reason
    assert run.violations == []
    assert run.counts.get("found_key_target", 0) >= 1 and 0.0 < run.ratio <= MAKESPAN_FACTOR
    assert run.sim_time_s < 1000.0


def test_cli_soak_prints_the_table_writes_the_section_and_exits_0_with_violations(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    asked: list[tuple[str, int, int]] = []

    def fake_job(family: str, index: int, seed: int = 0, generations: int = 40) -> SoakRun:
        asked.append((family, index, seed))
        if family == "shared_launch":
            return SoakRun(family, index, seed, f"adv-{index}", "refused", reason="closer than R^s")
        return SoakRun(family, index, seed, f"adv-{index}", "flown", makespan_s=1200.0, bound_s=1000.0,
                       violations=[Violation("loop", "D1", "U1 relaunched for it 3 times (limit 2)")])

    monkeypatch.setattr(soak, "soak_job", fake_job)
    out, js = tmp_path / "EXPERIMENTS.md", tmp_path / "runs.jsonl"
    code = sim_cli.main(["soak", "--scenarios", "3", "--family", "shared_launch", "mixed",
                         "--seed", "3", "--output", str(out), "--jsonl", str(js), "--budget", "0"])
    assert code == 0  # a measuring tool: violations are its output, not a failure
    assert asked == [("shared_launch", 0, 3), ("mixed", 0, 3), ("shared_launch", 1, 3)]
    printed = capsys.readouterr().out.strip().splitlines()
    assert printed[-1].startswith("soak: 3 runs (1 flown, 2 refused, 0 crashed, 0 slow): 1 violations in 1 "
                                  "runs")
    assert any("shared_launch" in line and "mixed" not in line for line in printed)
    doc = out.read_text()
    assert "## Soak" in doc and "comap-sim soak --scenarios 3 --jobs 1 --seed 3" in doc
    assert "--budget 0" in doc and "The runs had no budget" in doc  # in this process: fake_job is asked
    assert "U1 relaunched for it 3 times" in doc
    lines = js.read_text().splitlines()
    assert len(lines) == 3 and json.loads(lines[1])["violations"][0]["check"] == "loop"
    # the same table again from the JSON lines, nothing flown
    asked.clear()
    assert sim_cli.main(["soak", "--replay", str(js)]) == 0 and asked == []
    assert capsys.readouterr().out.strip().splitlines()[-1] == printed[-1].split("; ")[0]
    js.write_text('{"family": "mixed"}\n')
    assert sim_cli.main(["soak", "--replay", str(js)]) == 2
    assert f"{js}:1: not a soak run" in capsys.readouterr().err


def test_cli_soak_refuses_an_unknown_family(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        sim_cli.main(["soak", "--family", "no_such_family"])
    assert exc.value.code == 2 and "no_such_family" in capsys.readouterr().err


# ---- per-run budget ----------------------------------------------------------------------------------
def _budget_job(family: str, index: int, seed: int = 0, generations: int = 40) -> SoakRun:
    """A stand-in run: ``radio_islands`` spins on the CPU for good, ``shared_launch`` index 0 sleeps for
    good, ``thin_tiny_areas`` index 0 dies without a word; the others fly at once."""
    if family == "radio_islands":
        x = 0
        while True:
            x += 1
    if family == "shared_launch" and index == 0:
        time.sleep(3600.0)
    if family == "thin_tiny_areas" and index == 0:
        os._exit(3)
    return SoakRun(family, index, seed, f"adv-{family}-{index}", "flown", makespan_s=900.0, bound_s=1000.0)


WALL_S = 20.0


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_run_over_its_budget_is_killed_counted_slow_with_its_id_and_the_soak_goes_on(jobs: int) -> None:
    fams = ["radio_islands", "mixed", "shared_launch", "thin_tiny_areas"]
    # the wall budget is far beyond the spinner's 1 s of CPU even when a loaded machine gives it a tenth
    # of a core (at 4 s a loaded run killed it for its wall time, not its CPU); one run sleeps it out
    runs = soak.run_soak(8, fams, jobs=jobs, budget_cpu_s=1.0, budget_wall_s=WALL_S, job=_budget_job)
    assert [(r.family, r.index) for r in runs] == soak.soak_cases(8, fams)  # case order, whatever ended first
    status = {(r.family, r.index): r.status for r in runs}
    assert status == {("radio_islands", 0): "slow", ("mixed", 0): "flown", ("shared_launch", 0): "slow",
                      ("thin_tiny_areas", 0): "crashed", ("radio_islands", 1): "slow", ("mixed", 1): "flown",
                      ("shared_launch", 1): "flown", ("thin_tiny_areas", 1): "flown"}
    spin = runs[0]
    assert spin.violations == [Violation("slow", "adv-radio-islands-0", spin.reason)]
    assert "CPU budget of 1 s" in spin.reason
    sleep = runs[2]
    assert f"wall budget of {WALL_S:g} s" in sleep.reason and sleep.wall_s >= WALL_S
    assert "exit code 3" in runs[3].reason
    rows = {row.family: row for row in soak_table(runs)}
    assert rows["radio_islands"].runs_with["slow"] == 2 and rows["mixed"].runs_with["slow"] == 0
    assert rows["all"].violations["slow"] == 3 and rows["all"].crashed == 1
    line = totals_line(runs)
    assert line.startswith("soak: 8 runs (4 flown, 0 refused, 1 crashed, 3 slow): 3 violations in 3 runs")
    text = soak_markdown(runs, seed=0, generations=40, jobs=jobs, elapsed_s=1.0, command="comap-sim soak",
                         budget_cpu_s=1.0, budget_wall_s=WALL_S)
    assert "| radio_islands | 2 | 0 | 0 | 0 | 0 | 0 | 0 | 0 | 2 (2) |" in text
    assert "- `slow` adv-radio-islands-0: over its CPU budget of 1 s (killed)" in text
    assert f"budget of 1 s of CPU and {WALL_S:g} s of wall time" in text


def test_soak_budget_options_are_checked(capsys: pytest.CaptureFixture[str]) -> None:
    for bad in (["--budget", "-1"], ["--budget", "x"], ["--wall-budget", "0"]):
        with pytest.raises(SystemExit) as exc:
            sim_cli.main(["soak", *bad])
        assert exc.value.code == 2 and bad[0] in capsys.readouterr().err
    with pytest.raises(ValueError, match="budget_wall_s must be > 0"):
        soak.run_soak(1, budget_wall_s=0.0)


@pytest.mark.parametrize("index", [2, 11])
@pytest.mark.timeout(900)
def test_known_hazards_runs_keep_out_of_no_fly_zones_in_plan_and_flight(index: int) -> None:
    """known_hazards-2: a fixed wing's loop turns beside a no-fly zone had no way round it (the plan
    flew 494 m inside the keep-out; the turns are now flown from pulled-back line ends);
    known_hazards-11: a key target's orbit came within R^s of a zone and its way home crossed another
    (orbits now keep out of the zones). Both fly with no violation of any check."""
    run = soak.soak_job("known_hazards", index, 0)
    assert run.status == "flown", run.reason
    assert run.violations == [], [str(v) for v in run.violations]


@pytest.mark.parametrize(("family", "index"), [
    ("targets_beyond_endurance", 0),
    ("target_in_obstacle", 1),
])
@pytest.mark.timeout(900)  # 3,700 s simulated with six vehicles: ~30 s of CPU, minutes on a loaded machine
def test_targets_are_measured_even_when_corrections_cut_their_orbits(family: str, index: int) -> None:
    """targets_beyond_endurance packs orbits 150-200 m apart: vehicles orbiting neighbours meet, and the
    correction goes round back onto the orbit being flown (no orbit cut); target_in_obstacle puts
    orbits across a keep-out: a detour inside the circle lets the progress run ahead along it, and the
    orbit is flown again (``orbit_skipped``) or handed on. Never is one logged measured unflown: no
    found target ends ``unmeasurable`` for ``plan_error``, and every reason given survives its check. In
    target_in_obstacle-1 the rings fly only within the fleet's expected finish, by the lowest bidder
    (``companion.rings.RingParams``): the rings an area needs, flown past it by the nearest mapper,
    move its vehicles so that no orbit is cut there."""
    from dataclasses import replace

    from companion.params import Profile, profile_for_kind
    from companion.rings import RingParams

    base = profile_for_kind("fixed_wing").agent
    profile = Profile("rings-within-deadline", replace(base, rings=RingParams(
        needed_past_deadline=False, reach_tolerance_m=1e9)))
    run = soak.soak_job(family, index, 0, profile=profile if family == "target_in_obstacle" else None)
    assert run.status == "flown", run.reason
    assert [v for v in run.violations if v.check in ("dropped", "unmeasured")] == []
    if family == "targets_beyond_endurance":
        # vehicles on neighbouring orbits meet (corrections), and each goes round back onto its own
        # orbit (CorrectionParams.rejoin_along_orbit): no orbit is cut
        assert run.counts.get("correction_started", 0) >= 1
        assert run.counts.get("orbit_skipped", 0) == 0
    else:
        assert run.counts.get("orbit_skipped", 0) >= 1  # the hazard happened, and was flown again


def test_every_reason_is_checked_against_the_scenario() -> None:
    unmeasured = {"D1": {"found_by": "U2", "found_at_s": 300.0, "measured_by": None}}

    def said(reason: str, **vehicles: float) -> dict[str, Any]:
        return _report(key_targets=unmeasured,
                       vehicles={vid: {"tasks": [], "mission_time_s": t} for vid, t in vehicles.items()},
                       events=[{"t": 9.0, "vehicle": "U2", "kind": "unmeasurable", "id": "D1",
                                "reason": reason}])

    sc = _scenario()
    u1 = sc.vehicle("U1")  # the one vehicle carrying the target's sensor
    # plan_error is the planner's own failure, never a reason
    got = check_unmeasured(said("plan_error", U1=100.0), sc, PRE)
    assert len(got) == 1 and "planner's own failure" in got[0].detail
    # no_capable_vehicle: wrong while U1 carries the sensor
    assert "U1 carries" in check_unmeasured(said("no_capable_vehicle", U1=100.0), sc, PRE)[0].detail
    # beyond_endurance: wrong if U1 had time to fly out from home, orbit and back after its flight
    roomy = said("beyond_endurance", U1=100.0)
    got = check_unmeasured(roomy, sc, PRE)
    assert len(got) == 1 and "U1 had" in got[0].detail
    full = said("beyond_endurance", U1=u1.endurance_s - 60.0)  # nothing left after its flight
    assert check_unmeasured(full, sc, PRE) == []
    # an operational reason no geometry refutes passes
    assert check_unmeasured(said("watchdog", U1=100.0), sc, PRE) == []


def test_an_area_abandoned_keep_out_needs_a_keep_out_within_reach() -> None:
    def ledger(reason: str) -> dict[str, Any]:
        return {"tasks": {"A1": {"kind": "area", "state": "abandoned", "reason": reason, "owners": []},
                          "D1": {"kind": "key_target", "state": "measured", "reason": None, "owners": []}}}

    open_sky = _scenario()
    got = check_dropped(_report(ledger=ledger("keep_out")), open_sky, PRE)
    assert [v.subject for v in got] == ["A1"] and "nothing to keep out of" in got[0].detail
    a1 = open_sky.areas[0]
    x0 = max(x for x, _ in a1.polygon_m)
    y = sum(y for _, y in a1.polygon_m) / len(a1.polygon_m)
    beside = _scenario([{"id": "O1", "center": [x0 + 40, y, 0], "radius": 20, "height": 300}])
    assert check_dropped(_report(ledger=ledger("keep_out")), beside, PRE) == []
    far = _scenario([{"id": "O1", "center": [x0 + 900, y, 0], "radius": 20, "height": 300}])
    got = check_dropped(_report(ledger=ledger("keep_out")), far, PRE)
    assert len(got) == 1 and "the nearest keep-out is" in got[0].detail
    # no_capable_vehicle is wrong while a vehicle can map the area
    got = check_dropped(_report(ledger=ledger("no_capable_vehicle")), open_sky, PRE)
    assert "can map it" in got[0].detail
