"""``comap-gcs export --autopilot px4|ardupilot``: the files fly right.

Every exported mission (WPL and ``.plan``, for PX4 and ArduPilot, on the built-in scenario and on
generated ones) starts with a take-off and never asks for an altitude below the take-off altitude
before its final return; DO commands are in ``MAV_FRAME_MISSION``; the ``.plan``'s geofence holds
every waypoint and its rally points are the launch sites. A PX4 WPL loaded the way MAVProxy's
``wp load`` does (every line uploaded) flies the mock autopilot without a dive.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from matplotlib.path import Path as PolyPath

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil, mavwp  # noqa: E402

mavutil.set_dialect("common")  # MAVProxy's loader builds MISSION_ITEMs of the MAVLink 2 dialect

from common.generate import random_scenario  # noqa: E402
from common.mavproto import MavCmd, MissionItem  # noqa: E402
from common.mission import (  # noqa: E402
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_PX4,
    home_of,
    parse_qgc_plan,
    parse_wpl,
)
from common.plan import Plan, plan_from_json  # noqa: E402
from common.scenario import builtin_scenario  # noqa: E402
from common.types import Scenario  # noqa: E402
from gcs.cli import main  # noqa: E402
from gcs.commands.export import export_plan, rally_points  # noqa: E402
from gcs.preplan.api import plan_problem  # noqa: E402
from gcs.preplan.problem import build_problem  # noqa: E402
from mavlink_io import MavlinkClient, ScaledClock, UdpLink  # noqa: E402
from sitl_mock.server import MockAutopilot, free_udp_port  # noqa: E402

NAV_POSITIONED = (MavCmd.NAV_WAYPOINT, MavCmd.NAV_TAKEOFF, MavCmd.NAV_LAND)
FINAL = (MavCmd.NAV_RETURN_TO_LAUNCH, MavCmd.NAV_LAND)


def _scenarios() -> list[Scenario]:
    gen = [random_scenario(np.random.default_rng(seed), n_vehicles=3, n_areas=4, n_key_targets=0,
                           n_obstacles=0) for seed in range(3)]
    return [builtin_scenario("paper-4x12"), *gen]


@pytest.fixture(scope="module")
def planned() -> list[tuple[Scenario, Plan]]:
    out = []
    for scenario in _scenarios():
        plan, _ = plan_problem(build_problem(scenario), seed=1, time_limit_s=None, max_generations=2)
        out.append((scenario, plan))
    return out


def _check_flies_above_takeoff(items: tuple[MissionItem, ...], where: str) -> float:
    """The invariant: take-off first, final return last, nothing in between below the take-off."""
    assert items[0].command == MavCmd.NAV_TAKEOFF, where
    assert items[-1].command in FINAL, where
    takeoff_m = items[0].z
    assert takeoff_m > 0, where
    for it in items[1:-1]:
        if it.command in NAV_POSITIONED:
            assert it.z >= takeoff_m - 1e-6, f"{where}: item {it.seq} at {it.z} m, take-off {takeoff_m} m"
        else:
            assert it.frame == 2, f"{where}: DO command {it.command} (item {it.seq}) in frame {it.frame}"
    return takeoff_m


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_exported_missions_take_off_and_never_fly_below_the_takeoff_altitude(
        planned: list[tuple[Scenario, Plan]], autopilot: str, tmp_path: Path) -> None:
    for k, (scenario, plan) in enumerate(planned):
        wpl = export_plan(plan, scenario, "wpl", tmp_path / f"w{k}", autopilot=autopilot)
        qgc = export_plan(plan, scenario, "qgc", tmp_path / f"q{k}", autopilot=autopilot)
        for path in wpl:
            vehicle = scenario.vehicle(path.stem)
            text = path.read_text()
            items, home = parse_wpl(text, autopilot=autopilot)
            takeoff_m = _check_flies_above_takeoff(items, str(path))
            assert takeoff_m <= vehicle.start_m[2] + 1e-6
            # what MAVProxy's `wp load` uploads: every line of the file, line 0 included
            loader = mavwp.MAVWPLoader()
            loader.load(str(path))
            first = loader.wp(0)
            if autopilot == "ardupilot":  # line 0 is home, overwritten as home by ArduPilot
                want = home_of(vehicle, scenario.origin)
                assert home is not None and home.alt_m == want.alt_m
                assert (home.lat_deg, home.lon_deg) == pytest.approx((want.lat_deg, want.lon_deg), abs=1e-9)
                assert (first.command, first.frame) == (MavCmd.NAV_WAYPOINT, 0)
                assert loader.wp(1).command == MavCmd.NAV_TAKEOFF
            else:  # PX4 uploads line 0 as a real item: it is the take-off
                assert home is None
                assert first.command == MavCmd.NAV_TAKEOFF and first.frame == 3
                assert first.z == pytest.approx(takeoff_m)
            assert loader.count() == len(items) + (autopilot == "ardupilot")
        for path in qgc:
            doc = json.loads(path.read_text())
            assert doc["mission"]["firmwareType"] == (
                MAV_AUTOPILOT_PX4 if autopilot == "px4" else MAV_AUTOPILOT_ARDUPILOTMEGA)
            items, _ = parse_qgc_plan(doc)
            _check_flies_above_takeoff(items, str(path))
            do_frames = {q["frame"] for q in doc["mission"]["items"] if q["command"] not in (16, 20, 21, 22)}
            assert do_frames == {2}


def test_plan_geofence_holds_every_waypoint_and_rally_points_are_the_starts(
        planned: list[tuple[Scenario, Plan]], tmp_path: Path) -> None:
    for k, (scenario, plan) in enumerate(planned):
        starts = rally_points(scenario)
        for path in export_plan(plan, scenario, "qgc", tmp_path / str(k)):
            doc = json.loads(path.read_text())
            fence = doc["geoFence"]
            assert fence["version"] == 2 and fence["circles"] == []
            (poly,) = fence["polygons"]
            assert poly["inclusion"] is True and len(poly["polygon"]) == 4
            inside = PolyPath(np.array(poly["polygon"]))
            items, _ = parse_qgc_plan(doc)
            pts = np.array([[it.lat_deg, it.lon_deg] for it in items if it.command in NAV_POSITIONED])
            grown = [inside.contains_points(pts, radius=r).all() for r in (1e-9, -1e-9)]
            assert any(grown), f"{path}: a waypoint outside the geofence"
            rally = doc["rallyPoints"]
            assert rally["version"] == 2
            assert [tuple(p) for p in rally["points"]] == starts
            assert len(rally["points"]) == len(scenario.vehicles)
            for (lat, lon, alt), v in zip(rally["points"], scenario.vehicles, strict=True):
                home = home_of(v, scenario.origin)
                assert math.isclose(lat, home.lat_deg, abs_tol=1e-9)
                assert math.isclose(lon, home.lon_deg, abs_tol=1e-9)
                assert alt == v.start_m[2]


def test_cli_autopilot_flag_and_its_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan_file = tmp_path / "plan.json"
    plan_file.write_text(json.dumps(_small_plan()))
    assert main(["export", str(plan_file), "--format", "wpl", "-o", str(tmp_path / "px4")]) == 0
    default = (tmp_path / "px4" / "U1.waypoints").read_text().splitlines()
    assert default[1].split("\t")[3] == "22"  # px4 is the default: line 0 is the take-off
    assert main(["export", str(plan_file), "--format", "wpl", "--autopilot", "ardupilot",
                 "-o", str(tmp_path / "apm")]) == 0
    apm = (tmp_path / "apm" / "U1.waypoints").read_text().splitlines()
    assert apm[1].split("\t")[:4] == ["0", "1", "0", "16"] and apm[2].split("\t")[3] == "22"
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(["export", str(plan_file), "--format", "wpl", "--autopilot", "inav", "-o", str(tmp_path / "x")])
    assert exc.value.code == 2 and "--autopilot" in capsys.readouterr().err


# ------------------------------------------------------------------------------ flight


def _small_plan() -> dict[str, object]:
    """U1 (fixed wing, start 300,200,120): out, one mapping line at 120 m, and back."""
    z = 120.0
    return {"version": 1, "scenario": "paper-4x12", "seed": 7, "makespan_s": 100.0, "lower_bound_s": 90.0,
            "vehicles": {"U1": {"tasks": ["A1"], "flight_time_s": 100.0, "distance_m": 1500.0, "lines": [
                {"kind": "navigation", "task": "A1", "start": [300.0, 200.0, z], "end": [500.0, 350.0, z]},
                {"kind": "mapping", "task": "A1", "start": [500.0, 350.0, z], "end": [900.0, 350.0, z]},
                {"kind": "navigation", "task": None, "start": [900.0, 350.0, z], "end": [300.0, 200.0, z]},
            ]}}}


def wpl_lines_as_uploaded(path: Path) -> list[MissionItem]:
    """Every line of a WPL file as the items MAVProxy's ``wp load`` uploads (line 0 included)."""
    loader = mavwp.MAVWPLoader()
    loader.load(str(path))
    items = []
    for i in range(loader.count()):
        w = loader.wp(i)
        glob = w.frame in (0, 3, 10)
        items.append(MissionItem(
            seq=i, command=w.command, frame={0: 5, 3: 6, 10: 11}.get(w.frame, w.frame),
            param1=w.param1, param2=w.param2, param3=w.param3, param4=w.param4,
            x=round(w.x * 1e7) if glob else int(w.x), y=round(w.y * 1e7) if glob else int(w.y),
            z=w.z, autocontinue=w.autocontinue))
    return items


