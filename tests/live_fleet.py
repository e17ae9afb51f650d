"""The live-fleet tests' set-up: a scenario and its pre-plan in a directory, then the whole fleet flown
by ``deploy.launch_fleet`` (mock autopilots and world in-process, one ``comap-companion`` process per
vehicle over Zenoh and MAVLink/UDP).

:func:`fly` returns the launcher's result with the pre-plan (``_plan``) and the scenario
(``_scenario``) beside it. A live run is bounded by fleet time, not by the wall clock: the mission may
last :func:`mission_bound_s` fleet seconds of the mock's clock (the take-off delay, three times the
pre-plan's makespan, and time for relaunch approvals and settling), however slowly a loaded machine
runs it. :data:`HANG_WALL_S` is only a hang bound, below pytest's :data:`LIVE_TIMEOUT_S` for a test
that flies a fleet."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from common.plan import Plan, plan_to_json
from common.scenario import load_scenario
from common.types import Scenario
from deploy import launch_fleet as fleet_launcher
from deploy.launch_fleet import LAUNCH_DELAY_S
from experiments.runs import preplan

LIVE_TIMEOUT_S = 1200.0  # pytest's timeout (wall) for a test whose fixture flies a live fleet
HANG_WALL_S = 1000.0  # the launcher's wall bound: a run that hangs, not a slow one
MISSION_WAITS_S = 900.0  # fleet seconds of a mission's waits: relaunch approvals, settling, lingering


def mission_bound_s(plan: Plan, speed_factor: float, launch_delay_s: float = LAUNCH_DELAY_S) -> float:
    """Fleet seconds of mission time a live run of ``plan`` may take: its take-off delay, three times the
    pre-plan's makespan (relaunches, hand-overs, a split mesh), and :data:`MISSION_WAITS_S`."""
    return launch_delay_s * speed_factor + 3.0 * plan.makespan_s + MISSION_WAITS_S


def write_plan(d: Path, scenario_text: str, generations: int = 10) -> tuple[Scenario, Plan, Path, Path]:
    """``d/s.yaml`` and its GA pre-plan ``d/plan.json``: (scenario, plan, scenario path, plan path)."""
    path = d / "s.yaml"
    path.write_text(scenario_text)
    sc = load_scenario(path)
    plan, _ = preplan(sc, generations=generations)
    plan_path = d / "plan.json"
    plan_path.write_text(json.dumps(plan_to_json(plan)))
    return sc, plan, path, plan_path


def launch(sc: Scenario, plan: Plan, path: Path, plan_path: Path, out: Path, *, speed_factor: float,
           **launch: Any) -> dict[str, Any]:
    """Fly a written scenario and plan live, bounded by :func:`mission_bound_s` (``launch``: the
    launcher's other options); the result with ``_plan`` and ``_scenario``."""
    delay = float(launch.get("launch_delay_s", LAUNCH_DELAY_S))
    res = fleet_launcher.launch_fleet(str(path), plan_path, out, speed_factor=speed_factor,
                                      timeout_s=HANG_WALL_S, quiet=True,
                                      max_mission_s=mission_bound_s(plan, speed_factor, delay), **launch)
    res["_plan"], res["_scenario"] = plan, sc
    return res


def fly(d: Path, scenario_text: str, *, generations: int = 10, speed_factor: float = 40.0,
        **launch_args: Any) -> dict[str, Any]:
    """Pre-plan ``scenario_text`` in ``d`` and fly it live (``launch_args``: the launcher's other options)."""
    sc, plan, path, plan_path = write_plan(d, scenario_text, generations)
    return launch(sc, plan, path, plan_path, d / "out", speed_factor=speed_factor, **launch_args)
