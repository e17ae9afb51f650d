"""A lost member's newest plan copy relayed (docs/agent.md "Losing a member"): a vehicle forwards the
newest plan it holds of a peer silent to it to a neighbour in reach whose copy is older, as the peer sent
it; a survivor that takes the member's area over then lays only what that newest copy had left, not
the lines the member flew after the survivor's own older copy. (The copy's signature: test_security.)"""

from __future__ import annotations

from test_agent import make_vehicle, strip
from test_lost_evidence import A1

from common.agent_io import Observations, OwnState
from common.messages import Msg, PlanLeg, PlanRelay, PlanSummary, VehicleState
from common.plan import build_vehicle_plan
from companion.agent import Agent, AgentParams
from companion.fleet import Peer

U1_HOME = (-1000.0, 0.0, 100.0)
U1 = make_vehicle("U1", U1_HOME)
U1_PREPLAN = build_vehicle_plan(U1, [strip("A1", 1000.0, 1400.0, -110.0), strip("A1", 1400.0, 1000.0, 70.0)])


def _u1_plan(sent_s: float, first_flown: bool) -> PlanSummary:
    """U1's plan as sent at ``sent_s``: both of A1's lines ahead, or (``first_flown``) the second only."""
    legs = (PlanLeg((1000.0, -110.0, 100.0), 20.0, "navigation", "A1"),
            PlanLeg((1400.0, -110.0, 100.0), 40.0, "mapping", "A1"),
            PlanLeg((1400.0, 70.0, 100.0), 50.0, "maneuver", "A1"),
            PlanLeg((1000.0, 70.0, 100.0), 70.0, "mapping", "A1"),
            PlanLeg(U1_HOME, 110.0, "navigation", None))
    legs = legs[2:] if first_flown else legs
    return PlanSummary("U1", int(sent_s), sent_s, 5, ("A1",), legs, 110.0 - sent_s, sent_s)


def _agent(vid: str, home: tuple[float, float, float], **params: object) -> Agent:
    v = make_vehicle(vid, home)
    others = [make_vehicle(o, (3000.0 + 100.0 * k, 0.0, 100.0))
              for k, o in enumerate(("U2", "U3")) if o != vid]
    agent = Agent(v, build_vehicle_plan(v, []), params=AgentParams(**params))  # type: ignore[arg-type]
    agent.know_fleet([Peer(U1, U1_PREPLAN), Peer(v, agent.plan), *(Peer(o, build_vehicle_plan(o, []))
                                                                   for o in others)])
    agent.know_areas([A1])
    return agent


def _ground(agent: Agent, t: float, inbox: list[Msg]) -> list[Msg]:
    home = agent.vehicle.start_m
    _, out = agent.step(t, Observations(OwnState(t, home, 0.0, 0.0, 0.0, airborne=False)), inbox)
    return out


def _relays(u3_copies: tuple[str, ...] | None, u3_copies_s: tuple[float, ...] | None,
            u1_heard_until_s: float = 45.0, got_s: float = 1e9) -> list[tuple[float, PlanRelay]]:
    """U2 heard U1's plan of 45 s (and U1's state each second until ``u1_heard_until_s``); from 50 s
    U3 is in reach and says which plan copies it holds (from ``got_s`` on: U1's of 45 s). The relays
    U2 sends until 100 s."""
    agent = _agent("U2", (0.0, -2400.0, 100.0), relay_plans=True)
    plan = _u1_plan(45.0, True)
    out: list[tuple[float, PlanRelay]] = []
    for k in range(101):
        t = float(k)
        inbox: list[Msg] = []
        if k <= u1_heard_until_s:
            inbox.append(VehicleState("U1", 2 * k, t, t, (1200.0, 70.0, 100.0), (0.0, 0.0, 0.0), 0.0, 0.0))
        if k == 45:
            inbox.append(plan)
        if k >= 50:
            inbox += [VehicleState("U3", 2 * k, t, t, (0.0, -2000.0, 100.0), (0.0, 0.0, 0.0), 0.0, 0.0),
                      PlanSummary("U3", 2 * k + 1, t, 1, (), (), 0.0, 0.0,
                                  copies=u3_copies if t < got_s else ("U1",),
                                  copies_s=u3_copies_s if t < got_s else (45.0,))]
        out += [(t, m) for m in _ground(agent, t, inbox) if isinstance(m, PlanRelay)]
    assert all(r.plan == plan for _, r in out)  # as U1 sent it: its own words
    return out


def test_a_silent_members_newest_plan_is_relayed_once_to_a_neighbour_with_an_older_copy() -> None:
    # U1 silent to U2 from 51 s (contact_timeout_s): relayed once; U3's next plan says it has it
    assert [t for t, _ in _relays(("U1",), (2.0,), got_s=55.0)] == [51.0]
    # U3's table keeps saying its copy is older (the relay did not reach it): again every plan_period_s
    assert [t for t, _ in _relays(("U1",), (2.0,))] == [51.0, 61.0, 71.0, 81.0, 91.0]
    assert _relays(("U1",), (45.0,)) == []  # U3 has it
    assert [t for t, _ in _relays((), (), got_s=55.0)] == [51.0]  # U3 had none
    assert _relays(None, None) == []  # U3 does not take relays (says nothing of its copies)
    assert _relays(("U1",), (2.0,), u1_heard_until_s=100.0) == []  # U1 is heard: it speaks for itself


def _taker(relay: bool) -> list[tuple[str, int]]:
    """U3, landed, heard U1's plan at 2 s (both of A1's lines ahead); U2 relays U1's plan of 45 s (the
    first line flown). U1 is then found lost: the areas U3 takes over, with their lines."""
    agent = _agent("U3", (600.0, -2400.0, 100.0), relay_plans=relay)
    for k in range(60):
        inbox: list[Msg] = [_u1_plan(2.0, False)] if k == 2 else []
        if k == 50:
            inbox.append(PlanRelay("U2", 9, 50.0, _u1_plan(45.0, True)))
        _ground(agent, float(k), inbox)
    agent.pop_events()
    agent.lost_peers["U1"] = 90.0
    agent._take_areas("U1")
    return [(e.id, int(e.data["lines"])) for e in agent.pop_events() if e.kind == "area_taken_over"]


def test_a_taker_lays_a_lost_members_area_from_the_newest_copy_a_neighbour_relayed() -> None:
    assert _taker(relay=True) == [("A1", 1)]  # the line U1 flew after U3's own copy is not flown again
    assert _taker(relay=False) == [("A1", 2)]
