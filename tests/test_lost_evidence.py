"""Evidence that a member is lost (docs/agent.md "Losing a member"): a vehicle falls silent where it
should be heard. A peer whose plan this vehicle never heard is known only by its last state, which
says where it was: a flying peer may be anywhere within what it can have flown since, so its
silence is evidence only while all of that is within radio reach. And an area taken over from a member
goes back to it whenever its fresh plan still has the area ahead, whoever holds the take-over then."""

from __future__ import annotations

import math
from collections.abc import Callable

from test_agent import SPEED, make_vehicle, strip

from common.agent_io import Observations, OwnState
from common.messages import (
    MarketState,
    Msg,
    PlanLeg,
    PlanSummary,
    TaskAnnouncement,
    TaskInfo,
    TaskRecord,
    VehicleState,
)
from common.plan import build_vehicle_plan
from common.types import Area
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


# ---- an area taken over from a member that is heard again -------------------------------------------

A1 = Area("A1", ((1000.0, -200.0), (1400.0, -200.0), (1400.0, 200.0), (1000.0, 200.0)), 100.0,
          frozenset({"rgb"}))
A1_LINES = (1000.0, -110.0, 1400.0, -110.0, 1400.0, 70.0, 1000.0, 70.0)  # what U1 had left of A1


def _taker() -> tuple[Agent, PlanSummary]:
    """U3 (pre-plan: A2) hears U1, whose plan still has A1 ahead; U4 had lost U1, took A1 over and
    grants it on to U3 (the better bidder): U3 now holds a take-over of an area its origin flies."""
    u1 = make_vehicle("U1", (-1000.0, 0.0, 100.0))
    u3 = make_vehicle("U3", (600.0, -400.0, 100.0))
    u4 = make_vehicle("U4", (3000.0, 0.0, 100.0))
    p1 = build_vehicle_plan(u1, [strip("A1", 1000.0, 1400.0, -110.0), strip("A1", 1400.0, 1000.0, 70.0)])
    p3 = build_vehicle_plan(u3, [strip("A2", 700.0, 900.0, -400.0)])
    p4 = build_vehicle_plan(u4, [strip("A3", 2500.0, 2900.0, 0.0)])
    agent = Agent(u3, p3)
    agent.know_fleet([Peer(u1, p1), Peer(u3, p3), Peer(u4, p4)])
    agent.know_areas([A1])
    legs = tuple(PlanLeg(ln.start_m, 100.0 + k * 20.0, ln.kind, ln.task)
                 for k, ln in enumerate(p1.lines))
    u1_plan = PlanSummary("U1", 1, 100.0, 0, ("A1",), legs, 600.0, 100.0)
    return agent, u1_plan


def _granted(hear_u1: bool) -> tuple[Agent, list[str]]:
    """U3 is granted A1 by U4, and hears U1's plan (``hear_u1``) every step; the events about A1. Not
    hearing U1, U3 counts it lost as U4 does (found lost at 90 s)."""
    agent, u1_plan = _taker()
    if not hear_u1:
        agent.lost_peers["U1"] = 90.0
    info = TaskInfo("A1", (1000.0, -110.0, 100.0), frozenset({"rgb"}), 1.0, 45.0, "U4", 90.0,
                    area_lines_m=A1_LINES, area_swath_m=180.0)
    grant = MarketState("U4", 1, 100.0, (TaskRecord("A1", "U1", 2, 0, "U3", 500.0, "open"),), (), (info,))
    kinds: list[str] = []
    for k in range(6):
        t = 100.0 + k
        inbox: list[Msg] = [TaskAnnouncement("U4", 0, 99.0, info), grant] if k == 0 else []
        if hear_u1:
            inbox.append(u1_plan)
        agent.step(t, Observations(OwnState(t, (600.0 + 18.0 * k, -400.0, 100.0), 0.0, 0.0, SPEED)), inbox)
        kinds += [f"{e.kind}:{e.id}" for e in agent.pop_events() if e.id == "A1"]
    return agent, kinds


def test_an_area_taken_over_from_a_member_whose_plan_still_has_it_goes_back_to_it() -> None:
    agent, kinds = _granted(True)
    assert "won:A1" in kinds and "given_back:A1" in kinds
    assert "A1" not in agent.plan.tasks and "A1" not in agent.auction.held_tasks()


def test_an_area_taken_over_from_a_member_not_heard_is_kept_and_flown() -> None:
    agent, kinds = _granted(False)  # nothing heard from U1, lost to U3 too
    assert "inserted:A1" in kinds and "given_back:A1" not in kinds
    assert "A1" in agent.plan.tasks and "A1" in agent.auction.held_tasks()


# ---- a landed survivor sent out again for a lost member's area ---------------------------------------


