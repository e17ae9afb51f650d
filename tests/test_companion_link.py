"""MavlinkAutopilotLink against the mock autopilot over UDP loopback (20x): telemetry in the scenario's ENU
frame, FollowPath without stopping, offboard setpoints, RTL, loiter, garbage counted."""

from __future__ import annotations

import dataclasses
import math
import socket
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from common.agent_io import FollowPath, Hold, ReturnHome, Setpoint
from common.lines import Line
from common.mavproto import MavCmd, Msg
from common.mission import mission_from_lines, mission_waypoints_enu
from common.plan import VehiclePlan
from common.scenario import parse_scenario_yaml
from common.types import Scenario
from companion.autopilot_link import (
    MAV_COMP_ID_ONBOARD_COMPUTER,
    MavlinkAutopilotLink,
    densify_lines,
    first_seq_after_start,
    seq_at_position,
)
from experiments.runs import preplan
from mavlink_io.faultproxy import FaultProxy, Faults
from mavlink_io.link import UdpLink
from sitl_mock.server import MockFleet, free_udp_port
from sitl_mock.vehicle import Mode

pytestmark = pytest.mark.integration

ONE = """
version: 1
name: one
seed: 2
origin: {lat: 47.397742, lon: 8.545594, alt: 488}
region: {width: 2000, height: 1400}
vehicles:
  - {id: U1, airframe: fixed-wing-a, start: [350, 250, 120, 45]}
areas:
  - {id: A1, polygon: [[600, 500], [1000, 500], [1000, 800], [600, 800]], altitude: 120, sensors: [rgb]}
"""


@pytest.fixture(scope="module")
def world() -> tuple[Scenario, VehiclePlan]:
    sc = parse_scenario_yaml(ONE)
    plan, _ = preplan(sc, generations=5)
    return sc, plan.vehicles["U1"]


@pytest.fixture
def live(world: tuple[Scenario, VehiclePlan]) -> Iterator[tuple[MockFleet, MavlinkAutopilotLink]]:
    sc, _ = world
    port = free_udp_port()
    mock = MockFleet.from_scenario(sc, ["U1"], listen=f"udpin:127.0.0.1:{port}", speed_factor=20.0,
                                   record_track=True)
    mock.start()
    udp = UdpLink(f"udpout:127.0.0.1:{port}", system_id=1, component_id=MAV_COMP_ID_ONBOARD_COMPUTER)
    link = MavlinkAutopilotLink(udp, sc.vehicle("U1"), sc.origin, target_system=1, speed_factor=20.0,
                                time_source="boot")
    try:
        link.wait_heartbeat(10.0)
        yield mock, link
    finally:
        link.close()
        mock.stop()


