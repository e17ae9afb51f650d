"""A split mesh, both sides at once: each side thinks the other lost and takes its tasks over; when the
mesh heals the market must come back to one holder per task, and a key target measured by either
side is measured once (docs/auction.md "Losing a member", "A split mesh and its fork")."""

from __future__ import annotations

from collections.abc import Iterable

from msgspec.structs import replace

from common.messages import MarketState, TaskInfo
from companion.auction import Auction

TASK = TaskInfo("K1", (0.0, 0.0, 0.0), frozenset(), 50.0, 30.0, "U1", 0.0)
FLEET = ("U1", "U2", "U3", "U4")


def _market(bids: dict[str, float]) -> dict[str, Auction]:
    return {v: Auction(v, lambda t, v=v: bids[v]) for v in bids}  # type: ignore[misc]


def _round(auctions: dict[str, Auction], now: float, groups: Iterable[Iterable[str]] | None = None) -> None:
    """One tick of every auction; a message reaches every auction of the sender's group (all: no split)."""
    side = {v: i for i, g in enumerate(groups or [auctions]) for v in g}
    out = {vid: a.tick(now) for vid, a in auctions.items()}
    for vid, msgs in out.items():
        for msg in msgs:
            for rid, a in auctions.items():
                if rid != vid and side.get(rid) == side.get(vid):
                    a.on_message(msg, now)


def _holders(auctions: dict[str, Auction]) -> list[str]:
    return [v for v, a in auctions.items() if "K1" in a.held_tasks()]


def _split(auctions: dict[str, Auction], groups: list[set[str]], t0: float, rounds: int,
           lose: bool = True) -> float:
    """Split the fleet into ``groups``; each side (if ``lose``) finds the others lost. Returns the time."""
    if lose:
        for g in groups:
            for v in g:
                auctions[v].set_lost(set(auctions) - g)
    t = t0
    for _ in range(rounds):
        _round(auctions, t, groups)
        t += 1.0
    return t


def _heal(auctions: dict[str, Auction], t: float, rounds: int = 6) -> float:
    for a in auctions.values():
        a.set_lost(())
    for _ in range(rounds):
        _round(auctions, t)
        t += 1.0
    return t


def _held_by_u3() -> tuple[dict[str, Auction], float]:
    """U1 finds K1, U3 (the best bidder) wins it; the mesh is whole."""
    auctions = _market({"U1": 300.0, "U2": 250.0, "U3": 100.0, "U4": 200.0})
    auctions["U1"].on_discover(TASK, 0.0)
    t = 0.0
    for _ in range(6):
        _round(auctions, t)
        t += 1.0
    assert _holders(auctions) == ["U3"]
    return auctions, t


def test_a_target_measured_by_the_cut_off_side_is_measured_once_after_the_split_heals() -> None:
    auctions, t = _held_by_u3()
    groups = [{"U1", "U2"}, {"U3", "U4"}]
    t = _split(auctions, groups, t, 4)
    # U1's side took K1 over (U3 is lost to it), U3 measured it meanwhile: two believers while apart
    assert set(_holders(auctions)) == {"U3", "U2"}
    assert auctions["U3"].lock("K1", t) and auctions["U3"].complete("K1", t + 1.0)
    t = _heal(auctions, t + 2.0)
    # one round of gossip settles the fork: done everywhere, nobody flies it again
    assert _holders(auctions) == []
    for v, a in auctions.items():
        assert a.status("K1") == "done" and a.holder("K1") == "U3", v
    assert sum(a.stats.forks_settled for a in auctions.values()) >= 2


def test_a_lock_taken_after_the_split_outranks_the_other_sides_take_over() -> None:
    auctions, t = _held_by_u3()
    t = _split(auctions, [{"U1", "U2"}, {"U3", "U4"}], t, 4)
    assert auctions["U3"].lock("K1", t)  # U3 is on its orbit when the mesh heals
    t = _heal(auctions, t + 1.0)
    assert _holders(auctions) == ["U3"]
    assert all(a.status("K1") == "locked" and a.holder("K1") == "U3" for a in auctions.values())
    assert not auctions["U2"].lock("K1", t)  # the taker may not start the orbit
    auctions["U3"].complete("K1", t)
    _heal(auctions, t + 1.0, rounds=3)
    assert all(a.status("K1") == "done" for a in auctions.values())


def test_a_lone_vehicle_that_waited_the_split_out_yields_to_the_take_over() -> None:
    # U3 alone on its side sees the three others fall silent together (a split: it loses nobody);
    # the three lose U3 and take K1 over. Healed, K1 has one holder, whoever heard whom
    auctions, t = _held_by_u3()
    groups = [{"U1", "U2", "U4"}, {"U3"}]
    for v in groups[0]:
        auctions[v].set_lost({"U3"})
    t = _split(auctions, groups, t, 4, lose=False)
    assert set(_holders(auctions)) == {"U3", "U4"}
    for _ in range(8):
        t = _heal(auctions, t, rounds=1)
        if len(_holders(auctions)) == 1:
            break
    assert len(_holders(auctions)) == 1
    held = _holders(auctions)[0]
    assert all(a.holder("K1") == held for a in auctions.values())
    # ... and the ordinary market then moves it back to the best bidder
    t = _heal(auctions, t, rounds=8)
    assert _holders(auctions) == ["U3"]


