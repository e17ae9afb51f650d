"""Guidance laws that fly model (1) (``common.kinematics``) within its limits: pure and vectorised.

Every function broadcasts over leading axes, so one call steers one vehicle (scalars) or a whole
fleet (arrays of shape ``(n,)``). Angles in radians, positions in the local ENU frame, heading
``phi`` measured from +x towards +y (as in ``common.kinematics``). They return the controls of
model (1): a heading rate and a pitch rate, already clipped to the airframe's limits.

Laws:

- :func:`track_turn_rate`: follow the straight segment ``a -> b`` (L1 guidance of Park, Deyst &
  How, 2004: lateral rate ``2 V sin(eta) / L1`` towards the point of the segment ``L1`` ahead);
  when the segment's end is the aim point, pure pursuit of it (:func:`pursuit_turn_rate`).
- :func:`pursuit_turn_rate`: steer onto the arc through a point; when the point lies inside the
  minimum turning circle (unreachable at this heading) fly straight until it is reachable, so the
  vehicle never circles a point it can never reach.
- :func:`orbit_turn_rate`: a vector field that converges onto a circle (Nelson et al., 2007).
- :func:`climb_pitch_rate`: pitch towards a target altitude without overshoot: the commanded
  pitch is small enough that the vehicle can level off at the pitch-rate limit by the time it
  gets there.
- :func:`aim_turn_rate`: the L1 law towards an aim point the caller picked on its own path (a
  look-ahead along a polyline of waypoints).
- :func:`controls`: dispatch by mode code (``TRACK``, ``ORBIT``, ``POINT``, ``HEADING``, ``AIM``, ``NONE``)
  so a fleet whose vehicles do different things still steps with one call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.arrays import clip
from common.kinematics import OMEGA, PHI, Limits

FloatArray = NDArray[np.float64]

NONE, TRACK, ORBIT, POINT, HEADING, AIM = 0, 1, 2, 3, 4, 5
"""Mode codes of :func:`controls`."""


def _wrap(a: FloatArray) -> FloatArray:
    return np.asarray((a + np.pi) % (2.0 * np.pi) - np.pi, dtype=float)


def pursuit_turn_rate(
    pos_xy: ArrayLike,
    heading_rad: ArrayLike,
    target_xy: ArrayLike,
    speed_m_s: ArrayLike,
    max_turn_rate_rad_s: ArrayLike,
) -> FloatArray:
    """Heading rate onto the arc through ``target_xy`` (``(..., 2)``), clipped to the limit.

    The arc tangent to the current heading through a point at distance ``d`` and bearing error
    ``eta`` has curvature ``2 sin(eta) / d``. If that exceeds ``max_turn_rate / V`` the point is
    inside the turning circle: fly straight (rate 0) until it is not.
    """
    p = np.asarray(pos_xy, dtype=float)
    t = np.asarray(target_xy, dtype=float)
    v = np.asarray(speed_m_s, dtype=float)
    tr = np.asarray(max_turn_rate_rad_s, dtype=float)
    d = t - p
    dist = np.hypot(d[..., 0], d[..., 1])
    eta = _wrap(np.arctan2(d[..., 1], d[..., 0]) - np.asarray(heading_rad, dtype=float))
    kappa = 2.0 * np.sin(eta) / np.maximum(dist, 1e-6)
    rate = v * kappa
    behind = np.abs(eta) > 0.5 * np.pi
    # ahead: the exact arc when flyable, else straight (the point is inside the turning circle);
    # behind: turn at the limit towards it when it is outside the turning circle, else straight
    reachable = np.abs(rate) <= tr * (1.0 + 1e-9)
    out = np.where(reachable, rate, 0.0)
    out = np.where(behind & reachable, np.sign(eta) * tr, out)
    return np.asarray(clip(out, -tr, tr), dtype=float)


def aim_turn_rate(
    pos_xy: ArrayLike,
    heading_rad: ArrayLike,
    aim_xy: ArrayLike,
    speed_m_s: ArrayLike,
    max_turn_rate_rad_s: ArrayLike,
) -> FloatArray:
    """L1 law towards an aim point chosen by the caller on its path: ``2 V sin(eta) / d`` (``d`` the
    distance to the aim point), clipped; an aim point behind the vehicle gets the full rate its way.

    With the aim point a fixed distance ahead *along* the path, the vehicle flies an arc of the path's
    own curvature exactly (the chord to a point on a circle subtends the tangent angle ``eta``).
    """
    p = np.asarray(pos_xy, dtype=float)
    t = np.asarray(aim_xy, dtype=float)
    v = np.asarray(speed_m_s, dtype=float)
    tr = np.asarray(max_turn_rate_rad_s, dtype=float)
    d = t - p
    dist = np.hypot(d[..., 0], d[..., 1])
    eta = _wrap(np.arctan2(d[..., 1], d[..., 0]) - np.asarray(heading_rad, dtype=float))
    rate = clip(2.0 * v * np.sin(eta) / np.maximum(dist, 1e-6), -tr, tr)
    rate = np.where(np.abs(eta) > 0.5 * np.pi, np.sign(eta) * tr, rate)
    return np.asarray(rate, dtype=float)


def track_turn_rate(
    pos_xy: ArrayLike,
    heading_rad: ArrayLike,
    a_xy: ArrayLike,
    b_xy: ArrayLike,
    speed_m_s: ArrayLike,
    l1_m: ArrayLike,
    max_turn_rate_rad_s: ArrayLike,
) -> tuple[FloatArray, FloatArray]:
    """Heading rate to follow the segment ``a -> b``; also the aim point's fraction along it (0..1).

    The aim point is where the circle of radius ``L1`` around the vehicle meets the segment ahead
    of the vehicle's projection; far from the segment (cross-track >= L1) it is the closest point.
    When the aim point is the end ``b`` (or the start ``a``), the vehicle pursues that point.
    """
    p = np.asarray(pos_xy, dtype=float)
    a = np.asarray(a_xy, dtype=float)
    b = np.asarray(b_xy, dtype=float)
    l1 = np.asarray(l1_m, dtype=float)
    v = np.asarray(speed_m_s, dtype=float)
    tr = np.asarray(max_turn_rate_rad_s, dtype=float)
    hd = np.asarray(heading_rad, dtype=float)
    ab = b - a
    length = np.hypot(ab[..., 0], ab[..., 1])
    safe_len = np.maximum(length, 1e-9)
    ux = ab[..., 0] / safe_len
    uy = ab[..., 1] / safe_len
    ap = p - a
    along = ap[..., 0] * ux + ap[..., 1] * uy
    cross = ux * ap[..., 1] - uy * ap[..., 0]
    far = np.abs(cross) >= l1
    ahead = along + np.sqrt(np.maximum(l1 * l1 - cross * cross, 0.0))
    s = np.where(far, along, ahead)
    s_clip = clip(s, 0.0, length)
    aim = np.stack([a[..., 0] + s_clip * ux, a[..., 1] + s_clip * uy], axis=-1)
    d = aim - p
    eta = _wrap(np.arctan2(d[..., 1], d[..., 0]) - hd)
    l1_rate = clip(2.0 * v * np.sin(eta) / np.maximum(l1, 1e-6), -tr, tr)
    l1_rate = np.where(np.abs(eta) > 0.5 * np.pi, np.sign(eta) * tr, l1_rate)
    at_end = (s >= length) | (s <= 0.0) | (length < 1e-6)
    rate = np.where(at_end, pursuit_turn_rate(p, hd, aim, v, tr), l1_rate)
    frac = np.where(length < 1e-6, 1.0, s_clip / safe_len)
    return np.asarray(rate, dtype=float), np.asarray(frac, dtype=float)


def orbit_turn_rate(
    pos_xy: ArrayLike,
    heading_rad: ArrayLike,
    center_xy: ArrayLike,
    radius_m: ArrayLike,
    direction: ArrayLike,
    speed_m_s: ArrayLike,
    max_turn_rate_rad_s: ArrayLike,
    gain_per_s: float = 0.8,
    field_gain: float = 2.0,
) -> FloatArray:
    """Heading rate onto the circle (``direction`` +1 counter-clockwise, -1 clockwise, seen from above).

    Desired course ``chi = gamma + dir (pi/2 + atan(k (r - R) / R))`` with ``gamma`` the bearing
    from the centre; the rate is a feed-forward ``dir V / R`` near the circle plus a proportional
    correction. ``radius_m`` below the turn radius cannot be held; callers clamp it.
    """
    p = np.asarray(pos_xy, dtype=float)
    c = np.asarray(center_xy, dtype=float)
    big_r = np.maximum(np.asarray(radius_m, dtype=float), 1e-3)
    dr = np.asarray(direction, dtype=float)
    v = np.asarray(speed_m_s, dtype=float)
    tr = np.asarray(max_turn_rate_rad_s, dtype=float)
    rel = p - c
    r = np.hypot(rel[..., 0], rel[..., 1])
    gamma = np.arctan2(rel[..., 1], rel[..., 0])
    err_r = (r - big_r) / big_r
    chi = gamma + dr * (0.5 * np.pi + np.arctan(field_gain * err_r))
    err = _wrap(chi - np.asarray(heading_rad, dtype=float))
    ff = dr * v / big_r * np.exp(-(err_r * err_r) * 4.0)
    return np.asarray(clip(ff + gain_per_s * err, -tr, tr), dtype=float)


def climb_pitch_rate(
    z_m: ArrayLike,
    pitch_rad: ArrayLike,
    z_target_m: ArrayLike,
    speed_m_s: ArrayLike,
    limits: Limits,
    time_constant_s: float = 3.0,
    pitch_tau_s: float = 0.5,
    margin: float = 0.8,
) -> FloatArray:
    """Pitch rate that brings altitude to ``z_target_m`` within the pitch and pitch-rate limits.

    The pitch command is the smallest of: the pitch limit; the climb angle giving a vertical speed
    ``dz / time_constant``; and ``sqrt(2 omega'_max |dz| / V)`` (scaled by ``margin``), the largest
    pitch from which the vehicle can still level off before the target at the pitch-rate limit.
    """
    z = np.asarray(z_m, dtype=float)
    w = np.asarray(pitch_rad, dtype=float)
    v = np.maximum(np.asarray(speed_m_s, dtype=float), 1e-3)
    pr = np.asarray(limits.max_pitch_rate_rad_s, dtype=float)
    wmin = np.asarray(limits.pitch_min_rad, dtype=float)
    wmax = np.asarray(limits.pitch_max_rad, dtype=float)
    dz = np.asarray(z_target_m, dtype=float) - z
    linear = np.arcsin(clip(np.abs(dz) / (v * time_constant_s), 0.0, 1.0))
    braking = margin * np.sqrt(2.0 * pr * np.abs(dz) / v)
    mag = np.minimum(linear, braking)
    w_cmd = clip(np.sign(dz) * mag, wmin, wmax)
    return np.asarray(clip((w_cmd - w) / pitch_tau_s, -pr, pr), dtype=float)


@dataclass(frozen=True)
class Request:
    """What each vehicle flies this step (arrays of shape ``(n,)`` or ``(n, 2)``), for :func:`controls`.

    ``mode``: a code per vehicle. ``a_xy``/``b_xy``: TRACK segment; ``b_xy`` is also the ORBIT centre,
    the POINT target and the AIM point. ``radius_m``/``direction``: ORBIT. ``course_rad``: HEADING.
    ``z_target_m``: altitude to hold or reach. ``speed_m_s``: the speed flown this step.
    ``l1_m``: L1 distance for TRACK.
    """

    mode: NDArray[np.int64]
    a_xy: FloatArray
    b_xy: FloatArray
    radius_m: FloatArray
    direction: FloatArray
    course_rad: FloatArray
    z_target_m: FloatArray
    speed_m_s: FloatArray
    l1_m: FloatArray


def controls(state: ArrayLike, req: Request, limits: Limits) -> FloatArray:
    """``(n, 2)`` controls ``(phi', omega')`` for ``(n, 5)`` states, one guidance law per vehicle's mode."""
    s = np.asarray(state, dtype=float)
    pos = s[..., :2]
    hd = s[..., PHI]
    v = req.speed_m_s
    tr = np.asarray(limits.max_turn_rate_rad_s, dtype=float)
    mode = req.mode
    rate = np.zeros(s.shape[:-1])
    if np.any(mode == TRACK):
        r, _ = track_turn_rate(pos, hd, req.a_xy, req.b_xy, v, req.l1_m, tr)
        rate = np.where(mode == TRACK, r, rate)
    if np.any(mode == ORBIT):
        r = orbit_turn_rate(pos, hd, req.b_xy, req.radius_m, req.direction, v, tr)
        rate = np.where(mode == ORBIT, r, rate)
    if np.any(mode == POINT):
        r = pursuit_turn_rate(pos, hd, req.b_xy, v, tr)
        rate = np.where(mode == POINT, r, rate)
    if np.any(mode == AIM):
        r = aim_turn_rate(pos, hd, req.b_xy, v, tr)
        rate = np.where(mode == AIM, r, rate)
    if np.any(mode == HEADING):
        r = clip(_wrap(req.course_rad - hd) / 1.0, -tr, tr)
        rate = np.where(mode == HEADING, r, rate)
    rate = np.where(mode == NONE, 0.0, rate)
    pitch = climb_pitch_rate(s[..., 2], s[..., OMEGA], req.z_target_m, v, limits)
    return np.stack([rate, pitch], axis=-1)


def l1_distance_m(speed_m_s: ArrayLike, turn_radius_m: ArrayLike) -> FloatArray:
    """A default L1 distance: the larger of 1.5 turn radii and two seconds of flight (at least 5 m)."""
    return np.asarray(
        np.maximum(
            np.maximum(
                1.5 * np.asarray(turn_radius_m, dtype=float), 2.0 * np.asarray(speed_m_s, dtype=float)
            ),
            5.0,
        ),
        dtype=float,
    )
