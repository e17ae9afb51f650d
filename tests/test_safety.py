"""Safety geometry: distances to spheres and vertical cylinders, judge_safe, neighbour tracks, samples."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.agent_io import SeenObstacle
from common.lines import Line
from common.messages import PlanLeg
from common.safety import (
    LegArrays,
    NeighbourTrack,
    ObstacleSet,
    cylinder_clearance,
    densify,
    judge_safe,
    line_samples,
    obstacle_clearance,
    path_samples,
    sphere_clearance,
)
from common.types import Obstacle

SPHERE = Obstacle("S", (0.0, 0.0, 100.0), 50.0)
TOWER = Obstacle("T", (0.0, 0.0, 999.0), 40.0, height_m=120.0)  # centre z is ignored for cylinders


def test_point_on_a_sphere_surface_has_zero_clearance_and_breaks_any_safety_radius() -> None:
    p = np.array([[50.0, 0.0, 100.0]])
    assert obstacle_clearance(p, [SPHERE])[0, 0] == pytest.approx(0.0, abs=1e-12)
    v = judge_safe(p, None, [SPHERE], [], safety_radius_m=10.0)
    assert not v.safe and v.first_unsafe_index == 0 and v.violator == "S" and v.violator_kind == "obstacle"
    assert judge_safe(p, None, [SPHERE], [], safety_radius_m=0.0).safe


def test_inside_a_sphere_is_negative_by_the_depth() -> None:
    assert sphere_clearance([0.0, 0.0, 110.0], [SPHERE.center_m], [50.0])[0] == pytest.approx(-40.0)


def test_inside_a_cylinder_the_nearest_wall_or_cap_gives_the_depth() -> None:
    # 10 m from the axis at 60 m: side wall 30 m away, top 60 m, ground 60 m
    assert obstacle_clearance([[10.0, 0.0, 60.0]], [TOWER])[0, 0] == pytest.approx(-30.0)
    # near the top: the cap is closer than the wall
    assert obstacle_clearance([[0.0, 0.0, 115.0]], [TOWER])[0, 0] == pytest.approx(-5.0)
    v = judge_safe([[10.0, 0.0, 60.0]], [3.0], [TOWER], [], 1.0)
    assert not v.safe and v.first_unsafe_time_s == 3.0


def test_above_a_cylinder_top_only_the_height_counts_and_beside_the_rim_the_diagonal() -> None:
    above = obstacle_clearance([[0.0, 0.0, 170.0], [20.0, 0.0, 130.0]], [TOWER])[:, 0]
    np.testing.assert_allclose(above, [50.0, 10.0])
    rim = obstacle_clearance([[70.0, 0.0, 160.0]], [TOWER])[0, 0]  # 30 m out, 40 m up from the rim
    assert rim == pytest.approx(50.0)
    beside = obstacle_clearance([[100.0, 0.0, 50.0]], [TOWER])[0, 0]
    assert beside == pytest.approx(60.0)
    # flying over the tower with 60 m to spare is safe for R^s = 50, at 40 m it is not
    assert judge_safe([[-200, 0, 180], [200, 0, 180]], None, [TOWER], [], 50.0, max_gap_m=1.0).safe
    v = judge_safe([[-200, 0, 160], [200, 0, 160]], None, [TOWER], [], 50.0, max_gap_m=1.0)
    assert not v.safe and v.min_clearance_m == pytest.approx(40.0)


def test_seen_obstacles_and_truth_obstacles_give_the_same_distances() -> None:
    seen = [SeenObstacle("S", SPHERE.center_m, 50.0), SeenObstacle("T", TOWER.center_m, 40.0, 120.0)]
    pts = np.random.default_rng(1).uniform(-200, 200, (50, 3))
    np.testing.assert_allclose(obstacle_clearance(pts, seen), obstacle_clearance(pts, [SPHERE, TOWER]))
    # the array form orders spheres first, then cylinders
    s = ObstacleSet.of([TOWER, SPHERE])
    assert s.ids == ("S", "T")
    np.testing.assert_allclose(s.clearance(pts), obstacle_clearance(pts, [SPHERE, TOWER]))


def _cylinder_surface(r: float, h: float, n: int = 400) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    zs = np.linspace(0, h, 200)
    wall = np.stack(np.broadcast_arrays(r * np.cos(a)[:, None], r * np.sin(a)[:, None], zs[None, :]), -1)
    rr = np.linspace(0, r, 60)
    cap = np.stack(np.broadcast_arrays(rr[:, None] * np.cos(a), rr[:, None] * np.sin(a), 0.0 * a), -1)
    top = cap + np.array([0.0, 0.0, h])
    return np.concatenate([wall.reshape(-1, 3), cap.reshape(-1, 3), top.reshape(-1, 3)])


SURF = _cylinder_surface(40.0, 120.0)


@settings(max_examples=60, deadline=None)
@given(st.floats(-250, 250), st.floats(-250, 250), st.floats(-150, 300))
def test_cylinder_distance_matches_brute_force_over_its_surface(x: float, y: float, z: float) -> None:
    p = np.array([x, y, z])
    d = cylinder_clearance(p, [(0.0, 0.0, 0.0)], [40.0], [120.0])[0]
    brute = float(np.min(np.linalg.norm(SURF - p, axis=1)))
    inside = math.hypot(x, y) < 40.0 and 0.0 < z < 120.0
    assert (d < 0) == inside
    assert abs(abs(d) - brute) < 1.5  # the surface sampling is ~0.6 m


@settings(max_examples=40, deadline=None)
@given(st.floats(-300, 300), st.floats(-300, 300), st.floats(0, 250), st.floats(20, 150))
def test_circle_distance_is_the_minimum_over_the_circle(cx: float, cy: float, z: float, rho: float) -> None:
    obs = ObstacleSet.of([SPHERE, Obstacle("T2", (120.0, -60.0, 0.0), 30.0, 90.0)])
    exact = obs.circle_clearance(np.array([cx, cy]), np.array(rho), np.array(z))
    a = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    ring = np.stack([cx + rho * np.cos(a), cy + rho * np.sin(a), np.full_like(a, z)], axis=-1)
    brute = np.min(obs.clearance(ring), axis=0)
    np.testing.assert_allclose(exact, brute, atol=0.2)


# --------------------------------------------------------------------------------------------- neighbours


def _crossing(offset_s: float) -> tuple[np.ndarray, np.ndarray, NeighbourTrack]:
    """We fly east through the origin at t=50 s; the neighbour flies north through it at 50 + offset."""
    pts, times = path_samples([[-1000, 0, 100], [1000, 0, 100]], 20.0, 0.0, step_m=5.0)
    nb = NeighbourTrack(
        "U2", np.array([0.0, 100.0]) + offset_s, np.array([[0.0, -1000.0, 100.0], [0.0, 1000.0, 100.0]])
    )
    return pts, times, nb


def test_neighbour_crossing_at_the_same_time_is_unsafe_and_found_at_the_crossing() -> None:
    pts, times, nb = _crossing(0.0)
    v = judge_safe(pts, times, [], [nb], 60.0)
    assert not v.safe and v.violator == "U2" and v.violator_kind == "neighbour"
    assert v.min_clearance_m == pytest.approx(0.0, abs=1e-9)
    # first inside 60 m where the separation sqrt(2) * 20 * |t - 50| drops below 60 m
    assert v.first_unsafe_time_s == pytest.approx(50.0 - 60.0 / (20.0 * math.sqrt(2)), abs=0.3)


def test_neighbour_crossing_the_same_point_at_a_different_time_is_safe() -> None:
    pts, times, nb = _crossing(30.0)  # 600 m behind when we pass
    v = judge_safe(pts, times, [], [nb], 60.0)
    assert v.safe and v.min_clearance_m > 400.0
    # without times the check cannot tell them apart and is conservative
    assert not judge_safe(pts, None, [], [nb], 60.0).safe


def test_neighbour_positions_hold_the_first_and_last_point_outside_the_track() -> None:
    nb = NeighbourTrack("U2", np.array([10.0, 20.0]), np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0]]))
    np.testing.assert_allclose(nb.positions_at([0.0, 15.0, 99.0])[:, 0], [0.0, 50.0, 100.0])
    # a vehicle parked at the track's end is still an obstacle long after
    v = judge_safe([[100.0, 30.0, 0.0]], [500.0], [], [nb], 50.0)
    assert not v.safe


def test_the_larger_safety_radius_of_the_pair_is_kept() -> None:
    nb = NeighbourTrack("U2", np.array([0.0]), np.array([[0.0, 0.0, 0.0]]), safety_radius_m=80.0)
    assert not judge_safe([[70.0, 0.0, 0.0]], [0.0], [], [nb], 60.0).safe
    assert judge_safe([[90.0, 0.0, 0.0]], [0.0], [], [nb], 60.0).safe


def test_track_from_plan_legs_starts_at_the_reported_position() -> None:
    legs = [PlanLeg((0, 0, 100), 5.0, "navigation", "A1"), PlanLeg((200, 0, 100), 15.0, "mapping", "A1"),
            PlanLeg((200, 200, 100), 25.0, "maneuver", "A1")]
    nb = NeighbourTrack.from_legs("U3", legs, now_t_s=10.0, now_position_m=(100, 0, 100))
    np.testing.assert_allclose(nb.times_s, [10.0, 15.0, 25.0])
    np.testing.assert_allclose(nb.positions_at(12.5), [150.0, 0.0, 100.0])
    np.testing.assert_allclose(nb.velocity_at(20.0), [0.0, 20.0, 0.0])
    with pytest.raises(ValueError):
        NeighbourTrack("bad", np.array([1.0, 0.0]), np.zeros((2, 3)))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 30.0), st.floats(-500.0, 500.0), st.floats(-500.0, 500.0)),
                min_size=1, max_size=12),
       st.floats(-10.0, 300.0), st.floats(-200.0, 200.0))
def test_a_track_cut_from_leg_arrays_is_the_track_from_arrays(
        steps: list[tuple[float, float, float]], now: float, x0: float) -> None:
    # a receiver re-cuts a neighbour's broadcast plan at every state report the cheap way: the same
    # times, points and fastest segment (the speed bound of the cheap neighbour tests) as the checked way
    ts = np.cumsum([s[0] for s in steps])  # repeated times (zero-length segments) included
    ps = np.array([(s[1], s[2], 100.0) for s in steps])
    if not ts[-1] > now:
        return
    slow = NeighbourTrack.from_arrays("U2", ts, ps, now, (x0, 0.0, 100.0), 30.0)
    fast = NeighbourTrack.cut("U2", LegArrays.of(ts, ps), now, (x0, 0.0, 100.0), 30.0)
    np.testing.assert_array_equal(fast.times_s, slow.times_s)
    np.testing.assert_array_equal(fast.points_m, slow.points_m)
    assert fast.max_speed_m_s() == slow.max_speed_m_s() and fast.safety_radius_m == 30.0


def test_leg_arrays_refuse_legs_out_of_time_order() -> None:
    with pytest.raises(ValueError, match="non-decreasing"):
        LegArrays.of([0.0, 10.0, 5.0], np.zeros((3, 3)))
    assert LegArrays.of([0.0, 10.0], [[0, 0, 0], [100, 0, 0]]).max_speed_m_s == 10.0
    # a jump in a denormal time is infinitely fast: the speed bound must say so (never 0, "not moving")
    jump = LegArrays.of([0.0, 1e-310, 10.0], [[0, 0, 0], [100, 0, 0], [100, 0, 0]])
    assert jump.max_speed_m_s == math.inf
    assert NeighbourTrack.cut("U2", jump, -1.0, (0, 0, 0)).max_speed_m_s() == math.inf


def test_the_verdict_names_the_closest_thing_even_when_safe() -> None:
    nb = NeighbourTrack.constant_velocity("U2", 0.0, (0, 300, 100), (0, 0, 0), 100.0)
    pts, t = path_samples([[-500, 0, 100], [500, 0, 100]], 20.0, 0.0, 2.0)
    v = judge_safe(pts, t, [SPHERE, TOWER], [nb], 10.0)  # straight through both
    assert not v.safe and v.closest == "S" and v.min_clearance_m == pytest.approx(-50.0)
    v = judge_safe(pts + [0, 150, 0], t, [SPHERE, TOWER], [nb], 10.0)
    assert v.safe and v.closest == "S"
    assert v.min_clearance_m == pytest.approx(math.hypot(150.0, 0.0) - 50.0, abs=0.1)
    assert v.min_margin_m == pytest.approx(v.min_clearance_m - 10.0)


# ------------------------------------------------------------------------------------------------ samples


def test_line_samples_are_evenly_spaced_with_times_at_speed() -> None:
    line = Line("navigation", None, (0.0, 0.0, 100.0), (103.0, 0.0, 100.0), 0.0, 0.0)
    pts, t = line_samples(line, 10.0, 5.0, step_m=10.0)
    gaps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert np.all(gaps <= 10.0 + 1e-9) and gaps.std() < 1e-9
    np.testing.assert_allclose(pts[[0, -1]], [[0, 0, 100], [103, 0, 100]])
    np.testing.assert_allclose(t[[0, -1]], [5.0, 15.3])


def test_curved_line_samples_follow_its_path() -> None:
    a = np.linspace(0, np.pi / 2, 50)
    path = np.stack([100 * np.sin(a), 100 - 100 * np.cos(a), np.full_like(a, 80.0)], axis=-1)
    line = Line("maneuver", "A1", tuple(path[0]), tuple(path[-1]), 0.0, math.pi / 2, path_m=path)
    pts, t = line_samples(line, 20.0, 0.0, step_m=3.0)
    np.testing.assert_allclose(np.linalg.norm(pts[:, :2] - [0, 100], axis=1), 100.0, atol=0.2)
    assert t[-1] == pytest.approx(line.length_m / 20.0)


def test_densify_catches_a_gap_that_the_endpoints_miss() -> None:
    ends = [[-300, 0, 100], [300, 0, 100]]
    assert judge_safe(ends, None, [SPHERE], [], 20.0).safe  # endpoints only: blind
    v = judge_safe(ends, [0.0, 30.0], [SPHERE], [], 20.0, max_gap_m=2.0)  # R^s entered at x = -70 m
    assert not v.safe and v.first_unsafe_time_s == pytest.approx(11.5, abs=0.1)
    p, _ = densify(ends, None, 7.0)
    assert np.max(np.linalg.norm(np.diff(p, axis=0), axis=1)) <= 7.0 + 1e-9
