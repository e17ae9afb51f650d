"""2D Dubins paths: shortest, feasible, and equal to an independent tangent-circle construction."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from common.dubins import WORDS, DubinsPath2D, dubins2d, dubins2d_length_batch, dubins2d_words
from common.errors import GeometryError

TWO_PI = 2.0 * math.pi

coord = st.floats(-400.0, 400.0, allow_nan=False)
heading = st.floats(-math.pi, math.pi, allow_nan=False)
pose = st.tuples(coord, coord, heading)
radius = st.floats(0.5, 120.0, allow_nan=False)


# ---------------------------------------------------------------------------------------------
# Independent reference: circle centres in the world frame, tangent lines and circle-circle
# intersections constructed geometrically (not the normalised closed forms of common.dubins).


def _m2p(a: float) -> float:
    a = math.fmod(a, TWO_PI)
    a = a + TWO_PI if a < 0.0 else a
    return 0.0 if a > TWO_PI - 1e-10 else a


def _centre(q: tuple[float, float, float], side: int, r: float) -> tuple[float, float]:
    """Centre of the turn circle on the left (+1) or right (-1) of pose ``q``."""
    x, y, h = q
    return x - side * r * math.sin(h), y + side * r * math.cos(h)


def _reference_length(q0: tuple[float, float, float], q1: tuple[float, float, float], r: float) -> float:
    best = math.inf
    h0, h1 = q0[2], q1[2]
    for s1 in (1, -1):
        for s2 in (1, -1):
            c1, c2 = _centre(q0, s1, r), _centre(q1, s2, r)
            vx, vy = c2[0] - c1[0], c2[1] - c1[1]
            dist = math.hypot(vx, vy)
            # C S C: the straight leaves circle 1 and touches circle 2 with heading psi
            if s1 == s2:
                straight = dist
                psi = math.atan2(vy, vx) if dist > 1e-10 * r else h0
            else:
                if dist < 2.0 * r * (1.0 - 1e-11):
                    continue
                straight = math.sqrt(max(dist * dist - 4.0 * r * r, 0.0))
                psi = math.atan2(vy, vx) + s1 * math.asin(min(1.0, 2.0 * r / dist))
            arc1 = _m2p(s1 * (psi - h0))
            arc2 = _m2p(s2 * (h1 - psi))
            best = min(best, r * (arc1 + arc2) + straight)
            # C C C: a middle circle of the other direction touching both (two choices)
            if s1 == s2 and dist <= 4.0 * r * (1.0 + 1e-11):
                mx, my = 0.5 * (c1[0] + c2[0]), 0.5 * (c1[1] + c2[1])
                h = math.sqrt(max(4.0 * r * r - 0.25 * dist * dist, 0.0))
                ux, uy = (-vy / dist, vx / dist) if dist > 0 else (0.0, 1.0)
                for sign in (1, -1):
                    c3 = (mx + sign * h * ux, my + sign * h * uy)
                    psi1 = math.atan2(c3[1] - c1[1], c3[0] - c1[0]) + s1 * math.pi / 2
                    psi2 = math.atan2(c2[1] - c3[1], c2[0] - c3[0]) - s1 * math.pi / 2
                    arcs = _m2p(s1 * (psi1 - h0)) + _m2p(-s1 * (psi2 - psi1)) + _m2p(s1 * (h1 - psi2))
                    best = min(best, r * arcs)
    return best


def _menger_curvature(xy: np.ndarray) -> np.ndarray:
    """Curvature of the circle through each three consecutive points."""
    a, b, c = xy[:-2], xy[1:-1], xy[2:]
    ab = np.linalg.norm(b - a, axis=1)
    bc = np.linalg.norm(c - b, axis=1)
    ca = np.linalg.norm(a - c, axis=1)
    cross = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
    denom = ab * bc * ca
    return np.where(denom > 1e-12, 2.0 * np.abs(cross) / np.maximum(denom, 1e-300), 0.0)


def _angle_diff(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    return np.abs((np.asarray(a) - np.asarray(b) + math.pi) % TWO_PI - math.pi)


def _not_degenerate(q0: tuple[float, float, float], q1: tuple[float, float, float], r: float) -> bool:
    """Positions closer than a millionth of the radius (but not equal) are a rounding question: a pose
    6e-11 m behind another is a full loop away exactly, and no way at all once common.dubins snaps an
    arc within 1e-10 rad of a full turn to zero (a case hypothesis found once)."""
    d = math.hypot(q1[0] - q0[0], q1[1] - q0[1])
    return d == 0.0 or d > 1e-6 * r


# ---------------------------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(pose, pose, radius)
def test_length_equals_independent_tangent_circle_construction(q0, q1, r):
    assume(_not_degenerate(q0, q1, r))
    ref = _reference_length(q0, q1, r)
    got = dubins2d(q0, q1, r).length
    assert got == pytest.approx(ref, rel=1e-9, abs=1e-9 * r)


def test_length_equals_reference_on_many_random_pairs():
    rng = np.random.default_rng(7)
    n = 3000
    q0 = np.c_[rng.uniform(-300, 300, (n, 2)), rng.uniform(-math.pi, math.pi, n)]
    q1 = np.c_[rng.uniform(-300, 300, (n, 2)), rng.uniform(-math.pi, math.pi, n)]
    r = rng.uniform(1.0, 150.0, n)
    got = dubins2d_length_batch(q0, q1, r)
    ref = np.array([_reference_length(tuple(q0[i]), tuple(q1[i]), r[i]) for i in range(n)])
    np.testing.assert_allclose(got, ref, rtol=1e-9)
    # the random pairs exercise every word, so none of the six is untested
    kinds = {dubins2d(q0[i], q1[i], r[i]).kind for i in range(n)}
    assert kinds == set(WORDS)


@settings(max_examples=200, deadline=None)
@given(pose, pose, radius, st.floats(0.5, 20.0))
def test_samples_run_from_q0_to_q1_without_jumps(q0, q1, r, step):
    path = dubins2d(q0, q1, r)
    samples = path.sample(step)
    assert samples.shape[1] == 3 and samples.shape[0] >= 2
    np.testing.assert_allclose(samples[0, :2], q0[:2], atol=1e-9)
    np.testing.assert_allclose(samples[-1, :2], q1[:2], atol=1e-9)
    assert _angle_diff(samples[0, 2], q0[2]) < 1e-9
    assert _angle_diff(samples[-1, 2], q1[2]) < 1e-9
    # the path itself ends at q1 (the last row is not just pasted on)
    end = path.pose_at(path.length)
    assert math.hypot(end[0] - q1[0], end[1] - q1[1]) < 1e-6 * max(1.0, r)
    assert _angle_diff(end[2], q1[2]) < 1e-6
    gaps = np.linalg.norm(np.diff(samples[:, :2], axis=0), axis=1)
    assert np.all(gaps <= step * (1.0 + 1e-9) + 1e-9)


@settings(max_examples=200, deadline=None)
@given(pose, pose, radius)
def test_samples_never_turn_tighter_than_radius(q0, q1, r):
    path = dubins2d(q0, q1, r)
    samples = path.sample(r / 8.0)
    kappa = _menger_curvature(samples[:, :2])
    assert np.all(kappa <= (1.0 + 1e-6) / r)
    # headings follow the flown direction: each chord lies between its two end headings
    chord = np.arctan2(np.diff(samples[:, 1]), np.diff(samples[:, 0]))
    moved = np.linalg.norm(np.diff(samples[:, :2], axis=0), axis=1) > 1e-9 * r
    mid_err = np.minimum(_angle_diff(chord, samples[:-1, 2]), _angle_diff(chord, samples[1:, 2]))
    assert np.all(mid_err[moved] <= 1.0 / 16.0 + 1e-6)


@settings(max_examples=200, deadline=None)
@given(pose, pose, radius)
def test_length_is_at_least_the_straight_line_and_matches_the_sampled_polyline(q0, q1, r):
    path = dubins2d(q0, q1, r)
    assert path.length >= math.hypot(q1[0] - q0[0], q1[1] - q0[1]) - 1e-9
    assert path.length == pytest.approx(sum(path.segment_lengths_m), rel=1e-12, abs=1e-12)
    samples = path.sample(r / 20.0)
    poly = float(np.linalg.norm(np.diff(samples[:, :2], axis=0), axis=1).sum())
    # chords of arcs of angle 1/20 rad are shorter than the arcs by at most 1.1e-4 (relative)
    assert poly <= path.length + 1e-6
    assert poly >= path.length * (1.0 - 2e-4) - 1e-6


@settings(max_examples=150, deadline=None)
@given(
    pose,
    st.sampled_from(WORDS),
    st.floats(0.0, TWO_PI - 1e-3),
    st.floats(0.0, 500.0),
    st.floats(0.0, TWO_PI - 1e-3),
    radius,
)
def test_no_constructed_path_is_shorter(q0, word, a, b, c, r):
    """Fly any word with any segment lengths: the Dubins path to where it ends is no longer."""
    seg_b = b if word[1] == "S" else min(b / 50.0, TWO_PI - 1e-3) * r
    # a middle arc under a millionth of a radian is a rounding-level wiggle: the flown path then ends on
    # nearly coincident circles (for a right arc with a 2e-8 rad wiggle, 4e-8 r apart), where the
    # direction of a straight between them is good to ~1e-16 / 4e-8 rad, and an arc can come out a
    # rounding error short of a full turn (6.61 m for 0.33 m). Snapping such arcs to zero would in turn
    # call poses a nanoradian apart the same pose (a full turn, exactly); the solver keeps exactness.
    assume(word[1] == "S" or seg_b >= 1e-6 * r)
    flown = DubinsPath2D(q0, q0, r, word, (a * r, seg_b, c * r))
    end = flown.pose_at(flown.length)
    assert dubins2d(q0, tuple(end), r).length <= flown.length * (1.0 + 1e-9) + 1e-7 * r


@settings(max_examples=150, deadline=None)
@given(pose, pose, radius, st.floats(-math.pi, math.pi), st.floats(0.1, 10.0))
def test_length_is_invariant_to_rigid_motion_and_scales_with_size(q0, q1, r, rot, scale):
    assume(_not_degenerate(q0, q1, r))
    base = dubins2d(q0, q1, r).length
    cr, sr = math.cos(rot), math.sin(rot)

    def move(q):
        return (cr * q[0] - sr * q[1] + 37.0, sr * q[0] + cr * q[1] - 11.0, q[2] + rot)

    assert dubins2d(move(q0), move(q1), r).length == pytest.approx(base, rel=1e-7, abs=1e-7 * r)
    scaled = dubins2d((q0[0] * scale, q0[1] * scale, q0[2]), (q1[0] * scale, q1[1] * scale, q1[2]), r * scale)
    assert scaled.length == pytest.approx(base * scale, rel=1e-7, abs=1e-7 * r * scale)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(pose, pose, radius), min_size=1, max_size=30))
def test_batch_equals_single_pair(cases):
    q0 = np.array([c[0] for c in cases])
    q1 = np.array([c[1] for c in cases])
    r = np.array([c[2] for c in cases])
    single = np.array([dubins2d(c[0], c[1], c[2]).length for c in cases])
    np.testing.assert_allclose(dubins2d_length_batch(q0, q1, r), single, rtol=1e-12, atol=1e-12)
    # a scalar radius broadcasts to every pair
    single_r0 = np.array([dubins2d(c[0], c[1], r[0]).length for c in cases])
    np.testing.assert_allclose(dubins2d_length_batch(q0, q1, r[0]), single_r0, rtol=1e-12, atol=1e-12)


def test_hand_computed_cases():
    # straight ahead
    assert dubins2d((0, 0, 0), (10, 0, 0), 1.0).length == pytest.approx(10.0)
    # half turn to the left onto the parallel lane 2r away: pi r, a single left arc
    p = dubins2d((0, 0, 0), (0, 2, math.pi), 1.0)
    assert p.length == pytest.approx(math.pi)
    assert p.kind[0] == "L"
    # quarter turn right then straight: (0,0,0) -> (r, -r - 5, -pi/2)
    p = dubins2d((0, 0, 0), (3, -8, -math.pi / 2), 3.0)
    assert p.length == pytest.approx(3 * math.pi / 2 + 5)
    assert p.kind in ("RSR", "RSL")
    # goal just behind the start with the same heading: half turn, back 0.5, half turn
    p = dubins2d((0, 0, 0), (-0.5, 0, 0), 1.0)
    assert p.kind in ("LSL", "RSR")
    assert p.length == pytest.approx(TWO_PI + 0.5)
    # goal beside the start, facing back, closer than the turn diameter: a CCC word
    p = dubins2d((0, 0, 0), (0, 1.0, math.pi), 1.0)
    assert p.kind in ("RLR", "LRL")
    assert p.length == pytest.approx(_reference_length((0, 0, 0), (0, 1.0, math.pi), 1.0))


def test_coincident_positions():
    same = dubins2d((5, 5, 1.0), (5, 5, 1.0), 10.0)
    assert same.length == 0.0
    s = same.sample(1.0)
    assert s.shape == (2, 3)
    np.testing.assert_allclose(s[0], s[-1])
    # same place, turned round: must leave and come back
    back = dubins2d((5, 5, 0.0), (5, 5, math.pi), 10.0)
    assert back.length > 2 * 10.0
    end = back.pose_at(back.length)
    np.testing.assert_allclose(end[:2], (5, 5), atol=1e-9)
    # full-turn headings are the same heading
    assert dubins2d((0, 0, 0.3), (0, 0, 0.3 + TWO_PI), 4.0).length == pytest.approx(0.0, abs=1e-9)


def test_word_lengths_and_pose_at_are_consistent():
    q0, q1, r = (0.0, 0.0, 0.2), (40.0, 25.0, -2.0), 7.0
    words = dubins2d_words(q0, q1, r)
    path = dubins2d(q0, q1, r)
    assert path.length == pytest.approx(min(words.values()))
    assert words[path.kind] == pytest.approx(path.length)
    s = np.array([0.0, path.segment_lengths_m[0], path.length])
    poses = path.pose_at(s)
    assert poses.shape == (3, 3)
    np.testing.assert_allclose(poses[0], (0.0, 0.0, 0.2), atol=1e-12)
    np.testing.assert_allclose(poses[2, :2], q1[:2], atol=1e-9)


def test_invalid_input_raises():
    with pytest.raises(GeometryError):
        dubins2d((0, 0, 0), (1, 1, 0), 0.0)
    with pytest.raises(GeometryError):
        dubins2d((0, 0, 0), (1, 1, float("nan")), 1.0)
    with pytest.raises(GeometryError):
        dubins2d((0, 0), (1, 1, 0), 1.0)
    with pytest.raises(GeometryError):
        dubins2d((0, 0, 0), (1, 1, 0), 1.0).sample(0.0)
    with pytest.raises(GeometryError):
        dubins2d_length_batch(np.zeros((3, 3)), np.zeros((2, 3)), 1.0)


def test_batch_sampling_equals_sampling_each_path() -> None:
    from common.dubins import dubins2d_sample_batch

    rng = np.random.default_rng(3)
    q0 = np.column_stack([rng.uniform(-300, 300, (300, 2)), rng.uniform(-4, 4, 300)])
    q1 = np.column_stack([rng.uniform(-300, 300, (300, 2)), rng.uniform(-4, 4, 300)])
    q1[:3] = q0[:3]  # coincident poses: an empty path, sampled as its two end points
    pts, off, lengths = dubins2d_sample_batch(q0, q1, 90.0, 5.0)
    assert len(off) == 301 and off[-1] == len(pts)
    for i in range(300):
        ref = dubins2d(q0[i], q1[i], 90.0)
        mine = pts[off[i]:off[i + 1]]
        want = ref.sample(5.0)
        assert mine.shape == want.shape
        assert np.allclose(mine[:, :2], want[:, :2], atol=1e-9)
        assert np.allclose(np.cos(mine[:, 2] - want[:, 2]), 1.0, atol=1e-12)
        assert lengths[i] == pytest.approx(ref.length, abs=1e-9)
    with pytest.raises(GeometryError):
        dubins2d_sample_batch(q0, q1, 90.0, 0.0)


def test_the_next_shortest_words_are_real_paths_between_the_same_poses() -> None:
    # rank k: the k-th shortest word, another way round (the correction tries it when the shortest
    # loop swings through a tower); each must still leave q0 and arrive at q1 along a flyable curve
    from common.dubins import dubins2d_sample_batch

    rng = np.random.default_rng(5)
    q0 = np.column_stack([rng.uniform(-300, 300, (200, 2)), rng.uniform(-4, 4, 200)])
    q1 = np.column_stack([rng.uniform(-300, 300, (200, 2)), rng.uniform(-4, 4, 200)])
    r, step = 90.0, 5.0
    _, _, shortest = dubins2d_sample_batch(q0, q1, r, step)
    for rank in (1, 2):
        pts, off, lengths = dubins2d_sample_batch(q0, q1, r, step, rank=rank)
        assert np.all(lengths >= shortest - 1e-9)
        assert np.mean(lengths > shortest + 1.0) > 0.9  # a different way, as a rule
        for i in range(200):
            path = pts[off[i]:off[i + 1]]
            gaps = np.hypot(*np.diff(path[:, :2], axis=0).T)
            assert np.all(gaps <= step + 1e-6)  # no jump, the last sample to q1 included
            assert abs(gaps.sum() - lengths[i]) <= 0.01 * lengths[i] + 1e-6  # chords of arcs
            turn = np.abs(np.angle(np.exp(1j * np.diff(path[:, 2]))))
            assert np.all(turn <= step / r + 1e-6)  # never tighter than the turn radius
    with pytest.raises(GeometryError):
        dubins2d_sample_batch(q0, q1, r, step, rank=6)
