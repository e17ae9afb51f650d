"""Ring surveys (companion.rings): an orbit round an obstacle that detours left unmapped, traded like a
key target and flown only by a vehicle with spare time."""

from __future__ import annotations

import math

import numpy as np
import pytest
from msgspec.structs import replace
from test_correction import fixed_wing, fly, multirotor, strip, world

from common.agent_io import SeenObstacle
from common.coverage import polygon_distance_m
from common.messages import PlanSummary, TaskAnnouncement, TaskInfo, decode, encode
from common.plan import insert_point_task
from common.types import Area
from common.valuation import Bid
from companion.agent import Agent, AgentParams
from companion.correction import CorrectionParams, rejoin_candidates
from companion.fleet import Peer
from companion.rings import (
    RingParams,
    over_deadline,
    own_view,
    ring_area_id,
    ring_needed,
    ring_reach_m,
    ring_share,
    ring_task,
)

SQUARE = ((0.0, 0.0), (400.0, 0.0), (400.0, 400.0), (0.0, 400.0))
AREA = Area("A1", SQUARE, 110.0, frozenset({"rgb"}))
TOWER = SeenObstacle("O1", (200.0, 200.0, 0.0), 20.0, 180.0)


def _ring() -> TaskInfo:
    info = ring_task(AREA, TOWER, fixed_wing("U1", (0.0, 0.0, 100.0), 0.0), 12.0, RingParams())
    assert info is not None
    return info


def test_a_ring_round_a_tower_in_an_area_is_an_optional_task_at_the_areas_altitude_and_sensors() -> None:
    info = _ring()
    assert info.task_id == "ring-A1-O1"
    assert info.position_m == (200.0, 200.0, 110.0)
    assert info.sensors == frozenset({"rgb"})
    assert info.optional and info.keep_clear_m == 20.0 and info.survey_laps == 1.0
    assert info.survey_radius_m == pytest.approx(20.0 + 60.0 + RingParams().clearance_m)
    # it travels over the mesh like a key target, the extensions included
    msg = TaskAnnouncement("U1", 1, 12.0, info)
    assert decode(encode(msg)) == msg


def test_no_ring_for_an_obstacle_whose_ring_swath_would_not_reach_the_area() -> None:
    v = fixed_wing("U1", (0.0, 0.0, 100.0), 0.0)  # orbit max(90, turn radius 95.5) m, swath 100 m
    near = SeenObstacle("O2", (400.0 + 120.0, 200.0, 0.0), 20.0, 180.0)
    far = SeenObstacle("O3", (400.0 + 200.0, 200.0, 0.0), 20.0, 180.0)
    assert ring_task(AREA, near, v, 0.0, RingParams()) is not None
    assert ring_task(AREA, far, v, 0.0, RingParams()) is None
    assert polygon_distance_m(SQUARE, (200.0, 200.0)) == 0.0
    assert polygon_distance_m(SQUARE, (520.0, 200.0)) == pytest.approx(120.0)
    assert polygon_distance_m(SQUARE, (403.0, 404.0)) == pytest.approx(5.0)


def test_each_vehicle_orbits_at_its_own_safety_radius_for_one_full_lap() -> None:
    info = _ring()
    fw = fixed_wing("U1", (0.0, 0.0, 100.0), 0.0)
    mr = multirotor("U2", (0.0, 0.0, 100.0), 0.0)
    fw_view = own_view(info, fw, fw.speed_m_s, 10.0)
    mr_view = own_view(info, mr, mr.speed_m_s, 10.0)
    assert mr_view.survey_radius_m == pytest.approx(20.0 + 30.0 + 10.0)  # nearer the tower: maps more
    assert fw_view.survey_radius_m == pytest.approx(20.0 + 60.0 + 10.0)
    # one lap of the radius flown: the multirotor's own, the fixed wing's turn radius (larger than 90 m)
    assert mr_view.survey_time_s == pytest.approx(2 * math.pi * 60.0 / mr.speed_m_s)
    assert fw_view.survey_time_s == pytest.approx(2 * math.pi * max(90.0, fw.turn_radius_m) / fw.speed_m_s)
    key = TaskInfo("K1", (0.0, 0.0, 100.0), frozenset({"rgb"}), 50.0, 30.0, "U1", 0.0)
    assert own_view(key, mr, mr.speed_m_s, 10.0) is key  # a key target is flown as told


