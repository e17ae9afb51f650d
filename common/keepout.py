"""Known hazards as keep-out zones, and paths routed round them (pure; GEOS through shapely).

A vehicle keeps its safety radius ``R^s`` plus :data:`KEEP_OUT_MARGIN_M` from every known hazard of
the scenario: a known obstacle's keep-out is the disc of radius ``radius + R^s + margin`` round its
axis (at every altitude: a tower or a sphere is avoided whatever the height, which is conservative),
a no-fly zone's is the zone grown by ``R^s + margin``. :func:`keep_out_for` gives one vehicle's
:class:`KeepOut` (``None`` when the scenario knows no hazard).

:func:`route` turns a Dubins path that would enter the keep-out into a chain of Dubins paths through
waypoints round it: the shortest visibility path between the two ends over the corners of the
keep-out grown by a clearance, each waypoint a pose heading along the bisector of its two segments,
the altitude shared out along the way. The chain is checked against the keep-out (its sampled
polyline, exactly); a chain that still touches it is laid again with a larger clearance. A path that
stays clear is left alone, so scenarios without hazards plan exactly as before.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from common.dubins import dubins3d_sample_batch
from common.types import NoFlyZone, Obstacle, Scenario, Vehicle

KEEP_OUT_MARGIN_M = 12.0
"""Clearance kept above ``R^s`` from a known hazard: more than the in-flight check's planning margin
plus its tight-turn margin (``companion.correction``: 6 + 4 m), so a vehicle that senses a known
obstacle finds its planned path already clear and adopts no correction."""
DISC_SEGMENTS = 16  # quarter-circle segments of a keep-out disc (shapely's quad_segs)
CLEARANCES = (1.0, 2.0, 3.0, 5.0)  # clearances tried, in turn radii
# ways out of / into a route's ends tried when no corner chain is clear: straight on for these turn radii,
# or these turns on either turning circle
LEAD_TURN_RADII = (2.0, 4.0)
LEAD_TURNS_RAD = (0.5 * math.pi, math.pi)
DEFAULT_STEP_M = 5.0

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class KeepOut:
    """Where one vehicle may not fly (a shapely (Multi)Polygon in ENU x, y)."""

    geometry: shapely.Geometry
    discs: tuple[tuple[float, float, float], ...] = ()
    """The known obstacles' keep-out discs ``(cx, cy, radius)`` (inside ``geometry``)."""
    _graphs: dict[float, tuple[FloatArray, NDArray[np.bool_], shapely.Geometry]] = field(
        default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        shapely.prepare(self.geometry)

    def corner_graph(self, clearance_m: float) -> tuple[FloatArray, NDArray[np.bool_], shapely.Geometry]:
        """The corners ``(k, 2)`` of the keep-out grown by ``clearance_m``, which pairs of them see each
        other (their segment keeps ``clearance_m / 2`` from the keep-out), and that grown-by-half
        geometry; computed once per clearance."""
        c = float(clearance_m)
        if c not in self._graphs:
            grown = self.geometry.buffer(c, quad_segs=2).simplify(0.25 * c)
            corners = _corners(grown)
            blocked = self.geometry.buffer(0.5 * c, quad_segs=4)
            shapely.prepare(blocked)
            n = len(corners)
            ok = np.zeros((n, n), dtype=bool)
            if n > 1:
                i, j = np.triu_indices(n, 1)
                segs = shapely.linestrings(np.stack([corners[i], corners[j]], axis=1))
                hit = shapely.intersects(blocked, segs)
                ok[i[~hit], j[~hit]] = True
                ok |= ok.T
            self._graphs[c] = (corners, ok, blocked)
        return self._graphs[c]

    def touches_path(self, points: FloatArray) -> bool:
        """Whether the polyline through ``points`` (``(n, 2|3)``) enters the keep-out."""
        p = np.asarray(points, dtype=float)[:, :2]
        if len(p) == 1:
            return bool(shapely.intersects_xy(self.geometry, p[0, 0], p[0, 1]))
        return bool(self.geometry.intersects(shapely.LineString(p)))

    def near(self, a_xy: Sequence[float] | FloatArray, b_xy: Sequence[float] | FloatArray,
             reach_m: float) -> bool:
        """Whether the segment ``a``-``b`` comes within ``reach_m`` of the keep-out (a cheap filter)."""
        ax, ay, bx, by = float(a_xy[0]), float(a_xy[1]), float(b_xy[0]), float(b_xy[1])
        seg = shapely.LineString([(ax, ay), (bx, by)]) if (ax, ay) != (bx, by) else shapely.Point(ax, ay)
        return bool(shapely.dwithin(self.geometry, seg, reach_m))

    def clip_intervals(self, a_xy: Sequence[float], b_xy: Sequence[float]) -> list[tuple[float, float]]:
        """The parts ``[t0, t1]`` (fractions of the segment ``a``-``b``) outside the keep-out."""
        seg = shapely.LineString([tuple(a_xy[:2]), tuple(b_xy[:2])])
        free = seg.difference(self.geometry)
        length = seg.length
        out: list[tuple[float, float]] = []
        for g in getattr(free, "geoms", [free]):
            if g.is_empty or g.length <= 0.0:
                continue
            c = np.asarray(g.coords)
            t = [seg.project(shapely.Point(c[0])) / length, seg.project(shapely.Point(c[-1])) / length]
            out.append((min(t), max(t)))
        return sorted(out)


@dataclass(frozen=True, eq=False)
class ZoneSet:
    """No-fly zones as prepared polygons, for the in-flight checks (``companion.correction``): the
    horizontal distance from points to each zone's polygon, 0 inside it (a zone spans every
    altitude), as :meth:`common.safety.ObstacleSet.clearance` gives it to an obstacle's surface.

    :meth:`signed_distance` is the same distance in numpy alone, negative inside (the depth to the
    nearest edge), for the receding-horizon optimiser (``companion.rhc``), which scores thousands of
    rollout samples a step and needs a way out of a zone it is in; :meth:`subset` keeps some zones."""

    ids: tuple[str, ...]
    polygons: tuple[shapely.Geometry, ...]
    edges: FloatArray = field(default_factory=lambda: np.zeros((0, 4)), repr=False)
    """``(E, 4)``: every ring edge ``(x0, y0, x1, y1)`` of every zone (exterior and holes), zone by zone."""
    starts: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64), repr=False)
    """``(len(self),)``: each zone's first row in :attr:`edges`."""

    @classmethod
    def of(cls, zones: Sequence[NoFlyZone]) -> ZoneSet:
        polys = tuple(shapely.Polygon(z.polygon_m, z.holes_m or None) for z in zones)
        return cls._of(tuple(z.id for z in zones), polys)

    @classmethod
    def _of(cls, ids: tuple[str, ...], polys: tuple[shapely.Geometry, ...]) -> ZoneSet:
        rows: list[FloatArray] = []
        starts: list[int] = []
        n = 0
        for g in polys:
            shapely.prepare(g)
            starts.append(n)
            for ring in (g.exterior, *g.interiors):
                c = np.asarray(ring.coords, dtype=float)[:, :2]
                rows.append(np.hstack([c[:-1], c[1:]]))
                n += len(c) - 1
        edges = np.vstack(rows) if rows else np.zeros((0, 4))
        return cls(ids, polys, edges, np.asarray(starts, dtype=np.int64))

    def __len__(self) -> int:
        return len(self.ids)

    def subset(self, keep: NDArray[np.bool_]) -> ZoneSet:
        """The zones where ``keep`` ``(len(self),)`` is true."""
        idx = np.flatnonzero(np.asarray(keep, dtype=bool))
        return ZoneSet._of(tuple(self.ids[i] for i in idx), tuple(self.polygons[i] for i in idx))

    @cached_property
    def _edge_terms(self) -> tuple[FloatArray, ...]:
        """Per edge, as ``(E, 1)`` columns: start x, y, end y, direction x, y, 1 / length^2, dx / dy."""
        x0, y0, x1, y1 = (self.edges[:, i][:, None] for i in range(4))
        ex, ey = x1 - x0, y1 - y0
        inv = 1.0 / np.maximum(ex * ex + ey * ey, 1e-18)
        flat = ey == 0.0
        slope = np.where(flat, 0.0, ex / np.where(flat, 1.0, ey))
        return x0, y0, y1, ex, ey, inv, slope

    def distance(self, points_m: FloatArray) -> FloatArray:
        """``(n, len(self))``: the distance from each of the points ``(n, 2|3)`` to each zone (0 inside)."""
        p = np.asarray(points_m, dtype=float).reshape(-1, np.shape(points_m)[-1])
        return np.maximum(self.signed_distance(p), 0.0)

    def signed_distance(self, points_m: ArrayLike) -> FloatArray:
        """``(..., len(self))`` for points ``(..., 2|3)``: the horizontal distance to each zone's
        boundary, negative inside the zone (even-odd over its rings: a hole is outside). Edges by
        points, reduced zone by zone (``reduceat`` over :attr:`starts`)."""
        p = np.asarray(points_m, dtype=float)
        shape = p.shape[:-1]
        x = p[..., 0].reshape(1, -1)
        y = p[..., 1].reshape(1, -1)
        nz = len(self.ids)
        if not nz or not x.shape[1]:
            return np.zeros((*shape, nz))
        x0, y0, y1, ex, ey, inv, slope = self._edge_terms
        px, py = x - x0, y - y0  # (E, n)
        t = px * ex
        t += py * ey
        t *= inv
        np.clip(t, 0.0, 1.0, out=t)
        d2 = t * ex
        np.subtract(px, d2, out=d2)
        d2 *= d2
        dy = t * ey
        np.subtract(py, dy, out=dy)
        dy *= dy
        d2 += dy
        # a ray to +x crosses the edge: y between its ends (half-open) and the crossing right of x
        up = (y0 <= y) != (y1 <= y)
        py *= slope
        cross = py > px
        cross &= up
        # every zone has at least 3 edges, so its rows start strictly after the previous zone's
        d = np.sqrt(np.minimum.reduceat(d2, self.starts, axis=0))
        inside = np.logical_xor.reduceat(cross, self.starts, axis=0)
        out = np.where(inside, -d, d)
        return out.T.reshape(*shape, nz)


