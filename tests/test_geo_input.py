"""Geographic input: GeoJSON / KML files and lon/lat in a scenario, placed in a local ENU frame."""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from common.errors import ScenarioError
from common.frames import enu_to_geodetic, geodetic_to_enu
from common.geo import parse_geojson, parse_kml, read_geo_file
from common.geoinput import GEO_REGION_MARGIN_M, auto_origin, resolve_geography
from common.scenario import (
    builtin_scenario,
    builtin_scenario_names,
    builtin_scenario_path,
    load_scenario,
    parse_scenario,
    parse_scenario_yaml,
    scenario_to_dict,
    scenario_to_yaml,
)
from common.types import Origin, Region
from gcs.cli import main as gcs_main

DATA = Path(__file__).resolve().parent / "data"
GEO = DATA / "geo"
FLEET = [{"id": "U1", "airframe": "fixed-wing-a", "start_lonlat": [5.7030, 52.5115, 100, 0]},
         {"id": "U2", "airframe": "multirotor-a", "start_lonlat": [5.7070, 52.5115, 60, 0]}]


def _enu(lonlat: Any, origin: Origin) -> np.ndarray:
    a = np.asarray(lonlat, dtype=float)
    x, y, _ = geodetic_to_enu(a[:, 1], a[:, 0], origin.alt_m, origin)
    return np.column_stack([x, y])


# ---- readers ------------------------------------------------------------------------------------------
def test_geojson_features_keep_kinds_holes_and_parts() -> None:
    feats, faults = read_geo_file(GEO / "lshaped.geojson")
    assert faults == []
    by = {f.name: f for f in feats}
    assert set(by) == {"L-field", "Twin", "Village"}  # the plan line (an output kind) is skipped
    assert by["L-field"].kind == "area" and len(by["L-field"].polygons[0]) == 2  # exterior + the pond
    assert len(by["Twin"].polygons) == 2  # a MultiPolygon: two parts
    assert by["Village"].kind == "no_fly" and len(by["Village"].polygons[0]) == 2
    ext = by["L-field"].polygons[0][0]
    assert len(ext) == 6 and ext[0] != ext[-1]  # the closing position dropped, the L's six corners kept


def test_kml_kinds_from_folders_and_extended_data() -> None:
    feats, faults = read_geo_file(GEO / "beauce.kml")
    assert faults == []
    kinds = [(f.name, f.kind) for f in feats]
    assert kinds == [("Parcelle Nord", "area"), ("Parcelle Etang", "area"), ("Hameau", "no_fly"),
                     ("Chateau d'eau", "obstacle"), ("Silo", "obstacle")]
    etang = feats[1]
    assert len(etang.polygons[0]) == 2  # innerBoundaryIs kept as a hole
    assert etang.properties["overlap"] == "0.3" and feats[3].point == (1.768, 48.304)


def test_kmz_reads_like_its_kml(tmp_path: Path) -> None:
    kmz = tmp_path / "beauce.kmz"
    with zipfile.ZipFile(kmz, "w") as z:
        z.write(GEO / "beauce.kml", "doc.kml")
    a, _ = read_geo_file(GEO / "beauce.kml")
    b, faults = read_geo_file(kmz)
    assert faults == []
    assert [(f.kind, f.polygons, f.point) for f in a] == [(f.kind, f.polygons, f.point) for f in b]


BAD_GEOJSON = [
    ({"type": "Feature", "properties": {"kind": "area"},
      "geometry": {"type": "Polygon", "coordinates": [[[5.7, 95.0], [5.8, 52.5], [5.8, 52.6]]]}},
     "feature.geometry.coordinates[0][0][1]", "latitude"),
    ({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "Point", "coordinates": [5.7, 52.5]}},
        {"type": "Feature", "properties": {"kind": "pond"},
         "geometry": {"type": "Point", "coordinates": [5.7, 52.5]}}]},
     "features[0].properties.kind", "needs a kind"),
    ({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"kind": "area"},
         "geometry": {"type": "Polygon", "coordinates": [[[5.7, 52.5], [5.8, 52.5], [5.7, 52.5]]]}},
        {"type": "Feature", "properties": {"kind": "pond"}, "geometry": None}]},
     "features[0].geometry.coordinates[0]", "at least 3 distinct"),
    ({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"kind": "pond"}, "geometry": None}]},
     "features[0].properties.kind", "must be one of area"),
    ({"type": "FeatureCollection", "crs": {"type": "name", "properties": {"name": "EPSG:3857"}},
      "features": []}, "crs", "EPSG:4326"),
    ({"type": "Feature", "properties": {"kind": "area"},
      "geometry": {"type": "LineString", "coordinates": [[5.7, 52.5], [5.8, 52.5]]}},
     "feature.geometry.type", "Polygon"),
    ({"type": "Feature", "properties": {"kind": "area"},
      "geometry": {"type": "Polygon", "coordinates": [[[600000.0, 5800000.0], [1, 2], [3, 4]]]}},
     "feature.geometry.coordinates[0][0][0]", "projected"),
]


