"""The seeded fault proxy: what a route does to datagrams and streams is reproducible from its seed, UDP
loses and duplicates at the rates asked, TCP arrives whole and in order through losses and jitter, a
partition cuts only the routes between its groups (TCP links reset, reconnects refused) and ends, and
Zenoh peers behind it lose each other during a partition and meet again after it."""

from __future__ import annotations

import random
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress

import pytest
from waiting import until

from mavlink_io import faultproxy
from mavlink_io.faultproxy import FaultProxy, Faults, FaultSpecError, Partition, fate

pytestmark = pytest.mark.integration


def test_fates_follow_the_rates_and_the_seed() -> None:
    f = Faults(loss=0.2, duplicate=0.05, delay_s=0.01, jitter_s=0.02)
    runs = []
    for _ in range(2):
        rng = random.Random("7:mav-U1:up")
        runs.append([fate(rng, f, stream=False) for _ in range(20_000)])
    assert runs[0] == runs[1]  # the same seed, the same fates
    other = random.Random("8:mav-U1:up")
    assert [fate(other, f, stream=False) for _ in range(200)] != runs[0][:200]
    fates = runs[0]
    lost = sum(1 for x in fates if not x) / len(fates)
    dup = sum(1 for x in fates if len(x) == 2) / len(fates)
    assert 0.19 < lost < 0.21 and 0.035 < dup < 0.045  # 5 % of the 80 % delivered
    assert all(0.01 <= x[0] < 0.03 for x in fates if x) and all(x[1] >= x[0] for x in fates if len(x) == 2)
    rng = random.Random(3)
    stream = [fate(rng, Faults(loss=0.2), stream=True) for _ in range(20_000)]
    assert all(len(x) == 1 for x in stream)  # a stream never drops: a loss is a retransmission's hold
    held = sum(1 for x in stream if x[0] > 0) / len(stream)
    assert 0.19 < held < 0.21 and min(x[0] for x in stream if x[0] > 0) == pytest.approx(0.2)


def test_partition_windows_cut_only_between_groups() -> None:
    p = Partition.parse("300:420:U1,U2/U3,U4")
    assert p.cuts(("U1", "U3"), 300.0) and p.cuts(("U4", "U2"), 419.9)
    assert not p.cuts(("U1", "U2"), 350.0) and not p.cuts(("U3", "U4"), 350.0)
    assert not p.cuts(("U1", "U3"), 299.9) and not p.cuts(("U1", "U3"), 420.0)
    assert not p.cuts(None, 350.0) and not p.cuts(("U1", "world"), 350.0)
    assert Partition.parse("10:20").cuts(None, 15.0)  # no groups: everything
    for bad, why in (("300", "START:END"), ("a:b", "numbers"), ("420:300", "START < END"),
                     ("1:2:U1", "two non-empty groups"), ("1:2:U1,U2/U2,U3", "U2 is in two groups")):
        with pytest.raises(FaultSpecError, match=why):
            Partition.parse(bad)
    with pytest.raises(FaultSpecError, match="loss"):
        Faults(loss=1.5)


@contextmanager
def udp_echo() -> Iterator[tuple[str, int]]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.05)
    stop = threading.Event()

    def run() -> None:
        while not stop.is_set():
            try:
                data, addr = s.recvfrom(65535)
            except TimeoutError:
                continue
            s.sendto(data, addr)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    try:
        yield s.getsockname()
    finally:
        stop.set()
        t.join()
        s.close()


def _udp_run(seed: int, target: tuple[str, int], n: int = 600) -> list[int]:
    """Sequence numbers that come back through a lossy, duplicating route (upstream and back)."""
    with FaultProxy(seed=seed) as proxy:
        port = proxy.add_udp("mav", target, Faults(loss=0.2, duplicate=0.1))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as c:
            c.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            got: list[int] = []

            def take(wait_s: float) -> None:
                c.settimeout(wait_s)
                try:
                    while True:
                        got.append(int.from_bytes(c.recv(100), "big"))
                except TimeoutError:
                    pass

            for i in range(n):
                c.sendto(i.to_bytes(4, "big"), ("127.0.0.1", port))
                if i % 20 == 19:  # loopback buffers never overflow: only the proxy decides
                    take(0.01)
            take(0.3)
        st = proxy.stats["mav"]
    assert st["packets"] > n  # both ways
    return got


