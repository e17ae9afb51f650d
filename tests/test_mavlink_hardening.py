"""The MAVLink link trusts only its own autopilot and its own key: the signing timestamp rule (a captured
signed ARM replayed from a new port 70 s later is refused), telemetry only to signed peers, the
companion's lock on its autopilot's system, component and address (spoofed positions from another
local port do not move it), and one key-file format across the commands."""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"

import pytest  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402
from waiting import until  # noqa: E402

from common.frames import enu_to_geodetic  # noqa: E402
from common.scenario import parse_scenario_yaml  # noqa: E402
from companion import cli as companion_cli  # noqa: E402
from companion.autopilot_link import MAV_COMP_ID_ONBOARD_COMPUTER, MavlinkAutopilotLink  # noqa: E402
from mavlink_io.link import Link  # noqa: E402
from mavlink_io.signing import (  # noqa: E402
    SigningGuard,
    SigningKeyError,
    read_signing_key,
    signing_timestamp,
)
from sitl_mock import cli as sitl_cli  # noqa: E402
from sitl_mock.server import MockFleet, free_udp_port  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

KEY = bytes(range(32))
ONE = """
version: 1
name: one
seed: 2
origin: {lat: 47.397742, lon: 8.545594, alt: 488}
region: {width: 2000, height: 1400}
vehicles:
  - {id: U1, airframe: multirotor-a, start: [350, 250, 30, 45]}
areas:
  - {id: A1, polygon: [[600, 500], [1000, 500], [1000, 800], [600, 800]], altitude: 40, sensors: [rgb]}
"""
SC = parse_scenario_yaml(ONE)


class FakeClock:
    """Unix seconds that a test moves forward (the receivers' signing clock)."""

    def __init__(self) -> None:
        self.offset_s = 0.0

    def __call__(self) -> float:
        return time.time() + self.offset_s


def signer(key: bytes, sysid: int = 245, compid: int = 190, clock_s: float | None = None) -> Any:
    """A pymavlink encoder that signs as a ground station does (its clock: now, or ``clock_s``)."""
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = 0
    mav.signing.timestamp = signing_timestamp(clock_s)
    return mav


def arm_frame(mav: Any, arm: bool = True) -> bytes:
    msg = mav.command_long_encode(1, 1, 400, 0, 1.0 if arm else 0.0, 0, 0, 0, 0, 0, 0)
    return bytes(msg.pack(mav))


@contextmanager
def mock_on(port: int, key: bytes | None = KEY,
            clock: Callable[[], float] = time.time) -> Iterator[MockFleet]:
    fleet = MockFleet.from_scenario(SC, ["U1"], listen=f"udpin:127.0.0.1:{port}", speed_factor=10.0,
                                    signing_key=key, signing_clock=clock)
    fleet.start()
    try:
        yield fleet
    finally:
        fleet.stop()


@contextmanager
def udp() -> Iterator[socket.socket]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.05)
    try:
        yield s
    finally:
        s.close()


