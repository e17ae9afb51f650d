"""The mock autopilot over real UDP on 127.0.0.1, driven with pymavlink: signing, fuzzing, several
vehicles, parameters, tlog, the CLI."""

from __future__ import annotations

import os
import random
import struct
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"

import pytest  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402
from pymavlink.generator.mavcrc import x25crc  # noqa: E402
from waiting import until  # noqa: E402

from common.scenario import builtin_scenario  # noqa: E402
from common.types import Origin, Vehicle  # noqa: E402
from sitl_mock import cli  # noqa: E402
from sitl_mock.params import decode  # noqa: E402
from sitl_mock.server import (  # noqa: E402
    MockAutopilot,
    MockFleet,
    free_udp_block,
    free_udp_port,
    signing_key_from,
    tlog_frames,
)
from sitl_mock.vehicle import NAV_WAYPOINT, Mode, NavItem  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

ORIGIN = Origin(22.53, 113.93, 5.0)
KEY = signing_key_from("correct horse battery staple")


def quad(vid: str = "Q1") -> Vehicle:
    import math

    return Vehicle(
        id=vid,
        start_m=(0.0, 0.0, 20.0),
        start_heading_rad=0.0,
        speed_m_s=8.0,
        max_turn_rate_rad_s=math.radians(60),
        max_pitch_rate_rad_s=math.radians(30),
        pitch_min_rad=math.radians(-25),
        pitch_max_rad=math.radians(25),
        sensing_range_m=100,
        comm_range_m=800,
        safety_radius_m=10,
        swath_width_m=40,
        sensors=frozenset({"rgb"}),
        endurance_s=3000,
        kind="multirotor",
    )


@contextmanager
def client(port: int, sysid: int = 245, key: bytes | None = None) -> Iterator[Any]:
    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=190)
    if key is not None:
        c.setup_signing(key, sign_outgoing=True)
    try:
        yield c
    finally:
        c.close()


def wait(c: Any, pred: Callable[[Any], bool], timeout_s: float = 20.0) -> Any:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = c.recv_match(blocking=True, timeout=0.1)
        if m is not None and m.get_type() != "BAD_DATA" and pred(m):
            return m
    return None


def ack_for(c: Any, command: int, timeout_s: float = 20.0) -> Any:
    return wait(c, lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, timeout_s)


def test_a_signed_link_works_and_unsigned_or_wrongly_signed_commands_are_refused() -> None:
    port = free_udp_port()
    with (
        MockAutopilot(
            quad(), origin=ORIGIN, listen=f"udpin:127.0.0.1:{port}", speed_factor=10, signing_key=KEY
        ) as mock,
        client(port, key=KEY) as good,
    ):
        good.mav.heartbeat_send(6, 8, 0, 0, 0)
        hb = wait(good, lambda m: m.get_type() == "HEARTBEAT")
        assert hb is not None and hb.get_srcSystem() == 1
        assert hb.get_signed(), "the mock signs what it sends"
        with (
            client(port, sysid=246) as plain,
            client(port, sysid=247, key=signing_key_from("wrong")) as wrong,
        ):
            plain.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            wrong.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            assert until(lambda: mock.stats["signing_rejected"] >= 2)
            assert not mock.ap.sim.armed
        good.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = ack_for(good, 400)
        assert ack is not None and ack.result == 0 and ack.target_system == 245
        assert mock.ap.sim.armed


def test_without_a_key_unsigned_commands_are_accepted_and_unknown_ones_get_unsupported() -> None:
    port = free_udp_port()
    with (
        MockAutopilot(quad(), origin=ORIGIN, listen=f"udpin:127.0.0.1:{port}", speed_factor=10),
        client(port) as c,
    ):
        c.mav.heartbeat_send(6, 8, 0, 0, 0)
        c.mav.command_long_send(1, 1, 31000, 0, 0, 0, 0, 0, 0, 0, 0)
        ack = ack_for(c, 31000)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_UNSUPPORTED
        assert (ack.target_system, ack.target_component) == (245, 190)


