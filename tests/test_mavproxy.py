"""MAVProxy drives the mock autopilot (``comap-sitl``) end to end, as an operator would at a terminal.

``mavproxy.py`` runs as a subprocess with its commands on stdin: it fetches the parameters (the mock
NAKs MAVLink FTP at once, so MAVProxy falls back to the parameter protocol without waiting out its
FTP timeouts), ``wp load``s the file ``comap-gcs export`` wrote, ``wp list`` reads it back (and ``wp
save`` writes what it read, compared with the export), then ``arm throttle`` and AUTO.MISSION; the
mission is flown to its final return, which lands the vehicle at home. From the mock's own tlog: once
at the take-off altitude the vehicle never descends below it before the final return.

MAVProxy 1.8.75's ``mode MISSION`` cannot switch a PX4 autopilot (it hands pymavlink's PX4 mode tuple
to ``set_mode``, which packs it as a float and fails: "required argument is not a float"), so the
mode goes out as MAVProxy's raw ``long DO_SET_MODE 29 4 4`` (PX4 base flags, main mode AUTO, sub mode
MISSION), what ``mode MISSION`` would send.
"""

from __future__ import annotations

import json
import os
import queue
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil, mavwp  # noqa: E402
from test_export import _small_plan  # noqa: E402

from gcs.cli import main as gcs_main  # noqa: E402
from sitl_mock.params import SPECS  # noqa: E402
from sitl_mock.server import free_udp_port  # noqa: E402

pytest.importorskip("MAVProxy")
pytestmark = pytest.mark.integration

MAVPROXY = Path(sys.executable).parent / "mavproxy.py"
MODULES = "mode,wp,param,arm,cmdlong,misc,ftp,link,signing,log,output,battery"
PX4_SET_MISSION = "long DO_SET_MODE 29 4 4"
SPEED = 20.0


def _small_plan_file(tmp_path: Path) -> Path:
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(_small_plan()))
    return path


class MavProxy:
    """``mavproxy.py`` with a pipe for commands and a thread reading what it prints."""

    def __init__(self, master: str, cwd: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), f"--master={master}", "--no-state",
             f"--default-modules={MODULES}"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=cwd)
        self.lines: queue.Queue[tuple[float, str]] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put((time.monotonic(), line.rstrip()))

    def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout_s: float) -> tuple[float, re.Match[str]]:
        """Wall time and match of the first line (from now on) that matches ``pattern``."""
        deadline = time.monotonic() + timeout_s
        rx = re.compile(pattern)
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"MAVProxy never printed /{pattern}/; last lines:\n" +
                                     "\n".join(self.seen[-25:]))
            try:
                t, line = self.lines.get(timeout=left)
            except queue.Empty:
                continue
            self.seen.append(line)
            m = rx.search(line)
            if m is not None:
                return t, m

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.send("exit")
                self.proc.wait(3)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def _same_items(a: Path, b: Path) -> None:
    la, lb = mavwp.MAVWPLoader(), mavwp.MAVWPLoader()
    la.load(str(a))
    lb.load(str(b))
    assert la.count() == lb.count() > 0
    for i in range(la.count()):
        wa, wb = la.wp(i), lb.wp(i)
        assert (wa.command, wa.frame) == (wb.command, wb.frame), f"item {i}"
        # MAVProxy uploads float MISSION_ITEMs: degrees in float32, ~2e-6 deg (0.2 m) at these latitudes
        assert wa.x == pytest.approx(wb.x, abs=4e-6) and wa.y == pytest.approx(wb.y, abs=4e-6), f"item {i}"
        assert wa.z == pytest.approx(wb.z, abs=1e-3), f"item {i}"


def _flight_from_tlog(tlog: Path) -> list[tuple[int, float, int]]:
    """(current mission item, metres above home, landed state) per position the mock sent."""
    mlog = mavutil.mavlink_connection(str(tlog))
    seq, landed = 0, 0
    out: list[tuple[int, float, int]] = []
    while True:
        m = mlog.recv_match(type=["GLOBAL_POSITION_INT", "MISSION_CURRENT", "EXTENDED_SYS_STATE"])
        if m is None:
            return out
        if m.get_srcSystem() != 1:
            continue
        if m.get_type() == "MISSION_CURRENT":
            seq = m.seq
        elif m.get_type() == "EXTENDED_SYS_STATE":
            landed = m.landed_state
        else:
            out.append((seq, m.relative_alt / 1e3, landed))


def _ftp_frames(tlog: Path) -> tuple[list[bytes], list[bytes]]:
    """The MAVLink FTP payloads in the mock's tlog: (the ground station's requests, the mock's replies)."""
    mlog = mavutil.mavlink_connection(str(tlog))
    asked: list[bytes] = []
    answered: list[bytes] = []
    while (m := mlog.recv_match(type="FILE_TRANSFER_PROTOCOL")) is not None:
        (answered if m.get_srcSystem() == 1 else asked).append(bytes(m.payload))
    return asked, answered


