"""The agent with safe orbits (common.orbits): priced, inserted, re-laid on a new obstacle, refused."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_agent import D1, World, east_vehicle, make_vehicle, strip

from common.messages import ObstacleReport
from common.safety import ObstacleSet
from common.types import Obstacle
from companion.agent import Agent, AgentParams
from companion.fleet import Peer


def _orbit_clearance(agent: Agent, tid: str, obstacles: list[Obstacle]) -> float:
    (k,) = agent.plan.task_lines(tid)
    return float(ObstacleSet.of(obstacles).clearance(agent.plan.lines[k].points()).min())


def test_an_obstacle_heard_after_insertion_re_lays_the_orbit_clear_of_it_and_the_target_is_measured() -> None:
    tower = Obstacle("T1", (D1.position_m[0] + 100.0, D1.position_m[1], 0.0), 20.0, 300.0)  # on the orbit
    v, plan = east_vehicle()
    agent = Agent(v, plan)
    world = World([agent], key_targets=[D1])
    world.run(600.0, until="inserted")
    assert _orbit_clearance(agent, "D1", [tower]) < 0.0  # the nominal orbit goes through the tower
    world.inbox["U1"].append(ObstacleReport("U9", 1, world.t, "T1", tower.center_m, tower.radius_m,
                                            tower.height_m, world.t))
    world.step()
    kinds = world.kinds("U1", "D1")
    assert "removed" in kinds and kinds[-1] == "inserted"
    assert _orbit_clearance(agent, "D1", [tower]) >= v.safety_radius_m + 6.0
    (k,) = agent.plan.task_lines("D1")
    orbit = agent.plan.lines[k].points()
    assert np.linalg.norm(orbit - np.asarray(D1.position_m), axis=1).max() <= v.sensing_range_m
    # the moved orbit is flown whole: measured, its survey time on the orbit line
    world.run(1200.0)
    assert "D1" in agent.completed and agent.done
    assert agent.plan.close_in_s == pytest.approx(D1.survey_time_s)
    assert _orbit_clearance(agent, "D1", [tower]) >= v.safety_radius_m + 6.0


def _pair() -> tuple[World, Agent, Agent, Obstacle]:
    # a tower 30 m from the target's column: the fixed wing (R^s 60 m, turn radius 86 m, R^p 180 m) has
    # no circle clear of it in view of the target; the multirotor (R^s 25 m, turn radius 29 m) has one
    tower = Obstacle("T1", (D1.position_m[0] + 60.0, D1.position_m[1], 0.0), 30.0, 300.0)
    v1, p1 = east_vehicle("U1", sensing_range_m=180.0)
    v2, p2 = east_vehicle("U2", start=(900.0, 1000.0, 100.0), areas=[strip("B1", 5000.0, 5500.0, 1000.0)],
                          max_turn_rate_rad_s=math.radians(36.0), safety_radius_m=25.0)
    a1, a2 = Agent(v1, p1), Agent(v2, p2)
    return World([a1, a2], key_targets=[D1], obstacles=[tower], wire=True), a1, a2, tower


def test_a_vehicle_with_no_safe_orbit_is_unable_and_one_with_a_smaller_keep_out_measures_the_target() -> None:
    world, a1, a2, tower = _pair()
    world.run(1500.0, until="measured_key_target")
    unable = [e for e in world.events if e.kind == "unable" and e.id == "D1"]
    assert unable and unable[0].vehicle == "U1" and unable[0].data["reason"] == "obstructed"
    assert "inserted" not in world.kinds("U1", "D1")
    assert "measured_key_target" in world.kinds("U2", "D1")
    assert _orbit_clearance(a2, "D1", [tower]) >= a2.vehicle.safety_radius_m + 6.0
    assert "unmeasurable" not in world.kinds("U1", "D1")


def test_a_target_no_vehicle_of_the_fleet_can_orbit_safely_is_unmeasurable_and_kept_off_the_market() -> None:
    tower = Obstacle("T1", (D1.position_m[0] + 60.0, D1.position_m[1], 0.0), 30.0, 300.0)
    v, plan = east_vehicle(sensing_range_m=180.0)
    mate = make_vehicle("U2", (0.0, 500.0, 100.0), sensing_range_m=180.0)  # the same airframe
    agent = Agent(v, plan)
    agent.know_fleet([Peer(v, plan), Peer(mate, None)])
    world = World([agent], key_targets=[D1], obstacles=[tower])
    world.run(2000.0)
    found = next(e for e in world.events if e.kind == "found_key_target")
    gone = [e for e in world.events if e.kind == "unmeasurable"]
    assert gone and gone[0].data["reason"] == "obstructed" and gone[0].t_s - found.t_s <= 1.0
    assert "D1" not in agent.auction.known_tasks()
    assert agent.done and "D1" not in agent.plan.point_tasks
    # with safe orbits off the same vehicle flies its nominal orbit into the tower's keep-out
    blind = Agent(v, plan, params=AgentParams(safe_orbits=False))
    blind.know_fleet([Peer(v, plan), Peer(mate, None)])
    world = World([blind], key_targets=[D1], obstacles=[tower])
    world.run(600.0, until="inserted")
    assert _orbit_clearance(blind, "D1", [tower]) < v.safety_radius_m


def test_bids_next_to_towers_are_the_ones_valued_afresh_with_the_safe_orbit_of_each_legs_altitude() -> None:
    """The agent's cached insertion costs (legs ahead once per plan, the leg being flown from the pose)
    equal value_insertion on the remaining plan with safe orbits at every step, on legs at two
    altitudes; where the orbit had to move its price is not the nominal orbit's."""
    from common.messages import TaskInfo
    from common.orbits import OrbitParams, safe_orbit
    from common.valuation import remaining_plan, value_insertion

    areas = [strip("A1", 2000.0, 2500.0, 0.0), strip("A2", 2500.0, 2000.0, 400.0, z=130.0),
             strip("A3", 200.0, 700.0, 900.0)]
    v, plan = east_vehicle(areas=areas)
    agent = Agent(v, plan, params=AgentParams(valuation_refresh_s=1e-6))
    towers = [Obstacle("T5", (1500.0 + 140.0, 700.0, 0.0), 30.0, 300.0),
              Obstacle("T6", (400.0, 300.0 - 125.0, 0.0), 20.0, 300.0)]
    world = World([agent])
    for i, t in enumerate(towers):
        report = ObstacleReport("U9", i + 1, 0.0, t.id, t.center_m, t.radius_m, t.height_m, 0.0)
        world.inbox["U1"].append(report)
    infos = [TaskInfo("D5", (1500.0, 700.0, 0.0), frozenset({"rgb"}), 100.0, 40.0, "U9", 0.0),
             TaskInfo("D6", (400.0, 300.0, 0.0), frozenset({"rgb"}), 100.0, 40.0, "U9", 0.0)]
    cp = agent.params.correction_params
    params = OrbitParams(margin_m=cp.margin_m, tight_turn_margin_m=cp.tight_turn_margin_m,
                         tight_turn_radii=cp.tight_turn_radii)
    world.step()
    assert set(agent.known_obstacles) == {"T5", "T6"}
    moved = 0
    fresh: dict[tuple[str, float], object] = {}
    for _ in range(400):
        rem = remaining_plan(agent.plan, v, agent.progress, exact_pose=False)
        for info in infos:
            def at(z: float, info: TaskInfo = info):  # type: ignore[no-untyped-def]
                key = (info.task_id, z)
                if key not in fresh:
                    fresh[key] = safe_orbit(info.position_m, info.survey_radius_m, info.survey_time_s, v,
                                            towers, z, params)
                return fresh[key]
            want = value_insertion(rem, v, info, agent.flown_s, agent._vparams, orbit_at=at)
            got = agent.valuation(info)
            assert got.leg_index == want.leg_index and got.reason == want.reason
            assert got.value_s == pytest.approx(want.value_s, rel=1e-9)
            nominal = value_insertion(rem, v, info, agent.flown_s, agent._vparams)
            if got.able and nominal.able:  # the moved orbit's detour, not the nominal one's
                moved += abs(got.extra_s - nominal.extra_s) > 1.0
        world.step()
        if agent.done:
            break
    assert moved > 10


