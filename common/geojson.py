"""GeoJSON out: the scenario, plan lines, flown tracks, coverage gaps and photos, for GIS (QGIS).

One writer for every GeoJSON the project produces (``comap-gcs export --format geojson``,
``comap-sim run --geojson`` / ``--gaps-geojson``). Everything is an RFC 7946 FeatureCollection:
WGS84 positions ``[lon, lat]`` or ``[lon, lat, alt]`` (alt in metres, as ``origin.alt``: above the
ellipsoid), no ``crs`` member, linear rings closed, exteriors counter-clockwise and holes clockwise
(the right-hand rule), 8 decimals of a degree (~1 mm). Each feature has a ``kind`` property:

- ``region``, ``area``, ``no_fly``, ``obstacle``, ``home``: the scenario, with the properties
  :mod:`common.geo` reads back (an exported file imports as the scenario it shows);
- ``line``: a plan line (``vehicle``, ``line_kind`` navigation | mapping | maneuver, ``task``,
  ``index``, ``length_m``), its sampled path as a ``LineString`` ``[lon, lat, alt]``;
- ``track``: a flown stretch of one vehicle at one activity (``vehicle``, ``activity``, ``task``,
  ``t_start_s``, ``t_end_s``);
- ``gap``: unmapped ground of an area (``area``, ``reason``, ``area_m2``), the run report's gaps;
- ``photo``: a camera trigger position (``vehicle``, ``t_s``, ``area`` when known), when the report
  has them.

Pure: the functions build dicts; callers write them (``common.fileio``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import LineString

from common.frames import enu_to_geodetic
from common.plan import Plan
from common.types import Origin, Scenario

__all__ = [
    "LONLAT_DECIMALS",
    "TRACK_TOLERANCE_M",
    "feature",
    "feature_collection",
    "gap_features",
    "line_geometry",
    "mission_geojson",
    "photo_features",
    "plan_features",
    "point_geometry",
    "polygon_geometry",
    "report_photos",
    "scenario_features",
    "track_features",
]

LONLAT_DECIMALS = 8
"""Decimals of a degree written (1e-8 deg is ~1 mm)."""
ALT_DECIMALS = 2
TRACK_TOLERANCE_M = 0.5
"""Flown tracks are simplified (Douglas-Peucker, in ENU) to this tolerance before they are written."""

FloatArray = NDArray[np.float64]


def _lonlat(points_m: Any, origin: Origin) -> list[list[float]]:
    """ENU points ``(n, 3)`` -> ``[[lon, lat, alt], ...]``; ground points ``(n, 2)`` -> ``[[lon, lat], ...]``
    of the point at the origin's altitude under ``(x, y)`` (the tangent plane rises above the Earth away
    from the origin: ~4 m at 7 km), the inverse of how :mod:`common.geoinput` reads lon/lat."""
    a = np.atleast_2d(np.asarray(points_m, dtype=float))
    with_z = a.shape[1] > 2
    if with_z:
        lat, lon, alt = enu_to_geodetic(a[:, 0], a[:, 1], a[:, 2], origin)
    else:
        _, _, rise = enu_to_geodetic(a[:, 0], a[:, 1], 0.0, origin)
        lat, lon, alt = enu_to_geodetic(a[:, 0], a[:, 1], origin.alt_m - rise, origin)
    lon, lat = np.round(lon, LONLAT_DECIMALS), np.round(lat, LONLAT_DECIMALS)
    alt = np.round(alt, ALT_DECIMALS)
    if with_z:
        return [[float(u), float(v), float(h)] for u, v, h in zip(lon, lat, alt, strict=True)]
    return [[float(u), float(v)] for u, v in zip(lon, lat, strict=True)]


def _signed_area(ring: Sequence[Sequence[float]]) -> float:
    a = np.asarray(ring, dtype=float)[:, :2]
    x, y = a[:, 0], a[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _closed_ring(ring_xy: Sequence[Sequence[float]], origin: Origin, ccw: bool) -> list[list[float]]:
    ring = _lonlat([p[:2] for p in ring_xy], origin)
    if len(ring) > 1 and ring[0] == ring[-1]:
        ring.pop()
    if (_signed_area(ring) > 0.0) != ccw:  # the right-hand rule, in lon/lat as RFC 7946 says
        ring = [ring[0], *reversed(ring[1:])]
    ring.append(list(ring[0]))
    return ring


def polygon_geometry(exterior_m: Sequence[Sequence[float]], holes_m: Iterable[Sequence[Sequence[float]]],
                     origin: Origin) -> dict[str, Any]:
    """An ENU polygon (open or closed rings, any winding) as a GeoJSON Polygon: rings closed, the
    exterior counter-clockwise, holes clockwise."""
    rings = [_closed_ring(exterior_m, origin, True), *(_closed_ring(h, origin, False) for h in holes_m)]
    return {"type": "Polygon", "coordinates": rings}


def line_geometry(points_m: Any, origin: Origin) -> dict[str, Any]:
    """ENU points ``(n, 2|3)`` as a GeoJSON LineString (``[lon, lat, alt]`` with z)."""
    pts = np.asarray(points_m, dtype=float)
    return {"type": "LineString", "coordinates": _lonlat(pts, origin)}


def point_geometry(point_m: Sequence[float], origin: Origin) -> dict[str, Any]:
    """An ENU point ``(x, y)`` or ``(x, y, z)`` as a GeoJSON Point."""
    return {"type": "Point", "coordinates": _lonlat([list(point_m)], origin)[0]}


def feature(geometry: Mapping[str, Any], properties: Mapping[str, Any], ident: str | None = None
            ) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "Feature"}
    if ident is not None:
        out["id"] = ident
    out["geometry"] = dict(geometry)
    out["properties"] = dict(properties)
    return out


def feature_collection(features: Iterable[Mapping[str, Any]], name: str = "") -> dict[str, Any]:
    """An RFC 7946 FeatureCollection (``name`` is the layer name QGIS shows)."""
    out: dict[str, Any] = {"type": "FeatureCollection"}
    if name:
        out["name"] = name
    out["features"] = list(features)
    return out


def _r(x: float, nd: int = 3) -> float:
    return round(float(x), nd)


# ---- the scenario ----------------------------------------------------------------------------------
def scenario_features(s: Scenario) -> list[dict[str, Any]]:
    """The region, areas (holes kept), no-fly zones, known obstacles and homes, with the properties
    :mod:`common.geo` reads back."""
    o = s.origin
    w, h = s.region.width_m, s.region.height_m
    out = [feature(polygon_geometry([(0, 0), (w, 0), (w, h), (0, h)], (), o),
                   {"kind": "region", "name": s.name, "width_m": _r(w), "height_m": _r(h)}, "region")]
    for a in s.areas:
        out.append(feature(polygon_geometry(a.polygon_m, a.holes_m, o),
                           {"kind": "area", "id": a.id, "altitude": _r(a.altitude_m),
                            "sensors": sorted(a.sensors), "overlap": _r(a.overlap, 6)}, a.id))
    for z in s.no_fly:
        out.append(feature(polygon_geometry(z.polygon_m, z.holes_m, o), {"kind": "no_fly", "id": z.id}, z.id))
    for k in s.known_obstacles:
        props: dict[str, Any] = {"kind": "obstacle", "id": k.id, "radius": _r(k.radius_m)}
        if k.height_m is not None:
            props["height"] = _r(k.height_m)
        out.append(feature(point_geometry(k.center_m[:2], o), props, k.id))
    for v in s.vehicles:
        out.append(feature(point_geometry(v.start_m[:2], o),
                           {"kind": "home", "vehicles": [v.id], "altitude": _r(v.start_m[2]),
                            "heading": _r(float(np.degrees(v.start_heading_rad)), 6)}, f"home-{v.id}"))
    return out


# ---- the plan ------------------------------------------------------------------------------------------
def plan_features(plan: Plan, origin: Origin) -> list[dict[str, Any]]:
    """One LineString per plan line (its sampled path, ``[lon, lat, alt]``)."""
    out = []
    for vid, vp in plan.vehicles.items():
        for i, ln in enumerate(vp.lines):
            kind = vp.accounting_kind(i)
            out.append(feature(line_geometry(ln.points(), origin),
                               {"kind": "line", "vehicle": vid, "line_kind": kind, "task": ln.task,
                                "index": i, "length_m": _r(ln.length_m, 1)}, f"{vid}-{i}"))
    return out


# ---- flown tracks ------------------------------------------------------------------------------------
def _runs(codes: NDArray[Any]) -> list[tuple[int, int]]:
    """``[start, end)`` index runs of equal values."""
    if len(codes) == 0:
        return []
    cut = np.flatnonzero(codes[1:] != codes[:-1]) + 1
    edges = [0, *cut.tolist(), len(codes)]
    return list(zip(edges[:-1], edges[1:], strict=True))


def track_features(vehicle_ids: Sequence[str], t_s: FloatArray, pos_m: FloatArray, activity: NDArray[Any],
                   activity_names: Sequence[str], origin: Origin, *, task: NDArray[Any] | None = None,
                   task_names: Sequence[str] = (), skip: Sequence[str] = ("home", "waiting"),
                   tolerance_m: float = TRACK_TOLERANCE_M) -> list[dict[str, Any]]:
    """The flown track of each vehicle (``pos_m`` ``(T, n, 3)`` at times ``t_s``) cut where the activity
    (or the task) changes, each stretch one LineString simplified to ``tolerance_m``; stretches of the
    ``skip`` activities (on the ground) are left out."""
    out: list[dict[str, Any]] = []
    key = activity.astype(np.int64)
    if task is not None:
        key = key * 65536 + task.astype(np.int64)
    for j, vid in enumerate(vehicle_ids):
        for k0, k1 in _runs(key[:, j]):
            name = activity_names[int(activity[k0, j])] if 0 <= int(activity[k0, j]) < len(activity_names) \
                else str(int(activity[k0, j]))
            if name in skip:
                continue
            k1e = min(k1 + 1, len(t_s))  # join the next stretch's first point: no breaks between them
            pts = pos_m[k0:k1e, j, :]
            if len(pts) < 2:
                continue
            simple = shapely.simplify(LineString(pts), tolerance_m, preserve_topology=False)
            coords = np.asarray(simple.coords) if not simple.is_empty else pts[[0, -1]]
            props: dict[str, Any] = {"kind": "track", "vehicle": vid, "activity": name,
                                     "t_start_s": _r(t_s[k0], 2), "t_end_s": _r(t_s[k1e - 1], 2)}
            if task is not None:
                ti = int(task[k0, j])
                props["task"] = task_names[ti] if 0 <= ti < len(task_names) else None
            out.append(feature(line_geometry(coords, origin), props, f"{vid}-track{len(out)}"))
    return out


# ---- the report's gaps and photos -----------------------------------------------------------------------
def gap_features(areas: Mapping[str, Mapping[str, Any]], origin: Origin) -> list[dict[str, Any]]:
    """One Polygon per gap of the report's ``areas[id]["gaps"]`` (``area``, ``reason``, ``area_m2``)."""
    out = []
    for area_id, entry in areas.items():
        for k, gap in enumerate(entry.get("gaps") or []):
            out.append(feature(polygon_geometry(gap["polygon"], gap.get("holes") or [], origin),
                               {"kind": "gap", "area": area_id, "reason": gap["reason"],
                                "area_m2": gap["area_m2"]}, f"{area_id}-gap{k}"))
    return out