@pytest.mark.parametrize(("doc", "where", "words"), BAD_GEOJSON)
def test_bad_geojson_names_the_file_feature_and_field(doc: Any, where: str, words: str) -> None:
    _, faults = parse_geojson(json.dumps(doc), "fields.geojson")
    assert faults, "a fault is expected"
    assert faults[0].path == f"fields.geojson: {where}" and words in faults[0].message, faults


def test_bad_kml_names_the_placemark_and_field() -> None:
    text = (GEO / "beauce.kml").read_text().replace("1.7660,48.3004,0", "1.7660;48.3004")
    _, faults = parse_kml(text, "beauce.kml")
    assert len(faults) == 1
    assert faults[0].path == ("beauce.kml: Placemark[0] ('Parcelle Nord').Polygon.outerBoundaryIs.LinearRing"
                              ".coordinates[1]")
    _, faults = parse_kml('<?xml version="1.0"?><!DOCTYPE kml [<!ENTITY a "aaaa">]><kml>&a;</kml>', "x.kml")
    assert "DOCTYPE" in faults[0].message
    _, faults = parse_kml("<kml><Document><Placemark>", "x.kml")
    assert "not valid XML at line 1" in faults[0].message
    _, faults = parse_kml("<gpx/>", "x.gpx.kml")
    assert "root element is <gpx>" in faults[0].message


# ---- the frame ------------------------------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(lat=st.floats(-70, 70), lon=st.floats(-180, 180), w=st.floats(100, 20_000), h=st.floats(100, 20_000),
       alt=st.floats(-100, 3000))
def test_auto_origin_puts_the_input_at_the_margin(lat: float, lon: float, w: float, h: float, alt: float
                                                  ) -> None:
    # a box of w x h metres round (lat, lon), across the antimeridian too
    c = Origin(lat, lon, alt)
    xs, ys = [-w / 2, w / 2, w / 2, -w / 2, 0.0], [-h / 2, -h / 2, h / 2, h / 2, 0.0]
    la, lo, _ = enu_to_geodetic(xs, ys, 0.0, c)
    pts = np.column_stack([(np.asarray(lo) + 180.0) % 360.0 - 180.0, la])
    origin = auto_origin(pts, alt, GEO_REGION_MARGIN_M)
    xy = _enu(pts, origin)
    assert xy.min(axis=0) == pytest.approx([GEO_REGION_MARGIN_M] * 2, abs=1e-3)
    # distances do not depend on the frame
    d = np.hypot(*(xy[4] - xy[0]))
    assert d == pytest.approx(math.hypot(w / 2, h / 2), rel=1e-4)


# ---- lon/lat in a scenario --------------------------------------------------------------------------------
def test_every_scenario_without_geography_loads_as_before() -> None:
    files = [builtin_scenario_path(n) for n in builtin_scenario_names()] + sorted(DATA.glob("*.yaml"))
    for path in files:
        data = yaml.safe_load(path.read_text())
        assert resolve_geography(data).data is data  # passed through untouched
    for name in builtin_scenario_names():
        s = builtin_scenario(name)
        assert parse_scenario(scenario_to_dict(s)) == s


