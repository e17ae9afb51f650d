"""Joint trajectory correction (PAPER.md section 9, Alg. 2): keep the plan ahead safe, re-join it.

Every agent step ``Corrector.step`` runs the named stages of :data:`PIPELINE` (screen, predict,
judge, maneuver_cut, detour, neighbour_turn, wait, open_episode, rejoin_points, optimise, rejoin,
fallback, escalate; docs/safety.md "The correction pipeline") until one decides. The plan ahead of the
vehicle is judged (:func:`judge_plan`) against the obstacles the vehicle knows (sensed or heard) and
the no-fly zones (``Corrector.zones``) with ``R^s + margin_m`` and, time-aligned,
against its neighbours' broadcast plans (``PlanSummary`` legs after their latest ``VehicleState``)
with ``max(R^s, R^s_j) + margin_m``. While it is unsafe (Alg. 2):

1. the receding-horizon optimiser (:func:`companion.rhc.solve`, horizon ``M``) is run from the
   vehicle's state towards the **re-join point**;
2. from the state after the best sequence's first step a Dubins path is laid to the re-join point and
   the plan continues from there; the re-join point is, by the kind of the line being flown (the
   paper's rule): a **navigation** line -> the start of the next task's first line; a **maneuver** line
   -> the start of the next mapping line; a **mapping** line -> the first point of the same line past
   the unsafe stretch (the vehicle goes round and re-joins; the stretch skipped is the coverage lost).
   If that point is itself unsafe the candidates move on along the plan (points of mapping lines
   every ``rejoin_step_m``, starts of other lines), never past a close-in orbit;
3. the first candidate whose new plan (Dubins path + plan after it for ``rejoin_check_s``) is safe
   replaces the plan (a new ``FollowPath``; the correction is over). Otherwise the vehicle flies the
   optimiser's whole safe sequence (then the Dubins path to the first candidate), and next step it
   tries again with ``M + 1`` (up to ``max_horizon_steps``).

An obstacle in the way of a maneuver (the turn between two mapping lines) is handled first by
``_maneuver_cut``: one Dubins path from the first line, left as late as possible, to the second,
re-joined as early as possible (the pair that skips the least mapping line and is safe). Other
obstacles get a detour round them (``detour``: a circle the vehicle can hold, or a bump that
touches the keep-out circle when it cannot hold that one), ranked by added length + ``detour_skip_weight`` x
the mapping line its swath leaves uncovered (``_uncovered_mapping``). Conflicts (obstacles or
neighbours) farther than the reach are left for later.

Two vehicles on a collision course: the one with the higher id gives way
(:func:`companion.rhc.gives_way`). The vehicle that stands on ignores the conflict in its plan check
unless it is within ``stand_on_react_s`` (a give-way vehicle that failed to clear), not even then
in the first ``stand_on_hold_s`` after it first hears the other (whose plan it holds is from before
that one heard it), and its optimiser only keeps the hard separation (no repulsion), so the two
never mirror each other's swerves. A give-way vehicle on a key target's survey orbit goes round and
re-joins the same orbit (:func:`orbit_rejoin_candidates`), so the survey is flown whole.

No safe sequence at all (e.g. obstacles that leave no gap): the optimiser's sequences stay safe by
construction (they always keep an escape circle), so the vehicle holds off, circling short of the
wall, and reports ``correction_blocked`` after ``blocked_report_s``; it never flies through. Only
when even the optimiser finds nothing safe (discovered inside ``R^s``) it flies the sequence of
largest clearance and reports ``correction_no_safe_rollout``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from common.agent_io import OwnState
from common.arrays import clip
from common.dubins import dubins2d, dubins2d_sample_batch, dubins3d
from common.errors import GeometryError
from common.keepout import ZoneSet
from common.kinematics import Limits, step
from common.lines import Line
from common.messages import PlanSummary, VehicleState
from common.plan import Progress, VehiclePlan
from common.safety import LegArrays, NeighbourTrack, ObstacleLike, ObstacleSet, legs_arrays
from common.types import Vec3, Vehicle
from companion.rhc import RhcParams, RhcResult, gives_way, solve

FloatArray = NDArray[np.float64]

_EPS = 1e-9
_T = TypeVar("_T")


@dataclass(frozen=True)
class CorrectionParams:
    """Knobs of the joint trajectory correction (docs/safety.md, "Joint trajectory correction")."""

    rhc: RhcParams = field(default_factory=RhcParams)  # M starts at rhc.horizon_steps
    max_horizon_steps: int = 6  # M grows up to this while the plan stays unsafe
    margin_m: float = 6.0  # planned clearance above R^s (path-following error, sampling)
    # ... and up to this much more on turns tighter than tight_turn_radii turn radii (a pre-planned
    # U-turn or Dubins arc at the vehicle's own turn radius, which the follower holds only with ~8 m of
    # error outward; none on the correction's own paths at turn_radius_factor): 0 at tight_turn_radii,
    # all of it at one turn radius (tight_turn_extra_m)
    tight_turn_margin_m: float = 4.0
    tight_turn_radii: float = 1.10
    # ... the curvature measured by the turn between the chords to the points this far either side: a
    # laid path is a polyline sampled every sample_step_m, whose headings at a straight-to-arc join
    # read as a turn at less than the turn radius over +-5 m (a spurious extra, then a second detour)
    tight_turn_window_m: float = 20.0
    check_horizon_s: float = 60.0  # the plan ahead is judged this far
    neighbour_horizon_s: float = 45.0  # ... against neighbours' plans only this far (predictions age)
    stand_on_react_s: float = 8.0  # a stand-on vehicle reacts to a conflict only this close in time
    # ... and not in the first this-many seconds after it first hears the give-way vehicle: the plan it
    # holds of it is from before that one heard it (it will give way, its next broadcast says how), so
    # both reacting at once, each against the other's stale path, would mirror (both to one side)
    stand_on_hold_s: float = 1.5
    neighbour_stale_s: float = 5.0  # neighbours not heard for this long are ignored
    neighbour_safety_radius_m: float | None = None  # R^s of neighbours whose state lacks it (None: own)
    sample_step_m: float = 5.0  # plan and path samples
    rejoin_step_m: float = 20.0  # re-join candidates along a mapping line
    max_candidates: int = 24  # re-join candidates tried per step
    rejoin_check_s: float = 20.0  # plan after the re-join point that must be safe too
    blocked_report_s: float = 60.0  # unsafe this long: report correction_blocked (once per episode)
    give_up_after_s: float = 90.0  # unsafe this long: leave the task for the next one's start, or home
    detour: bool = True  # first try a detour round the obstacle through a waypoint abeam it
    detour_extra_m: float = 2.0  # the detour circle's clearance above R^s + margin
    turn_radius_factor: float = 1.15  # paths laid with this many turn radii: the follower keeps authority
    detour_retry_s: float = 3.0  # a detour round the same obstacle that failed is tried again after this
    detour_turn_in: tuple[float, ...] = (0.6, 1.0, 1.6, 2.5)  # turn radii between the plan and the circle
    detour_arc_deg: float = 60.0  # the detour holds the circle round the obstacle from -this to +this deg
    # a vehicle that cannot hold that circle (turn_radius_factor x turn radius larger than it) also tries
    # a bump through the point abeam the obstacle on the circle: its swath then reaches nearer it
    detour_tangent: bool = True
    # re-join points a detour tries in turn while none gives a sensible detour (indices into
    # rejoin_candidates: Alg. 2's point, then 5 and 10 rejoin_step_m on), before a wider circle: a plan
    # that passes the obstacle again just after the first point (a U-turn round a tower at a line's
    # end) is re-joined past that pass
    detour_rejoins: tuple[int, ...] = (0, 5, 10)
    skip_slack_m: float = 40.0  # optimiser mode: re-join no more than this (+ skip_growth_m_s per second
    skip_growth_m_s: float = 5.0  # of the episode) of mapping line beyond the first candidate
    maneuver_cut_step_m: float = 10.0  # an obstacle on a maneuver: leave / re-join the mapping lines
    maneuver_cut_max_m: float = 300.0  # in these steps, at most this far from the maneuver's ends
    maneuver_cut_tries: int = 120  # Dubins paths tried at most per step
    # ... with the shortest word each, then (when none will do) the next shortest ones, up to this many
    # words (a loop the shortest one swings through a tower may clear it the other way round); a
    # navigation leg in the way of an obstacle is also tried by its next shortest words
    maneuver_cut_words: int = 3
    detour_skip_weight: float = 4.0  # detours ranked by added length + this x mapping line left uncovered
    turn_early: bool = True  # an obstacle near a mapping line's end: also try turning before it
    # a neighbour conflict on the turn at a mapping line's end: turn onto the next line just before it,
    # rather than let the optimiser re-join past it from where the vehicle is (dropping the line's rest)
    neighbour_turn_early: bool = True
    react_turn_radii: float = 1.0  # optimiser (Alg. 2) only when the conflict is within
    # react_turn_radii * (2 rho + R^s + margin) + the optimiser's reach (else wait: detours may appear)
    # a re-join at the plan's end (home, where the vehicle lands whatever its heading) may arrive on any
    # heading: the planned one first, then straight in and 45-degree steps from it (_end_headings)
    free_end_heading: bool = True
    # once blocked (no re-join safe for blocked_report_s), an optimiser sequence adopted is flown to its
    # end (M dt) before the next replaces it, unless the plan flown conflicts before then (else a new
    # plan every step, for good when nothing gets through)
    hold_fallback: bool = True
    # a take-off from the ground (a relaunch) waits while a neighbour's predicted track comes within the
    # separation of this much of the departure: on the ground the vehicle cannot give way
    departure_check_s: float = 30.0
    # a neighbour's conflict on the survey orbit being flown re-joins along that orbit
    # (orbit_rejoin_candidates), the whole survey flown again from there; False: past the orbit (it is
    # flown again later, companion.trajectory.refly). An obstacle on it (one sensed late: safe orbits
    # keep clear of those known) is still left past the orbit, for a safe orbit laid again
    rejoin_along_orbit: bool = True

    def __post_init__(self) -> None:
        if self.max_horizon_steps < self.rhc.horizon_steps:
            raise ValueError("max_horizon_steps must be >= rhc.horizon_steps")
        if not self.tight_turn_radii > 1.0:
            raise ValueError("tight_turn_radii must be > 1")
        if not self.tight_turn_window_m > 0.0:
            raise ValueError("tight_turn_window_m must be > 0")
        for name in ("margin_m", "stand_on_react_s", "stand_on_hold_s", "rejoin_check_s",
                     "tight_turn_margin_m"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0")
        for name in ("check_horizon_s", "neighbour_horizon_s", "neighbour_stale_s", "sample_step_m",
                     "departure_check_s",
                     "rejoin_step_m", "blocked_report_s", "give_up_after_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0")
        if self.max_candidates < 1:
            raise ValueError("max_candidates must be >= 1")
        if not 1 <= self.maneuver_cut_words <= 6:
            raise ValueError("maneuver_cut_words must be in [1, 6] (a Dubins path has six words)")
        if not self.detour_rejoins or min(self.detour_rejoins) < 0:
            raise ValueError("detour_rejoins must hold at least one index >= 0")


# ------------------------------------------------------------------------------------------ neighbours


# a maneuver cut: (maneuver line, leave by, join after, window start, window end)
_CutKey = tuple[int, float, float, float, float]


@dataclass(frozen=True, eq=False)
class Neighbours:
    """Neighbours' predicted tracks, split by the priority rule."""

    give_way: tuple[NeighbourTrack, ...]  # this vehicle yields to them: their whole plan counts
    stand_on: tuple[NeighbourTrack, ...]  # they yield to this vehicle: only imminent conflicts count
    # they yield to this vehicle and were first heard less than ``stand_on_hold_s`` ago: no conflict
    # with them counts yet (the optimiser still keeps the separation from them)
    held: tuple[NeighbourTrack, ...] = ()

    @property
    def all(self) -> tuple[NeighbourTrack, ...]:
        return self.give_way + self.stand_on + self.held


def neighbour_tracks(
    own_id: str, now_s: float, states: Mapping[str, VehicleState], plans: Mapping[str, PlanSummary],
    safety_radius_m: float, params: CorrectionParams,
    cache: dict[str, tuple[PlanSummary, LegArrays]] | None = None,
) -> Neighbours:
    """Each neighbour heard within ``neighbour_stale_s``: its broadcast plan after its latest state
    (``NeighbourTrack.from_legs``), or straight on at its velocity without a plan. ``cache`` (kept by
    the caller) holds each neighbour's plan as arrays, converted once per plan received."""
    give: list[NeighbourTrack] = []
    stand: list[NeighbourTrack] = []
    for vid, st, sep in heard_neighbours(own_id, now_s, states, safety_radius_m, params):
        plan = plans.get(vid)
        legs = None if plan is None else plan_arrays(vid, plan, cache)
        if legs is not None and len(legs.times_s) and float(legs.times_s[-1]) > st.t_s:
            track = NeighbourTrack.cut(vid, legs, st.t_s, st.position_m, sep)
        else:
            track = NeighbourTrack.constant_velocity(vid, st.t_s, st.position_m, st.velocity_m_s,
                                                     params.neighbour_horizon_s, sep)
        (give if gives_way(own_id, vid) else stand).append(track)
    return Neighbours(tuple(give), tuple(stand))


