"""The scenario file (``SCENARIO.md``) -> validated, frozen :class:`~common.types.Scenario` values.

A scenario is YAML in file units (metres, seconds, degrees, degrees per second); the values built
here carry SI units with the unit in the name and radians inside. Nothing is accepted half-way:
every fault found in one pass is collected with its field path and raised at once as
:class:`~common.errors.ScenarioError` (``vehicles[2].speed: must be > 0, got -3 (line 31)``).

Airframe profiles (``deploy/airframes/<name>.yaml``) hold defaults for vehicle fields; a vehicle that
names ``airframe:`` takes them and its own fields override. Profiles are looked up in, by priority,
the explicit ``airframe_dirs``, else the directories in ``$COMAP_AIRFRAME_PATH`` (``os.pathsep``
separated), else ``<repo>/deploy/airframes``.

Public API::

    load_scenario(path, *, airframe_dirs=None) -> Scenario
    parse_scenario(data, *, source="<memory>", airframe_dirs=None) -> Scenario
    parse_scenario_yaml(text, *, source="<string>", airframe_dirs=None) -> Scenario
    builtin_scenario(name="paper-4x12") / builtin_scenario_path(name) / builtin_scenario_names()
    resolve_scenario(arg) / resolve_scenario_path(arg)   # a path, "builtin:NAME" or a bare built-in name
    scenario_to_dict(s) / scenario_to_yaml(s)             # back to the file format (round-trips)
    load_airframe(name, *, airframe_dirs=None) -> Airframe / airframe_names() / airframe_search_path()

Reading a named file is the only I/O here (``common`` stays pure otherwise).
"""

from __future__ import annotations

import difflib
import math
import os
import re
import reprlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any

import shapely
import yaml

import common
from common.camera import MAX_OVERLAP as CAMERA_MAX_OVERLAP
from common.camera import ORIENTATIONS as CAMERA_ORIENTATIONS
from common.camera import Camera
from common.errors import Fault, ScenarioError
from common.geoinput import resolve_geography
from common.inputs import read_bounded, scan_yaml
from common.limits import (
    MAX_ALTITUDE_M,
    MAX_AREAS,
    MAX_ENDURANCE_S,
    MAX_HOLES,
    MAX_KEY_TARGETS,
    MAX_LINES_PER_AREA,
    MAX_NO_FLY_ZONES,
    MAX_OBSTACLE_RADIUS_M,
    MAX_OBSTACLES,
    MAX_ORIGIN_ALT_M,
    MAX_OVERLAP,
    MAX_POLYGON_VERTICES,
    MAX_RANGE_M,
    MAX_REGION_M,
    MAX_SAFETY_RADIUS_M,
    MAX_SCENARIO_BYTES,
    MAX_SENSOR_TAGS,
    MAX_SPEED_M_S,
    MAX_SURVEY_RADIUS_M,
    MAX_SURVEY_TIME_S,
    MAX_SWATH_M,
    MAX_TOTAL_LINES,
    MAX_TURN_RADIUS_M,
    MAX_VEHICLES,
    MIN_ORIGIN_ALT_M,
    MIN_PITCH_RATE_DEG_S,
    MIN_SPEED_M_S,
    MIN_SWATH_M,
    MIN_TURN_RATE_DEG_S,
)
from common.types import (
    Area,
    KeyTarget,
    LaunchParams,
    NoFlyZone,
    Obstacle,
    Origin,
    Region,
    Scenario,
    Vec2,
    Vec3,
    Vehicle,
    wrap_angle_rad,
)

__all__ = [
    "AIRFRAME_PATH_ENV",
    "Airframe",
    "BUILTIN_PREFIX",
    "DEFAULT_AIRFRAME_DIR",
    "DEFAULT_BUILTIN",
    "SCENARIO_VERSION",
    "VEHICLE_FIELDS",
    "VEHICLE_KINDS",
    "airframe_names",
    "airframe_search_path",
    "builtin_scenario",
    "builtin_scenario_names",
    "builtin_scenario_path",
    "load_airframe",
    "load_scenario",
    "obstacle_clearance_m",
    "parse_scenario",
    "parse_scenario_yaml",
    "polygon_area_m2",
    "resolve_scenario",
    "resolve_scenario_path",
    "scenario_to_dict",
    "scenario_to_yaml",
]

SCENARIO_VERSION = 1
AIRFRAME_PATH_ENV = "COMAP_AIRFRAME_PATH"
DEFAULT_AIRFRAME_DIR = Path(common.__file__).resolve().parents[1] / "deploy" / "airframes"
BUILTIN_PREFIX = "builtin:"
DEFAULT_BUILTIN = "paper-4x12"
VEHICLE_KINDS = ("fixed_wing", "multirotor")

#: Vehicle fields an airframe profile may default (file names, file units).
VEHICLE_FIELDS = (
    "speed",
    "max_turn_rate",
    "max_pitch_rate",
    "pitch_limits",
    "sensing_range",
    "comm_range",
    "safety_radius",
    "swath_width",
    "sensors",
    "endurance",
)
_OPTIONAL_VEHICLE_FIELDS = ("kind", "camera")
_TOP_KEYS = ("version", "name", "seed", "origin", "region", "vehicles", "areas", "key_targets", "obstacles",
             "launch", "no_fly", "known_obstacles")
_LAUNCH_KEYS = ("margin", "spacing", "climb_rate")
_ORIGIN_KEYS = ("lat", "lon", "alt")
_REGION_KEYS = ("width", "height")
_VEHICLE_KEYS = ("id", "airframe", "start", *VEHICLE_FIELDS, *_OPTIONAL_VEHICLE_FIELDS)
_AIRFRAME_KEYS = ("kind", "description", *VEHICLE_FIELDS, "camera")
#: A survey camera (datasheet units: mm, px); it replaces ``swath_width`` (common.camera).
_CAMERA_KEYS = ("name", "sensor_width", "sensor_height", "image_width", "image_height", "focal_length",
                "orientation", "front_overlap")
_CAMERA_REQUIRED = ("sensor_width", "sensor_height", "image_width", "image_height", "focal_length")
_DEFAULT_FRONT_OVERLAP = 0.6
_CAMERA_OR_SWATH = ("give a camera or a swath_width, not both (with a camera the swath is its footprint at "
                    "the altitude of the areas it maps)")
_AREA_KEYS = ("id", "polygon", "altitude", "sensors", "overlap", "holes", "gsd", "ring")
_NO_FLY_KEYS = ("id", "polygon", "holes")
_KEY_TARGET_KEYS = ("id", "position", "sensors", "survey_radius", "survey_time")
_OBSTACLE_KEYS = ("id", "center", "radius", "height")

_ID_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*\Z")  # \Z: "$" would let a trailing newline in
_ID_RULE = "letters, digits, '_', '-', '.' (not starting with '-' or '.')"


def _field_default(cls: type, name: str) -> float:
    return float(next(f.default for f in fields(cls) if f.name == name))  # type: ignore[arg-type]


_DEFAULT_OVERLAP = _field_default(Area, "overlap")
_DEFAULT_SURVEY_RADIUS_M = _field_default(KeyTarget, "survey_radius_m")
_DEFAULT_SURVEY_TIME_S = _field_default(KeyTarget, "survey_time_s")
_MIN_POLYGON_AREA_M2 = 1.0


# ----------------------------------------------------------------------------------------------
# fault collection


def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else str(key)


def _parent(path: str) -> str:
    if path.endswith("]") and "[" in path:
        return path[: path.rindex("[")]
    return path.rpartition(".")[0]


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict, _REPR.maxstring, _REPR.maxother = 3, 6, 4, 40, 40


def _show(value: Any) -> str:
    """A short rendering of a bad value for a message."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return f"{value:g}" if abs(value) < 1e15 else repr(value)
    text = str(value) if isinstance(value, int) else _REPR.repr(value)  # bounded even for huge nests
    return text if len(text) <= 60 else text[:57] + "..."


def _type_name(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int | float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, list | tuple):
        return "a list"
    return type(value).__name__


def _fmt(x: float) -> str:
    return f"{x:g}"


class _Faults:
    """Collects faults; adds the line a path sits on when the text's line map is known."""

    def __init__(self, lines: Mapping[str, int] | None = None, where: str = "", prefix: str = "") -> None:
        self.items: list[Fault] = []
        self.lines = lines or {}
        self.where = where
        self.prefix = prefix

    def add(self, path: str, message: str) -> None:
        probe = path
        while probe and probe not in self.lines:
            probe = _parent(probe)
        line = self.lines.get(probe) if probe else None
        if line is not None:
            message = f"{message} ({self.where}line {line})"
        elif self.where:
            message = f"{message} (in {self.where.strip()})"
        full = f"{self.prefix}.{path}" if self.prefix and path else (self.prefix or path)
        self.items.append(Fault(full, message))

    def extend(self, faults: Iterable[Fault]) -> None:
        self.items.extend(faults)

    def __bool__(self) -> bool:
        return bool(self.items)


