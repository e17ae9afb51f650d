"""A finished, landed vehicle never sits on a task (docs/agent.md "Task ledger and invariants"): one it
mapped itself it closes, one it can fly it is sent out for, one it cannot fly goes back to the market
for the others. A companion that ends holding a task (``held_unflyable``) holds one that nobody can fly.

The live case: during a split mesh the other side takes over this vehicle's area A1 (it is lost to
them); the vehicle maps A1 itself and lands; the taker then lands early and gives A1 back to the
market at ``+inf``; this vehicle, having mapped those lines, bids 0 for them and wins them."""

from __future__ import annotations

import math

from test_agent import D1, SPEED, Follower, World, east_vehicle, make_vehicle, strip

from common.agent_io import FollowPath, Observations, OwnState
from common.messages import (
    Claim,
    ClaimRecord,
    Grant,
    MarketState,
    Msg,
    TaskAnnouncement,
    TaskInfo,
    TaskRecord,
    VehicleState,
)
from common.plan import build_vehicle_plan
from common.types import Area
from companion.agent import Agent, AgentParams
from companion.fleet import Peer

A1 = Area("A1", ((1000.0, -200.0), (1400.0, -200.0), (1400.0, 200.0), (1000.0, 200.0)), 100.0,
          frozenset({"rgb"}))
A1_LINES = (1000.0, -110.0, 1400.0, -110.0, 1400.0, 70.0, 1000.0, 70.0)  # what U4 thought U1 had left


def _landed(**params: object) -> tuple[Agent, float]:
    """U1 flies its pre-plan (both lines of A1) to the end and lands at home; the fleet time then."""
    u1 = make_vehicle("U1", (0.0, 0.0, 100.0))
    u4 = make_vehicle("U4", (3000.0, 0.0, 100.0))
    p1 = build_vehicle_plan(u1, [strip("A1", 1000.0, 1400.0, -110.0), strip("A1", 1400.0, 1000.0, 70.0)])
    p4 = build_vehicle_plan(u4, [strip("A3", 2500.0, 2900.0, 0.0)])
    agent = Agent(u1, p1, params=AgentParams(correction=False, **params))  # type: ignore[arg-type]
    agent.know_fleet([Peer(u1, p1), Peer(u4, p4)])
    agent.know_areas([A1])
    agent.peer_gone("U4")  # the mesh split: U4's companion gone for U1 (and U1 for U4, which takes A1 over)
    fly = Follower(u1)
    t = 0.0
    while not agent.finished and t < 2000.0:
        u4 = VehicleState("U4", 1, t, t, (3000.0, 0.0, 100.0), (SPEED, 0.0, 0.0), 0.0, 0.0)
        cmds, _ = agent.step(t, Observations(fly.own(t)), [u4] if t == 0.0 else [])
        fly.command(cmds)
        fly.advance(1.0)
        t += 1.0
    assert agent.finished and "A1" not in agent.auction.held_tasks() and "U4" in agent.lost_peers
    agent.peer_gone("U4", False)  # the mesh is whole again
    return agent, t


def _given_back_area(agent: Agent, t0: float, steps: int = 30) -> list[str]:
    """U4 took A1 over while the two were apart (each lost to the other), landed early and gave A1
    back at ``+inf``; U1, on the ground at home, hears that and claims A1, and U4 grants it. The events
    about A1."""
    info = TaskInfo("A1", (1000.0, -110.0, 100.0), frozenset({"rgb"}), 1.0, 45.0, "U4", t0 - 200.0,
                    area_lines_m=A1_LINES, area_swath_m=180.0)
    released = TaskRecord("A1", "U1", 1, 3, "U4", math.inf, "open")
    kinds: list[str] = []
    seq = 0
    for k in range(steps):
        t = t0 + k
        seq += 1
        inbox: list[Msg] = [MarketState("U4", seq, t, (released,), (), (info,))]
        if k == 0:
            inbox.insert(0, TaskAnnouncement("U4", 0, t0 - 1.0, info))
        own = OwnState(t, (0.0, 0.0, 0.0), 0.0, 0.0, 0.0, airborne=False)
        _, outbox = agent.step(t, Observations(own), inbox)
        for m in outbox:
            if (isinstance(m, Claim) and m.to == "U4" and m.claim.task_id == "A1"
                    and math.isfinite(m.claim.bid_s)):
                granted = TaskRecord("A1", "U1", 2, 0, "U1", m.claim.bid_s, "open")
                seq += 1
                agent.step(t + 0.5, Observations(own), [Grant("U4", seq, t + 0.5, "U1", granted)])
        kinds += [f"{e.kind}:{e.id}" for e in agent.pop_events() if e.id == "A1"]
    return kinds


