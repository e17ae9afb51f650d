"""Mapping lines a correction passes over are flown again (companion.skipped, ``Agent._fly`` with
``refly_lines``): a re-join far ahead leaves no area, or stretch of one, unmapped when the ground is
clear, and nothing is flown again next to a keep-out or past the bound."""

from __future__ import annotations

import numpy as np
from test_agent import Follower, make_vehicle, strip

from common.agent_io import Observations
from common.lines import Line
from common.plan import Progress, VehiclePlan, build_vehicle_plan, navigation_line
from common.safety import ObstacleSet
from common.types import Area, Obstacle
from companion.agent import Agent, AgentParams
from companion.skipped import clear_lines, skipped_lines, with_lines_before_home

A1 = Area("A1", ((900.0, -100.0), (2100.0, -100.0), (2100.0, 460.0), (900.0, 460.0)), 100.0,
          frozenset({"rgb"}))


def _plan() -> tuple[Agent, VehiclePlan]:
    """U1 (home 2 km south-west) maps A1 in three strips, y = 0, 180, 360 (flown east, west, east)."""
    v = make_vehicle("U1", (0.0, -2000.0, 100.0))
    plan = build_vehicle_plan(v, [strip("A1", 1000.0, 2000.0, 0.0), strip("A1", 2000.0, 1000.0, 180.0),
                                  strip("A1", 1000.0, 2000.0, 360.0)])
    agent = Agent(v, plan, params=AgentParams())
    agent.know_areas([A1])
    return agent, plan


def _mapping(plan: VehiclePlan, from_line: int = 0) -> list[tuple[float, float]]:
    return [(round(ln.start_m[1]), round(ln.end_m[0])) for ln in plan.lines[from_line:]
            if ln.kind == "mapping"]


def _rejoin_at_third(agent: Agent, plan: VehiclePlan) -> VehiclePlan:
    """A replacement from the start that goes straight to the third strip (as a correction's re-join far
    ahead would): the first two strips are passed over."""
    v = agent.vehicle
    k = next(i for i, ln in enumerate(plan.lines) if ln.kind == "mapping" and ln.start_m[1] == 360.0)
    third = plan.lines[k]
    leg = navigation_line((*v.start_m, 0.0, 0.0), (*third.start_m, third.start_heading_rad, 0.0), v, "A1")
    lines = (leg, *plan.lines[k:])
    return VehiclePlan("U1", lines, plan.speed_m_s, plan.point_tasks, (0.0,) * len(lines))


def test_lines_a_rejoin_passes_over_are_found_whole_and_in_order() -> None:
    agent, plan = _plan()
    new = _rejoin_at_third(agent, plan)
    got = skipped_lines(plan, Progress(0, 0.0), new, Progress(0, 0.0), 90.0, 180.0, ["A1"])
    assert [round(ln.start_m[1]) for ln, _ in got["A1"]] == [0, 180]
    assert all(600.0 <= m <= 1000.0 for _, m in got["A1"])  # the legs out and home cross them
    assert skipped_lines(plan, Progress(0, 0.0), plan, Progress(0, 0.0), 90.0, 180.0, ["A1"]) == {}
    # a re-join part way along the first strip, from a leg that comes in from the side: the stretch before
    # the re-join is uncovered, and a leg flown along the strip instead would have covered it
    k = next(i for i, ln in enumerate(plan.lines) if ln.kind == "mapping")
    cut = Line("mapping", "A1", (1400.0, 0.0, 100.0), (2000.0, 0.0, 100.0), 0.0, 0.0)
    v = agent.vehicle
    side, along = (1400.0, -600.0, 100.0, 1.5708, 0.0), (0.0, 0.0, 100.0, 0.0, 0.0)
    for q0, lo, hi in [(side, 200.0, 400.0), (along, 0.0, 0.0)]:
        lines = (navigation_line(q0, (*cut.start_m, 0.0, 0.0), v, "A1"), cut, *plan.lines[k + 1:])
        part = VehiclePlan("U1", lines, plan.speed_m_s, plan.point_tasks, (0.0,) * len(lines))
        got = skipped_lines(plan, Progress(0, 0.0), part, Progress(0, 0.0), 90.0, 100.0, ["A1"])
        assert [(round(ln.start_m[1]), lo <= m <= hi) for ln, m in got.get("A1", [])] == (
            [(0, True)] if hi > 0.0 else [])
    # a re-fly laid already (a second copy ahead) covers it: not skipped again
    again = [ln for ln, _ in skipped_lines(plan, Progress(0, 0.0), new, Progress(0, 0.0), 90.0, 180.0,
                                           ["A1"])["A1"]]
    twice, _ = with_lines_before_home(new, Progress(0, 0.0), v, "A1", again, 5.0) or (None, None)
    assert twice is not None
    assert skipped_lines(plan, Progress(0, 0.0), twice, Progress(0, 0.0), 90.0, 180.0, ["A1"]) == {}


