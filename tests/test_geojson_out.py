"""GeoJSON out for GIS: RFC 7946 validity, the round trip GeoJSON -> scenario -> plan -> GeoJSON, and a
field imported from GeoJSON flown in the simulator end to end."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rfc7946 import RFC7946Error, check_feature_collection
from shapely.geometry import LineString, Point, Polygon, shape
from shapely.ops import unary_union

from common.frames import enu_to_geodetic, geodetic_to_enu
from common.geo import read_geo_file
from common.geojson import (
    feature,
    feature_collection,
    mission_geojson,
    polygon_geometry,
    report_photos,
    track_features,
)
from common.scenario import load_scenario
from common.types import Origin, Scenario
from experiments.sim_cli import main as sim_main
from gcs.cli import main as gcs_main

GEO = Path(__file__).resolve().parent / "data" / "geo"


def _enu(coords: Any, origin: Origin) -> np.ndarray:
    a = np.asarray(coords, dtype=float)
    x, y, _ = geodetic_to_enu(a[:, 1], a[:, 0], origin.alt_m, origin)
    return np.column_stack([x, y])


def _new(tmp_path: Path, areas: Path, fleet: Path, name: str = "s.yaml") -> Path:
    out = tmp_path / name
    assert gcs_main(["scenario", "new", "--areas", str(areas), "--fleet", str(fleet), "-o", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> tuple[Scenario, dict[str, Any], dict[str, Any]]:
    """flevoland.geojson imported with comap-gcs scenario new and flown by comap-sim run --geojson."""
    tmp = tmp_path_factory.mktemp("flown")
    scen = _new(tmp, GEO / "flevoland.geojson", GEO / "fleet.yaml")
    out, rep = tmp / "run.geojson", tmp / "run.json"
    assert sim_main(["run", str(scen), "--preplan-generations", "10", "--geojson", str(out),
                     "--report", str(rep)]) == 0
    return load_scenario(scen), json.loads(out.read_text()), json.loads(rep.read_text())


# ---- the checker itself -------------------------------------------------------------------------------
def test_the_rfc7946_checker_refuses_what_the_rfc_forbids() -> None:
    square = [[5.0, 52.0], [5.1, 52.0], [5.1, 52.1], [5.0, 52.1], [5.0, 52.0]]
    good = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [square]}}]}
    assert len(check_feature_collection(good)) == 1
    bad = [("crs", lambda d: d.update(crs={"type": "name", "properties": {"name": "EPSG:4326"}})),
           ("clockwise exterior", lambda d: d["features"][0]["geometry"]["coordinates"][0].reverse()),
           ("unclosed", lambda d: d["features"][0]["geometry"]["coordinates"][0].pop()),
           ("latitude", lambda d: d["features"][0]["geometry"]["coordinates"][0][1].__setitem__(1, 91.0)),
           ("counter-clockwise hole",
            lambda d: d["features"][0]["geometry"]["coordinates"].append(
                [[5.02, 52.02], [5.04, 52.02], [5.04, 52.04], [5.02, 52.04], [5.02, 52.02]]))]
    for _, spoil in bad:
        doc = copy.deepcopy(good)
        spoil(doc)
        with pytest.raises(RFC7946Error):
            check_feature_collection(doc)


# ---- a flown run ---------------------------------------------------------------------------------------
def test_the_run_geojson_is_rfc7946_with_every_layer(flown: tuple[Scenario, dict[str, Any], dict[str, Any]]
                                                     ) -> None:
    s, doc, report = flown
    geoms = check_feature_collection(doc)
    kinds = [f["properties"]["kind"] for f in doc["features"]]
    assert {"region", "area", "no_fly", "obstacle", "home", "line", "track"} <= set(kinds)
    # plan lines: one per line of the flown plan, on the vehicles' paths
    lines = [(f, g) for f, g in zip(doc["features"], geoms, strict=True) if f["properties"]["kind"] == "line"]
    mapped = {f["properties"]["task"] for f, _ in lines if f["properties"]["line_kind"] == "mapping"}
    assert mapped == {a.id for a in s.areas}
    assert {f["properties"]["vehicle"] for f, _ in lines} == set(report["vehicles"])
    for f, g in lines:
        assert len(f["geometry"]["coordinates"][0]) == 3  # [lon, lat, alt]
        if f["properties"]["line_kind"] == "mapping":  # a mapping line runs across its field
            area = shape(next(a["geometry"] for a in doc["features"] if a["properties"]["kind"] == "area"
                              and a["properties"]["id"] == f["properties"]["task"]))
            assert area.contains(g.interpolate(0.5, normalized=True))
    # the tracks start and end over each vehicle's home
    for v in s.vehicles:
        tr = [f for f in doc["features"]
              if f["properties"]["kind"] == "track" and f["properties"]["vehicle"] == v.id]
        assert tr
        for pos in (tr[0]["geometry"]["coordinates"][0], tr[-1]["geometry"]["coordinates"][-1]):
            xy = _enu([pos[:2]], s.origin)[0]
            assert np.hypot(*(xy - np.asarray(v.start_m[:2]))) < 3 * v.turn_radius_m


def _swaths(doc: dict[str, Any], s: Scenario, area_id: str, *, mapping_only: bool) -> list[Any]:
    """The swath of every flown stretch with the sensor on over ``area_id``: on a mapping line of it,
    or (unless ``mapping_only``) inside its outline within 15 m of its altitude, as the report defines
    coverage; each a polyline buffered by half the vehicle's swath, flat at the ends."""
    area = s.area(area_id)
    outline = Polygon(area.polygon_m)
    out = []
    for f in doc["features"]:
        p = f["properties"]
        if p["kind"] != "track" or not area.mappable_by(s.vehicle(p["vehicle"])):
            continue
        c = np.asarray(f["geometry"]["coordinates"], dtype=float)
        x, y, z = geodetic_to_enu(c[:, 1], c[:, 0], c[:, 2], s.origin)
        xyz = np.column_stack([x, y, z])
        mid = 0.5 * (xyz[1:] + xyz[:-1])
        if p["activity"] == "mapping" and p["task"] == area_id:
            on = np.ones(len(mid), dtype=bool)
        elif mapping_only:
            continue
        else:
            inside = np.array([outline.contains(Point(m[0], m[1])) for m in mid])
            on = inside & (np.abs(mid[:, 2] - area.altitude_m) <= 15.0)
        w = s.vehicle(p["vehicle"]).swath_width_m
        k = 0
        while k < len(on):  # runs of segments with the sensor on
            if not on[k]:
                k += 1
                continue
            j = k
            while j < len(on) and on[j]:
                j += 1
            out.append(LineString(xyz[k:j + 1, :2]).buffer(w / 2, cap_style="flat", join_style="round"))
            k = j
    return out


