"""Shared launch sites: which vehicles take off from one field, and when each of them departs.

Two vehicles whose starts are horizontally closer than ``max(R^s_i, R^s_j) + margin``
(``LaunchParams.margin_m``) share a launch site; a *launch group* is a connected set of such vehicles
(A near B and B near C put A, B and C in one group). Vehicles of a group cannot all be at their
start poses at once without violating the safety radius, so they depart one after another, fastest
first (a slower vehicle behind never catches up with a faster one on a shared course; ties by
scenario order):

- ``wait_s``: when a vehicle is at its start pose and its mission begins, counted from the moment the
  group's first vehicle is at its own (0 for a group's first vehicle and for every vehicle that
  launches alone). Vehicle ``k`` of a group waits until vehicle ``k - 1`` has cleared every later
  start of the group by their safety radius plus the margin, and then for its own climb:
  ``wait_k = wait_{k-1} + max(spacing_s, clear_{k-1} + climb_k)``.
- ``takeoff_s``: when it leaves the ground, counted from the group's first take-off
  (``climb(first) + wait_k - climb_k``, never negative): what a companion waits for on the ground.

``clear_s`` of a vehicle is a bound that needs no plan: from its start pose it turns at most half a
circle (staying within two turn radii of the start) and then flies straight out at cruise speed, so
it is ``D`` beyond its start after ``(pi r + 2 r + D) / V``, with ``D`` the largest of
``max(R^s_u, R^s_w) + margin + |start_u - start_w|`` over the later vehicles ``w`` of its group.
``climb_s`` is the take-off to the start altitude: a multirotor climbs on the spot at
``climb_rate_m_s``; a fixed wing climbs straight ahead at its largest pitch and comes back to its
start pose (half a turn and the climb-out distance back).

**Taking off again.** A vehicle that has landed and is sent out again (a relaunch) leaves a shared
site only while the site is clear: every airborne vehicle ``w`` of its group is at least
``retakeoff_clearance_m(u, w)`` from ``u``'s start pose, i.e. the larger safety radius plus the margin,
plus what ``w`` flies at cruise speed while ``u`` clears the site (``clear_s(u, sep + gap)``): ``w``
may be heading for its own start right beside ``u``'s. Until then it waits on the ground
(:func:`site_clear`). Where positions come from the mesh (a live companion), :func:`heard_airborne`
gives the vehicles to judge from their last ``VehicleState`` (a state older than ``stale_s`` says
nothing: that companion is gone).

**Taking off off-schedule.** The slots hold only if everyone leaves at its own: a companion that
started late, or one held on the ground, breaks the spacing for its neighbours. So a live first
take-off is judged by :func:`departure_clear` on what the mesh says of the site's other vehicles
(:class:`Heard`: position, airborne, and when it was first heard airborne): at its slot or later, ``u``
leaves only when every airborne vehicle ``w`` of its launch group either left before it in the order at least
the schedule's spacing ago (``takeoff_s(u) - takeoff_s(w)`` since it was first heard airborne: the
schedule's own guarantee, counted from the real departure) or is :func:`retakeoff_clearance_m` away;
and it never leaves while another vehicle of its group is armed on the ground (that one is leaving).
A vehicle more than ``spacing_s / 2`` past its slot is late, and a late one leaves only in its turn:
the group's time since its first take-off is cut in steps of ``spacing_s``, step ``m`` belonging to
the vehicle of order ``m mod n`` (``n`` vehicles in the group), and a vehicle may leave in the first
half of its own steps; so two late companions never judge the site at the same moment (each then sees
the other armed or airborne), however they came up. A late one also yields to a vehicle whose own slot
is within ``spacing_s`` of now and that is still on the ground (it leaves on time, first). On schedule
this is the slot itself; a late or held vehicle is slotted again behind the departures it finds.

Everything is a pure function of the scenario (its vehicles and ``Scenario.launch``): every companion,
the simulator and the ground station compute the same schedule with no message exchanged.

Public API::

    launch_schedule(scenario) -> LaunchSchedule          # .groups, .slot(vid), .wait_s(vid), .shared
    launch_groups(vehicles, margin_m) -> tuple[tuple[str, ...], ...]
    launch_warnings(schedule) -> list[str]                # what ``comap-gcs validate`` prints
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from common.messages import VehicleState
from common.priority import gives_way
from common.types import LaunchParams, Scenario, Vehicle

__all__ = [
    "LaunchParams", "LaunchSchedule", "Slot", "climb_s", "clear_s", "launch_groups", "launch_schedule",
    "DEPARTURE_HORIZON_S", "DEPARTURE_REACT_S", "Heard", "departure_clear", "departures_meet",
    "ground_gap_m", "heard_airborne", "launch_warnings", "retakeoff_clearance_m",
    "shares_site", "site_clear",
]


@dataclass(frozen=True)
class Slot:
    """One vehicle's departure: its group (``None``: it launches alone), place in it, and times."""

    vehicle: str
    group: int | None
    order: int
    wait_s: float  # at its start pose, from the group's first vehicle at its own
    takeoff_s: float  # leaves the ground, from the group's first take-off
    climb_s: float  # take-off to the start pose (the bound the schedule assumed)


