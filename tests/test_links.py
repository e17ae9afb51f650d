"""Link strings as users write them, and the serial / TCP transports end to end: the mock autopilot on
one side of a pseudo-terminal pair or a TCP port, ``comap-gcs upload --start`` and the companion's
autopilot link on the other, a mission uploaded and flown; signing, ``.tlog``, frames cut across
reads, clients that come and go, and bad link strings refused with exit 2 naming the problem.
"""

from __future__ import annotations

import contextlib
import json
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pty_pair import PtyPair
from test_upload import small_plan

from common.mavproto import FtpError, FtpOpcode, FtpRequester, MissionState, Msg, Timing
from common.mission import mission_for_vehicle
from common.plan import plan_from_json
from common.scenario import resolve_scenario
from companion.autopilot_link import MAV_COMP_ID_ONBOARD_COMPUTER, MavlinkAutopilotLink
from gcs.cli import main as gcs_main
from mavlink_io import Link, LinkSpec, LinkSpecError, MavlinkClient, ScaledClock, parse_link
from mavlink_io.codec import MAVLink, to_pymavlink
from sitl_mock import cli as sitl_cli
from sitl_mock.server import MockFleet, free_tcp_port, tlog_frames

SCENARIO = resolve_scenario("paper-4x12")
SPEED = 20.0
KEY = bytes(range(32))

# ----------------------------------------------------------------------------------- link strings

GOOD = [
    ("serial:/dev/ttyACM0:921600", LinkSpec("serial", device="/dev/ttyACM0", baud=921600)),
    ("/dev/ttyACM0,921600", LinkSpec("serial", device="/dev/ttyACM0", baud=921600)),
    ("serial:///dev/ttyUSB1:57600", LinkSpec("serial", device="/dev/ttyUSB1", baud=57600)),
    ("/dev/ttyUSB0", LinkSpec("serial", device="/dev/ttyUSB0", baud=57600)),
    ("serial:/dev/serial/by-path/pci-0000:00:14.0-usb-0:2:1.0",
     LinkSpec("serial", device="/dev/serial/by-path/pci-0000:00:14.0-usb-0:2:1.0", baud=57600)),
    ("tcp:127.0.0.1:5760", LinkSpec("tcp", host="127.0.0.1", port=5760)),
    ("tcpout://localhost:5760", LinkSpec("tcp", host="localhost", port=5760)),
    ("tcpin:0.0.0.0:5760", LinkSpec("tcpin", host="0.0.0.0", port=5760)),
    ("udpin:127.0.0.1:14540", LinkSpec("udpin", host="127.0.0.1", port=14540)),
    ("udp://:14540", LinkSpec("udpin", host="0.0.0.0", port=14540)),
    ("udpin://0.0.0.0:14540", LinkSpec("udpin", host="0.0.0.0", port=14540)),
    ("udpout:127.0.0.1:14550", LinkSpec("udpout", host="127.0.0.1", port=14550)),
]


@pytest.mark.parametrize(("text", "spec"), GOOD, ids=[g[0] for g in GOOD])
def test_link_strings_users_know_parse_and_print_back(text: str, spec: LinkSpec) -> None:
    assert parse_link(text) == spec
    assert parse_link(str(spec)) == spec  # what the CLIs print can be given back


BAD = [
    ("serial:/dev/ttyACM0:fast", "baud rate 'fast' is not a number"),
    ("/dev/ttyACM0,", "missing the baud rate after '/dev/ttyACM0'"),
    ("/dev/ttyACM0,-9600", "baud rate -9600 must be > 0"),
    ("serial:", "missing the serial device"),
    ("serial:/dev/ttyACM0:0", "baud rate 0 must be > 0"),
    ("tcp:127.0.0.1", "missing the port (tcp:HOST:PORT)"),
    ("tcpin:127.0.0.1:70000", "port 70000 out of range"),
    ("tcp:127.0.0.1:0", "port 0 out of range"),
    ("ftp:127.0.0.1:21", "unknown link type 'ftp'"),
    ("COM3", "expected udpin:HOST:PORT"),
    ("   ", "empty"),
    ("udpout:127.0.0.1:x", "port 'x' is not a number"),
    ("tcp:/dev/ttyACM0:5760", "host '/dev/ttyACM0' is not a host name"),
]


