"""Pacing the mock's accelerated clock by its companions (``sitl_mock.pacing``), and the companion's
side of it (``companion.autopilot_link.caught_up_s``, the TIMESYNC progress report).

At 40x a companion the machine starves for a tenth of a second misses 4 s of flight: its correction
reaches the autopilot after the conflict (seen live: a conflict found 5.9 s ahead, the correction's
upload 0.25 s wall = 10 s of flight, 14 m between two vehicles whose safety radius is 60 m). Caught
here: a mock clock that outruns a companion reporting slowly, a companion silent for good (killed)
that holds the fleet's clock for ever, a report that goes back in time, a Unix-time report read as
time since boot, an upload in flight that does not hold the companion's progress (the vehicle still
flies the old mission), or one stuck on a lossy link that holds it for ever."""

from __future__ import annotations

import math
import os
import socket
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from common.scenario import builtin_scenario  # noqa: E402
from companion.autopilot_link import MavlinkAutopilotLink, caught_up_s, extrapolated_s  # noqa: E402
from sitl_mock.autopilot import Autopilot  # noqa: E402
from sitl_mock.pacing import Pacer, report_seconds  # noqa: E402
from sitl_mock.server import MockFleet  # noqa: E402


def test_the_clock_waits_for_the_slowest_companion_heard() -> None:
    p = Pacer(lead_s=2.0, timeout_wall_s=1.5)
    assert p.bound(0.0) == math.inf  # nobody reports: the clock never waits
    p.report(1, 100.0, wall_s=10.0)
    p.report(2, 40.0, wall_s=10.2)  # U2's companion is behind
    assert p.bound(10.5) == pytest.approx(42.0)
    p.report(2, 99.0, wall_s=10.6)
    assert p.bound(10.7) == pytest.approx(101.0)
    p.report(2, 50.0, wall_s=10.8)  # a late datagram: its progress never goes back
    assert p.bound(10.9) == pytest.approx(101.0)


def test_a_companion_silent_past_the_timeout_no_longer_holds_the_clock() -> None:
    p = Pacer(lead_s=2.0, timeout_wall_s=1.5)
    p.report(1, 100.0, wall_s=10.0)
    p.report(4, 30.0, wall_s=10.0)  # then killed: it never reports again
    assert p.bound(11.0) == pytest.approx(32.0) and p.holding(11.0) == [1, 4]
    p.report(1, 130.0, wall_s=11.6)
    assert p.holding(11.7) == [1]  # the autopilot of the killed one flies on, as a real one does
    assert p.bound(11.7) == pytest.approx(132.0)
    assert p.bound(13.5) == math.inf  # the last one exited too


@pytest.mark.parametrize("lead, timeout", [(0.0, 1.0), (-1.0, 1.0), (math.nan, 1.0), (2.0, 0.0)])
def test_a_bad_pacing_setting_is_refused(lead: float, timeout: float) -> None:
    with pytest.raises(ValueError, match="pace"):
        Pacer(lead, timeout)


def test_a_report_reads_in_either_of_the_autopilots_time_bases() -> None:
    epoch = 1.766e9  # the mock's boot, Unix time
    assert report_seconds(int(12.5e9), epoch) == pytest.approx(12.5)  # --fleet-clock boot
    assert report_seconds(int((epoch + 12.5) * 1e9), epoch) == pytest.approx(12.5, abs=1e-3)  # unix
    assert report_seconds(0, epoch) is None  # no time (an ordinary TIMESYNC)
    assert report_seconds(int((epoch - 50.0) * 1e9), epoch) is None  # before this autopilot booted


def test_a_path_on_its_way_to_the_autopilot_holds_the_companions_progress() -> None:
    # stepped at 130 s; the correction commanded at 120 s is still uploading: the vehicle flies the old
    # mission, so the companion has caught up only with 120 s
    assert caught_up_s(130.0, 120.0, job_wall_s=5.0, wall_s=5.3) == 120.0
    assert caught_up_s(130.0, None, None, wall_s=5.3) == 130.0  # nothing in flight
    # an upload resent on a lossy link for longer than the hold: the fleet goes on without it
    assert caught_up_s(130.0, 120.0, job_wall_s=5.0, wall_s=5.0 + 3.5, hold_wall_s=3.0) == 130.0


