"""Losing a member out of every survivor's radio reach, one agent at a time (docs/agent.md "Losing a
member"): silence is evidence only where the member's own last broadcast plan puts it within reach, for
as long as that plan holds; a verdict is void once anyone heard the member later; a neighbour's "lost"
counts only if it had heard the member at least as recently as this vehicle knows anyone did."""

from __future__ import annotations

import sys
from pathlib import Path

from common.agent_io import Observations, OwnState
from common.messages import MarketState, Msg, PlanLeg, PlanSummary, TaskInfo, TaskRecord, VehicleState
from companion.agent import Agent
from companion.fleet import Peer

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_agent import SPEED, east_vehicle, make_vehicle  # noqa: E402

FAR = (9000.0, 0.0, 100.0)  # far out of the survivor's 1000 m reach
NEAR = (200.0, 1000.0, 100.0)  # where the survivor waits: 200 m from where the member's plan ends


def _fleet() -> Agent:
    """U1 (the survivor, 1000 m reach) knowing U2 (the member) and U3 (a neighbour)."""
    v1, p1 = east_vehicle("U1", start=(0.0, 1000.0, 100.0), comm_range_m=1000.0)
    others = [make_vehicle(v, (0.0, 1000.0 + 50.0 * k, 100.0), comm_range_m=1000.0)
              for k, v in ((1, "U2"), (2, "U3"))]
    agent = Agent(v1, p1)
    agent.know_fleet([Peer(v1, p1), *(Peer(v) for v in others)])
    return agent


def _plan(t: float, seq: int) -> PlanSummary:
    """U2's plan: far away until 300 s, then (in 100 s) to 200 m from the survivor, there to 2000 s."""
    legs = (PlanLeg(FAR, t, "navigation", None), PlanLeg(FAR, 300.0, "navigation", None),
            PlanLeg((0.0, 1000.0, 100.0), 400.0, "navigation", None),
            PlanLeg((0.0, 1000.0, 100.0), 2000.0, "navigation", None))
    return PlanSummary("U2", seq, t, 1, (), legs, 2000.0 - t, t)


def _neighbour(t: float, **kw: object) -> PlanSummary:
    """U3's plan: waiting by the survivor; ``kw``: its ``heard`` table and the peers it holds lost."""
    legs = (PlanLeg(NEAR, t, "navigation", None), PlanLeg(NEAR, t + 600.0, "navigation", None))
    return PlanSummary("U3", 1, t, 1, (), legs, 600.0, t, **kw)  # type: ignore[arg-type]


def _state(sender: str, t: float, seq: int, pos: tuple[float, float, float] = FAR) -> VehicleState:
    return VehicleState(sender, seq, t, t, pos, (0.0, 0.0, 0.0), 0.0, 0.0)


def _run(agent: Agent, t0: float, t1: float, inbox_at: dict[float, list[Msg]] | None = None,
         kinds: tuple[str, ...] = ("member_lost", "member_rejoined")) -> list[tuple[float, str, str]]:
    """Step ``agent`` at NEAR once a second; ``inbox_at``: what arrives when. The member events."""
    out: list[tuple[float, str, str]] = []
    t = t0
    while t <= t1:
        inbox = list((inbox_at or {}).get(t, []))
        agent.step(t, Observations(OwnState(t, NEAR, 0.0, 0.0, SPEED)), inbox)
        out.extend((e.t_s, e.kind, e.id) for e in agent.pop_events()
                   if e.kind in kinds)
        t += 1.0
    return out


def _heard_until(t1: float) -> dict[float, list[Msg]]:
    """U2 heard (state each second, its plan every 10 s) from 0 to ``t1`` s, far away."""
    inbox: dict[float, list[Msg]] = {}
    for k in range(int(t1) + 1):
        t = float(k)
        msgs: list[Msg] = [_state("U2", t, 2 * k)]
        inbox[t] = msgs + ([_plan(t, 2 * k + 1)] if k % 10 == 0 else [])
    return inbox


def test_a_member_silent_out_of_reach_is_lost_once_its_plan_brings_it_within_reach() -> None:
    # U2 falls silent at 5 s, far away; its plan had it come within reach at ~380 s, long after the
    # plan's first 300 s: the survivor finds it lost then, never before
    agent = _fleet()
    events = _run(agent, 0.0, 600.0, _heard_until(5.0))
    lost = [t for t, kind, who in events if kind == "member_lost" and who == "U2"]
    assert len(lost) == 1 and 380.0 < lost[0] < 480.0, events
    assert "U2" in agent.lost_peers


def test_a_member_whose_plan_the_market_shows_changed_is_not_lost_by_it() -> None:
    # U2 won a key target its broadcast plan does not fly (the gossiped market says so): where it flies
    # now is not known, so the survivor, where the old plan said U2 would come, proves nothing
    agent = _fleet()
    inbox = _heard_until(5.0)
    k1 = TaskInfo("K1", (5000.0, 5000.0, 0.0), frozenset({"rgb"}), 80.0, 60.0, "U2", 4.0)
    inbox[5.0].append(MarketState("U2", 99, 5.0, (TaskRecord("K1", "U2", 0, 1, "U2", 100.0, "open"),),
                                  (), (k1,)))
    events = _run(agent, 0.0, 600.0, inbox)
    assert not [e for e in events if e[1] == "member_lost" and e[2] == "U2"], events


