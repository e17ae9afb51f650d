"""One command path: the simulator flies every agent through an in-memory AutopilotLink
(companion.memory_link) and a vehicle-side autopilot (sitl_mock.sim_autopilot), as the companion flies
through MAVLink; the flight model flies nothing that did not reach the autopilot."""

from __future__ import annotations

import math
from collections.abc import Sequence

import pytest

from common.agent_io import Command, FollowPath, Hold, Observations, ReturnHome, Setpoint
from common.lines import Line
from common.messages import Msg, VehicleState
from common.plan import Plan
from common.scenario import parse_scenario_yaml
from common.types import Scenario, Vehicle
from companion.agent import Agent, AgentParams
from companion.memory_link import MemoryAutopilotLink
from companion.service import CompanionService, ServiceConfig
from experiments.runs import preplan
from mavlink_io.clock import ManualClock
from sitl_mock.fleetsim import FleetSim, SimParams
from sitl_mock.report import build_report
from sitl_mock.sim_autopilot import SimAutopilot
from sitl_mock.sim_flight import HOME, FleetFlight

SMALL = """
version: 1
name: small-2x3
seed: 3
region: {width: 2000, height: 1400}
vehicles:
  - {id: U1, airframe: fixed-wing-a, start: [150, 150, 120, 45]}
  - {id: U2, airframe: multirotor-a, start: [300, 120, 100, 30]}
areas:
  - {id: A1, polygon: [[300, 400], [800, 400], [800, 800], [300, 800]], altitude: 120, sensors: [rgb]}
  - {id: A2, polygon: [[1100, 350], [1600, 350], [1600, 700], [1100, 700]], altitude: 120, sensors: [rgb]}
key_targets:
  - {id: D1, position: [950, 600, 0], sensors: [rgb], survey_radius: 100, survey_time: 40}
"""


@pytest.fixture(scope="module")
def small() -> tuple[Scenario, Plan]:
    sc = parse_scenario_yaml(SMALL)
    plan, _ = preplan(sc, generations=15)
    return sc, plan


class Recording:
    """The real agent, with every command it gives recorded."""

    def __init__(self, vehicle: Vehicle, plan: object, valuation: str, fleet: str) -> None:
        self.inner = Agent(vehicle, plan, fleet=fleet, params=AgentParams(valuation=valuation))  # type: ignore[arg-type]
        self.commands: list[Command] = []

    def __getattr__(self, name: str) -> object:
        return getattr(self.inner, name)

    def step(self, now: float, observations: Observations, inbox: Sequence[Msg]
             ) -> tuple[list[Command], list[Msg]]:
        commands, outbox = self.inner.step(now, observations, inbox)
        self.commands.extend(commands)
        return commands, outbox


def test_every_path_the_vehicles_fly_is_a_mission_their_autopilot_received(
        small: tuple[Scenario, Plan]) -> None:
    sc, plan = small
    sim = FleetSim(sc, plan, agent_factory=Recording)  # type: ignore[arg-type]
    flown_while_following = 0
    while sim.step():
        for i, path in enumerate(sim.flight.paths):
            if path is not None:
                assert path is sim.autopilots[i].mission  # nothing else is flown
                flown_while_following += 1
    res = sim.result()
    assert flown_while_following > 0.5 * len(res.log.t_s)
    for i, vid in enumerate(sim.ids):
        agent = sim.agents[i]
        received = sim.autopilots[i].received
        link = sim.links[i]
        paths = [c for c in agent.commands if isinstance(c, FollowPath)]  # type: ignore[attr-defined]
        flown = [e for e in res.events if e["vehicle"] == vid and e["kind"] == "command"
                 and e["id"] == "FollowPath"]
        # every path the agent gave went into the link; each one flown was uploaded, then made current
        assert link.stats["FollowPath"] == len(paths) >= 1
        assert received["mission_uploads"] == received["set_current"] == len(flown) >= 1