@dataclass(frozen=True)
class LaunchSchedule:
    """The departures of a fleet (:func:`launch_schedule`)."""

    groups: tuple[tuple[str, ...], ...]  # groups of >= 2 vehicles, each in departure order
    slots: Mapping[str, Slot] = field(default_factory=dict)
    params: LaunchParams = field(default_factory=LaunchParams)

    @property
    def shared(self) -> bool:
        """Some vehicles share a launch site (some vehicle waits)."""
        return bool(self.groups)

    def slot(self, vehicle_id: str) -> Slot:
        return self.slots[vehicle_id]

    def wait_s(self, vehicle_id: str) -> float:
        s = self.slots.get(vehicle_id)
        return 0.0 if s is None else s.wait_s


def ground_gap_m(u: Vehicle, w: Vehicle) -> float:
    """Horizontal distance between two starts (both take off from the ground below them)."""
    return math.hypot(u.start_m[0] - w.start_m[0], u.start_m[1] - w.start_m[1])


def shares_site(u: Vehicle, w: Vehicle, margin_m: float) -> bool:
    """Whether two starts are horizontally closer than the larger safety radius plus ``margin_m``: a
    vehicle climbing from its home passes through every altitude below its start, so a site is shared
    by ground distance, whatever the start altitudes."""
    return ground_gap_m(u, w) < max(u.safety_radius_m, w.safety_radius_m) + margin_m


DEPARTURE_REACT_S = 1.0
""":func:`departures_meet`: the vehicles fly straight on from their start poses this long (until each
has heard the other: the agents' first step after the start) before they may turn."""
DEPARTURE_HORIZON_S = 20.0
""":func:`departures_meet` looks this far into the departure."""
DEPARTURE_HOLD_S = 1.5
""":func:`departures_meet`: the vehicle that stands on (:func:`common.priority.gives_way`) holds its
course this much longer before it may turn (the correction's ``stand_on_hold_s``: it counts no
conflict with a give-way neighbour it has just heard)."""
_DEPARTURE_DT_S = 0.25


def _turning_then(v: Vehicle, react_s: float, switch_s: float, horizon_s: float) -> NDArray[np.float64]:
    """Horizontal positions ``(3, 3, T, 2)`` of ``v`` from its start pose at cruise speed: straight on
    for ``react_s``, then turning left at its full rate, straight on or turning right (first axis)
    until ``switch_s``, then each of those again (second axis)."""
    t = np.arange(0.0, horizon_s + 1e-9, _DEPARTURE_DT_S)
    signs = np.array([1.0, 0.0, -1.0])
    first = signs[:, None, None] * ((t >= react_s) & (t < switch_s))[None, None, :]
    then = signs[None, :, None] * (t >= switch_s)[None, None, :]
    rate = float(v.max_turn_rate_rad_s) * (first + then)
    zero = np.zeros((3, 3, 1))
    heading = float(v.start_heading_rad) + np.concatenate(
        [zero, np.cumsum(rate[..., :-1] * _DEPARTURE_DT_S, axis=-1)], axis=-1)
    step = float(v.speed_m_s) * _DEPARTURE_DT_S
    dx = np.concatenate([zero, np.cumsum(step * np.cos(heading[..., :-1]), axis=-1)], axis=-1)
    dy = np.concatenate([zero, np.cumsum(step * np.sin(heading[..., :-1]), axis=-1)], axis=-1)
    return np.stack([float(v.start_m[0]) + dx, float(v.start_m[1]) + dy], axis=-1)