def survey_orbit(plan: VehiclePlan, progress: Progress, optional: Collection[str] = ()) -> str | None:
    """The key target whose survey orbit the line at ``progress`` is (a ``mapping`` line of a point
    task not in ``optional``, e.g. not a ring survey a re-join may skip), else None."""
    if not plan.lines:
        return None
    ln = plan.lines[min(progress.line_index, len(plan.lines) - 1)]
    if ln.kind != "mapping" or ln.task not in plan.point_tasks or ln.task in optional:
        return None
    return ln.task


GROUND_Z_M = 2.0
"""A vehicle at most this high (scenario z, the origin's altitude being the ground) and slower than
``GROUND_SPEED_M_S`` is on the ground (the companion's rule for a landed peer, ``service.peers_active``)."""
GROUND_SPEED_M_S = 1.0


def on_the_ground(state: VehicleState) -> bool:
    speed = math.sqrt(sum(float(v) ** 2 for v in state.velocity_m_s))
    return float(state.position_m[2]) <= GROUND_Z_M and speed <= GROUND_SPEED_M_S


def heard_neighbours(
    own_id: str, now_s: float, states: Mapping[str, VehicleState], safety_radius_m: float,
    params: CorrectionParams,
) -> list[tuple[str, VehicleState, float]]:
    """``(id, latest state, separation to keep)`` of each neighbour heard within ``neighbour_stale_s``,
    by id: the separation is the larger of the two safety radii (theirs from the state, else
    ``neighbour_safety_radius_m``, else ours). A neighbour whose latest state has it on the ground
    (:func:`on_the_ground`) is not in the way: a landed vehicle at a home next to ours (a shared launch
    site) still broadcasts the end of its plan, the point above its home, which would otherwise keep
    a returning vehicle circling."""
    default = params.neighbour_safety_radius_m
    out = []
    for vid in sorted(states):
        st = states[vid]
        if vid == own_id or now_s - st.t_s > params.neighbour_stale_s or on_the_ground(st):
            continue
        theirs = st.safety_radius_m if st.safety_radius_m is not None else default
        out.append((vid, st, max(safety_radius_m, safety_radius_m if theirs is None else theirs)))
    return out


def plan_arrays(
    vid: str, plan: PlanSummary, cache: dict[str, tuple[PlanSummary, LegArrays]] | None,
) -> LegArrays:
    """A broadcast plan's leg times, positions and fastest leg speeds, converted once per plan."""
    hit = None if cache is None else cache.get(vid)
    if hit is None or hit[0] is not plan:
        hit = (plan, LegArrays.of(*legs_arrays(plan.legs)))
        if cache is not None:
            cache[vid] = hit
    return hit[1]


# ----------------------------------------------------------------------------------------- judging


@dataclass(frozen=True, eq=False)
class Samples:
    """Points of a path ahead, their plan distance (``s_m``, in the plan they belong to) and times."""

    points_m: FloatArray
    s_m: FloatArray
    times_s: FloatArray
    extra_m: FloatArray | None = None  # clearance to keep above R^s + margin (tight turns), per sample


def plan_samples(plan: VehiclePlan, s0_m: float, s1_m: float, t0_s: float, step_m: float,
                 extra: Callable[[VehiclePlan, FloatArray], FloatArray] | None = None) -> Samples:
    """Samples of ``plan`` from distance ``s0_m`` to ``s1_m``, reached at plan speed from ``t0_s``; with
    ``extra`` (plan, distances -> clearance to keep above R^s + margin: the tight-turn margin), each
    with its extra clearance."""
    s1 = min(max(s1_m, s0_m), plan.length_m)
    n = max(1, math.ceil((s1 - s0_m) / step_m))
    s = np.linspace(s0_m, s1, n + 1)
    ends = plan.cumulative_m[(plan.cumulative_m > s0_m) & (plan.cumulative_m < s1)]
    s = np.unique(np.concatenate([s, ends]))
    pts = plan.points_at(s)
    return Samples(pts, s, t0_s + (s - s0_m) / plan.speed_m_s, None if extra is None else extra(plan, s))


def tight_turn_extra_m(plan: VehiclePlan, s_m: FloatArray, turn_radius_m: float,
                       params: CorrectionParams) -> FloatArray:
    """The clearance to keep above ``R^s + margin`` at plan distances ``s_m``: ``tight_turn_margin_m``
    where the plan turns at the vehicle's turn radius, nothing where it turns no tighter than
    ``tight_turn_radii`` of it, linear in the curvature between (the turn between the chords to the
    points ``tight_turn_window_m`` either side, horizontally).
    The follower holds a turn at its own radius only with an error outward (docs/safety.md)."""
    extra_max = params.tight_turn_margin_m
    s = np.asarray(s_m, dtype=float)
    if extra_max <= 0.0 or not len(s):
        return np.zeros(len(s))
    half = params.tight_turn_window_m
    n = len(s)
    pts = plan.points_at(np.concatenate([clip(s - half, 0.0, plan.length_m), s,
                                         clip(s + half, 0.0, plan.length_m)]))[:, :2]
    back, ahead = pts[n:2 * n] - pts[:n], pts[2 * n:] - pts[n:2 * n]
    l_back, l_ahead = np.hypot(back[:, 0], back[:, 1]), np.hypot(ahead[:, 0], ahead[:, 1])
    # on a circle of radius R the chords either side of a point, each of arc h, turn by h / R
    turn = np.abs(np.arctan2(back[:, 0] * ahead[:, 1] - back[:, 1] * ahead[:, 0],
                             back[:, 0] * ahead[:, 0] + back[:, 1] * ahead[:, 1]))
    ok = np.minimum(l_back, l_ahead) > 0.25 * half  # not at the plan's ends
    chord = np.where(ok, 0.5 * (l_back + l_ahead), 1.0)
    kappa_rho = np.where(ok, turn / chord, 0.0) * turn_radius_m
    loose = 1.0 / params.tight_turn_radii  # kappa * rho of a turn at tight_turn_radii turn radii
    return extra_max * clip((kappa_rho - loose) / (1.0 - loose), 0.0, 1.0)


def _plan_grid(plan: VehiclePlan, step_m: float) -> FloatArray:
    """The whole plan's distances every ``step_m`` and at every line end (per-plan profiles)."""
    return np.unique(np.concatenate([np.arange(0.0, plan.length_m, step_m), plan.cumulative_m,
                                     [plan.length_m]]))


def _joined(link: FloatArray, t_link: FloatArray, tail: Samples) -> Samples:
    """A laid path (no extra clearance: it turns at ``turn_radius_factor``) followed by plan samples."""
    pts = np.vstack([link, tail.points_m])
    extra = None if tail.extra_m is None else np.concatenate([np.zeros(len(link)), tail.extra_m])
    return Samples(pts, np.zeros(len(pts)), np.concatenate([t_link, tail.times_s]), extra)


def sample_margins(
    samples: Samples, obstacles: ObstacleSet, neighbours: Neighbours, safety_radius_m: float, now_s: float,
    params: CorrectionParams, zones: ZoneSet | None = None,
) -> tuple[FloatArray, list[str | None]]:
    """Per sample: the smallest clearance minus what it must keep (``< 0``: unsafe), and who. With
    ``zones`` (the no-fly zones), the distance to each zone's polygon keeps ``R^s + margin`` (+ the
    tight-turn extra) as an obstacle's surface does: a path into a zone, or within ``R^s`` of it, is
    as unsafe as one into an obstacle's keep-out."""
    p, t = samples.points_m, samples.times_s
    margin = np.full(len(p), np.inf)
    who: list[str | None] = [None] * len(p)
    cols: list[FloatArray] = []
    names: list[str] = []
    extra = np.zeros(len(p)) if samples.extra_m is None else samples.extra_m
    if len(obstacles):
        cols.append(obstacles.clearance(p) - (safety_radius_m + params.margin_m) - extra[:, None])
        names.extend(obstacles.ids)
    if zones is not None and len(zones):
        cols.append(zones.distance(p) - (safety_radius_m + params.margin_m) - extra[:, None])
        names.extend(zones.ids)
    for tracks, window in ((neighbours.give_way, params.neighbour_horizon_s),
                           (neighbours.stand_on, params.stand_on_react_s)):
        for nb in tracks:
            d = np.linalg.norm(p - nb.positions_at(t), axis=1)
            gap = d - (max(safety_radius_m, nb.safety_radius_m) + params.margin_m) - extra
            gap = np.where(t - now_s <= window, gap, np.inf)
            cols.append(gap[:, None])
            names.append(nb.id)
    if cols:
        m = np.concatenate(cols, axis=1)
        margin = m.min(axis=1)
        bad = np.flatnonzero(margin < 0.0)
        if len(bad):
            arg = np.argmin(m[bad], axis=1)
            for i, j in zip(bad.tolist(), arg.tolist(), strict=True):
                who[i] = names[j]
    return margin, who


# ------------------------------------------------------------------------------------------ geometry


def state_of(own: OwnState) -> FloatArray:
    """The model (1) state ``(x, y, z, heading, pitch)`` of an autopilot report."""
    x, y, z = own.position_m
    return np.array([x, y, z, own.heading_rad, own.pitch_rad], dtype=float)


def rollout_points(state: FloatArray, controls: FloatArray, dt_s: float, limits: Limits,
                   step_m: float) -> tuple[FloatArray, FloatArray]:
    """Model (1) flown from ``state`` through ``controls`` (``(k, 2)``, ``dt_s`` each): points
    ``(n, 3)`` about ``step_m`` apart (the exact arcs) and the end state."""
    v = float(np.asarray(limits.speed_m_s))
    per = max(1, math.ceil(v * dt_s / step_m))
    pts = [state[:3].copy()]
    cur = state
    for u in controls:
        taus = dt_s * np.arange(1, per + 1) / per
        sub = np.array([step(cur, u, float(tau), limits) for tau in taus])
        pts.extend(sub[:, :3])
        cur = sub[-1]
    return np.array(pts, dtype=float), np.asarray(cur, dtype=float)


def dubins_points(
    q0: Sequence[float] | FloatArray, q1: Sequence[float] | FloatArray, vehicle: Vehicle, step_m: float,
    radius_factor: float = 1.0,
) -> FloatArray:
    """A Dubins path between two poses ``(x, y, z, heading, pitch)`` as points ``(n, 3)``: the
    horizontal path with the altitude interpolated along it when that climb is gentle (within 70 % of
    the pitch limits; the pitch at the ends is ignored), else the 3D path (~30x slower)."""
    a = [float(c) for c in q0]
    b = [float(c) for c in q1]
    rho = vehicle.turn_radius_m * radius_factor
    path2 = dubins2d((a[0], a[1], a[3]), (b[0], b[1], b[3]), rho)
    dz = b[2] - a[2]
    limit = math.tan(0.7 * (vehicle.pitch_max_rad if dz > 0 else -vehicle.pitch_min_rad))
    if abs(dz) <= 0.5 or abs(dz) <= limit * path2.length:
        xy = path2.sample(step_m)
        z = a[2] + dz * np.linspace(0.0, 1.0, len(xy))
        pts = np.column_stack([xy[:, :2], z])
    else:
        path3 = dubins3d(a, b, rho, vehicle.pitch_min_rad, vehicle.pitch_max_rad)
        pts = np.asarray(path3.sample(step_m), dtype=float)[:, :3]
    pts[0], pts[-1] = a[:3], b[:3]
    return pts


