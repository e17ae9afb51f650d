"""A member found lost by mistake (docs/agent.md "Losing a member"): it was only out of reach and late
on its broadcast plan, and had mapped its area meanwhile. Its plans say which of its pre-planned areas
it has mapped itself (``PlanSummary.mapped``); a survivor that took one over and is still on its way
there drops the area and flies home from where it is, so the area is mapped once."""

from __future__ import annotations

import math

import pytest
from test_agent import SPEED, Follower, make_vehicle, strip
from test_held_area_guard import _taker
from test_lost_evidence import A1, A1_LINES

from common.agent_io import FollowPath, Observations, OwnState, ReturnHome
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
from companion.agent import Agent
from companion.fleet import Peer


def _relaunched() -> tuple[Agent, tuple[float, float, float]]:
    """U3 has landed with nothing left and is granted A1, taken over from U1 (found lost at 90 s):
    it goes out again for it (as in tests/test_lost_evidence.py)."""
    u1 = make_vehicle("U1", (-1000.0, 0.0, 100.0))
    u3 = make_vehicle("U3", (600.0, -2400.0, 100.0))
    u4 = make_vehicle("U4", (3000.0, 0.0, 100.0))
    p1 = build_vehicle_plan(u1, [strip("A1", 1000.0, 1400.0, -110.0), strip("A1", 1400.0, 1000.0, 70.0)])
    agent = Agent(u3, build_vehicle_plan(u3, []))
    agent.know_fleet([Peer(u1, p1), Peer(u3, agent.plan), Peer(u4, build_vehicle_plan(u4, []))])
    agent.know_areas([A1])
    agent.lost_peers["U1"] = 90.0
    info = TaskInfo("A1", (1000.0, -110.0, 100.0), frozenset({"rgb"}), 1.0, 45.0, "U4", 90.0,
                    area_lines_m=A1_LINES, area_swath_m=180.0)
    grant = MarketState("U4", 1, 100.0, (TaskRecord("A1", "U1", 2, 0, "U3", 500.0, "open"),), (), (info,))
    home = u3.start_m
    for k in range(5):
        agent.step(float(k), Observations(OwnState(float(k), home, 0.0, 0.0, 0.0, airborne=False)), [])
    agent.step(100.0, Observations(OwnState(100.0, home, 0.0, 0.0, 0.0, airborne=False)),
               [TaskAnnouncement("U4", 0, 99.0, info), grant])
    return agent, home


def _member_back(agent: Agent, home: tuple[float, float, float], mapped: tuple[str, ...] | None
                 ) -> tuple[list[str], list[object]]:
    """U3 climbs out towards A1; U1 is heard again at 110 s, its first plan (home, nothing ahead)
    arrives at 115 s, after it could hear U3's lock. The events about A1 and the commands."""
    u1_home = (-1000.0, 0.0, 100.0)
    kinds: list[str] = []
    commands: list[object] = []
    for k in range(1, 30):
        t = 100.0 + k
        inbox: list[Msg] = []
        if t >= 110.0:
            inbox.append(VehicleState("U1", int(t), t, t, u1_home, (0.0, 0.0, 0.0), 0.0, 0.0, airborne=False))
        if t == 115.0:
            inbox.append(PlanSummary("U1", 1000, t, 9, (), (PlanLeg(u1_home, t, "navigation", None),), 0.0,
                                     1500.0, mapped=mapped))
        pos = (home[0], home[1] + SPEED * k, home[2])
        cmds, _ = agent.step(t, Observations(OwnState(t, pos, 0.5 * 3.141592653589793, 0.0, SPEED)), inbox)
        commands += cmds
        kinds += [f"{e.kind}:{e.id}" for e in agent.pop_events() if e.id in ("A1", "U1", "U3")]
    return kinds, commands


