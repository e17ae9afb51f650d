"""From a scenario to the pre-planner's problem: coverage layouts and the cost model (pure, no clock).

For each vehicle and each area it may map, :func:`common.coverage.layout_alternatives` gives the
entry alternatives (``K <= 4``); for each pair of (exit, entry) poses and from/to the start pose, the
navigation leg is the 3D Dubins path that :func:`common.plan.build_vehicle_plan` will fly (turn radius
``V / phi'_max``, the vehicle's pitch limits, level at both ends), so the GA's times are the plan's
times. Vehicles that share the geometry (swath, turn radius, pitch limits) share layouts and
area-to-area lengths: lengths are computed once per geometry class, in batched calls, and divided by
each vehicle's speed.

**Lazy legs on large scenarios.** An exact 3D Dubins length costs ~50 us; 20 jittered vehicles x 100
areas x 4 x 4 alternatives is 3.2 M of them (minutes). When the area-to-area pairs exceed
``exact_pairs`` (default :data:`DEFAULT_EXACT_PAIRS`), each area's legs to its nearest areas are
computed exactly and the rest start as a cheap *lower bound* (the bound of ``common.dubins``: a 2D
Dubins path at the tightest 3D radius, and the climb at the steepest pitch). :meth:`Problem.refine`
makes any leg exact on demand; the GA calls it for the legs of its best plan until that plan uses only
exact legs. Because every other value is optimistic, that plan then truly beats the rest of the
population, and its makespan is the one flown. The start and home legs are always exact.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from common.coverage import AreaLayout, Hole, coverage_fraction, layout_alternatives
from common.dubins import dubins3d_length_batch, dubins3d_lower_bound_batch
from common.errors import ComapError, GeometryError
from common.keepout import KEEP_OUT_MARGIN_M, KeepOut, direct_samples, keep_out_for, route_many
from common.types import Area, Scenario, Vehicle
from gcs.preplan.costs import CostModel

LengthBatch = Callable[[ArrayLike, ArrayLike, float, float, float], NDArray[np.float64]]
MAX_ALTERNATIVES = 4
DEFAULT_EXACT_PAIRS = 400_000  # area-to-area pairs computed up front, over all geometry classes
MIN_NEAR_AREAS = 6
_CHUNK = 100_000  # pairs per batched Dubins call (bounds memory)

GeometryKey = tuple[float, float, float, float, float]
REACH_TOLERANCE = 0.005
"""Next to a known hazard, a vehicle whose layout of an area covers less of it than the best allowed
vehicle's by more than this is not allowed to map it (the ground there goes to who can map it)."""
REACH_RESOLUTION_M = 4.0  # raster cell of that measurement
MapFn = Callable[[Callable[..., object], Iterable[object]], Iterator[object]]
"""``map``-like: the seam through which a caller may spread the work over processes
(``ProcessPoolExecutor.map``); the default is the builtin ``map`` (one core)."""


@dataclass(frozen=True, eq=False)
class _Class:
    """Vehicles of one geometry: their shared poses (flat nodes, depot rows unused) and limits."""

    members: tuple[int, ...]
    entry: NDArray[np.float64]  # ((A + 1) K, 5)
    exit: NDArray[np.float64]  # ((A + 1) K, 5)
    radius_m: float
    pitch_min_rad: float
    pitch_max_rad: float


