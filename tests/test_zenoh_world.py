"""The mock's world: the in-process simulator's sensing rule, and its readings published over Zenoh."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common import keys
from common.messages import ObstacleReport, TaskAnnouncement
from common.scenario import parse_scenario_yaml
from mesh.zenoh_bus import ZenohBus, ZenohConfig, free_tcp_port
from sitl_mock.fleetsim import clearance_matrix
from sitl_mock.server import MockFleet, free_udp_port
from sitl_mock.world import WORLD_ID, World, detection_messages
from sitl_mock.world_zenoh import WorldPublisher

SC = parse_scenario_yaml("""
version: 1
name: w
seed: 1
region: {width: 2000, height: 1400}
vehicles:
  - {id: U1, airframe: fixed-wing-a, start: [100, 100, 120, 0]}
  - {id: U2, airframe: multirotor-a, start: [1500, 1000, 100, 0]}
areas:
  - {id: A1, polygon: [[600, 500], [1000, 500], [1000, 800], [600, 800]], altitude: 120, sensors: [rgb]}
key_targets:
  - {id: K1, position: [300, 100, 0], sensors: [rgb], survey_radius: 50, survey_time: 10}
  - {id: K2, position: [1500, 1150, 0], sensors: [multispectral], survey_radius: 50, survey_time: 10}
obstacles:
  - {id: O1, center: [100, 400, 0], radius: 40, height: 200}
""")


def test_world_senses_within_the_sensing_range_only_while_airborne() -> None:
    w = World(SC)
    pos = {"U1": (100.0, 100.0, 120.0), "U2": (1500.0, 1000.0, 100.0)}
    got = w.sense(pos, {"U1": True, "U2": True})
    assert [k.id for k in got["U1"].key_targets] == ["K1"]  # 233 m away, R^p 300
    assert [o.id for o in got["U1"].obstacles] == ["O1"]  # its surface is 260 m away
    assert [k.id for k in got["U2"].key_targets] == ["K2"]  # 180 m, R^p 200
    on_ground = w.sense(pos, {"U1": False, "U2": False})
    assert all(s.empty for s in on_ground.values())


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 2000), st.floats(0, 1400), st.floats(0, 300)), min_size=2, max_size=2))
def test_world_rule_is_the_simulators(points: list[tuple[float, float, float]]) -> None:
    w = World(SC)
    pos = {"U1": points[0], "U2": points[1]}
    got = w.sense(pos, {"U1": True, "U2": True})
    p = np.array(points)
    rp = np.array([SC.vehicle("U1").sensing_range_m, SC.vehicle("U2").sensing_range_m])
    kt = np.array([k.position_m for k in SC.key_targets])
    d = np.linalg.norm(p[:, None, :] - kt[None, :, :], axis=-1)
    c = clearance_matrix(p, list(SC.obstacles))
    for i, vid in enumerate(("U1", "U2")):
        want_kt = {SC.key_targets[j].id for j in np.flatnonzero(d[i] <= rp[i])}
        want_ob = {SC.obstacles[j].id for j in np.flatnonzero(c[i] <= rp[i])}
        assert {k.id for k in got[vid].key_targets} == want_kt
        assert {o.id for o in got[vid].obstacles} == want_ob


def test_detection_messages_come_from_the_world_on_the_vehicles_key() -> None:
    sensed = World(SC).sense({"U1": (100.0, 100.0, 120.0)}, {"U1": True})["U1"]
    msgs = detection_messages(sensed, "f", 12.5, 40)
    assert {k for k, _ in msgs} == {keys.vehicle_detections("f", "U1")}
    assert all(m.sender == WORLD_ID for _, m in msgs) and [m.seq for _, m in msgs] == [40, 41]
    ann = next(m for _, m in msgs if isinstance(m, TaskAnnouncement))
    assert ann.task.task_id == "K1" and ann.task.discovered_by == "U1" and ann.task.discovered_at_s == 12.5
    assert any(isinstance(m, ObstacleReport) and m.obstacle_id == "O1" for _, m in msgs)


@pytest.mark.integration
def test_world_publisher_sends_each_vehicle_what_it_senses_over_zenoh() -> None:
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    mock = MockFleet.from_scenario(SC, ["U1"], listen=f"udpin:127.0.0.1:{free_udp_port()}", speed_factor=20.0)
    bus = ZenohBus("world", fleet="f", config=ZenohConfig(listen=(ep,)), subscriptions=(), announce=False,
                   watch_liveliness=False)
    with mock, WorldPublisher(mock, SC, bus, fleet="f", period_s=0.5) as world, \
            ZenohBus("U1", fleet="f", config=ZenohConfig(connect=(ep,))) as u1:
        # on the ground: nothing sensed, nothing published
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and world.stats["cycles"] < 2:
            time.sleep(0.05)
        assert world.stats["cycles"] >= 2 and world.stats["published"] == 0
        with mock.lock:  # put the vehicle in the air next to K1
            sim = mock.autopilot("U1").sim
            sim.arm(force=True)
            sim.takeoff(100.0)
        got: list[object] = []
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and not any(isinstance(m, TaskAnnouncement) for m in got):
            got.extend(m for k, m in u1.drain_keyed() if k == keys.vehicle_detections("f", "U1"))
            time.sleep(0.05)
        ann = [m for m in got if isinstance(m, TaskAnnouncement)]
        assert ann and ann[0].sender == WORLD_ID and ann[0].task.task_id == "K1"
        assert world.first_seen["K1"][0][1] == "U1" and world.first_seen["K2"] == []