def test_a_udp_route_is_reproducible_from_its_seed() -> None:
    with udp_echo() as target:
        a, b, c = _udp_run(5, target), _udp_run(5, target), _udp_run(6, target)
    assert sorted(a) == sorted(b)  # the same datagrams lost and duplicated
    assert sorted(a) != sorted(c)
    distinct = set(a)
    assert 0.55 < len(distinct) / 600 < 0.75  # 0.8 x 0.8 come back
    assert len(a) > len(distinct)  # some twice


@contextmanager
def tcp_echo() -> Iterator[tuple[str, int]]:
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    srv.settimeout(0.05)
    stop = threading.Event()

    def serve(conn: socket.socket) -> None:
        conn.settimeout(0.05)
        while not stop.is_set():
            try:
                data = conn.recv(65535)
            except TimeoutError:
                continue
            except OSError:
                break
            if not data:
                break
            conn.sendall(data)
        conn.close()

    def run() -> None:
        while not stop.is_set():
            try:
                conn, _ = srv.accept()
            except TimeoutError:
                continue
            threading.Thread(target=serve, args=(conn,), daemon=True).start()

    t = threading.Thread(target=run, daemon=True)
    t.start()
    try:
        yield srv.getsockname()
    finally:
        stop.set()
        t.join()
        srv.close()


def test_tcp_arrives_whole_and_in_order_through_losses_and_jitter() -> None:
    payload = bytes(random.Random(1).randrange(256) for _ in range(300_000))
    with tcp_echo() as target, FaultProxy(seed=2) as proxy:
        port = proxy.add_tcp("mesh", target, Faults(loss=0.3, jitter_s=0.01, retransmit_s=0.01))
        with socket.create_connection(("127.0.0.1", port)) as c:
            c.settimeout(5.0)
            got = bytearray()
            for i in range(0, len(payload), 3000):
                c.sendall(payload[i:i + 3000])
            while len(got) < len(payload):
                got += c.recv(65535)
        assert bytes(got) == payload
        assert proxy.stats["mesh"]["delayed"] > 10


def test_a_partition_resets_tcp_refuses_reconnects_and_ends() -> None:
    clock = [0.0]
    parts = [Partition.parse("10:20:U1/U3")]
    with tcp_echo() as target, FaultProxy(seed=1, clock=lambda: clock[0], partitions=parts) as proxy:
        cut = proxy.add_tcp("U1-U3", target, ends=("U1", "U3"))
        kept = proxy.add_tcp("U1-world", target, ends=("U1", "world"))
        a = socket.create_connection(("127.0.0.1", cut))
        b = socket.create_connection(("127.0.0.1", kept))
        for s in (a, b):
            s.settimeout(2.0)
            s.sendall(b"ping")
            assert s.recv(10) == b"ping"
        clock[0] = 12.0
        assert until(lambda: proxy.stats["U1-U3"]["resets"] == 1)
        assert a.recv(10) == b""  # the link went down
        with socket.create_connection(("127.0.0.1", cut)) as again:  # accepted by the kernel, then closed
            again.settimeout(2.0)
            assert again.recv(10) == b""
        assert proxy.stats["U1-U3"]["refused"] == 1
        b.sendall(b"still")
        assert b.recv(10) == b"still"  # a route within a group (or to nobody's group) is not cut
        clock[0] = 20.0
        with socket.create_connection(("127.0.0.1", cut)) as after:
            after.settimeout(2.0)
            after.sendall(b"back")
            assert after.recv(10) == b"back"
        a.close()
        b.close()