def test_a_field_from_geojson_is_covered_by_the_flown_swaths(
        flown: tuple[Scenario, dict[str, Any], dict[str, Any]]) -> None:
    """Independent of the report's raster: the union (shapely) of the swaths of the flown tracks of the
    GeoJSON covers each field imported from GeoJSON (its outline as the file gives it)."""
    s, doc, report = flown
    fields = {f.name: f for f in read_geo_file(GEO / "flevoland.geojson")[0] if f.kind == "area"}
    for area in s.areas:
        outline = Polygon(_enu(fields[area.id].polygons[0][0], s.origin))
        covered = unary_union(_swaths(doc, s, area.id, mapping_only=False)).intersection(outline).area
        assert covered / outline.area >= 0.995, (area.id, covered / outline.area)
        assert report["areas"][area.id]["coverage"] >= 0.995
        # not vacuous: every other mapping line alone leaves much of the field unmapped
        lines = _swaths(doc, s, area.id, mapping_only=True)
        assert unary_union(lines[::2]).intersection(outline).area / outline.area < 0.8


def test_tracks_are_cut_where_the_activity_changes() -> None:
    t = np.arange(0.0, 10.0, 1.0)
    pos = np.zeros((10, 1, 3))
    pos[:, 0, 0] = np.arange(10) * 10.0  # a straight line east
    act = np.array([[0]] * 4 + [[1]] * 6, dtype=np.int8)
    feats = track_features(("U1",), t, pos, act, ("navigation", "mapping"), Origin(52.5, 5.7, 0.0))
    assert [f["properties"]["activity"] for f in feats] == ["navigation", "mapping"]
    assert [len(f["geometry"]["coordinates"]) for f in feats] == [2, 2]  # straight: simplified to its ends
    assert feats[0]["geometry"]["coordinates"][-1] == feats[1]["geometry"]["coordinates"][0]  # no break
    assert feats[1]["properties"]["t_start_s"] == 4.0 and feats[1]["properties"]["t_end_s"] == 9.0


