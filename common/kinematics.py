"""Model (1) of the paper as a pure, vectorised step.

State ``X = (x, y, z, phi, omega)``: ENU position (m), heading ``phi`` (rad, from +x towards +y)
and pitch ``omega`` (rad, positive up). Control ``u = (phi_dot, omega_dot)`` in rad/s.

    x' = V cos(omega) cos(phi)     y' = V cos(omega) sin(phi)     z' = V sin(omega)
    |phi'| <= phi'_max,  |omega'| <= omega'_max,  omega_min <= omega <= omega_max

Every function takes arrays of shape ``(..., 5)`` for states and ``(..., 2)`` for controls and
broadcasts limits, so one call steps a whole fleet or every rollout of the predictive controller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.arrays import clip
from common.types import Vehicle

X, Y, Z, PHI, OMEGA = range(5)


@dataclass(frozen=True)
class Limits:
    """Kinematic limits of one airframe (or arrays of them, one per row)."""

    speed_m_s: ArrayLike
    max_turn_rate_rad_s: ArrayLike
    max_pitch_rate_rad_s: ArrayLike
    pitch_min_rad: ArrayLike
    pitch_max_rad: ArrayLike

    @classmethod
    def of(cls, vehicle: Vehicle) -> Limits:
        return cls(
            speed_m_s=vehicle.speed_m_s,
            max_turn_rate_rad_s=vehicle.max_turn_rate_rad_s,
            max_pitch_rate_rad_s=vehicle.max_pitch_rate_rad_s,
            pitch_min_rad=vehicle.pitch_min_rad,
            pitch_max_rad=vehicle.pitch_max_rad,
        )

    @classmethod
    def stack(cls, vehicles: list[Vehicle]) -> Limits:
        """Limits of a fleet, one entry per vehicle, in order (for ``(n, 5)`` states)."""
        return cls(
            speed_m_s=np.array([v.speed_m_s for v in vehicles]),
            max_turn_rate_rad_s=np.array([v.max_turn_rate_rad_s for v in vehicles]),
            max_pitch_rate_rad_s=np.array([v.max_pitch_rate_rad_s for v in vehicles]),
            pitch_min_rad=np.array([v.pitch_min_rad for v in vehicles]),
            pitch_max_rad=np.array([v.pitch_max_rad for v in vehicles]),
        )


def clip_controls(controls: ArrayLike, limits: Limits) -> NDArray[np.float64]:
    """Clip ``(..., 2)`` controls to the rate limits."""
    u = np.asarray(controls, dtype=float)
    tr = np.asarray(limits.max_turn_rate_rad_s, dtype=float)
    pr = np.asarray(limits.max_pitch_rate_rad_s, dtype=float)
    return np.stack([clip(u[..., 0], -tr, tr), clip(u[..., 1], -pr, pr)], axis=-1)


def derivative(state: ArrayLike, speed_m_s: ArrayLike) -> NDArray[np.float64]:
    """Position rates ``(x', y', z')`` of model (1) for ``(..., 5)`` states."""
    s = np.asarray(state, dtype=float)
    v = np.asarray(speed_m_s, dtype=float)
    cw = np.cos(s[..., OMEGA])
    return np.stack(
        [v * cw * np.cos(s[..., PHI]), v * cw * np.sin(s[..., PHI]), v * np.sin(s[..., OMEGA])], axis=-1
    )


def step(state: ArrayLike, controls: ArrayLike, dt_s: float, limits: Limits) -> NDArray[np.float64]:
    """Advance ``(..., 5)`` states by ``dt_s`` under ``(..., 2)`` controls held constant.

    Rates are clipped to the limits; pitch is clamped to ``[pitch_min, pitch_max]``. Position is
    integrated exactly for a constant heading rate at the mean pitch of the step (an arc, not an
    Euler chord), so long steps stay on the turn circle.
    """
    s = np.asarray(state, dtype=float)
    u = clip_controls(controls, limits)
    v = np.asarray(limits.speed_m_s, dtype=float)
    wmin = np.asarray(limits.pitch_min_rad, dtype=float)
    wmax = np.asarray(limits.pitch_max_rad, dtype=float)

    phi0 = s[..., PHI]
    w0 = clip(s[..., OMEGA], wmin, wmax)
    w1 = clip(w0 + u[..., 1] * dt_s, wmin, wmax)
    w_mid = 0.5 * (w0 + w1)
    dphi = u[..., 0] * dt_s
    phi1 = phi0 + dphi

    horiz = v * np.cos(w_mid) * dt_s  # horizontal distance flown
    small = np.abs(dphi) < 1e-9
    safe = np.where(small, 1.0, dphi)
    # exact arc for constant turn rate: chord factor sin(dphi/2)/(dphi/2) along the mean heading
    chord = np.where(small, 1.0, np.sin(0.5 * safe) / (0.5 * safe))
    mid = phi0 + 0.5 * dphi
    out = np.empty(np.broadcast_shapes(s.shape, u.shape[:-1] + (5,)), dtype=float)
    out[..., X] = s[..., X] + horiz * chord * np.cos(mid)
    out[..., Y] = s[..., Y] + horiz * chord * np.sin(mid)
    out[..., Z] = s[..., Z] + v * np.sin(w_mid) * dt_s
    out[..., PHI] = (phi1 + np.pi) % (2.0 * np.pi) - np.pi
    out[..., OMEGA] = w1
    return out


def rollout(
    state: ArrayLike, control_seq: ArrayLike, dt_s: float, limits: Limits
) -> NDArray[np.float64]:
    """Fly ``(..., M, 2)`` control sequences from ``(..., 5)`` states; returns ``(..., M, 5)``."""
    u = np.asarray(control_seq, dtype=float)
    s = np.asarray(state, dtype=float)
    m = u.shape[-2]
    out = np.empty(np.broadcast_shapes(s.shape[:-1], u.shape[:-2]) + (m, 5), dtype=float)
    cur = s
    for k in range(m):
        cur = step(cur, u[..., k, :], dt_s, limits)
        out[..., k, :] = cur
    return out
