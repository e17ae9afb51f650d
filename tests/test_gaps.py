"""Coverage gaps: where the unmapped ground is (report), in GeoJSON, and a follow-up that re-flies it."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point, Polygon, shape
from shapely.ops import unary_union
from sites import one_area_site

from common.coverage import REACH_MARGIN_M
from common.frames import enu_to_geodetic
from common.gaps import cells_geometry, convex_pieces, gap_polygons, gaps_geojson
from common.plan import Plan
from common.scenario import load_scenario, parse_scenario_yaml
from common.types import Obstacle, Origin, Scenario
from experiments.runs import preplan
from experiments.sim_cli import main as sim_main
from experiments.sim_followup import followup_run
from experiments.sim_safety import factory_for
from gcs.cli import main as gcs_main
from sitl_mock.fleetsim import FleetSim, SimParams, SimResult
from sitl_mock.report import build_report, write_report
from sitl_mock.sim_flight import MAP

ONE = one_area_site("one-vehicle")
AREA = Polygon([(300, 300), (800, 300), (800, 700), (300, 700)])


@pytest.fixture(scope="module")
def one() -> tuple[Scenario, Plan]:
    sc = parse_scenario_yaml(ONE)
    plan, _ = preplan(sc, generations=5)
    return sc, plan


def _fly(sc: Scenario, plan: Plan, time_cap_s: float | None = None) -> SimResult:
    fac = factory_for(sc, True)
    return FleetSim(sc, plan, params=SimParams(time_cap_s=time_cap_s), agent_factory=fac,
                    agent_kind=fac.agent_kind).run()


@pytest.fixture(scope="module")
def half(one: tuple[Scenario, Plan]) -> tuple[SimResult, dict[str, Any]]:
    """A flight stopped half way through its mapping lines, and its report."""
    sc, plan = one
    full = _fly(sc, plan)
    mapping_rows = np.flatnonzero(full.log.activity[:, 0] == MAP)
    cap = float(full.log.t_s[mapping_rows[len(mapping_rows) // 2]])
    res = _fly(sc, plan, time_cap_s=cap)
    return res, build_report(res)


def _flown_swath(res: SimResult) -> Any:
    """What the swath swept with the sensor on (on a mapping line, or over the area at its altitude),
    with shapely: independent of the report's raster."""
    xy = res.log.pos_m[:, 0, :2]
    over = shapely.contains_xy(AREA, xy[:, 0], xy[:, 1])
    rows = (res.log.activity[:, 0] == MAP) | (over & (np.abs(res.log.pos_m[:, 0, 2] - 100.0) <= 15.0))
    w = res.scenario.vehicles[0].swath_width_m
    pieces, run = [], []
    for k in range(len(rows)):
        if rows[k]:
            run.append(tuple(xy[k]))
        elif len(run) > 1:
            pieces.append(LineString(run).buffer(w / 2, cap_style="flat"))
            run = []
        else:
            run = []
    if len(run) > 1:
        pieces.append(LineString(run).buffer(w / 2, cap_style="flat"))
    return unary_union(pieces)


def test_a_half_flown_area_has_its_unflown_half_as_a_skipped_line_gap(half: tuple[SimResult, dict[str, Any]]
                                                                      ) -> None:
    res, rep = half
    a1 = rep["areas"]["A1"]
    assert 0.3 < a1["coverage"] < 0.7
    gaps = a1["gaps"]
    assert gaps and {g["reason"] for g in gaps} == {"skipped_line"}  # planned lines, not flown
    got = unary_union([Polygon(g["polygon"], g["holes"]) for g in gaps])
    want = AREA.difference(_flown_swath(res))
    # the same ground: area within 3 %, the symmetric difference a thin band along the outline
    assert got.area == pytest.approx(want.area, rel=0.03)
    assert got.symmetric_difference(want).area < 0.05 * want.area
    assert got.centroid.distance(want.centroid) < 10.0
    assert sum(g["area_m2"] for g in gaps) == pytest.approx(got.area, rel=1e-3)
    assert a1["coverage"] == pytest.approx(1.0 - got.area / AREA.area, abs=0.02)


