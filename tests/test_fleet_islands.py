"""Radio islands (companion/fleet.py): the designated sweeper and the courier, on the agent and in the
simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_agent import make_vehicle, strip

from common.agent_io import FollowPath, Observations, OwnState, SeenKeyTarget
from common.messages import Claim, ClaimRecord, PlanLeg, PlanSummary, TaskInfo, VehicleState
from common.plan import Plan, VehiclePlan, build_vehicle_plan
from common.scenario import parse_scenario_yaml
from common.types import Scenario, Vehicle
from companion.agent import Agent, AgentParams
from companion.fleet import Peer, Sweep, designated_sweeper, rendezvous_point
from experiments.runs import preplan
from sitl_mock.fleetsim import FleetSim
from sitl_mock.report import build_report

# ---- pure parts -------------------------------------------------------------------------------------


def test_a_sweep_knows_when_its_area_lines_first_pass_a_point() -> None:
    v = make_vehicle("U1", (-100.0, 0.0, 100.0))
    plan = build_vehicle_plan(v, [strip("A1", 0.0, 1000.0, 0.0)])
    sweep = Sweep.of(plan)
    t = sweep.first_pass_s((500.0, 80.0, 0.0), 150.0)  # 128 m from the line
    assert t is not None
    # reach 150 m: within it from x = 500 - sqrt(150^2 - 128^2) ~ 422 m along the line
    start = float(plan.cumulative_m[[k for k, ln in enumerate(plan.lines) if ln.kind == "mapping"][0]])
    assert t * v.speed_m_s == pytest.approx(start + 500.0 - math.sqrt(150.0**2 - 80.0**2 - 100.0**2), abs=1.0)
    assert sweep.first_pass_s((500.0, 200.0, 0.0), 150.0) is None  # 224 m away
    assert Sweep.of(None).first_pass_s((0.0, 0.0, 0.0), 1e6) is None
    # navigation lines do not count: the start leg passes (-100, 0) but no area line does
    assert sweep.first_pass_s((-100.0, 0.0, 100.0), 20.0) is None


def test_the_designated_sweeper_is_the_first_able_vehicle_to_pass() -> None:
    u1 = make_vehicle("U1", (-1100.0, 0.0, 100.0))
    u2 = make_vehicle("U2", (300.0, 150.0, 100.0))
    u3 = make_vehicle("U3", (300.0, -150.0, 100.0), sensors=frozenset({"thermal"}))
    sweeps = {
        "U1": Sweep.of(build_vehicle_plan(u1, [strip("A1", -1000.0, 1000.0, 0.0)])),
        "U2": Sweep.of(build_vehicle_plan(u2, [strip("A2", 400.0, 1400.0, 150.0)])),
        "U3": Sweep.of(build_vehicle_plan(u3, [strip("A3", 450.0, 1400.0, -50.0)])),
    }
    vehicles = {"U1": u1, "U2": u2, "U3": u3}
    rgb = SeenKeyTarget("D1", (500.0, 75.0, 0.0), frozenset({"rgb"}), 100.0, 40.0)
    thermal = SeenKeyTarget("D2", (500.0, 75.0, 0.0), frozenset({"thermal"}), 100.0, 40.0)
    assert designated_sweeper(rgb, rgb.position_m, vehicles, sweeps, 0.7) == "U2"  # U1 passes later
    assert designated_sweeper(thermal, thermal.position_m, vehicles, sweeps, 0.7) == "U3"  # the only able
    far = SeenKeyTarget("D3", (500.0, 900.0, 0.0), frozenset({"rgb"}), 100.0, 40.0)
    assert designated_sweeper(far, far.position_m, vehicles, sweeps, 0.7) is None


def test_the_rendezvous_is_at_radio_reach_of_the_peer_home() -> None:
    p = rendezvous_point((0.0, 0.0, 100.0), (3000.0, 4000.0, 120.0), 800.0, 110.0)
    assert p is not None
    assert math.dist(p[:2], (3000.0, 4000.0)) == pytest.approx(800.0)
    assert p[0] / p[1] == pytest.approx(0.75) and p[2] == 110.0
    assert rendezvous_point((2900.0, 4000.0, 100.0), (3000.0, 4000.0, 120.0), 800.0, 110.0) is None


# ---- the agent --------------------------------------------------------------------------------------
def _pair() -> tuple[Agent, Agent]:
    u1 = make_vehicle("U1", (-1100.0, 0.0, 100.0))
    u2 = make_vehicle("U2", (300.0, 150.0, 100.0))
    p1 = build_vehicle_plan(u1, [strip("A1", -1000.0, 1000.0, 0.0)])
    p2 = build_vehicle_plan(u2, [strip("A2", 400.0, 1400.0, 150.0)])
    a1, a2 = Agent(u1, p1), Agent(u2, p2)
    peers = [Peer(u1, p1), Peer(u2, p2)]
    a1.know_fleet(peers)
    a2.know_fleet(peers)
    return a1, a2


D1 = SeenKeyTarget("D1", (500.0, 75.0, 0.0), frozenset({"rgb"}), 100.0, 40.0)


def _see(agent: Agent, t: float, inbox: list | None = None) -> list:
    own = OwnState(t, (500.0, 0.0, 100.0), 0.0, 0.0, 18.0)
    _, out = agent.step(t, Observations(own, key_targets=(D1,)), inbox or [])
    return out


def test_a_finder_out_of_reach_leaves_the_target_to_its_designated_sweeper() -> None:
    a1, _ = _pair()
    _see(a1, 100.0)
    assert a1.deferred == {"D1": "U2"}
    assert "D1" not in a1.auction.known_tasks()  # not announced, not claimed: U2 will measure it
    assert a1.plan.point_tasks == frozenset()


def test_a_finder_in_reach_of_the_sweeper_announces_it_to_the_market() -> None:
    a1, _ = _pair()
    heard = VehicleState("U2", 1, 99.0, 99.0, (700.0, 150.0, 100.0), (18.0, 0.0, 0.0), 0.0, 0.0)
    _see(a1, 100.0, [heard])
    assert a1.deferred == {}
    assert "D1" in a1.auction.known_tasks()


def test_the_designated_sweeper_takes_what_it_finds_and_the_rule_can_be_turned_off() -> None:
    _, a2 = _pair()
    _see(a2, 10.0)
    assert a2.deferred == {} and "D1" in a2.auction.known_tasks()
    a1, _ = _pair()
    a1.params = AgentParams(defer_to_sweeper=False)
    _see(a1, 100.0)
    assert a1.deferred == {} and "D1" in a1.auction.known_tasks()


def test_a_transit_sweep_counts_the_legs_between_tasks_but_not_the_way_home() -> None:
    u2 = make_vehicle("U2", (300.0, 150.0, 100.0))
    plan = build_vehicle_plan(u2, [strip("A2", 400.0, 1400.0, 150.0), strip("A3", 3400.0, 4400.0, 150.0)])
    between = (2400.0, 150.0, 0.0)  # under the leg A2 -> A3, 1000 m from either area's lines
    assert Sweep.of(plan).first_pass_s(between, 175.0) is None
    t = Sweep.of(plan, transit=True).first_pass_s(between, 175.0)
    assert t is not None and 2400.0 - 300.0 - 175.0 < t * u2.speed_m_s < 2400.0 - 300.0  # straight from 300
    one = build_vehicle_plan(make_vehicle("U2", (300.0, -600.0, 100.0)), [strip("A2", 400.0, 1400.0, 150.0)])
    home_leg = one.lines[-1]
    assert home_leg.kind == "navigation" and home_leg.task is None
    pts = home_leg.points()
    mid = tuple(float(c) for c in pts[len(pts) // 2])
    assert Sweep.of(one, transit=True).first_pass_s(mid, 1.0) is None  # the way home is laid again in flight
    assert Sweep.of(one, transit=True).first_pass_s(tuple(float(c) for c in one.lines[0].points()[1]), 1.0)


def _transit_pair(params: AgentParams | None = None) -> tuple[Agent, Agent]:
    """U2 flies from A2 to A3 over (2400, 150) early in its pre-plan; U1's area lines pass nowhere near."""
    u1 = make_vehicle("U1", (-1100.0, 0.0, 100.0), comm_range_m=800.0)
    u2 = make_vehicle("U2", (300.0, 150.0, 100.0), comm_range_m=800.0)
    p1 = build_vehicle_plan(u1, [strip("A1", -1000.0, 1000.0, 0.0)])
    p2 = build_vehicle_plan(u2, [strip("A2", 400.0, 1400.0, 150.0), strip("A3", 3400.0, 4400.0, 150.0)])
    a1, a2 = Agent(u1, p1, params=params), Agent(u2, p2, params=params)
    peers = [Peer(u1, p1), Peer(u2, p2)]
    a1.know_fleet(peers)
    a2.know_fleet(peers)
    return a1, a2


