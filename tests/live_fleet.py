"""The live-fleet tests' set-up: a scenario and its pre-plan in a directory, then the whole fleet flown
by ``deploy.launch_fleet`` (mock autopilots and world in-process, one ``comap-companion`` process per
vehicle over Zenoh and MAVLink/UDP).

:func:`fly` returns the launcher's result with the pre-plan (``_plan``) and the scenario
(``_scenario``) beside it; :func:`swath` and :func:`area_coverage` measure the ground of an area under
the vehicles' swaths from the flown tracks (the in-process mock's). A live run is bounded by fleet
time, not by the wall clock: the mission may last :func:`mission_bound_s` fleet seconds of the mock's
clock (the take-off delay, three times the pre-plan's makespan, and time for relaunch approvals and
settling), however slowly a loaded machine runs it. :data:`HANG_WALL_S` is only a hang bound, below
pytest's :data:`LIVE_TIMEOUT_S` for a test that flies a fleet."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import shapely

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


def swath(res: dict[str, Any], vid: str, area_id: str, t_from_s: float = -math.inf,
          t_to_s: float = math.inf) -> shapely.Geometry:
    """The ground of ``area_id`` under ``vid``'s swath while it flew (airborne) between two fleet times,
    from the result's tracks: each stretch of track within half a swath of the area, buffered by half a
    swath with flat ends, cut to the area."""
    sc = res["_scenario"]
    area = next(a for a in sc.areas if a.id == area_id)
    poly = shapely.Polygon(area.polygon_m)
    track = np.array(res["tracks"][vid])
    rows = track[(track[:, 0] >= t_from_s) & (track[:, 0] <= t_to_s) & (track[:, 9] > 0.5)]
    if len(rows) < 3:
        return shapely.Polygon()
    half = 0.5 * sc.vehicle(vid).swath_width_m
    keep = shapely.contains_xy(poly.buffer(half), rows[:, 1], rows[:, 2])
    edges = np.flatnonzero(np.diff(np.concatenate([[0], keep.astype(int), [0]])))
    strips = [shapely.LineString(rows[max(a - 1, 0):b, 1:3]).buffer(half, cap_style="flat")
              for a, b in zip(edges[::2], edges[1::2], strict=True) if b - a >= 2]
    return shapely.union_all(strips).intersection(poly) if strips else shapely.Polygon()


def area_coverage(res: dict[str, Any]) -> dict[str, float]:
    """Per area of the scenario, the fraction of it under any vehicle's swath over the whole run."""
    sc = res["_scenario"]
    return {a.id: float(shapely.union_all([swath(res, vid, a.id) for vid in res["tracks"]]).area
                        / shapely.Polygon(a.polygon_m).area) for a in sc.areas}
