"""What a lost member left of its areas (docs/agent.md "Losing a member"), bounded by its last state:
a survivor's copy of the member's plan may be older than the member's last ``VehicleState`` it heard
(plans go out every ``plan_period_s``, states several times a second). The lines that plan had ending
before where the state places the member were flown, and are not taken over."""

from __future__ import annotations

from test_agent import Follower, make_vehicle, strip

from common.agent_io import Observations
from common.messages import PlanSummary, VehicleState
from common.plan import build_vehicle_plan
from common.types import Area
from companion.agent import Agent
from companion.lost import unfinished_area_lines

A1 = Area("A1", ((400.0, -200.0), (1400.0, -200.0), (1400.0, 800.0), (400.0, 800.0)), 100.0,
          frozenset({"rgb"}))
A2 = Area("A2", ((1600.0, -200.0), (2600.0, -200.0), (2600.0, 800.0), (1600.0, 800.0)), 100.0,
          frozenset({"rgb"}))


def _flown(until_s: float) -> tuple[Agent, PlanSummary, list[VehicleState]]:
    """A member mapping A1 (three lines), then A2: its first plan summary, and every state it sent
    up to ``until_s``."""
    v = make_vehicle("U1", (0.0, 0.0, 100.0))
    plan = build_vehicle_plan(v, [strip("A1", 400.0, 1400.0, 0.0), strip("A1", 1400.0, 400.0, 300.0),
                                  strip("A1", 400.0, 1400.0, 600.0), strip("A2", 1600.0, 2600.0, 600.0)])
    agent = Agent(v, plan)
    fly = Follower(v)
    first: PlanSummary | None = None
    states: list[VehicleState] = []
    t = 0.0
    while t <= until_s:
        cmds, out = agent.step(t, Observations(fly.own(t)), [])
        fly.command(cmds)
        fly.advance(1.0)
        first = first or next((m for m in out if isinstance(m, PlanSummary)), None)
        states += [m for m in out if isinstance(m, VehicleState)]
        t += 1.0
    assert first is not None
    return agent, first, states


def test_a_state_heard_after_the_plan_copy_bounds_the_lines_taken_over() -> None:
    agent, summary, states = _flown(400.0)
    areas = {"A1": A1, "A2": A2}
    whole = unfinished_area_lines(agent.preplan, summary, areas)
    assert len(whole["A1"]) == 3 and len(whole["A2"]) == 1  # the plan copy alone: all of A1 is left
    on_third = next(s for s in states
                    if s.task == "A1" and s.position_m[1] > 590.0 and s.position_m[0] > 700.0)
    left = unfinished_area_lines(agent.preplan, summary, areas, on_third)
    assert len(left["A1"]) == 1 and left["A1"][0][1] == 600.0  # the two lines behind it were flown
    assert len(left["A2"]) == 1
    on_a2 = next(s for s in states if s.task == "A2" and s.position_m[0] > 1800.0)
    left = unfinished_area_lines(agent.preplan, summary, areas, on_a2)
    assert "A1" not in left and len(left["A2"]) == 1  # A1 flown: nothing of it is taken over


def test_a_state_older_than_the_plan_copy_or_off_it_says_nothing() -> None:
    agent, summary, states = _flown(400.0)
    areas = {"A1": A1, "A2": A2}
    whole = unfinished_area_lines(agent.preplan, summary, areas)
    before = states[0]
    assert before.sent_s <= summary.sent_s
    assert unfinished_area_lines(agent.preplan, summary, areas, before) == whole
    late = states[-1]
    off = VehicleState(late.sender, late.seq + 1, late.sent_s, late.t_s, (5000.0, 5000.0, 100.0),
                       late.velocity_m_s, late.heading_rad, late.pitch_rad, task="A1")
    assert unfinished_area_lines(agent.preplan, summary, areas, off) == whole
