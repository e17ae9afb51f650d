"""The run report: SCENARIO.md's fields, strict JSON, measured coverage, safety episodes, sensor rule."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from common.agent_io import Command, Event, FollowPath, Observations
from common.coverage import coverage_fraction
from common.messages import Msg
from common.plan import Plan, VehiclePlan, insert_point_task
from common.scenario import parse_scenario_yaml
from common.types import KeyTarget, Obstacle, Scenario, Vehicle
from companion.agent_protocol import AgentBase
from experiments.runs import preplan
from sitl_mock.fleetsim import FleetSim, SimResult
from sitl_mock.report import (
    REPORT_FIELDS,
    VEHICLE_FIELDS,
    ReportParams,
    _Measure,
    build_report,
    jsonable,
    write_report,
)

ONE = """
version: 1
name: one-vehicle
seed: 1
region: {width: 1600, height: 1000}
vehicles:
  - {id: U1, airframe: multirotor-a, start: [100, 100, 100, 0]}
areas:
  - {id: A1, polygon: [[300, 300], [800, 300], [800, 700], [300, 700]], altitude: 100, sensors: [rgb]}
key_targets:
  - {id: D1, position: [1100, 500, 0], sensors: [rgb], survey_radius: 60, survey_time: 40}
"""


class PlanFollower(AgentBase):
    """A test double: flies its plan, done once landed."""

    def __init__(self, vehicle: Vehicle, plan: VehiclePlan, valuation: str, fleet: str) -> None:
        super().__init__(plan, fleet)
        self._sent = False

    def step(
        self, now: float, observations: Observations, inbox: Sequence[Msg]
    ) -> tuple[list[Command], list[Msg]]:
        cmds: list[Command] = [] if self._sent else [FollowPath(self.plan.lines, 0)]
        self._sent = True
        self.done = not observations.own.airborne
        return cmds, []

    def pop_events(self) -> list[Event]:
        return [Event(1.0, "U1", "custom", "x", {"value": float("inf"), "where": (1.0, 2.0)})]


@pytest.fixture(scope="module")
def one() -> tuple[Scenario, Plan]:
    sc = parse_scenario_yaml(ONE)
    plan, _ = preplan(sc, generations=5)
    return sc, plan


def _with_orbit(sc: Scenario, plan: Plan) -> Plan:
    kt = sc.key_targets[0]
    vp = plan.vehicles["U1"]
    vp2 = insert_point_task(
        vp,
        sc.vehicle("U1"),
        kt.id,
        kt.position_m,
        kt.survey_radius_m,
        kt.survey_time_s,
        vp.navigation_legs()[-1],
    )
    return dataclasses.replace(plan, vehicles={"U1": vp2})


def _run(sc: Scenario, plan: Plan) -> SimResult:
    return FleetSim(sc, plan, agent_factory=PlanFollower).run()


def test_report_has_every_field_of_scenario_md_and_is_strict_json(
    one: tuple[Scenario, Plan], tmp_path: Path
) -> None:
    sc, plan = one
    rep = build_report(_run(sc, _with_orbit(sc, plan)))
    assert set(REPORT_FIELDS) <= set(rep)
    for v in rep["vehicles"].values():
        assert set(VEHICLE_FIELDS) <= set(v)
    assert set(rep["areas"]["A1"]) >= {"by", "coverage"}
    assert set(rep["key_targets"]["D1"]) >= {"found_by", "found_at_s", "measured_by", "measured_at_s"}
    assert set(rep["messages"]) >= {"sent", "delivered", "dropped_out_of_range"}
    assert rep["planner"] == "global" and rep["seed"] == 1 and rep["version"] == 1
    path = write_report(rep, tmp_path / "sub" / "r.json")
    back = json.loads(path.read_text())  # strict: no NaN / Infinity
    custom = [e for e in back["events"] if e["kind"] == "custom"]
    assert custom and custom[0] == {
        "t": 1.0,
        "vehicle": "U1",
        "kind": "custom",
        "id": "x",
        "value": "inf",
        "where": [1.0, 2.0],
    }
    assert rep["min_obstacle_clearance_m"] is None  # no obstacles
    assert rep["min_separation_m"] is None  # one vehicle


def test_events_of_agents_and_simulator_are_sorted_by_time(one: tuple[Scenario, Plan]) -> None:
    sc, plan = one
    rep = build_report(_run(sc, _with_orbit(sc, plan)))
    ts = [e["t"] for e in rep["events"]]
    assert ts == sorted(ts)
    kinds = {e["kind"] for e in rep["events"]}
    assert {"custom", "back_home", "sensed_key_target"} <= kinds


def test_a_vehicle_without_the_sensor_does_not_measure(one: tuple[Scenario, Plan]) -> None:
    sc, plan = one
    plan2 = _with_orbit(sc, plan)
    kt = dataclasses.replace(sc.key_targets[0], sensors=frozenset({"thermal"}))
    sc2 = dataclasses.replace(sc, key_targets=(kt,))
    rep = build_report(_run(sc2, plan2))
    assert rep["key_targets"]["D1"]["measured_by"] is None and rep["unmeasured_key_targets"] == 1
    rep_ok = build_report(_run(sc, plan2))
    assert rep_ok["key_targets"]["D1"]["measured_by"] == "U1" and rep_ok["unmeasured_key_targets"] == 0


def test_a_short_orbit_is_not_a_measurement(one: tuple[Scenario, Plan]) -> None:
    sc, plan = one
    plan2 = _with_orbit(sc, plan)
    longer = dataclasses.replace(sc.key_targets[0], survey_time_s=90.0)  # the plan orbits for 40 s only
    rep = build_report(_run(dataclasses.replace(sc, key_targets=(longer,)), plan2))
    assert rep["key_targets"]["D1"]["measured_by"] is None


def test_coverage_excludes_obstacle_footprints_and_counts_safety_episodes(one: tuple[Scenario, Plan]) -> None:
    sc, plan = one
    tower = Obstacle("O1", (550.0, 500.0, 0.0), 60.0, 300.0)  # a tower in the middle of the area
    sc2 = dataclasses.replace(sc, obstacles=(tower,))
    res = _run(sc2, plan)
    rep = build_report(res)
    assert rep["areas"]["A1"]["coverage"] >= 0.99  # the ground under the tower is not mappable
    assert rep["min_obstacle_clearance_m"] < 0  # the pre-plan flies through it (no correction here)
    eps = [e for e in rep["safety_episodes"] if e["other"] == "O1"]
    assert len(eps) == rep["safety_violations"] >= 1
    assert all(e["min_distance_m"] < sc.vehicle("U1").safety_radius_m for e in eps)


def test_an_area_nobody_flew_is_uncovered(one: tuple[Scenario, Plan]) -> None:
    sc, plan = one
    res = FleetSim(sc, plan, agent_factory=PlanFollower).run()
    # a second area the plan never visits
    extra = dataclasses.replace(
        sc.areas[0], id="A2", polygon_m=((1200.0, 700.0), (1500.0, 700.0), (1500.0, 950.0), (1200.0, 950.0))
    )
    res.scenario = dataclasses.replace(sc, areas=(*sc.areas, extra))
    rep = build_report(res)
    a2 = dict(rep["areas"]["A2"])
    gaps = a2.pop("gaps")
    assert a2 == {"by": None, "coverage": 0.0, "mapped_by": [], "contribution": {},
                  "reachable": None, "fleet_reachable": 1.0}
    # the whole area is one unflown gap
    assert [g["reason"] for g in gaps] == ["unflown"]
    assert gaps[0]["area_m2"] == pytest.approx(300.0 * 250.0, rel=0.01)


def test_an_area_reports_what_keeping_the_safety_radius_leaves_reachable(one: tuple[Scenario, Plan]) -> None:
    """A tower in the middle: from R^s 30 + the planned clearance (REACH_MARGIN_M) half the swath (30 m)
    reaches to 60 + 30 + 14 - 30 = 74 m of its axis, from R^s 60 to 104 m; the blind flight through it
    maps more than that bound (it breaks R^s)."""
    import math

    from common.coverage import REACH_MARGIN_M

    sc, plan = one
    tower = Obstacle("O1", (550.0, 500.0, 0.0), 60.0, 300.0)
    rep = build_report(_run(dataclasses.replace(sc, obstacles=(tower,)), plan))
    assert rep["areas"]["A1"]["by"] == "U1"

    def bound(r_s: float) -> float:  # the ring from the footprint (60 m) to the edge of reach is lost
        edge = 60.0 + r_s + REACH_MARGIN_M - 30.0
        return 1.0 - math.pi * (edge**2 - 60.0**2) / (500.0 * 400.0 - math.pi * 60.0**2)

    assert rep["areas"]["A1"]["reachable"] == rep["areas"]["A1"]["fleet_reachable"]
    assert rep["areas"]["A1"]["reachable"] == pytest.approx(bound(30.0), abs=0.005)
    wide = dataclasses.replace(sc.vehicles[0], safety_radius_m=60.0)
    rep = build_report(_run(dataclasses.replace(sc, vehicles=(wide,), obstacles=(tower,)), plan))
    want = bound(60.0)
    assert want < bound(30.0) - 0.05
    a1 = rep["areas"]["A1"]
    assert a1["reachable"] == pytest.approx(want, abs=0.005) and a1["fleet_reachable"] == a1["reachable"]
    assert a1["coverage"] > a1["reachable"]


def test_mixed_swath_union_agrees_with_coverage_fraction_for_one_width(one: tuple[Scenario, Plan]) -> None:
    sc, plan = one
    m = _Measure(_run(sc, plan))
    area = sc.areas[0]
    p = ReportParams()
    tracks = m.tracks(area, 0, m.sensor_on(area, 0, p, False))
    w = sc.vehicles[0].swath_width_m
    union = m._union_coverage(area, [(w, tracks)], p)
    direct = coverage_fraction(area.polygon_m, tracks, w, mask=m.holes)
    assert union == pytest.approx(direct, abs=2e-3)


def test_key_target_never_seen_reports_nulls(one: tuple[Scenario, Plan]) -> None:
    sc, plan = one
    far = KeyTarget("D9", (1550.0, 950.0, 0.0), frozenset({"rgb"}))
    rep = build_report(_run(dataclasses.replace(sc, key_targets=(far,)), plan))
    e = rep["key_targets"]["D9"]
    assert e["found_by"] is None and e["measured_by"] is None and rep["unmeasured_key_targets"] == 1


def test_jsonable_makes_plain_values() -> None:
    out = jsonable(
        {"a": (1, 2), "b": frozenset({"y", "x"}), "c": np.float64(2.5), "d": float("-inf"), "e": np.arange(2)}
    )
    assert out == {"a": [1, 2], "b": ["x", "y"], "c": 2.5, "d": "-inf", "e": [0, 1]}
    json.dumps(out, allow_nan=False)