def fly_on_the_mock(items: list[MissionItem], scenario: Scenario, vehicle_id: str, speed_factor: float,
                    trace: list[tuple[int, float]]) -> None:
    """Upload ``items`` over UDP, arm and start the mission from the ground, and append (current
    item, metres above home) to ``trace`` until the vehicle is on its final item."""
    vehicle = scenario.vehicle(vehicle_id)
    port = free_udp_port()
    with UdpLink(f"udpin:127.0.0.1:{port}") as link, MockAutopilot(
            vehicle, system_id=1, origin=scenario.origin, speed_factor=speed_factor,
            connect=f"udpout:127.0.0.1:{port}") as ap:
        c = MavlinkClient(link, ScaledClock(speed_factor))
        assert c.wait_heartbeat(10) == 1
        assert c.upload_mission(items).ok
        assert c.arm().ok
        assert c.start_mission().ok

        def sample(_: object) -> bool:
            with ap.lock:
                sim = ap.ap.sim
                seq, z = sim.current_seq, sim.position_m[2] - vehicle.home_m[2]
            trace.append((seq, z))
            return seq >= len(items) - 1
        c.wait_until(sample, 1500)


@pytest.mark.integration
def test_the_px4_wpl_export_flies_the_mock_without_descending_below_takeoff(tmp_path: Path) -> None:
    scenario = builtin_scenario("paper-4x12")
    (path,) = export_plan(plan_from_json(_small_plan()), scenario, "wpl", tmp_path / "out", autopilot="px4")
    items = wpl_lines_as_uploaded(path)
    takeoff_m = items[0].z
    assert items[0].command == MavCmd.NAV_TAKEOFF and takeoff_m == pytest.approx(120.0)
    trace: list[tuple[int, float]] = []
    fly_on_the_mock(items, scenario, "U1", 40.0, trace)
    climbed = next(i for i, (_, z) in enumerate(trace) if z >= takeoff_m - 0.5)
    lowest = min(z for _, z in trace[climbed:])
    assert lowest >= takeoff_m - 1.0, f"dived to {lowest:.1f} m above home (take-off {takeoff_m} m)"
    assert trace[-1][0] == len(items) - 1  # it flew the whole mission to the final return