# ----------------------------------------------------------------------------------------------
# YAML with line numbers and duplicate-key detection


def _walk_nodes(
    node: yaml.Node, path: str, lines: dict[str, int], faults: list[tuple[str, str]], seen_nodes: set[int]
) -> None:
    lines.setdefault(path, node.start_mark.line + 1)
    if id(node) in seen_nodes:
        return  # an alias: walked once (a "billion laughs" file must not take forever)
    seen_nodes.add(id(node))
    if isinstance(node, yaml.MappingNode):
        seen: dict[str, int] = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode) or key_node.value == "<<":
                continue
            key = str(key_node.value)
            line = key_node.start_mark.line + 1
            child = _join(path, key)
            if key in seen:
                faults.append((child, f"duplicate key (first given at line {seen[key]}; line {line})"))
            else:
                seen[key] = line
                lines[child] = line
            _walk_nodes(value_node, child, lines, faults, seen_nodes)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            child = _join(path, i)
            lines[child] = item.start_mark.line + 1
            _walk_nodes(item, child, lines, faults, seen_nodes)


@dataclass
class _Document:
    data: Any
    lines: dict[str, int]
    faults: list[Fault]


def _load_yaml(text: str, source: str) -> _Document:
    """Parse YAML text; syntax errors, duplicate keys and what exceeds the limits of
    :mod:`common.limits` (depth, size, integer digits: scanned before anything is built) become
    faults (data is then None)."""
    over = scan_yaml(text)
    if over:
        return _Document(None, {}, [Fault(f.path, f"{f.message} in {source}" if not f.path else f.message)
                                    for f in over])
    try:
        loader = yaml.SafeLoader(text)  # its reader refuses control characters (a NUL) here already
    except yaml.YAMLError as exc:
        return _Document(None, {}, [Fault("", f"{source}: not valid YAML: {exc}")])
    try:
        node = loader.get_single_node()
        if node is None:
            return _Document(None, {}, [])
        lines: dict[str, int] = {}
        dups: list[tuple[str, str]] = []
        _walk_nodes(node, "", lines, dups, set())
        data = loader.construct_document(node)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark is not None else "somewhere"
        context = exc.context or ""
        if context and exc.context_mark is not None and exc.context_mark is not mark:
            context += f" (from line {exc.context_mark.line + 1})"
        what = "; ".join(p for p in (exc.problem, context) if p) or "invalid YAML"
        return _Document(None, {}, [Fault("", f"{source}: YAML syntax error at {where}: {what}")])
    except yaml.YAMLError as exc:
        return _Document(None, {}, [Fault("", f"{source}: not valid YAML: {exc}")])
    finally:
        loader.dispose()
    return _Document(data, lines, [Fault(p, m) for p, m in dups])


def load_yaml_checked(text: str, source: str) -> tuple[Any, list[Fault]]:
    """``(data, faults)`` of an operator's YAML text read as a scenario is (another file of the same
    trust, e.g. a parameter profile): over-limit nesting, size, integer digits or strings, syntax errors
    (data None) and duplicate keys (data built) are faults naming the field path."""
    doc = _load_yaml(text, source)
    return doc.data, doc.faults


def _read_text(path: Path, what: str = "scenario file") -> tuple[str | None, Fault | None]:
    """The file's text: a regular file of at most MAX_SCENARIO_BYTES, UTF-8 (a BOM is dropped)."""
    raw, why = read_bounded(path, MAX_SCENARIO_BYTES, what)
    if raw is None:
        return None, Fault("", why)
    try:
        return raw.decode("utf-8-sig"), None
    except UnicodeDecodeError:
        return None, Fault("", f"{path}: not a text file (not UTF-8)")


# ----------------------------------------------------------------------------------------------
# value readers: each checks one value, adds faults, returns None when it is unusable


class _Reader:
    def __init__(self, faults: _Faults) -> None:
        self.f = faults

    def mapping(self, value: Any, path: str, what: str = "a mapping") -> Mapping[str, Any] | None:
        if not isinstance(value, Mapping):
            self.f.add(path, f"must be {what}, got {_type_name(value)}")
            return None
        return value

    def keys(
        self, m: Mapping[str, Any], path: str, allowed: Sequence[str], required: Sequence[str] = ()
    ) -> None:
        for key in m:
            if key not in allowed:
                close = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.6)
                hint = f"; did you mean '{close[0]}'?" if close else f"; allowed: {', '.join(allowed)}"
                self.f.add(_join(path, str(key)), f"unknown key{hint}")
        for key in required:
            if key not in m:
                self.f.add(_join(path, key), "missing (required)")

    def number(
        self,
        value: Any,
        path: str,
        *,
        gt: float | None = None,
        ge: float | None = None,
        lt: float | None = None,
        le: float | None = None,
        rule: str | None = None,
    ) -> float | None:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.f.add(path, f"must be a number, got {_type_name(value)} {_show(value)}".rstrip())
            return None
        x = float(value)
        if not math.isfinite(x):
            self.f.add(path, f"must be a finite number, got {_show(x)}")
            return None
        checks = ((gt, ">", lambda b: x > b), (ge, ">=", lambda b: x >= b),
                  (lt, "<", lambda b: x < b), (le, "<=", lambda b: x <= b))
        for bound, sign, holds in checks:
            if bound is not None and not holds(bound):
                self.f.add(path, f"must be {rule or f'{sign} {_fmt(bound)}'}, got {_show(value)}")
                return None
        return x

    def integer(self, value: Any, path: str, *, ge: int | None = None) -> int | None:
        if isinstance(value, bool) or not isinstance(value, int):
            self.f.add(path, f"must be an integer, got {_type_name(value)} {_show(value)}")
            return None
        if ge is not None and value < ge:
            self.f.add(path, f"must be >= {ge}, got {value}")
            return None
        return int(value)

    def string(self, value: Any, path: str) -> str | None:
        if not isinstance(value, str):
            self.f.add(path, f"must be a string, got {_type_name(value)} {_show(value)}")
            return None
        if not value.strip():
            self.f.add(path, "must not be empty")
            return None
        return value

    def ident(self, value: Any, path: str) -> str | None:
        s = self.string(value, path)
        if s is not None and not _ID_RE.match(s):
            self.f.add(path, f"{_show(s)} is not a valid name: use {_ID_RULE}")
            return None
        return s

    def vector(self, value: Any, path: str, n: int, what: str) -> tuple[float, ...] | None:
        if not isinstance(value, list | tuple) or len(value) != n:
            got = f"a list of {len(value)}" if isinstance(value, list | tuple) else _type_name(value)
            self.f.add(path, f"must be a list of {n} numbers {what}, got {got}")
            return None
        out = [self.number(v, _join(path, i)) for i, v in enumerate(value)]
        if any(v is None for v in out):
            return None
        return tuple(v for v in out if v is not None)

    def tags(self, value: Any, path: str) -> frozenset[str] | None:
        if isinstance(value, str):
            self.f.add(path, f"must be a list of sensor tags, e.g. [{value}], got a string")
            return None
        if not isinstance(value, list | tuple) or not value:
            self.f.add(path, f"must be a non-empty list of sensor tags, got {_type_name(value)}")
            return None
        if len(value) > MAX_SENSOR_TAGS:
            self.f.add(path, f"has {len(value)} tags, more than the limit of {MAX_SENSOR_TAGS}")
            return None
        good = [self.ident(v, _join(path, i)) for i, v in enumerate(value)]
        if any(g is None for g in good):
            return None
        return frozenset(g for g in good if g is not None)

    def items(self, value: Any, path: str, *, required: bool, limit: int) -> list[Any]:
        """A list section of at most ``limit`` entries; ``null`` is an empty optional section."""
        if value is None and not required:
            return []
        if not isinstance(value, list):
            self.f.add(path, f"must be a list, got {_type_name(value)}")
            return []
        if required and not value:
            self.f.add(path, "must list at least one entry")
        if len(value) > limit:
            self.f.add(path, f"has {len(value)} entries, more than the limit of {limit}")
            return []
        return value

    # -- vehicle fields (file units in, SI out) -------------------------------------------------

    def vehicle_field(self, key: str, value: Any, path: str) -> Any:
        if key == "speed":
            return self.number(value, path, gt=0.0, ge=MIN_SPEED_M_S, le=MAX_SPEED_M_S)
        if key in ("sensing_range", "comm_range"):
            return self.number(value, path, gt=0.0, le=MAX_RANGE_M)
        if key == "swath_width":
            return self.number(value, path, gt=0.0, ge=MIN_SWATH_M, le=MAX_SWATH_M)
        if key == "endurance":
            return self.number(value, path, gt=0.0, le=MAX_ENDURANCE_S)
        if key == "safety_radius":
            return self.number(value, path, ge=0.0, le=MAX_SAFETY_RADIUS_M)
        if key in ("max_turn_rate", "max_pitch_rate"):
            low = MIN_TURN_RATE_DEG_S if key == "max_turn_rate" else MIN_PITCH_RATE_DEG_S
            rate = self.number(value, path, gt=0.0, ge=low, le=360.0)
            return None if rate is None else math.radians(rate)
        if key == "pitch_limits":
            lim = self.vector(value, path, 2, "[min, max] in degrees")
            if lim is None:
                return None
            lo, hi = lim
            if not (-90.0 < lo < 0.0 < hi < 90.0):
                self.f.add(path, f"must be [min, max] with -90 < min < 0 < max < 90 degrees, got "
                                 f"[{_fmt(lo)}, {_fmt(hi)}]")
                return None
            return (math.radians(lo), math.radians(hi))
        if key == "sensors":
            return self.tags(value, path)
        if key == "kind":
            if value not in VEHICLE_KINDS:
                self.f.add(path, f"must be one of {', '.join(VEHICLE_KINDS)}, got {_show(value)}")
                return None
            return value
        if key == "camera":
            return self.camera(value, path)
        raise KeyError(key)  # pragma: no cover - the key lists above are the schema

    def camera(self, value: Any, path: str) -> tuple[Camera, float] | None:
        """A camera block: the :class:`~common.camera.Camera` and its front overlap."""
        m = self.mapping(value, path, "a mapping {sensor_width, sensor_height, image_width, image_height, "
                                      "focal_length, orientation, front_overlap}")
        if m is None:
            return None
        self.keys(m, path, _CAMERA_KEYS, required=_CAMERA_REQUIRED)
        mm = {k: self.number(m[k], _join(path, k), gt=0.0, le=1000.0) if k in m else None
              for k in ("sensor_width", "sensor_height", "focal_length")}
        px: dict[str, int | None] = {}
        for k in ("image_width", "image_height"):
            n = self.integer(m[k], _join(path, k), ge=1) if k in m else None
            if n is not None and n > 1_000_000:
                self.f.add(_join(path, k), f"must be <= 1000000 px, got {n}")
                n = None
            px[k] = n
        orientation = m.get("orientation", "landscape")
        if orientation not in CAMERA_ORIENTATIONS:
            self.f.add(_join(path, "orientation"),
                       f"must be one of {', '.join(CAMERA_ORIENTATIONS)}, got {_show(orientation)}")
            orientation = None
        front = self.number(m["front_overlap"], _join(path, "front_overlap"), ge=0.0, le=CAMERA_MAX_OVERLAP) \
            if "front_overlap" in m else _DEFAULT_FRONT_OVERLAP
        name = self.string(m["name"], _join(path, "name")) if "name" in m else None
        sw, sh, fl, iw, ih = (mm["sensor_width"], mm["sensor_height"], mm["focal_length"], px["image_width"],
                              px["image_height"])
        if sw is None or sh is None or fl is None or iw is None or ih is None or orientation is None \
                or front is None:
            return None
        return Camera(sw, sh, iw, ih, fl, orientation, name), front