def test_a_survivor_sent_out_for_a_member_wrongly_lost_turns_home_once_it_says_it_mapped_the_area() -> None:
    agent, home = _relaunched()
    assert "A1" in agent.plan.tasks and not agent.finished  # relaunched for A1, locked on the way out
    kinds, commands = _member_back(agent, home, mapped=("A1",))
    assert "member_rejoined:U1" in kinds and "trimmed:A1" in kinds
    assert agent.finished and any(isinstance(c, ReturnHome) for c in commands)
    ahead = agent.plan.lines[agent.progress.line_index:]
    assert not [ln for ln in ahead if ln.kind == "mapping"]  # nothing of A1 is flown
    assert agent.auction.status("A1") == "done"  # nobody else takes it up again


def test_a_survivor_keeps_flying_a_taken_over_area_the_member_does_not_say_it_mapped() -> None:
    # the member's plan has A1 neither ahead nor mapped: it may have left it to this one on hearing
    # its lock, so the survivor maps it
    agent, home = _relaunched()
    kinds, _ = _member_back(agent, home, mapped=None)
    assert "member_rejoined:U1" in kinds and "trimmed:A1" not in kinds
    assert not agent.finished and "A1" in agent.plan.tasks


def test_a_vehicle_says_it_mapped_its_area_once_every_line_of_it_is_flown() -> None:
    v = make_vehicle("U1", (0.0, 0.0, 100.0))
    agent = Agent(v, build_vehicle_plan(v, [strip("A1", 400.0, 900.0, 0.0)]))
    said: list[tuple[float, tuple[str, ...] | None]] = []
    t, x = 0.0, 0.0
    while x < 1400.0:
        _, out = agent.step(t, Observations(OwnState(t, (x, 0.0, 100.0), 0.0, 0.0, SPEED)), [])
        said += [(t, m.mapped) for m in out if isinstance(m, PlanSummary)]
        t, x = t + 1.0, x + SPEED
    end_s = 900.0 / SPEED
    assert said and all(m is None for s, m in said if s < end_s - 1.0)
    assert any(m == ("A1",) for s, m in said if s > end_s + 1.0)


def test_a_survivor_on_its_way_to_a_taken_over_area_gives_it_back_to_the_member_heard_again() -> None:
    # U1 is heard again (its plan: A1 still ahead) while U3 flies out to A1, no line of it flown yet:
    # U1 maps its own area; U3 drops it at once and turns home from where it is
    agent, home = _relaunched()
    fly = Follower(agent.vehicle)
    fly.command([FollowPath(agent.remaining().plan.lines, agent.revision)])
    u1_home = (-1000.0, 0.0, 100.0)
    kinds: list[str] = []
    back = False
    for k in range(1, 120):
        t = 100.0 + k
        inbox: list[Msg] = []
        if back:
            inbox.append(VehicleState("U1", int(t), t, t, (900.0, -110.0, 100.0), (SPEED, 0.0, 0.0),
                                      0.0, 0.0))
        if not back and agent.plan.distance_m(agent.progress) > 300.0:  # well on its way out
            back = True
            legs = tuple(PlanLeg((x, y, 100.0), t + 20.0 * i, "mapping", "A1")
                         for i, (x, y) in enumerate([(1000.0, -110.0), (1400.0, -110.0), (1400.0, 70.0),
                                                     (1000.0, 70.0)]))
            inbox.append(PlanSummary("U1", 1000, t, 9, ("A1",), (*legs, PlanLeg(u1_home, t + 200.0,
                                                                                  "navigation", None)),
                                     200.0, t - 10.0))
        cmds, _ = agent.step(t, Observations(fly.own(t)), inbox)
        fly.command(cmds)
        fly.advance(1.0)
        kinds += [f"{e.kind}:{e.id}" for e in agent.pop_events() if e.id in ("A1", "U1", "U3")]
        if "given_back:A1" in kinds:
            break
    assert back and "member_rejoined:U1" in kinds and "given_back:A1" in kinds
    assert "locked:A1" not in kinds  # no line of A1 was flown: it was never locked
    ahead = agent.plan.lines[agent.progress.line_index:]
    assert not [ln for ln in ahead if ln.task == "A1"]  # nothing of A1 is flown by U3
    assert agent.auction.holder("A1") != "U3"
    # home from where it is: the leg ahead starts at the vehicle and what is left is about the
    # straight way back, not out to A1 and back
    here = fly.pos
    assert math.dist(ahead[0].start_m[:2], here[:2]) < 2.0 * SPEED
    left_m = agent.plan.remaining_length_m(agent.progress)
    assert left_m < math.dist(here[:2], home[:2]) + 2.0 * math.pi * agent.vehicle.turn_radius_m + 100.0


