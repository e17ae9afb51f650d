"""The receding-horizon optimiser: closed-loop avoidance, encounters, infeasibility, limits, pruning."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.keepout import ZoneSet
from common.kinematics import Limits, rollout, step
from common.safety import NeighbourTrack, judge_safe
from common.types import NoFlyZone, Obstacle
from companion.rhc import (
    RhcParams,
    RhcResult,
    classify_encounter,
    control_grid,
    gives_way,
    solve,
)

FW = Limits(20.0, math.radians(12), math.radians(8), math.radians(-15), math.radians(20))  # rho ~95 m
MR = Limits(12.0, math.radians(30), math.radians(20), math.radians(-30), math.radians(30))  # rho ~23 m
RS_FW, RS_MR = 60.0, 30.0
P = RhcParams()


def _fine(state: np.ndarray, u: np.ndarray, dt: float, lim: Limits, n: int = 10) -> list[np.ndarray]:
    """The flown path of one step, densely (model (1) is an exact arc per step)."""
    return [step(state, u, dt * (i + 1) / n, lim)[:3] for i in range(n)]


def _fly(
    state: Sequence[float],
    target: Sequence[float],
    obstacles: list[Obstacle],
    lim: Limits,
    rs: float,
    params: RhcParams = P,
    max_steps: int = 200,
    seen: Callable[[np.ndarray], list[Obstacle]] | None = None,
    zones: ZoneSet | None = None,
) -> tuple[np.ndarray, list[RhcResult], np.ndarray]:
    """Closed loop: solve, apply the first control through model (1), repeat until at the target."""
    s = np.asarray(state, dtype=float)
    u = np.zeros(2)
    res: RhcResult | None = None
    track, results = [s[:3]], []
    for k in range(max_steps):
        known = obstacles if seen is None else seen(s)
        res = solve(s, lim, target, known, [], rs, k * params.dt_s, params, u, warm_start=res, zones=zones)
        results.append(res)
        u = res.first_control
        track.extend(_fine(s, u, params.dt_s, lim))
        s = step(s, u, params.dt_s, lim)
        if np.linalg.norm(s[:3] - np.asarray(target)) < 40.0:
            break
    return np.array(track), results, s


# ------------------------------------------------------------------------------------ single vehicle


@pytest.mark.parametrize(
    "obstacle",
    [Obstacle("ball", (600.0, 10.0, 100.0), 80.0),
     Obstacle("tower", (600.0, -15.0, 0.0), 70.0, height_m=300.0)],
    ids=["sphere", "cylinder"],
)
def test_steers_around_an_obstacle_on_the_straight_line_and_reaches_the_target(obstacle: Obstacle) -> None:
    target = (1400.0, 0.0, 100.0)
    straight = judge_safe([[0, 0, 100], target], None, [obstacle], [], RS_FW, max_gap_m=2.0)
    assert not straight.safe  # the direct line goes through it
    track, results, end = _fly([0, 0, 100, 0, 0], target, [obstacle], FW, RS_FW)
    v = judge_safe(track, None, [obstacle], [], RS_FW, max_gap_m=1.0)
    assert v.safe, v
    assert v.min_clearance_m < 3 * RS_FW  # it goes round, not miles away
    assert np.linalg.norm(end[:3] - target) < 40.0
    assert all(r.feasible for r in results)  # once feasible, always feasible (escape circles)
    assert len(results) < 1.25 * 1400.0 / (20.0 * P.dt_s)  # little detour


def test_a_late_obstacle_inside_two_safety_radii_is_still_avoided_by_an_agile_vehicle() -> None:
    obstacle = Obstacle("mast", (300.0, 8.0, 0.0), 25.0, height_m=200.0)
    target = (600.0, 0.0, 60.0)

    revealed_at: list[float] = []

    def seen(s: np.ndarray) -> list[Obstacle]:  # sensed only once its surface is < 2 R^s away
        gap = math.hypot(s[0] - 300.0, s[1] - 8.0) - 25.0
        if gap < 2 * RS_MR:
            revealed_at.append(gap)
            return [obstacle]
        return []

    track, results, end = _fly([0, 0, 60, 0, 0], target, [obstacle], MR, RS_MR, seen=seen)
    assert RS_MR < revealed_at[0] < 2 * RS_MR
    assert judge_safe(track, None, [obstacle], [], RS_MR, max_gap_m=0.5).safe
    assert all(r.feasible for r in results)
    assert np.linalg.norm(end[:3] - target) < 40.0


def test_an_unavoidable_late_obstacle_is_reported_not_flown_through() -> None:
    # a fixed wing (turn radius 95 m) that first sees a wall 100 m ahead cannot keep 60 m from it
    wall = [Obstacle(f"w{i}", (180.0, y, 0.0), 80.0, height_m=400.0)
            for i, y in enumerate(range(-400, 401, 100))]
    res = solve([0, 0, 100, 0, 0], FW, (1000, 0, 100), wall, [], RS_FW, 0.0)
    assert not res.feasible and "hold off" in res.reason
    # the emergency manoeuvre it returns is the best it can do: it turns hard rather than flying on
    assert abs(res.first_control[0]) == pytest.approx(math.radians(12))
    ahead = rollout([0, 0, 100, 0, 0], np.zeros((3, 2)), P.dt_s, FW)[:, :3]
    straight = judge_safe(ahead, None, wall, [], RS_FW)
    assert res.min_clearance_m > straight.min_clearance_m


def test_obstacles_that_leave_no_gap_make_the_problem_infeasible() -> None:
    # a multirotor boxed in by a ring of towers (gaps of 21 m, it needs 2 x 30 m) too tight to loiter in
    ring = [Obstacle(f"r{i}", (80 * math.cos(a), 80 * math.sin(a), 0.0), 20.0, height_m=500.0)
            for i, a in enumerate(np.linspace(0, 2 * np.pi, 8, endpoint=False))]
    res = solve([0, 0, 50, 0, 0], MR, (500, 0, 50), ring, [], RS_MR, 0.0)
    assert not res.feasible
    assert res.min_clearance_m < RS_MR
    # with the ring opened (two towers removed: a 130 m gap, room to pass and then to circle) it goes
    opened = solve([0, 0, 50, 0, 0], MR, (500, 0, 50), ring[2:], [], RS_MR, 0.0)
    assert opened.feasible and opened.min_margin_m >= 0.0


# --------------------------------------------------------------------------------------- two vehicles


def _fly_pair(
    starts: list[list[float]],
    targets: list[tuple[float, float, float]],
    ids: list[str],
    lim: Limits,
    rs: float,
) -> tuple[np.ndarray, list[np.ndarray], list[RhcResult]]:
    """Both vehicles run the optimiser; each broadcasts [now, its predicted states, its target at ETA]."""
    s = [np.asarray(x, dtype=float) for x in starts]
    u = [np.zeros(2), np.zeros(2)]
    res: list[RhcResult | None] = [None, None]
    tracks: list[list[np.ndarray]] = [[s[0][:3]], [s[1][:3]]]
    all_results: list[RhcResult] = []
    v = float(np.asarray(lim.speed_m_s))
    for k in range(200):
        t = k * P.dt_s
        plans = []
        for i in range(2):
            pts, ts = [s[i][:3]], [t]
            prev = res[i]
            if prev is not None:
                pts += list(prev.states[1:, :3])
                ts += list(prev.times_s[1:])
            pts.append(np.asarray(targets[i], dtype=float))
            ts.append(ts[-1] + float(np.linalg.norm(pts[-1] - pts[-2])) / v)
            plans.append(NeighbourTrack(ids[i], np.array(ts), np.array(pts)))
        res = [solve(s[i], lim, targets[i], [], [plans[1 - i]], rs, t, P, u[i], own_id=ids[i],
                     warm_start=res[i]) for i in range(2)]
        for i in range(2):
            r = res[i]
            assert r is not None
            all_results.append(r)
            u[i] = r.first_control
            tracks[i].extend(_fine(s[i], u[i], P.dt_s, lim))
            s[i] = step(s[i], u[i], P.dt_s, lim)
        if all(np.linalg.norm(s[i][:3] - targets[i]) < 40.0 for i in range(2)):
            break
    a, b = np.array(tracks[0]), np.array(tracks[1])
    return np.linalg.norm(a - b, axis=1), [s[0], s[1]], all_results


def test_head_on_encounter_keeps_separation_and_both_arrive() -> None:
    targets = [(2000.0, 0.0, 100.0), (0.0, 0.0, 100.0)]
    sep, ends, results = _fly_pair([[0, 0, 100, 0, 0], [2000, 0, 100, math.pi, 0]], targets, ["U1", "U2"], FW,
                                   RS_FW)
    assert sep.min() >= RS_FW
    assert all(r.feasible for r in results)
    assert all(np.linalg.norm(e[:3] - t) < 40.0 for e, t in zip(ends, targets, strict=True))


@pytest.mark.parametrize("ids", [["U1", "U2"], ["U2", "U1"]])
def test_crossing_encounter_keeps_separation_whoever_gives_way(ids: list[str]) -> None:
    targets = [(2000.0, 0.0, 100.0), (1000.0, 1000.0, 100.0)]
    sep, ends, _ = _fly_pair([[0, 0, 100, 0, 0], [1000, -1000, 100, math.pi / 2, 0]], targets, ids, FW, RS_FW)
    assert sep.min() >= RS_FW
    assert all(np.linalg.norm(e[:3] - t) < 40.0 for e, t in zip(ends, targets, strict=True))


def test_priority_rule_is_one_total_order_and_picks_the_pass_astern_side() -> None:
    assert gives_way("U10", "U9") and not gives_way("U9", "U10")
    assert gives_way("U2", "U1") != gives_way("U1", "U2")
    # head-on: the give-way vehicle turns right
    e = classify_encounter("U2", (0, 0, 0), (20, 0, 0), "U1", (1000, 0, 0), (-20, 0, 0), 60.0)
    assert e.collision_course and e.give_way and e.turn_sign == -1 and e.t_cpa_s == pytest.approx(25.0)
    # the other comes from our left (west) heading east, we head north: pass astern = turn left
    e = classify_encounter("U2", (0, -500, 0), (0, 20, 0), "U1", (-500, 0, 0), (20, 0, 0), 60.0)
    assert e.collision_course and e.turn_sign == 1
    e = classify_encounter("U1", (0, -500, 0), (0, 20, 0), "U2", (-500, 0, 0), (20, 0, 0), 60.0)
    assert e.collision_course and not e.give_way
    # diverging tracks are no encounter
    e = classify_encounter("U2", (0, 0, 0), (20, 0, 0), "U1", (-200, 0, 0), (-20, 0, 0), 60.0)
    assert not e.collision_course


# ------------------------------------------------------------------------------- limits and the search


def _objective(state: np.ndarray, seq: np.ndarray, target: np.ndarray, u0: np.ndarray, lim: Limits,
               params: RhcParams, rs: float) -> float:
    """J of one sequence, computed independently from the paper's formula (no obstacles, no bias)."""
    states = rollout(state, seq, params.dt_s, lim)
    d0 = float(np.linalg.norm(target - state[:3]))
    eps = max(params.eps_attract_min_m, params.eps_attract_frac * d0)
    k_a = params.k_attract * eps / rs
    ja = np.sum(k_a * np.exp(-np.sum((states[:, :3] - target) ** 2, axis=1) / (2 * eps**2)))
    rates = np.array([lim.max_turn_rate_rad_s, lim.max_pitch_rate_rad_s], dtype=float)
    du = np.diff(np.vstack([u0, seq]), axis=0) / rates
    return float(params.chi_attract * ja - params.chi_smooth * np.sum(du**2))