def test_integer_parameters_travel_bytewise_as_px4_does() -> None:
    port = free_udp_port()
    with (
        MockAutopilot(quad(), origin=ORIGIN, listen=f"udpin:127.0.0.1:{port}", speed_factor=5) as mock,
        client(port) as c,
    ):
        wire = struct.unpack("<f", struct.pack("<i", 2))[0]
        c.mav.param_set_send(1, 1, b"NAV_DLL_ACT", wire, mavlink.MAV_PARAM_TYPE_INT32)
        pv = wait(c, lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "NAV_DLL_ACT")
        assert pv is not None and pv.param_type == mavlink.MAV_PARAM_TYPE_INT32
        assert decode(pv.param_value, pv.param_type) == 2.0
        assert mock.ap.params["NAV_DLL_ACT"] == 2
        c.mav.param_request_list_send(1, 1)
        seen: set[str] = set()
        end = time.monotonic() + 20
        while len(seen) < len(mock.ap.params) and time.monotonic() < end:
            m = wait(c, lambda m: m.get_type() == "PARAM_VALUE", 0.5)
            if m is not None:
                seen.add(m.param_id)
        assert seen == set(mock.ap.params.names())


def _frame(msgid: int, payload: bytes, seq: int = 0, sysid: int = 250) -> bytes:
    """A MAVLink 2 frame with a correct CRC around any payload (decodes to a message with junk fields)."""
    crc_extra = mavlink.mavlink_map[msgid].crc_extra
    hdr = struct.pack(
        "<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq & 0xFF, sysid, 190, msgid & 0xFFFF, msgid >> 16
    )
    crc = x25crc(hdr[1:] + payload)
    crc.accumulate(struct.pack("B", crc_extra))
    return hdr + payload + struct.pack("<H", crc.crc)


def test_fuzzing_with_random_bytes_and_malformed_mavlink_never_stops_it_flying_or_answering() -> None:
    port = free_udp_port()
    rng = random.Random(4)
    ids = sorted(mavlink.mavlink_map)
    with MockAutopilot(quad(), origin=ORIGIN, listen=f"udpin:127.0.0.1:{port}", speed_factor=10) as mock:
        with mock.lock:
            sim = mock.ap.sim
            sim.set_mission(
                [NavItem(NAV_WAYPOINT, (0.0, 400.0, 20.0)), NavItem(NAV_WAYPOINT, (400.0, 400.0, 20.0))]
            )
            sim.arm()
            sim.set_mode(Mode.MISSION)
        with client(port) as c:
            sock = c.port
            for sent in range(1, 1501):  # a count, not a wall-clock window: the same datagrams loaded or not
                kind = rng.randrange(4)
                if kind == 0:  # random bytes
                    data = rng.randbytes(rng.randrange(1, 300))
                elif kind == 1:  # a valid frame, truncated or with a flipped byte
                    good = _frame(0, bytes(9), rng.randrange(256))
                    data = (
                        good[: rng.randrange(1, len(good))]
                        if rng.random() < 0.5
                        else bytes(b ^ (0xFF if i == 12 else 0) for i, b in enumerate(good))
                    )
                else:  # well-framed messages of random kinds with random payloads (NaNs, huge numbers, ...)
                    msgid = rng.choice(ids)
                    n = rng.randrange(1, 255)
                    data = _frame(msgid, rng.randbytes(n), rng.randrange(256))
                sock.sendto(data, ("127.0.0.1", port))
                if sent % 20 == 0:
                    time.sleep(0.002)
            # a truncated frame must not swallow the next datagram's good frame
            sock.sendto(_frame(0, bytes(9))[:7], ("127.0.0.1", port))
            time.sleep(0.3)
            while c.recv_match(blocking=False) is not None:  # our receive buffer overflowed meanwhile
                pass
            c.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
            assert wait(c, lambda m: m.get_type() == "PARAM_VALUE") is not None
            p0 = mock.ap.sim.position_m
            assert until(lambda: mock.ap.sim.position_m != p0), "still flying"
        assert mock.stats["malformed"] > 0
        assert mock.stats["errors"] == 0, mock.last_error
        assert mock._thread is not None and mock._thread.is_alive()


