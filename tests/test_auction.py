"""Scripted protocol tests of the local auction (Alg. 1 over a lossy mesh), fake time throughout."""

from __future__ import annotations

import math

from test_auction_net import Net, complete_graph, line_graph, task_info

from common.messages import Claim, ClaimRecord, Grant, MarketState, Reject, Release, TaskAnnouncement
from companion.auction import Auction, AuctionParams, Lost, Won, beats

INF = math.inf


def table(bids: dict[str, dict[str, float]]):  # type: ignore[no-untyped-def]
    return lambda v, t: bids[v][t.task_id]


def run(net: Net, edges, rounds: int) -> None:  # type: ignore[no-untyped-def]
    for _ in range(rounds):
        net.step(edges)


# ------------------------------------------------------------------------------------------ the rule


def test_lower_total_time_wins_and_equal_bids_break_by_lower_id() -> None:
    assert beats(10.0, "U2", 12.0, "U1")
    assert not beats(12.0, "U2", 10.0, "U1")
    assert beats(10.0, "U1", 10.0, "U2")
    assert not beats(10.0, "U2", 10.0, "U1")


def test_unable_never_takes_unable_holder_always_loses_locked_never_moves() -> None:
    assert not beats(INF, "U1", 5.0, "U2")
    assert beats(1e9, "U2", INF, "U1")
    assert not beats(-1e9, "U1", -INF, "U2")


def test_hysteresis_requires_a_real_gain() -> None:
    assert not beats(9.5, "U1", 10.0, "U2", min_gain_s=1.0)
    assert beats(8.9, "U1", 10.0, "U2", min_gain_s=1.0)


# -------------------------------------------------------------------------------------- discovery


def test_discoverer_holds_at_its_own_bid_and_announces() -> None:
    a = Auction("U1", lambda t: 42.0)
    a.on_discover(task_info("D1", "U1"), 0.0)
    assert a.held_tasks() == ["D1"]
    assert a.price("D1") == 42.0
    events = a.pop_events()
    assert [type(e) for e in events] == [Won] and events[0].price_s == 42.0
    out = a.tick(0.0)
    assert any(isinstance(m, TaskAnnouncement) for m in out)
    market = [m for m in out if isinstance(m, MarketState)]
    assert market and market[0].records[0].holder == "U1"


def test_unable_discoverer_holds_at_infinity() -> None:
    a = Auction("U1", lambda t: INF)
    a.on_discover(task_info("D1", "U1"), 0.0)
    assert a.holder("D1") == "U1" and a.price("D1") == INF


def test_discovering_a_known_task_again_changes_nothing() -> None:
    a = Auction("U1", lambda t: 5.0)
    a.on_discover(task_info("D1", "U1"), 0.0)
    a.tick(0.0)
    a.on_discover(task_info("D1", "U1"), 1.0)
    assert list(a.chains("D1")) == ["U1"] and a.record("D1").rev == 0  # type: ignore[union-attr]


# --------------------------------------------------------------------------------------- scripted


def test_two_vehicle_trade_moves_the_task_to_the_cheaper_vehicle_exactly_once() -> None:
    ids = ["U1", "U2"]
    net = Net(ids, table({"U1": {"D1": 100.0}, "U2": {"D1": 60.0}}))
    net.discover("U1", task_info("D1", "U1"))
    run(net, complete_graph(ids), 8)
    assert net.nodes["U1"].holder("D1") == net.nodes["U2"].holder("D1") == "U2"
    assert net.nodes["U2"].held_tasks() == ["D1"] and net.nodes["U1"].held_tasks() == []
    assert net.nodes["U2"].price("D1") == 60.0
    assert net.nodes["U1"].stats.grants == 1 and net.nodes["U2"].stats.grants == 0
    assert net.agent_view == {"U1": set(), "U2": {"D1"}}
    assert not net.violations