Session = tuple["MavProxy", Path, Callable[[], None]]


@pytest.fixture()
def session(tmp_path: Path) -> Iterator[Session]:
    if not MAVPROXY.exists():
        pytest.skip("mavproxy.py is not installed beside this Python")
    port = free_udp_port()
    tlog = tmp_path / "sitl.tlog"
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl_mock.cli", "--scenario", "builtin:paper-4x12", "--vehicle", "U1",
         "--connect", f"udpout:127.0.0.1:{port}", "--speed-factor", str(SPEED), "--tlog", str(tlog)],
        stderr=subprocess.PIPE, text=True)
    mp = MavProxy(f"udpin:127.0.0.1:{port}", tmp_path)

    def stop_sitl() -> None:  # SIGTERM: the mock closes its tlog, so all of it can be read
        if sitl.poll() is None:
            sitl.terminate()
        sitl.wait(10)

    try:
        yield mp, tlog, stop_sitl
    finally:
        mp.close()
        stop_sitl()


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mavproxy_fetches_parameters_at_once_and_round_trips_the_export(
        session: Session, tmp_path: Path, autopilot: str) -> None:
    mp, tlog, stop_sitl = session
    out = tmp_path / autopilot
    assert gcs_main(["export", str(_small_plan_file(tmp_path)), "--format", "wpl", "--autopilot", autopilot,
                     "-o", str(out)]) == 0
    exported = out / "U1.waypoints"
    mp.expect(r"Detected vehicle 1:1", 60)
    _, m = mp.expect(r"Received (\d+) parameters$", 60)  # by the parameter protocol, not "(ftp)"
    assert int(m.group(1)) == len(SPECS)
    mp.send(f"wp load {exported}")
    mp.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 60)
    mp.send("wp list")
    _, m = mp.expect(r"Requesting (\d+) waypoints", 60)
    n = len([ln for ln in exported.read_text().splitlines()[1:] if ln.strip()])
    assert int(m.group(1)) == n  # every line of the file, line 0 (ardupilot: home) included
    saved = tmp_path / "listed.waypoints"
    for _ in range(n):  # `wp list` downloads in the background, then prints every item it read
        mp.expect(r" p1=\S+ p2=\S+ p3=\S+ p4=\S+ cur=\d+ auto=\d+$", 60)
    mp.send(f"wp save {saved}")
    mp.expect(rf"Saved {n} waypoints", 60)
    _same_items(saved, exported)
    # FTP NAKed at once: every request MAVProxy sent was answered and none was sent again (a request
    # left unanswered is resent until MAVProxy's FTP timeouts run out, ~12 s before the parameters)
    stop_sitl()
    asked, answered = _ftp_frames(tlog)
    assert asked and len(answered) == len(asked), (len(asked), len(answered))
    assert len(set(asked)) == len(asked), "MAVProxy resent an FTP request: the mock did not answer it"


def test_mavproxy_flies_the_px4_export_and_never_descends_below_takeoff(
        session: Session, tmp_path: Path) -> None:
    """The mock is PX4-flavoured: the px4 export is the one it flies (an ArduPilot file's line 0 is
    home, which only ArduPilot overwrites with its home)."""
    mp, tlog, stop_sitl = session
    out = tmp_path / "px4"
    assert gcs_main(["export", str(_small_plan_file(tmp_path)), "--format", "wpl", "--autopilot", "px4",
                     "-o", str(out)]) == 0
    loader = mavwp.MAVWPLoader()
    loader.load(str(out / "U1.waypoints"))
    last = loader.count() - 1
    takeoff_m = loader.wp(0).z
    assert loader.wp(0).command == mavutil.mavlink.MAV_CMD_NAV_TAKEOFF
    assert loader.wp(last).command == mavutil.mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
    mp.expect(r"Received \d+ parameters", 60)
    mp.send(f"wp load {out / 'U1.waypoints'}")
    mp.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 60)
    mp.send("arm throttle")
    mp.expect(r"ARMED", 60)
    mp.send(PX4_SET_MISSION)
    mp.expect(r"Mode MISSION", 60)
    mp.expect(r"Mode RTL", 600 / SPEED)  # the final return item switches to Return, as PX4
    mp.expect(r"DISARMED", 600 / SPEED)  # landed at home
    stop_sitl()
    flight = _flight_from_tlog(tlog)
    assert flight, "no position in the mock's tlog"
    climbed = next(i for i, (_, z, _) in enumerate(flight) if z >= takeoff_m - 0.5)
    before_return = [z for seq, z, _ in flight[climbed:] if seq < last]
    assert len(before_return) > 50
    assert min(before_return) >= takeoff_m - 1.0, \
        f"descended to {min(before_return):.1f} m above home before the return (take-off {takeoff_m} m)"
    assert max(seq for seq, _, _ in flight) == last  # flown to its final return
    assert flight[-1][1] < 1.0 and flight[-1][2] == mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND
