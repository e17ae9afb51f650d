"""Navigation legs round known hazards (``common.keepout.route_many``), on generated variety: no-fly
zones (grown rectangles) and keep-out discs, one or two of them, with the two ends of each leg placed
at random round them, most of them close, each with a random heading."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from common.keepout import KeepOut, keep_out_for, route_many
from common.lines import Line
from common.plan import navigation_line
from common.scenario import parse_scenario

RADIUS_M = 100.0  # a fixed wing's turn radius


def _legs(seed: int, n: int) -> list[tuple[shapely.Geometry, tuple[float, ...], tuple[float, ...]]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        shapes = []
        for _ in range(int(rng.integers(1, 3))):
            cx, cy = rng.uniform(-300, 300, 2)
            if rng.random() < 0.5:
                w, h = rng.uniform(50, 500, 2)
                box = shapely.box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
                shapes.append(box.buffer(72, quad_segs=8))
            else:
                shapes.append(shapely.Point(cx, cy).buffer(rng.uniform(60, 200), quad_segs=16))
        geom = shapely.union_all(shapes)
        ends: list[tuple[float, ...]] = []
        while len(ends) < 2:
            x, y = rng.uniform(-900, 900, 2)
            d = geom.distance(shapely.Point(x, y))
            if d <= 0 or (rng.random() < 0.7 and d > 250):
                continue
            ends.append((float(x), float(y), 100.0, float(rng.uniform(-math.pi, math.pi)), 0.0))
        out.append((geom, ends[0], ends[1]))
    return out


def _boxed_in(geom: shapely.Geometry, q: tuple[float, ...]) -> bool:
    """Both turning circles of pose ``q`` cut the keep-out: no way out of (or into) it but straight on."""
    hits = 0
    for side in (1.0, -1.0):
        c = shapely.Point(q[0] - side * RADIUS_M * math.sin(q[3]), q[1] + side * RADIUS_M * math.cos(q[3]))
        hits += bool(geom.intersects(c.buffer(RADIUS_M)))
    return hits == 2


@pytest.mark.parametrize("seed", [11, 12])
def test_a_leg_whose_ends_can_turn_away_never_enters_the_keep_out(seed: int) -> None:
    # an end heading towards the keep-out, or a corner chain whose first or last turn swings through it,
    # is left (or entered) straight on or by a turn on either circle before the chain round the hazard
    checked = 0
    for geom, q0, q1 in _legs(seed, 150):
        if _boxed_in(geom, q0) or _boxed_in(geom, q1):
            continue
        keep = KeepOut(geom)
        routed = route_many([q0], [q1], RADIUS_M, -0.2, 0.2, keep)[0]
        if routed is None:  # the plain Dubins path is clear
            continue
        checked += 1
        pts = routed.points_m
        depth = float(geom.intersection(shapely.LineString(pts[:, :2])).length)
        assert not keep.touches_path(pts), (q0, q1, depth)
        assert np.allclose(pts[0], q0[:3]) and np.allclose(pts[-1], q1[:3])
        steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        assert steps.max() <= 5.0 + 1e-6  # one continuous path, sampled every 5 m
        assert routed.length_m >= math.dist(q0[:2], q1[:2])
    assert checked >= 40


def test_a_planned_transit_whose_first_turn_swings_through_a_known_tower_goes_round_it() -> None:
    # a fixed wing 120 m from a tower's keep-out disc, heading past it, for a point on the disc's far
    # side: the shortest Dubins path and the corner chain round the disc both cut through the disc
    sc = parse_scenario({
        "version": 1, "name": "t", "region": {"width": 4000, "height": 4000},
        "vehicles": [{"id": "U1", "airframe": "fixed-wing-a", "start": [100, 100, 100, 0]}],
        "areas": [{"id": "A", "polygon": [[100, 300], [300, 300], [300, 500]], "altitude": 100,
                   "sensors": ["rgb"]}],
        "known_obstacles": [{"id": "T", "center": [2000, 2000, 0], "radius": 83, "height": 200}]})
    v = sc.vehicles[0]
    keep = keep_out_for(sc, v)
    assert keep is not None
    q0 = (2278.0, 1928.0, 100.0, 1.88, 0.0)
    q1 = (2009.0, 1631.0, 100.0, -3.05, 0.0)
    line: Line = navigation_line(q0, q1, v, keep_out=keep)
    assert not keep.touches_path(line.points())
    assert np.allclose(line.points()[0], q0[:3]) and np.allclose(line.points()[-1], q1[:3])
