"""The in-process simulator flies a whole fleet from one launch site (tests/data/shared_launch.yaml:
paper-4x12 with its two fixed wings and two multirotors starting 8-55 m apart).

Without the departure slots the four would be airborne at their start poses together, well inside
each other's safety radius; with them the report shows no safety episode, every vehicle flies its
mission and lands, every area is mapped and every key target measured, and the report says who waited
how long: a waiting vehicle is on the ground, its mission time runs from its departure."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from common.launch import launch_schedule
from common.scenario import load_scenario
from experiments.runs import simulate
from sitl_mock.fleetsim import SimResult
from sitl_mock.report import build_report
from sitl_mock.sim_flight import ACTIVITY_NAMES

pytestmark = pytest.mark.system
SHARED = Path(__file__).parent / "data" / "shared_launch.yaml"


@pytest.fixture(scope="module")
def run() -> tuple[SimResult, dict[str, Any]]:
    res = simulate(load_scenario(SHARED))
    return res, build_report(res)


def test_the_layout_needs_a_sequence() -> None:
    sc = load_scenario(SHARED)
    kinds = {v.kind for v in sc.vehicles}
    assert kinds == {"fixed_wing", "multirotor"}
    inside = [(a.id, b.id) for i, a in enumerate(sc.vehicles) for b in sc.vehicles[i + 1:]
              if math.dist(a.start_m, b.start_m) < max(a.safety_radius_m, b.safety_radius_m)]
    assert len(inside) >= 4  # all at their start poses at once: that many pairs inside R^s
    assert launch_schedule(sc).groups == (("U1", "U3", "U2", "U4"),)


def test_no_safety_episode_and_the_mission_completes(run: tuple[SimResult, dict[str, Any]]) -> None:
    res, rep = run
    assert rep["safety_violations"] == 0, rep["safety_episodes"]
    assert rep["min_separation_m"] >= 60.0
    assert not rep["time_capped"]
    assert all(v["home"] for v in rep["vehicles"].values())
    low = {a: v["coverage"] for a, v in rep["areas"].items() if v["coverage"] < 0.97}
    assert low == {}
    assert rep["unmeasured_key_targets"] == 0 and rep["conflicts"] == 0


def test_each_waits_on_the_ground_for_its_slot_and_its_mission_time_runs_from_departure(
        run: tuple[SimResult, dict[str, Any]]) -> None:
    res, rep = run
    sched = launch_schedule(res.scenario)
    assert rep["launch"]["groups"] == [["U1", "U3", "U2", "U4"]]
    log = res.log
    waiting = ACTIVITY_NAMES.index("waiting")
    back = []
    for i, vid in enumerate(log.vehicle_ids):
        wait = sched.wait_s(vid)
        entry = rep["vehicles"][vid]
        assert entry["launch_wait_s"] == pytest.approx(wait, abs=res.params.dt_s)
        before = log.t_s < wait - 1e-9
        assert np.all(log.activity[before, i] == waiting)
        assert np.all(log.pos_m[before, i, 2] == 0.0)  # on the ground
        after = np.flatnonzero(~before)[0]
        assert log.activity[after, i] != waiting
        assert np.allclose(log.pos_m[after, i], res.scenario.vehicle(vid).start_m)  # at its start pose
        back.append(entry["launch_wait_s"] + entry["mission_time_s"])
        assert entry["mission_time_s"] == pytest.approx(res.home_at_s[vid] - entry["launch_wait_s"], abs=1e-6)
    assert rep["makespan_s"] == pytest.approx(max(back))
    # nobody senses anything while on the ground
    first = {e["vehicle"]: e["t"] for e in reversed(rep["events"]) if e["kind"] == "sensed_obstacle"}
    for vid, t in first.items():
        assert t >= sched.wait_s(vid) - 1e-9