def test_a_detour_leaves_the_plan_after_a_key_targets_orbit_never_inside_it() -> None:
    """The correction's detour round a conflict on the leg after an orbit starts where the orbit ends
    (a detour that left inside it cut the survey short: the target went unmeasured); a ring survey's
    orbit, optional, may still be cut."""
    from common.plan import insert_point_task
    from companion.correction import Corrector

    v, plan = east_vehicle()
    plan = insert_point_task(plan, v, "D1", D1.position_m, D1.survey_radius_m, D1.survey_time_s,
                             plan.navigation_legs()[0])
    (k,) = plan.task_lines("D1")
    a, b = float(plan.cumulative_m[k]), float(plan.cumulative_m[k + 1])
    corrector = Corrector(v)
    inside, conflict = 0.5 * (a + b), b + 150.0
    assert corrector._leave_after_orbits(plan, inside, conflict) == b
    assert corrector._leave_after_orbits(plan, b + 10.0, conflict) == b + 10.0  # after it: as asked
    assert corrector._leave_after_orbits(plan, a - 50.0, 0.5 * (a + b)) == a - 50.0  # conflict on it
    corrector.optional_tasks = frozenset({"D1"})
    assert corrector._leave_after_orbits(plan, inside, conflict) == inside


def test_an_orbits_tight_turn_margin_is_the_one_the_correction_reads_on_it() -> None:
    """keep_clearance_m holds what companion.correction.tight_turn_extra_m reads on a laid orbit of the
    same radius (within the extra clearance), so the correction leaves a safe orbit alone."""
    from common.orbits import OrbitParams, keep_clearance_m
    from common.plan import insert_point_task
    from companion.correction import CorrectionParams, tight_turn_extra_m

    v = make_vehicle("U2", (0.0, 0.0, 100.0), max_turn_rate_rad_s=math.radians(36.0), safety_radius_m=25.0)
    p, cp = OrbitParams(), CorrectionParams()
    base = v.safety_radius_m + p.margin_m + p.extra_clearance_m
    _, plan = east_vehicle("U2", max_turn_rate_rad_s=math.radians(36.0), safety_radius_m=25.0)
    for factor in (1.0, 1.03, 1.06, 1.1, 1.5):
        r = factor * v.turn_radius_m
        laid = insert_point_task(plan, v, "D1", (1000.0, 300.0, 0.0), r, 60.0, plan.navigation_legs()[0])
        (k,) = laid.task_lines("D1")
        a, b = float(laid.cumulative_m[k]), float(laid.cumulative_m[k + 1])
        read = tight_turn_extra_m(laid, np.linspace(a + 30.0, b - 30.0, 50), v.turn_radius_m, cp).max()
        kept = float(keep_clearance_m(r, v, p)) - base
        assert read - p.extra_clearance_m <= kept <= read + 0.5, (factor, read, kept)