@pytest.mark.parametrize(("text", "message"), BAD, ids=[b[0] for b in BAD])
def test_a_bad_link_string_names_the_bad_part(text: str, message: str) -> None:
    with pytest.raises(LinkSpecError) as err:
        parse_link(text)
    assert message in str(err.value) and repr(text) in str(err.value)


@pytest.mark.integration
def test_links_that_cannot_be_opened_say_so_and_name_the_link() -> None:
    with pytest.raises(LinkSpecError, match=r"serial:/dev/ttyNONE7:57600: cannot be opened"):
        Link("/dev/ttyNONE7")
    port = free_tcp_port()
    with pytest.raises(LinkSpecError, match=rf"tcp:127.0.0.1:{port}: cannot be opened: .*refused"):
        Link(f"tcp:127.0.0.1:{port}")


@pytest.fixture
def plan_file(tmp_path: Path) -> Path:
    p = tmp_path / "plan.json"
    p.write_text(json.dumps(small_plan()))
    return p


@pytest.mark.integration
def test_clis_refuse_unopenable_and_malformed_links_with_exit_2(
        plan_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    port = free_tcp_port()
    assert gcs_main(["upload", str(plan_file), "--link", f"U1=tcp:127.0.0.1:{port}"]) == 2
    assert gcs_main(["upload", str(plan_file), "--link", "U1=/dev/ttyNONE7,921600"]) == 2
    err = capsys.readouterr().err
    assert f"U1=tcp:127.0.0.1:{port}" in err and "refused" in err
    assert "serial:/dev/ttyNONE7:921600: cannot be opened" in err
    assert sitl_cli.main(["--scenario", "builtin:paper-4x12", "--vehicle", "U1",
                          "--listen", "tcpin:127.0.0.1:70000"]) == 2
    assert "port 70000 out of range" in capsys.readouterr().err
    with pytest.raises(SystemExit) as done:
        gcs_main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.startswith("comap-gcs ")


# ---------------------------------------------------------------------------------- transports


@contextlib.contextmanager
def endpoints(kind: str) -> Iterator[tuple[str, str]]:
    """(the mock's link, the ground's link) joined by a pty pair or a TCP port on 127.0.0.1."""
    if kind == "serial":
        with PtyPair() as (vehicle_dev, gcs_dev):
            yield f"serial:{vehicle_dev}", f"{gcs_dev},921600"
    else:
        port = free_tcp_port()
        yield f"tcpin:127.0.0.1:{port}", f"tcp:127.0.0.1:{port}"


@contextlib.contextmanager
def mock_on(spec: str, **kwargs: Any) -> Iterator[MockFleet]:
    mock = MockFleet.from_scenario(SCENARIO, ["U1"], listen=spec, speed_factor=SPEED, **kwargs)
    mock.start()
    try:
        yield mock
    finally:
        mock.stop()


def heartbeat_frame(system_id: int, seq: int = 0) -> bytes:
    mav = MAVLink(None, system_id, 1)
    mav.seq = seq
    return bytes(to_pymavlink(Msg("HEARTBEAT", {"type": 2, "autopilot": 12, "mavlink_version": 3})).pack(mav))


@pytest.mark.integration
def test_a_stream_link_parses_frames_cut_across_reads_and_counts_garbage() -> None:
    with Link("tcpin:127.0.0.1:0") as link, socket.create_connection(link.local_address) as raw:
        a, b = heartbeat_frame(7, 0), heartbeat_frame(7, 1)
        raw.sendall(a[:5])
        got = []
        deadline = time.monotonic() + 20.0
        while not got and time.monotonic() < deadline:
            got += link.receive(0.05)
            if link.transport.peers():
                break
        assert got == []  # half a frame is not a message
        raw.sendall(a[5:] + b"\x00garbage\x01" + b)
        while len(got) < 2 and time.monotonic() < deadline:
            got += link.receive(0.05)
        assert [m.name for m in got] == ["HEARTBEAT", "HEARTBEAT"] and got[0].src_system == 7
        assert link.malformed >= 1
        link.send(Msg("PING", {"target_system": 7, "target_component": 1, "seq": 3}))
        raw.settimeout(5.0)
        echo = MAVLink(None).parse_buffer(raw.recv(4096))
        assert echo and echo[0].get_type() == "PING" and echo[0].seq == 3


@pytest.mark.integration
@pytest.mark.parametrize("kind", ["serial", "tcp"])
def test_signing_and_tlog_work_over_streams(kind: str, tmp_path: Path) -> None:
    with endpoints(kind) as (vehicle, ground), mock_on(vehicle, signing_key=KEY) as mock:
        with Link(ground, signing_key=bytes(32)) as wrong:  # another key: nothing gets through
            c = MavlinkClient(wrong, ScaledClock(SPEED))
            with pytest.raises(Exception, match="no heartbeat"):
                c.wait_heartbeat(2.0 * SPEED)
            # its heartbeats are refused, and a peer that never signed correctly gets no telemetry
            assert wrong.received == 0 and mock.stats["signing_bad_signature"] > 0
        with Link(ground, signing_key=KEY, tlog=tmp_path / "g.tlog") as link:
            c = MavlinkClient(link, ScaledClock(SPEED))
            assert c.wait_heartbeat(10 * SPEED) == 1
            items = mission_for_vehicle(plan_from_json(small_plan()).vehicles["U1"], SCENARIO.vehicle("U1"),
                                        SCENARIO.origin)
            assert c.upload_mission(items).ok
        frames = tlog_frames(tmp_path / "g.tlog")
        assert len(frames) > 20 and all(f[0] == 0xFD and f[2] & 1 for _, f in frames)  # MAVLink 2, signed


@pytest.mark.integration
def test_a_tcp_server_serves_two_clients_and_a_client_reconnects_after_a_restart() -> None:
    port = free_tcp_port()
    with mock_on(f"tcpin:127.0.0.1:{port}"), Link(f"tcp:127.0.0.1:{port}") as a, \
            Link(f"tcp:127.0.0.1:{port}") as b:
        ca, cb = MavlinkClient(a, ScaledClock(SPEED)), MavlinkClient(b, ScaledClock(SPEED))
        assert ca.wait_heartbeat(10 * SPEED) == 1 and cb.wait_heartbeat(10 * SPEED) == 1
        assert ca.request_message(242).ok and cb.request_message(242).ok  # each answered on its own
    first = MockFleet.from_scenario(SCENARIO, ["U1"], listen=f"tcpin:127.0.0.1:{port}", speed_factor=SPEED)
    first.start()
    link = Link(f"tcp:127.0.0.1:{port}")
    try:
        c = MavlinkClient(link, ScaledClock(SPEED))
        assert c.wait_heartbeat(10 * SPEED) == 1
        first.stop()  # the autopilot goes away (a reboot) ...
        for _ in range(20):
            link.receive(0.05)
        assert link.transport.peers() == []
        with mock_on(f"tcpin:127.0.0.1:{port}"):  # ... and comes back on the same port
            before = c.telemetry().last_heartbeat_s or 0.0
            c.wait_until(lambda t: (t.last_heartbeat_s or 0.0) > before, 10 * SPEED)
            assert link.transport.stats["reopens"] == 1
            assert c.request_message(242).ok
    finally:
        link.close()
        first.stop()


@pytest.mark.integration
def test_comap_sitl_serves_a_serial_port(capsys: pytest.CaptureFixture[str]) -> None:
    seen: dict[str, Any] = {}

    def ground(dev: str) -> None:
        with Link(f"serial:{dev}:115200") as link:
            c = MavlinkClient(link)
            seen["sysid"] = c.wait_heartbeat(8.0)
            m = FtpRequester(FtpOpcode.LIST_DIRECTORY, "/", target_system=seen["sysid"],
                             own_system=link.system_id, timing=Timing(timeout_s=5.0, retries=0))
            c.run(m)
            seen["ftp"] = m.result

    with PtyPair() as (vehicle_dev, gcs_dev):
        th = threading.Thread(target=ground, args=(gcs_dev,))
        th.start()
        rc = sitl_cli.main(["--scenario", "builtin:paper-4x12", "--vehicle", "U3", "--listen",
                            f"serial:{vehicle_dev}", "--duration", "8"])
        th.join()
    assert rc == 0 and seen["sysid"] == 3  # U3 is the third vehicle of the scenario
    assert seen["ftp"] is not None and seen["ftp"].error is FtpError.FILE_NOT_FOUND
    assert f"U3 sysid 3 fixed_wing on serial:{vehicle_dev}:57600" in capsys.readouterr().err


# ----------------------------------------------------------------------------------- flying


def _watch_mission(spec: str) -> tuple[set[int], MissionState | None, bool, float | None]:
    """Connect over ``spec`` and watch the mission until complete: (items reached, state, armed,
    height above home)."""
    reached: set[int] = set()
    with Link(spec) as link:
        c = MavlinkClient(link, ScaledClock(SPEED))
        c.listeners.append(lambda m, now: reached.add(int(m["seq"])) if m.name == "MISSION_ITEM_REACHED"
                           else None)
        c.wait_heartbeat(10 * SPEED)
        t = c.wait_until(lambda t: t.mission_state is MissionState.COMPLETE, 900.0)
        return reached, t.mission_state, t.armed, t.rel_alt_m


@pytest.mark.integration
@pytest.mark.parametrize("kind", ["serial", "tcp"])
def test_upload_start_and_fly_a_mission_over_a_serial_port_and_tcp(
        kind: str, plan_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan = plan_from_json(small_plan())
    items = mission_for_vehicle(plan.vehicles["U1"], SCENARIO.vehicle("U1"), SCENARIO.origin)
    nav = {i for i, it in enumerate(items) if it.command in (16, 20)}  # waypoints and the RTL
    with endpoints(kind) as (vehicle, ground), mock_on(vehicle) as mock:
        with mock.lock:
            assert not mock.autopilot("U1").sim.airborne  # on the ground: the start includes the take-off
        code = gcs_main(["upload", str(plan_file), "--link", f"U1={ground}", "--start", "--yes",
                         "--speed-factor", str(SPEED), "--timeout", "30"])
        out = capsys.readouterr().out
        assert code == 0, out
        row = out.splitlines()[1].split()
        assert row[0] == "U1" and "ok" in row and row.count("yes") == 2  # verified and started
        reached, state, armed, height_m = _watch_mission(ground)
        assert state is MissionState.COMPLETE and armed and height_m is not None and height_m > 50
        assert nav - {max(nav)} <= reached  # every waypoint reached (the RTL item ends the mission)
        with mock.lock:
            sim = mock.autopilot("U1").sim
            assert sim.mission_complete and len(sim.mission) == len(items)


@pytest.mark.integration
def test_the_companion_link_starts_and_flies_the_mission_over_tcp() -> None:
    plan = plan_from_json(small_plan())
    with endpoints("tcp") as (vehicle, ground), mock_on(vehicle) as mock:
        link = MavlinkAutopilotLink(Link(ground, system_id=1, component_id=MAV_COMP_ID_ONBOARD_COMPUTER),
                                    SCENARIO.vehicle("U1"), SCENARIO.origin, target_system=1,
                                    speed_factor=SPEED, time_source="boot")
        try:
            link.wait_heartbeat(10.0)
            link.start(plan.vehicles["U1"].lines)
            deadline = time.monotonic() + 60.0
            while time.monotonic() < deadline and link.telemetry.mission_state is not MissionState.COMPLETE:
                link.poll(0.02)
            assert link.telemetry.mission_state is MissionState.COMPLETE
            assert link.telemetry.flight_mode in ("AUTO.MISSION", "AUTO.LOITER", "AUTO.RTL")
        finally:
            link.close()
        with mock.lock:
            assert mock.autopilot("U1").sim.mission_complete
