"""``comap-gcs export plan.json --format qgc|wpl|geojson -o DIR|FILE``: mission files, or one GeoJSON.

``qgc`` writes ``<vehicle>.plan`` (QGroundControl JSON), ``wpl`` writes ``<vehicle>.waypoints``
(``QGC WPL 110`` text). The items are :func:`common.mission.mission_for_vehicle`'s as
:func:`common.mission.export_mission` lays them out for a file: a take-off to the start altitude,
the plan's lines as waypoints with the camera switched on over mapping lines, then RTL.
``--autopilot`` (px4 | ardupilot, default px4) sets the ``.plan``'s firmware type and the WPL's
line 0 (ArduPilot: home; PX4: the take-off). A ``.plan`` also carries the scenario region (grown
to hold the planned paths) as an inclusion geofence, the scenario's known no-fly zones and known
obstacles as exclusion polygons and circles, and every vehicle's start as a rally point.
``geojson`` writes one RFC 7946 FeatureCollection (``-o`` names the file; a directory gets
``<scenario>.geojson``) for GIS: the scenario's region, areas, no-fly zones, known obstacles and homes,
every plan line's path, and with ``--report`` the run's coverage gaps and photos
(:mod:`common.geojson`). Vehicles and the WGS84 origin come from the scenario: ``--scenario``, else the
one the plan was made from (recorded in the plan's metadata), else the built-in of the plan's scenario
name.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from common.errors import PlanError
from common.fileio import ensure_dir, refuse_clobber, write_atomic
from common.frames import enu_to_geodetic
from common.geojson import mission_geojson
from common.inputs import load_json, read_bounded
from common.limits import MAX_PLAN_BYTES
from common.mission import (
    AUTOPILOTS,
    FIRMWARE_TYPE,
    MAV_TYPE_FIXED_WING,
    MAV_TYPE_QUADROTOR,
    export_mission,
    home_of,
    mission_for_vehicle,
    mission_to_qgc_plan,
    mission_to_wpl,
)
from common.plan import Plan
from common.planfile import read_plan, scenario_of
from common.types import Scenario

SUFFIX = {"qgc": ".plan", "wpl": ".waypoints"}
FORMATS = (*SUFFIX, "geojson")


EPILOG = """examples:
  comap-gcs export plan.json --format qgc -o missions/             # QGroundControl .plan, PX4
  comap-gcs export plan.json --format wpl --autopilot ardupilot -o missions/   # MAVProxy / Mission Planner