def test_only_lines_clear_of_every_keep_out_are_flown_again() -> None:
    _, plan = _plan()
    lines = [ln for ln in plan.lines if ln.kind == "mapping"]
    tower = ObstacleSet.of([Obstacle("O1", (1500.0, 250.0, 0.0), 10.0, 200.0)])  # 70 m from y = 180
    assert [round(ln.start_m[1]) for ln in clear_lines(lines, tower, 80.0, 5.0)] == [0, 360]
    assert len(clear_lines(lines, ObstacleSet.of([]), 80.0, 5.0)) == 3


def test_lines_are_laid_before_the_way_home_or_from_the_way_home() -> None:
    agent, plan = _plan()
    lines = [ln for ln in plan.lines if ln.kind == "mapping"][:1]
    new, at = with_lines_before_home(plan, Progress(0, 0.0), agent.vehicle, "A1", lines, 5.0) or (None, None)
    assert new is not None and at == Progress(0, 0.0)
    assert _mapping(new) == [*_mapping(plan), (0, 2000)]
    assert np.allclose(new.lines[-1].end_m, plan.lines[-1].end_m)
    home = Progress(len(plan.lines) - 1, 50.0)  # on the way home already: from the vehicle's pose on it
    new, at = with_lines_before_home(plan, home, agent.vehicle, "A1", lines, 5.0) or (None, None)
    assert new is not None and at is not None and new.distance_m(at) == plan.distance_m(home)  # stub kept
    assert np.allclose(new.xyz_at(at), plan.xyz_at(home), atol=0.1)
    assert _mapping(new, at.line_index) == [(0, 2000)]
    assert _mapping(new) == [*_mapping(plan), (0, 2000)] and np.allclose(new.end_m, plan.end_m)


def test_a_correction_that_passes_over_strips_flies_them_again_and_the_area_is_mapped() -> None:
    agent, plan = _plan()
    agent.step(0.0, Observations(Follower(agent.vehicle).own(0.0)), [])
    agent.pop_events()
    cmd = agent._fly(_rejoin_at_third(agent, plan), Progress(0, 0.0), "skipped_line", refly_lines=True)
    events = agent.pop_events()
    (said,) = [e for e in events if e.kind == "lines_skipped"]
    assert said.id == "A1" and said.data["reflown"] == 2 and float(said.data["skipped_m"]) > 1600.0  # type: ignore[arg-type]
    (ins,) = [e for e in events if e.kind == "inserted"]
    assert ins.data["task_kind"] == "area" and float(ins.data["added_s"]) > 2000.0 / agent.vehicle.speed_m_s  # type: ignore[arg-type]
    assert "A1" not in agent.abandoned_areas
    assert _mapping(agent.plan) == [(360, 2000), (0, 2000), (180, 1000)]  # all three, then home
    assert _mapping(VehiclePlan("U1", tuple(cmd.lines), plan.speed_m_s, frozenset(),
                                (0.0,) * len(cmd.lines))) == _mapping(agent.plan)  # what it is told to fly
    # without the re-fly (bound 0) the area is passed over and abandoned, as before
    agent, plan = _plan()
    agent.params = AgentParams(max_orbit_reflies=0)
    agent.step(0.0, Observations(Follower(agent.vehicle).own(0.0)), [])
    agent._fly(_rejoin_at_third(agent, plan), Progress(0, 0.0), "skipped_line", refly_lines=True)
    assert _mapping(agent.plan) == [(360, 2000)]


def test_strips_passed_over_again_and_again_are_flown_again_at_most_max_orbit_reflies_times() -> None:
    agent, plan = _plan()
    agent.step(0.0, Observations(Follower(agent.vehicle).own(0.0)), [])
    counts = []
    for _ in range(3):  # each time, a replacement passes over everything but the last mapping line
        before = agent.plan
        last = max(i for i, ln in enumerate(before.lines) if ln.kind == "mapping")
        v = agent.vehicle
        ln = before.lines[last]
        leg = navigation_line((*v.start_m, 0.0, 0.0), (*ln.start_m, ln.start_heading_rad, 0.0), v, "A1")
        lines = (leg, *before.lines[last:])
        agent._fly(VehiclePlan("U1", lines, before.speed_m_s, before.point_tasks, (0.0,) * len(lines)),
                   Progress(0, 0.0), "skipped_line", refly_lines=True)
        counts += [e.data["reflown"] for e in agent.pop_events() if e.kind == "lines_skipped"]
    assert counts == [2, 2, 0]  # max_orbit_reflies = 2, then they stay unflown
