"""Airframe profiles: defaults for vehicle fields, overridden by the vehicle; lookup order; faults."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import pytest

from common.errors import ScenarioError
from common.scenario import (
    AIRFRAME_PATH_ENV,
    DEFAULT_AIRFRAME_DIR,
    VEHICLE_FIELDS,
    airframe_names,
    airframe_search_path,
    load_airframe,
    parse_scenario,
)

PROFILE = """kind: multirotor
speed: 7
max_turn_rate: 40
max_pitch_rate: 20
pitch_limits: [-30, 30]
sensing_range: 150
comm_range: 900
safety_radius: 20
swath_width: 40
sensors: [rgb, gas]
endurance: 1800
"""


def scenario(*vehicles: dict[str, Any]) -> dict[str, Any]:
    return {
        "name": "af", "region": {"width": 2000, "height": 2000},
        "vehicles": list(vehicles),
        "areas": [{"id": "A1", "polygon": [[400, 300], [900, 300], [900, 700]], "altitude": 100,
                   "sensors": ["rgb"]}],
    }


def test_shipped_profiles_load_with_every_field() -> None:
    names = airframe_names()
    assert {"fixed-wing-a", "fixed-wing-b", "multirotor-a", "multirotor-b"} <= set(names)
    for name in names:
        af = load_airframe(name)
        assert af.kind in ("fixed_wing", "multirotor") and af.kind.split("_")[0] in name.replace("-", "_")
        # every field; a camera profile has its camera instead of a swath
        swath = {"swath_width"} if "camera" not in af.defaults else {"camera"}
        assert set(af.defaults) == set(VEHICLE_FIELDS) - {"swath_width"} | swath, name
        assert af.source is not None and af.source.parent == DEFAULT_AIRFRAME_DIR


def test_vehicle_takes_profile_defaults_and_its_own_fields_override() -> None:
    s = parse_scenario(scenario(
        {"id": "U1", "airframe": "multirotor-a", "start": [100, 100, 50, 0]},
        {"id": "U2", "airframe": "multirotor-a", "start": [300, 100, 50, 0], "speed": 9.5,
         "sensors": ["lidar"]},
    ))
    u1, u2 = s.vehicles
    af = load_airframe("multirotor-a")
    assert u1.speed_m_s == af.defaults["speed"] and u1.kind == "multirotor" and u1.airframe == "multirotor-a"
    assert u1.max_turn_rate_rad_s == pytest.approx(math.radians(af.defaults["max_turn_rate"]))
    assert u1.sensors == frozenset(af.defaults["sensors"])
    assert u2.speed_m_s == 9.5 and u2.sensors == frozenset({"lidar"})  # override replaces, not merges
    assert u2.comm_range_m == u1.comm_range_m


def test_vehicle_may_override_the_profile_kind() -> None:
    s = parse_scenario(scenario({"id": "U1", "airframe": "multirotor-a", "start": [100, 100, 50, 0],
                                 "kind": "fixed_wing"}))
    assert s.vehicles[0].kind == "fixed_wing"


def test_unknown_airframe_is_one_fault_naming_its_path() -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(scenario({"id": "U1", "airframe": "multirotor-z", "start": [100, 100, 50, 0],
                                 "sensors": ["rgb"]}))
    (fault,) = info.value.faults
    assert fault.path == "vehicles[0].airframe"
    assert "unknown airframe 'multirotor-z'" in fault.message and "known: fixed-wing-a" in fault.message


def test_profile_missing_a_field_the_vehicle_lacks(tmp_path: Path) -> None:
    (tmp_path / "bare.yaml").write_text("kind: fixed_wing\nspeed: 20\n")
    with pytest.raises(ScenarioError) as info:
        parse_scenario(scenario({"id": "U1", "airframe": "bare", "start": [100, 100, 50, 0]}),
                       airframe_dirs=[tmp_path])
    paths = {f.path for f in info.value.faults}
    assert paths == {f"vehicles[0].{k}" for k in VEHICLE_FIELDS if k != "speed"}
    assert all("airframe 'bare' has no default" in f.message for f in info.value.faults)


def test_faulty_profile_reports_its_keys_with_the_file(tmp_path: Path) -> None:
    (tmp_path / "bad.yaml").write_text(PROFILE.replace("speed: 7", "sped: 7").replace("kind: multirotor",
                                                                                       "kind: zeppelin"))
    with pytest.raises(ScenarioError) as info:
        parse_scenario(scenario({"id": "U1", "airframe": "bad", "start": [100, 100, 50, 0], "speed": 5}),
                       airframe_dirs=[tmp_path])
    by_path = {f.path: f.message for f in info.value.faults}
    assert set(by_path) == {"airframe[bad].sped", "airframe[bad].kind"}
    assert "did you mean 'speed'" in by_path["airframe[bad].sped"]
    assert str(tmp_path / "bad.yaml") in by_path["airframe[bad].sped"]
    with pytest.raises(ScenarioError):
        load_airframe("bad", airframe_dirs=[tmp_path])


def test_profile_must_state_its_kind(tmp_path: Path) -> None:
    (tmp_path / "nokind.yaml").write_text(PROFILE.replace("kind: multirotor\n", ""))
    with pytest.raises(ScenarioError) as info:
        load_airframe("nokind", airframe_dirs=[tmp_path])
    assert [f.path for f in info.value.faults] == ["airframe[nokind].kind"]


def test_lookup_order_explicit_then_env_then_repo(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    env_dir, explicit_dir = tmp_path / "env", tmp_path / "explicit"
    env_dir.mkdir()
    explicit_dir.mkdir()
    (env_dir / "fixed-wing-a.yaml").write_text(PROFILE)  # shadows the repo's profile of that name
    (explicit_dir / "fixed-wing-a.yaml").write_text(PROFILE.replace("speed: 7", "speed: 8"))
    monkeypatch.delenv(AIRFRAME_PATH_ENV, raising=False)
    assert airframe_search_path() == (DEFAULT_AIRFRAME_DIR,)
    assert load_airframe("fixed-wing-a").kind == "fixed_wing"
    monkeypatch.setenv(AIRFRAME_PATH_ENV, f"{tmp_path / 'absent'}{os.pathsep}{env_dir}")
    assert load_airframe("fixed-wing-a").defaults["speed"] == 7
    assert load_airframe("fixed-wing-a", airframe_dirs=[explicit_dir]).defaults["speed"] == 8
    s = parse_scenario(scenario({"id": "U1", "airframe": "fixed-wing-a", "start": [100, 100, 50, 0]}))
    assert s.vehicles[0].kind == "multirotor" and s.vehicles[0].sensors == frozenset({"rgb", "gas"})
    with pytest.raises(ScenarioError, match="unknown airframe 'multirotor-a'"):
        load_airframe("multirotor-a")  # the env path replaces the repo's directory


def test_airframe_name_cannot_walk_out_of_the_directory() -> None:
    with pytest.raises(ScenarioError, match="not a valid airframe name"):
        load_airframe("../airframes/fixed-wing-a")
