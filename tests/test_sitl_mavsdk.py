"""MAVSDK 4.x (the real native binding) flies the mock autopilot over UDP on 127.0.0.1 at 20x.

One scripted session, as an operator's script would run it: discover, read telemetry, set and read
parameters, upload missions with ``mission_raw`` and ``mission``, arm, take off, fly the mission to
its end, ``goto_location``, offboard position setpoints, return to launch and land.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator, Callable
from typing import Any, TypeVar

import pytest

from common.types import Origin, Vehicle
from sitl_mock.server import MockAutopilot, free_udp_port
from sitl_mock.vehicle import Mode

mavsdk_asyncio = pytest.importorskip("mavsdk.asyncio")

from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission import MissionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.mission import MissionItem, MissionPlan  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem as RawMissionItem  # noqa: E402
from mavsdk.plugins.offboard import PositionNedYaw  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

ORIGIN = Origin(lat_deg=22.53, lon_deg=113.93, alt_m=12.0)
T = TypeVar("T")


def quad() -> Vehicle:
    return Vehicle(
        id="Q1",
        start_m=(100.0, 80.0, 15.0),
        start_heading_rad=0.0,
        speed_m_s=8.0,
        max_turn_rate_rad_s=math.radians(90),
        max_pitch_rate_rad_s=math.radians(40),
        pitch_min_rad=math.radians(-30),
        pitch_max_rad=math.radians(30),
        sensing_range_m=100,
        comm_range_m=1000,
        safety_radius_m=10,
        swath_width_m=40,
        sensors=frozenset({"rgb"}),
        endurance_s=1800,
        kind="multirotor",
    )


async def first(gen: AsyncIterator[T], pred: Callable[[T], bool], timeout_s: float = 30.0) -> T:
    """The first item of a MAVSDK subscription that satisfies ``pred``."""

    async def scan() -> T:
        async for item in gen:
            if pred(item):
                return item
        raise AssertionError("subscription ended")

    return await asyncio.wait_for(scan(), timeout_s)


def _raw_wp(seq: int, lat: float, lon: float, rel_alt: float) -> Any:
    return RawMissionItem(
        seq,
        6,
        16,
        1 if seq == 0 else 0,
        1,
        0.0,
        2.0,
        0.0,
        math.nan,
        round(lat * 1e7),
        round(lon * 1e7),
        rel_alt,
        0,
    )


async def _session(mock: MockAutopilot, port: int) -> None:
    cfg = mavsdk_asyncio.Configuration.create_with_component_type(mavsdk_asyncio.ComponentType.GROUND_STATION)
    async with mavsdk_asyncio.Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await sdk.first_autopilot(timeout_s=60.0)
        assert system is not None, "MAVSDK did not discover the mock"
        assert await system.get_system_id() == 1
        tel, act, par = TelemetryAsync(system), ActionAsync(system), ParamAsync(system)
        raw, mis, off = MissionRawAsync(system), MissionAsync(system), OffboardAsync(system)
        ap = mock.ap
        home_lat, home_lon, home_alt = ap.to_global(ap.sim.home_m)

        # telemetry: where it is (home, on the ground) and a full battery
        pos = await first(tel.subscribe_position(), lambda p: True)
        assert pos.latitude_deg == pytest.approx(home_lat, abs=1e-6)
        assert pos.longitude_deg == pytest.approx(home_lon, abs=1e-6)
        assert pos.absolute_altitude_m == pytest.approx(ORIGIN.alt_m, abs=0.1)
        bat = await first(tel.subscribe_battery(), lambda b: True)
        assert bat.remaining_percent == pytest.approx(100.0, abs=1.0)
        await first(tel.subscribe_health_all_ok(), bool)

        # parameters: a float and a PX4 bytewise-encoded int, set and read back
        await par.set_param_float("MIS_TAKEOFF_ALT", 15.0)
        assert await par.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(15.0)
        await par.set_param_int("NAV_DLL_ACT", 0)
        assert await par.get_param_int("NAV_DLL_ACT") == 0
        assert await par.get_param_int("BAT1_N_CELLS") == 4
        await par.set_param_float("RTL_RETURN_ALT", 20.0)
        await par.set_param_float("RTL_DESCEND_ALT", 10.0)
        assert ap.params["RTL_RETURN_ALT"] == 20.0

        # mission_raw: upload two waypoints and download them unchanged
        a = ap.to_global((130.0, 110.0, 0.0))
        b = ap.to_global((160.0, 80.0, 0.0))
        await raw.upload_mission([_raw_wp(0, a[0], a[1], 15.0), _raw_wp(1, b[0], b[1], 18.0)])
        back = await raw.download_mission()
        assert [(it.command, it.x, it.y, it.z) for it in back] == [
            (16, round(a[0] * 1e7), round(a[1] * 1e7), 15.0),
            (16, round(b[0] * 1e7), round(b[1] * 1e7), 18.0),
        ]

        # mission: the high-level plugin (it adds speed items the vehicle steps over)
        plan = MissionPlan(
            [
                MissionItem(
                    latitude_deg=a[0],
                    longitude_deg=a[1],
                    relative_altitude_m=15.0,
                    speed_m_s=6.0,
                    is_fly_through=True,
                    acceptance_radius_m=2.0,
                ),
                MissionItem(
                    latitude_deg=b[0],
                    longitude_deg=b[1],
                    relative_altitude_m=18.0,
                    speed_m_s=6.0,
                    is_fly_through=True,
                    acceptance_radius_m=2.0,
                ),
            ]
        )
        await mis.upload_mission(plan)
        assert sum(1 for it in ap.sim.mission if it.command == 16) == 2

        # arm, take off to MIS_TAKEOFF_ALT, fly the mission to its end
        await act.arm()
        await first(tel.subscribe_armed(), bool)
        await act.takeoff()
        await first(tel.subscribe_position(), lambda p: p.relative_altitude_m > 14.0)
        await mis.start_mission()
        progress = await first(
            mis.subscribe_mission_progress(), lambda p: p.total > 0 and p.current == p.total, 60
        )
        assert progress.total == 2
        assert await mis.is_mission_finished()
        x, y, z = ap.sim.position_m
        assert math.hypot(x - 160.0, y - 80.0) < 5.0 and z == pytest.approx(18.0, abs=1.5)

        # goto_location: Hold, then DO_REPOSITION to an AMSL altitude
        g = ap.to_global((120.0, 60.0, 0.0))
        await act.goto_location(g[0], g[1], ORIGIN.alt_m + 25.0, 0.0)
        await first(
            tel.subscribe_position(),
            lambda p: (
                abs(p.relative_altitude_m - 25.0) < 1.0
                and math.dist(ap.sim.position_m[:2], (120.0, 60.0)) < 1.5
            ),
            60,
        )
        assert ap.sim.mode == Mode.HOLD

        # offboard: a setpoint first, then start; fly to it (NED from home), then stop (-> hold)
        target = PositionNedYaw(north_m=-10.0, east_m=-30.0, down_m=-20.0, yaw_deg=90.0)
        await off.set_position_ned(target)
        await off.start()
        await first(tel.subscribe_flight_mode(), lambda m: FlightMode(m) == FlightMode.OFFBOARD)
        await first(
            tel.subscribe_position_velocity_ned(),
            lambda pv: (
                math.dist(
                    (pv.position.north_m, pv.position.east_m, pv.position.down_m), (-10.0, -30.0, -20.0)
                )
                < 1.0
            ),
            60,
        )
        await off.stop()

        # return to launch and land there; the vehicle disarms itself
        await act.return_to_launch()
        await first(tel.subscribe_landed_state(), lambda s: LandedState(s) == LandedState.ON_GROUND, 90)
        await first(tel.subscribe_armed(), lambda armed: not armed, 30)
        x, y, z = ap.sim.position_m
        assert math.hypot(x - 100.0, y - 80.0) < 1.5 and z == 0.0
        assert home_alt == pytest.approx(ORIGIN.alt_m)


def test_mavsdk_flies_the_mock_through_a_whole_session() -> None:
    port = free_udp_port()
    with MockAutopilot(quad(), origin=ORIGIN, connect=f"udpout:127.0.0.1:{port}", speed_factor=20.0) as mock:
        asyncio.run(_session(mock, port))
        assert mock.stats["errors"] == 0, mock.last_error
        assert mock.stats["malformed"] == 0
