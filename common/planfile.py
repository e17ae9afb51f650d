"""Reading a plan file and finding its scenario, for every ``comap-gcs`` subcommand and the companion.

Light on purpose (json, ``common`` only): ``comap-gcs serve`` and ``comap-companion --plan`` read plans
without loading the pre-planner (GA, scipy).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from common.errors import PlanError
from common.plan import Plan, plan_from_json
from common.scenario import resolve_scenario
from common.types import Scenario


def read_plan_data(path: Path) -> tuple[Plan, Any]:
    """The plan file's :class:`Plan` and its parsed JSON; :class:`PlanError` naming the file for
    anything that is not a plan."""
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise PlanError(f"{path}: not JSON ({exc.msg}, line {exc.lineno})") from exc
    except UnicodeDecodeError as exc:
        raise PlanError(f"{path}: not a text file") from exc
    try:
        return plan_from_json(data), data
    except PlanError as exc:
        raise PlanError(f"{path}: {exc}") from exc


def read_plan(path: Path) -> Plan:
    """Read and validate a plan file; :class:`PlanError` for anything that is not one."""
    return read_plan_data(path)[0]


def scenario_of(plan: Plan, arg: str | None, airframe_dirs: list[Path] | None = None) -> Scenario:
    """``--scenario`` (else the one the plan names); :class:`PlanError` if it lacks a vehicle of the plan."""
    source = arg or plan.metadata.get("scenario_source") or plan.scenario
    scenario = resolve_scenario(str(source), airframe_dirs=airframe_dirs)
    missing = sorted(set(plan.vehicles) - {v.id for v in scenario.vehicles})
    if missing:
        names = ", ".join(missing)
        raise PlanError(f"scenario {scenario.name!r} ({source}) has no vehicle {names} of the plan")
    return scenario
