"""ZenohBus over real Zenoh sessions on 127.0.0.1 (peer mode, multicast scouting off, sessions closed)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import msgspec
import pytest
from waiting import until

from common import keys
from common.messages import SCHEMA_VERSION, Command, PrePlan, VehicleState
from mesh.bus import Bus
from mesh.zenoh_bus import ZenohBus, ZenohConfig, ZenohConfigError, free_tcp_port, full_mesh

pytestmark = pytest.mark.integration
FLEET = "t"
ROOT = Path(__file__).resolve().parents[1]


def _state(sender: str, seq: int, x: float = 1.0) -> VehicleState:
    return VehicleState(sender, seq, float(seq), float(seq), (x, 2.0, 3.0), (0.0, 0.0, 0.0), 0.5, 0.0)


@pytest.fixture
def pair() -> Iterator[tuple[ZenohBus, ZenohBus]]:
    ca, cb = full_mesh([free_tcp_port(), free_tcp_port()])
    a = ZenohBus("U1", fleet=FLEET, config=ca)
    try:
        b = ZenohBus("U2", fleet=FLEET, config=cb)
    except Exception:
        a.close()
        raise
    try:
        assert until(lambda: {"U1", "U2"} <= a.alive() and {"U1", "U2"} <= b.alive())
        yield a, b
    finally:
        b.close()
        a.close()


def test_zenoh_bus_is_a_bus() -> None:
    cfg = ZenohConfig(listen=(f"tcp/127.0.0.1:{free_tcp_port()}",))
    with ZenohBus("G", fleet=FLEET, config=cfg) as bus:
        assert isinstance(bus, Bus)
    assert bus.closed


def test_round_trip_between_two_sessions_keeps_key_and_value(pair: tuple[ZenohBus, ZenohBus]) -> None:
    a, b = pair
    got: list[tuple[str, object]] = []
    sent = _state("U1", 7, x=12.5)
    key = keys.key_for(FLEET, sent)
    assert until(lambda: bool(got), poke=lambda: (a.publish(key, sent), got.extend(b.drain_keyed())),
                 every_s=0.05)
    assert got[0] == (key, sent)
    # a sender does not hear itself (like MemoryBus)
    assert a.drain() == []


def test_malformed_payloads_are_counted_and_dropped(pair: tuple[ZenohBus, ZenohBus]) -> None:
    a, b = pair
    key = keys.vehicle_state(FLEET, "U1")
    good = _state("U1", 1)
    received: list[object] = []

    def poke() -> None:
        a.publish_raw(key, b"\xff\xfe not json")
        a.publish_raw(key, msgspec.msgpack.encode([SCHEMA_VERSION, [99, "U1", 1, 0.0]]))  # no such tag
        a.publish(key, good)
        received.extend(b.drain())

    assert until(lambda: bool(received), poke=poke, every_s=0.05)
    time.sleep(0.2)
    received.extend(b.drain())
    assert all(m == good for m in received)
    assert b.stats["malformed"] >= 2
    assert b.decoder.dropped["MalformedMessage"] >= 1 and b.decoder.dropped["UnknownMessageType"] >= 1


def test_a_message_that_cannot_be_encoded_is_counted_not_raised(pair: tuple[ZenohBus, ZenohBus]) -> None:
    a, _ = pair
    bad = VehicleState("U1", 1, 0.0, 0.0, (float("nan"), 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    a.publish(keys.vehicle_state(FLEET, "U1"), bad)
    assert a.stats["encode_errors"] == 1


def test_liveliness_is_seen_and_lost_when_a_peer_closes(pair: tuple[ZenohBus, ZenohBus]) -> None:
    a, b = pair
    assert "U1" in b.alive() and "U1" in b.query_alive()
    a.close()
    assert until(lambda: "U1" not in b.alive())
    u1 = [c for c in b.pop_liveliness() if c[0] == "U1"]
    assert u1[0] == ("U1", True) and u1[-1] == ("U1", False)


def test_a_late_joiner_fetches_the_preplan_from_a_queryable() -> None:
    ca, cb = full_mesh([free_tcp_port(), free_tcp_port()])
    plan = PrePlan("gcs", 1, 0.0, "p1", '{"version": 1}')
    from common.messages import encode

    with ZenohBus("gcs", fleet=FLEET, config=ca, announce=False) as gcs:
        gcs.serve(keys.gcs_plan(FLEET), lambda: encode(plan))
        with ZenohBus("U1", fleet=FLEET, config=cb) as late:
            replies: list[object] = []
            key = keys.gcs_plan(FLEET)
            assert until(lambda: bool(replies), poke=lambda: replies.extend(late.query(key, 0.5)))
            assert replies[0] == plan


def test_bad_configs_are_refused_with_a_message() -> None:
    with pytest.raises(ZenohConfigError, match="mode"):
        ZenohConfig(mode="satellite")
    with pytest.raises(ZenohConfigError, match="tcp/HOST:PORT"):
        ZenohConfig(listen=("127.0.0.1:7447",))
    with pytest.raises(ZenohConfigError, match="does not exist"):
        ZenohConfig(config_file="/nonexistent/zenoh.json5")


def test_deploy_configs_open(tmp_path: Path) -> None:
    for name in ("peer.json5", "router.json5"):
        path = ROOT / "deploy" / "zenoh" / name
        port = free_tcp_port()
        cfg = ZenohConfig(mode="router" if "router" in name else "peer", config_file=str(path),
                          listen=(f"tcp/127.0.0.1:{port}",))
        with ZenohBus("G", fleet=FLEET, config=cfg, announce=False):
            pass


CHILD = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {root!r})
    from common import keys
    from common.messages import VehicleState
    from mesh.zenoh_bus import ZenohBus, ZenohConfig
    cfg = ZenohConfig(listen=({listen!r},))
    with ZenohBus("U2", fleet="t", config=cfg) as bus:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            for key, msg in bus.drain_keyed():
                if isinstance(msg, VehicleState) and msg.sender == "U1":
                    reply = VehicleState("U2", msg.seq, 0.0, 0.0, (msg.position_m[0] * 2, 0.0, 0.0),
                                         (0.0, 0.0, 0.0), 0.0, 0.0)
                    for _ in range(20):
                        bus.publish(keys.vehicle_state("t", "U2"), reply)
                        time.sleep(0.05)
                    sys.exit(0)
            time.sleep(0.02)
    sys.exit(3)
""")