def test_the_holder_refuses_a_claim_that_its_fresh_bid_beats() -> None:
    """The claimant saw a stale price; the holder re-queries its own bid and says no, with the record."""
    bid = {"U1": 100.0}
    a = Auction("U1", lambda t: bid["U1"])
    a.on_discover(task_info("D1", "U1"), 0.0)
    a.tick(0.0)
    bid["U1"] = 40.0  # the holder's plan changed: it is now cheap
    b = Auction("U2", lambda t: 60.0)
    for m in a.market_state(0.5).records:
        b._merge_record(m)  # U2 saw the old price 100 (a stale gossip)
    b._learn(task_info("D1", "U1"))
    claims = [m for m in b.tick(1.0) if isinstance(m, Claim)]
    assert claims and claims[0].to == "U1"
    a.on_message(claims[0], 1.0)
    out = a.tick(1.0)
    assert not any(isinstance(m, Grant) for m in out)
    rejects = [m for m in out if isinstance(m, Reject)]
    assert rejects and rejects[0].record.price_s == 40.0
    b.on_message(rejects[0], 1.1)
    assert not any(isinstance(m, Claim) for m in b.tick(2.0))
    assert a.holder("D1") == "U1" and b.holder("D1") == "U1"


def test_a_duplicated_claim_is_granted_once_and_a_late_duplicate_grant_is_harmless() -> None:
    a = Auction("U1", lambda t: 100.0)
    b = Auction("U2", lambda t: 50.0)
    a.on_discover(task_info("D1", "U1"), 0.0)
    for m in a.tick(0.0):
        b.on_message(m, 0.0)
    claim = next(m for m in b.tick(1.0) if isinstance(m, Claim))
    a.on_message(claim, 1.0)
    a.on_message(claim, 1.0)
    grants = [m for m in a.tick(1.0) if isinstance(m, Grant)]
    assert len(grants) == 1 and grants[0].record.epoch == 1
    a.on_message(claim, 2.0)  # a late duplicate of the claim: the epoch is gone
    assert not any(isinstance(m, Grant) and m.record.epoch > 1 for m in a.tick(2.0))
    b.on_message(grants[0], 2.0)
    b.on_message(grants[0], 3.0)
    assert b.held_tasks() == ["D1"]
    assert [type(e) for e in b.pop_events()] == [Won]
    assert [type(e) for e in a.pop_events()] == [Won, Lost]


def test_the_old_holder_stops_holding_at_the_grant_and_the_claimant_holds_only_on_the_grant() -> None:
    a = Auction("U1", lambda t: 100.0)
    b = Auction("U2", lambda t: 50.0)
    a.on_discover(task_info("D1", "U1"), 0.0)
    for m in a.tick(0.0):
        b.on_message(m, 0.0)
    claim = next(m for m in b.tick(1.0) if isinstance(m, Claim))
    assert b.held_tasks() == []  # claiming is not holding
    a.on_message(claim, 1.0)
    a.tick(1.0)  # the grant is lost on the way
    assert a.held_tasks() == [] and b.held_tasks() == []  # in flight: nobody executes it
    assert a.holder("D1") == "U2"  # ... but it is not lost: the record names U2
    market = a.market_state(2.0)  # gossip carries the grant
    b.on_message(market, 2.0)
    assert b.held_tasks() == ["D1"]


def test_three_vehicle_chain_reaches_the_far_best_bidder_multi_hop() -> None:
    """U1 - U2 - U3 in a line; U1 finds it, U3 is best but never hears U1 directly; U2 is worst."""
    ids = ["U1", "U2", "U3"]
    net = Net(ids, table({"U1": {"D1": 100.0}, "U2": {"D1": 200.0}, "U3": {"D1": 50.0}}))
    net.discover("U1", task_info("D1", "U1"))
    run(net, line_graph(ids), 15)
    assert {n.holder("D1") for n in net.nodes.values()} == {"U3"}
    assert net.nodes["U3"].held_tasks() == ["D1"]
    assert net.nodes["U1"].held_tasks() == [] and net.nodes["U2"].held_tasks() == []
    assert not net.violations


