"""The agent in the market: finished vehicles are sent out again; no task is left without a way to fly it."""

from __future__ import annotations

import math
from collections.abc import Iterable

from test_agent import D1, Follower, World, east_vehicle, make_vehicle, strip

from common.agent_io import Command, FollowPath, OwnState
from common.messages import Command as GcsCommand
from common.messages import TaskInfo
from common.plan import build_vehicle_plan
from common.types import KeyTarget
from companion.agent import Agent, AgentParams
from companion.fleet import Peer

THERMAL_D1 = KeyTarget("D1", D1.position_m, frozenset({"thermal"}), 100.0, 40.0)


class Relauncher(Follower):
    """The test world's follower, but a FollowPath after landing takes off again (as the simulator does)."""

    def command(self, commands: Iterable[Command]) -> None:
        for c in commands:
            if isinstance(c, FollowPath):
                self.landed = False
            super().command([c])

    def own(self, t: float) -> OwnState:
        o = super().own(t)
        airborne = not self.landed
        return OwnState(o.t_s, o.position_m, o.heading_rad, o.pitch_rad, o.speed_m_s, airborne=airborne)


def relaunch_world(valuation: str, key_targets: list[KeyTarget]) -> tuple[World, Agent, Agent]:
    v1, p1 = east_vehicle("U1")
    v2 = make_vehicle("U2", (600.0, -700.0, 100.0), sensors=frozenset({"rgb", "thermal"}))
    a1 = Agent(v1, p1, params=AgentParams(valuation=valuation))
    a2 = Agent(v2, build_vehicle_plan(v2, []), params=AgentParams(valuation=valuation))  # nothing to do
    world = World([a1, a2], key_targets=key_targets)
    world.followers = {a.id: Relauncher(a.vehicle) for a in world.agents}
    return world, a1, a2


def test_a_vehicle_that_finished_first_is_sent_out_for_a_target_only_it_can_measure() -> None:
    world, a1, a2 = relaunch_world("marginal", [THERMAL_D1])
    world.step()
    assert a2.finished and a2.done  # an empty pre-plan: finished (and landed) at once
    world.run(900.0, until="measured_key_target")
    steps = ["won", "relaunched", "inserted", "locked", "started_close_in", "measured_key_target"]
    assert [k for k in world.kinds("U2", "D1") if k in steps] == steps
    assert "inserted" not in world.kinds("U1", "D1")  # U1 cannot measure it: held at +inf, never flown
    # U2 flew home -> orbit -> home, then comes back down
    world.run(world.t + 600.0)
    assert a2.done and world.followers["U2"].landed
    assert a1.auction.status("D1") == "done"


def test_a_finished_vehicle_bids_from_home_with_the_time_already_passed() -> None:
    world, a1, a2 = relaunch_world("global", [])
    world.run(50.0)
    assert a2.finished
    info = TaskInfo.from_key_target(THERMAL_D1, "U1", world.t)
    bid = a2.valuation(info)
    assert bid.able and bid.plan_s == world.t - 1.0  # P = time since its first step (t = 0), nothing left
    out_m = math.dist((600.0, -700.0), THERMAL_D1.position_m[:2]) - THERMAL_D1.survey_radius_m
    assert bid.extra_s >= 2.0 * out_m / a2.vehicle.speed_m_s + THERMAL_D1.survey_time_s  # there and back
    assert bid.value_s == bid.extra_s + bid.plan_s
    a2.step(world.t, world.observe(a2), [GcsCommand("gcs", 1, world.t, "return", None)])
    assert not a2.valuation(info).able  # a ground-station return is final


def test_a_finished_holder_of_a_task_it_cannot_fly_is_not_done() -> None:
    # U2 (no thermal) finds nothing; U1 finishes holding a thermal target nobody can fly: not done
    v1, p1 = east_vehicle("U1", areas=[strip("A1", 1400.0, 1600.0, 0.0)])
    a1 = Agent(v1, p1)
    world = World([a1], key_targets=[THERMAL_D1])
    world.followers = {a1.id: Relauncher(a1.vehicle)}
    world.run(1200.0)
    assert a1.finished and a1.auction.held_tasks() == ["D1"]
    assert not a1.done


def test_a_vehicle_is_sent_out_at_most_once_for_a_task_it_failed_and_then_gives_it_up() -> None:
    """U2, relaunched for the thermal target only it can measure, loses the orbit from its plan (as a
    correction's detour round a tower next to it does): it releases the target, comes home, is not sent
    out for it again, and (knowing the fleet: U1 has no thermal camera) gives it up as unmeasurable."""
    import dataclasses

    world, a1, a2 = relaunch_world("global", [THERMAL_D1])
    peers = [Peer(a.vehicle, a.preplan) for a in (a1, a2)]
    a1.know_fleet(peers)
    a2.know_fleet(peers)
    world.run(900.0, until="relaunched")
    assert "D1" in a2.plan.point_tasks
    a2.plan = dataclasses.replace(a2.plan, lines=tuple(
        dataclasses.replace(ln, kind="navigation") if ln.task == "D1" else ln for ln in a2.plan.lines))
    world.run(world.t + 1500.0)
    assert world.kinds("U2", "D1").count("relaunched") == 1
    released = [e for e in world.events if e.kind == "released" and e.id == "D1"]
    assert [(e.vehicle, e.data["reason"]) for e in released] == [("U2", "plan_error")]
    (gone,) = [e for e in world.events if e.kind == "unmeasurable"]
    assert gone.vehicle == "U2" and gone.data["vehicles"] == ["U2"]
    assert a1.done and a2.done and a2.auction.holder("D1") is None