# ----------------------------------------------------------------------------------------------
# polygons


def polygon_area_m2(polygon: Sequence[Vec2]) -> float:
    """Signed area (shoelace): positive for counter-clockwise vertices."""
    n = len(polygon)
    s = 0.0
    for i in range(n):
        x0, y0 = polygon[i]
        x1, y1 = polygon[(i + 1) % n]
        s += x0 * y1 - x1 * y0
    return 0.5 * s


def _self_crossing(pts: Sequence[Vec2]) -> tuple[float, float] | None:
    """A point where the closed boundary through ``pts`` touches or crosses itself, or None if it is
    simple (GEOS)."""
    ring = shapely.LinearRing(pts)
    if ring.is_simple:
        return None
    reason = shapely.is_valid_reason(shapely.Polygon(ring))
    m = re.search(r"\[(-?[0-9.eE+-]+) (-?[0-9.eE+-]+)\]", reason)
    if m:
        return float(m.group(1)), float(m.group(2))
    x, y = ring.coords[0]
    return float(x), float(y)


def _normalise_polygon(points: list[Vec2], path: str, f: _Faults) -> tuple[Vec2, ...] | None:
    """Closing duplicate and straight-through vertices dropped, simplicity checked (any simple polygon,
    convex or not), made CCW."""
    if len(points) > 3 and points[0] == points[-1]:
        points = points[:-1]
    for i in range(1, len(points)):
        if points[i] == points[i - 1]:
            f.add(_join(path, i), f"repeats the previous vertex {_show(list(points[i]))}")
            return None
    # drop vertices where the boundary goes straight on (collinear with both neighbours)
    pts = list(points)
    changed = True
    while changed and len(pts) >= 3:
        changed = False
        n = len(pts)
        for i in range(n):
            (ax, ay), (bx, by), (cx, cy) = pts[i - 1], pts[i], pts[(i + 1) % n]
            e1 = (bx - ax, by - ay)
            e2 = (cx - bx, cy - by)
            cross = e1[0] * e2[1] - e1[1] * e2[0]
            scale = math.hypot(*e1) * math.hypot(*e2)
            if abs(cross) <= 1e-9 * scale and e1[0] * e2[0] + e1[1] * e2[1] > 0:
                del pts[i]
                changed = True
                break
    if len(pts) < 3:
        f.add(path, "is degenerate: all its vertices lie on one line")
        return None
    area = polygon_area_m2(pts)
    if abs(area) < _MIN_POLYGON_AREA_M2:
        f.add(path, f"is degenerate: it encloses {abs(area):.3g} m^2")
        return None
    sign = 1.0 if area > 0 else -1.0
    crossing = _self_crossing(pts)
    if crossing is not None:
        f.add(path, "is not a simple polygon: its boundary crosses itself near "
                    f"({_fmt(round(crossing[0], 1))}, {_fmt(round(crossing[1], 1))})")
        return None
    if sign < 0:
        pts = [pts[0], *reversed(pts[1:])]
    return tuple(pts)


# ----------------------------------------------------------------------------------------------
# geometry used by cross checks


def _in_zone(point_m: Sequence[float], zone: NoFlyZone) -> bool:
    """Whether ``point_m``'s (x, y) is inside (or on the edge of) a no-fly zone."""
    poly = shapely.Polygon(zone.polygon_m, zone.holes_m)
    return bool(poly.intersects(shapely.Point(float(point_m[0]), float(point_m[1]))))


def obstacle_clearance_m(point_m: Sequence[float], obstacle: Obstacle) -> float:
    """Distance from a 3D point to an obstacle's surface (negative inside)."""
    px, py, pz = float(point_m[0]), float(point_m[1]), float(point_m[2])
    cx, cy, cz = obstacle.center_m
    if obstacle.height_m is None:
        return math.dist((px, py, pz), (cx, cy, cz)) - obstacle.radius_m
    radial = math.hypot(px - cx, py - cy) - obstacle.radius_m
    above = pz - obstacle.height_m
    below = -pz
    vertical = max(above, below)
    if radial <= 0.0 and vertical <= 0.0:
        return max(radial, vertical)
    return math.hypot(max(radial, 0.0), max(vertical, 0.0))


# ----------------------------------------------------------------------------------------------
# airframe profiles


@dataclass(frozen=True)
class Airframe:
    """An airframe profile: its kind and defaults for vehicle fields (file names and units)."""

    name: str
    kind: str
    defaults: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    description: str = ""
    source: Path | None = None


def airframe_search_path(airframe_dirs: Sequence[str | os.PathLike[str]] | None = None) -> tuple[Path, ...]:
    """Where profiles are looked up: ``airframe_dirs``, else ``$COMAP_AIRFRAME_PATH``, else the repo's."""
    if airframe_dirs is not None:
        return tuple(Path(d) for d in airframe_dirs)
    env = os.environ.get(AIRFRAME_PATH_ENV, "")
    dirs = tuple(Path(d) for d in env.split(os.pathsep) if d.strip())
    return dirs or (DEFAULT_AIRFRAME_DIR,)


