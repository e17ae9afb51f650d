"""The mock autopilot refuses hostile command and parameter values as PX4 does, bounds its camera
trigger loop, and lets a stale mission transfer go (protocol tests on a fake clock, one UDP test)."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from common.scenario import builtin_scenario  # noqa: E402
from sitl_mock.autopilot import Autopilot  # noqa: E402
from sitl_mock.mission_server import TRANSACTION_TIMEOUT_S, MissionServer, RawItem  # noqa: E402
from sitl_mock.params import SPEC_BY_NAME, decode  # noqa: E402
from sitl_mock.vehicle import MAX_CAMERA_TRIGGERS_PER_STEP  # noqa: E402

ACCEPTED, DENIED, UNSUPPORTED = (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED,
                                 mavlink.MAV_RESULT_UNSUPPORTED)
NAN = math.nan
GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def _rx(msg: Any, src: int = 255) -> Any:
    """``msg`` as the autopilot receives it: packed, then parsed back (float32 on the wire)."""
    GCS.srcSystem = src
    parser = mavlink.MAVLink(None)
    return parser.parse_char(bytes(msg.pack(GCS)))


def _ap() -> Autopilot:
    return Autopilot(builtin_scenario().vehicle("U1"), 1)  # a fixed wing: always moving once airborne


def _command(ap: Autopilot, cmd: int, *params: float) -> int:
    ps = [*params, *([0.0] * (7 - len(params)))]
    out = ap.handle(_rx(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *ps)), 0.0)
    acks = [m for m in out if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1
    return int(acks[0].result)


def _airborne(ap: Autopilot) -> None:
    assert _command(ap, 400, 1.0) == ACCEPTED
    assert _command(ap, 22, NAN, 0, 0, NAN, NAN, NAN, NAN) == ACCEPTED
    for _ in range(300):
        ap.sim.step(0.1)
        if ap.sim.airborne:
            break
    assert ap.sim.airborne


@pytest.mark.parametrize("distance_m", [1e-40, -5.0, 1e-30, 0.1, NAN, math.inf])
def test_a_tiny_negative_or_junk_trigger_distance_is_denied_and_changes_nothing(distance_m: float) -> None:
    ap = _ap()
    _airborne(ap)
    assert _command(ap, 206, 20.0) == ACCEPTED
    assert _command(ap, 206, distance_m) == DENIED
    assert ap.sim.camera_trigger_dist_m == 20.0
    assert _command(ap, 206, 0.0) == ACCEPTED  # 0 stops the trigger, as in PX4
    assert ap.sim.camera_trigger_dist_m == 0.0


def test_the_trigger_loop_is_bounded_in_one_step_whatever_the_distance() -> None:
    ap = _ap()
    _airborne(ap)
    ap.sim.camera_trigger_dist_m = 1e-40  # as if set past the check: the loop itself must be bounded
    n0 = len(ap.sim.camera_triggers)
    ap.sim.step(0.5)  # it used to spin here for ever (10^40 triggers a metre)
    assert 0 < len(ap.sim.camera_triggers) - n0 <= MAX_CAMERA_TRIGGERS_PER_STEP


@pytest.mark.parametrize(("cmd", "params"), [
    (400, (NAN,)), (400, (2.0,)), (400, (0.5,)),  # arm: 0 or 1 only
    (178, (0, NAN)), (178, (0, 1e9)), (178, (0, -7.0)),  # change speed
    (192, (5e3,)),  # reposition at 5 km/s
    (193, (NAN,)), (193, (3.0,)),  # pause / continue
    (176, (1.0, 4.0, 1e-40)),  # a denormal in any parameter
    (22, (0, 0, 0, 0, 0, 0, math.inf)),  # take off to infinity
    (22, (NAN, 0, 0, NAN, 91.0, 0.0, 50.0)),  # latitude out of range
    (511, (33.0, -5.0)),  # message interval below -1
    (224, (-3.0,)),  # mission current -3
])
def test_hostile_command_values_are_denied(cmd: int, params: tuple[float, ...]) -> None:
    ap = _ap()
    mode, armed = ap.sim.mode, ap.sim.armed
    assert _command(ap, cmd, *params) == DENIED
    assert (ap.sim.mode, ap.sim.armed) == (mode, armed)


def test_unknown_commands_stay_unsupported_whatever_their_values() -> None:
    assert _command(_ap(), 31337, 1e-40, NAN) == UNSUPPORTED


def test_a_sane_command_still_works_and_a_fast_stream_is_capped() -> None:
    ap = _ap()
    assert _command(ap, 400, 1.0) == ACCEPTED
    assert _command(ap, 511, 33.0, 1.0) == ACCEPTED  # GLOBAL_POSITION_INT every microsecond
    assert ap.rates_hz["GLOBAL_POSITION_INT"] <= 100.0


def _param_set(ap: Autopilot, name: str, value: float, ptype: int = 9) -> float:
    out = ap.handle(_rx(mavlink.MAVLink_param_set_message(1, 1, name.encode(), value, ptype)), 0.0)
    assert len(out) == 1 and out[0].get_type() == "PARAM_VALUE"
    pv = out[0]
    return decode(pv.param_value, pv.param_type)


@pytest.mark.parametrize(("name", "value"), [
    ("MIS_TAKEOFF_ALT", NAN), ("MIS_TAKEOFF_ALT", math.inf), ("MIS_TAKEOFF_ALT", 1e-40),
    ("MIS_TAKEOFF_ALT", -5.0), ("NAV_ACC_RAD", 1e30), ("BAT_LOW_THR", 3.0),
])
def test_param_set_out_of_range_answers_the_unchanged_value(name: str, value: float) -> None:
    ap = _ap()
    before = ap.params[name]
    assert _param_set(ap, name, value) == before
    assert ap.params[name] == before
    assert ap.counters.bad_params == 1


def test_param_set_of_an_integer_outside_its_range_is_refused_too() -> None:
    ap = _ap()
    from sitl_mock.params import encode

    assert _param_set(ap, "NAV_DLL_ACT", encode(9, True), 6) == 0.0
    assert _param_set(ap, "NAV_DLL_ACT", encode(2, True), 6) == 2.0
    assert SPEC_BY_NAME["NAV_DLL_ACT"].max == 3


class _Store:
    def __init__(self) -> None:
        self.it = [RawItem(0, 3, 16, 0, 1, 0, 0, 0, 0, 225300000, 1139300000, 50.0)]

    def items(self, t: int) -> list[RawItem]:
        return list(self.it) if t == 0 else []

    def install(self, t: int, items: list[RawItem]) -> int:
        return 0

    def clear(self, t: int) -> None:
        pass

    def set_current(self, seq: int) -> bool:
        return True

    def current(self) -> tuple[int, int, int, int]:
        return (0, 1, 0, 0)


def test_a_stale_download_times_out_and_another_gcs_is_served() -> None:
    ms = MissionServer(_Store(), timeout_s=1.0, retries=100)  # retries alone would keep it for 100 s
    assert ms.feed(_rx(mavlink.MAVLink_mission_request_list_message(1, 1, 0), src=200), 0.0)[0].get_type() \
        == "MISSION_COUNT"
    assert ms.feed(_rx(mavlink.MAVLink_mission_request_list_message(1, 1, 0), src=201), 1.0)[0].type \
        == mavlink.MAV_MISSION_DENIED
    t = 0.0
    while t < TRANSACTION_TIMEOUT_S + 0.5:
        t += 0.25
        ms.poll(t)
    assert ms.transfer is None
    out = ms.feed(_rx(mavlink.MAVLink_mission_request_list_message(1, 1, 0), src=201), t)
    assert out[0].get_type() == "MISSION_COUNT" and out[0].target_system == 201


def test_a_stale_upload_is_cancelled_after_the_transaction_timeout() -> None:
    ms = MissionServer(_Store(), timeout_s=1.0, retries=100)
    ms.feed(_rx(mavlink.MAVLink_mission_count_message(1, 1, 3, 0), src=200), 0.0)
    out: list[Any] = []
    t = 0.0
    while ms.transfer is not None and t < 30.0:
        t += 0.25
        out = ms.poll(t)
    assert t == pytest.approx(TRANSACTION_TIMEOUT_S, abs=0.3)
    assert out and out[-1].get_type() == "MISSION_ACK"
    assert out[-1].type == mavlink.MAV_MISSION_OPERATION_CANCELLED


def test_mission_items_with_hostile_values_are_refused() -> None:
    ms = MissionServer(_Store())
    ms.feed(_rx(mavlink.MAVLink_mission_count_message(1, 1, 1, 0), src=200), 0.0)
    item = mavlink.MAVLink_mission_item_int_message(1, 1, 0, 3, 16, 0, 1, 1e-40, 0, 0, 0, 225300000,
                                                    1139300000, 50.0, 0)
    out = ms.feed(_rx(item, src=200), 0.1)
    assert out[0].get_type() == "MISSION_ACK" and out[0].type != mavlink.MAV_MISSION_ACCEPTED


@pytest.mark.integration
def test_comap_sitl_keeps_beating_after_a_denormal_trigger_distance_and_exits_on_sigterm(
        tmp_path: Path) -> None:
    from sitl_mock.server import free_udp_port

    port = free_udp_port()
    proc = subprocess.Popen([sys.executable, "-m", "sitl_mock.cli", "--scenario", "builtin:paper-4x12",
                             "--vehicle", "U2", "--listen", f"udpin:127.0.0.1:{port}", "--speed-factor", "5"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    addr = ("127.0.0.1", port)
    parser = mavlink.MAVLink(None)

    def send(cmd: int, *ps: float) -> None:
        full = [*ps, *([0.0] * (7 - len(ps)))]
        sock.sendto(bytes(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *full).pack(GCS)), addr)

    def heartbeats(seconds: float) -> int:
        n, t0 = 0, time.monotonic()
        while time.monotonic() - t0 < seconds:
            try:
                data = sock.recv(65535)
            except TimeoutError:
                continue
            parser.buf, parser.buf_index = bytearray(), 0
            n += sum(1 for m in parser.parse_buffer(data) or [] if m.get_type() == "HEARTBEAT")
        return n

    try:
        t0 = time.monotonic()
        while heartbeats(0.5) == 0:
            send(512, 0.0)  # anything, so that the mock knows where we are
            assert time.monotonic() - t0 < 20.0, "comap-sitl did not start"
        send(400, 1.0)
        send(22, NAN, 0, 0, NAN, NAN, NAN, 40.0)
        heartbeats(3.0)  # airborne by now at 5x
        send(206, 1e-40, 0, 1.0)
        assert heartbeats(3.0) >= 2
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            _, err = proc.communicate(timeout=5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            pytest.fail("comap-sitl ignored SIGTERM")
        sock.close()
    assert proc.returncode == 0, err.decode()[-500:]
