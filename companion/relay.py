"""Plan copies relayed (docs/agent.md "Losing a member"): a vehicle forwards the newest plan it holds of
a peer silent to it to a neighbour in reach whose own copy is older (``PlanSummary.copies``), so that a
survivor that takes a lost member's areas over lays them from the newest word anyone had of it, not
from its own older copy. The copy travels as the member sent it (:class:`~common.messages.PlanRelay`; on a
signed mesh with the member's own signature, docs/security.md "Relayed plans"): it is the member's
word, never the relayer's. Functions of the :class:`~companion.agent.Agent` they act on (bound as its
methods)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from common.messages import PlanRelay, PlanSummary

if TYPE_CHECKING:
    from companion.agent import Agent


def newest_copy(agent: Agent, pid: str) -> PlanSummary | None:
    """The newest plan this vehicle holds of ``pid``: heard from it (``neighbour_plans``) or relayed
    (by plan revision, then sending time)."""
    own, relayed = agent.neighbour_plans.get(pid), agent._relayed_plans.get(pid)
    if own is None or relayed is None:
        return own or relayed
    return relayed if (relayed.plan_rev, relayed.sent_s) > (own.plan_rev, own.sent_s) else own


def copies(agent: Agent) -> tuple[tuple[str, ...], tuple[float, ...]]:
    """``PlanSummary.copies`` / ``copies_s``: the peers whose plan this vehicle holds a copy of (sorted)
    and when the newest of each was sent."""
    held = sorted((pid, float(ps.sent_s)) for pid in set(agent.neighbour_plans) | set(agent._relayed_plans)
                  if pid != agent.id and (ps := newest_copy(agent, pid)) is not None)
    return tuple(p for p, _ in held), tuple(t for _, t in held)


def copy_sent_s(ps: PlanSummary, pid: str) -> float:
    """When the newest copy of ``pid``'s plan that ``ps``'s sender says it holds was sent (``-inf``: none)."""
    for p, t in zip(ps.copies or (), ps.copies_s or (), strict=False):
        if p == pid:
            return float(t)
    return -math.inf


def relays(agent: Agent) -> list[PlanRelay]:
    """The plan copies to relay now: for each peer not heard within ``contact_timeout_s`` (silent to this
    vehicle), its newest copy here, when a neighbour in reach (heard within ``contact_timeout_s``) says
    in a plan sent since this copy was last relayed that its own copy of that peer is older or that it
    has none. One broadcast serves every neighbour in reach; a copy is sent again at most every
    ``plan_period_s`` (a neighbour's next plan says whether it got it). Neighbours whose plans carry no
    ``copies`` (a build without relays) are never relayed to."""
    if not agent.params.relay_plans:
        return []
    ct = agent.params.contact_timeout_s
    now = agent._now
    near = [(nb, ps) for nb, ps in sorted(agent.neighbour_plans.items())
            if ps.copies is not None and now - agent._last_heard.get(nb, -math.inf) <= ct]
    if not near:
        return []
    out: list[PlanRelay] = []
    for pid in sorted(set(agent.neighbour_plans) | set(agent._relayed_plans)):
        ps = newest_copy(agent, pid)
        if ps is None or pid == agent.id or now - agent._last_heard.get(pid, -math.inf) <= ct:
            continue  # heard now: it speaks for itself
        sent_s, at_s = agent._relayed.get(pid, (-math.inf, -math.inf))
        if sent_s == ps.sent_s and now - at_s < agent.params.plan_period_s:
            continue
        since = at_s if sent_s == ps.sent_s else -math.inf
        # a neighbour wants it if a plan it sent since the last relay (its table tells whether that
        # relay reached it) shows an older copy of pid, or none
        if any(nb != pid and nps.sent_s > since and copy_sent_s(nps, pid) < ps.sent_s for nb, nps in near):
            agent._relayed[pid] = (ps.sent_s, now)
            out.append(PlanRelay(agent.id, agent._next_seq(), now, ps))
    return out


def relayed_plan(agent: Agent, msg: PlanRelay) -> None:
    """A neighbour relayed a peer's plan: kept if newer than every copy held (event ``plan_relayed``
    {by, sent_s}), beside the copies heard from the peer itself (``neighbour_plans``). It is that peer's
    word as of when it sent it, not a hearing of the peer (the relayer's ``heard`` table says when it
    heard it). What a take-over of the peer's areas lays reads it (:func:`newest_copy`); where the peer
    is and whether it is lost are judged on the copies heard from it."""
    ps = msg.plan
    pid = ps.sender
    if not agent.params.relay_plans or pid == agent.id or (agent._fleet_known and pid not in agent.peers):
        return
    cur = newest_copy(agent, pid)
    if cur is not None and (ps.plan_rev, ps.sent_s) <= (cur.plan_rev, cur.sent_s):
        return
    agent._relayed_plans[pid] = ps
    agent._log("plan_relayed", pid, by=msg.sender, sent_s=ps.sent_s)