def test_photos_in_a_report_become_points_where_they_were_taken() -> None:
    sc = load_scenario_from_geojson()
    report = {"areas": {}, "vehicles": {"U1": {"photos": [{"position": [100.0, 200.0, 110.0], "t_s": 12.5,
                                                          "area": "A"}]}},
              "photos": [[300.0, 400.0, 90.0]]}
    assert len(report_photos(report)) == 2
    doc = mission_geojson(sc, report=report)
    check_feature_collection(doc)
    photos = [f for f in doc["features"] if f["properties"]["kind"] == "photo"]
    assert photos[1]["properties"] == {"kind": "photo", "vehicle": "U1", "t_s": 12.5, "area": "A"}
    lat, lon, alt = enu_to_geodetic(100.0, 200.0, 110.0, sc.origin)
    got = photos[1]["geometry"]["coordinates"]
    assert got[:2] == pytest.approx([float(lon), float(lat)], abs=1e-8)
    assert got[2] == pytest.approx(alt, abs=0.01)


def load_scenario_from_geojson() -> Scenario:
    from common.scenario import parse_scenario

    return parse_scenario({"name": "x", "vehicles": [{"id": "U1", "airframe": "multirotor-a",
                                                      "start_lonlat": [5.7030, 52.5115, 60, 0]}],
                           "areas": [{"from": str(GEO / "flevoland.geojson")}]})


# ---- round trip ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("source", ["flevoland.geojson", "beauce.kml"])
def test_geojson_in_scenario_plan_geojson_out_keeps_the_outlines(source: str, tmp_path: Path) -> None:
    fleet = GEO / "fleet.yaml"
    if source.endswith(".kml"):
        fleet = tmp_path / "fleet.yaml"
        fleet.write_text("name: beauce\nvehicles:\n"
                         "  - {id: U2, airframe: multirotor-a, start_lonlat: [1.7600, 48.2990, 60, 90]}\n")
    scen = _new(tmp_path, GEO / source, fleet)
    plan, out = tmp_path / "plan.json", tmp_path / "out.geojson"
    assert gcs_main(["plan", str(scen), "-o", str(plan), "--generations", "5",
                     "--time-limit", "600", "--quiet"]) == 0
    assert gcs_main(["export", str(plan), "--format", "geojson", "-o", str(out)]) == 0
    doc = json.loads(out.read_text())
    check_feature_collection(doc)
    s = load_scenario(scen)
    inputs = {f.name: f for f in read_geo_file(GEO / source)[0] if f.kind in ("area", "no_fly")}
    outputs = {f["properties"]["id"]: f for f in doc["features"]
               if f["properties"]["kind"] in ("area", "no_fly")}
    assert len(outputs) == len(inputs) >= 2
    for feat in inputs.values():
        got = shape(outputs[feat.name.replace(" ", "_")]["geometry"])
        rings_in = [_enu(r, s.origin) for r in feat.polygons[0]]
        rings_out = [_enu(got.exterior.coords, s.origin), *(_enu(h.coords, s.origin) for h in got.interiors)]
        assert len(rings_in) == len(rings_out)  # holes kept
        for a, b in zip(rings_in, rings_out, strict=True):
            assert Polygon(a).hausdorff_distance(Polygon(b)) < 0.1
    # the exported file reads back as the scenario it shows (plan lines skipped)
    again = load_scenario(_new(tmp_path, out, fleet, "again.yaml"))
    assert [a.id for a in again.areas] == [a.id for a in s.areas]
    for a, b in zip(again.areas, s.areas, strict=True):
        ga = Polygon(_enu_of(a.polygon_m, again.origin, s.origin), [_enu_of(h, again.origin, s.origin)
                                                                      for h in a.holes_m])
        assert ga.hausdorff_distance(Polygon(b.polygon_m, b.holes_m)) < 0.1
        assert (a.altitude_m, a.sensors, a.overlap) == (b.altitude_m, b.sensors, b.overlap)
    assert [(k.id, k.radius_m, k.height_m) for k in again.known_obstacles] == \
        [(k.id, k.radius_m, k.height_m) for k in s.known_obstacles]