def test_an_optional_task_is_worth_nothing_to_a_vehicle_that_would_finish_after_the_fleet() -> None:
    info = _ring()
    bid = Bid(1250.0, 3, 40.0, 1210.0)
    assert over_deadline(info, bid, 1300.0) is bid
    late = over_deadline(info, bid, 1240.0)
    assert not late.able and late.reason == "deadline"
    key = TaskInfo("K1", (0.0, 0.0, 100.0), frozenset({"rgb"}), 50.0, 30.0, "U1", 0.0)
    assert over_deadline(key, bid, 1240.0) is bid  # key targets must be measured whatever it costs


def test_the_agent_bids_for_a_ring_only_within_the_fleets_expected_finish() -> None:
    v = fixed_wing("U1", (0.0, -600.0, 110.0), 90.0)
    sc, plan = world([v], {"U1": [strip("A1", 100.0, 300.0, 100.0, 110.0)]}, [AREA])
    vp = plan.vehicles["U1"]
    agent = Agent(v, vp, params=AgentParams())
    info = _ring()
    assert not agent.valuation(info).able  # alone, its own planned finish is the fleet's
    assert agent.valuation(info).reason == "deadline"
    agent._fleet_finish_s = vp.flight_time_s + 500.0  # a peer plans to fly 500 s longer
    bid = agent.valuation(info)
    assert bid.able and bid.total_s <= agent.deadline_s()
    assert agent.valuation(info).extra_s >= 2 * math.pi * v.turn_radius_m / v.speed_m_s  # a lap at least


def test_the_deadline_slack_is_on_the_preplan_alone_not_on_what_neighbours_announce() -> None:
    # with the slack on announced times too, a ring one vehicle flew on the slack raised its announced
    # finish, and so every other vehicle's deadline, ring after ring
    v = fixed_wing("U1", (0.0, -600.0, 110.0), 90.0)
    _, plan = world([v], {"U1": [strip("A1", 100.0, 300.0, 100.0, 110.0)]}, [AREA])
    vp = plan.vehicles["U1"]
    agent = Agent(v, vp, params=AgentParams(rings=RingParams(deadline_slack=0.05)))
    assert agent.deadline_s() == pytest.approx(1.05 * vp.flight_time_s)
    late = 1.2 * vp.flight_time_s
    agent.neighbour_plans["U2"] = PlanSummary("U2", 1, 0.0, 0, ("A2",), (), late - 100.0, 100.0)
    assert agent.deadline_s() == pytest.approx(late)  # the fleet finishes then anyway; no slack on it
    agent.neighbour_plans["U2"] = PlanSummary("U2", 2, 0.0, 0, ("A2",), (), 1.01 * vp.flight_time_s, 0.0)
    assert agent.deadline_s() == pytest.approx(1.05 * vp.flight_time_s)


def test_a_ring_found_worth_flying_stays_so_when_the_neighbour_it_was_won_from_drops_it() -> None:
    """A neighbour's announced finish counts the ring it holds. Winning the ring from it lowers that
    finish, and with it this vehicle's deadline: without a latch the ring was then over the deadline,
    handed back, and the two traded it every few seconds (safety-s87)."""
    v = fixed_wing("U1", (0.0, -600.0, 110.0), 90.0)
    _, plan = world([v], {"U1": [strip("A1", 100.0, 300.0, 100.0, 110.0)]}, [AREA])
    vp = plan.vehicles["U1"]
    agent = Agent(v, vp, params=AgentParams())
    info = _ring()
    holding = vp.flight_time_s + 500.0  # the neighbour's finish with the ring
    agent.neighbour_plans["U2"] = PlanSummary("U2", 1, 0.0, 0, ("A2",), (), holding - 100.0, 100.0)
    bid = agent.valuation(info)
    assert bid.able and bid.total_s <= holding
    # it hands the ring over: its announced finish drops below this vehicle's finish with the ring
    agent.neighbour_plans["U2"] = PlanSummary("U2", 2, 0.0, 0, ("A2",), (), vp.flight_time_s, 0.0)
    assert agent.deadline_s() < bid.total_s  # the fleet's expected finish as such has dropped ...
    assert agent.valuation(info).able  # ... but the ring stays worth this vehicle's time
    assert agent.deadline_s(info.task_id) == pytest.approx(holding)
    # another ring, never found worth flying, is judged by the deadline as it is
    other = replace(info, task_id="ring-A1-O9")
    assert agent.valuation(other).reason == "deadline"


