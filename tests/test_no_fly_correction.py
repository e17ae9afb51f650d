"""No-fly zones in flight: the paths the joint correction lays and the flight home keep out of them.

Each test flies the real agent in ``sitl_mock.fleetsim.FleetSim`` on a hand-built world and reads the
run report, whose safety check counts a vehicle within ``R^s`` of a zone's polygon (or inside it) as
it counts one within ``R^s`` of an obstacle's surface.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from test_correction import fixed_wing, kinds, strip

from common.keepout import keep_out_for
from common.plan import Plan, VehiclePlan, build_vehicle_plan
from common.types import Area, NoFlyZone, Obstacle, Region, Scenario, Vehicle
from sitl_mock.fleetsim import FleetSim
from sitl_mock.report import build_report


def _world(vehicles: list[Vehicle], layouts: dict[str, list[object]], areas: list[Area],
           obstacles: tuple[Obstacle, ...], zones: tuple[NoFlyZone, ...],
           known: tuple[Obstacle, ...] = ()) -> tuple[Scenario, Plan]:
    """A scenario with no-fly zones (and known obstacles, also in the world), pre-planned by hand with
    every navigation leg round the known keep-out, as the pre-plan lays them."""
    sc = Scenario("hand", Region(6000.0, 4000.0), tuple(vehicles), tuple(areas), (), (*obstacles, *known),
                  no_fly=zones, known_obstacles=known)
    vps: list[VehiclePlan] = [build_vehicle_plan(v, layouts.get(v.id, []), keep_out=keep_out_for(sc, v))  # type: ignore[arg-type]
                              for v in vehicles]
    return sc, Plan.of("hand", 0, vps, lower_bound_s=0.0)


def _fly(sc: Scenario, plan: Plan) -> tuple[object, dict]:
    from experiments.sim_safety import factory_for

    fac = factory_for(sc, correction=True)
    res = FleetSim(sc, plan, agent_factory=fac, agent_kind=fac.agent_kind).run()
    return res, build_report(res)


def _zone_clearance(res: object, zone: NoFlyZone, vehicle: int = 0) -> float:
    pos = res.log.pos_m[:, vehicle, :2]  # type: ignore[attr-defined]
    poly = shapely.Polygon(zone.polygon_m)
    return float(np.min(shapely.distance(poly, shapely.points(pos[:, 0], pos[:, 1]))))


def _box(area_id: str, x0: float, x1: float, y: float, half_m: float, z: float) -> Area:
    return Area(area_id, ((x0, y - half_m), (x1, y - half_m), (x1, y + half_m), (x0, y + half_m)), z,
                frozenset({"rgb"}))


def test_a_detour_round_an_obstacle_found_in_flight_does_not_go_into_a_zone_beside_it() -> None:
    """A tower nobody knew of stands on the transit, a little left of it; a no-fly zone lies right of the
    transit, 80 m off it (the transit keeps ``R^s`` + 12 m from it). The short way round the tower is on
    the right, into the zone: the detour goes round on the left instead."""
    v = fixed_wing("U1", (0.0, 1000.0, 120.0), 0.0)
    tower = Obstacle("O1", (1500.0, 1010.0, 0.0), 20.0, 300.0)
    zone = NoFlyZone("NF1", ((1300.0, 700.0), (1700.0, 700.0), (1700.0, 920.0), (1300.0, 920.0)))
    sc, plan = _world([v], {"U1": [strip("A1", 2500.0, 3300.0, 1000.0, 120.0)]},
                      [_box("A1", 2500.0, 3300.0, 1000.0, 50.0, 120.0)], (tower,), (zone,))
    res, rep = _fly(sc, plan)
    assert kinds(rep, "detour")  # the tower was gone round...
    assert rep["safety_violations"] == 0  # ... clear of it and of the zone
    assert _zone_clearance(res, zone) >= v.safety_radius_m
    assert rep["min_obstacle_clearance_m"] >= v.safety_radius_m
    assert rep["vehicles"]["U1"]["home"]


@pytest.mark.parametrize(("below_m", "gap_m", "radius_m", "sensing_m"),
                         [(62.0, 130.0, 100.0, 150.0), (50.0, 150.0, 60.0, 140.0),
                          (56.0, 135.0, 120.0, 130.0)])
def test_a_tower_found_late_beside_a_zone_is_passed_without_entering_the_zone(
        below_m: float, gap_m: float, radius_m: float, sensing_m: float) -> None:
    """The transit runs through the gap between a no-fly zone (``R^s`` + 12 m above the line, as the
    pre-plan keeps it) and a tower nobody knew of, its surface ``below_m`` under the line (inside
    ``R^s`` + margin): sensed late, only ``sensing_m`` ahead, with no detour safe. The optimiser's
    sequences, flown while no re-join is safe, and the plan they leave keep out of the zone as they
    keep off the tower: nobody comes within ``R^s`` of either, the strip beyond is mapped."""
    v = fixed_wing("U1", (0.0, 1000.0, 120.0), 0.0, sensing_range_m=sensing_m)
    tower = Obstacle("O1", (1500.0, 1000.0 - below_m - radius_m, 0.0), radius_m, 300.0)
    zb = 1000.0 - below_m + gap_m
    zone = NoFlyZone("NF1", ((1200.0, zb), (1900.0, zb), (1900.0, zb + 400.0), (1200.0, zb + 400.0)))
    sc, plan = _world([v], {"U1": [strip("A1", 2500.0, 3300.0, 1000.0, 120.0)]},
                      [_box("A1", 2500.0, 3300.0, 1000.0, 50.0, 120.0)], (tower,), (zone,))
    res, rep = _fly(sc, plan)
    assert kinds(rep, "correction_started")  # the optimiser flew it through
    assert rep["safety_violations"] == 0
    assert _zone_clearance(res, zone) >= v.safety_radius_m
    assert rep["min_obstacle_clearance_m"] >= v.safety_radius_m
    assert rep["areas"]["A1"]["coverage"] > 0.95 and rep["vehicles"]["U1"]["home"]


def test_the_flight_home_from_out_goes_round_the_zones_and_between_towers_beside_the_way() -> None:
    """The vehicle runs short of endurance far out on its strip, flying away from home. The autopilot's
    return swings round on a wide arc through home, across a no-fly zone (one on either side: it may
    turn either way); the straight way back passes between two known towers. The flight home is laid
    round all of them (``R^s`` + 12 m, as the pre-plan keeps) and flown as a path."""
    v = fixed_wing("U1", (0.0, 1000.0, 120.0), 0.0, endurance_s=520.0)
    zones = (NoFlyZone("NF1", ((1800.0, 2600.0), (2200.0, 2600.0), (2200.0, 3100.0), (1800.0, 3100.0))),
             NoFlyZone("NF2", ((1800.0, -1100.0), (2200.0, -1100.0), (2200.0, -600.0), (1800.0, -600.0))))
    towers = (Obstacle("T1", (2000.0, 1190.0, 0.0), 10.0, 300.0),
              Obstacle("T2", (2000.0, 810.0, 0.0), 10.0, 300.0))
    sc, plan = _world([v], {"U1": [strip("A1", 2500.0, 4800.0, 1000.0, 120.0)]},
                      [_box("A1", 2500.0, 4800.0, 1000.0, 50.0, 120.0)], (), zones, towers)
    res, rep = _fly(sc, plan)
    (fin,) = [e for e in kinds(rep, "finished") if e["vehicle"] == "U1"]
    assert fin.get("reason") == "beyond_endurance" and fin["remaining_m"] > 500.0  # it turned home from out
    assert rep["safety_violations"] == 0
    assert min(_zone_clearance(res, z) for z in zones) >= v.safety_radius_m
    assert rep["min_obstacle_clearance_m"] >= v.safety_radius_m
    assert rep["vehicles"]["U1"]["home"]
    (laid,) = kinds(rep, "home_laid")  # a path, shorter than the autopilot's arc
    assert laid["length_m"] < laid["rtl_length_m"]


def test_a_clear_way_home_is_the_autopilots_return() -> None:
    """Nothing known between the vehicle and home: no path is laid, the autopilot's RTL flies it home."""
    v = fixed_wing("U1", (0.0, 1000.0, 120.0), 0.0, endurance_s=520.0)
    zone = NoFlyZone("NF1", ((1200.0, 2200.0), (1600.0, 2200.0), (1600.0, 2500.0), (1200.0, 2500.0)))
    sc, plan = _world([v], {"U1": [strip("A1", 2500.0, 4800.0, 1000.0, 120.0)]},
                      [_box("A1", 2500.0, 4800.0, 1000.0, 50.0, 120.0)], (), (zone,))
    _, rep = _fly(sc, plan)
    assert [e for e in kinds(rep, "finished") if e.get("reason") == "beyond_endurance"]
    assert not kinds(rep, "home_laid")
    assert rep["safety_violations"] == 0 and rep["vehicles"]["U1"]["home"]


