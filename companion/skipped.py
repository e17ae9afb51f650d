"""Mapping lines a plan replacement passes over, and flying them again (pure).

A trajectory correction replaces the plan ahead by a safe sequence and the plan from a re-join
point further along (docs/safety.md). Whatever lay between the vehicle and the re-join point is not
flown: a whole area passed over, or the lines (or the stretch of a line) of one. Where that was for a
neighbour (a stretch of lines skipped to keep the separation) or a re-join far past a keep-out, the
ground is still there to map: :func:`skipped_lines` finds those lines and :func:`with_lines_before_home`
lays them again before the plan's way home, as a lost member's area is laid (docs/agent.md "Task
ledger and invariants").
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence

import numpy as np
from scipy.spatial import cKDTree

from common.errors import PlanError
from common.lines import Line
from common.plan import Progress, VehiclePlan, insert_lines_before_home
from common.safety import ObstacleSet
from common.types import Vehicle


def skipped_lines(
    before: VehiclePlan, before_at: Progress, plan: VehiclePlan, progress: Progress, half_width_m: float,
    min_skip_m: float, areas: Iterable[str], step_m: float = 10.0,
) -> dict[str, list[tuple[Line, float]]]:
    """Area -> ``(line, uncovered m)`` of each mapping line of ``areas`` ahead in ``before`` (at
    ``before_at``; the line being flown from the vehicle's point on it) of which at least ``min_skip_m``
    is left uncovered by ``plan`` (at ``progress``): its centre line, probed every ``step_m``, farther
    than ``half_width_m`` (horizontally) from every point of the path ``plan`` still flies (a re-join
    further along it, a detour beside it or a re-fly laid already covers it). The lines are
    ``before``'s, whole, in its order."""
    wanted = set(areas)
    k0 = before.normalise(before_at).line_index
    s_before = before.distance_m(before_at)
    s_now = plan.distance_m(plan.normalise(progress))
    n = max(2, math.ceil((plan.length_m - s_now) / step_m) + 1)
    path = cKDTree(plan.points_at(np.linspace(s_now, plan.length_m, n))[:, :2])
    cum = before.cumulative_m
    out: dict[str, list[tuple[Line, float]]] = defaultdict(list)
    for k in range(k0, len(before.lines)):
        ln = before.lines[k]
        a, b = max(float(cum[k]), s_before), float(cum[k + 1])
        if ln.kind != "mapping" or ln.task not in wanted or b - a < min_skip_m:
            continue
        m = max(1, math.ceil((b - a) / step_m))
        probes = before.points_at(a + (np.arange(m) + 0.5) * ((b - a) / m))[:, :2]
        d, _ = path.query(probes, distance_upper_bound=half_width_m)
        uncovered_m = float(np.count_nonzero(~(d <= half_width_m))) * (b - a) / m
        if uncovered_m >= min_skip_m:
            out[str(ln.task)].append((ln, uncovered_m))
    return dict(out)


def clear_lines(lines: Sequence[Line], obstacles: ObstacleSet, need_m: float, step_m: float) -> list[Line]:
    """The lines that keep ``need_m`` from every obstacle of ``obstacles`` along their whole length
    (sampled every ``step_m``): those a keep-out does not cut."""
    out = []
    for ln in lines:
        a, b = np.asarray(ln.start_m, dtype=float), np.asarray(ln.end_m, dtype=float)
        n = max(2, math.ceil(float(np.linalg.norm(b - a)) / step_m) + 1)
        pts = a[None, :] + np.linspace(0.0, 1.0, n)[:, None] * (b - a)[None, :]
        if not len(obstacles) or float(np.min(obstacles.clearance(pts))) >= need_m:
            out.append(ln)
    return out


def with_lines_before_home(
    plan: VehiclePlan, progress: Progress, vehicle: Vehicle, task: str, lines: Sequence[Line], step_m: float,
) -> tuple[VehiclePlan, Progress] | None:
    """``plan`` with the mapping ``lines`` flown before its way home
    (:func:`common.plan.insert_lines_before_home`; on the way home already, from the vehicle's pose on
    it), and the progress on it; None for no lines or lines that cannot be laid."""
    if not lines:
        return None
    try:
        new = insert_lines_before_home(plan, vehicle, lines, progress, task, step_m=step_m)
    except PlanError:
        return None
    return new, new.normalise(progress)


__all__ = ["clear_lines", "skipped_lines", "with_lines_before_home"]
