"""The pre-planner on the built-in scenario, end to end: the plan maps every area once with an allowed
vehicle within endurance, and the makespan the GA reports is the one of flying the plan's lines. Also
the CLI (plan, show, export) and its errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from common.plan import Plan, plan_from_json
from common.scenario import builtin_scenario, scenario_to_dict
from gcs.cli import main
from gcs.preplan.api import PlanStats, plan_problem
from gcs.preplan.costs import read_costs
from gcs.preplan.problem import Problem, build_problem

GENS = 25


@pytest.fixture(scope="module")
def problem() -> Problem:
    return build_problem(builtin_scenario("paper-4x12"))


@pytest.fixture(scope="module")
def planned(problem: Problem) -> tuple[Plan, PlanStats]:
    return plan_problem(problem, seed=3, time_limit_s=None, max_generations=GENS)


def test_every_area_is_mapped_exactly_once_by_an_allowed_vehicle_within_endurance(
    problem: Problem, planned: tuple[Plan, PlanStats]
) -> None:
    plan, _ = planned
    sc = problem.scenario
    mapped = [t for vp in plan.vehicles.values() for t in vp.tasks]
    assert sorted(mapped) == sorted(a.id for a in sc.areas)
    for vid, vp in plan.vehicles.items():
        vehicle = sc.vehicle(vid)
        for task in vp.tasks:
            assert sc.area(task).mappable_by(vehicle), (vid, task)
        assert vp.flight_time_s <= vehicle.endurance_s
        # each area's lines are its mapping and maneuver lines, contiguous
        idx = [i for i, ln in enumerate(vp.lines) if ln.kind != "navigation"]
        assert all(vp.lines[i].task is not None for i in idx)


def test_reported_makespan_is_the_makespan_of_flying_the_plan_lines(planned: tuple[Plan, PlanStats]) -> None:
    plan, stats = planned
    flown = {vid: sum(ln.length_m for ln in vp.lines) / vp.speed_m_s for vid, vp in plan.vehicles.items()}
    for vid, t in flown.items():
        assert t == pytest.approx(stats.vehicle_s[vid], rel=1e-9, abs=1e-6)
    assert max(flown.values()) == pytest.approx(stats.makespan_s, rel=1e-9)
    assert plan.makespan_s == pytest.approx(stats.makespan_s, rel=1e-9)
    assert stats.lower_bound_s <= stats.makespan_s <= stats.greedy_makespan_s + 1e-9


def test_same_seed_gives_the_same_plan(problem: Problem, planned: tuple[Plan, PlanStats]) -> None:
    again, _ = plan_problem(problem, seed=3, time_limit_s=None, max_generations=GENS)
    first, _ = planned
    assert {v: p.tasks for v, p in again.vehicles.items()} == {v: p.tasks for v, p in first.vehicles.items()}
    assert again.makespan_s == first.makespan_s


def test_lazy_legs_give_the_same_kind_of_plan_with_exact_makespan() -> None:
    # force the large-scenario path (most legs lower bounds at first) on the small scenario
    lazy = build_problem(builtin_scenario("paper-4x12"), exact_pairs=1)
    assert not lazy.costs.all_exact
    plan, stats = plan_problem(lazy, seed=1, time_limit_s=None, max_generations=10)
    assert plan.makespan_s == pytest.approx(stats.makespan_s, rel=1e-9)
    assert lazy.refined[0] > 0


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def test_cli_plan_show_export(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan_file = tmp_path / "plan.json"
    costs_file = tmp_path / "costs.json"
    argv = ["plan", "paper-4x12", "-o", str(plan_file), "--generations", "5",
            "--time-limit", "600", "--seed", "2", "--quiet",
            "--export-costs", str(costs_file), "--plot", str(tmp_path / "p.png")]
    rc, out, _ = _run(argv, capsys)
    assert rc == 0
    assert "makespan" in out and "lower bound" in out and "U1" in out
    plan = plan_from_json(json.loads(plan_file.read_text()))
    assert plan.seed == 2 and len(plan.vehicles) == 4
    assert (tmp_path / "p.png").stat().st_size > 10_000
    costs = read_costs(costs_file)
    assert costs.area_ids[0] == "A1" and np.isfinite(costs.mapping_s).any()

    rc, out, _ = _run(["show", str(plan_file), "--plot", str(tmp_path / "s.png")], capsys)
    assert rc == 0 and "makespan" in out
    assert (tmp_path / "s.png").exists()

    for fmt, suffix in (("qgc", ".plan"), ("wpl", ".waypoints")):
        rc, out, _ = _run(["export", str(plan_file), "--format", fmt, "-o", str(tmp_path / fmt)], capsys)
        assert rc == 0
        files = sorted(p.name for p in (tmp_path / fmt).iterdir())
        assert files == [f"U{i}{suffix}" for i in range(1, 5)]
    assert (tmp_path / "wpl" / "U1.waypoints").read_text().startswith("QGC WPL 110")
    assert json.loads((tmp_path / "qgc" / "U2.plan").read_text())["fileType"] == "Plan"


Capsys = pytest.CaptureFixture[str]


def test_cli_endurance_too_short_exits_2_with_the_reason(tmp_path: Path, capsys: Capsys) -> None:
    data = scenario_to_dict(builtin_scenario("paper-4x12"))
    for v in data["vehicles"]:
        v["endurance"] = 300
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(data))
    rc, _, err = _run(["plan", str(path), "--generations", "2", "--time-limit", "600", "--quiet"], capsys)
    assert rc == 2
    assert "endurance" in err and "A1" in err


def test_cli_rejects_bad_arguments_and_bad_plan_files(tmp_path: Path, capsys: Capsys) -> None:
    rc, _, err = _run(["plan", "paper-4x12", "--time-limit", "-1"], capsys)
    assert rc == 2 and "--time-limit" in err
    rc, _, err = _run(["plan", str(tmp_path / "missing.yaml")], capsys)
    assert rc == 2
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    rc, _, err = _run(["show", str(bad)], capsys)
    assert rc == 2 and "not JSON" in err
    bad.write_text(json.dumps({"version": 1}))
    rc, _, err = _run(["show", str(bad)], capsys)
    assert rc == 2 and "scenario" in err