def test_round_trip_between_two_processes() -> None:
    port = free_tcp_port()
    listen = f"tcp/127.0.0.1:{port}"
    child = subprocess.Popen([sys.executable, "-c", CHILD.format(root=str(ROOT), listen=listen)])
    try:
        with ZenohBus("U1", fleet=FLEET, config=ZenohConfig(connect=(listen,))) as bus:
            answers: list[VehicleState] = []

            def poke() -> None:
                bus.publish(keys.vehicle_state(FLEET, "U1"), _state("U1", 5, x=21.0))
                answers.extend(m for m in bus.drain() if isinstance(m, VehicleState) and m.sender == "U2")

            assert until(lambda: bool(answers), poke=poke)
            assert answers[0].position_m[0] == 42.0 and answers[0].seq == 5
        assert child.wait(timeout=20) == 0
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()


def test_gcs_command_reaches_every_vehicle_of_a_three_node_mesh() -> None:
    cfgs = full_mesh([free_tcp_port() for _ in range(3)])
    buses: list[ZenohBus] = []
    try:
        for name, cfg in zip(("gcs", "U1", "U2"), cfgs, strict=True):
            buses.append(ZenohBus(name, fleet=FLEET, config=cfg, announce=name != "gcs"))
        gcs, u1, u2 = buses
        cmd = Command("gcs", 1, 0.0, "hold", None)
        seen: dict[str, list[object]] = {"U1": [], "U2": []}

        def poke() -> None:
            gcs.publish(keys.gcs_command(FLEET), cmd)
            seen["U1"].extend(u1.drain())
            seen["U2"].extend(u2.drain())

        assert until(lambda: all(cmd in v for v in seen.values()), poke=poke)
        assert gcs.alive() >= {"U1", "U2"} and "gcs" not in gcs.alive()
    finally:
        for b in buses:
            b.close()
