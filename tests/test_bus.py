"""MemoryBus: restricted communication, loss, delay, duplication, counting, key expressions."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common import keys
from common.messages import VehicleState
from mesh.bus import Bus, MemoryBus, key_matches

FLEET = "sim"


def state(sender: str, seq: int = 0, t: float = 0.0) -> VehicleState:
    return VehicleState(sender, seq, t, t, (0.0, 0.0, 100.0), (10.0, 0.0, 0.0), 0.0, 0.0)


def three(bus: MemoryBus, ranges: tuple[float, float, float] = (1000.0, 1000.0, 1000.0)) -> tuple:
    a = bus.endpoint("A", ranges[0])
    b = bus.endpoint("B", ranges[1])
    c = bus.endpoint("C", ranges[2])
    return a, b, c


def test_endpoints_implement_the_bus_protocol() -> None:
    bus = MemoryBus()
    assert isinstance(bus.endpoint("A"), Bus)


def test_a_message_reaches_only_receivers_within_the_smaller_of_both_ranges() -> None:
    bus = MemoryBus()
    a, b, c = three(bus, (1500.0, 1200.0, 800.0))
    bus.set_positions({"A": (0, 0, 100), "B": (1100, 0, 100), "C": (900, 0, 100)})
    msg = state("A")
    a.publish(keys.vehicle_state(FLEET, "A"), msg)
    assert b.drain() == [msg]  # 1100 <= min(1500, 1200)
    assert c.drain() == []  # 900 > min(1500, 800): C's radio is too weak to hear A
    assert a.drain() == []  # nobody hears itself
    assert bus.stats.sent == 2 and bus.stats.delivered == 1 and bus.stats.dropped_out_of_range == 1


def test_range_is_judged_at_send_time() -> None:
    bus = MemoryBus(delay_s=5.0)
    a, b, _ = three(bus)
    bus.set_positions({"A": (0, 0, 0), "B": (500, 0, 0), "C": (5000, 0, 0)})
    a.publish("k", state("A"))
    bus.set_position("B", (9000, 0, 0))  # flies out of range while the message travels
    bus.advance(5.0)
    assert len(b.drain()) == 1
    a.publish("k", state("A", 1))  # now out of range: not sent at all
    bus.advance(20.0)
    assert b.drain() == []


def test_delay_holds_a_message_until_its_arrival_time() -> None:
    bus = MemoryBus(delay_s=2.0)
    a, b, _ = three(bus)
    a.publish("k", state("A"))
    bus.advance(1.9)
    assert b.receive() is None
    bus.advance(2.0)
    assert b.receive() is not None


def test_a_node_without_position_hears_everyone() -> None:
    bus = MemoryBus()
    a = bus.endpoint("A", 100.0)
    gcs = bus.endpoint("gcs")
    bus.set_position("A", (5000, 5000, 100))
    a.publish("k", state("A"))
    assert len(gcs.drain()) == 1


def test_subscriptions_filter_by_key_expression() -> None:
    bus = MemoryBus()
    a = bus.endpoint("A")
    b = bus.endpoint("B", subscriptions=(keys.all_auctions(FLEET),))
    a.publish(keys.vehicle_state(FLEET, "A"), state("A"))
    assert b.drain() == [] and bus.stats.sent == 0
    b.subscribe(keys.all_vehicles(FLEET, "state"))
    a.publish(keys.vehicle_state(FLEET, "A"), state("A", 1))
    assert len(b.drain()) == 1


def test_key_expressions() -> None:
    assert key_matches("comap/v1/sim/**", "comap/v1/sim/vehicle/U1/state")
    assert key_matches("comap/v1/sim/vehicle/*/state", "comap/v1/sim/vehicle/U1/state")
    assert not key_matches("comap/v1/sim/vehicle/*/state", "comap/v1/sim/vehicle/U1/plan")
    assert key_matches("**", "a")
    assert not key_matches("a/*", "a/b/c")


def test_loss_drops_about_the_given_fraction_and_counts_it() -> None:
    bus = MemoryBus(loss=0.3, rng=1)
    a, b, _ = three(bus)
    n = 2000
    for i in range(n):
        a.publish("k", state("A", i))
    got = len(b.drain()) + len(bus.endpoints["C"].drain())
    s = bus.stats
    assert s.sent == 2 * n
    assert got == s.delivered == s.sent - s.dropped_loss
    assert 0.26 < s.dropped_loss / s.sent < 0.34


def test_duplication_delivers_extra_copies() -> None:
    bus = MemoryBus(duplicate=1.0)
    a, b, _ = three(bus)
    a.publish("k", state("A"))
    assert len(b.drain()) == 2 and bus.stats.duplicated == 2


def test_wire_mode_round_trips_through_the_codec() -> None:
    bus = MemoryBus(wire=True)
    a, b, _ = three(bus)
    msg = state("A", 3, 1.5)
    a.publish("k", msg)
    assert b.drain() == [msg]


def test_jitter_can_reorder_but_never_loses() -> None:
    bus = MemoryBus(delay_s=0.1, jitter_s=3.0, rng=4)
    a, b, _ = three(bus)
    for i in range(50):
        a.publish("k", state("A", i))
    bus.advance(10.0)
    seqs = [m.seq for m in b.drain()]
    assert sorted(seqs) == list(range(50)) and seqs != list(range(50))


def test_same_seed_same_fate() -> None:
    def fates(seed: int) -> list[int]:
        bus = MemoryBus(loss=0.5, rng=seed)
        a, b, _ = three(bus)
        for i in range(100):
            a.publish("k", state("A", i))
        return [m.seq for m in b.drain()]

    assert fates(3) == fates(3) and fates(3) != fates(4)


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError):
        MemoryBus(loss=1.5)
    with pytest.raises(ValueError):
        MemoryBus(delay_s=-1.0)
    bus = MemoryBus()
    bus.endpoint("A")
    with pytest.raises(ValueError):
        bus.endpoint("A")


@settings(max_examples=40, deadline=None)
@given(
    xs=st.lists(st.floats(0, 3000), min_size=2, max_size=6),
    ranges=st.lists(st.floats(100, 2000), min_size=6, max_size=6),
    loss=st.sampled_from([0.0, 0.2]),
)
def test_counts_balance_and_nothing_out_of_range_arrives(
    xs: list[float], ranges: list[float], loss: float,
) -> None:
    bus = MemoryBus(loss=loss, rng=0)
    eps = [bus.endpoint(f"N{i}", ranges[i]) for i in range(len(xs))]
    for i, x in enumerate(xs):
        bus.set_position(f"N{i}", (x, 0.0, 100.0))
    for i, ep in enumerate(eps):
        ep.publish("k", state(f"N{i}", i))
    for j, ep in enumerate(eps):
        for m in ep.drain():
            i = int(m.sender[1:])
            assert abs(xs[i] - xs[j]) <= min(ranges[i], ranges[j])
    s = bus.stats
    assert s.sent == len(xs) * (len(xs) - 1)
    assert s.sent == s.delivered + s.dropped_out_of_range + s.dropped_loss
