"""Safety geometry (PAPER.md section 9, ``Judge_safe``): pure, vectorised numpy.

Clearance conventions (the same everywhere in comap):

- to an **obstacle**: signed distance to its surface, negative inside. A sphere is
  ``|p - c| - r``; a vertical cylinder (``height_m`` set) spans ``z`` in ``[0, height_m]`` around the
  vertical axis through ``center_m``'s ``(x, y)`` (its ``z`` is ignored), and the distance is the exact
  signed distance to that capped cylinder (to the side wall, the top disc, or the rim);
- to a **neighbour**: centre-to-centre distance at the *same time*, its position interpolated on its
  broadcast time-stamped plan (:class:`NeighbourTrack`), held at its first / last point outside it.

A point is safe when every obstacle clearance is ``>= R^s`` and every neighbour distance is
``>= max(R^s, R^s_neighbour)``. :func:`judge_safe` checks the given samples; between samples ``h``
metres apart the true minimum can be up to ``h / 2`` lower (distance is 1-Lipschitz), so sample
finely (:func:`line_samples`' ``step_m``) or pass ``max_gap_m`` to densify.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.arrays import clip
from common.lines import Line

FloatArray = NDArray[np.float64]


class ObstacleLike(Protocol):
    """Anything shaped like :class:`common.types.Obstacle` or :class:`common.agent_io.SeenObstacle`."""

    @property
    def id(self) -> str: ...

    @property
    def center_m(self) -> tuple[float, float, float]: ...

    @property
    def radius_m(self) -> float: ...

    @property
    def height_m(self) -> float | None: ...


# --------------------------------------------------------------------------------------------- obstacles


@dataclass(frozen=True, eq=False)
class ObstacleSet:
    """Obstacles as arrays, spheres first then cylinders (``ids`` in that column order)."""

    ids: tuple[str, ...]
    sphere_center_m: FloatArray  # (ks, 3)
    sphere_radius_m: FloatArray  # (ks,)
    cyl_xy_m: FloatArray  # (kc, 2)
    cyl_radius_m: FloatArray  # (kc,)
    cyl_height_m: FloatArray  # (kc,)

    @classmethod
    def of(cls, obstacles: Sequence[ObstacleLike]) -> ObstacleSet:
        spheres = [o for o in obstacles if o.height_m is None]
        cyls = [o for o in obstacles if o.height_m is not None]
        return cls(
            ids=tuple(o.id for o in spheres) + tuple(o.id for o in cyls),
            sphere_center_m=np.array([o.center_m for o in spheres], dtype=float).reshape(-1, 3),
            sphere_radius_m=np.array([o.radius_m for o in spheres], dtype=float),
            cyl_xy_m=np.array([o.center_m[:2] for o in cyls], dtype=float).reshape(-1, 2),
            cyl_radius_m=np.array([o.radius_m for o in cyls], dtype=float),
            cyl_height_m=np.array([o.height_m for o in cyls], dtype=float),
        )

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def n_spheres(self) -> int:
        return len(self.sphere_radius_m)

    def subset(self, keep: NDArray[np.bool_]) -> ObstacleSet:
        """The obstacles whose column in ``keep`` (``(len(self),)``) is true, order kept."""
        ks = self.n_spheres
        ks_keep, kc_keep = keep[:ks], keep[ks:]
        return ObstacleSet(
            ids=tuple(i for i, k in zip(self.ids, keep, strict=True) if k),
            sphere_center_m=self.sphere_center_m[ks_keep],
            sphere_radius_m=self.sphere_radius_m[ks_keep],
            cyl_xy_m=self.cyl_xy_m[kc_keep],
            cyl_radius_m=self.cyl_radius_m[kc_keep],
            cyl_height_m=self.cyl_height_m[kc_keep],
        )

    def clearance(self, points_m: ArrayLike) -> FloatArray:
        """Signed distance from ``(..., 3)`` points to each obstacle's surface: ``(..., len(self))``."""
        p = np.asarray(points_m, dtype=float)
        cols: list[FloatArray] = []
        if self.n_spheres:
            cols.append(_sphere_sdf(p, self.sphere_center_m, self.sphere_radius_m))
        if len(self.cyl_radius_m):
            h = _hdist(p[..., None, :2], self.cyl_xy_m)
            cols.append(_cylinder_sdf(h, p[..., 2:3], self.cyl_radius_m, self.cyl_height_m))
        if not cols:
            return np.empty(p.shape[:-1] + (0,), dtype=float)
        return cols[0] if len(cols) == 1 else np.concatenate(cols, axis=-1)

    def circle_clearance(self, centre_xy_m: ArrayLike, radius_m: ArrayLike, z_m: ArrayLike) -> FloatArray:
        """Exact signed distance from horizontal circles to each obstacle: ``(...,)`` -> ``(..., k)``.

        A circle of centre ``(..., 2)``, radius ``(...,)`` at height ``(...,)``: its horizontal distance
        to a vertical axis at horizontal distance ``D`` from its centre is ``|D - rho|``, so spheres and
        vertical cylinders both have closed forms (used for the optimiser's escape-circle check).
        """
        c = np.asarray(centre_xy_m, dtype=float)
        rho = np.asarray(radius_m, dtype=float)[..., None]
        z = np.asarray(z_m, dtype=float)[..., None]
        cols: list[FloatArray] = []
        if self.n_spheres:
            h = np.abs(_hdist(c[..., None, :], self.sphere_center_m[:, :2]) - rho)
            dz = z - self.sphere_center_m[:, 2]
            cols.append(np.sqrt(h * h + dz * dz) - self.sphere_radius_m)
        if len(self.cyl_radius_m):
            h = np.abs(_hdist(c[..., None, :], self.cyl_xy_m) - rho)
            cols.append(_cylinder_sdf(h, z, self.cyl_radius_m, self.cyl_height_m))
        if not cols:
            return np.empty(c.shape[:-1] + (0,), dtype=float)
        return cols[0] if len(cols) == 1 else np.concatenate(cols, axis=-1)


