"""The plan file: round trip, the SCENARIO.md minimum, and errors that name the field path."""

from __future__ import annotations

import copy
import json
import math
from typing import Any

import numpy as np
import pytest
from test_plan import area, make_vehicle

from common.errors import PlanError
from common.plan import (
    Plan,
    VehiclePlan,
    build_vehicle_plan,
    insert_point_task,
    plan_from_json,
    plan_to_json,
)
from common.planfile import plan_from_bytes, plan_to_text


@pytest.fixture(scope="module")
def fleet_plan() -> Plan:
    u1 = make_vehicle()
    u2 = make_vehicle(id="U2", start_m=(3000.0, 200.0, 90.0), start_heading_rad=math.pi / 2)
    p1 = build_vehicle_plan(u1, [area("A1", 400.0, 300.0, 900.0, 120.0, 3, 180.0)])
    p1 = insert_point_task(p1, u1, "D1", (1200.0, 900.0, 0.0), 100.0, 60.0, leg_index=len(p1.lines) - 1)
    p2 = build_vehicle_plan(u2, [area("A2", 1500.0, 1200.0, 2100.0, 110.0, 2, 180.0)])
    meta = {"planner": "ga", "generations": 40}
    return Plan.of("paper-4x12", 7, [p1, p2], lower_bound_s=1000.0, metadata=meta)


def through_text(d: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = json.loads(json.dumps(d, allow_nan=False))
    return out


def test_round_trip_keeps_every_line_to_the_millimetre(fleet_plan: Plan) -> None:
    back = plan_from_json(through_text(plan_to_json(fleet_plan)))
    assert back.scenario == "paper-4x12" and back.seed == 7 and back.version == 1
    assert back.lower_bound_s == 1000.0 and dict(back.metadata) == {"planner": "ga", "generations": 40}
    assert back.makespan_s == pytest.approx(fleet_plan.makespan_s, abs=1e-3)
    assert set(back.vehicles) == {"U1", "U2"}
    for vid, vp in fleet_plan.vehicles.items():
        got = back.vehicles[vid]
        assert got.tasks == vp.tasks and got.point_tasks == vp.point_tasks
        assert got.speed_m_s == vp.speed_m_s
        assert got.length_m == pytest.approx(vp.length_m, abs=0.01)
        assert got.close_in_m == pytest.approx(vp.close_in_m, abs=1e-3)
        for a, b in zip(vp.lines, got.lines, strict=True):
            assert (a.kind, a.task) == (b.kind, b.task)
            assert np.allclose(a.start_m, b.start_m, atol=1e-3) and np.allclose(a.end_m, b.end_m, atol=1e-3)
            assert a.start_heading_rad == pytest.approx(b.start_heading_rad, abs=1e-5)
            assert a.end_heading_rad == pytest.approx(b.end_heading_rad, abs=1e-5)
            assert (a.path_m is None) == (b.path_m is None)
            if a.path_m is not None and b.path_m is not None:
                assert np.allclose(a.path_m, b.path_m, atol=1e-3)
    # a second trip changes nothing at all
    assert plan_to_json(back) == plan_to_json(plan_from_json(plan_to_json(back)))


def test_the_file_carries_the_contract_fields(fleet_plan: Plan) -> None:
    d = plan_to_json(fleet_plan)
    assert {"version", "scenario", "seed", "makespan_s", "lower_bound_s", "vehicles"} <= set(d)
    u1 = d["vehicles"]["U1"]
    assert u1["tasks"] == ["A1", "D1"] and u1["point_tasks"] == ["D1"]
    assert u1["flight_time_s"] == pytest.approx(u1["distance_m"] / 18.0, abs=1e-3)
    assert u1["close_in_s"] == pytest.approx(60.0, abs=1e-3)
    assert d["makespan_s"] == max(v["flight_time_s"] for v in d["vehicles"].values())
    last = u1["lines"][-1]
    assert last["kind"] == "navigation" and last["task"] is None
    first = u1["lines"][0]
    extra = {"start_heading_deg", "end_heading_deg", "length_m", "path"}
    assert {"kind", "task", "start", "end"} | extra <= set(first)
    assert first["start_heading_deg"] == pytest.approx(45.0)


MINIMAL: dict[str, Any] = {
    "version": 1, "scenario": "paper-4x12", "seed": 7, "makespan_s": 120.0, "lower_bound_s": 100.0,
    "vehicles": {
        "U1": {"tasks": ["A3"], "flight_time_s": 100.0, "distance_m": 1800.0,
               "lines": [
                   {"kind": "navigation", "task": "A3", "start": [200, 150, 100], "end": [410, 310, 120]},
                   {"kind": "mapping", "task": "A3", "start": [410, 310, 120], "end": [890, 310, 120]},
                   {"kind": "maneuver", "task": "A3", "start": [890, 310, 120], "end": [890, 490, 120],
                    "path": [[890, 310, 120], [990, 400, 120], [890, 490, 120]]},
                   {"kind": "navigation", "task": None, "start": [890, 490, 120], "end": [200, 150, 100]},
               ]},
    },
}


def test_the_scenario_md_minimum_is_read() -> None:
    plan = plan_from_json(MINIMAL)
    vp = plan.vehicles["U1"]
    assert isinstance(vp, VehiclePlan) and vp.tasks == ("A3",)
    assert vp.speed_m_s == pytest.approx(18.0)  # distance / flight time
    mapping = vp.lines[1]
    assert mapping.length_m == pytest.approx(480.0) and mapping.start_heading_rad == pytest.approx(0.0)
    maneuver = vp.lines[2]
    assert maneuver.path_m is not None and maneuver.start_heading_rad == pytest.approx(math.atan2(90, 100))
    assert vp.point_tasks == frozenset() and dict(plan.metadata) == {}


def broken(edit: Any) -> dict[str, Any]:
    d = copy.deepcopy(MINIMAL)
    edit(d)
    return d


def _set(path: list[Any], value: Any) -> Any:
    def edit(d: dict[str, Any]) -> None:
        for key in path[:-1]:
            d = d[key]
        d[path[-1]] = value
    return edit


def _delete(path: list[Any]) -> Any:
    def edit(d: dict[str, Any]) -> None:
        for key in path[:-1]:
            d = d[key]
        del d[path[-1]]
    return edit


V = ["vehicles", "U1"]
L = [*V, "lines"]


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (_set([*L, 3, "kind"], "loiter"), r"^vehicles\.U1\.lines\[3\]\.kind: must be one of"),
        (_set([*L, 1, "start"], [410, 310]), r"^vehicles\.U1\.lines\[1\]\.start: must be \[x, y, z\]"),
        (_set([*L, 1, "end"], [890, "x", 120]), r"^vehicles\.U1\.lines\[1\]\.end\[1\]: must be a number"),
        (_set([*L, 1, "start"], [420, 310, 120]), r"^vehicles\.U1\.lines\[1\]\.start: does not join"),
        (_delete([*L, 0, "task"]), r"^vehicles\.U1\.lines\[0\]\.task: missing"),
        (_set([*L, 0, "task"], 3), r"^vehicles\.U1\.lines\[0\]\.task: must be a task id or null"),
        (_set([*L, 2, "path"], [[890, 300, 120], [890, 490, 120]]), r"^vehicles\.U1\.lines\[2\]\.path: must"),
        (_set([*L, 3, "task"], "A3"), r"^vehicles\.U1\.lines\[3\]: the last line must be the navigation"),
        (_set([*L, 0, "task"], None), r"^vehicles\.U1\.lines\[0\]\.task: only the last navigation line"),
        (_set([*L, 1, "length_m"], -1), r"^vehicles\.U1\.lines\[1\]\.length_m: must be >= 0"),
        (_set(L, []), r"^vehicles\.U1\.lines: must be a non-empty list"),
        (_set([*V, "tasks"], ["A3", "A7"]), r"^vehicles\.U1\.tasks: .* is not the lines'"),
        (_set([*V, "flight_time_s"], 0), r"^vehicles\.U1\.speed_m_s: missing"),
        (_set([*V, "speed_m_s"], -2), r"^vehicles\.U1\.speed_m_s: must be > 0"),
        (_set([*V, "point_tasks"], ["D9"]), r"^vehicles\.U1\.point_tasks\[0\]: 'D9' has no line"),
        (_set([*V, "distance_m"], float("nan")), r"^vehicles\.U1\.distance_m: must be finite"),
        (_set(V, [1, 2]), r"^vehicles\.U1: must be an object"),
        (_set(["version"], 2), r"^version: must be 1"),
        (_delete(["lower_bound_s"]), r"^lower_bound_s: missing"),
        (_set(["seed"], "7"), r"^seed: must be an integer"),
        (_set(["metadata"], [1]), r"^metadata: must be an object"),
        (_delete(["vehicles"]), r"^vehicles: missing"),
    ],
)
def test_a_broken_file_is_refused_naming_the_field(edit: Any, message: str) -> None:
    with pytest.raises(PlanError, match=message):
        plan_from_json(broken(edit))