def keep_out_geometry(no_fly: Sequence[NoFlyZone], obstacles: Sequence[Obstacle], safety_radius_m: float,
                      margin_m: float = KEEP_OUT_MARGIN_M) -> shapely.Geometry | None:
    """The union of the hazards grown by ``R^s + margin_m`` (None without hazards)."""
    grow = float(safety_radius_m) + float(margin_m)
    parts = [shapely.Point(o.center_m[0], o.center_m[1]).buffer(o.radius_m + grow, quad_segs=DISC_SEGMENTS)
             for o in obstacles]
    parts += [shapely.Polygon(z.polygon_m, z.holes_m).buffer(grow, quad_segs=DISC_SEGMENTS) for z in no_fly]
    if not parts:
        return None
    return shapely.union_all(parts)


def keep_out_of(no_fly: Sequence[NoFlyZone], obstacles: Sequence[Obstacle], safety_radius_m: float,
                margin_m: float = KEEP_OUT_MARGIN_M) -> KeepOut | None:
    """The keep-out of these hazards grown by ``R^s + margin_m``, with the obstacles' grown discs
    (None without hazards)."""
    g = keep_out_geometry(no_fly, obstacles, safety_radius_m, margin_m)
    grow = float(safety_radius_m) + float(margin_m)
    discs = tuple((float(o.center_m[0]), float(o.center_m[1]), float(o.radius_m) + grow) for o in obstacles)
    return None if g is None else KeepOut(g, discs)


