"""The ledger's guard on area tasks (docs/agent.md "Task ledger and invariants"): a plan change that
takes out all the lines of an area task this vehicle holds, with no step saying where the area went,
never leaves it to be closed with nothing flown; its lines are laid again.

The live case (soak mixed 26/28, thin_tiny_areas 30 at seed 0): U1 took over U4's area A1 while U4 was
thought lost and heard U4 again in the very step U4 heard of U1's take-over; U4's first plan since
then has no A1 in it (and does not list it mapped). U1 flies A1: it reads no "flew it all" into a plan
that cannot be a yield to a lock it had not made yet. Each would otherwise leave A1 to the other."""

from __future__ import annotations

import numpy as np
from test_agent import SPEED, Follower, make_vehicle, strip
from test_lost_evidence import A1

from common.agent_io import Observations
from common.messages import PlanLeg, PlanSummary, VehicleState
from common.plan import build_vehicle_plan
from companion.agent import Agent, AgentParams
from companion.fleet import Peer
from companion.ledger import guard_held_areas, held_area_lines


def _a1_mapped_share(track: list[tuple[float, float]], swath_m: float) -> float:
    """The share of A1's ground within half a swath of the track flown."""
    gx, gy = np.meshgrid(np.linspace(1010.0, 1390.0, 20), np.linspace(-190.0, 190.0, 20))
    ground = np.column_stack([gx.ravel(), gy.ravel()])
    pts = np.array(track, dtype=float)
    d = np.min(np.linalg.norm(ground[:, None, :] - pts[None, :, :], axis=-1), axis=1)
    return float(np.mean(d <= 0.5 * swath_m))


def _taker(lost: bool = True) -> tuple[Agent, Follower, list[tuple[str, str]], list[tuple[float, float]]]:
    """U1, flying A3, finds U4 lost (its liveliness gone, silent) and takes over A1 from U4's pre-plan
    (``lost`` False: U4's liveliness not yet gone)."""
    u1 = make_vehicle("U1", (0.0, 0.0, 100.0))
    u4 = make_vehicle("U4", (3000.0, 600.0, 100.0))
    p1 = build_vehicle_plan(u1, [strip("A3", 200.0, 1800.0, -600.0)])
    p4 = build_vehicle_plan(u4, [strip("A1", 1000.0, 1400.0, -110.0), strip("A1", 1400.0, 1000.0, 70.0)])
    agent = Agent(u1, p1, params=AgentParams(correction=False))
    agent.know_fleet([Peer(u1, p1), Peer(u4, p4)])
    agent.know_areas([A1])
    if lost:
        agent.peer_gone("U4")  # U4 lost to U1 once silent: U1 takes A1 over (U4 never sent a plan)
    return agent, Follower(u1), [], []


def test_a_taker_whose_member_is_heard_with_the_area_gone_from_its_plan_still_flies_it() -> None:
    agent, fly, kinds, track = _taker()
    t, seq, back_s = 0.0, 0, None
    while not agent.finished and t < 2500.0:
        inbox: list[object] = []
        span = agent._area_span("A1")
        if back_s is None and span is not None and agent.progress.line_index >= span[0]:
            back_s = t  # U1 is on its way into A1: U4 is heard again, its plan has A1 no longer
            agent.peer_gone("U4", False)
        if back_s is not None or t == 0.0:  # heard at the start, then silent until back_s
            seq += 1
            inbox.append(VehicleState("U4", seq, t, t, (3000.0, 600.0, 100.0), (SPEED, 0.0, 0.0), 0.0, 0.0))
            if t == back_s:
                leg = PlanLeg((3000.0, 600.0, 100.0), t + 10.0, "navigation", "U4")
                inbox.append(PlanSummary("U4", seq, t, 5, ("U4",), (leg,), 10.0, t))
        cmds, _ = agent.step(t, Observations(fly.own(t)), inbox)  # type: ignore[arg-type]
        kinds.extend((e.kind, e.id) for e in agent.pop_events())
        fly.command(cmds)
        fly.advance(1.0)
        track.append((float(fly.pos[0]), float(fly.pos[1])))
        t += 1.0
    assert back_s is not None, "U1 never entered the area it took over"
    assert ("member_rejoined", "U4") in kinds
    assert ("mapped_area", "A1") in kinds
    assert _a1_mapped_share(track, agent.vehicle.swath_width_m) >= 0.95, "A1 closed with its ground not flown"


def test_a_held_area_task_whose_lines_a_step_drops_unexplained_is_laid_again() -> None:
    agent, fly, kinds, _ = _taker()
    t = 0.0
    while ("inserted", "A1") not in kinds and t < 600.0:
        u4 = VehicleState("U4", 1, t, t, (3000.0, 600.0, 100.0), (SPEED, 0.0, 0.0), 0.0, 0.0)
        heard = [u4] if t == 0.0 else []
        cmds, _ = agent.step(t, Observations(fly.own(t)), heard)
        kinds.extend((e.kind, e.id) for e in agent.pop_events())
        fly.command(cmds)
        fly.advance(1.0)
        t += 1.0
    assert ("inserted", "A1") in kinds
    before = held_area_lines(agent)
    assert before.get("A1", 0) > 0
    assert agent._cut_area("A1")  # a plan change that says nothing of where A1 went
    assert not [ln for ln in agent.plan.lines if ln.task == "A1" and ln.kind == "mapping"]
    guard_held_areas(agent, before)
    events = [(e.kind, e.id) for e in agent.pop_events()]
    assert ("lines_dropped", "A1") in events and ("inserted", "A1") in events
    assert [ln for ln in agent.plan.lines if ln.task == "A1" and ln.kind == "mapping"]