def test_a_fully_mapped_area_has_no_gaps(one: tuple[Scenario, Plan]) -> None:
    sc, plan = one
    rep = build_report(_fly(sc, plan))
    # left: at most slivers where lines end at the area's edge (a swath's flat end, short of it)
    gaps = rep["areas"]["A1"]["gaps"]
    assert rep["areas"]["A1"]["coverage"] >= 0.995
    assert {g["reason"] for g in gaps} <= {"skipped_line"}
    assert sum(g["area_m2"] for g in gaps) <= 0.005 * AREA.area
    for g in gaps:
        assert AREA.exterior.distance(Polygon(g["polygon"]).representative_point()) < 10.0


def test_a_tower_in_the_area_leaves_a_keep_out_gap_round_it(one: tuple[Scenario, Plan]) -> None:
    """R^s 60 and a 60 m swath: from the footprint (60 m) to 60 + 60 + 14 - 30 = 104 m round the tower's
    axis no flight keeping R^s and the planned clearance (REACH_MARGIN_M) can map the ground."""
    sc, plan = one
    tower = Obstacle("O1", (550.0, 500.0, 0.0), 60.0, 300.0)
    wide = dataclasses.replace(sc.vehicles[0], safety_radius_m=60.0)
    sc2 = dataclasses.replace(sc, vehicles=(wide,), obstacles=(tower,))
    rep = build_report(_fly(sc2, plan))
    keep = [g for g in rep["areas"]["A1"]["gaps"] if g["reason"] == "keep_out"]
    assert len(keep) == 1
    ring = Polygon(keep[0]["polygon"], keep[0]["holes"])
    edge = 60.0 + 60.0 + REACH_MARGIN_M - 30.0
    # the flight itself keeps less than the planned clearance (its correction's margin): it may map the
    # outer few metres of that ring, never beyond it
    assert math.pi * ((edge - 10.0) ** 2 - 60.0**2) <= ring.area <= 1.05 * math.pi * (edge**2 - 60.0**2)
    assert ring.centroid.distance(Point(550, 500)) < 5.0
    assert ring.contains(Point(550 + edge - 15.0, 500)) and not ring.contains(Point(550 + edge + 20.0, 500))
    assert not ring.contains(Point(550, 500))  # the footprint itself is not mappable ground


def test_cells_geometry_is_exact_and_slivers_are_dropped() -> None:
    mask = np.zeros((20, 30), dtype=bool)
    mask[2:12, 5:25] = True  # 20 x 10 cells of 2 m: 800 m^2
    mask[15, 0] = True  # one 4 m^2 cell: a sliver
    geom = cells_geometry(mask, 100.0, 200.0, 2.0)
    assert geom.area == pytest.approx(804.0)
    polys = gap_polygons(mask, 100.0, 200.0, 2.0, min_area_m2=50.0)
    assert len(polys) == 1 and polys[0].area == pytest.approx(800.0, rel=0.02)
    assert polys[0].bounds == pytest.approx((110.0, 204.0, 150.0, 224.0), abs=2.0)


def test_convex_pieces_cover_a_non_convex_gap_inside_the_area() -> None:
    area = Polygon([(0, 0), (1000, 0), (1000, 1000), (0, 1000)])
    ell = Polygon([(100, 100), (600, 100), (600, 200), (200, 200), (200, 700), (100, 700)])
    pieces, dropped = convex_pieces(ell, area, margin_m=10.0)
    assert not dropped and len(pieces) >= 2
    for p in pieces:
        assert p.convex_hull.area == pytest.approx(p.area)
        assert area.buffer(1e-6).contains(p)
    assert ell.difference(unary_union(pieces)).area < 1.0
    assert unary_union(pieces).area < 1.6 * ell.buffer(10.0).area  # not the whole hull


