"""Mesh security without sockets: keys init, sign / verify, authorisation, replay, every rejection class,
the same envelope on the in-process MemoryBus, the semantic checks of the auction and the companion's
intake, and the command lines' refusal to join unauthenticated."""

from __future__ import annotations

import json
import math
import stat
from collections import Counter
from pathlib import Path

import pytest

from common import keys
from common.messages import (
    Claim,
    ClaimRecord,
    Command,
    MarketState,
    PlanLeg,
    PlanRelay,
    PlanSummary,
    PrePlan,
    RelaySeal,
    TaskAnnouncement,
    TaskInfo,
    TaskRecord,
    VehicleState,
    encode,
)
from companion.auction import Auction
from companion.cli import main as companion_main
from companion.service import split_inbox
from gcs.cli import main as gcs_main
from mesh.bus import MemoryBus
from mesh.security import (
    Channel,
    Credentials,
    KeyFileError,
    TrustStore,
    identity_file_name,
    init_keys,
    load_channel,
    open_envelope,
    seal_envelope,
    sensor_id,
)

F = "sec"
VEHICLES = ["U1", "U2", "U3"]


class Clock:
    def __init__(self, t: float = 1.8e9) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


@pytest.fixture(scope="module")
def keydir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("keys")
    init_keys(d, F, VEHICLES)
    return d


def _ch(keydir: Path, *names: str, clock: Clock | None = None) -> Channel:
    return load_channel(fleet=F, names=list(names), keys_dir=keydir, clock=clock or Clock())


def _cred(keydir: Path, name: str) -> Credentials:
    return Credentials.load(keydir / identity_file_name(name))


def _state(sender: str, seq: int = 1) -> VehicleState:
    return VehicleState(sender, seq, 1.0, 1.0, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), 0.5, 0.0)


def _ann(sender: str, tid: str = "K9", by: str = "U1") -> TaskAnnouncement:
    info = TaskInfo(tid, (5.0, 5.0, 0.0), frozenset({"rgb"}), 50.0, 10.0, by, 1.0)
    return TaskAnnouncement(sender, 1, 1.0, info)


# ------------------------------------------------------------------------------------------ key files
def test_keys_init_writes_private_keys_0600_and_refuses_to_overwrite(tmp_path: Path) -> None:
    trust = init_keys(tmp_path, F, ["U1", "U2"])
    assert sorted(trust.members) == ["U1", "U2", "gcs", "sensor:U1", "sensor:U2"]
    for name in trust.members:
        mode = stat.S_IMODE((tmp_path / identity_file_name(name)).stat().st_mode)
        assert mode == 0o600, name
    before = (tmp_path / "trust.json").read_text()
    with pytest.raises(KeyFileError, match="--force"):
        init_keys(tmp_path, F, ["U1", "U2"])
    assert (tmp_path / "trust.json").read_text() == before
    init_keys(tmp_path, F, ["U1", "U2"], force=True)
    assert (tmp_path / "trust.json").read_text() != before


def test_rotation_renews_one_identity_and_the_old_key_is_refused(tmp_path: Path) -> None:
    init_keys(tmp_path, F, ["U1", "U2"])
    old_u2 = _cred(tmp_path, "U2")
    old_trust = json.loads((tmp_path / "trust.json").read_text())
    init_keys(tmp_path, F, ["U1", "U2"], rotate=["U2"])
    new_trust = json.loads((tmp_path / "trust.json").read_text())
    assert new_trust["members"]["U1"] == old_trust["members"]["U1"]
    assert new_trust["members"]["U2"] != old_trust["members"]["U2"]
    rx = _ch(tmp_path, "U1")
    key = keys.vehicle_state(F, "U2")
    payload = encode(_state("U2"))
    assert rx.open(key, seal_envelope(old_u2, key, int(rx.clock() * 1e6), payload)) is None
    assert rx.rejected["bad_signature"] == 1
    assert rx.open(key, _ch(tmp_path, "U2").seal(key, payload) or b"") is not None
    with pytest.raises(KeyFileError, match="not the one in the trust file"):
        Channel(TrustStore.load(tmp_path / "trust.json"), [old_u2])


