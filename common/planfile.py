"""The plan file: its text to and from a :class:`~common.plan.Plan`, and the scenario a plan names.

Light on purpose (json, ``common`` only): ``comap-gcs serve`` and ``comap-companion --plan`` read plans
without loading the pre-planner (GA, scipy).

- :func:`plan_from_bytes` / :func:`plan_to_text`: pure, the file's content from and to a plan; any
  fault is a :class:`~common.errors.PlanError` naming the source it came from.
- :func:`read_plan` / :func:`read_plan_data`: the one file read (a bounded regular file) in front of
  :func:`plan_from_bytes`, as :func:`common.scenario.load_scenario` is in front of ``parse_scenario``.
- :func:`scenario_of`: ``--scenario``, else the scenario the plan names, checked to hold its vehicles.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from common.errors import Fault, PlanError, ScenarioError
from common.inputs import load_json, read_bounded
from common.limits import MAX_PLAN_BYTES
from common.plan import Plan, plan_from_json, plan_to_json
from common.scenario import resolve_scenario
from common.types import Scenario


def plan_from_bytes(data: bytes, source: str) -> tuple[Plan, Any]:
    """The :class:`Plan` in a plan file's content and its parsed JSON; :class:`PlanError` naming
    ``source`` for anything that is not a plan: at most MAX_PLAN_BYTES, JSON within the limits of
    :mod:`common.limits` (depth, integer digits, string length; checked before it is built), then
    :func:`plan_from_json`."""
    if len(data) > MAX_PLAN_BYTES:
        raise PlanError(f"{source}: is {len(data)} bytes, more than the plan file limit of {MAX_PLAN_BYTES}")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise PlanError(f"{source}: not a text file") from exc
    doc, problems = load_json(text, source)
    if problems:
        raise PlanError(problems[0] if problems[0].startswith(source) else f"{source}: {problems[0]}")
    try:
        return plan_from_json(doc), doc
    except PlanError as exc:
        raise PlanError(f"{source}: {exc}") from exc


def plan_to_text(plan: Plan) -> str:
    """The plan file's content (indented JSON, one trailing newline)."""
    return json.dumps(plan_to_json(plan), indent=1) + "\n"


def read_plan_data(path: Path) -> tuple[Plan, Any]:
    """The plan file's :class:`Plan` and its parsed JSON; :class:`PlanError` naming the file for
    anything that is not a plan: a regular file of at most MAX_PLAN_BYTES (a FIFO or a device is
    refused without blocking), then :func:`plan_from_bytes`."""
    raw, why = read_bounded(path, MAX_PLAN_BYTES, "plan file")
    if raw is None:
        raise PlanError(why)
    return plan_from_bytes(raw, str(path))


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