def test_convex_pieces_keep_out_of_an_avoided_disc() -> None:
    area = Polygon([(0, 0), (1000, 0), (1000, 1000), (0, 1000)])
    gap = Polygon([(300, 300), (700, 300), (700, 700), (300, 700)])
    disc = Point(500, 500).buffer(100.0)
    pieces, dropped = convex_pieces(gap, area, margin_m=0.0, avoid=[disc])
    union = unary_union(pieces)
    assert gap.difference(disc).difference(unary_union(pieces + dropped)).area < 1.0  # the rest is all there
    assert sum(d.area for d in dropped) < 0.01 * gap.area  # slivers by the disc only
    assert union.intersection(disc).area < 0.1 * disc.area  # the disc left out (up to the hulls)
    plain, _ = convex_pieces(gap, area, margin_m=0.0)
    assert unary_union(plain).intersection(disc).area == pytest.approx(disc.area, rel=0.01)


# ---- GeoJSON ------------------------------------------------------------------------------------------
def _validate_rfc7946(doc: Any) -> list[Any]:
    """A small RFC 7946 check of a FeatureCollection of Polygons; returns the shapely geometries."""
    assert doc["type"] == "FeatureCollection" and isinstance(doc["features"], list)
    out = []
    for f in doc["features"]:
        assert f["type"] == "Feature" and isinstance(f["properties"], dict)
        g = f["geometry"]
        assert g["type"] == "Polygon" and isinstance(g["coordinates"], list) and g["coordinates"]
        for n, ring in enumerate(g["coordinates"]):
            assert len(ring) >= 4 and ring[0] == ring[-1]  # linear rings are closed
            for pos in ring:
                assert len(pos) == 2
                lon, lat = pos
                assert -180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0
            lr = shapely.geometry.LinearRing(ring)
            assert lr.is_ccw == (n == 0)  # exteriors counter-clockwise, holes clockwise
        geom = shape(g)
        assert geom.is_valid and geom.area > 0
        out.append(geom)
    return out


def test_gaps_geojson_is_rfc7946_and_lies_where_the_gaps_are(half: tuple[SimResult, dict[str, Any]],
                                                              tmp_path: Path) -> None:
    res, rep = half
    origin = res.scenario.origin
    doc = json.loads(json.dumps(gaps_geojson(rep["areas"], origin, res.scenario.name)))
    geoms = _validate_rfc7946(doc)
    gaps = rep["areas"]["A1"]["gaps"]
    assert len(geoms) == len(gaps)
    for geom, gap, f in zip(geoms, gaps, doc["features"], strict=True):
        assert f["properties"]["reason"] == gap["reason"] and f["properties"]["area"] == "A1"
        c = Polygon(gap["polygon"]).representative_point()
        lat, lon, _ = enu_to_geodetic(c.x, c.y, 0.0, origin)
        assert geom.contains(Point(float(lon), float(lat)))  # [lon, lat] order, the right place
    # a hole comes out clockwise
    holed = {"A1": {"gaps": [{"polygon": [[0, 0], [100, 0], [100, 100], [0, 100]],
                              "holes": [[[20, 20], [20, 80], [80, 80], [80, 20]]],
                              "area_m2": 6400.0, "reason": "unflown"}]}}
    (g,) = _validate_rfc7946(gaps_geojson(holed, Origin(47.0, 8.0, 400.0)))
    assert len(g.interiors) == 1


def test_comap_sim_run_writes_the_gaps_geojson(tmp_path: Path) -> None:
    scen = tmp_path / "s.yaml"
    scen.write_text(ONE.replace("[800, 300], [800, 700]", "[1500, 300], [1500, 700]"))
    out = tmp_path / "g.geojson"
    # a short time cap: most of the area is left
    assert sim_main(["run", str(scen), "--preplan-generations", "3", "--time-cap", "200",
                     "--gaps-geojson", str(out), "--report", str(tmp_path / "r.json")]) == 0
    geoms = _validate_rfc7946(json.loads(out.read_text()))
    rep = json.loads((tmp_path / "r.json").read_text())
    assert len(geoms) == len(rep["areas"]["A1"]["gaps"]) >= 1