def test_bad_key_files_name_the_file_and_field(tmp_path: Path) -> None:
    member = {"role": "vehicle", "vehicle": "U1", "public_key": "AAAA"}
    (tmp_path / "trust.json").write_text(json.dumps({"format": "comap-trust/1", "fleet": "f",
                                                     "members": {"U1": member}}))
    with pytest.raises(KeyFileError, match=r"trust.json: members.U1.public_key"):
        TrustStore.load(tmp_path / "trust.json")
    with pytest.raises(KeyFileError, match="nope.json"):
        Credentials.load(tmp_path / "nope.json")


# ------------------------------------------------------------------------------------------ envelope
def test_a_genuine_message_is_accepted_once_with_its_identity(keydir: Path) -> None:
    tx, rx = _ch(keydir, "U2"), _ch(keydir, "U1")
    key = keys.vehicle_state(F, "U2")
    payload = encode(_state("U2"))
    env = tx.seal(key, payload)
    assert env is not None and len(env) - len(payload) == 4 + 1 + 2 + 8 + 64
    assert rx.open(key, env) == ("U2", payload)
    assert rx.check_message("U2", key, _state("U2"))
    assert rx.accepted == 1 and sum(rx.rejected.values()) == 0


def test_every_rejection_class_is_counted(keydir: Path) -> None:
    clock = Clock()
    rx = _ch(keydir, "U1", clock=clock)
    u2 = _cred(keydir, "U2")
    k2 = keys.vehicle_state(F, "U2")
    payload = encode(_state("U2"))
    seq = int(clock() * 1e6)

    assert rx.open(k2, payload) is None  # plain JSON: an outsider or an --insecure participant
    assert rx.open(k2, b"CMS1\x05U2") is None  # truncated
    stranger = Credentials.generate("U9", F)
    assert rx.open(k2, seal_envelope(stranger, k2, seq, payload)) is None
    impostor = Credentials("U2", F, Credentials.generate("x", F).private_key)  # U2's name, another key
    assert rx.open(k2, seal_envelope(impostor, k2, seq, payload)) is None
    tampered = bytearray(seal_envelope(u2, k2, seq, payload))
    tampered[-3] ^= 1
    assert rx.open(k2, bytes(tampered)) is None
    moved = seal_envelope(u2, k2, seq + 1, payload)  # signed for U2's key, put on U3's
    assert rx.open(keys.vehicle_state(F, "U3"), moved) is None
    assert rx.open(keys.vehicle_state(F, "U3"), seal_envelope(u2, keys.vehicle_state(F, "U3"), seq + 2,
                                                              payload)) is None
    cmd = encode(Command("U2", 1, 1.0, "return", None))
    assert rx.open(keys.gcs_command(F), seal_envelope(u2, keys.gcs_command(F), seq + 3, cmd)) is None
    good = seal_envelope(u2, k2, seq + 4, payload)
    assert rx.open(k2, good) is not None
    assert rx.open(k2, good) is None  # the same envelope again
    assert dict(rx.rejected) == {"unsigned": 1, "malformed_envelope": 1, "unknown_identity": 1,
                                 "bad_signature": 3, "unauthorised": 2, "replay": 1}
    assert rx.accepted == 1


def test_replay_window_reorder_and_clock_skew(keydir: Path) -> None:
    clock = Clock()
    rx = _ch(keydir, "U1", clock=clock)
    u2 = _cred(keydir, "U2")
    k = keys.vehicle_state(F, "U2")
    p = encode(_state("U2"))
    t_us = int(clock() * 1e6)
    assert rx.open(k, seal_envelope(u2, k, t_us + 10, p)) is not None
    assert rx.open(k, seal_envelope(u2, k, t_us + 5, p)) is not None  # reordered within the window
    assert rx.open(k, seal_envelope(u2, k, t_us + 5, p)) is None  # ... but only once
    assert rx.open(k, seal_envelope(u2, k, t_us - 3_000_000, p)) is None  # older than the 2 s window
    clock.t += 600.0  # a recording played back ten minutes later, to a receiver that never saw it
    late = _ch(keydir, "U3", clock=clock)
    assert late.open(k, seal_envelope(u2, k, t_us + 20, p)) is None
    assert rx.rejected["replay"] == 2 and late.rejected["replay"] == 1