def test_a_verdict_is_void_once_a_neighbour_heard_the_member_later() -> None:
    agent = _fleet()
    inbox = _heard_until(5.0)
    events = _run(agent, 0.0, 470.0, inbox)
    assert [e for e in events if e[1] == "member_lost"], events
    # U3 comes by: it heard U2 at 480 s (after the verdict), 75 s ago, longer than lost_after_s
    u3 = _neighbour(555.0, heard=("U2",), heard_s=(480.0,))
    later = _run(agent, 471.0, 560.0, {555.0: [_state("U3", 555.0, 0, NEAR), u3]})
    assert [(k, w) for _, k, w in later] == [("member_rejoined", "U2")]
    assert "U2" not in agent.lost_peers


def test_a_neighbours_lost_counts_only_if_it_heard_the_member_as_lately_as_anyone() -> None:
    # U2 heard by the survivor until 50 s, far away; U3 says at 120 s it holds U2 lost: its own last
    # hearing of U2 decides whether that verdict stands on a silence the survivor knows was not
    for told_heard_s, believed in ((10.0, False), (50.0, True)):
        agent = _fleet()
        inbox = _heard_until(50.0)
        u3 = _neighbour(120.0, heard=("U2",), heard_s=(told_heard_s,), lost=("U2",))
        inbox[120.0] = [_state("U3", 120.0, 0, NEAR), u3]
        events = _run(agent, 0.0, 125.0, inbox)
        assert bool([e for e in events if e[1] == "member_lost" and e[2] == "U2"]) is believed, events



def test_a_neighbours_lost_stands_on_the_latest_hearing_it_knew_of_not_its_own() -> None:
    # U3 itself last heard U2 at 10 s, but it knew (from another vehicle's table) that U2 was heard at
    # 50 s, and its verdict stands on the silence since: the survivor, which heard U2 until 50 s too,
    # believes it (a verdict judged on U3's own hearing would be taken for stale and U2's tasks left)
    agent = _fleet()
    inbox = _heard_until(50.0)
    u3 = _neighbour(120.0, heard=("U2",), heard_s=(10.0,), lost=("U2",), lost_s=(50.0,))
    inbox[120.0] = [_state("U3", 120.0, 0, NEAR), u3]
    events = _run(agent, 0.0, 125.0, inbox)
    assert [(k, w) for _, k, w in events] == [("member_lost", "U2")], events
    # one that knew of nothing later than 10 s stands on a silence the survivor knows was not
    agent = _fleet()
    inbox = _heard_until(50.0)
    inbox[120.0] = [_state("U3", 120.0, 0, NEAR), _neighbour(120.0, heard=("U2",), heard_s=(10.0,),
                                                            lost=("U2",), lost_s=(10.0,))]
    assert _run(agent, 0.0, 125.0, inbox) == []


def test_a_member_silent_with_a_peer_only_a_quiet_neighbour_told_of_is_lost_not_split() -> None:
    # U2's plan keeps it beside the survivor; it is heard until 400 s. U3, heard until 404 s, said it
    # last heard U4 (which the survivor never heard) at 399 s. While U3 is heard, U2 and U4 silent
    # together are taken for the other side of a split mesh; once U3 has not been heard for
    # lost_after_s its table says nothing of U4's silence since, and U2, silent where it should be
    # heard, is lost (were U4's old silence kept as a split partner, it would never be)
    v1, p1 = east_vehicle("U1", start=(0.0, 1000.0, 100.0), comm_range_m=1000.0)
    others = [make_vehicle(v, (0.0, 1000.0 + 50.0 * k, 100.0), comm_range_m=1000.0)
              for k, v in ((1, "U2"), (2, "U3"), (3, "U4"))]
    agent = Agent(v1, p1)
    agent.know_fleet([Peer(v1, p1), *(Peer(v) for v in others)])
    legs = (PlanLeg(NEAR, 0.0, "navigation", None), PlanLeg(NEAR, 2000.0, "navigation", None))
    far = (PlanLeg(FAR, 0.0, "navigation", None), PlanLeg(FAR, 2000.0, "navigation", None))
    inbox: dict[float, list[Msg]] = {}
    for k in range(405):
        t = float(k)
        msgs: list[Msg] = []
        if k <= 400:
            msgs.append(_state("U2", t, 2 * k, NEAR))
            if k % 10 == 0:
                msgs.append(PlanSummary("U2", 2 * k + 1, t, 1, (), legs, 2000.0 - t, t))
        # U3, far off (it flies out of reach), heard U2 until 400 s and U4 until 399 s
        heard_s = (min(t, 400.0), min(t, 399.0))
        msgs += [_state("U3", t, 2 * k),
                 PlanSummary("U3", 2 * k + 1, t, 1, (), far, 600.0, t, heard=("U2", "U4"), heard_s=heard_s)]
        inbox[t] = msgs
    events = _run(agent, 0.0, 500.0, inbox, kinds=("member_lost", "member_split"))
    lost = [t for t, kind, who in events if kind == "member_lost" and who == "U2"]
    assert len(lost) == 1 and 464.0 <= lost[0] <= 480.0, events
    split = [t for t, kind, who in events if kind == "member_split" and who == "U2"]
    assert split and split[0] < 464.0, events