@dataclass(frozen=True, eq=False)
class Problem:
    """Everything the GA and the plan builder need for one scenario."""

    scenario: Scenario
    costs: CostModel
    layouts: Mapping[tuple[int, int], tuple[AreaLayout, ...]]  # (vehicle, area) -> alternatives
    _classes: tuple[_Class, ...] = ()
    _class_of: tuple[int, ...] = ()
    _length_batch: LengthBatch = dubins3d_length_batch
    refined: list[int] = field(default_factory=lambda: [0])  # legs made exact lazily (a counter)
    _keep_outs: tuple[KeepOut | None, ...] = ()  # per geometry class (known hazards)
    reach: Mapping[tuple[int, int], float] = field(default_factory=dict)
    """(vehicle, area) -> measured coverage of its best layout, where known hazards are near."""

    def layout(self, vehicle: int, area: int, alternative: int) -> AreaLayout:
        return self.layouts[(vehicle, area)][alternative]

    def keep_out(self, vehicle: int) -> KeepOut | None:
        """Vehicle ``vehicle``'s keep-out from the scenario's known hazards (None: none known)."""
        return self._keep_outs[self._class_of[vehicle]] if self._keep_outs else None

    def refine(self, legs: NDArray[np.intp]) -> int:
        """Make legs ``(L, 3)`` = (vehicle, from node, to node) exact in the cost model (in place, for
        every vehicle of the same geometry). Returns how many were not exact yet."""
        costs = self.costs
        if costs.exact is None or not len(legs):
            return 0
        legs = np.asarray(legs, dtype=np.intp).reshape(-1, 3)
        todo = legs[~costs.exact[legs[:, 0], legs[:, 1], legs[:, 2]]]
        if not len(todo):
            return 0
        cls = np.array([self._class_of[v] for v in todo[:, 0]], dtype=np.intp)
        count = 0
        for c in np.unique(cls).tolist():
            pairs = np.unique(todo[cls == c][:, 1:], axis=0)
            gc = self._classes[c]
            lengths = self._length_batch(
                gc.exit[pairs[:, 0]], gc.entry[pairs[:, 1]], gc.radius_m, gc.pitch_min_rad, gc.pitch_max_rad
            )
            if self._keep_outs:
                lengths = routed_lengths(gc, self._keep_outs[c], gc.exit[pairs[:, 0]], gc.entry[pairs[:, 1]],
                                         lengths)
            for v in gc.members:
                costs.transit_s[v, pairs[:, 0], pairs[:, 1]] = lengths / costs.speed_m_s[v]
                costs.exact[v, pairs[:, 0], pairs[:, 1]] = True
            count += len(pairs)
        self.refined[0] += count
        return count


def _geometry_key(v: Vehicle, hazards: bool = False) -> GeometryKey:
    return (v.swath_width_m, v.turn_radius_m, v.pitch_min_rad, v.pitch_max_rad,
            v.safety_radius_m if hazards else 0.0)


def routed_lengths(gc: _Class, keep_out: KeepOut | None, q0: NDArray[np.float64], q1: NDArray[np.float64],
                   lengths: NDArray[np.float64]) -> NDArray[np.float64]:
    """``lengths`` of the legs ``q0[i] -> q1[i]``, with those whose Dubins path would enter
    ``keep_out`` replaced by the length of the path round it (:func:`common.keepout.route`, the path
    :func:`common.plan.build_vehicle_plan` lays)."""
    if keep_out is None or not len(q0):
        return lengths
    out = np.array(lengths, dtype=float, copy=True)
    reach = 4.0 * gc.radius_m + 2.0 * np.abs(q1[:, 2] - q0[:, 2])
    todo = [i for i in range(len(q0)) if np.isfinite(out[i]) and math.dist(q0[i, :3], q1[i, :3]) > 1e-9
            and keep_out.near(q0[i, :2], q1[i, :2], float(reach[i]))]
    if not todo:
        return out
    direct = direct_samples(q0[todo], q1[todo], gc.radius_m, gc.pitch_min_rad, gc.pitch_max_rad)
    routed = route_many(q0[todo], q1[todo], gc.radius_m, gc.pitch_min_rad, gc.pitch_max_rad, keep_out,
                        directs=direct)
    for i, r in zip(todo, routed, strict=True):
        if r is not None:
            out[i] = r.length_m
    return out


def _q5(pose: tuple[float, ...]) -> list[float]:
    return [float(pose[0]), float(pose[1]), float(pose[2]), float(pose[3]), 0.0]


def _call_batch(job: tuple[LengthBatch, NDArray[np.float64], NDArray[np.float64], float, float, float]
                ) -> NDArray[np.float64]:
    fn, q0, q1, r, lo, hi = job
    return fn(q0, q1, r, lo, hi)