# ---- follow-up ----------------------------------------------------------------------------------------
@pytest.fixture()
def half_files(half: tuple[SimResult, dict[str, Any]], tmp_path: Path) -> tuple[Path, Path]:
    scen = tmp_path / "one.yaml"
    scen.write_text(ONE)
    return scen, write_report(half[1], tmp_path / "r.json")


def test_plan_gaps_writes_a_follow_up_plan_covering_every_gap(half_files: tuple[Path, Path], tmp_path: Path,
                                                              half: tuple[SimResult, dict[str, Any]]) -> None:
    scen, report = half_files
    out = tmp_path / "fu" / "followup.json"
    assert gcs_main(["plan", str(scen), "--gaps", str(report), "-o", str(out), "--generations", "10",
                     "--time-limit", "600",
                     "--quiet"]) == 0
    follow = load_scenario(out.with_name("followup.scenario.yaml"))  # beside the plan
    plan = json.loads(out.read_text())
    assert plan["scenario"] == follow.name
    tasks = {ln["task"] for v in plan["vehicles"].values() for ln in v["lines"] if ln["kind"] == "mapping"}
    assert tasks == {a.id for a in follow.areas}
    assert plan["metadata"]["scenario_source"] == str(out.with_name("followup.scenario.yaml"))
    assert follow.vehicles == load_scenario(scen).vehicles and not follow.key_targets
    pieces = {a.id: Polygon(a.polygon_m) for a in follow.areas}
    for k, gap in enumerate(half[1]["areas"]["A1"]["gaps"]):
        covering = plan["metadata"]["followup"]["gaps"][k]["pieces"]
        assert covering and set(covering) <= tasks  # each gap's pieces are some vehicle's tasks
        union = unary_union([pieces[p] for p in covering])
        assert Polygon(gap["polygon"]).difference(union).area < 1.0
    # --gaps-scenario puts it elsewhere
    other = tmp_path / "x" / "f.yaml"
    assert gcs_main(["plan", str(scen), "--gaps", str(report), "--gaps-scenario", str(other),
                     "--generations", "3", "--time-limit", "600", "--quiet"]) == 0
    assert load_scenario(other).areas == follow.areas


