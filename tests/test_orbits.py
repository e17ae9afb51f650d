"""Safe close-in orbits next to obstacles (common.orbits): the orbit returned keeps R^s + the
correction's margin from every obstacle and keeps the target in sensor range all round."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.orbits import OrbitParams, SafeOrbit, keep_clearance_m, orbit_points, safe_orbit
from common.safety import ObstacleSet
from common.scenario import builtin_scenario
from common.types import Obstacle, Vehicle

SC = builtin_scenario()
FIXED_WING = SC.vehicle("U1")  # turn radius 95 m, R^s 60 m, R^p 300 m
MULTIROTOR = SC.vehicle("U4")  # turn radius 16 m, R^s 25 m, R^p 180 m
TARGET = (1000.0, 1000.0, 0.0)
ALT = 120.0


def _check(orbit: SafeOrbit, vehicle: Vehicle, obstacles: list[Obstacle], target=TARGET) -> None:
    """Sampled all round: every point keeps R^s + margin and sees the target."""
    pts = orbit_points(orbit, 720)
    clear = ObstacleSet.of(obstacles).clearance(pts).min() if obstacles else math.inf
    assert clear >= keep_clearance_m(orbit.radius_m, vehicle, OrbitParams()) - 1e-6
    assert clear >= vehicle.safety_radius_m
    rng = np.linalg.norm(pts - np.asarray(target), axis=1).max()
    assert rng <= vehicle.sensing_range_m
    assert orbit.radius_m >= vehicle.turn_radius_m - 1e-9
    assert orbit.time_s == 60.0


def test_the_nominal_orbit_is_kept_when_no_obstacle_is_near() -> None:
    far = [Obstacle("O", (1600.0, 1000.0, 0.0), 50.0, 300.0)]
    for obstacles in ([], far):
        orbit = safe_orbit(TARGET, 120.0, 60.0, FIXED_WING, obstacles, ALT)
        assert orbit is not None and orbit.nominal
        assert orbit.centre_m == (TARGET[0], TARGET[1], ALT)
        assert orbit.radius_m == 120.0
    # a survey radius under the turn radius is flown at the turn radius, as common.plan does
    small = safe_orbit(TARGET, 50.0, 60.0, FIXED_WING, far, ALT)
    assert small is not None and small.nominal and small.radius_m == pytest.approx(FIXED_WING.turn_radius_m)


@pytest.mark.parametrize("vehicle", [FIXED_WING, MULTIROTOR], ids=["fixed-wing", "multirotor"])
def test_a_tower_beside_the_target_moves_the_orbit_clear_of_it_with_the_target_still_in_view(vehicle) -> None:
    tower = [Obstacle("T", (TARGET[0] + 130.0, TARGET[1], 0.0), 30.0, 300.0)]  # 10 m off the nominal circle
    nominal_clear = ObstacleSet.of(tower).circle_clearance(np.array(TARGET[:2]), np.array(120.0),
                                                          np.array(ALT)).min()
    assert nominal_clear < vehicle.safety_radius_m  # the design's orbit breaks R^s
    orbit = safe_orbit(TARGET, 120.0, 60.0, vehicle, tower, ALT)
    assert orbit is not None and not orbit.nominal
    _check(orbit, vehicle, tower)
    # moved away from the tower, not towards it
    assert orbit.centre_m[0] < TARGET[0]


def test_a_sphere_at_orbit_altitude_is_avoided_and_one_far_below_is_not() -> None:
    sphere = [Obstacle("S", (TARGET[0], TARGET[1] + 120.0, ALT), 25.0)]
    orbit = safe_orbit(TARGET, 120.0, 60.0, MULTIROTOR, sphere, ALT)
    assert orbit is not None and not orbit.nominal
    _check(orbit, MULTIROTOR, sphere)
    low = [Obstacle("S", (TARGET[0], TARGET[1] + 120.0, ALT - 120.0), 25.0)]
    assert safe_orbit(TARGET, 120.0, 60.0, MULTIROTOR, low, ALT).nominal  # type: ignore[union-attr]


def test_a_target_inside_a_keep_out_with_too_short_a_sensing_range_has_no_orbit() -> None:
    # the target 20 m inside a tower of radius 130: every circle clear of it is out of the multirotor's
    # sensor range (R^p 180 m at 120 m above the target)
    tower = [Obstacle("T", (TARGET[0] + 20.0, TARGET[1], 0.0), 130.0, 300.0)]
    assert safe_orbit(TARGET, 120.0, 60.0, MULTIROTOR, tower, ALT) is None
    # ... and with a longer sensor range there is one (round the tower)
    long_range = Vehicle(**{**MULTIROTOR.__dict__, "sensing_range_m": 400.0})
    orbit = safe_orbit(TARGET, 120.0, 60.0, long_range, tower, ALT)
    assert orbit is not None
    _check(orbit, long_range, tower)


def test_a_smaller_safety_radius_and_turn_radius_get_an_orbit_where_larger_ones_do_not() -> None:
    # the target 40 m from a tower's wall: inside the fixed wing's keep-out (R^s 60 m), outside the
    # multirotor's (25 m); the fixed wing cannot fit its 95 m turn circle in view of the target
    tower = [Obstacle("T", (TARGET[0] + 90.0, TARGET[1], 0.0), 50.0, 300.0)]
    narrow = Vehicle(**{**FIXED_WING.__dict__, "sensing_range_m": 200.0})
    assert safe_orbit(TARGET, 120.0, 60.0, narrow, tower, ALT) is None
    orbit = safe_orbit(TARGET, 120.0, 60.0, MULTIROTOR, tower, ALT)
    assert orbit is not None
    _check(orbit, MULTIROTOR, tower)


def test_the_orbit_keeps_the_tight_turn_margin_at_the_turn_radius() -> None:
    p = OrbitParams()
    at_turn = float(keep_clearance_m(MULTIROTOR.turn_radius_m, MULTIROTOR, p))
    loose = float(keep_clearance_m(2.0 * MULTIROTOR.turn_radius_m, MULTIROTOR, p))
    assert at_turn == pytest.approx(MULTIROTOR.safety_radius_m + p.margin_m + p.extra_clearance_m
                                    + p.tight_turn_margin_m)
    assert loose == pytest.approx(MULTIROTOR.safety_radius_m + p.margin_m + p.extra_clearance_m)


def test_bad_parameters_are_refused_by_name() -> None:
    with pytest.raises(ValueError, match="n_bearings"):
        OrbitParams(n_bearings=0)
    with pytest.raises(ValueError, match="sensing_margin_m"):
        OrbitParams(sensing_margin_m=-1.0)


obstacle = st.builds(
    lambda dx, dy, r, h, z: Obstacle("O", (TARGET[0] + dx, TARGET[1] + dy, z), r, h),
    st.floats(-300.0, 300.0), st.floats(-300.0, 300.0), st.floats(5.0, 120.0),
    st.one_of(st.none(), st.floats(20.0, 300.0)), st.floats(0.0, 200.0),
)


@settings(max_examples=60, deadline=None)
@given(obstacles=st.lists(obstacle, min_size=1, max_size=4), multirotor=st.booleans(),
       alt=st.floats(60.0, 160.0), survey=st.floats(20.0, 200.0))
def test_any_orbit_returned_keeps_r_s_and_sees_the_target_all_round(
    obstacles, multirotor, alt, survey,
) -> None:
    vehicle = MULTIROTOR if multirotor else FIXED_WING
    obstacles = [Obstacle(f"O{i}", o.center_m, o.radius_m, o.height_m) for i, o in enumerate(obstacles)]
    orbit = safe_orbit(TARGET, survey, 60.0, vehicle, obstacles, alt)
    if orbit is None:
        return
    pts = orbit_points(orbit, 720)
    clear = ObstacleSet.of(obstacles).clearance(pts).min()
    assert clear >= vehicle.safety_radius_m + OrbitParams().margin_m
    if orbit.nominal:
        assert orbit.centre_m[:2] == TARGET[:2] and orbit.radius_m == max(survey, vehicle.turn_radius_m)
    else:
        assert np.linalg.norm(pts - np.asarray(TARGET), axis=1).max() <= vehicle.sensing_range_m
        assert orbit.radius_m >= vehicle.turn_radius_m