def test_sequence_keeps_increasing_across_a_restart_of_the_sender(keydir: Path) -> None:
    clock = Clock()
    k = keys.vehicle_state(F, "U2")
    rx = _ch(keydir, "U1", clock=clock)
    first = _ch(keydir, "U2", clock=clock)
    for _ in range(50):
        assert rx.open(k, first.seal(k, b"{}") or b"") is not None
    clock.t += 0.001
    again = _ch(keydir, "U2", clock=clock)  # restarted: a fresh channel, same identity
    assert rx.open(k, again.seal(k, b"{}") or b"") is not None
    assert open_envelope(again.seal(k, b"{}") or b"")[1] > open_envelope(first.seal(k, b"{}") or b"")[1] - 10


def test_authorisation_table_follows_membership(keydir: Path) -> None:
    t = TrustStore.load(keydir / "trust.json")
    may = t.may_publish
    assert may("U1", keys.vehicle_state(F, "U1")) and may("U1", keys.auction(F, "K1"))
    assert not may("U1", keys.vehicle_state(F, "U2")) and not may("U1", keys.gcs_command(F))
    assert may("gcs", keys.gcs_command(F)) and may("gcs", keys.gcs_plan(F))
    assert not may("gcs", keys.vehicle_state(F, "U1"))
    assert may(sensor_id("U1"), keys.vehicle_detections(F, "U1"))
    assert not may(sensor_id("U1"), keys.vehicle_detections(F, "U2"))
    assert not may(sensor_id("U1"), keys.vehicle_state(F, "U1"))
    assert not may("U1", "comap/v1/other/vehicle/U1/state")


def test_a_message_must_belong_to_its_identity(keydir: Path) -> None:
    rx = _ch(keydir, "U1")
    det = keys.vehicle_detections(F, "U1")
    assert not rx.check_message("U2", keys.vehicle_state(F, "U2"), _state("U3"))  # speaks as another
    assert not rx.check_message("U2", keys.vehicle_plan(F, "U2"), _state("U2"))  # wrong key for the type
    assert not rx.check_message("U2", keys.auction(F, "K1"), Command("U2", 1, 1.0, "return", None))
    assert not rx.check_message("gcs", keys.gcs_plan(F), _state("gcs"))
    assert not rx.check_message(sensor_id("U1"), det, _ann("U2"))  # a sensor cannot speak as a vehicle
    assert not rx.check_message(sensor_id("U1"), det, _state("world"))
    assert rx.check_message(sensor_id("U1"), det, _ann("world"))
    assert rx.check_message("gcs", keys.gcs_plan(F), PrePlan("gcs", 1, 1.0, "p", "{}"))
    assert rx.rejected["unauthorised"] == 6


def test_a_channel_signs_only_where_one_of_its_identities_may_publish(keydir: Path) -> None:
    world = _ch(keydir, *[sensor_id(v) for v in VEHICLES])
    assert world.seal(keys.vehicle_detections(F, "U2"), b"{}") is not None
    assert open_envelope(world.seal(keys.vehicle_detections(F, "U2"), b"{}") or b"")[0] == "sensor:U2"
    assert world.seal(keys.gcs_command(F), b"{}") is None
    assert _ch(keydir, "U1").seal(keys.vehicle_state(F, "U2"), b"{}") is None


