"""Valuation of a dynamic task (PAPER.md section 5, eqs. 3-5): what a key target costs one vehicle.

For a vehicle's remaining plan and a key target ``D``, every remaining navigation leg ``m1 -> m2``
gets the extra flight time of the detour through ``D``'s close-in orbit (eq. 3)::

    E(m1, m2) = (R(m1, D) + R_D + R(D, m2) - R(m1, m2)) / V

with the lengths of the Dubins legs actually laid (the orbit entered and left tangentially, as
:func:`common.plan.insert_point_task` does) and ``R_D = V * survey_time`` the orbit. The vehicle's
own global plan time (eq. 4) is ``P = remaining plan time + time already flown``. The bid (eq. 5) is
the strategy's value at the leg of least ``E`` (``P`` is the same for every leg of one vehicle):

- ``global`` (the paper's): ``E + P``, the vehicle's total mission time with the task, so the fleet
  gives key targets to vehicles with spare time;
- ``marginal`` (the traditional market auction baseline): ``E`` alone, the myopic detour.

Strategies are chosen by name (:func:`get_strategy`, :func:`register_strategy`). A vehicle without
one of the target's sensors, or whose total time with the task would exceed its endurance less a
margin, bids ``+inf``. ``ground_s``: the part of ``P`` the vehicle spent landed (a vehicle sent out again
after landing at home): it counts in the bid, not against the endurance, which only flight drains.

**A task the vehicle already holds** (its orbit is in the plan) is valued against the plan without
it, so a holder and a challenger compare like with like (docs/auction.md, ``bid_fn``): ``E`` is what
is left of the detour (to the orbit, the orbit, back) less the direct leg from here to ``m2``, and
the global bid is the plan's total time with the task.

Costs come from :func:`common.plan.insertion_costs`; by default with the ``dubins2d`` method
(horizontal Dubins legs stretched by the climb: never above the exact 3D cost and within 0.5 m of
it) evaluated on the *remaining* plan, whose first line starts at the vehicle's pose, so the pose
is computed once per vehicle and cycle (:func:`remaining_plan`) instead of once per target.
Everything here is pure.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from common.dubins import dubins2d_length_batch, dubins3d_length_batch
from common.errors import PlanError
from common.lines import Line
from common.orbits import OrbitAt, SafeOrbit
from common.plan import (
    COST_METHODS,
    Pose,
    Progress,
    VehiclePlan,
    current_pose,
    insertion_costs,
    leg_insertion_costs,
)
from common.types import Vehicle

Strategy = Callable[[float, float], float]
"""``(extra_s E, plan_s P) -> bid_s``; lower is better."""

_EPS_M = 1e-9


def _global(extra_s: float, plan_s: float) -> float:
    return extra_s + plan_s


def _marginal(extra_s: float, plan_s: float) -> float:
    return extra_s


_STRATEGIES: dict[str, Strategy] = {"global": _global, "marginal": _marginal}


def register_strategy(name: str, fn: Strategy) -> None:
    """Make ``fn`` available as valuation strategy ``name`` (e.g. from a config string)."""
    if not name:
        raise ValueError("strategy name must not be empty")
    _STRATEGIES[name] = fn


def strategies() -> tuple[str, ...]:
    return tuple(sorted(_STRATEGIES))


def get_strategy(name: str) -> Strategy:
    """The strategy registered as ``name``; ``ValueError`` naming the known ones otherwise."""
    try:
        return _STRATEGIES[name]
    except KeyError:
        raise ValueError(f"valuation: must be one of {list(strategies())}, got {name!r}") from None


class PointTarget(Protocol):
    """What valuation reads of a key target (``common.messages.TaskInfo``, ``common.types.KeyTarget``)."""

    @property
    def position_m(self) -> Sequence[float]: ...

    @property
    def sensors(self) -> frozenset[str]: ...

    @property
    def survey_radius_m(self) -> float: ...

    @property
    def survey_time_s(self) -> float: ...


@dataclass(frozen=True)
class ValuationParams:
    """How a vehicle values a key target (defaults: the paper's global valuation, fast 2D costs)."""

    strategy: str = "global"
    method: str = "dubins2d"  # common.plan.insertion_costs method: dubins3d | dubins2d | straight
    endurance_margin_s: float = 60.0  # flown + remaining + E must stay below endurance - this
    n_entry: int = 24  # orbit entry angles tried in each direction

    def __post_init__(self) -> None:
        get_strategy(self.strategy)
        if self.method not in COST_METHODS:
            raise ValueError(f"method: must be one of {list(COST_METHODS)}, got {self.method!r}")
        if not (math.isfinite(self.endurance_margin_s) and self.endurance_margin_s >= 0.0):
            raise ValueError(f"endurance_margin_s: must be >= 0, got {self.endurance_margin_s}")
        if self.n_entry < 1:
            raise ValueError(f"n_entry: must be >= 1, got {self.n_entry}")


@dataclass(frozen=True)
class Bid:
    """A vehicle's valuation of one key target.

    ``value_s`` is the bid (eq. 5) under the strategy, ``+inf`` when unable (``reason`` says why:
    ``sensor``, ``endurance``, ``no_leg``, ``obstructed``: no safe orbit); ``leg_index`` the plan line
    the target would be inserted into (``None`` when unable or already held); ``extra_s`` is ``E``
    there, ``plan_s`` is ``P`` (the plan without the task), ``total_s = P + E``.
    """

    value_s: float
    leg_index: int | None
    extra_s: float
    plan_s: float
    reason: str = ""

    @property
    def total_s(self) -> float:
        return self.extra_s + self.plan_s

    @property
    def able(self) -> bool:
        return math.isfinite(self.value_s)


def unable(reason: str, plan_s: float = math.inf) -> Bid:
    return Bid(math.inf, None, math.inf, plan_s, reason)


def can_sense(vehicle: Vehicle, target: PointTarget) -> bool:
    """A vehicle with any one of the target's sensors may measure it (no sensors listed: anyone)."""
    return not target.sensors or bool(target.sensors & vehicle.sensors)


# ---- the remaining plan, from the vehicle's pose ----------------------------------------------------
@dataclass(frozen=True, eq=False)
class Remaining:
    """The plan still ahead as a plan of its own: line ``j`` of ``plan`` is line ``offset + j`` of the
    full plan; line 0 starts at the vehicle's pose (``pose``) when it is inside a line."""

    plan: VehiclePlan
    offset: int
    pose: Pose


def sampled_path_along_m(line: Line) -> tuple[np.ndarray, np.ndarray] | None:
    """``line``'s sampled path and each point's distance along it, scaled to ``line.length_m``
    (None without a sampled path)."""
    if line.path_m is None:
        return None
    p = np.asarray(line.path_m, dtype=float)
    chord = np.linalg.norm(np.diff(p, axis=0), axis=1)
    total = float(chord.sum())
    return p, np.concatenate([[0.0], np.cumsum(chord)]) * (line.length_m / total if total > 0.0 else 1.0)


def rest_of_line(line: Line, along_m: float, here: Pose) -> Line:
    """What is left of ``line`` after ``along_m`` metres, starting at ``here`` (its sampled path kept)."""
    rest = max(line.length_m - along_m, 0.0)
    pts = None
    sampled = sampled_path_along_m(line)
    if sampled is not None:
        p, s = sampled
        ahead = p[s > along_m + 1e-6]
        pts = np.vstack([np.asarray(here.xyz, dtype=float), ahead]) if len(ahead) else None
        if pts is not None:
            pts[-1] = line.end_m
    return Line(line.kind, line.task, here.xyz, line.end_m, here.heading_rad, line.end_heading_rad, pts, rest)


def remaining_plan(
    plan: VehiclePlan, vehicle: Vehicle, progress: Progress, *, exact_pose: bool = True,
) -> Remaining:
    """The lines still ahead of ``progress``, the first cut to start at the vehicle's pose.

    ``exact_pose`` uses :func:`common.plan.current_pose` (one 3D Dubins evaluation, ~7 ms, exact on a
    navigation line); otherwise the interpolated :meth:`VehiclePlan.position_at` (~0.05 ms, within a
    few cm). Values of the remaining plan's legs equal :func:`common.plan.insertion_costs` of the
    full plan with ``progress``, computed once for every target.
    """
    p = plan.normalise(progress)
    k = p.line_index
    here = current_pose(plan, vehicle, p) if exact_pose else plan.position_at(p)
    lines = list(plan.lines[k:])
    pitch = list(plan.start_pitch_rad[k:])
    if p.along_m > _EPS_M:
        lines[0] = rest_of_line(lines[0], p.along_m, here)
        pitch[0] = here.pitch_rad
    tasks = {ln.task for ln in lines}
    sub = VehiclePlan(
        plan.vehicle_id, tuple(lines), plan.speed_m_s, frozenset(t for t in plan.point_tasks if t in tasks),
        tuple(pitch),
    )
    return Remaining(sub, k, here)


# ---- per-leg costs ---------------------------------------------------------------------------------
def leg_extra_times_s(
    remaining: Remaining, vehicle: Vehicle, target: PointTarget, params: ValuationParams = ValuationParams(),
    *, only: Sequence[int] | None = None, orbit_at: OrbitAt | None = None,
) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """``E`` (eq. 3, seconds) for every navigation leg still ahead: ``(line indices in the full plan,
    extra times)``. Vectorised over legs and orbit entries (one :func:`insertion_costs` call).
    ``only`` (line indices of ``remaining.plan``): cost those legs alone, the others ``inf``.
    ``orbit_at`` (:func:`common.orbits.safe_orbit` of the target at an altitude): each leg is costed
    with the safe orbit at its altitude (one call per altitude), ``inf`` where there is none; without
    it, the nominal orbit."""
    sub = remaining.plan
    legs = np.array(sub.navigation_legs(), dtype=np.intp)
    if orbit_at is None:
        extra_m = insertion_costs(
            sub, vehicle, target.position_m, float(target.survey_radius_m), float(target.survey_time_s),
            None, method=params.method, n_entry=params.n_entry, only=only,
        )
        return legs + remaining.offset, extra_m / sub.speed_m_s
    extra_m = np.full(len(legs), np.inf)
    for orbit, group in _orbit_groups(sub, legs, orbit_at, only):
        if orbit is None:
            continue
        centre, radius, z = orbit_args(orbit, target)
        part = insertion_costs(sub, vehicle, centre, radius, float(target.survey_time_s), None, altitude_m=z,
                               method=params.method, n_entry=params.n_entry, only=group)
        extra_m = np.minimum(extra_m, part)
    return legs + remaining.offset, extra_m / sub.speed_m_s


def orbit_altitude_m(z_m: float) -> float:
    """The altitude a key target's orbit inserted at height ``z_m`` is searched and flown at (to 0.1 m,
    so one safe orbit serves every leg and pose at about that height)."""
    return round(float(z_m), 1)


def _orbit_groups(
    sub: VehiclePlan, legs: NDArray[np.intp], orbit_at: OrbitAt, only: Sequence[int] | None,
) -> list[tuple[SafeOrbit | None, list[int]]]:
    """The navigation legs to cost (``only`` of ``legs``) grouped by the altitude their orbit is flown
    at (the leg's start), with the safe orbit there."""
    keep = legs if only is None else legs[np.isin(legs, np.asarray(list(only), dtype=np.intp))]
    groups: dict[float, list[int]] = {}
    for i in keep.tolist():
        groups.setdefault(orbit_altitude_m(sub.lines[i].start_m[2]), []).append(i)
    return [(orbit_at(z), group) for z, group in groups.items()]


def orbit_args(orbit: SafeOrbit, target: PointTarget) -> tuple[Sequence[float], float, float | None]:
    """``(centre, survey radius, altitude)`` to hand :mod:`common.plan` for ``orbit``: the target's own
    (and the leg's altitude, as before) when the orbit is the nominal one."""
    if orbit.nominal:
        return target.position_m, float(target.survey_radius_m), None
    return orbit.centre_m, orbit.radius_m, orbit.centre_m[2]


def obstructed(remaining: Remaining, orbit_at: OrbitAt) -> bool:
    """No navigation leg ahead has a safe orbit at its altitude."""
    sub = remaining.plan
    legs = np.array(sub.navigation_legs(), dtype=np.intp)
    return all(orbit is None for orbit, _ in _orbit_groups(sub, legs, orbit_at, None))


def current_leg_extra_s(
    plan: VehiclePlan, vehicle: Vehicle, progress: Progress, target: PointTarget,
    params: ValuationParams = ValuationParams(), *, exact_pose: bool = False, orbit_at: OrbitAt | None = None,
) -> float:
    """``E`` (s) of inserting ``target`` into the navigation leg being flown, from the vehicle's pose
    (``inf`` on another kind of line, or with ``orbit_at`` no safe orbit at the pose's altitude): what
    :func:`leg_extra_times_s` gives for the first leg of ``remaining_plan(plan, vehicle, progress,
    exact_pose=exact_pose)``, without building the remaining plan."""
    p = plan.normalise(progress)
    k = p.line_index
    ln = plan.lines[k]
    if ln.kind != "navigation":
        return math.inf
    if p.along_m > _EPS_M:
        here = current_pose(plan, vehicle, p) if exact_pose else plan.position_at(p)
        q0 = np.array([[*here.xyz, here.heading_rad, here.pitch_rad]], dtype=float)
        rest = max(ln.length_m - p.along_m, 0.0)
    else:
        q0 = np.array([tuple(plan.line_start_pose(k))], dtype=float)
        rest = ln.length_m
    q1 = np.array([(*ln.end_m, ln.end_heading_rad, 0.0)], dtype=float)
    centre: Sequence[float] = target.position_m
    radius, z = float(target.survey_radius_m), None
    if orbit_at is not None:
        orbit = orbit_at(orbit_altitude_m(q0[0, 2]))
        if orbit is None:
            return math.inf
        centre, radius, z = orbit_args(orbit, target)
    extra_m = leg_insertion_costs(q0, q1, np.array([rest]), vehicle, plan.speed_m_s, centre, radius,
                                  float(target.survey_time_s), altitude_m=z, method=params.method,
                                  n_entry=params.n_entry)
    return float(extra_m[0]) / plan.speed_m_s


def make_bid(
    extra_s: float, plan_s: float, leg: int | None, vehicle: Vehicle, params: ValuationParams,
    committed_s: float = 0.0, *, ground_s: float = 0.0,
) -> Bid:
    """The bid for ``E = extra_s`` at ``leg`` with ``P = plan_s`` (``committed_s``: more time the
    vehicle has taken on, counted against its endurance only; ``ground_s``: time of ``P`` spent landed,
    counted in the bid only)."""
    if not math.isfinite(extra_s):
        return unable("no_leg", plan_s)
    if plan_s - ground_s + extra_s + committed_s > vehicle.endurance_s - params.endurance_margin_s:
        return Bid(math.inf, None, extra_s, plan_s, "endurance")
    value = float(get_strategy(params.strategy)(extra_s, plan_s))
    return Bid(value, leg, extra_s, plan_s)


InsertionExtra = tuple[float, int | None, str]
"""``(E in s, line index, "")`` of an insertion, or ``(inf, None, why)`` (:func:`insertion_extra_s`)."""


def insertion_extra_s(
    remaining: Remaining, vehicle: Vehicle, target: PointTarget, params: ValuationParams = ValuationParams(),
    *, orbit_at: OrbitAt | None = None,
) -> InsertionExtra:
    """``(E in s, line index, "")`` of the cheapest navigation leg ahead for a target not in the plan,
    or ``(inf, None, why)`` when there is none: ``sensor``, ``obstructed`` (with ``orbit_at``, no safe
    orbit on any leg) or ``no_leg``. What :func:`value_insertion` bids from, without ``P``: it depends
    on the remaining plan's geometry, the target and the orbits alone, not on the time flown."""
    if not can_sense(vehicle, target):
        return math.inf, None, "sensor"
    if orbit_at is not None and obstructed(remaining, orbit_at):
        return math.inf, None, "obstructed"
    legs, extra = leg_extra_times_s(remaining, vehicle, target, params, orbit_at=orbit_at)
    if len(legs) == 0 or not np.any(np.isfinite(extra)):
        return math.inf, None, "no_leg"
    j = int(np.argmin(extra))
    return float(extra[j]), int(legs[j]), ""


def insertion_bid(
    extra: InsertionExtra, plan_s: float, vehicle: Vehicle,
    params: ValuationParams = ValuationParams(), *, ground_s: float = 0.0,
) -> Bid:
    """The bid from :func:`insertion_extra_s`'s ``extra`` with ``P = plan_s`` (see :func:`make_bid`)."""
    extra_s, leg, why = extra
    if why:
        return unable(why, plan_s)
    return make_bid(extra_s, plan_s, leg, vehicle, params, ground_s=ground_s)


def value_insertion(
    remaining: Remaining, vehicle: Vehicle, target: PointTarget, flown_s: float,
    params: ValuationParams = ValuationParams(), *, orbit_at: OrbitAt | None = None,
    ground_s: float = 0.0,
) -> Bid:
    """The bid for a target not in the plan: least ``E`` over the legs ahead, and its leg. With
    ``orbit_at`` each leg is priced with the safe orbit at its altitude (:func:`leg_extra_times_s`);
    none anywhere: ``+inf``, reason ``obstructed``. ``ground_s``: of ``flown_s``, the time spent landed
    (see :func:`make_bid`)."""
    plan_s = float(flown_s) + remaining.plan.flight_time_s
    extra = insertion_extra_s(remaining, vehicle, target, params, orbit_at=orbit_at)
    return insertion_bid(extra, plan_s, vehicle, params, ground_s=ground_s)


def _direct_length_m(q0: Sequence[float], q1: Sequence[float], vehicle: Vehicle, method: str) -> float:
    a = np.asarray([q0], dtype=float)
    b = np.asarray([q1], dtype=float)
    if method == "straight":
        return float(np.linalg.norm(b[0, :3] - a[0, :3]))
    if method == "dubins3d":
        return float(dubins3d_length_batch(a, b, vehicle.turn_radius_m, vehicle.pitch_min_rad,
                                           vehicle.pitch_max_rad)[0])
    horiz = dubins2d_length_batch(a[:, [0, 1, 3]], b[:, [0, 1, 3]], vehicle.turn_radius_m)
    return float(np.hypot(horiz[0], b[0, 2] - a[0, 2]))


def detour_start(lines: Sequence[Line], k: int) -> int:
    """The first line of the detour to the orbit at line ``k``: its in-leg, if a navigation line leads
    to it, else the orbit itself."""
    return k - 1 if k >= 1 and lines[k - 1].kind == "navigation" else k


def held_extra_s(remaining: Remaining, vehicle: Vehicle, task_id: str, method: str = "dubins2d") -> float:
    """``E`` of a point task already in the plan: what is left of ``m1 -> orbit -> m2`` less the direct
    leg from here (or ``m1``) to ``m2``, over the speed. ``PlanError`` if its orbit is not ahead."""
    sub = remaining.plan
    idx = sub.task_lines(task_id)
    if len(idx) != 1 or task_id not in sub.point_tasks:
        raise PlanError(f"task_id: {task_id!r} is not a point task ahead in the plan of {sub.vehicle_id}")
    k = idx[0]
    lines = sub.lines
    if k + 1 >= len(lines) or lines[k + 1].kind != "navigation":
        where = k + remaining.offset
        raise PlanError(f"lines[{where}]: the orbit of {task_id!r} is not followed by a navigation line")
    first = detour_start(lines, k)
    detour_m = float(sum(ln.length_m for ln in lines[first:k + 2]))
    out = lines[k + 1]
    q0 = tuple(sub.line_start_pose(first))
    q1 = (*out.end_m, out.end_heading_rad, 0.0)
    return max(detour_m - _direct_length_m(q0, q1, vehicle, method), 0.0) / sub.speed_m_s


def value_held(
    remaining: Remaining, vehicle: Vehicle, task_id: str, target: PointTarget, flown_s: float,
    params: ValuationParams = ValuationParams(), *, later_s: float = 0.0, ground_s: float = 0.0,
) -> Bid:
    """The bid for a target whose orbit is in the plan, valued against the plan without it.

    ``E`` = :func:`held_extra_s`; ``P`` = flown + remaining time less ``E`` and less ``later_s``, the
    extra time of the tasks the vehicle took on *after* this one. So the global bid is the total time
    with the task as it was when the task was won (sequential valuation: a task won later does not
    raise the price of one held before it, which would otherwise invite a challenger to take the
    earlier one and the two vehicles to trade back and forth). The endurance check counts everything.
    ``PlanError`` if the orbit is not ahead in the remaining plan.
    """
    total_s = float(flown_s) + remaining.plan.flight_time_s
    if not can_sense(vehicle, target):
        return unable("sensor", total_s)
    extra_s = held_extra_s(remaining, vehicle, task_id, params.method)
    return held_bid(extra_s, total_s, vehicle, params, later_s=later_s, ground_s=ground_s)


def held_bid(
    extra_s: float, total_s: float, vehicle: Vehicle, params: ValuationParams = ValuationParams(), *,
    later_s: float = 0.0, ground_s: float = 0.0,
) -> Bid:
    """:func:`value_held` from its parts: ``E`` of the held task and ``total_s`` = flown + remaining."""
    later = max(float(later_s), 0.0)
    return make_bid(extra_s, total_s - extra_s - later, None, vehicle, params, committed_s=later,
                    ground_s=ground_s)