def test_a_landed_vehicle_given_an_area_it_mapped_itself_closes_it_and_is_done() -> None:
    for allow in (True, False):  # whether or not it may be sent out again: nothing to fly
        agent, t = _landed(allow_relaunch=allow, relaunch_needs_approval=True)
        kinds = _given_back_area(agent, t + 100.0)
        assert "mapped_area:A1" in kinds, kinds
        assert "relaunched:A1" not in kinds and not agent.awaiting_approval
        assert "A1" in agent.completed and agent.auction.status("A1") == "done"
        assert agent.done, agent.auction.held_tasks()


def test_a_vehicle_that_lands_on_an_orbit_it_started_hands_the_target_to_a_peer_that_claims_it() -> None:
    # the autopilot lands (its old mission ran out while the new one was uploaded) as the vehicle enters
    # the orbit of a target it won and locked: the orbit will never be flown, so the target goes back to
    # the market, and a peer's better claim gets it while this vehicle waits for leave to go again
    v, plan = east_vehicle()
    u2 = make_vehicle("U2", (0.0, 600.0, 100.0))
    agent = Agent(v, plan, params=AgentParams(relaunch_needs_approval=True))
    agent.know_fleet([Peer(v, plan), Peer(u2, build_vehicle_plan(u2, [strip("A2", 2000.0, 2500.0, 600.0)]))])
    world = World([agent], key_targets=[D1])
    world.run(600.0, until="started_close_in")
    assert agent.auction.is_locked("D1")
    here = world.followers["U1"].pos
    t = world.t
    rec = agent.auction.record("D1")
    assert rec is not None
    grants: list[Grant] = []
    kinds: list[str] = []
    for k in range(20):
        own = OwnState(t + k, (float(here[0]), float(here[1]), 0.0), 0.0, 0.0, 0.0, airborne=False)
        inbox: list[Msg] = []
        if k >= 5:  # U2, in reach, claims it
            inbox = [Claim("U2", k, t + k, "U1", ClaimRecord("D1", rec.origin, rec.epoch, "U2", 60.0, t + k))]
        _, out = agent.step(t + k, Observations(own), inbox)
        grants += [m for m in out if isinstance(m, Grant) and m.to == "U2"]
        kinds += [f"{e.kind}:{e.data.get('reason')}" for e in agent.pop_events() if e.id == "D1"]
    assert agent.finished and "D1" not in agent.completed
    assert "released:vehicle_lost" in kinds, kinds
    assert grants and grants[0].record.holder == "U2" and grants[0].record.task_id == "D1"
    assert "D1" not in agent.auction.held_tasks() and agent.done


def test_a_vehicle_whose_autopilot_landed_before_a_won_orbit_is_sent_out_again_for_it() -> None:
    # the autopilot flew the old mission home and landed while the plan with D1's orbit was being
    # uploaded: the vehicle gives D1 back as it lands, and then, on the ground at home, is a standby
    # vehicle like any other: nobody else can fly D1 here, so it goes out for it itself
    v, plan = east_vehicle()
    agent = Agent(v, plan)
    world = World([agent], key_targets=[D1])
    world.run(600.0, until="inserted")
    t = world.t
    kinds: list[str] = []
    paths: list[FollowPath] = []
    for k in range(30):
        own = OwnState(t + k, (0.0, 0.0, 0.0), 0.0, 0.0, 0.0, airborne=False)
        cmds, _ = agent.step(t + k, Observations(own), [])
        paths += [c for c in cmds if isinstance(c, FollowPath)]
        kinds += [f"{e.kind}:{e.data.get('reason', '')}" for e in agent.pop_events() if e.id in ("D1", "U1")]
    assert "finished:" in kinds and "released:vehicle_lost" in kinds, kinds
    assert "relaunched:" in kinds, kinds
    assert not agent.finished and "D1" in agent.plan.point_tasks and paths
    assert "D1" not in agent.released  # its own task again: a later failure releases it as any other
