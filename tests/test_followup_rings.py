"""Follow-up rings: the ground beside an obstacle re-flown by an orbit, and what no airframe can reach."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
import yaml
from shapely.geometry import Point, Polygon
from sites import one_area_site

from common.coverage import (
    REACH_MARGIN_M,
    coverage_fraction,
    layout_alternatives,
    reach_geometry,
    reach_mask,
    ring_band_m,
    ring_radius_m,
    tangent_passes,
)
from common.errors import ScenarioError
from common.gaps import confirm_unreachable, gap_min_area_m2, gap_polygons
from common.keepout import KEEP_OUT_MARGIN_M, keep_out_for
from common.plan import Plan
from common.planfile import read_plan
from common.scenario import parse_scenario, parse_scenario_yaml, scenario_to_dict
from common.types import Obstacle, Scenario
from experiments.runs import preplan, simulate
from experiments.sim_cli import main as sim_main
from experiments.sim_safety import factory_for
from gcs.cli import main as gcs_main
from gcs.followup import followup_scenario
from sitl_mock.fleetsim import SimResult
from sitl_mock.report import build_report, combined_coverage, write_report

ONE = one_area_site("tower-site")
TOWER = Obstacle("O1", (550.0, 500.0, 0.0), 20.0, 200.0)


def _site(*extra_vehicles: str) -> Scenario:
    text = ONE
    for line in extra_vehicles:
        text = text.replace("areas:\n", f"  - {line}\nareas:\n")
    return dataclasses.replace(parse_scenario_yaml(text), obstacles=(TOWER,))


def _band_report(sc: Scenario, inner_m: float, outer_m: float, reason: str = "skipped_line"
                 ) -> dict[str, Any]:
    c = Point(TOWER.center_m[0], TOWER.center_m[1])
    band = c.buffer(outer_m).difference(c.buffer(inner_m))
    return {"scenario": sc.name, "areas": {"A1": {"gaps": [
        {"reason": reason, "polygon": [list(p) for p in band.exterior.coords],
         "holes": [[list(p) for p in band.interiors[0].coords]]}]}}}


def _fly(sc: Scenario, plan: Plan) -> SimResult:
    """One flight of ``plan`` with the agents and the joint correction."""
    return simulate(sc, plan=plan, seed=1, agent_factory=factory_for(sc, True))


def _swath(res: Any) -> Any:
    """What each vehicle's sensor swept at the area's altitude, with shapely (not the report's raster)."""
    parts = []
    for i, v in enumerate(res.scenario.vehicles):
        xyz = res.log.pos_m[:, i]
        on = np.abs(xyz[:, 2] - 100.0) <= 15.0
        runs = np.split(np.arange(len(on)), np.flatnonzero(np.diff(on.astype(int))) + 1)
        for r in runs:
            if on[r[0]] and len(r) > 1:
                parts.append(shapely.LineString(xyz[r, :2]).buffer(0.5 * v.swath_width_m, cap_style="flat"))
    return shapely.union_all(parts)


def test_a_gap_beside_a_tower_is_re_flown_by_a_ring_that_keeps_clear_and_maps_it() -> None:
    """The band round a tower that straight lines cut by its keep-out leave unmapped: the follow-up flies
    it as an orbit at R^s + the clearance from the tower's surface, whose swath maps the band down to
    what any safe flight reaches, and the flight keeps every R^s."""
    sc = _site()
    u1 = sc.vehicles[0]
    reach_edge = TOWER.radius_m + u1.safety_radius_m + REACH_MARGIN_M - 0.5 * u1.swath_width_m
    follow = followup_scenario(sc, _band_report(sc, TOWER.radius_m, reach_edge + 40.0))
    (ring,) = [a for a in follow.scenario.areas if a.ring_m is not None]
    assert ring.ring_m == (550.0, 500.0, TOWER.radius_m)
    assert follow.pieces[ring.id] == "A1" and ring.id in follow.gaps[0]["pieces"]
    assert {o.id for o in follow.scenario.known_obstacles} == {"O1"}  # the follow-up plans round it
    # laid as one orbit at the ring radius, in every entry alternative
    alts = layout_alternatives(ring, u1)
    radius = ring_radius_m(ring, u1)
    assert radius == pytest.approx(TOWER.radius_m + u1.safety_radius_m + REACH_MARGIN_M)
    for la in alts:
        (line,) = la.lines
        d = np.hypot(line.path_m[:, 0] - 550.0, line.path_m[:, 1] - 500.0)
        assert np.allclose(d, radius, atol=0.01) and line.kind == "mapping"
    plan, _ = preplan(follow.scenario, generations=5)
    res = _fly(follow.scenario, plan)
    rep = build_report(res)
    assert rep["safety_violations"] == 0
    assert rep["min_obstacle_clearance_m"] >= u1.safety_radius_m
    reachable = Point(550, 500).buffer(reach_edge + 40.0).difference(Point(550, 500).buffer(reach_edge + 0.5))
    assert reachable.difference(_swath(res)).area <= 0.005 * reachable.area


def test_the_ring_goes_to_the_airframe_whose_swath_reaches_nearest() -> None:
    """A fixed wing (R^s 60 m, turn radius 95 m) and a multirotor (R^s 30 m) can both map A1: the ring's
    ground is the multirotor's band, and the pre-plan gives the ring to the multirotor."""
    sc = _site("{id: U2, airframe: fixed-wing-a, start: [100, 400, 100, 0]}")
    follow = followup_scenario(sc, _band_report(sc, TOWER.radius_m, 150.0))
    (ring,) = [a for a in follow.scenario.areas if a.ring_m is not None]
    by = {v.id: ring_radius_m(ring, v) for v in sc.vehicles}
    assert by["U1"] < by["U2"]
    inner = Polygon(ring.polygon_m, ring.holes_m)
    assert inner.contains(Point(550 + by["U1"] - 25.0, 500))  # the multirotor's band, nearer than U2's
    plan, _ = preplan(follow.scenario, generations=5)
    assert ring.id in plan.vehicles["U1"].tasks and ring.id not in plan.vehicles["U2"].tasks


def test_a_fixed_wing_that_cannot_turn_on_the_ring_flies_tangent_passes_that_map_nearer() -> None:
    """A lidar fixed wing whose turn radius (102 m) is above the ring's circle (tower 8 m + R^s 60 m +
    the clearance = 82 m) cannot orbit on it: its orbit's swath would start at 102 - 50 = 52 m from the
    axis. It flies straight passes tangent to the circle from several directions instead, whose swaths
    map the band from within 2 m of what one straight pass reaches (32 m); the turns between them keep
    out of the tower's keep-out, and the flight keeps R^s and maps the band."""
    tower = dataclasses.replace(TOWER, radius_m=8.0)
    text = ONE.replace("multirotor-a, start: [100, 100, 100, 0]",
                       "fixed-wing-a, start: [100, 100, 100, 0], max_turn_rate: 11.2")
    text = text.replace("[rgb]", "[lidar]")
    sc = dataclasses.replace(parse_scenario_yaml(text), obstacles=(tower,))
    u1 = sc.vehicles[0]
    ring = dataclasses.replace(sc.areas[0], id="R1", ring_m=(550.0, 500.0, 8.0))
    rho = 8.0 + u1.safety_radius_m + REACH_MARGIN_M
    assert u1.turn_radius_m > rho + 20.0
    n = tangent_passes(ring, u1)
    inner, outer = ring_band_m(ring, u1)
    assert n >= 6 and rho - 0.5 * u1.swath_width_m < inner <= rho - 0.5 * u1.swath_width_m + 2.0
    assert inner < u1.turn_radius_m - 0.5 * u1.swath_width_m - 15.0  # nearer than any orbit it can fly
    band = Point(550, 500).buffer(outer, quad_segs=64).difference(Point(550, 500).buffer(inner, quad_segs=64))
    keep = Point(550, 500).buffer(8.0 + u1.safety_radius_m + KEEP_OUT_MARGIN_M)
    alts = layout_alternatives(ring, u1)
    assert len(alts) == 4
    for la in alts:
        assert la.pattern == "tangent" and len(la.mapping_lines) == n
        seen = set()
        for ln in la.mapping_lines:  # straight, tangent to the circle
            a, b = np.array(ln.start_m[:2]), np.array(ln.end_m[:2])
            assert shapely.LineString([a, b]).distance(Point(550, 500)) == pytest.approx(rho, abs=0.01)
            seen.add(round(math.degrees(math.atan2(*(0.5 * (a + b) - (550, 500))[::-1])) % 360))
        assert len(seen) == n  # every direction once
        rects = shapely.union_all([shapely.LineString([ln.start_m[:2], ln.end_m[:2]]).buffer(
            0.5 * u1.swath_width_m, cap_style="flat") for ln in la.mapping_lines])
        assert band.difference(rects).area <= 1e-3 * band.area
        assert not any(shapely.LineString(ln.points()[:, :2]).intersects(keep) for ln in la.lines)
    follow = followup_scenario(sc, _band_report(sc, 8.0, 140.0))
    (fring,) = [a for a in follow.scenario.areas if a.ring_m is not None]
    assert Polygon(fring.polygon_m, fring.holes_m).contains(Point(550 + inner + 2.0, 500))
    plan, _ = preplan(follow.scenario, generations=5)
    res = _fly(follow.scenario, plan)
    rep = build_report(res)
    assert rep["safety_violations"] == 0 and rep["min_obstacle_clearance_m"] >= u1.safety_radius_m
    near = Point(550, 500).buffer(outer - 5.0).difference(Point(550, 500).buffer(inner + 1.0))
    assert near.difference(_swath(res)).area <= 0.01 * near.area


def test_unreachable_ground_is_excluded_with_a_reason_and_the_check_confirms_it() -> None:
    """Next to a tower, the ground no capable airframe's swath reaches from any pose R^s + the clearance
    away is a keep_out gap; fleet_reachable leaves it out, the follow-up does not re-fly it and records
    that the point-wise check confirms it; ground a little further out is reachable, and the check says so."""
    sc = _site()
    u1 = sc.vehicles[0]
    edge = TOWER.radius_m + u1.safety_radius_m + REACH_MARGIN_M - 0.5 * u1.swath_width_m
    plan, _ = preplan(sc, generations=5)
    rep = build_report(_fly(sc, plan))
    a1 = rep["areas"]["A1"]
    keep = [g for g in a1["gaps"] if g["reason"] == "keep_out"]
    assert len(keep) == 1
    shape = Polygon(keep[0]["polygon"], keep[0]["holes"])
    unreachable = math.pi * (edge**2 - TOWER.radius_m**2)
    assert shape.area >= 100.0 and Point(550, 500).buffer(edge + 3.0).contains(shape)  # unmapped of it
    mappable = 500 * 400 - math.pi * TOWER.radius_m**2
    assert a1["fleet_reachable"] == pytest.approx(1.0 - unreachable / mappable, abs=0.002)
    assert confirm_unreachable(shape, sc.areas[0], sc.vehicles, sc.obstacles) == 1.0
    beyond = Point(550, 500).buffer(edge + 15.0).difference(Point(550, 500).buffer(edge + 5.0))
    assert confirm_unreachable(beyond, sc.areas[0], sc.vehicles, sc.obstacles) == 0.0
    farther = _band_report(sc, edge + 5.0, edge + 60.0)["areas"]["A1"]["gaps"]
    follow = followup_scenario(sc, {"scenario": sc.name, "areas": {"A1": {"gaps": keep + farther}}})
    rec = follow.gaps[0]
    assert rec["reason"] == "keep_out" and rec["pieces"] == [] and rec["unreachable_confirmed"] == 1.0
    assert any("keep_out: not re-flown" in n for n in follow.notes)


def test_two_keep_outs_that_overlap_leave_unreachable_ground_neither_alone_would() -> None:
    """Between two towers whose keep-out discs overlap, a point more than half a swath inside the lens
    they make is reachable past either tower alone, but no safe pose has it under the swath: reach is
    the free space grown by half a swath, not a test per obstacle."""
    sc = _site()
    u1 = sc.vehicles[0]
    area = sc.areas[0]
    r_k = TOWER.radius_m + u1.safety_radius_m + REACH_MARGIN_M
    gap = 2.0 * r_k - 20.0  # the discs overlap by 20 m
    a = dataclasses.replace(TOWER, id="Oa", center_m=(550.0 - gap / 2, 500.0, 0.0))
    b = dataclasses.replace(TOWER, id="Ob", center_m=(550.0 + gap / 2, 500.0, 0.0))
    # between them: farther than r_k - swath / 2 from each axis, more than swath / 2 from the lens's corners
    corner = math.sqrt(r_k**2 - (gap / 2) ** 2)
    y = 500.0 + 2.0
    assert math.hypot(gap / 2, 2.0) > r_k - 0.5 * u1.swath_width_m and corner - 2.0 > 0.5 * u1.swath_width_m
    for ob in (a, b):
        assert reach_mask(np.array([550.0]), np.array([y]), area, u1, [ob])[0]
    assert not reach_mask(np.array([550.0]), np.array([y]), area, u1, [a, b])[0]
    assert confirm_unreachable(Point(550.0, y).buffer(1.0), area, [u1], [a, b]) == 1.0
    geom = reach_geometry(area, u1, [a, b])
    assert geom is not None and geom.contains(Point(550.0, 500.0 + r_k + 5.0))


def test_a_ring_area_round_trips_in_the_scenario_file_and_a_bad_one_names_its_field() -> None:
    sc = _site()
    ring = dataclasses.replace(sc.areas[0], id="R1", ring_m=(550.0, 500.0, 20.0))
    data = scenario_to_dict(dataclasses.replace(sc, areas=(*sc.areas, ring)))
    assert data["areas"][1]["ring"] == {"center": [550, 500], "keep_clear": 20}
    assert parse_scenario(data).areas[1].ring_m == (550.0, 500.0, 20.0)
    data["areas"][1]["ring"] = {"center": [550], "keep_clear": 20}
    with pytest.raises(ScenarioError, match=r"areas\[1\]\.ring\.center"):
        parse_scenario(data)
    data["areas"][1]["ring"] = {"center": [550, 500], "keep_clear": -1}
    with pytest.raises(ScenarioError, match=r"areas\[1\]\.ring\.keep_clear"):
        parse_scenario(data)


def test_the_follow_up_plan_with_a_ring_is_a_normal_plan_file_the_simulator_flies(tmp_path: Path) -> None:
    """comap-gcs plan --gaps writes a plan file (the ring as a curved mapping line) that reads back as
    any plan, validates, and comap-sim run flies with --plan."""
    sc = _site()
    scen = tmp_path / "site.yaml"
    scen.write_text(yaml.safe_dump(scenario_to_dict(sc)))
    report = tmp_path / "r.json"
    write_report(_band_report(sc, 34.0, 90.0), report)
    out = tmp_path / "followup.json"
    assert gcs_main(["plan", str(scen), "--gaps", str(report), "-o", str(out), "--generations", "5",
                     "--time-limit", "120", "--quiet"]) == 0
    follow = out.with_name("followup.scenario.yaml")
    assert gcs_main(["validate", str(follow)]) == 0
    plan = read_plan(out)
    ring_id = json.loads(out.read_text())["metadata"]["followup"]["gaps"][0]["pieces"][0]
    (line,) = [ln for vp in plan.vehicles.values() for ln in vp.lines
               if ln.task == ring_id and ln.kind == "mapping"]
    assert line.path_m is not None and line.length_m > 2 * math.pi * 60.0
    r2 = tmp_path / "r2.json"
    assert sim_main(["run", str(follow), "--plan", str(out), "--report", str(r2)]) == 0
    assert json.loads(r2.read_text())["safety_violations"] == 0


SPHERE = Obstacle("O1", (550.0, 500.0, 70.0), 25.0)  # its top 5 m below the area's 100 m


def test_a_ring_round_a_sphere_below_the_area_orbits_at_its_narrower_keep_out_and_maps_to_reach() -> None:
    """A sphere whose centre is 30 m below the area's altitude keeps a vehicle out of a narrower disc
    there than a tower of its radius would: the follow-up's ring orbits at that keep-out (R^s + the
    clearance from the sphere's surface, in 3D), so its swath maps the band down to the fleet's reach,
    the flight keeping R^s. A ring laid as if round a tower maps from 7 m further out."""
    sc = dataclasses.replace(_site(), obstacles=(SPHERE,))
    u1 = sc.vehicles[0]
    (reach,) = [reach_geometry(sc.areas[0], u1, sc.obstacles)]
    assert reach is not None
    keep = math.sqrt((SPHERE.radius_m + u1.safety_radius_m + REACH_MARGIN_M) ** 2 - 30.0 ** 2)
    reach_edge = keep - 0.5 * u1.swath_width_m
    c = Point(550.0, 500.0)
    band = c.buffer(reach_edge + 40.0).difference(c.buffer(SPHERE.radius_m))
    report = {"scenario": sc.name, "areas": {"A1": {"gaps": [
        {"reason": "skipped_line", "polygon": [list(p) for p in band.exterior.coords],
         "holes": [[list(p) for p in band.interiors[0].coords]]}]}}}
    follow = followup_scenario(sc, report)
    (ring,) = [a for a in follow.scenario.areas if a.ring_m is not None]
    assert ring_radius_m(ring, u1) == pytest.approx(keep)
    assert ring_band_m(ring, u1)[0] == pytest.approx(reach_edge)
    # the scenario file carries the sphere (its centre's height), so the planned orbit is the same
    again = parse_scenario(scenario_to_dict(follow.scenario))
    (ring2,) = [a for a in again.areas if a.ring_m is not None]
    assert ring_radius_m(ring2, u1) == pytest.approx(keep)
    plan, _ = preplan(follow.scenario, generations=5)
    res = _fly(follow.scenario, plan)
    rep = build_report(res)
    assert rep["safety_violations"] == 0
    reachable = band.intersection(reach)
    assert reachable.difference(_swath(res)).area <= 0.005 * reachable.area


def test_a_ring_keeps_clear_of_a_sphere_or_a_low_tower_in_the_scenario_file() -> None:
    """`ring.center` [x, y, z]: a sphere of radius keep_clear; `ring.height`: a cylinder that high; the
    orbit is each vehicle's keep-out of that solid at the area's altitude (a tower's below a low one)."""
    sc = _site()
    u1 = sc.vehicles[0]
    base = dataclasses.replace(sc.areas[0], id="R1", ring_m=(550.0, 500.0, 20.0))
    low = dataclasses.replace(base, ring_solid=Obstacle("x", (550.0, 500.0, 0.0), 20.0, 90.0))
    data = scenario_to_dict(dataclasses.replace(sc, areas=(*sc.areas, low)))
    assert data["areas"][1]["ring"] == {"center": [550, 500], "keep_clear": 20, "height": 90}
    back = parse_scenario(data).areas[1]
    over = 100.0 - 90.0
    rs = u1.safety_radius_m + REACH_MARGIN_M
    assert ring_radius_m(back, u1) == pytest.approx(max(20.0 + math.sqrt(rs * rs - over * over),
                                                        u1.turn_radius_m))
    assert ring_radius_m(back, u1) < ring_radius_m(base, u1)
    data["areas"][1]["ring"] = {"center": [550, 500, 80], "keep_clear": 20}
    assert parse_scenario(data).areas[1].ring_solid.center_m == (550.0, 500.0, 80.0)
    data["areas"][1]["ring"] = {"center": [550, 500], "keep_clear": 20, "height": 0}
    with pytest.raises(ScenarioError, match=r"areas\[1\]\.ring\.height"):
        parse_scenario(data)


def test_a_gap_smaller_than_a_piece_is_re_flown_grown_by_the_margin() -> None:
    """A report gap of 80 m^2 (a corner a line's end left) is below the smallest follow-up area, but the
    piece that re-flies it is the gap grown by the follow-up margin: it gets one, covering the gap."""
    sc = _site()
    corner = shapely.box(300.0, 300.0, 308.0, 310.0)
    far = shapely.box(650.0, 600.0, 750.0, 680.0)
    report = {"scenario": sc.name, "areas": {"A1": {"gaps": [
        {"reason": "skipped_line", "polygon": [list(p) for p in g.exterior.coords]} for g in (far, corner)]}}}
    follow = followup_scenario(sc, report)
    rec = follow.gaps[1]
    assert rec["area_m2"] == pytest.approx(80.0) and rec["pieces"]
    areas = {a.id: Polygon(a.polygon_m) for a in follow.scenario.areas}
    assert shapely.union_all([areas[p] for p in rec["pieces"]]).contains(corner)


@pytest.mark.parametrize("x0", [535.0, 600.0])
def test_a_sliver_pointing_at_a_keep_out_is_laid_across_so_a_fixed_wing_maps_it_all(x0: float) -> None:
    """A follow-up piece 30 m wide and 70 m long whose long side points at a tower: a fixed wing's one
    line along it would have to end 1.5 turn radii short of its keep-out, i.e. before the piece (a stub
    mapping nothing, or no layout at all). Laid across it (two lines), the swaths map all of it, and
    every line keeps out of the keep-out."""
    sc = dataclasses.replace(_site("{id: U2, airframe: fixed-wing-a, start: [100, 400, 100, 0]}"),
                             known_obstacles=(TOWER,))
    fw = sc.vehicles[1]
    piece = dataclasses.replace(sc.areas[0], id="A1-gap1", polygon_m=(
        (x0, 620.0), (x0 + 30.0, 620.0), (x0 + 30.0, 690.0), (x0, 690.0)))
    keep = keep_out_for(sc, fw)
    assert keep is not None
    alts = layout_alternatives(piece, fw, keep_out=keep)
    for la in alts:
        maps = [ln.points()[:, :2] for ln in la.lines if ln.kind == "mapping"]
        assert coverage_fraction(piece.polygon_m, maps, fw.swath_width_m) >= 0.995
        assert not any(keep.touches_path(ln.points()) for ln in la.lines if ln.kind == "mapping")


THIN = one_area_site("thin-strip", "[[400, 500], [858, 500], [858, 514], [400, 514]]", "A2")


def test_a_thin_areas_unmapped_line_ends_are_gaps_a_follow_up_re_flies_past_its_edges() -> None:
    """A 458 x 14 m strip (6,400 m^2) whose one line's swath missed 3 m at each end is 98.7 % mapped. The
    report's gaps show both ends (each 42 m^2, under the 50 m^2 that is noise in a large area but not
    0.1 % of this one), and the follow-up re-flies each end with a piece reaching past the strip's edge
    by the margin, so a line flown to the piece's end covers the strip's end with room to spare."""
    sc = parse_scenario_yaml(THIN)
    area = Polygon(sc.areas[0].polygon_m)
    res_m = 0.5
    x0, y0 = 400.0, 500.0
    nx, ny = int(458 / res_m), int(14 / res_m)
    mask = np.zeros((ny, nx), dtype=bool)
    mask[:, : int(3 / res_m)] = True
    mask[:, -int(3 / res_m):] = True
    floor = gap_min_area_m2(area.area)
    assert floor == pytest.approx(0.001 * area.area)
    polys = gap_polygons(mask, x0, y0, res_m, min_area_m2=floor, clip=area)
    assert len(polys) == 2 and sum(p.area for p in polys) == pytest.approx(84.0, abs=1.0)
    report = {"scenario": sc.name, "areas": {"A2": {"gaps": [
        {"reason": "skipped_line", "polygon": [list(c) for c in p.exterior.coords]} for p in polys]}}}
    follow = followup_scenario(sc, report)
    pieces = [Polygon(a.polygon_m) for a in follow.scenario.areas]
    assert len(pieces) == 2
    for end_x, out_x in ((400.0, 392.0), (858.0, 866.0)):
        (piece,) = [p for p in pieces if p.distance(Point(end_x, 507.0)) < 1.0]
        assert piece.contains(Point(out_x, 507.0))  # past the strip's end
        assert piece.contains(Point(end_x + (1.0 if end_x < 600 else -1.0), 515.0))  # and its side


def test_a_thin_area_a_flight_leaves_under_0995_gets_gaps_and_a_follow_up_that_maps_it() -> None:
    """Flown once, the strip's line ends leave 0.6 % of it (41 m^2) unmapped: the report lists a 31 m^2
    gap there (a 50 m^2 floor would hide it), and the follow-up it plans brings the strip above 0.995."""
    sc = parse_scenario_yaml(THIN)
    plan, _ = preplan(sc, generations=5)
    first = _fly(sc, plan)
    rep = build_report(first)
    entry = rep["areas"]["A2"]
    assert entry["coverage"] < 0.995
    missed_m2 = (1.0 - entry["coverage"]) * Polygon(sc.areas[0].polygon_m).area
    assert sum(g["area_m2"] for g in entry["gaps"]) >= 0.5 * missed_m2
    follow = followup_scenario(sc, rep)
    plan2, _ = preplan(follow.scenario, generations=5)
    second = _fly(follow.scenario, plan2)
    assert combined_coverage(first, second)["A2"].combined >= 0.995
