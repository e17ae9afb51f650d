"""The plan: building, the pi(A, l, s) view, locating, point-task insertion/removal (common/plan.py)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from common.errors import PlanError
from common.lines import Line
from common.plan import (
    Progress,
    VehiclePlan,
    build_vehicle_plan,
    chord_distances,
    insert_point_task,
    insertion_costs,
    locate,
    orbit_radius_m,
    remove_point_task,
    view,
)
from common.types import Vehicle, wrap_angle_rad


def make_vehicle(**kw: object) -> Vehicle:
    args: dict[str, object] = dict(
        id="U1", start_m=(200.0, 150.0, 100.0), start_heading_rad=math.radians(45.0), speed_m_s=18.0,
        max_turn_rate_rad_s=math.radians(12.0), max_pitch_rate_rad_s=math.radians(8.0),
        pitch_min_rad=math.radians(-15.0), pitch_max_rad=math.radians(20.0), sensing_range_m=250.0,
        comm_range_m=1200.0, safety_radius_m=60.0, swath_width_m=180.0, sensors=frozenset({"rgb"}),
        endurance_s=5400.0,
    )
    args.update(kw)
    return Vehicle(**args)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Layout:
    """A hand-made area layout with the attributes build_vehicle_plan reads."""

    lines: tuple[Line, ...]

    @property
    def entry_pose(self) -> tuple[float, float, float, float]:
        first = self.lines[0]
        return (*first.start_m, first.start_heading_rad)

    @property
    def exit_pose(self) -> tuple[float, float, float, float]:
        last = self.lines[-1]
        return (*last.end_m, last.end_heading_rad)


def u_turn(task: str, a: tuple[float, float, float], radius: float, heading: float, left: bool) -> Line:
    """A semicircle maneuver from ``a`` flying ``heading`` that comes back the other way."""
    turn = 1.0 if left else -1.0
    cx = a[0] - turn * radius * math.sin(heading)
    cy = a[1] + turn * radius * math.cos(heading)
    th0 = heading - turn * math.pi / 2.0
    th = th0 + turn * np.linspace(0.0, math.pi, 40)
    pts = np.column_stack([cx + radius * np.cos(th), cy + radius * np.sin(th), np.full(40, a[2])])
    end = (float(pts[-1, 0]), float(pts[-1, 1]), a[2])
    pts[0], pts[-1] = a, end
    return Line("maneuver", task, a, end, heading, wrap_angle_rad(heading + math.pi), pts, math.pi * radius)


def area(task: str, x0: float, y0: float, x1: float, z: float, n: int, spacing: float) -> Layout:
    """``n`` east-west mapping lines from x0 to x1, ``spacing`` apart northwards, joined by U-turns."""
    lines: list[Line] = []
    for k in range(n):
        y = y0 + k * spacing
        east = k % 2 == 0
        a, b = ((x0, y, z), (x1, y, z)) if east else ((x1, y, z), (x0, y, z))
        h = 0.0 if east else math.pi
        if lines:
            lines.append(u_turn(task, lines[-1].end_m, spacing / 2.0, lines[-1].end_heading_rad, not east))
        lines.append(Line("mapping", task, a, b, h, h))
    return Layout(tuple(lines))


@pytest.fixture(scope="module")
def vehicle() -> Vehicle:
    return make_vehicle()


@pytest.fixture(scope="module")
def layouts() -> tuple[Layout, Layout]:
    a1 = area("A1", 400.0, 300.0, 900.0, 120.0, 3, 180.0)
    return a1, area("A2", 1500.0, 1200.0, 2100.0, 110.0, 2, 180.0)


@pytest.fixture(scope="module")
def plan(vehicle: Vehicle, layouts: tuple[Layout, Layout]) -> VehiclePlan:
    return build_vehicle_plan(vehicle, layouts)


# ---- building --------------------------------------------------------------------------------------
def test_built_plan_flies_start_areas_and_home_in_order(plan: VehiclePlan, vehicle: Vehicle) -> None:
    kinds = [ln.kind for ln in plan.lines]
    assert kinds == ["navigation", *["mapping", "maneuver"] * 2, "mapping", "navigation", "mapping",
                     "maneuver", "mapping", "navigation"]
    assert plan.tasks == ("A1", "A2")
    assert plan.lines[0].start_m == vehicle.start_m
    assert plan.lines[0].task == "A1" and plan.lines[6].task == "A2"
    home = plan.lines[-1]
    assert home.task is None and home.end_m == vehicle.start_m
    assert home.end_heading_rad == pytest.approx(vehicle.start_heading_rad)
    assert plan.navigation_legs() == (0, 6, 10)
    assert plan.task_lines("A2") == (7, 8, 9)
    assert plan.task_lines("A2", include_navigation=True) == (6, 7, 8, 9)


def test_navigation_legs_are_sampled_dubins_paths_longer_than_the_straight_line(plan: VehiclePlan) -> None:
    for i in plan.navigation_legs():
        ln = plan.lines[i]
        assert ln.path_m is not None and len(ln.path_m) > 2
        assert np.allclose(ln.path_m[0], ln.start_m) and np.allclose(ln.path_m[-1], ln.end_m)
        steps = np.linalg.norm(np.diff(ln.path_m, axis=0), axis=1)
        assert steps.max() <= 5.0 + 1e-6
        assert ln.length_m >= math.dist(ln.start_m, ln.end_m) - 1e-6


def test_flight_time_is_length_over_speed_and_kinds_add_up(
    plan: VehiclePlan, layouts: tuple[Layout, ...],
) -> None:
    assert plan.flight_time_s == pytest.approx(plan.length_m / 18.0)
    by_kind = plan.lengths_by_kind_m
    assert sum(by_kind.values()) == pytest.approx(plan.length_m)
    mapping = sum(ln.length_m for lay in layouts for ln in lay.lines if ln.kind == "mapping")
    assert plan.mapping_m == pytest.approx(mapping) == pytest.approx(3 * 500.0 + 2 * 600.0)
    assert plan.maneuver_m == pytest.approx(3 * math.pi * 90.0)
    assert plan.close_in_m == 0.0
    assert plan.navigation_s == pytest.approx(plan.navigation_m / 18.0)
    assert plan.times_by_kind_s["mapping"] == pytest.approx(2700.0 / 18.0)


def test_headings_and_positions_are_continuous_across_line_joints(plan: VehiclePlan) -> None:
    for a, b in zip(plan.lines[:-1], plan.lines[1:], strict=True):
        assert math.dist(a.end_m, b.start_m) < 1e-9
        assert abs(wrap_angle_rad(a.end_heading_rad - b.start_heading_rad)) < 1e-9
    joints = plan.cumulative_m[1:-1]
    before, after = plan.poses_at(joints - 1e-3), plan.poses_at(joints + 1e-3)
    assert np.max(np.linalg.norm(before[:, :3] - after[:, :3], axis=1)) < 0.01
    assert np.max(np.abs(wrap_angle_rad_arr(before[:, 3] - after[:, 3]))) < 0.01


def test_points_at_are_the_points_of_poses_at_beyond_the_ends_and_at_joints_too(plan: VehiclePlan) -> None:
    s = np.concatenate([np.linspace(-50.0, plan.length_m + 50.0, 701), plan.cumulative_m])
    np.testing.assert_array_equal(plan.points_at(s), plan.poses_at(s)[:, :3])
    grid = s[: 2 * (len(s) // 2)].reshape(-1, 2)  # any shape, like poses_at
    assert plan.points_at(grid).shape == (*grid.shape, 3)


def wrap_angle_rad_arr(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % (2 * math.pi) - math.pi


def test_sampled_headings_follow_the_path(plan: VehiclePlan) -> None:
    s = np.linspace(1.0, plan.length_m - 1.0, 2000)
    poses = plan.poses_at(s)
    ahead = plan.poses_at(s + 0.5)
    travel = np.arctan2(ahead[:, 1] - poses[:, 1], ahead[:, 0] - poses[:, 0])
    assert np.max(np.abs(wrap_angle_rad_arr(travel - poses[:, 3]))) < math.radians(3.0)


def _chord_error(plan: VehiclePlan, dist: np.ndarray) -> float:
    """Worst distance between the plan and the chords through ``dist``, time-aligned (at the same plan
    distance: what a neighbour interpolating a broadcast plan predicts)."""
    dense = np.arange(0.0, plan.length_m, 1.0)
    chords = np.column_stack([np.interp(dense, dist, plan.points_at(dist)[:, a]) for a in range(3)])
    return float(np.max(np.linalg.norm(chords - plan.points_at(dense), axis=1)))


def test_chords_follow_turns_and_orbits_within_the_tolerance(plan: VehiclePlan, vehicle: Vehicle) -> None:
    with_orbit = insert_point_task(plan, vehicle, "D1", TARGET, 100.0, 60.0, leg_index=6)
    for p in (plan, with_orbit):
        dist = chord_distances(p, 0.0, p.length_m, max_step_m=180.0, fine_step_m=5.0, tolerance_m=2.0)
        assert dist[0] == 0.0 and dist[-1] == pytest.approx(p.length_m)
        assert np.all(np.diff(dist) > 0.0) and np.all(np.diff(dist) <= 180.0 + 1e-9)
        assert set(p.cumulative_m[1:-1].round(6)) <= set(dist.round(6))  # every line end
        assert _chord_error(p, dist) <= 2.0
        # one point every 10 s (180 m) alone, as the plan summary had it, cuts the turns by tens of metres
        uniform = np.unique(np.concatenate([np.arange(0.0, p.length_m, 180.0), p.cumulative_m]))
        assert _chord_error(p, uniform) > 20.0
    # straight mapping lines take no more points than the step asks (500 m: 3 chords)
    k = plan.task_lines("A1")[0]
    on_line = chord_distances(plan, float(plan.cumulative_m[k]), float(plan.cumulative_m[k + 1]),
                              max_step_m=180.0, fine_step_m=5.0, tolerance_m=2.0)
    assert len(on_line) == 4 and on_line[-1] - on_line[0] == pytest.approx(500.0)


def test_a_vehicle_without_tasks_has_one_empty_leg_home(vehicle: Vehicle) -> None:
    idle = build_vehicle_plan(vehicle, [])
    assert len(idle.lines) == 1 and idle.length_m == 0.0 and idle.tasks == ()
    v = view(idle, Progress(0, 0.0))
    assert v.task is None and v.remaining_length_m == 0.0


def test_layout_lines_must_carry_one_task(vehicle: Vehicle) -> None:
    bad = Layout((Line("mapping", "A1", (0, 0, 100), (10, 0, 100), 0, 0),
                  Line("mapping", "A2", (10, 0, 100), (20, 0, 100), 0, 0)))
    with pytest.raises(PlanError, match=r"layouts\[0\]"):
        build_vehicle_plan(vehicle, [bad])


def test_a_plan_whose_lines_do_not_join_is_refused() -> None:
    a = Line("navigation", "A1", (0, 0, 100), (10, 0, 100), 0, 0)
    b = Line("navigation", None, (11, 0, 100), (20, 0, 100), 0, 0)
    with pytest.raises(PlanError, match=r"lines\[1\].start: does not join"):
        VehiclePlan("U1", (a, b), 18.0)


# ---- the view ----------------------------------------------------------------------------------------
def test_view_at_the_start(plan: VehiclePlan) -> None:
    v = view(plan, Progress(0, 0.0))
    assert v.line_index == 0 and v.line is plan.lines[0]
    assert v.task == "A1"
    assert v.next_waypoint_m == plan.lines[0].end_m == plan.lines[1].start_m
    assert v.next_task == "A2" and v.next_task_line_index == 6
    assert v.rejoin_line_index == 1
    assert v.remaining_length_m == pytest.approx(plan.length_m)
    assert v.remaining_time_s == pytest.approx(plan.flight_time_s)
    assert v.pose.xyz == pytest.approx(plan.lines[0].start_m)
    assert v.remaining_tasks == ("A1", "A2")


def test_view_on_a_maneuver_and_on_the_last_area(plan: VehiclePlan) -> None:
    v = view(plan, Progress(2, 10.0))
    assert v.line.kind == "maneuver" and v.task == "A1"
    assert v.rejoin_line_index == 3 and v.next_waypoint_m == plan.lines[3].start_m
    assert v.next_task == "A2" and v.next_task_line_index == 6
    flown = plan.cumulative_m[2] + 10.0
    assert v.remaining_length_m == pytest.approx(plan.length_m - flown)
    w = view(plan, Progress(8, 1.0))
    assert w.task == "A2" and w.next_task is None and w.next_task_line_index is None
    assert w.remaining_lines == plan.lines[8:]
    assert list(w.remaining_line_indices) == list(range(8, len(plan.lines)))


def test_view_on_the_way_home(plan: VehiclePlan) -> None:
    last = len(plan.lines) - 1
    v = view(plan, Progress(last, 5.0))
    assert v.task is None and v.next_task is None and v.rejoin_line_index is None
    assert v.next_waypoint_m == plan.end_m
    end = view(plan, Progress(last, 1e9))
    assert end.remaining_length_m == 0.0 and end.pose.xyz == pytest.approx(plan.end_m)


def test_progress_at_the_end_of_a_line_is_the_start_of_the_next(plan: VehiclePlan) -> None:
    p = plan.normalise(Progress(1, plan.lines[1].length_m))
    assert p == Progress(2, 0.0)
    assert view(plan, Progress(1, 500.0)).line_index == 2
    p3 = plan.progress_at(float(plan.cumulative_m[3]) + 7.0)
    assert p3.line_index == 3 and p3.along_m == pytest.approx(7.0)


def test_position_along_a_mapping_line(plan: VehiclePlan) -> None:
    pose = plan.position_at(Progress(1, 200.0))
    assert pose.xyz == pytest.approx((600.0, 300.0, 120.0))
    assert pose.heading_rad == pytest.approx(0.0) and pose.pitch_rad == pytest.approx(0.0)
    back = plan.position_at(Progress(3, 100.0))
    assert back.xyz == pytest.approx((800.0, 480.0, 120.0))
    assert abs(back.heading_rad) == pytest.approx(math.pi)


def test_remaining_length_decreases_as_the_vehicle_flies(plan: VehiclePlan) -> None:
    s = np.linspace(0.0, plan.length_m, 50)
    rem = [plan.remaining_length_m(plan.progress_at(x)) for x in s]
    assert np.allclose(rem, plan.length_m - s)
    assert plan.remaining_time_s(plan.progress_at(100.0)) == pytest.approx((plan.length_m - 100.0) / 18.0)


# ---- locate ------------------------------------------------------------------------------------------
def test_locate_finds_the_progress_of_a_point_on_the_path(plan: VehiclePlan) -> None:
    rng = np.random.default_rng(3)
    for s in rng.uniform(0.0, plan.length_m, 40):
        p = plan.progress_at(float(s))
        hint = plan.progress_at(max(0.0, float(s) - 30.0))
        found = locate(plan, plan.position_at(p).xyz, hint)
        assert plan.distance_m(found) == pytest.approx(s, abs=0.05)


def test_locate_projects_an_off_track_position(plan: VehiclePlan) -> None:
    found = locate(plan, (650.0, 312.0, 125.0), Progress(1, 0.0))
    assert found.line_index == 1 and found.along_m == pytest.approx(250.0)
    assert math.dist(plan.position_at(found).xyz, (650.0, 312.0, 125.0)) == pytest.approx(13.0)


def test_locate_with_a_hint_does_not_jump_to_a_crossing_part_of_the_path(vehicle: Vehicle) -> None:
    # a leg that comes back over its own start: without a hint the nearest point is ambiguous
    a = Line("mapping", "A1", (0.0, 0.0, 100.0), (1000.0, 0.0, 100.0), 0.0, 0.0)
    turn = u_turn("A1", a.end_m, 100.0, 0.0, True)
    b = Line("mapping", "A1", turn.end_m, (0.0, 200.0, 100.0), math.pi, math.pi)
    c = Line("navigation", None, b.end_m, (500.0, -300.0, 100.0), math.pi, 0.0)
    p = VehiclePlan("U1", (a, turn, b, c), 18.0)
    # (500, 0) is flown on line 0 and crossed again on the leg home (line 3)
    late = locate(p, (500.0, 0.0, 100.0), Progress(3, 100.0))
    early = locate(p, (500.0, 0.0, 100.0), Progress(0, 400.0))
    assert early.line_index == 0 and early.along_m == pytest.approx(500.0)
    assert late.line_index == 3


# ---- point tasks -----------------------------------------------------------------------------------
TARGET = (1200.0, 900.0, 0.0)


def test_insertion_adds_the_orbit_and_about_the_detour(plan: VehiclePlan, vehicle: Vehicle) -> None:
    new = insert_point_task(plan, vehicle, "D1", TARGET, 100.0, 60.0, leg_index=6)
    assert new.tasks == ("A1", "D1", "A2")
    assert new.point_tasks == frozenset({"D1"})
    (k,) = new.task_lines("D1")
    orbit = new.lines[k]
    assert orbit.kind == "mapping" and new.accounting_kind(k) == "close_in"
    assert new.lines[k - 1].kind == "navigation" and new.lines[k - 1].task == "D1"
    assert new.lines[k + 1].kind == "navigation" and new.lines[k + 1].task == "A2"
    assert orbit.length_m == pytest.approx(18.0 * 60.0)
    assert new.close_in_m == pytest.approx(1080.0) and new.close_in_s == pytest.approx(60.0)
    assert orbit.path_m is not None
    r = np.hypot(orbit.path_m[:, 0] - TARGET[0], orbit.path_m[:, 1] - TARGET[1])
    assert np.allclose(r, 100.0)
    assert np.allclose(orbit.path_m[:, 2], plan.lines[6].start_m[2])
    extra = new.length_m - plan.length_m
    leg = plan.lines[6]
    straight_detour = math.dist(leg.start_m, (*TARGET[:2], leg.start_m[2])) + math.dist(
        (*TARGET[:2], leg.start_m[2]), leg.end_m) - math.dist(leg.start_m, leg.end_m)
    # the orbit plus the detour, within a couple of turn circles of the straight-line estimate
    assert 1080.0 < extra < 1080.0 + straight_detour + 4 * math.pi * vehicle.turn_radius_m
    for a, b in zip(new.lines[:-1], new.lines[1:], strict=True):
        assert math.dist(a.end_m, b.start_m) < 1e-6
        assert abs(wrap_angle_rad(a.end_heading_rad - b.start_heading_rad)) < 1e-6


def test_an_orbit_tighter_than_the_turn_radius_is_flown_at_the_turn_radius(
    plan: VehiclePlan, vehicle: Vehicle,
) -> None:
    new = insert_point_task(plan, vehicle, "D1", TARGET, 40.0, 30.0, leg_index=6)
    orbit = new.lines[new.task_lines("D1")[0]]
    assert orbit.path_m is not None
    r = np.hypot(orbit.path_m[:, 0] - TARGET[0], orbit.path_m[:, 1] - TARGET[1])
    assert np.allclose(r, vehicle.turn_radius_m) and orbit_radius_m(vehicle, 40.0) == vehicle.turn_radius_m


def test_removal_restores_the_original_plan(plan: VehiclePlan, vehicle: Vehicle) -> None:
    new = insert_point_task(plan, vehicle, "D1", TARGET, 100.0, 60.0, leg_index=6)
    back = remove_point_task(new, vehicle, "D1")
    assert back.tasks == plan.tasks and back.point_tasks == frozenset()
    assert [ln.kind for ln in back.lines] == [ln.kind for ln in plan.lines]
    assert back.length_m == pytest.approx(plan.length_m, abs=1e-6)


def test_insertion_into_the_leg_being_flown_starts_from_the_current_position(
    plan: VehiclePlan, vehicle: Vehicle,
) -> None:
    now = Progress(6, 300.0)
    here = plan.position_at(now)
    new = insert_point_task(plan, vehicle, "D1", TARGET, 100.0, 60.0, leg_index=6, progress=now)
    # what is flown is kept, so the vehicle's progress means the same place in the new plan
    assert new.position_at(now).xyz == pytest.approx(here.xyz, abs=0.01)
    assert new.distance_m(now) == pytest.approx(plan.distance_m(now))
    assert new.lines[:6] == plan.lines[:6]
    v = view(new, now)
    assert v.task == "D1" and v.line.start_m == pytest.approx(here.xyz, abs=0.01)
    assert v.line.start_heading_rad == pytest.approx(here.heading_rad, abs=1e-3)
    back = remove_point_task(new, vehicle, "D1", progress=now)
    # the rest of a shortest path is a shortest path: re-joining from here costs what remained
    assert back.remaining_length_m(now) == pytest.approx(plan.remaining_length_m(now), abs=1.0)


def test_removal_while_orbiting_joins_from_the_current_position(plan: VehiclePlan, vehicle: Vehicle) -> None:
    new = insert_point_task(plan, vehicle, "D1", TARGET, 100.0, 60.0, leg_index=6)
    k = new.task_lines("D1")[0]
    now = Progress(k, 200.0)
    here = new.position_at(now)
    back = remove_point_task(new, vehicle, "D1", progress=now)
    assert "D1" not in back.tasks and back.point_tasks == frozenset()
    assert back.distance_m(now) == pytest.approx(new.distance_m(now))
    assert back.position_at(now).xyz == pytest.approx(here.xyz, abs=0.01)
    with pytest.raises(PlanError, match="already measured"):
        remove_point_task(new, vehicle, "D1", progress=Progress(k + 1, 1.0))


def test_a_point_task_lost_and_won_again_goes_back_into_the_plan(plan: VehiclePlan, vehicle: Vehicle) -> None:
    # D2 cuts the leg being flown towards D1: the flown stub now leads to D2, not D1, so after D1 is
    # removed no line names it and it can be inserted again
    p1 = insert_point_task(plan, vehicle, "D1", TARGET, 100.0, 60.0, leg_index=6)
    now = Progress(6, 0.4 * p1.lines[6].length_m)
    p2 = insert_point_task(p1, vehicle, "D2", (300.0, 900.0, 0.0), 100.0, 60.0, leg_index=6, progress=now)
    assert p2.lines[6].length_m == pytest.approx(now.along_m) and p2.lines[6].task == "D2"
    assert p2.tasks[:3] == ("A1", "D2", "D1")
    p3 = remove_point_task(p2, vehicle, "D1", now)
    assert all(ln.task != "D1" for ln in p3.lines) and p3.point_tasks == {"D2"}
    home_leg = p3.navigation_legs()[-1]
    p4 = insert_point_task(p3, vehicle, "D1", TARGET, 100.0, 60.0, leg_index=home_leg, progress=now)
    assert p4.point_tasks == {"D1", "D2"} and p4.distance_m(now) == pytest.approx(p2.distance_m(now))
    # removing the task the stub leads to relabels the stub with what follows
    p5 = remove_point_task(p3, vehicle, "D2", now)
    assert all(ln.task != "D2" for ln in p5.lines) and p5.tasks == plan.tasks
    assert p5.lines[6].task == p5.lines[7].task == plan.lines[6].task


def test_a_point_task_goes_only_into_a_remaining_navigation_line(plan: VehiclePlan, vehicle: Vehicle) -> None:
    with pytest.raises(PlanError, match="mapping line"):
        insert_point_task(plan, vehicle, "D1", TARGET, 100.0, 60.0, leg_index=1)
    with pytest.raises(PlanError, match="maneuver line"):
        insert_point_task(plan, vehicle, "D1", TARGET, 100.0, 60.0, leg_index=2)
    with pytest.raises(PlanError, match="already flown"):
        insert_point_task(plan, vehicle, "D1", TARGET, 100.0, 60.0, leg_index=0, progress=Progress(3, 0.0))
    with pytest.raises(PlanError, match="not a line"):
        insert_point_task(plan, vehicle, "D1", TARGET, 100.0, 60.0, leg_index=99)
    with pytest.raises(PlanError, match="already in the plan"):
        insert_point_task(plan, vehicle, "A2", TARGET, 100.0, 60.0, leg_index=6)
    with pytest.raises(PlanError, match="not a point task"):
        remove_point_task(plan, vehicle, "A1")


@pytest.mark.parametrize("target", [TARGET, (300.0, 900.0, 0.0), (2000.0, 300.0, 0.0), (700.0, 500.0, 0.0)])
def test_dubins_insertion_costs_are_close_to_the_exact_ones(
    plan: VehiclePlan, vehicle: Vehicle, target: tuple[float, float, float],
) -> None:
    costs = insertion_costs(plan, vehicle, target, 100.0, 60.0, Progress(0, 0.0))
    exact = [insert_point_task(plan, vehicle, "D1", target, 100.0, 60.0, leg).length_m - plan.length_m
             for leg in plan.navigation_legs()]
    assert costs.shape == (3,)
    assert costs == pytest.approx(exact, abs=1e-6)
    rough = insertion_costs(plan, vehicle, target, 100.0, 60.0, Progress(0, 0.0), method="dubins2d")
    assert rough == pytest.approx(exact, abs=60.0)


def test_insertion_costs_per_leg(plan: VehiclePlan, vehicle: Vehicle) -> None:
    straight = insertion_costs(plan, vehicle, TARGET, 100.0, 60.0, Progress(0, 0.0), method="straight")
    assert np.all(straight >= 1080.0 - 1e-9)
    # the leg from A1 to A2 passes over the target: by the straight-line estimate it is the cheapest
    assert int(np.argmin(straight)) == 1
    later = insertion_costs(plan, vehicle, TARGET, 100.0, 60.0, Progress(7, 0.0))
    assert later[0] == math.inf and later[1] == math.inf and math.isfinite(later[2])
    with pytest.raises(PlanError, match="method"):
        insertion_costs(plan, vehicle, TARGET, 100.0, 60.0, method="magic")


def test_insertion_cost_of_the_leg_being_flown_is_measured_from_here(
    plan: VehiclePlan, vehicle: Vehicle,
) -> None:
    leg = plan.lines[6]
    now = Progress(6, leg.length_m / 2)
    costs = insertion_costs(plan, vehicle, TARGET, 100.0, 60.0, now)
    exact = insert_point_task(plan, vehicle, "D1", TARGET, 100.0, 60.0, 6, now).length_m - plan.length_m
    assert costs[0] == math.inf and costs[1] == pytest.approx(exact, abs=1e-6)
    costs = insertion_costs(plan, vehicle, TARGET, 100.0, 60.0, now, method="straight")
    here = np.array(plan.position_at(now).xyz)
    o = np.array([TARGET[0], TARGET[1], here[2]])
    expected = np.linalg.norm(o - here) + np.linalg.norm(np.array(leg.end_m) - o) + 1080.0 - np.linalg.norm(
        np.array(leg.end_m) - here)
    assert costs[0] == math.inf and costs[1] == pytest.approx(expected)


def test_an_idle_vehicle_can_take_a_point_task(vehicle: Vehicle) -> None:
    idle = build_vehicle_plan(vehicle, [])
    new = insert_point_task(idle, vehicle, "D1", TARGET, 100.0, 60.0, leg_index=0, progress=Progress(0, 0.0))
    assert new.tasks == ("D1",) and new.lines[-1].end_m == vehicle.start_m and new.lines[-1].task is None
    assert new.length_m > 2 * (math.dist(vehicle.start_m[:2], TARGET[:2]) - 100.0) + 1080.0


def test_a_plan_from_real_coverage_layouts_joins_with_continuous_headings(vehicle: Vehicle) -> None:
    from common.coverage import layout_area
    from common.types import Area

    square = ((400.0, 300.0), (900.0, 300.0), (900.0, 700.0), (400.0, 700.0))
    a3 = Area("A3", square, 120.0, frozenset({"rgb"}))
    a7 = Area("A7", ((1500.0, 1000.0), (2100.0, 1100.0), (1900.0, 1600.0)), 110.0, frozenset({"rgb"}))
    layouts = [layout_area(a3, vehicle, 0), layout_area(a7, vehicle, 1)]
    p = build_vehicle_plan(vehicle, layouts)
    assert p.tasks == ("A3", "A7")
    assert p.mapping_m == pytest.approx(sum(lay.mapping_length_m for lay in layouts))
    for a, b in zip(p.lines[:-1], p.lines[1:], strict=True):
        assert math.dist(a.end_m, b.start_m) < 1e-6
        assert abs(wrap_angle_rad(a.end_heading_rad - b.start_heading_rad)) < 1e-6
    assert p.lines[-1].end_m == vehicle.start_m and p.lines[-1].task is None
