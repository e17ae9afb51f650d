"""``comap-gcs validate FILE``: check a scenario; print every fault, or a one-screen summary.

``FILE`` is a path, ``builtin:NAME`` or a bare built-in name (``paper-4x12``). Faults go to stderr,
one per line (``error: vehicles[2].speed: must be > 0, got -3 (line 31)``), exit code 2; a valid
scenario prints its summary to stdout, exit code 0. Vehicles that share a launch site (starts closer
than their safety radii, ``common.launch``) are accepted with a warning on stderr per site
(``warning: vehicles U1, U2 share a launch site ...``) saying in which order and when they depart.

``--json`` prints one JSON document to stdout instead (:func:`validate_json`; docs/scenario.md
"comap-gcs validate --json"): ``{"version": 1, "valid": true, "scenario": ..., "vehicles": [...],
"areas": [...], "key_targets": N, "obstacles": N, "warnings": [...]}``, or for an invalid scenario
``{"version": 1, "valid": false, "source": ..., "errors": [{"path": ..., "message": ...}]}`` (exit 2).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

from common.errors import ScenarioError
from common.launch import launch_schedule, launch_warnings
from common.scenario import airframe_search_path, polygon_area_m2, resolve_scenario
from common.types import Area, Scenario


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "validate",
        help="check a scenario file and summarise it",
        description="Check a scenario (a path, builtin:NAME or a built-in's name). Prints every fault "
        "with its field path and exits 2, or prints a summary and exits 0.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenario", metavar="FILE", help="scenario YAML, builtin:NAME, or a built-in name")
    p.add_argument(
        "--airframes",
        metavar="DIR",
        action="append",
        type=Path,
        default=None,
        help="directory of airframe profiles (repeatable; default: $COMAP_AIRFRAME_PATH, else "
        "deploy/airframes)",
    )
    p.add_argument("--json", action="store_true", help="print the result as one JSON document (stdout)")
    p.set_defaults(func=run)


EPILOG = """examples:
  comap-gcs validate builtin:paper-4x12
  comap-gcs validate site.yaml --airframes my-airframes/
  comap-gcs validate site.yaml --json | jq '.valid, .errors'
"""
JSON_VERSION = 1


def validate_json(scenario: Scenario, source: str) -> dict[str, Any]:
    """``validate --json`` of a valid scenario (a stable shape, extended, never broken)."""
    return {
        "version": JSON_VERSION, "valid": True, "scenario": scenario.name, "source": source,
        "seed": scenario.seed,
        "region": {"width_m": scenario.region.width_m, "height_m": scenario.region.height_m,
                   "origin": {"lat_deg": scenario.origin.lat_deg, "lon_deg": scenario.origin.lon_deg,
                              "alt_m": scenario.origin.alt_m}},
        "vehicles": [{"id": v.id, "airframe": v.airframe, "kind": v.kind, "speed_m_s": v.speed_m_s,
                      "turn_radius_m": v.turn_radius_m, "sensing_range_m": v.sensing_range_m,
                      "comm_range_m": v.comm_range_m, "safety_radius_m": v.safety_radius_m,
                      "swath_width_m": v.swath_width_m, "sensors": sorted(v.sensors),
                      "endurance_s": v.endurance_s} for v in scenario.vehicles],
        "areas": [{"id": a.id, "area_m2": polygon_area_m2(a.polygon_m), "altitude_m": a.altitude_m,
                   "sensors": sorted(a.sensors),
                   "mappable_by": [v.id for v in scenario.vehicles if a.mappable_by(v)]}
                  for a in scenario.areas],
        "key_targets": len(scenario.key_targets),
        "obstacles": len(scenario.obstacles),
        "warnings": launch_warnings(launch_schedule(scenario), scenario.vehicles),
    }


def run(args: argparse.Namespace) -> int:
    if args.json:
        try:
            scenario = resolve_scenario(args.scenario, airframe_dirs=args.airframes)
        except ScenarioError as exc:
            print(json.dumps({"version": JSON_VERSION, "valid": False, "source": str(args.scenario),
                              "errors": [{"path": f.path, "message": f.message} for f in exc.faults]},
                             indent=2))
            return 2
        print(json.dumps(validate_json(scenario, str(args.scenario)), indent=2))
        return 0
    scenario = resolve_scenario(args.scenario, airframe_dirs=args.airframes)  # ScenarioError -> cli: 2
    print_summary(scenario, source=str(args.scenario), airframe_dirs=args.airframes)
    for line in launch_warnings(launch_schedule(scenario), scenario.vehicles):
        print(f"warning: {line}", file=sys.stderr)
    return 0


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], indent: str = "  ") -> list[str]:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    out = []
    for r in [header, *rows]:
        out.append(indent + "  ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())
    return out


def _latlon(lat: float, lon: float) -> str:
    return f"{abs(lat):.6f} {'N' if lat >= 0 else 'S'}, {abs(lon):.6f} {'E' if lon >= 0 else 'W'}"


def camera_lines(s: Scenario) -> list[str]:
    """What each camera vehicle's survey gives at the altitude of the areas it may map."""
    out = []
    for v in s.vehicles:
        cam = v.camera
        alts = sorted({a.altitude_m for a in s.areas if a.mappable_by(v)})
        if cam is None or not alts:
            continue
        alt = alts[0]
        fp = cam.footprint(alt)
        overlaps = sorted({a.overlap for a in s.areas if a.mappable_by(v)})
        spacing = ", ".join(f"{fp.across_m * (1 - o):.2f} m at overlap {o:g}" for o in overlaps)
        trigger = cam.trigger_distance_m(alt, v.front_overlap)
        out.append(f"camera {v.id}: {cam.name or 'camera'} ({cam.orientation}), "
                   f"{cam.gsd_cm_px(alt):.2f} cm/px at {alt:g} m, footprint {fp.across_m:.2f} x "
                   f"{fp.along_m:.2f} m, lines {spacing}, a photo every {trigger:.2f} m (front overlap "
                   f"{v.front_overlap:g})")
    return out


