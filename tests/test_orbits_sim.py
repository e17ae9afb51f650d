"""Key targets next to towers in a whole-fleet run (common.orbits through the agent's valuation)."""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest

from common.scenario import builtin_scenario
from common.types import Obstacle, Scenario
from companion.agent import Agent, AgentParams
from companion.correction import CorrectionParams
from experiments.runs import preplan
from sitl_mock.fleetsim import FleetSim
from sitl_mock.report import build_report

pytestmark = pytest.mark.system


def _fly(sc: Scenario, safe_orbits: bool = True) -> dict[str, Any]:
    plan, _ = preplan(sc, generations=20)
    rs = max(v.safety_radius_m for v in sc.vehicles)

    def make(vehicle, vplan, valuation, fleet):  # type: ignore[no-untyped-def]
        params = AgentParams(valuation=valuation, safe_orbits=safe_orbits,
                             correction_params=CorrectionParams(neighbour_safety_radius_m=rs))
        return Agent(vehicle, vplan, fleet=fleet, params=params)

    return build_report(FleetSim(sc, plan, agent_factory=make).run())


def _with(obstacle: Obstacle) -> Scenario:
    sc = builtin_scenario()
    return dataclasses.replace(sc, obstacles=(*sc.obstacles, obstacle))


def test_a_target_beside_a_tower_is_measured_on_a_safe_orbit_without_violations_or_relaunches() -> None:
    # a tower 10 m off D1's nominal orbit (radius 120 m): every vehicle's R^s is broken by it
    d1 = builtin_scenario().key_targets[0]
    sc = _with(Obstacle("T1", (d1.position_m[0] + 130.0, d1.position_m[1], 0.0), 30.0, 300.0))
    rep = _fly(sc)
    assert rep["safety_violations"] == 0
    assert rep["unmeasured_key_targets"] == 0, rep["key_targets"]
    entry = rep["key_targets"]["D1"]
    assert len(entry["measured_by_all"]) == 1
    events = [e for e in rep["events"] if e.get("id") == "D1"]
    kinds = [e["kind"] for e in events]
    assert kinds.count("measured_key_target") == 1 and "relaunched" not in kinds
    assert not [e for e in rep["events"] if e["kind"] == "plan_error"]
    # the whole survey time flown on the orbit (not cut by the correction)
    started = [e for e in events if e["kind"] == "started_close_in"]
    assert started and started[0]["orbit_s"] == pytest.approx(d1.survey_time_s)
    # the nominal orbit, flown as before, was cut short and not measured
    before = _fly(sc, safe_orbits=False)
    assert before["key_targets"]["D1"]["measured_by"] is None


def test_a_target_inside_a_tower_that_its_only_able_vehicle_cannot_orbit_is_unmeasurable_at_once() -> None:
    # D6 needs the thermal camera (U4 only); a tower of 130 m stands on it: no circle clear of the
    # tower by U4's R^s keeps the target within its sensing range
    d6 = builtin_scenario().key_targets[5]
    assert d6.id == "D6" and d6.sensors == frozenset({"thermal"})
    sc = _with(Obstacle("T6", (d6.position_m[0] + 20.0, d6.position_m[1], 0.0), 130.0, 300.0))
    rep = _fly(sc)
    assert rep["safety_violations"] == 0
    entry = rep["key_targets"]["D6"]
    assert entry["found_by"] is not None and entry["measured_by"] is None
    events = [e for e in rep["events"] if e.get("id") == "D6"]
    gone = [e for e in events if e["kind"] == "unmeasurable"]
    assert gone and gone[0]["reason"] == "obstructed"
    assert gone[0]["t"] - entry["found_at_s"] <= 60.0
    kinds = {e["kind"] for e in events}
    assert not kinds & {"won", "inserted", "relaunched", "started_close_in"}
    # every other target is still measured, and the fleet comes home
    assert rep["unmeasured_key_targets"] == 1
    assert all(v["home"] for v in rep["vehicles"].values())