def test_a_relaunch_for_a_lost_members_area_waits_on_the_ground_while_a_neighbour_is_in_its_way_out() -> None:
    """U3 has landed with nothing left to do and is granted A1 (U1 lost): it goes out again for the
    area (``relaunched`` {task_kind: area}) only once U5, hovering over its home, has moved away (on the
    ground it cannot give way: ``companion.correction.departure_conflict``, event ``relaunch_held``)."""
    u1 = make_vehicle("U1", (-1000.0, 0.0, 100.0))
    u3 = make_vehicle("U3", (600.0, -400.0, 100.0))
    u4 = make_vehicle("U4", (3000.0, 0.0, 100.0))
    p1 = build_vehicle_plan(u1, [strip("A1", 1000.0, 1400.0, -110.0), strip("A1", 1400.0, 1000.0, 70.0)])
    agent = Agent(u3, build_vehicle_plan(u3, []))
    agent.know_fleet([Peer(u1, p1), Peer(u3, agent.plan), Peer(u4, build_vehicle_plan(u4, []))])
    agent.know_areas([A1])
    agent.lost_peers["U1"] = 90.0
    info = TaskInfo("A1", (1000.0, -110.0, 100.0), frozenset({"rgb"}), 1.0, 45.0, "U4", 90.0,
                    area_lines_m=A1_LINES, area_swath_m=180.0)
    grant = MarketState("U4", 1, 100.0, (TaskRecord("A1", "U1", 2, 0, "U3", 500.0, "open"),), (), (info,))
    hx, hy, hz = u3.start_m

    def run(t0: float, n: int, y_m: float, inbox0: list[Msg]) -> list[tuple[str, str, object]]:
        out = []
        for k in range(n):
            t = t0 + k
            hover = VehicleState("U5", int(t), t, t, (hx, y_m, hz), (0.0, 0.0, 0.0), 0.0, 0.0,
                                 safety_radius_m=60.0, airborne=True)
            inbox: list[Msg] = [*inbox0, hover] if k == 0 else [hover]
            agent.step(t, Observations(OwnState(t, u3.start_m, 0.0, 0.0, 0.0, airborne=False)), inbox)
            out += [(e.kind, e.id, e.data.get("task_kind")) for e in agent.pop_events()]
        return out

    run(0.0, 5, hy + 3000.0, [])  # an empty plan: finished at once, on the ground
    assert agent.finished
    held = run(100.0, 20, hy + 30.0, [TaskAnnouncement("U4", 0, 99.0, info), grant])
    assert ("won", "A1", None) in held
    assert [(k, i) for k, i, _ in held if k == "relaunch_held"] == [("relaunch_held", "U5")]  # said once
    assert not any(k == "relaunched" for k, _, _ in held) and agent.finished and "A1" not in agent.plan.tasks
    went = run(120.0, 5, hy + 3000.0, [])  # U5 has moved on, 3 km away
    assert ("relaunched", "A1", "area") in went and not agent.finished and "A1" in agent.plan.tasks


# ---- a member whose every plan copy here is superseded ------------------------------------------------


def _due_home(home_x_m: float, u3_until_s: float = math.inf) -> list[tuple[float, str]]:
    """U2 waits at (0, 0); U1, home at ``home_x_m``, sent its plan at 100 s (out to x = 3000 m and home
    by 400 s), heard by U2 then; U3 says every second until ``u3_until_s`` that it heard U1 at 150 s (so
    U1 has sent a newer plan U2 lacks: U2's copy says nothing of where U1 flies); then nobody hears U1.
    The (time, peer) of each ``member_lost`` until 700 s."""
    u1 = make_vehicle("U1", (home_x_m, 0.0, 100.0), comm_range_m=REACH_M)
    u2 = make_vehicle("U2", (0.0, 0.0, 100.0), comm_range_m=REACH_M)
    u3 = make_vehicle("U3", (5000.0, 0.0, 100.0), comm_range_m=REACH_M)
    p1 = build_vehicle_plan(u1, [strip("A1", 1500.0, 3000.0, 0.0)])
    p2 = build_vehicle_plan(u2, [strip("A2", 100.0, 900.0, 300.0)])
    p3 = build_vehicle_plan(u3, [strip("A3", 5100.0, 5900.0, 0.0)])
    agent = Agent(u2, p2)
    agent.know_fleet([Peer(u1, p1), Peer(u2, p2), Peer(u3, p3)])
    legs = (PlanLeg((1500.0, 0.0, 100.0), 100.0, "mapping", "A1"), PlanLeg((3000.0, 0.0, 100.0), 200.0,
            "navigation", None), PlanLeg((home_x_m, 0.0, 100.0), 400.0, "navigation", None))
    u1_plan = PlanSummary("U1", 1, 100.0, 0, ("A1",), legs, 300.0, 100.0)
    u3_legs = (PlanLeg((5000.0, 0.0, 100.0), 100.0, "navigation", None),
               PlanLeg((5000.0, 0.0, 100.0), 900.0, "navigation", None))
    lost: list[tuple[float, str]] = []
    for k in range(100, 701):
        t = float(k)
        u3_plan = PlanSummary("U3", k, t, 0, ("A3",), u3_legs, 800.0, t - 100.0,
                              heard=("U1",), heard_s=(150.0,))
        inbox: list[Msg] = [u3_plan, u1_plan] if k == 100 else [u3_plan] if t <= u3_until_s else []
        agent.step(t, Observations(OwnState(t, (0.0, 0.0, 100.0), 0.0, 0.0, SPEED)), inbox)
        lost += [(t, e.id) for e in agent.pop_events() if e.kind == "member_lost"]
    return lost


def test_a_member_silent_at_its_home_within_reach_after_its_plan_is_due_is_lost() -> None:
    # due home by the copy's end (400 s) + the 50 s it may be late since (heard at 150 s) + lost_after_s
    # (60 s): silent there, within reach, for lost_evidence_s (15 s) more, it is lost
    lost = _due_home(300.0)
    assert [p for _, p in lost] == ["U1"]
    assert lost[0][0] >= 400.0 + 50.0 + 60.0 + 15.0
    # its home out of U2's reach: its silence proves nothing
    assert _due_home(1500.0) == []


def test_a_member_heard_by_a_neighbour_that_fell_quiet_since_is_not_judged_on_an_older_hearing() -> None:
    # U3, which heard U1 at 150 s, is not heard after 200 s: what it said stays true, so U1 is still
    # due home only at 400 + 50 + 60 s, not found lost on U2's own hearing (100 s) and its old copy
    lost = _due_home(300.0, u3_until_s=200.0)
    assert [p for _, p in lost] == ["U1"]
    assert lost[0][0] >= 400.0 + 50.0 + 60.0 + 15.0