def _turning_away(v: Vehicle, react_s: float, horizon_s: float) -> NDArray[np.float64]:
    """Horizontal positions ``(3, T, 2)`` of ``v`` from its start pose at cruise speed, straight on for
    ``react_s`` and then turning left at its full rate, straight on, or turning right."""
    t = np.arange(0.0, horizon_s + 1e-9, _DEPARTURE_DT_S)
    signs = np.array([1.0, 0.0, -1.0])[:, None]
    rate = signs * float(v.max_turn_rate_rad_s) * (t[None, :] >= react_s)
    heading = float(v.start_heading_rad) + np.concatenate(
        [np.zeros((3, 1)), np.cumsum(rate[:, :-1] * _DEPARTURE_DT_S, axis=1)], axis=1)
    step = float(v.speed_m_s) * _DEPARTURE_DT_S
    dx = np.concatenate([np.zeros((3, 1)), np.cumsum(step * np.cos(heading[:, :-1]), axis=1)], axis=1)
    dy = np.concatenate([np.zeros((3, 1)), np.cumsum(step * np.sin(heading[:, :-1]), axis=1)], axis=1)
    return np.stack([float(v.start_m[0]) + dx, float(v.start_m[1]) + dy], axis=-1)


def departures_meet(u: Vehicle, w: Vehicle, react_s: float = DEPARTURE_REACT_S,
                    horizon_s: float = DEPARTURE_HORIZON_S, hold_s: float = DEPARTURE_HOLD_S) -> bool:
    """Whether two vehicles leaving their start poses at once can come horizontally closer than the
    larger safety radius (a violation, not the launch's comfort margin) within ``horizon_s``, as the
    priority rule has them react: each flies straight on for ``react_s`` (a plan's first leg leaves
    its start pose along the start heading, and neither has heard the other yet); then the give-way
    vehicle (the higher id) turns left or right at its full rate or flies on, while the stand-on one
    flies on its course, whichever of those it is, for ``hold_s`` more (it holds its course when it
    first hears the other) before it too may turn. They meet if for some course of the stand-on
    vehicle no manoeuvre of the give-way one and no later turn of the stand-on one keeps them apart.
    Starts farther apart than a shared site but pointed at each other are such a pair: no correction
    can part them, so they take off in sequence."""
    sep = max(u.safety_radius_m, w.safety_radius_m)
    if ground_gap_m(u, w) >= sep + (u.speed_m_s + w.speed_m_s) * horizon_s:
        return False
    stand, give = (w, u) if gives_way(u.id, w.id) else (u, w)
    a = _turning_then(stand, react_s, react_s + hold_s, horizon_s)[:, :, None]  # (3, 3, 1, T, 2)
    b = _turning_away(give, react_s, horizon_s)[None, None]  # (1, 1, 3, T, 2)
    closest = np.hypot(*np.moveaxis(a - b, -1, 0)).min(axis=-1)  # (course, later turn, give-way's)
    return bool(closest.reshape(3, -1).max(axis=1).min() < sep)


