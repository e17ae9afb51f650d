"""``comap-gcs scenario new --areas FILE --fleet fleet.yaml -o scenario.yaml``: a scenario from GIS files.

``--areas`` (repeatable) names GeoJSON (``.geojson``, ``.json``), KML or KMZ files; their features are
typed by their ``kind`` property (KML: ``ExtendedData`` or the enclosing folder's name): ``area``
(the default for a polygon), ``region``, ``no_fly``, ``obstacle`` (a point with a ``radius``, or a
footprint polygon; a ``height``) and ``home`` (a point: the launch site of the vehicles its
``vehicles`` property names, or of every vehicle without a start). ``--fleet`` is YAML: a list of
vehicles, or a mapping with ``vehicles`` and any other scenario section but ``areas``, ``no_fly``
and ``known_obstacles`` (``name``, ``seed``, ``origin``, ``launch``, ``key_targets``, ...); vehicle
starts may be ``start_lonlat: [lon, lat, z, heading]``. The local frame is chosen from the input
unless ``--origin`` (or the fleet's ``origin``) gives it.

The scenario is validated, then written in the plain ENU form (every version of comap reads it) with
its origin; a summary goes to stdout. Faults: one ``error:`` line each, naming the file, the feature
and the field, exit 2.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from common.errors import Fault, ScenarioError
from common.fileio import refuse_clobber, write_atomic
from common.geo import GeoFeature, read_geo_file
from common.geoinput import apply_homes, sanitise_id
from common.inputs import read_bounded, scan_yaml
from common.limits import MAX_SCENARIO_BYTES
from common.scenario import parse_scenario, scenario_to_yaml
from gcs.commands.validate import summary_lines

_FROM_FILE = ("areas", "no_fly", "known_obstacles")
_KIND_SECTION = {"area": "areas", "no_fly": "no_fly", "obstacle": "known_obstacles"}


EPILOG = """examples:
  comap-gcs scenario new --areas fields.geojson --fleet fleet.yaml -o scenario.yaml
  comap-gcs scenario new --areas fields.kml --areas nofly.geojson --fleet fleet.yaml -o s.yaml --altitude 120