def test_an_unable_discoverer_hands_off_to_the_able_vehicle() -> None:
    ids = ["U1", "U2", "U3"]
    net = Net(ids, table({"U1": {"D1": INF}, "U2": {"D1": INF}, "U3": {"D1": 300.0}}))
    net.discover("U1", task_info("D1", "U1"))
    net.step(set())
    assert net.nodes["U1"].held_tasks() == ["D1"]  # holds it at +inf while nobody able is near
    run(net, set(), 5)
    assert net.nodes["U1"].held_tasks() == ["D1"]
    run(net, line_graph(ids), 15)
    assert {n.holder("D1") for n in net.nodes.values()} == {"U3"}
    assert net.nodes["U3"].price("D1") == 300.0
    assert not net.violations


def test_nobody_able_means_the_discoverer_keeps_it_at_infinity() -> None:
    ids = ["U1", "U2"]
    net = Net(ids, table({"U1": {"D1": INF}, "U2": {"D1": INF}}))
    net.discover("U2", task_info("D1", "U2"))
    run(net, complete_graph(ids), 10)
    assert {n.holder("D1") for n in net.nodes.values()} == {"U2"}
    assert net.nodes["U1"].price("D1") == INF


def test_two_islands_double_discovery_ends_with_one_holder_the_better_bidder() -> None:
    """U1+U2 and U3+U4 find D1 apart; once they meet, one chain survives and the best bid holds it."""
    ids = ["U1", "U2", "U3", "U4"]
    bids = {"U1": {"D1": 90.0}, "U2": {"D1": 80.0}, "U3": {"D1": 70.0}, "U4": {"D1": 75.0}}
    net = Net(ids, table(bids))
    west = {frozenset(("U1", "U2"))}
    east = {frozenset(("U3", "U4"))}
    net.discover("U1", task_info("D1", "U1"))
    net.discover("U4", task_info("D1", "U4"))
    run(net, west | east, 10)
    assert net.nodes["U2"].holder("D1") == "U2" and net.nodes["U3"].holder("D1") == "U3"
    assert sorted(v for v, n in net.nodes.items() if n.held_tasks()) == ["U2", "U3"]  # both believe
    run(net, west | east | {frozenset(("U2", "U3"))}, 20)
    assert {n.holder("D1") for n in net.nodes.values()} == {"U3"}
    assert [v for v, n in net.nodes.items() if n.held_tasks()] == ["U3"]
    # U3 held the losing chain (origin U4 > U1): it took the winning chain by claim, no flicker
    assert net.nodes["U3"].chains("D1")["U4"].status == "abandoned"
    assert [type(e) for e in net.events["U3"]] == [Won]  # won once in its island, never lost
    assert [type(e) for e in net.events["U2"]] == [Won, Lost]
    assert not net.violations


def test_two_islands_where_the_winning_chain_holder_is_better_keeps_it() -> None:
    ids = ["U1", "U2"]
    net = Net(ids, table({"U1": {"D1": 50.0}, "U2": {"D1": 70.0}}))
    net.discover("U1", task_info("D1", "U1"))
    net.discover("U2", task_info("D1", "U2"))
    run(net, set(), 3)
    run(net, complete_graph(ids), 10)
    assert {n.holder("D1") for n in net.nodes.values()} == {"U1"}
    assert net.nodes["U2"].held_tasks() == []
    assert net.agent_view == {"U1": {"D1"}, "U2": set()}
    releases = net.nodes["U2"].stats.releases
    assert releases == 1


def test_a_locked_task_does_not_move_even_to_a_far_better_bidder() -> None:
    ids = ["U1", "U2"]
    net = Net(ids, table({"U1": {"D1": 500.0}, "U2": {"D1": 10.0}}))
    net.discover("U1", task_info("D1", "U1"))
    assert net.lock("U1", "D1")
    run(net, complete_graph(ids), 10)
    assert {n.holder("D1") for n in net.nodes.values()} == {"U1"}
    assert net.nodes["U2"].price("D1") == -INF
    assert net.nodes["U1"].stats.grants == 0
    assert net.complete("U1", "D1")
    run(net, complete_graph(ids), 3)
    assert net.nodes["U2"].status("D1") == "done" and net.nodes["U1"].held_tasks() == []
    assert not net.violations