def received(s: socket.socket, seconds: float, key: bytes | None = None,
             until_type: str | None = None) -> list[Any]:
    """Messages decoded from what arrives at ``s`` within ``seconds`` (or until one of ``until_type``)."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    if key is not None:
        parser.signing.secret_key = key
    out: list[Any] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            data = s.recv(65535)
        except (TimeoutError, BlockingIOError):
            continue
        out += [m for m in (parser.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
        if until_type is not None and any(m.get_type() == until_type for m in out):
            break
    return out


# ------------------------------------------------------------------------------------------------ the rule


def _frame(mav: Any) -> bytes:
    return bytes(mav.heartbeat_encode(6, 8, 0, 0, 0, 3).pack(mav))


def test_the_guard_refuses_replays_stale_frames_and_forgeries_that_would_push_a_stream_ahead() -> None:
    clock = FakeClock()
    guard = SigningGuard(KEY, clock=clock)
    gcs = signer(KEY)
    first, second = _frame(gcs), _frame(gcs)
    assert guard.check(first, 245, 190) and guard.check(second, 245, 190)
    assert not guard.check(first, 245, 190) and guard.stats["replay"] == 1  # not newer than the stream's last
    # a forged frame (wrong key) with a timestamp an hour ahead does not move the stream
    forger = signer(bytes(32), clock_s=time.time() + 3600)
    assert not guard.check(_frame(forger), 245, 190) and guard.stats["bad_signature"] == 1
    assert guard.check(_frame(gcs), 245, 190)
    # another stream (another component) recorded 70 s ago: stale; 30 s ago: still inside the window
    assert not guard.check(_frame(signer(KEY, compid=191, clock_s=time.time() - 70)), 245, 191)
    assert guard.stats["stale"] == 1
    assert guard.check(_frame(signer(KEY, compid=192, clock_s=time.time() - 30)), 245, 192)
    # the reference is the newest accepted timestamp too, not only the receiver's clock
    ahead = signer(KEY, sysid=7, clock_s=time.time() + 120)
    assert guard.check(_frame(ahead), 7, 190)
    assert not guard.check(_frame(signer(KEY, sysid=8)), 8, 190)  # now 120 s behind the newest


def test_a_captured_signed_arm_replayed_from_a_new_port_70_s_later_is_refused() -> None:
    port, clock = free_udp_port(), FakeClock()
    gcs = signer(KEY)
    with mock_on(port, clock=clock) as fleet, udp() as ground, udp() as attacker:
        captured = arm_frame(gcs)
        ground.sendto(captured, ("127.0.0.1", port))
        assert until(lambda: fleet.autopilot("U1").sim.armed), "the genuine signed ARM is taken"
        ground.sendto(arm_frame(gcs, arm=False), ("127.0.0.1", port))
        assert until(lambda: not fleet.autopilot("U1").sim.armed)
        clock.offset_s = 70.0
        attacker.sendto(captured, ("127.0.0.1", port))  # the recording, from another source port
        assert until(lambda: fleet.stats["signing_replay"] >= 1)
        time.sleep(0.3)
        assert not fleet.autopilot("U1").sim.armed
        assert fleet.stats["signing_rejected"] >= 1
        assert not [m for m in received(attacker, 0.5) if m.get_type() == "COMMAND_ACK"]


def test_a_recording_played_to_an_autopilot_that_never_heard_its_stream_is_refused_after_60_s() -> None:
    recorded = arm_frame(signer(KEY))  # captured elsewhere, never sent to these autopilots
    for offset_s, refused in ((70.0, True), (30.0, False)):
        port, clock = free_udp_port(), FakeClock()
        clock.offset_s = offset_s
        with mock_on(port, clock=clock) as fleet, udp() as attacker:
            attacker.sendto(recorded, ("127.0.0.1", port))
            if refused:
                assert until(lambda f=fleet: f.stats["signing_stale"] >= 1)  # type: ignore[misc]
                time.sleep(0.3)
                assert not fleet.autopilot("U1").sim.armed
            else:  # inside the 60 s window a never-seen stream is accepted (the rule's limit)
                assert until(lambda f=fleet: f.autopilot("U1").sim.armed)  # type: ignore[misc]


def test_telemetry_goes_only_to_peers_that_sign_when_signing_is_on() -> None:
    port = free_udp_port()
    with mock_on(port) as fleet, udp() as plain, udp() as signed:
        gcs = signer(KEY, sysid=246)
        for _ in range(3):
            plain.sendto(bytes(mavlink.MAVLink(None, 247, 190).heartbeat_encode(6, 8, 0, 0, 0, 3)
                               .pack(mavlink.MAVLink(None, 247, 190))), ("127.0.0.1", port))
            signed.sendto(_frame(gcs), ("127.0.0.1", port))
            time.sleep(0.1)
        got_signed = received(signed, 30.0, key=KEY, until_type="GLOBAL_POSITION_INT")
        got_plain = received(plain, 0.5)
        assert any(m.get_type() == "GLOBAL_POSITION_INT" for m in got_signed)
        assert got_plain == []
        assert fleet.stats["signing_unsigned"] >= 3
    port = free_udp_port()
    with mock_on(port, key=None), udp() as plain:  # without a key everyone who talks gets telemetry
        plain.sendto(bytes(mavlink.MAVLink(None, 247, 190).heartbeat_encode(6, 8, 0, 0, 0, 3)
                           .pack(mavlink.MAVLink(None, 247, 190))), ("127.0.0.1", port))
        got = received(plain, 30.0, until_type="GLOBAL_POSITION_INT")
        assert any(m.get_type() == "GLOBAL_POSITION_INT" for m in got)


# ------------------------------------------------------------------------------------------------ the lock


def _spoofed_position(sysid: int, lat: float, lon: float, alt_m: float) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    hb = mav.heartbeat_encode(2, 12, 129, 4 << 16 | 4 << 24, 4, 3).pack(mav)
    pos = mav.global_position_int_encode(1000, int(lat * 1e7), int(lon * 1e7), int(alt_m * 1e3),
                                         int(30e3), 0, 0, 0, 0).pack(mav)
    return bytes(hb) + bytes(pos)


@pytest.mark.parametrize("signed", [False, True])
def test_spoofed_positions_from_another_local_port_do_not_move_the_companion(signed: bool) -> None:
    port = free_udp_port()
    key = KEY if signed else None
    with mock_on(port, key=key):
        udp_link = Link(f"udpout:127.0.0.1:{port}", system_id=1, component_id=MAV_COMP_ID_ONBOARD_COMPUTER,
                        lock_system=1, signing_key=key)
        link = MavlinkAutopilotLink(udp_link, SC.vehicle("U1"), SC.origin, target_system=1, speed_factor=10.0,
                                    time_source="boot")
        try:
            link.wait_heartbeat(10.0)
            assert until(lambda: (link.poll(0.01), link.position_enu())[1] is not None)
            true_pos = link.position_enu()
            assert true_pos is not None
            far = enu_to_geodetic(true_pos[0] + 1000.0, true_pos[1], true_pos[2], SC.origin)
            with udp() as attacker:
                end = time.monotonic() + 1.5
                while time.monotonic() < end:
                    for sysid in (1, 9):  # as the autopilot, and as another system
                        attacker.sendto(_spoofed_position(sysid, *far), udp_link.local_address)
                    link.poll(0.02)
                    pos = link.position_enu()
                    assert pos is not None and abs(pos[0] - true_pos[0]) < 100.0, pos
            st = udp_link.stats
            if signed:  # unsigned frames do not even reach the lock
                assert udp_link.refused["unsigned"] > 10
            else:
                assert st["refused_foreign_address"] > 10 and st["refused_foreign_system"] > 10
            assert st["locks"] == 1
        finally:
            link.close()


def test_nothing_of_the_system_is_taken_before_its_autopilot_heartbeat() -> None:
    with Link("udpin:127.0.0.1:0", lock_system=1) as link, udp() as s:
        assert link.lock is not None
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)  # a companion, not an autopilot
        s.sendto(bytes(mav.heartbeat_encode(18, 8, 0, 0, 4, 3).pack(mav)), link.local_address)
        s.sendto(_spoofed_position(1, 47.0, 8.0, 500.0)[-(12 + 28):], link.local_address)  # a position alone
        got: list[Any] = []
        assert until(lambda: bool(got.extend(link.receive(0.02))) or link.refused["before_lock"] >= 2)
        assert got == [] and not link.lock.locked
        s.sendto(_spoofed_position(1, 47.0, 8.0, 500.0), link.local_address)  # autopilot heartbeat + position
        assert until(lambda: bool(got.extend(link.receive(0.02))) or len(got) >= 2)
        assert [m.name for m in got] == ["HEARTBEAT", "GLOBAL_POSITION_INT"] and link.lock.locked


# ------------------------------------------------------------------------------------------------ key files


def test_one_key_file_format_across_the_commands(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = tmp_path / "mavlink.key"
    good.write_text(KEY.hex() + "\n")
    assert read_signing_key(good) == KEY
    for name, content in (("short.key", "abcd"), ("raw.key", None), ("pass.key", "correct horse")):
        p = tmp_path / name
        if content is None:
            p.write_bytes(bytes(range(200, 232)))
        else:
            p.write_text(content)
        with pytest.raises(SigningKeyError, match="64 hexadecimal digits"):
            read_signing_key(p)
    missing = tmp_path / "nope.key"
    assert sitl_cli.main(["--scenario", "builtin:paper-4x12", "--all", "--signing-key", str(missing),
                          "--duration", "0.1"]) == 2
    assert "--signing-key" in capsys.readouterr().err
    assert companion_cli.main(["--scenario", "builtin:paper-4x12", "--vehicle", "U1", "--insecure",
                               "--signing-key", str(tmp_path / "short.key")]) == 2
    err = capsys.readouterr().err
    assert "--signing-key" in err and "64 hexadecimal digits" in err and "Traceback" not in err