def _hdist(a: FloatArray, b: FloatArray) -> FloatArray:
    """Horizontal distance between broadcast ``(..., 2)`` arrays."""
    dx = a[..., 0] - b[..., 0]
    dy = a[..., 1] - b[..., 1]
    return np.asarray(np.sqrt(dx * dx + dy * dy), dtype=float)


def _sphere_sdf(p: FloatArray, c: FloatArray, r: FloatArray) -> FloatArray:
    dx = p[..., None, 0] - c[:, 0]
    dy = p[..., None, 1] - c[:, 1]
    dz = p[..., None, 2] - c[:, 2]
    return np.asarray(np.sqrt(dx * dx + dy * dy + dz * dz) - r, dtype=float)


def sphere_clearance(points_m: ArrayLike, centers_m: ArrayLike, radii_m: ArrayLike) -> FloatArray:
    """``|p - c| - r`` for ``(..., 3)`` points and ``(k, 3)`` centres: ``(..., k)``, negative inside."""
    p = np.asarray(points_m, dtype=float)
    c = np.asarray(centers_m, dtype=float).reshape(-1, 3)
    r = np.asarray(radii_m, dtype=float).reshape(-1)
    return _sphere_sdf(p, c, r)


def cylinder_clearance(
    points_m: ArrayLike, centers_m: ArrayLike, radii_m: ArrayLike, heights_m: ArrayLike
) -> FloatArray:
    """Signed distance to vertical cylinders ``z in [0, H]`` about ``centers_m[:, :2]``: ``(..., k)``."""
    p = np.asarray(points_m, dtype=float)
    c = np.asarray(centers_m, dtype=float)
    c = c.reshape(-1, c.shape[-1])[:, :2]
    h = np.linalg.norm(p[..., None, :2] - c, axis=-1)
    r = np.asarray(radii_m, dtype=float).reshape(-1)
    height = np.asarray(heights_m, dtype=float).reshape(-1)
    return _cylinder_sdf(h, p[..., 2:3], r, height)