def test_a_muted_link_leaves_every_vehicle_loitering_at_its_start(small: tuple[Scenario, Plan],
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """The agents' commands reach the vehicles only through the link: with one that drops them the
    pre-plan is never flown (a simulator that bypassed the link would still map the areas)."""
    sc, plan = small
    monkeypatch.setattr(MemoryAutopilotLink, "apply", lambda self, commands: None)
    monkeypatch.setattr(MemoryAutopilotLink, "start", lambda self, lines: None)
    rep = build_report(FleetSim(sc, plan, params=SimParams(time_cap_s=300.0)).run())
    assert all(a["coverage"] < 0.05 for a in rep["areas"].values())
    assert all(v["mapping_s"] == 0.0 for v in rep["vehicles"].values())


# ---- the link and the vehicle's autopilot, one vehicle -----------------------------------------------
def _one(sc: Scenario, *, upload_s: float = 0.0, allow_relaunch: bool = True
         ) -> tuple[FleetFlight, SimAutopilot, MemoryAutopilotLink, ManualClock]:
    v = sc.vehicles[0]
    flight = FleetFlight([v], frozenset(a.id for a in sc.areas), dt_s=0.5)
    ap = SimAutopilot(flight, 0)
    clock = ManualClock(0.0)
    link = MemoryAutopilotLink(v, ap, clock, upload_s=upload_s, allow_relaunch=allow_relaunch)
    return flight, ap, link, clock


def _fly(flight: FleetFlight, link: MemoryAutopilotLink, clock: ManualClock, seconds: float) -> None:
    for _ in range(round(seconds / 0.5)):
        link.poll()
        flight.step(0.5, clock.now() + 0.5)
        clock.advance(0.5)


def _east(v: Vehicle, x0: float, lengths: Sequence[float], task: str | None = None) -> tuple[Line, ...]:
    """Straight lines one after the other, eastwards from ``(x0, start y)`` at the start's altitude."""
    y, z = v.start_m[1], v.start_m[2]
    out, x = [], x0
    for n in lengths:
        out.append(Line("mapping" if task else "navigation", task, (x, y, z), (x + n, y, z), 0.0, 0.0))
        x += n
    return tuple(out)


def test_the_pre_plan_is_not_uploaded_again_and_a_newer_path_supersedes_a_waiting_one(
        small: tuple[Scenario, Plan]) -> None:
    sc, plan = small
    flight, ap, link, clock = _one(sc, upload_s=5.0)
    pre = plan.vehicles["U1"].lines
    link.start(pre)
    link.apply([FollowPath(pre, 0)])  # the agent's first step: the pre-plan, already on board
    link.poll()
    assert ap.received["mission_uploads"] == 1 and not link.busy
    v = sc.vehicles[0]
    p1, p2, p3 = (FollowPath(_east(v, v.start_m[0], [400.0 + k]), k + 1) for k in range(3))
    link.apply([p1])
    link.poll()  # p1's upload starts
    link.apply([p2])
    link.apply([p3])  # p2 was still waiting: superseded
    _fly(flight, link, clock, 12.0)
    assert link.stats["paths_superseded"] == 1
    assert ap.received["mission_uploads"] == 3  # the pre-plan, p1, p3
    assert link.path_revision == 3 and flight.paths[0] is ap.mission
    assert ap.mission is not None and ap.mission.revision == 3


def test_after_a_slow_upload_the_vehicle_flies_on_from_the_line_it_has_reached(
        small: tuple[Scenario, Plan]) -> None:
    sc, _ = small
    v = sc.vehicles[0]  # a fixed wing: it cannot stop while the upload runs
    for reached in (0, 2):
        flight, ap, link, clock = _one(sc)
        flight.state[0, 3] = 0.0  # heading east
        link.apply([FollowPath(_east(v, v.start_m[0], [4000.0]), 1)])
        _fly(flight, link, clock, 1.0)
        x0 = float(flight.positions[0][0])
        # the agent lays the new path from where the vehicle is: five 300 m lines straight ahead; the
        # upload takes as long as flying to the middle of line ``reached``
        link.upload_s = (300.0 * reached + 150.0) / v.speed_m_s
        link.apply([FollowPath(_east(v, x0, [300.0] * 5), 2)])
        _fly(flight, link, clock, link.upload_s + 0.5)
        assert link.path_revision == 2 and flight.paths[0] is ap.mission
        assert ap.current_line == reached
        assert link.stats["relocated"] == (reached > 0)
        # it flies on from where it is, not back to the path's start
        assert flight.s[0] >= 300.0 * reached + 100.0


def test_modes_setpoints_and_the_return(small: tuple[Scenario, Plan]) -> None:
    sc, _ = small
    v = sc.vehicles[0]
    flight, ap, link, clock = _one(sc)
    link.apply([FollowPath(_east(v, v.start_m[0], [800.0]), 1)])
    _fly(flight, link, clock, 5.0)
    assert ap.flight_mode == "AUTO.MISSION"
    target = (v.start_m[0] + 300.0, v.start_m[1] + 600.0, v.start_m[2])
    link.apply([Setpoint(target)])
    _fly(flight, link, clock, 60.0)
    assert ap.flight_mode == "OFFBOARD" and ap.received["setpoints"] == 1
    assert flight.paths[0] is None and math.dist(flight.positions[0][:2], target[:2]) < 2.0 * v.turn_radius_m
    link.apply([Hold()])
    link.poll()
    assert ap.flight_mode == "AUTO.LOITER"
    link.apply([ReturnHome()])
    _fly(flight, link, clock, 200.0)
    assert ap.flight_mode == "AUTO.RTL" and flight.activity[0] == HOME
    assert [name for name, _ in link.pop_applied()] == ["FollowPath", "Setpoint", "Hold", "ReturnHome"]
    link.apply([Hold(), ReturnHome()])  # landed: nothing to hold or return from
    link.poll()
    assert link.pop_applied() == []


@pytest.mark.parametrize("allow", [True, False])
def test_a_path_for_a_landed_vehicle_relaunches_it_only_if_allowed(small: tuple[Scenario, Plan],
                                                                   allow: bool) -> None:
    sc, _ = small
    v = sc.vehicles[0]
    flight, ap, link, clock = _one(sc, allow_relaunch=allow)
    link.apply([FollowPath(_east(v, v.start_m[0], [300.0]), 1), ReturnHome()])
    _fly(flight, link, clock, 200.0)
    assert flight.activity[0] == HOME
    link.apply([FollowPath(_east(v, v.start_m[0], [500.0]), 2)])
    _fly(flight, link, clock, 5.0)
    assert link.path_revision == 2
    assert ap.airborne is allow
    assert link.stats["launches" if allow else "relaunch_refused"] == 1


# ---- the live service on a simulated clock --------------------------------------------------------------
class _KeyedBus:
    def __init__(self) -> None:
        self.published: list[tuple[str, Msg]] = []

    def publish(self, key: str, msg: Msg) -> None:
        self.published.append((key, msg))

    def drain_keyed(self) -> list[tuple[str, Msg]]:
        return []


def test_the_service_runs_the_agent_on_the_clock_it_is_given(small: tuple[Scenario, Plan]) -> None:
    """The live service over the in-memory link on a manual clock: fleet time is the clock's (not the
    wall's), and the agent's pre-plan reaches the vehicle's autopilot through the link."""
    sc, plan = small
    flight, ap, link, clock = _one(sc)
    clock.set(5000.0)
    agent = Agent(sc.vehicles[0], plan.vehicles["U1"], fleet="t")
    bus = _KeyedBus()
    svc = CompanionService(agent, link, bus, ServiceConfig(vehicle_id="U1", fleet="t"), clock=clock)
    for _ in range(20):
        svc.cycle(svc.now())
        _fly(flight, link, clock, 1.0)
    assert svc.stats["steps"] == 20 and clock.now() == 5020.0
    assert ap.received["mission_uploads"] == 1 and flight.paths[0] is ap.mission
    assert ap.mission is not None and ap.mission.revision == 0
    states = [m for _, m in bus.published if isinstance(m, VehicleState)]
    assert states and all(5000.0 <= m.t_s <= 5020.0 for m in states)
