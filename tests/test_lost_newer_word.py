"""A take-over bounded by the newest word any survivor has (docs/agent.md "Losing a member"): the taker
lays a lost member's area from its own copy of the member's plan, which may be older than another
survivor's. A survivor whose newer copy shows lines flown does not fly them again; one that shows
the whole area flown closes the task as mapped by the member when it wins it, and nobody flies it.
A finished vehicle still in the air when it wins a take-over goes out again from where it is."""

from __future__ import annotations

import math

from test_agent import make_vehicle, strip
from test_lost_evidence import A1, A1_LINES

from common.agent_io import Observations, OwnState
from common.messages import MarketState, PlanLeg, PlanSummary, TaskAnnouncement, TaskInfo, TaskRecord
from common.plan import build_vehicle_plan
from companion.agent import Agent
from companion.fleet import Peer

U1_HOME = (-1000.0, 0.0, 100.0)


def _landed_u3() -> Agent:
    """U3's agent, with nothing of its own to fly, in a fleet of U1 (two strips of A1 pre-planned) and
    U4."""
    u1 = make_vehicle("U1", U1_HOME)
    u3 = make_vehicle("U3", (600.0, -2400.0, 100.0))
    u4 = make_vehicle("U4", (3000.0, 0.0, 100.0))
    p1 = build_vehicle_plan(u1, [strip("A1", 1000.0, 1400.0, -110.0), strip("A1", 1400.0, 1000.0, 70.0)])
    agent = Agent(u3, build_vehicle_plan(u3, []))
    agent.know_fleet([Peer(u1, p1), Peer(u3, agent.plan), Peer(u4, build_vehicle_plan(u4, []))])
    agent.know_areas([A1])
    return agent


def _granted(u1_tasks: tuple[str, ...], second_only: bool = False) -> tuple[Agent, list[str]]:
    """U3, landed with nothing left, heard U1's plan at 2 s (``u1_tasks`` ahead); U1 is then lost
    (90 s) and U4, which had only an older copy of U1's plan, took A1 over with both its lines and
    grants it to U3. The events about A1."""
    agent = _landed_u3()
    home = agent.vehicle.start_m
    legs = ((PlanLeg(U1_HOME, 2.0, "navigation", None),) if not u1_tasks else
            (PlanLeg((1000.0, -110.0, 100.0), 20.0, "navigation", "A1"),
             PlanLeg((1400.0, -110.0, 100.0), 40.0, "mapping", "A1"),
             PlanLeg((1400.0, 70.0, 100.0), 50.0, "maneuver", "A1"),
             PlanLeg((1000.0, 70.0, 100.0), 70.0, "mapping", "A1"),
             PlanLeg(U1_HOME, 110.0, "navigation", None)))
    if second_only:  # on A1's turn: its first line flown, the second ahead
        legs = legs[2:]
    said = PlanSummary("U1", 7, 2.0, 5, u1_tasks, legs, 0.0 if not u1_tasks else 108.0, 600.0)
    for k in range(5):
        inbox = [said] if k == 2 else []
        agent.step(float(k), Observations(OwnState(float(k), home, 0.0, 0.0, 0.0, airborne=False)), inbox)
    agent.lost_peers["U1"] = 90.0
    info = TaskInfo("A1", (1000.0, -110.0, 100.0), frozenset({"rgb"}), 1.0, 45.0, "U4", 90.0,
                    area_lines_m=A1_LINES, area_swath_m=180.0)
    grant = MarketState("U4", 1, 100.0, (TaskRecord("A1", "U1", 2, 0, "U3", 500.0, "open"),), (), (info,))
    agent.step(100.0, Observations(OwnState(100.0, home, 0.0, 0.0, 0.0, airborne=False)),
               [TaskAnnouncement("U4", 0, 99.0, info), grant])
    return agent, [f"{e.kind}:{e.id}" for e in agent.pop_events() if e.id == "A1"]


def test_a_survivor_whose_newer_word_says_the_member_mapped_the_area_closes_it_without_flying() -> None:
    agent, kinds = _granted(())
    assert "mapped_area:A1" in kinds and "relaunched:A1" not in kinds
    assert agent.finished and "A1" not in agent.plan.tasks
    assert agent.auction.status("A1") == "done"


def test_a_survivor_whose_copy_still_has_the_area_ahead_flies_it() -> None:
    agent, kinds = _granted(("A1",))
    assert "relaunched:A1" in kinds and "mapped_area:A1" not in kinds
    assert "A1" in agent.plan.tasks


def test_a_finished_vehicle_still_in_the_air_goes_out_again_from_where_it_is() -> None:
    """U3 has flown its plan and is on its way home, 1.5 km out (as back from a courier's flight),
    when it is granted A1: its new flight starts where it is and ends at home, not at home."""
    u1 = make_vehicle("U1", U1_HOME)
    u3 = make_vehicle("U3", (600.0, -2400.0, 100.0))
    u4 = make_vehicle("U4", (3000.0, 0.0, 100.0))
    p1 = build_vehicle_plan(u1, [strip("A1", 1000.0, 1400.0, -110.0), strip("A1", 1400.0, 1000.0, 70.0)])
    agent = Agent(u3, build_vehicle_plan(u3, []))
    agent.know_fleet([Peer(u1, p1), Peer(u3, agent.plan), Peer(u4, build_vehicle_plan(u4, []))])
    agent.know_areas([A1])
    away = (600.0, -900.0, 100.0)
    for k in range(5):
        agent.step(float(k), Observations(OwnState(float(k), away, -1.5707963, 0.0, 0.0)), [])
    assert agent.finished
    agent.lost_peers["U1"] = 90.0
    info = TaskInfo("A1", (1000.0, -110.0, 100.0), frozenset({"rgb"}), 1.0, 45.0, "U4", 90.0,
                    area_lines_m=A1_LINES, area_swath_m=180.0)
    grant = MarketState("U4", 1, 100.0, (TaskRecord("A1", "U1", 2, 0, "U3", 500.0, "open"),), (), (info,))
    agent.step(100.0, Observations(OwnState(100.0, away, -1.5707963, 0.0, 0.0)),
               [TaskAnnouncement("U4", 0, 99.0, info), grant])
    assert "relaunched:A1" in [f"{e.kind}:{e.id}" for e in agent.pop_events()]
    first, last = agent.plan.lines[0], agent.plan.lines[-1]
    assert math.dist(first.start_m[:2], away[:2]) < 1.0 and math.dist(last.end_m[:2], u3.start_m[:2]) < 1.0
    assert agent.plan.normalise(agent.progress).line_index == 0