def test_lonlat_entries_equal_the_enu_scenario() -> None:
    """paper-4x12 written in lon/lat (areas, starts, key targets, obstacles) loads to the same scenario."""
    s = builtin_scenario("paper-4x12")
    d = scenario_to_dict(s)
    o = s.origin

    def ll(x: float, y: float) -> list[float]:
        lat, lon, _ = enu_to_geodetic(x, y, 0.0, o)
        return [float(lon), float(lat)]

    for a in d["areas"]:
        a["lonlat"] = [ll(*p) for p in a.pop("polygon")]
    for v in d["vehicles"]:
        x, y, z, hdg = v.pop("start")
        v["start_lonlat"] = [*ll(x, y), z, hdg]
    for k in d["key_targets"]:
        x, y, z = k.pop("position")
        k["lonlat"] = [*ll(x, y), z]
    for ob in d["obstacles"]:
        x, y, z = ob.pop("center")
        ob["lonlat"] = [*ll(x, y), z]
    g = parse_scenario(d)
    assert g.region == s.region and g.origin == s.origin
    for a, b in zip(g.areas, s.areas, strict=True):
        assert np.allclose(a.polygon_m, b.polygon_m, atol=1e-3) and a.sensors == b.sensors
    for a, b in zip(g.vehicles, s.vehicles, strict=True):
        assert np.allclose(a.start_m, b.start_m, atol=1e-3)
    for a, b in zip([*g.key_targets, *g.obstacles], [*s.key_targets, *s.obstacles], strict=True):
        assert np.allclose(getattr(a, "position_m", getattr(a, "center_m", None)),
                           getattr(b, "position_m", getattr(b, "center_m", None)), atol=1e-3)


def _flevo(tmp_path: Path, **extra: Any) -> dict[str, Any]:
    return {"name": "flevo", "vehicles": FLEET, "areas": [{"from": str(GEO / "flevoland.geojson")}],
            "no_fly": [{"from": str(GEO / "flevoland.geojson")}],
            "known_obstacles": [{"from": str(GEO / "flevoland.geojson")}], **extra}


def test_a_scenario_reads_areas_no_fly_and_obstacles_from_a_geojson_file(tmp_path: Path) -> None:
    s = parse_scenario(_flevo(tmp_path))
    feats, _ = read_geo_file(GEO / "flevoland.geojson")
    assert [a.id for a in s.areas] == ["Noordkavel", "Zuidkavel"]
    assert [z.id for z in s.no_fly] == ["Windpark-Oost"] and [k.id for k in s.known_obstacles] == ["Zendmast"]
    mast = s.known_obstacles[0]
    assert mast.radius_m == 15 and mast.height_m == 80
    # the outlines are the files' (metres in the chosen frame), everything inside the chosen region
    for a, f in zip(s.areas, feats[:2], strict=True):
        ring = _enu(f.polygons[0][0], s.origin)
        assert Polygon(a.polygon_m).hausdorff_distance(Polygon(ring)) < 1e-3
    pts = np.array([p for a in s.areas for p in a.polygon_m] + [v.start_m[:2] for v in s.vehicles])
    assert pts.min() == pytest.approx(GEO_REGION_MARGIN_M, abs=1e-3)
    assert s.region.width_m >= pts[:, 0].max() + GEO_REGION_MARGIN_M - 1
    assert s.region.height_m >= pts[:, 1].max() + GEO_REGION_MARGIN_M - 1
    # the ENU form it writes loads back to the same scenario
    assert parse_scenario_yaml(scenario_to_yaml(s)) == s


def test_kml_holes_reach_the_scenario_and_footprints_become_cylinders(tmp_path: Path) -> None:
    kml = str(GEO / "beauce.kml")
    s = parse_scenario({"name": "beauce", "vehicles": [
        {"id": "U2", "airframe": "multirotor-a", "start_lonlat": [1.7600, 48.2990, 60, 90]}],
        "areas": [{"from": kml}], "no_fly": [{"from": kml}], "known_obstacles": [{"from": kml}]})
    etang = s.area("Parcelle_Etang")
    assert len(etang.holes_m) == 1 and etang.overlap == 0.3 and etang.sensors == {"rgb", "multispectral"}
    hole = Polygon(etang.holes_m[0])
    assert 140 * 160 < hole.area < 150 * 170  # the pond: ~148 m x 167 m
    silo = next(k for k in s.known_obstacles if k.id == "Silo")
    # a 44 m x 44 m footprint: the circle round it has the half diagonal as radius
    assert silo.radius_m == pytest.approx(math.hypot(0.0006 * 74_100, 0.0004 * 111_200) / 2, rel=0.02)
    assert silo.height_m == 35