def _enu_of(ring: Any, src: Origin, dst: Origin) -> np.ndarray:
    a = np.asarray(ring, dtype=float)
    lat, lon, _ = enu_to_geodetic(a[:, 0], a[:, 1], 0.0, src)
    return _enu(np.column_stack([lon, lat]), dst)


def test_export_geojson_takes_the_report_gaps(
        tmp_path: Path, flown: tuple[Scenario, dict[str, Any], dict[str, Any]]) -> None:
    s, _, report = flown
    report = copy.deepcopy(report)
    a = s.areas[0]
    x0, y0 = np.asarray(a.polygon_m).mean(axis=0)
    report["areas"][a.id]["gaps"] = [{"polygon": [[x0, y0], [x0 + 30, y0], [x0 + 30, y0 + 30], [x0, y0 + 30]],
                                      "holes": [], "area_m2": 900.0, "reason": "skipped_line"}]
    (tmp_path / "r.json").write_text(json.dumps(report))
    scen = _new(tmp_path, GEO / "flevoland.geojson", GEO / "fleet.yaml")
    assert gcs_main(["plan", str(scen), "-o", str(tmp_path / "p.json"), "--generations", "3",
                     "--time-limit", "600", "--quiet"]) == 0
    assert gcs_main(["export", str(tmp_path / "p.json"), "--format", "geojson", "-o", str(tmp_path),
                     "--report", str(tmp_path / "r.json")]) == 0
    doc = json.loads((tmp_path / f"{s.name}.geojson").read_text())
    check_feature_collection(doc)
    (gap,) = [f for f in doc["features"] if f["properties"]["kind"] == "gap"]
    assert gap["properties"]["area"] == a.id and gap["properties"]["reason"] == "skipped_line"
    assert shape(gap["geometry"]).contains(shape({"type": "Point", "coordinates": list(
        map(float, enu_to_geodetic(x0 + 15, y0 + 15, 0.0, s.origin)[1::-1]))}))


@settings(max_examples=60, deadline=None)
@given(lat=st.floats(-75, 75), lon=st.floats(-179, 179), seed=st.integers(0, 2**32 - 1),
       clockwise=st.booleans())