def test_the_tree_search_finds_the_brute_force_best_sequence() -> None:
    params = RhcParams(horizon_steps=2, n_turn=3, n_pitch=3, terminal_escape=False)
    state, target, u0 = np.array([0, 0, 100, 0.3, 0.0]), np.array([300.0, 200.0, 130.0]), np.array([0.1, 0.0])
    grid = control_grid(FW, params)
    best = max(itertools.product(range(len(grid)), repeat=2),
               key=lambda ij: _objective(state, grid[list(ij)], target, u0, FW, params, RS_FW))
    res = solve(state, FW, target, [], [], RS_FW, 0.0, params, u0)
    assert tuple(res.indices) == best
    assert res.objective == pytest.approx(_objective(state, grid[list(best)], target, u0, FW, params, RS_FW))


def test_a_wide_beam_is_the_exhaustive_search() -> None:
    obs = [Obstacle("o", (120.0, 30.0, 100.0), 40.0)]
    ex = solve([0, 0, 100, 0, 0], FW, (500, 0, 100), obs, [], RS_FW, 0.0, RhcParams())
    beam = solve([0, 0, 100, 0, 0], FW, (500, 0, 100), obs, [], RS_FW, 0.0,
                 RhcParams(exhaustive_max_steps=1, beam_width=10**6))
    assert not beam.exhaustive and tuple(ex.indices) == tuple(beam.indices)


