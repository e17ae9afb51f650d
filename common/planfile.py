"""The plan file: its text to and from a :class:`~common.plan.Plan`, and the scenario a plan names.

Light on purpose (json, ``common`` only): ``comap-gcs serve`` and ``comap-companion --plan`` read plans
without loading the pre-planner (GA, scipy).

- :func:`plan_from_bytes` / :func:`plan_to_text`: pure, the file's content from and to a plan; any
  fault is a :class:`~common.errors.PlanError` naming the source it came from.
- :func:`read_plan` / :func:`read_plan_data`: the one file read (``Path.read_bytes``) in front of
  :func:`plan_from_bytes`, as :func:`common.scenario.load_scenario` is in front of ``parse_scenario``.
- :func:`scenario_of`: ``--scenario``, else the scenario the plan names, checked to hold its vehicles.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from common.errors import PlanError
from common.plan import Plan, plan_from_json, plan_to_json
from common.scenario import resolve_scenario
from common.types import Scenario


def plan_from_bytes(data: bytes, source: str) -> tuple[Plan, Any]:
    """The :class:`Plan` in a plan file's content and its parsed JSON; :class:`PlanError` naming
    ``source`` for anything that is not a plan."""
    try:
        doc = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise PlanError(f"{source}: not a text file") from exc
    except json.JSONDecodeError as exc:
        raise PlanError(f"{source}: not JSON ({exc.msg}, line {exc.lineno})") from exc
    try:
        return plan_from_json(doc), doc
    except PlanError as exc:
        raise PlanError(f"{source}: {exc}") from exc


def plan_to_text(plan: Plan) -> str:
    """The plan file's content (indented JSON, one trailing newline)."""
    return json.dumps(plan_to_json(plan), indent=1) + "\n"


def read_plan_data(path: Path) -> tuple[Plan, Any]:
    """The plan file's :class:`Plan` and its parsed JSON; :class:`PlanError` naming the file for
    anything that is not a plan."""
    return plan_from_bytes(path.read_bytes(), str(path))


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