def test_a_survivor_whose_newer_word_shows_a_line_flown_lays_only_the_rest() -> None:
    whole, _ = _granted(("A1",))
    rest, kinds = _granted(("A1",), second_only=True)
    assert "relaunched:A1" in kinds

    def mapping(agent: Agent) -> list[float]:  # the y of each of A1's mapping lines it flies
        return sorted(round(ln.start_m[1]) for ln in agent.plan.lines
                      if ln.kind == "mapping" and ln.task == "A1")

    assert mapping(rest) and len(mapping(rest)) < len(mapping(whole))
    assert min(mapping(rest)) > -110.0 + 0.5 * 180.0 - 1.0  # nothing of the first strip (y = -110 m)


# ---- a take-over won while its member is heard again -------------------------------------------------


def _won_with_member_heard(u1_tasks: tuple[str, ...], u1_mapped: tuple[str, ...] | None
                           ) -> tuple[Agent, list[str]]:
    """U3, landed with nothing left, is granted A1 at price 0.0 (its bid once a state of U1 heard
    after an older copy showed U1's lines of A1 flown: mapped already) by U4, which had found U1
    lost and took A1 over at 90 s. U1 is alive: U3 hears its plan, sent at 95 s (after the
    take-over), with ``u1_tasks`` ahead and ``u1_mapped`` mapped. The events about A1 over five
    steps."""
    agent = _landed_u3()
    home = agent.vehicle.start_m
    for k in range(5):
        agent.step(float(k), Observations(OwnState(float(k), home, 0.0, 0.0, 0.0, airborne=False)), [])
    assert agent.finished
    legs = ((PlanLeg(U1_HOME, 140.0, "navigation", None),) if not u1_tasks else
            (PlanLeg((1000.0, -110.0, 100.0), 110.0, "navigation", "A1"),
             PlanLeg((1400.0, -110.0, 100.0), 130.0, "mapping", "A1"),
             PlanLeg((1400.0, 70.0, 100.0), 140.0, "maneuver", "A1"),
             PlanLeg((1000.0, 70.0, 100.0), 160.0, "mapping", "A1"),
             PlanLeg(U1_HOME, 200.0, "navigation", None)))
    said = PlanSummary("U1", 9, 95.0, 7, u1_tasks, legs, 105.0 if u1_tasks else 45.0, 800.0,
                       mapped=u1_mapped)
    info = TaskInfo("A1", (1000.0, -110.0, 100.0), frozenset({"rgb"}), 1.0, 45.0, "U4", 90.0,
                    area_lines_m=A1_LINES, area_swath_m=180.0)
    grant = MarketState("U4", 1, 100.0, (TaskRecord("A1", "U1", 2, 0, "U3", 0.0, "open"),), (), (info,))
    kinds: list[str] = []
    for k in range(5):
        t = 100.0 + k
        inbox = [said, TaskAnnouncement("U4", 0, 99.0, info), grant] if k == 0 else [said]
        agent.step(t, Observations(OwnState(t, home, 0.0, 0.0, 0.0, airborne=False)), inbox)
        kinds += [f"{e.kind}:{e.id}" for e in agent.pop_events() if e.id == "A1"]
    assert "U1" not in agent.lost_peers
    return agent, kinds


def test_a_take_over_won_after_its_member_said_it_mapped_the_area_is_closed_not_flown() -> None:
    # U1's plan came after the take-over and no longer has A1 ahead; it lists A1 mapped: the grant
    # (at 0.0, "nothing to fly") closes A1 as mapped by U1, and U3 stays on the ground
    agent, kinds = _won_with_member_heard((), ("A1",))
    assert "won:A1" in kinds and "mapped_area:A1" in kinds and "relaunched:A1" not in kinds
    assert agent.finished and "A1" not in agent.plan.tasks
    assert agent.auction.status("A1") == "done"


def test_a_take_over_won_while_its_member_flies_the_area_goes_back_without_a_relaunch() -> None:
    # U1's newest plan (after the take-over) still has A1 ahead: it flies it; U3 is not sent out for it
    agent, kinds = _won_with_member_heard(("A1",), None)
    assert "won:A1" in kinds and "given_back:A1" in kinds and "relaunched:A1" not in kinds
    assert agent.finished and "A1" not in agent.plan.tasks and "A1" not in agent.auction.held_tasks()


def test_a_take_over_won_from_a_member_that_left_the_area_to_its_takers_is_flown() -> None:
    # U1's plan after the take-over neither has A1 ahead nor says it mapped it (it left A1 to the
    # taker): U3 goes out for it
    agent, kinds = _won_with_member_heard((), None)
    assert "relaunched:A1" in kinds and "A1" in agent.plan.tasks