def _end_headings(q0: FloatArray, q1: FloatArray, steps: int = 8) -> list[float]:
    """Arrival headings tried at the plan's end (home: the vehicle lands there whatever its heading):
    the planned one, then the bearing from ``q0`` straight in, then that bearing turned by
    ``360 / steps`` degree steps either way."""
    bearing = math.atan2(float(q1[1] - q0[1]), float(q1[0] - q0[0]))
    out = [float(q1[3]), bearing]
    for k in range(1, steps // 2 + 1):
        for sign in (1.0, -1.0) if 2 * k < steps else (1.0,):
            out.append(math.remainder(bearing + sign * 2.0 * math.pi * k / steps, 2.0 * math.pi))
    return out


def _polyline_samples(pts: FloatArray, t0_s: float, speed: float) -> tuple[FloatArray, FloatArray]:
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    return s, t0_s + s / speed


def _vec(p: FloatArray | Sequence[float]) -> Vec3:
    return (float(p[0]), float(p[1]), float(p[2]))


def _path_line(task: str | None, pts: FloatArray, h0: float, h1: float) -> Line:
    return Line("navigation", task, _vec(pts[0]), _vec(pts[-1]), h0, h1, np.asarray(pts, dtype=float))


# -------------------------------------------------------------------------------------- re-joining


def give_up_candidates(plan: VehiclePlan, line_index: int) -> list[float]:
    """Where a vehicle that found no way back to its task re-joins: the first line of each later task
    (not a navigation leg) and the plan's end (home), in order."""
    lines = plan.lines
    cum = plan.cumulative_m
    here = lines[line_index].task
    out: list[float] = []
    seen: set[str | None] = {here}
    for k in range(line_index + 1, len(lines)):
        ln = lines[k]
        if ln.kind != "navigation" and ln.task not in seen:
            seen.add(ln.task)
            out.append(float(cum[k]))
    out.append(plan.length_m)
    return out


def rejoin_candidates(plan: VehiclePlan, line_index: int, unsafe_end_m: float,
                      params: CorrectionParams, limit: int | None = None,
                      skippable: Collection[str] = (), hold_for_orbit: bool = False) -> list[float]:
    """Plan distances where a detour may re-join, in order: Alg. 2's point first (see the module
    docstring), moved past ``unsafe_end_m``; then points of mapping lines every ``rejoin_step_m`` and
    the starts of other lines; never inside or past a close-in orbit (other than the one at
    ``line_index``, the line where the plan becomes unsafe). If the unsafe stretch runs into an orbit
    (a neighbour's track over it), its start is the one candidate (the vehicle holds off until it is
    safe: a key target must be measured), or for an orbit in ``skippable`` (an optional ring survey)
    its start and then the points past it. ``hold_for_orbit`` (the conflict is a neighbour's, on an
    orbit ahead that is not skippable): the orbit's start, not past it (the neighbour moves on; a key
    target's orbit skipped is a target unmeasured). At most ``max_candidates`` (or ``limit``:
    a detour needs only the first)."""
    cum = plan.cumulative_m
    lines = plan.lines
    n = len(lines)
    c = line_index
    cur = lines[c]
    if cur.kind == "navigation":  # the start of the next task's first line
        j = next((k for k in range(c + 1, n) if lines[k].kind != "navigation"), n)
        anchor = float(cum[j])
    elif cur.task in plan.point_tasks and hold_for_orbit and cur.task not in skippable:
        anchor = float(cum[c])  # a key target's orbit: hold off for it
    elif cur.kind == "maneuver" or cur.task in plan.point_tasks:  # the next mapping line / after the orbit
        anchor = float(cum[c + 1])
    else:  # a mapping line: past the unsafe stretch
        anchor = unsafe_end_m
    s = max(anchor, unsafe_end_m)
    length = plan.length_m
    out: list[float] = []
    most = params.max_candidates if limit is None else min(limit, params.max_candidates)
    while len(out) < most:
        if s >= length - _EPS:
            out.append(length)
            break
        k = min(int(cum.searchsorted(s, side="right")) - 1, n - 1)
        ln = lines[k]
        a, b = float(cum[k]), float(cum[k + 1])
        at_start = s - a <= _EPS
        if ln.kind == "mapping" and ln.task in plan.point_tasks:
            if at_start:
                out.append(a)
                break
            if out:
                break
            out.append(a)  # the unsafe stretch runs into the orbit: its start (not home at once)
            if ln.task not in skippable:
                break
            s = b  # an optional orbit: then past it
            continue
        if ln.kind == "mapping":
            out.append(s)
            s = min(s + params.rejoin_step_m, b)
        else:
            if at_start:
                out.append(a)
            s = b
    return out


def orbit_lap_m(line: Line, tol_m: float = 2.0) -> float | None:
    """The length of one lap of a circular orbit line (a sampled circle flown one lap or more), else
    None: the circle fitted to its points, checked at a lap from its start within ``tol_m``."""
    if line.path_m is None:
        return None
    pts = np.asarray(line.path_m, dtype=float)
    n = len(pts)
    if n < 4:
        return None
    xy = pts[:, :2]
    fit = np.column_stack([2.0 * xy, np.ones(n)])  # least squares: |p|^2 = 2 p.u + (r^2 - |u|^2)
    (ux, uy, c), *_ = np.linalg.lstsq(fit, np.sum(xy * xy, axis=1), rcond=None)
    r2 = float(c + ux * ux + uy * uy)
    if not r2 > 0.0:
        return None
    lap = 2.0 * math.pi * math.sqrt(r2)
    acc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    if float(acc[-1]) < lap - tol_m:
        return None
    at = np.array([float(np.interp(lap, acc, pts[:, i])) for i in range(3)])
    return lap if float(np.linalg.norm(at - pts[0])) <= tol_m else None


def with_orbit_lap(plan: VehiclePlan, line_index: int) -> tuple[VehiclePlan, float] | None:
    """``plan`` with one more lap at the end of the circular orbit at ``line_index`` (the points of
    its last lap flown once more: it ends where and as it did), and the lap's length; None if the line
    is no circle flown a lap or more (:func:`orbit_lap_m`)."""
    ln = plan.lines[line_index]
    lap = orbit_lap_m(ln)
    if lap is None or ln.path_m is None:
        return None
    pts = np.asarray(ln.path_m, dtype=float)
    acc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    again = pts[acc > float(acc[-1]) - lap + _EPS]
    longer = replace(ln, path_m=np.vstack([pts, again]), length_m=-1.0)
    lines = (*plan.lines[:line_index], longer, *plan.lines[line_index + 1:])
    return replace(plan, lines=lines), lap


def orbit_rejoin_candidates(plan: VehiclePlan, line_index: int, s_now_m: float, unsafe_end_m: float,
                            lap_m: float, params: CorrectionParams) -> list[float]:
    """Re-join points along the survey orbit (line ``line_index``, laps of ``lap_m``) the vehicle flies,
    for a conflict on it: points of the circle past ``unsafe_end_m`` every ``rejoin_step_m``, up to
    one lap on, each moved back by whole laps into the orbit's first lap. A go-round breaks the
    measurement (a survey is flown without a break), so the orbit from the re-join point is the whole
    survey again, flown on the same circle (the plan's orbit carries one lap more,
    :func:`with_orbit_lap`, so from any point of its first lap at least the survey is left)."""
    a = float(plan.cumulative_m[line_index])
    out: list[float] = []
    s = max(unsafe_end_m, s_now_m)
    stop = s + lap_m
    while s < stop - _EPS and len(out) < params.max_candidates:
        out.append(a + math.fmod(s - a, lap_m))
        s += params.rejoin_step_m
    return out


def _tail(plan: VehiclePlan, s_m: float) -> tuple[list[Line], list[float], int]:
    """The plan from distance ``s_m`` on: the line there cut to start at ``s_m``; (lines, pitches,
    index in ``plan`` of the first line kept)."""
    cum = plan.cumulative_m
    k = min(int(cum.searchsorted(s_m, side="right")) - 1, len(plan.lines) - 1)
    along = s_m - float(cum[k])
    ln = plan.lines[k]
    rest = list(plan.lines[k + 1:])
    pitches = list(plan.start_pitch_rad[k + 1:])
    if along <= _EPS:
        return [ln, *rest], [plan.start_pitch_rad[k], *pitches], k
    if along >= ln.length_m - _EPS:
        return rest, pitches, k + 1
    pose = plan.poses_at(np.array([s_m]))[0]
    start = _vec(pose[:3])
    if ln.path_m is None:
        cut = Line(ln.kind, ln.task, start, ln.end_m, float(pose[3]), ln.end_heading_rad)
    else:
        pts = np.asarray(ln.path_m, dtype=float)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        acc = np.concatenate([[0.0], np.cumsum(seg)])
        keep = pts[acc > along + _EPS]
        path = np.vstack([np.array(start)[None, :], keep])
        cut = Line(ln.kind, ln.task, start, ln.end_m, float(pose[3]), ln.end_heading_rad, path)
    return [cut, *rest], [float(pose[4]), *pitches], k


def _front(plan: VehiclePlan, s_m: float) -> tuple[list[Line], list[float]]:
    """The plan up to distance ``s_m``: the lines before it and the line there cut at ``s_m``."""
    cum = plan.cumulative_m
    k = min(int(cum.searchsorted(s_m, side="right")) - 1, len(plan.lines) - 1)
    along = s_m - float(cum[k])
    lines = list(plan.lines[:k])
    pitches = list(plan.start_pitch_rad[:k])
    if along <= _EPS:
        return lines, pitches
    ln = plan.lines[k]
    pose = plan.poses_at(np.array([s_m]))[0]
    end = _vec(pose[:3])
    if ln.path_m is None:
        cut = Line(ln.kind, ln.task, ln.start_m, end, ln.start_heading_rad, float(pose[3]))
    else:
        pts = np.asarray(ln.path_m, dtype=float)
        acc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        path = np.vstack([pts[acc < along - _EPS], np.array(end)[None, :]])
        cut = Line(ln.kind, ln.task, ln.start_m, end, ln.start_heading_rad, float(pose[3]), path)
    return [*lines, cut], [*pitches, plan.start_pitch_rad[k]]


def _head(plan: VehiclePlan, progress: Progress, here: FloatArray) -> tuple[list[Line], list[float]]:
    """The lines flown: those before the progress, then the current one cut there and joined to the
    vehicle's position ``here`` (same kind and task: a cut orbit still names its point task)."""
    c = progress.line_index
    lines = list(plan.lines[:c])
    pitches = list(plan.start_pitch_rad[:c])
    ln = plan.lines[c]
    pts = ln.points()
    acc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    inner = pts[(acc > _EPS) & (acc < progress.along_m - _EPS)]
    path = np.vstack([np.asarray(ln.start_m, dtype=float)[None, :], inner, here[None, :3]])
    lines.append(Line(ln.kind, ln.task, ln.start_m, _vec(here), ln.start_heading_rad, float(here[3]), path))
    pitches.append(plan.start_pitch_rad[c])
    return lines, pitches


@dataclass(frozen=True, eq=False)
class Candidate:
    """A corrected plan: lines from the vehicle's position on, and how it was found."""

    lines: tuple[Line, ...]
    pitches: tuple[float, ...]
    rejoin_m: float  # plan distance (old plan) where it re-joins
    safe: bool
    skipped_mapping_m: float  # mapping-line length left out between the progress and the re-join
    verdict_margin_m: float


@lru_cache(maxsize=8)
def _cut_order(n: int) -> tuple[tuple[int, int, int], ...]:
    """``(i + j, i, j)`` for ``i, j < n`` steps back / on from a maneuver's ends: least skipped first,
    then the most even split."""
    return tuple(sorted(((i + j, i, j) for i in range(n) for j in range(n)),
                        key=lambda t: (t[0], abs(t[1] - t[2]))))


def _mapping_stretches(plan: VehiclePlan, s0: float, s1: float) -> list[tuple[float, float]]:
    """The plan-distance intervals of area mapping lines (not close-in orbits) within ``[s0, s1]``."""
    out = []
    cum = plan.cumulative_m
    for k, ln in enumerate(plan.lines):
        if ln.kind != "mapping" or ln.task in plan.point_tasks:
            continue
        a, b = max(float(cum[k]), s0), min(float(cum[k + 1]), s1)
        if b > a:
            out.append((a, b))
    return out


def _skipped_mapping(plan: VehiclePlan, s0: float, s1: float) -> float:
    return sum(b - a for a, b in _mapping_stretches(plan, s0, s1))


_SWATH_PROBES = np.array([-0.8, -0.4, 0.0, 0.4, 0.8])  # across a swath, in half-widths


def _uncovered_mapping(
    plan: VehiclePlan, s0: float, s1: float, path_m: FloatArray, half_width_m: float, step_m: float,
) -> float:
    """Of the mapping lines between plan distances ``s0`` and ``s1`` (what :func:`_skipped_mapping`
    counts as skipped), the length whose swath the path ``path_m`` (points) flown instead does not
    cover: each stretch is probed every ``step_m`` at five points across its swath, a probe covered
    when it is within ``half_width_m`` of a point of the path (horizontally). A detour that stays near
    the line it leaves loses less than one that goes far round, though both skip the same stretch."""
    s_parts, w_parts = [], []
    for a, b in _mapping_stretches(plan, s0, s1):
        n = max(1, math.ceil((b - a) / step_m))
        s_parts.append(a + (np.arange(n) + 0.5) * ((b - a) / n))
        w_parts.append(np.full(n, (b - a) / n))
    if not s_parts:
        return 0.0
    poses = plan.poses_at(np.concatenate(s_parts))
    normal = np.column_stack([-np.sin(poses[:, 3]), np.cos(poses[:, 3])])
    probes = poses[:, None, :2] + (_SWATH_PROBES * half_width_m)[None, :, None] * normal[:, None, :]
    flat = probes.reshape(-1, 2)
    xy = np.asarray(path_m, dtype=float)[:, :2]
    d2 = (flat[:, 0, None] - xy[None, :, 0]) ** 2 + (flat[:, 1, None] - xy[None, :, 1]) ** 2
    missed = (np.min(d2, axis=1) > half_width_m * half_width_m).reshape(probes.shape[:2])
    return float(np.sum(np.concatenate(w_parts) * missed.mean(axis=1)))


# ------------------------------------------------------------------------------------------- agent side


@dataclass
class CorrectionOutcome:
    """What a correction step decided: a new plan (or None: keep it), events to log."""

    plan: VehiclePlan | None = None
    progress: Progress | None = None
    events: list[tuple[str, str, dict[str, object]]] = field(default_factory=list)
    active: bool = False


@dataclass(frozen=True, eq=False)
class Conflict:
    """The first unsafe stretch of the plan ahead (:meth:`Corrector.judge`): samples ``i1..i2`` of
    ``ahead`` have a negative margin; ``who`` (an obstacle's, a zone's or a neighbour's id) is in the way at
    ``i1``, on plan line ``line``."""

    ahead: Samples
    margin: FloatArray
    i1: int
    i2: int
    who: str | None
    line: int
    obstacle: bool  # ``who`` is an obstacle or a no-fly zone (else a neighbour)

    @property
    def s_m(self) -> float:
        """Plan distance where the conflict starts."""
        return float(self.ahead.s_m[self.i1])

    @property
    def t_s(self) -> float:
        """Time the plan reaches it."""
        return float(self.ahead.times_s[self.i1])

    def unsafe_end_m(self, step_m: float) -> float:
        """Plan distance past the unsafe stretch (one sample step beyond its last unsafe sample)."""
        return float(self.ahead.s_m[self.i2]) + step_m


@dataclass(eq=False)
class Step:
    """One correction step as it goes through the stages: the input (first ten fields), what the
    stages have found so far, and the outcome being built (``out``)."""

    now: float
    own: OwnState
    plan: VehiclePlan
    progress: Progress
    obs: ObstacleSet
    states: Mapping[str, VehicleState]
    plans: Mapping[str, PlanSummary]
    u0: tuple[float, float]  # the vehicle's current heading rate (and pitch rate): the optimiser's u_0
    s_now: float  # plan distance flown
    here: FloatArray  # the vehicle's position
    out: CorrectionOutcome = field(default_factory=lambda: CorrectionOutcome())
    nbs: Neighbours | None = None  # predict
    conflict: Conflict | None = None  # judge
    go_round: bool = False  # maneuver_cut: an obstacle conflict a detour is tried for
    giving_up: bool = False  # rejoin_points
    rejoins: list[float] = field(default_factory=list)  # rejoin_points: plan distances, in order
    state: FloatArray | None = None  # optimise: the optimiser's start state (x, y, z, heading, pitch)
    rollout: RhcResult | None = None  # optimise

    @property
    def v(self) -> float:
        return self.plan.speed_m_s

    @property
    def neighbours(self) -> Neighbours:
        return _need(self.nbs, "predict")

    @property
    def conflict_(self) -> Conflict:
        return _need(self.conflict, "judge")

    @property
    def state_(self) -> FloatArray:
        return _need(self.state, "optimise")

    @property
    def rollout_(self) -> RhcResult:
        return _need(self.rollout, "optimise")


def _need(value: _T | None, stage: str) -> _T:
    if value is None:
        raise RuntimeError(f"correction stage {stage!r} has not run on this step")
    return value


@dataclass(frozen=True)
class Stage:
    """A named stage of the correction: ``run(corrector, step)`` returns the step's outcome when it
    decides (the later stages do not run), or None to hand on."""

    name: str
    run: Callable[[Corrector, Step], CorrectionOutcome | None]


class Corrector:
    """Alg. 2 for one vehicle: state across steps (the episode, ``M``, the optimiser's warm start)."""

    def __init__(self, vehicle: Vehicle, params: CorrectionParams | None = None) -> None:
        self.vehicle = vehicle
        self.params = params or CorrectionParams()
        self.limits = Limits.of(vehicle)
        self.horizon = self.params.rhc.horizon_steps
        self.active = False
        self.optional_tasks: frozenset[str] = frozenset()  # point tasks a re-join may skip (rings)
        self._turn_extras: tuple[VehiclePlan, FloatArray, FloatArray] | None = None  # per plan, on a grid
        self.since_s: float | None = None
        self.blocked_reported = False
        self.warm: RhcResult | None = None
        self.last_heading: tuple[float, float] | None = None
        self.episodes = 0
        self.solves = 0
        self.last_detour: tuple[tuple[str | None, int], float] = ((None, 0), -math.inf)
        self._profile: tuple[tuple[object, ...], VehiclePlan, FloatArray, FloatArray] | None = None
        self._plan_arrays: dict[str, tuple[PlanSummary, LegArrays]] = {}
        self._obstacles: tuple[list[ObstacleLike], ObstacleSet] | None = None
        self._obstacles_clear: tuple[VehiclePlan, ObstacleSet, float, bool] | None = None
        # maneuver cuts that failed for obstacles alone: key -> (plan, obstacle set) they failed on
        self._cut_failed: dict[_CutKey, tuple[VehiclePlan, ObstacleSet]] = {}
        self._hold_until_s: float | None = None  # the optimiser's sequence adopted is flown until then
        # the no-fly zones (Agent.know_no_fly): every path the correction lays keeps R^s + margin from
        # them (sample_margins); the plan it judges is laid round them at adoption (route_round)
        self.zones: ZoneSet | None = None
        self._heard_since: dict[str, float] = {}  # neighbour -> when this run of hearing it began

    def _control(self, now: float, own: OwnState) -> tuple[float, float]:
        prev = self.last_heading
        self.last_heading = (now, own.heading_rad)
        if prev is None or now - prev[0] <= 0:
            return (0.0, 0.0)
        rate = math.remainder(own.heading_rad - prev[1], 2.0 * math.pi) / (now - prev[0])
        tr = self.vehicle.max_turn_rate_rad_s
        return (min(max(rate, -tr), tr), 0.0)

    def step(
        self, now: float, own: OwnState, plan: VehiclePlan, progress: Progress,
        obstacles: Sequence[ObstacleLike], states: Mapping[str, VehicleState],
        plans: Mapping[str, PlanSummary],
    ) -> CorrectionOutcome:
        """One correction step: the stages of :data:`PIPELINE` in turn, until one decides."""
        return self.run(self.begin(now, own, plan, progress, obstacles, states, plans))

    def begin(
        self, now: float, own: OwnState, plan: VehiclePlan, progress: Progress,
        obstacles: Sequence[ObstacleLike], states: Mapping[str, VehicleState],
        plans: Mapping[str, PlanSummary],
    ) -> Step:
        """The step's input (the heading rate is measured here, and who is heard since when, whatever
        the stages decide)."""
        self._hear(now, states)
        obs = self._obstacle_set(obstacles)
        here = np.asarray(own.position_m, dtype=float)
        return Step(now, own, plan, progress, obs, states, plans, self._control(now, own),
                    plan.distance_m(progress), here)

    def _hear(self, now: float, states: Mapping[str, VehicleState]) -> None:
        """When each neighbour heard within ``neighbour_stale_s`` was first heard in this run of hearing
        it (a neighbour not heard for that long is heard anew when it comes back)."""
        stale = self.params.neighbour_stale_s
        fresh = {vid for vid, s in states.items() if vid != self.vehicle.id and now - s.t_s <= stale}
        for vid in list(self._heard_since):
            if vid not in fresh:
                del self._heard_since[vid]
        for vid in fresh:
            self._heard_since.setdefault(vid, now)

    def _hold_new(self, now: float, nbs: Neighbours) -> Neighbours:
        """The stand-on tracks of neighbours first heard less than ``stand_on_hold_s`` ago, held."""
        hold = self.params.stand_on_hold_s
        new = tuple(t for t in nbs.stand_on if now - self._heard_since.get(t.id, -math.inf) < hold)
        if not new:
            return nbs
        ids = {t.id for t in new}
        return Neighbours(nbs.give_way, tuple(t for t in nbs.stand_on if t.id not in ids), nbs.held + new)

    def run(self, st: Step, stages: Sequence[Stage] | None = None) -> CorrectionOutcome:
        """``stages`` (default :data:`PIPELINE`) on ``st`` until one returns the step's outcome."""
        for stage in PIPELINE if stages is None else stages:
            done = stage.run(self, st)
            if done is not None:
                return done
        return st.out

    # ---- the stages (PIPELINE below; docs/safety.md "The correction pipeline") --------------------------

    def screen(self, st: Step) -> CorrectionOutcome | None:
        """Outside an episode: nothing can be in the way (the plan ahead clears every obstacle by more
        than the sampling could miss, every neighbour is farther than either can fly in the check
        window, from its state report alone): fly on, no track built."""
        if self.active or not self._clear_of_obstacles(st.plan, st.s_now, st.obs):
            return None
        return st.out if self._far_from_neighbours(st.here, st.v, st.now, st.states, st.plans) else None

    def predict(self, st: Step) -> CorrectionOutcome | None:
        """Neighbours' predicted tracks (:func:`neighbour_tracks`, split by the give-way rule); no
        neighbour and no obstacle: the episode (if any) is over. Outside an episode, the screen again
        with the tracks (:meth:`_clear_of_everything`)."""
        st.nbs = nbs = self._hold_new(st.now, neighbour_tracks(
            self.vehicle.id, st.now, st.states, st.plans, self.vehicle.safety_radius_m, self.params,
            self._plan_arrays))
        if not len(st.obs) and not self._zones() and not nbs.all:
            return self._finish(st.out, st.now, None)
        if not self.active and self._clear_of_everything(st.here, st.plan, st.s_now, st.obs, nbs, st.now):
            return st.out
        return None

    def judge(self, st: Step) -> CorrectionOutcome | None:
        """The plan ahead (``check_horizon_s``) against obstacles, no-fly zones and neighbours
        (:func:`sample_margins`): the first unsafe stretch is the step's :class:`Conflict`; none: the
        episode (if any) is over."""
        p = self.params
        ahead = plan_samples(st.plan, st.s_now, st.s_now + p.check_horizon_s * st.v, st.now, p.sample_step_m,
                             self._extra_at)
        margin, who = sample_margins(ahead, st.obs, st.neighbours, self.vehicle.safety_radius_m, st.now, p,
                                     self.zones)
        bad = np.flatnonzero(margin < 0.0)
        if not len(bad):
            return self._finish(st.out, st.now, None)
        i1 = int(bad[0])
        i2 = i1
        while i2 + 1 < len(margin) and margin[i2 + 1] < 0.0:
            i2 += 1
        st.conflict = Conflict(ahead, margin, i1, i2, who[i1], self._line_at(st.plan, float(ahead.s_m[i1])),
                               who[i1] in st.obs.ids or who[i1] in (self.zones.ids if self.zones else ()))
        return None

    def maneuver_cut(self, st: Step) -> CorrectionOutcome | None:
        """An obstacle conflict (not retried within ``detour_retry_s`` of the same obstacle set) on a
        maneuver between two mapping lines: one Dubins path from the first line, left as late as
        possible, to the second, re-joined as early as possible (:meth:`_maneuver_cut`). Marks the step
        for :meth:`detour` when nothing is found."""
        p, c = self.params, st.conflict_
        key = (c.who, len(st.obs))
        retry = key != self.last_detour[0] or st.now - self.last_detour[1] >= p.detour_retry_s
        if not (p.detour and c.who in st.obs.ids and retry):
            return None
        self.last_detour = (key, st.now)
        st.go_round = True
        cut = self._maneuver_cut(st.now, st.plan, st.progress, state_of(st.own), c.line, st.obs,
                                 st.neighbours)
        return None if cut is None else self._take(st, cut)

    def detour(self, st: Step) -> CorrectionOutcome | None:
        """After :meth:`maneuver_cut` found nothing: a detour round the obstacle (:meth:`_detour`); on a
        navigation leg also the leg itself by its next shortest Dubins words (:meth:`_reroute_leg`); on
        a mapping line also turning onto the next line before the obstacle or joining this one after it
        (``turn_early``). The least added length + ``detour_skip_weight`` x mapping left uncovered."""
        if not st.go_round:
            return None
        p, c = self.params, st.conflict_
        now, plan, progress, obs, nbs = st.now, st.plan, st.progress, st.obs, st.neighbours
        state = state_of(st.own)
        found = self._detour(now, plan, progress, state, c.ahead, c.i1, c.who or "", obs, nbs)
        kind = plan.lines[c.line].kind
        others: list[tuple[VehiclePlan, Progress, float, float] | None] = []
        if kind == "navigation":
            others = [self._reroute_leg(now, plan, progress, c.line, obs, nbs)]
        elif p.turn_early and kind == "mapping":
            others = [self._maneuver_cut(now, plan, progress, state, c.line + 1, obs, nbs,
                                         leave_by_m=c.s_m - p.sample_step_m),
                      self._maneuver_cut(now, plan, progress, state, c.line - 1, obs, nbs,
                                         join_after_m=c.unsafe_end_m(p.sample_step_m))]
        if others:
            options = [o for o in (found, *others) if o is not None]
            if options:
                found = min(options, key=lambda o: o[0].length_m + p.detour_skip_weight * o[3])
        return None if found is None else self._take(st, found)

    def neighbour_turn(self, st: Step) -> CorrectionOutcome | None:
        """Outside an episode, a neighbour conflict within reach on the turn between two mapping lines:
        turn onto the next line just before it (:meth:`_neighbour_turn`), even from the mapping line
        before the turn, where the optimiser would wait for the turn to start."""
        p, c = self.params, st.conflict_
        if self.active or self._far(st) or not p.neighbour_turn_early or c.obstacle:
            return None
        cut = self._neighbour_turn(st.now, st.plan, st.progress, state_of(st.own), c.line, c.s_m,
                                   c.unsafe_end_m(p.sample_step_m), st.obs, st.neighbours)
        return None if cut is None else self._take(st, cut)

    def wait(self, st: Step) -> CorrectionOutcome | None:
        """Outside an episode, not yet: a conflict beyond the optimiser's reach (a detour may appear, a
        neighbour re-plans too), or past the end of the mapping line being flown (the optimiser would cut
        the line) unless it is an obstacle within ``react_turn_radii`` x (2 rho + R^s + margin)."""
        if self.active:
            return None
        p, c = self.params, st.conflict_
        k1 = c.line
        between = (_skipped_mapping(st.plan, st.s_now, float(st.plan.cumulative_m[k1]))
                   if k1 > st.progress.line_index else 0.0)
        veh = self.vehicle
        room_m = p.react_turn_radii * (2.0 * veh.turn_radius_m + veh.safety_radius_m + p.margin_m)
        wait_for_line = between > p.sample_step_m and (not c.obstacle or c.s_m - st.s_now > room_m)
        return st.out if self._far(st) or wait_for_line else None

    def open_episode(self, st: Step) -> CorrectionOutcome | None:
        """An optimiser episode starts (``correction_started``): ``M`` back to ``rhc.horizon_steps``,
        no warm start, no sequence held."""
        c = st.conflict_
        if not self.active:
            self.active, self.since_s, self.blocked_reported = True, st.now, False
            self._hold_until_s = None
            self.horizon = self.params.rhc.horizon_steps
            self.warm = None
            self.episodes += 1
            st.out.events.append(("correction_started", c.who or "", {
                "in_s": c.t_s - st.now, "margin_m": float(c.margin[c.i1]),
                "line_kind": st.plan.lines[st.progress.line_index].kind}))
        st.out.active = True
        return None

    def rejoin_points(self, st: Step) -> CorrectionOutcome | None:
        """The re-join candidates (:func:`rejoin_candidates`, Alg. 2's rule by line kind; a neighbour
        over an orbit ahead holds the vehicle before it), or, unsafe for ``give_up_after_s``, the next
        task's start or home (:func:`give_up_candidates`)."""
        p, c, plan = self.params, st.conflict_, st.plan
        st.giving_up = self.since_s is not None and st.now - self.since_s >= p.give_up_after_s
        hold = not c.obstacle and c.line > st.progress.line_index
        on_orbit = (p.rejoin_along_orbit and not c.obstacle and c.line == st.progress.line_index
                    and survey_orbit(plan, st.progress, self.optional_tasks) is not None)
        longer = with_orbit_lap(plan, c.line) if on_orbit and not st.giving_up else None
        if st.giving_up:
            cands = give_up_candidates(plan, c.line)
        elif longer is not None:
            st.plan, lap = longer  # the same up to the orbit's end: distances and progress hold
            cands = orbit_rejoin_candidates(st.plan, c.line, st.s_now, c.unsafe_end_m(p.sample_step_m),
                                            lap, p)
        else:
            cands = rejoin_candidates(plan, c.line, c.unsafe_end_m(p.sample_step_m), p,
                                      skippable=self.optional_tasks, hold_for_orbit=hold)
        st.rejoins = cands or [plan.length_m]
        return None

    def optimise(self, st: Step) -> CorrectionOutcome | None:
        """The receding-horizon optimiser (:func:`companion.rhc.solve`, horizon ``M``) from the vehicle's
        state towards the first re-join point, keeping ``R^s + margin``; infeasible: ``R^s`` alone;
        infeasible again: ``correction_no_safe_rollout`` (the sequence of largest clearance is flown)."""
        p = self.params
        rs = self.vehicle.safety_radius_m
        target = st.plan.poses_at(np.array([st.rejoins[0]]))[0]
        st.state = state = state_of(st.own)
        rhc_p = replace(p.rhc, horizon_steps=self.horizon)
        nb_list = list(st.neighbours.all)
        nb_wide = [replace_sep(nb, p.margin_m) for nb in nb_list]
        res = solve(state, self.limits, target[:3], st.obs, nb_wide, rs + p.margin_m, st.now, rhc_p,
                    current_control=st.u0, own_id=self.vehicle.id, warm_start=self.warm, zones=self.zones)
        self.solves += 1
        if not res.feasible:
            res = solve(state, self.limits, target[:3], st.obs, nb_list, rs, st.now, rhc_p,
                        current_control=st.u0, own_id=self.vehicle.id, zones=self.zones)
            self.solves += 1
            if not res.feasible:
                st.out.events.append(("correction_no_safe_rollout", self.vehicle.id,
                                      {"min_clearance_m": float(res.min_clearance_m)}))
        self.warm = res if res.feasible else None
        st.rollout = res
        return None

    def rejoin(self, st: Step) -> CorrectionOutcome | None:
        """The optimiser's first step, then a Dubins path to the first re-join candidate whose new plan
        (path + ``rejoin_check_s`` of plan after it) is safe, skipping at most ``skip_slack_m`` +
        ``skip_growth_m_s`` x the episode's age more mapping than the first: the plan replaced, the
        episode over (``correction_done``; ``correction_gave_up`` when giving up)."""
        p, c, res, state = self.params, st.conflict_, st.rollout_, st.state_
        now, plan, progress = st.now, st.plan, st.progress
        out = st.out
        step_pts, step_end = rollout_points(state, res.controls[:1], p.rhc.dt_s, self.limits, p.sample_step_m)
        best = self._try_candidates(now, plan, progress, state, step_pts, step_end, st.rejoins, st.obs,
                                    st.neighbours, any_skip=st.giving_up)
        if best is None:
            return None
        if st.giving_up:
            out.events.append(("correction_gave_up", c.who or "", {
                "unsafe_for_s": float(now - (self.since_s or now)),
                "skipped_mapping_m": float(best.skipped_mapping_m),
                "task": self._mapping_task(plan, progress.line_index)}))
        out.plan, out.progress = self._assemble(plan, progress, state, best)
        out.events.append(("correction_done", self.vehicle.id, {
            "rejoin_m": float(best.rejoin_m - st.s_now), "horizon_steps": self.horizon,
            "skipped_mapping_m": float(best.skipped_mapping_m),
            "duration_s": float(now - (self.since_s or now)),
            "cause": c.who or "", "task": self._mapping_task(plan, progress.line_index)}))
        out.active = False
        self.active = False
        return out

    def fallback(self, st: Step) -> CorrectionOutcome | None:
        """Still unsafe: fly the optimiser's whole sequence, then the Dubins path to the first candidate.
        Once blocked (``blocked_report_s``) with ``hold_fallback``, a sequence adopted is flown to its end
        (it was judged safe) unless the plan now conflicts before that: one re-plan per sequence."""
        p, c, res, state = self.params, st.conflict_, st.rollout_, st.state_
        now = st.now
        dt = p.rhc.dt_s
        blocked = self.since_s is not None and now - self.since_s >= p.blocked_report_s
        holding = (p.hold_fallback and blocked and self._hold_until_s is not None
                   and now < self._hold_until_s - _EPS and c.t_s > self._hold_until_s)
        if holding:
            return None
        seq_pts, seq_end = rollout_points(state, res.controls, dt, self.limits, p.sample_step_m)
        fb = self._candidate(st.plan, st.s_now, seq_pts, seq_end, st.rejoins[0], now, st.obs, st.neighbours,
                             judge=False, pre_heading0=float(state[3]), pre_pitch0=float(state[4]))
        self._hold_until_s = None
        if fb is not None:
            st.out.plan, st.out.progress = self._assemble(st.plan, st.progress, state, fb)
            if res.feasible:
                self._hold_until_s = now + dt * len(res.controls)
        return None

    def escalate(self, st: Step) -> CorrectionOutcome | None:
        """The next step tries with ``M + 1`` (up to ``max_horizon_steps``); unsafe for
        ``blocked_report_s``: ``correction_blocked`` (once per episode). Ends the step."""
        p = self.params
        self.horizon = min(self.horizon + 1, p.max_horizon_steps)
        since = st.now if self.since_s is None else self.since_s
        if st.now - since >= p.blocked_report_s and not self.blocked_reported:
            self.blocked_reported = True
            st.out.events.append(("correction_blocked", st.conflict_.who or "", {
                "unsafe_for_s": float(st.now - since),
                "min_clearance_m": float(st.rollout_.min_clearance_m)}))
        return st.out

    def _far(self, st: Step) -> bool:
        """The conflict is beyond ``react_turn_radii`` x (2 rho + R^s + margin) + the optimiser's reach."""
        p = self.params
        react_m = p.react_turn_radii * (2.0 * self.vehicle.turn_radius_m + self.vehicle.safety_radius_m
                                        + p.margin_m) + st.v * p.rhc.dt_s * p.max_horizon_steps
        return st.conflict_.s_m - st.s_now > react_m

    def _take(self, st: Step, found: tuple[VehiclePlan, Progress, float, float]) -> CorrectionOutcome:
        c = st.conflict_
        return self._take_detour(st.out, st.now, st.plan, found, c.who, c.t_s, c.line)

    def _obstacle_set(self, obstacles: Sequence[ObstacleLike]) -> ObstacleSet:
        """The known obstacles as arrays, built again only when the list holds other objects."""
        obstacles = list(obstacles)
        hit = self._obstacles
        if hit is None or len(hit[0]) != len(obstacles) or any(
                a is not b for a, b in zip(hit[0], obstacles, strict=True)):
            hit = (obstacles, ObstacleSet.of(obstacles))
            self._obstacles = hit
        return hit[1]

    def _clear_of_everything(self, here: FloatArray, plan: VehiclePlan, s_now: float, obs: ObstacleSet,
                             nbs: Neighbours, now: float) -> bool:
        """A conservative test that the check ahead would find nothing (so it can be skipped; the
        outcome is the same): every obstacle clears the plan ahead by more than the sampling could
        miss (a clearance profile of the plan, computed once per plan and obstacle set), and every
        neighbour stays further from here than this vehicle can fly by then (``|own(t) - nb(t)| >=
        |here - nb(t)| - V (t - now)``)."""
        p = self.params
        v = plan.speed_m_s
        rs = self.vehicle.safety_radius_m
        if not self._clear_of_obstacles(plan, s_now, obs):
            return False
        for tracks, window in ((nbs.give_way, p.neighbour_horizon_s), (nbs.stand_on, p.stand_on_react_s)):
            if not tracks:
                continue
            dt = np.arange(0.0, min(window, p.check_horizon_s) + 1.0, 1.0)
            for nb in tracks:
                d = np.linalg.norm(nb.positions_at(now + dt) - here, axis=1)
                sep = max(rs, nb.safety_radius_m) + p.margin_m
                slack = 0.5 * (v + nb.max_speed_m_s()) + p.sample_step_m
                if float((d - v * dt).min()) <= sep + slack:
                    return False
        return True

    def _zones(self) -> int:
        return 0 if self.zones is None else len(self.zones)

    def _clear_of_obstacles(self, plan: VehiclePlan, s_now: float, obs: ObstacleSet) -> bool:
        """The static half of :meth:`_clear_of_everything`: the obstacles and the no-fly zones (True
        without either)."""
        if not len(obs) and not self._zones():
            return True
        last = self._obstacles_clear
        if last is not None and last[0] is plan and last[1] is obs and last[2] == s_now:
            return last[3]
        p = self.params
        grid, prof = self._clearance_profile(plan, obs)
        lo = max(int(grid.searchsorted(s_now, side="right")) - 1, 0)
        hi = int(grid.searchsorted(s_now + p.check_horizon_s * plan.speed_m_s, side="left")) + 1
        clear = float(prof[lo:hi + 1].min()) > p.sample_step_m
        self._obstacles_clear = (plan, obs, s_now, clear)
        return clear

    def _extra_at(self, plan: VehiclePlan, s_m: FloatArray) -> FloatArray:
        """:func:`tight_turn_extra_m` of ``plan`` at distances ``s_m``, interpolated from its values on a
        grid (every ``sample_step_m`` and the line ends), computed once per plan."""
        hit = self._turn_extras
        if hit is None or hit[0] is not plan:
            grid = _plan_grid(plan, self.params.sample_step_m)
            hit = (plan, grid, tight_turn_extra_m(plan, grid, self.vehicle.turn_radius_m, self.params))
            self._turn_extras = hit
        return np.interp(s_m, hit[1], hit[2])

    def _clearance_profile(self, plan: VehiclePlan, obs: ObstacleSet) -> tuple[FloatArray, FloatArray]:
        """``(plan distances, clearance - (R^s + margin))``: the plan's clearance from the known
        obstacles and the no-fly zones every ``sample_step_m`` and at every line end, computed once per
        plan, obstacle set and zones."""
        hit = self._profile
        if hit is None or hit[0][0] is not obs or hit[0][1] is not self.zones or hit[1] is not plan:
            p = self.params
            grid = _plan_grid(plan, p.sample_step_m)
            pts = plan.points_at(grid)
            clear = np.full(len(grid), np.inf)
            if len(obs):
                clear = np.min(obs.clearance(pts), axis=1)
            if self.zones is not None and len(self.zones):
                clear = np.minimum(clear, np.min(self.zones.distance(pts), axis=1))
            prof = clear - (self.vehicle.safety_radius_m + p.margin_m) - self._extra_at(plan, grid)
            hit = ((obs, self.zones), plan, grid, prof)
            self._profile = hit
        return hit[2], hit[3]

    def _far_from_neighbours(self, here: FloatArray, v: float, now: float,
                             states: Mapping[str, VehicleState], plans: Mapping[str, PlanSummary]) -> bool:
        """A cheaper bound of the neighbour half of :meth:`_clear_of_everything`, from the state reports
        alone (no track built): a neighbour reported at ``p0`` at ``t0`` is within ``V_n (t - t0)`` of it,
        ``V_n`` its track's fastest segment; True only if that passes for every neighbour."""
        p = self.params
        own_id = self.vehicle.id
        for vid, st, sep_nb in heard_neighbours(own_id, now, states, self.vehicle.safety_radius_m, p):
            sep = sep_nb + p.margin_m
            p0 = st.position_m
            vb = math.nan
            plan = plans.get(vid)
            if plan is not None:
                legs = plan_arrays(vid, plan, self._plan_arrays)
                ts, ps, vmax = legs.times_s, legs.points_m, legs.max_speed_m_s
                i = int(ts.searchsorted(st.t_s, side="right"))
                if i < len(ts):
                    vb = max(vmax, math.dist(ps[i], p0) / float(ts[i] - st.t_s))
            if math.isnan(vb):  # no plan ahead of the report: straight on at its velocity
                vb = math.hypot(*st.velocity_m_s)
            window = p.neighbour_horizon_s if gives_way(own_id, vid) else p.stand_on_react_s
            w = min(window, p.check_horizon_s) + 1.0
            age = max(now - st.t_s, 0.0)
            bound = math.dist(p0, here) - vb * (age + w) - v * w
            if not bound > sep + 0.5 * (v + vb) + p.sample_step_m:
                return False
        return True

    def _tail_end(self, plan: VehiclePlan, s_r: float) -> float:
        """How far past a re-join point the plan must be safe too: ``rejoin_check_s`` of flight, but
        not beyond the end of the line re-joined (a conflict on a later line gets its own correction;
        adjacent mapping lines near one obstacle would otherwise make every re-join look unsafe)."""
        k = self._line_at(plan, s_r)
        end = float(plan.cumulative_m[k + 1])
        if end - s_r < self.params.sample_step_m and k + 1 < len(plan.lines):  # at a line's start
            end = float(plan.cumulative_m[k + 2])
        return min(s_r + self.params.rejoin_check_s * plan.speed_m_s, end)

    @classmethod
    def _same_mapping_line(cls, plan: VehiclePlan, s_a: float, s_b: float) -> bool:
        """Plan distances ``s_a`` and ``s_b`` are on one area mapping line."""
        k = cls._line_at(plan, s_a)
        ln = plan.lines[k]
        return (ln.kind == "mapping" and ln.task not in plan.point_tasks
                and s_b <= float(plan.cumulative_m[k + 1]) + _EPS)

    @staticmethod
    def _mapping_task(plan: VehiclePlan, k: int) -> str | None:
        """The area whose lines a conflict on line ``k`` is about: ``k``'s task if it is a mapping or
        maneuver line, else that of the first mapping line after it (a detour from a transit into an
        area); None if there is none."""
        for ln in plan.lines[k:]:
            if ln.kind in ("mapping", "maneuver") and ln.task not in plan.point_tasks:
                return ln.task
        return None

    @staticmethod
    def _line_at(plan: VehiclePlan, s_m: float) -> int:
        k = int(plan.cumulative_m.searchsorted(s_m, side="right")) - 1
        return min(max(k, 0), len(plan.lines) - 1)

    def _leave_after_orbits(self, plan: VehiclePlan, s_d: float, s_c: float) -> float:
        """Where a detour round a conflict at ``s_c`` may leave the plan: ``s_d``, or the end of a key
        target's orbit between the two (a detour that left inside it would cut the orbit short, and
        the target go unmeasured; its re-join is never inside one either: :func:`rejoin_candidates`).
        Optional orbits (ring surveys) may be cut."""
        cum = plan.cumulative_m
        for k in range(self._line_at(plan, s_d), self._line_at(plan, s_c)):
            ln = plan.lines[k]
            if ln.kind == "mapping" and ln.task in plan.point_tasks and ln.task not in self.optional_tasks:
                s_d = max(s_d, float(cum[k + 1]))
        return s_d

    def _detour(
        self, now: float, plan: VehiclePlan, progress: Progress, state: FloatArray, ahead: Samples, i1: int,
        oid: str, obs: ObstacleSet, nbs: Neighbours,
    ) -> tuple[VehiclePlan, Progress, float, float] | None:
        """A detour round obstacle ``oid``: leave the plan ``D`` before its closest approach, hold a
        circle round it (or, when the vehicle cannot hold the keep-out circle, pass the point abeam it on
        that circle: ``detour_tangent``), either side, re-join ``D`` after it (Alg. 2's re-join rule).
        Of the safe candidates over ``D`` = chord + ``detour_turn_in`` turn radii, the least added
        length + ``detour_skip_weight`` x mapping left uncovered wins. Returns ``(plan, progress,
        mapping skipped, mapping uncovered)``; None if none is safe."""
        p = self.params
        rs = self.vehicle.safety_radius_m
        rho = self.vehicle.turn_radius_m
        col = obs.ids.index(oid)
        one = obs.subset(np.arange(len(obs)) == col)
        clear = one.clearance(ahead.points_m)[:, 0]
        # the closest approach of the pass that conflicts first (from i1 on, until the plan is clear of
        # this obstacle again): not a closer pass later in the horizon, whose detour would leave the
        # plan after this one (and leave the first pass unsafe)
        keep_m = rs + p.margin_m + (0.0 if ahead.extra_m is None else ahead.extra_m)
        clear_again = np.flatnonzero((clear >= keep_m)[i1 + 1:])
        end = i1 + 1 + int(clear_again[0]) if len(clear_again) else len(clear)
        ic = i1 + int(np.argmin(clear[i1:end]))
        s_c = float(ahead.s_m[ic])
        pose_c = plan.poses_at(np.array([s_c]))[0]
        h = float(pose_c[3])
        normal = np.array([-math.sin(h), math.cos(h)])
        need = rs + p.margin_m + p.detour_extra_m
        if one.n_spheres:
            c = one.sphere_center_m[0]
            dz = float(pose_c[2] - c[2])
            reach = float(one.sphere_radius_m[0]) + need
            r_req = math.sqrt(max(reach * reach - dz * dz, 0.0))
            cxy = c[:2]
        else:
            cxy = one.cyl_xy_m[0]
            r_req = float(one.cyl_radius_m[0]) + need
        if r_req <= 0.0:
            return None
        e = float((cxy - pose_c[:2]) @ normal)  # > 0: the obstacle is left of the line
        sides = (-1.0, 1.0) if e > 0 else (1.0, -1.0)
        tangent = np.array([math.cos(h), math.sin(h)])
        s_now = plan.distance_m(progress)
        k_c = self._line_at(plan, s_c)
        best: tuple[float, VehiclePlan, Progress, float, float] | None = None
        # rounds: the tight circle with Alg. 2's re-join point, then with later re-join points (a plan
        # that passes the obstacle again just after the first point: a U-turn round a tower at a line's
        # end), then a circle 1.3 times larger; a round is tried only while nothing sensible is found
        picks = p.detour_rejoins
        rounds = [(1.0, k) for k in picks] + [(1.3, picks[0])]
        for r_i, (grow, pick) in enumerate(rounds):
            r_req_g = r_req * grow
            specs: list[tuple[float, float, float, FloatArray, FloatArray, FloatArray]] = []
            for f in p.detour_turn_in:
                for side in sides:
                    lateral = side * e  # the centre's offset from the line towards this side (< 0: away)
                    chord = math.sqrt(max(r_req_g * r_req_g - lateral * lateral, 0.0))
                    d = chord + f * rho
                    rejoins = rejoin_candidates(plan, k_c, s_c + d, p, limit=pick + 1)
                    if len(rejoins) <= pick or (pick > 0 and (
                            plan.lines[k_c].kind == "navigation"
                            or not self._same_mapping_line(plan, rejoins[0], rejoins[pick]))):
                        continue  # a later point only in an area, further along the line re-joined
                    s_r, s_d = rejoins[pick], self._leave_after_orbits(plan, s_c - d, s_c)
                    r_arc = max(r_req_g, p.turn_radius_factor * rho)  # a circle the vehicle can hold
                    a = np.radians(np.arange(-p.detour_arc_deg, p.detour_arc_deg + 1e-9, 5.0))
                    xy = cxy + r_arc * (np.cos(a)[:, None] * side * normal + np.sin(a)[:, None] * tangent)
                    arc = np.column_stack([xy, np.full(len(a), pose_c[2])])
                    d_end = [math.cos(a[k]) * tangent - side * math.sin(a[k]) * normal for k in (0, -1)]
                    w0 = np.array([*arc[0], math.atan2(d_end[0][1], d_end[0][0]), 0.0])
                    w1 = np.array([*arc[-1], math.atan2(d_end[1][1], d_end[1][0]), 0.0])
                    specs.append((f, s_d, s_r, w0, arc, w1))
                    if p.detour_tangent and r_arc > r_req_g + 1e-6:
                        # the vehicle cannot hold the circle itself: a bump that touches it abeam
                        # the obstacle (its turns, wider than the circle, stay outside it) keeps the
                        # swath nearer the obstacle, and is shorter, than holding the wider circle
                        ab = np.array([*(cxy + r_req_g * side * normal), pose_c[2]])
                        wt = np.array([*ab, h, 0.0])
                        specs.append((f, s_d, s_r, wt, ab[None, :], wt))
            if not specs:
                continue
            ends = self._via_ends_all(now, plan, state, s_now, [(sp[1], sp[2]) for sp in specs])
            q0s = np.array([e_[0] for e_ in ends] + [sp[5] for sp in specs])
            q1s = np.array([sp[3] for sp in specs] + [e_[3] for e_ in ends])
            links = self._links(q0s, q1s)
            n = len(specs)
            stop = False
            for c, (f, s_d, s_r, w0, arc, w1) in enumerate(specs):
                new_f = c == 0 or specs[c - 1][0] != f
                if (r_i > 0 and new_f and best is not None
                        and best[1].length_m - plan.length_m < 2.0 * math.pi * r_req):
                    stop = True  # an earlier round gave a sensible detour
                    break
                into, out_of = links[c], links[n + c]
                if into is None or out_of is None:
                    continue
                cand = self._via(now, plan, progress, ends[c], (w0, arc, w1), s_r, obs, nbs, (into, out_of))
                if cand is None:
                    continue
                new, prog = cand
                skipped = _skipped_mapping(plan, max(s_d, s_now), s_r)
                lost = _uncovered_mapping(plan, max(s_d, s_now), s_r, np.vstack([into, arc, out_of]),
                                          0.5 * self.vehicle.swath_width_m, 2.0 * p.sample_step_m)
                score = new.length_m + p.detour_skip_weight * lost  # coverage lost weighs more
                if best is None or score < best[0]:
                    best = (score, new, prog, skipped, lost)
            if stop:
                break
        return None if best is None else (best[1], best[2], best[3], best[4])

    def _maneuver_cut(
        self, now: float, plan: VehiclePlan, progress: Progress, state: FloatArray, k: int, obs: ObstacleSet,
        nbs: Neighbours, leave_by_m: float = math.inf, join_after_m: float = -math.inf,
    ) -> tuple[VehiclePlan, Progress, float, float] | None:
        """An obstacle in the way of maneuver line ``k`` (between two mapping lines): leave the mapping
        line before it as late as possible and re-join the one after it as early as possible by one
        Dubins path (Alg. 2's maneuver rule), the pair that skips the least mapping line first; None if
        the conflict is not on such a maneuver or nothing within ``maneuver_cut_max_m`` is safe. The
        paths are the shortest Dubins words; when none of them will do, the next shortest ones in turn
        (``maneuver_cut_words``)."""
        p = self.params
        lines = plan.lines
        if not (0 < k < len(lines) - 1 and lines[k].kind == "maneuver"
                and lines[k - 1].kind == "mapping" and lines[k + 1].kind == "mapping"
                and lines[k - 1].task not in plan.point_tasks and lines[k + 1].task not in plan.point_tasks):
            return None
        cum = plan.cumulative_m
        s_now = plan.distance_m(progress)
        a_end, b_start = float(cum[k]), float(cum[k + 1])
        lo = max(float(cum[k - 1]), s_now + 2.0 * plan.speed_m_s)
        hi = float(cum[k + 2]) - p.sample_step_m
        step_m = p.maneuver_cut_step_m
        n = int(p.maneuver_cut_max_m // step_m) + 1
        pairs = _cut_order(n)
        # the same cut of the same plan among the same obstacles failed before for obstacles alone
        # (no neighbour was the only reason): it fails again whatever the neighbours do (they only
        # add constraints), so it is not laid again every retry
        fail_key = (k, leave_by_m, join_after_m, lo, hi)
        failed = self._cut_failed.get(fail_key)
        if failed is not None and failed[0] is plan and failed[1] is obs:
            return None
        # a re-join point whose line ahead (as far as it is checked) passes an obstacle cannot be safe:
        # such points are not tried (when the next line passes the obstacle too, the tries would
        # otherwise all go to the points before it, the fewest skipped first)
        tail_bad: dict[int, bool] = {}
        if len(obs):
            grid, prof = self._clearance_profile(plan, obs)
            for j in range(n):
                s_r = b_start + j * step_m
                g0 = int(grid.searchsorted(s_r, side="left"))
                g1 = int(grid.searchsorted(self._tail_end(plan, s_r), side="right"))
                tail_bad[j] = g1 > g0 and float(prof[g0:g1].min()) < 0.0
        chosen: list[tuple[float, float]] = []
        for _, i, j in pairs:
            s_d, s_r = a_end - i * step_m, b_start + j * step_m
            if (s_d < lo or s_r > hi or s_d > leave_by_m or s_r < join_after_m
                    or tail_bad.get(j, False)):
                continue
            chosen.append((s_d, s_r))
            if len(chosen) >= p.maneuver_cut_tries:
                break
        if not chosen:
            self._remember_failed_cut(fail_key, plan, obs)
            return None
        sd_arr = np.array([c[0] for c in chosen])
        sr_arr = np.array([c[1] for c in chosen])
        q0s = plan.poses_at(sd_arr)
        q1s = plan.poses_at(sr_arr)
        q0s[:, 4] = q1s[:, 4] = 0.0
        by_neighbour = False  # some candidate failed for a neighbour alone
        # the shortest link of each pair first; if none of them will do, the next shortest words (the
        # other way round: a loop the shortest word swings through the obstacle may clear it the other way)
        blocked = [True] * len(chosen)  # by an obstacle on the shortest link: worth another word
        for rank in range(p.maneuver_cut_words):
            links = self._links(q0s, q1s, rank=rank)
            link_ok = self._links_clear(links, obs)
            if rank == 0:
                blocked = [ln is not None and not ok for ln, ok in zip(links, link_ok, strict=True)]
            for c, (s_d, s_r) in enumerate(chosen):
                link = links[c]
                if link is None or not link_ok[c] or (rank and not blocked[c]):
                    continue
                new, nb_only = self._splice(now, plan, s_now, s_d, s_r, link, (q0s[c], q1s[c]), lines[k].task,
                                            obs, nbs, neighbour_blame=not by_neighbour)
                by_neighbour = by_neighbour or nb_only
                if new is None:
                    continue
                lost = _uncovered_mapping(plan, s_d, s_r, link, 0.5 * self.vehicle.swath_width_m,
                                          2.0 * p.sample_step_m)
                return new, progress, _skipped_mapping(plan, s_d, s_r), lost
            if not any(blocked):
                break  # no shortest link met an obstacle: another word is no answer to a neighbour's plan
        if not by_neighbour:
            self._remember_failed_cut(fail_key, plan, obs)
        return None

    def _take_detour(
        self, out: CorrectionOutcome, now: float, plan: VehiclePlan,
        found: tuple[VehiclePlan, Progress, float, float], cause: str | None, at_s: float, k1: int,
    ) -> CorrectionOutcome:
        """Fly ``found`` (a detour, maneuver cut or leg re-route: plan, progress, mapping skipped,
        mapping left uncovered) in place of ``plan``, whose line ``k1`` met ``cause`` at time ``at_s``:
        the outcome, with its ``detour`` event (an optimiser episode in course ends with it)."""
        out.plan, out.progress = found[0], found[1]
        out.events.append(("detour", cause or "", {
            "in_s": at_s - now, "line_kind": plan.lines[k1].kind,
            "added_m": float(found[0].length_m - plan.length_m), "skipped_mapping_m": found[2],
            "uncovered_mapping_m": found[3], "task": self._mapping_task(plan, k1)}))
        self._finish(out, now, None)
        return out

    def _neighbour_turn(
        self, now: float, plan: VehiclePlan, progress: Progress, state: FloatArray, k1: int, s_i1: float,
        s_i2: float, obs: ObstacleSet, nbs: Neighbours,
    ) -> tuple[VehiclePlan, Progress, float, float] | None:
        """A neighbour conflict on the turn between two mapping lines (on the maneuver ``k1``, or from
        the end of the mapping line ``k1`` into the maneuver after it): fly the line on until just before
        the conflict and turn onto the next line from there (:meth:`_maneuver_cut` with ``leave_by_m``),
        where the optimiser, starting from here, would re-join past the conflict and drop the rest of
        the line as well. None if the conflict is elsewhere or no such turn is safe."""
        lines = plan.lines
        cum = plan.cumulative_m
        if lines[k1].kind == "maneuver":
            k = k1
        elif (lines[k1].kind == "mapping" and k1 + 1 < len(lines) and lines[k1 + 1].kind == "maneuver"
              and s_i2 >= float(cum[k1 + 1])):
            k = k1 + 1
        else:
            return None
        return self._maneuver_cut(now, plan, progress, state, k, obs, nbs,
                                  leave_by_m=s_i1 - self.params.sample_step_m)

    def _links_clear(self, links: Sequence[FloatArray | None], obs: ObstacleSet) -> list[bool]:
        """Which links keep ``R^s`` + margin from the known obstacles (None: not laid), all at once."""
        laid = [ln for ln in links if ln is not None]
        if not laid or not len(obs):
            return [ln is not None for ln in links]
        need = self.vehicle.safety_radius_m + self.params.margin_m
        clear = np.min(obs.clearance(np.vstack(laid)), axis=1) - need
        starts = np.concatenate([[0], np.cumsum([len(ln) for ln in laid])[:-1]])
        ok_laid = iter(np.minimum.reduceat(clear, starts) >= 0.0)
        return [ln is not None and bool(next(ok_laid)) for ln in links]

    def _reroute_leg(
        self, now: float, plan: VehiclePlan, progress: Progress, k: int, obs: ObstacleSet, nbs: Neighbours,
    ) -> tuple[VehiclePlan, Progress, float, float] | None:
        """An obstacle in the way of navigation leg ``k``: the same leg (from where the vehicle can still
        leave it to its end) by the next shortest Dubins words, the other way round; nothing of the
        mapping lines either side is skipped. The first safe one (its tail checked like a re-join), or
        None."""
        p = self.params
        lines = plan.lines
        if not (0 <= k < len(lines) and lines[k].kind == "navigation") or p.maneuver_cut_words < 2:
            return None
        cum = plan.cumulative_m
        v = plan.speed_m_s
        s_now = plan.distance_m(progress)
        s_d, s_r = max(float(cum[k]), s_now + 2.0 * v), float(cum[k + 1])
        if s_r - s_d < p.sample_step_m:
            return None
        q = plan.poses_at(np.array([s_d, s_r]))
        q0s, q1s = q[:1].copy(), q[1:].copy()
        q0s[:, 4] = 0.0
        if k + 1 < len(lines) and lines[k + 1].kind != "navigation":
            q1s[:, 4] = 0.0
        for rank in range(1, p.maneuver_cut_words):
            link = self._links(q0s, q1s, rank=rank)[0]
            if link is None or not self._links_clear([link], obs)[0]:
                continue
            new, _ = self._splice(now, plan, s_now, s_d, s_r, link, (q0s[0], q1s[0]), lines[k].task, obs, nbs)
            if new is not None:
                return new, progress, 0.0, 0.0
        return None

    def _splice(
        self, now: float, plan: VehiclePlan, s_now: float, s_d: float, s_r: float, link: FloatArray,
        poses: tuple[FloatArray, FloatArray], task: str | None, obs: ObstacleSet, nbs: Neighbours, *,
        neighbour_blame: bool = False,
    ) -> tuple[VehiclePlan | None, bool]:
        """The plan up to ``s_d``, the path ``link`` (from pose ``poses[0]`` to ``poses[1]``, level at its
        start), the plan from ``s_r`` on, if the link and the plan after it (as far as the tail check
        looks) are safe and the link ends on the plan; else None. The flag: it failed for neighbours
        alone (worked out only with ``neighbour_blame``, an extra check)."""
        p = self.params
        v = plan.speed_m_s
        _, t_link = _polyline_samples(link, now + (s_d - s_now) / v, v)
        tail = plan_samples(plan, s_r, self._tail_end(plan, s_r), float(t_link[-1]), p.sample_step_m,
                            self._extra_at)
        joined = _joined(link, t_link, tail)
        rs = self.vehicle.safety_radius_m
        m, _ = sample_margins(joined, obs, nbs, rs, now, p, self.zones)
        if len(m) and float(np.min(m)) < 0.0:
            nb_only = False
            if neighbour_blame and nbs.all:
                alone, _ = sample_margins(joined, obs, Neighbours((), ()), rs, now, p, self.zones)
                nb_only = not (len(alone) and float(np.min(alone)) < 0.0)
            return None, nb_only
        head, head_p = _front(plan, s_d)
        tail_lines, tail_p, _ = _tail(plan, s_r)
        if tail_lines and math.dist(tail_lines[0].start_m, _vec(link[-1])) > 0.005:
            return None, False  # (no tail: the link ends the plan, at home)
        det = _path_line(task, link, float(poses[0][3]), float(poses[1][3]))
        new = replace(plan, lines=tuple([*head, det, *tail_lines]),
                      start_pitch_rad=tuple([*head_p, 0.0, *tail_p]))
        return new, False

    def _remember_failed_cut(self, key: _CutKey, plan: VehiclePlan, obs: ObstacleSet) -> None:
        self._cut_failed = {k: hit for k, hit in self._cut_failed.items() if hit[0] is plan}
        self._cut_failed[key] = (plan, obs)

    def _links(self, q0s: FloatArray, q1s: FloatArray, rank: int = 0) -> list[FloatArray | None]:
        """``dubins_points`` for many pose pairs: the gentle ones (altitude linear along the horizontal
        path) sampled in one batch, the steep ones one by one in 3D; None where no path is layable.
        ``rank`` > 0: the ``rank``-th shortest horizontal word instead (gentle pairs only; None for the
        steep ones)."""
        p = self.params
        veh = self.vehicle
        rho = veh.turn_radius_m * p.turn_radius_factor
        out: list[FloatArray | None] = [None] * len(q0s)
        try:
            xy, off, lengths = dubins2d_sample_batch(q0s[:, [0, 1, 3]], q1s[:, [0, 1, 3]], rho,
                                                     p.sample_step_m, rank=rank)
        except GeometryError:
            if rank:
                return out
            return [self._link_one(q0s[c], q1s[c]) for c in range(len(q0s))]
        # altitude linear along each horizontal path, all paths at once
        dz = q1s[:, 2] - q0s[:, 2]
        counts = np.diff(off)
        owner = np.repeat(np.arange(len(q0s)), counts)
        frac = (np.arange(len(xy)) - off[owner]) / np.maximum(counts[owner] - 1, 1)
        flat = np.column_stack([xy[:, :2], q0s[owner, 2] + dz[owner] * frac])
        flat[off[:-1]] = q0s[:, :3]
        flat[off[1:] - 1] = q1s[:, :3]
        limit = np.tan(0.7 * np.where(dz > 0, veh.pitch_max_rad, -veh.pitch_min_rad))
        gentle = (np.abs(dz) <= 0.5) | (np.abs(dz) <= limit * lengths)
        for c in range(len(q0s)):
            if gentle[c]:
                out[c] = flat[off[c]:off[c + 1]]
            elif not rank:
                out[c] = self._link_one(q0s[c], q1s[c])
        return out

    def _link_one(self, q0: FloatArray, q1: FloatArray) -> FloatArray | None:
        try:
            p = self.params
            return dubins_points(q0, q1, self.vehicle, p.sample_step_m, p.turn_radius_factor)
        except GeometryError:
            return None

    def _via_ends_all(
        self, now: float, plan: VehiclePlan, state: FloatArray, s_now: float,
        pairs: Sequence[tuple[float, float]],
    ) -> list[tuple[FloatArray, float, bool, FloatArray, float]]:
        """Where each detour of ``(s_d, s_r)`` leaves (the plan at ``s_d``, or the vehicle's state if that
        is behind it) and re-joins (the plan at ``s_r``): ``(q0, t0, from_state, q1, s_d)`` each, the
        plan's poses in one call."""
        v = plan.speed_m_s
        n = len(pairs)
        poses = plan.poses_at(np.array([a for a, _ in pairs] + [b for _, b in pairs], dtype=float))
        out = []
        for c, (s_d, s_r) in enumerate(pairs):
            from_state = s_d <= s_now + v * 2.0
            q0, t0 = (state.copy(), now) if from_state else (poses[c].copy(), now + (s_d - s_now) / v)
            q1 = poses[n + c].copy()
            if plan.lines[self._line_at(plan, s_r)].kind != "navigation":
                q1[4] = 0.0
            out.append((q0, t0, from_state, q1, s_d))
        return out

    def _via(
        self, now: float, plan: VehiclePlan, progress: Progress,
        ends: tuple[FloatArray, float, bool, FloatArray, float],
        ways: tuple[FloatArray, FloatArray, FloatArray], s_r: float, obs: ObstacleSet, nbs: Neighbours,
        links: tuple[FloatArray, FloatArray],
    ) -> tuple[VehiclePlan, Progress] | None:
        """The plan to the leaving point (``ends``, :meth:`_via_ends`), the Dubins path ``links[0]`` to
        the pose ``ways[0]``, the arc ``ways[1]`` (points) to the pose ``ways[2]``, the Dubins path
        ``links[1]`` to the plan at ``s_r``, the plan from there; None if unsafe."""
        p = self.params
        v = plan.speed_m_s
        q0, t0, from_state, q1, s_d = ends
        into, out_of = links
        _, arc, _ = ways
        link = np.vstack([into, arc[1:], out_of[1:]])
        if len(obs) and float(np.min(obs.clearance(link))) < self.vehicle.safety_radius_m + p.margin_m:
            return None  # the cheap part of the check first
        s_link, t_link = _polyline_samples(link, t0, v)
        tail = plan_samples(plan, s_r, self._tail_end(plan, s_r), float(t_link[-1]), p.sample_step_m,
                            self._extra_at)
        m, _ = sample_margins(_joined(link, t_link, tail), obs, nbs, self.vehicle.safety_radius_m, now, p,
                              self.zones)
        if len(m) and float(np.min(m)) < 0.0:
            return None
        tail_lines, tail_p, _ = _tail(plan, s_r)
        task = tail_lines[0].task if tail_lines else None
        det = [_path_line(task, link, float(q0[3]), float(q1[3]))]
        det_p = [float(q0[4])]
        if from_state:
            head, head_p = _head(plan, progress, q0)
            prog = Progress(len(head), 0.0)
        else:
            head, head_p = _front(plan, s_d)
            prog = progress
        if tail_lines and math.dist(tail_lines[0].start_m, _vec(link[-1])) > 0.005:
            return None
        new = replace(plan, lines=tuple([*head, *det, *tail_lines]),
                      start_pitch_rad=tuple([*head_p, *det_p, *tail_p]))
        return new, prog

    def _finish(self, out: CorrectionOutcome, now: float, _: object) -> CorrectionOutcome:
        if self.active:
            self.active = False
            out.events.append(("correction_done", self.vehicle.id, {
                "rejoin_m": 0.0, "horizon_steps": self.horizon, "skipped_mapping_m": 0.0,
                "duration_s": float(now - (self.since_s or now))}))
        return out

    def _try_candidates(
        self, now: float, plan: VehiclePlan, progress: Progress, state: FloatArray, step_pts: FloatArray,
        step_end: FloatArray, cands: Sequence[float], obs: ObstacleSet, nbs: Neighbours,
        any_skip: bool = False,
    ) -> Candidate | None:
        s_now = plan.distance_m(progress)
        p = self.params
        since = now if self.since_s is None else self.since_s
        allowed = _skipped_mapping(plan, s_now, cands[0]) + p.skip_slack_m + p.skip_growth_m_s * (now - since)
        for s_r in cands:
            if not any_skip and _skipped_mapping(plan, s_now, s_r) > allowed:
                break
            c = self._candidate(plan, s_now, step_pts, step_end, s_r, now, obs, nbs, judge=True,
                                pre_heading0=float(state[3]), pre_pitch0=float(state[4]))
            if c is not None and c.safe:
                return c
        return None

    def _candidate(
        self, plan: VehiclePlan, s_now: float, pre_pts: FloatArray, pre_end: FloatArray, s_r: float,
        now: float, obs: ObstacleSet, nbs: Neighbours, *, judge: bool, pre_heading0: float = 0.0,
        pre_pitch0: float = 0.0,
    ) -> Candidate | None:
        """``pre`` (the optimiser's flight) + Dubins to the plan at ``s_r`` + the plan from there."""
        p = self.params
        v = plan.speed_m_s
        q1 = plan.poses_at(np.array([s_r]))[0]
        q1[4] = 0.0 if plan.lines[min(int(plan.cumulative_m.searchsorted(s_r, side="right")) - 1,
                                        len(plan.lines) - 1)].kind != "navigation" else q1[4]
        q0 = pre_end.copy()
        s_pre, t_pre = _polyline_samples(pre_pts, now, v)
        tail_lines, tail_pitches, _ = _tail(plan, s_r)
        at_end = not tail_lines and p.free_end_heading
        best: tuple[float, float, FloatArray, FloatArray, FloatArray] | None = None  # (-safe, -worst, ...)
        for heading in _end_headings(q0, q1) if at_end else (float(q1[3]),):
            q1h = q1.copy()
            q1h[3] = heading
            try:
                link = dubins_points(q0, q1h, self.vehicle, p.sample_step_m, p.turn_radius_factor)
            except GeometryError:
                continue
            s_link, t_link = _polyline_samples(link, float(t_pre[-1]), v)
            worst = math.inf
            if judge or at_end:
                t_join = float(t_link[-1])
                tail = plan_samples(plan, s_r, self._tail_end(plan, s_r), t_join, p.sample_step_m,
                                    self._extra_at)
                m, _ = sample_margins(_joined(link, t_link, tail), obs, nbs, self.vehicle.safety_radius_m,
                                      now, p, self.zones)
                worst = float(np.min(m)) if len(m) else math.inf
            if best is None or (worst >= 0.0, worst) > (best[0] >= 0.0, best[0]):
                best = (worst, heading, link, s_link, t_link)
            if worst >= 0.0:
                break  # the planned arrival, straight in, then 45-degree steps: the first safe one
        if best is None:
            return None
        worst, heading, link, s_link, t_link = best
        q1 = q1.copy()
        q1[3] = heading
        safe = worst >= 0.0 if judge else True
        worst = worst if judge else math.inf
        task = tail_lines[0].task if tail_lines else None
        lines: list[Line] = []
        pitches: list[float] = []
        if len(pre_pts) > 1 and float(s_pre[-1]) > _EPS:
            lines.append(_path_line(task, pre_pts, pre_heading0, float(pre_end[3])))
            pitches.append(pre_pitch0)
        if len(link) > 1 and float(s_link[-1]) > _EPS:
            lines.append(_path_line(task, link, float(pre_end[3]), float(q1[3])))
            pitches.append(float(pre_end[4]))
        if tail_lines:
            first = tail_lines[0]
            if math.dist(first.start_m, _vec(link[-1])) > 0.005:
                return None
        lines.extend(tail_lines)
        pitches.extend(tail_pitches)
        if not lines:
            return None
        return Candidate(tuple(lines), tuple(pitches), s_r, safe, _skipped_mapping(plan, s_now, s_r), worst)

    def _assemble(self, plan: VehiclePlan, progress: Progress, state: FloatArray,
                  cand: Candidate) -> tuple[VehiclePlan, Progress]:
        head, head_p = _head(plan, progress, state)
        stub = head[-1]
        if (stub.kind == "mapping" and stub.task in plan.point_tasks
                and any(ln.task == stub.task and ln.kind != "navigation" for ln in cand.lines)):
            # a re-join along the orbit being flown: the part flown leads to it (one orbit line)
            head[-1] = replace(stub, kind="navigation")
        lines = [*head, *cand.lines]
        pitches = [*head_p, *cand.pitches]
        new = replace(plan, lines=tuple(lines), start_pitch_rad=tuple(pitches))
        return new, Progress(len(head), 0.0)


def departure_conflict(
    vehicle: Vehicle, plan: VehiclePlan, now_s: float, states: Mapping[str, VehicleState],
    plans: Mapping[str, PlanSummary], params: CorrectionParams | None = None,
) -> tuple[str, float] | None:
    """Before a take-off from the ground (a relaunch): ``(neighbour, seconds after take-off)`` of the
    first conflict of ``plan``, flown from its start now for ``departure_check_s``, with a neighbour's
    predicted track (:func:`neighbour_tracks`: ``max(R^s, R^s_j) + margin_m``); None if the departure is
    clear. Every neighbour counts, whatever the priority rule says: on the ground a vehicle cannot give
    way, and one that stands on would meet the other before either could turn."""
    p = params or CorrectionParams()
    nbs = neighbour_tracks(vehicle.id, now_s, states, plans, vehicle.safety_radius_m, p)
    if not nbs.all:
        return None
    window = p.departure_check_s
    p = replace(p, neighbour_horizon_s=max(window, p.neighbour_horizon_s))
    ahead = plan_samples(plan, 0.0, window * plan.speed_m_s, now_s, p.sample_step_m)
    margin, who = sample_margins(ahead, ObstacleSet.of([]), Neighbours(nbs.all, ()), vehicle.safety_radius_m,
                                 now_s, p)
    bad = np.flatnonzero(margin < 0.0)
    if not len(bad):
        return None
    i = int(bad[0])
    return str(who[i]), float(ahead.times_s[i] - now_s)


def flight_plan(vehicle_id: str, points_m: Sequence[Sequence[float]], speed_m_s: float,
                end_m: Sequence[float] | None = None) -> VehiclePlan | None:
    """A flight that is not a mission plan (a finished vehicle's predicted flight home, a courier's
    leg) as a one-line navigation plan the correction can judge and correct like any other: the
    polyline ``points_m`` at ``speed_m_s``, ended exactly at ``end_m`` (home: a path that ends there
    lands) when given. None for fewer than two distinct points."""
    pts = np.asarray(points_m, dtype=float).reshape(-1, 3)
    if end_m is not None:
        end = np.asarray(end_m, dtype=float)[None, :3]
        pts = np.vstack([pts[:-1], end]) if len(pts) > 1 and np.linalg.norm(pts[-1] - end) < 1e-6 \
            else np.vstack([pts, end])
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-3])
    pts = pts[keep]
    if len(pts) < 2:
        return None
    d0, d1 = pts[1] - pts[0], pts[-1] - pts[-2]
    h0, h1 = math.atan2(float(d0[1]), float(d0[0])), math.atan2(float(d1[1]), float(d1[0]))
    line = _path_line(None, pts, h0, h1)
    return VehiclePlan(vehicle_id, (line,), speed_m_s)


