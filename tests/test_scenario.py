"""The scenario contract: built-ins, the file format's rules, every fault reported with its path."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.errors import Fault, ScenarioError
from common.scenario import (
    builtin_scenario,
    builtin_scenario_names,
    builtin_scenario_path,
    load_scenario,
    parse_scenario,
    parse_scenario_yaml,
    polygon_area_m2,
    resolve_scenario,
    resolve_scenario_path,
    scenario_to_dict,
    scenario_to_yaml,
)

DATA = Path(__file__).parent / "data"


def vehicle(**over: Any) -> dict[str, Any]:
    v: dict[str, Any] = {
        "id": "U1", "start": [200, 150, 100, 45], "speed": 18, "max_turn_rate": 12, "max_pitch_rate": 8,
        "pitch_limits": [-15, 20], "sensing_range": 250, "comm_range": 1200, "safety_radius": 60,
        "swath_width": 180, "sensors": ["rgb"], "endurance": 5400,
    }
    v.update(over)
    return v


def base(**over: Any) -> dict[str, Any]:
    d: dict[str, Any] = {
        "version": 1, "name": "t", "seed": 3, "region": {"width": 4000, "height": 3000},
        "vehicles": [vehicle()],
        "areas": [{"id": "A1", "polygon": [[400, 300], [900, 300], [900, 700], [400, 700]], "altitude": 120,
                   "sensors": ["rgb"]}],
        "key_targets": [{"id": "D1", "position": [1500, 1200, 0], "sensors": ["rgb"]}],
        "obstacles": [{"id": "O1", "center": [2100, 1400, 100], "radius": 80}],
    }
    d.update(over)
    return d


def _edit(section: str) -> Any:
    def make(**changes: Any) -> Any:
        return lambda d: d[section][0].update(changes)
    return make


veh, area, kt, obs = _edit("vehicles"), _edit("areas"), _edit("key_targets"), _edit("obstacles")


def faults(data: Any, **kw: Any) -> list[Fault]:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, **kw)
    assert info.value.faults, "a ScenarioError must carry its faults"
    return info.value.faults


def only_fault(data: Any) -> Fault:
    found = faults(data)
    assert len(found) == 1, [str(f) for f in found]
    return found[0]


# ------------------------------------------------------------------------------------ built-ins


@pytest.mark.parametrize("name", ["paper-4x12", "paper-4x12-k9", "paper-4x12-k12"])
def test_builtin_scenarios_validate_and_are_shaped_like_the_paper(name: str) -> None:
    s = builtin_scenario(name)
    assert s.name == name
    assert (s.region.width_m, s.region.height_m) == (4000.0, 3000.0)
    assert len(s.vehicles) == 4 and len(s.areas) == 12
    assert len(s.key_targets) == {"paper-4x12": 6, "paper-4x12-k9": 9, "paper-4x12-k12": 12}[name]
    assert 3 <= len(s.obstacles) <= 4
    assert {o.is_cylinder for o in s.obstacles} == {True, False}
    kinds = sorted(v.kind for v in s.vehicles)
    assert kinds == ["fixed_wing", "fixed_wing", "multirotor", "multirotor"]
    for v in s.vehicles:
        lo, hi = (18, 22) if v.kind == "fixed_wing" else (10, 12)
        assert lo <= v.speed_m_s <= hi
        assert 1000 <= v.comm_range_m <= 1500
        assert 3600 <= v.endurance_s <= 5400
    # the fleet cannot talk across the region: not always fully connected
    assert max(v.comm_range_m for v in s.vehicles) < math.hypot(4000, 3000) / 2
    # some area only some vehicles may map
    assert any(sum(a.mappable_by(v) for v in s.vehicles) < len(s.vehicles) for a in s.areas)
    for a in s.areas:
        assert polygon_area_m2(a.polygon_m) > 0  # counter-clockwise
        xs = [p[0] for p in a.polygon_m]
        assert 300 <= max(xs) - min(xs) <= 700


def test_builtin_names_and_paths() -> None:
    names = builtin_scenario_names()
    assert {"paper-4x12", "paper-4x12-k9", "paper-4x12-k12"} <= set(names)
    assert builtin_scenario_path("paper-4x12").is_file()
    assert builtin_scenario() == builtin_scenario("paper-4x12")
    with pytest.raises(ScenarioError, match="unknown built-in scenario 'nope'"):
        builtin_scenario_path("nope")


def test_scenario_md_example_validates() -> None:
    s = load_scenario(DATA / "scenario_md_example.yaml")
    u1 = s.vehicle("U1")
    assert u1.speed_m_s == 18.0 and u1.airframe == "fixed-wing-a" and u1.kind == "fixed_wing"
    assert u1.start_heading_rad == pytest.approx(math.radians(45))
    assert u1.turn_radius_m == pytest.approx(18 / math.radians(12))
    assert (s.origin.lat_deg, s.origin.lon_deg) == (22.53, 113.93)
    assert s.obstacles[0].height_m is None and s.key_targets[0].survey_radius_m == 80.0


def test_resolve_accepts_paths_builtin_prefix_and_bare_names(tmp_path: Path) -> None:
    assert resolve_scenario("builtin:paper-4x12-k9").name == "paper-4x12-k9"
    assert resolve_scenario("paper-4x12").name == "paper-4x12"
    assert resolve_scenario(DATA / "scenario_md_example.yaml").name == "paper-4x12-k6"
    # a file of that name in the working directory wins over the built-in
    local = tmp_path / "paper-4x12"
    local.write_text(scenario_to_yaml(parse_scenario(base(name="local"))))
    assert resolve_scenario_path(str(local)) == local
    assert resolve_scenario(str(local)).name == "local"
    with pytest.raises(ScenarioError, match="no such file"):
        resolve_scenario(tmp_path / "missing.yaml")


# ----------------------------------------------------------------------------- values and units


def test_file_units_become_si_and_radians() -> None:
    s = parse_scenario(base(vehicles=[vehicle(start=[10, 20, 30, 270], max_turn_rate=30)]))
    v = s.vehicles[0]
    assert v.start_m == (10.0, 20.0, 30.0)
    assert v.start_heading_rad == pytest.approx(-math.pi / 2)  # wrapped to [-pi, pi)
    assert v.max_turn_rate_rad_s == pytest.approx(math.radians(30))
    assert (v.pitch_min_rad, v.pitch_max_rad) == pytest.approx((math.radians(-15), math.radians(20)))
    assert v.sensors == frozenset({"rgb"}) and v.airframe is None and v.kind == "fixed_wing"
    assert s.areas[0].overlap == 0.2 and s.key_targets[0].survey_time_s == 60.0 and s.seed == 3


def test_optional_sections_may_be_empty_or_absent() -> None:
    d = base()
    del d["key_targets"]
    d["obstacles"] = None
    s = parse_scenario(d)
    assert s.key_targets == () and s.obstacles == ()


def test_clockwise_polygon_is_made_counter_clockwise_keeping_its_vertices() -> None:
    cw = [[400, 300], [400, 700], [900, 700], [900, 300]]
    d = base()
    d["areas"][0]["polygon"] = cw
    a = parse_scenario(d).areas[0]
    assert polygon_area_m2(a.polygon_m) == pytest.approx(500 * 400)
    assert set(a.polygon_m) == {tuple(map(float, p)) for p in cw}
    assert a.polygon_m[0] == (400.0, 300.0)


def test_closing_vertex_and_straight_through_vertices_are_dropped() -> None:
    poly = [[400, 300], [650, 300], [900, 300], [900, 700], [400, 700], [400, 300]]
    d = base()
    d["areas"][0]["polygon"] = poly
    a = parse_scenario(d).areas[0]
    assert len(a.polygon_m) == 4 and (650.0, 300.0) not in a.polygon_m


@pytest.mark.parametrize("name", ["paper-4x12", "paper-4x12-k12"])
def test_round_trip_through_dict_and_yaml(name: str) -> None:
    s = builtin_scenario(name)
    assert parse_scenario(scenario_to_dict(s)) == s
    assert parse_scenario_yaml(scenario_to_yaml(s)) == s
    d = scenario_to_dict(s)
    assert d["vehicles"][0]["start"][3] == 45 and d["vehicles"][0]["max_turn_rate"] == 12  # degrees


def test_round_trip_of_a_wrapped_heading_and_an_origin() -> None:
    s = parse_scenario(base(vehicles=[vehicle(start=[10, 20, 30, 181.5])], origin={"lat": -33.9, "lon": 15}))
    again = parse_scenario(scenario_to_dict(s))
    assert again == s and scenario_to_dict(s)["vehicles"][0]["start"][3] == -178.5


# -------------------------------------------------------------------------------------- faults


@pytest.mark.parametrize(
    ("mutate", "path", "text"),
    [
        (veh(speed=-3), "vehicles[0].speed", "must be > 0, got -3"),
        (veh(speed="fast"), "vehicles[0].speed", "must be a number"),
        (veh(speed=True), "vehicles[0].speed", "must be a number"),
        (veh(comm_range=float("nan")), "vehicles[0].comm_range", "finite"),
        (veh(endurance=float("inf")), "vehicles[0].endurance", "finite"),
        (veh(sensing_range=-1), "vehicles[0].sensing_range", "> 0"),
        (veh(safety_radius=-5), "vehicles[0].safety_radius", ">= 0"),
        (veh(pitch_limits=[5, 20]), "vehicles[0].pitch_limits", "min < 0 < max"),
        (veh(pitch_limits=[-10]), "vehicles[0].pitch_limits", "list of 2"),
        (veh(sensors="rgb"), "vehicles[0].sensors", "list of sensor tags"),
        (veh(sensors=[]), "vehicles[0].sensors", "non-empty"),
        (veh(kind="blimp"), "vehicles[0].kind", "fixed_wing, multirotor"),
        (veh(start=[5000, 150, 100, 0]), "vehicles[0].start", "outside the region"),
        (veh(start=[200, 150, 0, 0]), "vehicles[0].start[2]", "must be > 0"),
        (veh(start=[200, 150, 100]), "vehicles[0].start", "list of 4"),
        (veh(sensing_range=50), "vehicles[0].sensing_range", "safety_radius"),
        (veh(id="U 1"), "vehicles[0].id", "not a valid name"),
        (veh(id="U1\n"), "vehicles[0].id", "not a valid name"),  # no key chunk can end in a newline
        (lambda d: d["vehicles"][0].pop("speed"), "vehicles[0].speed", "missing"),
        (veh(sped=3), "vehicles[0].sped", "unknown key; did you mean 'speed'"),
        (lambda d: d.update(regoin=1), "regoin", "unknown key; did you mean 'region'"),
        (lambda d: d.pop("name"), "name", "missing"),
        (lambda d: d.update(version=2), "version", "unsupported version 2"),
        (lambda d: d.update(seed=-1), "seed", ">= 0"),
        (lambda d: d.update(vehicles=[]), "vehicles", "at least one"),
        (lambda d: d.update(areas={"id": "A1"}), "areas", "must be a list"),
        (lambda d: d["region"].update(width=0), "region.width", "> 0"),
        (lambda d: d.update(origin={"lat": 95, "lon": 10}), "origin.lat", "in [-90, 90]"),
        (area(overlap=1.0), "areas[0].overlap", "in [0, 0.9]"),
        (area(overlap=-0.1), "areas[0].overlap", "in [0, 0.9]"),
        (area(altitude=-10), "areas[0].altitude", "> 0"),
        (area(sensors=["lidar"]), "areas[0].sensors", "no vehicle can map it"),
        (area(polygon=[[0, 0], [10, 0]]), "areas[0].polygon", "at least 3"),
        (area(polygon=[[0, 0], [10, 0], [20, 0]]), "areas[0].polygon", "degenerate"),
        (area(polygon=[[0, 0], [10, 0], [10, 1e-9]]), "areas[0].polygon", "degenerate"),
        (area(polygon=[[0, 0], [10, 0], [10, 0], [0, 10]]), "areas[0].polygon[2]",
         "repeats"),
        (area(polygon=[[400, 300], [900, 300], [600, 450], [900, 700], [400, 700]],
              holes=[[[300, 350], [500, 350], [500, 450]]]),
         "areas[0].holes[0]", "is not strictly inside the polygon: it reaches"),
        (area(holes=[[[450, 350], [500, 350], [500, 420]], [[480, 340], [520, 400], [470, 420]]]),
         "areas[0].holes[1]", "overlaps or touches hole 0"),
        (area(holes=[[[450, 350], [550, 450], [550, 350], [450, 500]]]),
         "areas[0].holes[0]", "crosses itself"),
        (area(holes="x"), "areas[0].holes", "must be a list of polygons"),
        (lambda d: d.update(no_fly=[{"id": "N1", "polygon": [[0, 0], [100, 100], [100, 0], [0, 200]]}]),
         "no_fly[0].polygon", "is not a simple polygon: its boundary crosses itself"),
        (lambda d: d.update(no_fly=[{"id": "N1",
                                     "polygon": [[150, 100], [300, 100], [300, 300], [150, 300]]}]),
         "vehicles[0].start", "inside no-fly zone N1"),
        (lambda d: d.update(no_fly=[{"id": "A1", "polygon": [[1000, 100], [1300, 100], [1300, 200]]}]),
         "no_fly[0].id", "duplicate id 'A1'"),
        (lambda d: d.update(known_obstacles=[{"id": "T1", "center": [250, 150, 0], "radius": 5,
                                              "height": 120}]),
         "vehicles[0].start", "from obstacle T1, inside the safety radius"),
        (area(polygon=[[400, 300], [900, 700], [900, 300], [400, 700]]),
         "areas[0].polygon", ""),  # a bow tie
        (area(polygon=[[400, 300], [4100, 300], [900, 700]]), "areas[0].polygon[1]",
         "outside the region"),
        (kt(position=[1500, 3100, 0]), "key_targets[0].position",
         "outside the region"),
        (kt(sensors=["thermal"]), "key_targets[0].sensors",
         "no vehicle can measure it"),
        (kt(survey_radius=0), "key_targets[0].survey_radius", "> 0"),
        (kt(position=[2100, 1400, 100]), "key_targets[0].position",
         "inside obstacle O1"),
        (obs(center=[-5, 1400, 100]), "obstacles[0].center", "outside the region"),
        (obs(radius=-80), "obstacles[0].radius", "> 0"),
        (obs(height=0), "obstacles[0].height", "> 0"),
        (obs(center=[250, 150, 100]), "vehicles[0].start",
         "inside the safety radius"),
        (obs(id="A1"), "obstacles[0].id", "duplicate id 'A1' (also areas[0].id)"),
    ],
)
def test_each_fault_is_reported_with_its_path(mutate: Any, path: str, text: str) -> None:
    d = base()
    mutate(d)
    fault = only_fault(d)
    assert fault.path == path, str(fault)
    assert text in fault.message, str(fault)


def test_bow_tie_polygon_is_refused() -> None:
    d = base()
    d["areas"][0]["polygon"] = [[400, 300], [900, 700], [900, 300], [400, 700]]
    assert only_fault(d).path.startswith("areas[0].polygon")


def test_non_convex_areas_with_holes_are_accepted_and_round_trip() -> None:
    d = base()
    ell = [[400, 300], [900, 300], [900, 450], [600, 450], [600, 700], [400, 700]]
    hole = [[450, 350], [550, 350], [550, 420], [450, 420]]  # counter-clockwise in the file
    d["areas"][0]["polygon"] = ell
    d["areas"][0]["holes"] = [hole]
    d["no_fly"] = [{"id": "N1", "polygon": [[1000, 1000], [1200, 1000], [1200, 1300]]}]
    d["known_obstacles"] = [{"id": "T1", "center": [2000, 2000, 0], "radius": 8, "height": 150}]
    s = parse_scenario(d)
    a = s.areas[0]
    assert a.polygon_m == tuple(map(tuple, ell))
    assert a.holes_m[0][0] == (450, 350) and polygon_area_m2(a.holes_m[0]) < 0  # stored clockwise
    assert [z.id for z in s.no_fly] == ["N1"]
    assert [o.id for o in s.known_obstacles] == ["T1"] and s.obstacles[-1] == s.known_obstacles[0]
    again = parse_scenario(scenario_to_dict(s))
    assert again == s
    assert [o["id"] for o in scenario_to_dict(s)["obstacles"]] == [o.id for o in s.obstacles[:-1]]


def test_pentagram_is_not_convex_even_though_it_always_turns_the_same_way() -> None:
    angles = [math.radians(90 + 144 * k) for k in range(5)]
    star = [[650 + 200 * math.cos(a), 1500 + 200 * math.sin(a)] for a in angles]
    d = base()
    d["areas"][0]["polygon"] = star
    assert "crosses itself" in only_fault(d).message


def test_starts_closer_than_the_safety_radius_share_a_launch_site_and_are_accepted() -> None:
    d = base(vehicles=[vehicle(), vehicle(id="U2", start=[230, 150, 100, 45]),
                       vehicle(id="U3", start=[200, 158, 100, 45], speed=12)])
    s = parse_scenario(d)
    assert [v.id for v in s.vehicles] == ["U1", "U2", "U3"]


def test_a_shared_start_inside_an_obstacle_keep_out_is_still_refused() -> None:
    d = base(vehicles=[vehicle(), vehicle(id="U2", start=[230, 150, 100, 45])])
    d["obstacles"][0]["center"] = [280, 150, 100]  # 50 m from U2's start: inside its 60 m
    found = {f.path: f.message for f in faults(d)}
    assert set(found) == {"vehicles[0].start", "vehicles[1].start"}
    assert "from obstacle O1, inside the safety radius 60 m" in found["vehicles[1].start"]


def test_the_launch_section_is_read_checked_and_round_trips() -> None:
    s = parse_scenario(base(launch={"margin": 35, "spacing": 20, "climb_rate": 2.5}))
    assert (s.launch.margin_m, s.launch.spacing_s, s.launch.climb_rate_m_s) == (35.0, 20.0, 2.5)
    assert parse_scenario(scenario_to_dict(s)) == s
    assert "launch" not in scenario_to_dict(parse_scenario(base()))  # defaults are not written
    bad = {f.path: f.message for f in faults(base(launch={"margin": -1, "climb_rate": 0, "spaceing": 3}))}
    assert set(bad) == {"launch.margin", "launch.climb_rate", "launch.spaceing"}
    assert ">= 0" in bad["launch.margin"] and "did you mean 'spacing'" in bad["launch.spaceing"]


def test_every_fault_is_collected_at_once() -> None:
    d = base()
    d["vehicles"].append(vehicle(id="U2", start=[800, 150, 100, 0], speed=-3))
    d["vehicles"][0]["max_turn_rate"] = "x"
    d["areas"][0]["overlap"] = 2
    d["key_targets"][0]["id"] = "U1"
    d["extra"] = 1
    paths = {f.path for f in faults(d)}
    assert paths == {"vehicles[0].max_turn_rate", "vehicles[1].speed", "areas[0].overlap",
                     "key_targets[0].id", "extra"}


def test_the_message_matches_the_contract_wording() -> None:
    d = base()
    d["vehicles"] = [vehicle(id=f"U{i}", start=[200 + 200 * i, 150, 100, 0]) for i in range(3)]
    d["vehicles"][2]["speed"] = -3
    assert str(only_fault(d)) == "vehicles[2].speed: must be > 0, got -3"


def test_top_level_must_be_a_mapping() -> None:
    assert "must be a YAML mapping" in only_fault([1, 2]).message


# ---------------------------------------------------------------------------------- YAML text


def test_yaml_faults_carry_their_line() -> None:
    text = scenario_to_yaml(parse_scenario(base()))
    text = text.replace("speed: 18", "speed: -3")
    with pytest.raises(ScenarioError) as info:
        parse_scenario_yaml(text)
    (fault,) = info.value.faults
    line = next(i for i, ln in enumerate(text.splitlines(), 1) if "speed: -3" in ln)
    assert fault.path == "vehicles[0].speed" and fault.message.endswith(f"(line {line})")


def test_yaml_syntax_error_names_the_line() -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario_yaml("name: x\nregion: {width: 4000\nvehicles: []\n", source="s.yaml")
    (fault,) = info.value.faults
    assert "s.yaml: YAML syntax error at line" in fault.message


def test_duplicate_yaml_keys_are_refused() -> None:
    text = scenario_to_yaml(parse_scenario(base())).replace("  speed: 18\n", "  speed: 18\n  speed: 20\n")
    with pytest.raises(ScenarioError) as info:
        parse_scenario_yaml(text)
    (fault,) = info.value.faults
    assert fault.path == "vehicles[0].speed" and "duplicate key" in fault.message


def test_python_tags_are_not_executed() -> None:
    with pytest.raises(ScenarioError, match="YAML syntax error"):
        parse_scenario_yaml("name: !!python/object/apply:os.system ['true']\n")


def test_unreadable_inputs_are_scenario_errors(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "nope.yaml")
    with pytest.raises(ScenarioError, match="is a directory"):
        load_scenario(tmp_path)
    binary = tmp_path / "b.yaml"
    binary.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(ScenarioError, match="not a text file"):
        load_scenario(binary)
    empty = tmp_path / "e.yaml"
    empty.write_text("")
    with pytest.raises(ScenarioError, match="got empty"):
        load_scenario(empty)


def test_faults_do_not_depend_on_dict_copies() -> None:
    d = base()
    before = copy.deepcopy(d)
    parse_scenario(d)
    assert d == before  # the validator never edits its input


# ------------------------------------------------------------------------- garbage never crashes

_junk = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=10,
)


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*prefix, i))
    return out


@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_any_value_anywhere_is_a_scenario_error_or_a_scenario(data: st.DataObject) -> None:
    d = base()
    for _ in range(data.draw(st.integers(1, 3))):
        where = data.draw(st.sampled_from(_paths(d)))
        parent = d
        for key in where[:-1]:
            parent = parent[key]
        parent[where[-1]] = data.draw(_junk)
    try:
        parse_scenario(d)
    except ScenarioError as exc:
        assert exc.faults and all(isinstance(f, Fault) and f.message for f in exc.faults)


def test_a_billion_laughs_file_is_refused_quickly() -> None:
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 9)]
    text = "\n".join(lines) + "\nname: *a8\nregion: *a8\nvehicles: *a8\nareas: [*a8]\n"
    with pytest.raises(ScenarioError) as info:
        parse_scenario_yaml(text)  # 10^9 leaves if expanded; must not be walked or printed in full
    assert any(f.path == "name" and len(f.message) < 200 for f in info.value.faults)
