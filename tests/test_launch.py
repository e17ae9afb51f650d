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
    two = [{"id": "F1", "airframe": "fixed-wing-a", "start": [500, 500, 100, 0]},
           {"id": "M1", "airframe": "multirotor-b", "start": [580, 500, 90, 0]}]  # 80 m apart, R^s 60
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