def test_plan_gaps_refuses_a_report_of_another_scenario_or_without_gaps(
    half_files: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scen, report = half_files
    rep = json.loads(report.read_text())
    out = tmp_path / "p.json"

    def refused(data: Any, field: str) -> None:
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps(data))
        capsys.readouterr()
        assert gcs_main(["plan", str(scen), "--gaps", str(bad), "-o", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert field in err and "Traceback" not in err
        assert not out.exists()

    refused({**rep, "scenario": "another"}, "report.scenario")
    refused({**rep, "areas": {**rep["areas"], "A9": rep["areas"]["A1"]}}, "report.areas")
    refused({**rep, "areas": {"A1": {**rep["areas"]["A1"], "gaps": []}}}, "report.areas")
    refused({**rep, "areas": {"A1": {k: v for k, v in rep["areas"]["A1"].items() if k != "gaps"}}},
            "report.areas.A1.gaps")
    refused([1, 2], "report")
    (tmp_path / "bad.json").write_text("{not json")
    assert gcs_main(["plan", str(scen), "--gaps", str(tmp_path / "bad.json"), "-o", str(out)]) == 2
    assert "--gaps" in capsys.readouterr().err


def test_a_follow_up_brings_the_half_flown_area_to_full_coverage(half: tuple[SimResult, dict[str, Any]]
                                                                 ) -> None:
    res, _ = half
    run = followup_run(res.scenario, res, generations=10)
    a1 = run.areas["A1"]
    assert a1.first < 0.7 and run.pieces >= 1
    assert a1.combined >= 0.995 and a1.combined_of_reachable >= 0.995
    assert run.followup_safety_violations == 0


def test_comap_sim_run_flies_a_plan_file_and_refuses_one_of_another_scenario(
    half_files: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scen, report = half_files
    out = tmp_path / "followup.json"
    assert gcs_main(["plan", str(scen), "--gaps", str(report), "-o", str(out), "--generations", "5",
                     "--time-limit", "600",
                     "--quiet"]) == 0
    follow = out.with_name("followup.scenario.yaml")
    r2 = tmp_path / "r2.json"
    assert sim_main(["run", str(follow), "--plan", str(out), "--report", str(r2)]) == 0
    rep2 = json.loads(r2.read_text())
    assert rep2["scenario"] == "one-vehicle-followup"
    assert rep2["preplan_makespan_s"] == pytest.approx(json.loads(out.read_text())["makespan_s"], abs=0.01)
    capsys.readouterr()
    assert sim_main(["run", str(scen), "--plan", str(out)]) == 2
    assert "--plan" in capsys.readouterr().err


def test_a_follow_up_re_flies_the_ground_beside_a_tower_that_only_the_smaller_airframe_may_reach() -> None:
    """A fixed wing (R^s 60 m) and a multirotor (R^s 30 m) can both map A1; round a tower the follow-up
    leaves out of its pieces only the disc neither may enter (the multirotor's keep-out, with the
    pre-plan's margin), so the band between the two keep-outs, mappable by the multirotor, is re-flown
    (by a ring and pieces) instead of dropped."""
    from common.coverage import keep_out_radius_m
    from common.keepout import KEEP_OUT_MARGIN_M
    from gcs.followup import followup_scenario, keep_out_discs

    sc = parse_scenario_yaml(ONE.replace(
        "  - {id: U1, airframe: multirotor-a, start: [100, 100, 100, 0]}",
        "  - {id: U1, airframe: multirotor-a, start: [100, 100, 100, 0]}\n"
        "  - {id: U2, airframe: fixed-wing-a, start: [100, 400, 100, 0]}"))
    tower = Obstacle("O1", (550.0, 500.0, 0.0), 20.0, 200.0)
    sc = dataclasses.replace(sc, obstacles=(tower,))
    (area,) = sc.areas
    radii = {v.id: keep_out_radius_m(tower, area.altitude_m, v.safety_radius_m + KEEP_OUT_MARGIN_M)
             for v in sc.vehicles}
    assert radii["U1"] < radii["U2"]
    (disc,) = keep_out_discs(sc, area)
    assert math.sqrt(disc.area / math.pi) == pytest.approx(radii["U1"], rel=0.01)
    # a gap: the ring between the two keep-outs, where only the multirotor may fly
    ring = Point(550, 500).buffer(radii["U2"]).difference(Point(550, 500).buffer(radii["U1"]))
    report = {"scenario": sc.name, "areas": {"A1": {"gaps": [
        {"reason": "skipped_line", "polygon": [list(c) for c in ring.exterior.coords],
         "holes": [[list(c) for c in ring.interiors[0].coords]]}]}}}
    follow = followup_scenario(sc, report)
    flown = unary_union([Polygon(a.polygon_m, a.holes_m) for a in follow.scenario.areas])
    assert flown.intersection(ring).area >= 0.8 * ring.area  # re-flown, not dropped as slivers
    rings = [a for a in follow.scenario.areas if a.ring_m is not None]
    lines = unary_union([Polygon(a.polygon_m) for a in follow.scenario.areas if a.ring_m is None])
    assert len(rings) == 1  # the ground nearest the tower is a ring's; the pieces keep out of the disc
    assert lines.intersection(Point(550, 500).buffer(radii["U1"] - 1.0)).area < 0.01 * ring.area