def airframe_names(*, airframe_dirs: Sequence[str | os.PathLike[str]] | None = None) -> tuple[str, ...]:
    """Names of every profile on the search path, sorted."""
    names: set[str] = set()
    for d in airframe_search_path(airframe_dirs):
        if d.is_dir():
            names.update(p.stem for p in d.glob("*.yaml") if _ID_RE.match(p.stem))
    return tuple(sorted(names))


def _find_airframe(name: str, dirs: Sequence[Path]) -> Path | None:
    for d in dirs:
        p = d / f"{name}.yaml"
        if p.is_file():
            return p
    return None


def _parse_airframe(name: str, path: Path) -> tuple[Airframe | None, list[Fault]]:
    label = f"airframe[{name}]"
    text, fault = _read_text(path, "airframe profile")
    if text is None:
        return None, [Fault(label, fault.message if fault else "cannot read")]
    doc = _load_yaml(text, str(path))
    f = _Faults(doc.lines, where=f"{path} ", prefix=label)
    if doc.faults and doc.data is None:
        return None, [Fault(label, d.message) for d in doc.faults]
    f.extend(Fault(_join(label, d.path), f"{d.message} (in {path})") for d in doc.faults)
    r = _Reader(f)
    m = r.mapping(doc.data, "", "a mapping of vehicle defaults")
    if m is None:
        return None, f.items
    r.keys(m, "", _AIRFRAME_KEYS, required=("kind",))
    kind = r.vehicle_field("kind", m["kind"], "kind") if "kind" in m else None
    description = ""
    if "description" in m:
        description = r.string(m["description"], "description") or ""
    defaults: dict[str, Any] = {}
    if "camera" in m and "swath_width" in m:
        f.add("swath_width", _CAMERA_OR_SWATH)
    for key in (*VEHICLE_FIELDS, "camera"):
        if key in m and r.vehicle_field(key, m[key], key) is not None:
            value = m[key]
            defaults[key] = tuple(value) if isinstance(value, list) else value
    if kind is None:
        return None, f.items
    return Airframe(name, kind, MappingProxyType(defaults), description, path), f.items


def load_airframe(name: str, *, airframe_dirs: Sequence[str | os.PathLike[str]] | None = None) -> Airframe:
    """Load and validate one profile by name; :class:`ScenarioError` if unknown or invalid."""
    dirs = airframe_search_path(airframe_dirs)
    if not _ID_RE.match(name):
        raise ScenarioError([Fault(f"airframe[{name}]", f"not a valid airframe name: use {_ID_RULE}")])
    path = _find_airframe(name, dirs)
    if path is None:
        raise ScenarioError([Fault(f"airframe[{name}]", _unknown_airframe_message(name, dirs))])
    airframe, faults = _parse_airframe(name, path)
    if faults or airframe is None:
        raise ScenarioError(faults)
    return airframe


def _unknown_airframe_message(name: str, dirs: Sequence[Path]) -> str:
    known = airframe_names(airframe_dirs=dirs)
    close = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
    hint = f"; did you mean '{close[0]}'?" if close else ""
    return (f"unknown airframe {_show(name)}{hint} (known: {', '.join(known) or 'none'}; "
            f"looked in {os.pathsep.join(str(d) for d in dirs)})")


# ----------------------------------------------------------------------------------------------
# the scenario