def test_lock_is_refused_to_a_vehicle_that_does_not_hold_the_task() -> None:
    ids = ["U1", "U2"]
    net = Net(ids, table({"U1": {"D1": 500.0}, "U2": {"D1": 10.0}}))
    net.discover("U1", task_info("D1", "U1"))
    run(net, complete_graph(ids), 8)
    assert not net.lock("U1", "D1")
    assert net.lock("U2", "D1")


def test_a_locked_chain_beats_an_open_one_when_islands_meet() -> None:
    """U2 (island east) already started measuring its own discovery; U1's open chain must give way."""
    ids = ["U1", "U2"]
    net = Net(ids, table({"U1": {"D1": 10.0}, "U2": {"D1": 90.0}}))
    net.discover("U1", task_info("D1", "U1"))
    net.discover("U2", task_info("D1", "U2"))
    assert net.lock("U2", "D1")
    run(net, set(), 3)
    run(net, complete_graph(ids), 10)
    assert {n.holder("D1") for n in net.nodes.values()} == {"U2"}
    assert net.nodes["U1"].held_tasks() == []
    assert not net.lock("U1", "D1")


def test_lock_is_refused_when_another_vehicle_is_known_to_execute_it() -> None:
    a = Auction("U1", lambda t: 10.0)
    a.on_discover(task_info("D1", "U1"), 0.0)
    b = Auction("U2", lambda t: 90.0)
    b.on_discover(task_info("D1", "U2"), 0.0)
    assert b.lock("D1")
    a.on_message(b.market_state(1.0), 1.0)
    assert not a.lock("D1")  # U1 still holds its own (losing) chain, but must not start measuring


def test_rebidding_moves_the_task_when_the_holders_plan_gets_worse() -> None:
    ids = ["U1", "U2"]
    bids = {"U1": {"D1": 50.0}, "U2": {"D1": 80.0}}
    net = Net(ids, table(bids))
    net.discover("U1", task_info("D1", "U1"))
    run(net, complete_graph(ids), 6)
    assert net.nodes["U2"].holder("D1") == "U1"
    bids["U1"]["D1"] = 120.0  # U1 got a long detour: its total time went up
    run(net, complete_graph(ids), 8)
    assert {n.holder("D1") for n in net.nodes.values()} == {"U2"}
    assert net.nodes["U1"].price("D1") == 80.0


def test_hysteresis_keeps_the_task_when_the_gain_is_too_small() -> None:
    ids = ["U1", "U2"]
    net = Net(ids, table({"U1": {"D1": 50.0}, "U2": {"D1": 49.5}}), params=AuctionParams(min_gain_s=1.0))
    net.discover("U1", task_info("D1", "U1"))
    run(net, complete_graph(ids), 8)
    assert {n.holder("D1") for n in net.nodes.values()} == {"U1"}


def test_the_release_names_the_winning_chain() -> None:
    a = Auction("U1", lambda t: 50.0)
    b = Auction("U2", lambda t: 70.0)
    a.on_discover(task_info("D1", "U1"), 0.0)
    b.on_discover(task_info("D1", "U2"), 0.0)
    b.on_message(a.market_state(0.0), 0.0)
    rel = [m for m in b.tick(1.0) if isinstance(m, Release)]
    assert rel and rel[0].superseded_by == "U1" and rel[0].record.holder is None
    assert [type(e) for e in b.pop_events()] == [Won, Lost]


def test_the_agent_may_use_its_own_sequence_numbers() -> None:
    counter = iter(range(1000, 2000))
    a = Auction("U1", lambda t: 5.0, seq_source=lambda: next(counter))
    a.on_discover(task_info("D1", "U1"), 0.0)
    seqs = [m.seq for m in a.tick(0.0)]
    assert seqs == sorted(seqs) and seqs[0] >= 1000


# ------------------------------------------------------------------- an unable holder out of reach


def _deliver(msgs, to: Auction, now: float) -> None:  # type: ignore[no-untyped-def]
    for m in msgs:
        to.on_message(m, now)


