"""Dubins paths: exact shortest 2D paths and the 3D paths of Vana et al. (ICRA 2020).

2D: ``dubins2d(q0, q1, radius)`` with ``q = (x, y, heading_rad)`` returns the shortest of the six
words ``LSL RSR LSR RSL RLR LRL`` (Dubins 1957; closed forms of Shkel & Lumelsky 2001).
``dubins2d_length_batch`` evaluates all six words over arrays of pairs at once.

3D: ``dubins3d(q0, q1, radius, pitch_min_rad, pitch_max_rad)`` with
``q = (x, y, z, heading_rad, pitch_rad)`` follows Vana, Alves Neto, Faigl, Macharet, "Minimal 3D
Dubins path with bounded curvature and pitch angle" (ICRA 2020): a horizontal Dubins path of radius
``r_h >= radius`` in the xy plane, and a vertical Dubins path in the plane (horizontal arc length s,
altitude z) of radius ``r_v = 1 / sqrt(1/radius^2 - 1/r_h^2)``, so that the 3D curvature
``sqrt(k_h^2 + k_v^2)`` stays within ``1/radius``; ``r_h`` is searched to minimise the length. See
docs/dubins.md for the choices (words, search, helical extension, tolerances).

Headings are radians from +x towards +y; pitch is positive up. Sampled headings are wrapped into
``[-pi, pi)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.errors import GeometryError

Word = Literal["LSL", "RSR", "LSR", "RSL", "RLR", "LRL"]
WORDS: tuple[Word, ...] = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")
# turn direction of each segment: +1 left (counter-clockwise), -1 right, 0 straight
_TURNS: dict[str, tuple[int, int, int]] = {
    "LSL": (1, 0, 1),
    "RSR": (-1, 0, -1),
    "LSR": (1, 0, -1),
    "RSL": (-1, 0, 1),
    "RLR": (-1, 1, -1),
    "LRL": (1, -1, 1),
}
TWO_PI = 2.0 * math.pi
# a normalised arc within this of a full turn is a rounding error of a zero arc
_ARC_SNAP = 1e-10
# normalised centre distance under which two turn circles are one (the straight has no direction)
_COINCIDENT = 1e-10
# normalised slack on "circles touch" tests (inner tangents, CCC), absorbing rounding
_TANGENT_TOL = 1e-10


def _mod2pi(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angles into ``[0, 2 pi)``, with values a rounding error below ``2 pi`` snapped to 0."""
    m = a - TWO_PI * np.floor(a * (1.0 / TWO_PI))
    return np.where((m > TWO_PI - _ARC_SNAP) | (m < 0.0), 0.0, m)


def wrap_pi(a: ArrayLike) -> NDArray[np.float64]:
    """Angles into ``[-pi, pi)``."""
    return (np.asarray(a, dtype=float) + math.pi) % TWO_PI - math.pi