def _batched(
    fn: LengthBatch, q0: NDArray[np.float64], q1: NDArray[np.float64], gc: _Class, map_fn: MapFn = map
) -> NDArray[np.float64]:
    if not len(q0):
        return np.zeros(0)
    chunk = max(1000, min(_CHUNK, -(-len(q0) // 8)))
    jobs = [
        (fn, q0[c : c + chunk], q1[c : c + chunk], gc.radius_m, gc.pitch_min_rad, gc.pitch_max_rad)
        for c in range(0, len(q0), chunk)
    ]
    return np.concatenate([np.asarray(x, dtype=float) for x in map_fn(_call_batch, jobs)])


def _layouts(job: tuple[Area, Vehicle, KeepOut | None]) -> tuple[AreaLayout, ...]:
    """The area's alternatives for the vehicle; none when its keep-out leaves it nothing to map."""
    try:
        return layout_alternatives(job[0], job[1], keep_out=job[2])[:MAX_ALTERNATIVES]
    except GeometryError:
        if job[2] is None:
            raise
        return ()


class CostModelTimeout(ComapError):
    """The cost model was stopped by its caller's ``should_stop`` (a time limit) before it was done."""


def _checked(map_fn: MapFn, should_stop: Callable[[], bool] | None) -> MapFn:
    """``map_fn`` that raises :class:`CostModelTimeout` between items once ``should_stop()``."""
    if should_stop is None:
        return map_fn

    def run(fn: Callable[..., Any], items: Iterable[Any]) -> Iterator[Any]:
        if should_stop():
            raise CostModelTimeout("the cost model was stopped by the time limit")
        for x in map_fn(fn, items):
            if should_stop():
                raise CostModelTimeout("the cost model was stopped by the time limit")
            yield x

    return run


def build_problem(
    scenario: Scenario,
    *,
    exact_pairs: int | None = DEFAULT_EXACT_PAIRS,
    length_batch: LengthBatch | None = None,
    map_fn: MapFn = map,
    should_stop: Callable[[], bool] | None = None,
) -> Problem:
    """Lay every allowed (vehicle, area) and compute the cost model. ``exact_pairs=None``: every leg
    exact up front (what ``--export-costs`` uses). ``map_fn`` spreads the layouts and Dubins batches
    (e.g. over a process pool); results do not depend on it. ``should_stop`` is asked between layouts
    and Dubins batches: once true, :class:`CostModelTimeout` (a time limit over the whole ``plan``
    command). Raises what coverage raises."""
    lb = length_batch or dubins3d_length_batch
    serial = _checked(map, should_stop)
    map_fn = _checked(map_fn, should_stop)
    vehicles, areas = scenario.vehicles, scenario.areas
    v_n, a_n, k_n = len(vehicles), len(areas), MAX_ALTERNATIVES
    n = a_n * k_n
    m = n + k_n
    depot = n
    allowed = np.array([[ar.mappable_by(ve) for ar in areas] for ve in vehicles], dtype=bool)
    allowed = allowed.reshape(v_n, a_n)
    speed = np.array([ve.speed_m_s for ve in vehicles], dtype=float)
    mapping = np.full((v_n, a_n, k_n), np.inf)
    transit = np.full((v_n, m, m), np.inf)
    exact = np.ones((v_n, m, m), dtype=bool)
    layouts: dict[tuple[int, int], tuple[AreaLayout, ...]] = {}

    hazards = bool(scenario.no_fly or scenario.known_obstacles)
    groups: dict[GeometryKey, list[int]] = {}
    for i, ve in enumerate(vehicles):
        groups.setdefault(_geometry_key(ve, hazards), []).append(i)
    centre = np.array([np.mean(np.asarray(ar.polygon_m, dtype=float), axis=0) for ar in areas])
    centre = centre.reshape(a_n, 2)

    # pass 1: layouts per class (one job per class and area it may need)
    members_of = list(groups.values())
    keep_outs = tuple(keep_out_for(scenario, vehicles[members[0]]) for members in members_of) if hazards \
        else ()
    jobs = [
        (ci, int(ai)) for ci, members in enumerate(members_of)
        for ai in np.flatnonzero(allowed[members].any(axis=0)).tolist()
    ]
    laid = list(map_fn(_layouts, [(areas[ai], vehicles[members_of[ci][0]], keep_outs[ci] if hazards else None)
                                  for ci, ai in jobs]))
    classes: list[_Class] = []
    class_of = [0] * v_n
    lengths: list[NDArray[np.float64]] = []
    alts_of: list[dict[int, tuple[AreaLayout, ...]]] = [{} for _ in members_of]
    allowed = allowed.copy()
    for (ci, ai), lay in zip(jobs, laid, strict=True):
        if lay:
            alts_of[ci][ai] = lay  # type: ignore[assignment]
        else:  # its keep-out covers the area: this class cannot map it
            allowed[members_of[ci], ai] = False
    capable = np.array([[ar.mappable_by(ve) for ar in areas] for ve in vehicles], dtype=bool)
    capable = capable.reshape(v_n, a_n)
    for lost in np.flatnonzero(~allowed.any(axis=0) & capable.any(axis=0)).tolist():
        raise GeometryError(f"area {areas[lost].id}: every vehicle able to map it would have to fly "
                            "inside the keep-out of a known hazard (R^s + "
                            f"{KEEP_OUT_MARGIN_M:g} m from the no-fly zones and known obstacles)")
    reach: dict[tuple[int, int], float] = {}
    if hazards:
        allowed, reach = _price_reach(scenario, members_of, keep_outs, alts_of, allowed)
    for ci, members in enumerate(members_of):
        rep = vehicles[members[0]]
        entry = np.full((m, 5), np.nan)
        exit_ = np.full((m, 5), np.nan)
        length = np.full((a_n, k_n), np.inf)
        for a, lay in alts_of[ci].items():
            for k, la in enumerate(lay):
                entry[a * k_n + k] = _q5(la.entry_pose)
                exit_[a * k_n + k] = _q5(la.exit_pose)
                length[a, k] = float(sum(ln.length_m for ln in la.lines))
        classes.append(_Class(tuple(members), entry, exit_, rep.turn_radius_m, rep.pitch_min_rad,
                              rep.pitch_max_rad))
        for i in members:
            class_of[i] = ci
        lengths.append(length)

    # how many neighbours get exact legs up front
    used = [np.flatnonzero(np.isfinite(ln).any(axis=1)) for ln in lengths]
    full_pairs = sum((len(u) * k_n) ** 2 for u in used)
    near = a_n
    if exact_pairs is not None and full_pairs > exact_pairs:
        per_area = exact_pairs / max(sum(len(u) for u in used) * k_n * k_n, 1)
        near = max(MIN_NEAR_AREAS, int(per_area))

    area_of = np.repeat(np.arange(a_n + 1), k_n)
    for ci, (gc, length, alts) in enumerate(zip(classes, lengths, alts_of, strict=True)):
        ko = keep_outs[ci] if hazards else None
        valid = np.zeros(m, dtype=bool)
        valid[:n] = np.isfinite(length).reshape(n)
        pair_ok = valid[:, None] & valid[None, :] & (area_of[:, None] != area_of[None, :])
        between = np.full((m, m), np.inf)
        if near >= a_n:
            close = pair_ok
        else:
            d = np.linalg.norm(centre[:, None, :] - centre[None, :, :], axis=-1)
            d[np.arange(a_n), np.arange(a_n)] = np.inf
            rank = np.argsort(np.argsort(d, axis=1), axis=1)  # rank of b among a's neighbours
            near_area = np.zeros((a_n + 1, a_n + 1), dtype=bool)
            near_area[:a_n, :a_n] = (rank < near) | (near > rank.T)
            close = pair_ok & near_area[area_of[:, None], area_of[None, :]]
            far = pair_ok & ~close
            s, t = np.nonzero(far)
            between[s, t] = _batched(dubins3d_lower_bound_batch, gc.exit[s], gc.entry[t], gc, serial)
        s, t = np.nonzero(close)
        between[s, t] = routed_lengths(gc, ko, gc.exit[s], gc.entry[t],
                                       _batched(lb, gc.exit[s], gc.entry[t], gc, map_fn))
        nodes = np.flatnonzero(valid)
        for i in gc.members:
            ve = vehicles[i]
            start = np.array(_q5((*ve.start_m, ve.start_heading_rad)))
            starts = np.repeat(start[None, :], len(nodes), axis=0)
            out_m = routed_lengths(gc, ko, starts, gc.entry[nodes],
                                   _batched(lb, starts, gc.entry[nodes], gc, serial))
            back_m = routed_lengths(gc, ko, gc.exit[nodes], starts,
                                    _batched(lb, gc.exit[nodes], starts, gc, serial))
            transit[i] = between / ve.speed_m_s
            transit[i, depot, nodes] = out_m / ve.speed_m_s
            transit[i, nodes, depot] = back_m / ve.speed_m_s
            transit[i, depot, depot] = 0.0
            if near < a_n:
                exact[i] = ~(pair_ok & ~close)
            ok = allowed[i]
            mapping[i] = np.where(ok[:, None], length / ve.speed_m_s, np.inf)
            for a in np.flatnonzero(ok).tolist():
                layouts[(i, a)] = tuple(replace(la, vehicle_id=ve.id) for la in alts[a])

    costs = CostModel(
        scenario=scenario.name,
        vehicle_ids=tuple(ve.id for ve in vehicles),
        area_ids=tuple(ar.id for ar in areas),
        speed_m_s=speed,
        endurance_s=np.array([ve.endurance_s for ve in vehicles], dtype=float),
        allowed=allowed,
        mapping_s=mapping,
        transit_s=transit,
        exact=None if near >= a_n else exact,
    )
    costs.validate()
    return Problem(scenario, costs, layouts, tuple(classes), tuple(class_of), lb, _keep_outs=keep_outs,
                   reach=reach)


def _price_reach(scenario: Scenario, members_of: list[list[int]], keep_outs: tuple[KeepOut | None, ...],
                 alts_of: list[dict[int, tuple[AreaLayout, ...]]], allowed: NDArray[np.bool_]
                 ) -> tuple[NDArray[np.bool_], dict[tuple[int, int], float]]:
    """Next to known hazards, the ground goes to the vehicles that can map it: of the areas whose
    layout some class laid round its keep-out, each class's best alternative's mapping swaths are
    measured over the area (less its holes and the known obstacles' footprints); vehicles more than
    :data:`REACH_TOLERANCE` below the best allowed one lose the area. Returns the new ``allowed`` and
    the measured coverage per (vehicle, area)."""
    allowed = allowed.copy()
    reach: dict[tuple[int, int], float] = {}
    feet = [(float(o.center_m[0]), float(o.center_m[1]), float(o.radius_m)) for o in scenario.known_obstacles]
    for a, area in enumerate(scenario.areas):
        classes = [ci for ci, alts in enumerate(alts_of) if a in alts]
        shell = shapely.Polygon(area.polygon_m)
        near = [ci for ci in classes if (ko := keep_outs[ci]) is not None and shapely.dwithin(
            ko.geometry, shell, 2.0 * scenario.vehicles[members_of[ci][0]].turn_radius_m
            + scenario.vehicles[members_of[ci][0]].swath_width_m)]
        if not near:
            continue
        mask: list[Hole] = [*feet, *(np.asarray(h, dtype=float) for h in area.holes_m)]
        cov: dict[int, float] = {}
        for ci in classes:
            alts = alts_of[ci][a]
            swath = alts[0].swath_width_m
            # each mapping line as the polyline it is (a curved one, an orbit, with round joins: as flown)
            cov[ci] = max(coverage_fraction(area.polygon_m, [ln.points()[:, :2] for ln in la.mapping_lines],
                                            swath, mask=mask, resolution_m=REACH_RESOLUTION_M) for la in alts)
        for ci in classes:
            for v in members_of[ci]:
                if allowed[v, a]:
                    reach[(v, a)] = cov[ci]
        best = max((cov[ci] for ci in classes if allowed[members_of[ci], a].any()), default=1.0)
        for ci in classes:
            if cov[ci] < best - REACH_TOLERANCE:
                allowed[members_of[ci], a] = False
    return allowed, reach



def single_trip_s(costs: CostModel) -> NDArray[np.float64]:
    """``(V, A)``: the least time for vehicle ``v`` to fly start -> area ``a`` -> home (``inf`` if not
    allowed)."""
    v_n, a_n, k_n = costs.n_vehicles, costs.n_areas, costs.n_alternatives
    n = costs.depot
    t = costs.transit_s
    trip = t[:, n, :n].reshape(v_n, a_n, k_n) + costs.mapping_s + t[:, :n, n].reshape(v_n, a_n, k_n)
    out = trip.min(axis=2)
    return np.where(costs.allowed, out, math.inf)