"""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "export",
        help="write a plan as mission files: QGroundControl .plan or QGC WPL 110, one per vehicle",
        description="Export a plan file as one mission file per vehicle.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("plan", type=Path, metavar="PLAN", help="plan file (JSON)")
    p.add_argument("--format", choices=sorted(FORMATS), required=True,
                   help="qgc (.plan) or wpl (.waypoints), one per vehicle; geojson: one file for GIS")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="DIR|FILE",
                   help="directory to write into (geojson: the file, or a directory)")
    p.add_argument("--report", type=Path, default=None, metavar="FILE",
                   help="geojson: add this run report's coverage gaps and photos")
    p.add_argument("--autopilot", choices=AUTOPILOTS, default="px4",
                   help="firmware the files are for (default px4): sets the WPL's line 0 "
                        "(ardupilot: home; px4: the take-off) and the .plan's firmware type")
    p.add_argument("--scenario", default=None,
                   help="scenario the plan was made for (default: the one recorded in it)")
    p.add_argument("--airframes", metavar="DIR", action="append", type=Path, default=None,
                   help="directory of airframe profiles (repeatable)")
    p.set_defaults(func=run)


def fence_polygon(scenario: Scenario, plan: Plan) -> list[tuple[float, float]]:
    """The geofence's inclusion polygon (lat, lon degrees, counter-clockwise): the scenario region,
    grown to hold every planned path (turns at an edge swing outside the region), plus the fleet's
    largest turn radius of room, so flying the plan never breaches it."""
    pts = [line.points()[:, :2] for vp in plan.vehicles.values() for line in vp.lines]
    w, h = scenario.region.width_m, scenario.region.height_m
    xy = np.concatenate([np.array([[0.0, 0.0], [w, h]]), *pts])
    margin = max((v.turn_radius_m for v in scenario.vehicles), default=0.0)
    x0, y0 = xy.min(axis=0) - margin
    x1, y1 = xy.max(axis=0) + margin
    lat, lon, _ = enu_to_geodetic([x0, x1, x1, x0], [y0, y0, y1, y1], [0.0] * 4, scenario.origin)
    return [(float(a), float(b)) for a, b in zip(lat, lon, strict=True)]


LatLon = tuple[float, float]


def exclusion_zones(scenario: Scenario) -> tuple[list[list[LatLon]], list[tuple[float, float, float]]]:
    """The scenario's known hazards as geofence exclusion zones: each no-fly zone's outline (lat, lon
    degrees; a zone's holes cannot be written, so the fence keeps out of them too) and each known
    obstacle as a circle (lat, lon degrees, its radius in metres)."""
    polygons = []
    for z in scenario.no_fly:
        x, y = zip(*z.polygon_m, strict=True)
        lat, lon, _ = enu_to_geodetic(list(x), list(y), [0.0] * len(x), scenario.origin)
        polygons.append([(float(a), float(b)) for a, b in zip(lat, lon, strict=True)])
    circles = []
    for o in scenario.known_obstacles:
        lat, lon, _ = enu_to_geodetic(o.center_m[0], o.center_m[1], 0.0, scenario.origin)
        circles.append((float(lat), float(lon), float(o.radius_m)))
    return polygons, circles


def rally_points(scenario: Scenario) -> list[tuple[float, float, float]]:
    """Every vehicle's start (launch site): lat, lon degrees and metres above its home."""
    out = []
    for v in scenario.vehicles:
        lat, lon, _ = enu_to_geodetic(v.start_m[0], v.start_m[1], 0.0, scenario.origin)
        out.append((float(lat), float(lon), float(v.start_m[2] - v.home_m[2])))
    return out


def export_plan(plan: Plan, scenario: Scenario, fmt: str, out_dir: Path,
                inputs: Sequence[Path] = (), autopilot: str = "px4") -> list[Path]:
    """Write one mission file per vehicle of ``plan`` for ``autopilot`` (each atomically, none over
    one of ``inputs``); return the paths written."""
    if fmt not in SUFFIX:
        raise PlanError(f"format must be one of {sorted(SUFFIX)}, got {fmt!r}")
    if autopilot not in AUTOPILOTS:
        raise PlanError(f"autopilot must be one of {list(AUTOPILOTS)}, got {autopilot!r}")
    for vid in plan.vehicles:
        refuse_clobber(out_dir / f"{vid}{SUFFIX[fmt]}", inputs, "-o")
    ensure_dir(out_dir)
    fence, rally = fence_polygon(scenario, plan), rally_points(scenario)
    keep_polygons, keep_circles = exclusion_zones(scenario)
    written = []
    for vid, vp in plan.vehicles.items():
        vehicle = scenario.vehicle(vid)
        home = home_of(vehicle, scenario.origin)
        items = export_mission(mission_for_vehicle(vp, vehicle, scenario.origin), home,
                               fixed_wing=vehicle.kind != "multirotor")
        path = out_dir / f"{vid}{SUFFIX[fmt]}"
        if fmt == "qgc":
            vtype = MAV_TYPE_QUADROTOR if vehicle.kind == "multirotor" else MAV_TYPE_FIXED_WING
            doc = mission_to_qgc_plan(items, home, vehicle_type=vtype, firmware_type=FIRMWARE_TYPE[autopilot],
                                      cruise_speed_m_s=vehicle.speed_m_s, fence_polygon=fence,
                                      rally_points=rally, exclusion_polygons=keep_polygons,
                                      exclusion_circles=keep_circles)
            write_atomic(path, json.dumps(doc, indent=1) + "\n")
        else:
            write_atomic(path, mission_to_wpl(items, home, autopilot=autopilot))
        written.append(path)
    return written


def read_report(path: Path) -> dict[str, Any]:
    """A run report (JSON) for its gaps and photos; :class:`PlanError` naming the file if it is not one."""
    raw, why = read_bounded(path, MAX_PLAN_BYTES, "run report")
    if raw is None:
        raise PlanError(f"--report: {why}")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise PlanError(f"--report: {path}: not a text file (not UTF-8)") from None
    data, problems = load_json(text, str(path))
    if data is None:
        raise PlanError(f"--report: {problems[0]}")
    if not isinstance(data, dict) or not isinstance(data.get("areas"), dict):
        raise PlanError(f"--report: {path}: not a run report (no `areas` mapping)")
    return data


def export_geojson(plan: Plan, scenario: Scenario, output: Path, inputs: Sequence[Path] = (),
                   report: dict[str, Any] | None = None) -> Path:
    """Write the plan (and a report's gaps and photos) as one GeoJSON file; return its path."""
    path = output / f"{plan.scenario}.geojson" if output.is_dir() else output
    refuse_clobber(path, inputs, "-o")
    if path.parent != Path(""):
        ensure_dir(path.parent)
    if report is not None and report.get("scenario") not in (None, plan.scenario):
        raise PlanError(f"--report: a report of scenario {report.get('scenario')!r}, not {plan.scenario!r}")
    doc = mission_geojson(scenario, plan=plan, report=report)
    write_atomic(path, json.dumps(doc, separators=(",", ":")) + "\n")
    return path


def run(args: argparse.Namespace) -> int:
    plan = read_plan(args.plan)
    scenario = scenario_of(plan, args.scenario, args.airframes)
    inputs = [args.plan, *([Path(args.scenario)] if args.scenario else [])]
    if args.format == "geojson":
        report = read_report(args.report) if args.report is not None else None
        extra = [args.report] if args.report is not None else []
        print(f"wrote {export_geojson(plan, scenario, args.output, [*inputs, *extra], report)}")
        return 0
    if args.report is not None:
        raise PlanError("--report: only with --format geojson")
    for path in export_plan(plan, scenario, args.format, args.output, inputs, args.autopilot):
        print(f"wrote {path}")
    return 0
