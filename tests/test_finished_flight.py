"""A finished vehicle's flights are corrected like its mission (companion/agent.py ``_correct_away``,
docs/safety.md "After the mission"), and a relaunch waits for a clear way out
(``companion.correction.departure_conflict``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.agent_io import Command, FollowPath, Observations, OwnState, ReturnHome, SeenObstacle
from common.messages import PlanLeg, PlanSummary, VehicleState
from common.plan import build_vehicle_plan
from common.safety import NeighbourTrack, ObstacleSet
from common.types import Obstacle, Vehicle
from companion.agent import Agent, AgentParams
from companion.correction import (
    CorrectionParams,
    Corrector,
    departure_conflict,
    flight_plan,
    loiter_line,
    loiter_track,
)
from sitl_mock.sim_flight import FleetFlight

SPEED = 18.0


def make_vehicle(vid: str, start: tuple[float, float, float], heading: float = 0.0) -> Vehicle:
    return Vehicle(
        id=vid, start_m=start, start_heading_rad=heading, speed_m_s=SPEED,
        max_turn_rate_rad_s=math.radians(12.0), max_pitch_rate_rad_s=math.radians(8.0),
        pitch_min_rad=math.radians(-15.0), pitch_max_rad=math.radians(20.0), sensing_range_m=400.0,
        comm_range_m=5000.0, safety_radius_m=60.0, swath_width_m=180.0, sensors=frozenset({"rgb"}),
        endurance_s=5400.0,
    )


LOITER_S = 4.0  # the vehicle loiters this long past its start pose (as at launch) before it is told anything


def _loitering(v: Vehicle) -> FleetFlight:
    flight = FleetFlight([v], frozenset(), dt_s=0.5)
    for k in range(int(LOITER_S / 0.5)):
        flight.step(0.5, 0.5 * (k + 1))
    return flight


def _own(flight: FleetFlight, t: float) -> OwnState:
    x, y, z, hd, pitch = (float(c) for c in flight.state[0])
    return OwnState(t, (x, y, z), hd, pitch, SPEED)


def _tower_on_the_flight_home(v: Vehicle) -> Obstacle:
    """A thin tower standing on the loop a fixed wing flies back to its home from past its start pose."""
    agent = Agent(v, build_vehicle_plan(v, []), params=AgentParams(correction=False))
    _, sent = agent.step(LOITER_S, Observations(_own(_loitering(v), LOITER_S)), [])
    legs = next(m for m in sent if isinstance(m, PlanSummary)).legs
    pts = np.array([leg.position_m for leg in legs])
    far = pts[int(np.argmax(np.linalg.norm(pts[:, :2] - np.array(v.start_m[:2]), axis=1)))]
    return Obstacle("O1", (float(far[0]), float(far[1]), 0.0), 15.0, 200.0)


def _fly_home(correction: bool) -> tuple[float, bool, list[Command]]:
    """The vehicle, its plan empty, turns back to land at home past a tower it sees: the smallest
    clearance flown, whether it landed at home, and the commands."""
    v = make_vehicle("U1", (0.0, 0.0, 100.0))
    tower = _tower_on_the_flight_home(v)
    seen = (SeenObstacle(tower.id, tower.center_m, tower.radius_m, tower.height_m),)
    agent = Agent(v, build_vehicle_plan(v, []), params=AgentParams(correction=correction))
    flight = _loitering(v)
    obs = ObstacleSet.of([tower])
    t, low = LOITER_S, math.inf
    commands: list[Command] = []
    while flight.is_airborne(0) and t < 600.0:
        if abs(t - round(t)) < 1e-9:  # the agent steps every second
            cmds, _ = agent.step(t, Observations(_own(flight, t), obstacles=seen), [])
            for c in cmds:
                commands.append(c)
                if isinstance(c, FollowPath):
                    flight.follow(0, flight.build_path(0, c.lines, c.revision))
                elif isinstance(c, ReturnHome):
                    flight.return_home(0)
        t += 0.5
        flight.step(0.5, t)
        if flight.is_airborne(0):
            low = min(low, float(obs.clearance(flight.state[:1, :3]).min()))
    home = math.dist(flight.state[0, :2], v.start_m[:2]) < 1.0 and not flight.is_airborne(0)
    return low, home, commands


def test_a_finished_vehicle_flying_home_goes_round_a_tower_on_its_way_and_lands() -> None:
    low_blind, home_blind, _ = _fly_home(correction=False)
    assert low_blind < 60.0  # the autopilot's return alone flies through the tower's keep-out
    low, home, commands = _fly_home(correction=True)
    assert low >= 60.0  # the corrected flight home keeps R^s
    assert home  # ... and still ends landed at home
    assert any(isinstance(c, FollowPath) and c.revision > 0 for c in commands)


def test_a_corrected_flight_home_is_what_the_vehicle_broadcasts() -> None:
    v = make_vehicle("U1", (0.0, 0.0, 100.0))
    tower = _tower_on_the_flight_home(v)
    seen = (SeenObstacle(tower.id, tower.center_m, tower.radius_m, tower.height_m),)
    agent = Agent(v, build_vehicle_plan(v, []))
    cmds, sent = agent.step(LOITER_S, Observations(_own(_loitering(v), LOITER_S), obstacles=seen), [])
    path = next(c for c in cmds if isinstance(c, FollowPath) and c.revision > 0)
    summary = [m for m in sent if isinstance(m, PlanSummary)][-1]
    pts = np.vstack([ln.points() for ln in path.lines])
    legs = np.array([leg.position_m for leg in summary.legs])
    # every broadcast point lies on the path flown (not on the autopilot's own way home)
    d = np.min(np.linalg.norm(legs[:, None, :] - pts[None, :, :], axis=2), axis=1)
    assert float(d.max()) < 5.0
    assert summary.legs[-1].position_m == pytest.approx(v.start_m, abs=0.01)


def test_flight_plan_is_one_navigation_line_ending_exactly_at_home() -> None:
    home = (0.0, 0.0, 100.0)
    pts = [(300.0, 0.0, 100.0), (150.0, 40.0, 100.0), (3.0, 1.0, 100.0)]
    plan = flight_plan("U1", pts, SPEED, home)
    assert plan is not None and len(plan.lines) == 1 and plan.lines[0].kind == "navigation"
    assert plan.lines[0].start_m == pytest.approx(pts[0]) and plan.end_m == pytest.approx(home)
    assert plan.speed_m_s == SPEED
    assert flight_plan("U1", [home], SPEED, home) is None  # already there: nothing to fly
    # the correction judges it like any plan: a tower on it is a conflict the detour goes round
    v = make_vehicle("U1", (300.0, 0.0, 100.0), heading=math.pi)
    tower = Obstacle("O1", (150.0, 40.0, 0.0), 10.0, 200.0)
    out = Corrector(v).step(0.0, OwnState(0.0, pts[0], math.pi, 0.0, SPEED), plan, plan.normalise(
        plan.progress_at(0.0)), [tower], {}, {})
    assert out.plan is not None
    flown = np.vstack([ln.points() for ln in out.plan.lines])
    assert float(ObstacleSet.of([tower]).clearance(flown).min()) >= 60.0


def test_a_loiter_track_is_the_circle_the_vehicle_is_measured_turning_on() -> None:
    """``loiter_track``: turning right at 6 deg/s at 18 m/s it is the right-hand circle of 172 m
    through where it is; turning at less than half the rate of the default circle, the left-hand
    circle of the default radius; hovering, where it is."""
    here, h = (100.0, 200.0, 90.0), 0.3
    rate = -math.radians(6.0)
    ts, ps = loiter_track(here, h, SPEED, 110.0, 50.0, 120.0, rate)
    r = SPEED / abs(rate)
    centre = np.array([here[0] + r * math.sin(h), here[1] - r * math.cos(h)])  # abeam to the right
    assert np.allclose(np.hypot(*(ps[:, :2] - centre).T), r, atol=1e-6)
    assert ts[0] == 50.0 and ts[-1] == pytest.approx(170.0, abs=1e-6) and np.allclose(ps[:, 2], 90.0)
    step = np.diff(ps[:, :2], axis=0)[0]
    assert math.atan2(step[1], step[0]) == pytest.approx(h, abs=0.05)  # it leaves along its heading
    _, ps = loiter_track(here, h, SPEED, 110.0, 50.0, 120.0, 0.2 * SPEED / 110.0)
    left = np.array([here[0] - 110.0 * math.sin(h), here[1] + 110.0 * math.cos(h)])
    assert np.allclose(np.hypot(*(ps[:, :2] - left).T), 110.0, atol=1e-6)
    ts, ps = loiter_track(here, h, 0.2, 110.0, 50.0, 120.0)
    assert np.allclose(ps, [here, here]) and list(ts) == [50.0, 170.0]


def test_a_hold_flown_as_a_path_is_corrected_round_a_tower_on_its_circle() -> None:
    """A courier's hold (``loiter_line``) is a plan like any other: a tower sensed on the circle gets
    a correction that keeps R^s from it."""
    v = make_vehicle("U1", (0.0, 0.0, 100.0))
    line = loiter_line(v.start_m, 0.0, 1.15 * v.turn_radius_m, 3000.0)
    from common.plan import VehiclePlan

    plan = VehiclePlan("U1", (line,), SPEED)
    top = (0.0, 2.0 * 1.15 * v.turn_radius_m, 0.0)  # the far side of the circle
    tower = Obstacle("O1", top, 10.0, 200.0)
    own = OwnState(0.0, v.start_m, 0.0, 0.0, SPEED)
    out = Corrector(v).step(0.0, own, plan, plan.normalise(plan.progress_at(0.0)), [tower], {}, {})
    assert out.plan is not None
    flown = np.vstack([ln.points() for ln in out.plan.lines])
    assert float(ObstacleSet.of([tower]).clearance(flown).min()) >= 60.0


def _neighbour_crossing(now: float, at: tuple[float, float, float], velocity: tuple[float, float, float]
                        ) -> tuple[dict[str, VehicleState], dict[str, PlanSummary]]:
    st = VehicleState("U1", 1, now, now, at, velocity, math.atan2(velocity[1], velocity[0]), 0.0,
                      safety_radius_m=60.0, airborne=True)
    legs = tuple(PlanLeg(tuple(float(a + v * k) for a, v in zip(at, velocity, strict=True)),  # type: ignore[arg-type]
                         now + k, "navigation", None) for k in range(0, 61, 5))
    plan = PlanSummary("U1", 2, now, 0, (), legs, 60.0, 0.0)
    return {"U1": st}, {"U1": plan}


def test_departure_conflict_names_a_neighbour_crossing_the_way_out_and_clears_once_it_has_passed() -> None:
    v = make_vehicle("U2", (0.0, 0.0, 100.0))
    plan = build_vehicle_plan(v, [])
    out = flight_plan("U2", [(0.0, 0.0, 100.0), (600.0, 0.0, 100.0)], SPEED)
    assert out is not None and plan is not None
    # a neighbour 300 m off, flying at 20 m/s across the first 600 m of the way out, reaching it in ~10 s
    states, plans = _neighbour_crossing(0.0, (200.0, -300.0, 100.0), (0.0, 20.0, 0.0))
    hit = departure_conflict(v, out, 0.0, states, plans)
    assert hit is not None and hit[0] == "U1" and 0.0 <= hit[1] <= CorrectionParams().departure_check_s
    # the same neighbour 40 s later, 500 m beyond the line: the way out is clear
    states, plans = _neighbour_crossing(40.0, (200.0, 500.0, 100.0), (0.0, 20.0, 0.0))
    assert departure_conflict(v, out, 40.0, states, plans) is None
    # a neighbour on the ground does not hold anyone
    states, plans = _neighbour_crossing(0.0, (200.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert departure_conflict(v, out, 0.0, states, plans) is None
    track = NeighbourTrack.from_legs("U1", plans["U1"].legs)
    assert track.points_m[0][2] == 0.0


def test_a_vehicle_sent_off_again_leaves_its_start_pose_on_its_start_heading() -> None:
    """A corrected flight home may arrive on any heading (home is a place); sent out again, the
    simulated vehicle takes off from its start pose as it started, along the heading its relaunch plan
    leaves on, not along the heading it landed on."""
    v = make_vehicle("U1", (0.0, 0.0, 100.0), heading=math.radians(-70.0))
    flight = FleetFlight([v], frozenset(), dt_s=0.5)
    home_in = flight_plan("U1", [(300.0, 0.0, 100.0), (150.0, 10.0, 100.0)], SPEED, v.start_m)
    assert home_in is not None
    flight.state[0] = [300.0, 0.0, 100.0, math.pi, 0.0]
    flight.follow(0, flight.build_path(0, home_in.lines, 1))
    t = 0.0
    while flight.is_airborne(0) and t < 120.0:
        t += 0.5
        flight.step(0.5, t)
    assert not flight.is_airborne(0)  # it landed at the end of the path home, heading west
    out = build_vehicle_plan(v, [])
    flight.follow(0, flight.build_path(0, out.lines, 2))
    assert float(flight.state[0, 3]) == pytest.approx(math.radians(-70.0))
    assert tuple(flight.state[0, :3]) == pytest.approx(v.start_m)
