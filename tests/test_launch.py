"""Shared launch sites (common.launch): who shares a site, the departure order, and that the slots keep
every pair of a site apart while they leave it, on random layouts."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from common.dubins import dubins2d
from common.launch import climb_s, launch_groups, launch_schedule, launch_warnings
from common.scenario import builtin_scenario, load_airframe, parse_scenario
from common.types import LaunchParams, Scenario, Vehicle

AIRFRAMES = ("fixed-wing-a", "fixed-wing-b", "multirotor-a", "multirotor-b")


def _scenario(vehicles: list[dict[str, object]], **launch: float) -> Scenario:
    data: dict[str, object] = {
        "version": 1, "name": "site", "region": {"width": 4000, "height": 3000}, "vehicles": vehicles,
        "areas": [{"id": "A1", "polygon": [[2000, 2000], [2500, 2000], [2500, 2500]], "altitude": 100,
                   "sensors": ["rgb"]}],
    }
    if launch:
        data["launch"] = launch
    return parse_scenario(data)


def test_the_built_ins_share_no_launch_site_so_nobody_waits() -> None:
    for name in ("paper-4x12", "paper-4x12-k9", "paper-4x12-k12"):
        sched = launch_schedule(builtin_scenario(name))
        assert not sched.shared and sched.groups == ()
        assert all(s.wait_s == 0.0 and s.takeoff_s == 0.0 for s in sched.slots.values())


def test_groups_are_connected_sets_ordered_fastest_first() -> None:
    sc = _scenario([
        {"id": "M1", "airframe": "multirotor-b", "start": [500, 500, 90, 0]},
        {"id": "F1", "airframe": "fixed-wing-a", "start": [560, 500, 100, 0]},   # 60 m from M1
        {"id": "M2", "airframe": "multirotor-a", "start": [620, 500, 80, 0]},    # 120 m from M1, 60 from F1
        {"id": "F2", "airframe": "fixed-wing-b", "start": [3000, 500, 110, 0]},  # a site of its own
        {"id": "M3", "airframe": "multirotor-a", "start": [3030, 500, 80, 0]},
        {"id": "F3", "airframe": "fixed-wing-b", "start": [1500, 500, 110, 0]},  # alone
    ])
    assert launch_groups(sc.vehicles, sc.launch.margin_m) == (("F1", "M2", "M1"), ("F2", "M3"))
    sched = launch_schedule(sc)
    assert sched.slot("F3").group is None and sched.wait_s("F3") == 0.0
    waits = [sched.wait_s(v) for v in ("F1", "M2", "M1")]
    assert waits[0] == 0.0 and waits[0] < waits[1] < waits[2]
    # a vehicle leaves the ground after the one before it has left its start pose
    assert sched.slot("M2").takeoff_s > sched.slot("F1").climb_s
    warn = launch_warnings(sched, sc.vehicles)
    assert len(warn) == 2 and warn[0].startswith("vehicles F1, M1, M2 share a launch site")
    assert "F1 at +0 s" in warn[0] and "M2 at +" in warn[0]


def test_the_margin_and_spacing_are_the_scenarios_to_set() -> None:
    # 80 m apart, R^s 60; F1 heads north, not at M1's start (then their departures would meet)
    two: list[dict[str, object]] = [{"id": "F1", "airframe": "fixed-wing-a", "start": [500, 500, 100, 90]},
                                    {"id": "M1", "airframe": "multirotor-b", "start": [580, 500, 90, 0]}]
    assert not launch_schedule(_scenario(two)).shared  # 80 >= 60 + 20
    assert launch_schedule(_scenario(two, margin=25)).groups == (("F1", "M1"),)
    slow = launch_schedule(_scenario(two, margin=25, spacing=600)).wait_s("M1")
    assert slow == 600.0 and launch_schedule(_scenario(two, margin=25)).wait_s("M1") < 600.0


# ---- the schedule on random layouts -----------------------------------------------------------------

@st.composite
def layouts(draw: st.DrawFn) -> tuple[Scenario, list[tuple[float, float]]]:
    """2-5 vehicles of random airframes from one field (starts within 30 m of its centre), random
    headings and altitudes; each with a far goal (a bearing and a distance) its first leg flies to."""
    n = draw(st.integers(2, 5))
    vehicles: list[Vehicle] = []
    goals = []
    for i in range(n):
        af = load_airframe(draw(st.sampled_from(AIRFRAMES)))
        r, a = draw(st.floats(0, 30)), draw(st.floats(0, 2 * math.pi))
        d = dict(af.defaults)
        pitch = [math.radians(x) for x in d["pitch_limits"]]
        vehicles.append(Vehicle(
            id=f"U{i + 1}",
            start_m=(1500 + r * math.cos(a), 1500 + r * math.sin(a), draw(st.floats(60, 150))),
            start_heading_rad=draw(st.floats(-math.pi, math.pi)), speed_m_s=float(d["speed"]),
            max_turn_rate_rad_s=math.radians(d["max_turn_rate"]), max_pitch_rate_rad_s=1.0,
            pitch_min_rad=pitch[0], pitch_max_rad=pitch[1], sensing_range_m=float(d["sensing_range"]),
            comm_range_m=1000.0, safety_radius_m=float(d["safety_radius"]), swath_width_m=50.0,
            sensors=frozenset({"rgb"}), endurance_s=3600.0, kind=af.kind))
        goals.append((draw(st.floats(0, 2 * math.pi)), draw(st.floats(1200, 3000))))
    sc = Scenario("random-site", replace(_scenario([{"id": "X", "airframe": "multirotor-a",
                                                     "start": [10, 10, 50, 0]}]).region),
                  tuple(vehicles), (), launch=LaunchParams())
    return sc, goals


@settings(max_examples=12, deadline=None)
@given(layouts())
def test_the_slots_keep_every_pair_of_a_site_apart_while_it_takes_off(
        case: tuple[Scenario, list[tuple[float, float]]]) -> None:
    """Each vehicle flies, from its start pose at its ``wait_s``, the Dubins path to its goal at cruise
    speed. When a later vehicle of the site begins its take-off, and all the while it climbs, every
    earlier one is farther from that start than the larger safety radius plus the margin; from its
    departure on, for a minute, no pair is closer than the larger safety radius."""
    sc, goals = case
    sched = launch_schedule(sc)
    assert sched.groups and sum(len(g) for g in sched.groups) == len(sc.vehicles)  # one field
    margin = sc.launch.margin_m
    paths = {}
    for v, (bearing, dist) in zip(sc.vehicles, goals, strict=True):
        x, y, _ = v.start_m
        goal = (x + dist * math.cos(bearing), y + dist * math.sin(bearing), bearing)
        paths[v.id] = dubins2d((x, y, v.start_heading_rad), goal, v.turn_radius_m)
    by_id = {v.id: v for v in sc.vehicles}

    def where(vid: str, t: np.ndarray) -> np.ndarray:
        v = by_id[vid]
        s = np.clip((t - sched.wait_s(vid)) * v.speed_m_s, 0.0, None)
        path = paths[vid]
        q = path.pose_at(s)
        beyond = np.clip(s - path.length_m, 0.0, None)  # past its goal: straight on
        xy = q[..., :2] + beyond[..., None] * np.stack([np.cos(q[..., 2]), np.sin(q[..., 2])], axis=-1)
        return np.concatenate([xy, np.full((*t.shape, 1), v.start_m[2])], axis=-1)

    for group in sched.groups:
        for k, later in enumerate(group):
            w = by_id[later]
            t_off = sched.wait_s(later) - climb_s(w, sc.launch)
            climb = np.linspace(t_off, sched.wait_s(later), 50)
            flight = np.linspace(sched.wait_s(later), sched.wait_s(later) + 60.0, 121)
            for earlier in group[:k]:
                u = by_id[earlier]
                need = max(u.safety_radius_m, w.safety_radius_m)
                p = where(earlier, climb)
                ground = np.hypot(p[:, 0] - w.start_m[0], p[:, 1] - w.start_m[1])
                assert ground.min() >= need + margin - 1e-6, (earlier, later, float(ground.min()))
                sep = np.linalg.norm(where(earlier, flight) - where(later, flight), axis=1)
                assert sep.min() >= need, (earlier, later, float(sep.min()))


# ------------------------------------------------------------------------- off-schedule departures
def _site() -> Scenario:
    """The live shared-launch fleet: a fixed wing and two multirotors 8-56 m apart (order U2, U3, U1)."""
    return _scenario([
        {"id": "U1", "airframe": "multirotor-b", "start": [200, 200, 80, 45]},
        {"id": "U2", "airframe": "fixed-wing-a", "start": [208, 200, 80, 45]},
        {"id": "U3", "airframe": "multirotor-a", "start": [240, 240, 80, 45]},
    ])


def _at(sc: Scenario, vid: str, up_m: float = 40.0) -> tuple[float, float, float]:
    x, y, z = sc.vehicle(vid).start_m
    return (x, y, up_m)


def _turn(sched: object, vid: str, t0: float, after: float) -> float:
    """The first moment at or after ``after`` that is ``vid``'s turn (common.launch: steps of
    ``spacing_s`` from ``t0``, step m to the vehicle of order m mod n, its first half)."""
    from common.launch import LaunchSchedule

    assert isinstance(sched, LaunchSchedule)
    sp = sched.params.spacing_s
    slot = sched.slot(vid)
    n = len(sched.groups[slot.group or 0])
    m = math.ceil((after - t0) / sp)
    while m % n != slot.order:
        m += 1
    start = t0 + m * sp
    prev = t0 + (m - n) * sp  # the turn before, if ``after`` is still within its first half
    return after if prev <= after <= prev + 0.5 * sp else start


def test_on_schedule_the_departure_is_the_slot() -> None:
    """Each vehicle at its slot, the one ahead having left at its own: clear although it is still near
    (the schedule's spacing is the guarantee), as the simulator's slots fly."""
    from common.launch import Heard, departure_clear

    sc = _site()
    sched = launch_schedule(sc)
    t0 = 1000.0
    u3, u2 = sc.vehicle("U3"), sc.vehicle("U2")
    at_slot = t0 + sched.slot("U3").takeoff_s
    ahead = Heard(u2, _at(sc, "U2"), True, t0 + sched.slot("U2").takeoff_s)
    assert departure_clear(u3, sched, t0, at_slot, [ahead])
    assert departure_clear(sc.vehicle("U2"), sched, t0, t0, [])  # the first, alone on the mesh


def test_the_one_ahead_left_late_so_this_one_waits_the_spacing_from_its_real_departure() -> None:
    from common.launch import Heard, departure_clear, retakeoff_clearance_m

    sc = _site()
    sched = launch_schedule(sc)
    t0 = 1000.0
    u3, u2 = sc.vehicle("U3"), sc.vehicle("U2")
    spacing = sched.slot("U3").takeoff_s - sched.slot("U2").takeoff_s
    left = t0 + sched.slot("U2").takeoff_s + 60.0  # U2's companion started a minute late
    at_slot = t0 + sched.slot("U3").takeoff_s
    near = Heard(u2, _at(sc, "U2"), True, left)
    assert not departure_clear(u3, sched, t0, at_slot, [near])
    assert departure_clear(u3, sched, t0, _turn(sched, "U3", t0, left + spacing), [near])  # behind it
    far_m = retakeoff_clearance_m(u3, u2, sched.params) + 1.0
    gone = Heard(u2, (u3.start_m[0] + far_m, u3.start_m[1], 80.0), True, left)
    assert departure_clear(u3, sched, t0, at_slot, [gone])  # or as soon as it is far enough


def test_a_late_vehicle_waits_for_the_ones_after_it_that_left_or_leave_now() -> None:
    """U2 (first in the order) starts late: U3 (after it) took off at its slot and climbs beside U2's
    start, so U2 waits until U3 is far; and a late U2 does not leave on top of U3's slot while U3 is
    still down."""
    from common.launch import Heard, departure_clear, retakeoff_clearance_m, shares_site

    sc = _site()
    sched = launch_schedule(sc)
    t0 = 1000.0
    u2, u3 = sc.vehicle("U2"), sc.vehicle("U3")
    slot_u3 = t0 + sched.slot("U3").takeoff_s
    climbing = Heard(u3, _at(sc, "U3"), True, slot_u3)
    assert not departure_clear(u2, sched, t0, slot_u3 + 5.0, [climbing])
    far_m = retakeoff_clearance_m(u2, u3, sched.params) + 1.0
    away = Heard(u3, (u2.start_m[0], u2.start_m[1] + far_m, 80.0), True, slot_u3)
    assert departure_clear(u2, sched, t0, _turn(sched, "U2", t0, slot_u3 + 200.0), [away])
    down = Heard(u3, u3.home_m, False)
    assert not departure_clear(u2, sched, t0, slot_u3, [down])  # U3's slot is now: it goes first
    late_too = _turn(sched, "U2", t0, slot_u3 + sched.params.spacing_s + 1.0)
    assert departure_clear(u2, sched, t0, late_too, [down])  # U3 is late too: it will judge U2
    armed = Heard(u3, u3.home_m, False, None, True)
    assert not departure_clear(u2, sched, t0, late_too, [armed])  # ... unless it is leaving now
    assert departure_clear(u2, sched, t0, t0, [down])  # on time: the slot is the rule
    # U1 and U3 are 57 m apart, more than their safety radius + margin, but one group: U1 flying out
    # from its start at 45 degrees passes over U3's, so a late U3 waits for U1 too
    u1 = sc.vehicle("U1")
    assert not shares_site(u1, u3, sched.params.margin_m)
    assert not departure_clear(u3, sched, t0, _turn(sched, "U3", t0, slot_u3 + 300.0),
                               [Heard(u1, _at(sc, "U1"), True, slot_u3)])


def test_late_vehicles_of_a_group_take_turns_so_they_never_judge_the_site_together() -> None:
    from common.launch import departure_clear

    sc = _site()
    sched = launch_schedule(sc)
    t0 = 0.0
    late_from = max(s.takeoff_s for s in sched.slots.values()) + 20.0
    turns: dict[float, list[str]] = {}
    for step in range(600):
        t = late_from + 0.5 * step
        for v in sc.vehicles:
            if departure_clear(v, sched, t0, t, []):
                turns.setdefault(t, []).append(v.id)
    assert turns and all(len(who) == 1 for who in turns.values())  # one vehicle at a time
    assert {who[0] for who in turns.values()} == {"U1", "U2", "U3"}  # each gets its turns


@given(st.integers(0, 2**31 - 1))
@settings(max_examples=40, deadline=None)
def test_late_departures_judged_in_any_order_never_leave_two_climbing_beside_each_other(seed: int) -> None:
    """Random lateness for every vehicle of the site (several often ready at the same moment): at each
    step every ready vehicle judges ``departure_clear`` on the same snapshot (the others on the ground,
    or climbing on the spot for ``climb_s`` and then flying straight out at cruise speed), and those
    cleared leave together. No vehicle leaves while another one of its group is airborne, or leaving
    with it, within ``retakeoff_clearance_m``, unless that one left before it in the order at least the
    schedule's spacing earlier; and everyone leaves."""
    from common.launch import Heard, departure_clear, retakeoff_clearance_m

    rng = np.random.default_rng(seed)
    sc = _site()
    sched = launch_schedule(sc)
    t0 = 0.0
    common_late = float(rng.uniform(0.0, 300.0))  # companions that come up together, late
    ready = {v.id: t0 + sched.slot(v.id).takeoff_s + float(rng.choice([0.0, rng.uniform(0.0, 300.0)]))
             for v in sc.vehicles}
    for vid in ready:
        if rng.random() < 0.5:
            ready[vid] = max(ready[vid], common_late)
    left: dict[str, float] = {}

    def pos(vid: str, t: float) -> tuple[float, float, float]:
        v = sc.vehicle(vid)
        up = t - left[vid]
        c = climb_s(v, sched.params)
        x, y, z = v.start_m
        if up <= c:
            return (x, y, z * up / max(c, 1e-9))
        out = (up - c) * v.speed_m_s
        return (x + out * math.cos(v.start_heading_rad), y + out * math.sin(v.start_heading_rad), z)

    t = 0.0
    while len(left) < len(sc.vehicles) and t < 5000.0:
        going = []
        for v in sc.vehicles:
            if v.id in left or t < ready[v.id]:
                continue
            heard = [Heard(w, pos(w.id, t), True, left[w.id]) if w.id in left else Heard(w, w.home_m, False)
                     for w in sc.vehicles if w.id != v.id]
            if departure_clear(v, sched, t0, t, heard):
                going.append(v)
        for v in going:
            for w in sc.vehicles:
                if w.id == v.id:
                    continue
                if w in going:
                    assert math.dist(v.start_m, w.start_m) >= retakeoff_clearance_m(v, w, sched.params), \
                        (seed, "together", v.id, w.id, t)
                elif w.id in left:
                    ahead = sched.slot(w.id).order < sched.slot(v.id).order
                    spaced = t - left[w.id] >= sched.slot(v.id).takeoff_s - sched.slot(w.id).takeoff_s
                    far = math.dist(pos(w.id, t), v.start_m) >= retakeoff_clearance_m(v, w, sched.params)
                    assert (ahead and spaced) or far, (seed, v.id, w.id, t)
        for v in going:
            left[v.id] = t
        t += 1.0
    assert len(left) == len(sc.vehicles)  # nobody waits for ever


def test_starts_pointed_at_each_other_beyond_a_site_take_off_in_sequence() -> None:
    """Two fixed wings 150 m apart (beyond the larger R^s + margin, so not a shared site) facing each
    other meet in the first seconds whatever either does: they are one launch group and leave in turn.
    The same starts facing apart, or 600 m apart, launch at once."""
    from common.launch import departures_meet

    def pair(heading_a: float, heading_b: float, gap: float) -> Scenario:
        return _scenario([
            {"id": "F1", "airframe": "fixed-wing-a", "start": [500, 500, 100, heading_a]},
            {"id": "F2", "airframe": "fixed-wing-b", "start": [500 + gap, 500, 110, heading_b]},
        ])

    facing = pair(0, 180, 150.0)
    a, b = facing.vehicles
    assert not shares_site_of(facing) and departures_meet(a, b)
    sched = launch_schedule(facing)
    assert len(sched.groups) == 1 and set(sched.groups[0]) == {"F1", "F2"}
    later = sched.groups[0][1]
    assert sched.wait_s(later) > 0.0  # the second one leaves once the first has cleared its start
    warn = launch_warnings(sched, facing.vehicles)
    assert len(warn) == 1 and "on each other's way out" in warn[0]
    for apart in (pair(180, 0, 150.0), pair(0, 180, 600.0), pair(90, 90, 150.0)):
        u, w = apart.vehicles
        assert not departures_meet(u, w)
        assert launch_schedule(apart).groups == ()


def test_a_pair_the_give_way_vehicle_alone_cannot_part_while_the_other_holds_on_leaves_in_turn() -> None:
    """Two fixed wings 218 m apart converging (soak facing_starts-3, seed 2): both turning away at once
    would part them, but the stand-on one (U1, the lower id) holds its course for
    ``DEPARTURE_HOLD_S`` after it hears the other, and whatever that course, U5 alone cannot keep
    ``R^s`` meanwhile: their departures meet, so they are one launch group. With no hold (both free
    to turn at once) they would not."""
    from common.launch import departures_meet

    sc = _scenario([
        {"id": "U1", "airframe": "fixed-wing-b", "start": [3899, 616, 106, -118],
         "speed": 18.8},
        {"id": "U5", "airframe": "fixed-wing-b", "start": [3727, 483, 87, 29],
         "speed": 19.0},
    ])
    a, b = sc.vehicles
    assert departures_meet(a, b) and departures_meet(b, a)  # the same whichever is asked first
    assert not departures_meet(a, b, hold_s=0.0)
    sched = launch_schedule(sc)
    assert len(sched.groups) == 1 and set(sched.groups[0]) == {"U1", "U5"}
    assert sched.wait_s(sched.groups[0][1]) > 0.0


def shares_site_of(sc: Scenario) -> bool:
    from common.launch import shares_site

    a, b = sc.vehicles
    return shares_site(a, b, sc.launch.margin_m)
