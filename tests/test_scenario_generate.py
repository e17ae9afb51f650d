"""random_scenario: always valid, deterministic for a seed, shaped like the built-in one."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon

from common.generate import key_targets_on_routes, random_scenario
from common.scenario import parse_scenario, parse_scenario_yaml, scenario_to_dict, scenario_to_yaml
from common.types import Scenario, Vehicle


def check_shape(s: Scenario, n_vehicles: int, n_areas: int, n_key_targets: int, n_obstacles: int) -> None:
    assert (len(s.vehicles), len(s.areas), len(s.key_targets), len(s.obstacles)) == (
        n_vehicles, n_areas, n_key_targets, n_obstacles)
    polys = [Polygon(a.polygon_m) for a in s.areas]
    for i, p in enumerate(polys):
        assert p.is_valid and p.area > 0
        assert p.convex_hull.area == pytest.approx(p.area)
        for q in polys[:i]:
            assert p.intersection(q).area == 0.0  # areas never overlap
    for k in s.key_targets:
        assert not any(p.contains(Point(k.position_m[:2])) for p in polys)
    for o in s.obstacles:
        assert not any(p.contains(Point(o.center_m[:2])) for p in polys)
    for a in s.areas:
        assert any(a.mappable_by(v) for v in s.vehicles)
    for k in s.key_targets:
        assert any(k.sensors & v.sensors for v in s.vehicles)


def room_to_turn_apart_m(a: Vehicle, b: Vehicle, look_s: float = 30.0) -> float:
    """The least of (straight-line separation + both vehicles' sideways gain turning away at full rate)
    over the first ``look_s`` after launch."""
    t = np.linspace(0.0, look_s, 601)

    def track(v: Vehicle) -> np.ndarray:
        h = v.start_heading_rad
        heading = np.array([math.cos(h), math.sin(h)])
        return np.asarray(v.start_m[:2])[None, :] + t[:, None] * v.speed_m_s * heading

    gain = sum(v.turn_radius_m * (1.0 - np.cos(np.minimum(v.max_turn_rate_rad_s * t, math.pi / 2)))
               for v in (a, b))
    return float(np.min(np.linalg.norm(track(a) - track(b), axis=1) + gain))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_random_scenarios_are_always_valid_and_round_trip(seed: int) -> None:
    s = random_scenario(np.random.default_rng(seed), name=f"r{seed}")
    assert parse_scenario(scenario_to_dict(s)) == s  # the validator accepts it unchanged
    check_shape(s, 4, 12, 6, 3)
    for i, a in enumerate(s.vehicles):  # launched on courses they can still turn apart from
        for b in s.vehicles[:i]:
            assert room_to_turn_apart_m(a, b) >= max(a.safety_radius_m, b.safety_radius_m) + 20.0 - 0.5
    assert any(sum(a.mappable_by(v) for v in s.vehicles) < len(s.vehicles) for a in s.areas)
    assert {o.is_cylinder for o in s.obstacles} == {True, False}


@settings(max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_vehicles=st.integers(1, 8),
    n_areas=st.integers(1, 16),
    n_key_targets=st.integers(0, 12),
    n_obstacles=st.integers(0, 5),
    jitter=st.sampled_from([0.0, 0.1, 0.3]),
)
def test_random_scenarios_of_other_sizes_are_valid(
    seed: int, n_vehicles: int, n_areas: int, n_key_targets: int, n_obstacles: int, jitter: float
) -> None:
    s = random_scenario(np.random.default_rng(seed), n_vehicles=n_vehicles, n_areas=n_areas,
                        n_key_targets=n_key_targets, n_obstacles=n_obstacles, jitter=jitter)
    assert parse_scenario_yaml(scenario_to_yaml(s)) == s
    check_shape(s, n_vehicles, n_areas, n_key_targets, n_obstacles)


def test_same_seed_same_scenario_other_seed_other_scenario() -> None:
    a = random_scenario(np.random.default_rng(11))
    b = random_scenario(np.random.default_rng(11))
    c = random_scenario(np.random.default_rng(12))
    assert a == b and a != c
    assert random_scenario(np.random.default_rng(11), seed=5).seed == 5


def test_fleet_from_profiles_is_heterogeneous_and_jitter_zero_keeps_the_profiles() -> None:
    s = random_scenario(np.random.default_rng(2), jitter=0.0)
    assert [v.airframe for v in s.vehicles] == ["fixed-wing-a", "multirotor-a", "fixed-wing-b",
                                                "multirotor-b"]
    assert len({v.speed_m_s for v in s.vehicles}) == 4
    assert sorted(v.kind for v in s.vehicles) == ["fixed_wing", "fixed_wing", "multirotor", "multirotor"]
    assert s.vehicles[0].speed_m_s == 20.0


def test_explicit_vehicle_fields() -> None:
    spec = {"speed": 15, "max_turn_rate": 15, "max_pitch_rate": 10, "pitch_limits": [-10, 10],
            "sensing_range": 200, "comm_range": 800, "safety_radius": 40, "swath_width": 80,
            "sensors": ["rgb"], "endurance": 3000, "kind": "multirotor"}
    s = random_scenario(np.random.default_rng(0), fleet=[spec], n_vehicles=2, jitter=0.0)
    assert all(v.speed_m_s == 15 and v.airframe is None and v.kind == "multirotor" for v in s.vehicles)


def test_two_planes_launched_on_converging_courses_are_turned_apart() -> None:
    # safety-s49 as first drawn: U3 154 m from U1, heading north across U1's south-east course; they
    # met 3 s after launch (46 m, R^s 60) in every run, with or without the correction
    from common.generate import _apart_heading

    plane = {"speed": 19.8, "max_turn_rate": 12.0, "safety_radius": 60.0}
    placed = [((2991.0, 2910.0, 121.0, -54.0), plane)]
    turned = _apart_heading(3034.0, 2762.0, 88, plane, placed)
    assert turned != 88
    assert _apart_heading(3034.0, 2762.0, -90, plane, placed) == -90  # heading away: kept as drawn


def test_a_region_too_small_for_the_areas_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="cannot pack"):
        random_scenario(np.random.default_rng(0), width_m=600, height_m=600, n_areas=12)


# ---- key targets where the fleet flies ---------------------------------------------------------------
def _routes(s: Scenario) -> dict[str, np.ndarray]:
    """A stand-in for a pre-plan: each vehicle flies a straight line across the region and back."""
    out = {}
    for i, v in enumerate(s.vehicles):
        y = (i + 1) * s.region.height_m / (len(s.vehicles) + 1)
        out[v.id] = np.array([[100.0, y, 120.0], [s.region.width_m - 100.0, y, 120.0], [100.0, y + 1, 120.0]])
    return out


def _dist_to_route(p: tuple[float, float], route: np.ndarray) -> float:
    a, b = route[:-1, :2], route[1:, :2]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", np.asarray(p) - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - np.asarray(p), axis=1)))


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 12))
def test_key_targets_on_routes_are_within_sensing_reach_of_a_route(seed: int, n: int) -> None:
    base = random_scenario(np.random.default_rng(seed), n_key_targets=0)
    routes = _routes(base)
    s = key_targets_on_routes(np.random.default_rng(seed), base, routes, n)
    assert len(s.key_targets) == n and parse_scenario(scenario_to_dict(s)) == s
    assert (s.vehicles, s.areas, s.obstacles) == (base.vehicles, base.areas, base.obstacles)
    reach = {v.id: math.sqrt(v.sensing_range_m**2 - 120.0**2) for v in s.vehicles}
    orbit = max([120.0] + [v.turn_radius_m for v in s.vehicles])
    for k in s.key_targets:
        xy = (k.position_m[0], k.position_m[1])
        # some vehicle passes within 70 % of its horizontal reach: it senses the target in flight
        assert any(_dist_to_route(xy, routes[vid]) <= 0.7 * reach[vid] + 1.0 for vid in routes)
        assert all(math.dist(xy, o.center_m[:2]) >= o.radius_m + orbit + 30.0 for o in s.obstacles)
        assert any(k.sensors & v.sensors for v in s.vehicles)
    pts = [k.position_m[:2] for k in s.key_targets]
    assert all(math.dist(a, b) >= 150.0 for i, a in enumerate(pts) for b in pts[:i])


def test_half_of_the_key_targets_cluster_on_one_route() -> None:
    base = random_scenario(np.random.default_rng(4), n_key_targets=0)
    routes = _routes(base)
    s = key_targets_on_routes(np.random.default_rng(4), base, routes, 10, cluster_fraction=0.5)
    reach = {v.id: math.sqrt(v.sensing_range_m**2 - 120.0**2) for v in s.vehicles}
    near = [{vid for vid in routes if _dist_to_route(k.position_m[:2], routes[vid]) <= 0.7 * reach[vid] + 1}
            for k in s.key_targets[:5]]
    assert set.intersection(*near)  # the first five lie along one vehicle's route
    with pytest.raises(ValueError, match="no vehicle"):
        key_targets_on_routes(np.random.default_rng(0), base, {"X9": routes["U1"]}, 3)