def keep_out_for(scenario: Scenario, vehicle: Vehicle, margin_m: float = KEEP_OUT_MARGIN_M) -> KeepOut | None:
    """``vehicle``'s keep-out from the scenario's known hazards (None if it knows none)."""
    return keep_out_of(scenario.no_fly, scenario.known_obstacles, vehicle.safety_radius_m, margin_m)


# ---- routing -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Routed:
    """A path round the keep-out: its samples ``(n, 3)`` from start to end and its flown length."""

    points_m: FloatArray
    length_m: float
    waypoints: int  # poses laid between the two ends


def _shortest_path(nodes: FloatArray, ok: NDArray[np.bool_]) -> list[int] | None:
    """Dijkstra from node 0 to node 1 over the visible pairs ``ok``."""
    d = np.linalg.norm(nodes[:, None, :] - nodes[None, :, :], axis=-1)
    n = len(nodes)
    best = np.full(n, np.inf)
    prev = np.full(n, -1)
    best[0] = 0.0
    heap = [(0.0, 0)]
    while heap:
        c, i = heapq.heappop(heap)
        if c > best[i]:
            continue
        if i == 1:
            break
        for j in np.flatnonzero(ok[i]).tolist():
            cj = c + float(d[i, j])
            if cj < best[j]:
                best[j], prev[j] = cj, i
                heapq.heappush(heap, (cj, j))
    if not math.isfinite(best[1]):
        return None
    path = [1]
    while path[-1] != 0:
        path.append(int(prev[path[-1]]))
    return path[::-1]