def test_several_vehicles_on_their_own_ports_with_system_ids_in_scenario_order() -> None:
    scenario = builtin_scenario("paper-4x12")
    base = free_udp_block(len(scenario.vehicles))
    ports = [base + i for i in range(len(scenario.vehicles))]
    with MockFleet.from_scenario(scenario, listen="udpin:127.0.0.1", base_port=base, speed_factor=5) as fleet:
        assert [p for _, _, p in fleet.addresses()] == ports
        for i, port in enumerate(ports):
            with client(port) as c:
                c.mav.heartbeat_send(6, 8, 0, 0, 0)
                hb = wait(c, lambda m: m.get_type() == "HEARTBEAT")
                assert hb is not None and hb.get_srcSystem() == i + 1 and hb.autopilot == 12
                kind = scenario.vehicles[i].kind
                assert hb.type == (2 if kind == "multirotor" else 1)


def test_several_vehicles_share_one_port_and_answer_only_for_themselves() -> None:
    scenario = builtin_scenario("paper-4x12")
    port = free_udp_port()
    with (
        MockFleet.from_scenario(scenario, listen=f"udpin:127.0.0.1:{port}", speed_factor=5) as fleet,
        client(port) as c,
    ):
        c.mav.heartbeat_send(6, 8, 0, 0, 0)
        systems: set[int] = set()
        end = time.monotonic() + 20
        while len(systems) < 4 and time.monotonic() < end:
            m = wait(c, lambda m: m.get_type() == "HEARTBEAT", 0.5)
            if m is not None:
                systems.add(m.get_srcSystem())
        assert systems == {1, 2, 3, 4}
        c.mav.command_long_send(3, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = ack_for(c, 400)
        assert ack is not None and ack.get_srcSystem() == 3
        assert [ap.sim.armed for ap in fleet.autopilots] == [False, False, True, False]


def test_tlog_records_timestamped_frames_readable_back(tmp_path: Path) -> None:
    port = free_udp_port()
    path = tmp_path / "run.tlog"
    with (
        MockAutopilot(quad(), origin=ORIGIN, listen=f"udpin:127.0.0.1:{port}", speed_factor=10, tlog=path),
        client(port) as c,
    ):
        c.mav.heartbeat_send(6, 8, 0, 0, 0)
        heard = 0  # the mock writes what it sends: hear 30 frames, then read at least 20 back
        while heard < 30 and wait(c, lambda m: True) is not None:
            heard += 1
        assert heard == 30
    frames = tlog_frames(path)
    assert len(frames) > 20
    now = time.time()
    assert all(now - 60 < t <= now + 1 for t, _ in frames)
    parser = mavlink.MAVLink(None)
    kinds = {parser.parse_buffer(f)[0].get_type() for _, f in frames[:200]}
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT"} <= kinds
    log = mavutil.mavlink_connection(str(path))  # pymavlink's own tlog reader agrees
    assert log.recv_match(type="HEARTBEAT") is not None


def test_cli_runs_a_scenario_vehicle_for_a_while_and_rejects_bad_arguments(
    capsys: pytest.CaptureFixture[str],
) -> None:
    port = free_udp_port()
    got: list[Any] = []

    listener = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")  # bound before the mock sends

    def listen() -> None:
        try:
            got.append(listener.recv_match(type="HEARTBEAT", blocking=True, timeout=20))
        finally:
            listener.close()

    th = threading.Thread(target=listen)
    th.start()
    rc = cli.main(
        [
            "--scenario",
            "builtin:paper-4x12",
            "--vehicle",
            "U2",
            "--connect",
            f"udpout:127.0.0.1:{port}",
            "--speed",
            "5",
            "--duration",
            "1.5",
            "--param",
            "NAV_DLL_ACT=2",
        ]
    )
    th.join()
    assert rc == 0
    assert got and got[0] is not None and got[0].get_srcSystem() == 2  # U2 is the second vehicle
    assert cli.main(["--scenario", "builtin:paper-4x12", "--vehicle", "U9"]) == 2
    assert cli.main(["--scenario", "builtin:paper-4x12", "--all", "--param", "NOPE=1"]) == 2
    assert cli.main(["--scenario", "builtin:paper-4x12", "--all", "--connect", "ftp:127.0.0.1:5"]) == 2
    assert cli.main(["--scenario", "builtin:paper-4x12", "--all", "--listen", "serial:/dev/ttyNONE9"]) == 2
    err = capsys.readouterr().err
    assert "U9" in err and "NOPE" in err
    assert "unknown link type 'ftp'" in err and "serial:/dev/ttyNONE9:57600: cannot be opened" in err