def launch_groups(vehicles: Sequence[Vehicle], margin_m: float) -> tuple[tuple[str, ...], ...]:
    """Connected sets (>= 2) of vehicles sharing a site (:func:`shares_site`) or whose departures meet
    (:func:`departures_meet`), each in departure order (fastest first, then scenario order); the groups
    ordered by their first vehicle's scenario index."""
    n = len(vehicles)
    parent = list(range(n))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for j in range(n):
        for i in range(j):
            if shares_site(vehicles[i], vehicles[j], margin_m) or departures_meet(vehicles[i], vehicles[j]):
                parent[root(j)] = root(i)
    members: dict[int, list[int]] = {}
    for i in range(n):
        members.setdefault(root(i), []).append(i)
    groups = [sorted(m, key=lambda i: (-vehicles[i].speed_m_s, i)) for m in members.values() if len(m) > 1]
    groups.sort(key=min)
    return tuple(tuple(vehicles[i].id for i in g) for g in groups)


def climb_s(v: Vehicle, params: LaunchParams) -> float:
    """Time from leaving the ground to being at the start pose (a bound; see the module docstring)."""
    h = max(float(v.start_m[2]) - float(v.home_m[2]), 0.0)
    if v.kind == "multirotor":
        return h / params.climb_rate_m_s
    pitch = max(v.pitch_max_rad, math.radians(1.0))
    r = v.turn_radius_m
    out_m = h / math.tan(pitch)
    return h / (v.speed_m_s * math.sin(pitch)) + (math.pi * r + 2.0 * r + out_m) / v.speed_m_s


def clear_s(v: Vehicle, distance_m: float) -> float:
    """Time from its start pose until ``v`` is ``distance_m`` from it for good (half a turn at most,
    then straight out at cruise speed)."""
    r = v.turn_radius_m
    return (math.pi * r + 2.0 * r + max(distance_m, 0.0)) / v.speed_m_s


def retakeoff_clearance_m(u: Vehicle, w: Vehicle, params: LaunchParams) -> float:
    """How far airborne ``w`` (of ``u``'s site) must be from ``u``'s start pose for ``u`` to take off
    again: ``sep + V_w clear_s(u, sep + gap)``, ``sep`` the larger safety radius plus the margin,
    ``gap`` the distance between the two starts."""
    sep = max(u.safety_radius_m, w.safety_radius_m) + params.margin_m
    return sep + w.speed_m_s * clear_s(u, sep + ground_gap_m(u, w))


def site_clear(u: Vehicle, airborne: Sequence[tuple[Vehicle, Sequence[float]]], params: LaunchParams) -> bool:
    """Whether ``u`` may take off again now: every airborne vehicle ``(w, position)`` that shares
    ``u``'s site (:func:`shares_site`) is at least :func:`retakeoff_clearance_m` from ``u``'s start
    pose (3D). Vehicles of other sites do not count (the correction keeps clear of them in flight)."""
    for w, pos in airborne:
        if w.id == u.id or not shares_site(u, w, params.margin_m):
            continue
        if math.dist(tuple(float(c) for c in pos[:3]), u.start_m) < retakeoff_clearance_m(u, w, params):
            return False
    return True


def heard_airborne(
    states: Iterable[VehicleState], vehicles: Mapping[str, Vehicle], now_s: float, stale_s: float,
) -> list[tuple[Vehicle, Sequence[float]]]:
    """The ``(vehicle, position)`` pairs :func:`site_clear` judges, from the last ``VehicleState`` heard of
    each vehicle of ``vehicles``: those that say they are airborne (a sender that does not say: higher
    than 2 m above its home), no older than ``stale_s`` by their fleet time against ``now_s``."""
    out: list[tuple[Vehicle, Sequence[float]]] = []
    for st in states:
        v = vehicles.get(st.sender)
        if v is None or now_s - st.t_s > stale_s:
            continue
        up = st.airborne if st.airborne is not None else float(st.position_m[2]) - float(v.home_m[2]) > 2.0
        if up:
            out.append((v, st.position_m))
    return out


@dataclass(frozen=True)
class Heard:
    """What the mesh says of another vehicle of the fleet (its last ``VehicleState``)."""

    vehicle: Vehicle
    position_m: Sequence[float]
    airborne: bool
    airborne_since_s: float | None = None  # fleet time it was first heard airborne (this flight)
    armed: bool = False