def test_an_able_vehicle_takes_over_a_task_whose_unable_holder_is_out_of_reach() -> None:
    bids = {"U1": {"D1": INF}, "U2": {"D1": 50.0}}
    a1 = Auction("U1", lambda t: bids["U1"][t.task_id], AuctionParams(takeover_after_s=20.0))
    a2 = Auction("U2", lambda t: bids["U2"][t.task_id], AuctionParams(takeover_after_s=20.0))
    a1.on_discover(task_info("D1", "U1"), 0.0)
    _deliver(a1.tick(0.0), a2, 0.0)  # U2 hears of D1 once, then U1 is out of reach
    for t in range(1, 20):
        a2.tick(float(t))
        assert a2.held_tasks() == []  # a claim is outstanding: the holder might still grant it
    a2.tick(21.0)
    assert a2.held_tasks() == ["D1"] and a2.stats.takeovers == 1
    assert any(isinstance(e, Won) for e in a2.pop_events())
    # the two meet again: the unable holder gives up its chain, U2 keeps the task, nobody else holds it
    for t in range(22, 30):
        _deliver(a2.tick(float(t)), a1, float(t))
        _deliver(a1.tick(float(t)), a2, float(t))
    assert a1.held_tasks() == [] and a2.held_tasks() == ["D1"]
    assert a1.holder("D1") == a2.holder("D1") == "U2"
    assert any(isinstance(e, Lost) for e in a1.pop_events())


def test_no_takeover_while_the_unable_holder_answers() -> None:
    bids = {"U1": {"D1": INF}, "U2": {"D1": 50.0}}
    a1 = Auction("U1", lambda t: bids["U1"][t.task_id])
    a2 = Auction("U2", lambda t: bids["U2"][t.task_id])
    a1.on_discover(task_info("D1", "U1"), 0.0)
    for t in range(0, 40):
        _deliver(a1.tick(float(t)), a2, float(t))
        _deliver(a2.tick(float(t)), a1, float(t))
    assert a2.held_tasks() == ["D1"] and a2.stats.takeovers == 0  # an ordinary grant
    rec = a2.record("D1")
    assert rec is not None and rec.origin == "U1"


# ------------------------------------------------------------------ a grant its grantee never hears


def test_a_grant_the_grantee_never_hears_goes_back_to_the_granter() -> None:
    """U2 claims, U1 grants, then U2 is out of reach before the grant or any gossip naming it arrives.
    Without a check both believe the other holds the task and nobody flies it: U1 takes it back."""
    params = AuctionParams(grant_confirm_s=30.0)
    a = Auction("U1", lambda t: 100.0, params)
    b = Auction("U2", lambda t: 50.0, params)
    a.on_discover(task_info("D1", "U1"), 0.0)
    _deliver(a.tick(0.0), b, 0.0)
    _deliver([m for m in b.tick(1.0) if isinstance(m, Claim)], a, 1.0)
    grant = next(m for m in a.tick(1.0) if isinstance(m, Grant))  # lost on the way, like all that follows
    assert a.holder("D1") == "U2" and b.holder("D1") == "U1"  # the split belief: nobody holds it
    for t in range(2, 31):
        a.tick(float(t))
        assert a.held_tasks() == []  # within the confirmation time the grant may still arrive
    a.tick(32.0)
    assert a.held_tasks() == ["D1"] and a.stats.grants_revoked == 1
    assert any(isinstance(e, Won) for e in a.pop_events())
    assert b.holder("D1") == "U1"  # now true
    # the stale grant reaching U2 later changes nothing: the revocation outranks it once heard
    b.on_message(grant, 33.0)
    _deliver(a.tick(34.0), b, 34.0)
    assert a.held_tasks() == ["D1"] and b.held_tasks() == []
    assert a.holder("D1") == b.holder("D1") == "U1"