def _corners(geometry: shapely.Geometry) -> FloatArray:
    rings: list[FloatArray] = []
    for poly in getattr(geometry, "geoms", [geometry]):
        if poly.is_empty:
            continue
        rings.append(np.asarray(poly.exterior.coords)[:-1, :2])
        rings.extend(np.asarray(r.coords)[:-1, :2] for r in poly.interiors)
    return np.vstack(rings) if rings else np.zeros((0, 2))


def visibility_waypoints(a_xy: Sequence[float], b_xy: Sequence[float], keep_out: KeepOut,
                         clearance_m: float) -> FloatArray | None:
    """The corners (``(k, 2)``) of the shortest path from ``a`` to ``b`` over the corners of the
    keep-out grown by ``clearance_m``; every segment keeps ``clearance_m / 2`` from the keep-out (the
    two ends' own segments only keep out of it). None if there is no such path."""
    corners, corner_ok, _ = keep_out.corner_graph(clearance_m)
    ends = np.vstack([np.asarray(a_xy, dtype=float)[:2], np.asarray(b_xy, dtype=float)[:2]])
    nodes = np.vstack([ends, corners])
    n = len(nodes)
    ok = np.zeros((n, n), dtype=bool)
    ok[2:, 2:] = corner_ok
    # the two ends' own segments only keep out of the keep-out itself (an end may lie close to it)
    i = np.repeat([0, 1], n)
    j = np.tile(np.arange(n), 2)
    sel = i != j
    i, j = i[sel], j[sel]
    hit = shapely.intersects(keep_out.geometry, shapely.linestrings(np.stack([nodes[i], nodes[j]], axis=1)))
    ok[i[~hit], j[~hit]] = True
    ok[j[~hit], i[~hit]] = True
    path = _shortest_path(nodes, ok)
    return None if path is None else nodes[path[1:-1]]


def _end_variants(q: Sequence[float], radius_m: float, arrive: bool) -> list[tuple[list[float], FloatArray]]:
    """Ways to leave pose ``q`` (or, ``arrive``, to come into it) before routing round a keep-out: its
    pose after :data:`LEAD_TURN_RADII` turn radii straight on, or after a quarter or half turn on its
    left or right turning circle (flown backwards from ``q`` when arriving). Each with the horizontal
    polyline flown between ``q`` and it."""
    x, y, h = float(q[0]), float(q[1]), float(q[3])
    sign = -1.0 if arrive else 1.0
    out: list[tuple[list[float], FloatArray]] = []
    for lead in LEAD_TURN_RADII:
        d = lead * radius_m
        end = [x + sign * d * math.cos(h), y + sign * d * math.sin(h), float(q[2]), h, 0.0]
        out.append((end, np.array([[x, y], end[:2]])))
    for side in (1.0, -1.0):  # left, right
        cx, cy = x - side * radius_m * math.sin(h), y + side * radius_m * math.cos(h)
        for turn in LEAD_TURNS_RAD:
            th = np.linspace(0.0, sign * side * turn, 9)
            hs = h + th
            px = cx + side * radius_m * np.sin(hs)
            py = cy - side * radius_m * np.cos(hs)
            end = [float(px[-1]), float(py[-1]), float(q[2]), float(hs[-1]), 0.0]
            out.append((end, np.stack([px, py], axis=1)))
    return out


