"""The losing-a-member matrix (experiments.fail_matrix): its judge, and a fast subset of its cases.

The whole matrix (every vehicle of the built-in and of generated scenarios failed or restarted at 1/4,
1/3 and 1/2 of its pre-planned flight) is an experiment: ``python -m experiments.fail_matrix``
(docs/EXPERIMENTS.md). Here: the judge flags what a user would see wrong, and a few cases, the
built-in's known hard one among them, come out clean.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest

from common.coverage import coverage_raster
from common.messages import TaskInfo, TaskRecord
from common.scenario import builtin_scenario
from common.types import Scenario
from companion.lost import taken_over_at
from experiments.fail_matrix import (
    REFLY_TOLERANCE,
    fault_times,
    judge_case,
    matrix_scenarios,
    refly_share,
    run_case,
    scenario_cases,
)
from experiments.runs import preplan
from sitl_mock.faults import Fail, Faults

# ---- the judge ------------------------------------------------------------------------------------


def _report() -> dict[str, Any]:
    """A clean two-area, one-target report of the built-in fleet (U3 failed)."""
    return {
        "areas": {"A1": {"coverage": 0.99, "mapped_by": ["U1"]},
                  "A2": {"coverage": 0.98, "mapped_by": ["U2"]}},
        "key_targets": {"D6": {"found_by": "U1", "measured_by": "U4"}},
        "vehicles": {v: {"mission_time_s": 1000.0} for v in ("U1", "U2", "U3", "U4")},
        "ledger": {"tasks": {"D6": {"state": "measured", "reason": None}}},
        "conflicts": 0,
    }


def test_the_judge_passes_a_clean_run_and_flags_each_fault_a_user_would_see() -> None:
    sc = builtin_scenario("paper-4x12")
    clean = _report()
    assert judge_case(clean, clean, sc, "U3")[0] == []
    short = copy.deepcopy(clean)
    short["areas"]["A2"]["coverage"] = 0.90
    twice = copy.deepcopy(clean)
    twice["areas"]["A1"].update(mapped_by=["U1", "U4"], overlap=0.6)
    twice["conflicts"] = 1
    # D6 (thermal: only U4 carries it) dropped as beyond endurance while U4 had time left: refuted
    dropped = copy.deepcopy(clean)
    dropped["key_targets"]["D6"]["measured_by"] = None
    dropped["ledger"]["tasks"]["D6"] = {"state": "unmeasurable", "reason": "beyond_endurance"}
    for rep, key in ((short, "coverage_short"), (twice, "mapped_twice"), (twice, "conflicts"),
                     (dropped, "unmeasured")):
        faults, counts = judge_case(rep, clean, sc, "U3")
        assert faults and counts[key] == 1, (key, faults)
    # the same drop is confirmed when U4 had no time left
    dropped["vehicles"]["U4"]["mission_time_s"] = 3600.0
    assert judge_case(dropped, clean, sc, "U3")[1]["unmeasured"] == 0


def test_a_take_over_counts_only_when_another_vehicle_made_it_for_that_member() -> None:
    def area(by: str, t: float) -> TaskInfo:
        return TaskInfo("A1", (0.0, 0.0, 100.0), frozenset({"rgb"}), 1.0, 50.0, by, t,
                        area_lines_m=(0.0, 0.0, 100.0, 0.0), area_swath_m=40.0)

    rec = TaskRecord("A1", "U2", 1, 0, "U3", 500.0, "open")
    target = TaskInfo("K1", (0.0, 0.0, 0.0), frozenset({"rgb"}), 50.0, 60.0, "U3", 90.0)
    assert taken_over_at("U2", "U1", [(rec, area("U3", 300.0))]) == 300.0
    assert taken_over_at("U2", "U1", [(rec, area("U2", 300.0))]) == float("-inf")  # its own hand-on
    assert taken_over_at("U2", "U3", [(rec, area("U3", 300.0))]) == float("-inf")  # this vehicle's own
    assert taken_over_at("U4", "U1", [(rec, area("U3", 300.0))]) == float("-inf")  # another member's
    assert taken_over_at("U2", "U1", [(TaskRecord("K1", "U2", 1, 0, "U3", 9.0, "open"), target)]) \
        == float("-inf")  # a key target is not a take-over of areas


def test_a_line_flown_again_after_a_restart_is_a_refly_and_its_neighbour_is_not() -> None:
    # a 400 m square mapped in five lines 80 m apart (swath 100 m, side-lap 0.2): the vehicle stopped
    # after the first two lines
    square = ((0.0, 0.0), (400.0, 0.0), (400.0, 400.0), (0.0, 400.0))
    lines = [np.array([[0.0, y], [400.0, y]]) for y in (40.0, 120.0, 200.0, 280.0, 360.0)]
    before, rest = lines[:2], lines[2:]
    # going on with the third line: the swaths side by side overlap by design (a plain intersection of
    # the swaths reads that as a re-fly), no ground is mapped again
    both = coverage_raster(square, before, 100.0)
    after = coverage_raster(square, rest, 100.0)
    assert (both.covered & after.covered & both.mappable).sum() / both.mappable.sum() > REFLY_TOLERANCE
    assert refly_share(square, before, rest, 100.0, 0.2) == 0.0
    # starting again from the second line: one line of five, a fifth of the square, mapped again
    assert refly_share(square, before, lines[1:], 100.0, 0.2) == pytest.approx(0.2, abs=0.02)
    # from the first: two lines
    assert refly_share(square, before, lines, 100.0, 0.2) == pytest.approx(0.4, abs=0.03)


# ---- a fast subset of the matrix ------------------------------------------------------------------


@pytest.fixture(scope="module")
def builtin() -> tuple[Scenario, Any, dict[str, Any]]:
    sc = builtin_scenario("paper-4x12")
    plan, _ = preplan(sc)
    clean, _ = run_case(sc, plan, Faults())
    return sc, plan, clean


@pytest.mark.system
@pytest.mark.timeout(900)  # a corrected built-in run: ~25 s of CPU, minutes on a loaded machine
def test_losing_u3_early_leaves_d6_measured_and_no_area_mapped_twice(
    builtin: tuple[Scenario, Any, dict[str, Any]],
) -> None:
    # U3 fails at 400 s; U4, the only thermal vehicle, finds it lost and takes its areas: it must not
    # take so much that D6 (thermal) goes beyond its endurance, and a survivor that never heard U3's
    # plan must not map A4 again, which U3 had mapped
    sc, plan, clean = builtin
    rep, _ = run_case(sc, plan, Faults((Fail("U3", 400.0),)))
    faults, counts = judge_case(rep, clean, sc, "U3")
    assert rep["key_targets"]["D6"]["measured_by"] == "U4"
    assert counts["conflicts"] == 0 and counts["mapped_twice"] == 0 and counts["unmeasured"] == 0, faults
    lost_at = [e["t"] for e in rep["events"] if e["kind"] == "member_lost" and e["id"] == "U3"]
    assert len(lost_at) == 3  # every survivor found it lost


@pytest.mark.system
@pytest.mark.timeout(900)  # a corrected built-in run: ~25 s of CPU, minutes on a loaded machine
@pytest.mark.parametrize("vehicle", [
    "U2",
    # stopped at 513 s on A12's second line, U1 goes on with the lines beside it (their side-lap with
    # the lines flown before is no re-fly)
    "U1",
])
def test_a_restart_a_third_in_rejoins_without_reflying(builtin: tuple[Scenario, Any, dict[str, Any]],
                                                       vehicle: str) -> None:
    sc, _, _ = builtin
    _, cases = scenario_cases(sc, (1.0 / 3.0,), ("restart",), vehicles=(vehicle,))
    assert len(cases) == 1 and cases[0].refly <= REFLY_TOLERANCE and cases[0].conflicts == 0, cases


@pytest.mark.system
@pytest.mark.timeout(900)  # a corrected built-in run: ~25 s of CPU, minutes on a loaded machine
def test_a_generated_fleet_loses_its_longest_flyer_a_third_in_and_finishes_clean() -> None:
    sc = matrix_scenarios(1, seed=2, builtin=False)[0]
    plan, _ = preplan(sc)
    victim = max(plan.vehicles, key=lambda v: plan.vehicles[v].flight_time_s)
    clean, _ = run_case(sc, plan, Faults())
    (at,) = fault_times(plan, victim, (1.0 / 3.0,))
    rep, _ = run_case(sc, plan, Faults((Fail(victim, at),)))
    faults, _ = judge_case(rep, clean, sc, victim)
    assert faults == [], faults


@pytest.mark.system
@pytest.mark.timeout(900)
def test_a_member_found_lost_on_the_way_home_has_its_areas_mapped_after_landing() -> None:
    # U1 fails at 290 s out of every survivor's reach; U3 finds it lost only on its way home, when it
    # cannot bid: what U1 left is offered again once U3 has landed, and the run waits for that (A3,
    # which U1 mapped while nobody heard it, is flown again from U3's old copy of U1's plan: a limit)
    sc = matrix_scenarios(1, seed=1, builtin=False)[0]
    plan, _ = preplan(sc)
    clean, _ = run_case(sc, plan, Faults())
    (at,) = fault_times(plan, "U1", (1.0 / 3.0,))
    rep, _ = run_case(sc, plan, Faults((Fail("U1", at),)))
    faults, counts = judge_case(rep, clean, sc, "U1")
    assert counts["coverage_short"] == 0 and counts["unmeasured"] == 0, faults
    assert {"A4", "A5"} <= {e["id"] for e in rep["events"] if e["kind"] == "area_taken_over"}