def _words_normalised(
    alpha: NDArray[np.float64], beta: NDArray[np.float64], d: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Segment parameters ``(6, 3, n)`` (arc angles / straight length over radius) of every word.

    The problem is normalised: start at the origin, goal at ``(d, 0)``, headings ``alpha``, ``beta``
    relative to the start->goal direction, unit radius. Infeasible words get ``inf``.
    """
    return _words_trig(alpha, beta, np.sin(alpha), np.cos(alpha), np.sin(beta), np.cos(beta), d)


def _words_trig(
    alpha: NDArray[np.float64], beta: NDArray[np.float64],
    sa: NDArray[np.float64], ca: NDArray[np.float64], sb: NDArray[np.float64], cb: NDArray[np.float64],
    d: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``_words_normalised`` with the sines and cosines of ``alpha`` and ``beta`` given.

    The four centre-to-centre vectors (LSL, RSR, LSR, RSL; RLR and LRL reuse RSR's and LSL's) are
    stacked so each function runs once over all words (few numpy calls: this runs for every batch).
    """
    shape = np.shape(alpha)
    out = np.full((6, 3) + shape, np.inf)
    with np.errstate(invalid="ignore"):
        # centres: left (-sa, ca) / (d - sb, cb), right (sa, -ca) / (d + sb, -cb)
        vx = np.stack([d - sb + sa, d + sb - sa, d + sb + sa, d - sb - sa])  # LSL RSR LSR RSL
        vy = np.stack([cb - ca, ca - cb, -cb - ca, cb + ca])
        dist = np.hypot(vx, vy)
        ang = np.arctan2(vy, vx)
        # LSL, RSR: outer tangents (one circle: a single arc)
        th_out = np.where(dist[:2] > _COINCIDENT, ang[:2], alpha)
        # LSR, RSL: inner tangents, circles must not overlap
        ok_in = dist[2:] >= 2.0 - _TANGENT_TOL
        p_in = np.sqrt(np.maximum(dist[2:] * dist[2:] - 4.0, 0.0))
        th_in = ang[2:] - np.arctan2(np.array([-2.0, 2.0]).reshape((2,) + (1,) * len(shape)), p_in)
        # RLR (RSR's centres), LRL (LSL's): a third circle touching both; the middle arc is
        # 2 pi - 2 asin(dc / 4) > pi (Dubins: the shorter branch is never optimal)
        dc = dist[1::-1]  # RLR, LRL
        ok_ccc = (dc <= 4.0 + _TANGENT_TOL) & (dc > _COINCIDENT)
        p_ccc = TWO_PI - 2.0 * np.arcsin(np.minimum(0.25 * dc, 1.0))
        t_ccc = _mod2pi(np.stack([alpha - ang[1], -alpha + ang[0]]) + 0.5 * p_ccc)
        first = _mod2pi(np.stack([th_out[0] - alpha, alpha - th_out[1], th_in[0] - alpha, alpha - th_in[1]]))
        third = _mod2pi(np.stack([beta - th_out[0], th_out[1] - beta, th_in[0] - beta, beta - th_in[1],
                                  alpha - beta - t_ccc[0] + p_ccc[0], beta - alpha - t_ccc[1] + p_ccc[1]]))
        out[0:2, 0] = first[0:2]
        out[0:2, 1] = dist[0:2]
        out[0:2, 2] = third[0:2]
        out[2:4, 0] = np.where(ok_in, first[2:4], np.inf)
        out[2:4, 1] = np.where(ok_in, p_in, np.inf)
        out[2:4, 2] = np.where(ok_in, third[2:4], np.inf)
        out[4:6, 0] = np.where(ok_ccc, t_ccc, np.inf)
        out[4:6, 1] = np.where(ok_ccc, p_ccc, np.inf)
        out[4:6, 2] = np.where(ok_ccc, third[4:6], np.inf)
    return out


def _normalise(
    q0: NDArray[np.float64], q1: NDArray[np.float64], radius: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    dx = q1[..., 0] - q0[..., 0]
    dy = q1[..., 1] - q0[..., 1]
    d = np.hypot(dx, dy) / radius
    th = np.where(d > 0.0, np.arctan2(dy, dx), 0.0)
    return _mod2pi(q0[..., 2] - th), _mod2pi(q1[..., 2] - th), d


def _check_radius(radius: ArrayLike) -> NDArray[np.float64]:
    r = np.asarray(radius, dtype=float)
    if not np.all(np.isfinite(r)) or np.any(r <= 0.0):
        raise GeometryError(f"Dubins radius must be finite and > 0, got {radius!r}")
    return r


def _same_pose(
    q0: NDArray[np.float64], q1: NDArray[np.float64], radius: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """Pairs whose poses coincide (within rounding): the shortest path is empty."""
    dpos = np.hypot(q1[..., 0] - q0[..., 0], q1[..., 1] - q0[..., 1])
    dh = np.abs(wrap_pi(q1[..., 2] - q0[..., 2]))
    return (dpos <= 1e-12 * np.maximum(radius, 1.0)) & (dh <= 1e-12)


@dataclass(frozen=True, eq=False)
class DubinsPath2D:
    """One 2D Dubins path: ``kind`` and its three segment lengths (m) in order."""

    q0: tuple[float, float, float]
    q1: tuple[float, float, float]
    radius_m: float
    kind: Word
    segment_lengths_m: tuple[float, float, float]
    length: float = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "length", float(sum(self.segment_lengths_m)))

    @property
    def length_m(self) -> float:
        return self.length

    def pose_at(self, s_m: ArrayLike) -> NDArray[np.float64]:
        """Pose(s) ``(..., 3)`` at arc length(s) ``s_m`` from ``q0`` (clipped to ``[0, length]``).

        The end pose is ``q1`` to rounding; headings are wrapped into ``[-pi, pi)``.
        """
        s = np.clip(np.asarray(s_m, dtype=float), 0.0, self.length)
        r = self.radius_m
        x = np.full(s.shape, self.q0[0])
        y = np.full(s.shape, self.q0[1])
        h = np.full(s.shape, self.q0[2])
        done = np.zeros(s.shape)
        for turn, seg in zip(_TURNS[self.kind], self.segment_lengths_m, strict=True):
            ds = np.clip(s - done, 0.0, seg)
            x, y, h = _advance(x, y, h, ds, turn, r)
            done = done + seg
        return np.stack([x, y, wrap_pi(h)], axis=-1)

    def sample(self, step_m: float) -> NDArray[np.float64]:
        """Poses ``(n, 3)`` evenly spaced (at most ``step_m`` apart) from ``q0`` to ``q1`` inclusive.

        The first and last rows are ``q0`` and ``q1`` exactly (headings wrapped into ``[-pi, pi)``).
        """
        out = self.pose_at(_stations(self.length, step_m))
        out[0] = (self.q0[0], self.q0[1], wrap_pi(self.q0[2]))
        out[-1] = (self.q1[0], self.q1[1], wrap_pi(self.q1[2]))
        return out


def _advance(
    x: NDArray[np.float64], y: NDArray[np.float64], h: NDArray[np.float64], ds: NDArray[np.float64],
    turn: int, r: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Move along a straight (``turn == 0``) or an arc of radius ``r`` (+1 left, -1 right) by ``ds``."""
    if turn == 0:
        return x + ds * np.cos(h), y + ds * np.sin(h), h
    dh = turn * ds / r
    h1 = h + dh
    # chord of the arc: exact for any angle
    x1 = x + turn * r * (np.sin(h1) - np.sin(h))
    y1 = y - turn * r * (np.cos(h1) - np.cos(h))
    return x1, y1, h1


def _stations(length: float, step_m: float) -> NDArray[np.float64]:
    if not step_m > 0.0 or not math.isfinite(step_m):
        raise GeometryError(f"sampling step must be finite and > 0, got {step_m!r}")
    n = max(2, math.ceil(length / step_m - 1e-9) + 1)
    return np.linspace(0.0, length, n)


def _as_pose(q: Sequence[float] | ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    a = np.asarray(q, dtype=float)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise GeometryError(f"{name} must be {n} finite numbers, got {q!r}")
    return a


def dubins2d_words(q0: ArrayLike, q1: ArrayLike, radius: float) -> dict[Word, float]:
    """Length (m) of every word between two poses (``inf`` where a word does not exist)."""
    a0, a1 = _as_pose(q0, 3, "q0"), _as_pose(q1, 3, "q1")
    r = float(_check_radius(radius))
    alpha, beta, d = _normalise(a0, a1, np.asarray(r))
    params = _words_normalised(alpha, beta, d)
    return {w: float(params[i].sum() * r) for i, w in enumerate(WORDS)}


def dubins2d(q0: ArrayLike, q1: ArrayLike, radius: float) -> DubinsPath2D:
    """Shortest path of bounded turn radius from pose ``q0`` to pose ``q1`` (``(x, y, heading_rad)``)."""
    a0, a1 = _as_pose(q0, 3, "q0"), _as_pose(q1, 3, "q1")
    r = float(_check_radius(radius))
    pose0 = (float(a0[0]), float(a0[1]), float(a0[2]))
    pose1 = (float(a1[0]), float(a1[1]), float(a1[2]))
    if bool(_same_pose(a0, a1, np.asarray(r))):
        return DubinsPath2D(pose0, pose1, r, "LSL", (0.0, 0.0, 0.0))
    alpha, beta, d = _normalise(a0, a1, np.asarray(r))
    params = _words_normalised(alpha, beta, d)
    totals = params.sum(axis=1)
    best = int(np.argmin(totals))
    seg = params[best] * r
    return DubinsPath2D(pose0, pose1, r, WORDS[best], (float(seg[0]), float(seg[1]), float(seg[2])))


def _batch_args(
    q0s: ArrayLike, q1s: ArrayLike, n_cols: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    a0 = np.asarray(q0s, dtype=float)
    a1 = np.asarray(q1s, dtype=float)
    if a0.ndim != 2 or a0.shape[1] != n_cols or a0.shape != a1.shape:
        raise GeometryError(f"pose arrays must both be (n, {n_cols}), got {a0.shape} and {a1.shape}")
    return a0, a1


def dubins2d_length_batch(q0s: ArrayLike, q1s: ArrayLike, radius: ArrayLike) -> NDArray[np.float64]:
    """Shortest Dubins length (m) of each pair ``(q0s[i], q1s[i])``, all six words at once.

    ``q0s``, ``q1s``: ``(n, 3)``; ``radius``: a scalar or ``(n,)``. Equal to ``dubins2d(...).length``.
    """
    a0, a1 = _batch_args(q0s, q1s, 3)
    r = np.broadcast_to(_check_radius(radius), (a0.shape[0],))
    alpha, beta, d = _normalise(a0, a1, r)
    best = _words_normalised(alpha, beta, d).sum(axis=1).min(axis=0) * r
    return np.where(_same_pose(a0, a1, r), 0.0, best)


def _advance_segment(
    q: NDArray[np.float64], ds: NDArray[np.float64], t: NDArray[np.float64], r: float,
) -> NDArray[np.float64]:
    """Poses ``(m, 3)`` after ``ds`` along a segment of turn ``t`` (0 straight, +-1 left / right) at
    radius ``r`` from poses ``q``."""
    x, y, h = q[:, 0], q[:, 1], q[:, 2]
    straight = t == 0.0
    h1 = h + np.where(straight, 0.0, t * ds / r)
    safe_t = np.where(straight, 1.0, t)
    x1 = np.where(straight, x + ds * np.cos(h), x + safe_t * r * (np.sin(h1) - np.sin(h)))
    y1 = np.where(straight, y + ds * np.sin(h), y - safe_t * r * (np.cos(h1) - np.cos(h)))
    return np.column_stack([x1, y1, h1])


def dubins2d_sample_batch(
    q0s: ArrayLike, q1s: ArrayLike, radius: float, step_m: float, *, rank: int = 0,
) -> tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.float64]]:
    """The shortest path of each pair sampled as ``dubins2d(q0, q1, radius).sample(step_m)`` does, all
    at once: ``(poses (N, 3), offsets (n + 1,), lengths (n,))``; path ``i`` is
    ``poses[offsets[i]:offsets[i + 1]]``. ``rank`` > 0 takes the ``rank``-th shortest of the six words
    instead (the shortest where fewer are feasible): another way round, when the shortest one is in the
    way of something."""
    a0, a1 = _batch_args(q0s, q1s, 3)
    r = float(_check_radius(radius))
    n = a0.shape[0]
    if n == 0:
        return np.zeros((0, 3)), np.zeros(1, dtype=np.intp), np.zeros(0)
    if not 0 <= rank < len(WORDS):
        raise GeometryError(f"rank must be in [0, {len(WORDS)}), got {rank!r}")
    alpha, beta, d = _normalise(a0, a1, np.full(n, r))
    params = _words_normalised(alpha, beta, d)  # (6, 3, n)
    total = params.sum(axis=1)
    best = np.argmin(total, axis=0)
    if rank:
        alt = np.argsort(total, axis=0, kind="stable")[rank]
        best = np.where(np.isfinite(total[alt, np.arange(n)]), alt, best)
    seg = params[best, :, np.arange(n)] * r  # (n, 3)
    same = _same_pose(a0, a1, np.full(n, r))
    seg[same] = 0.0
    best[same] = 0
    lengths = seg.sum(axis=1)
    if not step_m > 0.0 or not math.isfinite(step_m):
        raise GeometryError(f"sampling step must be finite and > 0, got {step_m!r}")
    counts = np.maximum(2, np.ceil(lengths / step_m - 1e-9).astype(np.intp) + 1)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.intp)
    owner = np.repeat(np.arange(n), counts)
    k = np.arange(offsets[-1]) - offsets[owner]
    s = lengths[owner] * k / (counts[owner] - 1)
    turns = np.array([_TURNS[w] for w in WORDS], dtype=float)[best]  # (n, 3)
    # each path's pose at the start of each of its three segments (a few per path), then each sample
    # from the start of the segment it is on: the same arithmetic as advancing every sample through
    # all three segments (a segment a sample has passed adds its full length, one it has not reached
    # adds exactly nothing), once per sample instead of three times
    starts = np.empty((3, n, 3))
    starts[0] = a0
    done_seg = np.zeros((3, n))
    for j in range(2):
        starts[j + 1] = _advance_segment(starts[j], seg[:, j], turns[:, j], r)
        done_seg[j + 1] = done_seg[j] + seg[:, j]
    on = np.zeros(len(s), dtype=np.intp)
    for j in (1, 2):
        on += s - done_seg[j][owner] > 0.0
    base = starts[on, owner]
    ds = np.clip(s - done_seg[on, owner], 0.0, seg[owner, on])
    pose = _advance_segment(base, ds, turns[owner, on], r)
    out = np.column_stack([pose[:, 0], pose[:, 1], wrap_pi(pose[:, 2])])
    first, last = offsets[:-1], offsets[1:] - 1
    out[first] = np.column_stack([a0[:, 0], a0[:, 1], wrap_pi(a0[:, 2])])
    out[last] = np.column_stack([a1[:, 0], a1[:, 1], wrap_pi(a1[:, 2])])
    return out, offsets, lengths


# =============================================================================================
# 3D: Vana, Alves Neto, Faigl, Macharet (ICRA 2020), with a helical extension.

# the coupling angle phi: horizontal radius radius / sin(phi), vertical radius radius / cos(phi),
# so 1/r_h^2 + 1/r_v^2 = 1/radius^2. Searched inside [_PHI_LO, _PHI_HI] (each radius <= 1e4 radius).
_PHI_LO = math.asin(1e-4)
_PHI_HI = math.acos(1e-4)
_GRID = 12  # coarse grid over phi, then finer grids round the best grid point
# then _REFINE_ROUNDS grids of _REFINE_POINTS round the best: the bracket shrinks (k + 1) / 2 = 4.5x a
# round, 7 rounds ~ 4e4x (a golden section's 22 steps: 0.618^22 ~ 1 / 4e4)
_REFINE_POINTS = 8
_REFINE_ROUNDS = 7
_PITCH_TOL = 1e-9  # rad of slack on the pitch limits and on arc directions (rounding only)
# climbs steeper than this fraction of what the shortest horizontal path allows also try a loop
_LOOP_TRIGGER = 0.5
_UB_PHI = math.pi / 4.0  # the paper's safe decoupled solution: r_h = r_v = sqrt(2) radius

_V_WORDS: tuple[Word, ...] = ("LSL", "RSR", "LSR", "RSL")


@dataclass(frozen=True)
class _Pairs3D:
    """Per-pair constants of a batch of 3D problems (arrays of shape (n,))."""

    dxy: NDArray[np.float64]
    alpha: NDArray[np.float64]
    beta: NDArray[np.float64]
    sa: NDArray[np.float64]
    ca: NDArray[np.float64]
    sb: NDArray[np.float64]
    cb: NDArray[np.float64]
    same_xy_pose: NDArray[np.bool_]
    dz: NDArray[np.float64]
    w0: NDArray[np.float64]
    w1: NDArray[np.float64]
    sw0: NDArray[np.float64]
    cw0: NDArray[np.float64]
    sw1: NDArray[np.float64]
    cw1: NDArray[np.float64]
    radius: NDArray[np.float64]
    pmin: NDArray[np.float64]
    pmax: NDArray[np.float64]

    def take(self, idx: NDArray[np.intp]) -> _Pairs3D:
        return _Pairs3D(**{k: getattr(self, k)[idx] for k in self.__dataclass_fields__})


def _pairs3d(
    q0: NDArray[np.float64], q1: NDArray[np.float64], radius: ArrayLike, pmin: ArrayLike, pmax: ArrayLike
) -> _Pairs3D:
    n = q0.shape[0]
    r = np.broadcast_to(_check_radius(radius), (n,)).astype(float)
    lo = np.broadcast_to(np.asarray(pmin, dtype=float), (n,)).astype(float)
    hi = np.broadcast_to(np.asarray(pmax, dtype=float), (n,)).astype(float)
    ok = np.all(lo <= 0.0) and np.all(hi >= 0.0) and np.all(lo > -math.pi / 2) and np.all(hi < math.pi / 2)
    if not ok:
        raise GeometryError("pitch limits must satisfy -pi/2 < pitch_min <= 0 <= pitch_max < pi/2")
    if not np.all(np.isfinite(q0)) or not np.all(np.isfinite(q1)):
        raise GeometryError("3D poses must be finite")
    for name, w in (("q0", q0[:, 4]), ("q1", q1[:, 4])):
        if np.any(w < lo - _PITCH_TOL) or np.any(w > hi + _PITCH_TOL):
            raise GeometryError(f"{name} pitch is outside [pitch_min, pitch_max]")
    xy0 = q0[:, [0, 1, 3]]
    xy1 = q1[:, [0, 1, 3]]
    alpha, beta, _ = _normalise(xy0, xy1, np.ones(n))
    w0 = np.clip(q0[:, 4], lo, hi)
    w1 = np.clip(q1[:, 4], lo, hi)
    return _Pairs3D(
        dxy=np.hypot(q1[:, 0] - q0[:, 0], q1[:, 1] - q0[:, 1]),
        alpha=alpha, beta=beta,
        sa=np.sin(alpha), ca=np.cos(alpha), sb=np.sin(beta), cb=np.cos(beta),
        same_xy_pose=_same_pose(xy0, xy1, r),
        dz=q1[:, 2] - q0[:, 2],
        w0=w0, w1=w1, sw0=np.sin(w0), cw0=np.cos(w0), sw1=np.sin(w1), cw1=np.cos(w1),
        radius=r, pmin=lo, pmax=hi,
    )


def _horizontal_params(pp: _Pairs3D, r_h: NDArray[np.float64]) -> NDArray[np.float64]:
    """Normalised parameters ``(6, 3, n)`` of every horizontal word at radius ``r_h``."""
    return _words_trig(pp.alpha, pp.beta, pp.sa, pp.ca, pp.sb, pp.cb, pp.dxy / r_h)


def _horizontal_length(pp: _Pairs3D, r_h: NDArray[np.float64]) -> NDArray[np.float64]:
    best = _horizontal_params(pp, r_h).sum(axis=1).min(axis=0) * r_h
    return np.where(pp.same_xy_pose, 0.0, best)


def _vertical_csc(
    pp: _Pairs3D, span: NDArray[np.float64], r_v: NDArray[np.float64], segments: bool = False
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """CSC paths in the (horizontal arc length, altitude) plane from ``(0, 0, w0)`` to ``(span, dz, w1)``.

    Returns ``(4, n)`` lengths (``inf`` where a word breaks the pitch limits or turns the wrong way)
    and (if ``segments``) ``(4, n, 3)`` segment lengths in metres, for the words ``LSL RSR LSR RSL``
    (L = pitch up).
    """
    n = span.shape[0]
    lengths = np.full((4, n), np.inf)
    segs = np.zeros((4, n, 3) if segments else (0, n, 3))
    dw_s = pp.sw1 - pp.sw0
    dw_c = pp.cw1 - pp.cw0
    ss = pp.sw1 + pp.sw0
    cs = pp.cw1 + pp.cw0
    half = np.sin(0.5 * (pp.w1 - pp.w0))
    small = _COINCIDENT * r_v
    with np.errstate(invalid="ignore", divide="ignore"):
        for k, (vx, vy, first, second) in enumerate(
            (
                (span - r_v * dw_s, pp.dz + r_v * dw_c, 1, 1),  # LSL: up-circle centres (-R sw, R cw)
                (span + r_v * dw_s, pp.dz - r_v * dw_c, -1, -1),  # RSR: down-circle centres (R sw, -R cw)
                (span + r_v * ss, pp.dz - r_v * cs, 1, -1),  # LSR
                (span - r_v * ss, pp.dz + r_v * cs, -1, 1),  # RSL
            )
        ):
            dist = np.hypot(vx, vy)
            if first == second:
                p = dist
                th = np.where(dist > small, np.arctan2(vy, vx), pp.w0)
            else:
                # dist^2 - 4 R^2 without cancellation for large R
                p2 = span * span + pp.dz * pp.dz + 2.0 * r_v * first * (span * ss - pp.dz * cs)
                p2 = p2 - 4.0 * r_v * r_v * half * half
                p = np.sqrt(np.maximum(p2, 0.0))
                ok_t = p2 >= -(_TANGENT_TOL * r_v) ** 2 * 4.0
                th = np.arctan2(vy, vx) + first * np.arctan2(2.0 * r_v, p)
                th = np.where(ok_t, th, np.nan)
            t = first * (th - pp.w0)
            q = second * (pp.w1 - th)
            ok = (t >= -_PITCH_TOL) & (q >= -_PITCH_TOL)
            ok &= (th >= pp.pmin - _PITCH_TOL) & (th <= pp.pmax + _PITCH_TOL)
            t = np.maximum(t, 0.0) * r_v
            q = np.maximum(q, 0.0) * r_v
            lengths[k] = np.where(ok, t + p + q, np.inf)
            if segments:
                segs[k, :, 0] = t
                segs[k, :, 1] = p
                segs[k, :, 2] = q
    return lengths, segs


def _length_at(pp: _Pairs3D, phi: NDArray[np.float64], loops: NDArray[np.float64]) -> NDArray[np.float64]:
    """3D length of the decoupled path at coupling angle ``phi`` with ``loops`` extra horizontal turns."""
    r_h = pp.radius / np.sin(phi)
    r_v = pp.radius / np.cos(phi)
    span = _horizontal_length(pp, r_h) + TWO_PI * loops * r_h
    return _vertical_csc(pp, span, r_v)[0].min(axis=0)


def _search(pp: _Pairs3D, loops: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Best ``(length, phi)`` per pair: a grid over phi, then rounds of finer grids round the best
    point (each over the two cells beside it, all pairs and points in one evaluation: a few calls
    instead of a golden section's many scalar ones; the bracket shrinks to the same width)."""
    n = pp.dz.shape[0]
    cols = np.arange(n)
    grid = np.linspace(_PHI_LO, _PHI_HI, _GRID)
    # the whole grid in one evaluation: pairs tiled G times
    tiled = pp.take(np.tile(cols, _GRID))
    vals = _length_at(tiled, np.repeat(grid, n), np.tile(loops, _GRID)).reshape(_GRID, n)
    j = np.argmin(vals, axis=0)
    best = vals[j, cols]
    best_phi = grid[j]
    a = grid[np.maximum(j - 1, 0)]
    b = grid[np.minimum(j + 1, _GRID - 1)]
    k = _REFINE_POINTS
    frac = np.arange(1, k + 1) / (k + 1.0)  # interior points of [a, b]
    tiled = pp.take(np.tile(cols, k))
    tiled_loops = np.tile(loops, k)
    for _ in range(_REFINE_ROUNDS):
        phis = a[None, :] + frac[:, None] * (b - a)[None, :]  # (k, n)
        f = _length_at(tiled, phis.reshape(-1), tiled_loops).reshape(k, n)
        i = np.argmin(f, axis=0)
        fi = f[i, cols]
        better = fi < best
        best = np.where(better, fi, best)
        best_phi = np.where(better, phis[i, cols], best_phi)
        width = (b - a) / (k + 1.0)
        a, b = np.maximum(best_phi - width, a), np.minimum(best_phi + width, b)
    return best, best_phi


def _ub_loops(pp: _Pairs3D) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Upper bound: the decoupled path at ``r_h = r_v = sqrt(2) radius`` with the fewest loops.

    Returns ``(length, loops)``; the loop count starts from the climb's need and tries three counts.
    """
    n = pp.dz.shape[0]
    phi = np.full(n, _UB_PHI)
    r_h = pp.radius / math.sin(_UB_PHI)
    base = _horizontal_length(pp, r_h)
    slope = np.where(pp.dz >= 0.0, np.tan(pp.pmax), np.tan(-pp.pmin))
    with np.errstate(divide="ignore", invalid="ignore"):
        need = np.where(slope > 0.0, np.abs(pp.dz) / slope, np.where(pp.dz == 0.0, 0.0, np.inf))
        k0 = np.floor(np.maximum(need - base, 0.0) / (TWO_PI * r_h))
    k0 = np.where(np.isfinite(k0), k0, 0.0)
    best = np.full(n, np.inf)
    best_k = np.zeros(n)
    for extra in range(4):
        k = k0 + extra
        f = _length_at(pp, phi, k)
        better = f < best
        best = np.where(better, f, best)
        best_k = np.where(better, k, best_k)
    return best, best_k


@dataclass(frozen=True)
class _Solution3D:
    length: NDArray[np.float64]
    loops: NDArray[np.float64]
    phi: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]


def _pitch_profile_bound(pp: _Pairs3D) -> NDArray[np.float64]:
    """Shortest pitch profile that changes altitude by ``dz``: pitch turns at most at rate 1/radius
    (the vertical part of the curvature) within the limits, from ``w0`` to ``w1``.

    The fastest climb pitches up at the full rate to the limit, holds it, and pitches back; when
    the climb is too small to reach the limit the profile is a triangle with peak ``theta_p``.
    Descents are mirrored climbs.
    """
    up = pp.dz >= 0.0
    h = np.abs(pp.dz)
    lim = np.where(up, pp.pmax, -pp.pmin)
    w0 = np.where(up, pp.w0, -pp.w0)
    w1 = np.where(up, pp.w1, -pp.w1)
    r = pp.radius
    cw = np.cos(w0) + np.cos(w1)
    z_sat = r * (cw - 2.0 * np.cos(lim))  # altitude gained by the two full-rate arcs
    with np.errstate(divide="ignore", invalid="ignore"):
        sat = r * (2.0 * lim - w0 - w1) + (h - z_sat) / np.sin(lim)
        peak = np.arccos(np.clip(0.5 * (cw - h / r), -1.0, 1.0))
    tri = np.where(peak >= np.maximum(w0, w1), r * (2.0 * peak - w0 - w1), r * np.abs(w1 - w0))
    out = np.where(h >= z_sat, sat, tri)
    out = np.where((lim <= 0.0) & (h > 0.0), np.inf, out)
    return np.where(np.isfinite(out) | (h > 0.0), out, 0.0)


def _lower_bound(pp: _Pairs3D) -> NDArray[np.float64]:
    """A length no path can beat (see ``DubinsPath3D``)."""
    steep = np.maximum(-pp.pmin, pp.pmax)
    # pitched by theta, the horizontal projection turns up to 1/(radius cos^2 theta)
    horiz = _horizontal_length(pp, pp.radius * np.cos(steep) ** 2)
    return np.maximum(np.hypot(horiz, pp.dz), _pitch_profile_bound(pp))


def _arc_candidates(pp: _Pairs3D) -> NDArray[np.float64]:
    """Coupling angles ``(5, n)`` at which the rest of a path from a pose in its final arc is exact.

    From a pose inside the last arc of a horizontal (or vertical) Dubins path, the remainder is that
    single arc: one exact radius, which the search (a grid and golden section over a function that
    jumps just past it) almost never hits. The candidates: the radius of the single horizontal arc
    from ``q0`` to ``q1`` (``dxy / (2 |sin((beta - alpha) / 2)|)``), the same nudged down by a
    rounding margin (a radius a rounding error too large must turn the other way round), and the
    radius of the single vertical arc that changes the pitch from ``w0`` to ``w1`` while gaining
    ``dz`` (``|dz| / |cos w1 - cos w0|``). Each is only a value of phi to evaluate: a candidate
    that fits nothing gives a longer (or no) path and is not kept.
    """
    s_lo, s_hi = math.sin(_PHI_LO), math.sin(_PHI_HI)
    c_lo, c_hi = math.cos(_PHI_HI), math.cos(_PHI_LO)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        half = np.abs(np.sin(0.5 * (pp.beta - pp.alpha)))
        s_h = 2.0 * pp.radius * half / pp.dxy  # sin(phi) = radius / r_h
        den = np.abs(2.0 * np.sin(0.5 * (pp.w0 + pp.w1)) * np.sin(0.5 * (pp.w0 - pp.w1)))
        c_v = pp.radius * den / np.abs(pp.dz)  # cos(phi) = radius / r_v
        # two tangent circles (LSR / RSL with no straight): |centre difference| = 2 r_h, i.e.
        # 4 sin^2((alpha - beta) / 2) r_h^2 -+ 2 dxy (sa + sb) r_h - dxy^2 = 0, one positive root
        a2 = 4.0 * np.sin(0.5 * (pp.alpha - pp.beta)) ** 2
        cc = pp.dxy * pp.dxy
        cand_cc = []
        for sign in (1.0, -1.0):  # LSR, RSL
            b = sign * 2.0 * pp.dxy * (pp.sa + pp.sb)
            root = np.sqrt(b * b + 4.0 * a2 * cc)
            r_cc = np.where(b >= 0.0, (b + root) / (2.0 * a2), 2.0 * cc / (root - b))
            cand_cc.append(np.arcsin(np.clip(pp.radius / r_cc, s_lo, s_hi)))
        out = np.stack([
            np.arcsin(np.clip(s_h, s_lo, s_hi)),
            np.arcsin(np.clip(s_h * (1.0 + 1e-12), s_lo, s_hi)),
            np.arccos(np.clip(c_v, c_lo, c_hi)),
            *cand_cc,
        ])
    return np.where(np.isfinite(out), out, _PHI_HI)


def _solve3d(pp: _Pairs3D) -> _Solution3D:
    n = pp.dz.shape[0]
    zeros = np.zeros(n)
    length, phi = _search(pp, zeros)
    # the exact radii of a remaining final arc (see _arc_candidates), all candidates in one call
    cand = _arc_candidates(pp)
    k = cand.shape[0]
    vals = _length_at(pp.take(np.tile(np.arange(n), k)), cand.reshape(-1), np.zeros(k * n)).reshape(k, n)
    j = np.argmin(vals, axis=0)
    v = vals[j, np.arange(n)]
    better = v < length
    length = np.where(better, v, length)
    phi = np.where(better, cand[j, np.arange(n)], phi)
    # a level pair may turn at the bound radius itself: the vertical path is then a straight line
    level = np.flatnonzero((pp.dz == 0.0) & (pp.w0 == 0.0) & (pp.w1 == 0.0))
    if level.size:
        flat = _horizontal_length(pp.take(level), pp.radius[level])
        better_l = flat < length[level]
        length[level] = np.where(better_l, flat, length[level])
        phi[level] = np.where(better_l, math.pi / 2.0, phi[level])
    loops = zeros.copy()
    # helical extension: where the climb is steep for the shortest horizontal path (or no path
    # without loops exists), also search with one extra full turn of the horizontal path
    slope = np.where(pp.dz >= 0.0, np.tan(pp.pmax), np.tan(-pp.pmin))
    shortest_h = _horizontal_length(pp, pp.radius)
    steep = (np.abs(pp.dz) > _LOOP_TRIGGER * slope * shortest_h) | ~np.isfinite(length)
    idx = np.flatnonzero(steep)
    if idx.size:
        sub = pp.take(idx)
        l1, p1 = _search(sub, np.ones(idx.size))
        better = l1 < length[idx]
        length[idx] = np.where(better, l1, length[idx])
        phi[idx] = np.where(better, p1, phi[idx])
        loops[idx] = np.where(better, 1.0, loops[idx])
    upper, k_ub = _ub_loops(pp)
    use_ub = upper < length
    length = np.where(use_ub, upper, length)
    phi = np.where(use_ub, _UB_PHI, phi)
    loops = np.where(use_ub, k_ub, loops)
    return _Solution3D(length=length, loops=loops, phi=phi, lower=_lower_bound(pp), upper=upper)


def _as_batch(q: ArrayLike, n_cols: int, name: str) -> NDArray[np.float64]:
    a = np.asarray(q, dtype=float)
    if a.ndim != 2 or a.shape[1] != n_cols:
        raise GeometryError(f"{name} must be (n, {n_cols}), got {a.shape}")
    return a


def dubins3d_length_batch(
    q0s: ArrayLike, q1s: ArrayLike, radius: ArrayLike, pitch_min_rad: ArrayLike, pitch_max_rad: ArrayLike
) -> NDArray[np.float64]:
    """3D Dubins length (m) of each pair; ``q = (x, y, z, heading_rad, pitch_rad)``, ``(n, 5)`` arrays.

    ``radius`` and the pitch limits are scalars or ``(n,)``. Equal to ``dubins3d(...).length``.
    """
    a0, a1 = _batch_args(q0s, q1s, 5)
    if a0.shape[0] == 0:
        return np.zeros(0)
    return _solve3d(_pairs3d(a0, a1, radius, pitch_min_rad, pitch_max_rad)).length


def dubins3d_lower_bound_batch(
    q0s: ArrayLike, q1s: ArrayLike, radius: ArrayLike, pitch_min_rad: ArrayLike, pitch_max_rad: ArrayLike
) -> NDArray[np.float64]:
    """Lower bound (m) of each pair's 3D Dubins length; cheap (one 2D Dubins length per pair)."""
    a0, a1 = _batch_args(q0s, q1s, 5)
    return _lower_bound(_pairs3d(a0, a1, radius, pitch_min_rad, pitch_max_rad))


def dubins3d_bounds_batch(
    q0s: ArrayLike, q1s: ArrayLike, radius: ArrayLike, pitch_min_rad: ArrayLike, pitch_max_rad: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(lower, upper)`` bounds (m) of each pair's 3D Dubins length (see ``DubinsPath3D``)."""
    a0, a1 = _batch_args(q0s, q1s, 5)
    pp = _pairs3d(a0, a1, radius, pitch_min_rad, pitch_max_rad)
    return _lower_bound(pp), _ub_loops(pp)[0]


@dataclass(frozen=True, eq=False)
class DubinsPath3D:
    """A 3D Dubins path: a horizontal 2D Dubins path (xy, radius ``horizontal_radius_m``, with
    ``loops`` extra full turns added to its first arc) flown along a vertical 2D Dubins path in the
    plane (horizontal arc length, altitude) of radius ``vertical_radius_m``.

    ``lower_bound``: no path with turn radius >= ``radius_m`` and pitch within the limits is
    shorter: the larger of (a) the horizontal Dubins length at radius ``radius cos^2(steepest
    pitch)`` combined with the altitude change and (b) the shortest pitch profile that makes the
    altitude change with pitch rate <= 1/radius per metre and pitch within the limits.
    ``upper_bound``: length of the paper's safe decoupled path (both radii ``sqrt(2) radius``, with
    as many loops as the climb needs); ``length <= upper_bound`` always.
    """

    q0: tuple[float, float, float, float, float]
    q1: tuple[float, float, float, float, float]
    radius_m: float
    pitch_min_rad: float
    pitch_max_rad: float
    horizontal: DubinsPath2D
    vertical: DubinsPath2D
    loops: int
    lower_bound: float
    upper_bound: float

    @property
    def length(self) -> float:
        return self.vertical.length

    @property
    def length_m(self) -> float:
        return self.vertical.length

    @property
    def horizontal_radius_m(self) -> float:
        return self.horizontal.radius_m

    @property
    def vertical_radius_m(self) -> float:
        return self.vertical.radius_m

    @property
    def segment_lengths_m(self) -> tuple[float, float, float]:
        """3D lengths of the vertical path's three segments (climb arc, straight, level-off arc)."""
        return self.vertical.segment_lengths_m

    def pose_at(self, s_m: ArrayLike) -> NDArray[np.float64]:
        """Pose(s) ``(..., 5)`` ``(x, y, z, heading, pitch)`` at 3D arc length(s) ``s_m`` from ``q0``."""
        sz = self.vertical.pose_at(s_m)
        xyh = self.horizontal.pose_at(sz[..., 0])
        return np.stack([xyh[..., 0], xyh[..., 1], sz[..., 1], xyh[..., 2], sz[..., 2]], axis=-1)

    def sample(self, step_m: float) -> NDArray[np.float64]:
        """Poses ``(n, 5)`` evenly spaced in 3D arc length (at most ``step_m``) from ``q0`` to ``q1``.

        The first and last rows are ``q0`` and ``q1`` exactly (headings wrapped into ``[-pi, pi)``).
        """
        out = self.pose_at(_stations(self.length, step_m))
        for row, q in ((0, self.q0), (-1, self.q1)):
            out[row] = (q[0], q[1], q[2], float(wrap_pi(q[3])), q[4])
        return out


def dubins3d(
    q0: ArrayLike, q1: ArrayLike, radius: float, pitch_min_rad: float, pitch_max_rad: float
) -> DubinsPath3D:
    """3D Dubins path from ``q0`` to ``q1`` (``(x, y, z, heading_rad, pitch_rad)``) with turn radius
    at least ``radius`` (curvature <= 1/radius in 3D) and pitch within ``[pitch_min, pitch_max]``."""
    a0, a1 = _as_pose(q0, 5, "q0"), _as_pose(q1, 5, "q1")
    return dubins3d_batch(a0[None, :], a1[None, :], radius, pitch_min_rad, pitch_max_rad)[0]


def dubins3d_batch(
    q0s: ArrayLike, q1s: ArrayLike, radius: float, pitch_min_rad: float, pitch_max_rad: float
) -> list[DubinsPath3D]:
    """:func:`dubins3d` of every pair of ``(n, 5)`` poses, the search over all of them at once."""
    b0, b1 = _batch_args(q0s, q1s, 5)
    if b0.shape[0] == 0:
        return []
    pp_all = _pairs3d(b0, b1, radius, pitch_min_rad, pitch_max_rad)
    sol = _solve3d(pp_all)
    out: list[DubinsPath3D] = []
    for i in range(b0.shape[0]):
        a0, a1 = b0[i], b1[i]
        if not math.isfinite(float(sol.length[i])):
            raise GeometryError(f"no 3D Dubins path found from {tuple(a0)} to {tuple(a1)}")
        pp = pp_all.take(np.array([i]))
        phi = float(sol.phi[i])
        loops = int(sol.loops[i])
        r = float(pp.radius[0])
        r_h = r / math.sin(phi)
        r_v = r / math.cos(phi)
        # horizontal path at r_h, loops added to its first arc
        if bool(pp.same_xy_pose[0]):
            word_h: Word = "LSL"
            seg_h = np.zeros(3)
        else:
            params = _horizontal_params(pp, np.array([r_h]))[:, :, 0]
            best = int(np.argmin(params.sum(axis=1)))
            word_h, seg_h = WORDS[best], params[best] * r_h
        seg_h[0] += loops * TWO_PI * r_h
        pose0 = (float(a0[0]), float(a0[1]), float(a0[2]), float(a0[3]), float(pp.w0[0]))
        pose1 = (float(a1[0]), float(a1[1]), float(a1[2]), float(a1[3]), float(pp.w1[0]))
        horizontal = DubinsPath2D(
            (pose0[0], pose0[1], pose0[3]), (pose1[0], pose1[1], pose1[3]), r_h, word_h,
            (float(seg_h[0]), float(seg_h[1]), float(seg_h[2])),
        )
        span = np.array([horizontal.length])
        lengths, segs = _vertical_csc(pp, span, np.array([r_v]), segments=True)
        kv = int(np.argmin(lengths[:, 0]))
        sv = segs[kv, 0]
        vertical = DubinsPath2D(
            (0.0, pose0[2], pose0[4]), (horizontal.length, pose1[2], pose1[4]), r_v, _V_WORDS[kv],
            (float(sv[0]), float(sv[1]), float(sv[2])),
        )
        out.append(DubinsPath3D(
            q0=pose0, q1=pose1, radius_m=r, pitch_min_rad=float(pp.pmin[0]), pitch_max_rad=float(pp.pmax[0]),
            horizontal=horizontal, vertical=vertical, loops=loops,
            lower_bound=float(sol.lower[i]), upper_bound=float(sol.upper[i]),
        ))
    return out


def dubins3d_sample_batch(
    q0s: ArrayLike, q1s: ArrayLike, radius: float, pitch_min_rad: float, pitch_max_rad: float, step_m: float
) -> tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.float64]]:
    """Every pair's path of :func:`dubins3d_batch` sampled as its ``sample(step_m)`` does, all at once,
    without building the path objects: ``(poses (N, 5), offsets (n + 1,), lengths (n,))``; path ``i``
    is ``poses[offsets[i]:offsets[i + 1]]``, its length ``lengths[i]``. The same arithmetic as the
    paths' own (equal to the last bit): a caller that only needs points and lengths, such as a
    keep-out router checking hundreds of candidate legs, skips a Python object and two 2D paths per
    leg."""
    b0, b1 = _batch_args(q0s, q1s, 5)
    n = b0.shape[0]
    if n == 0:
        return np.zeros((0, 5)), np.zeros(1, dtype=np.intp), np.zeros(0)
    if not step_m > 0.0 or not math.isfinite(step_m):
        raise GeometryError(f"sampling step must be finite and > 0, got {step_m!r}")
    pp = _pairs3d(b0, b1, radius, pitch_min_rad, pitch_max_rad)
    sol = _solve3d(pp)
    bad = ~np.isfinite(sol.length)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise GeometryError(f"no 3D Dubins path found from {tuple(b0[i])} to {tuple(b1[i])}")
    r = pp.radius
    # per pair as dubins3d_batch does it (math.sin, not np.sin: the same radii to the last bit)
    r_h = np.array([float(r[i]) / math.sin(float(sol.phi[i])) for i in range(n)])
    r_v = np.array([float(r[i]) / math.cos(float(sol.phi[i])) for i in range(n)])
    params = _horizontal_params(pp, r_h)  # (6, 3, n)
    best_h = np.argmin(params.sum(axis=1), axis=0)
    seg_h = params[best_h, :, np.arange(n)] * r_h[:, None]  # (n, 3)
    same = np.asarray(pp.same_xy_pose, dtype=bool)
    seg_h[same] = 0.0
    best_h[same] = 0  # LSL
    seg_h[:, 0] += sol.loops.astype(int) * TWO_PI * r_h
    span = seg_h[:, 0] + seg_h[:, 1] + seg_h[:, 2]
    v_len, v_segs = _vertical_csc(pp, span, r_v, segments=True)
    kv = np.argmin(v_len, axis=0)
    seg_v = v_segs[kv, np.arange(n)]  # (n, 3)
    lengths = seg_v[:, 0] + seg_v[:, 1] + seg_v[:, 2]
    counts = np.maximum(2, np.ceil(lengths / step_m - 1e-9).astype(np.intp) + 1)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.intp)
    owner = np.repeat(np.arange(n), counts)
    k = np.arange(offsets[-1]) - offsets[owner]
    last = offsets[1:] - 1
    s = k * (lengths / (counts - 1))[owner]  # np.linspace(0, length, count) of each path
    s[last] = lengths
    v_turns = np.array([_TURNS[w] for w in _V_WORDS], dtype=float)[kv]
    h_turns = np.array([_TURNS[w] for w in WORDS], dtype=float)[best_h]
    v0 = np.column_stack([np.zeros(n), b0[:, 2], pp.w0])
    h_at, z_at, pitch = _along(v0, seg_v, v_turns, r_v, owner, s).T
    x_at, y_at, head = _along(b0[:, [0, 1, 3]], seg_h, h_turns, r_h, owner, h_at).T
    out = np.column_stack([x_at, y_at, z_at, wrap_pi(head), wrap_pi(pitch)])
    first = offsets[:-1]
    out[first] = np.column_stack([b0[:, 0], b0[:, 1], b0[:, 2], wrap_pi(b0[:, 3]), pp.w0])
    out[last] = np.column_stack([b1[:, 0], b1[:, 1], b1[:, 2], wrap_pi(b1[:, 3]), pp.w1])
    return out, offsets, lengths


def _along(q0: NDArray[np.float64], seg: NDArray[np.float64], turns: NDArray[np.float64],
           r: NDArray[np.float64], owner: NDArray[np.intp], s: NDArray[np.float64]) -> NDArray[np.float64]:
    """Poses ``(m, 3)`` (unwrapped heading) at arc lengths ``s`` along 2D Dubins paths given by their
    start poses ``q0 (n, 3)``, segment lengths ``seg (n, 3)``, turns ``(n, 3)`` and radii ``r (n,)``;
    sample ``j`` is on path ``owner[j]``, ``s`` clipped to that path's length as
    :meth:`DubinsPath2D.pose_at` does, and advanced through every segment as it does (one not reached
    adds exactly nothing)."""
    total = seg[:, 0] + seg[:, 1] + seg[:, 2]
    s = np.clip(s, 0.0, total[owner])
    q = q0[owner]
    rr = r[owner]
    done = np.zeros(len(s))
    for j in range(3):
        sj = seg[owner, j]
        ds = np.clip(s - done, 0.0, sj)
        q = _advance_segment_r(q, ds, turns[owner, j], rr)
        done = done + sj
    return q


def _advance_segment_r(q: NDArray[np.float64], ds: NDArray[np.float64], t: NDArray[np.float64],
                       r: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_advance` of each row (its own turn and radius): the same operations, element by element."""
    x, y, h = q[:, 0], q[:, 1], q[:, 2]
    straight = t == 0.0
    safe_t = np.where(straight, 1.0, t)
    h1 = np.where(straight, h, h + safe_t * ds / r)
    x1 = np.where(straight, x + ds * np.cos(h), x + safe_t * r * (np.sin(h1) - np.sin(h)))
    y1 = np.where(straight, y + ds * np.sin(h), y - safe_t * r * (np.cos(h1) - np.cos(h)))
    return np.column_stack([x1, y1, h1])


def dubins3d_lower_bound(
    q0: ArrayLike, q1: ArrayLike, radius: float, pitch_min_rad: float, pitch_max_rad: float
) -> float:
    """Lower bound (m) on any 3D path of turn radius >= ``radius`` and pitch within the limits."""
    a0, a1 = _as_pose(q0, 5, "q0"), _as_pose(q1, 5, "q1")
    return float(_lower_bound(_pairs3d(a0[None, :], a1[None, :], radius, pitch_min_rad, pitch_max_rad))[0])


def dubins3d_upper_bound(
    q0: ArrayLike, q1: ArrayLike, radius: float, pitch_min_rad: float, pitch_max_rad: float
) -> float:
    """Length (m) of the safe decoupled path (both radii ``sqrt(2) radius``); ``dubins3d`` is no longer."""
    a0, a1 = _as_pose(q0, 5, "q0"), _as_pose(q1, 5, "q1")
    return float(_ub_loops(_pairs3d(a0[None, :], a1[None, :], radius, pitch_min_rad, pitch_max_rad))[0][0])
