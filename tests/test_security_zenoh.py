"""Attacks on a signed mesh over real Zenoh on 127.0.0.1 (peer mode, scouting off): an attacker with no
key, a vehicle key publishing as another vehicle, a vehicle key commanding the fleet, and a replayed
genuine message. None reaches what the receiver hands its agent (``drain_keyed``); the counters say why."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from waiting import until

from common import keys
from common.messages import (
    Command,
    PlanLeg,
    PlanRelay,
    PlanSummary,
    TaskAnnouncement,
    TaskInfo,
    VehicleState,
    encode,
)
from gcs.cli import main as gcs_main
from mesh.security import Credentials, identity_file_name, init_keys, load_channel, seal_envelope
from mesh.zenoh_bus import ZenohBus, ZenohConfig, free_tcp_port

pytestmark = pytest.mark.integration
F = "z"


def _state(sender: str, seq: int, x: float) -> VehicleState:
    return VehicleState(sender, seq, float(seq), float(seq), (x, 2.0, 3.0), (0.0, 0.0, 0.0), 0.5, 0.0)


@pytest.fixture
def mesh(tmp_path: Path) -> Iterator[tuple[Path, ZenohBus, ZenohBus, ZenohBus]]:
    """``(keys, U1 receiver, U2 genuine sender, attacker session without a key)``, all connected to U1."""
    init_keys(tmp_path, F, ["U1", "U2"])
    ep, ep2 = f"tcp/127.0.0.1:{free_tcp_port()}", f"tcp/127.0.0.1:{free_tcp_port()}"
    rx = ZenohBus("U1", fleet=F, config=ZenohConfig(listen=(ep,)),
                  security=load_channel(fleet=F, names=["U1"], keys_dir=tmp_path))
    buses = [rx]
    try:
        u2 = ZenohBus("U2", fleet=F, config=ZenohConfig(listen=(ep2,), connect=(ep,)),
                      security=load_channel(fleet=F, names=["U2"], keys_dir=tmp_path))
        buses.append(u2)
        # the attacker also listens, to record genuine traffic for a replay
        evil = ZenohBus("X", fleet=F, config=ZenohConfig(connect=(ep, ep2)), announce=False)
        buses.append(evil)
        yield tmp_path, rx, u2, evil
    finally:
        for b in reversed(buses):
            b.close()


def test_attacks_have_no_effect_and_are_counted(mesh: tuple[Path, ZenohBus, ZenohBus, ZenohBus]) -> None:
    kd, rx, u2, evil = mesh
    got: list[tuple[str, object]] = []

    def drain() -> None:
        got.extend(rx.drain_keyed())

    # a genuine message arrives (and the attacker, on the same mesh, records its bytes)
    k2 = keys.vehicle_state(F, "U2")
    recorded: list[bytes] = []
    assert until(lambda: any(m == _state("U2", 1, 1.0) for _, m in got) and bool(recorded),
                 poke=lambda: (u2.publish(k2, _state("U2", 1, 1.0)), drain(),
                               recorded.extend(d for k, d in evil.drain_raw() if k == k2)), every_s=0.05)
    assert recorded and recorded[0].startswith(b"CMS1")
    genuine = len(got)  # U2's copies, each with its own seq (the poke re-publishes)
    got.clear()

    u2_key = Credentials.load(kd / identity_file_name("U2"))
    k1 = keys.vehicle_state(F, "U1")
    det1 = keys.vehicle_detections(F, "U1")
    fake = TaskInfo("FAKE", (9.0, 9.0, 0.0), frozenset({"rgb"}), 50.0, 10.0, "U2", 0.0)

    def attack() -> None:
        # 1. no key: plain messages as U2, as the ground station, as U1's sensor
        evil.put_bytes(k2, encode(_state("U2", 99, 666.0)))
        evil.put_bytes(keys.gcs_command(F), encode(Command("gcs", 1, 1.0, "return", None)))
        evil.put_bytes(det1, encode(TaskAnnouncement("world", 1, 1.0, fake)))
        # 2. U2's stolen key publishing as U1, and on U1's sensor key
        now_us = int(time.time() * 1e6)
        evil.put_bytes(k1, seal_envelope(u2_key, k1, now_us, encode(_state("U1", 99, 666.0))))
        evil.put_bytes(det1, seal_envelope(u2_key, det1, now_us + 1,
                                           encode(TaskAnnouncement("world", 1, 1.0, fake))))
        # 3. U2's key sending a ground-station command
        cmd = encode(Command("U2", 1, 1.0, "return", None))
        evil.put_bytes(keys.gcs_command(F), seal_envelope(u2_key, keys.gcs_command(F), now_us + 2, cmd))
        # 4. the genuine message, recorded, played again
        evil.put_bytes(k2, recorded[0])

    def counted() -> bool:
        s = rx.stats
        return (s["rejected_unsigned"] >= 3 and s["rejected_unauthorised"] >= 3 and s["rejected_replay"] >= 1)

    assert until(counted, poke=lambda: (attack(), drain()), every_s=0.05)
    drain()
    # nothing of it is handed on to the agent: only U2's genuine state (late copies of the first phase)
    assert all(k == k2 and m == _state("U2", 1, 1.0) for k, m in got), got
    s = rx.stats
    assert s["rejected_bad_signature"] == 0 and s["rejected_unknown_identity"] == 0
    assert rx.security is not None and rx.security.accepted == genuine + len(got)

    # the genuine sender still gets through afterwards
    assert until(lambda: any(m == _state("U2", 2, 2.0) for _, m in got),
                 poke=lambda: (u2.publish(k2, _state("U2", 2, 2.0)), drain()), every_s=0.05)


def test_a_signed_bus_refuses_to_publish_where_it_may_not(
    mesh: tuple[Path, ZenohBus, ZenohBus, ZenohBus],
) -> None:
    _, rx, u2, _ = mesh
    u2.publish(keys.gcs_command(F), Command("U2", 1, 1.0, "return", None))
    u2.publish(keys.vehicle_state(F, "U1"), _state("U1", 1, 1.0))
    assert u2.stats["publish_unauthorised"] == 2 and u2.stats["published"] == 0
    time.sleep(0.3)
    assert rx.drain_keyed() == [] and rx.stats["received"] == 0


def test_gcs_command_is_signed_by_the_ground_station_and_obeyed_only_so(
    mesh: tuple[Path, ZenohBus, ZenohBus, ZenohBus], capsys: pytest.CaptureFixture[str],
) -> None:
    kd, rx, _, _ = mesh
    ep = rx.config.listen[0]
    base = ["fleet", "rtl", "--vehicle", "U1", "--fleet", F, "--zenoh-connect", ep, "--repeat", "3"]
    assert gcs_main(base) == 2 and "--keys DIR" in capsys.readouterr().err
    assert gcs_main([*base, "--keys", str(kd)]) == 0
    assert gcs_main([*base, "--insecure"]) == 0
    assert "WARNING: --insecure" in capsys.readouterr().err
    got: list[tuple[str, object]] = []
    assert until(lambda: any(isinstance(m, Command) for _, m in got) and rx.stats["rejected_unsigned"] >= 1,
                 poke=lambda: got.extend(rx.drain_keyed()))
    assert got and {(k, m.sender, m.command) for k, m in got if isinstance(m, Command)} == {
        (keys.gcs_command(F), "gcs", "return")}
    assert rx.stats["rejected_unsigned"] >= 1  # the --insecure one


def test_a_relayed_plan_crosses_zenoh_with_its_members_own_signature(tmp_path: Path) -> None:
    """U1's plan reaches U2, which relays it to U3: U3 gets it with U1's signature, verified; a plan U2
    never got from U1 is not sent at all."""
    init_keys(tmp_path, F, ["U1", "U2", "U3"])
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    buses: list[ZenohBus] = []
    try:
        u2 = ZenohBus("U2", fleet=F, config=ZenohConfig(listen=(ep,)),
                      security=load_channel(fleet=F, names=["U2"], keys_dir=tmp_path))
        buses.append(u2)
        u1, u3 = (ZenohBus(v, fleet=F, config=ZenohConfig(connect=(ep,)),
                           security=load_channel(fleet=F, names=[v], keys_dir=tmp_path))
                  for v in ("U1", "U3"))
        buses += [u1, u3]
        legs = (PlanLeg((0.0, 0.0, 100.0), 1.0, "mapping", "A1"),
                PlanLeg((500.0, 0.0, 100.0), 30.0, "mapping", "A1"))
        plan = PlanSummary("U1", 4, 1.0, 2, ("A1",), legs, 29.0, 1.0)
        assert until(lambda: any(m == plan for _, m in u2.drain_keyed()),
                     poke=lambda: u1.publish(keys.vehicle_plan(F, "U1"), plan), every_s=0.05)
        relay = PlanRelay("U2", 1, 2.0, plan)
        got: list[PlanRelay] = []
        assert until(lambda: bool(got), poke=lambda: (
            u2.publish(keys.key_for(F, relay), relay),
            got.extend(m for _, m in u3.drain_keyed() if isinstance(m, PlanRelay))), every_s=0.05)
        assert got[0].plan == plan and got[0].seal is not None
        made_up = PlanRelay("U2", 2, 3.0, PlanSummary("U1", 5, 2.0, 3, ("A2",), legs, 29.0, 1.0))
        before = u2.stats["publish_unauthorised"]
        u2.publish(keys.key_for(F, made_up), made_up)
        assert u2.stats["publish_unauthorised"] == before + 1
    finally:
        for b in reversed(buses):
            b.close()
