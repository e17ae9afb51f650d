"""A vehicle's plan as a MAVLink mission, the comparison that verifies a download, and file formats.

:func:`mission_from_lines` turns one vehicle's lines (local ENU metres) into ``MISSION_ITEM_INT``
items in ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT`` (6), numbered from 0 (PX4 keeps home out of the
mission)::

    0    DO_CHANGE_SPEED        the vehicle's cruise speed
    1    NAV_WAYPOINT           the first line's start (the mission's start pose)
    ...  NAV_WAYPOINT           each line's end; a curved navigation / maneuver line adds a few
                                waypoints sampled along its path
         DO_SET_CAM_TRIGG_DIST  d before each mapping line, 0 (off) right after it
    n-1  NAV_RETURN_TO_LAUNCH

A DO item runs when the vehicle leaves the NAV item before it, so the camera is on exactly from
the mapping line's start waypoint to its end waypoint. Altitude ``z`` is metres above home (home is
the ground below the vehicle's start, local z = 0).

:func:`compare_missions` tells two item lists apart the way a download is checked (frames 0/5,
3/6, 10/11 alike; float32 rounding and NaN tolerated). :func:`mission_to_qgc_plan` /
:func:`parse_qgc_plan` and :func:`mission_to_wpl` / :func:`parse_wpl` read and write the two
files operators use (INTEROP.md, "File formats"); :func:`export_mission` lays items out for a file
(a take-off first, DO commands in frame 2), and ``autopilot`` picks the WPL's line 0 (ArduPilot:
home; PX4: the first item).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from common.errors import PlanError
from common.frames import enu_to_geodetic, geodetic_to_enu
from common.lines import Line
from common.mavproto import MavCmd, MavFrame, MissionItem, canonical_frame
from common.types import Origin, Vehicle

__all__ = [
    "AUTOPILOTS", "Home", "MissionItem", "MissionOptions", "compare_missions", "export_mission", "home_of",
    "mission_for_vehicle",
    "mission_from_lines", "mission_to_qgc_plan", "mission_to_wpl", "mission_waypoints_enu",
    "missions_match", "parse_qgc_plan", "parse_wpl",
]

SPEED_AIRSPEED = 0
SPEED_GROUND = 1
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
FIRMWARE_TYPE = {"px4": MAV_AUTOPILOT_PX4, "ardupilot": MAV_AUTOPILOT_ARDUPILOTMEGA}
AUTOPILOTS = tuple(FIRMWARE_TYPE)
TAKEOFF_PITCH_FIXED_WING_DEG = 15.0  # QGroundControl's default take-off climb pitch for fixed wings
MAV_TYPE_FIXED_WING = 1
MAV_TYPE_QUADROTOR = 2
WPL_HEADER = "QGC WPL 110"


@dataclass(frozen=True)
class Home:
    """WGS84 home position: degrees, metres AMSL."""

    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True)
class MissionOptions:
    """How a plan becomes items. ``trigger_distance_m`` None: the vehicle's camera's trigger distance
    at each mapping line's altitude (``Vehicle.trigger_distance_m``); without a camera ``swath * (1 -
    forward_overlap)``."""

    curve_waypoints: int | None = None  # None: adaptive (below); n: n waypoints spread by arc length
    curve_tolerance_m: float = 1.0  # a path within this of its chord counts as straight
    curve_deviation_m: float | None = None  # adaptive: a leg strays at most this from its path; None:
    # CURVE_DEVIATION_RADII turn radii, i.e. about one waypoint per turn radius along a tightest turn
    forward_overlap: float = 0.6
    trigger_distance_m: float | None = None
    acceptance_radius_m: float = 0.0  # 0: the autopilot's default
    join_tolerance_m: float = 1.0  # a line starting this far from the last end needs its own waypoint


class _HasLines(Protocol):
    @property
    def lines(self) -> Sequence[Line]: ...

    @property
    def speed_m_s(self) -> float: ...


def home_of(vehicle: Vehicle, origin: Origin) -> Home:
    """The vehicle's home (the ground below its start pose) in WGS84."""
    lat, lon, alt = enu_to_geodetic(*vehicle.home_m, origin)
    return Home(float(lat), float(lon), float(alt))