D5 = SeenKeyTarget("D5", (2400.0, 150.0, 0.0), frozenset({"rgb"}), 100.0, 40.0)


def _see_d5(agent: Agent, t: float, inbox: list | None = None) -> list:
    own = OwnState(t, (2400.0, -100.0, 100.0), 0.0, 0.0, 18.0)
    _, out = agent.step(t, Observations(own, key_targets=(D5,)), inbox or [])
    return out


def test_a_target_under_a_peers_earlier_transit_leg_is_left_to_that_peer() -> None:
    """The peer out of reach passed over it on its way between two areas long before, found it then and
    measured it: announcing it again would have it measured twice."""
    a1, _ = _transit_pair()
    _see_d5(a1, 900.0)
    assert a1.deferred == {"D5": "U2"}
    assert "D5" not in a1.auction.known_tasks() and a1.plan.point_tasks == frozenset()
    a1, _ = _transit_pair(AgentParams(sweep_transit=False))
    _see_d5(a1, 900.0)
    assert a1.deferred == {} and "D5" in a1.auction.known_tasks()
    a1, _ = _transit_pair()
    _see_d5(a1, 60.0)  # U2 passes it ~107 s into its pre-plan: not there yet, the market decides
    assert a1.deferred == {} and "D5" in a1.auction.known_tasks()


