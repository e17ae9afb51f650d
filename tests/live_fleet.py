"""The live-fleet tests' set-up: a scenario and its pre-plan in a directory, then the whole fleet flown
by ``deploy.launch_fleet`` (mock autopilots and world in-process, one ``comap-companion`` process per
vehicle over Zenoh and MAVLink/UDP).

:func:`fly` returns the launcher's result with the pre-plan (``_plan``) and the scenario
(``_scenario``) beside it. Its hang bound (:data:`FLEET_TIMEOUT_S` wall seconds) is far beyond a
healthy run even on a loaded machine, and below pytest's 300 s per test."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from common.plan import Plan, plan_to_json
from common.scenario import load_scenario
from common.types import Scenario
from deploy import launch_fleet as fleet_launcher
from experiments.runs import preplan

FLEET_TIMEOUT_S = 240.0


def write_plan(d: Path, scenario_text: str, generations: int = 10) -> tuple[Scenario, Plan, Path, Path]:
    """``d/s.yaml`` and its GA pre-plan ``d/plan.json``: (scenario, plan, scenario path, plan path)."""
    path = d / "s.yaml"
    path.write_text(scenario_text)
    sc = load_scenario(path)
    plan, _ = preplan(sc, generations=generations)
    plan_path = d / "plan.json"
    plan_path.write_text(json.dumps(plan_to_json(plan)))
    return sc, plan, path, plan_path


def fly(d: Path, scenario_text: str, *, generations: int = 10, speed_factor: float = 40.0,
        **launch: Any) -> dict[str, Any]:
    """Pre-plan ``scenario_text`` in ``d`` and fly it live (``launch``: the launcher's other options)."""
    sc, plan, path, plan_path = write_plan(d, scenario_text, generations)
    res = fleet_launcher.launch_fleet(str(path), plan_path, d / "out", speed_factor=speed_factor,
                                      timeout_s=FLEET_TIMEOUT_S, quiet=True, **launch)
    res["_plan"], res["_scenario"] = plan, sc
    return res