def _cylinder_sdf(h: FloatArray, z: FloatArray, r: FloatArray, height: FloatArray) -> FloatArray:
    """Capped cylinder from horizontal axis distance ``h`` and height ``z`` (broadcast)."""
    dr = h - r
    dz = np.maximum(z - height, -z)
    a, b = np.maximum(dr, 0.0), np.maximum(dz, 0.0)
    outside = np.sqrt(a * a + b * b)
    return np.asarray(np.minimum(np.maximum(dr, dz), 0.0) + outside, dtype=float)


def obstacle_clearance(points_m: ArrayLike, obstacles: Sequence[ObstacleLike]) -> FloatArray:
    """Signed surface distance from ``(..., 3)`` points to each obstacle, columns in input order."""
    p = np.asarray(points_m, dtype=float)
    out = np.empty(p.shape[:-1] + (len(obstacles),), dtype=float)
    for j, o in enumerate(obstacles):
        if o.height_m is None:
            out[..., j] = sphere_clearance(p, [o.center_m], [o.radius_m])[..., 0]
        else:
            out[..., j] = cylinder_clearance(p, [o.center_m], [o.radius_m], [o.height_m])[..., 0]
    return out


# -------------------------------------------------------------------------------------------- neighbours


@dataclass(frozen=True, eq=False)
class NeighbourTrack:
    """A neighbour's time-stamped predicted trajectory (its broadcast plan), piecewise linear in time.

    Positions before the first sample hold the first point, after the last hold the last point.
    ``safety_radius_m`` (if known) raises the required separation to ``max(own, theirs)``.
    """

    id: str
    times_s: FloatArray  # (m,), non-decreasing
    points_m: FloatArray  # (m, 3)
    safety_radius_m: float = 0.0

    def __post_init__(self) -> None:
        t = np.asarray(self.times_s, dtype=float).reshape(-1)
        p = np.asarray(self.points_m, dtype=float).reshape(-1, 3)
        if len(t) != len(p) or len(t) == 0:
            raise ValueError(f"neighbour {self.id}: {len(t)} times for {len(p)} points (need >= 1 each)")
        if np.any(np.diff(t) < 0):
            raise ValueError(f"neighbour {self.id}: times must be non-decreasing")
        object.__setattr__(self, "times_s", t)
        object.__setattr__(self, "points_m", p)

    @classmethod
    def from_legs(
        cls,
        vehicle_id: str,
        legs: Sequence[object],
        now_t_s: float | None = None,
        now_position_m: Sequence[float] | None = None,
        safety_radius_m: float = 0.0,
    ) -> NeighbourTrack:
        """From ``common.messages.PlanLeg`` values (``position_m``, ``t_s``), optionally prefixed by the
        neighbour's latest reported position at ``now_t_s`` (legs before it are dropped)."""
        ts, ps = legs_arrays(legs)
        return cls.from_arrays(vehicle_id, ts, ps, now_t_s, now_position_m, safety_radius_m)

    @classmethod
    def from_arrays(
        cls,
        vehicle_id: str,
        times_s: FloatArray,
        points_m: FloatArray,
        now_t_s: float | None = None,
        now_position_m: Sequence[float] | None = None,
        safety_radius_m: float = 0.0,
    ) -> NeighbourTrack:
        """:meth:`from_legs` from the legs' times ``(m,)`` and positions ``(m, 3)`` (:func:`legs_arrays`;
        a receiver converts a broadcast plan once and re-cuts it at every new state report)."""
        if now_t_s is not None and now_position_m is not None:
            keep = times_s > now_t_s
            times_s = np.concatenate([[float(now_t_s)], times_s[keep]])
            points_m = np.vstack([np.asarray(now_position_m, dtype=float).reshape(1, 3), points_m[keep]])
        return cls(vehicle_id, times_s, points_m, safety_radius_m)

    @classmethod
    def cut(cls, vehicle_id: str, legs: LegArrays, now_t_s: float, now_position_m: Sequence[float],
            safety_radius_m: float = 0.0) -> NeighbourTrack:
        """``from_arrays(vehicle_id, legs.times_s, legs.points_m, now_t_s, now_position_m, ...)``, the
        same track, built without re-checking the legs (:class:`LegArrays` checked them once) and with
        its fastest segment taken from the legs' (a receiver cuts a broadcast plan at every state report
        of its sender: this is the cheap way)."""
        ts, ps = legs.times_s, legs.points_m
        i0 = int(ts.searchsorted(now_t_s, side="right"))  # times_s > now_t_s: a suffix (sorted)
        p0 = np.asarray(now_position_m, dtype=float).reshape(1, 3)
        times = np.concatenate([[float(now_t_s)], ts[i0:]])
        points = np.concatenate([p0, ps[i0:]])
        track = object.__new__(cls)
        object.__setattr__(track, "id", vehicle_id)
        object.__setattr__(track, "times_s", times)
        object.__setattr__(track, "points_m", points)
        object.__setattr__(track, "safety_radius_m", safety_radius_m)
        vmax = 0.0
        if i0 < len(ts):
            dt = ts[i0] - float(now_t_s)
            if dt > 0:  # the first segment, from the report to the first leg after it
                with np.errstate(over="ignore"):
                    vmax = float(np.linalg.norm(points[1:2] - points[0:1], axis=1)[0] / dt)
            vmax = max(vmax, float(legs.suffix_max_speed_m_s[i0]))
        track.__dict__["_max_speed_m_s"] = vmax
        return track

    @classmethod
    def constant_velocity(
        cls,
        vehicle_id: str,
        t_s: float,
        position_m: Sequence[float],
        velocity_m_s: Sequence[float],
        horizon_s: float,
        safety_radius_m: float = 0.0,
    ) -> NeighbourTrack:
        """From a state report alone (``VehicleState``): straight at constant velocity for ``horizon_s``."""
        p0 = np.asarray(position_m, dtype=float)
        v = np.asarray(velocity_m_s, dtype=float)
        return cls(
            vehicle_id, np.array([t_s, t_s + horizon_s]), np.stack([p0, p0 + v * horizon_s]), safety_radius_m
        )

    def positions_at(self, times_s: ArrayLike) -> FloatArray:
        """Interpolated positions ``(..., 3)`` at ``(...)`` times (held outside the track)."""
        t = np.asarray(times_s, dtype=float)
        flat = t.reshape(-1)
        out = np.empty((len(flat), 3))
        for a in range(3):
            out[:, a] = np.interp(flat, self.times_s, self.points_m[:, a])
        return out.reshape(t.shape + (3,))

    def velocity_at(self, t_s: float) -> FloatArray:
        """Velocity of the segment containing ``t_s`` (zero outside the track)."""
        t, p = self.times_s, self.points_m
        if len(t) < 2 or t_s < t[0] or t_s >= t[-1]:
            return np.zeros(3)
        i = int(t.searchsorted(t_s, side="right")) - 1
        dt = t[i + 1] - t[i]
        return (p[i + 1] - p[i]) / dt if dt > 0 else np.zeros(3)

    def max_speed_m_s(self) -> float:
        """The fastest segment's speed (computed once: the track is immutable)."""
        return self._max_speed_m_s

    @cached_property
    def _max_speed_m_s(self) -> float:
        if len(self.times_s) < 2:
            return 0.0
        dt = np.diff(self.times_s)
        dp = np.linalg.norm(np.diff(self.points_m, axis=0), axis=1)
        ok = dt > 0
        with np.errstate(over="ignore"):  # a step in a denormal time: infinitely fast
            return float(np.max(dp[ok] / dt[ok])) if np.any(ok) else 0.0


