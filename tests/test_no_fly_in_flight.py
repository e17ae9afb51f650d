"""No-fly zones in flight: a key target found beyond a no-fly zone is measured by a leg that goes round
the zone, and the run report counts a vehicle within its ``R^s`` of a zone as a safety episode.

A multirotor (``R^s`` 30 m) transits 45 m south of a long, thin no-fly zone; a key target 70 m north of
the zone is sensed from the transit. The straight leg to its orbit crosses the zone."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import shapely

from common.keepout import KeepOut, keep_out_geometry
from common.lines import Line
from common.orbits import ring_clear, safe_orbit
from common.plan import VehiclePlan, route_round
from common.scenario import parse_scenario
from common.types import NoFlyZone, Scenario
from companion.agent import Agent, AgentParams
from experiments.runs import preplan
from sitl_mock.fleetsim import FleetSim
from sitl_mock.report import build_report

ZONE = [[700, 1045], [1800, 1045], [1800, 1085], [700, 1085]]


def _scenario() -> Scenario:
    return parse_scenario({
        "version": 1, "name": "no-fly-target", "region": {"width": 3000, "height": 2000},
        "vehicles": [{"id": "U1", "airframe": "multirotor-a", "start": [100, 1000, 100, 0]}],
        "areas": [{"id": "A", "polygon": [[2500, 900], [2800, 900], [2800, 1100], [2500, 1100]],
                   "altitude": 100, "sensors": ["rgb"]}],
        "no_fly": [{"id": "NF1", "polygon": ZONE}],
        "key_targets": [{"id": "D1", "position": [1250, 1155, 0], "sensors": ["rgb"], "survey_radius": 25,
                         "survey_time": 30},
                        # its nominal orbit (radius 25 m) comes within 55 m of the zone (R^s 30 + 12)
                        {"id": "D2", "position": [1550, 1140, 0], "sensors": ["rgb"], "survey_radius": 25,
                         "survey_time": 30}]})


class _Blind(Agent):
    """The agent told nothing of the no-fly zones (as a companion without them would fly)."""

    def know_no_fly(self, zones: Any) -> None:
        return None


def _fly(sc: Scenario, blind: bool) -> tuple[Any, dict[str, Any]]:
    plan, _ = preplan(sc, generations=10)
    cls = _Blind if blind else Agent

    def make(vehicle: Any, vplan: Any, valuation: str, fleet: str) -> Any:
        return cls(vehicle, vplan, fleet=fleet, params=AgentParams(valuation=valuation))

    res = FleetSim(sc, plan, agent_factory=make).run()
    return res, build_report(res)


@pytest.fixture(scope="module")
def flights() -> dict[bool, tuple[Any, dict[str, Any]]]:
    sc = _scenario()
    return {blind: _fly(sc, blind) for blind in (False, True)}


def _inside_s(res: Any) -> float:
    zone = shapely.Polygon(ZONE)
    xy = res.log.pos_m[:, 0, :2]
    return float(shapely.contains_xy(zone, xy[:, 0], xy[:, 1]).sum() * res.log.dt_s)


def test_a_target_beyond_a_no_fly_zone_is_measured_by_a_leg_round_it(
        flights: dict[bool, tuple[Any, dict[str, Any]]]) -> None:
    res, rep = flights[False]
    assert rep["key_targets"]["D1"]["measured_by"] == "U1"
    assert rep["key_targets"]["D2"]["measured_by"] == "U1"  # on an orbit moved off the zone
    assert _inside_s(res) == 0.0
    zone = shapely.Polygon(ZONE)
    xy = res.log.pos_m[:, 0, :2]
    assert float(shapely.distance(zone, shapely.points(xy)).min()) >= 30.0  # R^s
    assert rep["safety_violations"] == 0


def test_the_report_counts_a_flight_through_a_no_fly_zone(
        flights: dict[bool, tuple[Any, dict[str, Any]]]) -> None:
    res, rep = flights[True]  # the same flight by a vehicle that does not know the zone
    assert _inside_s(res) > 0.0
    zone_eps = [e for e in rep["safety_episodes"] if e["other"] == "NF1"]
    assert zone_eps and rep["safety_violations"] >= len(zone_eps)
    assert min(e["min_distance_m"] for e in zone_eps) == 0.0  # inside it
    assert all(e["vehicle"] == "U1" and e["limit_m"] == 30.0 for e in zone_eps)


def test_route_round_lays_only_the_legs_that_enter_the_keep_out_and_keeps_the_joints() -> None:
    sc = _scenario()
    v = sc.vehicles[0]
    zone = NoFlyZone("NF1", tuple((float(x), float(y)) for x, y in ZONE))
    g = keep_out_geometry([zone], [], v.safety_radius_m)
    assert g is not None
    keep = KeepOut(g)
    plan, _ = preplan(sc, generations=10)
    laid = plan.vehicles["U1"]
    assert route_round(laid, v, keep) is laid  # the pre-plan keeps out already
    # the pre-plan's lines with a leg bent through the zone: only that leg is laid again
    k = next(i for i, ln in enumerate(laid.lines) if ln.kind == "navigation" and ln.length_m > 500.0)
    ln = laid.lines[k]
    straight = Line("navigation", ln.task, ln.start_m, ln.end_m, ln.start_heading_rad, ln.end_heading_rad,
                    np.array([ln.start_m, (1250.0, 1065.0, ln.start_m[2]), ln.end_m]))
    bent = VehiclePlan(laid.vehicle_id, (*laid.lines[:k], straight, *laid.lines[k + 1:]), laid.speed_m_s,
                       laid.point_tasks, laid.start_pitch_rad)
    assert keep.touches_path(straight.points())
    again = route_round(bent, v, keep)
    assert not keep.touches_path(again.lines[k].points())
    assert again.lines[k].start_m == ln.start_m and again.lines[k].end_m == ln.end_m
    assert all(a is b for i, (a, b) in enumerate(zip(again.lines, bent.lines, strict=True)) if i != k)
    assert route_round(bent, v, keep, first=k + 1) is bent  # the line being flown is left as it is


def test_a_safe_orbit_keeps_out_of_a_no_fly_zone_or_there_is_none() -> None:
    sc = _scenario()
    v = sc.vehicles[0]
    zone = NoFlyZone("NF1", tuple((float(x), float(y)) for x, y in ZONE))
    g = keep_out_geometry([zone], [], v.safety_radius_m)
    assert g is not None
    keep = KeepOut(g)
    target = (1550.0, 1140.0, 0.0)
    assert not ring_clear(keep, np.array([target[:2]]), np.array([25.0]))[0]  # the nominal orbit
    orbit = safe_orbit(target, 25.0, 30.0, v, [], 100.0, keep_out=keep)
    assert orbit is not None and not orbit.nominal
    phi = np.linspace(0.0, 2.0 * np.pi, 90)
    ring = np.column_stack([orbit.centre_m[0] + orbit.radius_m * np.cos(phi),
                            orbit.centre_m[1] + orbit.radius_m * np.sin(phi)])
    assert not keep.touches_path(ring)
    assert float(np.hypot(ring[:, 0] - target[0], ring[:, 1] - target[1]).max()) < v.sensing_range_m
    # a zone round the whole target: no orbit in sensing range keeps out of it
    big = NoFlyZone("NF2", ((1200.0, 800.0), (1900.0, 800.0), (1900.0, 1500.0), (1200.0, 1500.0)))
    g2 = keep_out_geometry([big], [], v.safety_radius_m)
    assert g2 is not None
    assert safe_orbit(target, 25.0, 30.0, v, [], 100.0, keep_out=KeepOut(g2)) is None