@pytest.mark.integration
def test_mavsdk_imports_the_px4_exports_with_the_takeoff_first_fence_and_rally(tmp_path: Path) -> None:
    """MAVSDK's importers (the ones operators' scripts use) read both px4 files the way they are
    meant: the take-off is item 0 (its WPL importer keeps line 0 as an item, which is why the px4
    WPL has no home line), the fence and the rally points come through, and the vehicle accepts
    the upload."""
    mavsdk_asyncio = pytest.importorskip("mavsdk.asyncio")
    import asyncio

    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

    scenario = builtin_scenario("paper-4x12")
    plan = plan_from_json(_small_plan())
    (qgc,) = export_plan(plan, scenario, "qgc", tmp_path / "q", autopilot="px4")
    (wpl,) = export_plan(plan, scenario, "wpl", tmp_path / "w", autopilot="px4")
    expected, _ = parse_qgc_plan(qgc.read_text())

    async def session(ap: MockAutopilot, port: int) -> None:
        gcs = mavsdk_asyncio.ComponentType.GROUND_STATION
        async with mavsdk_asyncio.Mavsdk(mavsdk_asyncio.Configuration.create_with_component_type(gcs)) as sdk:
            await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await sdk.first_autopilot(timeout_s=60.0)
            assert system is not None
            raw = MissionRawAsync(system)
            from_plan = await raw.import_qgroundcontrol_mission(str(qgc))
            from_wpl = await raw.import_mission_planner_mission(str(wpl))
            for data in (from_plan, from_wpl):
                got = [(i.command, i.frame, i.z) for i in data.mission_items]
                want = [(e.command, {6: 3}.get(e.frame, e.frame), pytest.approx(e.z)) for e in expected]
                assert got == want
            assert len(from_plan.geofence_items) == 4 and len(from_plan.rally_items) == len(scenario.vehicles)
            await raw.upload_mission(from_wpl.mission_items)
            with ap.lock:
                held = ap.ap.items(0)
            assert [it.command for it in held] == [e.command for e in expected]

    port = free_udp_port()
    with MockAutopilot(scenario.vehicle("U1"), system_id=1, origin=scenario.origin,
                       connect=f"udpout:127.0.0.1:{port}") as ap:
        asyncio.run(asyncio.wait_for(session(ap, port), 150))