def test_file_entries_are_relative_to_the_scenario_and_faults_name_the_feature(tmp_path: Path) -> None:
    doc = json.loads((GEO / "flevoland.geojson").read_text())
    doc["features"][1]["properties"]["altitude"] = -5
    (tmp_path / "fields.geojson").write_text(json.dumps(doc))
    scen = tmp_path / "s.yaml"
    vehicles = "".join(f"  - {json.dumps(v)}\n" for v in FLEET)
    scen.write_text("name: x\norigin: {lat: 52.50, lon: 5.69}\nvehicles:\n" + vehicles
                    + "areas:\n  - id: E\n    polygon: [[1, 1], [2, 1], [2, 2]]\n  - from: fields.geojson\n")
    with pytest.raises(ScenarioError) as err:
        load_scenario(scen)
    faults = {f.path: f.message for f in err.value.faults}
    assert "line 7" in faults["areas[0].altitude"]  # the entries as written keep their lines
    msg = faults["areas[2].altitude"]  # the second feature, after the ENU entry
    assert "must be > 0" in msg and "(from fields.geojson features[1])" in msg
    assert "line 9" in msg  # the line of the `from:` entry in the scenario file


def test_missing_fields_and_mixed_frames_are_refused_by_name(tmp_path: Path) -> None:
    doc = json.loads((GEO / "flevoland.geojson").read_text())
    del doc["features"][0]["properties"]["altitude"]
    (tmp_path / "f.geojson").write_text(json.dumps(doc))
    with pytest.raises(ScenarioError) as err:
        parse_scenario({"name": "x", "vehicles": FLEET, "areas": [{"from": "f.geojson"}]}, base_dir=tmp_path)
    assert [f.path for f in err.value.faults] == ["f.geojson: features[0].properties.altitude"]
    # a default beside `from:` fills it
    s = parse_scenario({"name": "x", "vehicles": FLEET, "areas": [{"from": "f.geojson", "altitude": 90}]},
                       base_dir=tmp_path)
    assert [a.altitude_m for a in s.areas] == [90, 110]
    with pytest.raises(ScenarioError) as err:  # a misspelt default is not silently dropped
        parse_scenario({"name": "x", "vehicles": FLEET, "areas": [{"from": "f.geojson", "altitdue": 90}]},
                       base_dir=tmp_path)
    assert str(err.value.faults[0]) == "areas[0].altitdue: unknown key; did you mean 'altitude'?"
    # ENU coordinates with no origin to refer to
    fleet = [dict(FLEET[0]), {"id": "U2", "airframe": "multirotor-a", "start": [10, 10, 50, 0]}]
    with pytest.raises(ScenarioError) as err:
        parse_scenario({"name": "x", "vehicles": fleet, "areas": [{"from": "f.geojson", "altitude": 90}]},
                       base_dir=tmp_path)
    (fault, *_) = err.value.faults
    assert fault.path == "vehicles[1].start" and "explicit origin" in fault.message
    # a self-crossing ring given inline
    bow = [[5.70, 52.52], [5.71, 52.53], [5.71, 52.52], [5.70, 52.53]]
    with pytest.raises(ScenarioError) as err:
        parse_scenario({"name": "x", "vehicles": FLEET,
                        "areas": [{"id": "B", "lonlat": bow, "altitude": 90, "sensors": ["rgb"]}]})
    (fault, *_) = err.value.faults
    assert fault.path == "areas[0].lonlat" and "Self-intersection" in fault.message


def test_an_explicit_origin_keeps_enu_and_lonlat_together() -> None:
    o = Origin(52.51, 5.69, 0.0)
    s = parse_scenario({"name": "x", "origin": {"lat": o.lat_deg, "lon": o.lon_deg},
                        "vehicles": [{"id": "U2", "airframe": "multirotor-a", "start": [900, 300, 60, 0]}],
                        "areas": [{"from": str(GEO / "flevoland.geojson")},
                                  {"id": "E", "polygon": [[100, 100], [300, 100], [300, 300]], "altitude": 80,
                                   "sensors": ["rgb"]}]})
    assert s.origin == o and s.area("E").polygon_m == ((100, 100), (300, 100), (300, 300))
    far = parse_scenario({"name": "x", "origin": {"lat": o.lat_deg, "lon": o.lon_deg},
                          "vehicles": [{"id": "U2", "airframe": "multirotor-a",
                                        "start": [5000, 4000, 60, 0]}],
                          "areas": [{"from": str(GEO / "flevoland.geojson")}]})
    assert far.region == Region(5000 + GEO_REGION_MARGIN_M, 4000 + GEO_REGION_MARGIN_M)  # ENU entries count
    lat, lon, _ = enu_to_geodetic(*s.area("Noordkavel").polygon_m[0], 0.0, o)
    assert (float(lon), float(lat)) == pytest.approx((5.7000, 52.5200), abs=1e-9)
    with pytest.raises(ScenarioError) as err:  # input south-west of a given origin cannot fit the region
        parse_scenario({"name": "x", "origin": {"lat": 52.53, "lon": 5.72}, "vehicles": FLEET,
                        "areas": [{"from": str(GEO / "flevoland.geojson")}]})
    assert err.value.faults[0].path == "origin" and "south or west" in err.value.faults[0].message


