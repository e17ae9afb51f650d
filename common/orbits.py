"""Safe close-in orbits of key targets next to known obstacles (docs/agent.md, "Safe orbits").

A key target is measured by flying a level orbit for its ``survey_time`` with the target in sensor
range. The nominal orbit is centred on the target with radius ``max(survey_radius, turn radius)``
(:func:`common.plan.orbit_radius_m`). When that circle comes closer to a known obstacle than the
vehicle keeps (``R^s`` + the correction's planning margin, + its tight-turn margin on orbits near the
turn radius), the joint trajectory correction would bend it and the orbit would never be completed.
:func:`safe_orbit` returns the orbit to fly instead:

- the nominal one, if it keeps that clearance;
- else the circle nearest the nominal one (least centre offset + radius change) among a grid of
  centres round the target and radii from the turn radius up, which keeps the clearance all round and
  keeps the target within ``R^p - sensing_margin_m`` (3D) of every point of the circle, so the sensor
  sees it the whole time; the orbit is flown for ``survey_time`` like the nominal one;
- ``None`` if no such circle exists for this vehicle at this altitude (the target is obstructed).

The whole circle is checked (its entry point is chosen later, by the insertion), so partial arcs are
not used. Pure and vectorised: one :meth:`common.safety.ObstacleSet.circle_clearance` call over every
candidate.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray

from common.keepout import KeepOut
from common.safety import ObstacleLike, ObstacleSet
from common.types import Vec3, Vehicle

FloatArray = NDArray[np.float64]
ArrayLikeFloat = float | Sequence[float] | FloatArray


@dataclass(frozen=True)
class OrbitParams:
    """How a safe orbit is searched (defaults explained in docs/agent.md, "Safe orbits").

    ``margin_m``, ``tight_turn_margin_m`` and ``tight_turn_radii`` are the joint trajectory
    correction's (``companion.correction.CorrectionParams``; the agent passes its own), so an orbit
    chosen here is one the correction leaves alone."""

    margin_m: float = 6.0  # planned clearance above R^s (CorrectionParams.margin_m)
    tight_turn_margin_m: float = 4.0  # ... + this on an orbit at the turn radius (CorrectionParams)
    tight_turn_radii: float = 1.10  # ... falling to 0 at this many turn radii (CorrectionParams)
    tight_turn_window_m: float = 20.0  # ... the curvature read from chords this far either side (ditto)
    extra_clearance_m: float = 2.0  # above all that, so the orbit is not on the correction's limit
    sensing_margin_m: float = 10.0  # the target within R^p less this of every point of the orbit
    n_radii: int = 12  # candidate radii, turn radius to the largest that can still see the target
    n_offsets: int = 12  # candidate centre distances from the target, per radius
    n_bearings: int = 48  # candidate centre bearings round the target

    def __post_init__(self) -> None:
        for name in ("margin_m", "tight_turn_margin_m", "extra_clearance_m", "sensing_margin_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name}: must be >= 0, got {value}")
        if not (math.isfinite(self.tight_turn_radii) and self.tight_turn_radii > 1.0):
            raise ValueError(f"tight_turn_radii: must be > 1, got {self.tight_turn_radii}")
        if not (math.isfinite(self.tight_turn_window_m) and self.tight_turn_window_m > 0.0):
            raise ValueError(f"tight_turn_window_m: must be > 0, got {self.tight_turn_window_m}")
        for name in ("n_radii", "n_offsets", "n_bearings"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: must be >= 1, got {getattr(self, name)}")


@dataclass(frozen=True)
class SafeOrbit:
    """A level orbit to measure a key target: centre ``(x, y, altitude)``, radius, flown ``time_s``.

    ``nominal``: the design's orbit (centred on the target, radius ``max(survey_radius, turn
    radius)``); ``clearance_m``: its least distance to a known obstacle's surface (``inf``: none);
    ``range_m``: the farthest 3D distance from the target to a point of the circle; ``offset_m``: how
    far its centre is from the target (horizontally)."""

    centre_m: Vec3
    radius_m: float
    time_s: float
    nominal: bool
    clearance_m: float
    range_m: float
    offset_m: float

    def length_m(self, speed_m_s: float) -> float:
        """The orbit's flown length at ``speed_m_s`` (its time is the survey time whatever the radius)."""
        return float(speed_m_s) * self.time_s


OrbitAt = Callable[[float], SafeOrbit | None]
"""The safe orbit of one target for one vehicle at an altitude (m), or None: obstructed there."""


def keep_clearance_m(radius_m: ArrayLikeFloat, vehicle: Vehicle, params: OrbitParams) -> FloatArray:
    """Clearance an orbit of ``radius_m`` must keep from every obstacle's surface: ``R^s`` + margin +
    the tight-turn margin + ``extra_clearance_m``. The tight-turn margin is what the correction's
    ``tight_turn_extra_m`` reads on a circle of that radius: the curvature as the turn between the
    chords to the points ``tight_turn_window_m`` (of arc) either side over their length, which reads
    a small circle tighter than it is (all of the margin at about the turn radius, none from
    ``tight_turn_radii`` of it)."""
    r = np.maximum(np.asarray(radius_m, dtype=float), 1e-9)
    rho = vehicle.turn_radius_m
    loose = 1.0 / params.tight_turn_radii
    turn = params.tight_turn_window_m / r  # the angle between the two chords
    chord = 2.0 * r * np.sin(0.5 * np.minimum(turn, math.pi))
    kappa_rho = np.where(turn < math.pi, turn / np.maximum(chord, 1e-9), np.inf) * rho
    tight = params.tight_turn_margin_m * np.clip((kappa_rho - loose) / (1.0 - loose), 0.0, 1.0)
    keep = vehicle.safety_radius_m + params.margin_m + params.extra_clearance_m + tight
    return np.asarray(keep, dtype=float)