"""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("scenario", help="make scenarios: `scenario new` from GeoJSON / KML files",
                              description="Scenario tools.")
    sub = p.add_subparsers(dest="scenario_command", required=True)
    n = sub.add_parser(
        "new", help="write a scenario from GeoJSON / KML areas and a fleet file",
        description="Write a scenario from GeoJSON / KML / KMZ files (areas, region, no-fly zones, known "
        "obstacles, homes: each feature's `kind` property) and a fleet file; lon/lat are placed in a local "
        "ENU frame chosen from the input (or --origin).",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    n.add_argument("--areas", type=Path, action="append", required=True, metavar="FILE",
                   help="GeoJSON, KML or KMZ file (repeatable)")
    n.add_argument("--fleet", type=Path, required=True, metavar="FILE",
                   help="YAML: the vehicles (a list, or a mapping with `vehicles` and other scenario "
                        "sections)")
    n.add_argument("-o", "--output", type=Path, required=True, metavar="FILE", help="scenario YAML to write")
    n.add_argument("--name", default=None,
                   help="scenario name (default: the fleet's, else the output's stem)")
    n.add_argument("--altitude", type=_positive, default=None, metavar="M",
                   help="mapping altitude of areas whose feature gives none (m)")
    n.add_argument("--sensors", default=None, metavar="TAGS",
                   help="sensor tags of areas whose feature gives none (comma separated: rgb,lidar)")
    n.add_argument("--overlap", type=float, default=None, metavar="F",
                   help="side overlap of areas whose feature gives none (default 0.2)")
    n.add_argument("--height", type=_positive, default=None, metavar="M",
                   help="height of known obstacles whose feature gives none (m)")
    n.add_argument("--origin", type=_origin, default=None, metavar="LAT,LON[,ALT]",
                   help="the local frame's origin (default: chosen so that all input lies at x, y >= 200 m)")
    n.add_argument("--airframes", metavar="DIR", action="append", type=Path, default=None,
                   help="directory of airframe profiles (repeatable)")
    n.set_defaults(func=run_new)


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return v


def _origin(text: str) -> dict[str, float]:
    try:
        nums = [float(t) for t in text.split(",")]
    except ValueError:
        nums = []
    if len(nums) not in (2, 3) or not all(math.isfinite(x) for x in nums):
        raise argparse.ArgumentTypeError(f"must be LAT,LON or LAT,LON,ALT (degrees, metres), got {text!r}")
    return {"lat": nums[0], "lon": nums[1], "alt": nums[2] if len(nums) == 3 else 0.0}


def read_fleet(path: Path) -> dict[str, Any]:
    """The fleet file as a scenario mapping without areas (:class:`ScenarioError` naming the file)."""
    raw, why = read_bounded(path, MAX_SCENARIO_BYTES, "fleet file")
    if raw is None:
        raise ScenarioError([Fault("", why)])
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ScenarioError([Fault("", f"{path}: not a text file (not UTF-8)")]) from None
    over = scan_yaml(text)
    if over:
        raise ScenarioError([Fault(f"{path}: {f.path}" if f.path else str(path), f.message) for f in over])
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError([Fault("", f"{path}: not valid YAML: {exc}")]) from None
    if isinstance(data, list):
        data = {"vehicles": data}
    if not isinstance(data, Mapping) or "vehicles" not in data:
        raise ScenarioError([Fault("", f"{path}: must be a list of vehicles, or a mapping with `vehicles`")])
    bad = [k for k in _FROM_FILE if k in data]
    if bad:
        raise ScenarioError([Fault(f"{path}: {bad[0]}", "comes from the --areas files, not the fleet file")])
    return dict(data)


def build_scenario_data(areas: list[Path], fleet: Mapping[str, Any], *, defaults: Mapping[str, Any],
                        height_m: float | None, origin: Mapping[str, float] | None, name: str
                        ) -> dict[str, Any]:
    """The scenario mapping (geographic forms, ``from:`` the given files) ``parse_scenario`` resolves."""
    faults: list[Fault] = []
    feats: dict[Path, list[GeoFeature]] = {}
    for p in areas:
        got, problems = read_geo_file(p)
        faults.extend(problems)
        feats[p] = got
    if faults:
        raise ScenarioError(faults)
    data: dict[str, Any] = {**fleet, "name": name}
    if origin is not None:
        data["origin"] = origin
    for section in _FROM_FILE:
        entries = []
        for p, fs in feats.items():
            kinds = {f.kind for f in fs}
            kind = next(k for k, s in _KIND_SECTION.items() if s == section)
            if kind in kinds:
                entry: dict[str, Any] = {"from": str(p)}
                if section == "areas":
                    entry.update(defaults)
                if section == "known_obstacles" and height_m is not None:
                    entry["height"] = height_m
                entries.append(entry)
        if entries:
            data[section] = entries
    if "areas" not in data:
        raise ScenarioError([Fault("--areas", "the files hold no area features (polygons of kind area)")])
    regions = [(p, f) for p, fs in feats.items() for f in fs if f.kind == "region"]
    if len(regions) > 1:
        raise ScenarioError([Fault(f.path(), "a second region feature (one region per scenario)")
                             for _, f in regions[1:]])
    if regions and "region" not in fleet:
        data["region"] = {"from": str(regions[0][0])}
    homes = [f for fs in feats.values() for f in fs if f.kind == "home"]
    if isinstance(data.get("vehicles"), list):
        data["vehicles"] = apply_homes(list(data["vehicles"]), homes, faults)
    if faults:
        raise ScenarioError(faults)
    return data


def run_new(args: argparse.Namespace) -> int:
    refuse_clobber(args.output, [*args.areas, args.fleet], "-o")
    fleet = read_fleet(args.fleet)
    defaults: dict[str, Any] = {}
    if args.altitude is not None:
        defaults["altitude"] = args.altitude
    if args.sensors is not None:
        defaults["sensors"] = [t.strip() for t in args.sensors.split(",") if t.strip()]
    if args.overlap is not None:
        defaults["overlap"] = args.overlap
    name = args.name or (fleet["name"] if isinstance(fleet.get("name"), str) else None) \
        or sanitise_id(args.output.stem) or "scenario"
    data = build_scenario_data(args.areas, fleet, defaults=defaults, height_m=args.height, origin=args.origin,
                               name=name)
    scenario = parse_scenario(data, source=str(args.output), airframe_dirs=args.airframes,
                              base_dir=Path.cwd())
    sources = ", ".join(str(p) for p in [*args.areas, args.fleet])
    write_atomic(args.output,
                 f"# written by comap-gcs scenario new from {sources}\n" + scenario_to_yaml(scenario))
    for line in summary_lines(scenario, source=str(args.output)):
        print(line)
    extra = []
    if scenario.no_fly:
        extra.append(f"no-fly zones: {len(scenario.no_fly)}")
    if scenario.known_obstacles:
        extra.append(f"known obstacles: {len(scenario.known_obstacles)}")
    if extra:
        print("; ".join(extra))
    print(f"wrote {args.output}")
    return 0