def _u2_heard(t: float) -> VehicleState:
    return VehicleState("U2", 1, t, t, (2000.0, 150.0, 100.0), (18.0, 0.0, 0.0), 0.0, 0.0)


def _u2_plan(t: float, rev: int, x0: float) -> PlanSummary:
    """U2's remaining plan as it broadcasts it: along y = 150 from x0 to the end of A3."""
    legs = (PlanLeg((x0, 150.0, 100.0), t, "navigation", "A3"),
            PlanLeg((3400.0, 150.0, 100.0), t + (3400.0 - x0) / 18.0, "mapping", "A3"),
            PlanLeg((4400.0, 150.0, 100.0), t + (4400.0 - x0) / 18.0, "mapping", "A3"))
    return PlanSummary("U2", 1000 + rev, t, rev, ("A3",), legs, (4400.0 - x0) / 18.0, t)


def test_a_left_target_goes_on_the_market_once_its_sweeper_is_heard_past_it() -> None:
    """Heard again, the sweeper gossips a market without the target: while its plan still passes the
    target it will find it; once its plan no longer does (it flew past without finding it, or its way
    was laid elsewhere in flight) the finder announces it after all."""
    a1, _ = _transit_pair()
    _see_d5(a1, 900.0, [_u2_plan(100.0, 4, 3000.0)])  # an old plan, heard before it was out of reach
    assert a1.deferred == {"D5": "U2"}
    t = 901.0
    for _ in range(3 * round(a1.params.sweeper_heard_s)):
        _see_d5(a1, t, [_u2_heard(t)])  # heard, but no plan of it since: nothing says it flew past
        t += 1.0
    assert a1.deferred == {"D5": "U2"}
    for _ in range(3 * round(a1.params.sweeper_heard_s)):
        _see_d5(a1, t, [_u2_heard(t), _u2_plan(t, 5, 2000.0)])
        t += 1.0
    assert a1.deferred == {"D5": "U2"} and "D5" not in a1.auction.known_tasks()  # it is on its way there
    for _ in range(3):
        _see_d5(a1, t, [_u2_heard(t), _u2_plan(t, 6, 3000.0)])
        t += 1.0
    assert a1.deferred == {}
    assert "D5" in a1.auction.known_tasks()
    assert any(e.kind == "undeferred" and e.data.get("heard") == "U2" for e in a1.pop_events())


def test_a_left_target_the_sweepers_gossip_carries_stays_the_sweepers() -> None:
    a1, a2 = _transit_pair()
    _see_d5(a1, 900.0)
    own2 = OwnState(400.0, (2400.0, 150.0, 100.0), 0.0, 0.0, 18.0)
    _, out2 = a2.step(400.0, Observations(own2, key_targets=(D5,)), [])  # U2 found it on its way
    assert a2.deferred == {} and "D5" in a2.auction.known_tasks()
    _see_d5(a1, 901.0, [_u2_heard(901.0), *out2])
    assert a1.deferred == {}
    assert set(a1.auction.chains("D5")) == {"U2"}  # one chain, the sweeper's: nothing announced twice
    assert not any(e.kind == "undeferred" for e in a1.pop_events())