@dataclass(frozen=True, eq=False)
class LegArrays:
    """A broadcast plan as arrays, checked once (:meth:`NeighbourTrack.cut` re-cuts it cheaply):
    leg times ``(m,)`` (non-decreasing), positions ``(m, 3)``, and for each leg ``i`` the fastest
    segment speed from it on (``suffix_max_speed_m_s[i]``, 0 where none; ``(m,)``)."""

    times_s: FloatArray
    points_m: FloatArray
    suffix_max_speed_m_s: FloatArray

    @classmethod
    def of(cls, times_s: ArrayLike, points_m: ArrayLike) -> LegArrays:
        t = np.asarray(times_s, dtype=float).reshape(-1)
        p = np.asarray(points_m, dtype=float).reshape(-1, 3)
        if len(t) != len(p):
            raise ValueError(f"{len(t)} leg times for {len(p)} positions")
        if np.any(np.diff(t) < 0):
            raise ValueError("leg times must be non-decreasing")
        speeds = np.full(len(t), -np.inf)
        if len(t) > 1:
            dt = np.diff(t)
            dp = np.linalg.norm(np.diff(p, axis=0), axis=1)
            ok = dt > 0
            with np.errstate(over="ignore"):  # a step in a denormal time: infinitely fast, checked always
                speeds[:-1][ok] = dp[ok] / dt[ok]
        suffix = np.maximum.accumulate(speeds[::-1])[::-1]
        return cls(t, p, np.where(suffix == -np.inf, 0.0, suffix))  # -inf: no segment after

    @property
    def max_speed_m_s(self) -> float:
        """The fastest segment's speed (0 without one)."""
        return float(self.suffix_max_speed_m_s[0]) if len(self.times_s) else 0.0