def test_a_file_whose_totals_contradict_its_lines_is_refused(fleet_plan: Plan) -> None:
    d = plan_to_json(fleet_plan)
    d["vehicles"]["U2"]["distance_m"] += 50.0
    with pytest.raises(PlanError, match=r"^vehicles\.U2\.distance_m: .* is not the sum"):
        plan_from_json(d)
    d = plan_to_json(fleet_plan)
    d["vehicles"]["U2"]["flight_time_s"] += 30.0
    with pytest.raises(PlanError, match=r"^vehicles\.U2\.flight_time_s: .* is not distance / speed"):
        plan_from_json(d)


def test_a_non_object_is_refused() -> None:
    with pytest.raises(PlanError, match="must be an object"):
        plan_from_json([1, 2, 3])


def test_plan_file_text_round_trips_and_faults_name_the_source(fleet_plan: Plan) -> None:
    text = plan_to_text(fleet_plan)
    back, doc = plan_from_bytes(text.encode("utf-8"), "plan.json")
    assert text.endswith("}\n") and doc == json.loads(text) == plan_to_json(fleet_plan)
    assert set(back.vehicles) == {"U1", "U2"} and back.makespan_s == pytest.approx(fleet_plan.makespan_s)
    for data, fault in ((b"\xff\xfe\x00garbage", "not a text file"), (b"{", "not JSON"),
                        (b'{"version": 1}', "")):
        with pytest.raises(PlanError, match=f"^uplink: {fault}"):
            plan_from_bytes(data, "uplink")
