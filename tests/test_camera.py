"""The camera model: GSD, altitude for a GSD, footprint, line spacing and trigger distance of two real
cameras, against numbers worked out by hand from their datasheets."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from shapely.geometry import Point, Polygon

from common.camera import Camera, CameraError
from common.coverage import layout_area
from common.errors import ScenarioError
from common.frames import geodetic_to_enu
from common.geojson import mission_geojson
from common.mavproto import MavCmd
from common.mission import mission_from_lines
from common.scenario import parse_scenario, scenario_to_dict
from common.types import Origin
from experiments.runs import simulate
from gcs.commands.validate import summary_lines
from sitl_mock.autopilot import Autopilot
from sitl_mock.mission_server import RawItem
from sitl_mock.report import build_report
from sitl_mock.vehicle import Mode

# Sony RX1R II: full-frame 35.9 x 24.0 mm, 7952 x 5304 px, 35 mm lens
RX1R2 = Camera(35.9, 24.0, 7952, 5304, 35.0, name="Sony RX1R II")
# DJI Phantom 4 Pro: 1" 13.2 x 8.8 mm, 5472 x 3648 px, 8.8 mm lens
P4P = Camera(13.2, 8.8, 5472, 3648, 8.8, name="DJI Phantom 4 Pro")


def test_sony_rx1r_ii_at_100_m_landscape() -> None:
    # GSD = 35.9 * 100 * 100 / (35 * 7952) = 359000 / 278320 = 1.289882 cm/px
    assert RX1R2.gsd_cm_px(100.0) == pytest.approx(1.289882, abs=1e-6)
    fp = RX1R2.footprint(100.0)
    # across: 1.289882 cm * 7952 px = 102.571 m (the image's width); along: * 5304 px = 68.415 m
    assert fp.across_m == pytest.approx(102.5714, abs=1e-4)
    assert fp.along_m == pytest.approx(68.4153, abs=1e-4)
    # 70 % side overlap: 102.5714 * 0.3 = 30.771 m between lines; 80 % front: 68.4153 * 0.2 = 13.683 m
    assert RX1R2.line_spacing_m(100.0, 0.7) == pytest.approx(30.7714, abs=1e-4)
    assert RX1R2.trigger_distance_m(100.0, 0.8) == pytest.approx(13.6831, abs=1e-4)


def test_phantom_4_pro_for_a_target_gsd_of_2_cm() -> None:
    # altitude = 2.0 * 8.8 * 5472 / (13.2 * 100) = 96307.2 / 1320 = 72.96 m
    alt = P4P.altitude_for_gsd_m(2.0)
    assert alt == pytest.approx(72.96, abs=1e-9)
    assert P4P.gsd_cm_px(alt) == pytest.approx(2.0, abs=1e-12)
    fp = P4P.footprint(alt)
    assert (fp.across_m, fp.along_m) == (pytest.approx(109.44), pytest.approx(72.96))  # 2 cm x 5472, 3648
    assert P4P.line_spacing_m(alt, 0.7) == pytest.approx(32.832)  # 109.44 * 0.3
    assert P4P.trigger_distance_m(alt, 0.75) == pytest.approx(18.24)  # 72.96 * 0.25
    # at 100 m: 13.2 * 100 * 100 / (8.8 * 5472) = 132000 / 48153.6 = 2.741228 cm/px
    assert P4P.gsd_cm_px(100.0) == pytest.approx(2.741228, abs=1e-6)


def test_portrait_puts_the_images_height_across_the_track() -> None:
    portrait = Camera(13.2, 8.8, 5472, 3648, 8.8, orientation="portrait")
    alt = portrait.altitude_for_gsd_m(2.0)
    fp = portrait.footprint(alt)
    assert (fp.across_m, fp.along_m) == (pytest.approx(72.96), pytest.approx(109.44))
    # closer lines, fewer photos along them, the same GSD
    assert portrait.line_spacing_m(alt, 0.7) < P4P.line_spacing_m(alt, 0.7)
    assert portrait.trigger_distance_m(alt, 0.75) > P4P.trigger_distance_m(alt, 0.75)
    assert portrait.gsd_cm_px(alt) == P4P.gsd_cm_px(alt)


def test_gsd_grows_with_altitude_and_the_two_directions_agree() -> None:
    alts = [10.0, 50.0, 120.0, 400.0]
    gsds = [RX1R2.gsd_cm_px(a) for a in alts]
    assert gsds == sorted(gsds) and gsds[1] == pytest.approx(5 * gsds[0])
    for a in alts:
        assert RX1R2.altitude_for_gsd_m(RX1R2.gsd_cm_px(a)) == pytest.approx(a)


def test_photos_along_a_line_one_at_its_start_then_one_per_trigger_distance() -> None:
    d = P4P.trigger_distance_m(72.96, 0.75)  # 18.24 m
    assert P4P.images_per_line(0.0, 72.96, 0.75) == 1
    assert P4P.images_per_line(d * 10, 72.96, 0.75) == 11
    assert P4P.images_per_line(d * 10 - 0.01, 72.96, 0.75) == 10


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"sensor_width_mm": 0.0}, "sensor_width_mm"),
    ({"sensor_height_mm": math.nan}, "sensor_height_mm"),
    ({"focal_length_mm": -8.8}, "focal_length_mm"),
    ({"image_width_px": 5472.5}, "image_width_px"),
    ({"image_height_px": 0}, "image_height_px"),
    ({"orientation": "diagonal"}, "orientation"),
])
def test_a_bad_datasheet_value_is_refused_naming_the_field(kwargs: dict[str, object], field: str) -> None:
    base: dict[str, object] = {"sensor_width_mm": 13.2, "sensor_height_mm": 8.8, "image_width_px": 5472,
                               "image_height_px": 3648, "focal_length_mm": 8.8}
    with pytest.raises(CameraError, match=f"^{field}: "):
        Camera(**{**base, **kwargs})  # type: ignore[arg-type]


@pytest.mark.parametrize(("call", "field"), [
    (lambda: P4P.gsd_cm_px(0.0), "altitude_m"),
    (lambda: P4P.altitude_for_gsd_m(-1.0), "gsd_cm_px"),
    (lambda: P4P.line_spacing_m(100.0, 1.0), "side_overlap"),
    (lambda: P4P.trigger_distance_m(100.0, -0.1), "front_overlap"),
    (lambda: P4P.images_per_line(math.inf, 100.0, 0.7), "line_length_m"),
])
def test_a_bad_survey_value_is_refused_naming_it(call: object, field: str) -> None:
    with pytest.raises(CameraError, match=f"^{field}: "):
        call()  # type: ignore[operator]


# ---- a camera airframe in a scenario ----------------------------------------------------------------

P4P_BLOCK = {"name": "DJI Phantom 4 Pro", "sensor_width": 13.2, "sensor_height": 8.8, "image_width": 5472,
             "image_height": 3648, "focal_length": 8.8, "front_overlap": 0.75}


def camera_scenario(**vehicle_over: Any) -> dict[str, Any]:
    v: dict[str, Any] = {
        "id": "U1", "start": [200, 150, 50, 45], "speed": 12, "max_turn_rate": 30, "max_pitch_rate": 20,
        "pitch_limits": [-20, 20], "sensing_range": 150, "comm_range": 1200, "safety_radius": 10,
        "camera": dict(P4P_BLOCK), "sensors": ["rgb"], "endurance": 1800, "kind": "multirotor",
    }
    v.update(vehicle_over)
    return {"version": 1, "name": "cam", "seed": 1, "region": {"width": 2000, "height": 2000},
            "vehicles": [v],
            "areas": [{"id": "A1", "polygon": [[400, 300], [900, 300], [900, 700], [400, 700]],
                       "altitude": 72.96, "sensors": ["rgb"], "overlap": 0.7}]}


def test_a_camera_vehicle_lays_lines_at_the_footprint_spacing_and_triggers_at_the_front_overlap() -> None:
    sc = parse_scenario(camera_scenario())
    v = sc.vehicles[0]
    assert v.camera == P4P and v.front_overlap == 0.75
    assert v.swath_width_m == pytest.approx(109.44)  # the footprint across at the area's 72.96 m
    lay = layout_area(sc.areas[0], v)
    assert lay.spacing_m == pytest.approx(32.832)  # 109.44 * (1 - 0.7)
    mapping = [ln for ln in lay.lines if ln.kind == "mapping"]
    first = mapping[0]
    d = np.subtract(first.end_m[:2], first.start_m[:2])
    normal = np.array([-d[1], d[0]]) / np.hypot(*d)
    offsets = np.sort([float(np.subtract(ln.start_m[:2], first.start_m[:2]) @ normal) for ln in mapping])
    assert len(offsets) > 3 and np.allclose(np.diff(offsets), 32.832)  # neighbouring lines, whatever order
    items = mission_from_lines(lay.lines, v, Origin(47.0, 8.0, 400.0))
    triggers = [it.param1 for it in items if it.command == MavCmd.DO_SET_CAM_TRIGG_DIST and it.param1 > 0]
    assert len(triggers) == len(mapping) and all(t == pytest.approx(18.24) for t in triggers)  # 72.96 * 0.25


def test_a_swath_only_airframe_keeps_its_swath_and_the_old_trigger_distance() -> None:
    d = camera_scenario(swath_width=60)
    del d["vehicles"][0]["camera"]
    v = parse_scenario(d).vehicles[0]
    assert v.camera is None and v.swath_width_m == 60.0 and v.trigger_distance_m(100.0) is None
    lay = layout_area(parse_scenario(d).areas[0], v)
    items = mission_from_lines(lay.lines, v, Origin(47.0, 8.0, 400.0))
    assert {round(it.param1, 6) for it in items if it.command == MavCmd.DO_SET_CAM_TRIGG_DIST} == {0.0, 24.0}


def test_a_camera_scenario_reads_back_what_it_writes() -> None:
    sc = parse_scenario(camera_scenario())
    again = parse_scenario(scenario_to_dict(sc))
    assert again == sc and "swath_width" not in scenario_to_dict(sc)["vehicles"][0]


@pytest.mark.parametrize(("edit", "field", "says"), [
    (lambda d: d["vehicles"][0].update(swath_width=100), "vehicles[0].swath_width", "not both"),
    (lambda d: d["vehicles"][0]["camera"].update(image_width=5472.5), "vehicles[0].camera.image_width",
     "integer"),
    (lambda d: d["vehicles"][0]["camera"].pop("focal_length"), "vehicles[0].camera.focal_length", "missing"),
    (lambda d: d["vehicles"][0]["camera"].update(orientation="diagonal"), "vehicles[0].camera.orientation",
     "landscape"),
    (lambda d: d["vehicles"][0]["camera"].update(front_overlap=1.0), "vehicles[0].camera.front_overlap",
     "<= 0.95"),
    (lambda d: d["vehicles"][0]["camera"].update(lens=35), "vehicles[0].camera.lens", "unknown key"),
    (lambda d: d["areas"].append({"id": "A2", "polygon": [[1000, 300], [1400, 300], [1400, 700], [1000, 700]],
                                  "altitude": 120, "sensors": ["rgb"]}),
     "vehicles[0].camera", "different altitudes (A1 72.96 m, A2 120 m)"),
    (lambda d: d["areas"][0].update(altitude=0.1), "vehicles[0].camera", "footprint of 0.15 m"),
])
def test_a_bad_camera_is_a_fault_naming_the_field(edit: Any, field: str, says: str) -> None:
    d = camera_scenario()
    edit(d)
    with pytest.raises(ScenarioError) as got:
        parse_scenario(d)
    faults = {f.path: f.message for f in got.value.faults}
    assert field in faults and says in faults[field], faults


def test_an_airframe_profile_can_carry_the_camera(tmp_path: Path) -> None:
    (tmp_path / "p4p.yaml").write_text(yaml.safe_dump({
        "kind": "multirotor", "speed": 12, "max_turn_rate": 30, "max_pitch_rate": 20,
        "pitch_limits": [-20, 20], "sensing_range": 150, "comm_range": 1200, "safety_radius": 10,
        "sensors": ["rgb"], "endurance": 1800, "camera": P4P_BLOCK}))
    d = camera_scenario()
    d["vehicles"][0] = {"id": "U1", "airframe": "p4p", "start": [200, 150, 50, 45]}
    v = parse_scenario(d, airframe_dirs=[tmp_path]).vehicles[0]
    assert v.camera == P4P and v.swath_width_m == pytest.approx(109.44) and v.airframe == "p4p"


def test_the_run_report_gives_the_photos_and_the_gsd_a_camera_vehicle_achieved_per_area() -> None:
    sc = parse_scenario(camera_scenario())
    res = simulate(sc, preplan_generations=5)
    rep = build_report(res)
    area = rep["areas"]["A1"]
    assert area["coverage"] > 0.95
    # the plan's mapping lines, each one photo at its start and one every 18.24 m
    lines = [ln for ln in res.plan.vehicles["U1"].lines if ln.kind == "mapping" and ln.task == "A1"]
    planned = sum(P4P.images_per_line(math.dist(ln.start_m[:2], ln.end_m[:2]), 72.96, 0.75) for ln in lines)
    assert abs(area["images"]["U1"] - planned) <= len(lines)  # flown lines start and end within a step
    assert area["gsd_cm_px"]["U1"] == pytest.approx(2.0, abs=0.02)  # flown at the area's 72.96 m
    # every photo's position: as many as counted, over the area at its altitude, one trigger distance
    # (18.24 m) apart along a line, in time order
    shots = [q for q in rep["photos"] if q["area"] == "A1" and q["vehicle"] == "U1"]
    assert len(shots) == area["images"]["U1"]
    xyz = np.array([q["position"] for q in shots])
    assert np.all(np.abs(xyz[:, 2] - 72.96) < 2.0)
    outline = Polygon(sc.area("A1").polygon_m).buffer(20.0)
    assert all(outline.contains(Point(x, y)) for x, y, _ in xyz)
    gaps = np.linalg.norm(np.diff(xyz[:, :2], axis=0), axis=1)
    assert np.median(gaps) == pytest.approx(18.24, abs=0.3)
    assert np.all(np.diff([q["t_s"] for q in shots]) >= 0.0)
    # and they are the GIS output's photo points, in lon/lat
    doc = mission_geojson(sc, report=rep)
    pts = [f for f in doc["features"] if f["properties"]["kind"] == "photo"]
    assert len(pts) == len(rep["photos"])
    lon, lat = pts[0]["geometry"]["coordinates"][:2]
    x, y, _ = geodetic_to_enu(lat, lon, 0.0, sc.origin)
    assert math.hypot(float(x) - xyz[0, 0], float(y) - xyz[0, 1]) < 0.01


def test_a_swath_only_run_report_has_no_photo_fields() -> None:
    d = camera_scenario(swath_width=109.44)
    del d["vehicles"][0]["camera"]
    rep = build_report(simulate(parse_scenario(d), preplan_generations=5))
    assert "images" not in rep["areas"]["A1"] and "gsd_cm_px" not in rep["areas"]["A1"]
    assert "photos" not in rep


def test_a_vehicles_own_camera_or_swath_overrides_its_profiles() -> None:
    d = camera_scenario()
    d["vehicles"] = [
        {"id": "U1", "airframe": "multirotor-a", "start": [200, 150, 50, 45], "camera": P4P_BLOCK},
        {"id": "U2", "airframe": "multirotor-survey", "start": [300, 150, 50, 45]},
        {"id": "U3", "airframe": "multirotor-survey", "start": [400, 150, 50, 45], "swath_width": 70},
    ]
    u1, u2, u3 = parse_scenario(d).vehicles
    assert u1.camera == P4P and u1.swath_width_m == pytest.approx(109.44)  # multirotor-a's 60 m replaced
    assert u2.camera is not None and u2.camera.name == "DJI Phantom 4 Pro" and u2.front_overlap == 0.75
    assert u3.camera is None and u3.swath_width_m == 70.0


def test_a_profile_with_both_a_camera_and_a_swath_is_refused(tmp_path: Path) -> None:
    (tmp_path / "both.yaml").write_text(yaml.safe_dump({"kind": "multirotor", "swath_width": 50,
                                                        "camera": P4P_BLOCK}))
    d = camera_scenario()
    d["vehicles"][0] = {**d["vehicles"][0], "airframe": "both"}
    del d["vehicles"][0]["camera"]
    with pytest.raises(ScenarioError, match="not both"):
        parse_scenario(d, airframe_dirs=[tmp_path])


def test_an_area_given_by_its_target_gsd_is_flown_at_the_altitude_its_cameras_give_it() -> None:
    d = camera_scenario()
    del d["areas"][0]["altitude"]
    d["areas"][0]["gsd"] = 2.0
    sc = parse_scenario(d)
    area, v = sc.areas[0], sc.vehicles[0]
    assert area.altitude_m == pytest.approx(72.96) and area.gsd_cm_px == 2.0
    assert v.swath_width_m == pytest.approx(109.44)
    assert all(ln.start_m[2] == pytest.approx(72.96) for ln in layout_area(area, v).lines)
    assert parse_scenario(scenario_to_dict(sc)) == sc and "altitude" not in scenario_to_dict(sc)["areas"][0]


@pytest.mark.parametrize(("edit", "says"), [
    (lambda d: d["areas"][0].update(gsd=2.0), "not both"),
    (lambda d: (d["areas"][0].pop("altitude"), d["vehicles"][0].pop("camera"),
                d["vehicles"][0].update(swath_width=60), d["areas"][0].update(gsd=2.0)),
     "needs a vehicle with a camera"),
    (lambda d: (d["areas"][0].pop("altitude"), d["areas"][0].update(gsd=2.0),
                d["vehicles"].append({**d["vehicles"][0], "id": "U2", "start": [300, 150, 50, 45],
                                      "camera": {**P4P_BLOCK, "focal_length": 24.0}})),
     "different altitudes (U1 72.96 m, U2 198.98 m)"),
    (lambda d: (d["areas"][0].pop("altitude"), d["areas"][0].update(gsd=1000.0)), "outside (0, 10000] m"),
])
def test_a_target_gsd_that_gives_no_one_altitude_is_a_fault_on_it(edit: Any, says: str) -> None:
    d = camera_scenario()
    edit(d)
    with pytest.raises(ScenarioError) as got:
        parse_scenario(d)
    faults = {f.path: f.message for f in got.value.faults}
    assert "areas[0].gsd" in faults and says in faults["areas[0].gsd"], faults


def test_an_area_without_altitude_or_gsd_names_both() -> None:
    d = camera_scenario()
    del d["areas"][0]["altitude"]
    with pytest.raises(ScenarioError, match=r"areas\[0\]\.altitude: missing \(required unless the area gi"):
        parse_scenario(d)


def test_the_mock_autopilot_takes_the_photos_a_camera_mission_asks_for() -> None:
    """The chain a real flight runs: the mission's DO_SET_CAM_TRIGG_DIST items, loaded into the mock
    autopilot, make it take one photo per trigger distance along each mapping line."""
    sc = parse_scenario(camera_scenario())
    v = sc.vehicles[0]
    lay = layout_area(sc.areas[0], v)
    origin = Origin(47.0, 8.0, 400.0)
    ap = Autopilot(v, 1, origin)
    items = mission_from_lines(lay.lines, v, origin)
    ap.sim.set_mission([ap.nav_item(RawItem(it.seq, it.frame, it.command, 0, 1, it.param1, it.param2,
                                            it.param3, it.param4, it.x, it.y, it.z)) for it in items])
    ap.sim.arm()
    ap.sim.set_mode(Mode.MISSION)
    for _ in range(40_000):
        ap.sim.step(0.1)
        if ap.sim.mission_complete:
            break
    assert ap.sim.mission_complete
    mapping = [ln for ln in lay.lines if ln.kind == "mapping"]
    expected = sum(P4P.images_per_line(math.dist(ln.start_m[:2], ln.end_m[:2]), 72.96, 0.75)
                   for ln in mapping)  # 280 here
    assert abs(len(ap.sim.camera_triggers) - expected) <= len(mapping)  # a photo more or less per line
    # every photo on a mapping line, at the area's altitude
    assert all(abs(p[2] - 72.96) < 1.0 for _, p in ap.sim.camera_triggers)


def test_validate_says_what_a_camera_vehicles_survey_gives() -> None:
    lines = summary_lines(parse_scenario(camera_scenario()))
    cam = [ln for ln in lines if ln.startswith("camera U1:")]
    assert cam == ["camera U1: DJI Phantom 4 Pro (landscape), 2.00 cm/px at 72.96 m, footprint 109.44 x "
                   "72.96 m, lines 32.83 m at overlap 0.7, a photo every 18.24 m (front overlap 0.75)"]
