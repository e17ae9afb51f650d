"""A strict RFC 7946 checker for the GeoJSON the project writes (tests only).

Checks what the RFC requires of a FeatureCollection and what QGIS relies on: members and types,
positions of 2 or 3 finite numbers with lon in [-180, 180] and lat in [-90, 90], linear rings closed
with >= 4 positions, exteriors counter-clockwise and holes clockwise (section 3.1.6, the right-hand
rule), no ``crs`` member (section 4), and every geometry valid for a GIS library (shapely ``shape``).
"""

from __future__ import annotations

import math
from typing import Any

import shapely
from shapely.geometry import shape
from shapely.geometry.base import BaseGeometry

GEOMETRY_TYPES = ("Point", "MultiPoint", "LineString", "MultiLineString", "Polygon", "MultiPolygon",
                  "GeometryCollection")


class RFC7946Error(AssertionError):
    pass


def _check(cond: bool, where: str, why: str) -> None:
    if not cond:
        raise RFC7946Error(f"{where}: {why}")


def _position(p: Any, where: str) -> None:
    _check(isinstance(p, list) and len(p) in (2, 3), where, f"a position is 2 or 3 numbers, got {p!r}")
    _check(all(isinstance(c, int | float) and not isinstance(c, bool) and math.isfinite(c) for c in p), where,
           f"not finite numbers: {p!r}")
    _check(-180.0 <= p[0] <= 180.0, where, f"longitude out of range: {p[0]}")
    _check(-90.0 <= p[1] <= 90.0, where, f"latitude out of range: {p[1]}")


def _ring(r: Any, where: str, exterior: bool) -> None:
    _check(isinstance(r, list) and len(r) >= 4, where, "a linear ring has >= 4 positions")
    for k, p in enumerate(r):
        _position(p, f"{where}[{k}]")
    _check(r[0] == r[-1], where, "a linear ring is closed (first position == last)")
    ccw = shapely.LinearRing([p[:2] for p in r]).is_ccw
    _check(ccw == exterior, where, "exterior rings are counter-clockwise, holes clockwise (right-hand rule)")


def _geometry(g: Any, where: str) -> None:
    _check(isinstance(g, dict) and g.get("type") in GEOMETRY_TYPES, where, f"not a geometry: {g!r:.80}")
    t, c = g["type"], g.get("coordinates")
    if t == "GeometryCollection":
        for k, sub in enumerate(g["geometries"]):
            _geometry(sub, f"{where}.geometries[{k}]")
        return
    _check(isinstance(c, list), where, "coordinates is an array")
    if t == "Point":
        _position(c, f"{where}.coordinates")
    elif t in ("MultiPoint", "LineString"):
        _check(t == "MultiPoint" or len(c) >= 2, where, "a LineString has >= 2 positions")
        for k, p in enumerate(c):
            _position(p, f"{where}.coordinates[{k}]")
    elif t == "MultiLineString":
        for k, line in enumerate(c):
            _geometry({"type": "LineString", "coordinates": line}, f"{where}.coordinates[{k}]")
    elif t == "Polygon":
        _check(len(c) >= 1, where, "a polygon has an exterior ring")
        for k, r in enumerate(c):
            _ring(r, f"{where}.coordinates[{k}]", k == 0)
    elif t == "MultiPolygon":
        for k, poly in enumerate(c):
            _geometry({"type": "Polygon", "coordinates": poly}, f"{where}.coordinates[{k}]")


def check_feature_collection(doc: Any) -> list[BaseGeometry]:
    """Raise :class:`RFC7946Error` naming the first violation; return each feature's shapely geometry."""
    _check(isinstance(doc, dict) and doc.get("type") == "FeatureCollection", "root",
           "not a FeatureCollection")
    _check("crs" not in doc, "root", "RFC 7946 has no crs member")
    _check(isinstance(doc.get("features"), list), "root", "features is an array")
    out = []
    for i, f in enumerate(doc["features"]):
        where = f"features[{i}]"
        _check(isinstance(f, dict) and f.get("type") == "Feature", where, "not a Feature")
        _check("crs" not in f, where, "RFC 7946 has no crs member")
        _check(isinstance(f.get("properties"), dict) or f.get("properties") is None, where,
               "properties is an object or null")
        if "id" in f:
            _check(isinstance(f["id"], str | int | float) and not isinstance(f["id"], bool), where,
                   "id is a string or a number")
        _geometry(f.get("geometry"), f"{where}.geometry")
        geom = shape(f["geometry"])
        _check(geom.is_valid, where, f"invalid geometry: {shapely.is_valid_reason(geom)}")
        out.append(geom)
    return out