@pytest.mark.integration
@pytest.mark.parametrize("fmt", ["qgc", "wpl"])
def test_the_px4_export_flown_via_mavsdk_never_descends_below_takeoff(tmp_path: Path, fmt: str) -> None:
    """MAVSDK imports the px4 file (QGroundControl ``.plan`` or WPL), uploads it, arms and starts the
    mission from the ground: once at the take-off altitude the mock vehicle stays at or above it until
    its final return."""
    mavsdk_asyncio = pytest.importorskip("mavsdk.asyncio")
    import asyncio

    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

    scenario = builtin_scenario("paper-4x12")
    vehicle = scenario.vehicle("U1")
    (path,) = export_plan(plan_from_json(_small_plan()), scenario, fmt, tmp_path / fmt, autopilot="px4")
    trace: list[tuple[int, float]] = []

    async def session(ap: MockAutopilot, port: int) -> int:
        gcs = mavsdk_asyncio.ComponentType.GROUND_STATION
        async with mavsdk_asyncio.Mavsdk(mavsdk_asyncio.Configuration.create_with_component_type(gcs)) as sdk:
            await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await sdk.first_autopilot(timeout_s=60.0)
            assert system is not None
            raw = MissionRawAsync(system)
            data = await (raw.import_qgroundcontrol_mission(str(path)) if fmt == "qgc"
                          else raw.import_mission_planner_mission(str(path)))
            items = data.mission_items
            await raw.upload_mission(items)
            await ActionAsync(system).arm()
            await raw.start_mission()
            loop = asyncio.get_running_loop()
            deadline = loop.time() + 90.0
            while loop.time() < deadline:
                with ap.lock:
                    sim = ap.ap.sim
                    seq, z = sim.current_seq, sim.position_m[2] - vehicle.home_m[2]
                trace.append((seq, z))
                if seq >= len(items) - 1:
                    break
                await asyncio.sleep(0.02)
            return len(items)

    port = free_udp_port()
    with MockAutopilot(vehicle, system_id=1, origin=scenario.origin, speed_factor=20.0,
                       connect=f"udpout:127.0.0.1:{port}") as ap:
        n = asyncio.run(asyncio.wait_for(session(ap, port), 180))
    takeoff_m = 120.0
    assert trace and trace[-1][0] == n - 1, "the mission was not flown to its final return"
    climbed = next(i for i, (_, z) in enumerate(trace) if z >= takeoff_m - 0.5)
    lowest = min(z for _, z in trace[climbed:])
    assert lowest >= takeoff_m - 1.0, f"descended to {lowest:.1f} m above home (take-off {takeoff_m} m)"
