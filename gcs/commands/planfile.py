"""Reading a plan file and finding its scenario, for every ``comap-gcs`` subcommand and the companion.

Light on purpose (json, ``common`` only): ``comap-gcs serve`` and ``comap-companion --plan`` read plans
without loading the pre-planner (GA, scipy).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from common.errors import Fault, PlanError, ScenarioError
from common.inputs import load_json, read_bounded
from common.limits import MAX_PLAN_BYTES
from common.plan import Plan, plan_from_json
from common.scenario import resolve_scenario
from common.types import Scenario


def read_plan_data(path: Path) -> tuple[Plan, Any]:
    """The plan file's :class:`Plan` and its parsed JSON; :class:`PlanError` naming the file for
    anything that is not a plan: a regular file of at most MAX_PLAN_BYTES, JSON within the limits of
    :mod:`common.limits` (depth, integer digits, string length), then :func:`plan_from_json`."""
    raw, why = read_bounded(path, MAX_PLAN_BYTES, "plan file")
    if raw is None:
        raise PlanError(why)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise PlanError(f"{path}: not a text file") from exc
    data, problems = load_json(text, str(path))
    if problems:
        raise PlanError(problems[0] if problems[0].startswith(str(path)) else f"{path}: {problems[0]}")
    try:
        return plan_from_json(data), data
    except PlanError as exc:
        raise PlanError(f"{path}: {exc}") from exc


def read_plan(path: Path) -> Plan:
    """Read and validate a plan file; :class:`PlanError` for anything that is not one."""
    return read_plan_data(path)[0]


def scenario_of(plan: Plan, arg: str | None, airframe_dirs: list[Path] | None = None) -> Scenario:
    """``--scenario`` (else the one the plan names); :class:`PlanError` if it lacks a vehicle of the plan."""
    recorded = plan.metadata.get("scenario_source")
    if arg is None and recorded is not None and not (isinstance(recorded, str) and recorded.strip()):
        raise PlanError(f"metadata.scenario_source: must be a path or builtin:NAME, got {recorded!r:.60}")
    source = arg or recorded or plan.scenario
    try:
        scenario = resolve_scenario(str(source), airframe_dirs=airframe_dirs)
    except ScenarioError as exc:
        if arg is not None:
            raise
        field = "metadata.scenario_source" if recorded else "scenario"
        raise ScenarioError([Fault(f.path or field, f.message) for f in exc.faults]) from None
    missing = sorted(set(plan.vehicles) - {v.id for v in scenario.vehicles})
    if missing:
        names = ", ".join(missing)
        raise PlanError(f"scenario {scenario.name!r} ({source}) has no vehicle {names} of the plan")
    return scenario