def test_any_polygon_is_written_by_the_right_hand_rule_and_comes_back(lat: float, lon: float, seed: int,
                                                                      clockwise: bool) -> None:
    """Random simple polygons with a hole, given in either winding anywhere on Earth: RFC 7946 rings
    whose ENU positions come back within 1 mm."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 13))  # gaps < 130 deg: the edges pass > 120 m from the centre, round the hole
    ang = (np.arange(n) + rng.uniform(0.1, 0.9, n)) * 2 * np.pi / n
    rad = rng.uniform(300, 2000, n)
    ext = np.column_stack([rad * np.cos(ang), rad * np.sin(ang)]) + 5000.0  # star-shaped: simple
    hole = np.array([[-50, -50], [50, -50], [50, 50], [-50, 50]]) + 5000.0
    assert Polygon(ext, [hole]).is_valid
    if clockwise:
        ext, hole = ext[::-1], hole[::-1]
    o = Origin(lat, lon, 100.0)
    doc = feature_collection([feature(polygon_geometry(ext, [hole], o), {"kind": "area"})])
    (geom,) = check_feature_collection(json.loads(json.dumps(doc)))
    back = _enu(np.asarray(geom.exterior.coords)[:-1], o)
    # same vertices (the writer may have reversed the order)
    d = np.linalg.norm(back[:, None, :] - ext[None, :, :], axis=2).min(axis=1)
    assert d.max() < 1e-3
    hole_back = _enu(np.asarray(geom.interiors[0].coords), o)
    assert Polygon(ext, [hole]).area == pytest.approx(Polygon(back, [hole_back]).area, rel=1e-6)


# ---- non-convex fields with holes, from GeoJSON and from KML, flown ------------------------------------
@pytest.fixture(scope="module", params=["lshaped.geojson", "beauce.kml"])
def flown_field(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
                ) -> tuple[str, Scenario, dict[str, Any], dict[str, Any]]:
    """A file of non-convex fields with holes (and a no-fly zone) imported with comap-gcs scenario new,
    a fixed wing and a multirotor launched just south-west of them, flown by comap-sim run --geojson."""
    source: str = request.param
    tmp = tmp_path_factory.mktemp("field")
    ring = np.array([c for f in read_geo_file(GEO / source)[0] if f.kind == "area"
                     for poly in f.polygons for c in poly[0]], dtype=float)
    lon, lat = ring[:, 0].min() - 0.002, ring[:, 1].min() - 0.0015
    fleet = tmp / "fleet.yaml"
    lo2 = lon + 0.001
    fleet.write_text("name: field\nseed: 3\nvehicles:\n"
                     f"  - {{id: U1, airframe: fixed-wing-a, start_lonlat: [{lon:.6f}, {lat:.6f}, 100, 0]}}\n"
                     f"  - {{id: U2, airframe: multirotor-a, start_lonlat: [{lo2:.6f}, {lat:.6f}, 60, 0]}}\n")
    scen = _new(tmp, GEO / source, fleet)
    out, rep = tmp / "run.geojson", tmp / "run.json"
    assert sim_main(["run", str(scen), "--preplan-generations", "10", "--geojson", str(out),
                     "--report", str(rep)]) == 0
    return source, load_scenario(scen), json.loads(out.read_text()), json.loads(rep.read_text())


def test_non_convex_fields_with_holes_are_covered_by_the_flown_swaths(
        flown_field: tuple[str, Scenario, dict[str, Any], dict[str, Any]]) -> None:
    """The same independent measure on non-convex fields with holes: the shapely union of the flown
    swaths covers >= 99.5 % of each field's ground (its outline less its holes, as the file gives them)."""
    source, s, doc, report = flown_field
    assert any(a.holes_m for a in s.areas)  # the fixture really has holes
    if source == "lshaped.geojson":  # and really is non-convex
        assert any(not Polygon(a.polygon_m).equals(Polygon(a.polygon_m).convex_hull) for a in s.areas)
    for area in s.areas:
        ground = Polygon(area.polygon_m, [list(h) for h in area.holes_m])
        covered = unary_union(_swaths(doc, s, area.id, mapping_only=False)).intersection(ground).area
        assert covered / ground.area >= 0.995, (source, area.id, covered / ground.area)
        assert report["areas"][area.id]["coverage"] >= 0.995, (source, area.id)
        lines = _swaths(doc, s, area.id, mapping_only=True)
        assert unary_union(lines[::2]).intersection(ground).area / ground.area < 0.8