# ------------------------------------------------------------------------------------------ MemoryBus
def test_memory_bus_runs_the_same_envelope(keydir: Path) -> None:
    bus = MemoryBus(wire=True)
    u1 = bus.endpoint("U1", security=_ch(keydir, "U1"))
    u2 = bus.endpoint("U2", security=_ch(keydir, "U2"))
    outsider = bus.endpoint("X")
    u2.publish(keys.vehicle_state(F, "U2"), _state("U2"))
    outsider.publish(keys.gcs_command(F), Command("gcs", 1, 1.0, "return", None))
    u2.publish(keys.vehicle_state(F, "U1"), _state("U1"))  # not its key: nothing leaves
    got = u1.drain()
    assert got == [_state("U2")]
    assert u1.security is not None and u1.security.rejected["unsigned"] == 1
    assert bus.stats.rejected == 1 and bus.stats.publish_refused == 1
    u2.drain()
    outsider.drain()
    st = bus.stats
    assert st.sent + st.duplicated == (st.delivered + st.dropped_out_of_range + st.dropped_loss
                                       + st.malformed + st.rejected)


def _plan(sender: str, tasks: tuple[str, ...] = ("A1",)) -> PlanSummary:
    legs = (PlanLeg((0.0, 0.0, 100.0), 1.0, "mapping", "A1"),
            PlanLeg((500.0, 0.0, 100.0), 30.0, "mapping", "A1"))
    return PlanSummary(sender, 4, 1.0, 2, tasks, legs, 29.0, 1.0)


def test_a_relayed_plan_travels_with_its_members_own_signature_and_nothing_else_passes(keydir: Path) -> None:
    """U2 relays U1's plan to U3: U3 takes it only as U1 signed it. A plan U2 never got from U1 (made
    up, or changed) is not sent at all; a seal that is not U1's over that plan, or none, is refused."""
    bus = MemoryBus(wire=True)
    u1, u2, u3 = (bus.endpoint(v, security=_ch(keydir, v)) for v in ("U1", "U2", "U3"))
    plan = _plan("U1")
    u1.publish(keys.vehicle_plan(F, "U1"), plan)
    assert u2.drain() == [plan] and u3.drain() == [plan]
    relay_key = keys.key_for(F, PlanRelay("U2", 1, 5.0, plan))
    assert relay_key == f"comap/v1/{F}/vehicle/U2/relay"
    u2.publish(relay_key, PlanRelay("U2", 1, 5.0, plan))
    (got,) = u3.drain()
    assert isinstance(got, PlanRelay) and got.plan == plan and got.seal is not None
    assert u3.security is not None and sum(u3.security.rejected.values()) == 0
    # U3 verified it, so it can relay it on (the same signature: U1's words, multi-hop)
    u3.publish(keys.key_for(F, PlanRelay("U3", 1, 6.0, plan)), PlanRelay("U3", 1, 6.0, plan))
    (again,) = u1.drain()[-1:]
    assert isinstance(again, PlanRelay) and again.seal == got.seal
    # U2 cannot relay a plan U1 did not send: made up, or changed on the way
    refused = bus.stats.publish_refused
    u2.publish(relay_key, PlanRelay("U2", 2, 7.0, _plan("U1", ("A1", "A2"))))
    assert bus.stats.publish_refused == refused + 1 and u3.drain() == []
    # a compromised U2 that puts its own envelope round a forged relay: refused by the receiver
    u2_cred = _cred(keydir, "U2")
    rx = _ch(keydir, "U3")
    seq = int(Clock()() * 1e6)
    forged_plan = _plan("U1", ("A2",))
    for n, relay in enumerate((PlanRelay("U2", 3, 8.0, forged_plan, got.seal),  # U1's seal, another plan
                               PlanRelay("U2", 4, 8.0, forged_plan),  # no seal
                               PlanRelay("U2", 5, 8.0, forged_plan, RelaySeal(seq, bytes(64))))):
        env = seal_envelope(u2_cred, relay_key, seq + n, encode(relay))
        opened = rx.open(relay_key, env)
        assert opened is not None and not rx.check_message(opened[0], relay_key, relay)
    assert dict(rx.rejected) == {"bad_signature": 2, "unsigned": 1}
    # a relay of U2's own plan, or one relayed in U3's name, is no relay
    rx2 = _ch(keydir, "U1")
    own = PlanRelay("U2", 6, 9.0, _plan("U2"))
    assert rx2.open(relay_key, seal_envelope(u2_cred, relay_key, seq + 10, encode(own))) is not None
    assert not rx2.check_message("U2", relay_key, own)
    assert not rx2.check_message("U2", relay_key, PlanRelay("U3", 7, 9.0, plan, got.seal))
    assert dict(rx2.rejected) == {"unsigned": 1, "unauthorised": 1}


