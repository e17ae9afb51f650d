"""The plan of one vehicle and of the fleet (PAPER.md sections 4 and 7; schema in docs/plan.md).

A :class:`VehiclePlan` is the sequence of :class:`~common.lines.Line` a vehicle flies, from its start
pose back to the point above home at the start altitude::

    start -> navigation -> [area A: mapping, maneuver, mapping, ...] -> navigation -> ... -> navigation home

- a navigation line's ``task`` is the task it leads to; the last one (home) has ``task=None``;
- a point task (a key target's close-in measurement) is one ``mapping`` line whose path is the orbit,
  between the navigation line that leads to it and the one that leaves it; the plan keeps the ids of
  its point tasks in ``point_tasks`` so that per-kind accounting reports orbits as ``close_in``;
- consecutive lines join (end of one == start of the next) with the same heading.

Positions along a plan are :class:`Progress` values ``(line_index, along_m)``; :func:`view` gives the
paper's ``pi(A, l, s)`` indexing relative to now, :func:`locate` finds the progress of a flown position.
:func:`insert_point_task` / :func:`remove_point_task` edit the remaining navigation legs with 3D Dubins
paths (post-processing, PAPER.md section 7); :func:`insertion_costs` estimates the extra length per leg
(valuation, eqs. 3-4). :func:`plan_to_json` / :func:`plan_from_json` write and read the plan file.

Everything here is pure: values in, values out.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any, NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.arrays import clip
from common.dubins import dubins2d_length_batch, dubins3d, dubins3d_length_batch
from common.errors import PlanError
from common.keepout import KeepOut, route
from common.limits import (
    MAX_PLAN_COORD_M,
    MAX_PLAN_LENGTH_M,
    MAX_PLAN_LINES,
    MAX_PLAN_POINTS,
    MAX_PLAN_SPEED_M_S,
    MAX_PLAN_TIME_S,
    MAX_PLAN_VEHICLES,
    MIN_SPEED_M_S,
)
from common.lines import LINE_KINDS, Line, LineKind
from common.types import Vec3, Vehicle, wrap_angle_rad

PLAN_VERSION = 1
DEFAULT_STEP_M = 5.0
"""Spacing of the samples of a Dubins path or an orbit kept in ``Line.path_m``."""
JOINT_TOLERANCE_M = 0.01
"""Consecutive lines must join within this (files round to the millimetre)."""
ACCOUNTING_KINDS: tuple[str, ...] = ("navigation", "mapping", "maneuver", "close_in")
_EPS_M = 1e-9


class Pose(NamedTuple):
    """A pose on the path: ENU position (m), heading (rad, from +x towards +y) and pitch (rad, up)."""

    x_m: float
    y_m: float
    z_m: float
    heading_rad: float
    pitch_rad: float = 0.0

    @property
    def xyz(self) -> Vec3:
        return (self.x_m, self.y_m, self.z_m)


class LayoutLike(Protocol):
    """What :func:`build_vehicle_plan` reads from an area layout (``common.coverage.AreaLayout``)."""

    @property
    def lines(self) -> Sequence[Line]: ...

    @property
    def entry_pose(self) -> tuple[float, float, float, float]: ...

    @property
    def exit_pose(self) -> tuple[float, float, float, float]: ...


@dataclass(frozen=True)
class Progress:
    """Where a vehicle is along its plan: ``along_m`` metres flown along line ``line_index``."""

    line_index: int
    along_m: float = 0.0

    def __post_init__(self) -> None:
        if self.line_index < 0:
            raise PlanError(f"progress line_index must be >= 0, got {self.line_index}")
        if not math.isfinite(self.along_m):
            raise PlanError(f"progress along_m must be finite, got {self.along_m}")


@dataclass(frozen=True)
class _Geometry:
    """The whole plan as one polyline, for vectorised sampling and projection.

    Segment ``j`` goes from ``a[j]`` to ``b[j]``, covers plan distance ``[s0[j], s1[j]]`` and belongs
    to line ``line[j]``; ``h0``/``h1`` are the headings at its two ends. Lines ``i`` own the segments
    ``first[i] .. last[i]`` inclusive.
    """

    a: NDArray[np.float64]
    b: NDArray[np.float64]
    s0: NDArray[np.float64]
    s1: NDArray[np.float64]
    h0: NDArray[np.float64]
    h1: NDArray[np.float64]
    line: NDArray[np.intp]
    first: NDArray[np.intp]
    last: NDArray[np.intp]

    @cached_property
    def segments(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:func:`segment_vectors` of the segments."""
        return segment_vectors(self.a, self.b)