def legs_arrays(legs: Sequence[object]) -> tuple[FloatArray, FloatArray]:
    """Times ``(m,)`` and positions ``(m, 3)`` of ``common.messages.PlanLeg`` values."""
    ts = np.array([float(leg.t_s) for leg in legs], dtype=np.float64)  # type: ignore[attr-defined]
    ps = np.array([tuple(leg.position_m) for leg in legs], dtype=np.float64)  # type: ignore[attr-defined]
    return ts, ps.reshape(-1, 3)


def _point_polyline_distance(points: FloatArray, poly: FloatArray) -> FloatArray:
    """Distance from ``(n, 3)`` points to the polyline ``(m, 3)``: ``(n,)``."""
    if len(poly) == 1:
        return np.asarray(np.linalg.norm(points - poly[0], axis=1), dtype=float)
    a, b = poly[:-1], poly[1:]
    ab = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    ap = points[:, None, :] - a[None]
    s = clip(np.einsum("nij,ij->ni", ap, ab) / L2, 0.0, 1.0)
    d = np.linalg.norm(ap - s[..., None] * ab[None], axis=-1)
    return np.asarray(np.min(d, axis=1), dtype=float)


# ------------------------------------------------------------------------------------------------ verdict


@dataclass(frozen=True)
class SafetyVerdict:
    """Result of :func:`judge_safe`.

    ``min_clearance_m`` is the smallest clearance seen (obstacle surface distance or neighbour
    separation; ``inf`` if nothing to check) and ``min_margin_m`` the smallest clearance minus the
    separation it had to keep (``>= 0`` iff safe). ``closest`` names the obstacle / neighbour of the
    smallest margin; ``violator`` the one that breaks ``R^s`` first.
    """

    safe: bool
    first_unsafe_index: int | None
    first_unsafe_time_s: float | None
    min_clearance_m: float
    min_margin_m: float
    min_index: int | None
    closest: str | None
    closest_kind: Literal["obstacle", "neighbour"] | None
    violator: str | None = None
    violator_kind: Literal["obstacle", "neighbour"] | None = None


def densify(
    points_m: ArrayLike, times_s: ArrayLike | None, max_gap_m: float
) -> tuple[FloatArray, FloatArray | None]:
    """Insert samples so consecutive points are at most ``max_gap_m`` apart (times interpolated)."""
    p = np.asarray(points_m, dtype=float).reshape(-1, 3)
    if len(p) < 2:
        return p, None if times_s is None else np.asarray(times_s, dtype=float).reshape(-1)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    n_sub = np.maximum(1, np.ceil(seg / max_gap_m).astype(int))
    idx = np.repeat(np.arange(len(seg)), n_sub)
    frac = np.concatenate([np.arange(k) / k for k in n_sub])
    out = np.vstack([p[idx] + frac[:, None] * (p[idx + 1] - p[idx]), p[-1:]])
    if times_s is None:
        return out, None
    t = np.asarray(times_s, dtype=float).reshape(-1)
    return out, np.append(t[idx] + frac * (t[idx + 1] - t[idx]), t[-1])