LOITER_STEP_RAD = math.radians(5.0)
"""A loiter circle is laid as points this far apart round its centre (chords within 0.1 % of the
radius of the arc)."""


def loiter_line(start_m: Sequence[float], heading_rad: float, radius_m: float, length_m: float,
                turn: float = 1.0) -> Line:
    """A hold flown as a path: the circle through ``start_m`` tangent to ``heading_rad``, turning left
    (``turn`` +1: the centre ``radius_m`` abeam to the left, as an autopilot's loiter lays it) or right
    (-1), for ``length_m`` of flight (laps of it), at ``start_m``'s altitude, as one navigation line. A
    vehicle that holds this way flies what it broadcasts, so its neighbours predict its circle, not a
    straight run out of it, and its own correction judges it like any other flight."""
    if not radius_m > 0.0 or not length_m > 0.0:
        raise ValueError("a loiter needs radius_m > 0 and length_m > 0")
    side = 1.0 if turn >= 0.0 else -1.0
    x0, y0, z0 = (float(c) for c in start_m[:3])
    cx, cy = x0 - side * radius_m * math.sin(heading_rad), y0 + side * radius_m * math.cos(heading_rad)
    sweep = length_m / radius_m
    n = max(2, math.ceil(sweep / LOITER_STEP_RAD))
    a = heading_rad - side * 0.5 * math.pi + side * np.linspace(0.0, sweep, n + 1)
    pts = np.stack([cx + radius_m * np.cos(a), cy + radius_m * np.sin(a), np.full(n + 1, z0)], axis=1)
    pts[0] = (x0, y0, z0)
    return _path_line(None, pts, heading_rad, math.remainder(heading_rad + side * sweep, 2.0 * math.pi))