def test_a_grantee_that_learnt_the_grant_late_yields_to_the_revocation() -> None:
    params = AuctionParams(grant_confirm_s=30.0)
    a = Auction("U1", lambda t: 100.0, params)
    b = Auction("U2", lambda t: 50.0, params)
    a.on_discover(task_info("D1", "U1"), 0.0)
    _deliver(a.tick(0.0), b, 0.0)
    _deliver([m for m in b.tick(1.0) if isinstance(m, Claim)], a, 1.0)
    grant = next(m for m in a.tick(1.0) if isinstance(m, Grant))
    for t in range(2, 33):
        a.tick(float(t))
    assert a.held_tasks() == ["D1"]
    b.on_message(grant, 33.0)  # a relay delivers the grant after U1 took it back, before the revocation
    assert b.held_tasks() == ["D1"]
    _deliver(a.tick(34.0), b, 34.0)
    assert b.held_tasks() == [] and a.holder("D1") == b.holder("D1") == "U1"
    assert any(isinstance(e, Lost) for e in b.pop_events())


def test_a_grant_the_grantee_confirms_is_never_taken_back() -> None:
    params = AuctionParams(grant_confirm_s=5.0)
    a = Auction("U1", lambda t: 100.0, params)
    b = Auction("U2", lambda t: 50.0, params)
    a.on_discover(task_info("D1", "U1"), 0.0)
    for t in range(0, 3):
        _deliver(a.tick(float(t)), b, float(t))
        _deliver(b.tick(float(t)), a, float(t))
    assert b.held_tasks() == ["D1"]
    for t in range(3, 40):  # then apart for long: the grant was confirmed, U1 never takes it back
        a.tick(float(t))
        b.tick(float(t))
    assert a.held_tasks() == [] and b.held_tasks() == ["D1"] and a.stats.grants_revoked == 0


def test_a_holder_of_two_tasks_grants_one_a_tick_so_a_bundle_is_not_traded_back_and_forth() -> None:
    """A global bid is the plan's total time: a holder's price for each of two tasks counts the other,
    a challenger's bid for each counts only that one. U1 beats U2 on each task alone but not on both:
    granting both at once would leave U1 worse off than U2 was, U2 would claim both back, and so on.
    One grant a tick, then fresh prices: the tasks split and stay split."""
    base = {"U1": 1600.0, "U2": 1500.0}
    extra = {"U1": {"A": 340.0, "B": 440.0}, "U2": {"A": 270.0, "B": 370.0}}
    ids = ["U1", "U2"]
    net: Net

    def total(v: str, t) -> float:  # type: ignore[no-untyped-def]
        return base[v] + sum(extra[v][k] for k in net.agent_view[v] | {t.task_id})

    net = Net(ids, total)
    net.discover("U2", task_info("A", "U2"))
    net.discover("U2", task_info("B", "U2"))
    run(net, complete_graph(ids), 40)
    moves = sum(isinstance(e, Won) for evs in net.events.values() for e in evs)
    assert net.agent_view == {"U1": {"A"}, "U2": {"B"}}  # the larger gain moved, the other stayed
    assert moves <= 3  # the two discoveries and one hand-over
    assert not net.violations


def test_a_withdrawn_claim_leaves_the_next_best_claim_standing() -> None:
    """Two challengers beat the holder; the better one withdraws (its plan changed) before the holder's
    tick. The holder grants the other at once, not a claim renewal (20 s) later: every claimant's
    newest claim is kept, not only the best one of the chain."""
    a = Auction("U2", lambda t: 10.0)
    info = task_info("D1", "U2")
    a.on_discover(info, 0.0)
    a.tick(0.0)
    a.on_message(Claim("U0", 1, 1.0, "U2", ClaimRecord("D1", "U2", 0, "U0", 5.0, 1.0)), 1.0)
    a.on_message(Claim("U1", 1, 1.0, "U2", ClaimRecord("D1", "U2", 0, "U1", 6.0, 1.0)), 1.0)
    a.on_message(MarketState("U0", 2, 1.5, (), (ClaimRecord("D1", "U2", 0, "U0", math.inf, 1.5),), ()), 1.5)
    out = a.tick(2.0)
    grants = [m for m in out if isinstance(m, Grant)]
    assert [(g.to, g.record.holder, g.record.epoch) for g in grants] == [("U1", "U1", 1)]
    assert a.held_tasks() == []