def segment_vectors(
    a: NDArray[np.float64], b: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Each segment's vector ``b - a`` and ``1 / |b - a|^2`` (0 for a zero-length one): what projecting
    points onto many segments needs, computed once per polyline."""
    seg = b - a
    den = np.einsum("ij,ij->i", seg, seg)
    return seg, np.where(den > 0.0, 1.0 / np.where(den > 0.0, den, 1.0), 0.0)


def _line_geometry(line: Line, s_start: float) -> tuple[NDArray[np.float64], ...]:
    p = line.points()
    if len(p) < 2:
        p = np.vstack([p, p])
    seg = np.diff(p, axis=0)
    chord = np.linalg.norm(seg, axis=1)
    total = float(chord.sum())
    if total > 0.0:
        s_local = np.concatenate([[0.0], np.cumsum(chord)]) * (line.length_m / total)
    else:
        s_local = np.linspace(0.0, line.length_m, len(p))
    hl = np.hypot(seg[:, 0], seg[:, 1])
    d = np.arctan2(seg[:, 1], seg[:, 0])
    heads = np.empty(len(p))
    heads[0] = line.start_heading_rad
    heads[-1] = line.end_heading_rad
    if len(p) > 2:
        wa, wb = hl[:-1], hl[1:]
        sx = wa * np.cos(d[:-1]) + wb * np.cos(d[1:])
        sy = wa * np.sin(d[:-1]) + wb * np.sin(d[1:])
        inner = np.arctan2(sy, sx)
        flat = (wa + wb) <= _EPS_M
        if np.any(flat):
            frac = s_local[1:-1] / max(line.length_m, _EPS_M)
            turn = wrap_angle_rad(line.end_heading_rad - line.start_heading_rad)
            lerp = line.start_heading_rad + frac * turn
            inner = np.where(flat, lerp, inner)
        heads[1:-1] = inner
    s = s_start + s_local
    return p[:-1], p[1:], s[:-1], s[1:], heads[:-1], heads[1:]


def _wrap(a: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.asarray((a + math.pi) % (2.0 * math.pi) - math.pi, dtype=float)


def _joint_faults(lines: Sequence[Line], prefix: str = "lines") -> list[str]:
    faults = []
    for i in range(1, len(lines)):
        gap = math.dist(lines[i - 1].end_m, lines[i].start_m)
        if gap > JOINT_TOLERANCE_M:
            faults.append(f"{prefix}[{i}].start: does not join {prefix}[{i - 1}].end (gap {gap:.3f} m)")
    return faults


@dataclass(frozen=True, eq=False)
class VehiclePlan:
    """The lines one vehicle flies, in order, at ``speed_m_s``; ``point_tasks`` are its key targets."""

    vehicle_id: str
    lines: tuple[Line, ...]
    speed_m_s: float
    point_tasks: frozenset[str] = frozenset()
    start_pitch_rad: tuple[float, ...] = ()
    """Pitch at the start of each line (``()``: all level). Lines end level, except a flown stub
    cut where a re-plan started; a new leg from that pose starts with the vehicle's pitch there."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "lines", tuple(self.lines))
        object.__setattr__(self, "point_tasks", frozenset(self.point_tasks))
        pitch = tuple(float(w) for w in self.start_pitch_rad) or (0.0,) * len(self.lines)
        object.__setattr__(self, "start_pitch_rad", pitch)
        if len(pitch) != len(self.lines):
            raise PlanError(f"start_pitch_rad: {len(pitch)} values for {len(self.lines)} lines")
        if not (math.isfinite(self.speed_m_s) and self.speed_m_s > 0.0):
            raise PlanError(f"speed_m_s: must be > 0, got {self.speed_m_s}")
        if not self.lines:
            raise PlanError("lines: a plan holds at least its navigation line home")
        faults = _joint_faults(self.lines)
        if faults:
            raise PlanError("\n".join(faults))
        unknown = self.point_tasks - {ln.task for ln in self.lines}
        if unknown:
            raise PlanError(f"point_tasks: {sorted(unknown)} have no line in the plan")

    # ---- structure -------------------------------------------------------------------------------
    @cached_property
    def tasks(self) -> tuple[str, ...]:
        """Task ids (areas and point tasks) in the order they are flown."""
        seen: dict[str, None] = {}
        for ln in self.lines:
            if ln.task is not None:
                seen.setdefault(ln.task, None)
        return tuple(seen)

    def navigation_legs(self) -> tuple[int, ...]:
        """Indices of the navigation lines."""
        return tuple(i for i, ln in enumerate(self.lines) if ln.kind == "navigation")

    def task_lines(self, task_id: str, *, include_navigation: bool = False) -> tuple[int, ...]:
        """Indices of the lines that do ``task_id`` (an area's mapping and maneuver lines, or a point
        task's orbit); with ``include_navigation`` also the navigation lines leading to it."""
        return tuple(
            i for i, ln in enumerate(self.lines)
            if ln.task == task_id and (include_navigation or ln.kind != "navigation")
        )

    def accounting_kind(self, index: int) -> str:
        """``navigation`` | ``mapping`` | ``maneuver`` | ``close_in`` (a point task's orbit)."""
        ln = self.lines[index]
        if ln.kind == "mapping" and ln.task in self.point_tasks:
            return "close_in"
        return ln.kind

    @property
    def start_pose(self) -> Pose:
        return self.line_start_pose(0)

    def line_start_pose(self, index: int) -> Pose:
        """The pose at the start of line ``index`` (with its start pitch)."""
        ln = self.lines[index]
        return Pose(*ln.start_m, ln.start_heading_rad, self.start_pitch_rad[index])

    @property
    def end_m(self) -> Vec3:
        """Where the plan ends: the point above home at the start altitude."""
        return self.lines[-1].end_m

    # ---- lengths and times -----------------------------------------------------------------------
    @cached_property
    def line_lengths_m(self) -> NDArray[np.float64]:
        return np.array([ln.length_m for ln in self.lines], dtype=float)

    @cached_property
    def cumulative_m(self) -> NDArray[np.float64]:
        """Plan distance at the start of each line, plus the total: shape ``(n_lines + 1,)``."""
        return np.concatenate([[0.0], np.cumsum(self.line_lengths_m)])

    @property
    def length_m(self) -> float:
        return float(self.cumulative_m[-1])

    @property
    def flight_time_s(self) -> float:
        return self.length_m / self.speed_m_s

    @cached_property
    def lengths_by_kind_m(self) -> dict[str, float]:
        """Length per accounting kind (``ACCOUNTING_KINDS``)."""
        out = dict.fromkeys(ACCOUNTING_KINDS, 0.0)
        for i, length in enumerate(self.line_lengths_m):
            out[self.accounting_kind(i)] += float(length)
        return out

    @property
    def times_by_kind_s(self) -> dict[str, float]:
        return {k: v / self.speed_m_s for k, v in self.lengths_by_kind_m.items()}

    @property
    def navigation_m(self) -> float:
        return self.lengths_by_kind_m["navigation"]

    @property
    def mapping_m(self) -> float:
        return self.lengths_by_kind_m["mapping"]

    @property
    def maneuver_m(self) -> float:
        return self.lengths_by_kind_m["maneuver"]

    @property
    def close_in_m(self) -> float:
        return self.lengths_by_kind_m["close_in"]

    @property
    def navigation_s(self) -> float:
        return self.navigation_m / self.speed_m_s

    @property
    def mapping_s(self) -> float:
        return self.mapping_m / self.speed_m_s

    @property
    def maneuver_s(self) -> float:
        return self.maneuver_m / self.speed_m_s

    @property
    def close_in_s(self) -> float:
        return self.close_in_m / self.speed_m_s

    # ---- progress --------------------------------------------------------------------------------
    def normalise(self, progress: Progress) -> Progress:
        """The same place with ``along_m`` clipped into the line, moved to the start of the next line
        when it is at the end of one (so the line of a normalised progress is the one still ahead)."""
        last = self.__dict__.get("_normalised")  # the same progress is normalised many times a step
        if last is not None and last[0] is progress:
            return last[1]
        out = self._normalise(progress)
        self.__dict__["_normalised"] = (progress, out)
        return out

    def _normalise(self, progress: Progress) -> Progress:
        n = len(self.lines)
        i = min(progress.line_index, n - 1)
        along = progress.along_m if progress.line_index < n else self.line_lengths_m[i]
        along = float(min(max(along, 0.0), self.line_lengths_m[i]))
        while i < n - 1 and along >= self.line_lengths_m[i] - _EPS_M:
            i += 1
            along = 0.0
        return Progress(i, along)

    def distance_m(self, progress: Progress) -> float:
        """Plan distance flown at ``progress`` (from the start pose)."""
        p = self.normalise(progress)
        return float(self.cumulative_m[p.line_index] + p.along_m)

    def progress_at(self, distance_m: float) -> Progress:
        """The progress ``distance_m`` metres from the start (clipped to the plan)."""
        s = min(max(float(distance_m), 0.0), self.length_m)
        i = int(self.cumulative_m.searchsorted(s, side="right")) - 1
        i = min(max(i, 0), len(self.lines) - 1)
        return self.normalise(Progress(i, s - float(self.cumulative_m[i])))

    def remaining_length_m(self, progress: Progress) -> float:
        return self.length_m - self.distance_m(progress)

    def remaining_time_s(self, progress: Progress) -> float:
        return self.remaining_length_m(progress) / self.speed_m_s

    def is_remaining(self, index: int, progress: Progress | None) -> bool:
        """Whether line ``index`` is still ahead: the line being flown (normalised) or a later one."""
        if progress is None:
            return 0 <= index < len(self.lines)
        return self.normalise(progress).line_index <= index < len(self.lines)

    @cached_property
    def _geometry(self) -> _Geometry:
        parts = [_line_geometry(ln, float(self.cumulative_m[i])) for i, ln in enumerate(self.lines)]
        counts = np.array([len(p[0]) for p in parts], dtype=np.intp)
        last = np.cumsum(counts) - 1
        first = last - counts + 1
        return _Geometry(
            a=np.concatenate([p[0] for p in parts]),
            b=np.concatenate([p[1] for p in parts]),
            s0=np.concatenate([p[2] for p in parts]),
            s1=np.concatenate([p[3] for p in parts]),
            h0=np.concatenate([p[4] for p in parts]),
            h1=np.concatenate([p[5] for p in parts]),
            line=np.repeat(np.arange(len(parts), dtype=np.intp), counts),
            first=first.astype(np.intp),
            last=last.astype(np.intp),
        )

    def _segment_at(
        self, line_idx: NDArray[np.intp], s: NDArray[np.float64],
    ) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
        """The segment of each plan distance ``s`` (within its line ``line_idx``) and the fraction along."""
        g = self._geometry
        j = clip(g.s1.searchsorted(s, side="left"), g.first[line_idx], g.last[line_idx])
        span = g.s1[j] - g.s0[j]
        t = np.where(span > 0.0, (s - g.s0[j]) / np.where(span > 0.0, span, 1.0), 0.0)
        return j, clip(t, 0.0, 1.0)

    def _poses(self, line_idx: NDArray[np.intp], s: NDArray[np.float64]) -> NDArray[np.float64]:
        g = self._geometry
        j, t = self._segment_at(line_idx, s)
        seg = g.b[j] - g.a[j]
        xyz = g.a[j] + t[:, None] * seg
        heading = _wrap(g.h0[j] + t * _wrap(g.h1[j] - g.h0[j]))
        pitch = np.arctan2(seg[:, 2], np.hypot(seg[:, 0], seg[:, 1]))
        return np.column_stack([xyz, heading, pitch])

    def xyz_at(self, progress: Progress) -> NDArray[np.float64]:
        """The point on the path at ``progress`` (``position_at(progress).xyz``, without the pose: a few
        microseconds, for a check every step)."""
        p = self.normalise(progress)
        g = self._geometry
        s = float(self.cumulative_m[p.line_index]) + p.along_m
        j = int(g.s1.searchsorted(s, side="left"))
        j = min(max(j, int(g.first[p.line_index])), int(g.last[p.line_index]))
        s0, s1 = float(g.s0[j]), float(g.s1[j])
        t = min(max((s - s0) / (s1 - s0), 0.0), 1.0) if s1 > s0 else 0.0
        a = g.a[j]
        return a + t * (g.b[j] - a)

    def position_at(self, progress: Progress) -> Pose:
        """The pose on the path at ``progress``."""
        p = self.normalise(progress)
        s = np.array([self.cumulative_m[p.line_index] + p.along_m])
        row = self._poses(np.array([p.line_index], dtype=np.intp), s)[0]
        return Pose(*(float(v) for v in row))

    def points_at(self, distance_m: ArrayLike) -> NDArray[np.float64]:
        """``poses_at(distance_m)[..., :3]``: the points alone (no heading or pitch worked out)."""
        s_in = np.asarray(distance_m, dtype=float)
        s = clip(s_in.ravel(), 0.0, self.length_m)
        li = clip(self.cumulative_m.searchsorted(s, side="right") - 1, 0, len(self.lines) - 1)
        g = self._geometry
        j, t = self._segment_at(li, s)
        a = g.a[j]
        return (a + t[:, None] * (g.b[j] - a)).reshape(*s_in.shape, 3)

    def poses_at(self, distance_m: ArrayLike) -> NDArray[np.float64]:
        """Poses ``(..., 5)`` = ``(x, y, z, heading, pitch)`` at plan distances (clipped to the plan).

        Vectorised; with ``distance = distance_m(progress) + speed * dt`` it predicts where the vehicle
        will be ``dt`` seconds from now (time-aligned checks against neighbours' plans).
        """
        s_in = np.asarray(distance_m, dtype=float)
        s = clip(s_in.ravel(), 0.0, self.length_m)
        li = clip(self.cumulative_m.searchsorted(s, side="right") - 1, 0, len(self.lines) - 1)
        return self._poses(li.astype(np.intp), s).reshape(*s_in.shape, 5)


def chord_distances(
    plan: VehiclePlan, from_m: float, to_m: float, *, max_step_m: float, fine_step_m: float,
    tolerance_m: float,
) -> NDArray[np.float64]:
    """Plan distances in ``[from_m, to_m]`` whose points, joined by straight chords, follow the plan
    within about ``tolerance_m``: both ends, every line end between, at least one point every
    ``max_step_m``, and on turns as many as the tolerance asks (what a neighbour interpolates a
    broadcast plan by: ``PlanSummary``, ``NeighbourTrack``).

    The plan is sampled every ``fine_step_m``; a chord is extended over the fine samples while its arc
    length ``L`` times its total turn ``theta`` (angles between successive fine segments, 3D) keeps
    ``L * theta / 4 <= tolerance_m``: a bend of ``theta`` in the middle of a chord of ``L`` lies
    ``~L * theta / 4`` off it, an arc of the same turn half that. A fixed wing's 100 m turn radius
    gives a point every ~28 m at 2 m; a straight line one every ``max_step_m``.
    """
    lo = max(float(from_m), 0.0)
    hi = min(float(to_m), plan.length_m)
    if hi <= lo:
        return np.array([lo])
    cum = plan.cumulative_m
    ends = cum[(cum > lo) & (cum < hi)]
    fine = np.unique(np.concatenate([np.arange(lo, hi, fine_step_m), ends, [hi]]))
    pts = plan.points_at(fine)
    seg = np.diff(pts, axis=0)
    length = np.linalg.norm(seg, axis=1)
    unit = seg / np.where(length > 0.0, length, 1.0)[:, None]
    turn = np.zeros(len(fine))  # the turn at each fine point (between the segments either side of it)
    if len(seg) > 1:
        cosines = np.einsum("ij,ij->i", unit[:-1], unit[1:])
        bent = (length[:-1] > 0.0) & (length[1:] > 0.0)
        turn[1:-1] = np.where(bent, np.arccos(clip(cosines, -1.0, 1.0)), 0.0)
    must = np.zeros(len(fine), dtype=bool)
    must[fine.searchsorted(ends)] = True
    must[-1] = True
    keep = [0]
    run_m = run_rad = 0.0
    lengths, turns, musts = length.tolist(), turn.tolist(), must.tolist()
    budget = 4.0 * tolerance_m
    for j in range(1, len(fine)):
        run_m += lengths[j - 1]
        if musts[j]:
            keep.append(j)
            run_m = run_rad = 0.0
            continue
        # the chord on to the next fine point would bend at j as well
        next_m, next_rad = run_m + lengths[j], run_rad + turns[j]
        if next_m > max_step_m or next_m * next_rad > budget:
            keep.append(j)
            run_m = run_rad = 0.0
        else:
            run_rad = next_rad
    return fine[np.array(keep)]


# ---- the view relative to now (eq. 2) --------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class PlanView:
    """The plan seen from ``progress`` (PAPER.md section 4): ``pi(1,1)`` is ``line``.

    - ``task`` is ``A1``, the task of the line being flown (a navigation line's task is the task it
      leads to; ``None`` on the way home);
    - ``next_waypoint_m`` is ``pi(1,1,2)``, the end of the line being flown;
    - ``next_task`` is ``A2`` and ``next_task_line_index`` is ``pi(2,1)``: the first line of the next
      task (its navigation line), or ``None`` when ``A1`` is the last task;
    - ``rejoin_line_index`` is where Alg. 2 lays its Dubins path to (the start of that line): on a
      navigation line the first line of the work it leads to (``None`` on the way home: rejoin the
      plan's end), otherwise the next line (``None`` at the last line).
    """

    plan: VehiclePlan
    progress: Progress
    line_index: int
    task: str | None
    next_waypoint_m: Vec3
    next_waypoint_heading_rad: float
    next_task: str | None
    next_task_line_index: int | None
    rejoin_line_index: int | None
    pose: Pose
    remaining_length_m: float
    remaining_time_s: float

    @property
    def line(self) -> Line:
        return self.plan.lines[self.line_index]

    @property
    def remaining_line_indices(self) -> range:
        """The line being flown and every later one."""
        return range(self.line_index, len(self.plan.lines))

    @property
    def remaining_lines(self) -> tuple[Line, ...]:
        return self.plan.lines[self.line_index:]

    @property
    def remaining_tasks(self) -> tuple[str, ...]:
        seen: dict[str, None] = {}
        for ln in self.remaining_lines:
            if ln.task is not None:
                seen.setdefault(ln.task, None)
        return tuple(seen)


def view(plan: VehiclePlan, progress: Progress) -> PlanView:
    """The ``pi(A, l, s)`` view of ``plan`` relative to ``progress``."""
    p = plan.normalise(progress)
    i = p.line_index
    lines = plan.lines
    line = lines[i]
    task = line.task
    next_task: str | None = None
    next_index: int | None = None
    for j in range(i + 1, len(lines)):
        if lines[j].task is not None and lines[j].task != task:
            next_task, next_index = lines[j].task, j
            break
    rejoin: int | None
    if line.kind == "navigation":
        rejoin = next((j for j in range(i + 1, len(lines)) if lines[j].kind != "navigation"), None)
    else:
        rejoin = i + 1 if i + 1 < len(lines) else None
    remaining = plan.length_m - float(plan.cumulative_m[i] + p.along_m)
    return PlanView(
        plan=plan, progress=p, line_index=i, task=task,
        next_waypoint_m=line.end_m, next_waypoint_heading_rad=line.end_heading_rad,
        next_task=next_task, next_task_line_index=next_index, rejoin_line_index=rejoin,
        pose=plan.position_at(p), remaining_length_m=remaining,
        remaining_time_s=remaining / plan.speed_m_s,
    )


def locate(
    plan: VehiclePlan, xyz_m: ArrayLike, hint: Progress | None = None, *,
    behind_m: float = 50.0, ahead_m: float = 1000.0,
) -> Progress:
    """The progress of the point of the path nearest to ``xyz_m`` (see :func:`locate_offset`)."""
    return locate_offset(plan, xyz_m, hint, behind_m=behind_m, ahead_m=ahead_m)[0]


def locate_offset(
    plan: VehiclePlan, xyz_m: ArrayLike, hint: Progress | None = None, *,
    behind_m: float = 50.0, ahead_m: float = 1000.0,
) -> tuple[Progress, float]:
    """``(progress, offset_m)``: the progress of the point of the path nearest to ``xyz_m``, and its
    distance from it.

    With a ``hint`` (the last known progress) only the stretch from ``behind_m`` before it to
    ``ahead_m`` after it is searched, so a path that crosses itself (an orbit, a leg passing over an
    area) cannot make the vehicle jump; without one, the whole plan is. Ties go to the point nearest
    the hint (or the earliest). The cross-track error is
    ``math.dist(plan.position_at(result).xyz, xyz_m)``.
    """
    x = np.asarray(xyz_m, dtype=float).reshape(3)
    g = plan._geometry
    s_hint = 0.0
    lo, hi = 0, len(g.a)
    if hint is not None:
        s_hint = plan.distance_m(hint)
        wlo, whi = _window(g, s_hint - behind_m, s_hint + ahead_m)
        if whi > wlo:
            lo, hi = wlo, whi
    _, d, s = _project(g, lo, hi, x)
    score = d + 1e-9 * np.abs(s - s_hint)
    k = int(score.argmin())
    line_i = int(g.line[lo + k])
    return plan.normalise(Progress(line_i, float(s[k] - plan.cumulative_m[line_i]))), float(d[k])


def _window(g: _Geometry, from_m: float, to_m: float) -> tuple[int, int]:
    """The segments ``lo:hi`` that overlap plan distances ``[from_m, to_m]`` (segments run in plan order,
    ``s0``, ``s1`` non-decreasing: the window is one contiguous run)."""
    return (int(g.s1.searchsorted(from_m, side="left")), int(g.s0.searchsorted(to_m, side="right")))


def _project(
    g: _Geometry, lo: int, hi: int, x: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(t, d, s)`` of the point of each segment ``lo:hi`` nearest to ``x``: its fraction along the
    segment, its distance from ``x`` and its plan distance."""
    seg_all, inv_all = g.segments
    seg = seg_all[lo:hi]
    ap = x - g.a[lo:hi]
    t = clip(np.einsum("ij,ij->i", ap, seg) * inv_all[lo:hi], 0.0, 1.0)
    r = ap - t[:, None] * seg
    d = np.sqrt(np.einsum("ij,ij->i", r, r))
    s0 = g.s0[lo:hi]
    s = s0 + t * (g.s1[lo:hi] - s0)
    return t, d, s


def find_ahead(
    plan: VehiclePlan, xyz_m: ArrayLike, heading_rad: float, from_m: float, to_m: float, *,
    max_offset_m: float, max_turn_rad: float,
) -> tuple[Progress, float] | None:
    """``(progress, offset_m)`` of the *earliest* point of the plan between distances ``from_m`` and
    ``to_m`` that is within ``max_offset_m`` of ``xyz_m`` and whose heading is within ``max_turn_rad`` of
    ``heading_rad`` (per segment, its point nearest to ``xyz_m``); None if there is none. For finding a
    vehicle again that left out part of its plan: the earliest match skips no more than it must, and
    a leg crossing the path (or flown the other way) does not match."""
    x = np.asarray(xyz_m, dtype=float).reshape(3)
    g = plan._geometry
    lo, hi = _window(g, from_m, to_m)
    if hi <= lo:
        return None
    _, _, s = _project(g, lo, hi, x)
    s = clip(s, from_m, to_m)  # the window's two ends cut their segments
    s0, s1 = g.s0[lo:hi], g.s1[lo:hi]
    span = s1 - s0
    t = np.where(span > 0.0, (s - s0) / np.where(span > 0.0, span, 1.0), 0.0)
    a = g.a[lo:hi]
    d = np.linalg.norm(a + t[:, None] * (g.b[lo:hi] - a) - x, axis=1)
    heading = _wrap(g.h0[lo:hi] + t * _wrap(g.h1[lo:hi] - g.h0[lo:hi]))
    ok = (d <= max_offset_m) & (np.abs(_wrap(heading - heading_rad)) <= max_turn_rad)
    if not np.any(ok):
        return None
    k = int(np.flatnonzero(ok)[0])
    line_i = int(g.line[lo + k])
    return plan.normalise(Progress(line_i, float(s[k] - plan.cumulative_m[line_i]))), float(d[k])


# ---- building --------------------------------------------------------------------------------------
def _q(pose: Pose | Sequence[float]) -> tuple[float, float, float, float, float]:
    p = tuple(float(v) for v in pose)
    pitch = p[4] if len(p) > 4 else 0.0
    return (p[0], p[1], p[2], p[3], pitch)


def navigation_line(
    q0: Sequence[float], q1: Sequence[float], vehicle: Vehicle, task: str | None = None, step_m: float = 5.0,
    keep_out: KeepOut | None = None,
) -> Line:
    """A navigation line along the 3D Dubins path from pose ``q0`` to pose ``q1`` (x, y, z, heading
    and optionally pitch; pitch 0 if left out). With ``keep_out`` (known hazards), a path that would
    enter it is replaced by the chain of Dubins paths round it (:func:`common.keepout.route`)."""
    a, b = _q(q0), _q(q1)
    start: Vec3 = (a[0], a[1], a[2])
    end: Vec3 = (b[0], b[1], b[2])
    if math.dist(start, end) <= _EPS_M and abs(wrap_angle_rad(b[3] - a[3])) <= 1e-12:
        return Line("navigation", task, start, end, a[3], b[3], None, 0.0)
    path = dubins3d(a, b, vehicle.turn_radius_m, vehicle.pitch_min_rad, vehicle.pitch_max_rad)
    if keep_out is not None:
        routed = route(a, b, vehicle.turn_radius_m, vehicle.pitch_min_rad, vehicle.pitch_max_rad, keep_out,
                       step_m=step_m)
        if routed is not None:
            pts = routed.points_m.copy()
            pts[0], pts[-1] = start, end
            return Line("navigation", task, start, end, a[3], b[3], pts, float(routed.length_m))
    pts = np.array(path.sample(step_m), dtype=float)[:, :3]
    pts[0], pts[-1] = start, end
    return Line("navigation", task, start, end, a[3], b[3], pts, float(path.length))


def route_round(plan: VehiclePlan, vehicle: Vehicle, keep_out: KeepOut | None, first: int = 0,
                step_m: float = DEFAULT_STEP_M) -> VehiclePlan:
    """``plan`` with every navigation line from index ``first`` on whose path enters ``keep_out`` laid
    again round it between the same two poses (:func:`navigation_line`): the joints, tasks and the
    other lines are kept. ``plan`` itself when no line needs it (or without a keep-out)."""
    if keep_out is None:
        return plan
    lines = list(plan.lines)
    changed = False
    for k in range(max(first, 0), len(lines)):
        ln = lines[k]
        if ln.kind != "navigation" or ln.length_m <= 0.0 or not keep_out.touches_path(ln.points()):
            continue
        q0 = (*ln.start_m, ln.start_heading_rad, plan.start_pitch_rad[k])
        q1 = (*ln.end_m, ln.end_heading_rad, 0.0)
        new = navigation_line(q0, q1, vehicle, ln.task, step_m, keep_out)
        if new.path_m is not None and not keep_out.touches_path(new.points()):
            lines[k] = new
            changed = True
    return replace(plan, lines=tuple(lines)) if changed else plan


def _layout_task(layout: LayoutLike, k: int) -> str:
    tasks = {ln.task for ln in layout.lines}
    if len(tasks) != 1 or None in tasks:
        raise PlanError(f"layouts[{k}]: its lines must all carry one task id, got {sorted(map(str, tasks))}")
    (task,) = tasks
    assert task is not None
    return task


def build_vehicle_plan(
    vehicle: Vehicle, layouts: Sequence[LayoutLike], *, step_m: float = DEFAULT_STEP_M,
    keep_out: KeepOut | None = None,
) -> VehiclePlan:
    """Fly ``layouts`` in order: start pose -> navigation -> area lines -> ... -> navigation home.

    Navigation legs are 3D Dubins paths (turn radius ``vehicle.turn_radius_m``, the vehicle's pitch
    limits, level at both ends) sampled every ``step_m``; the last one ends at the start position
    (above home, start altitude) with the start heading and ``task=None``. A vehicle without layouts
    gets one zero-length navigation line (it is home), which a point task can still be inserted in.
    ``keep_out``: the vehicle's known hazards; navigation legs go round them.
    """
    if not (math.isfinite(step_m) and step_m > 0.0):
        raise PlanError(f"step_m: must be > 0, got {step_m}")
    start = Pose(*vehicle.start_m, vehicle.start_heading_rad)
    here: Sequence[float] = start
    lines: list[Line] = []
    for k, layout in enumerate(layouts):
        if not layout.lines:
            raise PlanError(f"layouts[{k}]: has no lines")
        task = _layout_task(layout, k)
        entry = layout.entry_pose
        first = layout.lines[0]
        if math.dist(first.start_m, entry[:3]) > JOINT_TOLERANCE_M:
            raise PlanError(f"layouts[{k}].entry_pose: is not the start of its first line")
        lines.append(navigation_line(here, (*entry[:4], 0.0), vehicle, task, step_m, keep_out))
        lines.extend(layout.lines)
        here = (*layout.exit_pose[:4], 0.0)
    lines.append(navigation_line(here, start, vehicle, None, step_m, keep_out))
    return VehiclePlan(vehicle.id, tuple(lines), vehicle.speed_m_s)


def current_pose(plan: VehiclePlan, vehicle: Vehicle, progress: Progress) -> Pose:
    """The pose at ``progress``, exact on a navigation line that is the 3D Dubins path between its
    end poses (level at both), else :meth:`VehiclePlan.position_at` (interpolated between samples).

    Insertion and removal re-join from this pose: a Dubins path from a pose a few centimetres or
    a degree off the planned one can need a full extra turn, so exactness matters.
    """
    p = plan.normalise(progress)
    ln = plan.lines[p.line_index]
    if ln.kind == "navigation" and ln.path_m is not None and ln.length_m > 0.0:
        q0 = plan.line_start_pose(p.line_index)
        q1 = (*ln.end_m, ln.end_heading_rad, 0.0)
        path = dubins3d(q0, q1, vehicle.turn_radius_m, vehicle.pitch_min_rad, vehicle.pitch_max_rad)
        if abs(path.length - ln.length_m) <= 1e-6 * max(1.0, ln.length_m):
            row = np.asarray(path.pose_at(p.along_m), dtype=float).reshape(5)
            return Pose(*(float(v) for v in row))
    return plan.position_at(p)


def _truncated(
    line: Line, along_m: float, plan: VehiclePlan, index: int, task: str | None, here: Pose | None = None,
) -> Line:
    """The first ``along_m`` of line ``index`` (the flown part, ending at ``here``), as a navigation
    line of ``task``."""
    s0 = float(plan.cumulative_m[index])
    g = plan._geometry
    seg = slice(int(g.first[index]), int(g.last[index]) + 1)
    inner = g.b[seg][g.s1[seg] < s0 + along_m - _EPS_M]
    if here is None:
        here = plan.position_at(Progress(index, along_m))
    pts = np.vstack([line.start_m, inner, here.xyz]) if line.path_m is not None else None
    return Line(
        "navigation", task, line.start_m, here.xyz, line.start_heading_rad, here.heading_rad, pts,
        float(along_m),
    )


def replace_area_lines(
    plan: VehiclePlan, vehicle: Vehicle, in_leg: int, block_end: int, lines: Sequence[Line],
    progress: Progress | None = None, *, step_m: float = DEFAULT_STEP_M,
) -> VehiclePlan:
    """One area's lines ``in_leg + 1 .. block_end`` replaced by ``lines`` (another layout of it): the
    navigation line ``in_leg`` before them (from the vehicle's pose if ``progress`` is on it; the flown
    stub is kept, so ``progress`` stays valid) and the navigation line ``block_end + 1`` after them are
    laid again as 3D Dubins paths to the new first line and from the new last one (the latter to where
    it ended: the next task, an orbit or home). Raises :class:`PlanError` if those are not navigation
    lines or ``lines`` is empty."""
    n = len(plan.lines)
    if not lines:
        raise PlanError("lines: a layout needs at least one line")
    if not (0 <= in_leg < block_end < n - 1):
        raise PlanError(f"in_leg, block_end: {in_leg}, {block_end} do not bound lines of the plan "
                        f"(0..{n - 1})")
    out_leg = plan.lines[block_end + 1]
    if out_leg.kind != "navigation":
        raise PlanError(f"block_end: line {block_end + 1} after the area is a {out_leg.kind} line, "
                        "not navigation")
    _check_leg(plan, in_leg, progress)
    task = plan.lines[in_leg + 1].task
    before, q0, _ = _leg_endpoints(plan, vehicle, in_leg, progress, plan.lines[in_leg].task)
    first, last = lines[0], lines[-1]
    entry = (*first.start_m, first.start_heading_rad, 0.0)
    exit_ = (*last.end_m, last.end_heading_rad, 0.0)
    q_next = (*out_leg.end_m, out_leg.end_heading_rad, 0.0)
    pieces = [*before, (navigation_line(q0, entry, vehicle, task, step_m), q0[4]),
              *((ln, 0.0) for ln in lines),
              (navigation_line(exit_, q_next, vehicle, out_leg.task, step_m), 0.0),
              *_pieces(plan, block_end + 2, n)]
    return _assemble(plan, pieces, plan.point_tasks)


def insert_lines_before_home(
    plan: VehiclePlan, vehicle: Vehicle, lines: Sequence[Line], progress: Progress | None = None,
    task: str | None = None, *, step_m: float = DEFAULT_STEP_M,
) -> VehiclePlan:
    """``lines`` (in order, each joined to the next by a 3D Dubins navigation line of ``task``) flown
    before the plan's way home (its last line, which is laid again from the last of them). If
    ``progress`` is on the way home already, from the vehicle's pose on it (the flown stub is kept, so
    ``progress`` stays valid). Raises :class:`PlanError` if ``lines`` is empty."""
    if not lines:
        raise PlanError("lines: nothing to insert")
    n = len(plan.lines)
    home = plan.lines[-1]
    before, q0, q1 = _leg_endpoints(plan, vehicle, n - 1, progress, task)
    pieces = list(before)
    prev: Sequence[float] = q0
    pitch = q0[4]
    for ln in lines:
        pieces.append((navigation_line(prev, (*ln.start_m, ln.start_heading_rad, 0.0), vehicle, task, step_m),
                       pitch))
        pieces.append((ln, 0.0))
        prev, pitch = (*ln.end_m, ln.end_heading_rad, 0.0), 0.0
    pieces.append((navigation_line(prev, q1, vehicle, home.task, step_m), 0.0))
    return _assemble(plan, pieces, plan.point_tasks)


# ---- point tasks: insertion and removal (post-processing, PAPER.md section 7) ----------------------
def orbit_radius_m(vehicle: Vehicle, survey_radius_m: float) -> float:
    """The orbit actually flown: ``survey_radius_m``, or the turn radius if that is larger."""
    return max(float(survey_radius_m), vehicle.turn_radius_m)


def _orbit_choice(
    q0: NDArray[np.float64], q1: NDArray[np.float64], centre_xy: Sequence[float], z: NDArray[np.float64],
    radius_m: float, arc_m: float, vehicle: Vehicle, n_entry: int, method: str = "dubins3d",
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Best tangential orbit for each of ``L`` legs ``q0[l] -> q1[l]`` (``(L, 5)`` poses).

    Orbits around ``centre_xy`` at altitude ``z[l]`` are entered at ``n_entry`` angles in each
    direction; the one with the shortest pair of legs (``q0 -> entry``, ``exit -> q1``) wins. Leg
    lengths are 3D Dubins lengths (``method="dubins3d"``, one batched call) or horizontal Dubins
    lengths stretched by the climb, ``hypot(horizontal, dz)`` (``"dubins2d"``). Returns that length
    ``(L,)``, the entry angle ``(L,)`` and the direction ``(L,)`` (+1 counter-clockwise).
    """
    theta = np.tile(np.linspace(0.0, 2.0 * math.pi, n_entry, endpoint=False), 2)
    direction = np.repeat([1.0, -1.0], n_entry)
    theta_out = theta + direction * arc_m / radius_m
    cx, cy = float(centre_xy[0]), float(centre_xy[1])
    n_legs, k = len(q0), len(theta)
    zz = np.repeat(np.asarray(z, dtype=float), k)

    def poses(th: NDArray[np.float64]) -> NDArray[np.float64]:
        t = np.tile(th, n_legs)
        head = _wrap(t + np.tile(direction, n_legs) * math.pi / 2.0)
        return np.column_stack(
            [cx + radius_m * np.cos(t), cy + radius_m * np.sin(t), zz, head, np.zeros(len(t))]
        )

    entries, exits = poses(theta), poses(theta_out)
    starts, ends = np.repeat(q0, k, axis=0), np.repeat(q1, k, axis=0)
    r = vehicle.turn_radius_m
    # both halves (into the orbit, out of it) in one batched call
    m = len(starts)
    if method == "dubins3d":
        both = dubins3d_length_batch(np.vstack([starts, exits]), np.vstack([entries, ends]), r,
                                     vehicle.pitch_min_rad, vehicle.pitch_max_rad)
        a, b = both[:m], both[m:]
    else:
        xyh = [0, 1, 3]
        flat = dubins2d_length_batch(np.vstack([starts, exits])[:, xyh],
                                     np.vstack([entries, ends])[:, xyh], r)
        a = np.hypot(flat[:m], zz - starts[:, 2])
        b = np.hypot(flat[m:], ends[:, 2] - zz)
    cost = (a + b).reshape(n_legs, k)
    best = np.argmin(cost, axis=1)
    return cost[np.arange(n_legs), best], theta[best], direction[best]


def _orbit_line(
    task_id: str, centre: Sequence[float], radius_m: float, arc_m: float, theta0: float, direction: float,
    step_m: float,
) -> Line:
    n = max(2, math.ceil(arc_m / step_m - 1e-9) + 1)
    th = theta0 + direction * np.linspace(0.0, arc_m / radius_m, n)
    cx, cy, cz = (float(c) for c in centre)
    pts = np.column_stack([cx + radius_m * np.cos(th), cy + radius_m * np.sin(th), np.full(n, cz)])
    h0 = wrap_angle_rad(float(th[0]) + direction * math.pi / 2.0)
    h1 = wrap_angle_rad(float(th[-1]) + direction * math.pi / 2.0)
    start: Vec3 = (float(pts[0, 0]), float(pts[0, 1]), cz)
    end: Vec3 = (float(pts[-1, 0]), float(pts[-1, 1]), cz)
    return Line("mapping", task_id, start, end, h0, h1, pts, float(arc_m))


_Piece = tuple[Line, float]  # a line and its start pitch


def _pieces(plan: VehiclePlan, lo: int, hi: int) -> list[_Piece]:
    return list(zip(plan.lines[lo:hi], plan.start_pitch_rad[lo:hi], strict=True))


def _assemble(plan: VehiclePlan, pieces: Sequence[_Piece], point_tasks: frozenset[str]) -> VehiclePlan:
    return replace(
        plan, lines=tuple(ln for ln, _ in pieces), start_pitch_rad=tuple(w for _, w in pieces),
        point_tasks=point_tasks,
    )


def _leg_endpoints(
    plan: VehiclePlan, vehicle: Vehicle, leg_index: int, progress: Progress | None, stub_task: str | None,
) -> tuple[list[_Piece], Pose, tuple[float, ...]]:
    """Lines kept before the leg (the flown stub of the current leg included, labelled ``stub_task``:
    the task the re-planned leg now leads to), and its two poses."""
    leg = plan.lines[leg_index]
    before = _pieces(plan, 0, leg_index)
    q0 = plan.line_start_pose(leg_index)
    if progress is not None:
        p = plan.normalise(progress)
        if p.line_index == leg_index and p.along_m > _EPS_M:
            here = current_pose(plan, vehicle, p)
            before.append((_truncated(leg, p.along_m, plan, leg_index, stub_task, here), q0.pitch_rad))
            q0 = here
    q1: tuple[float, ...] = (*leg.end_m, leg.end_heading_rad, 0.0)
    return before, q0, q1


def _check_leg(plan: VehiclePlan, leg_index: int, progress: Progress | None) -> None:
    n = len(plan.lines)
    if not 0 <= leg_index < n:
        raise PlanError(f"leg_index: {leg_index} is not a line of the plan (0..{n - 1})")
    kind = plan.lines[leg_index].kind
    if kind != "navigation":
        raise PlanError(
            f"leg_index: line {leg_index} is a {kind} line; a point task goes only into a navigation line"
        )
    if not plan.is_remaining(leg_index, progress):
        assert progress is not None
        raise PlanError(
            f"leg_index: line {leg_index} is already flown (the vehicle is on line "
            f"{plan.normalise(progress).line_index})"
        )


def insert_point_task(
    plan: VehiclePlan, vehicle: Vehicle, task_id: str, position_m: Sequence[float],
    survey_radius_m: float, survey_time_s: float, leg_index: int, progress: Progress | None = None, *,
    altitude_m: float | None = None, step_m: float = DEFAULT_STEP_M, n_entry: int = 24,
) -> VehiclePlan:
    """Turn navigation line ``leg_index`` ``m1 -> m2`` into ``m1 -> orbit(task) -> m2``.

    The orbit is a ``mapping`` line of task ``task_id`` (close-in measurement, sensor on): a level
    circle around ``position_m``'s (x, y) of radius :func:`orbit_radius_m`, at ``altitude_m`` (default:
    the altitude of ``m1``), flown for ``survey_time_s`` at the vehicle's speed. It is entered and left
    tangentially; of ``n_entry`` entry angles in each direction the one with the shortest pair of
    horizontal Dubins legs is kept, then both legs are laid as 3D Dubins paths. If ``progress`` is
    inside the leg, the part flown is kept as a navigation line of ``task_id`` (it now leads to the
    orbit) and the new leg starts from the current pose, so ``progress`` stays valid in the returned
    plan (line indices before the leg do not change).

    Raises :class:`PlanError` if the line is not a navigation line, is already flown, or the task is
    already in the plan.
    """
    if task_id in plan.tasks:
        raise PlanError(f"task_id: {task_id!r} is already in the plan of {plan.vehicle_id}")
    if not (math.isfinite(survey_time_s) and survey_time_s >= 0.0):
        raise PlanError(f"survey_time_s: must be >= 0, got {survey_time_s}")
    if not (math.isfinite(survey_radius_m) and survey_radius_m > 0.0):
        raise PlanError(f"survey_radius_m: must be > 0, got {survey_radius_m}")
    _check_leg(plan, leg_index, progress)
    # the flown stub now leads to the orbit: it is labelled with the new task, so removing the task
    # it led to before leaves no line of that task behind
    before, q0, q1 = _leg_endpoints(plan, vehicle, leg_index, progress, task_id)
    leg = plan.lines[leg_index]
    n = len(plan.lines)
    radius = orbit_radius_m(vehicle, survey_radius_m)
    arc = plan.speed_m_s * survey_time_s
    z = float(q0[2]) if altitude_m is None else float(altitude_m)
    centre = (float(position_m[0]), float(position_m[1]), z)
    _, theta, direction = _orbit_choice(
        np.array([q0], dtype=float), np.array([q1], dtype=float), centre, np.array([z]), radius, arc,
        vehicle, n_entry,
    )
    orbit = _orbit_line(task_id, centre, radius, arc, float(theta[0]), float(direction[0]), step_m)
    to_orbit = navigation_line(q0, (*orbit.start_m, orbit.start_heading_rad, 0.0), vehicle, task_id, step_m)
    from_orbit = navigation_line((*orbit.end_m, orbit.end_heading_rad, 0.0), q1, vehicle, leg.task, step_m)
    pieces = [*before, (to_orbit, q0[4]), (orbit, 0.0), (from_orbit, 0.0), *_pieces(plan, leg_index + 1, n)]
    return _assemble(plan, pieces, plan.point_tasks | {task_id})


def remove_point_task(
    plan: VehiclePlan, vehicle: Vehicle, task_id: str, progress: Progress | None = None, *,
    step_m: float = DEFAULT_STEP_M,
) -> VehiclePlan:
    """Take point task ``task_id`` out: ``m1 -> orbit -> m2`` becomes one 3D Dubins leg ``m1 -> m2``.

    ``m1`` is the start of the navigation line leading to the orbit, ``m2`` the end of the one leaving
    it. If ``progress`` is on the way to the orbit or on the orbit itself, the part flown is kept (as
    navigation towards what follows, like any flown stub that led to the orbit) and the new leg starts
    from the current pose; no line names ``task_id`` afterwards, so it can be inserted again. Raises
    :class:`PlanError` if the task is not a point task of this plan, or is already measured.
    """
    if task_id not in plan.point_tasks:
        raise PlanError(f"task_id: {task_id!r} is not a point task of {plan.vehicle_id}")
    lines = plan.lines
    orbit = plan.task_lines(task_id)
    if len(orbit) != 1:
        raise PlanError(f"task_id: {task_id!r} has {len(orbit)} orbit lines in the plan of {plan.vehicle_id}")
    (k,) = orbit
    between = 0 < k < len(lines) - 1 and lines[k - 1].kind == lines[k + 1].kind == "navigation"
    if not between:
        raise PlanError(f"lines[{k}]: the orbit of {task_id!r} is not between two navigation lines")
    after = lines[k + 1]
    q1 = (*after.end_m, after.end_heading_rad, 0.0)
    first = k - 1
    # flown stubs left before the leg to the orbit (a leg cut by an insertion) lead to the task too:
    # they now lead to what follows it, so no line names the removed task
    before = [
        (replace(ln, task=after.task) if ln.task == task_id and ln.kind == "navigation" else ln, w)
        for ln, w in _pieces(plan, 0, first)
    ]
    q0 = plan.line_start_pose(first)
    if progress is not None:
        p = plan.normalise(progress)
        if p.line_index > k:
            raise PlanError(f"task_id: {task_id!r} is already measured (vehicle on line {p.line_index})")
        if p.line_index > first or p.along_m > _EPS_M and p.line_index == first:
            if p.line_index == k:
                stub = _truncated(lines[first], lines[first].length_m, plan, first, after.task)
                before.append((stub, q0.pitch_rad))
            here = current_pose(plan, vehicle, p)
            stub = _truncated(lines[p.line_index], p.along_m, plan, p.line_index, after.task, here)
            before.append((stub, plan.start_pitch_rad[p.line_index]))
            q0 = here
    leg = navigation_line(q0, q1, vehicle, after.task, step_m)
    pieces = [*before, (leg, q0.pitch_rad), *_pieces(plan, k + 2, len(lines))]
    return _assemble(plan, pieces, plan.point_tasks - {task_id})


COST_METHODS = ("dubins3d", "dubins2d", "straight")


def insertion_costs(
    plan: VehiclePlan, vehicle: Vehicle, position_m: Sequence[float], survey_radius_m: float,
    survey_time_s: float, progress: Progress | None = None, *, altitude_m: float | None = None,
    method: str = "dubins3d", n_entry: int = 24, only: Sequence[int] | None = None,
) -> NDArray[np.float64]:
    """Extra length (m) of inserting a point task into each navigation leg (eq. 3's ``E`` times V).

    One value per entry of ``plan.navigation_legs()``, ``+inf`` for legs already flown (and, with
    ``only``, for legs whose line index is not in it: a leg's cost depends on that leg alone); the leg
    being flown is measured from the current pose. Vectorised over legs and orbit entries:

    - ``"dubins3d"`` (default): exactly what :func:`insert_point_task` would add (same orbit choice,
      3D Dubins lengths from one batched call): ``D(m1, entry) + R_D + D(exit, m2) - (what remains
      of the leg)``;
    - ``"dubins2d"``: the same with horizontal Dubins lengths at the turn radius stretched by the
      climb (``hypot(horizontal, dz)``): ~3x faster, a little low (under a metre in the tests) where
      the 3D path must widen its turns;
    - ``"straight"``: the printed form ``|m1 O| + |O m2| + R_D - |m1 m2|`` with ``O`` the orbit
      centre; ignores turn and orbit radii, always ``>= R_D``.

    ``R_D = speed * survey_time_s`` is the orbit's length.
    """
    if method not in COST_METHODS:
        raise PlanError(f"method: must be one of {list(COST_METHODS)}, got {method!r}")
    legs = np.array(plan.navigation_legs(), dtype=np.intp)
    out = np.full(len(legs), np.inf)
    first = plan.normalise(progress).line_index if progress is not None else 0
    keep = legs >= first
    if only is not None:
        keep &= np.isin(legs, np.asarray(list(only), dtype=np.intp))
    live = np.flatnonzero(keep)
    if len(live) == 0:
        return out
    lines = [plan.lines[int(i)] for i in legs[live]]
    q0 = np.array([plan.line_start_pose(int(i)) for i in legs[live]], dtype=float)
    q1 = np.array([(*ln.end_m, ln.end_heading_rad, 0.0) for ln in lines], dtype=float)
    remaining = np.array([ln.length_m for ln in lines], dtype=float)
    if progress is not None and legs[live[0]] == first:
        p = plan.normalise(progress)
        if p.along_m > _EPS_M:
            q0[0] = plan.position_at(p) if method == "straight" else current_pose(plan, vehicle, p)
            remaining[0] -= p.along_m
    out[live] = leg_insertion_costs(q0, q1, remaining, vehicle, plan.speed_m_s, position_m, survey_radius_m,
                                    survey_time_s, altitude_m=altitude_m, method=method, n_entry=n_entry)
    return out


def leg_insertion_costs(
    q0: NDArray[np.float64], q1: NDArray[np.float64], remaining_m: NDArray[np.float64], vehicle: Vehicle,
    speed_m_s: float, position_m: Sequence[float], survey_radius_m: float, survey_time_s: float, *,
    altitude_m: float | None = None, method: str = "dubins3d", n_entry: int = 24,
) -> NDArray[np.float64]:
    """:func:`insertion_costs` of legs given as their start and end poses ``(L, 5)`` and the length
    still to fly of each ``(L,)`` (what the insertion replaces)."""
    if method not in COST_METHODS:
        raise PlanError(f"method: must be one of {list(COST_METHODS)}, got {method!r}")
    z = q0[:, 2] if altitude_m is None else np.full(len(q0), float(altitude_m))
    arc = speed_m_s * survey_time_s
    if method == "straight":
        n = len(q0)
        centre = np.column_stack([np.full(n, float(position_m[0])), np.full(n, float(position_m[1])), z])
        return np.asarray(
            np.linalg.norm(centre - q0[:, :3], axis=1) + np.linalg.norm(q1[:, :3] - centre, axis=1)
            + arc - np.linalg.norm(q1[:, :3] - q0[:, :3], axis=1), dtype=float)
    radius = orbit_radius_m(vehicle, survey_radius_m)
    detour, _, _ = _orbit_choice(q0, q1, position_m, z, radius, arc, vehicle, n_entry, method)
    return np.asarray(detour + arc - remaining_m, dtype=float)


# ---- the fleet's plan and its file -----------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Plan:
    """The fleet's plan: one :class:`VehiclePlan` per vehicle id, as written by ``comap-gcs plan``."""

    scenario: str
    seed: int
    vehicles: Mapping[str, VehiclePlan]
    makespan_s: float
    lower_bound_s: float
    metadata: Mapping[str, Any] = field(default_factory=dict)
    version: int = PLAN_VERSION

    @classmethod
    def of(
        cls, scenario: str, seed: int, vehicles: Iterable[VehiclePlan], *, lower_bound_s: float,
        metadata: Mapping[str, Any] | None = None,
    ) -> Plan:
        """A plan whose makespan is the longest vehicle flight time."""
        vp = {v.vehicle_id: v for v in vehicles}
        makespan = max((v.flight_time_s for v in vp.values()), default=0.0)
        return cls(scenario, seed, vp, makespan, lower_bound_s, dict(metadata or {}))


def _r(x: float, nd: int = 3) -> float:
    return round(float(x), nd)


def _xyz(v: Sequence[float]) -> list[float]:
    return [_r(c) for c in v]


def _line_to_json(line: Line, start_pitch_rad: float = 0.0) -> dict[str, Any]:
    out: dict[str, Any] = {
        "kind": line.kind, "task": line.task, "start": _xyz(line.start_m), "end": _xyz(line.end_m),
        "start_heading_deg": _r(math.degrees(line.start_heading_rad), 4),
        "end_heading_deg": _r(math.degrees(line.end_heading_rad), 4),
        "length_m": _r(line.length_m),
    }
    if start_pitch_rad != 0.0:
        out["start_pitch_deg"] = _r(math.degrees(start_pitch_rad), 4)
    if line.path_m is not None:
        out["path"] = np.round(np.asarray(line.path_m, dtype=float), 3).tolist()
    return out


def vehicle_plan_to_json(vp: VehiclePlan) -> dict[str, Any]:
    """One vehicle's entry of the plan file (also the payload of ``vehicle/<id>/plan``)."""
    out: dict[str, Any] = {
        "tasks": list(vp.tasks), "flight_time_s": _r(vp.flight_time_s), "distance_m": _r(vp.length_m),
        "speed_m_s": float(vp.speed_m_s), "point_tasks": sorted(vp.point_tasks),
    }
    for kind in ACCOUNTING_KINDS:
        out[f"{kind}_m"] = _r(vp.lengths_by_kind_m[kind])
        out[f"{kind}_s"] = _r(vp.times_by_kind_s[kind])
    out["lines"] = [_line_to_json(ln, w) for ln, w in zip(vp.lines, vp.start_pitch_rad, strict=True)]
    return out


def plan_to_json(plan: Plan) -> dict[str, Any]:
    """The plan file as a JSON-ready dict (schema: docs/plan.md; floats rounded to the millimetre)."""
    return {
        "version": plan.version, "scenario": plan.scenario, "seed": plan.seed,
        "makespan_s": _r(plan.makespan_s), "lower_bound_s": _r(plan.lower_bound_s),
        "metadata": dict(plan.metadata),
        "vehicles": {vid: vehicle_plan_to_json(vp) for vid, vp in plan.vehicles.items()},
    }


# -- reading, with field paths in every error
_MAX_HEADING_DEG = 1e5  # headings are angles: any value beyond a few turns is junk
_MAX_PITCH_DEG = 89.0
def _fail(path: str, message: str) -> PlanError:
    return PlanError(f"{path}: {message}")


def _get(d: Mapping[str, Any], key: str, path: str) -> Any:
    if key not in d:
        raise _fail(f"{path}.{key}" if path else key, "missing")
    return d[key]


def _show(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _number(v: Any, path: str, *, positive: bool = False, nonneg: bool = False,
            limit: float = MAX_PLAN_COORD_M) -> float:
    """A finite number of magnitude at most ``limit``."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise _fail(path, f"must be a number, got {_show(v)}")
    try:
        x = float(v)
    except OverflowError:
        raise _fail(path, "must be finite, got an integer beyond any float") from None
    if not math.isfinite(x):
        raise _fail(path, f"must be finite, got {v!r}")
    if positive and x <= 0.0:
        raise _fail(path, f"must be > 0, got {v!r}")
    if nonneg and x < 0.0:
        raise _fail(path, f"must be >= 0, got {v!r}")
    if abs(x) > limit:
        raise _fail(path, f"must be at most {limit:g} in magnitude, got {v!r}")
    return x


def _vec3(v: Any, path: str) -> Vec3:
    if not isinstance(v, list | tuple) or len(v) != 3:
        raise _fail(path, f"must be [x, y, z], got {_show(v)}")
    x, y, z = (_number(c, f"{path}[{i}]") for i, c in enumerate(v))
    return (x, y, z)


def _points(raw: list[Any], path: str) -> NDArray[np.float64]:
    """``(n, 3)`` from a list of ``[x, y, z]``: checked in bulk, point by point only to name a fault."""
    if all(type(p) is list and len(p) == 3 for p in raw) and all(
            type(c) is float or type(c) is int for p in raw for c in p):
        try:
            pts = np.array(raw, dtype=float)
        except OverflowError:
            pts = None
        if pts is not None and bool(np.all(np.abs(pts) <= MAX_PLAN_COORD_M)):  # NaN fails this too
            return pts
    return np.array([_vec3(p, f"{path}[{i}]") for i, p in enumerate(raw)], dtype=float)


def _mapping(v: Any, path: str) -> Mapping[str, Any]:
    if not isinstance(v, Mapping):
        raise _fail(path or "plan", f"must be an object, got {type(v).__name__}")
    return v


def _direction(a: Sequence[float], b: Sequence[float]) -> float | None:
    dx, dy = b[0] - a[0], b[1] - a[1]
    return math.atan2(dy, dx) if math.hypot(dx, dy) > 1e-6 else None


def _line_from_json(d: Any, path: str, prev_heading: float) -> Line:
    d = _mapping(d, path)
    kind = _get(d, "kind", path)
    if not isinstance(kind, str) or kind not in LINE_KINDS:
        raise _fail(f"{path}.kind", f"must be one of {list(LINE_KINDS)}, got {_show(kind)}")
    task = _get(d, "task", path)
    if task is not None and not (isinstance(task, str) and task):
        raise _fail(f"{path}.task", f"must be a task id or null, got {_show(task)}")
    start = _vec3(_get(d, "start", path), f"{path}.start")
    end = _vec3(_get(d, "end", path), f"{path}.end")
    pts: NDArray[np.float64] | None = None
    if d.get("path") is not None:
        raw = d["path"]
        if not isinstance(raw, list) or len(raw) < 2:
            raise _fail(f"{path}.path", "must be a list of at least two [x, y, z]")
        pts = _points(raw, f"{path}.path")
        if math.dist(pts[0], start) > JOINT_TOLERANCE_M or math.dist(pts[-1], end) > JOINT_TOLERANCE_M:
            raise _fail(f"{path}.path", "must begin at start and finish at end")
    length = -1.0
    if "length_m" in d:
        length = _number(d["length_m"], f"{path}.length_m", nonneg=True, limit=MAX_PLAN_LENGTH_M)
    poly = pts if pts is not None else np.array([start, end])
    dirs = [_direction(a, b) for a, b in zip(poly[:-1], poly[1:], strict=True)]
    first_dir = next((h for h in dirs if h is not None), None)
    last_dir = next((h for h in reversed(dirs) if h is not None), None)
    h0 = first_dir if first_dir is not None else prev_heading
    h1 = last_dir if last_dir is not None else h0
    if "start_heading_deg" in d:
        h0 = math.radians(_number(d["start_heading_deg"], f"{path}.start_heading_deg",
                                  limit=_MAX_HEADING_DEG))
    if "end_heading_deg" in d:
        h1 = math.radians(_number(d["end_heading_deg"], f"{path}.end_heading_deg", limit=_MAX_HEADING_DEG))
    lk: LineKind = kind
    return Line(lk, task, start, end, h0, h1, pts, length)


def vehicle_plan_from_json(vehicle_id: str, d: Any, path: str = "") -> VehiclePlan:
    """Read one vehicle's entry (see :func:`plan_from_json`); ``path`` prefixes error field paths."""
    path = path or f"vehicles.{vehicle_id}"
    d = _mapping(d, path)
    raw_lines = _get(d, "lines", path)
    if not isinstance(raw_lines, list) or not raw_lines:
        raise _fail(f"{path}.lines", "must be a non-empty list (at least the navigation line home)")
    if len(raw_lines) > MAX_PLAN_LINES:
        raise _fail(f"{path}.lines", f"has {len(raw_lines)} lines, more than the limit of {MAX_PLAN_LINES}")
    points = sum(len(ln["path"]) for ln in raw_lines
                 if isinstance(ln, Mapping) and isinstance(ln.get("path"), list))
    if points > MAX_PLAN_POINTS:
        raise _fail(f"{path}.lines", f"have {points} path points, more than the limit of {MAX_PLAN_POINTS}")
    lines: list[Line] = []
    pitch: list[float] = []
    heading = 0.0
    for i, raw in enumerate(raw_lines):
        ln = _line_from_json(raw, f"{path}.lines[{i}]", heading)
        lines.append(ln)
        heading = ln.end_heading_rad
        w = raw.get("start_pitch_deg", 0.0)
        pitch.append(math.radians(_number(w, f"{path}.lines[{i}].start_pitch_deg", limit=_MAX_PITCH_DEG)))
    faults = _joint_faults(lines, f"{path}.lines")
    if faults:
        raise PlanError(faults[0])
    last = lines[-1]
    if last.kind != "navigation" or last.task is not None:
        raise _fail(
            f"{path}.lines[{len(lines) - 1}]", "the last line must be the navigation line home (task null)"
        )
    for i, ln in enumerate(lines[:-1]):
        if ln.kind == "navigation" and ln.task is None:
            raise _fail(f"{path}.lines[{i}].task", "only the last navigation line (home) may have task null")
    distance = _number(_get(d, "distance_m", path), f"{path}.distance_m", nonneg=True,
                       limit=MAX_PLAN_LENGTH_M)
    flight_time = _number(_get(d, "flight_time_s", path), f"{path}.flight_time_s", nonneg=True,
                          limit=MAX_PLAN_TIME_S)
    if "speed_m_s" in d:
        speed = _number(d["speed_m_s"], f"{path}.speed_m_s", positive=True, limit=MAX_PLAN_SPEED_M_S)
    elif distance > 0.0 and flight_time > 0.0:
        speed = distance / flight_time
    else:
        raise _fail(f"{path}.speed_m_s", "missing, and distance_m / flight_time_s cannot give it")
    if not MIN_SPEED_M_S <= speed <= MAX_PLAN_SPEED_M_S:
        raise _fail(f"{path}.speed_m_s", f"must be in [{MIN_SPEED_M_S:g}, {MAX_PLAN_SPEED_M_S:g}] m/s, got "
                                         f"{speed:g}")
    point_tasks = d.get("point_tasks", [])
    if not isinstance(point_tasks, list) or not all(isinstance(t, str) for t in point_tasks):
        raise _fail(f"{path}.point_tasks", f"must be a list of task ids, got {_show(point_tasks)}")
    line_tasks = {ln.task for ln in lines}
    for j, t in enumerate(point_tasks):
        if t not in line_tasks:
            raise _fail(f"{path}.point_tasks[{j}]", f"{t!r} has no line in the plan")
    try:
        vp = VehiclePlan(vehicle_id, tuple(lines), speed, frozenset(point_tasks), tuple(pitch))
    except PlanError as e:
        raise _fail(path, str(e)) from e
    tasks = _get(d, "tasks", path)
    if not isinstance(tasks, list) or list(vp.tasks) != tasks:
        raise _fail(f"{path}.tasks", f"{_show(tasks)} is not the lines' task order {_show(list(vp.tasks))}")
    if all("length_m" in ln for ln in raw_lines if isinstance(ln, Mapping)):
        if abs(vp.length_m - distance) > 1.0 + 1e-4 * distance:
            raise _fail(
                f"{path}.distance_m", f"{distance} is not the sum of the lines' length_m ({vp.length_m:.3f})"
            )
        if "speed_m_s" in d and abs(vp.flight_time_s - flight_time) > 0.1 + 1e-4 * flight_time:
            raise _fail(
                f"{path}.flight_time_s", f"{flight_time} is not distance / speed ({vp.flight_time_s:.3f})"
            )
    return vp


def plan_from_json(data: Any) -> Plan:
    """Read and validate a plan file's dict; :class:`PlanError` names the field path of the fault.

    Accepts the minimum of SCENARIO.md ("Plan (JSON)") and this module's extra fields (headings,
    ``length_m``, ``speed_m_s``, ``point_tasks``, ``metadata``); other unknown fields are ignored.
    Missing headings are taken from the line direction; a missing ``length_m`` from the path (or the
    chord); a missing ``speed_m_s`` is ``distance_m / flight_time_s``.
    """
    d = _mapping(data, "")
    version = _get(d, "version", "")
    if isinstance(version, bool) or not isinstance(version, int) or version != PLAN_VERSION:
        raise _fail("version", f"must be {PLAN_VERSION}, got {_show(version)}")
    scenario = _get(d, "scenario", "")
    if not isinstance(scenario, str):
        raise _fail("scenario", f"must be a string, got {_show(scenario)}")
    seed = _get(d, "seed", "")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise _fail("seed", f"must be an integer, got {_show(seed)}")
    makespan = _number(_get(d, "makespan_s", ""), "makespan_s", nonneg=True, limit=MAX_PLAN_TIME_S)
    lower_bound = _number(_get(d, "lower_bound_s", ""), "lower_bound_s", nonneg=True, limit=MAX_PLAN_TIME_S)
    metadata = d.get("metadata", {})
    if not isinstance(metadata, Mapping):
        raise _fail("metadata", f"must be an object, got {_show(metadata)}")
    raw_vehicles = _mapping(_get(d, "vehicles", ""), "vehicles")
    if len(raw_vehicles) > MAX_PLAN_VEHICLES:
        raise _fail("vehicles", f"has {len(raw_vehicles)} vehicles, more than the limit of "
                                f"{MAX_PLAN_VEHICLES}")
    vehicles = {}
    for vid, raw in raw_vehicles.items():
        vehicles[str(vid)] = vehicle_plan_from_json(str(vid), raw)
    return Plan(scenario, seed, vehicles, makespan, lower_bound, dict(metadata), version)