def loiter_track(position_m: Sequence[float], heading_rad: float, speed_m_s: float, radius_m: float,
                 t0_s: float, horizon_s: float,
                 turn_rate_rad_s: float = 0.0) -> tuple[FloatArray, FloatArray]:
    """``(times (n,), points (n, 3))``: what a vehicle that holds where it is (an autopilot's loiter)
    flies from ``t0_s`` for ``horizon_s``, as a neighbour should predict it: the circle through
    ``position_m`` tangent to ``heading_rad`` (:func:`loiter_line`) at ``speed_m_s``, the one it is
    turning on if ``turn_rate_rad_s`` (its measured heading rate) is at least half that of a circle of
    ``radius_m``, else the left-hand circle of ``radius_m``; slower than ``GROUND_SPEED_M_S`` (a
    multirotor hovering), that point held."""
    here = np.asarray(position_m, dtype=float)[:3]
    if not speed_m_s > GROUND_SPEED_M_S or not horizon_s > 0.0:
        return np.array([t0_s, t0_s + max(horizon_s, 0.0)]), np.vstack([here, here])
    turn, radius = 1.0, radius_m
    if abs(turn_rate_rad_s) >= 0.5 * speed_m_s / radius_m:
        turn, radius = math.copysign(1.0, turn_rate_rad_s), speed_m_s / abs(turn_rate_rad_s)
    pts = loiter_line(_vec(here), heading_rad, radius, speed_m_s * horizon_s, turn).points()
    return t0_s + np.linspace(0.0, horizon_s, len(pts)), pts  # evenly round the circle, at speed


