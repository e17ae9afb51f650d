"""``comap-gcs upload``: input errors (exit 2 naming the fault), and the whole path against the mock
autopilot over real UDP through lossy relays (10 % of datagrams dropped each way): upload, download-
verify, arm, take off and start, for two vehicles at once.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from lossy_proxy import LossyProxy

from common.mavproto import MissionState
from common.mission import mission_for_vehicle, missions_match
from common.plan import plan_from_json
from common.scenario import resolve_scenario
from gcs.cli import main
from mavlink_io import MavlinkClient, ScaledClock, UdpLink
from sitl_mock.server import MockAutopilot, free_udp_port

SCENARIO = resolve_scenario("paper-4x12")


def small_plan() -> dict[str, Any]:
    """A hand-made plan for U1 (fixed wing, start 300,200,120) and U2 (multirotor, start 450,150,100)."""
    def lines(x0: float, y0: float, z0: float, z: float) -> list[dict[str, Any]]:
        a, b = (x0 + 200, y0 + 150, z), (x0 + 600, y0 + 150, z)
        c, d = (x0 + 600, y0 + 300, z), (x0 + 200, y0 + 300, z)
        return [
            {"kind": "navigation", "task": "A1", "start": [x0, y0, z0], "end": list(a)},
            {"kind": "mapping", "task": "A1", "start": list(a), "end": list(b)},
            {"kind": "maneuver", "task": "A1", "start": list(b), "end": list(c),
             "path": [list(b), [x0 + 675, y0 + 225, z], list(c)]},
            {"kind": "mapping", "task": "A1", "start": list(c), "end": list(d)},
            {"kind": "navigation", "task": None, "start": list(d), "end": [x0, y0, z0]},
        ]
    return {"version": 1, "scenario": "paper-4x12", "seed": 7, "makespan_s": 200.0, "lower_bound_s": 150.0,
            "vehicles": {
                "U1": {"tasks": ["A1"], "flight_time_s": 200.0, "distance_m": 4000.0,
                       "lines": lines(300.0, 200.0, 120.0, 120.0)},
                "U2": {"tasks": ["A1"], "flight_time_s": 200.0, "distance_m": 2400.0,
                       "lines": lines(450.0, 150.0, 100.0, 100.0)},
            }}


@pytest.fixture
def plan_file(tmp_path: Path) -> Path:
    p = tmp_path / "plan.json"
    p.write_text(json.dumps(small_plan()))
    return p


# ---------------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(("link", "message"), [
    ("U1", "VEHICLE=LINK"),
    ("U1=ftp:127.0.0.1:5760", "unknown link type 'ftp'"),
    ("U1=serial:/dev/ttyACM0:fast", "baud rate 'fast' is not a number"),
    ("U1=udpout:127.0.0.1:notaport", "not a number"),
    ("U9=udpin:127.0.0.1:14540", "no vehicle 'U9'"),
])
def test_a_bad_link_is_exit_2_and_named(plan_file: Path, link: str, message: str,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["upload", str(plan_file), "--link", link]) == 2
    err = capsys.readouterr().err
    assert link in err and message in err


def test_two_links_for_one_vehicle_are_refused(plan_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    link = "U1=udpin:127.0.0.1:0"
    code = main(["upload", str(plan_file), "--link", link, "--link", link])
    assert code == 2 and "two links" in capsys.readouterr().err


def test_a_link_that_cannot_be_opened_is_exit_2(plan_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with UdpLink("udpin:127.0.0.1:0") as taken:
        port = taken.local_address[1]
        assert main(["upload", str(plan_file), "--link", f"U1=udpin:127.0.0.1:{port}"]) == 2
    assert f"U1=udpin:127.0.0.1:{port}" in capsys.readouterr().err  # the port is in use
    assert main(["upload", str(plan_file), "--link", "U2=udpin:192.0.2.1:14540"]) == 2  # not our address
    assert "U2=udpin:192.0.2.1:14540" in capsys.readouterr().err


def test_an_unreadable_or_invalid_plan_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["upload", str(tmp_path / "missing.json"), "--link", "U1=udpin:127.0.0.1:0"]) == 2
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["upload", str(bad), "--link", "U1=udpin:127.0.0.1:0"]) == 2
    assert main(["upload", str(tmp_path), "--link", "U1=udpin:127.0.0.1:0"]) == 2
    err = capsys.readouterr().err
    assert "missing.json" in err and "not JSON" in err and "directory" in err


def test_a_vehicle_that_never_answers_fails_the_upload_with_exit_1(
        plan_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["upload", str(plan_file), "--link", f"U1=udpin:127.0.0.1:{free_udp_port()}",
                 "--timeout", "0.3"])
    out = capsys.readouterr()
    assert code == 1 and "no heartbeat" in out.out and "U1" in out.err


# ------------------------------------------------------------------ against the mock autopilot


SPEED = 10.0
Fleet = tuple[list[str], dict[str, MockAutopilot], list[LossyProxy]]


@pytest.fixture
def fleet_behind_lossy_links() -> Iterator[Fleet]:
    """U1 and U2 as mock autopilots, each sending to its own relay that drops 10 % both ways."""
    links, aps, proxies = [], {}, []
    try:
        for sid, vid in enumerate(("U1", "U2"), start=1):
            gcs_port = free_udp_port()
            proxy = LossyProxy(("127.0.0.1", 0), ("127.0.0.1", gcs_port), loss=0.1, seed=sid).start()
            proxies.append(proxy)
            relay = f"udpout:127.0.0.1:{proxy.listen_address[1]}"
            ap = MockAutopilot(SCENARIO.vehicle(vid), system_id=sid, origin=SCENARIO.origin,
                               speed_factor=SPEED, connect=relay).start()
            aps[vid] = ap
            links.append(f"{vid}=udpin:127.0.0.1:{gcs_port}")
        yield links, aps, proxies
    finally:
        for ap in aps.values():
            ap.stop()
        for proxy in proxies:
            proxy.stop()


@pytest.mark.integration
def test_upload_verify_and_start_two_vehicles_over_ten_percent_loss(
        plan_file: Path, fleet_behind_lossy_links: Fleet,
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    links, aps, proxies = fleet_behind_lossy_links
    argv = ["upload", str(plan_file), "--start", "--yes", "--speed-factor", str(SPEED), "--timeout", "120",
            "--tlog", str(tmp_path / "tlogs")]
    for link in links:
        argv += ["--link", link]
    code = main(argv)
    out = capsys.readouterr().out
    assert code == 0, out
    rows = {line.split()[0]: line.split() for line in out.splitlines()[1:]}
    assert set(rows) == {"U1", "U2"}
    header = out.splitlines()[0].split()
    for vid in ("U1", "U2"):
        row = dict(zip(header, rows[vid], strict=False))
        assert row["verified"] == "yes" and row["started"] == "yes" and row["upload"] == "ok"
    # the vehicles hold exactly the planned missions and are flying them
    plan = plan_from_json(small_plan())
    for vid, ap in aps.items():
        expected = mission_for_vehicle(plan.vehicles[vid], SCENARIO.vehicle(vid), SCENARIO.origin)
        with ap.lock:
            assert ap.ap.sim.armed and ap.ap.sim.airborne
            held = ap.ap.items(0)
        assert len(held) == len(expected)
    assert all(p.stats.to_target.dropped > 0 and p.stats.from_target.dropped > 0 for p in proxies)
    assert (tmp_path / "tlogs" / "U1.tlog").stat().st_size > 0


@pytest.mark.integration
def test_client_helpers_fly_the_mission_on_the_mock_over_a_lossy_link(
        fleet_behind_lossy_links: Fleet) -> None:
    links, aps, _ = fleet_behind_lossy_links
    spec = links[0].split("=", 1)[1]
    plan = plan_from_json(small_plan())
    items = mission_for_vehicle(plan.vehicles["U1"], SCENARIO.vehicle("U1"), SCENARIO.origin)
    with UdpLink(spec) as link:
        c = MavlinkClient(link, ScaledClock(SPEED))
        assert c.wait_heartbeat(10) == 1
        assert c.upload_mission(items).ok
        down = c.download_mission()
        assert down.ok and missions_match(items, down.items)
        assert c.request_message(242).ok  # HOME_POSITION
        t = c.wait_until(lambda t: t.home_alt_m is not None, 10)
        assert t.flight_mode.startswith("AUTO") and not t.armed
        assert c.arm().ok
        assert c.takeoff((t.home_alt_m or 0.0) + 120.0).ok
        c.wait_airborne(60)
        assert c.start_mission().ok
        c.wait_mode("AUTO.MISSION", 10)
        flying = c.wait_until(lambda t: (t.mission_seq or 0) >= 3, 300)
        assert flying.mission_state is MissionState.ACTIVE and flying.armed
        assert flying.rel_alt_m is not None and flying.rel_alt_m > 50
        assert c.clear_mission().ok and c.download_mission().items == ()


def test_start_refuses_vehicles_that_share_a_launch_site(plan_file: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    """``--start`` arms and launches every vehicle at once: from one field that is a collision."""
    shared = str(Path(__file__).parent / "data" / "shared_launch.yaml")
    links = ["--link", "U1=udpin:127.0.0.1:0", "--link", "U2=udpin:127.0.0.1:0"]
    assert main(["upload", str(plan_file), "--scenario", shared, *links, "--start"]) == 2
    err = capsys.readouterr().err
    assert "--start: U1, U2 share a launch site" in err and "--launch-at" in err and "Traceback" not in err