class _ScenarioParser:
    def __init__(self, faults: _Faults, airframe_dirs: Sequence[Path]) -> None:
        self.f = faults
        self.r = _Reader(faults)
        self.dirs = airframe_dirs
        self.airframes: dict[str, Airframe | None] = {}
        self.region: Region | None = None

    # -- helpers ---------------------------------------------------------------------------------

    def _in_region(self, x: float, y: float) -> bool:
        assert self.region is not None
        return -1e-9 <= x <= self.region.width_m + 1e-9 and -1e-9 <= y <= self.region.height_m + 1e-9

    def _outside(self, x: float, y: float) -> str:
        assert self.region is not None
        return (f"({_fmt(x)}, {_fmt(y)}) is outside the region [0, {_fmt(self.region.width_m)}] x "
                f"[0, {_fmt(self.region.height_m)}]")

    def _airframe(self, name: str, path: str) -> Airframe | None:
        if name not in self.airframes:
            found = _find_airframe(name, self.dirs)
            if found is None:
                self.f.add(path, _unknown_airframe_message(name, self.dirs))
                self.airframes[name] = None
            else:
                airframe, faults = _parse_airframe(name, found)
                self.f.extend(faults)
                self.airframes[name] = airframe
        return self.airframes[name]

    # -- sections --------------------------------------------------------------------------------

    def origin(self, value: Any) -> Origin:
        m = self.r.mapping(value, "origin")
        if m is None:
            return Origin()
        self.r.keys(m, "origin", _ORIGIN_KEYS, required=("lat", "lon"))
        lat = lon = None
        if "lat" in m:
            lat = self.r.number(m["lat"], "origin.lat", ge=-90.0, le=90.0, rule="in [-90, 90]")
        if "lon" in m:
            lon = self.r.number(m["lon"], "origin.lon", ge=-180.0, le=180.0, rule="in [-180, 180]")
        alt = self.r.number(m["alt"], "origin.alt", ge=MIN_ORIGIN_ALT_M, le=MAX_ORIGIN_ALT_M) \
            if "alt" in m else 0.0
        if lat is None or lon is None or alt is None:
            return Origin()
        return Origin(lat, lon, alt)

    def launch(self, value: Any) -> LaunchParams:
        m = self.r.mapping(value, "launch", "a mapping {margin, spacing, climb_rate}")
        if m is None:
            return LaunchParams()
        self.r.keys(m, "launch", _LAUNCH_KEYS)
        d = LaunchParams()
        margin = self.r.number(m["margin"], "launch.margin", ge=0.0) if "margin" in m else d.margin_m
        spacing = self.r.number(m["spacing"], "launch.spacing", ge=0.0) if "spacing" in m else d.spacing_s
        climb = self.r.number(m["climb_rate"], "launch.climb_rate", gt=0.0) if "climb_rate" in m \
            else d.climb_rate_m_s
        if margin is None or spacing is None or climb is None:
            return d
        return LaunchParams(margin, spacing, climb)

    def parse_region(self, value: Any) -> None:
        m = self.r.mapping(value, "region", "a mapping {width, height}")
        if m is None:
            return
        self.r.keys(m, "region", _REGION_KEYS, required=_REGION_KEYS)
        w = self.r.number(m["width"], "region.width", gt=0.0, le=MAX_REGION_M) if "width" in m else None
        h = self.r.number(m["height"], "region.height", gt=0.0, le=MAX_REGION_M) if "height" in m else None
        if w is not None and h is not None:
            self.region = Region(w, h)

    def vehicle(self, value: Any, path: str) -> tuple[Vehicle | None, frozenset[str] | None]:
        """The vehicle (None if faulty) and its sensors when those at least are known."""
        m = self.r.mapping(value, path)
        if m is None:
            return None, None
        self.r.keys(m, path, _VEHICLE_KEYS, required=("id", "start"))
        vid = self.r.ident(m["id"], _join(path, "id")) if "id" in m else None
        airframe: Airframe | None = None
        airframe_name: str | None = None
        airframe_unknown = False
        if "airframe" in m:
            airframe_name = self.r.ident(m["airframe"], _join(path, "airframe"))
            if airframe_name is None:
                airframe_unknown = True
            else:
                airframe = self._airframe(airframe_name, _join(path, "airframe"))
                airframe_unknown = airframe is None
        values: dict[str, Any] = {}
        ok = vid is not None and not airframe_unknown
        # a camera replaces the swath; the vehicle's own camera or swath overrides its profile's
        has_camera = "camera" in m or (airframe is not None and "camera" in airframe.defaults
                                       and "swath_width" not in m)
        for key in (*VEHICLE_FIELDS, *_OPTIONAL_VEHICLE_FIELDS):
            fpath = _join(path, key)
            if key == "swath_width" and has_camera:  # the camera's footprint (set once areas are read)
                if key in m:
                    self.f.add(fpath, _CAMERA_OR_SWATH)
                    ok = False
                values[key] = 0.0
                continue
            if key == "camera" and not has_camera:
                values[key] = None
                continue
            if key in m:
                values[key] = self.r.vehicle_field(key, m[key], fpath)
            elif key == "kind":
                values[key] = airframe.kind if airframe is not None else "fixed_wing"
            elif airframe is not None and key in airframe.defaults:
                values[key] = _Reader(_Faults()).vehicle_field(key, airframe.defaults[key], fpath)
            elif airframe_unknown:
                values[key] = None  # the unknown airframe is the fault; do not pile on
            elif airframe is not None:
                self.f.add(fpath, f"missing (required; airframe '{airframe.name}' has no default)")
                values[key] = None
            else:
                self.f.add(fpath, "missing (required unless an airframe profile gives it)")
                values[key] = None
            ok = ok and values[key] is not None
        start = self.r.vector(m["start"], _join(path, "start"), 4, "[x, y, z, heading_deg]") \
            if "start" in m else None
        if start is not None:
            x, y, z, _ = start
            if self.region is not None and not self._in_region(x, y):
                self.f.add(_join(path, "start"), self._outside(x, y))
                start = None
            elif z <= 0.0:
                self.f.add(_join(path, "start[2]"), f"start altitude must be > 0, got {_fmt(z)}")
                start = None
            elif z > MAX_ALTITUDE_M:
                self.f.add(_join(path, "start[2]"), f"start altitude must be <= {_fmt(MAX_ALTITUDE_M)}, got "
                                                     f"{_fmt(z)}")
                start = None
        ok = ok and start is not None
        sensing, safety = values.get("sensing_range"), values.get("safety_radius")
        if sensing is not None and safety is not None and sensing <= safety:
            self.f.add(_join(path, "sensing_range"),
                       f"must exceed safety_radius ({_fmt(safety)} m), or obstacles are sensed only "
                       f"once inside it; got {_fmt(sensing)}")
            ok = False
        speed, rate = values.get("speed"), values.get("max_turn_rate")
        if speed is not None and rate is not None and speed / rate > MAX_TURN_RADIUS_M:
            self.f.add(_join(path, "max_turn_rate"),
                       f"gives a turn radius of {_fmt(round(speed / rate))} m at {_fmt(speed)} m/s, more "
                       "than "
                       f"the limit of {_fmt(MAX_TURN_RADIUS_M)} m")
            ok = False
        sensors = values.get("sensors")
        if not ok or vid is None or start is None:
            return None, sensors
        pitch_min, pitch_max = values["pitch_limits"]
        return Vehicle(
            id=vid,
            start_m=(start[0], start[1], start[2]),
            start_heading_rad=wrap_angle_rad(math.radians(start[3])),
            speed_m_s=values["speed"],
            max_turn_rate_rad_s=values["max_turn_rate"],
            max_pitch_rate_rad_s=values["max_pitch_rate"],
            pitch_min_rad=pitch_min,
            pitch_max_rad=pitch_max,
            sensing_range_m=values["sensing_range"],
            comm_range_m=values["comm_range"],
            safety_radius_m=values["safety_radius"],
            swath_width_m=values["swath_width"],
            sensors=values["sensors"],
            endurance_s=values["endurance"],
            airframe=airframe_name,
            kind=values["kind"],
            camera=values["camera"][0] if values["camera"] is not None else None,
            front_overlap=values["camera"][1] if values["camera"] is not None else _DEFAULT_FRONT_OVERLAP,
        ), sensors

    def _camera_swath(self, v: Vehicle, path: str, areas: Sequence[Area]) -> Vehicle:
        """A camera vehicle with its swath: the footprint across the track at the altitude of the
        areas it may map (one altitude; its start altitude if it maps none)."""
        if v.camera is None:
            return v
        alts = sorted({a.altitude_m for a in areas if a.mappable_by(v)})
        if len(alts) > 1:
            listed = ", ".join(f"{a.id} {_fmt(a.altitude_m)} m" for a in areas if a.mappable_by(v))
            self.f.add(_join(path, "camera"), f"maps areas at different altitudes ({listed}): a camera's "
                                              "swath is its footprint at one altitude; give them one")
        alt = alts[0] if alts else v.start_m[2]
        swath = v.camera.footprint(alt).across_m
        if not MIN_SWATH_M <= swath <= MAX_SWATH_M:
            self.f.add(_join(path, "camera"), f"gives a footprint of {_fmt(round(swath, 2))} m across at "
                                              f"{_fmt(alt)} m, outside [{_fmt(MIN_SWATH_M)}, "
                                              f"{_fmt(MAX_SWATH_M)}] m")
        return replace(v, swath_width_m=swath)

    def area(self, value: Any, path: str) -> Area | None:
        m = self.r.mapping(value, path)
        if m is None:
            return None
        self.r.keys(m, path, _AREA_KEYS, required=("id", "polygon", "sensors"))
        aid = self.r.ident(m["id"], _join(path, "id")) if "id" in m else None
        polygon = self.polygon(m["polygon"], _join(path, "polygon")) if "polygon" in m else None
        altitude = self.r.number(m["altitude"], _join(path, "altitude"), gt=0.0, le=MAX_ALTITUDE_M) \
            if "altitude" in m else None
        gsd = self._target_gsd(m, path)
        if gsd is not None and altitude is None and "altitude" not in m:
            altitude = 0.0  # the cameras of the vehicles that map it give it (cross checks)
        sensors = self.r.tags(m["sensors"], _join(path, "sensors")) if "sensors" in m else None
        overlap: float | None = _DEFAULT_OVERLAP
        if "overlap" in m:
            overlap = self.r.number(m["overlap"], _join(path, "overlap"), ge=0.0, le=MAX_OVERLAP,
                                    rule=f"in [0, {_fmt(MAX_OVERLAP)}]")
        holes = self.holes(m.get("holes"), _join(path, "holes"), polygon) if "holes" in m else ()
        ring = self.ring(m["ring"], _join(path, "ring"), aid or "") if "ring" in m else None
        if aid is None or polygon is None or altitude is None or sensors is None or overlap is None \
                or holes is None or ("ring" in m and ring is None):
            return None
        return Area(aid, polygon, altitude, sensors, overlap, holes, gsd, ring[0] if ring else None,
                    ring[1] if ring else None)

    def ring(self, value: Any, path: str, aid: str
             ) -> tuple[tuple[float, float, float], Obstacle | None] | None:
        """An area's ``ring: {center: [x, y] | [x, y, z], keep_clear: m, height: m}``: flown as an orbit
        round the centre, clear of a vertical cylinder of radius ``keep_clear`` (``[x, y]``), a sphere
        (``[x, y, z]``) or a cylinder from the ground to ``height``; ``(ring_m, ring_solid)``."""
        m = self.r.mapping(value, path)
        if m is None:
            return None
        self.r.keys(m, path, ("center", "keep_clear", "height"), required=("center", "keep_clear"))
        c = m.get("center")
        if not (isinstance(c, list) and len(c) in (2, 3)):
            self.f.add(_join(path, "center"), "must be [x, y] or [x, y, z] (m)")
            return None
        xyz = [self.r.number(v, _join(_join(path, "center"), i)) for i, v in enumerate(c)]
        keep = self.r.number(m["keep_clear"], _join(path, "keep_clear"), ge=0.0)
        height = self.r.number(m["height"], _join(path, "height"), gt=0.0) if "height" in m else None
        if any(v is None for v in xyz) or keep is None or ("height" in m and height is None):
            return None
        x, y = float(xyz[0]), float(xyz[1])  # type: ignore[arg-type]
        solid = None
        if height is not None:
            solid = Obstacle(f"{aid}-ring", (x, y, 0.0), float(keep), float(height))
        elif len(xyz) == 3:
            solid = Obstacle(f"{aid}-ring", (x, y, float(xyz[2])), float(keep))  # type: ignore[arg-type]
        return (x, y, float(keep)), solid

    def _target_gsd(self, m: Mapping[str, Any], path: str) -> float | None:
        """An area's ``gsd`` (cm/px), the alternative to its ``altitude``."""
        if "gsd" not in m:
            if "altitude" not in m:
                self.f.add(_join(path, "altitude"), "missing (required unless the area gives a gsd)")
            return None
        if "altitude" in m:
            self.f.add(_join(path, "gsd"), "give an altitude or a gsd, not both")
            return None
        return self.r.number(m["gsd"], _join(path, "gsd"), gt=0.0, le=1000.0)

    def _gsd_altitude(self, area: Area, path: str, vehicles: Sequence[Vehicle]) -> Area:
        """An area given by its target GSD, at the altitude the cameras that may map it give that GSD."""
        if area.gsd_cm_px is None:
            return area
        cams = [v for v in vehicles if v.camera is not None and area.mappable_by(v)]
        where = _join(path, "gsd")
        if not cams:
            self.f.add(where, "a target GSD needs a vehicle with a camera that may map the area (give an "
                              "altitude instead)")
            return area
        alts = {v.id: v.camera.altitude_for_gsd_m(area.gsd_cm_px) for v in cams if v.camera is not None}
        alt = min(alts.values())
        if max(alts.values()) - alt > 0.01:
            listed = ", ".join(f"{vid} {_fmt(round(a, 2))} m" for vid, a in alts.items())
            self.f.add(where, f"the cameras of the vehicles that may map it give {_fmt(area.gsd_cm_px)} "
                              f"cm/px at different altitudes ({listed}); give an altitude")
        elif not 0.0 < alt <= MAX_ALTITUDE_M:
            self.f.add(where, f"gives an altitude of {_fmt(round(alt, 2))} m, outside (0, "
                              f"{_fmt(MAX_ALTITUDE_M)}] m")
        return replace(area, altitude_m=alt)

    def holes(self, value: Any, path: str, polygon: tuple[Vec2, ...] | None, *, in_region: bool = True
              ) -> tuple[tuple[Vec2, ...], ...] | None:
        """A polygon's holes: simple polygons strictly inside it, apart from each other (stored
        clockwise). None on a fault."""
        if value is None:
            return ()
        if not isinstance(value, list):
            self.f.add(path, f"must be a list of polygons, got {_type_name(value)}")
            return None
        if len(value) > MAX_HOLES:
            self.f.add(path, f"has {len(value)} holes, more than the limit of {MAX_HOLES}")
            return None
        rings = [self.polygon(h, _join(path, i), in_region=in_region) for i, h in enumerate(value)]
        if any(r is None for r in rings) or polygon is None:
            return None
        shell = shapely.Polygon(polygon)
        ok = True
        done: list[shapely.Polygon] = []
        for i, ring in enumerate(rings):
            assert ring is not None
            hole = shapely.Polygon(ring)
            if not shell.contains(hole) or hole.exterior.intersects(shell.exterior):
                out = hole.difference(shell)
                where = out.representative_point() if not out.is_empty else hole.representative_point()
                self.f.add(_join(path, i), "is not strictly inside the polygon: it reaches "
                                           f"({_fmt(round(where.x, 1))}, {_fmt(round(where.y, 1))})")
                ok = False
                continue
            for j, other in enumerate(done):
                if other is not None and hole.intersects(other):
                    self.f.add(_join(path, i), f"overlaps or touches hole {j}")
                    ok = False
            done.append(hole)
        if not ok:
            return None
        if shell.area - sum(h.area for h in done) < _MIN_POLYGON_AREA_M2:
            self.f.add(path, "leave nothing of the polygon to map")
            return None
        return tuple((r[0], *reversed(r[1:])) for r in rings if r is not None)

    def no_fly(self, value: Any, path: str) -> NoFlyZone | None:
        m = self.r.mapping(value, path)
        if m is None:
            return None
        self.r.keys(m, path, _NO_FLY_KEYS, required=("id", "polygon"))
        zid = self.r.ident(m["id"], _join(path, "id")) if "id" in m else None
        polygon = self.polygon(m["polygon"], _join(path, "polygon"), in_region=False) \
            if "polygon" in m else None
        holes = self.holes(m.get("holes"), _join(path, "holes"), polygon, in_region=False) \
            if "holes" in m else ()
        if zid is None or polygon is None or holes is None:
            return None
        return NoFlyZone(zid, polygon, holes)

    def polygon(self, value: Any, path: str, *, in_region: bool = True) -> tuple[Vec2, ...] | None:
        if not isinstance(value, list) or len(value) < 3:
            got = f"{len(value)} vertices" if isinstance(value, list) else _type_name(value)
            self.f.add(path, f"must be a list of at least 3 [x, y] vertices, got {got}")
            return None
        if len(value) > MAX_POLYGON_VERTICES:
            self.f.add(path, f"has {len(value)} vertices, more than the limit of {MAX_POLYGON_VERTICES}")
            return None
        raw = [self.r.vector(p, _join(path, i), 2, "[x, y]") for i, p in enumerate(value)]
        if any(p is None for p in raw):
            return None
        points: list[Vec2] = [(p[0], p[1]) for p in raw if p is not None]
        inside = True
        if self.region is not None and in_region:
            for i, (x, y) in enumerate(points):
                if not self._in_region(x, y):
                    self.f.add(_join(path, i), "vertex " + self._outside(x, y))
                    inside = False
        poly = _normalise_polygon(points, path, self.f)
        return poly if inside else None

    def key_target(self, value: Any, path: str) -> KeyTarget | None:
        m = self.r.mapping(value, path)
        if m is None:
            return None
        self.r.keys(m, path, _KEY_TARGET_KEYS, required=("id", "position", "sensors"))
        kid = self.r.ident(m["id"], _join(path, "id")) if "id" in m else None
        pos = self.point(m["position"], _join(path, "position")) if "position" in m else None
        sensors = self.r.tags(m["sensors"], _join(path, "sensors")) if "sensors" in m else None
        radius = self.r.number(m["survey_radius"], _join(path, "survey_radius"), gt=0.0,
                               le=MAX_SURVEY_RADIUS_M) \
            if "survey_radius" in m else _DEFAULT_SURVEY_RADIUS_M
        survey_time = self.r.number(m["survey_time"], _join(path, "survey_time"), ge=0.0,
                                    le=MAX_SURVEY_TIME_S) \
            if "survey_time" in m else _DEFAULT_SURVEY_TIME_S
        if kid is None or pos is None or sensors is None or radius is None or survey_time is None:
            return None
        return KeyTarget(kid, pos, sensors, radius, survey_time)

    def point(self, value: Any, path: str) -> Vec3 | None:
        v = self.r.vector(value, path, 3, "[x, y, z]")
        if v is None:
            return None
        x, y, z = v
        if self.region is not None and not self._in_region(x, y):
            self.f.add(path, self._outside(x, y))
            return None
        if z < 0.0:
            self.f.add(_join(path, 2), f"must be >= 0 (above the ground), got {_fmt(z)}")
            return None
        if z > MAX_ALTITUDE_M:
            self.f.add(_join(path, 2), f"must be <= {_fmt(MAX_ALTITUDE_M)}, got {_fmt(z)}")
            return None
        return (x, y, z)

    def obstacle(self, value: Any, path: str) -> Obstacle | None:
        m = self.r.mapping(value, path)
        if m is None:
            return None
        self.r.keys(m, path, _OBSTACLE_KEYS, required=("id", "center", "radius"))
        oid = self.r.ident(m["id"], _join(path, "id")) if "id" in m else None
        center = self.point(m["center"], _join(path, "center")) if "center" in m else None
        radius = self.r.number(m["radius"], _join(path, "radius"), gt=0.0, le=MAX_OBSTACLE_RADIUS_M) \
            if "radius" in m else None
        height: float | None = None
        height_ok = True
        if "height" in m and m["height"] is not None:
            height = self.r.number(m["height"], _join(path, "height"), gt=0.0, le=MAX_ALTITUDE_M)
            height_ok = height is not None
        if oid is None or center is None or radius is None or not height_ok:
            return None
        return Obstacle(oid, center, radius, height)

    # -- the whole -------------------------------------------------------------------------------

    def scenario(self, data: Mapping[str, Any]) -> Scenario | None:
        r = self.r
        r.keys(data, "", _TOP_KEYS, required=("name", "region", "vehicles", "areas"))
        version = SCENARIO_VERSION
        if "version" in data:
            given = r.integer(data["version"], "version")
            if given is not None and given != SCENARIO_VERSION:
                self.f.add("version", f"unsupported version {given}; this comap reads version "
                                      f"{SCENARIO_VERSION}")
            version = given if given is not None else version
        name = r.ident(data["name"], "name") if "name" in data else None
        seed = r.integer(data["seed"], "seed", ge=0) if "seed" in data else 0
        origin = self.origin(data["origin"]) if "origin" in data else Origin()
        if "region" in data:
            self.parse_region(data["region"])
        launch = self.launch(data["launch"]) if "launch" in data and data["launch"] is not None \
            else LaunchParams()

        vehicles: list[tuple[str, Vehicle]] = []
        fleet_sensors: set[str] = set()
        fleet_sensors_known = True
        for i, item in enumerate(r.items(data.get("vehicles"), "vehicles", required=True, limit=MAX_VEHICLES)
                                 if "vehicles" in data else []):
            path = f"vehicles[{i}]"
            vehicle, sensors = self.vehicle(item, path)
            if sensors is None:
                fleet_sensors_known = False
            else:
                fleet_sensors |= sensors
            if vehicle is not None:
                vehicles.append((path, vehicle))
        areas = [(f"areas[{i}]", self.area(item, f"areas[{i}]")) for i, item in
                 enumerate(r.items(data.get("areas"), "areas", required=True, limit=MAX_AREAS)
                           if "areas" in data else [])]
        key_targets = [(f"key_targets[{i}]", self.key_target(item, f"key_targets[{i}]")) for i, item in
                       enumerate(r.items(data.get("key_targets"), "key_targets", required=False,
                                                   limit=MAX_KEY_TARGETS))]
        obstacles = [(f"obstacles[{i}]", self.obstacle(item, f"obstacles[{i}]")) for i, item in
                     enumerate(r.items(data.get("obstacles"), "obstacles", required=False,
                                                 limit=MAX_OBSTACLES))]
        known = [(f"known_obstacles[{i}]", self.obstacle(item, f"known_obstacles[{i}]")) for i, item in
                 enumerate(r.items(data.get("known_obstacles"), "known_obstacles", required=False,
                                   limit=MAX_OBSTACLES))]
        no_fly = [(f"no_fly[{i}]", self.no_fly(item, f"no_fly[{i}]")) for i, item in
                  enumerate(r.items(data.get("no_fly"), "no_fly", required=False, limit=MAX_NO_FLY_ZONES))]

        # cross checks ------------------------------------------------------------------------
        areas = [(path, None if a is None else self._gsd_altitude(a, path, [v for _, v in vehicles]))
                 for path, a in areas]
        vehicles = [(path, self._camera_swath(v, path, [a for _, a in areas if a is not None]))
                    for path, v in vehicles]
        self._unique_ids(data)
        if fleet_sensors_known and fleet_sensors:
            for path, task in [*areas, *key_targets]:
                if task is not None and not task.sensors & fleet_sensors:
                    verb = "map" if isinstance(task, Area) else "measure"
                    self.f.add(_join(path, "sensors"),
                               f"no vehicle can {verb} it: none carries any of "
                               f"[{', '.join(sorted(task.sensors))}] (the fleet carries "
                               f"[{', '.join(sorted(fleet_sensors))}])")
        total_lines = 0
        for path, area in areas:
            if area is not None:
                total_lines += self._line_budget(area, path, [v for _, v in vehicles])
        if total_lines > MAX_TOTAL_LINES:
            self.f.add("areas", f"would take up to {total_lines} coverage lines over every vehicle and "
                                f"area it may map, more than the limit of {MAX_TOTAL_LINES}; fewer or "
                                "smaller areas, or wider swaths")
        good_known = [o for _, o in known if o is not None]
        good_obstacles = [o for _, o in obstacles if o is not None] + good_known
        good_zones = [z for _, z in no_fly if z is not None]
        for path, v in vehicles:
            for z in good_zones:
                if _in_zone(v.start_m, z):
                    self.f.add(_join(path, "start"), f"is inside no-fly zone {z.id}")
            for o in good_obstacles:
                clearance = obstacle_clearance_m(v.start_m, o)
                if clearance < v.safety_radius_m:
                    self.f.add(_join(path, "start"),
                               f"is {_fmt(round(clearance, 1))} m from obstacle {o.id}, inside the safety "
                               f"radius {_fmt(v.safety_radius_m)} m")
        # starts closer together than their safety radii share a launch site: accepted, the fleet takes
        # off from it in sequence (common.launch; ``comap-gcs validate`` says how)
        for path, k in key_targets:
            for o in good_obstacles:
                if k is not None and obstacle_clearance_m(k.position_m, o) < 0.0:
                    self.f.add(_join(path, "position"), f"is inside obstacle {o.id}")

        if self.f or name is None or seed is None or self.region is None:
            return None
        return Scenario(
            name=name,
            region=self.region,
            vehicles=tuple(v for _, v in vehicles),
            areas=tuple(a for _, a in areas if a is not None),
            key_targets=tuple(k for _, k in key_targets if k is not None),
            obstacles=tuple(good_obstacles),
            seed=seed,
            origin=origin,
            version=version,
            launch=launch,
            no_fly=tuple(good_zones),
            known_obstacles=tuple(good_known),
        )

    def _line_budget(self, area: Area, path: str, vehicles: Sequence[Vehicle]) -> int:
        """No vehicle that may map ``area`` would lay more than MAX_LINES_PER_AREA lines over it (counted
        across its widest extent, whatever sweep angle the planner picks), before any line is laid.
        Returns the lines the vehicles would lay over it in all."""
        pts = area.polygon_m
        diameter = max(math.dist(p, q) for p in pts for q in pts)
        total = 0
        for v in vehicles:
            if not area.mappable_by(v):
                continue
            spacing = v.swath_width_m * (1.0 - area.overlap)
            n = math.ceil(max(diameter - v.swath_width_m, 0.0) / spacing) + 1
            if n > MAX_LINES_PER_AREA:
                self.f.add(path, f"would take {v.id} up to {n} coverage lines (swath "
                                 f"{_fmt(v.swath_width_m)} m "
                                 f"at overlap {_fmt(area.overlap)}: {_fmt(round(spacing, 3))} m apart over "
                                 f"{_fmt(round(diameter))} m), more than the limit of {MAX_LINES_PER_AREA}; "
                                 "split the area or lower its overlap")
                return total
            total += n
        return total

    def _unique_ids(self, data: Mapping[str, Any]) -> None:
        first: dict[str, str] = {}
        for section in ("vehicles", "areas", "key_targets", "obstacles", "known_obstacles", "no_fly"):
            items = data.get(section)
            if not isinstance(items, list):
                continue
            for i, item in enumerate(items):
                if not isinstance(item, Mapping) or not isinstance(item.get("id"), str):
                    continue
                ident, path = item["id"], f"{section}[{i}].id"
                if ident in first:
                    self.f.add(path, f"duplicate id {_show(ident)} (also {first[ident]}); ids must be unique "
                                     "across vehicles, areas, key targets, obstacles and no-fly zones")
                else:
                    first[ident] = path


