"""Losing a member: what a silent vehicle left undone, and how a survivor flies an area it takes over.

Pure functions; the agent calls them (docs/agent.md "Losing a member").

- :func:`unfinished_area_lines`: the mapping lines of each area a lost vehicle had not flown, from its
  pre-plan and its last broadcast plan (``PlanSummary``: the areas still ahead, and time-stamped points
  that include every line end still ahead). A pre-plan line whose end is not among those points was
  flown. An area whose pre-planned lines are all missing from the points (it was laid again round an
  obstacle) is left whole. A state heard after that plan bounds it further (:func:`flown_until_s`).
- :func:`band_block`: the survivor's own lines for what was left: the area laid for the survivor's
  airframe at the lost vehicle's sweep angle, only the lines whose centre lies inside the strips the
  lost vehicle's remaining lines would have mapped; of the layout's entry alternatives, the one nearest
  the survivor's pose.
- :func:`taken_over_at`: when another vehicle last took over an area of a member (the gossiped market
  says so multi-hop): a survivor that never heard the member's plan, or was out of the taker's reach,
  learns from it that the member was found lost.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from common.coverage import layouts_at_angle
from common.errors import GeometryError
from common.lines import Line
from common.messages import PlanSummary, TaskInfo, TaskRecord, VehicleState
from common.plan import VehiclePlan, navigation_line
from common.types import Area, Vehicle

Segment = tuple[float, float, float, float]  # x0, y0, x1, y1 of a mapping line
LINE_END_TOLERANCE_M = 2.0  # a broadcast point this close to a pre-planned line's end: the line is ahead


def segments(flat: Sequence[float] | None) -> tuple[Segment, ...]:
    """An area task's ``area_lines_m`` (x0, y0, x1, y1 of each line, flattened) as segments."""
    v = [float(x) for x in flat or ()]
    return tuple((v[i], v[i + 1], v[i + 2], v[i + 3]) for i in range(0, len(v) - 3, 4))


STATE_ON_PLAN_M = 50.0  # a state this close to a point of the broadcast plan is taken to be there
STATE_SAMPLE_S = 1.0  # the broadcast plan is searched for a state at this step


def flown_until_s(summary: PlanSummary, state: VehicleState | None) -> float:
    """How far along ``summary``'s timeline a later ``state`` of its sender shows it: the time of the
    point of the plan (sampled every ``STATE_SAMPLE_S`` up to the state's time: a vehicle flies its plan
    at the plan's speed, so it is never ahead of it) nearest the state's position, on a line of the
    state's task, within ``STATE_ON_PLAN_M``; every line of the plan ending by then was flown.
    ``-inf``: no state after the plan, or none that places it on the plan."""
    if state is None or state.sent_s <= summary.sent_s or len(summary.legs) < 2:
        return -math.inf
    ts = np.array([leg.t_s for leg in summary.legs], dtype=float)
    if not np.all(np.diff(ts) >= 0.0):
        return -math.inf
    end = min(float(state.sent_s) + STATE_SAMPLE_S, float(ts[-1]))
    if end <= ts[0]:
        return -math.inf
    times = np.arange(ts[0], end + 1e-9, STATE_SAMPLE_S)
    pos = np.array([leg.position_m for leg in summary.legs], dtype=float).reshape(-1, 3)
    xy = np.stack([np.interp(times, ts, pos[:, k]) for k in range(2)], axis=1)
    # a point between two legs lies on the line the later one ends
    seg = np.clip(np.searchsorted(ts, times, side="left"), 0, len(ts) - 1)
    if state.task is not None:
        tasks = np.array([leg.task == state.task for leg in summary.legs], dtype=bool)
        ok = tasks[seg]
        if not ok.any():
            return -math.inf
    else:
        ok = np.ones(len(times), dtype=bool)
    d = np.linalg.norm(xy - np.asarray(state.position_m[:2], dtype=float)[None, :], axis=1)
    d[~ok] = np.inf
    i = int(np.argmin(d))
    return float(times[i]) if d[i] <= STATE_ON_PLAN_M else -math.inf