def test_agent_params_refuse_bad_island_knobs() -> None:
    with pytest.raises(ValueError, match="sweep_reach_frac"):
        AgentParams(sweep_reach_frac=0.0)
    with pytest.raises(ValueError, match="courier_wait_s"):
        AgentParams(courier_wait_s=-1.0)


# ---- the courier, in the simulator ------------------------------------------------------------------
ISLANDS = """
version: 1
name: two-islands
seed: 5
region: {width: 5000, height: 2000}
vehicles:
  - {id: U1, airframe: fixed-wing-b, start: [300, 300, 120, 0]}
  - {id: U2, airframe: multirotor-a, start: [4700, 1700, 100, 180]}
areas:
  - {id: A1, polygon: [[500, 500], [1100, 500], [1100, 1000], [500, 1000]], altitude: 120, sensors: [rgb]}
  - {id: A2, polygon: [[3900, 1000], [4400, 1000], [4400, 1400], [3900, 1400]], altitude: 100, sensors: [rgb]}
key_targets:
  - {id: D1, position: [800, 750, 0], sensors: [multispectral], survey_radius: 100, survey_time: 40}
"""


@pytest.fixture(scope="module")
def islands() -> tuple[Scenario, Plan]:
    sc = parse_scenario_yaml(ISLANDS)
    plan, _ = preplan(sc, generations=10)
    assert plan.vehicles["U1"].tasks == ("A1",) and plan.vehicles["U2"].tasks == ("A2",)
    return sc, plan


def _fly(sc: Scenario, plan: Plan, **params: object) -> tuple[dict, list[dict]]:
    def make(vehicle: Vehicle, vplan: VehiclePlan, valuation: str, fleet: str) -> Agent:
        prm = AgentParams(valuation=valuation, correction=False, **params)  # type: ignore[arg-type]
        return Agent(vehicle, vplan, fleet=fleet, params=prm)

    res = FleetSim(sc, plan, valuation="global", agent_factory=make).run()
    return build_report(res), res.events


def test_a_target_found_where_no_able_vehicle_can_hear_is_carried_to_one(
    islands: tuple[Scenario, Plan],
) -> None:
    sc, plan = islands
    far = math.dist(sc.vehicles[0].start_m[:2], sc.vehicles[1].start_m[:2])
    assert far > 2 * max(v.comm_range_m for v in sc.vehicles)  # two islands, as the test needs
    rep, events = _fly(sc, plan)
    assert rep["unmeasured_key_targets"] == 0 and rep["conflicts"] == 0
    assert rep["key_targets"]["D1"]["found_by"] == "U1"
    assert rep["key_targets"]["D1"]["measured_by_all"] == ["U2"]  # the only multispectral camera
    kinds = [(e["vehicle"], e["kind"]) for e in events if e["kind"].startswith("courier")]
    assert kinds == [("U1", "courier_out"), ("U1", "courier_back")]
    back = next(e for e in events if e["kind"] == "courier_back")
    assert back["handed_over"] is True
    assert all(rep["vehicles"][v]["home"] for v in ("U1", "U2"))  # both flew home afterwards


def test_without_the_courier_the_target_stays_unmeasured(islands: tuple[Scenario, Plan]) -> None:
    sc, plan = islands
    rep, events = _fly(sc, plan, courier=False)
    assert rep["unmeasured_key_targets"] == 1
    assert not any(e["kind"].startswith("courier") for e in events)
    assert np.isfinite(rep["makespan_s"])


# ---- a released task, and peers in reach that do not claim it ----------------------------------------
D9 = TaskInfo("D9", (600.0, 0.0, 0.0), frozenset({"rgb"}), 100.0, 40.0, "U1", 1.0)


def _released_at_home() -> Agent:
    """U1 (empty pre-plan, home at the origin) holds D9 and released it (a plan error); U3 (able) is in
    its radio reach, U2 (able) is home 4 km away, out of it."""
    u1 = make_vehicle("U1", (0.0, 0.0, 100.0), comm_range_m=1000.0)
    u2 = make_vehicle("U2", (4000.0, 0.0, 100.0), comm_range_m=1000.0)
    u3 = make_vehicle("U3", (300.0, 300.0, 100.0), comm_range_m=1000.0)
    p1 = build_vehicle_plan(u1, [])
    a1 = Agent(u1, p1)
    a1.know_fleet([Peer(u1, p1), Peer(u2, build_vehicle_plan(u2, [strip("A2", 4100.0, 4600.0, 0.0)])),
                   Peer(u3, build_vehicle_plan(u3, [strip("A3", 400.0, 900.0, 300.0)]))])
    a1.step(0.0, Observations(OwnState(0.0, (0.0, 0.0, 100.0), 0.0, 0.0, 0.0, airborne=False)), [])
    assert a1.finished
    a1.auction.on_discover(D9, 1.0)
    assert a1._release("D9", "plan_error")
    return a1


