"""The simulated vehicle (sitl_mock/vehicle.py): flies model (1) within its limits, like PX4 would."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.types import Vehicle
from sitl_mock.params import ParamTable
from sitl_mock.vehicle import (
    DO_CHANGE_SPEED,
    DO_JUMP,
    DO_SET_CAM_TRIGG_DIST,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_TURNS,
    NAV_RETURN_TO_LAUNCH,
    NAV_WAYPOINT,
    Landed,
    MissionState,
    Mode,
    NavItem,
    Result,
    Setpoint,
    VehicleSim,
    step_fleet,
)

DT = 0.1


def fixed_wing(**kw: object) -> Vehicle:
    args: dict[str, object] = dict(
        id="F1",
        start_m=(200.0, 150.0, 100.0),
        start_heading_rad=math.radians(45),
        speed_m_s=18.0,
        max_turn_rate_rad_s=math.radians(12),
        max_pitch_rate_rad_s=math.radians(8),
        pitch_min_rad=math.radians(-15),
        pitch_max_rad=math.radians(20),
        sensing_range_m=250,
        comm_range_m=1200,
        safety_radius_m=60,
        swath_width_m=180,
        sensors=frozenset({"rgb"}),
        endurance_s=5400,
        kind="fixed_wing",
    )
    args.update(kw)
    return Vehicle(**args)  # type: ignore[arg-type]


def quad(**kw: object) -> Vehicle:
    args: dict[str, object] = dict(
        id="Q1",
        start_m=(0.0, 0.0, 30.0),
        start_heading_rad=0.0,
        speed_m_s=10.0,
        max_turn_rate_rad_s=math.radians(60),
        max_pitch_rate_rad_s=math.radians(30),
        pitch_min_rad=math.radians(-25),
        pitch_max_rad=math.radians(25),
        sensing_range_m=100,
        comm_range_m=800,
        safety_radius_m=10,
        swath_width_m=40,
        sensors=frozenset({"rgb"}),
        endurance_s=1500,
        kind="multirotor",
    )
    args.update(kw)
    return Vehicle(**args)  # type: ignore[arg-type]


def run(sim: VehicleSim, seconds: float, until: object = None) -> None:
    for _ in range(int(round(seconds / DT))):
        sim.step(DT)
        if callable(until) and until():
            return


def wp(x: float, y: float, z: float, acc: float = 0.0) -> NavItem:
    return NavItem(NAV_WAYPOINT, (x, y, z), param2=acc)


WAYPOINTS = [(700.0, 150.0, 120.0), (700.0, 600.0, 120.0), (250.0, 600.0, 90.0), (450.0, 350.0, 100.0)]


def flown_mission(vehicle: Vehicle, acc: float = 0.0) -> VehicleSim:
    sim = VehicleSim(vehicle, record_track=True)
    sim.set_mission([wp(*w, acc=acc) for w in WAYPOINTS] + [NavItem(NAV_RETURN_TO_LAUNCH)])
    assert sim.arm() == Result.ACCEPTED
    assert sim.set_mode(Mode.MISSION) == Result.ACCEPTED
    run(sim, 1200, until=lambda: sim.mission_complete and not sim.armed)
    assert sim.mission_complete and not sim.armed
    return sim


def test_fixed_wing_flies_its_mission_within_turn_rate_pitch_and_speed_limits() -> None:
    v = fixed_wing()
    tr = np.array(flown_mission(v).track)
    t, phi, omega, speed = tr[:, 0], tr[:, 4], tr[:, 5], tr[:, 6]
    airborne = (tr[:, 3] > 0.5) & (speed > 0)
    dphi = np.abs((np.diff(phi) + np.pi) % (2 * np.pi) - np.pi) / np.diff(t)
    fly = airborne[1:] & airborne[:-1]
    assert dphi[fly].max() <= v.max_turn_rate_rad_s * (1 + 1e-9)
    assert omega.max() <= v.pitch_max_rad + 1e-9 and omega.min() >= v.pitch_min_rad - 1e-9
    assert (np.abs(np.diff(omega)) / np.diff(t))[fly].max() <= v.max_pitch_rate_rad_s * (1 + 1e-9)
    assert speed.max() <= v.speed_m_s + 1e-9
    # model (1): the position moves at V along heading and pitch, so the flown distance per step is V dt
    step_len = np.linalg.norm(np.diff(tr[:, 1:4], axis=0), axis=1)
    assert step_len[fly].max() <= v.speed_m_s * DT * (1 + 1e-9)


@pytest.mark.parametrize("make", [fixed_wing, quad], ids=["fixed-wing", "multirotor"])
def test_the_flown_track_passes_within_the_acceptance_radius_of_every_waypoint(make: object) -> None:
    v = make()  # type: ignore[operator]
    acc = 15.0
    sim = flown_mission(v, acc=acc)
    tr = np.array(sim.track)
    alt_acc = sim.params["NAV_MC_ALT_RAD"] if v.kind == "multirotor" else sim.params["NAV_FW_ALT_RAD"]
    radius = sim.acceptance_radius_m(acc)  # a fixed-wing's is at least its switch distance
    reached = [e for e in sim.drain_events() if e.kind == "item_reached"]
    assert [e.data["seq"] for e in reached] == list(range(len(WAYPOINTS) + 1))  # none skipped, in order
    for (x, y, z), ev in zip(WAYPOINTS, reached, strict=False):
        near = np.hypot(tr[:, 1] - x, tr[:, 2] - y) <= radius
        assert near.any(), f"track never within {radius} m of waypoint {(x, y, z)}"
        at = tr[np.argmin(np.abs(tr[:, 0] - ev.t_s))]
        assert abs(at[3] - z) <= alt_acc + 1e-6, "accepted at the wrong altitude"


def test_takeoff_is_not_mission_time_and_events_mark_both_ends() -> None:
    sim = flown_mission(fixed_wing())
    kinds = [(e.kind, e.t_s) for e in sim.drain_events()]
    names = [k for k, _ in kinds]
    assert names.index("takeoff_started") < names.index("takeoff_complete") < names.index("home_reached")
    assert names.index("home_reached") < names.index("landed") < names.index("disarmed")
    reached = [e for e in names if e == "item_reached"]
    assert len(reached) == len(WAYPOINTS) + 1  # the RTL item is reached on touchdown


def test_multirotor_takes_off_vertically_and_hovers_with_speed_zero() -> None:
    sim = VehicleSim(quad())
    sim.arm()
    sim.takeoff(25.0)
    run(sim, 30)
    x, y, z = sim.position_m
    assert (x, y) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert z == pytest.approx(25.0, abs=0.1)
    assert sim.mode == Mode.HOLD and sim.speed_m_s == 0.0
    assert sim.landed == Landed.IN_AIR


@pytest.mark.parametrize("make", [fixed_wing, quad], ids=["fixed-wing", "multirotor"])
def test_a_mission_started_during_the_takeoff_reports_in_air_not_takeoff(make: object) -> None:
    # comap-gcs upload --start: arm, take off, switch to the mission once 5 m up
    sim = VehicleSim(make())  # type: ignore[operator]
    sim.set_mission([wp(*w) for w in WAYPOINTS] + [NavItem(NAV_RETURN_TO_LAUNCH)])
    sim.arm()
    sim.takeoff(80.0)
    run(sim, 60, until=lambda: sim.position_m[2] >= 5.0)
    assert sim.landed == Landed.TAKEOFF
    assert sim.set_mode(Mode.MISSION) == Result.ACCEPTED
    run(sim, 1.0)
    assert sim.landed == Landed.IN_AIR
    assert "takeoff_complete" in [e.kind for e in sim.drain_events()]  # mission time starts here
    run(sim, 1200, until=lambda: sim.landed != Landed.IN_AIR)
    assert sim.landed == Landed.LANDING and sim.mode == Mode.RTL  # the RTL item's landing


@pytest.mark.parametrize("make", [fixed_wing, quad], ids=["fixed-wing", "multirotor"])
def test_mission_current_reports_complete_from_the_rtl_item_to_after_landing(make: object) -> None:
    from sitl_mock.autopilot import Autopilot

    ap = Autopilot(make(), 1)  # type: ignore[operator]
    sim = ap.sim
    sim.set_mission([wp(*w) for w in WAYPOINTS] + [NavItem(NAV_RETURN_TO_LAUNCH)])
    sim.arm()
    sim.set_mode(Mode.MISSION)
    total = len(WAYPOINTS) + 1
    run(sim, 1200, until=lambda: sim.current_seq == total - 1)
    seq, n, state, _ = ap.current()
    assert (seq, n, state) == (total - 1, total, MissionState.COMPLETE)  # returning: done (as PX4)
    assert sim.mode == Mode.RTL and sim.airborne
    run(sim, 1200, until=lambda: not sim.armed)
    assert not sim.armed and ap.current()[2] == MissionState.COMPLETE  # and still after landing


def test_fixed_wing_holds_on_a_loiter_circle_at_full_speed() -> None:
    v = fixed_wing()
    sim = VehicleSim(v, ParamTable({"NAV_LOITER_RAD": 120.0}), record_track=True)
    sim.arm()
    sim.takeoff(60.0)
    run(sim, 200)
    assert sim.mode == Mode.HOLD
    period = round(2 * math.pi * 120.0 / v.speed_m_s / DT)
    tr = np.array(sim.track)[-period:]  # one whole lap: its mean is the centre
    center = tr[:, 1:3].mean(axis=0)
    r = np.hypot(tr[:, 1] - center[0], tr[:, 2] - center[1])
    assert r == pytest.approx(np.full_like(r, 120.0), abs=6.0)
    assert np.all(tr[:, 6] == v.speed_m_s)


def test_loiter_items_orbit_for_their_time_or_turns() -> None:
    v = fixed_wing()
    sim = VehicleSim(v, record_track=True)
    sim.set_mission(
        [
            wp(500, 500, 100),
            NavItem(NAV_LOITER_TIME, (500, 500, 100), 60.0, 0, 150.0),
            NavItem(NAV_LOITER_TURNS, (900, 500, 100), 2.0, 0, -150.0),
            wp(1200, 500, 100),
        ]
    )
    sim.arm()
    sim.set_mode(Mode.MISSION)
    ev: list[tuple[str, float, int]] = []
    for _ in range(20000):
        sim.step(DT)
        ev += [
            (e.kind, e.t_s, int(e.data.get("seq", -1)))
            for e in sim.drain_events()
            if e.kind == "item_reached"
        ]
        if sim.mission_complete:
            break
    times = {seq: t for _, t, seq in ev}
    assert set(times) == {0, 1, 2, 3}
    assert times[1] - times[0] >= 60.0  # time on the circle, plus getting onto it
    two_turns_s = 2 * 2 * math.pi * 150.0 / v.speed_m_s
    assert times[2] - times[1] >= 0.95 * two_turns_s


def test_do_items_change_speed_and_trigger_the_camera_by_distance() -> None:
    sim = VehicleSim(quad(), record_track=True)
    sim.set_mission(
        [
            NavItem(DO_CHANGE_SPEED, None, 1, 5.0),
            NavItem(DO_SET_CAM_TRIGG_DIST, None, 20.0),
            wp(0, 200, 30),
            NavItem(DO_SET_CAM_TRIGG_DIST, None, 0.0),
            wp(0, 400, 30),
        ]
    )
    sim.arm()
    sim.set_mode(Mode.MISSION)
    run(sim, 400, until=lambda: sim.mission_complete)
    assert sim.mission_complete
    tr = np.array(sim.track)
    assert tr[:, 6].max() == pytest.approx(5.0)
    ys = [p[1] for _, p in sim.camera_triggers]
    assert 8 <= len(ys) <= 11  # ~200 m of the first leg at 20 m (the climb is vertical and not counted)
    assert max(ys) <= 205.0


def test_do_jump_repeats_a_leg() -> None:
    sim = VehicleSim(quad())
    sim.set_mission([wp(0, 50, 30), wp(50, 50, 30), NavItem(DO_JUMP, None, 0, 2), wp(50, 0, 30)])
    sim.arm()
    sim.set_mode(Mode.MISSION)
    reached = []
    for _ in range(20000):
        sim.step(DT)
        reached += [int(e.data["seq"]) for e in sim.drain_events() if e.kind == "item_reached"]
        if sim.mission_complete:
            break
    assert reached == [0, 1, 0, 1, 0, 1, 2, 3]  # the jump item counts as reached once it is passed over


def test_uploading_a_new_mission_in_flight_and_setting_current_does_not_stop_the_vehicle() -> None:
    v = fixed_wing()
    sim = VehicleSim(v, record_track=True)
    sim.set_mission([wp(1500, 150, 100), wp(1500, 1500, 100)])
    sim.arm()
    sim.set_mode(Mode.MISSION)
    run(sim, 60)
    assert sim.mode == Mode.MISSION and sim.current_seq == 0
    n = len(sim.track or [])
    sim.set_mission([wp(300, 900, 100), wp(900, 900, 100), wp(900, 300, 100)])
    assert sim.set_current(1)
    run(sim, 1)
    assert sim.mode == Mode.MISSION and sim.mission_state() == MissionState.ACTIVE
    tr = np.array(sim.track)[n - 5 :]
    assert tr[:, 6].min() == v.speed_m_s  # never slowed, never held
    run(sim, 600, until=lambda: sim.mission_complete)
    assert sim.mission_complete
    assert math.dist(sim.position_m[:2], (900, 300)) < 60 + 1.2 * v.turn_radius_m


def test_offboard_is_refused_without_a_setpoint_and_holds_when_setpoints_stop() -> None:
    sim = VehicleSim(quad())
    sim.arm()
    sim.takeoff(20)
    run(sim, 15)
    assert sim.set_mode(Mode.OFFBOARD) == Result.DENIED
    assert sim.mode == Mode.HOLD
    t = sim.time_s
    sim.offboard_setpoint(Setpoint(position_m=(30.0, 40.0, 25.0)), t)
    assert sim.set_mode(Mode.OFFBOARD) == Result.ACCEPTED
    for _ in range(200):  # stream at 10 Hz for 20 s
        sim.step(DT)
        sim.offboard_setpoint(Setpoint(position_m=(30.0, 40.0, 25.0)), sim.time_s)
    assert sim.mode == Mode.OFFBOARD
    assert sim.position_m == pytest.approx((30.0, 40.0, 25.0), abs=0.5)
    run(sim, 0.4)
    assert sim.mode == Mode.OFFBOARD  # within COM_OF_LOSS_T = 0.5 s
    run(sim, 0.3)
    assert sim.mode == Mode.HOLD
    assert any(e.kind == "failsafe" and e.data["reason"] == "offboard_lost" for e in sim.drain_events())


def test_offboard_velocity_setpoints_fly_that_way() -> None:
    sim = VehicleSim(quad())
    sim.arm()
    sim.takeoff(20)
    run(sim, 15)
    sp = Setpoint(velocity_m_s=(0.0, 4.0, 0.0))  # north at 4 m/s
    sim.offboard_setpoint(sp, sim.time_s)
    sim.set_mode(Mode.OFFBOARD)
    x0, y0, z0 = sim.position_m
    for _ in range(100):
        sim.step(DT)
        sim.offboard_setpoint(sp, sim.time_s)
    assert sim.velocity_enu_m_s() == pytest.approx((0.0, 4.0, 0.0), abs=0.05)
    x1, y1, z1 = sim.position_m
    assert y1 - y0 > 30.0 and abs(x1 - x0) < 5.0 and z1 == pytest.approx(z0, abs=0.5)


def test_gcs_link_loss_triggers_return_when_configured() -> None:
    sim = VehicleSim(quad(), ParamTable({"NAV_DLL_ACT": 2, "COM_DL_LOSS_T": 5.0}))
    sim.note_gcs(0.0)
    sim.arm()
    sim.takeoff(20)
    run(sim, 4.9)
    assert sim.mode == Mode.TAKEOFF
    run(sim, 0.3)
    assert sim.mode == Mode.RTL
    assert any(e.kind == "failsafe" and e.data["reason"] == "gcs_link_lost" for e in sim.drain_events())


def test_no_failsafe_for_a_link_never_seen_or_when_disabled() -> None:
    sim = VehicleSim(quad(), ParamTable({"NAV_DLL_ACT": 0}))
    sim.note_gcs(0.0)
    sim.arm()
    sim.takeoff(20)
    run(sim, 60)
    assert sim.mode == Mode.HOLD
    sim2 = VehicleSim(quad(), ParamTable({"COM_OBC_LOSS_ACT": 3}))  # no companion ever heard
    sim2.arm()
    sim2.takeoff(20)
    run(sim2, 60)
    assert sim2.mode == Mode.HOLD


def test_companion_link_loss_lands_when_configured() -> None:
    sim = VehicleSim(quad(), ParamTable({"COM_OBC_LOSS_ACT": 3, "COM_OBC_LOSS_T": 2.0}))
    sim.arm()
    sim.takeoff(20)
    for _ in range(100):
        sim.step(DT)
        sim.note_companion(sim.time_s)
    assert sim.mode == Mode.HOLD
    run(sim, 3)
    assert sim.mode == Mode.LAND


def test_battery_drains_over_the_endurance_and_a_low_battery_returns_home() -> None:
    v = quad(endurance_s=200.0)
    sim = VehicleSim(v)
    sim.set_mission([wp(0, 3000, 30)])
    sim.arm()
    sim.set_mode(Mode.MISSION)
    run(sim, 100)
    assert sim.battery == pytest.approx(0.5, abs=0.02)
    run(sim, 90, until=lambda: sim.mode == Mode.RTL)
    assert sim.mode == Mode.RTL
    assert sim.battery <= sim.params["BAT_CRIT_THR"] + 0.01
    events = [e for e in sim.drain_events() if e.kind == "failsafe"]
    assert [e.data["reason"] for e in events][:2] == ["battery_low", "battery_critical"]


def test_land_item_at_a_point_and_arming_rules() -> None:
    sim = VehicleSim(quad())
    assert sim.disarm() == Result.ACCEPTED
    assert sim.takeoff(10) == Result.DENIED  # not armed
    assert sim.set_mode(Mode.RTL) == Result.DENIED  # on the ground
    sim.set_mission([wp(50, 0, 20), NavItem(NAV_LAND, (50, 60, 0))])
    sim.arm()
    sim.set_mode(Mode.MISSION)
    run(sim, 20)
    assert sim.disarm() == Result.DENIED  # in the air
    run(sim, 300, until=lambda: not sim.armed)
    assert not sim.armed and sim.landed == Landed.ON_GROUND
    assert sim.position_m == pytest.approx((50.0, 60.0, 0.0), abs=1.0)


def test_one_fleet_step_equals_stepping_each_vehicle_alone() -> None:
    def fleet() -> list[VehicleSim]:
        sims = [VehicleSim(fixed_wing(id=f"F{i}", start_heading_rad=0.3 * i)) for i in range(3)]
        sims.append(VehicleSim(quad()))
        for s in sims:
            s.set_mission([wp(600, 600, 100), wp(0, 600, 80)])
            s.arm()
            s.set_mode(Mode.MISSION)
        return sims

    together, alone = fleet(), fleet()
    for _ in range(500):
        step_fleet(together, DT, 0.0)
        for s in alone:
            s.step(DT, 0.0)
    for a, b in zip(together, alone, strict=True):
        np.testing.assert_allclose(a.state, b.state, atol=1e-9)


def test_a_finished_mission_holding_in_the_air_flies_a_new_one_from_the_item_set_current() -> None:
    v = fixed_wing()
    sim = VehicleSim(v, record_track=True)
    sim.set_mission([wp(900, 150, 100), wp(900, 600, 100)])
    sim.arm()
    sim.set_mode(Mode.MISSION)
    run(sim, 600, until=lambda: sim.mission_complete)
    assert sim.mission_complete and sim.airborne and sim.mode == Mode.MISSION
    sim.set_mode(Mode.MISSION)  # a link asking for the plan's mode again: it holds (nothing left)
    run(sim, 30)
    held = sim.position_m
    assert math.dist(held[:2], (900, 600)) < 3 * v.turn_radius_m
    sim.set_mission([wp(200, 1200, 100), wp(1400, 1200, 100)])
    assert sim.set_current(1)
    run(sim, 600, until=lambda: sim.mission_complete)
    assert sim.mission_complete  # it flew the new mission instead of holding on
    assert math.dist(sim.position_m[:2], (1400, 1200)) < 60 + 1.2 * v.turn_radius_m
