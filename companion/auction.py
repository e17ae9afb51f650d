"""The local auction of Alg. 1 (PAPER.md section 6) as a pure state machine over mesh messages.

One :class:`Auction` per vehicle. It knows nothing of geometry: the owner hands it a bid function
``bid_fn(task) -> float`` (the resulting total flight time if this vehicle took the task, ``+inf``
when unable), and the auction re-queries it every :meth:`Auction.tick`, so bids follow the plan as the
vehicle flies. **The lower bid wins; equal bids break by vehicle id** (the lower id wins).

What the paper leaves out and this module adds (full story in ``docs/auction.md``):

- **Ownership chains with versions.** Every discovery of a task starts a chain (``origin`` = the
  discoverer). A chain's records are ordered by ``(epoch, rev)``: ``epoch`` counts hand-overs, ``rev``
  the holder's own updates (price, lock, done). Each record has exactly one writer — the holder of
  that epoch writes its revs and the record of the next epoch — so merging "highest stamp wins" can
  never create two holders in one chain, whatever the mesh loses, duplicates or reorders.
- **Claim / grant handshake.** A challenger whose ``(bid, id)`` beats the holder's ``(price, id)`` sends a
  :class:`~common.messages.Claim` for the current epoch; only the holder may give the task away: it
  writes epoch + 1 with the claimant as holder (a :class:`~common.messages.Grant`) and stops holding at
  once; the claimant holds only when it learns that record (by the Grant or by gossip) and acks. A
  holder grants one task a tick (the largest gain): its other prices change with it.
- **Gossip.** Every vehicle broadcasts its whole market belief (records, every live claim, task
  descriptions) on change and every ``gossip_period_s``; receivers merge, so beliefs, claims and
  grants travel multi-hop and store-and-forward through a fleet that is never fully connected.
- **Double discovery.** Chains of one task are ranked ``(done < locked < open, then origin id)``; the
  holder of a lower-ranked chain releases it (:class:`~common.messages.Release`), after first claiming
  the winning chain if its own bid beats that chain's price, so the better bidder keeps the task
  without a lost/won flicker.
- **Held but unable** (price ``+inf``) until an able vehicle claims; **locked** (execution started,
  price ``-inf``) never moves; **done** is terminal.

API for the agent::

    a = Auction("U1", bid_fn)
    a.on_discover(task_info, now)      # a key target this vehicle found
    a.on_message(msg, now)             # every decoded mesh message (own echoes are ignored)
    out = a.tick(now)                  # once per cycle: re-bids, grants, claims, gossip -> messages
    for ev in a.pop_events(): ...      # Won / Lost: insert into / remove from the plan
    a.lock(task_id)                    # before starting the close-in measurement; False: do not start
    a.complete(task_id)                # measurement finished
    a.release(task_id)                 # cannot fly it after all: held at +inf, any able bidder takes it
    a.give_up(task_id)                 # nobody can: the chain is abandoned, the task leaves the market
    a.unable_holders(task_id)          # vehicles seen holding it at +inf (and not able since)
    a.claimed(task_id, now)            # another vehicle has a live finite claim on it
    a.set_lost(ids)                    # vehicles silent too long: what they hold is taken over
    a.take_over_area(info, origin, now)  # a lost vehicle's unfinished area enters the market
    a.held_tasks(); a.holder(t); a.price(t); a.record(t)
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

from msgspec.structs import replace

from common.messages import (
    Ack,
    Claim,
    ClaimRecord,
    Grant,
    MarketState,
    Msg,
    Reject,
    Release,
    TaskAnnouncement,
    TaskInfo,
    TaskRecord,
    type_name,
)

BidFn = Callable[[TaskInfo], float]

_STATUS_RANK = {"done": 0, "locked": 1, "open": 2, "abandoned": 3}
PRICE_TOLERANCE_S = 1e-6
"""Two prices this close are the same one: a holder re-publishes its price, and a challenger's bid counts
as changed, only when it moved by more (float noise in re-computed costs is not news)."""
GRANT_RETRIES = 3
"""A direct Grant is sent again up to this often until its Ack (gossip carries the grant anyway)."""


@dataclass(frozen=True)
class AuctionParams:
    """Timing and hysteresis of the protocol (seconds of fleet time)."""

    gossip_period_s: float = 2.0  # MarketState is re-broadcast at least this often, changed or not
    claim_renew_s: float = 20.0  # an outstanding Claim is re-issued this often while it still beats
    claim_ttl_s: float = 60.0  # a claim older than this (by its t_s) is void; must exceed mesh crossing time
    min_gain_s: float = 0.0  # a challenger must undercut the price by more than this (anti-thrash)
    takeover_after_s: float | None = 20.0  # an able challenger whose claim on a task held at +inf (the
    # holder cannot fly it) has not been granted for this long starts a chain of its own (None: never)
    grant_confirm_s: float | None = None  # a granter that has no sign the grantee learnt its grant
    # after this long takes the task back (the next epoch, naming itself; None: never)

    def __post_init__(self) -> None:
        if not (self.claim_ttl_s > self.claim_renew_s > 0 and self.gossip_period_s > 0):
            raise ValueError("need claim_ttl_s > claim_renew_s > 0 and gossip_period_s > 0")
        if self.min_gain_s < 0:
            raise ValueError("min_gain_s must be >= 0")
        if self.grant_confirm_s is not None and not self.grant_confirm_s > 0:
            raise ValueError("grant_confirm_s must be > 0 (or None)")


@dataclass(frozen=True)
class Won:
    """This vehicle now holds ``task_id``: insert it into the plan (if ``price_s`` is finite)."""

    task_id: str
    task: TaskInfo | None
    price_s: float
    at_s: float


@dataclass(frozen=True)
class Lost:
    """This vehicle no longer holds ``task_id``: remove it from the plan. ``to``: the new holder if known."""

    task_id: str
    task: TaskInfo | None
    to: str | None
    at_s: float


AuctionEvent = Won | Lost


def beats(bid_s: float, bidder: str, price_s: float, holder: str, min_gain_s: float = 0.0) -> bool:
    """Does ``bidder`` at ``bid_s`` take a task held by ``holder`` at ``price_s``? Lower wins, then lower id.

    An unable bidder (``+inf``) never takes; a locked task (``-inf``) is never taken; an unable holder
    (``+inf``) loses to any able bidder.
    """
    if not math.isfinite(bid_s) or price_s == -math.inf or bidder == holder:
        return False
    if price_s == math.inf:
        return True
    if min_gain_s > 0.0:
        return bid_s < price_s - min_gain_s
    return (bid_s, bidder) < (price_s, holder)


def chain_rank(rec: TaskRecord) -> tuple[int, str]:
    """Order of competing chains of one task: done, then locked, then open; then the lower origin id."""
    return (_STATUS_RANK[rec.status], rec.origin)


@dataclass
class _PendingGrant:
    grant: Grant
    tries_left: int
    last_sent_s: float


@dataclass(frozen=True)
class _Unconfirmed:
    """A grant I wrote whose grantee has not yet shown that it learnt it."""

    grantee: str
    granted_s: float


@dataclass
class _Stats:
    sent: Counter[str] = field(default_factory=Counter)
    received: Counter[str] = field(default_factory=Counter)
    grants: int = 0
    accepted_grants: int = 0
    releases: int = 0
    rejects: int = 0
    bid_queries: int = 0
    takeovers: int = 0
    lost_takeovers: int = 0  # records written for a lost holder (set_lost)
    grants_revoked: int = 0  # grants taken back for want of a sign the grantee learnt them
    forks_settled: int = 0  # older-epoch done records that outranked a take-over (docs/auction.md)
    refused: Counter[str] = field(default_factory=Counter)  # messages / records dropped by on_message, why


class Auction:
    """The market of one vehicle. Pure: time is the ``now`` argument (fleet time, seconds)."""

    def __init__(self, self_id: str, bid_fn: BidFn, params: AuctionParams | None = None,
                 seq_source: Callable[[], int] | None = None) -> None:
        if not self_id:
            raise ValueError("self_id must not be empty")
        self.self_id = self_id
        self.bid_fn = bid_fn
        self.params = params or AuctionParams()
        self._seq_source = seq_source
        self._seq = 0
        self._info: dict[str, TaskInfo] = {}
        self._chains: dict[str, dict[str, TaskRecord]] = {}
        # derived from _chains, dropped by _write (the only place that changes it)
        self._record_cache: dict[str, TaskRecord | None] = {}
        self._held_list: list[str] | None = None
        # the newest claim of each claimant per (task, origin, claimant): the holder grants the best live
        # one, and a claimant's withdrawal leaves the others standing
        self._claims: dict[tuple[str, str, str], ClaimRecord] = {}
        self._claim_seen: dict[tuple[str, str, str], float] = {}  # newest t_s per (task, origin, claimant)
        self._my_claims: dict[str, ClaimRecord] = {}  # my outstanding claim per task
        self._to_answer: set[tuple[str, str, int, str]] = set()  # direct claims to reject if they lose
        self._pending_grants: dict[tuple[str, str, int], _PendingGrant] = {}
        # (task, origin, epoch) of a grant I wrote -> its grantee, until it shows it learnt the grant
        self._unconfirmed: dict[tuple[str, str, int], _Unconfirmed] = {}
        # (task, origin, epoch) of a grant to me -> the granter (the only one who may revoke it)
        self._granted_by: dict[tuple[str, str, int], str] = {}
        self._held: set[str] = set()
        self._unable_since: dict[str, float] = {}  # task -> since when I beat an unable (+inf) holder
        self._events: list[AuctionEvent] = []
        self._outbox: list[Msg] = []
        self._dirty = False
        self._last_gossip_s = -math.inf
        self._bid_cache: dict[str, float] = {}
        # task -> vehicles seen holding it at +inf and not since holding or claiming it at a finite bid
        self._unable: dict[str, set[str]] = {}
        self.fleet: frozenset[str] | None = None  # set_fleet: the vehicles a message may name
        self.lost: frozenset[str] = frozenset()  # set_lost: vehicles silent too long (their tasks move)
        self._may_take: set[str] = set()  # vehicles ever lost to me: they may have taken over from me
        # (task, origin) -> the record of a lost holder that a take-over line replaced here (the fork
        # point): what that holder wrote after it (it was cut off, not lost) settles the fork
        self._forks: dict[tuple[str, str], TaskRecord] = {}
        # task -> fleet time before which a lost holder's chain is not taken over (set_lost ``wait``)
        self._takeover_wait: dict[str, float] = {}
        self.stats = _Stats()

    def set_fleet(self, vehicle_ids: Iterable[str]) -> None:
        """The fleet's vehicles (this one included): from then on :meth:`on_message` drops a message from
        any other sender, and claims, records and tasks naming a vehicle outside the fleet."""
        self.fleet = frozenset([*vehicle_ids, self.self_id])

    def set_lost(self, vehicle_ids: Iterable[str], wait: Mapping[str, float] | None = None) -> None:
        """The vehicles this one has lost (silent for the agent's ``lost_after_s``; docs/auction.md
        "Losing a member"). An open chain held by one of them is taken over by the first tick of an able
        bidder: it writes the chain's next epoch naming itself (no claim: the holder cannot answer). Two
        survivors may both write it; records of one epoch are then ranked by the lower holder id, so all
        come to one holder and the ordinary market moves the task on from there. A vehicle once lost
        may also have taken over from this one while they were apart: its record advancing a chain of
        mine is accepted (the only exception to the single-writer rule, :meth:`_merge_record`). ``wait``:
        task -> fleet time before which its lost holder's chain is not taken over (the holder's own plan
        had it done by then: a holder only cut off does it, and its ``done`` settles the fork); merged
        with the waits given before, dropped for tasks whose holder is no longer lost."""
        self.lost = frozenset(v for v in vehicle_ids if v != self.self_id)
        self._may_take |= self.lost
        self._takeover_wait.update(wait or {})
        for tid in list(self._takeover_wait):
            if self.holder(tid) not in self.lost:
                del self._takeover_wait[tid]

    def take_over_area(self, info: TaskInfo, origin: str, now: float) -> bool:
        """A lost vehicle ``origin``'s unfinished area (``info``: the lines it left) enters the market as
        its chain's epoch 1, held by this vehicle at its bid (its epoch 0, held by ``origin`` since the
        pre-plan, was never written). False if the task is already in the market or this vehicle cannot
        fly it."""
        chains = self._chains.get(info.task_id, {})
        if any(r.status != "abandoned" for r in chains.values()):
            return False
        self._learn(info)
        bid = self._query(info)
        if not math.isfinite(bid):
            return False
        epoch = max([r.epoch for r in chains.values()], default=0) + 1  # after a give-back, a new epoch
        self._write(TaskRecord(info.task_id, origin, epoch, 0, self.self_id, bid, "open"))
        self.stats.lost_takeovers += 1
        self._sync_events(now)
        return True

    def _outsider(self, *names: str | None) -> bool:
        return self.fleet is not None and any(n is not None and n not in self.fleet for n in names)

    def _refuse(self, why: str) -> None:
        self.stats.refused[why] += 1

    # ------------------------------------------------------------------------------------ queries

    def known_tasks(self) -> list[str]:
        return sorted(self._chains)

    def task(self, task_id: str) -> TaskInfo | None:
        return self._info.get(task_id)

    def record(self, task_id: str) -> TaskRecord | None:
        """The winning (effective) chain's latest record this vehicle knows, or None."""
        if task_id in self._record_cache:
            return self._record_cache[task_id]
        live = [r for r in self._chains.get(task_id, {}).values() if r.status != "abandoned"]
        rec = min(live, key=chain_rank) if live else None
        self._record_cache[task_id] = rec
        return rec

    def chains(self, task_id: str) -> dict[str, TaskRecord]:
        """Every chain of the task this vehicle knows (origin -> latest record), released ones included."""
        return dict(self._chains.get(task_id, {}))

    def holder(self, task_id: str) -> str | None:
        rec = self.record(task_id)
        return rec.holder if rec else None

    def price(self, task_id: str) -> float:
        """The market price of the task (``+inf`` unknown or unable holder, ``-inf`` locked)."""
        rec = self.record(task_id)
        return rec.price_s if rec else math.inf

    def status(self, task_id: str) -> str | None:
        rec = self.record(task_id)
        return rec.status if rec else None

    def held_tasks(self) -> list[str]:
        """Tasks this vehicle holds (open or locked; done ones are no longer held)."""
        if self._held_list is None:
            self._held_list = sorted(t for t in self._chains if self._mine(t))
        return list(self._held_list)

    def unable_holders(self, task_id: str) -> frozenset[str]:
        """Vehicles this one has seen holding ``task_id`` at ``+inf`` (unable to fly it), less those
        seen holding or claiming it at a finite bid since."""
        return frozenset(self._unable.get(task_id, ()))

    def claimed(self, task_id: str, now: float) -> bool:
        """Some other vehicle has a live claim at a finite bid on ``task_id`` (the current epoch of one
        of its chains): an able bidder is in the market for it."""
        return any(c.task_id == task_id and c.claimant != self.self_id and math.isfinite(c.bid_s)
                   and not self._expired(c, now) and (rec := self._chains.get(task_id, {}).get(c.origin))
                   is not None and c.epoch == rec.epoch for c in self._claims.values())

    def is_locked(self, task_id: str) -> bool:
        return any(r.status == "locked" for r in self._mine(task_id))

    def pop_events(self) -> list[AuctionEvent]:
        events, self._events = self._events, []
        return events

    # ------------------------------------------------------------------------------------- inputs

    def on_discover(self, task: TaskInfo, now: float) -> None:
        """This vehicle found ``task`` (Alg. 1 step 1): it holds it at its own bid, ``+inf`` if unable."""
        self._learn(task)
        tid = task.task_id
        if self._chains.get(tid):
            return  # already in the market (heard from others, or found before)
        price = self._query(task)
        self._write(TaskRecord(tid, self.self_id, 0, 0, self.self_id, price, "open"))
        self._send(TaskAnnouncement(self.self_id, self._next_seq(), now, task))
        self._sync_events(now)

    def on_message(self, msg: Msg, now: float) -> None:
        """Merge one decoded message (heard directly or overheard). Other vehicles' echo of mine is fine."""
        if msg.sender == self.self_id:
            return
        self.stats.received[type_name(msg)] += 1
        if self._outsider(msg.sender):
            self._refuse("unknown_sender")
            return
        if isinstance(msg, MarketState):
            for info in msg.tasks:
                if self._outsider(info.discovered_by):
                    self._refuse("unknown_vehicle")
                    continue
                self._learn(info)
            for rec in msg.records:
                self._merge_record(rec, msg.sender)
                self._confirm(rec, msg.sender)
            for claim in msg.claims:
                if self._outsider(claim.claimant):
                    self._refuse("unknown_vehicle")
                    continue
                self._merge_claim(claim, now)
        elif isinstance(msg, TaskAnnouncement):
            if self._outsider(msg.task.discovered_by):
                self._refuse("unknown_vehicle")
            else:
                self._learn(msg.task)
        elif isinstance(msg, Claim):
            if msg.claim.claimant != msg.sender:
                self._refuse("claim_not_own")
                return
            self._merge_claim(msg.claim, now)
            c = msg.claim
            if msg.to == self.self_id:
                self._to_answer.add((c.task_id, c.origin, c.epoch, c.claimant))
        elif isinstance(msg, Grant):
            self._merge_record(msg.record, msg.sender)
            rec = msg.record
            if rec.holder == self.self_id and msg.to == self.self_id:
                self._send(Ack(self.self_id, self._next_seq(), now, msg.sender, rec.task_id, rec.origin,
                               rec.epoch))
        elif isinstance(msg, Release):
            self._merge_record(msg.record, msg.sender)
        elif isinstance(msg, Reject):
            self._merge_record(msg.record, msg.sender)
            mine = self._my_claims.get(msg.record.task_id)
            if msg.to == self.self_id and mine is not None and mine.origin == msg.record.origin:
                del self._my_claims[msg.record.task_id]  # re-evaluated against the fresh record next tick
        elif isinstance(msg, Ack):
            self._pending_grants.pop((msg.task_id, msg.origin, msg.epoch), None)
            un = self._unconfirmed.get((msg.task_id, msg.origin, msg.epoch))
            if un is not None and un.grantee == msg.sender:
                del self._unconfirmed[(msg.task_id, msg.origin, msg.epoch)]
        self._sync_events(now)

    def tick(self, now: float) -> list[Msg]:
        """One auction cycle (Alg. 1 step 2): re-bid, grant or release as holder, claim as challenger,
        gossip. Returns the messages to send (addressed ones carry ``to``)."""
        self._bid_cache = {}
        self._purge_claims(now)
        grants: list[tuple[float, str, TaskRecord, ClaimRecord]] = []
        for tid in sorted(self._chains):
            grants.extend(self._holder_duties(tid, now))
            self._challenger_duties(tid, now)
        if grants:
            # one grant a tick, the largest gain: the holder's other prices were computed on a plan
            # that still had this task (a global valuation counts every task held), so the claims on
            # them are judged again next tick, against the prices of the plan without it
            _, _, rec, claim = min(grants, key=lambda g: (-g[0], g[1]))
            self._grant(rec, claim, now)
        self._answer_claims(now)
        self._resend_grants(now)
        self._revoke_unconfirmed(now)
        if self._dirty or now - self._last_gossip_s >= self.params.gossip_period_s:
            self._send(self.market_state(now))
            self._last_gossip_s = now
            self._dirty = False
        self._sync_events(now)
        self._bid_cache = {}
        out, self._outbox = self._outbox, []
        return out

    def lock(self, task_id: str, now: float = 0.0) -> bool:
        """Execution of ``task_id`` starts: it can no longer move (price ``-inf``).

        Returns False — do not start — when this vehicle does not hold the task, or when it knows
        another vehicle has already locked or finished it (a double discovery across radio islands).
        """
        mine = self._mine(task_id)
        if not mine:
            return False
        if any(r.status == "locked" for r in mine):
            return True
        eff = self.record(task_id)
        if eff is not None and eff.status in ("locked", "done") and eff.holder != self.self_id:
            return False
        keep = min(mine, key=chain_rank)
        self._write(replace(keep, rev=keep.rev + 1, status="locked", price_s=-math.inf))
        for other in mine:
            if other.origin != keep.origin:
                self._abandon(other, keep.origin, now)
        self._withdraw(task_id, now)
        return True

    def complete(self, task_id: str, now: float = 0.0) -> bool:
        """The close-in measurement of ``task_id`` is finished (terminal; no Lost event follows)."""
        mine = self._mine(task_id)
        if not mine:
            return False
        keep = min(mine, key=chain_rank)
        self._write(replace(keep, rev=keep.rev + 1, status="done", price_s=-math.inf))
        for other in mine:
            if other.origin != keep.origin:
                self._abandon(other, keep.origin, now)
        self._held.discard(task_id)
        return True

    def release(self, task_id: str, now: float = 0.0) -> bool:
        """This vehicle cannot fly ``task_id`` after all (a plan error, a watchdog): its chains go back
        to ``open`` at ``+inf`` (a locked one too: it was never flown), so any able bidder takes it
        (the owner's bid function must say ``+inf`` for it from now on). False if not held."""
        mine = [r for r in self._mine(task_id) if r.status in ("open", "locked")]
        if not mine:
            return False
        for rec in mine:
            if rec.status != "open" or rec.price_s != math.inf:
                self._write(replace(rec, rev=rec.rev + 1, status="open", price_s=math.inf))
        self._bid_cache[task_id] = math.inf
        return True

    def give_up(self, task_id: str, now: float = 0.0) -> bool:
        """No vehicle can fly ``task_id``: every chain this vehicle holds is abandoned (a ``Release``
        names no successor), so the task leaves the market and nobody holds it. False if not held."""
        mine = self._mine(task_id)
        if not mine:
            return False
        for rec in mine:
            self._abandon(rec, "", now)
        self._my_claims.pop(task_id, None)
        return True

    def restore(self, state: MarketState) -> None:
        """Start from a market journalled before a restart (:meth:`market_state`): its records and task
        descriptions, as they were, without events (what was held is held again). Records written by
        others since then are merged as usual; any vehicle may have taken over from this one while it
        was down (:meth:`set_lost`)."""
        for info in state.tasks:
            self._learn(info)
        for rec in state.records:
            cur = self._chains.get(rec.task_id, {}).get(rec.origin)
            if cur is None or rec.stamp > cur.stamp:
                self._write(rec)
        self._held = set(self.held_tasks())
        self._may_take |= set(self.fleet or ()) - {self.self_id}
        self._may_take.add("*")

    def market_state(self, now: float) -> MarketState:
        """The gossip message: every chain's latest record, the best live claims, the task descriptions."""
        records = tuple(r for tid in sorted(self._chains) for _, r in sorted(self._chains[tid].items()))
        claims = tuple(c for _, c in sorted(self._claims.items()) if not self._expired(c, now))
        tasks = tuple(self._info[t] for t in sorted(self._chains) if t in self._info)
        return MarketState(self.self_id, self._next_seq(), now, records, claims, tasks)

    # ---------------------------------------------------------------------------------- internals

    def _next_seq(self) -> int:
        if self._seq_source is not None:
            return self._seq_source()
        self._seq += 1
        return self._seq

    def _send(self, msg: Msg) -> None:
        self.stats.sent[type_name(msg)] += 1
        self._outbox.append(msg)

    def _learn(self, info: TaskInfo) -> None:
        if info.task_id not in self._info:
            self._info[info.task_id] = info
            self._dirty = True

    def _query(self, info: TaskInfo) -> float:
        tid = info.task_id
        if tid not in self._bid_cache:
            self.stats.bid_queries += 1
            value = float(self.bid_fn(info))
            self._bid_cache[tid] = math.inf if math.isnan(value) else value
        return self._bid_cache[tid]

    def _mine(self, task_id: str) -> list[TaskRecord]:
        return [r for r in self._chains.get(task_id, {}).values()
                if r.holder == self.self_id and r.status in ("open", "locked")]

    def _write(self, rec: TaskRecord) -> None:
        self._chains.setdefault(rec.task_id, {})[rec.origin] = rec
        if rec.holder is not None and rec.status == "open":
            if rec.price_s == math.inf:
                self._unable.setdefault(rec.task_id, set()).add(rec.holder)
            else:
                self._unable.get(rec.task_id, set()).discard(rec.holder)
        self._record_cache.pop(rec.task_id, None)
        self._held_list = None
        self._dirty = True

    def _merge_record(self, rec: TaskRecord, sender: str | None = None) -> None:
        """Merge a record heard from another vehicle. Dropped (``stats.refused``): one naming a vehicle
        outside the fleet; one that would advance a chain this vehicle holds, a ``done`` in this vehicle's
        name, or a chain it never started in its name (the holder is the only writer of its chain's next
        records and of its ``done``, a discoverer the only one to start its chain: such a record is a
        forged ``done`` or hand-over); and an epoch-0 record whose holder is not the chain's origin."""
        if self._outsider(rec.holder, rec.origin):
            self._refuse("unknown_vehicle")
            return
        cur = self._chains.get(rec.task_id, {}).get(rec.origin)
        if (cur is not None and rec.epoch == cur.epoch >= 1 and rec.holder != cur.holder
                and rec.status == cur.status == "open"):
            # two takeovers of a lost holder's chain wrote this epoch: the lower holder id wins
            if _wins_tie(rec, cur):
                self._write(rec)
            return
        me = self.self_id
        if cur is not None and self._same_epoch_done(rec, cur, sender):
            self._write(rec)
            self.stats.forks_settled += 1
            return
        if (cur is not None and rec.status == "done" and cur.status != "done" and rec.stamp < cur.stamp
                and rec.holder is not None and rec.holder != me):
            # a fork settled: the holder of an older epoch measured the task while the others, who had
            # lost it (a split mesh), took the chain over. A done is terminal and no later record can
            # legitimately follow one, so it outranks the take-over's line: the task is measured once
            self._write(rec)
            self.stats.forks_settled += 1
            return
        key = (rec.task_id, rec.origin)
        fork = self._forks.get(key)
        if (cur is not None and fork is not None and rec.status == "locked" and cur.status == "open"
                and rec.epoch == fork.epoch < cur.epoch and rec.holder == fork.holder
                and rec.stamp > fork.stamp and rec.holder != me):
            # the holder taken over from locked the task after the fork point: it is measuring it (it was
            # cut off, not lost); its lock outranks the take-over's open line
            self._write(rec)
            self._forks[key] = rec
            self.stats.forks_settled += 1
            return
        if (cur is not None and fork is not None and cur.status == "locked" and cur.holder == fork.holder
                and cur.epoch == fork.epoch < rec.epoch and rec.status == "open"):
            self._refuse("fork")  # the take-over's line, reaching a vehicle that settled the fork already
            return
        if (cur is not None and cur.status == "locked" and rec.status == "open" and rec.epoch > cur.epoch
                and cur.holder != rec.holder and rec.holder in self._may_take):
            # the other side of a split took over a chain whose holder I know is on its orbit
            self._forks[key] = cur
            self._refuse("fork")
            return
        if cur is not None and (rec.stamp <= cur.stamp or (cur.status == "done" and rec.status != "done")):
            return  # nothing follows a done (a take-over's line that reaches it later is a settled fork)
        if (cur is not None and rec.epoch > cur.epoch and cur.holder is not None and cur.holder != rec.holder
                and (cur.holder in self.lost or rec.holder in self._may_take)):
            self._forks[key] = cur  # a take-over line replaces a lost holder's record: the fork point
        elif (fork is not None and rec.holder == fork.holder and rec.epoch == fork.epoch
              and rec.status == "open"):
            del self._forks[key]  # the holder released what it had locked: the ordinary market goes on
        may = rec.holder is not None and (rec.holder in self._may_take or "*" in self._may_take)
        taken = (may and rec.status != "abandoned" and rec.epoch >= 1
                 and (cur is None or (cur.status == "open" and rec.epoch > cur.epoch)))
        # a later epoch of an open chain I hold that I did not write: only a take-over line (someone who
        # lost me while the mesh was split, whether or not I lost it) or my granter's revocation can be
        # one; the line further along wins, so the chain has one holder again
        taken = taken or (cur is not None and cur.holder == me and cur.status == "open"
                          and rec.epoch > cur.epoch and rec.holder is not None and rec.status != "abandoned")
        info = self._info.get(rec.task_id)
        # an area of mine someone else has started or finished (it took it over while it could not hear
        # me): I must know, to leave its lines to it
        area = info is not None and info.area_lines_m is not None
        taken = taken or (area and rec.origin == me and cur is None and rec.epoch >= 1
                          and rec.holder is not None and rec.status in ("locked", "done"))
        # my granter taking back a grant I had not confirmed in time (grant_confirm_s)
        revoked = (cur is not None and cur.holder == me and cur.status == "open"
                   and rec.epoch == cur.epoch + 1 and rec.holder is not None
                   and self._granted_by.get((rec.task_id, rec.origin, cur.epoch)) == rec.holder)
        held_by_me = cur is not None and cur.holder == me and cur.status in ("open", "locked")
        if not (taken or revoked) and (held_by_me or (rec.holder == me and rec.status == "done")
                                       or (rec.origin == me and cur is None)):
            self._refuse("not_the_writer")  # only I start my chains, write their next records and my done
            return
        if rec.epoch == 0 and rec.holder not in (None, rec.origin):
            self._refuse("inconsistent")  # a chain's first holder is its discoverer
            return
        self._write(rec)
        if rec.holder == me and rec.status == "open" and (cur is None or cur.holder != me):
            self.stats.accepted_grants += 1
            if cur is not None and cur.epoch == rec.epoch - 1 and cur.holder is not None:
                self._granted_by[(rec.task_id, rec.origin, rec.epoch)] = cur.holder
            if rec.rev == 0 and self.params.grant_confirm_s is not None:
                # accepted: a record only I can write, so any relay tells my granter I learnt the grant
                self._write(replace(rec, rev=1))

    def _same_epoch_done(self, rec: TaskRecord, cur: TaskRecord, sender: str | None) -> bool:
        """Does ``rec``, a ``done`` of the epoch of open record ``cur`` naming another holder, settle a
        fork of that epoch? Two vehicles hold one epoch only when a take-over of a lost holder's chain
        and that holder's own grant (it was cut off, not lost) both wrote it. The done is believed only
        on the word of a vehicle that wrote one of the two lines: its own holder or the cut-off holder
        (its granter), when this vehicle knows the chain's fork point (a take-over line of that epoch
        replaced the lost holder's record here), or the holder of the open line, giving its own line up
        (it relays the done as it accepted it). A record relayed by anyone else, or for a chain with
        no take-over, is not: a member could forge it in another's name."""
        if not (rec.status == "done" and cur.status == "open" and rec.epoch == cur.epoch >= 1
                and rec.holder is not None and rec.holder not in (cur.holder, self.self_id)
                and sender is not None):
            return False
        if sender == cur.holder and sender != self.self_id:
            return True  # the open line's own holder accepted the done: its line is given up
        fork = self._forks.get((rec.task_id, rec.origin))
        # the done's own holder, or the cut-off holder the take-over replaced (the epoch's other writer:
        # it granted the epoch and relays its grantee's done)
        return (fork is not None and fork.epoch == rec.epoch - 1
                and sender in (rec.holder, fork.holder))

    def _expired(self, claim: ClaimRecord, now: float) -> bool:
        return now - claim.t_s > self.params.claim_ttl_s

    def _merge_claim(self, c: ClaimRecord, now: float) -> None:
        if self._expired(c, now):
            return
        rec = self._chains.get(c.task_id, {}).get(c.origin)
        if rec is not None and c.epoch < rec.epoch:
            return
        seen_key = (c.task_id, c.origin, c.claimant)
        newest = self._claim_seen.get(seen_key, -math.inf)
        if c.t_s < newest:
            return  # the claimant has re-issued or withdrawn this claim since: a stale copy
        self._claim_seen[seen_key] = c.t_s
        cur = self._claims.get(seen_key)
        take = (cur is None or self._expired(cur, now) or c.epoch > cur.epoch
                or (c.epoch == cur.epoch and c.t_s > cur.t_s))
        if math.isfinite(c.bid_s):
            self._unable.get(c.task_id, set()).discard(c.claimant)
        if take:
            self._claims[seen_key] = c
            self._dirty = True

    def _best_claim(self, tid: str, origin: str, epoch: int, now: float) -> ClaimRecord | None:
        """The best live claim (lowest ``(bid, claimant)``) on epoch ``epoch`` of chain ``(tid, origin)``."""
        live = [c for (t, o, _), c in self._claims.items()
                if t == tid and o == origin and c.epoch == epoch and not self._expired(c, now)]
        return min(live, key=lambda c: (c.bid_s, c.claimant)) if live else None

    def _purge_claims(self, now: float) -> None:
        for key, c in list(self._claims.items()):
            rec = self._chains.get(c.task_id, {}).get(c.origin)
            if self._expired(c, now) or (rec is not None and (c.epoch < rec.epoch or rec.status != "open")):
                del self._claims[key]

    def _holder_duties(self, tid: str, now: float) -> list[tuple[float, str, TaskRecord, ClaimRecord]]:
        """Re-price what this vehicle holds of ``tid``, release a chain outranked by another; the
        grants due (a claim beating the fresh price): ``(gain, task, record, claim)``."""
        due: list[tuple[float, str, TaskRecord, ClaimRecord]] = []
        info = self._info.get(tid)
        for rec in sorted(self._mine(tid), key=chain_rank):
            if rec.status != "open":
                continue
            price = self._query(info) if info is not None else rec.price_s
            if not _same_price(price, rec.price_s, PRICE_TOLERANCE_S):
                rec = replace(rec, rev=rec.rev + 1, price_s=price)
                self._write(rec)
            eff = self.record(tid)
            assert eff is not None  # rec itself is live
            if eff.origin != rec.origin:
                # Double discovery: a better-ranked chain exists. Keep mine only while my claim on the
                # winning chain can still succeed; otherwise release it (no event if I hold the winner).
                mine_too = eff.holder == self.self_id
                can_win = eff.status == "open" and eff.holder is not None and info is not None and beats(
                    self._query(info), self.self_id, eff.price_s, eff.holder, self.params.min_gain_s)
                if mine_too or not can_win:
                    self._abandon(rec, eff.origin, now)
                continue
            claim = self._best_claim(tid, rec.origin, rec.epoch, now)
            gain = self.params.min_gain_s
            if (claim is not None and beats(claim.bid_s, claim.claimant, rec.price_s, self.self_id, gain)):
                due.append((rec.price_s - claim.bid_s, tid, rec, claim))
        return due

    def _challenger_duties(self, tid: str, now: float) -> None:
        info = self._info.get(tid)
        eff = self.record(tid)
        # a key target whose orbit a lost holder had started: nobody will finish it (an area's lines are
        # the agent's to split, from what the lost vehicle flew: docs/agent.md "Losing a member")
        lost_lock = (eff is not None and eff.status == "locked" and eff.holder in self.lost
                     and info is not None and info.area_lines_m is None)
        if (info is None or eff is None or (eff.status != "open" and not lost_lock) or eff.holder is None
                or eff.holder == self.self_id):
            self._withdraw(tid, now)
            return
        bid = self._query(info)
        if lost_lock and not math.isfinite(bid):
            return
        if eff.holder in self.lost and now < self._takeover_wait.get(tid, -math.inf):
            return  # its holder's own plan has it done later: wait (see set_lost)
        if eff.holder in self.lost and math.isfinite(bid):
            # the holder is lost: nobody can grant; take the chain's next epoch (see set_lost)
            self._withdraw(tid, now)
            self._forks[(tid, eff.origin)] = eff
            self._write(TaskRecord(tid, eff.origin, eff.epoch + 1, 0, self.self_id, bid, "open"))
            self.stats.lost_takeovers += 1
            return
        if not beats(bid, self.self_id, eff.price_s, eff.holder, self.params.min_gain_s):
            self._unable_since.pop(tid, None)
            self._withdraw(tid, now)
            return
        self._take_over(tid, eff, bid, now)
        cur = self._my_claims.get(tid)
        fresh = (cur is not None and (cur.origin, cur.epoch) == (eff.origin, eff.epoch)
                 and now - cur.t_s < self.params.claim_renew_s
                 and _same_price(bid, cur.bid_s, PRICE_TOLERANCE_S))
        if fresh:
            return
        claim = ClaimRecord(tid, eff.origin, eff.epoch, self.self_id, bid, now)
        self._my_claims[tid] = claim
        self._merge_claim(claim, now)
        self._send(Claim(self.self_id, self._next_seq(), now, eff.holder, claim))

    def _take_over(self, tid: str, eff: TaskRecord, bid: float, now: float) -> None:
        """A holder that cannot fly the task (price ``+inf``) and does not grant it — out of reach, or its
        grant never reached me — would keep it forever. After ``takeover_after_s`` of beating it in vain
        I start a chain of my own, as if I had found the task: the double-discovery rule then settles
        the two chains (the unable holder cannot win, so it releases when it hears of mine; a grant
        that reaches me later makes me release my own chain silently)."""
        after = self.params.takeover_after_s
        if after is None or eff.price_s != math.inf:
            self._unable_since.pop(tid, None)
            return
        since = self._unable_since.setdefault(tid, now)
        if now - since < after or self.self_id in self._chains.get(tid, {}):
            return
        self._write(TaskRecord(tid, self.self_id, 0, 0, self.self_id, bid, "open"))
        self.stats.takeovers += 1

    def _withdraw(self, tid: str, now: float) -> None:
        cur = self._my_claims.pop(tid, None)
        if cur is None:
            return
        rec = self._chains.get(tid, {}).get(cur.origin)
        if rec is not None and rec.epoch == cur.epoch and rec.status == "open":
            self._merge_claim(replace(cur, bid_s=math.inf, t_s=max(now, cur.t_s + 1e-6)), now)

    def _grant(self, rec: TaskRecord, claim: ClaimRecord, now: float) -> None:
        new = TaskRecord(rec.task_id, rec.origin, rec.epoch + 1, 0, claim.claimant, claim.bid_s, "open")
        self._write(new)
        for ckey in [k for k, c in self._claims.items() if k[:2] == (rec.task_id, rec.origin)
                     and c.epoch <= rec.epoch]:
            del self._claims[ckey]
        grant = Grant(self.self_id, self._next_seq(), now, claim.claimant, new)
        self._send(grant)
        key = (new.task_id, new.origin, new.epoch)
        self._pending_grants[key] = _PendingGrant(grant, GRANT_RETRIES, now)
        self._unconfirmed[key] = _Unconfirmed(claim.claimant, now)
        self.stats.grants += 1

    def _confirm(self, rec: TaskRecord, sender: str) -> None:
        """Drop an unconfirmed grant of mine once its grantee shows it learnt it: its own gossip names it
        at that epoch or later, or anyone's gossip carries a later record (only the grantee writes those)."""
        if not self._unconfirmed:
            return
        for key in [k for k in self._unconfirmed if k[:2] == (rec.task_id, rec.origin)]:
            epoch = key[2]
            if rec.stamp > (epoch, 0) or (sender == self._unconfirmed[key].grantee and rec.epoch >= epoch):
                del self._unconfirmed[key]

    def _revoke_unconfirmed(self, now: float) -> None:
        """A grant whose grantee never showed it learnt it (it flew out of reach, or landed, before the
        grant or any gossip carrying it reached it) would leave the task with a holder that does not know
        it: nobody flies it. After ``grant_confirm_s`` the granter takes it back by writing the next epoch
        naming itself (event ``Won``); the grantee accepts that record from its granter while it has not
        started the task, so the chain keeps one holder in every belief."""
        after = self.params.grant_confirm_s
        for key, un in list(self._unconfirmed.items()):
            tid, origin, epoch = key
            rec = self._chains.get(tid, {}).get(origin)
            if rec is None or rec.stamp != (epoch, 0) or rec.holder != un.grantee or rec.status != "open":
                del self._unconfirmed[key]  # the grantee (or a later record) has written since
                continue
            if after is None or now - un.granted_s < after:
                continue
            del self._unconfirmed[key]
            self._pending_grants.pop(key, None)
            info = self._info.get(tid)
            price = self._query(info) if info is not None else math.inf
            self._write(TaskRecord(tid, origin, epoch + 1, 0, self.self_id, price, "open"))
            self.stats.grants_revoked += 1

    def _abandon(self, rec: TaskRecord, superseded_by: str, now: float) -> None:
        new = replace(rec, epoch=rec.epoch + 1, rev=0, holder=None, status="abandoned")
        self._write(new)
        self._send(Release(self.self_id, self._next_seq(), now, new, superseded_by))
        self.stats.releases += 1

    def _answer_claims(self, now: float) -> None:
        pending, self._to_answer = self._to_answer, set()  # a direct Claim that lost: the fresh record
        for tid, origin, epoch, claimant in sorted(pending):
            rec = self._chains.get(tid, {}).get(origin)
            if rec is None or rec.holder == claimant:
                continue  # granted (or unknown to me): nothing to refuse
            i_hold = rec.holder == self.self_id and rec.epoch == epoch
            claim = self._claims.get((tid, origin, claimant))
            if (i_hold and rec.status == "open" and claim is not None and claim.epoch == epoch
                    and not self._expired(claim, now)
                    and beats(claim.bid_s, claimant, rec.price_s, self.self_id, self.params.min_gain_s)):
                self._to_answer.add((tid, origin, epoch, claimant))  # due, waiting behind another grant
                continue
            if i_hold or rec.epoch > epoch:
                state = "outbid" if rec.status == "open" else rec.status
                reason = "stale" if rec.epoch > epoch else state
                self._send(Reject(self.self_id, self._next_seq(), now, claimant, rec, reason))
                self.stats.rejects += 1

    def _resend_grants(self, now: float) -> None:
        for key, pending in list(self._pending_grants.items()):
            tid, origin, epoch = key
            rec = self._chains.get(tid, {}).get(origin)
            if rec is None or rec.stamp > (epoch, 0) or pending.tries_left <= 0:
                del self._pending_grants[key]  # the new holder has written since, or gossip takes over
                continue
            if now <= pending.last_sent_s:
                continue
            pending.tries_left -= 1
            pending.last_sent_s = now
            g = pending.grant
            self._send(Grant(self.self_id, self._next_seq(), now, g.to, g.record))

    def _sync_events(self, now: float) -> None:
        held = set(self.held_tasks())
        for tid in sorted(held - self._held):
            rec = min(self._mine(tid), key=chain_rank)
            self._events.append(Won(tid, self._info.get(tid), rec.price_s, now))
        for tid in sorted(self._held - held):
            self._events.append(Lost(tid, self._info.get(tid), self.holder(tid), now))
        self._held = held


def _wins_tie(rec: TaskRecord, cur: TaskRecord) -> bool:
    """Of two records of one epoch naming different holders (only takeovers of a lost holder's chain
    write them: every other epoch has one writer), the lower holder id wins (``None`` last)."""
    return (rec.holder or "\uffff") < (cur.holder or "\uffff")


def _same_price(a: float, b: float, tol: float) -> bool:
    if math.isinf(a) or math.isinf(b):
        return a == b
    return abs(a - b) <= tol