def test_a_rejoin_whose_unsafe_stretch_runs_into_an_orbit_does_not_send_the_vehicle_home() -> None:
    """A neighbour's track over the in-leg and the orbit of a point task: the re-join candidate is the
    orbit's start (the vehicle holds off until it is safe: a key target must be measured), and for an
    optional orbit (a ring) the plan past it as well; never the plan's end at once (which skipped
    every later area)."""
    v = fixed_wing("U1", (0.0, 0.0, 120.0), 0.0)
    layouts = {"U1": [strip("A1", 1000.0, 1600.0, 0.0, 120.0), strip("A2", 3000.0, 3600.0, 0.0, 120.0)]}
    areas = [Area("A1", ((1000, -50), (1600, -50), (1600, 50), (1000, 50)), 120.0, frozenset({"rgb"})),
             Area("A2", ((3000, -50), (3600, -50), (3600, 50), (3000, 50)), 120.0, frozenset({"rgb"}))]
    _, plan = world([v], layouts, areas)
    vp = plan.vehicles["U1"]
    leg = next(k for k, ln in enumerate(vp.lines) if ln.kind == "navigation" and k > 0)
    with_orbit = insert_point_task(vp, v, "K1", (2300.0, 300.0, 120.0), 100.0, 40.0, leg)
    (orbit,) = with_orbit.task_lines("K1")
    cum = with_orbit.cumulative_m
    unsafe_end = float(cum[orbit]) + 0.5 * with_orbit.lines[orbit].length_m  # inside the orbit
    key = rejoin_candidates(with_orbit, orbit - 1, unsafe_end, CorrectionParams())
    assert key == [pytest.approx(float(cum[orbit]))]  # a key target's orbit start, and only that
    cands = rejoin_candidates(with_orbit, orbit - 1, unsafe_end, CorrectionParams(), skippable={"K1"})
    assert cands[0] == pytest.approx(float(cum[orbit]))  # the orbit's start first
    # then points past it, A2's mapping line among them, before home
    a2 = next(k for k, ln in enumerate(with_orbit.lines) if ln.task == "A2" and ln.kind == "mapping")
    assert float(cum[orbit + 1]) <= cands[1] < cands[-1] < with_orbit.length_m
    assert any(float(cum[a2]) <= c < float(cum[a2 + 1]) for c in cands)
    assert np.all(np.diff(cands) > 0)


def test_rings_map_what_the_detours_left_in_an_experiment_scenario_flown_by_the_nearest_mappers() -> None:
    """safety-s17 of the experiment: the detours round towers in A5 and A10 leave them 0.94 and 0.91
    mapped; with ring surveys the smallest area coverage rises to 0.96 (when written), every ring flown
    by a vehicle that carries its area's sensor and whose ring maps within ``reach_tolerance_m`` of the
    nearest any capable vehicle's does (the multirotors, not the fixed wing that found A10's). The
    rings these areas need are flown past the fleet's expected finish: the mission is longer (1327 s
    -> 1510 s when written), bounded by what the rings cost."""
    from experiments.sim_safety import SafetyConfig, safety_scenario

    sc, plan = safety_scenario(SafetyConfig(), 17)
    cp = CorrectionParams(neighbour_safety_radius_m=max(v.safety_radius_m for v in sc.vehicles))
    off, on_ = (fly(sc, plan, correction_params=cp, seed=17,
                    rings=RingParams(enabled=on, needed_past_deadline=on))[1]
                for on in (False, True))
    assert off["safety_violations"] == on_["safety_violations"] == 0
    rings = [e for e in on_["events"] if e["kind"] == "surveyed_ring"]
    assert not [e for e in off["events"] if e["kind"] == "surveyed_ring"]
    assert len(rings) >= 2
    vehicles = {v.id: v for v in sc.vehicles}
    areas = {a.id: a for a in sc.areas}
    rp = RingParams()
    found = {e["id"]: e for e in on_["events"] if e["kind"] == "found_ring"}
    for e in rings:
        area = areas[e["id"].split("-")[1]]
        assert area.mappable_by(vehicles[e["vehicle"]]), e
        ob = next(o for o in sc.obstacles if o.id == found[e["id"]]["obstacle"])
        task = replace(_ring(), keep_clear_m=ob.radius_m)
        reach = {v.id: ring_reach_m(task, v, rp.clearance_m) for v in sc.vehicles if area.mappable_by(v)}
        assert reach[e["vehicle"]] <= min(reach.values()) + rp.reach_tolerance_m, e
    assert on_["coverage_min"] >= off["coverage_min"] + 0.03
    # no area pays much for another's ring (the ring's flight changes who meets whom later: A1 0.990 ->
    # 0.975 now, through a different detour)
    assert all(on_["areas"][a]["coverage"] >= off["areas"][a]["coverage"] - 0.02 for a in areas)
    assert on_["makespan_s"] <= off["makespan_s"] * 1.2