def test_a_key_target_whose_orbit_a_lost_member_had_started_is_taken_over() -> None:
    auctions, t = _held_by_u3()
    assert auctions["U3"].lock("K1", t)
    t = _heal(auctions, t + 1.0, rounds=2)
    dead = auctions.pop("U3")  # U3 dies on its orbit: the survivors lose it
    for a in auctions.values():
        a.set_lost({"U3"})
    for _ in range(6):
        _round(auctions, t)
        t += 1.0
    assert _holders(auctions) == ["U4"]  # the best survivor
    assert auctions["U4"].lock("K1", t)
    assert dead.status("K1") == "locked"


def test_a_lost_holders_target_is_taken_over_only_once_its_own_plan_had_it_done() -> None:
    # U3's last plan had K1 measured by t = 40 (the agent passes that, plus lost_after_s, as the wait):
    # cut off, it measures it on time, so the other side never flies it; really lost, it is taken then
    auctions, t = _held_by_u3()
    groups = [{"U1", "U2"}, {"U3", "U4"}]
    for g in groups:
        for v in g:
            auctions[v].set_lost(set(auctions) - g, {"K1": 40.0} if "U3" not in g else None)
    t = _split(auctions, groups, t, 10, lose=False)
    assert _holders(auctions) == ["U3"] and t < 40.0
    assert auctions["U3"].lock("K1", t) and auctions["U3"].complete("K1", t + 1.0)
    _heal(auctions, t + 2.0)
    assert _holders(auctions) == [] and all(a.status("K1") == "done" for a in auctions.values())
    assert sum(a.stats.lost_takeovers for a in auctions.values()) == 0

    auctions, t = _held_by_u3()
    for v in ("U1", "U2", "U4"):
        auctions[v].set_lost({"U3"}, {"K1": 40.0})
    groups = [{"U1", "U2", "U4"}, {"U3"}]
    t = _split(auctions, groups, t, 10, lose=False)
    assert _holders(auctions) == ["U3"]  # still waiting
    _split(auctions, groups, 40.0, 4, lose=False)
    assert set(_holders(auctions)) == {"U3", "U4"}  # taken over by the best survivor once due


def _fork() -> tuple[dict[str, Auction], float]:
    """U3 holds K1 (epoch 1). Cut off, U1 finds U3 lost and writes epoch 2 naming itself; meanwhile U3,
    its plan worse, grants K1 to U2: epoch 2 as well, naming U2, who measures it. Still split."""
    bids = {"U1": 200.0, "U2": 250.0, "U3": 100.0, "U4": 300.0}
    auctions = _market(bids)
    auctions["U4"].on_discover(replace(TASK, discovered_by="U4"), 0.0)
    t = 0.0
    for _ in range(6):
        _round(auctions, t)
        t += 1.0
    assert _holders(auctions) == ["U3"]
    bids["U3"] = 400.0
    auctions["U1"].set_lost({"U3"})
    t = _split(auctions, [{"U2", "U3", "U4"}, {"U1"}], t, 4, lose=False)
    assert set(_holders(auctions)) == {"U1", "U2"}
    assert auctions["U2"].record("K1").epoch == auctions["U1"].record("K1").epoch  # type: ignore[union-attr]
    assert auctions["U2"].lock("K1", t) and auctions["U2"].complete("K1", t + 1.0)
    return auctions, t


def test_a_done_by_the_grantee_outranks_a_take_over_of_the_same_epoch() -> None:
    # healed, U2's done (heard from U2 itself) settles the fork for U1, whose lower id would win a tie
    # of two open records: K1 is measured once, nobody flies it again
    auctions, t = _fork()
    auctions["U1"].set_lost(())
    t = _heal(auctions, t + 2.0)
    assert _holders(auctions) == []
    for v, a in auctions.items():
        assert a.status("K1") == "done" and a.holder("K1") == "U2", v
    assert not auctions["U1"].lock("K1", t)  # U1 does not start it again


def _done_relayed_by(relayer: str) -> tuple[dict[str, Auction], float]:
    """The fork, with U2's done reaching U1 only inside ``relayer``'s gossip."""
    auctions, t = _fork()
    t = _split(auctions, [{"U2", "U3", "U4"}, {"U1"}], t + 2.0, 3, lose=False)
    done = auctions[relayer].record("K1")
    assert done is not None and done.status == "done" and done.holder == "U2"
    auctions["U1"].on_message(MarketState(relayer, 999, t, (done,), (), ()), t)
    return auctions, t


def test_a_same_epoch_done_relayed_in_the_grantees_name_does_not_settle_the_fork() -> None:
    # a relayer could have forged it (records carry the relayer's signature, not their writer's),
    # so U1 keeps K1
    auctions, _ = _done_relayed_by("U4")
    assert _holders(auctions) == ["U1"] and auctions["U1"].stats.refused["not_the_writer"] >= 1


def test_a_same_epoch_done_relayed_by_the_granter_settles_the_fork() -> None:
    # U3, the holder U1 took the chain over from, is the epoch's other writer (it granted the epoch
    # to U2), so its word settles the fork
    auctions, _ = _done_relayed_by("U3")
    assert _holders(auctions) == [] and auctions["U1"].status("K1") == "done"