def _obstacles(obstacles: ObstacleSet | Sequence[ObstacleLike]) -> ObstacleSet:
    return obstacles if isinstance(obstacles, ObstacleSet) else ObstacleSet.of(list(obstacles))


def ring_clear(keep_out: KeepOut | None, centre: FloatArray, radius: FloatArray) -> NDArray[np.bool_]:
    """Whether each circle (``centre`` ``(N, 2)``, ``radius`` ``(N,)``) stays out of ``keep_out`` (a
    circle that encloses the keep-out whole does: the vehicle flies round it)."""
    c = np.asarray(centre, dtype=float).reshape(-1, 2)
    r = np.broadcast_to(np.asarray(radius, dtype=float), (len(c),))
    if keep_out is None:
        return np.ones(len(c), dtype=bool)
    near = shapely.distance(keep_out.geometry, shapely.points(c))
    verts = np.asarray(shapely.get_coordinates(keep_out.geometry), dtype=float)
    far = np.max(np.hypot(c[:, None, 0] - verts[None, :, 0], c[:, None, 1] - verts[None, :, 1]), axis=1)
    return np.asarray((r < near) | (r > far), dtype=bool)


def safe_orbit(
    target_m: Sequence[float], survey_radius_m: float, survey_time_s: float, vehicle: Vehicle,
    obstacles: ObstacleSet | Sequence[ObstacleLike], altitude_m: float, params: OrbitParams = OrbitParams(),
    keep_out: KeepOut | None = None,
) -> SafeOrbit | None:
    """The orbit ``vehicle`` should fly at ``altitude_m`` to measure the target at ``target_m``: the
    nominal one if it keeps :func:`keep_clearance_m` from every known obstacle, else the safe circle
    nearest it that keeps the target within ``R^p - sensing_margin_m`` of every point, else None.
    ``keep_out``: the no-fly zones grown for this vehicle (``common.keepout``); every circle returned
    stays out of it too (:func:`ring_clear`)."""
    tx, ty, tz = (float(c) for c in target_m[:3])
    z = float(altitude_m)
    rho = vehicle.turn_radius_m
    r0 = max(float(survey_radius_m), rho)
    time_s = float(survey_time_s)
    obs = _obstacles(obstacles)
    dz = z - tz

    def orbit(cx: float, cy: float, r: float, clear: float, nominal: bool) -> SafeOrbit:
        off = math.hypot(cx - tx, cy - ty)
        return SafeOrbit((cx, cy, z), r, time_s, nominal, clear, math.hypot(off + r, dz), off)

    zone_ok = bool(ring_clear(keep_out, np.array([[tx, ty]]), np.array([r0]))[0])
    if not len(obs) and zone_ok:
        return orbit(tx, ty, r0, math.inf, True)
    c0 = float(np.min(obs.circle_clearance(np.array([tx, ty]), np.array(r0), np.array(z)))) if len(obs) \
        else math.inf
    if zone_ok and c0 >= float(keep_clearance_m(r0, vehicle, params)):
        return orbit(tx, ty, r0, c0, True)
    reach = vehicle.sensing_range_m - params.sensing_margin_m
    if reach * reach - dz * dz <= 0.0:
        return None
    horiz = math.sqrt(reach * reach - dz * dz)  # offset + radius may not exceed this
    if horiz < rho:
        return None
    radii = np.unique(np.concatenate([np.linspace(rho, horiz, params.n_radii),
                                      [r0] if r0 <= horiz else []]))
    frac = np.linspace(0.0, 1.0, params.n_offsets)
    bearing = np.linspace(0.0, 2.0 * math.pi, params.n_bearings, endpoint=False)
    r = np.repeat(radii, params.n_offsets)  # (n_r * n_d,)
    d = np.tile(frac, len(radii)) * (horiz - r)
    r = np.repeat(r, params.n_bearings)  # (N,)
    d = np.repeat(d, params.n_bearings)
    b = np.tile(bearing, len(radii) * params.n_offsets)
    centre = np.column_stack([tx + d * np.cos(b), ty + d * np.sin(b)])
    clear = np.min(obs.circle_clearance(centre, r, np.full(len(r), z)), axis=-1) if len(obs) \
        else np.full(len(r), math.inf)
    ok = (clear >= keep_clearance_m(r, vehicle, params)) & ring_clear(keep_out, centre, r)
    if not np.any(ok):
        return None
    # nearest the nominal orbit; ties to the wider margin
    score = np.where(ok, d + np.abs(r - r0) - 1e-6 * np.minimum(clear, 1e6), np.inf)
    j = int(np.argmin(score))
    return orbit(float(centre[j, 0]), float(centre[j, 1]), float(r[j]), float(clear[j]), False)


def orbit_points(orbit: SafeOrbit, n: int = 360) -> FloatArray:
    """``n`` points evenly round the orbit's circle ``(n, 3)`` (for checks and plots)."""
    th = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    cx, cy, cz = orbit.centre_m
    return np.column_stack([cx + orbit.radius_m * np.cos(th), cy + orbit.radius_m * np.sin(th),
                            np.full(n, cz)])