def test_a_won_ring_is_flown_at_its_areas_altitude_not_the_transit_one() -> None:
    """The swath maps an area only at its altitude (SCENARIO.md): the orbit of a ring is laid there,
    whatever the altitude of the leg it is inserted into (a key target's orbit keeps the leg's)."""
    v = fixed_wing("U1", (0.0, -600.0, 150.0), 90.0)
    far_area = Area("A2", ((-50, 1900), (50, 1900), (50, 2100), (-50, 2100)), 150.0, frozenset({"rgb"}))
    _, plan = world([v], {"U1": [strip("A2", 0.0, 200.0, 2000.0, 150.0)]}, [far_area, AREA])
    agent = Agent(v, plan.vehicles["U1"], params=AgentParams())
    agent._fleet_finish_s = plan.vehicles["U1"].flight_time_s + 900.0
    info = _ring()
    assert agent._insert(info)
    (k,) = agent.plan.task_lines(info.task_id)
    orbit = agent.plan.lines[k]
    assert orbit.start_m[2] == pytest.approx(AREA.altitude_m)
    assert math.hypot(orbit.start_m[0] - 200.0, orbit.start_m[1] - 200.0) == pytest.approx(
        max(20.0 + 60.0 + RingParams().clearance_m, v.turn_radius_m), abs=0.5)


def test_a_ring_is_started_for_the_vehicles_area_nearest_the_obstacle() -> None:
    """A detour on the leg into one area can cut the end of the area before it: the event names the
    area the conflict was on, the ring goes to the vehicle's area the obstacle stands in."""
    v = fixed_wing("U1", (0.0, -600.0, 110.0), 90.0)
    far = Area("A2", ((1900, 1900), (2100, 1900), (2100, 2100), (1900, 2100)), 110.0, frozenset({"rgb"}))
    _, plan = world([v], {"U1": [strip("A1", 100.0, 300.0, 100.0, 110.0),
                                 strip("A2", 1950.0, 2050.0, 2000.0, 110.0)]}, [AREA, far])
    agent = Agent(v, plan.vehicles["U1"], params=AgentParams())
    agent.know_areas([AREA, far])
    agent.known_obstacles = {TOWER.id: TOWER}
    agent._start_ring(TOWER.id, 120.0, "A2")
    assert agent.auction.known_tasks() == ["ring-A1-O1"]
    agent._start_ring(TOWER.id, 10.0, "A1")  # too little left unmapped: nothing more
    assert agent.auction.known_tasks() == ["ring-A1-O1"]


BIG = Area("A-big", ((-1800.0, -1800.0), (2200.0, -1800.0), (2200.0, 2200.0), (-1800.0, 2200.0)), 110.0,
           frozenset({"rgb"}))


def test_a_ring_is_needed_when_the_ground_beside_its_obstacle_is_more_than_an_areas_allowance() -> None:
    """An area counts as mapped at 0.97 of its reachable ground: a tower whose ring disc holds more than
    3 % of the area (the 400 m square: 16 %) needs its ring flown whatever it costs; the same tower in a
    4 km square (0.2 %) does not, and neither does a key target."""
    info = _ring()
    assert ring_share(info, AREA) == pytest.approx(math.pi * 90.0**2 / 400.0**2, rel=0.01)
    assert ring_needed(info, AREA)
    big = replace(info, task_id="ring-A-big-O1")
    assert ring_share(big, BIG) < 0.03 and not ring_needed(big, BIG)
    assert not ring_needed(info, None)
    key = TaskInfo("K1", (200.0, 200.0, 110.0), frozenset({"rgb"}), 90.0, 30.0, "U1", 0.0)
    assert not ring_needed(key, AREA)
    # the ring's area is read from its id, the longest area id that prefixes it
    assert ring_area_id("ring-A-big-O1", ["A", "A-big"]) == "A-big"
    assert ring_area_id("ring-A1-O1", ["A1", "A10"]) == "A1"
    assert ring_area_id("ring-A9-O1", ["A1"]) is None


def test_a_needed_ring_is_bid_for_past_the_fleets_expected_finish_an_optional_one_is_not() -> None:
    v = fixed_wing("U1", (0.0, -600.0, 110.0), 90.0)
    _, plan = world([v], {"U1": [strip("A1", 100.0, 300.0, 100.0, 110.0)]}, [AREA, BIG])
    agent = Agent(v, plan.vehicles["U1"], params=AgentParams(rings=RingParams(needed_past_deadline=True)))
    agent.know_areas([AREA, BIG])
    needed = _ring()
    bid = agent.valuation(needed)
    assert bid.able and bid.total_s > agent.deadline_s()  # past the deadline, and worth it
    minor = replace(needed, task_id="ring-A-big-O1")
    assert agent.valuation(minor).reason == "deadline"
    off = Agent(v, plan.vehicles["U1"], params=AgentParams(rings=RingParams(needed_past_deadline=False)))
    off.know_areas([AREA, BIG])
    assert off.valuation(needed).reason == "deadline"


