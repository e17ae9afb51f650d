"""An area's lines are cut or trimmed out of a plan (a take-over given back, a member that says it
mapped the area) by splicing one navigation leg over them (docs/agent.md "Losing a member"). A key
target's orbit inserted between those lines is not the area's to drop: the plan keeps it, and the
cut is refused rather than leaving a plan whose point task has no line (which ended a soak run in a
``PlanError``)."""

from __future__ import annotations

import dataclasses

from test_agent import make_vehicle, strip

from common.plan import VehiclePlan, build_vehicle_plan
from companion.agent import Agent
from companion.takeover import holds_point_task


def _agent_with_orbit_inside_area() -> Agent:
    """U1's plan: A1's first line, D1's survey line, A1's second line, home; D1 is a point task."""
    u1 = make_vehicle("U1", (0.0, 0.0, 100.0))
    base = build_vehicle_plan(u1, [strip("A1", 1000.0, 1400.0, -110.0), strip("D1", 1400.0, 1600.0, 300.0),
                                   strip("A1", 1400.0, 1000.0, 70.0)])
    plan = dataclasses.replace(base, point_tasks=frozenset({"D1"}))
    assert isinstance(plan, VehiclePlan)
    return Agent(u1, plan)


def test_an_orbit_between_an_areas_lines_is_seen_as_a_point_task_in_the_stretch() -> None:
    agent = _agent_with_orbit_inside_area()
    span = agent._area_span("A1")
    assert span is not None
    i0, i1 = span
    assert holds_point_task(agent.plan, i0, i1 + 1)
    assert not holds_point_task(agent.plan, 0, i0)


def test_cutting_an_area_never_drops_a_key_targets_orbit_inside_it() -> None:
    agent = _agent_with_orbit_inside_area()
    before = agent.plan
    assert agent._cut_area("A1") is False  # no PlanError: the cut is refused
    assert agent.plan is before and "D1" in {ln.task for ln in agent.plan.lines}


def test_trimming_an_area_to_nothing_never_drops_a_key_targets_orbit_inside_it() -> None:
    agent = _agent_with_orbit_inside_area()
    assert agent._trim_area("A1", (), 180.0) is False
    assert "D1" in {ln.task for ln in agent.plan.lines}