def test_the_mock_answers_a_timesync_request_as_px4_does() -> None:
    ap = Autopilot(builtin_scenario().vehicle("U1"), 1)
    req = mavlink.MAVLink_timesync_message(0, 123_000_000_000)
    out = ap.handle(req, 0.0)
    assert len(out) == 1 and out[0].get_type() == "TIMESYNC"
    assert out[0].ts1 == 123_000_000_000 and out[0].tc1 == int(ap.sim.time_s * 1e9)
    assert ap.handle(mavlink.MAVLink_timesync_message(5, 7), 0.0) == []  # a reply is not answered


def _wait(cond: object, wall_s: float) -> bool:
    deadline = time.monotonic() + wall_s
    while time.monotonic() < deadline:
        if cond():  # type: ignore[operator]
            return True
        time.sleep(0.01)
    return bool(cond())  # type: ignore[operator]


@pytest.mark.integration
def test_a_mock_fleet_does_not_outrun_a_slow_companion_and_goes_on_once_it_is_gone() -> None:
    sc = builtin_scenario()
    mock = MockFleet.from_scenario(sc, ["U1"], listen="udpin:127.0.0.1:0", speed_factor=100.0,
                                   pace_lead_s=2.0)
    tx = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    addr = mock.endpoints_of("U1")[0]
    try:
        mock.start()
        assert _wait(lambda: mock.sim_time_s > 1.0, 30.0)
        t_report = mock.sim_time_s
        # a companion that has caught up with t_report and then is starved (reports, but no progress)
        for _ in range(40):
            sock.sendto(tx.timesync_encode(0, int(t_report * 1e9)).pack(tx), addr)
            time.sleep(0.02)
        assert mock.stats["pace_holds"] > 0
        assert mock.sim_time_s <= t_report + 2.0 + mock.dt_s + 1e-9  # at 100x it would be ~80 s on
        # the companion is gone (killed): after the timeout the autopilot flies on
        assert _wait(lambda: mock.sim_time_s > t_report + 10.0, 30.0)
    finally:
        sock.close()
        mock.stop()


def test_a_starved_companions_clock_does_not_jump_ahead_of_its_autopilot() -> None:
    # the autopilot said 100 s; the companion (40x) is starved 0.25 s of wall time before it reads its
    # socket again: unbounded, its first look at the clock would say 110 s with telemetry from ~100 s
    assert extrapolated_s(100.0, 5.0, 5.25, 40.0, cap_s=3.0) == pytest.approx(103.0)
    assert extrapolated_s(100.0, 5.0, 5.02, 40.0, cap_s=3.0) == pytest.approx(100.8)  # between samples
    assert extrapolated_s(100.0, 5.0, 4.9, 40.0) == 100.0  # a sample read after the wall clock looked


def test_the_links_clock_runs_on_from_the_autopilots_time_at_most_the_cap(
        monkeypatch: pytest.MonkeyPatch) -> None:
    sc = builtin_scenario()
    link = MavlinkAutopilotLink(None, sc.vehicle("U1"), sc.origin, target_system=1,  # type: ignore[arg-type]
                                speed_factor=40.0)
    wall = [10.0]
    monkeypatch.setattr(link, "_wall", lambda: wall[0])
    link._time_sample = (100.0, 10.0)
    wall[0] = 10.5  # half a wall second with no SYSTEM_TIME read: 20 s at 40x
    assert link.fleet_time() == pytest.approx(103.0)
    link._time_sample = (101.0, 10.5)  # the samples waiting in the socket: the clock holds, never back
    assert link.fleet_time() == pytest.approx(103.0)
    wall[0] = 10.6
    assert link.fleet_time() == pytest.approx(104.0)