def test_a_ring_is_left_to_a_peer_in_reach_whose_ring_maps_nearer_the_obstacle() -> None:
    """A fixed wing's ring is at least its turn radius (95 m, swath from 45 m of the axis); a
    multirotor's at 20 + 30 + 10 m (swath from 30 m). While such a multirotor is in radio reach, not
    lost and not seen unable to fly the ring, the fixed wing bids +inf (reason ``reach``), so the ring
    goes to the airframe that maps the ground beside the tower, and so it does for ``reach_wait_s`` after
    the ring was found while the market carries it to that peer; otherwise it bids as before."""
    fw = fixed_wing("U1", (0.0, -600.0, 110.0), 90.0)
    mr = multirotor("U2", (0.0, -700.0, 110.0), 90.0)
    _, plan = world([fw, mr], {"U1": [strip("A1", 100.0, 300.0, 100.0, 110.0)]}, [AREA])
    agent = Agent(fw, plan.vehicles["U1"], params=AgentParams(rings=RingParams(needed_past_deadline=True)))
    agent.know_areas([AREA])
    agent.know_fleet([Peer(fw, plan.vehicles["U1"]), Peer(mr, plan.vehicles["U2"])])
    info = _ring()
    rp = RingParams()
    near, far = (ring_reach_m(info, v, rp.clearance_m) for v in (mr, fw))
    assert near < far - rp.reach_tolerance_m
    wait = rp.reach_wait_s
    assert agent.valuation(info).reason == "reach"  # U2 out of reach, the ring just found: U2's to fly
    agent._now = info.discovered_at_s + wait + 1.0
    assert agent.valuation(info).able  # U2 still not heard long after: this vehicle flies it
    agent._heard_at["U2"] = agent._now
    bid = agent.valuation(info)
    assert not bid.able and bid.reason == "reach"
    agent.auction._unable.setdefault(info.task_id, set()).add("U2")  # U2 said it cannot
    assert agent.valuation(info).able
    agent.auction._unable.clear()
    agent.lost_peers["U2"] = agent._now
    assert agent.valuation(info).able
    # the multirotor itself, with the fixed wing in reach, bids
    other = Agent(mr, plan.vehicles["U2"], params=AgentParams(rings=RingParams(needed_past_deadline=True)))
    other.know_areas([AREA])
    other.know_fleet([Peer(fw, plan.vehicles["U1"]), Peer(mr, plan.vehicles["U2"])])
    other._heard_at["U1"] = other._now
    assert other.valuation(info).reason != "reach"


def test_a_ring_a_correction_re_joins_past_is_inserted_again_not_a_plan_error() -> None:
    """A re-join may skip a ring's orbit (it is optional), leaving the ring held with no orbit in the
    plan: the agent flies it again later if it still fits before the fleet's finish (as a key target's
    skipped orbit), or gives it back with the valuation's reason; never a plan error, which would send
    it round the market from one vehicle's plan error to the next."""
    import dataclasses

    from common.plan import remove_point_task
    v = fixed_wing("U1", (0.0, -600.0, 110.0), 90.0)
    _, plan = world([v], {"U1": [strip("A1", 100.0, 300.0, 100.0, 110.0)]}, [AREA])
    agent = Agent(v, plan.vehicles["U1"], params=AgentParams())
    agent._fleet_finish_s = plan.vehicles["U1"].flight_time_s + 900.0
    info = _ring()
    agent.auction.on_discover(info, 0.0)
    assert agent._insert(info)
    rid = info.task_id
    cut = remove_point_task(agent.plan, v, rid, agent.progress)
    # the re-join's plan: the ring still named (on the leg that led to it), its orbit gone
    lines = list(cut.lines)
    k = next(i for i, ln in enumerate(lines) if ln.kind == "navigation" and i > 0)
    lines[k] = dataclasses.replace(lines[k], task=rid)
    agent._fly(dataclasses.replace(cut, lines=tuple(lines), point_tasks=cut.point_tasks | {rid}), None)
    kinds = [e.kind for e in agent.pop_events() if e.id == rid]
    assert "orbit_skipped" in kinds and "plan_error" not in kinds
    assert len(agent.plan.task_lines(rid)) == 1  # laid again
    agent._execute()
    assert "plan_error" not in [e.kind for e in agent.pop_events()]
