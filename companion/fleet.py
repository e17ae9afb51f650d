"""What a vehicle knows of its fleet before take-off, and two uses of it (docs/agent.md, "Radio islands").

Every companion starts from the same scenario and the same pre-plan, so each one knows, without a
word on the radio, every member's airframe (sensors, ranges, home) and pre-planned route. The market
(:mod:`companion.auction`) needs a radio path; two rules cover the gaps of a fleet that is never fully
connected (two launch sites further apart than the radio reaches, say):

- **The designated sweeper** (:func:`designated_sweeper`). A key target that lies under the mapping
  lines of several able vehicles is found by each of them as it maps; if they are in different radio
  islands the market cannot tell the later ones that it is already measured, and it is measured twice.
  So the finder checks which able vehicles' pre-planned *mapping and maneuver* lines (never changed
  online, unlike transit legs) pass within ``reach_frac`` of their sensing range of the target, and the
  one among them that passes first in its pre-plan (then by id) is designated: every other finder that
  cannot hear it leaves the target to it and does not announce it. All finders compute the same answer
  from the same pre-plan, so nobody defers in a circle. ``Sweep.of(plan, transit=True)`` adds the
  navigation legs between tasks, for the agent's rule on a pass already behind
  (:func:`companion.courier.defer`).
- **The courier** (:func:`rendezvous_point`). A vehicle that finished its plan holding a task it cannot
  fly (no sensor for it, or too little endurance), with no able vehicle within radio reach, flies
  towards the home of the nearest able vehicle until its radio reaches it, circles there until the task
  is handed over (or its loiter budget is spent) and flies home.

Pure: numpy only.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from common.plan import VehiclePlan
from common.types import Vec3, Vehicle
from common.valuation import PointTarget, can_sense

SWEEP_KINDS = ("mapping", "maneuver")
TRANSIT_KIND = "navigation"


@dataclass(frozen=True)
class Peer:
    """Another member of the fleet as the scenario and the pre-plan give it."""

    vehicle: Vehicle
    preplan: VehiclePlan | None = None


@dataclass(frozen=True, eq=False)
class Sweep:
    """A pre-plan's area lines as 3D segments ``a -> b`` with the time the vehicle starts each one."""

    a: NDArray[np.float64]  # (n, 3)
    b: NDArray[np.float64]  # (n, 3)
    t0_s: NDArray[np.float64]  # (n,) time along the pre-plan at a
    speed_m_s: float

    @classmethod
    def of(cls, plan: VehiclePlan | None, transit: bool = False) -> Sweep:
        """The area lines of ``plan``; with ``transit``, its navigation legs between tasks too (every
        navigation line before the plan's last area or point-task line: the way home after it is laid
        again by whatever the vehicle takes on in flight)."""
        a: list[NDArray[np.float64]] = []
        b: list[NDArray[np.float64]] = []
        t0: list[NDArray[np.float64]] = []
        speed = plan.speed_m_s if plan is not None else 1.0
        if plan is not None:
            cum = plan.cumulative_m
            last_task = max((k for k, line in enumerate(plan.lines) if line.kind != TRANSIT_KIND),
                            default=-1)
            for k, line in enumerate(plan.lines):
                on_transit = transit and line.kind == TRANSIT_KIND and k < last_task
                if not on_transit and (line.kind not in SWEEP_KINDS or line.task is None):
                    continue
                pts = line.points()
                if len(pts) < 2:
                    continue
                seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
                along = float(cum[k]) + np.concatenate([[0.0], np.cumsum(seg)[:-1]])
                a.append(pts[:-1])
                b.append(pts[1:])
                t0.append(along / speed)
        if not a:
            empty = np.zeros((0, 3))
            return cls(empty, empty, np.zeros(0), speed)
        return cls(np.concatenate(a), np.concatenate(b), np.concatenate(t0), speed)

    def first_pass_s(self, point: Vec3, reach_m: float) -> float | None:
        """Pre-plan time at which the sweep first comes within ``reach_m`` (3D) of ``point``; None: never."""
        if len(self.a) == 0 or reach_m <= 0.0:
            return None
        p = np.asarray(point, dtype=float)
        ab = self.b - self.a
        d = self.a - p
        qa = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
        qb = 2.0 * np.einsum("ij,ij->i", d, ab)
        qc = np.einsum("ij,ij->i", d, d) - reach_m * reach_m
        disc = qb * qb - 4.0 * qa * qc
        u = np.where(qc <= 0.0, 0.0, (-qb - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * qa))
        hit = np.flatnonzero((qc <= 0.0) | ((disc >= 0.0) & (u >= 0.0) & (u <= 1.0)))
        if len(hit) == 0:
            return None
        t = self.t0_s[hit] + u[hit] * np.sqrt(qa[hit]) / self.speed_m_s
        return float(t.min())


def designated_sweeper(
    target: PointTarget, position_m: Vec3, vehicles: Mapping[str, Vehicle], sweeps: Mapping[str, Sweep],
    reach_frac: float,
) -> str | None:
    """The able vehicle whose pre-planned area lines pass within ``reach_frac * sensing_range`` of the
    target first (ties by id), or None if no able vehicle's area lines pass that close."""
    first = first_sweep(target, position_m, vehicles, sweeps, reach_frac)
    return None if first is None else first[1]


def first_sweep(
    target: PointTarget, position_m: Vec3, vehicles: Mapping[str, Vehicle], sweeps: Mapping[str, Sweep],
    reach_frac: float,
) -> tuple[float, str] | None:
    """``(pre-plan time, vehicle)`` of :func:`designated_sweeper`'s first pass, or None."""
    best: tuple[float, str] | None = None
    for vid in sorted(sweeps):
        v = vehicles.get(vid)
        if v is None or not can_sense(v, target):
            continue
        t = sweeps[vid].first_pass_s(position_m, reach_frac * v.sensing_range_m)
        if t is not None and (best is None or (t, vid) < best):
            best = (t, vid)
    return best


def rendezvous_point(here_m: Vec3, peer_home_m: Vec3, reach_m: float, altitude_m: float) -> Vec3 | None:
    """Where to fly so that ``peer_home_m`` is within ``reach_m`` (horizontally, on the line from the
    peer's home towards ``here_m``, at ``altitude_m``); None if it already is."""
    dx, dy = here_m[0] - peer_home_m[0], here_m[1] - peer_home_m[1]
    d = math.hypot(dx, dy)
    if d <= reach_m:
        return None
    return (peer_home_m[0] + dx / d * reach_m, peer_home_m[1] + dy / d * reach_m, float(altitude_m))


def able_peers(target: PointTarget, peers: Iterable[Peer]) -> list[Peer]:
    return [p for p in peers if can_sense(p.vehicle, target)]
