"""Evidence that a member is lost (docs/agent.md "Losing a member"): a vehicle falls silent where it
should be heard. A peer whose plan this vehicle never heard is known only by its last state, which
says where it was: a flying peer may be anywhere within what it can have flown since, so its
silence is evidence only while all of that is within radio reach."""

from __future__ import annotations

from collections.abc import Callable

from test_agent import SPEED, make_vehicle, strip

from common.agent_io import Observations, OwnState
from common.messages import VehicleState
from common.plan import build_vehicle_plan
from companion.agent import Agent
from companion.fleet import Peer

REACH_M = 1000.0


def _listener() -> Agent:
    """U2 knows U1 by its pre-plan only (no plan broadcast ever reached it)."""
    u1 = make_vehicle("U1", (2000.0, 0.0, 100.0), comm_range_m=REACH_M)
    u2 = make_vehicle("U2", (0.0, 0.0, 100.0), comm_range_m=REACH_M)
    p1 = build_vehicle_plan(u1, [strip("A1", 2100.0, 3000.0, 0.0)])
    p2 = build_vehicle_plan(u2, [strip("A2", 100.0, 900.0, 300.0)])
    agent = Agent(u2, p2)
    agent.know_fleet([Peer(u1, p1), Peer(u2, p2)])
    return agent


def _fly(agent: Agent, heard: VehicleState, x_of_t: Callable[[float], float], until_s: float) -> list[str]:
    """U2 hears ``heard`` once at t = 100 s, then nothing from U1 while it flies x = ``x_of_t(t)``;
    the peers it declares lost (``member_lost``)."""
    lost: list[str] = []
    t = 99.0
    while t <= until_s:
        x = x_of_t(t)
        inbox = [heard] if t == 100.0 else []
        agent.step(t, Observations(OwnState(t, (x, 0.0, 100.0), 0.0, 0.0, SPEED)), inbox)
        lost += [e.id for e in agent.pop_events() if e.kind == "member_lost"]
        t += 1.0
    return lost


def _state(x_m: float, airborne: bool | None = True) -> VehicleState:
    return VehicleState("U1", 1, 100.0, 100.0, (x_m, 0.0, 100.0), (SPEED, 0.0, 0.0), 0.0, 0.0,
                        airborne=airborne)


def test_a_flying_peer_heard_once_at_the_edge_of_reach_is_not_lost_when_this_vehicle_flies_there() -> None:
    # U1 was heard 950 m off, flying; U2 then flies towards where it was, to 450 m of it. U1 may have
    # flown on out of reach (as fast as U2 closes in, and more): its silence proves nothing
    agent = _listener()
    assert _fly(agent, _state(950.0), lambda t: max(0.0, 5.0 * (t - 100.0)), 200.0) == []
    assert "U1" not in agent.lost_peers


def test_a_peer_that_falls_silent_where_it_cannot_have_left_reach_is_lost() -> None:
    # heard 100 m off: for ~44 s it cannot have left U2's reach, and it says nothing for 60 s
    agent = _listener()
    assert _fly(agent, _state(100.0), lambda t: 0.0, 200.0) == ["U1"]
    # a landed peer does not move: heard once 950 m off and silent while U2 is within reach of it
    agent = _listener()
    assert _fly(agent, _state(950.0, airborne=False), lambda t: max(0.0, 5.0 * (t - 100.0)), 200.0) == ["U1"]