PIPELINE: tuple[Stage, ...] = (
    Stage("screen", Corrector.screen),
    Stage("predict", Corrector.predict),
    Stage("judge", Corrector.judge),
    Stage("maneuver_cut", Corrector.maneuver_cut),
    Stage("detour", Corrector.detour),
    Stage("neighbour_turn", Corrector.neighbour_turn),
    Stage("wait", Corrector.wait),
    Stage("open_episode", Corrector.open_episode),
    Stage("rejoin_points", Corrector.rejoin_points),
    Stage("optimise", Corrector.optimise),
    Stage("rejoin", Corrector.rejoin),
    Stage("fallback", Corrector.fallback),
    Stage("escalate", Corrector.escalate),
)
"""The correction, stage by stage (docs/safety.md "The correction pipeline"): each step runs them in
turn until one returns the step's outcome."""


def stages(*names: str) -> tuple[Stage, ...]:
    """The stages of :data:`PIPELINE` named (all of them in order when none is), for tests and tools."""
    by_name = {s.name: s for s in PIPELINE}
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise KeyError(f"no correction stage {unknown}; stages: {', '.join(by_name)}")
    return tuple(by_name[n] for n in names) if names else PIPELINE


def replace_sep(nb: NeighbourTrack, margin_m: float) -> NeighbourTrack:
    """The same track with its separation raised by ``margin_m``."""
    return NeighbourTrack(nb.id, nb.times_s, nb.points_m, nb.safety_radius_m + margin_m)


