"""The mock autopilot flies a real pre-plan's mission (common/mission.py items) along the planned path.

In process, no sockets: the GA plan of the built-in scenario becomes MISSION_ITEM_INTs, the mock's
:class:`Autopilot` installs them as an upload would, and its :class:`VehicleSim` flies them the way
``comap-gcs upload --start`` starts them (arm, take off, switch to the mission a few metres up).
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from common.mavproto import MavCmd
from common.mission import mission_for_vehicle
from common.plan import Plan
from common.scenario import builtin_scenario
from common.types import Scenario
from gcs.preplan import plan_scenario
from sitl_mock.autopilot import Autopilot
from sitl_mock.mission_server import RawItem
from sitl_mock.vehicle import Landed, Mode

DT = 0.1


@pytest.fixture(scope="module")
def planned() -> tuple[Scenario, Plan]:
    scenario = builtin_scenario()
    plan, _ = plan_scenario(scenario, seed=7, time_limit_s=None, max_generations=20)
    return scenario, plan


def _distance_to_polyline(pts: NDArray[np.float64], poly: NDArray[np.float64]) -> NDArray[np.float64]:
    """Horizontal distance of each point to the polyline (sampled every 0.5 m: within 0.25 m)."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))])
    grid = np.linspace(0.0, s[-1], int(s[-1] / 0.5) + 2)
    dense = np.stack([np.interp(grid, s, poly[:, 0]), np.interp(grid, s, poly[:, 1])], axis=1)
    d, _ = cKDTree(dense).query(pts)
    return np.asarray(d, dtype=float)


@pytest.mark.parametrize("vehicle_id", ["U1", "U2", "U3"])  # both fixed-wings, a multirotor
def test_the_mock_flies_the_planned_path_in_the_planned_time(planned: tuple[Scenario, Plan],
                                                             vehicle_id: str) -> None:
    scenario, plan = planned
    index = [v.id for v in scenario.vehicles].index(vehicle_id)
    vehicle = scenario.vehicles[index]
    vp = plan.vehicles[vehicle_id]
    items = mission_for_vehicle(vp, vehicle, scenario.origin)
    ap = Autopilot(vehicle, index + 1, origin=scenario.origin, record_track=True)
    ap.install(0, [RawItem(it.seq, it.frame, it.command, 0, it.autocontinue, it.param1, it.param2,
                           it.param3, it.param4, it.x, it.y, it.z) for it in items])
    sim = ap.sim
    waypoints = [it.seq for it in items if it.command == MavCmd.NAV_WAYPOINT]
    first, last = waypoints[0], waypoints[-1]

    # as `comap-gcs upload --start`: arm, take off to the start altitude, start the mission at 5 m
    assert sim.arm().name == "ACCEPTED"
    assert sim.takeoff(vp.lines[0].start_m[2] - vehicle.home_m[2]).name == "ACCEPTED"
    while sim.position_m[2] < 5.0:
        sim.step(DT)
    assert sim.set_mode(Mode.MISSION).name == "ACCEPTED"
    reached: dict[int, float] = {}
    landed_seen: set[Landed] = set()
    for _ in range(int(2.0 * vp.flight_time_s / DT)):
        sim.step(DT)
        landed_seen.add(sim.landed)
        for e in sim.drain_events():
            if e.kind == "item_reached":
                reached.setdefault(int(e.data["seq"]), e.t_s)
        if sim.mission_complete and not sim.armed:
            break
    assert sim.mission_complete and sim.landed == Landed.ON_GROUND
    assert Landed.IN_AIR in landed_seen  # not TAKEOFF all along once the mission took over
    assert set(waypoints) <= set(reached), "a waypoint was never reached"

    # the mission proper: from the start pose (first waypoint) to the start pose again (last one)
    t0, t1 = reached[first], reached[last]
    flown_s = t1 - t0
    assert abs(flown_s - vp.flight_time_s) <= 0.03 * vp.flight_time_s, (flown_s, vp.flight_time_s)
    tr = np.array(sim.track)
    on = (tr[:, 0] >= t0) & (tr[:, 0] <= t1)
    poly = np.concatenate([ln.points() for ln in vp.lines])[:, :2]
    d = _distance_to_polyline(tr[on][:, 1:3], poly)
    assert np.mean(d <= 25.0) >= 0.95, f"only {np.mean(d <= 25.0):.1%} of the track within 25 m"
    assert d.max() <= 2.0 * vehicle.turn_radius_m, f"strays {d.max():.0f} m from the plan"


@pytest.mark.parametrize("cells", [4, 16, 32])
def test_a_battery_pack_over_65_volts_is_reported_as_mavlink_says_not_an_internal_error(cells: int) -> None:
    """BAT1_N_CELLS may be up to 32 (134 V full): the pack voltage in mV no longer fits SYS_STATUS's and
    BATTERY_STATUS's uint16, and every battery message raised inside the mock (found by the MAVLink
    fuzzer, seed 9). SYS_STATUS says UINT16_MAX (not sent); BATTERY_STATUS splits it over cells 0 and 1,
    which is what the companion's telemetry sums."""
    from common.mavproto import Msg, TelemetryTracker

    v = builtin_scenario().vehicles[0]
    ap = Autopilot(v, 1, param_overrides={"BAT1_N_CELLS": cells})
    full_mv = round(cells * 4.2 * 1000)
    status, battery = ap.sys_status(), ap.battery_status()
    assert ap.encode(status) and ap.encode(battery)  # packs: every field in its type's range
    assert status.voltage_battery == (full_mv if full_mv < 0xFFFF else 0xFFFF)
    t = TelemetryTracker(1)
    t.feed(Msg("BATTERY_STATUS", {"battery_remaining": battery.battery_remaining,
                                  "voltages": list(battery.voltages)}, 1, 1), 0.0)
    assert t.value.battery_voltage_v == pytest.approx(full_mv / 1000.0)


@pytest.mark.parametrize("alt_m", [-8.855e36, 1e6, -2.2e6])
def test_a_home_or_reposition_at_an_absurd_altitude_is_denied_and_the_telemetry_still_packs(
        alt_m: float) -> None:
    """A DO_SET_HOME (COMMAND_INT) at -8.9e36 m was accepted: the home's altitude no longer fitted
    GLOBAL_POSITION_INT's int32 millimetres and every position message raised inside the mock (found by
    the MAVLink fuzzer, seed 9). A positional command's altitude is bounded as a mission item's is."""
    from pymavlink.dialects.v20 import common as mavlink

    sc = builtin_scenario()
    ap = Autopilot(sc.vehicles[0], 1, origin=sc.origin)
    home = ap.sim.home_m
    lat, lon = round(sc.origin.lat_deg * 1e7), round(sc.origin.lon_deg * 1e7)
    for cmd in (179, 192):  # DO_SET_HOME, DO_REPOSITION
        (ack, *_) = ap.handle(mavlink.MAVLink_command_int_message(
            1, 1, 0, cmd, 0, 0, 0.0, 0.0, 0.0, 0.0, lat, lon, alt_m), 0.0)
        assert (ack.command, ack.result) == (cmd, mavlink.MAV_RESULT_DENIED)
    assert ap.sim.home_m == home
    assert ap.encode(ap.global_position_int()) and ap.encode(ap.home_position())
    (ack, *_) = ap.handle(mavlink.MAVLink_command_int_message(
        1, 1, 0, 179, 0, 0, 0.0, 0.0, 0.0, 0.0, lat, lon, 120.0), 0.0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED  # a sane one still is