def test_a_member_keeps_its_area_while_a_survivor_that_took_it_over_has_not_started_it() -> None:
    # U1 (back) hears that U3 holds the take-over of A1, not locked: U1 keeps its lines
    u1 = make_vehicle("U1", (-1000.0, 0.0, 100.0))
    u3 = make_vehicle("U3", (600.0, -2400.0, 100.0))
    p1 = build_vehicle_plan(u1, [strip("A1", 1000.0, 1400.0, -110.0), strip("A1", 1400.0, 1000.0, 70.0)])
    agent = Agent(u1, p1)
    agent.know_fleet([Peer(u1, p1), Peer(u3, build_vehicle_plan(u3, []))])
    agent.know_areas([A1])
    info = TaskInfo("A1", (1000.0, -110.0, 100.0), frozenset({"rgb"}), 1.0, 45.0, "U3", 90.0,
                    area_lines_m=A1_LINES, area_swath_m=180.0)
    taken = MarketState("U3", 1, 100.0, (TaskRecord("A1", "U1", 1, 3, "U3", 500.0, "open"),), (), (info,))
    kinds: list[str] = []
    for k in range(10):
        t = 100.0 + k
        pos = (-1000.0 + SPEED * k, 0.0, 100.0)
        agent.step(t, Observations(OwnState(t, pos, 0.0, 0.0, SPEED)), [taken] if k == 1 else [])
        kinds += [f"{e.kind}:{e.id}" for e in agent.pop_events()]
    assert "handed_over:A1" not in kinds
    assert [ln for ln in agent.plan.lines if ln.task == "A1" and ln.kind == "mapping"]


def test_a_survivor_in_its_own_mission_gives_a_taken_over_area_back_from_its_way_in() -> None:
    # U1, mapping A3, took A1 over from U4 (found lost) and is on its way into A1 when U4 is heard
    # again with A1 still ahead: U1 gives it back and flies on from where it is, its way in kept
    # only as far as it flew it
    agent, fly, _, _ = _taker()
    kinds: list[str] = []
    t, back_s = 0.0, None
    u4 = (3000.0, 600.0, 100.0)
    while t < 2500.0 and "given_back:A1" not in kinds:
        inbox: list[Msg] = []
        span = agent._area_span("A1")
        on_way_in = (span is not None and agent.progress.line_index == span[0]
                     and agent.progress.along_m > 100.0)
        if t == 0.0 or back_s is not None:
            inbox.append(VehicleState("U4", int(t) + 1, t, t, u4, (SPEED, 0.0, 0.0), 0.0, 0.0))
        if back_s is None and on_way_in:
            back_s = t
            agent.peer_gone("U4", False)
            legs = (PlanLeg((1000.0, -110.0, 100.0), t + 100.0, "mapping", "A1"),
                    PlanLeg((1400.0, -110.0, 100.0), t + 122.0, "mapping", "A1"),
                    PlanLeg(u4, t + 300.0, "navigation", None))
            inbox.append(PlanSummary("U4", 10_000, t, 5, ("A1",), legs, 300.0, t))
        cmds, _ = agent.step(t, Observations(fly.own(t)), inbox)
        kinds.extend(f"{e.kind}:{e.id}" for e in agent.pop_events())
        fly.command(cmds)
        fly.advance(1.0)
        t += 1.0
    assert back_s is not None and "given_back:A1" in kinds and "locked:A1" not in kinds
    ahead = agent.plan.lines[agent.progress.line_index:]
    assert not [ln for ln in ahead if ln.task == "A1" and ln.kind == "mapping"]
    assert math.dist(ahead[0].start_m[:2], fly.pos[:2]) < 2.0 * SPEED  # on from where it is
    flown = agent.plan.lines[:agent.progress.line_index]
    assert all(math.dist(a.end_m, b.start_m) < 0.01 for a, b in zip(flown, flown[1:], strict=False))


