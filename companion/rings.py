"""Ring surveys: an orbit round an obstacle, to map what the detours round it left unmapped.

A vehicle that detours round an obstacle on an area's mapping lines leaves a stretch of those lines'
swath unmapped (the correction's ``uncovered_mapping_m``). When that is more than
``RingParams.min_uncovered_m`` and the obstacle stands in or next to the area, the vehicle starts a
**ring survey**: a task like a key target (``TaskInfo`` with ``keep_clear_m``, ``survey_laps`` and
``optional`` set), centred on the obstacle at the area's altitude, needing the area's sensors. It is
valued and traded like a key target, so the vehicle with the most spare time flies it, with two
differences (docs/agent.md "Ring surveys"):

- each vehicle orbits at its own radius: ``keep_clear_m`` (the obstacle's radius) + its ``R^s`` +
  ``clearance_m`` (a multirotor, with a small ``R^s``, maps nearer the obstacle than a fixed wing), for
  ``survey_laps`` laps at its speed (:func:`own_view`);
- it is optional: a vehicle bids ``+inf`` for it if it would then finish after the fleet's expected
  finish (:func:`over_deadline`), so a ring never makes the mission longer, and no courier carries one.

Pure functions; the agent calls them (``Agent.correct_trajectory``, ``Agent.valuation``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import shapely
from msgspec.structs import replace

from common.agent_io import SeenObstacle
from common.coverage import polygon_distance_m
from common.gaps import MAPPED_SHARE_OF_REACHABLE
from common.messages import TaskInfo
from common.plan import orbit_radius_m
from common.types import Area, Vehicle
from common.valuation import Bid, unable


@dataclass(frozen=True)
class RingParams:
    """Knobs of ring surveys (docs/agent.md "Ring surveys")."""

    enabled: bool = True
    # a detour that leaves at least this much of a mapping line's swath unmapped starts a ring survey
    min_uncovered_m: float = 40.0
    # the ring's clearance above R^s: the correction plans R^s + margin_m (6 m) + detour_extra_m (2 m)
    # for its own paths; 10 m keeps a ring clear of that check with room for the orbit's tracking error
    clearance_m: float = 10.0
    laps: float = 1.0  # one full lap maps the whole annulus the swath sweeps
    # a ring is worth flying only if the vehicle still finishes by the fleet's expected finish: the
    # latest of the pre-plan's flight times x (1 + this) and the neighbours' announced ones
    deadline_slack: float = 0.0
    # a ring its area needs to count as mapped (ring_needed) is worth flying past that deadline
    needed_past_deadline: bool = False
    # a vehicle whose ring's swath reaches more than this much farther from the obstacle than that of a
    # capable peer (not lost, not seen unable to fly it) leaves the ring to that peer: while the peer is
    # in radio reach, and for reach_wait_s after the ring was found (the market carries it to the peer)
    reach_tolerance_m: float = 10.0
    reach_wait_s: float = 300.0

    def __post_init__(self) -> None:
        for name in ("min_uncovered_m", "clearance_m", "deadline_slack", "reach_tolerance_m", "reach_wait_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"ring {name}: must be >= 0, got {value}")
        if not (math.isfinite(self.laps) and self.laps > 0.0):
            raise ValueError(f"ring laps: must be > 0, got {self.laps}")


def ring_task_id(area_id: str, obstacle_id: str) -> str:
    """The id every vehicle gives the ring round ``obstacle_id`` in ``area_id`` (so two discoverers of
    the same ring start the same task, which the auction merges)."""
    return f"ring-{area_id}-{obstacle_id}"


def ring_radius_m(task: TaskInfo, vehicle: Vehicle, clearance_m: float) -> float:
    """The orbit radius ``vehicle`` asks for: ``keep_clear_m + R^s + clearance_m`` for a ring, else
    the task's ``survey_radius_m`` (the radius flown is at least the turn radius: ``orbit_radius_m``)."""
    if task.keep_clear_m > 0.0:
        return float(task.keep_clear_m + vehicle.safety_radius_m + clearance_m)
    return float(task.survey_radius_m)