def _pump(link: MavlinkAutopilotLink, cond: Callable[[], bool], timeout_s: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        link.poll(0.01)
        if cond():
            return True
    return cond()


def test_telemetry_is_in_the_scenario_frame_not_the_home_frame(
    live: tuple[MockFleet, MavlinkAutopilotLink],
) -> None:
    mock, link = live
    own = link.own_state(0.0)
    assert own is not None and not own.airborne
    truth = mock.autopilot("U1").sim.position_m
    assert math.dist(own.position_m, truth) < 0.05  # home is at (350, 250), not (0, 0)
    assert abs(own.heading_rad - math.radians(45)) < 1e-3


def test_fleet_time_follows_the_autopilot_clock(live: tuple[MockFleet, MavlinkAutopilotLink]) -> None:
    mock, link = live
    assert _pump(link, lambda: link.fleet_time() is not None)
    t = link.fleet_time()
    assert t is not None and abs(t - mock.sim_time_s) < 2.0
    assert link.fleet_time() >= t  # type: ignore[operator]


def test_the_companion_sets_the_stream_rates_it_needs(live: tuple[MockFleet, MavlinkAutopilotLink]) -> None:
    mock, link = live
    result = link.set_stream_rates({"GLOBAL_POSITION_INT": 4.0, "ATTITUDE": 0.0, "VFR_HUD": 1.0})
    assert {k: v.value for k, v in result.items()} == dict.fromkeys(("GLOBAL_POSITION_INT", "ATTITUDE",
                                                                    "VFR_HUD"), "accepted")
    counts: dict[str, int] = {}
    real = link.tracker.feed

    def count(msg: Msg, now: float) -> bool:
        counts[msg.name] = counts.get(msg.name, 0) + 1
        return real(msg, now)

    link.tracker.feed = count  # type: ignore[method-assign]
    t0 = mock.sim_time_s
    _pump(link, lambda: mock.sim_time_s - t0 >= 20.0, 5.0)
    span = mock.sim_time_s - t0
    assert 3.0 * span <= counts.get("GLOBAL_POSITION_INT", 0) <= 5.0 * span + 2  # 4 Hz, not the default 10
    assert counts.get("ATTITUDE", 0) <= 1  # off (one may have been on the way)
    assert counts.get("LOCAL_POSITION_NED", 0) >= 8.0 * span  # not asked: the autopilot's 10 Hz
    with pytest.raises(ValueError, match="unknown message"):
        link.set_stream_rates({"ATTITUDES": 1.0})


def test_start_then_a_new_path_is_flown_without_stopping(
    live: tuple[MockFleet, MavlinkAutopilotLink], world: tuple[Scenario, VehiclePlan],
) -> None:
    mock, link = live
    _, vp = world
    link.start(vp.lines)
    assert _pump(link, lambda: link.telemetry.flight_mode == "AUTO.MISSION")
    _pump(link, lambda: False, 1.0)
    ap = mock.autopilot("U1")
    # a new path from line 2 on: uploaded while flying, then the item after its first waypoint is current
    link.apply([FollowPath(vp.lines[2:], 1)])
    n_track = len(ap.sim.track or [])
    assert _pump(link, lambda: link.path_revision == 1)
    assert link.stats["uploads_ok"] == 1 and link.stats["set_current_ok"] == 1  # start() uploaded rev 0
    items = link.mission_items(vp.lines[2:])
    seq, nav = first_seq_after_start(items)
    with mock.lock:
        assert seq <= ap.sim.current_seq <= nav + 1
        assert len(ap.missions[0]) == len(items)
        speeds = [row[6] for row in (ap.sim.track or [])[n_track:]]
    assert speeds and min(speeds) > 0.5 * ap.sim.vehicle.speed_m_s  # it never stopped
    assert link.telemetry.flight_mode == "AUTO.MISSION"


def _target(ap: object) -> tuple[int, tuple[float, float, float] | None]:
    sim = ap.sim  # type: ignore[attr-defined]
    item = sim.mission[sim.current_seq] if sim.current_seq < len(sim.mission) else None
    return sim.current_seq, (item.position_m if item is not None and item.command == MavCmd.NAV_WAYPOINT
                             else None)


def test_a_path_laid_from_where_the_vehicle_was_resumes_where_it_is(
    live: tuple[MockFleet, MavlinkAutopilotLink], world: tuple[Scenario, VehiclePlan],
) -> None:
    """An upload takes a while (a slow radio, a busy companion) and the vehicle flies on meanwhile: the
    path's first line may be behind it when the upload is done. The vehicle keeps flying to the waypoint
    it was flying to; it does not turn back to the path's first waypoint (a loop, skipped lines)."""
    mock, link = live
    _, vp = world
    link.start(vp.lines)
    ap = mock.autopilot("U1")
    new_wps = mission_waypoints_enu(link.mission_items(vp.lines[1:]), link.origin)

    def deep_in_new_path() -> bool:  # flying to the new path's 4th waypoint or a later one
        with mock.lock:
            _, t = _target(ap)
        return t is not None and bool(np.any(np.linalg.norm(new_wps[3:-1] - np.array(t), axis=1) < 1.0))

    assert _pump(link, deep_in_new_path, 60.0)
    with mock.lock:
        _, before = _target(ap)
    link.apply([FollowPath(vp.lines[1:], 1)])  # laid while the vehicle was at the start of line 1
    assert _pump(link, lambda: link.path_revision == 1)
    with mock.lock:
        seq, after = _target(ap)
        wps = [it.position_m for it in ap.sim.mission if it.command == MavCmd.NAV_WAYPOINT]
    assert before is not None and after is not None
    j_before = int(np.argmin([math.dist(before, w) for w in wps]))
    j_after = int(np.argmin([math.dist(after, w) for w in wps]))
    assert math.dist(before, wps[j_before]) < 1.0  # the old target is on the new path
    # the same waypoint, or the next one (reached during the exchange, or a few metres short of it)
    assert j_before <= j_after <= j_before + 1, (before, after, j_before, j_after)
    assert link.telemetry.flight_mode == "AUTO.MISSION"


def test_a_vehicle_past_an_area_its_old_mission_did_not_hold_is_sent_back_to_it(
    live: tuple[MockFleet, MavlinkAutopilotLink], world: tuple[Scenario, VehiclePlan],
) -> None:
    """An area taken over in flight: the new path's lines of it were never in the autopilot's mission, so
    a vehicle that flew on past their start during the upload did not fly them; the link makes the first
    of them current (sent back) instead of the item where the vehicle is, as it does for an orbit."""
    mock, link = live
    _, vp = world
    link.start(vp.lines)
    ap = mock.autopilot("U1")
    # the same geometry as a new area: its lines are A2's, an area the mission held none of
    new_lines = [dataclasses.replace(ln, task="A2") if ln.kind == "mapping" else ln for ln in vp.lines]
    assert new_lines[0].kind != "mapping"  # the way in first, then the area's lines
    first = next(ln for ln in new_lines if ln.kind == "mapping")
    new_wps = mission_waypoints_enu(link.mission_items(vp.lines), link.origin)
    k_first = int(np.argmin(np.linalg.norm(new_wps - np.asarray(first.start_m), axis=1)))

    def past_first() -> bool:  # flying to a waypoint beyond the new area's first line
        with mock.lock:
            _, t = _target(ap)
        return t is not None and bool(np.any(np.linalg.norm(new_wps[k_first + 2:-1] - np.array(t), axis=1)
                                             < 1.0))

    assert _pump(link, past_first, 60.0)
    link.apply([FollowPath(new_lines, 1)])
    assert _pump(link, lambda: link.path_revision == 1)
    with mock.lock:
        _, after = _target(ap)
    assert after is not None
    j_after = int(np.argmin(np.linalg.norm(new_wps - np.asarray(after), axis=1)))
    assert j_after <= k_first, (j_after, k_first)  # back to the area's first line, not on from where it is
    assert link.telemetry.flight_mode == "AUTO.MISSION"


def test_a_short_path_uploaded_late_in_a_long_mission_is_flown_not_returned_from(
    live: tuple[MockFleet, MavlinkAutopilotLink], world: tuple[Scenario, VehiclePlan],
) -> None:
    """A new mission with fewer items than the old one's current index: the vehicle flies it (the old
    index, kept, would be the new mission's RTL item and send it home)."""
    mock, link = live
    _, vp = world
    link.start(vp.lines)
    ap = mock.autopilot("U1")
    short = link.mission_items(vp.lines[-1:])
    assert _pump(link, lambda: _target(ap)[0] >= len(short) + 2, 60.0)
    link.apply([FollowPath(vp.lines[-1:], 1)])
    assert _pump(link, lambda: link.path_revision == 1)
    _pump(link, lambda: False, 0.5)
    assert link.telemetry.flight_mode == "AUTO.MISSION"
    with mock.lock:
        assert ap.sim.mode.name == "MISSION" and not ap.sim.mission_complete
        assert len(ap.sim.mission) == len(short)


def test_setpoint_hold_and_return_home(
    live: tuple[MockFleet, MavlinkAutopilotLink], world: tuple[Scenario, VehiclePlan],
) -> None:
    mock, link = live
    _, vp = world
    link.start(vp.lines)
    target = (900.0, 300.0, 150.0)
    link.apply([Setpoint(target)])
    assert _pump(link, lambda: link.telemetry.flight_mode == "OFFBOARD")
    def near() -> bool:
        o = link.own_state(0.0)
        return o is not None and math.dist(o.position_m, target) < 150

    assert _pump(link, near, timeout_s=15.0)
    assert link.stats["setpoints_sent"] > 3
    link.apply([Hold("test")])
    assert _pump(link, lambda: link.telemetry.flight_mode == "AUTO.LOITER")
    link.apply([FollowPath(vp.lines[1:], 1)])  # after a hold, a new path resumes the mission
    assert _pump(link, lambda: link.telemetry.flight_mode == "AUTO.MISSION")
    link.apply([ReturnHome()])
    assert _pump(link, lambda: link.telemetry.flight_mode == "AUTO.RTL")


@pytest.mark.parametrize("started", [False, True], ids=["waiting", "uploading"])
def test_a_path_commanded_before_a_return_home_never_takes_the_vehicle_back_to_its_mission(
    world: tuple[Scenario, VehiclePlan], started: bool,
) -> None:
    """The agent's new path, then the operator's recall: the recall is the last word, whether the
    path's upload was still waiting or under way when the ReturnHome came (commands act in order).
    A 30 ms relay each way makes the upload take seconds, as on a loaded machine, so the return is in
    the telemetry long before the upload ends."""
    sc, vp = world
    port = free_udp_port()
    mock = MockFleet.from_scenario(sc, ["U1"], listen=f"udpin:127.0.0.1:{port}", speed_factor=20.0)
    proxy = FaultProxy()
    relay = proxy.add_udp("mavlink", ("127.0.0.1", port), Faults(delay_s=0.03))
    udp = UdpLink(f"udpout:127.0.0.1:{relay}", system_id=1, component_id=MAV_COMP_ID_ONBOARD_COMPUTER)
    link = MavlinkAutopilotLink(udp, sc.vehicle("U1"), sc.origin, target_system=1, speed_factor=20.0,
                                time_source="boot")
    with mock, proxy:
        try:
            link.wait_heartbeat(30.0)
            link.start(vp.lines)
            assert _pump(link, lambda: link.telemetry.flight_mode == "AUTO.MISSION")
            link.apply([FollowPath(vp.lines[2:], 1)])
            if started:
                assert _pump(link, lambda: link._upload is not None)
            link.apply([ReturnHome()])
            ap = mock.autopilot("U1")
            modes: list[Mode] = []  # the autopilot's modes as they change

            def settled() -> bool:
                with mock.lock:
                    if not modes or modes[-1] != ap.sim.mode:
                        modes.append(ap.sim.mode)
                return (link._pending is None and link._upload is None and link._set_current is None
                        and link._mode_cmd is None and link._mode_wanted is None)

            assert _pump(link, lambda: settled() and link.telemetry.flight_mode == "AUTO.RTL", 60.0), modes
            _pump(link, lambda: not settled(), 1.0)  # a moment on: nothing left to switch it back
            assert Mode.RTL in modes and Mode.MISSION not in modes[modes.index(Mode.RTL):], modes
            assert link.telemetry.flight_mode == "AUTO.RTL" and ap.sim.mode == Mode.RTL
            assert link.stats["paths_after_return"] == 1 and link.path_revision == (1 if started else 0)
            assert not link.paused  # the return was the companion's own: no operator override
        finally:
            link.close()


def test_garbage_on_the_link_is_counted_and_the_link_keeps_working(
    live: tuple[MockFleet, MavlinkAutopilotLink],
) -> None:
    _, link = live
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for payload in (b"\xfd\x09garbage", bytes(range(256)), b""):
            s.sendto(payload, link.link.local_address)
    before = link.stats["received"]
    assert _pump(link, lambda: link.stats["received"] > before + 10)
    assert link.link.malformed >= 1


def test_densified_curves_follow_the_path() -> None:
    theta = np.linspace(0.0, 2 * math.pi, 200)
    path = np.stack([100 * np.cos(theta), 100 * np.sin(theta), np.full_like(theta, 50.0)], axis=1)
    orbit = Line("maneuver", "K1", tuple(path[0]), tuple(path[-1]), math.pi / 2, math.pi / 2, path_m=path)
    straight = Line("mapping", "A1", (0.0, 0.0, 50.0), (300.0, 0.0, 50.0), 0.0, 0.0)
    pieces = densify_lines([straight, orbit], 80.0)
    assert pieces[0] is straight
    arcs = pieces[1:]
    assert len(arcs) == math.ceil(orbit.length_m / 80.0)
    ends = np.array([p.end_m for p in arcs])
    assert np.allclose(np.hypot(ends[:, 0], ends[:, 1]), 100.0, atol=0.2)  # every waypoint on the orbit
    assert all(p.kind == "maneuver" and p.task == "K1" for p in arcs)
    assert arcs[-1].end_m == orbit.end_m


def test_first_seq_after_start_skips_to_the_navigation_item() -> None:
    from common.mavproto import MissionItem

    items = [MissionItem(0, MavCmd.DO_CHANGE_SPEED), MissionItem(1, MavCmd.NAV_WAYPOINT),
             MissionItem(2, MavCmd.DO_SET_CAM_TRIGG_DIST), MissionItem(3, MavCmd.NAV_WAYPOINT),
             MissionItem(4, MavCmd.NAV_RETURN_TO_LAUNCH)]
    assert first_seq_after_start(items) == (2, 3)


def test_a_vehicle_in_a_turn_takes_up_the_line_it_turns_onto_not_a_nearer_one_further_on(
    world: tuple[Scenario, VehiclePlan],
) -> None:
    """Mapping lines 100 m apart, a fixed wing overshooting its turn onto the second: it is nearer to
    the third line, but the second is the one to fly (taking up the third leaves the second unflown)."""
    sc, _ = world
    v = sc.vehicle("U1")
    z = v.home_m[2] + 120.0
    corners = [(0.0, 0.0), (500.0, 0.0), (500.0, 100.0), (0.0, 100.0), (0.0, 200.0), (500.0, 200.0)]
    lines = []
    for i, (a, b) in enumerate(zip(corners[:-1], corners[1:], strict=True)):
        h = math.atan2(b[1] - a[1], b[0] - a[0])
        lines.append(Line("mapping" if i % 2 == 0 else "maneuver", "A1", (*a, z), (*b, z), h, h))
    items = mission_from_lines(lines, v, sc.origin)
    wps = mission_waypoints_enu(items, sc.origin, v.home_m[2])
    at = (450.0, 170.0, z)  # 70 m from the second line, 30 m from the third
    seq, nav = seq_at_position(items, sc.origin, v.home_m[2], at, on_leg_m=0.5 * v.turn_radius_m + 30.0)
    wp_items = [i for i, it in enumerate(items) if it.command == MavCmd.NAV_WAYPOINT]
    target = wps[wp_items.index(next(i for i in wp_items if i >= nav))]
    assert np.allclose(target[:2], (0.0, 100.0), atol=0.05)  # flying the second line, westwards
    seq, nav = seq_at_position(items, sc.origin, v.home_m[2], at)  # nearest leg only: the third line
    target = wps[wp_items.index(next(i for i in wp_items if i >= nav))]
    assert np.allclose(target[:2], (500.0, 200.0), atol=0.05)


def test_an_operator_rtl_on_the_autopilot_pauses_the_link_until_resume(
    live: tuple[MockFleet, MavlinkAutopilotLink], world: tuple[Scenario, VehiclePlan],
) -> None:
    mock, link = live
    _, vp = world
    link.start(vp.lines)
    assert _pump(link, lambda: link.telemetry.flight_mode == "AUTO.MISSION")
    _pump(link, lambda: False, 1.0)
    ap = mock.autopilot("U1")
    with mock.lock:
        mission_before = list(ap.missions[0])
        ap.sim.set_mode(Mode.RTL)  # the operator's switch, as from a ground station's mode menu
    assert _pump(link, lambda: link.paused, timeout_s=10.0), (link.telemetry.flight_mode, link.log[-5:])
    assert link.pop_override() == "AUTO.RTL"
    link.apply([FollowPath(vp.lines[2:], 1), Setpoint((900.0, 300.0, 150.0))])
    _pump(link, lambda: False, 2.0)
    assert link.telemetry.flight_mode == "AUTO.RTL"  # the companion did not take the vehicle back
    assert link.stats["uploads_ok"] == 0 and link.stats["setpoints_sent"] == 0
    with mock.lock:
        assert list(ap.missions[0]) == mission_before
    link.resume()
    link.apply([FollowPath(vp.lines[2:], 2)])
    assert _pump(link, lambda: link.telemetry.flight_mode == "AUTO.MISSION", timeout_s=15.0)
    assert link.stats["uploads_ok"] == 1 and not link.paused


def test_a_take_off_waits_on_the_ground_while_the_gate_says_the_site_is_busy(
    live: tuple[MockFleet, MavlinkAutopilotLink], world: tuple[Scenario, VehiclePlan],
) -> None:
    """``takeoff_gate`` (the companion's shared-site check): start() stays disarmed on the ground until
    it opens, and says it waited (``takeoff_held``, ``takeoff_hold_ms``)."""
    mock, link = live
    _, vp = world
    ap = mock.autopilot("U1")
    asked: list[bool] = []

    def gate() -> bool:
        busy = len(asked) < 20  # the site is busy for the first 20 looks
        if busy:
            with mock.lock:
                assert not ap.sim.armed and not ap.sim.airborne  # still on the ground meanwhile
        asked.append(busy)
        return not busy

    link.takeoff_gate = gate
    link.start(vp.lines)
    assert asked[:20] == [True] * 20 and asked[-1] is False
    assert link.stats["takeoff_held"] == 1 and link.stats["takeoff_hold_ms"] > 0
    assert _pump(link, lambda: link.telemetry.flight_mode == "AUTO.MISSION")
    assert [what for _, what, _ in link.log].count("takeoff_held") == 1
