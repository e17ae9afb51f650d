"""Zenoh mutual TLS with the ACL of ``comap-gcs keys init`` over real Zenoh on 127.0.0.1: a session without
a fleet certificate gets no link; a fleet certificate publishing on another identity's key is dropped by
the receiving peer's ACL (before any signature check); the genuine traffic and liveliness go through."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from common import keys
from common.messages import VehicleState
from mesh.security import init_keys
from mesh.tls import init_tls, zenoh_config_file
from mesh.zenoh_bus import ZenohBus, ZenohConfig, free_tcp_port

pytestmark = pytest.mark.integration
F = "m"


def _state(sender: str) -> VehicleState:
    return VehicleState(sender, 1, 1.0, 1.0, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), 0.5, 0.0)


def test_mtls_acl_admits_the_fleet_and_each_certificate_only_on_its_keys(tmp_path: Path) -> None:
    trust = init_keys(tmp_path, F, ["U1", "U2"])
    init_tls(tmp_path, trust)
    assert (tmp_path / "tls" / "U1-key.pem").stat().st_mode & 0o777 == 0o600
    p1, p2 = free_tcp_port(), free_tcp_port()
    e1, e2 = f"tls/127.0.0.1:{p1}", f"tls/127.0.0.1:{p2}"
    u1 = ZenohBus("U1", fleet=F, config=ZenohConfig(listen=(e1,),
                                                     config_file=str(zenoh_config_file(tmp_path, "U1"))))
    buses = [u1]
    try:
        u2 = ZenohBus("U2", fleet=F, config=ZenohConfig(listen=(e2,), connect=(e1,),
                                                         config_file=str(zenoh_config_file(tmp_path, "U2"))))
        buses.append(u2)
        # no certificate: plain TCP and TLS without a client certificate
        outsider = ZenohBus("X", fleet=F, config=ZenohConfig(connect=(e1, f"tcp/127.0.0.1:{p1}")),
                            announce=False)
        buses.append(outsider)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not ({"U1", "U2"} <= u1.alive() and {"U1", "U2"} <= u2.alive()):
            time.sleep(0.05)
        assert {"U1", "U2"} <= u1.alive()
        assert outsider.peers() == []
        got: list[str] = []
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and keys.vehicle_state(F, "U2") not in got:
            u2.publish(keys.vehicle_state(F, "U2"), _state("U2"))
            u2.publish(keys.vehicle_state(F, "U1"), _state("U1"))  # U2's certificate on U1's key
            u2.publish(keys.gcs_command(F), _state("U2"))
            outsider.publish(keys.vehicle_state(F, "U2"), _state("U2"))
            time.sleep(0.1)
            got += [k for k, _ in u1.drain_keyed()]
        time.sleep(0.3)
        got += [k for k, _ in u1.drain_keyed()]
        assert got and set(got) == {keys.vehicle_state(F, "U2")}
        assert u1.stats["received"] == len(got)  # the forged puts never reached the session
    finally:
        for b in reversed(buses):
            b.close()
