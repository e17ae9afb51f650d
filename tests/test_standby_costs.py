"""A finished vehicle's standby valuation: what it costs to send it out again is computed once per
standby plan, task and known obstacles; only the time since the start grows while it waits."""

from __future__ import annotations

import math

import pytest
from test_agent import D1
from test_agent_market import THERMAL_D1, relaunch_world

import common.valuation as valuation_mod
import companion.bids as bids_mod
from common.agent_io import OwnState
from common.messages import ObstacleReport, TaskInfo
from common.plan import Progress
from common.types import KeyTarget
from common.valuation import remaining_plan, value_insertion

THERMAL_D2 = KeyTarget("D2", (D1.position_m[0] - 300.0, D1.position_m[1] + 200.0, D1.position_m[2]),
                       frozenset({"thermal"}), 100.0, 40.0)


def _count(monkeypatch: pytest.MonkeyPatch, module: object, name: str) -> list[int]:
    calls = [0]
    real = getattr(module, name)

    def counted(*args: object, **kwargs: object) -> object:
        calls[0] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, counted)
    return calls


def test_a_vehicle_waiting_on_the_ground_prices_a_task_once_and_its_bid_grows_with_the_wait(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    world, _, a2 = relaunch_world("global", [])
    world.run(50.0)
    assert a2.finished
    info = TaskInfo.from_key_target(THERMAL_D1, "U1", world.t)
    legs = _count(monkeypatch, valuation_mod, "leg_extra_times_s")
    first = a2.valuation(info)
    world.run(world.t + 30.0)
    later = a2.valuation(info)
    assert legs[0] == 1  # home -> orbit -> home costed once, not once per valuation
    assert first.able and later.able
    assert later.extra_s == first.extra_s and later.plan_s == first.plan_s + 30.0
    # the bid is what pricing the standby plan from scratch gives
    fresh = value_insertion(remaining_plan(a2.standby_plan(), a2.vehicle, Progress(0, 0.0), exact_pose=False),
                            a2.vehicle, info, a2.flown_s, a2._vparams, ground_s=a2.ground_s)
    assert later == fresh


def test_an_obstacle_heard_on_the_ground_prices_the_task_again() -> None:
    world, _, a2 = relaunch_world("global", [])
    world.run(50.0)
    info = TaskInfo.from_key_target(THERMAL_D1, "U1", world.t)
    assert a2.valuation(info).able
    # a tower over the target heard from a peer: no safe orbit of it is left
    tower = ObstacleReport("U1", 1, world.t, "T1", D1.position_m, 400.0, 500.0, world.t)
    a2.step(world.t, world.observe(a2), [tower])
    bid = a2.valuation(info)
    assert not bid.able and bid.reason == "obstructed"


def test_a_vehicle_flying_home_lays_its_way_home_once_per_pose_for_every_task(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    world, _, a2 = relaunch_world("global", [])
    world.run(50.0)
    a2._own = OwnState(world.t, (1500.0, 300.0, 100.0), 0.5, 0.0, a2.vehicle.speed_m_s, airborne=True)
    a2._bid_cache = {}
    ways = _count(monkeypatch, bids_mod, "navigation_line")
    b1 = a2.valuation(TaskInfo.from_key_target(THERMAL_D1, "U1", world.t))
    b2 = a2.valuation(TaskInfo.from_key_target(THERMAL_D2, "U1", world.t))
    assert ways[0] == 1  # one way home from this pose, shared by both tasks
    assert b1.able and b2.able and b1.extra_s != b2.extra_s
    plan = a2.standby_plan()
    assert plan.lines[0].start_m == (1500.0, 300.0, 100.0)
    # a new pose: a new way home, starting there
    a2._own = OwnState(world.t + 1.0, (1480.0, 290.0, 100.0), 0.5, 0.0, a2.vehicle.speed_m_s, airborne=True)
    moved = a2.standby_plan()
    assert ways[0] == 2 and moved is not plan and moved.lines[0].start_m == (1480.0, 290.0, 100.0)
    assert math.isclose(moved.lines[0].end_m[0], a2.vehicle.start_m[0])