# ---- comap-gcs scenario new ------------------------------------------------------------------------------
def test_scenario_new_writes_a_scenario_every_command_reads(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                                            ) -> None:
    out = tmp_path / "farm.yaml"
    assert gcs_main(["scenario", "new", "--areas", str(GEO / "flevoland.geojson"), "--fleet",
                     str(GEO / "fleet.yaml"), "-o", str(out)]) == 0
    assert "no-fly zones: 1; known obstacles: 1" in capsys.readouterr().out
    s = load_scenario(out)
    text = out.read_text()
    assert "lonlat" not in text and "from:" not in text  # plain ENU, with its origin
    assert s.name == "flevoland-farm" and [a.id for a in s.areas] == ["Noordkavel", "Zuidkavel"]
    assert s == parse_scenario(_flevo(tmp_path, seed=3, name="flevoland-farm"))
    assert gcs_main(["validate", str(out)]) == 0


def test_scenario_new_takes_homes_and_defaults_from_the_command(tmp_path: Path) -> None:
    doc = json.loads((GEO / "flevoland.geojson").read_text())
    for f in doc["features"]:
        f["properties"].pop("altitude", None)
    doc["features"].append({"type": "Feature", "properties": {"kind": "home", "altitude": 80, "heading": 90},
                            "geometry": {"type": "Point", "coordinates": [5.7050, 52.5110]}})
    (tmp_path / "f.geojson").write_text(json.dumps(doc))
    (tmp_path / "fleet.yaml").write_text("- {id: U2, airframe: multirotor-a}\n")
    out = tmp_path / "o.yaml"
    assert gcs_main(["scenario", "new", "--areas", str(tmp_path / "f.geojson"), "--fleet",
                     str(tmp_path / "fleet.yaml"), "-o", str(out), "--altitude", "95", "--name", "farm"]) == 0
    s = load_scenario(out)
    assert s.name == "farm" and {a.altitude_m for a in s.areas} == {95}
    (u2,) = s.vehicles
    assert u2.start_m[2] == 80 and u2.start_heading_rad == pytest.approx(math.pi / 2)
    lat, lon, _ = enu_to_geodetic(u2.start_m[0], u2.start_m[1], 0.0, s.origin)
    assert (float(lon), float(lat)) == pytest.approx((5.7050, 52.5110), abs=1e-8)