def departure_clear(u: Vehicle, schedule: LaunchSchedule, launch_at_s: float, now_s: float,
                    heard: Iterable[Heard]) -> bool:
    """Whether ``u`` may leave the ground now for its first take-off (module docstring, "Taking off
    off-schedule"); ``launch_at_s`` is the fleet time of the group's first take-off, ``now_s`` fleet
    time. Vehicles of other launch groups, and
    vehicles never heard, do not count; every vehicle of ``u``'s group does (as the schedule's spacing
    counts every later start of the group: two starts of one group that are not themselves within the
    margin may still lie on each other's way out)."""
    params = schedule.params
    su = schedule.slots.get(u.id)
    if su is None or su.group is None:
        return True
    spacing = params.spacing_s
    late = now_s > launch_at_s + su.takeoff_s + 0.5 * spacing
    if late and spacing > 0.0:
        n = len(schedule.groups[su.group])
        m = math.floor((now_s - launch_at_s) / spacing)
        if m % n != su.order or now_s - launch_at_s - m * spacing > 0.5 * spacing:
            return False  # not its turn
    for h in heard:
        w = h.vehicle
        sw = schedule.slots.get(w.id)
        if w.id == u.id or sw is None or sw.group != su.group:
            continue
        if not h.airborne:
            if h.armed:
                return False  # leaving now
            if late and abs(now_s - (launch_at_s + sw.takeoff_s)) <= spacing:
                return False  # its slot is now: it goes first
            continue
        since = h.airborne_since_s
        if sw.order < su.order and since is not None and now_s - since >= su.takeoff_s - sw.takeoff_s:
            continue  # it left before this one, the schedule's spacing ago
        d_m = math.dist(tuple(float(c) for c in h.position_m[:3]), u.start_m)
        if d_m < retakeoff_clearance_m(u, w, params):
            return False
    return True


def launch_schedule(scenario: Scenario) -> LaunchSchedule:
    """Every vehicle's slot (see the module docstring); pure and deterministic."""
    params = scenario.launch
    by_id = {v.id: v for v in scenario.vehicles}
    groups = launch_groups(scenario.vehicles, params.margin_m)
    slots: dict[str, Slot] = {}
    for gi, group in enumerate(groups):
        members = [by_id[vid] for vid in group]
        climbs = [climb_s(v, params) for v in members]
        wait = 0.0
        for k, v in enumerate(members):
            if k > 0:
                prev = members[k - 1]
                reach = max(
                    max(prev.safety_radius_m, w.safety_radius_m) + params.margin_m
                    + ground_gap_m(prev, w)
                    for w in members[k:]
                )
                wait += max(params.spacing_s, clear_s(prev, reach) + climbs[k])
            takeoff = max(climbs[0] + wait - climbs[k], 0.0)
            slots[v.id] = Slot(v.id, gi, k, round(wait, 3), round(takeoff, 3), round(climbs[k], 3))
    for v in scenario.vehicles:
        if v.id not in slots:
            slots[v.id] = Slot(v.id, None, 0, 0.0, 0.0, round(climb_s(v, params), 3))
    return LaunchSchedule(groups, slots, params)


def launch_warnings(schedule: LaunchSchedule, vehicles: Sequence[Vehicle]) -> list[str]:
    """One line per launch group: who shares the site, how far apart, and how the group takes off."""
    by_id = {v.id: v for v in vehicles}
    out = []
    p = schedule.params
    for group in schedule.groups:
        members = [by_id[vid] for vid in group]
        gaps = [ground_gap_m(a, b) for i, a in enumerate(members) for b in members[i + 1:]]
        order = ", ".join(
            f"{vid} at +{schedule.slot(vid).wait_s:.0f} s (take-off +{schedule.slot(vid).takeoff_s:.0f} s)"
            for vid in group
        )
        out.append(
            f"vehicles {', '.join(sorted(group))} share a launch site (starts "
            f"{min(gaps):.0f}-{max(gaps):.0f} m apart, closer than their safety radius + {p.margin_m:g} m "
            f"or on each other's way out): "
            f"they depart one after another, each at its start pose when the one before has cleared the "
            f"site: {order}"
        )
    return out