CURVE_DEVIATION_RADII = 0.12
"""Adaptive curve waypoints: a chord of a minimum-radius arc whose sagitta is 0.12 turn radii spans
about one radian, so waypoints come about one turn radius apart along the tightest turns (a vehicle
flying at its turn radius can follow them, and a fixed-wing's switch distance stays below their
spacing) and only as often as needed on wider ones; straight stretches get none."""


def _adaptive_samples(points: NDArray[np.float64], max_dev_m: float, tol_m: float) -> NDArray[np.float64]:
    """Waypoints strictly inside a polyline such that each leg strays at most ``max_dev_m`` from it.

    Greedy: from each waypoint, the farthest path vertex whose chord keeps every vertex in between
    within ``max_dev_m`` (horizontally) is the next one. A path within ``tol_m`` of its chord gets none.
    """
    pts = np.asarray(points, dtype=float)
    if len(pts) < 3:
        return np.empty((0, 3))
    # densify so the deviation test sees the arcs, not only the given vertices
    seg = np.linalg.norm(np.diff(pts[:, :2], axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.empty((0, 3))
    step = max(min(max_dev_m, s[-1] / 8.0), 0.5)
    grid = np.union1d(s, np.linspace(0.0, s[-1], int(math.ceil(s[-1] / step)) + 1))
    dense = np.stack([np.interp(grid, s, pts[:, k]) for k in range(3)], axis=1)

    def deviation(i: int, j: int) -> float:
        a, b = dense[i, :2], dense[j, :2]
        mid = dense[i + 1:j, :2]
        if len(mid) == 0:
            return 0.0
        ab = b - a
        n2 = float(ab @ ab)
        if n2 <= 1e-12:
            return float(np.max(np.linalg.norm(mid - a, axis=1)))
        t = np.clip((mid - a) @ ab / n2, 0.0, 1.0)
        return float(np.max(np.linalg.norm(mid - (a + np.outer(t, ab)), axis=1)))

    last = len(dense) - 1
    if deviation(0, last) <= max(tol_m, 0.0):
        return np.empty((0, 3))
    chosen: list[int] = []
    i = 0
    while deviation(i, last) > max_dev_m:
        lo, hi = i + 1, last  # deviation(i, lo) == 0 <= max_dev; find the farthest j that fits
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if deviation(i, mid) <= max_dev_m:
                lo = mid
            else:
                hi = mid
        chosen.append(lo)
        i = lo
    # the greedy pass leaves a short last leg; legs evenly spread by arc length are better when
    # they fit (a leg shorter than the turn radius is hard to fly), so try a few such counts first
    for legs in range(len(chosen) + 1, len(chosen) + 4):
        idx = [int(np.argmin(np.abs(grid - grid[-1] * k / legs))) for k in range(1, legs)]
        ends = [0, *idx, last]
        if len(set(ends)) == len(ends) and all(deviation(a, b) <= max_dev_m
                                               for a, b in zip(ends[:-1], ends[1:], strict=True)):
            return dense[idx]
    return dense[chosen] if chosen else np.empty((0, 3))


def _curve_samples(points: NDArray[np.float64], n: int, tol_m: float) -> NDArray[np.float64]:
    """Up to ``n`` points spread by arc length strictly inside a polyline (none if it is straight)."""
    if n <= 0 or len(points) < 3:
        return np.empty((0, 3))
    chord = points[-1] - points[0]
    rel = points - points[0]
    norm = float(np.linalg.norm(chord))
    if norm > 0:
        off = rel - np.outer(rel @ chord / norm**2, chord)
        deviation = float(np.max(np.linalg.norm(off, axis=1)))
    else:
        deviation = float(np.max(np.linalg.norm(rel, axis=1)))
    if deviation <= tol_m:
        return np.empty((0, 3))
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    targets = s[-1] * np.arange(1, n + 1) / (n + 1)
    return np.stack([np.interp(targets, s, points[:, k]) for k in range(3)], axis=1)


def mission_from_lines(lines: Sequence[Line], vehicle: Vehicle, origin: Origin,
                       options: MissionOptions = MissionOptions(), *, speed_m_s: float | None = None
                       ) -> tuple[MissionItem, ...]:
    """The MAVLink mission that flies ``lines`` (one vehicle's plan) with ``vehicle``'s camera, at
    ``speed_m_s`` (default: the vehicle's cruise speed)."""
    if not lines:
        raise PlanError(f"vehicle {vehicle.id} has no lines to turn into a mission")
    home_z = vehicle.home_m[2]

    def trigger_for(line: Line) -> float:
        trigger_m = options.trigger_distance_m
        if trigger_m is None and vehicle.camera is not None:
            trigger_m = vehicle.trigger_distance_m(max(line.start_m[2] - home_z, 1.0))
        if trigger_m is None:
            trigger_m = vehicle.swath_width_m * (1.0 - options.forward_overlap)
        if not trigger_m > 0:
            raise PlanError(f"camera trigger distance must be > 0, got {trigger_m}")
        return float(trigger_m)

    trigger_for(lines[0])  # a bad distance is refused before any item is made

    # (kind, enu point or None, params) in mission order; coordinates converted in one call below
    specs: list[tuple[int, tuple[float, float, float] | None, tuple[float, float, float, float]]] = []
    speed_type = SPEED_GROUND if vehicle.kind == "multirotor" else SPEED_AIRSPEED
    speed = vehicle.speed_m_s if speed_m_s is None else speed_m_s
    specs.append((MavCmd.DO_CHANGE_SPEED, None, (float(speed_type), speed, -1.0, 0.0)))
    wp_params = (0.0, options.acceptance_radius_m, 0.0, math.nan)

    def waypoint(p: Sequence[float]) -> None:
        specs.append((MavCmd.NAV_WAYPOINT, (float(p[0]), float(p[1]), float(p[2])), wp_params))

    last: tuple[float, float, float] | None = None
    for line in lines:
        if last is None or math.dist(last, line.start_m) > options.join_tolerance_m:
            waypoint(line.start_m)
        if line.kind == "mapping":
            specs.append((MavCmd.DO_SET_CAM_TRIGG_DIST, None, (trigger_for(line), 0.0, 1.0, 0.0)))
        elif line.path_m is not None:
            if options.curve_waypoints is None:
                dev = options.curve_deviation_m
                if dev is None:
                    dev = CURVE_DEVIATION_RADII * vehicle.turn_radius_m
                samples = _adaptive_samples(line.points(), dev, options.curve_tolerance_m)
            else:
                samples = _curve_samples(line.points(), options.curve_waypoints, options.curve_tolerance_m)
            for p in samples:
                waypoint(p)
        waypoint(line.end_m)
        if line.kind == "mapping":
            specs.append((MavCmd.DO_SET_CAM_TRIGG_DIST, None, (0.0, 0.0, 0.0, 0.0)))
        last = line.end_m
    specs.append((MavCmd.NAV_RETURN_TO_LAUNCH, None, (0.0, 0.0, 0.0, 0.0)))

    enu = np.array([p for _, p, _ in specs if p is not None], dtype=float).reshape(-1, 3)
    lat, lon, _ = enu_to_geodetic(enu[:, 0], enu[:, 1], enu[:, 2], origin)
    xs = np.round(np.atleast_1d(lat) * 1e7).astype(np.int64)
    ys = np.round(np.atleast_1d(lon) * 1e7).astype(np.int64)
    items: list[MissionItem] = []
    k = 0
    for seq, (command, point, params) in enumerate(specs):
        x = y = 0
        z = 0.0
        if point is not None:
            x, y, z = int(xs[k]), int(ys[k]), point[2] - home_z
            k += 1
        items.append(MissionItem(seq=seq, command=int(command), frame=MavFrame.GLOBAL_RELATIVE_ALT_INT,
                                 param1=params[0], param2=params[1], param3=params[2], param4=params[3],
                                 x=x, y=y, z=z))
    return tuple(items)


def mission_for_vehicle(vehicle_plan: _HasLines, vehicle: Vehicle, origin: Origin,
                        options: MissionOptions = MissionOptions()) -> tuple[MissionItem, ...]:
    """:func:`mission_from_lines` of a plan's vehicle entry (``common.plan.VehiclePlan``), at its speed."""
    return mission_from_lines(list(vehicle_plan.lines), vehicle, origin, options,
                              speed_m_s=vehicle_plan.speed_m_s)


def mission_waypoints_enu(items: Sequence[MissionItem], origin: Origin, home_z_m: float = 0.0
                          ) -> NDArray[np.float64]:
    """The positions of the NAV_WAYPOINT items back in local ENU, ``(n, 3)`` (the inverse of the layout)."""
    wps = [it for it in items if it.command == MavCmd.NAV_WAYPOINT]
    if not wps:
        return np.empty((0, 3))
    lat = np.array([it.x / 1e7 for it in wps])
    lon = np.array([it.y / 1e7 for it in wps])
    alt = np.array([it.z + home_z_m for it in wps]) + origin.alt_m
    x, y, _ = geodetic_to_enu(lat, lon, alt, origin)
    return np.stack([x, y, alt - origin.alt_m], axis=1)


def export_mission(items: Sequence[MissionItem], home: Home, *, fixed_wing: bool = True,
                   join_alt_m: float = 0.5) -> tuple[MissionItem, ...]:
    """``items`` as a mission file carries them for an autopilot that starts on the ground.

    A ``NAV_TAKEOFF`` comes first, towards the first waypoint (the start pose, above home), to the
    take-off altitude: the start altitude, or the lowest waypoint when the mission flies lower than
    it starts, so no item before the final return is below the take-off altitude. The first
    waypoint is dropped when the take-off reaches it (within ``join_alt_m``): a fixed wing that
    has just climbed out above it could only circle it. DO commands are put in
    ``MAV_FRAME_MISSION`` (2, as QGroundControl writes them); the final ``NAV_RETURN_TO_LAUNCH``
    stays last; items are renumbered from 0. ``home`` is where the take-off starts (its position
    when the mission has no waypoint with a position before the first)."""
    wps = [i for i, it in enumerate(items) if it.command == MavCmd.NAV_WAYPOINT]
    if not wps:
        raise PlanError("a mission to export needs at least one waypoint")
    if items[-1].command not in (MavCmd.NAV_RETURN_TO_LAUNCH, MavCmd.NAV_LAND):
        raise PlanError("a mission to export must end with a return to launch or a landing")
    first = items[wps[0]]
    takeoff_z = float(min(items[i].z for i in wps))
    pitch = TAKEOFF_PITCH_FIXED_WING_DEG if fixed_wing else 0.0
    glob = _is_global(first.frame)
    x, y = (first.x, first.y) if glob else (round(home.lat_deg * 1e7), round(home.lon_deg * 1e7))
    takeoff = MissionItem(seq=0, command=int(MavCmd.NAV_TAKEOFF), frame=MavFrame.GLOBAL_RELATIVE_ALT_INT,
                          param1=pitch, param2=0.0, param3=0.0, param4=math.nan, x=x, y=y, z=takeoff_z)
    skip = wps[0] if abs(first.z - takeoff_z) <= join_alt_m else None
    out = [takeoff]
    for i, it in enumerate(items):
        if i == skip:
            continue
        nav = it.command in (MavCmd.NAV_WAYPOINT, MavCmd.NAV_TAKEOFF, MavCmd.NAV_LAND,
                             MavCmd.NAV_RETURN_TO_LAUNCH)
        frame = it.frame if nav else int(MavFrame.MISSION)
        out.append(MissionItem(seq=len(out), command=it.command, frame=frame, param1=it.param1,
                               param2=it.param2, param3=it.param3, param4=it.param4, x=it.x, y=it.y, z=it.z,
                               autocontinue=it.autocontinue))
    return tuple(out)


# ------------------------------------------------------------------------------- verification


def _same_float(a: float, b: float, rel: float, abs_: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return math.isclose(a, b, rel_tol=rel, abs_tol=abs_)


def compare_missions(expected: Sequence[MissionItem], actual: Sequence[MissionItem], *,
                     xy_tol: int = 1, z_tol_m: float = 0.01, param_rel_tol: float = 1e-5) -> list[str]:
    """Differences between two missions, one line each; empty when they fly the same.

    Frames compare by their ``_INT`` twin; params and z allow float32 rounding; NaN equals NaN;
    ``current`` is ignored (the vehicle sets it).
    """
    diffs: list[str] = []
    if len(expected) != len(actual):
        diffs.append(f"item count: expected {len(expected)}, got {len(actual)}")
    for a, b in zip(expected, actual, strict=False):
        where = f"item {a.seq}"
        if a.seq != b.seq:
            diffs.append(f"{where}: seq {b.seq}")
        if a.command != b.command:
            diffs.append(f"{where}: command expected {a.command}, got {b.command}")
            continue
        if canonical_frame(a.frame) != canonical_frame(b.frame):
            diffs.append(f"{where}: frame expected {a.frame}, got {b.frame}")
        for i, (pa, pb) in enumerate(zip(a.params, b.params, strict=True)):
            if not _same_float(pa, pb, param_rel_tol, 1e-6):
                diffs.append(f"{where}: param{i + 1} expected {pa}, got {pb}")
        if abs(a.x - b.x) > xy_tol or abs(a.y - b.y) > xy_tol:
            diffs.append(f"{where}: position expected ({a.x}, {a.y}), got ({b.x}, {b.y})")
        if not _same_float(a.z, b.z, 0.0, z_tol_m):
            diffs.append(f"{where}: z expected {a.z}, got {b.z}")
        if bool(a.autocontinue) != bool(b.autocontinue):
            diffs.append(f"{where}: autocontinue expected {a.autocontinue}, got {b.autocontinue}")
    return diffs


def missions_match(expected: Sequence[MissionItem], actual: Sequence[MissionItem]) -> bool:
    return not compare_missions(expected, actual)


# ------------------------------------------------------------------------------- file formats

_FLOAT_FRAME = {5: 0, 6: 3, 11: 10}  # QGC files and WPL carry float degrees: the non-INT frame numbers


def _file_frame(frame: int) -> int:
    return _FLOAT_FRAME.get(int(frame), int(frame))


def _is_global(frame: int) -> bool:
    return canonical_frame(frame) in (5, 6, 11)


def _null(v: float) -> float | None:
    return None if math.isnan(v) else v


def _unnull(v: Any) -> float:
    return math.nan if v is None else float(v)


def mission_to_qgc_plan(items: Sequence[MissionItem], home: Home, *, vehicle_type: int = MAV_TYPE_FIXED_WING,
                        firmware_type: int = MAV_AUTOPILOT_PX4, cruise_speed_m_s: float | None = None,
                        fence_polygon: Sequence[tuple[float, float]] = (),
                        rally_points: Sequence[tuple[float, float, float]] = (),
                        exclusion_polygons: Sequence[Sequence[tuple[float, float]]] = (),
                        exclusion_circles: Sequence[tuple[float, float, float]] = ()) -> dict[str, Any]:
    """A QGroundControl ``.plan`` document (JSON-ready dict) holding ``items`` as SimpleItems.

    ``fence_polygon`` (lat, lon degrees) becomes the geofence's inclusion polygon; ``rally_points``
    (lat, lon degrees, metres above home) the rally points; ``exclusion_polygons`` (lat, lon) and
    ``exclusion_circles`` (lat, lon degrees, radius m) the geofence's exclusion zones."""
    qgc_items = []
    for i, it in enumerate(items):
        glob = _is_global(it.frame)
        p5 = it.lat_deg if glob else float(it.x)
        p6 = it.lon_deg if glob else float(it.y)
        qgc_items.append({
            "type": "SimpleItem", "autoContinue": bool(it.autocontinue), "command": int(it.command),
            "doJumpId": i + 1, "frame": _file_frame(it.frame),
            "params": [_null(it.param1), _null(it.param2), _null(it.param3), _null(it.param4),
                       p5, p6, _null(it.z)],
        })
    mission: dict[str, Any] = {
        "version": 2, "firmwareType": firmware_type, "vehicleType": vehicle_type,
        "globalPlanAltitudeMode": 1,
        "plannedHomePosition": [home.lat_deg, home.lon_deg, home.alt_m], "items": qgc_items,
    }
    if cruise_speed_m_s is not None:
        mission["cruiseSpeed"] = cruise_speed_m_s
        mission["hoverSpeed"] = cruise_speed_m_s
    polygons = []
    if fence_polygon:
        polygons.append({"inclusion": True, "version": 1,
                         "polygon": [[float(a), float(b)] for a, b in fence_polygon]})
    polygons.extend({"inclusion": False, "version": 1, "polygon": [[float(a), float(b)] for a, b in poly]}
                    for poly in exclusion_polygons)
    circles = [{"circle": {"center": [float(a), float(b)], "radius": float(r)}, "inclusion": False,
                "version": 1} for a, b, r in exclusion_circles]
    return {
        "fileType": "Plan", "version": 1, "groundStation": "comap",
        "mission": mission,
        "geoFence": {"version": 2, "circles": circles, "polygons": polygons},
        "rallyPoints": {"version": 2, "points": [[float(a), float(b), float(c)] for a, b, c in rally_points]},
    }


def _coord(v: Any, glob: bool) -> int:
    f = 0.0 if v is None or math.isnan(float(v)) else float(v)
    return round(f * 1e7) if glob else round(f)


def parse_qgc_plan(doc: Mapping[str, Any] | str) -> tuple[tuple[MissionItem, ...], Home]:
    """Items and planned home of a QGroundControl ``.plan`` (a dict or its JSON text).

    Global float frames come back as their ``_INT`` twins (3 -> 6), as uploaded. Complex items
    (surveys drawn in QGC) are refused: they need QGC to expand them.
    """
    try:
        data = json.loads(doc) if isinstance(doc, str) else doc
        if data.get("fileType") != "Plan":
            raise PlanError("not a QGroundControl plan (fileType is not 'Plan')")
        mission = data["mission"]
        h = mission["plannedHomePosition"]
        home = Home(float(h[0]), float(h[1]), float(h[2]))
        items: list[MissionItem] = []
        for i, q in enumerate(mission["items"]):
            if q.get("type", "SimpleItem") != "SimpleItem":
                raise PlanError(f"mission.items[{i}]: {q.get('type')} items are not supported; "
                                "only SimpleItem")
            p = list(q["params"])
            if len(p) != 7:
                raise PlanError(f"mission.items[{i}].params: expected 7 values, got {len(p)}")
            frame = canonical_frame(int(q["frame"]))
            glob = _is_global(frame)
            x, y = _coord(p[4], glob), _coord(p[5], glob)
            items.append(MissionItem(seq=i, command=int(q["command"]), frame=frame,
                                     param1=_unnull(p[0]), param2=_unnull(p[1]), param3=_unnull(p[2]),
                                     param4=_unnull(p[3]), x=x, y=y, z=_unnull(p[6]),
                                     autocontinue=int(bool(q.get("autoContinue", True)))))
    except PlanError:
        raise
    except (KeyError, TypeError, ValueError, IndexError, AttributeError, json.JSONDecodeError) as exc:
        raise PlanError(f"malformed QGroundControl plan: {exc}") from exc
    return tuple(items), home


def _wpl_num(v: float) -> str:
    return repr(float(v))


def _check_autopilot(autopilot: str) -> None:
    if autopilot not in AUTOPILOTS:
        raise PlanError(f"autopilot must be one of {list(AUTOPILOTS)}, got {autopilot!r}")


def mission_to_wpl(items: Sequence[MissionItem], home: Home, *, autopilot: str = "ardupilot") -> str:
    """``QGC WPL 110`` text.

    ``ardupilot``: line 0 is home (frame 0, AMSL), then the items numbered from 1 (ArduPilot keeps
    home as mission item 0 and overwrites it on upload). ``px4``: no home line; line 0 is the first
    item (PX4 keeps home out of the mission, so a loader that uploads every line sends line 0 as a
    real item), meant for a mission that starts with a take-off (:func:`export_mission`).
    """
    _check_autopilot(autopilot)
    rows = [WPL_HEADER]
    first = 0
    if autopilot == "ardupilot":
        rows.append("\t".join(["0", "1", "0", str(int(MavCmd.NAV_WAYPOINT)), "0", "0", "0", "0",
                               f"{home.lat_deg:.10f}", f"{home.lon_deg:.10f}", _wpl_num(home.alt_m), "1"]))
        first = 1
    for i, it in enumerate(items):
        glob = _is_global(it.frame)
        lat = f"{it.lat_deg:.7f}" if glob else str(it.x)
        lon = f"{it.lon_deg:.7f}" if glob else str(it.y)
        current = "1" if first == 0 and i == 0 else "0"
        rows.append("\t".join([str(i + first), current, str(_file_frame(it.frame)), str(int(it.command)),
                               _wpl_num(it.param1), _wpl_num(it.param2), _wpl_num(it.param3),
                               _wpl_num(it.param4), lat, lon, _wpl_num(it.z), str(int(it.autocontinue))]))
    return "\n".join(rows) + "\n"


def parse_wpl(text: str, *, autopilot: str = "ardupilot") -> tuple[tuple[MissionItem, ...], Home | None]:
    """Items and home of a WPL file, renumbered from 0, global frames as ``_INT``: ``ardupilot``
    files have line 0 as home (dropped from the items); ``px4`` files have none (home is None)."""
    _check_autopilot(autopilot)
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines or not lines[0].startswith("QGC WPL"):
        raise PlanError("not a QGC WPL file (first line must be 'QGC WPL 110')")
    rows = []
    for n, ln in enumerate(lines[1:], start=2):
        cols = ln.split("\t") if "\t" in ln else ln.split()
        if len(cols) != 12:
            raise PlanError(f"line {n}: expected 12 fields, got {len(cols)}")
        rows.append((n, cols))
    if not rows and autopilot == "ardupilot":
        raise PlanError("WPL file has no home line")
    line_no = 1
    try:
        home: Home | None = None
        if autopilot == "ardupilot":
            line_no, h = rows[0]
            home = Home(float(h[8]), float(h[9]), float(h[10]))
            rows = rows[1:]
        items = []
        for seq, row in enumerate(rows):
            line_no, c = row
            frame = canonical_frame(int(c[2]))
            glob = _is_global(frame)
            items.append(MissionItem(seq=seq, command=int(c[3]), frame=frame, param1=float(c[4]),
                                     param2=float(c[5]), param3=float(c[6]), param4=float(c[7]),
                                     x=_coord(c[8], glob), y=_coord(c[9], glob), z=float(c[10]),
                                     autocontinue=int(c[11])))
    except ValueError as exc:
        raise PlanError(f"line {line_no}: {exc}") from exc
    return tuple(items), home