@settings(max_examples=40, deadline=None)
@given(st.floats(-15, 20), st.floats(-200, 200), st.sampled_from([2, 3, 5]))
def test_pitch_limits_hold_in_every_returned_sequence(pitch_deg: float, dz: float, m: int) -> None:
    params = RhcParams(horizon_steps=m, beam_width=64)
    s = np.array([0.0, 0.0, 300.0, 0.0, math.radians(pitch_deg)])
    res = solve(s, FW, (400.0, 0.0, 300.0 + dz), [], [], RS_FW, 0.0, params)
    pitch = np.concatenate([[s[4]], res.states[:, 4]])
    commanded = pitch[:-1] + res.controls[:, 1] * params.dt_s  # what the rates ask for, before any clip
    lo, hi = math.radians(-15), math.radians(20)
    assert np.all(commanded >= lo - 1e-9) and np.all(commanded <= hi + 1e-9)
    assert np.all(np.abs(res.controls[:, 0]) <= math.radians(12) + 1e-12)


@st.composite
def _clutter(draw: st.DrawFn) -> list[Obstacle]:
    n = draw(st.integers(1, 6))
    out = []
    for i in range(n):
        x, y = draw(st.floats(40, 400)), draw(st.floats(-250, 250))
        r = draw(st.floats(10, 60))
        if draw(st.booleans()):
            out.append(Obstacle(f"c{i}", (x, y, 0.0), r, height_m=draw(st.floats(50, 300))))
        else:
            out.append(Obstacle(f"s{i}", (x, y, draw(st.floats(50, 150))), r))
    return out