def test_a_takers_lines_for_a_lost_members_area_keep_out_of_a_zone_on_the_way() -> None:
    """U2 is lost at once; U1 takes over its area, which lies beyond a no-fly zone from U1's own strip.
    The taker's lines (its way in, the band, its way home) are laid round the zone as every plan the
    agent adopts is (``route_round`` in ``_set_plan``): the area is mapped, nobody comes within ``R^s``
    of the zone. The same fleet told nothing of the zone flies the taker's way in across it."""
    from companion.agent import Agent, AgentParams
    from sitl_mock.faults import Faults

    class Blind(Agent):
        def know_no_fly(self, zones: object) -> None:
            return None

    u1 = fixed_wing("U1", (0.0, 0.0, 120.0), 0.0)
    u2 = fixed_wing("U2", (0.0, 2400.0, 120.0), 0.0)
    zone = NoFlyZone("NF1", ((1300.0, 500.0), (2700.0, 500.0), (2700.0, 1900.0), (1300.0, 1900.0)))
    sc, plan = _world([u1, u2], {"U1": [strip("A1", 1000.0, 2000.0, 0.0, 120.0)],
                                 "U2": [strip("A2", 1000.0, 2000.0, 2400.0, 120.0)]},
                      [_box("A1", 1000.0, 2000.0, 0.0, 50.0, 120.0),
                       _box("A2", 1000.0, 2000.0, 2400.0, 50.0, 120.0)], (), (zone,))
    out = {}
    for cls in (Agent, Blind):
        def make(v: Vehicle, vp: VehiclePlan, valuation: str, fleet: str, cls: type[Agent] = cls) -> Agent:
            return cls(v, vp, fleet=fleet, params=AgentParams(valuation=valuation))  # type: ignore[arg-type]

        res = FleetSim(sc, plan, agent_factory=make, faults=Faults.parse(fail=["U2@5"])).run()
        out[cls] = (res, build_report(res))
    res, rep = out[Agent]
    assert [e for e in kinds(rep, "inserted") if e["vehicle"] == "U1" and e["id"] == "A2"]
    assert rep["areas"]["A2"]["coverage"] > 0.9
    assert rep["safety_violations"] == 0
    assert _zone_clearance(res, zone, 0) >= u1.safety_radius_m
    res_b, rep_b = out[Blind]
    assert [e for e in kinds(rep_b, "inserted") if e["vehicle"] == "U1" and e["id"] == "A2"]
    assert _zone_clearance(res_b, zone, 0) < u1.safety_radius_m and rep_b["safety_violations"] >= 1