def _dirs(airframe_dirs: Sequence[str | os.PathLike[str]] | None) -> tuple[Path, ...]:
    return airframe_search_path(airframe_dirs)


def _parse(data: Any, lines: Mapping[str, int], pre_faults: Sequence[Fault], source: str,
           airframe_dirs: Sequence[Path], base_dir: str | os.PathLike[str] | None = None) -> Scenario:
    f = _Faults(lines)
    f.extend(pre_faults)
    if not isinstance(data, Mapping):
        what = "empty" if data is None else f"{_type_name(data)}"
        f.add("", f"{source}: a scenario must be a YAML mapping (version, name, region, vehicles, ...), "
                  f"got {what}")
        raise ScenarioError(f.items)
    geo = resolve_geography(data, base_dir)  # lon/lat entries and GeoJSON / KML files -> ENU
    if geo.faults or geo.data is None:
        for fault in geo.faults:
            if ": " in fault.path or not fault.path:
                f.extend([fault])  # in a referenced file: it names the file, feature and field
            else:
                f.add(fault.path, fault.message)
        raise ScenarioError(f.items or [Fault("", f"{source}: invalid geographic input")])
    if geo.data is not data:
        f = _Faults(geo.remap_lines(lines))
        f.extend(pre_faults)
    parser = _ScenarioParser(f, airframe_dirs)
    scenario = parser.scenario(geo.data)
    if f.items or scenario is None:
        raise ScenarioError(geo.annotate(f.items) or [Fault("", f"{source}: invalid scenario")])
    return scenario