def test_scenario_new_bad_input_exits_2_naming_file_feature_and_field(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = json.loads((GEO / "flevoland.geojson").read_text())
    doc["features"][2]["geometry"]["coordinates"][0][1] = [5.7200, 152.5160]
    bad = tmp_path / "bad.geojson"
    bad.write_text(json.dumps(doc))
    rc = gcs_main(["scenario", "new", "--areas", str(bad), "--fleet", str(GEO / "fleet.yaml"),
                   "-o", str(tmp_path / "o.yaml")])
    err = capsys.readouterr().err
    assert rc == 2 and not (tmp_path / "o.yaml").exists()
    assert f"error: {bad}: features[2].geometry.coordinates[0][1][1]: latitude must be in [-90, 90]" in err
    assert "Traceback" not in err
    (tmp_path / "fleet.yaml").write_text("- {id: U9, airframe: multirotor-a}\n")
    rc = gcs_main(["scenario", "new", "--areas", str(GEO / "flevoland.geojson"), "--fleet",
                   str(tmp_path / "fleet.yaml"), "-o", str(tmp_path / "o.yaml")])
    err = capsys.readouterr().err
    assert rc == 2 and "error: vehicles[0].start: missing: give start_lonlat" in err
    rc = gcs_main(["scenario", "new", "--areas", str(tmp_path / "nope.kml"), "--fleet",
                   str(GEO / "fleet.yaml"), "-o", str(tmp_path / "o.yaml")])
    assert rc == 2 and "nope.kml: no such file" in capsys.readouterr().err


def test_inline_lonlat_region_holes_and_an_altitude_only_origin() -> None:
    ring = [[5.69, 52.505], [5.73, 52.505], [5.73, 52.53], [5.69, 52.53]]
    hole = [[5.703, 52.521], [5.706, 52.521], [5.706, 52.523], [5.703, 52.523]]  # counter-clockwise given
    s = parse_scenario({
        "name": "x", "origin": {"alt": 350}, "region": {"lonlat": ring},
        "vehicles": [{"id": "U2", "airframe": "multirotor-a", "start_lonlat": [5.7070, 52.5115, 60, 0]}],
        "areas": [{"id": "A", "altitude": 100, "sensors": ["rgb"],
                   "lonlat": [[[5.70, 52.52], [5.71, 52.52], [5.71, 52.525], [5.70, 52.525]], hole]}],
        "known_obstacles": [{"id": "K", "lonlat": [5.715, 52.52], "radius": 10, "height": 50}]})
    # the region polygon's south-west corner is the origin; the region is its bounding box
    assert (s.origin.lat_deg, s.origin.lon_deg, s.origin.alt_m) == (52.505, 5.69, 350.0)
    corners = _enu(ring, s.origin)
    assert corners.min() == pytest.approx(0.0, abs=1e-3)
    assert (s.region.width_m, s.region.height_m) == tuple(math.ceil(c) for c in corners.max(axis=0))
    (h,) = s.area("A").holes_m
    assert Polygon(h).exterior.is_ccw is False  # stored clockwise whatever the input's winding
    assert Polygon(h).hausdorff_distance(Polygon(_enu(hole, s.origin))) < 1e-3
    (k,) = s.known_obstacles
    assert k.center_m[2] == 0.0 and (k.radius_m, k.height_m) == (10, 50)
    assert k in s.obstacles  # known obstacles are real


_JUNK = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=5)
    | st.dictionaries(st.sampled_from(["lat", "lon", "alt", "from"]), inner, max_size=3),
    max_leaves=30)


@settings(max_examples=150, deadline=None)
@given(where=st.sampled_from(["area", "no_fly", "known", "start", "region", "origin", "from", "key_target"]),
       junk=_JUNK)
def test_junk_in_geographic_fields_is_a_fault_never_a_crash(where: str, junk: Any) -> None:
    area = {"id": "A", "lonlat": [[5.70, 52.52], [5.71, 52.52], [5.71, 52.525]], "altitude": 90,
            "sensors": ["rgb"]}
    data: dict[str, Any] = {"name": "x", "vehicles": [dict(FLEET[1])], "areas": [area]}
    if where == "area":
        area["lonlat"] = junk
    elif where == "no_fly":
        data["no_fly"] = [{"id": "N", "lonlat": junk}]
    elif where == "known":
        data["known_obstacles"] = [{"id": "K", "lonlat": junk, "radius": 5, "height": 10}]
    elif where == "start":
        data["vehicles"][0]["start_lonlat"] = junk
    elif where == "region":
        data["region"] = {"lonlat": junk}
    elif where == "origin":
        data["origin"] = junk
    elif where == "from":
        data["areas"].append({"from": junk})
    else:
        data["key_targets"] = [{"id": "D", "lonlat": junk, "sensors": ["rgb"]}]
    try:
        parse_scenario(data)
    except ScenarioError as exc:
        assert exc.faults and all(f.message for f in exc.faults)


def test_hostile_geo_files_are_faults(tmp_path: Path) -> None:
    deep = tmp_path / "deep.geojson"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    (fault,) = read_geo_file(deep)[1]
    assert "nested deeper than the limit" in fault.message
    many = tmp_path / "many.geojson"
    point = {"type": "Feature", "properties": {"kind": "obstacle", "radius": 1},
             "geometry": {"type": "Point", "coordinates": [5.7, 52.5]}}
    many.write_text(json.dumps({"type": "FeatureCollection", "features": [point] * 5001}))
    (fault,) = read_geo_file(many)[1]
    assert fault.path == f"{many}: features" and "limit of 5000" in fault.message
    binary = tmp_path / "b.kml"
    binary.write_bytes(b"\xff\xfe\x00\x01" * 10)
    assert "not UTF-8" in read_geo_file(binary)[1][0].message
    bad_zip = tmp_path / "z.kmz"
    bad_zip.write_bytes(b"PK not a zip")
    assert "not a valid KMZ" in read_geo_file(bad_zip)[1][0].message
    assert "must end in .geojson" in read_geo_file(tmp_path / "fields.shp")[1][0].message