def ring_area_id(task_id: str, area_ids: Iterable[str]) -> str | None:
    """The area a ring survey is for (its id is :func:`ring_task_id` of it), None if none is."""
    hits = [a for a in area_ids if task_id.startswith(f"ring-{a}-")]
    return max(hits, key=len) if hits else None


def ring_share(task: TaskInfo, area: Area) -> float:
    """How much of ``area`` (its polygon less holes) lies within the discoverer's ring radius of the
    obstacle (``survey_radius_m``: its ``R^s`` + the clearance beyond the obstacle's surface): the
    ground a detour round the obstacle cannot map, an estimate every vehicle makes alike."""
    ground = shapely.Polygon(area.polygon_m, area.holes_m)
    if ground.area <= 0.0:
        return 0.0
    disc = shapely.Point(task.position_m[0], task.position_m[1]).buffer(task.survey_radius_m, quad_segs=16)
    return float(ground.intersection(disc).area / ground.area)


def ring_needed(task: TaskInfo, area: Area | None) -> bool:
    """A ring survey ``area`` needs to count as mapped: the ground beside its obstacle
    (:func:`ring_share`) is more than ``1 -`` ``MAPPED_SHARE_OF_REACHABLE`` of the area. Such a ring is
    worth flying even if it makes the mission longer (no deadline, :func:`over_deadline`)."""
    if area is None or task.keep_clear_m <= 0.0:
        return False
    return ring_share(task, area) > 1.0 - MAPPED_SHARE_OF_REACHABLE


def ring_reach_m(task: TaskInfo, vehicle: Vehicle, clearance_m: float) -> float:
    """How near the obstacle's axis the swath of ``vehicle``'s ring reaches: its orbit (at least its
    turn radius) less half its swath."""
    radius = orbit_radius_m(vehicle, ring_radius_m(task, vehicle, clearance_m))
    return max(0.0, radius - 0.5 * vehicle.swath_width_m)


def own_view(task: TaskInfo, vehicle: Vehicle, speed_m_s: float, clearance_m: float) -> TaskInfo:
    """``task`` as ``vehicle`` would fly it: its own ring radius and at least ``survey_laps`` laps at
    ``speed_m_s`` (a key target without those extensions is returned as it is)."""
    if task.keep_clear_m <= 0.0 and task.survey_laps <= 0.0:
        return task
    radius = ring_radius_m(task, vehicle, clearance_m)
    lap_s = 2.0 * math.pi * orbit_radius_m(vehicle, radius) / max(speed_m_s, 1e-6)
    time_s = max(float(task.survey_time_s), float(task.survey_laps) * lap_s)
    if radius == task.survey_radius_m and time_s == task.survey_time_s:
        return task
    return replace(task, survey_radius_m=radius, survey_time_s=time_s)


def over_deadline(task: TaskInfo, bid: Bid, deadline_s: float) -> Bid:
    """An optional task's bid: ``+inf`` (reason ``deadline``) if the vehicle would finish after
    ``deadline_s`` with it; any other bid unchanged."""
    if task.optional and bid.able and bid.total_s > deadline_s:
        return unable("deadline", bid.plan_s)
    return bid


def ring_task(
    area: Area, obstacle: SeenObstacle, vehicle: Vehicle, now_s: float, params: RingParams
) -> TaskInfo | None:
    """The ring survey round ``obstacle`` for ``area``, started by ``vehicle``; None if the swath of
    the vehicle's ring would not reach the area (an obstacle beside it, not in it)."""
    cx, cy = float(obstacle.center_m[0]), float(obstacle.center_m[1])
    r_ob = float(obstacle.radius_m)
    radius = r_ob + vehicle.safety_radius_m + params.clearance_m
    reach = orbit_radius_m(vehicle, radius) + 0.5 * vehicle.swath_width_m
    if polygon_distance_m(area.polygon_m, (cx, cy)) >= reach:
        return None
    return TaskInfo(
        ring_task_id(area.id, obstacle.id), (cx, cy, float(area.altitude_m)), frozenset(area.sensors),
        radius, 0.0, vehicle.id, float(now_s), survey_laps=params.laps, keep_clear_m=r_ob, optional=True,
    )