@settings(max_examples=25, deadline=None)
@given(_clutter(), st.sampled_from([4, 5]), st.floats(-1.0, 1.0))
def test_pruned_long_horizon_solutions_are_never_unsafe(
    obstacles: list[Obstacle], m: int, heading: float
) -> None:
    params = RhcParams(horizon_steps=m, beam_width=48)
    s = np.array([0.0, 0.0, 100.0, heading, 0.0])
    if not judge_safe([s[:3]], None, obstacles, [], RS_FW).safe:
        return
    res = solve(s, FW, (600.0, 0.0, 100.0), obstacles, [], RS_FW, 0.0, params)
    assert not res.exhaustive
    if res.feasible:
        cur, flown = s, []
        for u in res.controls:
            flown += _fine(cur, u, params.dt_s, FW, 20)
            cur = step(cur, u, params.dt_s, FW)
        assert judge_safe(np.array(flown), None, obstacles, [], RS_FW).safe


def test_growing_the_horizon_as_alg2_does_keeps_a_feasible_plan_feasible() -> None:
    obs = [Obstacle("o", (400.0, 0.0, 100.0), 60.0), Obstacle("t", (520.0, 200.0, 0.0), 50.0, height_m=300.0)]
    s = np.array([0.0, 0.0, 100.0, 0.0, 0.0])
    res = solve(s, FW, (900, 0, 100), obs, [], RS_FW, 0.0, RhcParams(horizon_steps=3))
    u = res.first_control
    for m in (4, 5):  # next state, one step longer, warm-started from the last solution
        s = step(s, u, P.dt_s, FW)
        res = solve(s, FW, (900, 0, 100), obs, [], RS_FW, 0.0, RhcParams(horizon_steps=m, beam_width=32), u,
                    warm_start=res)
        assert res.feasible and len(res.controls) == m
        u = res.first_control


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="horizon_steps"):
        RhcParams(horizon_steps=0)
    with pytest.raises(ValueError, match="dt_s"):
        RhcParams(dt_s=0.0)
    with pytest.raises(ValueError, match="eps_repulse_m"):
        RhcParams(eps_repulse_m=-1.0)