@pytest.mark.system
def test_a_verdict_on_a_plan_copy_the_market_shows_changed_is_withdrawn_before_a_take_over() -> None:
    # Table 1 k=12 seed 7, marginal: U4 last heard U3 at 110 s and finds it lost at 1173 s by its plan
    # copy of 100 s; U3 is only late (it won D7 and others since, which U4 had not heard of). At 1200 s
    # U4 meets the market that shows U3 holding D7: the copy is stale, the verdict is withdrawn in
    # that step, before its tick would take D7 over, and U3 measures D7 itself
    from experiments.sim_table1 import agent_factory, table1_scenario
    from sitl_mock.fleetsim import FleetSim
    from sitl_mock.report import build_report

    sc, plan = table1_scenario(12, 7)
    sim = FleetSim(sc, plan, valuation="marginal", seed=7, agent_factory=agent_factory(False))
    rep = build_report(sim.run())
    said = [(e["vehicle"], e["kind"], e.get("plan_changed")) for e in rep["events"]
            if e["id"] == "U3" and e["kind"] in ("member_lost", "member_rejoined")]
    assert ("U4", "member_rejoined", True) in said
    assert rep["key_targets"]["D7"]["measured_by_all"] == ["U3"]
    assert not [e for e in rep["events"] if e["kind"] == "area_taken_over" and e.get("origin") == "U3"]
    assert rep["conflicts"] == 0


def test_a_survivor_gives_back_a_take_over_it_has_not_entered_once_the_member_is_heard_again() -> None:
    # U1, mapping A3, took A1 over from U4 (found lost; its last plan had A1 ahead). U4 is heard again
    # (its state only, no new plan yet) while U1 is still on A3: the take-over goes back in that step,
    # so it neither prices U1's bids meanwhile nor takes U1 out to A1
    agent, fly, _, _ = _taker(lost=False)
    u4_at = (3000.0, 600.0, 100.0)
    copy = PlanSummary("U4", 1, 0.0, 1, ("A1",), (
        PlanLeg(u4_at, 0.0, "navigation", "A1"), PlanLeg((1000.0, -110.0, 100.0), 150.0, "mapping", "A1"),
        PlanLeg((1000.0, 70.0, 100.0), 200.0, "mapping", "A1"), PlanLeg(u4_at, 400.0, "navigation", None)),
        400.0, 0.0)
    kinds: list[str] = []
    t, back_s = 0.0, None
    while t < 600.0 and "given_back:A1" not in kinds:
        inbox: list[Msg] = []
        if t == 0.0:
            inbox += [VehicleState("U4", 1, t, t, u4_at, (0.0, 0.0, 0.0), 0.0, 0.0), copy]
            agent.peer_gone("U4")  # its companion gone: lost once silent for lost_after_s
        span = agent._area_span("A1")
        if back_s is None and "inserted:A1" in kinds:
            assert span is not None and agent.progress.line_index < span[0]  # still on A3
            back_s = t
            agent.peer_gone("U4", False)
        if back_s is not None:
            inbox.append(VehicleState("U4", int(t) + 2, t, t, u4_at, (SPEED, 0.0, 0.0), 0.0, 0.0))
        cmds, _ = agent.step(t, Observations(fly.own(t)), inbox)
        kinds += [f"{e.kind}:{e.id}" for e in agent.pop_events() if e.id in ("A1", "U4")]
        fly.command(cmds)
        fly.advance(1.0)
        t += 1.0
    assert "member_lost:U4" in kinds and back_s is not None
    assert "given_back:A1" in kinds and t - 1.0 == back_s  # in the step U4 is heard again
    assert "A1" not in agent.plan.tasks and agent.auction.holder("A1") != "U1"
