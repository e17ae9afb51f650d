"""Online re-layout of an area round obstacles known before it is entered (companion.relayout)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_correction import fixed_wing, fly

from common.coverage import layout_area, layouts_at_angle
from common.keepout import KeepOut, keep_out_geometry
from common.lines import Line
from common.plan import Progress, build_vehicle_plan, replace_area_lines
from common.safety import ObstacleSet
from common.types import Area, NoFlyZone, Obstacle, Vehicle
from companion.agent import Agent, AgentParams
from companion.correction import CorrectionParams
from companion.relayout import RelayoutParams, area_block, best_layout, unsafe_length_m

# a 300 m x 500 m area whose planned lines run north-south (the fewest lines); two big towers stand
# just beyond its north and south edges, where every planned U-turn goes
AREA = Area("A1", ((1000.0, 0.0), (1300.0, 0.0), (1300.0, 500.0), (1000.0, 500.0)), 120.0,
            frozenset({"rgb"}))
NORTH = Obstacle("O1", (1150.0, 600.0, 0.0), 60.0, 200.0)
SOUTH = Obstacle("O2", (1150.0, -100.0, 0.0), 60.0, 200.0)


def _vehicle() -> Vehicle:
    return fixed_wing("U1", (0.0, 250.0, 120.0), 0.0)


def test_unsafe_length_is_the_part_of_the_lines_inside_the_keep_out() -> None:
    line = Line("mapping", "A1", (0.0, 0.0, 100.0), (1000.0, 0.0, 100.0), 0.0, 0.0)
    obs = ObstacleSet.of([Obstacle("O1", (500.0, 30.0, 0.0), 20.0, 200.0)])
    # clearance < 50 m from the surface: |x - 500| < sqrt(70^2 - 30^2) = 63.2 m either side
    assert unsafe_length_m([line], obs, 50.0, 1.0) == pytest.approx(2 * math.sqrt(70**2 - 30**2), abs=2.5)
    assert unsafe_length_m([line], obs, 5.0, 1.0) == 0.0
    assert unsafe_length_m([line], ObstacleSet.of([]), 50.0, 1.0) == 0.0


def test_the_layout_whose_turns_clear_the_towers_is_chosen() -> None:
    v = _vehicle()
    planned = layout_area(AREA, v)
    heading = planned.lines[0].start_heading_rad
    assert abs(math.cos(heading)) < 0.2  # north-south lines: their turns are where the towers are
    obs = ObstacleSet.of([NORTH, SOUTH])
    need = v.safety_radius_m + 6.0
    found = best_layout(AREA, v, (0.0, 250.0, 120.0, 0.0), planned.lines, (0.0, 250.0, 120.0, math.pi),
                        obs, need, RelayoutParams())
    assert found is not None
    assert found.planned_unsafe_m == pytest.approx(unsafe_length_m(planned.lines, obs, need, 10.0))
    assert found.unsafe_m <= 0.5 * found.planned_unsafe_m
    assert found.score_m < found.planned_score_m - RelayoutParams().min_gain_m
    mapping = [ln for ln in found.lines if ln.kind == "mapping"]
    assert all(ln.task == "A1" and ln.start_m[2] == AREA.altitude_m for ln in found.lines)
    assert abs(math.sin(mapping[0].start_heading_rad)) < 0.5  # lines across: the turns east and west
    # without the towers the planned lines stay
    assert best_layout(AREA, v, (0.0, 250.0, 120.0, 0.0), planned.lines, (0.0, 250.0, 120.0, math.pi),
                       ObstacleSet.of([]), need, RelayoutParams()) is None


def test_a_layout_whose_turns_would_enter_a_no_fly_zone_is_never_chosen() -> None:
    # the same towers, and a no-fly zone just east of the area, where the east-west layouts turn
    v = _vehicle()
    planned = layout_area(AREA, v)
    obs = ObstacleSet.of([NORTH, SOUTH])
    need = v.safety_radius_m + 6.0
    zone = NoFlyZone("NF1", ((1330.0, -300.0), (1600.0, -300.0), (1600.0, 800.0), (1330.0, 800.0)))
    g = keep_out_geometry([zone], [], v.safety_radius_m)
    assert g is not None
    keep = KeepOut(g)
    args = (AREA, v, (0.0, 250.0, 120.0, 0.0), planned.lines, (0.0, 250.0, 120.0, math.pi), obs, need,
            RelayoutParams())
    blind = best_layout(*args)
    assert blind is not None and any(keep.touches_path(ln.points()) for ln in blind.lines)
    found = best_layout(*args, keep)
    assert found is None or not any(keep.touches_path(ln.points()) for ln in found.lines)


def test_replacing_an_areas_lines_keeps_the_plan_whole_and_the_progress_valid() -> None:
    v = _vehicle()
    plan = build_vehicle_plan(v, [layout_area(AREA, v)])
    block = area_block(plan, 0)
    assert block is not None
    in_leg, end = block
    assert in_leg == 0 and plan.lines[end + 1].kind == "navigation" and plan.lines[end + 1].task is None
    new_lines = layouts_at_angle(AREA, v, 0.0)[0].lines
    at = Progress(0, 0.4 * plan.lines[0].length_m)
    here = plan.position_at(at)
    new = replace_area_lines(plan, v, in_leg, end, new_lines, at)
    assert new.lines[0].length_m == pytest.approx(at.along_m)  # the flown stub is kept
    assert math.dist(new.position_at(new.normalise(at)).xyz, here.xyz) < 0.05  # exact vs sampled pose
    assert new.lines[2:2 + len(new_lines)] == tuple(new_lines)
    assert new.lines[-1].end_m == plan.lines[-1].end_m  # home, as before
    assert area_block(plan, 1) is None  # on the area's lines already: nothing to re-lay


def test_an_agent_on_its_way_lays_the_area_again_once_it_knows_the_towers() -> None:
    v = _vehicle()
    vp = build_vehicle_plan(v, [layout_area(AREA, v)])
    agent = Agent(v, vp, params=AgentParams())
    agent.know_areas([AREA])
    agent.known_obstacles = {o.id: o for o in (NORTH, SOUTH)}  # type: ignore[misc]
    assert agent._relayout()
    assert agent.revision == 1
    ev = [e for e in agent.pop_events() if e.kind == "relayout"]
    assert len(ev) == 1 and ev[0].id == "A1" and ev[0].data["unsafe_m"] < ev[0].data["planned_unsafe_m"]
    assert not agent._relayout()  # once per area and set of known obstacles
    off = Agent(v, vp, params=AgentParams(relayout=RelayoutParams(enabled=False)))
    off.know_areas([AREA])
    off.known_obstacles = dict(agent.known_obstacles)
    assert not off._relayout()


def test_safety_s14_an_area_between_two_big_obstacles_is_mapped_after_a_relayout() -> None:
    """safety-s14 of the experiment: A4's planned lines turn where two big obstacles stand; the fixed
    wing mapping it was boxed in, gave it up and left it 0.70 mapped (by its circling). Laid again at
    another angle on the way there, it is mapped (0.975 when written), for a few percent more time."""
    from experiments.sim_safety import SafetyConfig, safety_scenario

    sc, plan = safety_scenario(SafetyConfig(), 14)
    cp = CorrectionParams(neighbour_safety_radius_m=max(v.safety_radius_m for v in sc.vehicles))
    off, on_ = (fly(sc, plan, correction_params=cp, seed=14, relayout=RelayoutParams(enabled=on))[1]
                for on in (False, True))
    assert off["safety_violations"] == on_["safety_violations"] == 0
    assert off["areas"]["A4"]["coverage"] < 0.8
    assert on_["areas"]["A4"]["coverage"] >= 0.95
    assert any(e["kind"] == "relayout" and e["id"] == "A4" for e in on_["events"])
    assert on_["makespan_s"] <= 1.05 * off["makespan_s"]
    assert np.isfinite(on_["coverage_min"]) and on_["coverage_min"] > off["coverage_min"] + 0.2