def _at_home(agent: Agent, t: float, inbox: list) -> list:
    home = OwnState(t, (0.0, 0.0, 100.0), 0.0, 0.0, 0.0, airborne=False)
    cmds, _ = agent.step(t, Observations(home), inbox)
    return cmds


def _u3_heard(t: float) -> VehicleState:
    return VehicleState("U3", int(t) + 1, t, t, (300.0, 300.0, 100.0), (0.0, 0.0, 0.0), 0.0, 0.0)


def test_a_released_task_no_peer_in_reach_claims_is_carried_to_an_able_peer_out_of_reach() -> None:
    """The releasing vehicle stays its holder (at +inf) and only the holder can grant it: while the one
    able vehicle out of its reach never hears it, nobody flies it. A peer in reach that does not claim it
    cannot fly it either, so the courier does not wait for it."""
    a1 = _released_at_home()
    cmds: list = []
    for t in range(2, 30):
        cmds += _at_home(a1, float(t), [_u3_heard(float(t))])
    out = [e for e in a1.pop_events() if e.kind == "courier_out"]
    assert [(e.id, e.data["tasks"]) for e in out] == [("U2", ["D9"])]
    assert any(isinstance(c, FollowPath) for c in cmds)
    assert a1._bid(a1.auction.task("D9")) == math.inf  # it still does not bid for what it released


def test_no_courier_while_a_peer_in_reach_claims_the_released_task() -> None:
    a1 = _released_at_home()
    for t in range(2, 30):
        rec = a1.auction.record("D9")
        assert rec is not None
        claim = ClaimRecord("D9", rec.origin, rec.epoch, "U3", 500.0, float(t))
        _at_home(a1, float(t), [_u3_heard(float(t)), Claim("U3", 1000 + t, float(t), "U1", claim)])
        if a1.auction.holder("D9") == "U3":
            break
    assert a1.auction.holder("D9") == "U3"  # granted: the market handed it over
    assert not [e for e in a1.pop_events() if e.kind == "courier_out"]


def test_a_vehicle_landed_at_home_counts_only_its_flight_against_its_endurance() -> None:
    """Endurance drains in the air: a vehicle that landed after 100 s and waits at home bids for a task
    long after its endurance has passed in clock time, as long as the flight out and back fits."""
    u1 = make_vehicle("U1", (0.0, 0.0, 100.0), endurance_s=1500.0)
    a1 = Agent(u1, build_vehicle_plan(u1, []))
    for t in range(0, 100):
        a1.step(float(t), Observations(OwnState(float(t), (0.0, 0.0, 100.0), 0.0, 0.0, 18.0)), [])
    for t in (100.0, 2400.0):
        a1.step(t, Observations(OwnState(t, (0.0, 0.0, 100.0), 0.0, 0.0, 0.0, airborne=False)), [])
    assert a1.airborne_s == pytest.approx(100.0, abs=1.0) and a1.flown_s == 2400.0
    bid = a1.valuation(D9)
    assert bid.able and bid.value_s > 2400.0  # its mission time grows from now: the bid says so


# ---- the courier's hold at the rendezvous: flown as a path, broadcast, predicted -----------------------
def _courier_out(agent: Agent, t0: int = 2) -> tuple[float, FollowPath]:
    for t in range(t0, t0 + 28):
        cmds = _at_home(agent, float(t), [_u3_heard(float(t))])
        paths = [c for c in cmds if isinstance(c, FollowPath)]
        if paths:
            return float(t), paths[0]
    raise AssertionError("no courier flight")


