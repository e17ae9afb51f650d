"""Online re-layout of an area round the obstacles known before it is entered.

The pre-plan lays each area's lines at one angle (fewest lines, then shortest) without knowing the
obstacles. One that stands where the planned turns are (a big obstacle just beyond both ends of short
lines) can make the whole layout unflyable: every U-turn is cut, and a fixed wing boxed in between
gives the area up (safety-s14 of the experiment). While a vehicle is still on the way to an area,
:func:`best_layout` lays the area again at ``angle_step_deg`` steps and every entry corner
(``common.coverage.layouts_at_angle``) and scores each by its flight length (the leg from the
vehicle's pose, the area's lines and the leg on to what follows, Dubins lengths) plus
``unsafe_weight`` x the length of its lines that passes inside ``R^s`` + margin of a known obstacle;
if the best beats the planned lines by ``min_gain_m``, the agent flies it
(``common.plan.replace_area_lines``, event ``relayout``). The correction then deals with what conflicts
remain, as before. Pure functions; the agent calls them (docs/safety.md "Re-layout").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from common.coverage import layouts_at_angle
from common.dubins import dubins2d_length_batch
from common.errors import GeometryError
from common.keepout import KeepOut
from common.lines import Line
from common.plan import VehiclePlan
from common.safety import ObstacleSet
from common.types import Area, Vehicle

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RelayoutParams:
    """Knobs of the online re-layout (docs/safety.md "Re-layout")."""

    enabled: bool = True
    angle_step_deg: float = 15.0  # sweep angles tried: 0, 15, ..., 165 deg (and the planned one)
    # a metre of line inside R^s + margin of an obstacle costs this many metres of flight (what a
    # detour round it adds; 6 re-laid 4 areas of the built-in scenario for 0.4-1.5 km more flight
    # each, 2 only the one that pays: docs/safety.md "Re-layout")
    unsafe_weight: float = 2.0
    # a new layout must beat the planned lines by this much (150 re-laid the built-in scenario's A7 for
    # 198 m, which moved two key targets between vehicles and made the mission 7 % longer)
    min_gain_m: float = 300.0
    # ... and have at most this fraction of their length inside R^s + margin: what the score cannot
    # see (a line that passes a tower all along is lost, one that meets it at its end only at the end)
    # makes a layout that is merely shorter, or a little less in the way, no better in flight
    max_unsafe_ratio: float = 0.5
    sample_step_m: float = 10.0  # lines are judged at samples this far apart

    def __post_init__(self) -> None:
        if not (math.isfinite(self.angle_step_deg) and 0.0 < self.angle_step_deg <= 90.0):
            raise ValueError(f"relayout angle_step_deg: must be in (0, 90], got {self.angle_step_deg}")
        for name in ("unsafe_weight", "min_gain_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"relayout {name}: must be >= 0, got {value}")
        if not (math.isfinite(self.max_unsafe_ratio) and 0.0 <= self.max_unsafe_ratio <= 1.0):
            raise ValueError(f"relayout max_unsafe_ratio: must be in [0, 1], got {self.max_unsafe_ratio}")
        if not (math.isfinite(self.sample_step_m) and self.sample_step_m > 0.0):
            raise ValueError(f"relayout sample_step_m: must be > 0, got {self.sample_step_m}")


@dataclass(frozen=True)
class Relayout:
    """The outcome of :func:`best_layout`: the lines to fly and the two scores (m)."""

    lines: tuple[Line, ...]
    score_m: float
    planned_score_m: float
    unsafe_m: float
    planned_unsafe_m: float
    sweep_angle_deg: float


def area_block(plan: VehiclePlan, line_index: int) -> tuple[int, int] | None:
    """``(in_leg, block_end)`` when line ``line_index`` is the navigation leg into an area's lines
    (mapping and maneuver lines of one task, then a navigation line), else None."""
    lines = plan.lines
    n = len(lines)
    k = line_index
    if not (0 <= k < n - 2 and lines[k].kind == "navigation" and lines[k + 1].kind == "mapping"):
        return None
    task = lines[k + 1].task
    if task is None or task in plan.point_tasks:
        return None
    end = k + 1
    while end + 1 < n and lines[end + 1].task == task and lines[end + 1].kind in ("mapping", "maneuver"):
        end += 1
    if end + 1 >= n or lines[end + 1].kind != "navigation":
        return None
    return k, end


def _samples(lines: Sequence[Line], step_m: float) -> tuple[FloatArray, FloatArray]:
    """Points along ``lines`` about ``step_m`` apart (a sampled path's own points) and the length
    each stands for."""
    pts: list[FloatArray] = []
    w: list[FloatArray] = []
    for ln in lines:
        if ln.length_m <= 0.0:
            continue
        if ln.path_m is None:  # a straight line: ``step_m`` apart
            n = max(2, math.ceil(ln.length_m / step_m) + 1)
            t = np.linspace(0.0, 1.0, n)[:, None]
            a, b = np.asarray(ln.start_m, dtype=float), np.asarray(ln.end_m, dtype=float)
            pts.append(a + t * (b - a))
        else:
            n = len(ln.path_m)
            pts.append(np.asarray(ln.path_m, dtype=float))
        w.append(np.full(n, ln.length_m / n))
    if not pts:
        return np.empty((0, 3)), np.empty(0)
    return np.vstack(pts), np.concatenate(w)


def unsafe_length_m(lines: Sequence[Line], obstacles: ObstacleSet, need_m: float, step_m: float) -> float:
    """How much of ``lines`` passes closer than ``need_m`` to a known obstacle's surface."""
    return float(_unsafe_lengths([lines], obstacles, need_m, step_m)[0])


def _unsafe_lengths(
    layouts: Sequence[Sequence[Line]], obstacles: ObstacleSet, need_m: float, step_m: float
) -> FloatArray:
    """:func:`unsafe_length_m` of each of ``layouts``, with one clearance evaluation for all."""
    out = np.zeros(len(layouts))
    if not len(obstacles) or not layouts:
        return out
    parts = [_samples(ls, step_m) for ls in layouts]
    sizes = np.array([len(p) for p, _ in parts])
    if not sizes.sum():
        return out
    pts = np.vstack([p for p, _ in parts])
    w = np.concatenate([wt for _, wt in parts])
    bad = np.where(np.min(obstacles.clearance(pts), axis=1) < need_m, w, 0.0)
    owner = np.repeat(np.arange(len(layouts)), sizes)
    return np.asarray(np.bincount(owner, weights=bad, minlength=len(layouts)), dtype=float)


@lru_cache(maxsize=512)
def _layouts(area: Area, vehicle: Vehicle, angle_deg: float) -> tuple[tuple[Line, ...], ...]:
    """The area's layouts at one angle (they depend on neither the obstacles nor where the vehicle is:
    an area weighed again when another obstacle becomes known reuses them). Keyed by value on the whole
    area and vehicle; the lines' paths are read-only, so what a hit returns, in this run or a later one
    in the process, is what a fresh computation gives."""
    try:
        alts = layouts_at_angle(area, vehicle, math.radians(angle_deg))
    except GeometryError:
        return ()
    out = tuple(lay.lines for lay in alts if lay.lines)
    for lines in out:
        for ln in lines:
            if ln.path_m is not None:
                ln.path_m.setflags(write=False)
    return out


def best_layout(
    area: Area, vehicle: Vehicle, here: Sequence[float], planned: Sequence[Line], next_pose: Sequence[float],
    obstacles: ObstacleSet, need_m: float, params: RelayoutParams, no_fly: KeepOut | None = None,
) -> Relayout | None:
    """The best way to fly ``area`` from pose ``here`` (x, y, z, heading) to ``next_pose`` among its
    layouts at ``angle_step_deg`` steps and the ``planned`` lines; None if the planned lines are clear
    of the obstacles, or no layout with at most ``max_unsafe_ratio`` of their unsafe length beats
    them by ``min_gain_m``. A layout with a line inside ``no_fly`` (the no-fly zones' keep-out) is never
    chosen."""
    step = params.sample_step_m
    cands: list[tuple[tuple[Line, ...], float]] = [(tuple(planned), math.nan)]
    for a in np.arange(0.0, 180.0, params.angle_step_deg):
        cands.extend((lines, float(a)) for lines in _layouts(area, vehicle, float(a)))
    r = vehicle.turn_radius_m
    h = np.array([[here[0], here[1], here[3]]], dtype=float)
    nxt = np.array([[next_pose[0], next_pose[1], next_pose[3]]], dtype=float)
    entries = np.array([[ls[0].start_m[0], ls[0].start_m[1], ls[0].start_heading_rad] for ls, _ in cands])
    exits = np.array([[ls[-1].end_m[0], ls[-1].end_m[1], ls[-1].end_heading_rad] for ls, _ in cands])
    m = len(cands)
    legs = dubins2d_length_batch(np.vstack([np.repeat(h, m, axis=0), exits]),
                                 np.vstack([entries, np.repeat(nxt, m, axis=0)]), r)
    unsafe = _unsafe_lengths([ls for ls, _ in cands], obstacles, need_m, step).tolist()
    scores = []
    for j, (ls, _) in enumerate(cands):
        length = float(legs[j] + legs[m + j] + sum(ln.length_m for ln in ls))
        scores.append(length + params.unsafe_weight * unsafe[j])
    if unsafe[0] <= 0.0:
        return None  # the planned lines are clear: they stay (a re-layout is for obstacles only)
    limit = params.max_unsafe_ratio * unsafe[0]
    ok = [j for j in range(1, m) if unsafe[j] <= limit
          and (no_fly is None or not any(no_fly.touches_path(ln.points()) for ln in cands[j][0]))]
    if not ok:
        return None
    best = min(ok, key=lambda j: scores[j])
    if scores[best] > scores[0] - params.min_gain_m:
        return None
    return Relayout(cands[best][0], scores[best], scores[0], unsafe[best], unsafe[0], cands[best][1])