# ------------------------------------------------------------------------------------- no-fly zones


def test_a_no_fly_zone_across_the_way_is_gone_round_keeping_the_safety_radius() -> None:
    """A zone (a vertical prism: every altitude) lies across the straight way to the target: the
    optimiser's flight goes round it, ``R^s`` from its polygon, and gets there."""
    zones = ZoneSet.of([NoFlyZone("NF1", ((500.0, -150.0), (800.0, -150.0), (800.0, 120.0), (500.0, 120.0)))])
    track, results, _ = _fly([0, 0, 100, 0, 0], (1400.0, 0.0, 100.0), [], FW, RS_FW, max_steps=100,
                             zones=zones)
    d = zones.signed_distance(track)[:, 0]
    assert float(d.min()) >= RS_FW - 1.0
    assert all(r.feasible for r in results)
    assert np.linalg.norm(track[-1] - (1400.0, 0.0, 100.0)) < 40.0
    assert min(r.min_clearance_m for r in results) >= RS_FW - 1.0


def test_from_inside_a_zone_the_emergency_manoeuvre_heads_out() -> None:
    """Inside a zone nothing is safe; the sequence of largest clearance is the one that leaves it
    soonest (the distance is signed: deeper in is worse)."""
    zones = ZoneSet.of([NoFlyZone("NF1", ((-300.0, -40.0), (300.0, -40.0), (300.0, 300.0), (-300.0, 300.0)))])
    res = solve([0, 0, 100, 0, 0], FW, (1000.0, 0.0, 100.0), [], [], RS_FW, 0.0, zones=zones)
    assert not res.feasible
    assert res.first_control[0] < 0.0  # turns right, towards the zone's edge 40 m to the right


def test_zone_signed_distance_is_shapely_distance_to_the_boundary_negative_inside() -> None:
    import shapely

    zs = ZoneSet.of([NoFlyZone("A", ((0, 0), (100, 0), (100, 50), (60, 50), (60, 120), (0, 120)),
                               (((10, 10), (30, 10), (30, 30), (10, 30)),)),
                     NoFlyZone("B", ((300, 300), (400, 310), (350, 420)))])
    p = np.random.default_rng(3).uniform(-50.0, 450.0, (2000, 3))
    want = []
    for g in zs.polygons:
        d = shapely.distance(g.boundary, shapely.points(p[:, 0], p[:, 1]))
        want.append(np.where(shapely.contains_xy(g, p[:, 0], p[:, 1]), -d, d))
    np.testing.assert_allclose(zs.signed_distance(p), np.stack(want, axis=1), atol=1e-9)
    assert zs.signed_distance(p.reshape(20, 100, 3)).shape == (20, 100, 2)
    np.testing.assert_allclose(zs.distance(p), np.maximum(np.stack(want, axis=1), 0.0), atol=1e-9)
    assert zs.subset(np.array([False, True])).ids == ("B",)