__all__ = [
    "PIPELINE", "Candidate", "Conflict", "CorrectionOutcome", "CorrectionParams", "Corrector", "Neighbours",
    "Samples", "Stage", "Step", "departure_conflict", "dubins_points", "flight_plan", "heard_neighbours",
    "judge_plan", "neighbour_tracks",
    "plan_arrays", "plan_samples", "rejoin_candidates", "rollout_points", "sample_margins", "stages",
]


def judge_plan(
    plan: VehiclePlan, progress: Progress, now_s: float, obstacles: Sequence[ObstacleLike],
    neighbours: Neighbours, safety_radius_m: float, params: CorrectionParams | None = None,
    zones: ZoneSet | None = None,
) -> tuple[bool, float]:
    """Is the plan ahead (``check_horizon_s``) safe (of obstacles, ``zones`` and neighbours)?
    ``(safe, smallest margin)``."""
    p = params or CorrectionParams()
    s_now = plan.distance_m(progress)
    ahead = plan_samples(plan, s_now, s_now + p.check_horizon_s * plan.speed_m_s, now_s, p.sample_step_m)
    m, _ = sample_margins(ahead, ObstacleSet.of(list(obstacles)), neighbours, safety_radius_m, now_s, p,
                          zones)
    worst = float(np.min(m)) if len(m) else math.inf
    return worst >= 0.0, worst
