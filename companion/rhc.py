"""Receding-horizon trajectory optimiser (PAPER.md section 8, eqs. 7-12): pure, vectorised numpy.

From the current state, every control sequence of ``M`` steps on an ``n_turn x n_pitch`` grid of
heading-rate and pitch-rate values is flown through model (1) (:func:`common.kinematics.step`) and
scored with ``J = chi1*J_A - chi2*J_B - chi3*J_C`` summed over the horizon (larger is better):

- ``J_A = K_A exp(-d^2 / (2 eps_A^2))``, ``d`` the distance to the target waypoint;
- ``J_B = sum K_B exp(-d^2 / (2 eps_B^2))`` over sensed obstacles (``d`` to the surface), no-fly zones
  (``d`` to the polygon, horizontally) and neighbours (``d`` to their predicted position at the same
  time);
- ``J_C = sum ((du_phi / phi'_max)^2 + (du_omega / omega'_max)^2)``: control change between steps,
  the first from the control being flown.

Rollouts that come closer than ``R^s`` to an obstacle, a no-fly zone (``zones``: a vertical prism, the
horizontal distance to its polygon) or a neighbour (checked at ``substeps`` points
per step, with a Lipschitz margin for the gaps between them), break the pitch limits (a pitch rate
the model would have to clip at the limit) are discarded; with
``terminal_escape`` the last state must also be able to circle at the maximum turn rate to the left
or to the right without breaking ``R^s`` to an obstacle or a zone, so the next solve always has a
safe option (static hazards). The sequences form a tree, expanded level by level so that shared prefixes
are flown once and unsafe branches are cut where they fail. Up to ``exhaustive_max_steps`` the search is
exhaustive; beyond it a beam keeps ``beam_width`` partial sequences per level (those that can still
escape first; half the best by cost, half the safest by margin), always including the previous solution's
tail (``warm_start``), and retries once with a ``beam_retry`` times wider beam before it declares the
problem infeasible.

No safe sequence: ``feasible=False`` and the returned controls are the sequence with the largest
minimum clearance (an emergency manoeuvre, never a safe plan): the caller holds off and reports.

Two vehicles on a collision course (:func:`classify_encounter`: straight-line closest approach within
``cpa_horizon_s`` closer than ``cpa_margin * R^s``): the one with the higher id (:func:`gives_way`)
gives way. It adds ``chi_cpa * exp(-d_cpa^2 / (2 R^s^2))`` for the closest approach predicted from
each step's end state (so it starts bending its course early, while a few degrees suffice) and a
tie-break ``chi_give_way`` towards the pass-astern side (towards where the other comes from; head-on
or overtaking: to the right). The other stands on: no repulsion from the give-way vehicle, only the
hard ``R^s`` constraint, so they never mirror each other's swerves. Without ``own_id`` every vehicle
gives way (and turns right head-on). See ``docs/safety.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.keepout import ZoneSet
from common.kinematics import OMEGA, PHI, Limits, Z, step
from common.priority import gives_way as gives_way
from common.priority import priority_key as priority_key
from common.safety import NeighbourTrack, ObstacleLike, ObstacleSet

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_PITCH_TOL = 1e-9


@dataclass(frozen=True)
class RhcParams:
    """Parameters of the optimiser; defaults sized for the fleet's airframes (V 10-20 m/s, R^s 25-60 m).

    ``dt_s = 1.5`` with ``M = 3``: a 20 m/s fixed wing looks 90 m (~1.5 R^s) ahead, a 10 m/s
    multirotor 45 m (~1.8 R^s). ``eps_attract_m=None``: ``eps_A = max(eps_attract_min_m,
    eps_attract_frac * d0)`` with ``d0`` the current distance to the target, so the attraction never
    underflows far from the waypoint and stays sharp close to it. ``eps_repulse_m=None``: ``eps_B = R^s``
    (repulsion ~0.6 K_B at the safety boundary, ~0.01 K_B at 3 R^s). With ``attract_scale_with_eps`` the
    attraction's amplitude is ``K_A eps_A / R^s``, so a metre of progress is worth ~0.6 K_A / R^s at any
    distance. ``chi_smooth`` is small: J_C breaks near-ties. The give-way terms (``chi_cpa``,
    ``chi_give_way``) are described in the module docstring and ``docs/safety.md``.
    """

    horizon_steps: int = 3
    dt_s: float = 1.5
    n_turn: int = 5
    n_pitch: int = 3
    chi_attract: float = 1.0
    chi_repulse: float = 1.0
    chi_smooth: float = 0.002
    k_attract: float = 1.0
    k_repulse: float = 1.0
    eps_attract_m: float | None = None
    eps_attract_frac: float = 1.0
    eps_attract_min_m: float = 30.0
    attract_scale_with_eps: bool = True
    eps_repulse_m: float | None = None
    repulse_cutoff_sigmas: float = 3.0
    substeps: int = 3
    terminal_escape: bool = True
    exhaustive_max_steps: int = 3
    beam_width: int = 128
    beam_retry: int = 4
    chi_give_way: float = 0.05
    chi_cpa: float = 1.0
    stand_on_repulsion: float = 0.0
    cpa_horizon_s: float = 40.0
    cpa_margin: float = 2.0

    def __post_init__(self) -> None:
        ints = {"horizon_steps": self.horizon_steps, "n_turn": self.n_turn, "n_pitch": self.n_pitch,
                "substeps": self.substeps, "exhaustive_max_steps": self.exhaustive_max_steps,
                "beam_width": self.beam_width, "beam_retry": self.beam_retry}
        for name, v in ints.items():
            if v < 1:
                raise ValueError(f"RhcParams.{name} must be >= 1, got {v}")
        if not self.dt_s > 0:
            raise ValueError(f"RhcParams.dt_s must be > 0, got {self.dt_s}")
        for name in ("chi_attract", "chi_repulse", "chi_smooth", "k_attract", "k_repulse", "chi_give_way",
                     "chi_cpa", "eps_attract_frac", "eps_attract_min_m", "repulse_cutoff_sigmas",
                     "cpa_horizon_s", "cpa_margin", "stand_on_repulsion"):
            v = getattr(self, name)
            if not v >= 0:
                raise ValueError(f"RhcParams.{name} must be >= 0, got {v}")
        for name in ("eps_attract_m", "eps_repulse_m"):
            v = getattr(self, name)
            if v is not None and not v > 0:
                raise ValueError(f"RhcParams.{name} must be > 0 or None, got {v}")

    @property
    def exhaustive(self) -> bool:
        return self.horizon_steps <= self.exhaustive_max_steps


# ----------------------------------------------------------------------------------------- priority rule


@dataclass(frozen=True)
class Encounter:
    """Straight-line closest point of approach to one neighbour, and who yields."""

    other: str
    t_cpa_s: float
    d_cpa_m: float
    collision_course: bool
    give_way: bool  # this vehicle yields to ``other``
    turn_sign: int  # +1 left, -1 right: the side the give-way vehicle turns to


def classify_encounter(
    own_id: str | None,
    own_position_m: ArrayLike,
    own_velocity_m_s: ArrayLike,
    other_id: str,
    other_position_m: ArrayLike,
    other_velocity_m_s: ArrayLike,
    separation_m: float,
    horizon_s: float = 40.0,
    margin: float = 2.0,
) -> Encounter:
    """Collision course: the straight-line CPA within ``horizon_s`` is closer than
    ``margin * separation_m``. The give-way vehicle passes astern of the other: it turns towards the
    side the other's track comes from; head-on (courses within 30 deg of opposite) or overtaking
    (within 30 deg of parallel), to the right. Without ``own_id`` nobody gives way."""
    p = np.asarray(other_position_m, dtype=float) - np.asarray(own_position_m, dtype=float)
    vo = np.asarray(own_velocity_m_s, dtype=float)
    vn = np.asarray(other_velocity_m_s, dtype=float)
    v = vn - vo
    vv = float(v @ v)
    t_cpa = max(0.0, -float(p @ v) / vv) if vv > 1e-12 else 0.0
    t_cpa = min(t_cpa, horizon_s)
    d_cpa = float(np.linalg.norm(p + v * t_cpa))
    course = d_cpa < margin * separation_m
    yields = course and own_id is not None and gives_way(own_id, other_id)
    no, nn = float(np.linalg.norm(vo[:2])), float(np.linalg.norm(vn[:2]))
    sign = -1
    if no > 1e-9 and nn > 1e-9:
        cos_a = float(vo[:2] @ vn[:2]) / (no * nn)
        cross = float(vo[0] * vn[1] - vo[1] * vn[0])
        if abs(cos_a) < math.cos(math.radians(30.0)):
            sign = 1 if cross < 0 else -1  # other moving to our right came from our left: turn left
    return Encounter(other_id, t_cpa, d_cpa, course, yields, sign)


# ---------------------------------------------------------------------------------------------- results


@dataclass(frozen=True, eq=False)
class RhcResult:
    """The best sequence: ``controls`` ``(M, 2)`` (apply the first), predicted ``states`` ``(M, 5)`` at
    ``times_s`` ``(M,)``; ``indices`` its grid cells (for ``warm_start``); ``min_clearance_m`` the
    smallest obstacle-surface, zone or neighbour distance along it (sampled), ``min_margin_m`` the smallest
    clearance minus the separation it had to keep; ``objective`` is ``J`` (with the give-way bias)."""

    controls: FloatArray
    states: FloatArray
    times_s: FloatArray
    indices: IntArray
    feasible: bool
    min_clearance_m: float
    min_margin_m: float
    objective: float
    n_evaluated: int
    exhaustive: bool
    reason: str
    encounters: tuple[Encounter, ...] = field(default=())

    @property
    def first_control(self) -> FloatArray:
        return np.asarray(self.controls[0], dtype=float)


def control_grid(limits: Limits, params: RhcParams) -> FloatArray:
    """The ``(n_turn * n_pitch, 2)`` control grid, turn rate major, each axis from -max to +max."""
    tr = float(np.asarray(limits.max_turn_rate_rad_s))
    pr = float(np.asarray(limits.max_pitch_rate_rad_s))
    phi = np.linspace(-tr, tr, params.n_turn) if params.n_turn > 1 else np.zeros(1)
    om = np.linspace(-pr, pr, params.n_pitch) if params.n_pitch > 1 else np.zeros(1)
    g = np.stack(np.meshgrid(phi, om, indexing="ij"), axis=-1)
    return np.asarray(g.reshape(-1, 2), dtype=float)


# ------------------------------------------------------------------------------------------------ solver


@dataclass
class _Ctx:
    limits: Limits
    params: RhcParams
    grid: FloatArray
    obs: ObstacleSet  # near enough to matter for a step's safety or repulsion
    obs_escape: ObstacleSet  # near enough for an escape circle
    zones: ZoneSet  # no-fly zones near enough to matter for a step's safety or repulsion
    zones_escape: ZoneSet  # near enough for an escape circle
    nb_pos: FloatArray  # (Nn, M, ns, 3)
    nb_req: FloatArray  # (Nn,) separation + sampling margin
    nb_w: FloatArray  # (Nn,) repulsion weight
    nb_vel: FloatArray  # (Nn, M, 3) velocity at each step's end
    nb_cpa_w: FloatArray  # (Nn,) 1 for neighbours this vehicle gives way to
    nb_sep: FloatArray  # (Nn,) separation to keep
    nb_speed: FloatArray  # (Nn,) fastest speed on the neighbour's track
    speed: float
    target: FloatArray
    eps_a: float
    k_a: float
    eps_b: float
    obs_req: float
    rho: float
    tr: float
    pr: float
    bias_sign: int


def _expand(
    ctx: _Ctx, k: int, states: FloatArray, prev_u: FloatArray
) -> tuple[IntArray, IntArray, FloatArray, FloatArray, FloatArray]:
    """Children of ``states`` at level ``k``: (parent, control index, end state, step cost, margin)."""
    p, lim = ctx.params, ctx.limits
    g = len(ctx.grid)
    n = len(states)
    parent = np.repeat(np.arange(n), g)
    ci = np.tile(np.arange(g), n)
    s0 = states[parent]
    u = ctx.grid[ci]
    wmin, wmax = float(np.asarray(lim.pitch_min_rad)), float(np.asarray(lim.pitch_max_rad))
    w_unclipped = np.clip(s0[:, OMEGA], wmin, wmax) + u[:, 1] * p.dt_s
    ok = (w_unclipped >= wmin - _PITCH_TOL) & (w_unclipped <= wmax + _PITCH_TOL)
    parent, ci, s0, u = parent[ok], ci[ok], s0[ok], u[ok]
    ns, dt = p.substeps, p.dt_s
    end = step(s0, u, dt, lim)
    pe = end[:, :3]

    # safety at the step's end for every child; at its inner samples only where the end is close
    # enough for them to matter (a sample (1 - f) dt before the end is at most (1 - f) V dt from it)
    margin = np.full(len(end), np.inf)
    near = np.zeros(len(end), dtype=bool)
    jb = np.zeros(len(end))
    two_eb2 = 2.0 * ctx.eps_b**2
    inner = (1.0 - 1.0 / ns) * dt
    if len(ctx.obs):
        ce = ctx.obs.clearance(pe)  # (n, K)
        cmin = np.min(ce, axis=1)
        margin = cmin - ctx.obs_req
        near |= cmin < ctx.obs_req + inner * ctx.speed
        ce = np.maximum(ce, 0.0)
        jb += p.k_repulse * np.sum(np.exp(-(ce * ce) / two_eb2), axis=1)
    if len(ctx.zones):  # a zone is a vertical prism: horizontal distance to its polygon, < 0 inside
        ze = ctx.zones.signed_distance(pe)  # (n, Z)
        zmin = np.min(ze, axis=1)
        margin = np.minimum(margin, zmin - ctx.obs_req)
        near |= zmin < ctx.obs_req + inner * ctx.speed
        ze = np.maximum(ze, 0.0)
        jb += p.k_repulse * np.sum(np.exp(-(ze * ze) / two_eb2), axis=1)
    if len(ctx.nb_pos):
        de = _dist(pe[:, None, :], ctx.nb_pos[None, :, k, -1])  # (n, Nn)
        gap = de - ctx.nb_req
        margin = np.minimum(margin, np.min(gap, axis=1))
        near |= np.any(gap < inner * (ctx.speed + ctx.nb_speed), axis=1)
        jb += p.k_repulse * (np.exp(-(de * de) / two_eb2) @ ctx.nb_w)
        if np.any(ctx.nb_cpa_w > 0):
            jb += p.chi_cpa / max(p.chi_repulse, 1e-12) * _cpa_cost(ctx, k, end)
    rows = np.flatnonzero(near)
    if ns > 1 and len(rows):
        s0r, ur = s0[rows], u[rows]
        sub = np.stack([step(s0r, ur, dt * (i + 1) / ns, lim)[:, :3] for i in range(ns - 1)], axis=1)
        mr = margin[rows]
        if len(ctx.obs):
            mr = np.minimum(mr, np.min(ctx.obs.clearance(sub), axis=(1, 2)) - ctx.obs_req)
        if len(ctx.zones):
            mr = np.minimum(mr, np.min(ctx.zones.signed_distance(sub), axis=(1, 2)) - ctx.obs_req)
        if len(ctx.nb_pos):
            d = _dist(sub[:, None, :, :], ctx.nb_pos[None, :, k, :-1])  # (r, Nn, ns - 1)
            mr = np.minimum(mr, np.min(np.min(d, axis=2) - ctx.nb_req, axis=1))
        margin[rows] = mr

    da2 = np.sum((end[:, :3] - ctx.target) ** 2, axis=1)
    ja = ctx.k_a * np.exp(-da2 / (2.0 * ctx.eps_a**2))
    du = u - prev_u[parent]
    jc = (du[:, 0] / ctx.tr) ** 2 + (du[:, 1] / ctx.pr) ** 2
    j = p.chi_attract * ja - p.chi_repulse * jb - p.chi_smooth * jc
    if ctx.bias_sign:
        j = j + p.chi_give_way * ctx.bias_sign * u[:, 0] / ctx.tr
    return parent, ci, end, -j, margin


def _dist(a: FloatArray, b: FloatArray) -> FloatArray:
    dx, dy, dz = a[..., 0] - b[..., 0], a[..., 1] - b[..., 1], a[..., 2] - b[..., 2]
    return np.asarray(np.sqrt(dx * dx + dy * dy + dz * dz), dtype=float)


def _cpa_cost(ctx: _Ctx, k: int, end: FloatArray) -> FloatArray:
    """Give-way term: ``sum exp(-d_cpa^2 / (2 sep^2))`` of the straight-line closest approach from each
    end state (flying on at its heading) to each neighbour it gives way to (``(n,)``)."""
    w = ctx.nb_cpa_w > 0
    cw = np.cos(end[:, OMEGA])
    v_own = ctx.speed * np.stack(
        [cw * np.cos(end[:, PHI]), cw * np.sin(end[:, PHI]), np.sin(end[:, OMEGA])], axis=-1
    )
    r = ctx.nb_pos[w, k, -1][None] - end[:, None, :3]  # (n, Nw, 3)
    v = ctx.nb_vel[w, k][None] - v_own[:, None, :]
    vv = np.maximum(np.sum(v * v, axis=-1), 1e-12)
    t = np.clip(-np.sum(r * v, axis=-1) / vv, 0.0, ctx.params.cpa_horizon_s)
    d2 = np.sum((r + v * t[..., None]) ** 2, axis=-1)
    sep = ctx.nb_sep[w]
    return np.asarray(np.exp(-d2 / (2.0 * sep * sep)) @ ctx.nb_cpa_w[w], dtype=float)


def _escape_ok(ctx: _Ctx, states: FloatArray) -> NDArray[np.bool_]:
    """Can each state circle at the max turn rate, left or right, keeping R^s (+ the sampling margin,
    as every step's samples must) to every obstacle and no-fly zone? A circle keeps ``d(centre) -
    rho`` from a zone (exact whenever it is positive: the zone's nearest point is outside the circle)."""
    if not (len(ctx.obs_escape) or len(ctx.zones_escape)) or not math.isfinite(ctx.rho):
        return np.ones(len(states), dtype=bool)
    phi = states[:, PHI]
    xy = states[:, :2]
    side = ctx.rho * np.stack([-np.sin(phi), np.cos(phi)], axis=-1)
    rho = np.full(len(states), ctx.rho)
    left = np.full(len(states), np.inf)
    right = np.full(len(states), np.inf)
    if len(ctx.obs_escape):
        left = np.min(ctx.obs_escape.circle_clearance(xy + side, rho, states[:, Z]), axis=1)
        right = np.min(ctx.obs_escape.circle_clearance(xy - side, rho, states[:, Z]), axis=1)
    if len(ctx.zones_escape):
        zd = np.min(ctx.zones_escape.signed_distance(np.stack([xy + side, xy - side])), axis=2) - ctx.rho
        left, right = np.minimum(left, zd[0]), np.minimum(right, zd[1])
    return np.asarray(np.maximum(left, right) >= ctx.obs_req, dtype=bool)


def _beam(
    ctx: _Ctx,
    states: FloatArray,
    cost: FloatArray,
    margin: FloatArray,
    hist: IntArray,
    warm: IntArray | None,
    fallback: bool,
) -> IntArray:
    """Indices of the ``beam_width`` partial sequences to keep: those that could still escape by circling
    first; half by cost, half by the largest safety margin (so a safe way on survives the cut); the
    warm tail's node always."""
    p = ctx.params
    if fallback:
        sel = np.lexsort((cost, -margin))[: p.beam_width]
    else:
        half = max(1, p.beam_width // 2)
        trapped = ~_escape_ok(ctx, states) if p.terminal_escape else np.zeros(len(states), dtype=bool)
        order = np.lexsort((cost, trapped))
        by_cost = order[:half]
        # the other half: the safest of the rest (largest margin), so a safe way on survives the cut
        rest = order[half:]
        by_margin = rest[np.lexsort((-margin[rest], trapped[rest]))[: p.beam_width - half]]
        sel = np.concatenate([by_cost, by_margin])
    k = hist.shape[1]
    if warm is not None and len(warm) >= k:
        match = np.flatnonzero(np.all(hist == warm[:k], axis=1))
        if len(match) and match[0] not in sel:
            sel = np.append(sel[:-1], match[0])
    return np.asarray(sel, dtype=np.int64)


def _search(
    ctx: _Ctx, state: FloatArray, u0: FloatArray, warm: IntArray | None, fallback: bool
) -> tuple[IntArray, float, int] | None:
    """Tree search; returns (indices, cost = -objective, rollouts evaluated) of the best leaf.

    Normal mode cuts unsafe branches where they fail; ``fallback`` keeps them and ranks by the
    smallest margin instead (the emergency manoeuvre when nothing is safe)."""
    p = ctx.params
    m = p.horizon_steps
    prune = not (p.exhaustive and not fallback)
    states = state[None, :]
    prev_u = u0[None, :]
    cost = np.zeros(1)
    margin = np.full(1, np.inf)
    hist = np.zeros((1, 0), dtype=np.int64)
    evaluated = 0
    for k in range(m):
        parent, ci, end, c_step, mg = _expand(ctx, k, states, prev_u)
        evaluated += len(ci)
        cost = cost[parent] + c_step
        margin = np.minimum(margin[parent], mg)
        hist = np.concatenate([hist[parent], ci[:, None]], axis=1)
        states, prev_u = end, ctx.grid[ci]
        if not fallback:
            keep = margin >= 0.0
            states, prev_u, cost = states[keep], prev_u[keep], cost[keep]
            margin, hist = margin[keep], hist[keep]
        if len(states) == 0:
            return None
        if prune and k < m - 1 and len(states) > p.beam_width:
            sel = _beam(ctx, states, cost, margin, hist, warm, fallback)
            states, prev_u, cost, margin, hist = states[sel], prev_u[sel], cost[sel], margin[sel], hist[sel]
    if fallback:
        esc = _escape_ok(ctx, states) if p.terminal_escape else np.ones(len(states), dtype=bool)
        best = int(np.lexsort((cost, ~esc, -margin))[0])
        return hist[best], float(cost[best]), evaluated
    order = np.argsort(cost, kind="stable")
    if not p.terminal_escape:
        return hist[order[0]], float(cost[order[0]]), evaluated
    # escape circles of the best leaves only, until one can escape: 64 first, each batch twice the last
    i, chunk = 0, 64
    while i < len(order):
        idx = order[i : i + chunk]
        ok = _escape_ok(ctx, states[idx])
        if np.any(ok):
            best = int(idx[int(np.argmax(ok))])
            return hist[best], float(cost[best]), evaluated
        i, chunk = i + chunk, 2 * chunk
    return None


def solve(
    state: ArrayLike,
    limits: Limits,
    target_m: ArrayLike,
    obstacles: Sequence[ObstacleLike] | ObstacleSet,
    neighbours: Sequence[NeighbourTrack],
    safety_radius_m: float,
    t_s: float,
    params: RhcParams | None = None,
    current_control: ArrayLike = (0.0, 0.0),
    own_id: str | None = None,
    warm_start: RhcResult | None = None,
    zones: ZoneSet | None = None,
) -> RhcResult:
    """Best control sequence from ``state`` ``(5,)`` at time ``t_s`` towards ``target_m``.

    ``limits`` are one airframe's (scalars). ``neighbours`` are time-stamped predictions (their plans);
    ``own_id`` enables the priority rule. ``warm_start`` is the previous step's result (its tail is
    kept in the beam when ``M > exhaustive_max_steps``). ``zones`` (no-fly zones, vertical prisms)
    are kept out of as obstacles are: the horizontal distance to a zone's polygon (negative inside)
    keeps ``R^s``, repels, and bounds the escape circles.
    """
    p = params or RhcParams()
    s0 = np.asarray(state, dtype=float).reshape(5)
    u0 = np.asarray(current_control, dtype=float).reshape(2)
    target = np.asarray(target_m, dtype=float).reshape(3)
    obs_all = obstacles if isinstance(obstacles, ObstacleSet) else ObstacleSet.of(obstacles)
    v = float(np.asarray(limits.speed_m_s))
    tr = float(np.asarray(limits.max_turn_rate_rad_s))
    pr = float(np.asarray(limits.max_pitch_rate_rad_s))
    rs = float(safety_radius_m)
    m, ns = p.horizon_steps, p.substeps
    gap_m = v * p.dt_s / ns
    rho = v / tr if tr > 0 else math.inf

    d0 = float(np.linalg.norm(target - s0[:3]))
    eps_a = p.eps_attract_m or max(p.eps_attract_min_m, p.eps_attract_frac * d0)
    # the slope of K exp(-d^2 / 2 eps^2) is at most ~0.6 K / eps: scale the amplitude with eps so that a
    # metre of progress is worth the same far from the waypoint as near it (k_attract per R^s)
    k_a = p.k_attract * (eps_a / max(rs, 1.0) if p.attract_scale_with_eps else 1.0)
    eps_b = p.eps_repulse_m or max(rs, 1.0)
    reach = v * p.dt_s * m
    influence = max(rs + gap_m, p.repulse_cutoff_sigmas * eps_b)

    # obstacles that the horizon can come near or feel, and those an escape circle can reach
    obs = obs_escape = obs_all
    if len(obs_all):
        c0 = obs_all.clearance(s0[:3])
        obs = obs_all.subset(c0 <= reach + influence)
        circles = 2.0 * rho if p.terminal_escape and math.isfinite(rho) else 0.0
        obs_escape = obs_all.subset(c0 <= reach + circles + rs + gap_m)
    zones_all = zones if zones is not None else ZoneSet.of(())
    zs = zs_escape = zones_all
    if len(zones_all):
        z0 = zones_all.signed_distance(s0[:3])
        circles = 2.0 * rho if p.terminal_escape and math.isfinite(rho) else 0.0
        zs = zones_all.subset(z0 <= reach + influence)
        zs_escape = zones_all.subset(z0 <= reach + circles + rs + gap_m)

    # neighbours at the sample times of every step, their encounters and weights
    times = t_s + p.dt_s * (np.arange(m)[:, None] + (np.arange(ns)[None, :] + 1) / ns)  # (M, ns)
    own_vel = v * np.array([math.cos(s0[OMEGA]) * math.cos(s0[PHI]), math.cos(s0[OMEGA]) * math.sin(s0[PHI]),
                            math.sin(s0[OMEGA])])
    encounters: list[Encounter] = []
    nb_pos, nb_req, nb_w, nb_vel, nb_cpa_w, nb_sep, nb_speed = [], [], [], [], [], [], []
    for nb in neighbours:
        sep = max(rs, nb.safety_radius_m)
        here = nb.positions_at(t_s)
        enc = classify_encounter(own_id, s0[:3], own_vel, nb.id, here, nb.velocity_at(t_s), sep,
                                 p.cpa_horizon_s, p.cpa_margin)
        encounters.append(enc)
        pos = nb.positions_at(times)
        stand_on = enc.collision_course and own_id is not None and not enc.give_way
        yields = enc.collision_course and not stand_on
        near = float(np.min(np.linalg.norm(pos - s0[:3], axis=-1))) <= v * p.dt_s * m + max(sep, influence)
        if not (near or yields):
            continue
        nb_pos.append(pos)
        # relative motion between two samples is at most (V + V_nb) * gap / V
        nb_req.append(sep + 0.5 * gap_m * (1.0 + nb.max_speed_m_s() / max(v, 1e-9)))
        nb_w.append(p.stand_on_repulsion if stand_on else 1.0)
        nb_vel.append([nb.velocity_at(float(tk)) for tk in times[:, -1]])
        nb_cpa_w.append(1.0 if yields else 0.0)
        nb_sep.append(sep)
        nb_speed.append(nb.max_speed_m_s())
    yielding = [e for e in encounters if e.collision_course and (e.give_way or own_id is None)]
    bias = min(yielding, key=lambda e: e.t_cpa_s).turn_sign if yielding else 0

    ctx = _Ctx(
        limits=limits, params=p, grid=control_grid(limits, p), obs=obs, obs_escape=obs_escape,
        zones=zs, zones_escape=zs_escape,
        nb_pos=np.array(nb_pos, dtype=float).reshape(-1, m, ns, 3), nb_req=np.array(nb_req, dtype=float),
        nb_w=np.array(nb_w, dtype=float), nb_vel=np.array(nb_vel, dtype=float).reshape(-1, m, 3),
        nb_cpa_w=np.array(nb_cpa_w, dtype=float), nb_sep=np.array(nb_sep, dtype=float),
        nb_speed=np.array(nb_speed, dtype=float), speed=v,
        target=target, eps_a=eps_a, k_a=k_a, eps_b=eps_b,
        obs_req=rs + 0.5 * gap_m, rho=rho, tr=max(tr, 1e-12), pr=max(pr, 1e-12), bias_sign=bias,
    )
    warm = None
    if warm_start is not None and len(warm_start.indices) > 1 and warm_start.feasible:
        warm = np.asarray(warm_start.indices[1:], dtype=np.int64)
    found = _search(ctx, s0, u0, warm, fallback=False)
    if found is None and not p.exhaustive and p.beam_retry > 1:  # a wider beam before giving up
        ctx.params = replace(p, beam_width=p.beam_width * p.beam_retry)
        found = _search(ctx, s0, u0, warm, fallback=False)
        ctx.params = p
    feasible = found is not None
    reason = "ok"
    if found is None:
        found = _search(ctx, s0, u0, None, fallback=True)
        reason = "no safe rollout: hold off and report"
        if found is None:  # no pitch-valid control at all (degenerate limits)
            raise ValueError("rhc.solve: no control respects the pitch limits from this state")
    idx, cost, evaluated = found

    controls = ctx.grid[idx]
    states = np.empty((m, 5))
    cur = s0
    samples: list[FloatArray] = []
    for k in range(m):
        samples.extend(step(cur, controls[k], p.dt_s * (i + 1) / ns, limits)[:3] for i in range(ns))
        cur = step(cur, controls[k], p.dt_s, limits)
        states[k] = cur
    pts = np.array(samples)
    clear = margin = math.inf
    if len(obs_all):
        c = float(np.min(obs_all.clearance(pts)))
        clear, margin = min(clear, c), min(margin, c - rs)
    if len(zones_all):
        c = float(np.min(zones_all.signed_distance(pts)))
        clear, margin = min(clear, c), min(margin, c - rs)
    for nb in neighbours:
        c = float(np.min(np.linalg.norm(pts - nb.positions_at(times.reshape(-1)), axis=1)))
        clear, margin = min(clear, c), min(margin, c - max(rs, nb.safety_radius_m))
    return RhcResult(
        controls=controls, states=states, indices=idx,
        times_s=np.asarray(t_s + p.dt_s * np.arange(1, m + 1), dtype=float),
        feasible=feasible, min_clearance_m=clear, min_margin_m=margin, objective=-cost,
        n_evaluated=evaluated, exhaustive=p.exhaustive, reason=reason, encounters=tuple(encounters),
    )