def parse_scenario(
    data: Mapping[str, Any],
    *,
    source: str = "<memory>",
    airframe_dirs: Sequence[str | os.PathLike[str]] | None = None,
    base_dir: str | os.PathLike[str] | None = None,
) -> Scenario:
    """Validate a scenario given as plain data (the YAML's structure); raise every fault at once.
    GeoJSON / KML files it names (``from:``) are read relative to ``base_dir`` (default: the working
    directory)."""
    return _parse(data, {}, (), source, _dirs(airframe_dirs), base_dir)


def parse_scenario_yaml(
    text: str,
    *,
    source: str = "<string>",
    airframe_dirs: Sequence[str | os.PathLike[str]] | None = None,
    base_dir: str | os.PathLike[str] | None = None,
) -> Scenario:
    """Validate scenario YAML text; faults carry the line they refer to. Files it names (``from:``) are
    relative to ``base_dir`` (default: the working directory)."""
    doc = _load_yaml(text, source)
    if doc.data is None and doc.faults and not doc.lines:
        raise ScenarioError(doc.faults)
    return _parse(doc.data, doc.lines, doc.faults, source, _dirs(airframe_dirs), base_dir)


def load_scenario(
    path: str | os.PathLike[str], *, airframe_dirs: Sequence[str | os.PathLike[str]] | None = None
) -> Scenario:
    """Read and validate a scenario file. A missing or unreadable file is a :class:`ScenarioError` too."""
    p = Path(path)
    text, fault = _read_text(p)
    if text is None:
        raise ScenarioError([fault] if fault else [])
    return parse_scenario_yaml(text, source=str(p), airframe_dirs=airframe_dirs, base_dir=p.parent)


# ----------------------------------------------------------------------------------------------
# built-ins and resolution


