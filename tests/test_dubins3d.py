"""3D Dubins paths (Vana et al., ICRA 2020): feasible, bounded, and as short as the literature's."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from common.dubins import (
    _length_at,
    _pairs3d,
    dubins2d,
    dubins3d,
    dubins3d_batch,
    dubins3d_bounds_batch,
    dubins3d_length_batch,
    dubins3d_lower_bound,
    dubins3d_lower_bound_batch,
    dubins3d_sample_batch,
    dubins3d_upper_bound,
)
from common.errors import GeometryError

deg = math.radians
R40, PMIN, PMAX = 40.0, deg(-15.0), deg(20.0)

# Instances of the 3D Dubins literature as collected by the authors of the method (Dubins3D.jl,
# test/instances3D.jl): radius 40 m, pitch -15..+20 deg, with the two lengths published for each
# by earlier methods (Hota & Ghose; Wang et al.) that Vana et al. compare against.
LITERATURE = {
    "Long 1": ((200, 500, 200, deg(180), deg(-5)), (500, 350, 100, deg(0), deg(-5)), (467.70, 449.56)),
    "Long 2": ((100, -400, 100, deg(30), 0), (500, -700, 0, deg(150), 0), (649.52, 636.12)),
    "Long 3": ((-200, 200, 250, deg(240), deg(15)), (500, 800, 0, deg(45), deg(15)), (1088.10, 1063.41)),
    "Long 4": ((-300, 1200, 350, deg(160), 0), (1000, 200, 0, deg(30), 0), (1802.60, 1789.21)),
    "Long 5": ((-500, -300, 600, deg(150), deg(10)), (1200, 900, 100, deg(300), deg(10)), (2245.14, 2216.40)),
    "Short 1": ((120, -30, 250, deg(100), deg(-10)), (220, 150, 100, deg(300), deg(-10)), (588.60, 583.47)),
    "Short 2": ((380, 230, 200, deg(30), 0), (280, 150, 30, deg(200), 0), (667.71, 658.53)),
    "Short 3": ((-80, 10, 250, deg(20), 0), (50, 70, 0, deg(240), 0), (979.34, 968.25)),
    "Short 4": ((400, -250, 600, deg(350), 0), (600, -150, 300, deg(150), 0), (1169.73, 1161.55)),
    "Short 5": ((-200, -200, 450, deg(340), 0), (-300, -80, 100, deg(100), 0), (1367.56, 1354.12)),
}
# Lengths of the authors' own search (Dubins3D.jl's local search over the horizontal radius,
# re-run here on the same 2D Dubins core): the paper's method on the instances above.
VANA_METHOD = {
    "Long 1": 446.04, "Long 2": 638.45, "Long 3": 1068.34, "Long 4": 1788.80, "Long 5": 2214.54,
    "Short 1": 580.79, "Short 2": 668.17, "Short 3": 976.79, "Short 4": 1169.80, "Short 5": 1362.91,
}

coord = st.floats(-600.0, 600.0, allow_nan=False)
alt = st.floats(0.0, 400.0, allow_nan=False)
heading = st.floats(-math.pi, math.pi, allow_nan=False)


@st.composite
def problems(draw):
    pmin = draw(st.floats(deg(-30), deg(-5)))
    pmax = draw(st.floats(deg(5), deg(30)))
    pitch = st.floats(pmin, pmax)
    q0 = (draw(coord), draw(coord), draw(alt), draw(heading), draw(pitch))
    q1 = (draw(coord), draw(coord), draw(alt), draw(heading), draw(pitch))
    return q0, q1, draw(st.floats(20.0, 80.0)), pmin, pmax


def _menger_curvature(p: np.ndarray) -> np.ndarray:
    a, b, c = p[:-2], p[1:-1], p[2:]
    ab = np.linalg.norm(b - a, axis=1)
    bc = np.linalg.norm(c - b, axis=1)
    ca = np.linalg.norm(a - c, axis=1)
    cross = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    denom = ab * bc * ca
    return np.where(denom > 1e-12, 2.0 * cross / np.maximum(denom, 1e-300), 0.0)


def _angle_diff(a, b):
    return np.abs((np.asarray(a) - np.asarray(b) + math.pi) % (2 * math.pi) - math.pi)


def _check_flyable(path, q0, q1, r, pmin, pmax, step):
    s = path.sample(step)
    assert s.shape[1] == 5 and s.shape[0] >= 2
    np.testing.assert_allclose(s[0, [0, 1, 2, 4]], np.asarray(q0)[[0, 1, 2, 4]], atol=1e-9)
    np.testing.assert_allclose(s[-1, [0, 1, 2, 4]], np.asarray(q1)[[0, 1, 2, 4]], atol=1e-9)
    # the flown path itself reaches q1 (the last row is not just pasted on)
    end = path.pose_at(path.length)
    assert np.linalg.norm(end[:3] - np.asarray(q1[:3])) < 1e-6 * max(1.0, path.length)
    assert _angle_diff(end[3], q1[3]) < 1e-6 and abs(end[4] - q1[4]) < 1e-6
    # no jumps, no turn tighter than the radius, pitch within limits along the whole path
    gaps = np.linalg.norm(np.diff(s[:, :3], axis=0), axis=1)
    assert np.all(gaps <= step * (1 + 1e-9) + 1e-9)
    assert np.all(_menger_curvature(s[:, :3]) <= (1.0 + 1e-4) / r)
    assert np.all(s[:, 4] >= pmin - 1e-9) and np.all(s[:, 4] <= pmax + 1e-9)
    moved = gaps > 1e-9
    chord_pitch = np.arcsin(np.clip(np.diff(s[:, 2])[moved] / gaps[moved], -1, 1))
    # a chord of a turn is shorter than the arc flown, so it looks a little steeper
    slack = (step / r) ** 2 / 8.0 + 1e-6
    assert np.all(chord_pitch >= pmin - slack) and np.all(chord_pitch <= pmax + slack)
    # the pose's heading and pitch point along the flown direction
    d = np.diff(s[:, :3], axis=0)[moved] / gaps[moved, None]
    h, w = s[:-1][moved, 3], s[:-1][moved, 4]
    t = np.c_[np.cos(w) * np.cos(h), np.cos(w) * np.sin(h), np.sin(w)]
    assert np.all(np.einsum("ij,ij->i", d, t) >= math.cos(1.01 * step / r))
    return s


@settings(max_examples=60, deadline=None)
@given(problems())
def test_random_paths_are_flyable_and_within_their_bounds(prob):
    q0, q1, r, pmin, pmax = prob
    path = dubins3d(q0, q1, r, pmin, pmax)
    _check_flyable(path, q0, q1, r, pmin, pmax, step=r / 8.0)
    assert path.length >= math.dist(q0[:3], q1[:3]) - 1e-9
    assert path.lower_bound - 1e-9 <= path.length <= path.upper_bound + 1e-9
    assert path.lower_bound == pytest.approx(dubins3d_lower_bound(q0, q1, r, pmin, pmax))
    assert path.upper_bound == pytest.approx(dubins3d_upper_bound(q0, q1, r, pmin, pmax))
    assert path.horizontal_radius_m >= r and path.vertical_radius_m >= r
    # the two radii share the curvature budget: 1/r_h^2 + 1/r_v^2 = 1/r^2
    assert path.horizontal_radius_m**-2 + path.vertical_radius_m**-2 == pytest.approx(r**-2, rel=1e-9)


@settings(max_examples=25, deadline=None)
@given(st.lists(problems(), min_size=1, max_size=8))
def test_batch_equals_single_pair(probs):
    q0 = np.array([p[0] for p in probs])
    q1 = np.array([p[1] for p in probs])
    r = np.array([p[2] for p in probs])
    lo = np.array([p[3] for p in probs])
    hi = np.array([p[4] for p in probs])
    paths = [dubins3d(*p) for p in probs]
    np.testing.assert_allclose(dubins3d_length_batch(q0, q1, r, lo, hi), [p.length for p in paths], rtol=1e-9)
    lb, ub = dubins3d_bounds_batch(q0, q1, r, lo, hi)
    np.testing.assert_allclose(lb, [p.lower_bound for p in paths], rtol=1e-9)
    np.testing.assert_allclose(dubins3d_lower_bound_batch(q0, q1, r, lo, hi), lb, rtol=1e-12)
    np.testing.assert_allclose(ub, [p.upper_bound for p in paths], rtol=1e-9)


@settings(max_examples=40, deadline=None)
@given(problems())
# same xy, 52 m descent: the horizontal path is LRL and, from inside its middle arc, the rest is RL
# (two touching circles) at one exact radius, the vertical profile at the pitch limit
@example(((0.0, 0.0, 52.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0, -0.5), 20.0, -0.5, 0.5))
@example(((0.0, -449.0, 39.0, 2.0, 0.125), (0.0, 384.0, 262.0, 0.0, 0.375), 52.0, -0.5, 0.5))
@example(((191.0, 100.0, 95.0, 0.5, 0.0), (5.0, -345.0, 9.0, 0.0, -0.25), 26.0, -0.5, 0.5))
@example(((155.0, 0.0, 57.0, -1.0, -0.125), (0.0, 157.0, 0.0, -2.1875, -0.1875), 31.0, -0.5, 0.5))
def test_the_rest_of_a_loop_free_path_is_found_from_any_point_on_it(prob):
    # re-planning from the current pose of a leg must not add a loop: from a pose inside the final
    # arc (horizontal or vertical) the rest is one arc of one exact radius, which the search alone
    # misses; the batch and the single call agree there too
    q0, q1, r, pmin, pmax = prob
    path = dubins3d(q0, q1, r, pmin, pmax)
    if path.loops:
        return  # from inside a loop the rest is not always in the model's family (docs/dubins.md)
    s = path.length * np.array([0.05, 0.3, 0.6, 0.8, 0.9, 0.97, 0.995])
    poses = path.pose_at(s)
    goal = np.tile(np.asarray(q1, dtype=float), (s.size, 1))
    rest = dubins3d_length_batch(poses, goal, r, pmin, pmax)
    # never longer than the rest (it may be shorter: the search is local, so the full path may
    # be a little longer than optimal, e.g. 0.6 m of 132 m for a turn on the spot). It may also be a
    # hair longer: the local search finds the rest within tens of micrometres (63 um of 359 m seen,
    # with the golden-section search as with the grid rounds that replaced it), so a millimetre is
    # allowed; a loop would add a whole turn (> 100 m)
    assert np.all(rest <= path.length - s + 1e-3)
    single = [dubins3d(p, q1, r, pmin, pmax).length for p in poses[-3:]]
    np.testing.assert_allclose(rest[-3:], single, rtol=1e-9)


@pytest.mark.parametrize("name", sorted(LITERATURE))
def test_literature_instances(name):
    q0, q1, published = LITERATURE[name]
    path = dubins3d(q0, q1, R40, PMIN, PMAX)
    _check_flyable(path, q0, q1, R40, PMIN, PMAX, step=2.0)
    # the paper's method: the authors' search finds the same length
    assert path.length == pytest.approx(VANA_METHOD[name], rel=5e-3)
    # never longer than a published solution that the constraints allow (0.5% slack); published
    # lengths below our rigorous lower bound break the pitch-rate limit and are not comparable
    feasible = [p for p in published if p >= path.lower_bound]
    assert feasible
    assert path.length <= min(feasible) * 1.005


@pytest.mark.parametrize("name", [n for n in sorted(LITERATURE) if n.startswith("Short")])
def test_short_instances_are_within_half_a_percent_of_the_lower_bound(name):
    # steep descents: nearly all the path at the pitch limit, so the bound is tight
    q0, q1, _ = LITERATURE[name]
    path = dubins3d(q0, q1, R40, PMIN, PMAX)
    assert path.length <= path.lower_bound * 1.005


def test_search_is_as_good_as_a_dense_brute_force_over_the_horizontal_radius():
    rng = np.random.default_rng(3)
    n = 40
    q0 = np.c_[rng.uniform(-400, 400, (n, 2)), rng.uniform(0, 300, n), rng.uniform(-3, 3, n), np.zeros(n)]
    q1 = np.c_[rng.uniform(-400, 400, (n, 2)), rng.uniform(0, 300, n), rng.uniform(-3, 3, n), np.zeros(n)]
    got = dubins3d_length_batch(q0, q1, R40, PMIN, PMAX)
    pp = _pairs3d(q0, q1, R40, PMIN, PMAX)
    brute = np.full(n, np.inf)
    for phi in np.linspace(1e-3, math.pi / 2 - 1e-3, 2000):
        for loops in (0.0, 1.0):
            brute = np.minimum(brute, _length_at(pp, np.full(n, phi), np.full(n, loops)))
    assert np.all(got <= brute * (1 + 1e-6))
    assert np.median(got / brute) > 1 - 0.02  # and no better than the model allows: same family


def test_flat_transit_is_the_2d_dubins_path():
    q0, q1 = (0.0, 0.0, 100.0, 0.3, 0.0), (700.0, -250.0, 100.0, 2.5, 0.0)
    path = dubins3d(q0, q1, R40, PMIN, PMAX)
    flat = dubins2d((0.0, 0.0, 0.3), (700.0, -250.0, 2.5), R40)
    assert path.length == pytest.approx(flat.length, rel=1e-6)
    s = path.sample(5.0)
    np.testing.assert_allclose(s[:, 2], 100.0, atol=1e-6)


def test_coincident_positions():
    # same place and pose: nothing to fly
    same = dubins3d((5, 5, 50, 1.0, 0.0), (5, 5, 50, 1.0, 0.0), R40, PMIN, PMAX)
    assert same.length == pytest.approx(0.0, abs=1e-9)
    # same place, other heading
    back = dubins3d((0, 0, 50, 0.0, 0.0), (0, 0, 50, math.pi, 0.0), R40, PMIN, PMAX)
    _check_flyable(back, (0, 0, 50, 0.0, 0.0), (0, 0, 50, math.pi, 0.0), R40, PMIN, PMAX, 2.0)
    assert back.length > 2 * R40
    # straight above: a helical loop climbs
    for dz in (5.0, 50.0, -180.0):
        q0, q1 = (0.0, 0.0, 200.0, 0.0, 0.0), (0.0, 0.0, 200.0 + dz, 0.0, 0.0)
        up = dubins3d(q0, q1, R40, PMIN, PMAX)
        assert up.loops >= 1
        _check_flyable(up, q0, q1, R40, PMIN, PMAX, 2.0)
        assert up.lower_bound <= up.length <= up.upper_bound


@pytest.mark.parametrize("dz", [600.0, -1500.0])
def test_large_climbs_spiral_within_the_pitch_limits(dz):
    q0, q1 = (0.0, 0.0, 2000.0, 0.0, 0.0), (150.0, 80.0, 2000.0 + dz, 1.0, 0.0)
    path = dubins3d(q0, q1, R40, PMIN, PMAX)
    s = _check_flyable(path, q0, q1, R40, PMIN, PMAX, 4.0)
    limit = PMAX if dz > 0 else -PMIN
    assert path.length >= abs(dz) / math.sin(limit)
    assert path.length <= path.lower_bound * 1.02
    assert s.shape[0] > 10


def test_invalid_input_raises():
    with pytest.raises(GeometryError):
        dubins3d((0, 0, 0, 0, deg(30)), (100, 0, 0, 0, 0), R40, PMIN, PMAX)  # pitch over the limit
    with pytest.raises(GeometryError):
        dubins3d((0, 0, 0, 0, 0), (100, 0, 0, 0, 0), 0.0, PMIN, PMAX)
    with pytest.raises(GeometryError):
        dubins3d((0, 0, 0, 0, 0), (100, 0, 0, 0, 0), R40, deg(5), PMAX)
    with pytest.raises(GeometryError):
        dubins3d((0, 0, 0, 0), (100, 0, 0, 0, 0), R40, PMIN, PMAX)
    with pytest.raises(GeometryError):
        dubins3d_length_batch(np.zeros((2, 5)), np.zeros((3, 5)), R40, PMIN, PMAX)


@settings(max_examples=40)
@given(st.integers(min_value=0, max_value=2**32 - 1), st.floats(min_value=15.0, max_value=150.0),
       st.sampled_from([2.0, 7.5, 25.0]))
def test_batch_sampling_gives_each_paths_own_samples_and_length_to_the_last_bit(
        seed: int, radius: float, step: float) -> None:
    """The keep-out router samples hundreds of candidate legs at once without building path objects:
    every pose and length must be the path's own, also for a pair on one spot, one straight above
    another (a helix) and a steep climb."""
    rng = np.random.default_rng(seed)
    n = 24
    q0 = np.column_stack([rng.uniform(-900, 900, (n, 2)), rng.uniform(40, 250, n), rng.uniform(-4, 4, n),
                          rng.uniform(-0.2, 0.2, n)])
    q1 = np.column_stack([rng.uniform(-900, 900, (n, 2)), rng.uniform(40, 250, n), rng.uniform(-4, 4, n),
                          rng.uniform(-0.2, 0.2, n)])
    q1[0] = q0[0]  # the same pose
    q1[1, :2], q1[1, 2] = q0[1, :2], q0[1, 2] + 300.0  # straight above: loops
    q1[2, :2], q1[2, 3] = q0[2, :2] + 5.0, q0[2, 3]  # nearly on the spot, same heading
    pts, offsets, lengths = dubins3d_sample_batch(q0, q1, radius, -0.3, 0.3, step)
    paths = dubins3d_batch(q0, q1, radius, -0.3, 0.3)
    assert offsets[0] == 0 and offsets[-1] == len(pts) and len(lengths) == n
    for i, path in enumerate(paths):
        assert lengths[i] == path.length
        np.testing.assert_array_equal(pts[offsets[i]:offsets[i + 1]], path.sample(step))