def test_a_refused_flight_home_is_searched_again_only_after_a_while_or_a_new_hazard(monkeypatch) -> None:
    """While the autopilot's return crosses the keep-out and no path round it is better, the costly
    search runs once every ``HOME_RETRY_S``, not every step; an obstacle found in flight (a new
    keep-out) is searched for at once."""
    from test_agent import make_vehicle

    import companion.trajectory as trajectory
    from common.agent_io import OwnState
    from companion.agent import Agent

    v = make_vehicle("U1", (0.0, 0.0, 120.0))
    agent = Agent(v, build_vehicle_plan(v, []))
    agent.know_no_fly([NoFlyZone("NF1", ((400.0, -200.0), (600.0, -200.0), (600.0, 200.0), (400.0, 200.0)))])
    calls: list[float] = []

    def refuse(agent_: object, own: OwnState, *_: object) -> None:
        calls.append(own.t_s)

    monkeypatch.setattr(trajectory, "_lay_home", refuse)
    rtl = trajectory.flight_plan("U1", [(1000.0, 0.0, 120.0), (0.0, 0.0, 120.0)], v.speed_m_s, v.start_m)
    assert rtl is not None  # straight home across the zone
    for t in range(25):
        own = OwnState(float(t), (1000.0, 0.0, 120.0), math.pi, 0.0, v.speed_m_s)
        assert trajectory.home_path(agent, own, rtl) is None
    assert calls == [0.0, 10.0, 20.0]
    agent.known_obstacles["X1"] = Obstacle("X1", (2000.0, 2000.0, 0.0), 10.0, 100.0)
    trajectory.home_path(agent, OwnState(25.0, (1000.0, 0.0, 120.0), math.pi, 0.0, v.speed_m_s), rtl)
    assert calls[-1] == 25.0