def test_a_courier_holds_at_the_rendezvous_on_a_circle_it_broadcasts() -> None:
    """The courier's flight is its leg out and then its hold there, a left-hand circle of
    ``turn_radius_factor`` turn radii for its wait (``plan_horizon_s`` of it at a time): what it
    broadcasts while it waits is that circle, so a neighbour predicts it circling there, not running
    straight out of it."""
    from companion.correction import CorrectionParams, neighbour_tracks

    a1 = _released_at_home()
    t_out, cmd = _courier_out(a1)
    leg, hold = cmd.lines
    v = a1.vehicle
    r = a1.corrector.params.turn_radius_factor * v.turn_radius_m
    h = leg.end_heading_rad
    centre = np.array([leg.end_m[0] - r * math.sin(h), leg.end_m[1] + r * math.cos(h)])
    pts = hold.points()
    assert np.allclose(np.hypot(*(pts[:, :2] - centre).T), r, atol=1e-6)
    assert np.allclose(pts[0], leg.end_m) and hold.start_heading_rad == pytest.approx(h)
    wait_s = float(next(e for e in a1.pop_events() if e.kind == "courier_out").data["loiter_s"])  # type: ignore[arg-type]
    assert hold.length_m >= min(wait_s, a1.params.plan_horizon_s) * v.speed_m_s  # laid again when flown
    # flown out and a quarter of the way round the circle, the agent stepped along its path
    flight = VehiclePlan("U1", cmd.lines, v.speed_m_s)
    quarter = leg.length_m + 0.5 * math.pi * r
    states: dict[str, VehicleState] = {}
    plans: dict[str, PlanSummary] = {}
    for d in np.arange(0.0, quarter, 2.0 * v.speed_m_s):
        t = t_out + float(d) / v.speed_m_s
        p0, p1 = flight.points_at(np.array([float(d), float(d) + 1.0]))
        own = OwnState(t, (float(p0[0]), float(p0[1]), float(p0[2])),
                       math.atan2(p1[1] - p0[1], p1[0] - p0[0]), 0.0, v.speed_m_s)
        _, out = a1.step(t, Observations(own), [_u3_heard(t)])
        states |= {m.sender: m for m in out if isinstance(m, VehicleState)}
        plans |= {m.sender: m for m in out if isinstance(m, PlanSummary)}
    assert "U1" in states and "U1" in plans
    tracks = neighbour_tracks("U9", t, states, plans, 60.0, CorrectionParams()).all
    (track,) = tracks
    later = track.positions_at(np.array([t + 20.0, t + 60.0, t + 200.0]))
    assert np.allclose(np.hypot(*(later[:, :2] - centre).T), r, atol=2.0)  # still on the circle


def test_a_courier_whose_hold_is_flown_before_its_wait_ends_holds_again_from_where_it_is() -> None:
    a1 = _released_at_home()
    t_out, cmd = _courier_out(a1)
    _, hold = cmd.lines
    v = a1.vehicle
    end = hold.end_m
    t = t_out + (cmd.lines[0].length_m + hold.length_m) / v.speed_m_s - 5.0
    courier = a1._courier
    assert courier is not None
    a1._courier = type(courier)(courier.peer, t + 500.0, courier.tasks)  # the wait goes on past the hold
    a1._away.progress = a1._away.plan.progress_at(a1._away.plan.length_m)  # type: ignore[union-attr]
    own = OwnState(t, end, hold.end_heading_rad, 0.0, v.speed_m_s)
    cmds, _ = a1.step(t, Observations(own), [_u3_heard(t)])
    (again,) = [c for c in cmds if isinstance(c, FollowPath)]
    (line,) = again.lines
    assert np.allclose(line.start_m, end)
    assert line.length_m >= min(500.0, a1.params.plan_horizon_s) * v.speed_m_s


def test_a_courier_from_the_ground_waits_while_a_neighbour_is_in_its_way_out() -> None:
    """On the ground a vehicle cannot give way: a courier flight from home waits (``relaunch_held``)
    while a neighbour's predicted track crosses its first ``departure_check_s`` out, then goes."""
    a1 = _released_at_home()

    def u3_at(t: float, x: float, y: float) -> VehicleState:
        return VehicleState("U3", int(t) + 1, t, t, (x, y, 100.0), (0.0, 0.0, 0.0), 0.0, 0.0,
                            safety_radius_m=60.0, airborne=True)

    for t in range(2, 40):
        cmds = _at_home(a1, float(t), [u3_at(float(t), 150.0, 0.0)])  # hovering on its way out
        assert not any(isinstance(c, FollowPath) for c in cmds)
    events = a1.pop_events()
    assert [(e.kind, e.id) for e in events if e.kind in ("relaunch_held", "courier_out")] == [
        ("relaunch_held", "U3")]
    t_out, _ = _courier_out(a1, 40)  # U3 back at (300, 300): clear of the way out
    assert t_out <= 41.0