def _builtin_dir() -> Path:
    return Path(str(resources.files("common") / "data" / "scenarios"))


def builtin_scenario_names() -> tuple[str, ...]:
    """Names of the scenarios shipped with comap (``paper-4x12``, ...), sorted."""
    return tuple(sorted(p.stem for p in _builtin_dir().glob("*.yaml")))


def builtin_scenario_path(name: str = DEFAULT_BUILTIN) -> Path:
    """The file of a built-in scenario; :class:`ScenarioError` if there is none of that name."""
    if name.startswith(BUILTIN_PREFIX):
        name = name[len(BUILTIN_PREFIX):]
    names = builtin_scenario_names()
    if name not in names:
        known = ", ".join(names)
        raise ScenarioError([Fault("", f"unknown built-in scenario {_show(name)} (built-ins: {known})")])
    return _builtin_dir() / f"{name}.yaml"


def builtin_scenario(
    name: str = DEFAULT_BUILTIN, *, airframe_dirs: Sequence[str | os.PathLike[str]] | None = None
) -> Scenario:
    """A built-in scenario, validated. Its airframes are found on the search path, then in the repo's."""
    dirs = list(airframe_search_path(airframe_dirs))
    if DEFAULT_AIRFRAME_DIR not in dirs:
        dirs.append(DEFAULT_AIRFRAME_DIR)
    return load_scenario(builtin_scenario_path(name), airframe_dirs=dirs)


def resolve_scenario_path(arg: str | os.PathLike[str]) -> Path:
    """``builtin:NAME`` -> its file; an existing path -> itself; a bare built-in name -> its file.

    Anything else is returned as a path (loading it then reports that there is no such file).
    """
    text = os.fspath(arg)
    if "\x00" in text:
        raise ScenarioError([Fault("", f"{text!r}: a path cannot contain a NUL byte")])
    if text.startswith(BUILTIN_PREFIX):
        return builtin_scenario_path(text[len(BUILTIN_PREFIX):])
    p = Path(text)
    try:
        exists = p.exists()
    except OSError:  # a name too long, ...: loading it says why
        exists = False
    if exists:
        return p
    if text in builtin_scenario_names():
        return builtin_scenario_path(text)
    return p


def resolve_scenario(
    arg: str | os.PathLike[str], *, airframe_dirs: Sequence[str | os.PathLike[str]] | None = None
) -> Scenario:
    """Load a scenario named on a command line: a file path, ``builtin:NAME``, or a bare built-in name."""
    path = resolve_scenario_path(arg)
    if path.parent == _builtin_dir() and path.stem in builtin_scenario_names():
        return builtin_scenario(path.stem, airframe_dirs=airframe_dirs)
    return load_scenario(path, airframe_dirs=airframe_dirs)


# ----------------------------------------------------------------------------------------------
# back to the file format


def _num(x: float) -> float | int:
    """A file number: rounded to 9 decimals, integral values as ints (so files stay tidy)."""
    y = round(float(x), 9)
    if y == 0.0:
        return 0
    return int(y) if y.is_integer() and abs(y) < 1e15 else y


def _deg(x_rad: float) -> float | int:
    return _num(math.degrees(x_rad))


def scenario_to_dict(s: Scenario) -> dict[str, Any]:
    """The scenario in the file format (degrees, metres), every vehicle field written out.

    ``parse_scenario(scenario_to_dict(s)) == s`` for any scenario this module built (a vehicle's
    ``airframe`` name is kept, so the profile must still be found when it is parsed again).
    """
    out: dict[str, Any] = {"version": s.version, "name": s.name, "seed": s.seed}
    if s.origin != Origin():
        org = s.origin
        out["origin"] = {"lat": _num(org.lat_deg), "lon": _num(org.lon_deg), "alt": _num(org.alt_m)}
    out["region"] = {"width": _num(s.region.width_m), "height": _num(s.region.height_m)}
    vehicles = []
    for v in s.vehicles:
        d: dict[str, Any] = {"id": v.id}
        if v.airframe is not None:
            d["airframe"] = v.airframe
        d["kind"] = v.kind
        d["start"] = [*(_num(c) for c in v.start_m), _deg(v.start_heading_rad)]
        d["speed"] = _num(v.speed_m_s)
        d["max_turn_rate"] = _deg(v.max_turn_rate_rad_s)
        d["max_pitch_rate"] = _deg(v.max_pitch_rate_rad_s)
        d["pitch_limits"] = [_deg(v.pitch_min_rad), _deg(v.pitch_max_rad)]
        d["sensing_range"] = _num(v.sensing_range_m)
        d["comm_range"] = _num(v.comm_range_m)
        d["safety_radius"] = _num(v.safety_radius_m)
        if v.camera is None:
            d["swath_width"] = _num(v.swath_width_m)
        else:  # the swath is the camera's footprint: written as the camera, read back the same
            c = v.camera
            d["camera"] = {**({"name": c.name} if c.name else {}), "sensor_width": _num(c.sensor_width_mm),
                           "sensor_height": _num(c.sensor_height_mm), "image_width": c.image_width_px,
                           "image_height": c.image_height_px, "focal_length": _num(c.focal_length_mm),
                           "orientation": c.orientation, "front_overlap": _num(v.front_overlap)}
        d["sensors"] = sorted(v.sensors)
        d["endurance"] = _num(v.endurance_s)
        vehicles.append(d)
    out["vehicles"] = vehicles
    out["areas"] = []
    for a in s.areas:
        ad: dict[str, Any] = {
            "id": a.id,
            "polygon": [[_num(x), _num(y)] for x, y in a.polygon_m],
            # a target GSD is written as such (its altitude is the cameras' again on reading)
            **({"altitude": _num(a.altitude_m)} if a.gsd_cm_px is None else {"gsd": _num(a.gsd_cm_px)}),
            "sensors": sorted(a.sensors),
            "overlap": _num(a.overlap),
        }
        if a.holes_m:
            ad["holes"] = [[[_num(x), _num(y)] for x, y in h] for h in a.holes_m]
        if a.ring_m is not None:
            centre = [_num(a.ring_m[0]), _num(a.ring_m[1])]
            solid = a.ring_solid
            if solid is not None and solid.height_m is None:
                centre.append(_num(solid.center_m[2]))
            ad["ring"] = {"center": centre, "keep_clear": _num(a.ring_m[2])}
            if solid is not None and solid.height_m is not None:
                ad["ring"]["height"] = _num(solid.height_m)
        out["areas"].append(ad)
    out["key_targets"] = [
        {
            "id": k.id,
            "position": [_num(c) for c in k.position_m],
            "sensors": sorted(k.sensors),
            "survey_radius": _num(k.survey_radius_m),
            "survey_time": _num(k.survey_time_s),
        }
        for k in s.key_targets
    ]
    def obstacle(o: Obstacle) -> dict[str, Any]:
        od: dict[str, Any] = {"id": o.id, "center": [_num(c) for c in o.center_m], "radius": _num(o.radius_m)}
        if o.height_m is not None:
            od["height"] = _num(o.height_m)
        return od

    known = {o.id for o in s.known_obstacles}
    out["obstacles"] = [obstacle(o) for o in s.obstacles if o.id not in known]
    if s.known_obstacles:
        out["known_obstacles"] = [obstacle(o) for o in s.known_obstacles]
    if s.no_fly:
        out["no_fly"] = []
        for z in s.no_fly:
            zd: dict[str, Any] = {"id": z.id, "polygon": [[_num(x), _num(y)] for x, y in z.polygon_m]}
            if z.holes_m:
                zd["holes"] = [[[_num(x), _num(y)] for x, y in h] for h in z.holes_m]
            out["no_fly"].append(zd)
    if s.launch != LaunchParams():
        lp = s.launch
        out["launch"] = {"margin": _num(lp.margin_m), "spacing": _num(lp.spacing_s),
                         "climb_rate": _num(lp.climb_rate_m_s)}
    return out


class _FlowListDumper(yaml.SafeDumper):
    """Lists of scalars inline (``[x, y]``), mappings in block style."""


def _represent_list(dumper: yaml.SafeDumper, data: list[Any]) -> yaml.Node:
    flow = all(not isinstance(x, Mapping | list) for x in data) or all(
        isinstance(x, list) and all(not isinstance(y, Mapping | list) for y in x) for x in data
    )
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_FlowListDumper.add_representer(list, _represent_list)


def scenario_to_yaml(s: Scenario) -> str:
    """The scenario as YAML text that :func:`parse_scenario_yaml` reads back to ``s``."""
    return yaml.dump(scenario_to_dict(s), Dumper=_FlowListDumper, sort_keys=False, width=110)