# ------------------------------------------------------------------------------------------ semantics
def _rec(tid: str, holder: str | None, status: str = "open", epoch: int = 0, rev: int = 0,
         origin: str = "U1") -> TaskRecord:
    return TaskRecord(tid, origin, epoch, rev, holder, 10.0 if status == "open" else -math.inf, status)  # type: ignore[arg-type]


def test_auction_refuses_outsiders_forged_done_and_claims_in_anothers_name() -> None:
    a = Auction("U1", lambda t: 100.0)
    a.set_fleet(["U2", "U3"])
    info = TaskInfo("K1", (1.0, 1.0, 0.0), frozenset({"rgb"}), 50.0, 10.0, "U1", 0.0)
    a.on_discover(info, 0.0)
    assert a.held_tasks() == ["K1"]
    forged = MarketState("U2", 1, 1.0, (_rec("K1", "U2", "done", rev=5),),
                         (ClaimRecord("K1", "U1", 0, "U9", 1.0, 1.0),), ())
    a.on_message(forged, 1.0)
    a.on_message(MarketState("U9", 1, 1.0, (_rec("K2", "U9"),), (), ()), 1.0)
    a.on_message(Claim("U3", 2, 1.0, "U1", ClaimRecord("K1", "U1", 0, "U2", 1.0, 1.0)), 1.0)
    a.on_message(MarketState("U2", 2, 1.0, (_rec("K7", "U1", "done", origin="U3"),), (), ()), 1.0)
    assert a.held_tasks() == ["K1"] and a.status("K1") == "open"  # still mine, still to measure
    assert a.record("K2") is None and a.record("K7") is None  # nobody measured K7 in my name
    assert a.stats.refused == Counter({"not_the_writer": 2, "unknown_vehicle": 1, "unknown_sender": 1,
                                       "claim_not_own": 1})


def test_a_genuine_hand_over_still_goes_through() -> None:
    a = Auction("U2", lambda t: 100.0)
    a.set_fleet(["U1"])
    a.on_message(MarketState("U1", 1, 1.0, (_rec("K1", "U1"),), (), ()), 1.0)
    a.on_message(MarketState("U1", 2, 2.0, (_rec("K1", "U2", epoch=1),), (), ()), 2.0)
    assert a.holder("K1") == "U2" and sum(a.stats.refused.values()) == 0


def test_intake_drops_a_reading_in_another_vehicles_name() -> None:
    det = keys.vehicle_detections(F, "U1")
    c: Counter[str] = Counter()
    inbox, kts, _ = split_inbox([(det, _ann("world", "K5")), (det, _ann("U2", "K6", by="U2"))], "U1", c,
                                fleet={"U2", "U3"})
    assert [k.id for k in kts] == ["K5"] and inbox == []
    assert c["foreign_readings"] == 1


# ------------------------------------------------------------------------------------------ command lines
def test_companion_refuses_to_join_unauthenticated(capsys: pytest.CaptureFixture[str]) -> None:
    code = companion_main(["--scenario", "builtin:paper-4x12", "--vehicle", "U1",
                           "--zenoh-listen", "tcp/127.0.0.1:1"])
    assert code == 2
    assert "--keys DIR" in capsys.readouterr().err


def test_gcs_keys_init_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    main = gcs_main
    assert main(["keys", "init", "--fleet", "f", "--vehicles", "U1,U2", "--output", str(tmp_path)]) == 0
    assert (tmp_path / "U2.identity.json").exists()
    assert main(["keys", "init", "--fleet", "f", "--vehicles", "U1,U2", "--output", str(tmp_path)]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["keys", "init", "--fleet", "f", "--vehicles", "U1,U2", "--output", str(tmp_path),
                 "--rotate", "U7"]) == 2
    assert "U7" in capsys.readouterr().err