def unfinished_area_lines(
    preplan: VehiclePlan, summary: PlanSummary | None, areas: Mapping[str, Area],
    state: VehicleState | None = None,
) -> dict[str, tuple[Segment, ...]]:
    """Area id -> the mapping lines (as segments) of ``preplan`` the vehicle had not flown, for every
    known area still ahead in its last ``summary`` (its pre-plan's areas if it never sent one). A
    ``state`` of the vehicle heard after the summary bounds it further (:func:`flown_until_s`): the
    lines whose end the plan passed before where the state places it were flown, and an area with no
    point of the plan left after that is not ahead."""
    by_area: dict[str, list[Line]] = {}
    for ln in preplan.lines:
        if ln.kind == "mapping" and ln.task in areas:
            by_area.setdefault(str(ln.task), []).append(ln)
    ahead = set(by_area) if summary is None else set(summary.tasks) & set(by_area)
    pts = np.empty((0, 3))
    if summary is not None and summary.legs:
        until = flown_until_s(summary, state)
        legs = [leg for leg in summary.legs if leg.t_s > until + 1e-6]
        if math.isfinite(until):
            had = {leg.task for leg in summary.legs}
            ahead -= had - {leg.task for leg in legs}  # every point of it passed: flown
        pts = np.array([leg.position_m for leg in legs], dtype=float).reshape(-1, 3)
    out: dict[str, tuple[Segment, ...]] = {}
    for aid in sorted(ahead):
        lines = by_area[aid]
        if len(pts):
            ends = np.array([ln.end_m for ln in lines], dtype=float)
            d = np.min(np.linalg.norm(ends[:, None, :2] - pts[None, :, :2], axis=-1), axis=1)
            keep = d <= LINE_END_TOLERANCE_M
            if keep.any():
                lines = [ln for ln, k in zip(lines, keep, strict=True) if k]
        out[aid] = tuple((float(ln.start_m[0]), float(ln.start_m[1]), float(ln.end_m[0]), float(ln.end_m[1]))
                         for ln in lines)
    return out


def segment_distances(p: NDArray[np.float64], segs: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance from points ``(m, 2)`` to the nearest of segments ``(k, 4)``."""
    a, b = segs[:, :2], segs[:, 2:]
    ab = b - a
    denom = np.maximum(np.sum(ab * ab, axis=1), 1e-12)
    t = np.clip(np.einsum("mkd,kd->mk", p[:, None, :] - a[None], ab) / denom, 0.0, 1.0)
    q = a[None] + t[..., None] * ab[None]
    return np.asarray(np.min(np.linalg.norm(p[:, None, :] - q, axis=-1), axis=1), dtype=float)


def _joined(lines: Sequence[Line], kept: Sequence[int], vehicle: Vehicle, task: str, step_m: float
            ) -> tuple[Line, ...]:
    """The mapping lines ``kept`` of a layout's ``lines``, in the layout's order: two that follow each
    other in it keep the turn between them, any other two are joined by a 3D Dubins navigation line (a
    layout that skips lines, as wide turns make it, interleaves the kept lines with others)."""
    out: list[Line] = []
    for a, b in zip([None, *kept[:-1]], kept, strict=True):
        if a is not None:
            between = lines[a + 1:b]
            if between and all(ln.kind == "maneuver" for ln in between):
                out.extend(between)
            else:
                p, q = lines[a], lines[b]
                out.append(navigation_line((*p.end_m, p.end_heading_rad, 0.0),
                                           (*q.start_m, q.start_heading_rad, 0.0), vehicle, task, step_m))
        out.append(lines[b])
    return tuple(out)


def band_block(
    area: Area, vehicle: Vehicle, band: Sequence[Segment], swath_m: float, here: Sequence[float],
    step_m: float = 5.0,
) -> tuple[Line, ...]:
    """``vehicle``'s lines (mapping, and the turns or legs between them) over the part of ``area``
    that the segments ``band`` of a vehicle with swath ``swath_m`` would have mapped, entered nearest
    ``here`` (x, y, ...); empty if none (the vehicle cannot map the area, or nothing is left)."""
    if not band or not area.mappable_by(vehicle):
        return ()
    segs = np.array(band, dtype=float).reshape(-1, 4)
    dx, dy = segs[0, 2] - segs[0, 0], segs[0, 3] - segs[0, 1]
    angle = math.atan2(dy, dx) % math.pi
    try:
        layouts = layouts_at_angle(area, vehicle, angle)
    except (GeometryError, ValueError):
        return ()
    half = 0.5 * max(float(swath_m), 1.0) + 1.0
    best: tuple[float, tuple[Line, ...]] | None = None
    for lay in layouts:
        lines = lay.lines
        idx = [i for i, ln in enumerate(lines) if ln.kind == "mapping"]
        if not idx:
            continue
        mids = np.array([[0.5 * (lines[i].start_m[0] + lines[i].end_m[0]),
                          0.5 * (lines[i].start_m[1] + lines[i].end_m[1])] for i in idx])
        inside = segment_distances(mids, segs) <= half
        kept = [i for i, k in zip(idx, inside, strict=True) if k]
        if not kept:
            continue
        block = _joined(lines, kept, vehicle, str(area.id), step_m)
        d = math.dist(block[0].start_m[:2], (float(here[0]), float(here[1])))
        if best is None or d < best[0]:
            best = (d, block)
    return () if best is None else best[1]


def taken_over_at(member: str, me: str, market: Iterable[tuple[TaskRecord | None, TaskInfo | None]]) -> float:
    """The latest ``discovered_at_s`` of an area task in ``market`` (each task's effective record and
    description) whose chain ``member`` originated and that a vehicle other than ``member`` and ``me``
    put there (a take-over: it found ``member`` lost); ``-inf``: none."""
    best = -math.inf
    for rec, info in market:
        if (rec is None or info is None or info.area_lines_m is None or rec.origin != member
                or info.discovered_by in (member, me)):
            continue
        best = max(best, float(info.discovered_at_s))
    return best