def _chain_poses(q0: Sequence[float], q1: Sequence[float], corners: FloatArray) -> list[tuple[float, ...]]:
    """Poses ``q0 -> corners -> q1``: each corner heading along the bisector of its two segments, the
    altitude shared out along the way in proportion to the horizontal distance."""
    p0 = np.array([q0[0], q0[1]], dtype=float)
    p1 = np.array([q1[0], q1[1]], dtype=float)
    pts2 = np.vstack([p0, corners, p1])
    seg = np.diff(pts2, axis=0)
    run = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
    frac = run / run[-1] if run[-1] > 0 else np.linspace(0.0, 1.0, len(run))
    z = float(q0[2]) + frac * (float(q1[2]) - float(q0[2]))
    poses: list[tuple[float, ...]] = [tuple(float(v) for v in q0[:5])]
    for k in range(1, len(pts2) - 1):
        d_in, d_out = seg[k - 1], seg[k]
        u = d_in / max(np.hypot(*d_in), 1e-12) + d_out / max(np.hypot(*d_out), 1e-12)
        heading = math.atan2(u[1], u[0]) if np.hypot(*u) > 1e-9 else math.atan2(d_out[1], d_out[0])
        poses.append((float(pts2[k, 0]), float(pts2[k, 1]), float(z[k]), heading, 0.0))
    poses.append(tuple(float(v) for v in q1[:5]))
    return poses


def direct_samples(q0s: FloatArray, q1s: FloatArray, radius_m: float, pitch_min_rad: float,
                   pitch_max_rad: float, step_m: float = DEFAULT_STEP_M) -> list[FloatArray]:
    """The samples ``(n, 3)`` of the plain 3D Dubins path of every pair of poses (one batched search)."""
    pts, offsets, _ = dubins3d_sample_batch(q0s, q1s, radius_m, pitch_min_rad, pitch_max_rad, step_m)
    return [pts[offsets[i]:offsets[i + 1], :3] for i in range(len(offsets) - 1)]


def _q(q: Sequence[float]) -> tuple[float, float, float, float, float]:
    v = [float(x) for x in q]
    return (v[0], v[1], v[2], v[3], v[4] if len(v) > 4 else 0.0)


def route(q0: Sequence[float], q1: Sequence[float], radius_m: float, pitch_min_rad: float,
          pitch_max_rad: float, keep_out: KeepOut | None, *, step_m: float = DEFAULT_STEP_M,
          direct: FloatArray | None = None) -> Routed | None:
    """A path ``q0 -> q1`` (poses ``x, y, z, heading[, pitch]``) that stays out of ``keep_out``, or
    None when the plain 3D Dubins path already does (or there is no keep-out). ``direct``: that
    path's samples, when the caller has them. See :func:`route_many`."""
    if keep_out is None:
        return None
    return route_many([q0], [q1], radius_m, pitch_min_rad, pitch_max_rad, keep_out, step_m=step_m,
                      directs=None if direct is None else [direct])[0]


