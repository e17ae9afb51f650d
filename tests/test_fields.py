"""Non-convex areas with holes, and known hazards in the pre-plan.

Coverage here is measured independently of ``common.coverage``'s raster: the swaths are shapely
rectangles (a mapping line buffered by half the swath, flat ends) or the flown track's buffer, unioned
and intersected with the area less its holes.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest
import shapely
import yaml

from common.coverage import is_convex, layout_alternatives
from common.generate import random_field
from common.keepout import KEEP_OUT_MARGIN_M, keep_out_for
from common.scenario import parse_scenario
from common.types import Area, Scenario, Vehicle
from experiments.runs import preplan
from gcs.cli import main
from gcs.commands.export import exclusion_zones, export_plan
from gcs.preplan.api import prepare
from sitl_mock.fleetsim import FleetSim
from sitl_mock.flown import flown_coverage
from sitl_mock.report import build_report


def _vehicle(airframe: str, vid: str = "V") -> Vehicle:
    d = {"version": 1, "name": "t", "region": {"width": 10000, "height": 10000},
         "vehicles": [{"id": vid, "airframe": airframe, "start": [10, 10, 100, 0]}],
         "areas": [{"id": "A", "polygon": [[100, 100], [200, 100], [200, 200]], "altitude": 100,
                    "sensors": ["rgb"]}]}
    return parse_scenario(d).vehicles[0]


FLEET = [_vehicle(a) for a in ("fixed-wing-a", "fixed-wing-b", "multirotor-a", "multirotor-b")]


def _ground(area: Area) -> shapely.Geometry:
    return shapely.Polygon(area.polygon_m, area.holes_m)


Segment = tuple[tuple[float, ...], tuple[float, ...]]


def _swath_union(segments: Sequence[Segment], swath_m: float) -> shapely.Geometry:
    return shapely.union_all([shapely.LineString([a[:2], b[:2]]).buffer(0.5 * swath_m, cap_style="flat")
                              for a, b in segments])


def _planned_coverage(area: Area, lines: Any, swath_m: float, drop: int | None = None) -> float:
    segs = [(ln.start_m, ln.end_m) for k, ln in enumerate(lines) if k != drop]
    g = _ground(area)
    return float(g.intersection(_swath_union(segs, swath_m)).area / g.area)


def _along_strip(ln: Any) -> bool:
    """A connector that flies straight on along its strip (to the next piece of the same line)."""
    h = ln.start_heading_rad
    dx, dy = ln.end_m[0] - ln.start_m[0], ln.end_m[1] - ln.start_m[1]
    across = -dx * math.sin(h) + dy * math.cos(h)
    return abs(math.remainder(ln.end_heading_rad - h, 2 * math.pi)) < 1e-9 and abs(across) < 1e-6


@pytest.mark.parametrize("seed", range(12))
def test_random_non_convex_fields_with_holes_are_covered_and_turns_keep_out_of_holes(seed: int) -> None:
    rng = np.random.default_rng([seed, 20])
    size = float(rng.uniform(300.0, 2000.0))
    outline, holes = random_field(rng, size, n_vertices=int(rng.integers(6, 16)),
                                  n_holes=int(rng.integers(0, 4)), centre=(size, size))
    area = Area("F", tuple(outline), 120.0, frozenset({"rgb"}), float(rng.uniform(0.1, 0.3)),
                tuple(tuple(h) for h in holes))
    assert not is_convex(area.polygon_m)
    vehicle = FLEET[seed % len(FLEET)]
    hole_union = shapely.union_all([shapely.Polygon(h) for h in holes]) if holes else None
    alts = layout_alternatives(area, vehicle)
    assert len(alts) in (2, 4)
    for la in alts:
        maps = la.mapping_lines
        cov = _planned_coverage(area, maps, vehicle.swath_width_m)
        assert cov >= 0.995, (seed, la.entry, cov)
        # the measure is not vacuous: without the longest line the field is no longer covered
        longest = max(range(len(maps)), key=lambda k: maps[k].length_m)
        assert _planned_coverage(area, maps, vehicle.swath_width_m, drop=longest) < cov - 1e-3
        kinds = [ln.kind for ln in la.lines]
        assert kinds[0] == kinds[-1] == "mapping"
        assert all(a != b for a, b in zip(kinds, kinds[1:], strict=False))  # mapping / maneuver alternate
        for prev, ln in zip(la.lines, la.lines[1:], strict=False):
            assert math.dist(prev.end_m, ln.start_m) < 1e-6
        if hole_union is not None:
            for i, ln in enumerate(la.lines):
                if ln.kind != "maneuver":
                    continue
                if not _along_strip(ln):  # a turn between strips: never over a hole
                    assert not hole_union.intersects(shapely.LineString(ln.points()[:, :2])), (seed, i)


def test_a_line_crossing_a_hole_is_split_and_the_hole_is_not_mapped() -> None:
    square = ((0.0, 0.0), (900.0, 0.0), (900.0, 600.0), (0.0, 600.0))
    hole = ((300.0, 150.0), (300.0, 450.0), (600.0, 450.0), (600.0, 150.0))  # clockwise
    v = FLEET[2]
    plain = layout_alternatives(Area("A", square, 120.0, frozenset({"rgb"})), v)[0]
    holed = layout_alternatives(Area("A", square, 120.0, frozenset({"rgb"}), 0.2, (hole,)), v)[0]
    assert len(holed.mapping_lines) > len(plain.mapping_lines)
    assert holed.mapping_length_m < plain.mapping_length_m - 0.5 * 300.0 * 300.0 / v.swath_width_m
    inner = shapely.Polygon(hole).buffer(-0.5 * v.swath_width_m - 1.0)
    assert not any(inner.intersects(shapely.LineString([ln.start_m[:2], ln.end_m[:2]]))
                   for ln in holed.mapping_lines)
    area = Area("A", square, 120.0, frozenset({"rgb"}), 0.2, (hole,))
    assert _planned_coverage(area, holed.mapping_lines, v.swath_width_m) >= 0.995


def _fields_yaml(known_tower: bool) -> dict[str, Any]:
    d: dict[str, Any] = {
        "version": 1, "name": "fields", "seed": 5, "region": {"width": 3200, "height": 2600},
        "vehicles": [
            {"id": "U1", "airframe": "fixed-wing-a", "start": [150, 150, 120, 45]},
            {"id": "U2", "airframe": "multirotor-a", "start": [3050, 150, 100, 135]},
            {"id": "U3", "airframe": "multirotor-b", "start": [1600, 100, 100, 90]},
        ],
        "areas": [
            {"id": "L1", "altitude": 120, "sensors": ["rgb"],
             "polygon": [[300, 400], [1300, 400], [1300, 700], [650, 700], [650, 1300], [300, 1300]]},
            {"id": "U1a", "polygon": [[1800, 400], [2900, 400], [2900, 1400], [2600, 1400], [2600, 750],
                                      [2100, 750], [2100, 1400], [1800, 1400]],
             "altitude": 110, "sensors": ["rgb"]},
            {"id": "H1", "polygon": [[400, 1600], [1400, 1600], [1450, 2400], [350, 2350]],
             "holes": [[[600, 1800], [800, 1800], [800, 1950], [600, 1950]],
                       [[1000, 2000], [1200, 2050], [1100, 2200]]],
             "altitude": 120, "sensors": ["rgb"]},
            {"id": "T_area", "polygon": [[1800, 1700], [2600, 1700], [2600, 2400], [1800, 2400]],
             "altitude": 100, "sensors": ["rgb"]},
        ],
        "no_fly": [{"id": "NF1", "polygon": [[1450, 900], [1650, 900], [1650, 1500], [1450, 1500]]}],
    }
    tower = {"id": "T1", "center": [2200, 2050, 0], "radius": 8, "height": 180}
    d["known_obstacles" if known_tower else "obstacles"] = [tower]
    return d


@pytest.fixture(scope="module")
def fields_flight() -> tuple[Scenario, Any, dict[str, Any]]:
    sc = parse_scenario(_fields_yaml(known_tower=True))
    plan, _ = preplan(sc, generations=20)
    res = FleetSim(sc, plan).run()
    return sc, res, build_report(res)


def test_real_world_shaped_fields_fly_covered_round_a_known_tower_with_no_correction(
    fields_flight: tuple[Scenario, Any, dict[str, Any]],
) -> None:
    sc, res, rep = fields_flight
    for area in sc.areas:
        cov = flown_coverage(sc, res, area)
        # an L, a U, one with two holes, and the square round the tower (its lines clipped short of
        # the keep-out, an orbit round it maps the ground beside it)
        assert cov >= 0.995, (area.id, cov, rep["areas"][area.id])
    assert rep["corrections"] == 0
    assert rep["safety_violations"] == 0 and rep["conflicts"] == 0
    assert any(seen for seen in res.obstacle_seen.values())  # the fleet did fly close enough to sense it


def test_every_planned_line_keeps_r_s_from_the_known_tower_and_out_of_the_no_fly_zone(
    fields_flight: tuple[Scenario, Any, dict[str, Any]],
) -> None:
    sc, res, _ = fields_flight
    tower = sc.known_obstacles[0]
    zone = shapely.Polygon(sc.no_fly[0].polygon_m)
    for vid, vp in res.plan.vehicles.items():
        v = sc.vehicle(vid)
        pts = np.vstack([ln.points() for ln in vp.lines])
        track = shapely.LineString(pts[:, :2])  # a straight line's middle too, not only its ends
        d = track.distance(shapely.Point(tower.center_m[:2])) - tower.radius_m
        assert d >= v.safety_radius_m + KEEP_OUT_MARGIN_M - 0.5, (vid, d)
        assert zone.distance(shapely.LineString(pts[:, :2])) >= v.safety_radius_m + KEEP_OUT_MARGIN_M - 0.5
    # the flown tracks too
    for i, vid in enumerate(res.log.vehicle_ids):
        xy = res.log.pos_m[:, i, :2]
        d = np.hypot(xy[:, 0] - tower.center_m[0], xy[:, 1] - tower.center_m[1]) - tower.radius_m
        assert d.min() >= sc.vehicle(vid).safety_radius_m, (vid, d.min())


def test_the_ground_next_to_the_tower_goes_to_who_can_map_it() -> None:
    sc = parse_scenario(_fields_yaml(known_tower=True))
    problem = prepare(sc, workers=1)
    t_area = [a.id for a in sc.areas].index("T_area")
    allowed = problem.costs.allowed[:, t_area]
    fixed_wing = [v.id for v in sc.vehicles].index("U1")
    fw = sc.vehicles[fixed_wing]
    assert fw.safety_radius_m > 0.5 * fw.swath_width_m
    assert not allowed[fixed_wing]  # its R^s exceeds half its swath: it cannot map round the tower
    assert allowed.any()
    best = max(problem.reach[(i, t_area)] for i in np.flatnonzero(allowed).tolist())
    assert problem.reach[(fixed_wing, t_area)] < best


def test_a_plan_blind_to_the_tower_passes_inside_its_keep_out_and_the_flight_keeps_clear() -> None:
    # the control of the known-tower checks above: without the tower, the pre-plan's lines pass within
    # R^s of it (so "every planned line keeps R^s" can fail), and the fleet finds it in flight and keeps
    # R^s from it all the same
    sc = parse_scenario(_fields_yaml(known_tower=False))
    plan, _ = preplan(sc, generations=20)
    tower = sc.obstacles[0]
    axis = shapely.Point(tower.center_m[:2])
    closest = {vid: min(axis.distance(shapely.LineString(ln.points()[:, :2])) if len(ln.points()) > 1
                        else axis.distance(shapely.Point(ln.points()[0, :2])) for ln in vp.lines)
               - tower.radius_m for vid, vp in plan.vehicles.items()}
    assert any(d < sc.vehicle(vid).safety_radius_m for vid, d in closest.items()), closest
    res = FleetSim(sc, plan).run()
    rep = build_report(res)
    assert any(res.obstacle_seen.values())
    assert rep["safety_violations"] == 0
    for i, vid in enumerate(res.log.vehicle_ids):
        xy = res.log.pos_m[:, i, :2]
        d = np.hypot(xy[:, 0] - tower.center_m[0], xy[:, 1] - tower.center_m[1]) - tower.radius_m
        assert d.min() >= sc.vehicle(vid).safety_radius_m, (vid, d.min())


def test_known_hazards_are_exported_as_geofence_exclusions() -> None:
    sc = parse_scenario(_fields_yaml(known_tower=True))
    polygons, circles = exclusion_zones(sc)
    assert len(polygons) == 1 and len(polygons[0]) == 4
    assert len(circles) == 1 and circles[0][2] == 8.0
    lat, lon = circles[0][:2]
    assert 0.0 < lat < 0.03 and 0.0 < lon < 0.03  # east and north of the origin (0, 0)


def test_keep_out_is_none_without_hazards_and_grows_by_the_safety_radius() -> None:
    sc = parse_scenario(_fields_yaml(known_tower=True))
    ko = keep_out_for(sc, sc.vehicles[1])
    assert ko is not None
    rs = sc.vehicles[1].safety_radius_m
    t = sc.known_obstacles[0]
    inside = (t.center_m[0] + t.radius_m + rs + KEEP_OUT_MARGIN_M - 1.0, t.center_m[1])
    outside = (t.center_m[0] + t.radius_m + rs + KEEP_OUT_MARGIN_M + 1.0, t.center_m[1])
    assert ko.touches_path(np.array([inside])) and not ko.touches_path(np.array([outside]))
    plain = parse_scenario({k: v for k, v in _fields_yaml(True).items()
                            if k not in ("no_fly", "known_obstacles")})
    assert keep_out_for(plain, plain.vehicles[0]) is None


def test_an_area_inside_a_no_fly_zone_is_a_clear_planning_error(tmp_path: Any, capsys: Any) -> None:
    d = _fields_yaml(known_tower=True)
    d["no_fly"].append({"id": "NF2", "polygon": [[250, 350], [1350, 350], [1350, 1350], [250, 1350]]})
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(d))
    assert main(["plan", str(path), "-o", str(tmp_path / "p.json"), "--generations", "2",
                 "--time-limit", "120"]) == 2
    err = capsys.readouterr().err
    assert "area L1: every vehicle able to map it would have to fly inside the keep-out" in err
    assert "Traceback" not in err


def test_an_orbit_round_a_known_tower_maps_the_ground_the_clipped_lines_leave() -> None:
    sc = parse_scenario(_fields_yaml(known_tower=True))
    area = sc.area("T_area")
    tower = sc.known_obstacles[0]
    ground = _ground(area).difference(shapely.Point(tower.center_m[:2]).buffer(tower.radius_m))
    for v in sc.vehicles:
        ko = keep_out_for(sc, v)
        assert ko is not None
        for la in layout_alternatives(area, v, keep_out=ko):
            orbits = [ln for ln in la.mapping_lines if ln.path_m is not None]
            assert len(orbits) == 1
            assert not any(ko.touches_path(ln.points()) for ln in la.lines)
            segs = la.mapping_segments_xy()
            with_orbit = ground.intersection(_swath_union([tuple(s) for s in segs], v.swath_width_m)).area
            straight = [(ln.start_m, ln.end_m) for ln in la.mapping_lines if ln.path_m is None]
            without = ground.intersection(_swath_union(straight, v.swath_width_m)).area
            assert with_orbit > without + 0.005 * ground.area, (v.id, with_orbit, without)


def test_the_plan_file_geofence_holds_the_known_hazards(
    fields_flight: tuple[Scenario, Any, dict[str, Any]], tmp_path: Any,
) -> None:
    sc, res, _ = fields_flight
    written = export_plan(res.plan, sc, "qgc", tmp_path)
    for path in written:
        fence = json.loads(path.read_text())["geoFence"]
        inclusion = [p for p in fence["polygons"] if p["inclusion"]]
        exclusion = [p for p in fence["polygons"] if not p["inclusion"]]
        assert len(inclusion) == 1 and len(exclusion) == 1 and len(exclusion[0]["polygon"]) == 4
        assert [c["circle"]["radius"] for c in fence["circles"]] == [8.0]
        assert all(c["inclusion"] is False for c in fence["circles"])