def _photo(entry: Any, vehicle: str | None) -> tuple[list[float], dict[str, Any]] | None:
    if isinstance(entry, Mapping):
        pos = entry.get("position", entry.get("position_m", entry.get("xyz")))
        props = {k: v for k, v in entry.items() if k not in ("position", "position_m", "xyz")
                 and isinstance(v, str | int | float | bool | type(None))}
    else:
        pos, props = entry, {}
    if not isinstance(pos, list | tuple) or len(pos) not in (2, 3):
        return None
    if vehicle is not None:
        props.setdefault("vehicle", vehicle)
    return [float(c) for c in pos], props


def report_photos(report: Mapping[str, Any]) -> list[tuple[list[float], dict[str, Any]]]:
    """The camera triggers a report holds: a top-level ``photos`` list and each ``vehicles[id]["photos"]``;
    an entry is ``[x, y, z]`` or a mapping with ``position`` (and any scalar fields: ``t_s``, ``area``)."""
    out = []
    for entry in report.get("photos") or []:
        got = _photo(entry, None)
        if got is not None:
            out.append(got)
    vehicles = report.get("vehicles")
    if isinstance(vehicles, Mapping):
        for vid, v in vehicles.items():
            for entry in (v.get("photos") or []) if isinstance(v, Mapping) else []:
                got = _photo(entry, str(vid))
                if got is not None:
                    out.append(got)
    return out


def photo_features(photos: Iterable[tuple[Sequence[float], Mapping[str, Any]]], origin: Origin
                   ) -> list[dict[str, Any]]:
    """One Point per photo (``[lon, lat, alt]`` when the position has z)."""
    return [feature(point_geometry(pos, origin), {"kind": "photo", **props}, f"photo{k}")
            for k, (pos, props) in enumerate(photos)]


def mission_geojson(scenario: Scenario, *, plan: Plan | None = None, report: Mapping[str, Any] | None = None,
                    tracks: Sequence[dict[str, Any]] = (), name: str = "") -> dict[str, Any]:
    """One FeatureCollection of a mission: the scenario, then the plan's lines, the flown ``tracks``
    (:func:`track_features`), the report's gaps and its photos, whichever are given."""
    o = scenario.origin
    feats = scenario_features(scenario)
    if plan is not None:
        feats += plan_features(plan, o)
    feats += list(tracks)
    if report is not None:
        areas = report.get("areas")
        if isinstance(areas, Mapping):
            feats += gap_features(areas, o)
        feats += photo_features(report_photos(report), o)
    return feature_collection(feats, name or scenario.name)
