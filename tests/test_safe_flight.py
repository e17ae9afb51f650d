"""The "Safe flight" experiment in small: random scenarios with obstacles stood on the pre-plan's transit
and mapping lines, flown with the joint correction and blindly (``experiments.sim_safety``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from common.types import Vehicle
from experiments.sim_safety import (
    SafetyConfig,
    SafetyRun,
    obstacles_on_plan,
    run_safety,
    safety_markdown,
    safety_scenario,
    write_safety_section,
)

SMALL = SafetyConfig(scenarios=3, n_vehicles=2, n_areas=4, width_m=2500.0, height_m=2000.0,
                     area_size_m=(350.0, 500.0), generations=20, n_transit=2, n_mapping=2)


@pytest.fixture(scope="module")
def runs() -> list[SafetyRun]:
    return run_safety(SMALL)


def test_with_correction_no_run_breaks_the_safety_radius(runs: list[SafetyRun]) -> None:
    assert [r.violations for r in runs] == [0] * len(runs)
    assert all(r.extra["episodes"] == [] for r in runs)
    assert not any(r.time_capped for r in runs)


def test_flying_blindly_breaks_it(runs: list[SafetyRun]) -> None:
    """The baseline is honest: the obstacles stand where the plans go."""
    assert sum(r.obstacle_violations_blind for r in runs) > 0
    assert all(r.min_clearance_blind_m is not None and r.min_clearance_blind_m < 0.0 for r in runs)


def test_correction_costs_little_time_and_keeps_most_of_the_coverage(runs: list[SafetyRun]) -> None:
    for r in runs:
        assert r.time_ratio < 1.15, r
        assert r.coverage_min >= 0.6, r  # small areas flown by fixed wings lose the band round a tower
        # the obstacle-free reference: all but the corners a line's flat swath end leaves where it meets a
        # slanted area edge (about 1 % of these 350-500 m areas)
        assert r.coverage_min_ref >= 0.985, r


def test_no_run_is_covered_beyond_what_its_mapper_can_reach(runs: list[SafetyRun]) -> None:
    # the bound holds for the measured coverage (up to the two rasters' cells), and is a real bound
    for r in runs:
        assert 0.0 < r.coverage_min_bound <= 1.0
        assert r.coverage_min <= r.coverage_min_bound + 0.01, r
        assert r.coverage_min <= r.coverage_fleet_bound + 0.01, r


def test_the_fleet_can_reach_what_its_best_airframe_can() -> None:
    """Round a tower a small-R^s airframe reaches nearer than a fixed wing; an area it cannot map (no
    sensor) is bounded by the fixed wing alone."""
    from dataclasses import replace

    from common.coverage import fleet_reachable_fraction, reachable_fraction
    from common.types import Area, Obstacle, Region, Scenario

    fw = fixed_wing_like()
    mr = replace(fw, id="U2", safety_radius_m=25.0, sensors=frozenset({"rgb", "ir"}))
    tower = Obstacle("T", (200.0, 200.0, 0.0), 20.0, 150.0)
    a1 = Area("A1", ((0.0, 0.0), (400.0, 0.0), (400.0, 400.0), (0.0, 400.0)), 100.0, frozenset({"rgb"}))
    sc = Scenario("t", Region(1000.0, 1000.0), (fw, mr), (a1,), (), (tower,))
    assert reachable_fraction(a1, mr, [tower]) == 1.0 > reachable_fraction(a1, fw, [tower])
    assert fleet_reachable_fraction(sc) == 1.0
    only_fw = replace(sc, vehicles=(fw, replace(mr, sensors=frozenset({"ir"}))))
    assert fleet_reachable_fraction(only_fw) == reachable_fraction(a1, fw, [tower]) < 0.99


def test_what_a_vehicle_can_reach_round_a_tower_is_its_keep_out_less_half_its_swath() -> None:
    import math

    from common.coverage import REACH_MARGIN_M, keep_out_radius_m, reachable_fraction
    from common.types import Area, Obstacle

    v = fixed_wing_like()
    area = Area("A1", ((0.0, 0.0), (400.0, 0.0), (400.0, 400.0), (0.0, 400.0)), 100.0, frozenset({"rgb"}))
    tower = Obstacle("T", (200.0, 200.0, 0.0), 20.0, 150.0)
    assert keep_out_radius_m(tower, 100.0, 60.0) == 80.0
    # the ground from 20 m (the footprint, not mappable anyway) to 80 + the planned clearance - 50 m
    # from the axis is lost
    edge = keep_out_radius_m(tower, 100.0, 60.0 + REACH_MARGIN_M) - 50.0
    assert edge == 80.0 + REACH_MARGIN_M - 50.0
    want = 1.0 - math.pi * (edge**2 - 20.0**2) / (400.0**2 - math.pi * 20.0**2)
    assert reachable_fraction(area, v, [tower], resolution_m=1.0) == pytest.approx(want, abs=5e-4)
    # a tower the vehicle passes above, a sphere it passes beside at another altitude, one far away
    assert keep_out_radius_m(Obstacle("L", (200.0, 200.0, 0.0), 20.0, 30.0), 100.0, 60.0) == 0.0
    assert keep_out_radius_m(Obstacle("S", (0.0, 0.0, 100.0), 50.0), 160.0, 60.0) == pytest.approx(
        math.sqrt(110.0**2 - 60.0**2))
    assert reachable_fraction(area, v, [Obstacle("F", (900.0, 900.0, 0.0), 20.0, 150.0)]) == 1.0


def fixed_wing_like() -> Vehicle:
    return Vehicle("U1", (0.0, 0.0, 100.0), 0.0, 20.0, 0.2, 0.1, -0.2, 0.3, 300.0, 3000.0, 60.0, 100.0,
                   frozenset({"rgb"}), 5400.0)


def test_a_preplanned_turn_at_the_turn_radius_keeps_room_for_the_followers_error() -> None:
    """safety-s68: a fixed wing's pre-planned loop between two mapping lines passes a sphere 6.9 m beyond
    R^s + 0; the mock autopilot's follower holds a turn at its own radius with up to ~9 m of error, so
    with the plain 6 m margin the correction saw nothing to correct and the plane flew 58.8 m from the
    sphere (R^s 60). The tight-turn margin (CorrectionParams.tight_turn_margin_m) corrects that loop."""
    from test_correction import fly

    from companion.correction import CorrectionParams

    sc, plan = safety_scenario(SafetyConfig(), 68)
    _, rep = fly(sc, plan, seed=68)
    assert rep["safety_violations"] == 0
    _, plain = fly(sc, plan, seed=68, correction_params=CorrectionParams(tight_turn_margin_m=0.0))
    assert [(e["vehicle"], e["other"]) for e in plain["safety_episodes"]] == [("U1", "O1")]


def test_a_tower_just_past_a_mapping_lines_end_that_no_detour_goes_round_is_met_in_time() -> None:
    """safety-s77: every detour round a tower 30 m past the end of the mapping line being flown failed,
    and the optimiser waited for the line's end (it does not cut a mapping line for a conflict beyond
    it) with the conflict 1.5 s ahead: no safe rollout, 0.1 m inside R^s. It now starts once the
    conflict is within two turn radii + R^s + margin."""
    from test_correction import fly

    sc, plan = safety_scenario(SafetyConfig(), 77)
    _, rep = fly(sc, plan, seed=77)
    assert rep["safety_violations"] == 0, rep["safety_episodes"]


def test_the_tight_turn_margin_is_full_at_the_turn_radius_and_none_on_the_corrections_own_paths() -> None:
    from common.lines import Line
    from common.plan import VehiclePlan
    from companion.correction import CorrectionParams, tight_turn_extra_m

    p = CorrectionParams()
    rho = 100.0
    out = []
    for radius in (rho, 1.15 * rho, 2.0 * rho):
        a = np.linspace(-np.pi / 2, np.pi / 2, 91)
        arc = np.column_stack([radius * np.cos(a), radius + radius * np.sin(a), np.full(len(a), 100.0)])
        lines = (Line("mapping", "A1", (-300.0, 0.0, 100.0), (0.0, 0.0, 100.0), 0.0, 0.0),
                 Line("maneuver", "A1", (0.0, 0.0, 100.0), (0.0, 2 * radius, 100.0), 0.0, np.pi, arc))
        plan = VehiclePlan("U1", lines, 20.0)
        # the chords either side reach tight_turn_window_m: the extra ramps in over the turn's first 20 m
        on_arc = np.linspace(300.0 + p.tight_turn_window_m, plan.length_m - p.tight_turn_window_m, 20)
        out.append(tight_turn_extra_m(plan, on_arc, rho, p))
        assert np.all(tight_turn_extra_m(plan, np.linspace(0.0, 280.0, 20), rho, p) == 0.0)  # straight
    assert np.allclose(out[0], p.tight_turn_margin_m, atol=0.05)
    assert np.all(out[1] == 0.0) and np.all(out[2] == 0.0)


def test_a_laid_detour_reads_no_tight_turn() -> None:
    """A detour the correction lays: a Dubins link at turn_radius_factor sampled every sample_step_m,
    then the circle round the obstacle (a little wider) every 5 degrees, one polyline. Where the two
    spacings meet, the headings read as a turn tighter than the turn radius, and a detour just adopted
    was unsafe at the next step (safety-s8: two more detours, +663 m each)."""
    from common.lines import Line
    from common.plan import VehiclePlan
    from companion.correction import CorrectionParams, tight_turn_extra_m

    p = CorrectionParams()
    rho = 96.8

    def arc(p0: np.ndarray, h0: float, radius: float, step: float, angle: float) -> tuple[np.ndarray, float]:
        a = np.linspace(0.0, angle, max(1, round(radius * angle / step)) + 1)[1:]
        c = p0 + radius * np.array([-np.sin(h0), np.cos(h0)])
        return np.column_stack([c[0] + radius * np.sin(h0 + a), c[1] - radius * np.cos(h0 + a)]), h0 + angle

    straight = np.column_stack([np.arange(-100.0, 0.01, 5.0), np.zeros(21)])
    link, h1 = arc(straight[-1], 0.0, p.turn_radius_factor * rho, p.sample_step_m, np.radians(30.0))
    circle, h2 = arc(link[-1], h1, 1.185 * rho, 10.0, np.radians(90.0))
    xy = np.vstack([straight, link, circle])
    pts = np.column_stack([xy, np.full(len(xy), 100.0)])
    detour = Line("navigation", None, tuple(pts[0]), tuple(pts[-1]), 0.0, h2, pts)
    plan = VehiclePlan("U1", (Line("mapping", "A1", (-400.0, 0.0, 100.0), tuple(pts[0]), 0.0, 0.0), detour),
                       20.0)
    assert np.all(tight_turn_extra_m(plan, np.arange(0.0, plan.length_m, 1.0), rho, p) == 0.0)


def test_obstacles_stand_on_the_plan_and_clear_of_the_starts() -> None:
    sc, plan = safety_scenario(SMALL, 0)
    assert len(sc.obstacles) == SMALL.n_transit + SMALL.n_mapping
    pts = np.vstack([vp.poses_at(np.arange(0.0, vp.length_m, 2.0))[:, :3] for vp in plan.vehicles.values()])
    for ob in sc.obstacles:
        d = np.hypot(pts[:, 0] - ob.center_m[0], pts[:, 1] - ob.center_m[1])
        assert d.min() < ob.radius_m  # the plan runs through it
        for v in sc.vehicles:
            gap = np.hypot(v.start_m[0] - ob.center_m[0], v.start_m[1] - ob.center_m[1])
            assert gap > ob.radius_m + 180.0
    # deterministic for the seed
    sc2, _ = safety_scenario(SMALL, 0)
    assert sc2.obstacles == sc.obstacles


def test_no_room_is_an_error() -> None:
    sc, plan = safety_scenario(SMALL, 0)
    with pytest.raises(ValueError, match="no room|no navigation"):
        obstacles_on_plan(np.random.default_rng(0), sc, plan, n_transit=40, max_tries=50)


def test_the_section_is_appended_then_replaced(runs: list[SafetyRun], tmp_path: Path) -> None:
    out = tmp_path / "EXPERIMENTS.md"
    out.write_text("# Experiments\n\n## Table 1\n\nother engineer's text\n")
    text = safety_markdown(runs, SMALL, 1.0, None)
    write_safety_section(out, text)
    write_safety_section(out, text.replace("Summary", "Summary again"))
    body = out.read_text()
    assert body.count("## Safe flight") == 1 and "Summary again" in body
    assert "other engineer's text" in body
    assert body.count("| safety-s") == len(runs)