def test_the_cli_refuses_bad_options_naming_them(capsys: pytest.CaptureFixture[str]) -> None:
    for argv, name in ((["--udp", "14550"], "--udp"), (["--tcp", "x=127.0.0.1:1"], "--tcp"),
                       (["--udp", "0=127.0.0.1:9", "--loss", "2"], "loss"),
                       (["--udp", "0=127.0.0.1:9", "--partition", "5:1"], "--partition"), ([], "--udp")):
        assert faultproxy.main(argv) == 2
        err = capsys.readouterr().err
        assert name in err and "Traceback" not in err


def test_zenoh_peers_behind_the_proxy_lose_each_other_in_a_partition_and_meet_again() -> None:
    from common import keys
    from common.messages import VehicleState
    from mesh.zenoh_bus import ZenohBus, ZenohConfig, free_tcp_port

    clock = [0.0]
    a_port = free_tcp_port()
    with FaultProxy(seed=3, clock=lambda: clock[0], partitions=[Partition.parse("10:20:U1/U2")]) as proxy:
        route = proxy.add_tcp("U1-U2", ("127.0.0.1", a_port), Faults(loss=0.2, retransmit_s=0.02),
                              ends=("U1", "U2"))
        a = ZenohBus("U1", fleet="fp", config=ZenohConfig(listen=(f"tcp/127.0.0.1:{a_port}",), gossip=False))
        b = ZenohBus("U2", fleet="fp", config=ZenohConfig(connect=(f"tcp/127.0.0.1:{route}",), gossip=False))
        try:
            def hears(n: int) -> bool:
                zero = (0.0, 0.0, 0.0)
                b.publish(keys.vehicle_state("fp", "U2"), VehicleState("U2", n, n, n, zero, zero, 0.0, 0.0))
                time.sleep(0.05)
                return any(isinstance(m, VehicleState) and m.seq == n for m in a.drain())

            assert until(lambda: hears(1))
            assert until(lambda: "U2" in a.alive())
            clock[0] = 12.0
            assert until(lambda: "U2" not in a.alive(), 10.0)  # the link reset: liveliness gone at once
            assert not any(hears(2) for _ in range(10))
            clock[0] = 21.0
            assert until(lambda: hears(3))  # Zenoh reconnects to its endpoint after the window
            assert "U2" in a.alive()
        finally:
            a.close()
            b.close()
        assert proxy.stats["U1-U2"]["resets"] >= 1 and proxy.stats["U1-U2"]["connections"] >= 2


def test_the_cli_relays_and_reports_what_it_did(capsys: pytest.CaptureFixture[str]) -> None:
    from sitl_mock.server import free_udp_port

    port = free_udp_port()
    got: list[bytes] = []
    with udp_echo() as target, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as c:
        c.settimeout(0.05)

        def client() -> None:
            # Probe until the proxy answers (it may start late on a loaded machine), then send a burst of
            # 200 tagged datagrams and collect what comes back: the count does not depend on timing.
            end = time.monotonic() + 20.0
            answered = False
            while not answered and time.monotonic() < end:
                c.sendto(b"\x01\x00", ("127.0.0.1", port))
                with suppress(TimeoutError, ConnectionRefusedError):
                    answered = c.recv(10)[:1] == b"\x01"
            for i in range(200):
                c.sendto(b"\x02" + i.to_bytes(2, "big"), ("127.0.0.1", port))
            quiet_until = time.monotonic() + 1.0
            while time.monotonic() < quiet_until:
                with suppress(TimeoutError, ConnectionRefusedError):
                    m = c.recv(10)
                    if m[:1] == b"\x02":
                        got.append(m)
                        quiet_until = time.monotonic() + 1.0

        t = threading.Thread(target=client)
        t.start()
        assert faultproxy.main(["--udp", f"{port}={target[0]}:{target[1]}", "--loss", "0.5", "--seed", "4",
                                "--duration", "6"]) == 0
        t.join()
    err = capsys.readouterr().err
    assert f"udp {port} -> 127.0.0.1:{target[1]}" in err and "dropped" in err
    assert 20 < len(got) < 80, len(got)  # about a quarter of the round trips survive 50 % loss each way
