"""Losing a member (docs/agent.md "Losing a member"): where a silent peer is by its broadcast plan,
whether this vehicle should have heard it, and the verdict that it is lost (its open key targets taken
over and its unfinished areas offered again, :mod:`companion.takeover`), split off, or back. Functions of
the :class:`~companion.agent.Agent` they act on (bound as its methods)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from common.messages import PlanSummary
from companion.lost import unfinished_area_lines

if TYPE_CHECKING:
    from companion.agent import Agent


# a silent peer is expected to be heard only while it is (by its broadcast plan) within this fraction of
# the two radio ranges (a margin for flying off the plan between two broadcasts)
LOST_REACH_FRAC = 0.9


def peer_gone(agent: Agent, vehicle_id: str, gone: bool = True) -> None:
    """The mesh says ``vehicle_id``'s companion is gone (its Zenoh liveliness token was dropped), or
    back (``gone=False``). A gone peer silent for ``lost_after_s`` is lost wherever it is."""
    if gone:
        agent._gone.add(vehicle_id)
    else:
        agent._gone.discard(vehicle_id)


def where(agent: Agent, pid: str) -> tuple[Sequence[float], float] | None:
    """Where ``pid`` said it would be now, and how far from there it may be (m): its broadcast plan
    interpolated (its end, home, once the plan should be over), off by 0; else its last state, off by
    as far as it can have flown since (0 on the ground): a state says where a vehicle was, not where
    it went. None when the plan is stale (``_plan_stale``)."""
    track = agent._track_of(pid)
    if track is not None:
        return [float(np.interp(agent._now, track[0], track[1][:, k])) for k in range(3)], 0.0
    ps = agent.neighbour_plans.get(pid)
    st = agent.neighbours.get(pid)
    if ps is not None and ps.legs:
        home = home_after(agent, pid)
        return (home[1], 0.0) if home is not None and agent._now >= home[0] else None
    if st is None:
        return None
    if st.airborne is False:
        return st.position_m, 0.0
    peer = agent.peers.get(pid)
    speed = max(math.hypot(*st.velocity_m_s), peer.vehicle.speed_m_s if peer is not None else 0.0)
    return st.position_m, speed * max(agent._now - agent._heard_at.get(pid, agent._now), 0.0)


def track_of(agent: Agent, pid: str) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """``pid``'s broadcast plan as (times, positions), or None without one, when it is stale, or when
    anyone heard ``pid`` more than ``plan_period_s`` after it sent it (it has sent a newer one since)."""
    ps = agent.neighbour_plans.get(pid)
    if ps is None or not ps.legs or agent._plan_stale(pid, ps):
        return None
    if agent._heard_any.get(pid, -math.inf) > ps.sent_s + agent.params.plan_period_s + \
            agent.params.contact_timeout_s:
        return None  # heard (by anyone) since it sent a newer plan this vehicle does not have
    ts = np.array([leg.t_s for leg in ps.legs], dtype=float)
    return ts, np.array([leg.position_m for leg in ps.legs], dtype=float).reshape(-1, 3)


def home_after(agent: Agent, pid: str) -> tuple[float, Sequence[float]] | None:
    """Where ``pid``'s plan copy ends (home) and from when it should be there, for a copy it has sent
    a newer plan since (:func:`track_of` is None) that the market does not show changed
    (:func:`plan_stale`): the newer plan flies the same tasks, so where it is in flight is not known,
    but it ends at the same home. It is there by the copy's end time plus how much later than the copy
    the newer plans can be: the time from the copy to the latest anyone heard ``pid`` (each plan at
    most as late as its age) and ``lost_after_s`` after that (the lateness window of :func:`expected`).
    None without such a copy."""
    ps = agent.neighbour_plans.get(pid)
    if ps is None or not ps.legs or agent._plan_stale(pid, ps):
        return None
    late = max(agent._heard_any.get(pid, -math.inf) - ps.sent_s, 0.0) + (agent.params.lost_after_s or 0.0)
    return float(ps.legs[-1].t_s) + late, ps.legs[-1].position_m


def plan_stale(agent: Agent, pid: str, ps: PlanSummary) -> bool:
    """The market (gossiped multi-hop) says ``pid``'s plan changed since it broadcast ``ps``: it holds
    a task ``ps`` does not fly (a key target or a lost member's area, won or taken over since), or
    another vehicle holds or did one ``ps`` flies. Where it is then is not known: its silence proves
    nothing."""
    planned = set(ps.tasks)
    for tid in agent.auction.known_tasks():
        rec = agent.auction.record(tid)
        if rec is None:
            continue
        flies = rec.holder == pid and (rec.status == "locked" or (rec.status == "open"
                                                                    and math.isfinite(rec.price_s)))
        if flies and tid not in planned:
            return True
        if tid in planned and rec.holder != pid and rec.holder is not None:
            return True
    return False


def won_since(agent: Agent, pid: str, ps: PlanSummary) -> bool:
    """The market shows ``pid`` holding a task (open at a finite price, or locked) that its plan
    ``ps`` does not fly: it won it after it sent ``ps`` (the first half of :func:`plan_stale`; the
    second, another vehicle holding a task ``ps`` flies, is what a take-over of ``pid`` makes)."""
    planned = set(ps.tasks)
    for tid in agent.auction.known_tasks():
        rec = agent.auction.record(tid)
        if rec is None or rec.holder != pid or tid in planned:
            continue
        if rec.status == "locked" or (rec.status == "open" and math.isfinite(rec.price_s)):
            return True
    return False


def reporters(agent: Agent) -> list[tuple[str, PlanSummary]]:
    """Neighbours whose broadcast plan (with its ``heard`` table) is fresh: within ``lost_after_s``."""
    after = agent.params.lost_after_s or math.inf
    return [(nb, ps) for nb, ps in sorted(agent.neighbour_plans.items())
            if nb not in agent.lost_peers and agent._now - agent._last_heard.get(nb, -math.inf) < after]


def expected(agent: Agent, pid: str, listeners: Sequence[tuple[str, Sequence[float]]]) -> bool:
    """``pid`` should be heard by one of ``listeners`` (id, position): where it said it would be is
    within ``LOST_REACH_FRAC`` of the two radio ranges of one of them (always, without ranges), give or
    take how far it may be from there, over the whole lateness window: the times its broadcast plan
    gave from ``now - late`` to ``now``, ``late``
    the plan's age up to ``lost_after_s`` (a vehicle is at most as late as the time since its plan,
    and a longer delay comes from a task, which makes the plan stale in the market)."""
    peer = agent.peers.get(pid)
    if peer is None:
        return True
    track = agent._track_of(pid)
    if track is not None:
        ps = agent.neighbour_plans[pid]
        late = min(max(agent._now - ps.sent_s, 0.0), agent.params.lost_after_s or 0.0)
        n = 1 + int(math.ceil(late / agent.params.plan_sample_s))
        times = np.linspace(agent._now - late, agent._now, n)
        where = np.stack([np.interp(times, track[0], track[1][:, k]) for k in range(3)], axis=1)
        off_m = 0.0
    else:
        w = agent._where(pid)
        if w is None:
            return False  # no telling where it is: its silence proves nothing
        where, off_m = np.array([w[0]], dtype=float), w[1]
    for lid, pos in listeners:
        lv = agent.vehicle if lid == agent.id else (agent.peers[lid].vehicle if lid in agent.peers else None)
        reach = math.inf if lv is None else min(lv.comm_range_m, peer.vehicle.comm_range_m)
        if not math.isfinite(reach):
            return True
        d = np.linalg.norm(where - np.asarray(pos, dtype=float)[None, :3], axis=1)
        if float(d.max()) + off_m <= LOST_REACH_FRAC * reach:
            return True
    return False


def check_lost(agent: Agent) -> None:
    """Declare lost (event ``member_lost``) a peer this vehicle stopped hearing while it should have
    heard it, and has not heard since for ``lost_after_s``: for ``lost_evidence_s`` after it was last
    heard, where it said it would be (its broadcast plan) stayed within ``LOST_REACH_FRAC`` of the two
    radio ranges for ``lost_evidence_s`` at a stretch; or whose liveliness
    token is gone; or that a neighbour holds lost (``PlanSummary.lost``) and that this vehicle has not
    heard for ``lost_after_s`` either. Nobody must have heard it meanwhile (``PlanSummary.heard`` of
    the neighbours). Found again once anyone has (``member_rejoined``). A peer that went out of reach
    is never lost by this vehicle's own count: where it flies then is a guess (its plan may have
    changed since), and silence is what radio islands are made of."""
    after = agent.params.lost_after_s
    if after is None or agent._own is None:
        return
    reporters = agent._reporters()
    # what a neighbour's heard table said stays true once that neighbour is no longer fresh: the
    # latest anyone heard a peer never goes back (else a silence already judged would count again
    # as evidence from an older hearing, and an old plan copy would pass for its newest plan)
    last: dict[str, float] = dict(agent._heard_any)
    for pid, t in agent._last_heard.items():
        last[pid] = max(last.get(pid, -math.inf), t)
    # the same from this vehicle and its fresh neighbours alone (who it hears from now): the split rule
    # judges on these, for a table of a neighbour no longer heard says nothing of the silence since
    recent: dict[str, float] = dict(agent._last_heard)
    # peer -> the latest a neighbour that holds it lost knew anyone had heard it (``PlanSummary.lost_s``;
    # its own hearing, ``heard_s``, from a sender without it): its verdict stands on the silence from
    # then on, so it is void once this vehicle knows the peer was heard later
    said_lost: dict[str, float] = {}
    for _, ps in reporters:
        table = dict(zip(ps.heard or (), ps.heard_s or (), strict=False))
        for pid, t in table.items():
            if pid != agent.id and (pid in agent.peers or not agent._fleet_known):
                last[pid] = max(last.get(pid, -math.inf), float(t))
                recent[pid] = max(recent.get(pid, -math.inf), float(t))
        basis = dict(zip(ps.lost or (), ps.lost_s or (), strict=False))
        for pid in ps.lost or ():
            said = basis.get(pid, table.get(pid, -math.inf))
            said_lost[pid] = max(said_lost.get(pid, -math.inf), float(said))
    agent._heard_any = last
    me = [(agent.id, agent._own.position_m)]
    changed = False
    for pid, t in sorted(last.items()):
        silent = agent._now - t
        own_t = agent._last_heard.get(pid, -math.inf)
        # (when last heard, since when it has been within reach by its plan while silent, suspect)
        # the evidence counts from the latest anyone heard it (a sign of life voids what came before)
        watch = agent._watch_silence.get(pid)
        if watch is None or watch[0] != t:
            watch = (t, t, False)
        if not watch[2] and agent._now - own_t > agent.params.contact_timeout_s:
            if not agent._expected(pid, me):
                watch = (t, math.inf, False)  # out of reach: its silence proves nothing (yet)
            else:
                since = min(watch[1], agent._now)
                watch = (t, since, agent._now - since >= agent.params.lost_evidence_s)
        agent._watch_silence[pid] = watch
        if silent < after:
            agent._split_said.discard(pid)
        if pid in agent.lost_peers:
            # heard again, or heard (by anyone) later than this vehicle found it lost: the verdict
            # stood on a silence that was not (the other side of a split mesh told of it late); or a
            # verdict on where its plan copy put it, and the market now shows that plan changed since
            # (it won a task the copy does not fly): where it was is not known, as before the verdict
            copy = agent.neighbour_plans.get(pid)
            moved = (agent._lost_by_plan.get(pid, False) and copy is not None
                     and won_since(agent, pid, copy))
            if silent < after or t > agent.lost_peers[pid] or moved:
                since = agent.lost_peers.pop(pid)
                agent._lost_by_plan.pop(pid, None)
                agent._watch_silence.pop(pid, None)  # its evidence is judged again from scratch
                changed = True
                agent._log("member_rejoined", pid, lost_s=agent._now - since, plan_changed=moved)
                agent._give_areas_back(pid, since)
            continue
        if silent < after or agent._now - own_t < after:
            continue
        gone = pid in agent._gone
        told = said_lost.get(pid, -math.inf) + agent.params.contact_timeout_s >= t
        # two or more peers that fell silent at the same moment (to everyone this vehicle hears
        # from) are on the other side of a split mesh, not lost: a split is waited out
        split = [q for q, tq in recent.items() if q != pid and abs(tq - t) <= agent.params.split_window_s
                 and agent._now - tq >= after]
        if split and not gone:
            if pid not in agent._split_said:
                agent._split_said.add(pid)
                agent._log("member_split", pid, silent_s=silent, together=sorted(split))
            continue
        if gone or told or (watch[2] and math.isfinite(own_t)):
            agent.lost_peers[pid] = agent._now
            agent._lost_by_plan[pid] = not (gone or told)
            changed = True
            agent._log("member_lost", pid, silent_s=silent, liveliness=gone, told=told)
    for aid in sorted(set(agent._area_held) - agent._area_locked - agent._completed):
        owner = agent._taken_from(aid)
        if owner is not None and owner in agent.peers and owner not in agent.lost_peers:
            agent._give_areas_back(owner)  # won from a taker of a member that is not lost to this one
    for aid, (pid, lost_s, back_s) in sorted(agent._trim_pending.items()):
        fresh, peer = agent.neighbour_plans.get(pid), agent.peers.get(pid)
        if aid in agent._completed or peer is None or peer.preplan is None or pid in agent.lost_peers:
            del agent._trim_pending[aid]
        elif fresh is not None and fresh.sent_s > lost_s:  # its first plan since it was found lost
            del agent._trim_pending[aid]
            unflown = aid not in agent._area_locked  # a take-over is locked at its first mapping line
            if aid in fresh.tasks and unflown:  # the member flies it (its plan is the newer word)
                if agent.auction.give_up(aid, agent._now):
                    agent._remove_area(aid)
                    agent._log("given_back", aid, to=pid)
            elif aid in fresh.tasks:
                band = unfinished_area_lines(peer.preplan, fresh, agent.areas).get(aid, ())
                agent._trim_area(aid, band, peer.vehicle.swath_width_m)
            elif aid in (fresh.mapped or ()):  # it says it mapped all of it: the task is done
                agent._trim_area(aid, (), peer.vehicle.swath_width_m, done=True)
            elif not unflown and fresh.sent_s <= back_s:
                # sent before this one locked it (no yield to that lock): it flew it all
                agent._trim_area(aid, (), peer.vehicle.swath_width_m)
    if changed:
        waits: dict[str, float] = {}
        for pid in sorted(agent.lost_peers):
            if agent.lost_peers[pid] == agent._now:
                waits.update({t: ts for t, ts in agent._plan_done_s(pid).items() if t not in agent.areas})
        agent.auction.set_lost(agent.lost_peers, waits)
        agent._urgent = True
        for pid in sorted(agent.lost_peers):
            if agent.lost_peers[pid] == agent._now:
                agent._take_areas(pid)
                for tid in sorted(t for t, who in agent.deferred.items() if who == pid):
                    del agent.deferred[tid]  # left to a sweeper now lost: into the market after all
                    agent.auction.on_discover(agent._deferred_info[tid], agent._now)
                    agent._log("undeferred", tid, lost=pid)
    elif agent.lost_peers and agent._now - agent._retake_s >= agent.params.plan_period_s:
        # what a lost member left that nobody took (every survivor unable then: flying home, say)
        # is offered again: a vehicle that has landed since bids as if sent out again
        agent._retake_s = agent._now
        agent._retook_finished |= agent._finished
        for pid in sorted(agent.lost_peers):
            agent._take_areas(pid, untaken_only=True)
