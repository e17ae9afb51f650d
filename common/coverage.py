"""Coverage lines of one area for one vehicle, and coverage measured by rasterising.

Pipeline (Fields2Cover's stages: area -> swaths -> route -> path):

1. **Sweep angle.** Lines run along ``(cos a, sin a)``. The number of lines for a direction is
   ``max(1, ceil((W - w) / s) + 1)`` with ``W`` the polygon's width across the lines, ``w`` the swath
   and ``s = w * (1 - overlap)`` the spacing. Candidates are every edge direction of the polygon (the
   minimum width of a convex polygon is across one of them) and a fine grid (:data:`ANGLE_STEP_RAD`),
   as Fields2Cover's brute-force swath generator does. Cost: fewest lines, then the least total length
   (lines + exact Dubins turns, best entry and pattern).
2. **Lines.** Offsets are centred on the polygon, ``s`` apart. Each strip ``[o - w/2, o + w/2]``
   clips the polygon; the line spans the clipped piece's along-track extent plus ``lead_in_m`` at
   both ends, so the swath rectangles of the lines cover the polygon exactly (not approximately).
3. **Route.** ``boustrophedon`` visits lines in order (turns between adjacent lines; below the turn
   diameter the Dubins path between opposite headings is the loop turn); ``skip`` visits them so that
   consecutive lines are ``k`` lines apart, ``k = ceil(2 r / s)`` (blocks of ``2k`` lines flown as
   chains ``k-1, 2k-1, k-2, 2k-2, ..., 0, k``, the last block absorbing the remainder; needs ``N >= 2k``).
   ``auto`` takes the shorter of the two.
4. **Path.** Maneuver lines are 2D Dubins paths (:func:`common.dubins.dubins2d`) of the vehicle's
   turn radius at the area's altitude.

An area offers its entry/exit alternatives: which side the first line is on x which way it is flown
(4, or 2 for a one-line area); the angle search runs once for all of them.

:func:`coverage_fraction` measures how much of a polygon (less holes) a swath swept along tracks
covers, on a grid of cell centres; it never trusts the plan.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely import affinity

from common.dubins import (
    _TURNS,
    WORDS,
    DubinsPath2D,
    _normalise,
    _same_pose,
    _words_normalised,
    dubins2d_length_batch,
)
from common.errors import GeometryError
from common.keepout import KEEP_OUT_MARGIN_M, KeepOut, route_many
from common.lines import Line
from common.safety import _point_polyline_distance
from common.types import Area, Obstacle, Scenario, Vehicle

Pattern = Literal["auto", "boustrophedon", "skip"]
PATTERNS: tuple[str, ...] = ("auto", "boustrophedon", "skip")
ANGLE_STEP_RAD = math.radians(0.5)
DEFAULT_LEAD_IN_M = 0.0
ARC_SAMPLE_RAD = math.radians(10.0)  # maneuver arcs are sampled at least this finely
_EPS = 1e-9

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------------------------- types
@dataclass(frozen=True, eq=False)
class AreaLayout:
    """One way to fly one area: mapping and maneuver lines alternating, mapping first and last."""

    area_id: str
    vehicle_id: str
    entry: int
    sweep_angle_rad: float
    spacing_m: float
    lines: tuple[Line, ...]
    pattern: str = "boustrophedon"  # the route used: "boustrophedon" | "skip" | "ring" | "tangent"
    swath_width_m: float = 0.0

    @property
    def entry_pose(self) -> tuple[float, float, float, float]:
        """``(x, y, z, heading_rad)`` at the start of the first mapping line."""
        first = self.lines[0]
        return (*first.start_m, first.start_heading_rad)

    @property
    def exit_pose(self) -> tuple[float, float, float, float]:
        """``(x, y, z, heading_rad)`` at the end of the last mapping line."""
        last = self.lines[-1]
        return (*last.end_m, last.end_heading_rad)

    @property
    def mapping_lines(self) -> tuple[Line, ...]:
        return tuple(ln for ln in self.lines if ln.kind == "mapping")

    @property
    def maneuver_lines(self) -> tuple[Line, ...]:
        return tuple(ln for ln in self.lines if ln.kind == "maneuver")

    @property
    def mapping_length_m(self) -> float:
        return float(sum(ln.length_m for ln in self.lines if ln.kind == "mapping"))

    @property
    def maneuver_length_m(self) -> float:
        return float(sum(ln.length_m for ln in self.lines if ln.kind == "maneuver"))

    @property
    def length_m(self) -> float:
        return self.mapping_length_m + self.maneuver_length_m

    def mapping_time_s(self, speed_m_s: float) -> float:
        """Time to fly the whole area task (mapping and maneuver lines) at ``speed_m_s``."""
        if not speed_m_s > 0.0:
            raise ValueError(f"speed must be > 0, got {speed_m_s!r}")
        return self.length_m / speed_m_s

    def mapping_segments_xy(self) -> FloatArray:
        """The mapping lines as ``(n, 2, 2)`` segments, for :func:`coverage_fraction` (a curved one, an
        orbit round a keep-out, as the segments of its sampled path)."""
        segs = []
        for ln in self.mapping_lines:
            if ln.path_m is None:
                segs.append(np.array([[ln.start_m[:2], ln.end_m[:2]]], dtype=float))
            else:
                p = np.asarray(ln.path_m, dtype=float)[:, :2]
                segs.append(np.stack([p[:-1], p[1:]], axis=1))
        return np.concatenate(segs) if segs else np.zeros((0, 2, 2))


@dataclass(frozen=True)
class Disc:
    """A circular hole (an obstacle's ground footprint) for :func:`coverage_fraction`."""

    center_xy: tuple[float, float]
    radius_m: float


@dataclass(frozen=True)
class _Sweep:
    """The lines of one sweep angle, in offset order (before routing)."""

    angle_rad: float
    offsets_m: FloatArray  # (N,) across-track
    u0_m: FloatArray  # (N,) along-track start (incl. lead-in)
    u1_m: FloatArray  # (N,) along-track end

    @property
    def n(self) -> int:
        return int(self.offsets_m.shape[0])

    def points(self, u: FloatArray, index: NDArray[np.intp]) -> FloatArray:
        """``(k, 2)`` xy of along-track ``u`` on lines ``index``."""
        c, s = math.cos(self.angle_rad), math.sin(self.angle_rad)
        o = self.offsets_m[index]
        return np.stack([u * c - o * s, u * s + o * c], axis=-1)


# -------------------------------------------------------------------------------------- geometry
def _polygon(area_or_xy: Area | ArrayLike) -> FloatArray:
    xy = area_or_xy.polygon_m if isinstance(area_or_xy, Area) else area_or_xy
    p = np.asarray(xy, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 3 or not np.all(np.isfinite(p)):
        raise GeometryError(f"a polygon needs >= 3 finite (x, y) vertices, got shape {p.shape}")
    if abs(_signed_area(p)) <= _EPS * max(1.0, float(np.ptp(p)) ** 2):
        raise GeometryError("degenerate polygon (zero area)")
    return p


def _signed_area(p: FloatArray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _edge_angles(p: FloatArray) -> FloatArray:
    d = np.roll(p, -1, axis=0) - p
    keep = np.hypot(d[:, 0], d[:, 1]) > _EPS
    return np.mod(np.arctan2(d[keep, 1], d[keep, 0]), math.pi)


def _line_counts(p: FloatArray, angles: FloatArray, spacing_m: float, swath_m: float) -> NDArray[np.intp]:
    """Number of lines needed across the polygon for each sweep angle (vectorised)."""
    v = -p[:, :1] * np.sin(angles)[None, :] + p[:, 1:] * np.cos(angles)[None, :]  # (m, K)
    width = v.max(axis=0) - v.min(axis=0)
    n = np.ceil((width - swath_m) / spacing_m - 1e-9) + 1
    return np.maximum(n, 1).astype(np.intp)


def _strip_extents(
    u: FloatArray, v: FloatArray, lo: FloatArray, hi: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Along-track extent ``[min u, max u]`` of the polygon ``(u, v)`` clipped to each strip ``[lo, hi]``.

    The clipped convex piece's extreme points are polygon vertices inside the strip or crossings of
    the polygon's edges with the strip's two boundaries.
    """
    inside = (v[None, :] >= lo[:, None] - _EPS) & (v[None, :] <= hi[:, None] + _EPS)
    umin = np.where(inside, u[None, :], np.inf).min(axis=1)
    umax = np.where(inside, u[None, :], -np.inf).max(axis=1)
    u1, v1 = np.roll(u, -1), np.roll(v, -1)
    dv = v1 - v
    moving = np.abs(dv) > _EPS
    safe_dv = np.where(moving, dv, 1.0)
    for c in (lo, hi):
        t = (c[:, None] - v[None, :]) / safe_dv[None, :]
        ok = moving[None, :] & (t >= 0.0) & (t <= 1.0)
        uc = u[None, :] + t * (u1 - u)[None, :]
        umin = np.minimum(umin, np.where(ok, uc, np.inf).min(axis=1))
        umax = np.maximum(umax, np.where(ok, uc, -np.inf).max(axis=1))
    return umin, umax


def _sweep(p: FloatArray, angle: float, spacing_m: float, swath_m: float, lead_in_m: float) -> _Sweep:
    c, s = math.cos(angle), math.sin(angle)
    u = p[:, 0] * c + p[:, 1] * s
    v = -p[:, 0] * s + p[:, 1] * c
    vmin, vmax = float(v.min()), float(v.max())
    n = int(_line_counts(p, np.array([angle]), spacing_m, swath_m)[0])
    offsets = 0.5 * (vmin + vmax) + (np.arange(n) - 0.5 * (n - 1)) * spacing_m
    hw = 0.5 * swath_m
    umin, umax = _strip_extents(u, v, np.maximum(offsets - hw, vmin), np.minimum(offsets + hw, vmax))
    bad = ~np.isfinite(umin) | ~np.isfinite(umax)
    if np.any(bad):  # cannot happen for a valid polygon; keep the geometry well defined anyway
        mid = 0.5 * (float(u.min()) + float(u.max()))
        umin, umax = np.where(bad, mid, umin), np.where(bad, mid, umax)
    return _Sweep(angle, offsets.astype(float), umin - lead_in_m, umax + lead_in_m)


@dataclass(frozen=True)
class _Sweeps:
    """The lines of ``K`` sweep angles that all need the same number of lines ``N`` (arrays ``(K, N)``)."""

    angles_rad: FloatArray  # (K,)
    cos: FloatArray  # (K,) math.cos of each angle (the same values _Sweep.points uses)
    sin: FloatArray  # (K,)
    offsets_m: FloatArray  # (K, N)
    u0_m: FloatArray  # (K, N)
    u1_m: FloatArray  # (K, N)

    def one(self, k: int) -> _Sweep:
        return _Sweep(float(self.angles_rad[k]), self.offsets_m[k].copy(), self.u0_m[k].copy(),
                      self.u1_m[k].copy())


def _sweeps(
    p: FloatArray, angles: Sequence[float], n: int, spacing_m: float, swath_m: float, lead_in_m: float
) -> _Sweeps:
    """:func:`_sweep` of every angle at once, for angles that all need ``n`` lines (the same numbers)."""
    a = np.asarray(angles, dtype=float)
    c = np.array([math.cos(x) for x in angles])
    s = np.array([math.sin(x) for x in angles])
    u = p[None, :, 0] * c[:, None] + p[None, :, 1] * s[:, None]  # (K, m)
    v = -p[None, :, 0] * s[:, None] + p[None, :, 1] * c[:, None]
    vmin, vmax = v.min(axis=1), v.max(axis=1)
    offsets = 0.5 * (vmin + vmax)[:, None] + ((np.arange(n) - 0.5 * (n - 1)) * spacing_m)[None, :]
    hw = 0.5 * swath_m
    lo = np.maximum(offsets - hw, vmin[:, None])
    hi = np.minimum(offsets + hw, vmax[:, None])
    # _strip_extents over (K, N strips, m vertices)
    inside = (v[:, None, :] >= lo[:, :, None] - _EPS) & (v[:, None, :] <= hi[:, :, None] + _EPS)
    umin = np.where(inside, u[:, None, :], np.inf).min(axis=2)
    umax = np.where(inside, u[:, None, :], -np.inf).max(axis=2)
    u1, v1 = np.roll(u, -1, axis=1), np.roll(v, -1, axis=1)
    dv = v1 - v
    moving = np.abs(dv) > _EPS
    safe_dv = np.where(moving, dv, 1.0)
    for bound in (lo, hi):
        t = (bound[:, :, None] - v[:, None, :]) / safe_dv[:, None, :]
        ok = moving[:, None, :] & (t >= 0.0) & (t <= 1.0)
        uc = u[:, None, :] + t * (u1 - u)[:, None, :]
        umin = np.minimum(umin, np.where(ok, uc, np.inf).min(axis=2))
        umax = np.maximum(umax, np.where(ok, uc, -np.inf).max(axis=2))
    bad = ~np.isfinite(umin) | ~np.isfinite(umax)
    if np.any(bad):  # cannot happen for a valid polygon; keep the geometry well defined anyway
        mid = (0.5 * (u.min(axis=1) + u.max(axis=1)))[:, None]
        umin, umax = np.where(bad, mid, umin), np.where(bad, mid, umax)
    return _Sweeps(a, c, s, offsets, umin - lead_in_m, umax + lead_in_m)


# ----------------------------------------------------------------------------------------- routes
def skip_step(spacing_m: float, turn_radius_m: float) -> int:
    """How many lines apart consecutive lines of the skip route are: ``max(2, ceil(2 r / s))``."""
    return max(2, math.ceil(2.0 * turn_radius_m / spacing_m - 1e-9))


def skip_order(n: int, k: int) -> NDArray[np.intp] | None:
    """Visit order of ``n`` lines with consecutive lines at least ``k`` apart, or None if impossible.

    Blocks of ``2k`` lines (the last one takes the remainder, so it has ``2k..4k-1``); in a block the
    chains ``r, r+k, r+2k, ...`` are flown for ``r = k-1`` down to ``0``. Every step is ``>= k`` lines
    and at most ``4k - 2``, so the route progresses across the area (no long transits back).
    """
    if k < 1 or n < 2 * k:
        return None
    order: list[int] = []
    n_blocks = n // (2 * k)
    for b in range(n_blocks):
        base = 2 * k * b
        size = 2 * k if b < n_blocks - 1 else n - base
        for r in range(k - 1, -1, -1):
            order.extend(range(base + r, base + size, k))
    return np.asarray(order, dtype=np.intp)


def _route_orders(
    n: int, pattern: str, spacing_m: float, radius_m: float
) -> list[tuple[str, NDArray[np.intp]]]:
    """Candidate (name, order) routes for ``pattern``."""
    boustro = ("boustrophedon", np.arange(n, dtype=np.intp))
    if pattern == "boustrophedon":
        return [boustro]
    skips = [("skip", o) for o in skip_orders(n, skip_step(spacing_m, radius_m))]
    if pattern == "skip":
        return skips or [boustro]
    # auto: the skip routes only when the spacing is tighter than the turn diameter
    if skips and spacing_m < 2.0 * radius_m:
        return [boustro, *skips]
    return [boustro]


def skip_orders(n: int, k: int) -> list[NDArray[np.intp]]:
    """The candidate skip routes: :func:`skip_order`, and the interleaved passes ``0, k, 2k, ..., 1,
    1+k, ...`` when every step of those is ``>= k`` too (one long transit per pass, fewer detours on
    small areas). The route cost decides between them."""
    out: list[NDArray[np.intp]] = []
    blocks = skip_order(n, k)
    if blocks is None:
        return out
    out.append(blocks)
    passes = np.concatenate([np.arange(j, n, k, dtype=np.intp) for j in range(k)])
    if np.abs(np.diff(passes)).min() >= k and not np.array_equal(passes, blocks):
        out.append(passes)
    return out


def n_entries(n_lines: int) -> int:
    """Entry/exit alternatives of an area with ``n_lines`` lines: side x direction (4), or 2 for one line."""
    return 4 if n_lines >= 2 else 2


def _entry_bits(entry: int, n_lines: int) -> tuple[bool, bool]:
    """(mirror the side, reverse the first line's direction)."""
    if not 0 <= entry < n_entries(n_lines):
        raise ValueError(f"entry must be in [0, {n_entries(n_lines)}) for {n_lines} line(s), got {entry}")
    if n_lines < 2:
        return False, bool(entry)
    return bool(entry // 2), bool(entry % 2)


def _sequence(
    sw: _Sweep, order: NDArray[np.intp], entry: int
) -> tuple[NDArray[np.intp], FloatArray, FloatArray]:
    """Line indices in flight order, and the start / end poses ``(N, 3)`` (x, y, heading) of each."""
    mirror, reverse = _entry_bits(entry, sw.n)
    idx = (sw.n - 1 - order) if mirror else order
    forward = (np.arange(sw.n) % 2 == 0) != reverse
    ua = np.where(forward, sw.u0_m[idx], sw.u1_m[idx])
    ub = np.where(forward, sw.u1_m[idx], sw.u0_m[idx])
    heading = np.where(forward, sw.angle_rad, sw.angle_rad + math.pi)
    heading = np.mod(heading + math.pi, 2.0 * math.pi) - math.pi
    starts = np.column_stack([sw.points(ua, idx), heading])
    ends = np.column_stack([sw.points(ub, idx), heading])
    return idx, starts, ends


def _route_cost(sw: _Sweep, routes: list[tuple[str, NDArray[np.intp]]], radius_m: float) -> FloatArray:
    """Total length (lines + Dubins turns) of every (route, entry) pair, shape ``(len(routes), entries)``."""
    line_len = float(np.sum(sw.u1_m - sw.u0_m))
    ne = n_entries(sw.n)
    if sw.n < 2:
        return np.full((len(routes), ne), line_len)
    q0s, q1s = [], []
    for _, order in routes:
        for e in range(ne):
            _, starts, ends = _sequence(sw, order, e)
            q0s.append(ends[:-1])
            q1s.append(starts[1:])
    turns = dubins2d_length_batch(np.concatenate(q0s), np.concatenate(q1s), radius_m)
    return line_len + turns.reshape(len(routes), ne, sw.n - 1).sum(axis=2)


def _route_costs(sws: _Sweeps, routes: list[tuple[str, NDArray[np.intp]]], radius_m: float) -> FloatArray:
    """:func:`_route_cost` of every sweep at once (one batched Dubins call): ``(K, routes, entries)``."""
    k_n, n = sws.offsets_m.shape
    line_len = (sws.u1_m - sws.u0_m).sum(axis=1)  # (K,)
    ne = n_entries(n)
    if n < 2:
        return np.broadcast_to(line_len[:, None, None], (k_n, len(routes), ne)).copy()
    heading_fwd = np.mod(sws.angles_rad + math.pi, 2.0 * math.pi) - math.pi
    heading_back = np.mod(sws.angles_rad + math.pi + math.pi, 2.0 * math.pi) - math.pi
    c, s = sws.cos[:, None], sws.sin[:, None]
    q0s, q1s = [], []
    for _, order in routes:
        for e in range(ne):
            mirror, reverse = _entry_bits(e, n)
            idx = (n - 1 - order) if mirror else order
            forward = (np.arange(n) % 2 == 0) != reverse
            ua = np.where(forward, sws.u0_m[:, idx], sws.u1_m[:, idx])  # (K, N)
            ub = np.where(forward, sws.u1_m[:, idx], sws.u0_m[:, idx])
            o = sws.offsets_m[:, idx]
            heading = np.where(forward, heading_fwd[:, None], heading_back[:, None])
            # ends of lines 0..N-2 to the starts of lines 1..N-1, as in _sequence and _Sweep.points
            q0s.append(np.stack([ub * c - o * s, ub * s + o * c, heading], axis=-1)[:, :-1])
            q1s.append(np.stack([ua * c - o * s, ua * s + o * c, heading], axis=-1)[:, 1:])
    a = np.stack(q0s, axis=1).reshape(-1, 3)  # (K, R*E, N-1, 3) flattened
    b = np.stack(q1s, axis=1).reshape(-1, 3)
    turns = dubins2d_length_batch(a, b, radius_m).reshape(k_n, len(routes), ne, n - 1)
    return line_len[:, None, None] + turns.sum(axis=3)


# ---------------------------------------------------------------------------------------- layouts
def _spacing(area: Area, vehicle: Vehicle) -> tuple[float, float]:
    w = float(vehicle.swath_width_m)
    if not (w > 0.0 and math.isfinite(w)):
        raise GeometryError(f"vehicle {vehicle.id}: swath width must be > 0, got {w!r}")
    if not 0.0 <= area.overlap < 1.0:
        raise GeometryError(f"area {area.id}: overlap must be in [0, 1), got {area.overlap!r}")
    return w * (1.0 - area.overlap), w


def _radius(vehicle: Vehicle) -> float:
    r = float(vehicle.turn_radius_m)
    if not (r > 0.0 and math.isfinite(r)):
        raise GeometryError(f"vehicle {vehicle.id}: turn radius must be > 0, got {r!r}")
    return r


def best_sweep_angle(
    area: Area, vehicle: Vehicle, *, pattern: Pattern = "auto", lead_in_m: float | None = None,
    angle_step_rad: float = ANGLE_STEP_RAD,
) -> float:
    """The sweep angle (rad, in ``[0, pi)``) of fewest lines, then least total length."""
    return _search(area, vehicle, pattern, _lead(lead_in_m), angle_step_rad).angle_rad


def _lead(lead_in_m: float | None) -> float:
    lead = DEFAULT_LEAD_IN_M if lead_in_m is None else float(lead_in_m)
    if not (lead >= 0.0 and math.isfinite(lead)):
        raise GeometryError(f"lead-in must be >= 0, got {lead_in_m!r}")
    return lead


def _search(area: Area, vehicle: Vehicle, pattern: str, lead: float, angle_step_rad: float) -> _Sweep:
    """Fewest lines over edge directions and the grid; among those, the least total length.

    Lengths are exact (lines + batched Dubins turns). When many angles tie on the line count, every
    tied edge direction and every 4th tied grid angle are evaluated, then the tied angles within 4
    grid steps of the best so far (coarse to fine; the length varies smoothly with the angle). All
    tied angles need the same number of lines, so each stage is one vectorised evaluation over its
    angles (one Dubins batch); ties on the length go to the angle evaluated first.
    """
    if pattern not in PATTERNS:
        raise ValueError(f"pattern must be one of {PATTERNS}, got {pattern!r}")
    p = _polygon(area)
    spacing, swath = _spacing(area, vehicle)
    radius = _radius(vehicle)
    edges = np.unique(np.round(_edge_angles(p), 12))
    grid = np.arange(0.0, math.pi, angle_step_rad)
    n_edges = _line_counts(p, edges, spacing, swath)
    n_grid = _line_counts(p, grid, spacing, swath)
    n_min = min(int(n_edges.min()), int(n_grid.min()))
    tied_grid = grid[n_grid == n_min]
    routes = _route_orders(n_min, pattern, spacing, radius)
    angles: list[float] = []
    costs: list[float] = []
    stages: list[tuple[int, _Sweeps]] = []  # (index of the stage's first angle, its sweeps)

    def evaluate(candidates: NDArray[np.float64]) -> None:
        seen = set(angles)
        new = [a for a in dict.fromkeys(candidates.tolist()) if a not in seen]
        if not new:
            return
        sws = _sweeps(p, new, n_min, spacing, swath, lead)
        stages.append((len(angles), sws))
        angles.extend(new)
        costs.extend(_route_costs(sws, routes, radius).reshape(len(new), -1).min(axis=1).tolist())

    def best() -> int:
        return int(np.argmin(np.asarray(costs)))  # the first of equal costs, as evaluated

    evaluate(edges[n_edges == n_min])
    if len(tied_grid) <= 24:
        evaluate(tied_grid)
    else:
        evaluate(tied_grid[::4])
        gap = np.abs((tied_grid - angles[best()] + math.pi / 2) % math.pi - math.pi / 2)
        evaluate(tied_grid[gap <= 4.5 * angle_step_rad])
    i = best()
    start, sws = max((st for st in stages if st[0] <= i), key=lambda st: st[0])
    return sws.one(i - start)


def _build(
    area: Area, vehicle: Vehicle, sw: _Sweep, entries: Sequence[int], pattern: str, spacing: float,
    swath: float,
) -> list[AreaLayout]:
    radius = _radius(vehicle)
    for entry in entries:
        _entry_bits(entry, sw.n)  # validates the entry index
    routes = _route_orders(sw.n, pattern, spacing, radius)
    costs = _route_cost(sw, routes, radius)
    best = [routes[int(np.argmin(costs[:, e]))] for e in entries]
    # the turns of every entry alternative in one batch
    seqs = [_sequence(sw, order, e)[1:] for e, (_, order) in zip(entries, best, strict=True)]
    z = float(area.altitude_m)
    turns = _maneuvers(
        area.id, np.concatenate([ends[:-1] for _, ends in seqs]),
        np.concatenate([starts[1:] for starts, _ in seqs]), radius, z,
    )
    out: list[AreaLayout] = []
    for j, (e, (name, _)) in enumerate(zip(entries, best, strict=True)):
        starts, ends = seqs[j]
        mine = turns[j * (sw.n - 1):(j + 1) * (sw.n - 1)]
        lines: list[Line] = []
        for i in range(sw.n):
            if i > 0:
                lines.append(mine[i - 1])
            h = float(starts[i, 2])
            lines.append(
                Line("mapping", area.id, (float(starts[i, 0]), float(starts[i, 1]), z),
                     (float(ends[i, 0]), float(ends[i, 1]), z), h, h)
            )
        out.append(AreaLayout(area.id, vehicle.id, e, sw.angle_rad, spacing, tuple(lines), name, swath))
    return out


def _turn_paths(q0s: FloatArray, q1s: FloatArray, radius: float) -> list[DubinsPath2D]:
    """``dubins2d(q0s[i], q1s[i], radius)`` for every row, the six words of all rows at once."""
    r = float(radius)
    k = q0s.shape[0]
    if k == 0:
        return []
    same = _same_pose(q0s, q1s, np.full(k, r))
    alpha, beta, d = _normalise(q0s, q1s, np.full(k, r))
    params = _words_normalised(alpha, beta, d)  # (6, 3, k)
    best = np.argmin(params.sum(axis=1), axis=0)
    out: list[DubinsPath2D] = []
    for i in range(k):
        pose0 = (float(q0s[i, 0]), float(q0s[i, 1]), float(q0s[i, 2]))
        pose1 = (float(q1s[i, 0]), float(q1s[i, 1]), float(q1s[i, 2]))
        if bool(same[i]):
            out.append(DubinsPath2D(pose0, pose1, r, "LSL", (0.0, 0.0, 0.0)))
            continue
        w = int(best[i])
        seg = params[w, :, i] * r
        out.append(DubinsPath2D(pose0, pose1, r, WORDS[w], (float(seg[0]), float(seg[1]), float(seg[2]))))
    return out


def _maneuvers(task: str, q0s: FloatArray, q1s: FloatArray, radius: float, z: float) -> list[Line]:
    """The maneuver lines ``q0s[i] -> q1s[i]`` (``(k, 3)`` poses): one batched word evaluation and
    one batched pose evaluation for all of them (the same numbers as :func:`_maneuver` one by one)."""
    paths = _turn_paths(q0s, q1s, radius)
    if not paths:
        return []
    # stations of every path (straights at their ends, arcs every ARC_SAMPLE_RAD), concatenated
    per_path: list[FloatArray] = []
    for path in paths:
        stations: list[FloatArray] = []
        done = 0.0
        for letter, seg in zip(path.kind, path.segment_lengths_m, strict=True):
            n = 1 if letter == "S" else max(1, math.ceil(seg / (radius * ARC_SAMPLE_RAD) - 1e-9))
            stations.append(done + np.linspace(0.0, seg, n + 1)[:-1])
            done += seg
        per_path.append(np.concatenate([*stations, [path.length]]))
    counts = np.array([len(st) for st in per_path])
    owner = np.repeat(np.arange(len(paths)), counts)
    length = np.array([p.length for p in paths])[owner]
    segs = np.array([p.segment_lengths_m for p in paths])[owner]  # (S, 3)
    turn = np.array([_TURNS[p.kind] for p in paths], dtype=float)[owner]
    s = np.clip(np.concatenate(per_path), 0.0, length)
    x, y, h = q0s[owner, 0].astype(float), q0s[owner, 1].astype(float), q0s[owner, 2].astype(float)
    r = float(radius)
    done_s = np.zeros(s.shape)
    with np.errstate(invalid="ignore"):
        for j in range(3):  # DubinsPath2D.pose_at over all paths: straight or arc per element
            ds = np.clip(s - done_s, 0.0, segs[:, j])
            tj = turn[:, j]
            h1 = h + tj * ds / r
            arc_x = x + tj * r * (np.sin(h1) - np.sin(h))
            arc_y = y - tj * r * (np.cos(h1) - np.cos(h))
            straight = tj == 0.0
            x, y, h = (
                np.where(straight, x + ds * np.cos(h), arc_x), np.where(straight, y + ds * np.sin(h), arc_y),
                np.where(straight, h, h1),
            )
            done_s = done_s + segs[:, j]
    xy = np.column_stack([x, y])
    out: list[Line] = []
    start = 0
    for i, cnt in enumerate(counts.tolist()):
        q0, q1 = q0s[i], q1s[i]
        xyz = np.column_stack([xy[start:start + cnt], np.full(cnt, z)])
        start += cnt
        xyz[0, :2], xyz[-1, :2] = q0[:2], q1[:2]
        out.append(Line(
            "maneuver", task, (float(q0[0]), float(q0[1]), z), (float(q1[0]), float(q1[1]), z),
            float(q0[2]), float(q1[2]), path_m=xyz, length_m=float(paths[i].length),
        ))
    return out


def layout_area(
    area: Area, vehicle: Vehicle, entry: int = 0, *, pattern: Pattern = "auto",
    lead_in_m: float | None = None, sweep_angle_rad: float | None = None, keep_out: KeepOut | None = None,
) -> AreaLayout:
    """Lay one entry alternative of ``area`` for ``vehicle``.

    ``sweep_angle_rad`` forces the line direction (otherwise searched); ``lead_in_m`` extends every
    line at both ends beyond the exact swath-covering extent (default :data:`DEFAULT_LEAD_IN_M`).
    ``keep_out``: where the vehicle may not fly (``common.keepout``); lines are clipped by it and
    turns routed round it. A non-convex area, one with holes or one near a keep-out is laid in strip
    pieces (:func:`_complex_layouts`); a plain convex one as always.
    """
    if pattern not in PATTERNS:
        raise ValueError(f"pattern must be one of {PATTERNS}, got {pattern!r}")
    if area.ring_m is not None:
        return ring_layouts(area, vehicle, keep_out)[entry % RING_ENTRIES]
    lead = _lead(lead_in_m)
    if needs_pieces(area, vehicle, keep_out):
        return _complex_layouts(area, vehicle, pattern, lead, keep_out, sweep_angle_rad, [entry])[0]
    spacing, swath = _spacing(area, vehicle)
    if sweep_angle_rad is None:
        sw = _search(area, vehicle, pattern, lead, ANGLE_STEP_RAD)
    else:
        sw = _sweep(_polygon(area), float(sweep_angle_rad) % math.pi, spacing, swath, lead)
    return _turns_kept_out(_build(area, vehicle, sw, [entry], pattern, spacing, swath), vehicle, keep_out)[0]


def layout_alternatives(
    area: Area, vehicle: Vehicle, *, pattern: Pattern = "auto", lead_in_m: float | None = None,
    keep_out: KeepOut | None = None,
) -> tuple[AreaLayout, ...]:
    """Every entry/exit alternative of ``area`` for ``vehicle``; ``result[e] == layout_area(..., e)``."""
    if pattern not in PATTERNS:
        raise ValueError(f"pattern must be one of {PATTERNS}, got {pattern!r}")
    if area.ring_m is not None:
        return ring_layouts(area, vehicle, keep_out)
    lead = _lead(lead_in_m)
    if needs_pieces(area, vehicle, keep_out):
        return tuple(_complex_layouts(area, vehicle, pattern, lead, keep_out, None, None))
    spacing, swath = _spacing(area, vehicle)
    sw = _search(area, vehicle, pattern, lead, ANGLE_STEP_RAD)
    return tuple(_turns_kept_out(_build(area, vehicle, sw, range(n_entries(sw.n)), pattern, spacing, swath),
                                 vehicle, keep_out))


def layouts_at_angle(
    area: Area, vehicle: Vehicle, sweep_angle_rad: float, *, pattern: Pattern = "auto",
    lead_in_m: float | None = None, keep_out: KeepOut | None = None,
) -> tuple[AreaLayout, ...]:
    """Every entry/exit alternative of ``area`` for ``vehicle`` with its lines at ``sweep_angle_rad``
    (an online re-layout round obstacles tries several angles: ``companion.relayout``)."""
    if pattern not in PATTERNS:
        raise ValueError(f"pattern must be one of {PATTERNS}, got {pattern!r}")
    if area.ring_m is not None:  # an orbit has no line direction
        return ring_layouts(area, vehicle, keep_out)
    lead = _lead(lead_in_m)
    if needs_pieces(area, vehicle, keep_out):
        return tuple(_complex_layouts(area, vehicle, pattern, lead, keep_out,
                                      float(sweep_angle_rad) % math.pi, None))
    spacing, swath = _spacing(area, vehicle)
    sw = _sweep(_polygon(area), float(sweep_angle_rad) % math.pi, spacing, swath, lead)
    return tuple(_turns_kept_out(_build(area, vehicle, sw, range(n_entries(sw.n)), pattern, spacing, swath),
                                 vehicle, keep_out))


# ------------------------------------------------------------------------------- ring areas
RING_CLEARANCE_M = 14.0
"""A ring area's orbit keeps this much above ``R^s`` from the obstacle's surface: the pre-plan's
keep-out margin round known obstacles (``common.keepout.KEEP_OUT_MARGIN_M``, 12 m) and 2 m for the
orbit's tracking error, so neither the pre-plan's routing nor the in-flight correction moves it."""
RING_ENTRIES = 4
"""Entry alternatives of a ring: the orbit starts at one of this many points, a quarter turn apart."""
RING_SAMPLE_RAD = math.radians(5.0)


TANGENT_INNER_TOL_M = 2.0
"""Tangent passes (:func:`ring_layouts`) are this many metres at most short of the reach of one straight
pass tangent to the ring's circle: their number is the fewest that keeps the corners between them so
close."""
TANGENT_MIN_PASSES = 6
TANGENT_MARGIN_M = 5.0  # each tangent pass runs this much beyond the ground its swath must cover


def _ring_circle_m(area: Area, vehicle: Vehicle) -> float:
    if area.ring_m is None:
        raise ValueError(f"area {area.id} is not a ring")
    return float(area.ring_m[2]) + vehicle.safety_radius_m + RING_CLEARANCE_M


def tangent_passes(area: Area, vehicle: Vehicle) -> int:
    """How many straight passes tangent to the ring's circle (``keep_clear + R^s +``
    :data:`RING_CLEARANCE_M`) ``vehicle`` flies a ring area in, 0 for an orbit: a vehicle whose turn
    radius is more than :data:`TANGENT_INNER_TOL_M` above that circle cannot orbit on it (its orbit's
    swath would start ``turn radius - swath / 2`` from the centre), while ``n`` passes tangent to it
    from ``n`` directions map from ``(circle - swath / 2) / cos(pi / n)`` outwards."""
    rho = _ring_circle_m(area, vehicle)
    if vehicle.turn_radius_m <= rho + TANGENT_INNER_TOL_M:
        return 0
    reach = max(rho - 0.5 * vehicle.swath_width_m, 0.0)
    if reach <= 0.0:
        return TANGENT_MIN_PASSES
    n = math.ceil(math.pi / math.acos(reach / (reach + TANGENT_INNER_TOL_M)) - 1e-9)
    return max(TANGENT_MIN_PASSES, n)


def ring_radius_m(area: Area, vehicle: Vehicle) -> float:
    """The orbit ``vehicle`` flies a ring area at: ``keep_clear + R^s +`` :data:`RING_CLEARANCE_M`,
    at least its turn radius (the distance of its tangent passes from the centre when it flies them,
    :func:`tangent_passes`)."""
    rho = _ring_circle_m(area, vehicle)
    return rho if tangent_passes(area, vehicle) else max(rho, vehicle.turn_radius_m)


def ring_band_m(area: Area, vehicle: Vehicle) -> tuple[float, float]:
    """The annulus ``(inner, outer)`` round a ring area's centre that ``vehicle``'s orbit (or its
    tangent passes) maps."""
    r = ring_radius_m(area, vehicle)
    inner, outer = max(0.0, r - 0.5 * vehicle.swath_width_m), r + 0.5 * vehicle.swath_width_m
    n = tangent_passes(area, vehicle)
    return (inner / math.cos(math.pi / n), outer) if n else (inner, outer)


def ring_layouts(area: Area, vehicle: Vehicle, keep_out: KeepOut | None = None) -> tuple[AreaLayout, ...]:
    """A ring area's :data:`RING_ENTRIES` alternatives: one curved mapping line, a full counter-clockwise
    lap of :func:`ring_radius_m` at the area's altitude from entry ``k`` at angle ``k pi / 2``, a
    little more than a lap (half a swath) so the swath's flat ends overlap; or, for a vehicle that
    cannot turn on that circle, its tangent passes (:func:`tangent_layouts`)."""
    if area.ring_m is None:
        raise ValueError(f"area {area.id} is not a ring")
    if tangent_passes(area, vehicle):
        return tangent_layouts(area, vehicle, keep_out)
    cx, cy = float(area.ring_m[0]), float(area.ring_m[1])
    r = ring_radius_m(area, vehicle)
    z = float(area.altitude_m)
    sweep = 2.0 * math.pi + 0.5 * vehicle.swath_width_m / r
    n = max(8, math.ceil(sweep / RING_SAMPLE_RAD))
    out = []
    for k in range(RING_ENTRIES):
        a0 = 0.5 * math.pi * k
        t = a0 + np.linspace(0.0, sweep, n + 1)
        path = np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t), np.full(n + 1, z)])
        line = Line("mapping", area.id, tuple(path[0]), tuple(path[-1]),
                    wrap_angle(float(t[0]) + 0.5 * math.pi), wrap_angle(float(t[-1]) + 0.5 * math.pi),
                    path_m=path)
        out.append(AreaLayout(area.id, vehicle.id, k, 0.0, 0.0, (line,), "ring", vehicle.swath_width_m))
    return tuple(out)


def tangent_layouts(area: Area, vehicle: Vehicle, keep_out: KeepOut | None = None) -> tuple[AreaLayout, ...]:
    """A ring area flown as :func:`tangent_passes` straight mapping lines, each tangent to the ring's
    circle at angles ``2 pi j / n`` round the centre and long enough that its swath rectangle covers
    its share of the band (:func:`ring_band_m`) out to the outer edge, joined by 2D Dubins turns
    (laid round the obstacle's keep-out, ``keep_clear + R^s +`` ``KEEP_OUT_MARGIN_M``, and round
    ``keep_out``). Each pass may be flown either way; from entry ``k``'s first pass (at ``k / 4`` of
    the circle, counter-clockwise) the next is always the one (and the way) the shortest turn reaches,
    a turn that would enter the keep-out counting a full circle more."""
    assert area.ring_m is not None
    n = tangent_passes(area, vehicle)
    cx, cy, clear = (float(v) for v in area.ring_m)
    rho = _ring_circle_m(area, vehicle)
    z = float(area.altitude_m)
    radius = _radius(vehicle)
    half = ring_band_m(area, vehicle)[1] * math.tan(math.pi / n) + TANGENT_MARGIN_M
    phi = 2.0 * math.pi * np.arange(n) / n
    tx, ty = cx + rho * np.cos(phi), cy + rho * np.sin(phi)
    # oriented passes: 0..n-1 counter-clockwise round the centre, n..2n-1 the same lines the other way
    head = np.concatenate([phi + 0.5 * math.pi, phi - 0.5 * math.pi])
    px, py = np.concatenate([tx, tx]), np.concatenate([ty, ty])
    starts = np.column_stack([px - half * np.cos(head), py - half * np.sin(head), head])
    ends = np.column_stack([px + half * np.cos(head), py + half * np.sin(head), head])
    disc = shapely.Point(cx, cy).buffer(clear + vehicle.safety_radius_m + KEEP_OUT_MARGIN_M, quad_segs=16)
    geom = disc if keep_out is None else shapely.union_all([disc, keep_out.geometry])
    keep = KeepOut(geom, (keep_out.discs if keep_out is not None else ()))
    m = 2 * n
    i, j = np.divmod(np.arange(m * m), m)
    turns = _maneuvers(area.id, ends[i], starts[j], radius, z)
    cost = np.array([ln.length_m for ln in turns], dtype=float)
    blocked = np.array([keep.touches_path(ln.points()) for ln in turns])
    cost = (cost + np.where(blocked, 2.0 * math.pi * radius, 0.0)).reshape(m, m)
    out = []
    for e in range(RING_ENTRIES):
        order = [round(e * n / RING_ENTRIES) % n]
        flown = {order[0] % n}
        while len(order) < n:
            row = cost[order[-1]].copy()
            row[[k for k in range(m) if k % n in flown]] = np.inf
            nxt = int(np.argmin(row))
            order.append(nxt)
            flown.add(nxt % n)
        q0s = [tuple(ends[a]) for a in order[:-1]]
        q1s = [tuple(starts[b]) for b in order[1:]]
        links, _ = _connectors(area.id, q0s, q1s, [False] * len(q0s), vehicle, z, None, keep)
        lines: list[Line] = []
        for k, a in enumerate(order):
            lines.append(Line("mapping", area.id, (float(starts[a, 0]), float(starts[a, 1]), z),
                              (float(ends[a, 0]), float(ends[a, 1]), z), float(head[a]), float(head[a])))
            if k < len(links):
                lines.append(links[k])
        out.append(AreaLayout(area.id, vehicle.id, e, 0.0, 0.0, tuple(lines), "tangent",
                              vehicle.swath_width_m))
    return tuple(out)


# ------------------------------------------------------------- non-convex areas, holes, keep-outs
PIECE_ANGLE_STEP_RAD = math.radians(2.0)  # coarse grid of the strip-piece angle search
TURN_ROOM_RADII = 1.5  # a line clipped by a keep-out ends this many turn radii before it
COVER_MARGIN_M = 8.0
"""Strip pieces cover the ground grown by this (holes shrunk by it): a flown track a few metres off
its line, or late onto it after a turn, still covers the edges."""
_MIN_PIECE_M2 = 1e-2  # strip pieces of less ground than this are dropped


def is_convex(polygon: Sequence[tuple[float, float]]) -> bool:
    """Whether a simple polygon's vertices all turn the same way."""
    p = np.asarray(polygon, dtype=float)
    d = np.roll(p, -1, axis=0) - p
    cross = d[:, 0] * np.roll(d[:, 1], -1) - d[:, 1] * np.roll(d[:, 0], -1)
    return bool(np.all(cross >= -1e-9) or np.all(cross <= 1e-9))


def area_geometry(area: Area) -> shapely.Polygon:
    """The area's ground to map as a shapely polygon (its holes removed)."""
    return shapely.Polygon(area.polygon_m, area.holes_m)


def needs_pieces(area: Area, vehicle: Vehicle, keep_out: KeepOut | None) -> bool:
    """Whether ``area`` is laid in strip pieces: it is non-convex, has holes, or the vehicle's
    keep-out comes near enough to cut its lines (within half a swath and the cover margin; further
    out only turns can reach it, and :func:`_turns_kept_out` routes those)."""
    if area.holes_m or not is_convex(area.polygon_m):
        return True
    if keep_out is None:
        return False
    reach = 0.5 * vehicle.swath_width_m + COVER_MARGIN_M
    return bool(shapely.dwithin(keep_out.geometry, shapely.Polygon(area.polygon_m), reach))


PULL_BACK_RADII = (0.5, 1.0, 1.5, 2.0, 3.0)
"""A turn that finds no way round the keep-out between its two lines' ends is flown from ends pulled
back along the lines by the first of these (turn radii) that lets it clear (:func:`_pull_back_turns`)."""
MIN_PULLED_LINE_M = 10.0  # a line pulled back keeps at least this much


def _pull_back_turns(task: str, lines: Sequence[Line], vehicle: Vehicle, keep: KeepOut | None
                     ) -> tuple[Line, ...]:
    """``lines`` with each maneuver between two straight mapping lines that still enters ``keep`` (a loop
    swinging out past a line's end into it, with no way round) flown from the two lines' ends pulled
    back along them by the first of :data:`PULL_BACK_RADII` turn radii whose turn is clear; the mapping
    lines are shortened as much (each keeps :data:`MIN_PULLED_LINE_M`). A turn no pull-back clears is
    left as it was."""
    out = list(lines)
    if keep is None:
        return tuple(out)
    radius = _radius(vehicle)
    for i in range(1, len(out) - 1):
        ln, a, b = out[i], out[i - 1], out[i + 1]
        if (ln.kind != "maneuver" or a.kind != "mapping" or b.kind != "mapping" or a.path_m is not None
                or b.path_m is not None or not keep.touches_path(ln.points())):
            continue
        z = float(a.end_m[2])
        ha, hb = a.end_heading_rad, b.start_heading_rad
        for f in PULL_BACK_RADII:
            d = f * radius
            if a.length_m - d < MIN_PULLED_LINE_M or b.length_m - d < MIN_PULLED_LINE_M:
                break
            end = (a.end_m[0] - d * math.cos(ha), a.end_m[1] - d * math.sin(ha))
            start = (b.start_m[0] + d * math.cos(hb), b.start_m[1] + d * math.sin(hb))
            conn, _ = _connectors(task, [(end[0], end[1], ha)], [(start[0], start[1], hb)], [False],
                                  vehicle, z, None, keep)
            if not keep.touches_path(conn[0].points()):
                out[i - 1] = Line("mapping", a.task, a.start_m, (end[0], end[1], z), a.start_heading_rad, ha)
                out[i] = conn[0]
                out[i + 1] = Line("mapping", b.task, (start[0], start[1], z), b.end_m, hb, b.end_heading_rad)
                break
    return tuple(out)


def _turns_kept_out(layouts: list[AreaLayout], vehicle: Vehicle, keep_out: KeepOut | None
                    ) -> list[AreaLayout]:
    """Convex layouts with every maneuver that would enter the keep-out laid round it instead (a turn
    at an area's edge swings up to two turn radii out); the mapping lines are untouched."""
    if keep_out is None or not layouts:
        return layouts
    reach = 2.0 * vehicle.turn_radius_m + vehicle.swath_width_m
    if not shapely.dwithin(keep_out.geometry, shapely.MultiPoint(
            [ln.start_m[:2] for la in layouts for ln in la.lines]).convex_hull, reach):
        return layouts
    out = []
    for la in layouts:
        lines = list(la.lines)
        bad = [i for i, ln in enumerate(lines)
               if ln.kind == "maneuver" and keep_out.touches_path(ln.points())]
        if bad:
            z = float(lines[0].start_m[2])
            q0s = [(lines[i].start_m[0], lines[i].start_m[1], lines[i].start_heading_rad) for i in bad]
            q1s = [(lines[i].end_m[0], lines[i].end_m[1], lines[i].end_heading_rad) for i in bad]
            fixed, _ = _connectors(la.area_id, q0s, q1s, [False] * len(bad), vehicle, z, None, keep_out)
            for i, ln in zip(bad, fixed, strict=True):
                lines[i] = ln
            la = replace(la, lines=_pull_back_turns(la.area_id, lines, vehicle, keep_out))
        out.append(la)
    return out


@dataclass(frozen=True)
class _PieceSweep:
    """The strips of one angle that hold ground to map: a :class:`_Sweep` (each strip from its first
    piece's start to its last piece's end) and the pieces ``(k, 2)`` (u intervals) of every strip."""

    sweep: _Sweep
    pieces: tuple[FloatArray, ...]


def _rotated(geom: shapely.Geometry, angle: float) -> shapely.Geometry:
    c, s = math.cos(angle), math.sin(angle)
    return affinity.affine_transform(geom, [c, s, -s, c, 0.0, 0.0])  # (x, y) -> (u, v)


def _intervals(geoms: NDArray[np.object_], n: int, min_area: float | None) -> list[FloatArray]:
    """Per input geometry (``n`` of them), the sorted, merged u extents ``(k, 2)`` of its parts."""
    parts, index = shapely.get_parts(geoms, return_index=True)
    out: list[list[list[float]]] = [[] for _ in range(n)]
    if len(parts):
        b = shapely.bounds(parts)
        keep = np.ones(len(parts), dtype=bool) if min_area is None else shapely.area(parts) > min_area
        if min_area is None:
            keep &= shapely.length(parts) > 0.0
        for i, lo, hi in zip(index[keep].tolist(), b[keep, 0].tolist(), b[keep, 2].tolist(), strict=True):
            out[i].append([lo, hi])
    merged: list[FloatArray] = []
    for iv in out:
        iv.sort()
        m: list[list[float]] = []
        for lo, hi in iv:
            if m and lo <= m[-1][1] + 1e-6:
                m[-1][1] = max(m[-1][1], hi)
            else:
                m.append([lo, hi])
        merged.append(np.asarray(m, dtype=float).reshape(-1, 2))
    return merged


def _subtract(iv: FloatArray, blocked: FloatArray) -> FloatArray:
    """Intervals ``iv`` less the intervals ``blocked`` (both ``(k, 2)``, sorted)."""
    out: list[tuple[float, float]] = []
    for lo, hi in iv.tolist():
        cur = lo
        for b0, b1 in blocked.tolist():
            if b1 <= cur or b0 >= hi:
                continue
            if b0 > cur:
                out.append((cur, b0))
            cur = max(cur, b1)
        if cur < hi:
            out.append((cur, hi))
    return np.asarray([x for x in out if x[1] - x[0] > 1e-6], dtype=float).reshape(-1, 2)


def _piece_sweep(target: shapely.Geometry, keep: shapely.Geometry | None, angle: float, spacing_m: float,
                 swath_m: float, lead_in_m: float, room_m: float) -> _PieceSweep:
    """The strip pieces of ``target`` (the ground to map) at ``angle``: strips centred on it, ``s``
    apart; each strip's ground split into its connected parts, each part's along-track extent a
    mapping line (its swath rectangle covers that part exactly); a line is clipped where it would
    enter the keep-out ``keep``, ``room_m`` short of it."""
    rt = _rotated(target, angle)
    u0, v0, u1, v1 = rt.bounds
    width = v1 - v0
    n = max(1, math.ceil((width - swath_m) / spacing_m - 1e-9) + 1)
    offsets = 0.5 * (v0 + v1) + (np.arange(n) - 0.5 * (n - 1)) * spacing_m
    hw = 0.5 * swath_m
    boxes = shapely.box(u0 - 1.0, offsets - hw, u1 + 1.0, offsets + hw)
    pieces = _intervals(shapely.intersection(rt, boxes), n, _MIN_PIECE_M2)
    pieces = [p + np.array([-lead_in_m, lead_in_m]) if len(p) else p for p in pieces]
    if keep is not None:
        rk = _rotated(keep, angle).buffer(0.05, quad_segs=2)  # a line grazing the keep-out is cut too
        reach = room_m + lead_in_m + 1.0
        lines = shapely.linestrings(np.stack([np.column_stack([np.full(n, u0 - reach), offsets]),
                                              np.column_stack([np.full(n, u1 + reach), offsets])], axis=1))
        blocked = _intervals(shapely.intersection(rk, lines), n, None)
        pieces = [_subtract(p, b + np.array([-room_m, room_m])) if len(b) else p
                  for p, b in zip(pieces, blocked, strict=True)]
    keep_strip = [i for i, p in enumerate(pieces) if len(p)]
    if not keep_strip:
        raise GeometryError("no ground of the area can be mapped clear of the keep-out")
    firsts = np.array([pieces[i][0, 0] for i in keep_strip])
    lasts = np.array([pieces[i][-1, 1] for i in keep_strip])
    sw = _Sweep(float(angle), offsets[keep_strip].astype(float), firsts, lasts)
    return _PieceSweep(sw, tuple(pieces[i] for i in keep_strip))


def _complex_search(target: shapely.Geometry, keep: shapely.Geometry | None, area: Area, vehicle: Vehicle,
                    pattern: str, lead: float, room: float) -> _PieceSweep:
    """Fewest strips over edge directions and a coarse grid, then the least length (lines, straight
    gaps and Dubins turns, best route and entry), refined round the best at :data:`ANGLE_STEP_RAD`."""
    spacing, swath = _spacing(area, vehicle)
    radius = _radius(vehicle)
    rings = [np.asarray(area.polygon_m, dtype=float), *(np.asarray(h, dtype=float) for h in area.holes_m)]
    edges = np.unique(np.round(np.concatenate([_edge_angles(r) for r in rings]), 9))
    grid = np.arange(0.0, math.pi, PIECE_ANGLE_STEP_RAD)
    cand = np.concatenate([edges, grid])
    ext = np.asarray(shapely.Polygon(area.polygon_m).exterior.coords, dtype=float)[:-1]
    counts = _line_counts(ext, cand, spacing, swath)
    cand = cand[counts == counts.min()]
    cache: dict[float, tuple[float, _PieceSweep]] = {}

    def cost(a: float) -> float:
        a = float(a) % math.pi
        if a not in cache:
            ps = _piece_sweep(target, keep, a, spacing, swath, lead, room)
            routes = _route_orders(ps.sweep.n, pattern, spacing, radius)
            cache[a] = (float(_route_cost(ps.sweep, routes, radius).min()), ps)
        return cache[a][0]

    if len(cand) > 40:
        cand = np.concatenate([edges[np.isin(edges, cand)], cand[len(edges):][::2]])
    best = min(cand.tolist(), key=cost)
    fine = best + ANGLE_STEP_RAD * np.arange(-3, 4)
    best = min([best, *fine.tolist()], key=cost)
    return cache[float(best) % math.pi][1]


def _complex_layouts(area: Area, vehicle: Vehicle, pattern: str, lead: float, keep_out: KeepOut | None,
                     angle: float | None, entries: Sequence[int] | None) -> list[AreaLayout]:
    """The entry alternatives of an area laid in strip pieces (see :func:`_piece_sweep`): within a
    strip the vehicle flies on from piece to piece (straight across a hole or a bay of the area, sensor
    off; round the keep-out if it is in the way), between strips it turns as in a convex area (turns
    that would enter the keep-out or a hole are routed round them)."""
    spacing, swath = _spacing(area, vehicle)
    radius = _radius(vehicle)
    target = area_geometry(area).buffer(COVER_MARGIN_M, quad_segs=4, join_style="mitre", mitre_limit=2.0)
    keep = None if keep_out is None else keep_out.geometry
    room = TURN_ROOM_RADII * radius
    if angle is None:
        ps = _complex_search(target, keep, area, vehicle, pattern, lead, room)
    else:
        ps = _piece_sweep(target, keep, angle, spacing, swath, lead, room)
    sw = ps.sweep
    todo = list(range(n_entries(sw.n))) if entries is None else list(entries)
    for e in todo:
        _entry_bits(e, sw.n)
    routes = _route_orders(sw.n, pattern, spacing, radius)
    costs = _route_cost(sw, routes, radius)
    holes = [shapely.Polygon(h) for h in area.holes_m]
    turn_keep = None
    if holes or keep is not None:
        turn_keep = KeepOut(shapely.union_all([*holes, *([keep] if keep is not None else [])]))
    z = float(area.altitude_m)
    c, s_ = math.cos(sw.angle_rad), math.sin(sw.angle_rad)
    plans: list[tuple[int, str, list[Line]]] = []  # (entry, route name, mapping lines in flight order)
    q0s: list[tuple[float, float, float]] = []
    q1s: list[tuple[float, float, float]] = []
    along: list[bool] = []  # the connector goes on along a strip (else: a turn to the next strip)
    for e in todo:
        name, order = routes[int(np.argmin(costs[:, e]))]
        idx, starts, _ = _sequence(sw, order, e)
        maps: list[Line] = []
        for k, i in enumerate(idx.tolist()):
            heading = float(starts[k, 2])
            forward = abs(wrap_angle(heading - sw.angle_rad)) < 0.5 * math.pi
            iv = ps.pieces[i] if forward else ps.pieces[i][::-1, ::-1]
            o = float(sw.offsets_m[i])
            for j, (ua, ub) in enumerate(iv.tolist()):
                a = (ua * c - o * s_, ua * s_ + o * c)
                b = (ub * c - o * s_, ub * s_ + o * c)
                if maps:
                    last = maps[-1]
                    q0s.append((last.end_m[0], last.end_m[1], heading if j else last.end_heading_rad))
                    q1s.append((a[0], a[1], heading))
                    along.append(j > 0)
                maps.append(Line("mapping", area.id, (a[0], a[1], z), (b[0], b[1], z), heading, heading))
        plans.append((e, name, maps))
    conns, routed = _connectors(area.id, q0s, q1s, along, vehicle, z, keep_out, turn_keep)
    discs = () if keep_out is None else keep_out.discs
    # discs whose ground the area holds (within half a swath of it): each gets an orbit if it can
    wanted = [j for j, (dx, dy, dk) in enumerate(discs)
              if shapely.Point(dx, dy).buffer(dk + 0.5 * swath).intersects(target)]
    out: list[AreaLayout] = []
    c_i = 0
    for e, name, maps in plans:
        slots = list(range(c_i, c_i + len(maps) - 1))  # this layout's connectors
        c_i += len(maps) - 1
        chosen: dict[int, list[Line]] = {}  # connector -> its replacement (maneuver, orbit, maneuver)
        if keep_out is not None and wanted:
            orbited: set[int] = set()
            # first the connectors routed round a disc on the way along a strip
            for i in slots:
                if i in routed and along[i]:
                    detour = _orbit_detour(area.id, q0s[i], q1s[i], discs, orbited, vehicle, z, keep_out)
                    if detour is not None:
                        chosen[i] = detour
            # then any disc left: the connectors nearest it
            for j in wanted:
                if j in orbited:
                    continue
                cx, cy, k_out = discs[j]
                near = sorted((i for i in slots if i not in chosen),
                              key=lambda i: shapely.LineString([q0s[i][:2], q1s[i][:2]]).distance(
                                  shapely.Point(cx, cy)) if q0s[i][:2] != q1s[i][:2] else
                              math.dist(q0s[i][:2], (cx, cy)))
                for i in near[:ORBIT_TRIES]:
                    keep = keep_out if along[i] or turn_keep is None else turn_keep
                    found = None
                    for extra in ORBIT_CLEARANCES_M:
                        rho = max(k_out + extra, 1.05 * radius)
                        found = _orbit_at(area.id, q0s[i], q1s[i], (cx, cy), rho, radius, z, keep)
                        if found is not None:
                            break
                    if found is not None:
                        chosen[i] = found
                        orbited.add(j)
                        break
        lines: list[Line] = []
        for k_, ln in enumerate(maps):
            if k_:
                i = slots[k_ - 1]
                lines.extend(chosen.get(i, [conns[i]]))
            lines.append(ln)
        # a turn over a hole is allowed (sensor off); only one into the hazards' keep-out is pulled back
        out.append(AreaLayout(area.id, vehicle.id, e, sw.angle_rad, spacing,
                              _pull_back_turns(area.id, lines, vehicle, keep_out), name, swath))
    return out


Pose2 = tuple[float, float, float]


def _connectors(task: str, q0s: Sequence[Pose2], q1s: Sequence[Pose2], along: Sequence[bool],
                vehicle: Vehicle, z: float, line_keep: KeepOut | None,
                turn_keep: KeepOut | None) -> tuple[list[Line], set[int]]:
    """The maneuver lines ``q0s[i] -> q1s[i]`` (x, y, heading) at altitude ``z``: 2D Dubins paths (one
    batch), those that would enter the keep-out (``line_keep`` on along a strip, ``turn_keep`` for a
    turn, which holds the holes too) laid as chains round it (:func:`common.keepout.route_many`).
    Also returns the indices of those laid round it."""
    if not q0s:
        return [], set()
    radius = _radius(vehicle)
    direct = _maneuvers(task, np.array(q0s, dtype=float), np.array(q1s, dtype=float), radius, z)
    out = list(direct)
    done: set[int] = set()
    for keep, want in ((line_keep, True), (turn_keep, False)):
        if keep is None:
            continue
        idx = [i for i in range(len(out)) if along[i] == want and keep.touches_path(direct[i].points())]
        if not idx:
            continue
        routed = route_many([(q0s[i][0], q0s[i][1], z, q0s[i][2]) for i in idx],
                            [(q1s[i][0], q1s[i][1], z, q1s[i][2]) for i in idx], radius,
                            vehicle.pitch_min_rad, vehicle.pitch_max_rad, keep,
                            directs=[direct[i].points() for i in idx])
        for i, r in zip(idx, routed, strict=True):
            if r is None:
                continue
            pts = r.points_m.copy()
            pts[:, 2] = z
            q0, q1 = q0s[i], q1s[i]
            out[i] = Line("maneuver", task, (q0[0], q0[1], z), (q1[0], q1[1], z), q0[2], q1[2], path_m=pts,
                          length_m=r.length_m)
            done.add(i)
    return out, done


ORBIT_CLEARANCES_M = (5.0, 10.0, 20.0)  # an orbit round a known obstacle flies this far outside its
# keep-out (the first at which the vehicle can get on and off it clear of the keep-out)
ORBIT_ENTRIES = 24
ORBIT_TRIES = 4  # connectors nearest a disc tried for its orbit when none went round it


def _orbit_detour(task: str, q0: Pose2, q1: Pose2, discs: Sequence[tuple[float, float, float]],
                  orbited: set[int], vehicle: Vehicle, z: float, keep_out: KeepOut) -> list[Line] | None:
    """In place of a connector routed round a known obstacle's keep-out disc on the way along a strip:
    a maneuver onto a full orbit round it (a mapping line: its swath maps the ground beside the disc
    that the clipped lines leave), the orbit, and a maneuver off it to the next piece. The first disc
    the straight way crosses that this layout has not orbited yet; of :data:`ORBIT_ENTRIES` tangent
    entries in each direction the shortest pair of 2D Dubins legs whose paths stay clear. None if no
    disc or no clear way."""
    a, b = np.array(q0[:2]), np.array(q1[:2])
    d = b - a
    hit = None
    for j, (cx, cy, k) in enumerate(discs):
        if j in orbited:
            continue
        t = float(np.clip(np.dot(np.array([cx, cy]) - a, d) / max(float(np.dot(d, d)), 1e-12), 0.0, 1.0))
        if math.dist((cx, cy), a + t * d) < k:
            hit = j
            break
    if hit is None:
        return None
    cx, cy, k = discs[hit]
    r = _radius(vehicle)
    for extra in ORBIT_CLEARANCES_M:
        rho = max(k + extra, 1.05 * r)
        found = _orbit_at(task, q0, q1, (cx, cy), rho, r, z, keep_out)
        if found is not None:
            orbited.add(hit)
            return found
    return None


def _orbit_at(task: str, q0: Pose2, q1: Pose2, centre: tuple[float, float], rho: float, r: float, z: float,
              keep_out: KeepOut) -> list[Line] | None:
    """Maneuver in, full orbit of radius ``rho`` round ``centre``, maneuver out, all clear of the
    keep-out (the shortest such of the tangent entries), or None."""
    cx, cy = centre
    theta = np.tile(np.linspace(0.0, 2.0 * math.pi, ORBIT_ENTRIES, endpoint=False), 2)
    turn = np.repeat([1.0, -1.0], ORBIT_ENTRIES)
    head = np.mod(theta + turn * 0.5 * math.pi + math.pi, 2.0 * math.pi) - math.pi
    poses = np.column_stack([cx + rho * np.cos(theta), cy + rho * np.sin(theta), head])
    n = len(theta)
    start = np.repeat(np.array([q0], dtype=float), n, axis=0)
    end = np.repeat(np.array([q1], dtype=float), n, axis=0)
    cost = dubins2d_length_batch(start, poses, r) + dubins2d_length_batch(poses, end, r)
    order = np.argsort(cost, kind="stable")
    ins = _maneuvers(task, start[order], poses[order], r, z)
    outs = _maneuvers(task, poses[order], end[order], r, z)
    m = max(8, math.ceil(2.0 * math.pi * rho / 5.0))
    for j, c in enumerate(order.tolist()):
        if keep_out.touches_path(ins[j].points()) or keep_out.touches_path(outs[j].points()):
            continue
        th = theta[c] + turn[c] * np.linspace(0.0, 2.0 * math.pi, m + 1)
        pts = np.column_stack([cx + rho * np.cos(th), cy + rho * np.sin(th), np.full(m + 1, z)])
        pts[-1] = pts[0]
        if keep_out.touches_path(pts):
            return None
        h = float(poses[c, 2])
        start_xyz = (float(pts[0, 0]), float(pts[0, 1]), z)
        orbit = Line("mapping", task, start_xyz, start_xyz, h, h, path_m=pts, length_m=2.0 * math.pi * rho)
        return [ins[j], orbit, outs[j]]
    return None


def wrap_angle(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


# --------------------------------------------------------------------------------------- coverage
Hole = Disc | ArrayLike


def _in_polygon(x: FloatArray, y: FloatArray, poly: FloatArray) -> NDArray[np.bool_]:
    """Even-odd point-in-polygon for arrays of points (any simple polygon)."""
    inside = np.zeros(x.shape, dtype=bool)
    xj, yj = poly[-1]
    for xi, yi in poly:
        crosses = (yi > y) != (yj > y)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # used only where it crosses
            xc = (xj - xi) * (y - yi) / (yj - yi) + xi
        inside ^= crosses & (x < xc)
        xj, yj = xi, yi
    return inside


def in_polygon(x: ArrayLike, y: ArrayLike, polygon: ArrayLike) -> NDArray[np.bool_]:
    """Which of the points ``(x, y)`` (arrays of one shape) lie inside ``polygon`` (even-odd rule)."""
    return _in_polygon(np.asarray(x, dtype=float), np.asarray(y, dtype=float),
                       np.asarray(polygon, dtype=float).reshape(-1, 2))


def polygon_distance_m(polygon: ArrayLike, xy: Sequence[float]) -> float:
    """Distance from point ``xy`` to a polygon's boundary, 0 inside it."""
    poly = np.asarray(polygon, dtype=float)
    x, y = np.array([float(xy[0])]), np.array([float(xy[1])])
    if _in_polygon(x, y, poly)[0]:
        return 0.0
    ring = np.column_stack([np.vstack([poly, poly[:1]]), np.zeros(len(poly) + 1)])
    return float(_point_polyline_distance(np.array([[x[0], y[0], 0.0]]), ring)[0])


def _tracks(track_xy: ArrayLike | Sequence[ArrayLike]) -> list[FloatArray]:
    try:
        a = np.asarray(track_xy, dtype=float)
    except ValueError:  # ragged: several polylines
        a = None
    if a is not None and a.ndim == 2:
        out = [a]
    elif a is not None and a.ndim == 3:
        out = list(a)
    elif a is not None and a.size == 0:
        out = []
    else:
        out = [np.asarray(t, dtype=float) for t in track_xy]  # type: ignore[union-attr]
    for t in out:
        if t.ndim != 2 or t.shape[1] < 2:
            raise GeometryError(f"a track must be an (n, 2) or (n, 3) polyline, got shape {t.shape}")
    return [t[:, :2] for t in out]


def _hole_mask(x: FloatArray, y: FloatArray, holes: Sequence[Hole]) -> NDArray[np.bool_]:
    out = np.zeros(x.shape, dtype=bool)
    for h in holes:
        if isinstance(h, Disc):
            out |= np.hypot(x - h.center_xy[0], y - h.center_xy[1]) <= h.radius_m
            continue
        a = np.asarray(h, dtype=float)
        if a.shape == (3,):  # (cx, cy, radius)
            out |= np.hypot(x - a[0], y - a[1]) <= a[2]
        elif a.ndim == 2 and a.shape[1] == 2 and a.shape[0] >= 3:
            out |= _in_polygon(x, y, a)
        else:
            raise GeometryError(f"a hole is a Disc, (cx, cy, r) or an (n, 2) polygon, got shape {a.shape}")
    return out


@dataclass(frozen=True, eq=False)
class CoverageRaster:
    """A grid of square cells over a polygon's bounding box: which cell centres are ``mappable`` (inside
    the polygon, outside its holes) and which a swath ``covered``. Arrays ``(ny, nx)``; cell ``(j, i)``
    has its centre at ``(x0_m + (i + 0.5) * resolution_m, y0_m + (j + 0.5) * resolution_m)``."""

    x0_m: float
    y0_m: float
    resolution_m: float
    mappable: NDArray[np.bool_]
    covered: NDArray[np.bool_]

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.mappable.shape[0]), int(self.mappable.shape[1]))

    @property
    def fraction(self) -> float:
        """Covered share of the mappable cells (1.0 when nothing is mappable)."""
        total = int(self.mappable.sum())
        return 1.0 if total == 0 else float((self.covered & self.mappable).sum()) / total

    @property
    def unmapped(self) -> NDArray[np.bool_]:
        """Mappable cells the swath never covered."""
        return self.mappable & ~self.covered

    def centres(self) -> tuple[FloatArray, FloatArray]:
        """``(gx, gy)``: the cell centres, each ``(ny, nx)``."""
        ny, nx = self.shape
        r = self.resolution_m
        return np.meshgrid(self.x0_m + (np.arange(nx) + 0.5) * r, self.y0_m + (np.arange(ny) + 0.5) * r)

    def same_grid(self, other: CoverageRaster) -> bool:
        return (self.shape == other.shape and self.x0_m == other.x0_m and self.y0_m == other.y0_m
                and self.resolution_m == other.resolution_m)

    def union(self, other: CoverageRaster) -> CoverageRaster:
        """Cells covered by either raster (the same grid; the mappable cells of ``self``)."""
        if not self.same_grid(other):
            raise GeometryError("coverage rasters on different grids cannot be combined")
        return CoverageRaster(self.x0_m, self.y0_m, self.resolution_m, self.mappable,
                              self.covered | other.covered)


def default_resolution_m(polygon_xy: ArrayLike, swath_width_m: float) -> float:
    """:func:`coverage_fraction`'s default cell size: ``min(swath / 20, sqrt(area) / 100)``."""
    return min(float(swath_width_m) / 20.0, math.sqrt(abs(_signed_area(_polygon(polygon_xy)))) / 100.0)


def coverage_grid(
    polygon_xy: ArrayLike, resolution_m: float, *, mask: Sequence[Hole] | None = None,
    max_cells: int = 2_000_000,
) -> CoverageRaster:
    """An empty :class:`CoverageRaster` (nothing covered) of ``resolution_m`` cells over the polygon's
    bounding box (coarser when it would exceed ``max_cells``), ``mask`` holes not mappable."""
    poly = _polygon(polygon_xy)
    res = float(resolution_m)
    if not (res > 0.0 and math.isfinite(res)):
        raise GeometryError(f"resolution must be > 0, got {resolution_m!r}")
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    span = hi - lo
    res = max(res, math.sqrt(float(span[0] * span[1]) / max_cells))
    nx, ny = max(1, math.ceil(span[0] / res)), max(1, math.ceil(span[1] / res))
    gx, gy = np.meshgrid(lo[0] + (np.arange(nx) + 0.5) * res, lo[1] + (np.arange(ny) + 0.5) * res)
    todo = _in_polygon(gx, gy, poly)
    if mask:
        todo &= ~_hole_mask(gx, gy, mask)
    return CoverageRaster(float(lo[0]), float(lo[1]), res, todo, np.zeros(todo.shape, dtype=bool))


def paint_swath(
    raster: CoverageRaster, track_xy: ArrayLike | Sequence[ArrayLike], swath_width_m: float, *,
    ends: Literal["flat", "round"] = "flat",
) -> None:
    """Mark (in place) the cells of ``raster`` within the swath swept along the track(s): ``swath_width_m``
    wide across each segment, round joins at interior vertices, ends square (``"flat"``) or round."""
    w = float(swath_width_m)
    if not (w > 0.0 and math.isfinite(w)):
        raise GeometryError(f"swath width must be > 0, got {swath_width_m!r}")
    if ends not in ("flat", "round"):
        raise ValueError(f"ends must be 'flat' or 'round', got {ends!r}")
    ny, nx = raster.shape
    res, x0, y0 = raster.resolution_m, raster.x0_m, raster.y0_m
    gx, gy = raster.centres()
    covered = raster.covered
    hw = 0.5 * w
    hw2 = hw * hw * (1.0 + 1e-9) + 1e-9

    def window(xa: float, xb: float, ya: float, yb: float) -> tuple[slice, slice] | None:
        i0 = max(0, math.floor((min(xa, xb) - hw - x0) / res - 0.5))
        i1 = min(nx, math.ceil((max(xa, xb) + hw - x0) / res + 0.5))
        j0 = max(0, math.floor((min(ya, yb) - hw - y0) / res - 0.5))
        j1 = min(ny, math.ceil((max(ya, yb) + hw - y0) / res + 0.5))
        if i0 >= i1 or j0 >= j1:
            return None
        return slice(j0, j1), slice(i0, i1)

    for track in _tracks(track_xy):
        if len(track) > 1:  # repeated samples (a hover) would make a join of no direction
            step = np.any(np.diff(track, axis=0) != 0.0, axis=1)
            track = track[np.concatenate([[True], step])]
        n = len(track)
        for i in range(n - 1):
            (xa, ya), (xb, yb) = track[i], track[i + 1]
            win = window(float(xa), float(xb), float(ya), float(yb))
            if win is None:
                continue
            px, py = gx[win] - xa, gy[win] - ya
            dx, dy = xb - xa, yb - ya
            l2 = dx * dx + dy * dy
            if l2 <= 0.0:
                continue
            t = (px * dx + py * dy) / l2
            if ends == "round":
                tc = np.clip(t, 0.0, 1.0)
                hit = (px - tc * dx) ** 2 + (py - tc * dy) ** 2 <= hw2
            else:
                tol = 1e-9 * max(1.0, math.sqrt(l2))
                hit = (t >= -tol / math.sqrt(l2)) & (t <= 1.0 + tol / math.sqrt(l2))
                hit &= (px * dy - py * dx) ** 2 <= hw2 * l2
            covered[win] |= hit
        joints = range(n) if ends == "round" else range(1, n - 1)
        for i in joints:
            xa, ya = float(track[i, 0]), float(track[i, 1])
            win = window(xa, xa, ya, ya)
            if win is None:
                continue
            px, py = gx[win] - xa, gy[win] - ya
            hit = px * px + py * py <= hw2
            if ends == "flat":  # a round join: only the wedge past the incoming and before the outgoing
                d0, d1 = track[i] - track[i - 1], track[i + 1] - track[i]  # segment (no disc past an end)
                hit &= (px * d0[0] + py * d0[1] >= 0.0) & (px * d1[0] + py * d1[1] <= 0.0)
            covered[win] |= hit


def coverage_raster(
    polygon_xy: ArrayLike, track_xy: ArrayLike | Sequence[ArrayLike], swath_width_m: float, *,
    resolution_m: float | None = None, mask: Sequence[Hole] | None = None,
    ends: Literal["flat", "round"] = "flat", max_cells: int = 2_000_000,
) -> CoverageRaster:
    """The :class:`CoverageRaster` :func:`coverage_fraction` measures on."""
    w = float(swath_width_m)
    if not (w > 0.0 and math.isfinite(w)):
        raise GeometryError(f"swath width must be > 0, got {swath_width_m!r}")
    res = default_resolution_m(polygon_xy, w) if resolution_m is None else float(resolution_m)
    raster = coverage_grid(polygon_xy, res, mask=mask, max_cells=max_cells)
    if raster.mappable.any():
        paint_swath(raster, track_xy, w, ends=ends)
    return raster


def coverage_fraction(
    polygon_xy: ArrayLike, track_xy: ArrayLike | Sequence[ArrayLike], swath_width_m: float, *,
    resolution_m: float | None = None, mask: Sequence[Hole] | None = None,
    ends: Literal["flat", "round"] = "flat", max_cells: int = 2_000_000,
) -> float:
    """Fraction of ``polygon_xy`` (less ``mask`` holes) within the swath swept along the track(s).

    ``track_xy``: one ``(n, 2|3)`` polyline, an ``(k, n, 2|3)`` stack, or a list of polylines.
    The swath is ``swath_width_m`` wide across each segment. ``ends="flat"`` ends every polyline
    square (a mapping line's footprint is a rectangle) with round joins at interior vertices;
    ``"round"`` adds half-discs at the ends too. Holes: :class:`Disc`, ``(cx, cy, r)`` or polygons.
    Measured on cell centres of a grid of ``resolution_m`` (default ``min(swath / 20, sqrt(area) / 100)``);
    a polygon with nothing left to map counts as fully covered (:func:`coverage_raster` gives the cells).
    """
    return coverage_raster(polygon_xy, track_xy, swath_width_m, resolution_m=resolution_m, mask=mask,
                           ends=ends, max_cells=max_cells).fraction


# ---- what a vehicle can reach round obstacles ---------------------------------------------------------
def keep_out_radius_m(obstacle: Obstacle, altitude_m: float, safety_radius_m: float) -> float:
    """Horizontal radius round an obstacle's axis that a vehicle at ``altitude_m`` must stay out of to
    keep ``safety_radius_m`` from its surface (0 where it passes clear above or below)."""
    r, rs = float(obstacle.radius_m), float(safety_radius_m)
    if obstacle.height_m is None:  # a sphere
        dz = altitude_m - float(obstacle.center_m[2])
        reach = r + rs
        return math.sqrt(reach * reach - dz * dz) if abs(dz) < reach else 0.0
    over = altitude_m - float(obstacle.height_m)  # a cylinder from the ground
    if over <= 0.0:
        return r + rs
    return r + math.sqrt(rs * rs - over * over) if over < rs else 0.0


def _mappable_cells(area: Area, obstacles: Sequence[Obstacle], resolution_m: float
                    ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Cell centres ``(gx, gy)`` of a ``resolution_m`` grid over ``area``'s bounding box and which of
    them are its mappable part: inside the polygon, outside its holes and every obstacle's ground
    footprint (as the run report measures coverage)."""
    poly = np.asarray(area.polygon_m, dtype=float)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    gx, gy = np.meshgrid(np.arange(lo[0] + 0.5 * resolution_m, hi[0], resolution_m),
                         np.arange(lo[1] + 0.5 * resolution_m, hi[1], resolution_m))
    holes: list[Hole] = [Disc((float(ob.center_m[0]), float(ob.center_m[1])), float(ob.radius_m))
                         for ob in obstacles if _disc_reaches(ob, float(ob.radius_m), lo, hi)]
    holes += [np.asarray(h, dtype=float) for h in area.holes_m]
    return gx, gy, _in_polygon(gx, gy, poly) & ~_hole_mask(gx, gy, holes)


def _disc_reaches(obstacle: Obstacle, radius_m: float, lo: FloatArray, hi: FloatArray) -> bool:
    """A disc of ``radius_m`` round ``obstacle``'s axis overlaps the box ``lo``-``hi``."""
    cx, cy = float(obstacle.center_m[0]), float(obstacle.center_m[1])
    return radius_m > 0.0 and not (cx + radius_m < lo[0] or cx - radius_m > hi[0]
                                   or cy + radius_m < lo[1] or cy - radius_m > hi[1])


def mappable_area_m2(area: Area, obstacles: Sequence[Obstacle], resolution_m: float = 2.0) -> float:
    """The area of ``area``'s mappable part (its polygon less the obstacles' footprints), on a raster."""
    return float(_mappable_cells(area, obstacles, resolution_m)[2].sum()) * resolution_m * resolution_m


REACH_MARGIN_M = RING_CLEARANCE_M
"""What a flight can reach keeps this much above ``R^s`` from every obstacle's surface (the clearance a
planned flight keeps: :data:`RING_CLEARANCE_M`); ground nearer is labelled ``keep_out``."""


def keep_out_discs_m(area: Area, vehicle: Vehicle, obstacles: Sequence[Obstacle],
                     margin_m: float = REACH_MARGIN_M) -> list[tuple[float, float, float]]:
    """``(cx, cy, r)`` round each obstacle that ``vehicle`` at ``area``'s altitude keeps its centre out of
    to stay ``R^s + margin_m`` from its surface (:func:`keep_out_radius_m`; none where it passes clear)."""
    out = []
    for ob in obstacles:
        r = keep_out_radius_m(ob, area.altitude_m, vehicle.safety_radius_m + margin_m)
        if r > 0.0:
            out.append((float(ob.center_m[0]), float(ob.center_m[1]), r))
    return out


def reach_geometry(area: Area, vehicle: Vehicle, obstacles: Sequence[Obstacle],
                   margin_m: float = REACH_MARGIN_M) -> shapely.Geometry | None:
    """The ground round ``area`` that ``vehicle``'s swath can reach at the area's altitude: within half a
    swath of a point outside every keep-out disc (:func:`keep_out_discs_m`), i.e. the free space grown
    by half a swath (exact for overlapping discs too). None: nothing near the area is kept out."""
    w2 = 0.5 * vehicle.swath_width_m
    poly = np.asarray(area.polygon_m, dtype=float)
    lo, hi = poly.min(axis=0) - 2.0 * w2, poly.max(axis=0) + 2.0 * w2
    discs = [d for d in keep_out_discs_m(area, vehicle, obstacles, margin_m)
             if d[2] > w2 and not (d[0] + d[2] < lo[0] or d[0] - d[2] > hi[0]
                                   or d[1] + d[2] < lo[1] or d[1] - d[2] > hi[1])]
    if not discs:
        return None
    blocked = shapely.union_all([shapely.Point(x, y).buffer(r, quad_segs=32) for x, y, r in discs])
    free = shapely.box(lo[0] - w2, lo[1] - w2, hi[0] + w2, hi[1] + w2).difference(blocked)
    return free.buffer(w2, quad_segs=32)


def reach_mask(gx: FloatArray, gy: FloatArray, area: Area, vehicle: Vehicle, obstacles: Sequence[Obstacle],
               margin_m: float = REACH_MARGIN_M) -> NDArray[np.bool_]:
    """Which ground points ``(gx, gy)`` ``vehicle``'s swath can reach at ``area``'s altitude while keeping
    ``R^s + margin_m`` from every obstacle (:func:`reach_geometry`; the rest is ground no flight of this
    vehicle can map: :func:`reachable_fraction`)."""
    geom = reach_geometry(area, vehicle, obstacles, margin_m)
    if geom is None:
        return np.ones(np.shape(gx), dtype=bool)
    shapely.prepare(geom)
    return np.asarray(shapely.intersects_xy(geom, np.asarray(gx, dtype=float), np.asarray(gy, dtype=float)),
                      dtype=bool)


def reachable_fraction(area: Area, vehicle: Vehicle, obstacles: Sequence[Obstacle],
                       resolution_m: float = 2.0) -> float:
    """How much of ``area``'s mappable part (its polygon less the obstacles' footprints, as the run
    report measures it) ``vehicle`` can map at all while keeping its ``R^s``: flying at the area's
    altitude its swath reaches no nearer an obstacle's axis than the keep-out radius there
    (:func:`keep_out_radius_m`, with :data:`REACH_MARGIN_M`) less half the swath (:func:`reach_geometry`).
    An upper bound of the area's coverage by that vehicle, whatever way round it flies (raster of
    ``resolution_m`` cells)."""
    gx, gy, mappable = _mappable_cells(area, obstacles, resolution_m)
    reach = reach_mask(gx, gy, area, vehicle, obstacles)
    n = int(mappable.sum())
    return 1.0 if n == 0 else float((mappable & reach).sum() / n)


def reachable_fractions(area: Area, vehicles: Sequence[Vehicle], obstacles: Sequence[Obstacle]
                        ) -> dict[str, float]:
    """:func:`reachable_fraction` of ``area`` for each of ``vehicles`` able to map it, by id."""
    return {v.id: reachable_fraction(area, v, obstacles) for v in vehicles if area.mappable_by(v)}


def fleet_reachable_fraction(scenario: Scenario) -> float:
    """The lowest, over ``scenario``'s areas, of the largest :func:`reachable_fraction` among the vehicles
    able to map each area: an upper bound of the smallest area coverage any flight of this fleet could
    reach while keeping every ``R^s`` (1.0 without areas)."""
    return min((max(reachable_fractions(a, scenario.vehicles, scenario.obstacles).values(), default=1.0)
                for a in scenario.areas), default=1.0)