def route_many(q0s: Sequence[Sequence[float]] | FloatArray, q1s: Sequence[Sequence[float]] | FloatArray,
               radius_m: float,
               pitch_min_rad: float, pitch_max_rad: float, keep_out: KeepOut, *,
               step_m: float = DEFAULT_STEP_M, directs: Sequence[FloatArray] | None = None
               ) -> list[Routed | None]:
    """:func:`route` of every pair (the Dubins searches of all pairs and all chains batched). Of the
    clearances :data:`CLEARANCES` (turn radii) the first whose chain stays clear is taken; if none
    does, the chain that enters the keep-out least far is returned (a caller may check
    :meth:`KeepOut.touches_path`)."""
    a = [_q(q) for q in q0s]
    b = [_q(q) for q in q1s]
    n = len(a)
    out: list[Routed | None] = [None] * n
    if directs is None:
        moving = [i for i in range(n) if not (math.dist(a[i][:3], b[i][:3]) <= 1e-9
                                              and abs(a[i][3] - b[i][3]) <= 1e-12)]
        samples = direct_samples(np.array([a[i] for i in moving]).reshape(-1, 5),
                                 np.array([b[i] for i in moving]).reshape(-1, 5),
                                 radius_m, pitch_min_rad, pitch_max_rad, step_m)
        direct: dict[int, FloatArray] = dict(zip(moving, samples, strict=True))
    else:
        direct = dict(enumerate(directs))
    todo = [i for i, pts in direct.items() if keep_out.touches_path(pts)]
    fallback: dict[int, tuple[float, Routed]] = {}

    def lay(chains: list[tuple[int, list[tuple[float, ...]]]]) -> list[int]:
        """Fly each chain (one batched Dubins search; a pair may have several): the shortest clear one of
        a pair is its route; a pair with none keeps the shallowest so far as its fallback and is
        returned."""
        if not chains:
            return []
        starts = np.array([p for _, poses in chains for p in poses[:-1]])
        ends = np.array([p for _, poses in chains for p in poses[1:]])
        all_pts, offsets, lengths = dubins3d_sample_batch(starts, ends, radius_m, pitch_min_rad,
                                                          pitch_max_rad, step_m)
        leg = 0
        left: set[int] = set()
        clear: dict[int, Routed] = {}
        for i, poses in chains:
            pieces: list[FloatArray] = []
            total = 0.0
            for p0, p1 in zip(poses[:-1], poses[1:], strict=True):
                smp = all_pts[offsets[leg]:offsets[leg + 1], :3].copy()
                smp[0], smp[-1] = p0[:3], p1[:3]
                pieces.append(smp if not pieces else smp[1:])
                total += float(lengths[leg])
                leg += 1
            pts = np.vstack(pieces)
            routed = Routed(pts, total, len(poses) - 2)
            if not keep_out.touches_path(pts):
                if i not in clear or total < clear[i].length_m:
                    clear[i] = routed
                continue
            depth = float(keep_out.geometry.intersection(shapely.LineString(pts[:, :2])).length)
            if i not in fallback or depth < fallback[i][0]:
                fallback[i] = (depth, routed)
            left.add(i)
        for i, routed in clear.items():
            out[i] = routed
        return sorted(left - set(clear))

    for factor in CLEARANCES:
        if not todo:
            break
        chains: list[tuple[int, list[tuple[float, ...]]]] = []
        for i in todo:
            corners = visibility_waypoints(a[i][:2], b[i][:2], keep_out, factor * max(radius_m, 1.0))
            if corners is not None:
                chains.append((i, _chain_poses(a[i], b[i], corners)))
        left = lay(chains)
        todo = left + [i for i in todo if i not in {c for c, _ in chains}]
    # Still in: a turn at an end swings into the keep-out (an end heading towards it, or the corner
    # chain ignoring the ends' headings). Leave q0 and come into q1 by the ways of
    # :func:`_end_variants` whose own stretch is clear and route between those: straight on at both
    # ends first (2, then 4 turn radii), then every pairing of the ways; the shortest clear chain of
    # the first stage that has one is taken.
    if todo:
        r = max(radius_m, 1.0)
        ways: dict[int, tuple[list[int], list[int]]] = {}
        var: dict[int, tuple[list[tuple[list[float], FloatArray]], ...]] = {}
        for i in todo:
            var[i] = (_end_variants(a[i], r, False), _end_variants(b[i], r, True))
            out_ok, in_ok = ([k for k, v in enumerate(side) if not keep_out.touches_path(v[1])]
                             for side in var[i])
            ways[i] = (out_ok, in_ok)
        n_lead = len(LEAD_TURN_RADII)
        stages: list[list[tuple[int, int]]] = [[(k, k)] for k in range(n_lead)]
        stages.append([(k0, k1) for k0 in range(len(var[todo[0]][0])) for k1 in range(len(var[todo[0]][1]))
                       if not (k0 == k1 < n_lead)])
        for stage in stages:
            for factor in CLEARANCES:
                if not todo:
                    break
                chains = []
                for i in todo:
                    for k0, k1 in stage:
                        if k0 not in ways[i][0] or k1 not in ways[i][1]:
                            continue
                        e0, e1 = var[i][0][k0][0], var[i][1][k1][0]
                        corners = visibility_waypoints(e0[:2], e1[:2], keep_out, factor * r)
                        if corners is not None:
                            chains.append((i, [a[i], *_chain_poses(_q(e0), _q(e1), corners), b[i]]))
                todo = lay(chains) + [i for i in todo if i not in {c for c, _ in chains}]
    for i in todo:
        if i in fallback:
            out[i] = fallback[i][1]
    return out
