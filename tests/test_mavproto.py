"""The MAVLink protocol state machines against a scripted vehicle, with a fake clock and a lossy link.

No sockets and no wall clock: ``now`` is a number the test advances. The scripted vehicle speaks the
vehicle side of the mission and command protocols the way PX4 does; the link between it and the
machine under test drops, duplicates and reorders messages from a seeded generator.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.mavproto import (
    CommandSender,
    CommandStatus,
    LandedState,
    MavCmd,
    MavMissionResult,
    MissionClearer,
    MissionDownloader,
    MissionItem,
    MissionState,
    MissionStatus,
    MissionUploader,
    Msg,
    SetCurrent,
    SetCurrentThrough,
    TelemetryTracker,
    Timing,
    decode_px4_mode,
    px4_mode,
    set_mode_params,
)
from common.mission import missions_match

VEH = 1  # the vehicle's system id
GCS = 245
FAST = Timing(timeout_s=0.5, retries=3)


def items_of(n: int) -> tuple[MissionItem, ...]:
    return tuple(MissionItem(seq=i, command=MavCmd.NAV_WAYPOINT, x=225_300_000 + i * 1000,
                             y=1_139_300_000 - i * 1000, z=100.0 + i, param4=math.nan) for i in range(n))


# ------------------------------------------------------------------------------ a scripted vehicle


@dataclass
class Vehicle:
    """The vehicle side of the protocols, PX4-like: passive (answers what it gets), keeps its mission."""

    mission: list[MissionItem] = field(default_factory=list)
    legacy_requests: bool = False  # ask with MISSION_REQUEST instead of MISSION_REQUEST_INT
    refuse_upload: int | None = None  # MAV_MISSION_RESULT to answer MISSION_COUNT with
    command_result: int = 0
    in_progress_acks: int = 0  # IN_PROGRESS acks before the final one
    silent_after_requests: int | None = None  # stop answering after this many item requests
    received: list[Msg] = field(default_factory=list)
    _incoming: list[MissionItem] | None = None
    _count: int = 0
    _last_upload_count: int = -1
    _requests: int = 0

    def _req(self, seq: int) -> Msg:
        self._requests += 1
        name = "MISSION_REQUEST" if self.legacy_requests else "MISSION_REQUEST_INT"
        return Msg(name, {"target_system": GCS, "target_component": 190, "seq": seq, "mission_type": 0},
                   src_system=VEH, src_component=1)

    def _ack(self, code: int) -> Msg:
        return Msg("MISSION_ACK", {"target_system": GCS, "target_component": 190, "type": code,
                                   "mission_type": 0}, src_system=VEH, src_component=1)

    def handle(self, msg: Msg) -> list[Msg]:
        self.received.append(msg)
        if self.silent_after_requests is not None and self._requests >= self.silent_after_requests:
            return []
        f = msg.fields
        if msg.name == "MISSION_COUNT":
            if self.refuse_upload is not None:
                return [self._ack(self.refuse_upload)]
            self._count = f["count"]
            self._incoming = []
            if self._count == 0:
                self.mission, self._incoming = [], None
                self._last_upload_count = 0
                return [self._ack(0)]
            return [self._req(0)]
        if msg.name == "MISSION_ITEM_INT":
            item = MissionItem.from_msg(msg)
            if self._incoming is None:  # idle: our final ack was lost and the GCS resends the last item
                if item.seq == self._last_upload_count - 1:
                    return [self._ack(0)]
                return []
            expected = len(self._incoming)
            if item.seq == expected:
                self._incoming.append(item)
                if len(self._incoming) == self._count:
                    self.mission, self._incoming = self._incoming, None
                    self._last_upload_count = self._count
                    return [self._ack(0)]
                return [self._req(expected + 1)]
            if item.seq == expected - 1:
                return [self._req(expected)]  # a duplicate: ask again for the one we want
            return [self._ack(MavMissionResult.INVALID_SEQUENCE)]
        if msg.name == "MISSION_REQUEST_LIST":
            return [Msg("MISSION_COUNT", {"target_system": GCS, "target_component": 190,
                                          "count": len(self.mission), "mission_type": 0}, src_system=VEH)]
        if msg.name == "MISSION_REQUEST_INT":
            seq = f["seq"]
            if seq >= len(self.mission):
                return [self._ack(MavMissionResult.INVALID_SEQUENCE)]
            return [Msg("MISSION_ITEM_INT", self.mission[seq].to_fields(GCS, 190), src_system=VEH)]
        if msg.name == "MISSION_CLEAR_ALL":
            self.mission = []
            return [self._ack(0)]
        if msg.name == "MISSION_SET_CURRENT":
            return [Msg("MISSION_CURRENT", {"seq": f["seq"], "total": len(self.mission), "mission_state": 2},
                        src_system=VEH)]
        if msg.name in ("COMMAND_LONG", "COMMAND_INT"):
            out = []
            for _ in range(self.in_progress_acks):
                out.append(Msg("COMMAND_ACK", {"command": f["command"], "result": 5, "progress": 50,
                                               "target_system": GCS, "target_component": 190},
                               src_system=VEH))
            self.in_progress_acks = 0
            out.append(Msg("COMMAND_ACK", {"command": f["command"], "result": self.command_result,
                                           "target_system": GCS, "target_component": 190}, src_system=VEH))
            return out
        return []


@dataclass
class Link:
    """Delivers messages after a delay; drops, duplicates and reorders them from a seeded generator."""

    loss: float = 0.0
    duplicate: float = 0.0
    jitter_s: float = 0.0
    seed: int = 0
    delay_s: float = 0.01
    _rng: random.Random = field(init=False)
    _queue: list[tuple[float, int, Msg]] = field(default_factory=list)
    _n: int = 0

    def __post_init__(self) -> None:
        self._rng = random.Random(self.seed)

    def send(self, msg: Msg, now: float) -> None:
        copies = 2 if self._rng.random() < self.duplicate else 1
        for _ in range(copies):
            if self._rng.random() < self.loss:
                continue
            self._n += 1
            self._queue.append((now + self.delay_s + self._rng.uniform(0, self.jitter_s), self._n, msg))

    def due(self, now: float) -> list[Msg]:
        ready = sorted(e for e in self._queue if e[0] <= now)
        self._queue = [e for e in self._queue if e[0] > now]
        return [m for _, _, m in ready]


Machine = Any


def run(machine: Machine, vehicle: Vehicle, *, up: Link | None = None, down: Link | None = None,
        dt: float = 0.01, limit_s: float = 600.0,
        script: Callable[[Msg], list[Msg] | None] | None = None) -> float:
    """Drive ``machine`` against ``vehicle`` until done; returns the fake time it took."""
    up = up or Link()
    down = down or Link()
    now = 0.0
    while not machine.done and now < limit_s:
        for out in machine.poll(now):
            up.send(out, now)
        for msg in up.due(now):
            replies = script(msg) if script else None
            for r in replies if replies is not None else vehicle.handle(msg):
                down.send(r, now)
        for msg in down.due(now):
            machine.feed(msg, now)
        now += dt
    for out in machine.poll(now):  # flush what the last feed queued (the download's final ack)
        up.send(out, now)
    for msg in up.due(now + 1.0):
        vehicle.handle(msg)
    return now


def sent_names(vehicle: Vehicle) -> list[str]:
    return [m.name for m in vehicle.received]


# ------------------------------------------------------------------------------------------ upload


def test_upload_sends_count_then_answers_each_request_and_finishes_on_ack() -> None:
    vehicle, items = Vehicle(), items_of(5)
    up = MissionUploader(items, target_system=VEH, own_system=GCS)
    run(up, vehicle)
    assert up.result is not None and up.result.ok
    assert missions_match(items, vehicle.mission)
    assert sent_names(vehicle) == ["MISSION_COUNT"] + ["MISSION_ITEM_INT"] * 5
    assert up.result.timeouts == 0 and up.result.requested == 5


def test_upload_answers_legacy_mission_request_with_mission_item_int() -> None:
    vehicle, items = Vehicle(legacy_requests=True), items_of(3)
    up = MissionUploader(items, target_system=VEH)
    run(up, vehicle)
    assert up.result is not None and up.result.ok
    assert missions_match(items, vehicle.mission)
    assert set(sent_names(vehicle)) == {"MISSION_COUNT", "MISSION_ITEM_INT"}


def test_upload_of_an_empty_mission_is_count_zero_then_ack() -> None:
    vehicle = Vehicle(mission=list(items_of(2)))
    up = MissionUploader((), target_system=VEH)
    run(up, vehicle)
    assert up.result is not None and up.result.ok
    assert vehicle.mission == []


def test_upload_resends_count_when_no_request_arrives() -> None:
    vehicle = Vehicle()
    dropped = {"n": 0}

    def drop_first_count(msg: Msg) -> list[Msg] | None:
        if msg.name == "MISSION_COUNT" and dropped["n"] < 2:
            dropped["n"] += 1
            return []
        return None

    up = MissionUploader(items_of(2), target_system=VEH, timing=FAST)
    run(up, vehicle, script=drop_first_count)
    assert up.result is not None and up.result.ok
    assert dropped["n"] == 2 and sent_names(vehicle) == ["MISSION_COUNT"] + ["MISSION_ITEM_INT"] * 2
    assert up.result.timeouts == 2


def test_upload_resends_items_then_gives_up_after_retries() -> None:
    vehicle = Vehicle(silent_after_requests=2)  # asks for items 0 and 1, then goes quiet
    up = MissionUploader(items_of(4), target_system=VEH, timing=FAST)
    elapsed = run(up, vehicle)
    assert up.result is not None and up.result.status is MissionStatus.TIMEOUT
    assert up.result.timeouts == FAST.retries
    items_sent = [m["seq"] for m in vehicle.received if m.name == "MISSION_ITEM_INT"]
    assert items_sent == [0, 1] + [1] * FAST.retries  # the last item, resent `retries` times
    assert not up.result.all_items_sent
    assert elapsed == pytest.approx(FAST.timeout_s * (FAST.retries + 1), abs=0.1)


def test_upload_answers_a_repeated_request_again() -> None:
    vehicle = Vehicle()
    seen = {"n": 0}

    def lose_item_one(msg: Msg) -> list[Msg] | None:
        if msg.name == "MISSION_ITEM_INT" and msg["seq"] == 1 and seen["n"] == 0:
            seen["n"] += 1
            return [vehicle._req(1)]  # the item was lost: the vehicle asks for it again
        return None

    up = MissionUploader(items_of(3), target_system=VEH)
    run(up, vehicle, script=lose_item_one)
    assert up.result is not None and up.result.ok
    assert seen["n"] == 1
    assert [m["seq"] for m in vehicle.received if m.name == "MISSION_ITEM_INT"] == [0, 1, 2]
    assert up.result.timeouts == 0 and up.result.transmissions == 1 + 4  # count, items 0, 1, 1 again, 2


def test_upload_recovers_a_lost_final_ack_by_resending_the_last_item() -> None:
    vehicle = Vehicle()
    state = {"lost": False}
    down = Link()

    def lose_first_ack(msg: Msg) -> list[Msg] | None:
        replies = vehicle.handle(msg)
        if any(r.name == "MISSION_ACK" for r in replies) and not state["lost"]:
            state["lost"] = True
            return []
        return replies

    up = MissionUploader(items_of(3), target_system=VEH, timing=FAST)
    run(up, vehicle, down=down, script=lose_first_ack)
    assert up.result is not None and up.result.ok and up.result.timeouts == 1


@pytest.mark.parametrize(("code", "status"), [
    (MavMissionResult.NO_SPACE, MissionStatus.NO_SPACE),
    (MavMissionResult.UNSUPPORTED_FRAME, MissionStatus.UNSUPPORTED_FRAME),
    (MavMissionResult.UNSUPPORTED, MissionStatus.UNSUPPORTED),
    (MavMissionResult.DENIED, MissionStatus.DENIED),
    (MavMissionResult.INVALID_PARAM3, MissionStatus.INVALID),
    (MavMissionResult.INVALID, MissionStatus.INVALID),
    (MavMissionResult.OPERATION_CANCELLED, MissionStatus.CANCELLED),
    (MavMissionResult.ERROR, MissionStatus.ERROR),
    (99, MissionStatus.ERROR),
])
def test_upload_maps_ack_error_codes_to_typed_results(code: int, status: MissionStatus) -> None:
    up = MissionUploader(items_of(3), target_system=VEH)
    run(up, Vehicle(refuse_upload=code))
    assert up.result is not None and up.result.status is status and up.result.ack_code == code
    assert not up.result.ok


def test_upload_treats_an_invalid_sequence_ack_as_a_stale_resend_not_a_failure() -> None:
    vehicle = Vehicle()
    state = {"done": False}

    def spurious_nack(msg: Msg) -> list[Msg] | None:
        if msg.name == "MISSION_ITEM_INT" and msg["seq"] == 0 and not state["done"]:
            state["done"] = True
            return [vehicle._ack(MavMissionResult.INVALID_SEQUENCE)] + vehicle.handle(msg)
        return None

    up = MissionUploader(items_of(3), target_system=VEH)
    run(up, vehicle, script=spurious_nack)
    assert up.result is not None and up.result.ok


def test_upload_calls_an_accept_before_every_item_was_asked_for_a_protocol_error() -> None:
    vehicle = Vehicle()

    def early_accept(msg: Msg) -> list[Msg] | None:
        return [vehicle._ack(0)] if msg.name == "MISSION_ITEM_INT" else None

    up = MissionUploader(items_of(3), target_system=VEH)
    run(up, vehicle, script=early_accept)
    assert up.result is not None and up.result.status is MissionStatus.PROTOCOL_ERROR


def test_upload_ignores_other_systems_other_mission_types_and_other_ground_stations() -> None:
    up = MissionUploader(items_of(2), target_system=VEH, own_system=GCS)
    up.poll(0.0)
    up.feed(Msg("MISSION_ACK", {"type": 0, "mission_type": 0}, src_system=7), 0.1)
    up.feed(Msg("MISSION_ACK", {"type": 4, "mission_type": 1}, src_system=VEH), 0.1)
    up.feed(Msg("MISSION_ACK", {"type": 4, "mission_type": 0, "target_system": 250}, src_system=VEH), 0.1)
    up.feed(Msg("MISSION_REQUEST_INT", {"seq": 9, "mission_type": 0}, src_system=VEH), 0.1)
    up.feed(Msg("MISSION_REQUEST_INT", {"mission_type": 0}, src_system=VEH), 0.1)  # malformed
    assert not up.done and up.poll(0.2) == []
    assert up.ignored == 3  # fence ack, out-of-range seq, malformed; other senders/addressees unseen


def test_upload_refuses_items_that_are_not_numbered_in_order() -> None:
    bad = (MissionItem(seq=0, command=16), MissionItem(seq=2, command=16))
    with pytest.raises(ValueError, match="numbered"):
        MissionUploader(bad, target_system=VEH)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(1, 30), loss=st.floats(0.0, 0.3),
       duplicate=st.floats(0.0, 0.2), jitter_s=st.floats(0.0, 0.3))
def test_upload_over_a_lossy_link_stores_exactly_the_mission_or_says_it_timed_out(
        seed: int, n: int, loss: float, duplicate: float, jitter_s: float) -> None:
    vehicle, items = Vehicle(), items_of(n)
    up = MissionUploader(items, target_system=VEH, timing=Timing(timeout_s=0.5, retries=5))
    run(up, vehicle, up=Link(loss, duplicate, jitter_s, seed), down=Link(loss, duplicate, jitter_s, seed + 1))
    assert up.result is not None
    assert up.result.status in (MissionStatus.OK, MissionStatus.TIMEOUT)
    if up.result.ok:
        assert missions_match(items, vehicle.mission)


@pytest.mark.parametrize("seed", range(20))
def test_upload_and_download_survive_ten_percent_loss_both_ways(seed: int) -> None:
    vehicle, items = Vehicle(), items_of(40)
    timing = Timing(timeout_s=0.3, retries=8)
    up = MissionUploader(items, target_system=VEH, timing=timing)
    run(up, vehicle, up=Link(0.1, 0.02, 0.05, seed), down=Link(0.1, 0.02, 0.05, seed + 100))
    assert up.result is not None and up.result.ok
    dl = MissionDownloader(target_system=VEH, timing=timing)
    run(dl, vehicle, up=Link(0.1, 0.02, 0.05, seed + 200), down=Link(0.1, 0.02, 0.05, seed + 300))
    assert dl.result is not None and dl.result.ok
    assert missions_match(items, dl.result.items)


# ---------------------------------------------------------------------------------------- download


def test_download_requests_the_list_then_each_item_then_acks() -> None:
    items = items_of(4)
    vehicle = Vehicle(mission=list(items))
    dl = MissionDownloader(target_system=VEH)
    run(dl, vehicle)
    assert dl.result is not None and dl.result.ok and missions_match(items, dl.result.items)
    assert sent_names(vehicle) == ["MISSION_REQUEST_LIST"] + ["MISSION_REQUEST_INT"] * 4 + ["MISSION_ACK"]
    assert [m["seq"] for m in vehicle.received if m.name == "MISSION_REQUEST_INT"] == [0, 1, 2, 3]


def test_download_of_an_empty_mission_acks_the_zero_count() -> None:
    dl = MissionDownloader(target_system=VEH)
    vehicle = Vehicle()
    run(dl, vehicle)
    assert dl.result is not None and dl.result.ok and dl.result.items == ()
    assert sent_names(vehicle) == ["MISSION_REQUEST_LIST", "MISSION_ACK"]


def test_download_rerequests_an_item_that_does_not_arrive() -> None:
    vehicle = Vehicle(mission=list(items_of(3)))
    lost = {"n": 0}

    def lose_item_two_once(msg: Msg) -> list[Msg] | None:
        if msg.name == "MISSION_REQUEST_INT" and msg["seq"] == 2 and lost["n"] == 0:
            lost["n"] += 1
            return []
        return None

    dl = MissionDownloader(target_system=VEH, timing=FAST)
    run(dl, vehicle, script=lose_item_two_once)
    assert dl.result is not None and dl.result.ok and dl.result.timeouts == 1
    assert [m["seq"] for m in vehicle.received if m.name == "MISSION_REQUEST_INT"] == [0, 1, 2]  # + 1 lost


def test_download_ignores_duplicate_and_out_of_order_items() -> None:
    items = items_of(3)
    dl = MissionDownloader(target_system=VEH)
    dl.poll(0.0)
    dl.feed(Msg("MISSION_COUNT", {"count": 3, "mission_type": 0}, src_system=VEH), 0.1)
    dl.feed(Msg("MISSION_ITEM_INT", items[2].to_fields(GCS, 190), src_system=VEH), 0.1)
    dl.feed(Msg("MISSION_ITEM_INT", items[0].to_fields(GCS, 190), src_system=VEH), 0.1)
    dl.feed(Msg("MISSION_ITEM_INT", items[0].to_fields(GCS, 190), src_system=VEH), 0.1)
    dl.feed(Msg("MISSION_COUNT", {"count": 3, "mission_type": 0}, src_system=VEH), 0.1)
    dl.feed(Msg("MISSION_ITEM_INT", items[1].to_fields(GCS, 190), src_system=VEH), 0.1)
    dl.feed(Msg("MISSION_ITEM_INT", items[2].to_fields(GCS, 190), src_system=VEH), 0.1)
    assert dl.done and dl.result is not None and missions_match(items, dl.result.items)
    assert dl.ignored == 2


def test_download_reads_legacy_mission_item_with_float_degrees() -> None:
    dl = MissionDownloader(target_system=VEH)
    dl.poll(0.0)
    dl.feed(Msg("MISSION_COUNT", {"count": 1, "mission_type": 0}, src_system=VEH), 0.1)
    legacy = {**items_of(1)[0].to_fields(GCS, 190), "x": 22.53, "y": 113.93, "frame": 3}
    dl.feed(Msg("MISSION_ITEM", legacy, src_system=VEH), 0.2)
    assert dl.result is not None and dl.result.ok
    assert (dl.result.items[0].x, dl.result.items[0].y) == (225_300_000, 1_139_300_000)


def test_download_gives_up_when_no_count_arrives() -> None:
    dl = MissionDownloader(target_system=VEH, timing=FAST)
    run(dl, Vehicle(), script=lambda msg: [])
    assert dl.result is not None and dl.result.status is MissionStatus.TIMEOUT
    assert "no count" in dl.result.detail and dl.result.timeouts == FAST.retries


def test_download_reports_a_vehicle_error_ack() -> None:
    dl = MissionDownloader(target_system=VEH)
    dl.poll(0.0)
    dl.feed(Msg("MISSION_ACK", {"type": MavMissionResult.DENIED, "mission_type": 0}, src_system=VEH), 0.1)
    assert dl.result is not None and dl.result.status is MissionStatus.DENIED


# ------------------------------------------------------------------------------ clear, set current


def test_clear_sends_clear_all_until_the_ack() -> None:
    vehicle = Vehicle(mission=list(items_of(3)))
    first = {"lost": False}

    def lose_first(msg: Msg) -> list[Msg] | None:
        if not first["lost"]:
            first["lost"] = True
            return []
        return None

    cl = MissionClearer(target_system=VEH, timing=FAST)
    run(cl, vehicle, script=lose_first)
    assert cl.result is not None and cl.result.ok and vehicle.mission == []
    assert first["lost"] and sent_names(vehicle) == ["MISSION_CLEAR_ALL"] and cl.result.timeouts == 1


def test_clear_gives_up_after_retries() -> None:
    cl = MissionClearer(target_system=VEH, timing=FAST)
    run(cl, Vehicle(), script=lambda msg: [])
    assert cl.result is not None and cl.result.status is MissionStatus.TIMEOUT


def test_set_current_waits_for_mission_current_showing_that_seq() -> None:
    sc = SetCurrent(2, target_system=VEH)
    sc.poll(0.0)
    sc.feed(Msg("MISSION_CURRENT", {"seq": 0}, src_system=VEH), 0.1)
    assert not sc.done
    sc.feed(Msg("MISSION_CURRENT", {"seq": 2}, src_system=VEH), 0.2)
    assert sc.done and sc.result is not None and sc.result.ok


def test_set_current_through_a_do_item_accepts_the_next_navigation_item() -> None:
    # setting DO item 3 current runs it at once: the autopilot reports navigation item 5 as current
    sc = SetCurrentThrough(3, 5, target_system=VEH)
    assert [m.name for m in sc.poll(0.0)] == ["MISSION_SET_CURRENT"]
    sc.feed(Msg("MISSION_CURRENT", {"seq": 6}, src_system=VEH), 0.1)
    sc.feed(Msg("MISSION_CURRENT", {"seq": 2}, src_system=VEH), 0.1)
    assert not sc.done
    sc.feed(Msg("MISSION_CURRENT", {"seq": 5}, src_system=VEH), 0.2)
    assert sc.done and sc.result is not None and sc.result.ok and sc.result.seq == 3


# ---------------------------------------------------------------------------------------- commands


def test_command_long_resends_with_a_rising_confirmation_until_acked() -> None:
    vehicle = Vehicle()
    n = {"k": 0}

    def lose_two(msg: Msg) -> list[Msg] | None:
        n["k"] += 1
        return [] if n["k"] <= 2 else None

    cmd = CommandSender(MavCmd.COMPONENT_ARM_DISARM, (1.0,), target_system=VEH, timing=FAST, own_system=GCS)
    run(cmd, vehicle, script=lose_two)
    assert cmd.result is not None and cmd.result.ok and cmd.result.timeouts == 2
    assert [m["confirmation"] for m in vehicle.received] == [2]  # 0 and 1 were lost
    assert vehicle.received[0]["param1"] == 1.0 and vehicle.received[0]["param7"] == 0.0


def test_command_gives_up_after_retries() -> None:
    cmd = CommandSender(MavCmd.NAV_TAKEOFF, target_system=VEH, timing=FAST)
    vehicle = Vehicle()
    run(cmd, vehicle, script=lambda msg: [])
    assert cmd.result is not None and cmd.result.status is CommandStatus.TIMEOUT
    assert len(vehicle.received) == 0 and cmd.transmissions == FAST.retries + 1


def test_command_in_progress_stops_resending_and_waits_for_the_final_ack() -> None:
    cmd = CommandSender(MavCmd.NAV_TAKEOFF, target_system=VEH, timing=FAST, in_progress_timeout_s=5.0)
    cmd.poll(0.0)
    cmd.feed(Msg("COMMAND_ACK", {"command": 22, "result": 5, "progress": 30}, src_system=VEH), 0.1)
    assert cmd.poll(3.0) == []  # well past timeout_s: no resend while in progress
    cmd.feed(Msg("COMMAND_ACK", {"command": 22, "result": 0}, src_system=VEH), 3.1)
    assert cmd.result is not None and cmd.result.ok and cmd.result.progress == 30


def test_command_in_progress_without_a_final_ack_times_out() -> None:
    cmd = CommandSender(MavCmd.NAV_TAKEOFF, target_system=VEH, timing=FAST, in_progress_timeout_s=2.0)
    cmd.poll(0.0)
    cmd.feed(Msg("COMMAND_ACK", {"command": 22, "result": 5, "progress": 10}, src_system=VEH), 0.1)
    cmd.poll(2.2)
    assert cmd.result is not None and cmd.result.status is CommandStatus.TIMEOUT


def test_command_ignores_acks_of_other_commands_and_for_other_ground_stations() -> None:
    cmd = CommandSender(MavCmd.COMPONENT_ARM_DISARM, (1.0,), target_system=VEH, own_system=GCS)
    cmd.poll(0.0)
    cmd.feed(Msg("COMMAND_ACK", {"command": 22, "result": 0}, src_system=VEH), 0.1)
    cmd.feed(Msg("COMMAND_ACK", {"command": 400, "result": 0, "target_system": 200}, src_system=VEH), 0.1)
    cmd.feed(Msg("COMMAND_ACK", {"command": 400, "result": 0}, src_system=3), 0.1)
    assert not cmd.done
    cmd.feed(Msg("COMMAND_ACK", {"command": 400, "result": 0, "target_system": GCS}, src_system=VEH), 0.2)
    assert cmd.result is not None and cmd.result.ok


@pytest.mark.parametrize(("code", "status"), [
    (1, CommandStatus.TEMPORARILY_REJECTED), (2, CommandStatus.DENIED), (3, CommandStatus.UNSUPPORTED),
    (4, CommandStatus.FAILED), (6, CommandStatus.CANCELLED), (9, CommandStatus.UNSUPPORTED_FRAME),
    (77, CommandStatus.FAILED),
])
def test_command_maps_result_codes(code: int, status: CommandStatus) -> None:
    cmd = CommandSender(MavCmd.COMPONENT_ARM_DISARM, (1.0,), target_system=VEH)
    run(cmd, Vehicle(command_result=code))
    assert cmd.result is not None and cmd.result.status is status and not cmd.result.ok


def test_command_int_carries_integer_coordinates_and_frame() -> None:
    vehicle = Vehicle()
    cmd = CommandSender(MavCmd.DO_REPOSITION, (-1.0, 1.0, 0.0, math.nan, 225_300_000, 1_139_300_000, 120.0),
                        target_system=VEH, frame=0)
    run(cmd, vehicle)
    sent = vehicle.received[0]
    assert sent.name == "COMMAND_INT" and sent["frame"] == 0
    assert (sent["x"], sent["y"], sent["z"]) == (225_300_000, 1_139_300_000, 120.0)
    assert cmd.result is not None and cmd.result.ok


def test_set_mode_params_follow_px4_custom_modes() -> None:
    assert set_mode_params("AUTO.MISSION")[:3] == (1.0, 4.0, 4.0)
    assert set_mode_params("offboard")[:3] == (1.0, 6.0, 0.0)


# --------------------------------------------------------------------------------------- telemetry


def heartbeat(custom_mode: int, armed: bool, *, type_: int = 1, autopilot: int = 12) -> Msg:
    return Msg("HEARTBEAT", {"type": type_, "autopilot": autopilot, "base_mode": 1 | (128 if armed else 0),
                             "custom_mode": custom_mode, "system_status": 4}, src_system=VEH, src_component=1)


@pytest.mark.parametrize(("main", "sub", "name"), [
    (4, 4, "AUTO.MISSION"), (4, 2, "AUTO.TAKEOFF"), (4, 3, "AUTO.LOITER"), (4, 5, "AUTO.RTL"),
    (4, 6, "AUTO.LAND"), (6, 0, "OFFBOARD"), (3, 0, "POSCTL"), (1, 0, "MANUAL"),
])
def test_px4_custom_mode_decodes_to_its_name_and_back(main: int, sub: int, name: str) -> None:
    assert decode_px4_mode((main << 16) | (sub << 24)) == name
    assert px4_mode(name) == (main, sub)


def test_unknown_px4_modes_are_named_unknown_or_refused() -> None:
    assert decode_px4_mode(99 << 16).startswith("UNKNOWN")
    with pytest.raises(ValueError):
        px4_mode("AUTO.DANCE")


def test_telemetry_heartbeat_gives_armed_mode_and_time_and_ignores_other_ground_stations() -> None:
    t = TelemetryTracker(VEH)
    assert t.feed(heartbeat((4 << 16) | (4 << 24), True), 10.0)
    assert (t.value.armed, t.value.flight_mode, t.value.last_heartbeat_s) == (True, "AUTO.MISSION", 10.0)
    assert not t.feed(heartbeat(0, False, type_=6, autopilot=8), 11.0)
    assert not t.feed(Msg("HEARTBEAT", heartbeat(0, False).fields, src_system=9), 11.0)  # another vehicle
    assert t.value.armed and t.value.link_alive(12.9) and not t.value.link_alive(13.1)


def test_telemetry_turns_local_ned_into_enu_and_reads_position_attitude_and_states() -> None:
    t = TelemetryTracker(VEH)
    t.feed(Msg("LOCAL_POSITION_NED", {"x": 10.0, "y": 20.0, "z": -30.0, "vx": 1.0, "vy": 2.0, "vz": -3.0}), 0)
    t.feed(Msg("GLOBAL_POSITION_INT", {"lat": 225_300_000, "lon": 1_139_300_000, "alt": 130_500,
                                       "relative_alt": 100_250, "vx": 0, "vy": 0, "vz": 0, "hdg": 0}), 0)
    t.feed(Msg("ATTITUDE", {"roll": 0.1, "pitch": 0.2, "yaw": 0.0}), 0)
    t.feed(Msg("EXTENDED_SYS_STATE", {"landed_state": 2, "vtol_state": 0}), 0)
    t.feed(Msg("SYS_STATUS", {"voltage_battery": 12_600, "battery_remaining": 87}), 0)
    t.feed(Msg("MISSION_CURRENT", {"seq": 3, "total": 12, "mission_state": 3}), 0)
    v = t.value
    assert v.local_enu_m == (20.0, 10.0, 30.0) and v.velocity_enu_m_s == (2.0, 1.0, 3.0)
    assert (v.lat_deg, v.lon_deg, v.alt_amsl_m, v.rel_alt_m) == (22.53, 113.93, 130.5, 100.25)
    assert v.heading_enu_rad == pytest.approx(math.pi / 2)  # yaw 0 is north, +y in ENU
    assert v.landed_state is LandedState.IN_AIR
    assert (v.battery_voltage_v, v.battery_remaining) == (12.6, 0.87)
    assert (v.mission_seq, v.mission_total, v.mission_state) == (3, 12, MissionState.ACTIVE)


def test_telemetry_counts_malformed_messages_and_keeps_the_last_good_values() -> None:
    t = TelemetryTracker(VEH)
    t.feed(Msg("ATTITUDE", {"roll": 0.1, "pitch": 0.2, "yaw": 0.3}), 0)
    assert not t.feed(Msg("ATTITUDE", {"roll": 0.5}), 1)
    assert not t.feed(Msg("EXTENDED_SYS_STATE", {"landed_state": "x"}), 1)
    assert t.ignored == 2 and t.value.yaw_rad == 0.3


@pytest.mark.parametrize("msg", [
    Msg("ATTITUDE", {"roll": 0.1, "pitch": math.inf, "yaw": 0.3}),
    Msg("ATTITUDE", {"roll": math.nan, "pitch": 0.2, "yaw": 0.3}),
    Msg("LOCAL_POSITION_NED", {"x": math.nan, "y": 0.0, "z": 0.0, "vx": 0.0, "vy": 0.0, "vz": 0.0}),
    Msg("LOCAL_POSITION_NED", {"x": 0.0, "y": 0.0, "z": 0.0, "vx": -math.inf, "vy": 0.0, "vz": 0.0}),
    Msg("GLOBAL_POSITION_INT", {"lat": 2**31 - 1, "lon": 1_139_300_000, "alt": 0, "relative_alt": 0}),
    Msg("GLOBAL_POSITION_INT", {"lat": 225_300_000, "lon": -(2**31), "alt": 0, "relative_alt": 0}),
    Msg("HOME_POSITION", {"latitude": -(2**31), "longitude": 0, "altitude": 0}),
])
def test_telemetry_drops_a_value_no_vehicle_reports_and_keeps_the_last_good_one(msg: Msg) -> None:
    """One ATTITUDE with an infinite pitch was every later step's pitch (the agent's step then raised
    on cos(inf) until a good one came), and a latitude of 214 deg a position 1700 km away: such a
    message is counted and dropped, the last good values stay."""
    t = TelemetryTracker(VEH)
    t.feed(Msg("ATTITUDE", {"roll": 0.1, "pitch": 0.2, "yaw": 0.3}), 0)
    t.feed(Msg("LOCAL_POSITION_NED", {"x": 1.0, "y": 2.0, "z": -3.0, "vx": 1.0, "vy": 0.0, "vz": 0.0}), 0)
    t.feed(Msg("GLOBAL_POSITION_INT", {"lat": 225_300_000, "lon": 1_139_300_000, "alt": 130_500,
                                       "relative_alt": 100_250}), 0)
    t.feed(Msg("HOME_POSITION", {"latitude": 225_300_000, "longitude": 1_139_300_000, "altitude": 0}), 0)
    before = t.value
    assert not t.feed(msg, 1)
    assert t.ignored == 1 and t.value == before


# ------------------------------------------------------------------------------- adaptive timing

ADAPTIVE = Timing(timeout_s=1.0, retries=3, adaptive=True, min_timeout_s=0.05)


def test_adaptive_timing_resends_after_a_few_round_trips_instead_of_the_full_timeout() -> None:
    vehicle, items = Vehicle(), items_of(10)
    lost = {"n": 0}

    def lose_item_seven(msg: Msg) -> list[Msg] | None:
        if msg.name == "MISSION_ITEM_INT" and msg["seq"] == 7 and lost["n"] == 0:
            lost["n"] += 1
            return []
        return None

    up = MissionUploader(items, target_system=VEH, timing=ADAPTIVE)
    elapsed = run(up, vehicle, script=lose_item_seven)
    assert up.result is not None and up.result.ok and missions_match(items, vehicle.mission)
    assert up.srtt_s == pytest.approx(0.02, abs=0.011)  # 10 ms each way, in 10 ms steps
    assert up.result.timeouts == 1
    assert elapsed < 0.5 * ADAPTIVE.timeout_s  # the fixed rule would wait the whole timeout_s for item 7


def test_adaptive_timing_gives_up_after_the_same_patience_as_the_fixed_rule() -> None:
    up = MissionUploader(items_of(4), target_system=VEH, timing=ADAPTIVE)
    elapsed = run(up, Vehicle(silent_after_requests=2))
    assert up.result is not None and up.result.status is MissionStatus.TIMEOUT
    assert up.result.timeouts > ADAPTIVE.retries  # many short resends ...
    assert elapsed == pytest.approx(ADAPTIVE.timeout_s * (ADAPTIVE.retries + 1), abs=0.2)  # ... same patience
