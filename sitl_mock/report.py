"""The run report of ``SCENARIO.md``, measured from what the vehicles flew (never assumed from the plan).

:func:`build_report` turns a :class:`~sitl_mock.fleetsim.SimResult` into the report ``dict``; the fields
of ``SCENARIO.md`` are all there, with these definitions (every threshold is a :class:`ReportParams`):

- **mission time** of a vehicle: from its departure from its start pose (t = 0, airborne there; or,
  for a vehicle that shares a launch site, the end of its launch wait) to landing back home (the end
  of a path that ends above home, or a ``ReturnHome``); a vehicle still flying at the end of the run
  counts until then and has ``"home": false``. ``makespan_s`` is when the last vehicle is back home
  (the largest mission time when nobody waits; launch waits included), ``mean_mission_time_s`` the
  mean of the mission times. With shared launch sites the report also has ``launch`` (``groups``:
  the vehicles of each site in departure order; ``wait_s``: each vehicle's wait on the ground) and
  ``launch_wait_s`` per vehicle; without, neither.
- **time accounting** (each ``dt`` interval of a vehicle's mission counted once, so the parts sum to
  the mission time): ``mapping_s`` is flying an area's mapping or maneuver lines (``maneuver_s`` is the
  part in maneuvers), ``close_in_s`` flying a close-in orbit, ``navigation_s`` everything else
  (navigation lines, setpoints of the trajectory correction, return, loitering; ``loiter_s`` is that
  last part). ``distance_m`` is the 3D length of the flown track; ``tasks`` the areas and key targets
  whose mapping / maneuver / orbit lines the vehicle flew, in the order it started them.
- **coverage** of an area: the fraction of its mappable part (the polygon less the ground footprints
  of obstacles: discs of their radius) inside the swath (the vehicle's ``swath_width``, flat ends,
  :func:`common.coverage.coverage_fraction`) swept along the flown track while the sensor is on: while
  flying a mapping line, or anywhere inside the polygon within ``altitude_tolerance_m`` of the area's
  altitude; only vehicles carrying one of the area's sensors count. ``by``: the vehicle whose
  mapping-line swath covers most of the area; ``mapped_by`` (extra): every vehicle whose own
  mapping-line swath covers at least ``mapped_by_fraction`` of it; more than one is a conflict.
  ``reachable`` / ``fleet_reachable`` (extras): how much of the mappable part the vehicle ``by``, or
  the best of the vehicles able to map the area, could map at all while keeping its ``R^s`` at the
  area's altitude (:func:`common.coverage.reachable_fraction`): coverage under ``reachable`` was the
  flight's choice, under ``fleet_reachable`` only with another airframe.
- **close-in measurement** of a key target ``D`` by vehicle ``i`` (which must carry one of ``D``'s
  sensors): a contiguous stretch of the track, at least ``survey_time - max(dt, 5 %)`` long, on the
  orbit ``i`` flies around ``D`` (radius ``max(survey_radius, turn radius)``, as
  ``common.plan.orbit_radius_m``): horizontal distance to ``D`` within ``orbit_tolerance`` of that
  radius (``max(15 %, 10 m)``) and course within 30 degrees of the tangent; or, failing that (a safe
  orbit moved or resized to keep ``R^s`` from an obstacle, ``common.orbits``), as long a stretch flown on
  a close-in orbit line of ``D`` (the log's activity and task) with ``D`` within ``i``'s sensing range
  ``R^p`` (3D) at every sample. ``measured_at_s`` is when
  that stretch starts (the paper's "starts the close-in measurement"); ``measured_until_s`` (extra)
  when it ends. ``found_by`` / ``found_at_s``: the first vehicle whose sensor had ``D`` within ``R^p``.
  ``conflicts`` = key targets measured by more than one vehicle + areas mapped by more than one.
- **safety**, over samples while airborne: ``min_obstacle_clearance_m`` (distance to an obstacle's
  surface; ``null`` without obstacles), ``min_separation_m`` (``null`` for one vehicle),
  ``safety_violations``: episodes (maximal runs of samples) of a vehicle closer than its ``R^s`` to an
  obstacle's surface or to a no-fly zone (inside it: distance 0), or of a pair closer than the larger
  of their ``R^s``; each is listed in ``safety_episodes`` (extra; ``other`` the obstacle, zone or
  vehicle id).

:func:`write_report` writes it as strict JSON (no NaN / Infinity: non-finite numbers become strings).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon as ShapelyPolygon

from common.coverage import (
    CoverageRaster,
    Disc,
    Hole,
    coverage_grid,
    coverage_raster,
    default_resolution_m,
    in_polygon,
    keep_out_radius_m,
    paint_swath,
    reach_mask,
    reachable_fractions,
)
from common.fileio import write_atomic
from common.gaps import GAP_MIN_AREA_M2, MAPPED_SHARE_OF_REACHABLE, REASONS, gap_entry, gap_polygons
from common.plan import orbit_radius_m
from common.scenario import polygon_area_m2
from common.types import Area, Scenario
from sitl_mock.fleetsim import SimResult, clearance_matrix
from sitl_mock.sim_flight import CLOSE_IN, HOME, LOITER, MANEUVER, MAP, NAV, ON_GROUND, RETURN, SETPOINT

REPORT_VERSION = 1
REPORT_FIELDS = (
    "version",
    "scenario",
    "planner",
    "seed",
    "sim_time_s",
    "wall_time_s",
    "makespan_s",
    "mean_mission_time_s",
    "vehicles",
    "areas",
    "key_targets",
    "conflicts",
    "unmeasured_key_targets",
    "min_obstacle_clearance_m",
    "min_separation_m",
    "safety_violations",
    "messages",
    "events",
)
"""The fields SCENARIO.md names (a report carries more)."""
VEHICLE_FIELDS = ("mission_time_s", "distance_m", "navigation_s", "mapping_s", "close_in_s", "tasks")

BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class ReportParams:
    altitude_tolerance_m: float = 15.0
    mapped_by_fraction: float = 0.2
    orbit_tolerance_frac: float = 0.15
    orbit_tolerance_min_m: float = 10.0
    orbit_course_tolerance_deg: float = 30.0
    survey_time_slack_frac: float = 0.05
    coverage_resolution_m: float | None = None
    gap_min_area_m2: float = GAP_MIN_AREA_M2
    gap_simplify_m: float | None = None  # None: common.gaps.GAP_SIMPLIFY_CELLS raster cells


# ---- helpers ---------------------------------------------------------------------------------------
def _runs(mask: BoolArray) -> list[tuple[int, int]]:
    """Maximal runs of True as ``(first, last)`` inclusive indices."""
    if not mask.any():
        return []
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def _r(x: float | None, nd: int = 3) -> float | None:
    return None if x is None else round(float(x), nd)


def jsonable(x: Any) -> Any:
    """Plain JSON values: tuples and sets to lists, numpy to Python, dataclasses to dicts, non-finite
    floats to the strings ``"inf"`` / ``"-inf"`` / ``"nan"``."""
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, set | frozenset):
        return sorted(jsonable(v) for v in x)
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return jsonable(dataclasses.asdict(x))
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.generic):
        return jsonable(x.item())
    if isinstance(x, float):
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return x
    if x is None or isinstance(x, bool | int | str):
        return x
    return str(x)


class _Measure:
    """Per-interval views of the flight log: interval ``k`` (``1..T-1``) goes from row ``k-1`` to ``k``."""

    def __init__(self, res: SimResult) -> None:
        log = res.log
        self.res = res
        self.sc = res.scenario
        self.dt = res.params.dt_s
        self.pos = log.pos_m
        T, n = log.activity.shape
        self.T, self.n = T, n
        act = log.activity.astype(np.int16)
        # the interval that lands a vehicle carries the activity it was flying, not HOME
        prev = np.vstack([act[:1], act[:-1]])
        landing = (act == HOME) & (prev != HOME)
        self.act = np.where(landing, prev, act)  # rows: activity of the interval ending there
        self.landed = np.isin(act, ON_GROUND)  # at this row the vehicle is on the ground
        self.task = log.task
        self.end_row = np.full(n, T - 1)
        self.start_row = np.zeros(n, dtype=int)  # the row it is at its start pose (after a launch wait)
        for i, vid in enumerate(log.vehicle_ids):
            h = res.home_at_s.get(vid)
            if h is not None:
                self.end_row[i] = min(T - 1, round(h / self.dt))
            d = res.departed_at_s.get(vid, None if res.launch else 0.0)  # None: still waiting at the end
            self.start_row[i] = T - 1 if d is None else min(T - 1, round(d / self.dt))
        # flying[k, i]: interval k counts in vehicle i's mission
        rows = np.arange(T)[:, None]
        self.flying = (rows >= self.start_row[None, :] + 1) & (rows <= self.end_row[None, :])
        mid = 0.5 * (self.pos[1:] + self.pos[:-1])
        self.mid = np.vstack([self.pos[:1], mid])  # row k: midpoint of interval k
        self.areas = {a.id: a for a in self.sc.areas}
        self.holes = [Disc((ob.center_m[0], ob.center_m[1]), ob.radius_m) for ob in self.sc.obstacles]

    def mask(self, area: Area) -> list[Hole]:
        """What of ``area`` is not to be mapped: the obstacles' footprints and the area's holes."""
        return [*self.holes, *(np.asarray(h, dtype=float) for h in area.holes_m)]

    # ---- coverage ---------------------------------------------------------------------------------
    def sensor_on(self, area: Area, i: int, params: ReportParams, mapping_only: bool) -> BoolArray:
        v = self.sc.vehicles[i]
        if not area.mappable_by(v):
            return np.zeros(self.T, dtype=bool)
        on = self.flying[:, i] & (self.act[:, i] == MAP)
        if not mapping_only:
            m = self.mid[:, i]
            inside = in_polygon(m[:, 0], m[:, 1], area.polygon_m)
            at_alt = np.abs(m[:, 2] - area.altitude_m) <= params.altitude_tolerance_m
            on |= self.flying[:, i] & inside & at_alt
        return on

    def tracks(
        self, area: Area, i: int, on: BoolArray, upto_row: int | None = None
    ) -> list[NDArray[np.float64]]:
        """Polylines (rows ``first-1 .. last``) of the runs of ``on`` that come near ``area``."""
        poly = np.asarray(area.polygon_m, dtype=float)
        w = self.sc.vehicles[i].swath_width_m
        lo, hi = poly.min(axis=0) - w, poly.max(axis=0) + w
        out = []
        for a, b in _runs(on):
            if upto_row is not None:
                if a > upto_row:
                    continue
                b = min(b, upto_row)
            xy = self.pos[a - 1 : b + 1, i, :2]
            if np.any(np.all((xy >= lo) & (xy <= hi), axis=1)):
                out.append(xy)
        return out

    def photos(self, area: Area, i: int) -> tuple[int, float, list[dict[str, Any]]] | None:
        """``(images, GSD in cm/px, shots)`` of camera vehicle ``i`` over ``area``: one photo at the
        start of each run mapping the area (the log's activity and task) and one per trigger distance
        along it, as the mission's ``DO_SET_CAM_TRIGG_DIST`` has the autopilot take them; the GSD at the
        median altitude flown on those runs; each shot's ENU position and time, interpolated on the flown
        track. None without a camera or such a run."""
        v = self.sc.vehicles[i]
        names = self.res.log.task_names
        if v.camera is None or area.id not in names:
            return None
        on = self.flying[:, i] & (self.act[:, i] == MAP) & (self.task[:, i] == names.index(area.id))
        images, alts = 0, []
        shots: list[dict[str, Any]] = []
        for a, b in _runs(on):
            seg = self.pos[a - 1 : b + 1, i]
            step = np.linalg.norm(np.diff(seg[:, :2], axis=0), axis=1)
            length = float(np.sum(step))
            alt = max(float(np.median(seg[:, 2])), 1.0)
            k = v.camera.images_per_line(length, alt, v.front_overlap)
            images += k
            alts.append(seg[:, 2])
            along = np.concatenate([[0.0], np.cumsum(step)])
            at = np.minimum(np.arange(k) * v.camera.trigger_distance_m(alt, v.front_overlap), length)
            xyz = np.column_stack([np.interp(at, along, seg[:, c]) for c in range(3)])
            t_s = np.interp(at, along, (np.arange(a - 1, b + 1) * self.dt))
            shots.extend({"vehicle": self.sc.vehicles[i].id, "area": area.id, "t_s": round(float(t), 2),
                          "position": [round(float(c), 2) for c in q]} for q, t in zip(xyz, t_s, strict=True))
        if not alts:
            return None
        return images, v.camera.gsd_cm_px(max(float(np.median(np.concatenate(alts))), 1.0)), shots

    def coverage(
        self,
        area: Area,
        vehicles: Sequence[int],
        params: ReportParams,
        *,
        mapping_only: bool,
        upto_row: int | None = None,
    ) -> float:
        raster = self.coverage_raster(area, vehicles, params, mapping_only=mapping_only, upto_row=upto_row)
        return raster.fraction

    def coverage_raster(
        self,
        area: Area,
        vehicles: Sequence[int],
        params: ReportParams,
        *,
        mapping_only: bool,
        upto_row: int | None = None,
        resolution_m: float | None = None,
    ) -> CoverageRaster:
        """The cells of ``area`` the swaths of ``vehicles`` covered (``resolution_m``: force the grid,
        else ``params.coverage_resolution_m`` or the default of the swaths)."""
        parts: list[tuple[float, list[NDArray[np.float64]]]] = []
        for i in vehicles:
            tr = self.tracks(area, i, self.sensor_on(area, i, params, mapping_only), upto_row)
            if tr:
                parts.append((self.sc.vehicles[i].swath_width_m, tr))
        res = resolution_m or params.coverage_resolution_m
        if not parts:
            # nothing covered (1.0 when obstacles leave nothing to map)
            return coverage_grid(area.polygon_m, res or default_resolution_m(area.polygon_m, 100.0),
                                 mask=self.mask(area))
        widths = {w for w, _ in parts}
        if len(widths) == 1:
            return coverage_raster(
                area.polygon_m,
                [t for _, ts in parts for t in ts],
                widths.pop(),
                mask=self.mask(area),
                resolution_m=res,
            )
        return self._union_raster(area, parts, res)

    def planned_mask(self, area: Area, raster: CoverageRaster) -> BoolArray:
        """Cells of ``raster`` under the mapping lines of ``area`` in any vehicle's pre-plan or final
        plan (each painted with its vehicle's swath)."""
        grid = CoverageRaster(raster.x0_m, raster.y0_m, raster.resolution_m, raster.mappable,
                              np.zeros(raster.shape, dtype=bool))
        for v in self.sc.vehicles:
            plans = [self.res.plan.vehicles.get(v.id), self.res.final_plans.get(v.id)]
            segs = [np.array([ln.start_m[:2], ln.end_m[:2]], dtype=float) for vp in plans if vp is not None
                    for ln in vp.lines if ln.kind == "mapping" and ln.task == area.id]
            if segs:
                paint_swath(grid, segs, v.swath_width_m)
        return grid.covered

    def gaps(self, area: Area, raster: CoverageRaster, params: ReportParams, *, mapped: bool,
             abandoned: bool) -> list[dict[str, Any]]:
        """The unmapped cells of ``raster`` as report gaps (``common.gaps``), each cell's reason in
        ``REASONS`` order: outside every capable vehicle's reach round obstacles -> ``keep_out``; the
        area's task abandoned -> ``abandoned``; nobody mapped the area -> ``unflown``; under a planned
        mapping line of the area -> ``skipped_line``; else ``unflown``."""
        unmapped = raster.unmapped
        if not unmapped.any():
            return []
        gx, gy = raster.centres()
        reach = np.zeros(raster.shape, dtype=bool)
        for v in self.sc.vehicles:
            if area.mappable_by(v):
                reach |= reach_mask(gx, gy, area, v, self.sc.obstacles)
        label = np.full(raster.shape, -1, dtype=np.int8)
        label[unmapped & ~reach] = REASONS.index("keep_out")
        rest = unmapped & reach
        if abandoned:
            label[rest] = REASONS.index("abandoned")
        elif not mapped:
            label[rest] = REASONS.index("unflown")
        elif rest.any():
            under = self.planned_mask(area, raster)
            label[rest & under] = REASONS.index("skipped_line")
            label[rest & ~under] = REASONS.index("unflown")
        out: list[dict[str, Any]] = []
        outline = ShapelyPolygon(area.polygon_m, area.holes_m)
        for code, reason in enumerate(REASONS):
            cells = label == code
            if cells.any():
                out.extend(gap_entry(poly, reason) for poly in gap_polygons(
                    cells, raster.x0_m, raster.y0_m, raster.resolution_m,
                    min_area_m2=params.gap_min_area_m2, simplify_m=params.gap_simplify_m, clip=outline))
        return out

    def _union_coverage(
        self, area: Area, parts: list[tuple[float, list[NDArray[np.float64]]]], params: ReportParams
    ) -> float:
        return self._union_raster(area, parts, params.coverage_resolution_m).fraction

    def _union_raster(
        self, area: Area, parts: list[tuple[float, list[NDArray[np.float64]]]], resolution_m: float | None
    ) -> CoverageRaster:
        """Coverage by swaths of different widths, each painted on one shared grid."""
        poly = np.asarray(area.polygon_m, dtype=float)
        span = poly.max(axis=0) - poly.min(axis=0)
        min_w = min(w for w, _ in parts)
        res = resolution_m or min(min_w / 20.0, math.sqrt(float(span[0] * span[1])) / 100.0)
        raster = coverage_grid(poly, res, mask=self.mask(area))
        if raster.mappable.any():
            for w, tracks in parts:
                paint_swath(raster, tracks, w)
        return raster


def _orbit_runs(m: _Measure, i: int, target: Any, params: ReportParams) -> list[tuple[int, int]]:
    """Stretches of vehicle ``i``'s track that measure ``target``: on its nominal orbit, or else (a safe
    orbit moved off an obstacle, common.orbits) on a close-in orbit of it with the target in sensing
    range the whole time; each at least the survey time (less the slack) long."""
    runs = _nominal_orbit_runs(m, i, target, params)
    return runs or _sensed_orbit_runs(m, i, target, params)


def _need_s(m: _Measure, target: Any, params: ReportParams) -> float:
    return float(target.survey_time_s - max(m.dt, params.survey_time_slack_frac * target.survey_time_s))


def _sensed_orbit_runs(m: _Measure, i: int, target: Any, params: ReportParams) -> list[tuple[int, int]]:
    """Stretches flown on a close-in orbit line of ``target`` (the log's activity and task) with the
    target within the vehicle's ``R^p`` (3D) at both ends of every interval."""
    names = m.res.log.task_names
    if target.id not in names:
        return []
    code = names.index(target.id)
    v = m.sc.vehicles[i]
    d = np.linalg.norm(m.pos[:, i] - np.asarray(target.position_m, dtype=float), axis=1)
    near = d <= v.sensing_range_m
    on = (m.act[:, i] == CLOSE_IN) & (m.task[:, i] == code) & m.flying[:, i]
    on[1:] &= near[1:] & near[:-1]
    on[0] = False
    need = _need_s(m, target, params)
    return [(a, b) for a, b in _runs(on) if (b - a + 1) * m.dt >= need]


def _nominal_orbit_runs(m: _Measure, i: int, target: Any, params: ReportParams) -> list[tuple[int, int]]:
    v = m.sc.vehicles[i]
    radius = orbit_radius_m(v, target.survey_radius_m)
    tol = max(params.orbit_tolerance_frac * radius, params.orbit_tolerance_min_m)
    p = m.pos[:, i]
    d = p[1:, :2] - p[:-1, :2]  # interval k = rows k-1 -> k
    mid = 0.5 * (p[1:, :2] + p[:-1, :2])
    rel = mid - np.asarray(target.position_m[:2], dtype=float)
    r = np.hypot(rel[:, 0], rel[:, 1])
    step = np.hypot(d[:, 0], d[:, 1])
    cos_radial = np.abs(np.einsum("ij,ij->i", d, rel)) / np.maximum(step * r, 1e-9)
    on = (np.abs(r - radius) <= tol) & (
        cos_radial <= math.sin(math.radians(params.orbit_course_tolerance_deg))
    )
    on &= step > 0
    on = np.concatenate([[False], on]) & m.flying[:, i]
    need = _need_s(m, target, params)
    return [(a, b) for a, b in _runs(on) if (b - a + 1) * m.dt >= need]


def _episodes(
    viol: BoolArray, t: NDArray[np.float64], dist: NDArray[np.float64]
) -> list[tuple[float, float, float]]:
    return [(float(t[a]), float(t[b]), float(dist[a : b + 1].min())) for a, b in _runs(viol)]


# ---- the task ledger -------------------------------------------------------------------------------
LEDGER_TERMINAL = {
    "area": ("mapped", "abandoned"),
    "key_target": ("measured", "unmeasurable", "unfound"),
    "ring": ("surveyed", "abandoned"),
}
"""Each task kind's terminal states; a task in none of them at the end is ``dropped``."""
_FINISH_TOLERANCE_M = 10.0  # companion.agent.AgentParams.finish_tolerance_m
# An area whose flyer stopped before its plan's end (out of endurance, recalled) is still ``mapped`` when the
# flown swaths cover MAPPED_SHARE_OF_REACHABLE (common.gaps) of the ground the fleet can reach.
LEDGER_STATES = ("mapped", "measured", "surveyed", "abandoned", "unmeasurable", "unfound", "dropped")
# which reason names a key target's (or ring's) failure when the capable vehicles gave several
_REASON_RANK = ("obstructed", "keep_out", "beyond_endurance", "watchdog", "plan_error", "recalled",
                "vehicle_lost", "deadline", "skipped_line")


def _pick_reason(reasons: Sequence[str]) -> str:
    """The reason of ``reasons`` (one per capable vehicle) that names the task's failure: the first of
    ``_REASON_RANK`` among them, else the most common."""
    for r in _REASON_RANK:
        if r in reasons:
            return r
    counts: dict[str, int] = {}
    for r in reasons:
        counts[r] = counts.get(r, 0) + 1
    return max(sorted(counts), key=lambda r: counts[r])


_AREA_LIFECYCLE = ("area_abandoned", "won", "lost", "released", "handed_over", "mapped_area")


def _owners(evs: Sequence[Mapping[str, Any]], start: Sequence[str] = (), *,
            single: bool = False) -> list[dict[str, Any]]:
    """Who held a task when: ``start`` (the pre-plan's owners) from 0, then an interval per ``won``,
    closed by the holder's ``lost``, ``released``, ``unmeasurable``, ``handed_over`` or completion
    (``to_s`` null: held to the end). ``single`` (areas): a ``won`` also closes every other holder's
    interval (an area taken over from a lost vehicle, which says nothing more)."""
    out: list[dict[str, Any]] = [{"vehicle": v, "from_s": 0.0, "to_s": None} for v in start]
    open_: dict[str, dict[str, Any]] = {o["vehicle"]: o for o in out}
    for e in evs:
        v, kind, t = e["vehicle"], e["kind"], _r(float(e["t"]))
        if kind == "won" and v not in open_:
            if single:
                for other in list(open_):
                    open_.pop(other)["to_s"] = t
            o = {"vehicle": v, "from_s": t, "to_s": None}
            out.append(o)
            open_[v] = o
        elif kind in ("lost", "released", "unmeasurable", "measured_key_target", "surveyed_ring",
                      "area_abandoned", "handed_over", "mapped_area") and v in open_:
            open_.pop(v)["to_s"] = t
    return out


def _covered(entry: Mapping[str, Any] | None) -> bool:
    """The report's area entry says its flown swaths cover ``MAPPED_SHARE_OF_REACHABLE`` of its
    fleet-reachable ground."""
    if not entry:
        return False
    cov, reach = entry.get("coverage"), entry.get("fleet_reachable", 1.0)
    if not isinstance(cov, (int, float)) or not isinstance(reach, (int, float)) or reach <= 0.0:
        return False
    return float(cov) >= MAPPED_SHARE_OF_REACHABLE * float(reach)


def build_ledger(
    sc: Scenario, preplan_tasks: Mapping[str, Sequence[str]], events: Sequence[Mapping[str, Any]],
    areas: Mapping[str, Any], key_targets: Mapping[str, Any], flown: Mapping[str, Sequence[str]],
) -> dict[str, Any]:
    """The task ledger (docs/simulator.md): every pre-planned area, key target and ring survey with
    its final state, its owners over time and the reason it was not done.

    ``preplan_tasks``: vehicle -> the task ids of its pre-plan; ``areas`` / ``key_targets``: the
    report's entries (what was measured); ``flown``: vehicle -> the tasks whose lines it flew.

    - area: ``abandoned`` (the first ``area_abandoned`` event's reason) or ``mapped`` (its lines were
      flown by a vehicle whose agent finished its plan, or by one that stopped early after its swaths
      covered ``MAPPED_SHARE_OF_REACHABLE`` of the area's fleet-reachable ground); if neither,
      ``dropped`` (as in a run stopped by its time cap before the plan's end); an area no vehicle can
      map is ``abandoned`` ``no_capable_vehicle``.
    - key target: ``unfound`` (nobody sensed it), ``measured`` (the report's ``measured_by``), else
      ``unmeasurable`` with the reason the capable vehicles gave (each one's last ``released`` or
      ``unable`` reason: ``_REASON_RANK`` picks among them); ``out_of_radio_reach`` if a capable vehicle
      never valued it (never heard of it); ``no_capable_vehicle`` if no vehicle has its sensors; an
      agent's ``unmeasurable`` reason if the vehicles gave none; ``plan_error`` if an agent logged it
      measured and the flight was no measurement; ``dropped`` if nothing explains it.
    - ring (found by an agent, ``found_ring``): ``surveyed`` or ``abandoned`` with the reason its
      vehicles gave (as a key target's; ``deadline``: it would have made the mission longer).
    """
    by_task: dict[str, list[Mapping[str, Any]]] = {}
    for e in events:
        if e.get("source") == "sim" or not isinstance(e.get("id"), str):
            continue
        by_task.setdefault(e["id"], []).append(e)
    # vehicles whose agent flew its plan to the end (not recalled, not out of endurance, not landed early)
    finished = {e["vehicle"] for e in events if e.get("kind") == "finished" and e.get("source") != "sim"
                and "reason" not in e and float(e.get("remaining_m") or 0.0) <= 2.0 * _FINISH_TOLERANCE_M}
    failed = {e["vehicle"] for e in events if e.get("kind") == "vehicle_failed"}  # comap-sim --fail
    tasks: dict[str, dict[str, Any]] = {}

    def failure(tid: str, capable: Sequence[str]) -> str | None:
        evs = by_task.get(tid, [])
        per: dict[str, str] = {}
        heard: set[str] = set()
        released: dict[str, str] = {}
        for e in evs:
            heard.add(e["vehicle"])
            why = e.get("reason")
            if isinstance(why, str) and e["kind"] == "unable":
                per[e["vehicle"]] = why
            elif isinstance(why, str) and e["kind"] == "released":
                released[e["vehicle"]] = why
        per.update(released)  # what a vehicle gave the task back for says more than a bid
        if not capable:
            return "no_capable_vehicle"
        if failed and not set(capable) - failed:
            return "vehicle_lost"  # every vehicle able to fly it was lost (comap-sim --fail)
        capable = [v for v in capable if v not in failed]
        if any(v not in heard for v in capable):
            return "out_of_radio_reach"
        reasons = [per[v] for v in capable if v in per]
        if reasons:
            return _pick_reason(reasons)
        said = [e["reason"] for e in evs if e["kind"] == "unmeasurable" and isinstance(e.get("reason"), str)]
        return said[0] if said else None

    for area in sc.areas:
        owners = sorted(v for v, ts in preplan_tasks.items() if area.id in ts)
        evs = by_task.get(area.id, [])
        gone = [e for e in evs if e["kind"] == "area_abandoned"]
        flown_by = sorted(v for v, ts in flown.items() if area.id in ts)
        state, reason = "dropped", None
        if not any(area.mappable_by(v) for v in sc.vehicles):
            state, reason = "abandoned", "no_capable_vehicle"
        elif gone:
            state, reason = "abandoned", str(gone[0].get("reason"))
        elif flown_by and (set(flown_by) & finished or _covered(areas.get(area.id))):
            state = "mapped"
        elif set(owners) & failed:
            state, reason = "abandoned", "vehicle_lost"  # its vehicle was lost and nobody flew the rest
        lifecycle = [e for e in evs if e["kind"] in _AREA_LIFECYCLE]
        tasks[area.id] = {
            "kind": "area", "state": state, "reason": reason,
            "owners": _owners(lifecycle, owners, single=True),
            "coverage": areas.get(area.id, {}).get("coverage"), "flown_by": flown_by,
        }

    for kt in sc.key_targets:
        entry = key_targets.get(kt.id, {})
        evs = by_task.get(kt.id, [])
        capable = [v.id for v in sc.vehicles if kt.sensors & v.sensors]
        if entry.get("measured_by") is not None:
            state, reason = "measured", None
        elif entry.get("found_by") is None:
            state, reason = "unfound", None
        elif any(e["kind"] == "measured_key_target" for e in evs):
            # an agent flew what its plan called the orbit, and the flight was no measurement
            state, reason = "unmeasurable", "plan_error"
        else:
            reason = failure(kt.id, capable)
            state = "dropped" if reason is None else "unmeasurable"
        tasks[kt.id] = {
            "kind": "key_target", "state": state, "reason": reason, "owners": _owners(evs),
            "found_by": entry.get("found_by"), "measured_by": entry.get("measured_by"),
        }

    rings = sorted({str(e["id"]) for e in events if e.get("kind") == "found_ring"})
    vehicles = {v.id: v for v in sc.vehicles}
    area_of = {a.id: a for a in sc.areas}
    for tid in rings:
        evs = by_task.get(tid, [])
        found = next(e for e in evs if e["kind"] == "found_ring")
        ring_area = area_of.get(str(found.get("area")))
        capable = [v for v in vehicles if ring_area is None or ring_area.mappable_by(vehicles[v])]
        done = [e for e in evs if e["kind"] == "surveyed_ring"]
        if done:
            state, reason = "surveyed", None
        else:
            # a vehicle that never heard of an optional task was never needed: only who valued it counts
            heard = {e["vehicle"] for e in evs}
            reason = failure(tid, [v for v in capable if v in heard])
            state = "dropped" if reason is None else "abandoned"
        tasks[tid] = {"kind": "ring", "state": state, "reason": reason, "owners": _owners(evs),
                      "area": found.get("area")}

    counts = dict.fromkeys(LEDGER_STATES, 0)
    for t in tasks.values():
        counts[t["state"]] += 1
    return {"tasks": tasks, "counts": counts}


# ---- the report ------------------------------------------------------------------------------------
def build_report(res: SimResult, params: ReportParams | None = None) -> dict[str, Any]:
    """The run report of ``SCENARIO.md`` (plus extra fields) for a finished simulated run."""
    p = params or ReportParams()
    m = _Measure(res)
    sc: Scenario = res.scenario
    log = res.log
    ids = log.vehicle_ids
    dt = m.dt
    names = log.task_names

    vehicles: dict[str, Any] = {}
    mission: list[float] = []
    back: list[float] = []  # when each is back home (fleet clock)
    for i, vid in enumerate(ids):
        fl = m.flying[:, i]
        a = m.act[:, i]

        def secs(*codes: int, _fl: BoolArray = fl, _a: NDArray[np.int16] = a) -> float:
            return float(np.count_nonzero(_fl & np.isin(_a, codes))) * dt

        seg = np.linalg.norm(np.diff(m.pos[:, i], axis=0), axis=1)
        dist = float(seg[fl[1:]].sum())
        work = fl & np.isin(a, (MAP, MANEUVER, CLOSE_IN)) & (log.task[:, i] >= 0)
        tasks: list[str] = []
        for code in log.task[work, i]:
            nm = names[int(code)]
            if nm not in tasks:
                tasks.append(nm)
        home = res.home_at_s.get(vid)
        mt = float(m.end_row[i] - min(m.start_row[i], m.end_row[i])) * dt
        mission.append(mt)
        back.append(float(m.end_row[i]) * dt)
        vehicles[vid] = {
            "mission_time_s": _r(mt),
            "distance_m": _r(dist, 1),
            "navigation_s": _r(secs(NAV, SETPOINT, RETURN, LOITER)),
            "mapping_s": _r(secs(MAP, MANEUVER)),
            "close_in_s": _r(secs(CLOSE_IN)),
            "tasks": tasks,
            "maneuver_s": _r(secs(MANEUVER)),
            "loiter_s": _r(secs(LOITER)),
            "home": home is not None,
        }
        if res.launch:
            vehicles[vid]["launch_wait_s"] = _r(float(m.start_row[i]) * dt)

    # areas
    areas: dict[str, Any] = {}
    conflicts = 0
    all_i = range(len(ids))
    photos: list[dict[str, Any]] = []
    rasters: dict[str, CoverageRaster] = {}
    for area in sc.areas:
        rasters[area.id] = m.coverage_raster(area, all_i, p, mapping_only=False)
        cov = rasters[area.id].fraction
        contrib = {
            ids[i]: m.coverage(area, [i], p, mapping_only=True)
            for i in all_i
            if area.mappable_by(sc.vehicles[i]) and m.sensor_on(area, i, p, True).any()
        }
        contrib = {k: v for k, v in contrib.items() if v > 0.0}
        by = max(contrib, key=lambda k: contrib[k]) if contrib else None
        mapped_by = sorted(k for k, v in contrib.items() if v >= p.mapped_by_fraction)
        overlap = 0.0
        if len(mapped_by) > 1:
            # the share mapped twice: a hand-over (one vehicle took over the lines another left) maps
            # each strip once; a conflict maps the same ground twice
            union = m.coverage(area, [ids.index(k) for k in mapped_by], p, mapping_only=True)
            overlap = max(0.0, sum(contrib[k] for k in mapped_by) - union)
            if overlap >= p.mapped_by_fraction:
                conflicts += 1
        bounds = reachable_fractions(area, sc.vehicles, sc.obstacles)
        areas[area.id] = {
            "by": by,
            "coverage": round(cov, 4),
            "mapped_by": mapped_by,
            "contribution": {k: round(v, 4) for k, v in contrib.items()},
            **({"overlap": round(overlap, 4)} if len(mapped_by) > 1 else {}),
            # upper bounds while keeping R^s: for the vehicle that mapped the area, and for the best
            # airframe able to (common.coverage.reachable_fraction)
            "reachable": None if by is None else round(bounds[by], 4),
            "fleet_reachable": round(max(bounds.values(), default=1.0), 4),
        }
        shots = {ids[i]: s for i in all_i if (s := m.photos(area, i)) is not None}
        if shots:  # camera airframes: photos taken and the ground sample distance achieved, per vehicle
            areas[area.id]["images"] = {k: n for k, (n, _, _) in shots.items()}
            areas[area.id]["gsd_cm_px"] = {k: round(g, 3) for k, (_, g, _) in shots.items()}
            photos.extend(q for _, _, qs in shots.values() for q in qs)

    # key targets
    key_targets: dict[str, Any] = {}
    unmeasured = 0
    for kt in sc.key_targets:
        seen = res.first_seen.get(kt.id, [])
        first = min(seen, key=lambda s: s[0]) if seen else None
        measured: list[tuple[float, float, str]] = []
        for i, v in enumerate(sc.vehicles):
            if not (kt.sensors & v.sensors):
                continue
            runs = _orbit_runs(m, i, kt, p)
            if runs:
                r0, r1 = runs[0]
                measured.append((float(log.t_s[r0 - 1]), float(log.t_s[r1]), v.id))
        measured.sort()
        if not measured:
            unmeasured += 1
        elif len(measured) > 1:
            conflicts += 1
        key_targets[kt.id] = {
            "found_by": first[1] if first else None,
            "found_at_s": _r(first[0]) if first else None,
            "measured_by": measured[0][2] if measured else None,
            "measured_at_s": _r(measured[0][0]) if measured else None,
            "measured_until_s": _r(measured[0][1]) if measured else None,
            "measured_by_all": [x[2] for x in measured],
        }

    # safety: samples while airborne
    air = ~m.landed  # (T, n)
    t = log.t_s
    episodes: list[dict[str, Any]] = []
    min_clear: float | None = None
    if sc.obstacles:
        c = clearance_matrix(m.pos, sc.obstacles)  # (T, n, O)
        cm = np.where(air[:, :, None], c, np.inf)
        min_clear = float(cm.min()) if np.isfinite(cm).any() else None
        for i, v in enumerate(sc.vehicles):
            for o, ob in enumerate(sc.obstacles):
                for ta, tb, dmin in _episodes(cm[:, i, o] < v.safety_radius_m, t, cm[:, i, o]):
                    episodes.append(
                        {
                            "t_start_s": ta,
                            "t_end_s": tb,
                            "vehicle": v.id,
                            "other": ob.id,
                            "min_distance_m": round(dmin, 2),
                            "limit_m": v.safety_radius_m,
                        }
                    )
    # no-fly zones: a vehicle closer than its R^s to a zone (or inside it) is an episode, as for an obstacle
    for zone in sc.no_fly:
        poly = shapely.Polygon(zone.polygon_m, zone.holes_m)
        for i, v in enumerate(sc.vehicles):
            d_nf = np.where(air[:, i], shapely.distance(poly, shapely.points(m.pos[:, i, :2])), np.inf)
            for ta, tb, dmin in _episodes(d_nf < v.safety_radius_m, t, d_nf):
                episodes.append({"t_start_s": ta, "t_end_s": tb, "vehicle": v.id, "other": zone.id,
                                 "min_distance_m": round(dmin, 2), "limit_m": v.safety_radius_m})
    min_sep: float | None = None
    n = len(ids)
    if n > 1:
        for i in range(n):
            for j in range(i + 1, n):
                both = air[:, i] & air[:, j]
                d = np.where(both, np.linalg.norm(m.pos[:, i] - m.pos[:, j], axis=1), np.inf)
                if np.isfinite(d).any():
                    dm = float(d.min())
                    min_sep = dm if min_sep is None else min(min_sep, dm)
                lim = max(sc.vehicles[i].safety_radius_m, sc.vehicles[j].safety_radius_m)
                for ta, tb, dmin in _episodes(d < lim, t, d):
                    episodes.append(
                        {
                            "t_start_s": ta,
                            "t_end_s": tb,
                            "vehicle": ids[i],
                            "other": ids[j],
                            "min_distance_m": round(dmin, 2),
                            "limit_m": lim,
                        }
                    )
    episodes.sort(key=lambda e: e["t_start_s"])

    msgs = dict(res.messages)
    preplan_tasks = {vid: list(vp.tasks) for vid, vp in res.plan.vehicles.items()}
    flown = {vid: list(v["tasks"]) for vid, v in vehicles.items()}
    task_ledger = build_ledger(sc, preplan_tasks, res.events, areas, key_targets, flown)
    report: dict[str, Any] = {
        "version": REPORT_VERSION,
        "scenario": sc.name,
        "planner": res.valuation,
        "seed": res.seed,
        "sim_time_s": _r(res.sim_time_s),
        "wall_time_s": _r(res.wall_time_s),
        "makespan_s": _r(max(back) if back else 0.0),
        "mean_mission_time_s": _r(float(np.mean(mission)) if mission else 0.0),
        "vehicles": vehicles,
        "areas": areas,
        "key_targets": key_targets,
        "conflicts": conflicts,
        "unmeasured_key_targets": unmeasured,
        "unfound_key_targets": sum(1 for e in key_targets.values() if e["found_by"] is None),
        "min_obstacle_clearance_m": _r(min_clear, 2),
        "min_separation_m": _r(min_sep, 2),
        "safety_violations": len(episodes),
        "messages": {
            "sent": msgs.get("sent", 0),
            "delivered": msgs.get("delivered", 0),
            "dropped_out_of_range": msgs.get("dropped_out_of_range", 0),
            **{k: v for k, v in msgs.items() if k not in ("sent", "delivered", "dropped_out_of_range")},
        },
        "events": jsonable(res.events),
        "ledger": jsonable(task_ledger),
        # camera airframes: every photo (ENU position, time, vehicle, area); absent without a camera
        **({"photos": photos} if photos else {}),
        # extras
        "agent": res.agent_kind,
        "time_capped": res.time_capped,
        "dt_s": dt,
        "coverage_min": round(min((a["coverage"] for a in areas.values()), default=1.0), 4),
        "safety_episodes": episodes,
        "preplan": jsonable(res.preplan),
        "preplan_makespan_s": _r(res.plan.makespan_s),
        # trajectory corrections the fleet adopted in flight (none is needed round hazards the
        # pre-plan knew: common.keepout)
        "corrections": sum(1 for e in res.events if e.get("kind") == "correction_started"),
    }
    # gaps: where the unmapped ground is, and why (an area abandoned in the task ledger, when there is one)
    ledger = report.get("ledger")
    ledger_tasks = ledger.get("tasks", {}) if isinstance(ledger, Mapping) else {}
    for area in sc.areas:
        entry = areas[area.id]
        task = ledger_tasks.get(area.id)
        state = task.get("state") if isinstance(task, Mapping) else None
        entry["gaps"] = m.gaps(area, rasters[area.id], p, mapped=entry["by"] is not None,
                               abandoned=state == "abandoned")
    if res.launch:
        report["launch"] = jsonable(res.launch)
    if getattr(res, "faults", None):
        report["faults"] = jsonable(res.faults)
    return report


def coverage_timeline(
    res: SimResult, n_points: int = 12, params: ReportParams | None = None
) -> tuple[list[float], list[float]]:
    """Times and the fleet's area-weighted coverage at each (the mappable area covered so far)."""
    p = params or ReportParams()
    m = _Measure(res)
    sc = res.scenario
    t_end = float(res.log.t_s[-1])
    times = [t_end * k / (n_points - 1) for k in range(n_points)] if n_points > 1 else [t_end]
    weights = [abs(polygon_area_m2(a.polygon_m)) for a in sc.areas]
    total = sum(weights) or 1.0
    out = []
    for tt in times:
        row = min(m.T - 1, round(tt / m.dt))
        cov = sum(
            w * m.coverage(a, range(m.n), p, mapping_only=False, upto_row=row) if row > 0 else 0.0
            for a, w in zip(sc.areas, weights, strict=True)
        )
        out.append(cov / total)
    return times, out


@dataclass(frozen=True)
class CombinedCoverage:
    """An area's coverage after a first flight and a follow-up, on one raster grid."""

    first: float  # the first flight alone
    combined: float  # first or follow-up, of the mappable part (the report's coverage definition)
    reachable: float  # the share of the mappable part any capable vehicle can reach (keep-outs excluded)
    combined_of_reachable: float  # the combined coverage of that reachable part
    unmapped_m2: float = 0.0  # mappable ground neither flight covered
    mappable_m2: float = 0.0  # the mappable part, on the raster
    unmapped_near_obstacles_m2: float = 0.0  # of it, within a capable vehicle's keep-out + swath of one


def combined_coverage(
    first: SimResult, followup: SimResult, params: ReportParams | None = None
) -> dict[str, CombinedCoverage]:
    """Per area of ``first``'s scenario: its coverage by the first flight and by the first flight and
    ``followup`` together (every follow-up vehicle's swath over the original area, counted as the report
    counts it), both rasters on the first flight's grid of that area."""
    p = params or ReportParams()
    m1, m2 = _Measure(first), _Measure(followup)
    ids2 = {v.id: i for i, v in enumerate(followup.scenario.vehicles)}
    out: dict[str, CombinedCoverage] = {}
    for area in first.scenario.areas:
        r1 = m1.coverage_raster(area, range(m1.n), p, mapping_only=False)
        r2 = m2.coverage_raster(area, list(ids2.values()), p, mapping_only=False,
                                resolution_m=r1.resolution_m)
        both = r1.union(r2)
        gx, gy = r1.centres()
        reach = np.zeros(r1.shape, dtype=bool)
        near = np.zeros(r1.shape, dtype=bool)
        for v in first.scenario.vehicles:
            if area.mappable_by(v):
                reach |= reach_mask(gx, gy, area, v, first.scenario.obstacles)
                for ob in first.scenario.obstacles:
                    band = keep_out_radius_m(ob, area.altitude_m, v.safety_radius_m) + v.swath_width_m
                    near |= np.hypot(gx - ob.center_m[0], gy - ob.center_m[1]) <= band
        mappable = r1.mappable
        left = both.unmapped
        cell_m2 = r1.resolution_m**2
        n_map, n_reach = int(mappable.sum()), int((mappable & reach).sum())
        out[area.id] = CombinedCoverage(
            first=r1.fraction,
            combined=both.fraction,
            reachable=1.0 if n_map == 0 else n_reach / n_map,
            combined_of_reachable=(1.0 if n_reach == 0
                                   else float((both.covered & mappable & reach).sum()) / n_reach),
            unmapped_m2=float(left.sum()) * cell_m2,
            mappable_m2=float(n_map) * cell_m2,
            unmapped_near_obstacles_m2=float((left & near).sum()) * cell_m2,
        )
    return out


def write_report(report: Mapping[str, Any], path: str | Path) -> Path:
    """Write the report as strict JSON (2-space indent); returns the path."""
    out = Path(path)
    write_atomic(out, json.dumps(jsonable(report), indent=2, allow_nan=False) + "\n")
    return out


def report_line(report: Mapping[str, Any]) -> str:
    """The report as one JSON line (for ``comap-sim batch``)."""
    return json.dumps(jsonable(report), separators=(",", ":"), allow_nan=False)