def judge_safe(
    points_m: ArrayLike,
    times_s: ArrayLike | None,
    obstacles: Sequence[ObstacleLike] | ObstacleSet,
    neighbours: Sequence[NeighbourTrack],
    safety_radius_m: float,
    max_gap_m: float | None = None,
) -> SafetyVerdict:
    """Does the sampled path keep ``R^s`` from every obstacle and, time-aligned, from every neighbour?

    ``points_m`` ``(n, 3)``; ``times_s`` ``(n,)`` the time each sample is reached. With
    ``times_s=None`` the timing is unknown and each neighbour is checked against its whole track
    (every point of it, at any time): conservative. ``max_gap_m`` densifies the samples first (the
    reported indices then refer to the densified samples).
    """
    p = np.asarray(points_m, dtype=float).reshape(-1, 3)
    t = None if times_s is None else np.asarray(times_s, dtype=float).reshape(-1)
    if t is not None and len(t) != len(p):
        raise ValueError(f"judge_safe: {len(p)} points but {len(t)} times")
    if max_gap_m is not None and max_gap_m > 0:
        p, t = densify(p, t, max_gap_m)
    obs = obstacles if isinstance(obstacles, ObstacleSet) else ObstacleSet.of(obstacles)
    n = len(p)

    names: list[str] = list(obs.ids)
    kinds: list[Literal["obstacle", "neighbour"]] = ["obstacle"] * len(obs)
    clear_cols = [obs.clearance(p)] if len(obs) else []
    req = [np.full(len(obs), float(safety_radius_m))]
    for nb in neighbours:
        if t is None:
            d = _point_polyline_distance(p, nb.points_m)
        else:
            d = np.linalg.norm(p - nb.positions_at(t), axis=1)
        clear_cols.append(d[:, None])
        req.append(np.array([max(float(safety_radius_m), nb.safety_radius_m)]))
        names.append(nb.id)
        kinds.append("neighbour")
    if n == 0 or not names:
        return SafetyVerdict(True, None, None, math.inf, math.inf, None, None, None)
    clear = np.concatenate(clear_cols, axis=1)  # (n, k)
    margin = clear - np.concatenate(req)[None, :]
    flat = int(np.argmin(margin))
    i_min, j_min = divmod(flat, margin.shape[1])
    bad_rows = np.flatnonzero(np.min(margin, axis=1) < 0.0)
    first = int(bad_rows[0]) if len(bad_rows) else None
    violator = kind_v = None
    if first is not None:
        jv = int(np.argmin(margin[first]))
        violator, kind_v = names[jv], kinds[jv]
    return SafetyVerdict(
        safe=first is None,
        first_unsafe_index=first,
        first_unsafe_time_s=None if first is None or t is None else float(t[first]),
        min_clearance_m=float(np.min(clear)),
        min_margin_m=float(margin[i_min, j_min]),
        min_index=i_min,
        closest=names[j_min],
        closest_kind=kinds[j_min],
        violator=violator,
        violator_kind=kind_v,
    )


# ------------------------------------------------------------------------------------------------ samples


def path_samples(
    points_m: ArrayLike, speed_m_s: float, t0_s: float, step_m: float = 5.0
) -> tuple[FloatArray, FloatArray]:
    """Resample a polyline ``(n, 3)`` every ``step_m`` of arc length (both ends kept), flown at
    ``speed_m_s`` from ``t0_s``: ``(points (k, 3), times (k,))``."""
    if speed_m_s <= 0 or step_m <= 0:
        raise ValueError("path_samples: speed and step must be > 0")
    p = np.asarray(points_m, dtype=float).reshape(-1, 3)
    if len(p) == 1:
        return p.copy(), np.array([t0_s])
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s_knots = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(s_knots[-1])
    n = max(1, math.ceil(total / step_m))
    s = np.linspace(0.0, total, n + 1)
    out = np.stack([np.interp(s, s_knots, p[:, a]) for a in range(3)], axis=-1)
    return out, t0_s + s / speed_m_s


def line_samples(
    line: Line, speed_m_s: float, t0_s: float, step_m: float = 5.0
) -> tuple[FloatArray, FloatArray]:
    """Samples of a :class:`~common.lines.Line` (its path, or its straight segment) with the times
    they are reached at ``speed_m_s`` starting at ``t0_s``."""
    return path_samples(line.points(), speed_m_s, t0_s, step_m)