def summary_lines(s: Scenario, *, source: str = "") -> list[str]:
    """The summary as lines of text (what ``validate`` prints for a valid scenario)."""
    head = f"{s.name}: valid scenario (version {s.version}, seed {s.seed})"
    lines = [head + (f" from {source}" if source else "")]
    w, h = s.region.width_m, s.region.height_m
    lines.append(
        f"region: {w:g} x {h:g} m ({w * h / 1e6:.2f} km^2), origin "
        f"{_latlon(s.origin.lat_deg, s.origin.lon_deg)}, {s.origin.alt_m:g} m"
    )
    lines.append(f"vehicles: {len(s.vehicles)}")
    rows = []
    for v in s.vehicles:
        rows.append([
            v.id, v.airframe or "-", v.kind, f"{v.speed_m_s:g}", f"{v.turn_radius_m:.0f}",
            f"{math.degrees(v.pitch_min_rad):+.0f}/{math.degrees(v.pitch_max_rad):+.0f}",
            f"{v.sensing_range_m:g}", f"{v.comm_range_m:g}", f"{v.safety_radius_m:g}", f"{v.swath_width_m:g}",
            ",".join(sorted(v.sensors)), f"{v.endurance_s:g}",
        ])
    lines += _table(
        ["id", "airframe", "kind", "m/s", "turn r m", "pitch deg", "R^p m", "R^c m", "R^s m", "swath m",
         "sensors", "endurance s"],
        rows,
    )
    lines += camera_lines(s)

    def ground_m2(a: Area) -> float:  # the polygon less its holes (stored clockwise: negative)
        return polygon_area_m2(a.polygon_m) + sum(polygon_area_m2(h) for h in a.holes_m)

    total = sum(ground_m2(a) for a in s.areas)
    lines.append(f"areas: {len(s.areas)} ({total / 1e6:.2f} km^2 in all)")
    rows = []
    for a in s.areas:
        xs = [p[0] for p in a.polygon_m]
        ys = [p[1] for p in a.polygon_m]
        by = [v.id for v in s.vehicles if a.mappable_by(v)]
        rows.append([
            a.id, f"{max(xs) - min(xs):.0f} x {max(ys) - min(ys):.0f}"
            + (f" ({len(a.holes_m)} holes)" if a.holes_m else ""),
            f"{ground_m2(a) / 1e6:.3f}",
            f"{a.altitude_m:g}", f"{a.overlap:g}", ",".join(sorted(a.sensors)),
            " ".join(by) + ("" if len(by) == len(s.vehicles) else "  (only)"),
        ])
    lines += _table(["id", "size m", "km^2", "alt m", "overlap", "sensors", "mappable by"], rows)
    sensors = Counter(tag for k in s.key_targets for tag in sorted(k.sensors))
    kt = f"key targets: {len(s.key_targets)}"
    if sensors:
        kt += " (" + ", ".join(f"{tag} {n}" for tag, n in sorted(sensors.items())) + ")"
    cyl = sum(1 for o in s.obstacles if o.is_cylinder)
    ob = f"obstacles: {len(s.obstacles)} ({len(s.obstacles) - cyl} spheres, {cyl} cylinders)"
    lines.append(f"{kt}; {ob}")
    if s.no_fly or s.known_obstacles:
        lines.append(f"known hazards (kept out of by the pre-plan): no-fly zones {len(s.no_fly)}, "
                     f"known obstacles {len(s.known_obstacles)} (of the obstacles above)")
    return lines


def print_summary(
    s: Scenario, *, source: str = "", airframe_dirs: Sequence[Path] | None = None, out: TextIO | None = None
) -> None:
    stream = out if out is not None else sys.stdout
    for line in summary_lines(s, source=source):
        print(line, file=stream)
    if any(v.airframe for v in s.vehicles):
        dirs = ", ".join(str(d) for d in airframe_search_path(airframe_dirs))
        print(f"airframe profiles from: {dirs}", file=stream)
