"""Geographic input: GeoJSON (RFC 7946) and KML / KMZ features in WGS84 lon/lat.

An operator's fields, no-fly zones and known obstacles come from QGIS, QGroundControl or Google
Earth. :func:`read_geo_file` (or :func:`parse_geojson` / :func:`parse_kml` on text) turns such a file
into :class:`GeoFeature` values: a kind (:data:`GEO_KINDS`), polygons as ``(exterior, *holes)`` rings
of ``(lon, lat)`` (open: the closing vertex is dropped; holes are kept), or a point, and the feature's
properties. :mod:`common.geoinput` places them in a scenario's local ENU frame.

The kind of a feature is its ``kind`` property (GeoJSON ``properties``, KML ``ExtendedData``), else
(KML) the name of the nearest enclosing ``Folder`` when that names a kind (``No-fly zones``,
``Obstacles``), else ``area`` for a polygon. Features of the kinds this project writes
(:data:`OUTPUT_KINDS`: plan lines, tracks, gaps, photos) are skipped, so an exported file reads back
as the scenario it shows.

Every fault names the file, the feature (``features[3]``, ``Placemark[2]``) and the field
(``properties.altitude``, ``geometry.coordinates[0][4]``). Reading the named file is the only I/O.
"""

from __future__ import annotations

import io
import math
import re
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common.errors import Fault
from common.inputs import load_json, read_bounded
from common.limits import MAX_SCENARIO_BYTES

__all__ = [
    "GEO_KINDS",
    "MAX_GEO_FEATURES",
    "OUTPUT_KINDS",
    "GeoFeature",
    "LonLat",
    "LonLatPolygon",
    "geo_format_of",
    "normalise_kind",
    "parse_geojson",
    "parse_kml",
    "read_geo_file",
]

LonLat = tuple[float, float]
LonLatRing = tuple[LonLat, ...]
LonLatPolygon = tuple[LonLatRing, ...]  # exterior, then holes

GEO_KINDS = ("area", "region", "no_fly", "obstacle", "home")
"""What an input feature may be: an area to map, the mission region, a no-fly zone, a known obstacle,
a launch site (home) of vehicles."""
OUTPUT_KINDS = ("line", "track", "gap", "photo")
"""Kinds :mod:`common.geojson` writes for results; an input file may hold them, they are skipped."""
MAX_GEO_FEATURES = 5000
"""At most this many features (Placemarks) in one file."""
MAX_RING_VERTICES = 10_000
"""At most this many positions in one ring (the scenario's own per-polygon limit applies after)."""

_ALIASES = {
    "area": "area", "areas": "area", "field": "area", "fields": "area",
    "region": "region", "regions": "region", "boundary": "region",
    "no_fly": "no_fly", "no_flys": "no_fly", "no_fly_zone": "no_fly", "no_fly_zones": "no_fly",
    "nofly": "no_fly", "nfz": "no_fly",
    "obstacle": "obstacle", "obstacles": "obstacle", "known_obstacle": "obstacle",
    "known_obstacles": "obstacle",
    "home": "home", "homes": "home", "launch": "home",
    **{k: k for k in OUTPUT_KINDS},
    "plan_line": "line", "lines": "line", "tracks": "track", "gaps": "gap", "photos": "photo",
}
_CRS84 = ("urn:ogc:def:crs:ogc:1.3:crs84", "urn:ogc:def:crs:epsg::4326", "epsg:4326", "crs84")
_GEOJSON_SUFFIXES = (".geojson", ".json")
_KML_SUFFIXES = (".kml",)
_KMZ_SUFFIXES = (".kmz",)


def normalise_kind(text: str) -> str | None:
    """``"No-fly zones"`` -> ``"no_fly"``; None if it names no kind."""
    key = re.sub(r"[\s\-]+", "_", text.strip().lower())
    return _ALIASES.get(key)


@dataclass(frozen=True)
class GeoFeature:
    """One input feature in WGS84: polygons ``(exterior, *holes)`` of open ``(lon, lat)`` rings, or a
    point; ``where`` names it in its file (``features[3]``, ``Placemark[2]``)."""

    source: str
    where: str
    kind: str
    polygons: tuple[LonLatPolygon, ...] = ()
    point: LonLat | None = None
    properties: Mapping[str, Any] = field(default_factory=dict)
    name: str | None = None

    def path(self, field_name: str = "") -> str:
        """A fault path: ``fields.geojson: features[3].properties.altitude``."""
        return f"{self.source}: {self.where}" + (f".{field_name}" if field_name else "")


class _Faults:
    def __init__(self, source: str) -> None:
        self.source = source
        self.items: list[Fault] = []

    def add(self, where: str, message: str) -> None:
        self.items.append(Fault(f"{self.source}: {where}" if where else self.source, message))


def _num_text(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


# ---- GeoJSON ---------------------------------------------------------------------------------------
def _position(value: Any, where: str, f: _Faults) -> LonLat | None:
    if not isinstance(value, list) or not 2 <= len(value) <= 4:
        f.add(where, f"must be a position [lon, lat] or [lon, lat, alt], got {_num_text(value)}")
        return None
    for k, c in enumerate(value):
        if isinstance(c, bool) or not isinstance(c, int | float) or not math.isfinite(float(c)):
            f.add(f"{where}[{k}]", f"must be a finite number, got {_num_text(c)}")
            return None
    lon, lat = float(value[0]), float(value[1])
    if not -180.0 <= lon <= 180.0:
        f.add(f"{where}[0]", f"longitude must be in [-180, 180], got {lon:g}"
                             + (" (are the coordinates projected? RFC 7946 GeoJSON is lon/lat in degrees)"
                                if abs(lon) > 360 else ""))
        return None
    if not -90.0 <= lat <= 90.0:
        hint = " (is the order [lat, lon]? RFC 7946 is [lon, lat])" if abs(lon) <= 90 else ""
        f.add(f"{where}[1]", f"latitude must be in [-90, 90], got {lat:g}{hint}")
        return None
    return (lon, lat)


def _ring(value: Any, where: str, f: _Faults) -> LonLatRing | None:
    if not isinstance(value, list) or len(value) < 3:
        got = f"{len(value)} positions" if isinstance(value, list) else type(value).__name__
        f.add(where, f"must be a linear ring of at least 4 positions (closed), got {got}")
        return None
    if len(value) > MAX_RING_VERTICES:
        f.add(where, f"has {len(value)} positions, more than the limit of {MAX_RING_VERTICES}")
        return None
    pts = [_position(p, f"{where}[{k}]", f) for k, p in enumerate(value)]
    if any(p is None for p in pts):
        return None
    ring = [p for p in pts if p is not None]
    if len(ring) > 1 and ring[0] == ring[-1]:
        ring.pop()  # closed, as RFC 7946 wants; an open ring is read too
    if len(ring) < 3:
        f.add(where, f"must have at least 3 distinct vertices, got {len(ring)}")
        return None
    return tuple(ring)


def _polygon(value: Any, where: str, f: _Faults) -> LonLatPolygon | None:
    if not isinstance(value, list) or not value:
        f.add(where, "must be a list of linear rings (the exterior first, then holes)")
        return None
    rings = [_ring(r, f"{where}[{k}]", f) for k, r in enumerate(value)]
    if any(r is None for r in rings):
        return None
    return tuple(r for r in rings if r is not None)


def _geojson_geometry(g: Any, where: str, f: _Faults) -> tuple[list[LonLatPolygon], list[LonLat], str] | None:
    """(polygons, points, type) of a geometry; None (fault added) if it is unusable."""
    if not isinstance(g, Mapping):
        f.add(where, "must be a geometry object (null geometries hold nothing to import)"
              if g is None else f"must be a geometry object, got {type(g).__name__}")
        return None
    gtype = g.get("type")
    coords = g.get("coordinates")
    cw = f"{where}.coordinates"
    if gtype == "Polygon":
        p = _polygon(coords, cw, f)
        return None if p is None else ([p], [], gtype)
    if gtype == "MultiPolygon":
        if not isinstance(coords, list) or not coords:
            f.add(cw, "must be a list of polygons")
            return None
        ps = [_polygon(c, f"{cw}[{k}]", f) for k, c in enumerate(coords)]
        return None if any(p is None for p in ps) else ([p for p in ps if p is not None], [], gtype)
    if gtype == "Point":
        pt = _position(coords, cw, f)
        return None if pt is None else ([], [pt], gtype)
    if gtype == "MultiPoint":
        if not isinstance(coords, list) or not coords:
            f.add(cw, "must be a list of positions")
            return None
        pts = [_position(c, f"{cw}[{k}]", f) for k, c in enumerate(coords)]
        return None if any(p is None for p in pts) else ([], [p for p in pts if p is not None], gtype)
    if gtype == "GeometryCollection":
        geoms = g.get("geometries")
        if not isinstance(geoms, list) or not geoms:
            f.add(f"{where}.geometries", "must be a non-empty list of geometries")
            return None
        polys: list[LonLatPolygon] = []
        points: list[LonLat] = []
        ok = True
        for k, sub in enumerate(geoms):
            got = _geojson_geometry(sub, f"{where}.geometries[{k}]", f)
            if got is None:
                ok = False
                continue
            polys += got[0]
            points += got[1]
        return (polys, points, gtype) if ok else None
    if gtype in ("LineString", "MultiLineString"):
        return ([], [], gtype)  # only output kinds may be lines; the caller says so otherwise
    f.add(f"{where}.type", f"must be Polygon, MultiPolygon, Point, MultiPoint or GeometryCollection, got "
                           f"{_num_text(gtype)}")
    return None


def _kind_of(props: Mapping[str, Any], where: str, f: _Faults, default: str | None) -> str | None:
    raw = props.get("kind")
    if raw is None:
        return default
    kind = normalise_kind(raw) if isinstance(raw, str) else None
    if kind is None:
        f.add(f"{where}.kind", f"must be one of {', '.join(GEO_KINDS)}, got {_num_text(raw)}")
    return kind


def _feature(kind: str | None, polys: Sequence[LonLatPolygon], points: Sequence[LonLat], gtype: str,
             props: Mapping[str, Any], source: str, where: str, geometry_where: str, f: _Faults,
             name: str | None) -> list[GeoFeature]:
    if kind is None:
        if polys:
            kind = "area"
        elif gtype in ("LineString", "MultiLineString"):
            f.add(f"{geometry_where}.type", f"a {gtype} is not an area: close it into a Polygon")
            return []
        else:
            f.add(f"{where}.properties.kind" if "Placemark" not in where else f"{where}.kind",
                  f"a {gtype} needs a kind: obstacle (with a radius) or home")
            return []
    an = "an" if kind[0] in "aeiou" else "a"
    if kind in OUTPUT_KINDS:
        return []
    if gtype in ("LineString", "MultiLineString"):
        f.add(f"{geometry_where}.type", f"{an} {kind} must be a Polygon or MultiPolygon, got {gtype} (close "
                                        "the line into a polygon)")
        return []
    if kind in ("area", "region", "no_fly") and (points or not polys):
        f.add(f"{geometry_where}.type", f"{an} {kind} must be a Polygon or MultiPolygon, got {gtype}")
        return []
    if kind == "home" and (polys or len(points) != 1):
        f.add(f"{geometry_where}.type", f"a home must be one Point, got {gtype}")
        return []
    if kind == "obstacle" and polys and points:
        f.add(f"{geometry_where}.type", "an obstacle is a Point (with a radius) or polygons, not both")
        return []
    if kind == "region" and len(polys) != 1:
        f.add(f"{geometry_where}.type", f"a region must be one polygon, got {len(polys)}")
        return []
    if points:
        return [GeoFeature(source, f"{where}" if len(points) == 1 else f"{where}[{k}]", kind, (), p,
                           props, name) for k, p in enumerate(points)]
    return [GeoFeature(source, where, kind, tuple(polys), None, props, name)]


def parse_geojson(text: str, source: str = "<geojson>") -> tuple[list[GeoFeature], list[Fault]]:
    """The features of GeoJSON text (a FeatureCollection, a Feature or a bare geometry) and the faults
    found (each naming ``source``, the feature and the field)."""
    f = _Faults(source)
    data, problems = load_json(text, source)
    if data is None:
        return [], [Fault("", p) for p in problems]
    if not isinstance(data, Mapping):
        f.add("", "must be a GeoJSON object (FeatureCollection, Feature or geometry), got "
                  f"{type(data).__name__}")
        return [], f.items
    crs = data.get("crs")
    if crs is not None:
        name = crs.get("properties", {}).get("name") if isinstance(crs, Mapping) else None
        if not isinstance(name, str) or name.strip().lower() not in _CRS84:
            f.add("crs", f"only WGS84 lon/lat is read (RFC 7946), got {_num_text(name or crs)}; re-export "
                         "the layer as EPSG:4326")
            return [], f.items
    gtype = data.get("type")
    if gtype == "FeatureCollection":
        raw = data.get("features")
        if not isinstance(raw, list):
            f.add("features", "must be a list of features")
            return [], f.items
        items = list(enumerate(raw))
    elif gtype == "Feature":
        items = [(0, data)]
    else:
        items = [(0, {"type": "Feature", "geometry": data, "properties": {}})]
    if len(items) > MAX_GEO_FEATURES:
        f.add("features", f"has {len(items)} features, more than the limit of {MAX_GEO_FEATURES}")
        return [], f.items
    out: list[GeoFeature] = []
    for i, feat in items:
        where = f"features[{i}]" if gtype == "FeatureCollection" else ("feature" if gtype == "Feature"
                                                                        else "geometry")
        if not isinstance(feat, Mapping) or feat.get("type") != "Feature":
            f.add(where, "must be a Feature object ({\"type\": \"Feature\", \"geometry\": ..., ...})")
            continue
        props = feat.get("properties")
        if props is None:
            props = {}
        if not isinstance(props, Mapping):
            f.add(f"{where}.properties", f"must be an object or null, got {type(props).__name__}")
            continue
        props = dict(props)
        kind = _kind_of(props, f"{where}.properties", f, None)
        if "kind" in props and kind is None:
            continue
        if kind in OUTPUT_KINDS:
            continue
        gw = f"{where}.geometry" if gtype in ("FeatureCollection", "Feature") else "geometry"
        got = _geojson_geometry(feat.get("geometry"), gw, f)
        if got is None:
            continue
        name = props.get("id", props.get("name", feat.get("id")))
        out += _feature(kind, got[0], got[1], got[2], props, source, where, gw, f,
                        None if name is None else str(name))
    return out, f.items


# ---- KML -------------------------------------------------------------------------------------------
def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1] if isinstance(tag, str) else ""


def _child(el: ET.Element, name: str) -> ET.Element | None:
    for c in el:
        if _local(c.tag) == name:
            return c
    return None


def _children(el: ET.Element, name: str) -> list[ET.Element]:
    return [c for c in el if _local(c.tag) == name]


def _kml_coords(el: ET.Element | None, where: str, f: _Faults) -> LonLatRing | None:
    node = None if el is None else _child(el, "coordinates")
    if node is None:
        f.add(where, "has no <coordinates>")
        return None
    tuples = (node.text or "").split()
    if len(tuples) > MAX_RING_VERTICES:
        f.add(f"{where}.coordinates",
              f"has {len(tuples)} positions, more than the limit of {MAX_RING_VERTICES}")
        return None
    pts: list[LonLat] = []
    for k, t in enumerate(tuples):
        parts = t.split(",")
        try:
            nums = [float(p) for p in parts]
        except ValueError:
            nums = []
        if not 2 <= len(nums) <= 3 or not all(math.isfinite(n) for n in nums):
            f.add(f"{where}.coordinates[{k}]", f"must be lon,lat[,alt] numbers, got {_num_text(t)}")
            return None
        p = _position(nums, f"{where}.coordinates[{k}]", f)
        if p is None:
            return None
        pts.append(p)
    return tuple(pts)


def _kml_ring(el: ET.Element | None, where: str, f: _Faults) -> LonLatRing | None:
    ring_el = None if el is None else _child(el, "LinearRing")
    if ring_el is None:
        f.add(where, "has no <LinearRing>")
        return None
    pts = _kml_coords(ring_el, f"{where}.LinearRing", f)
    if pts is None:
        return None
    ring = list(pts)
    if len(ring) > 1 and ring[0] == ring[-1]:
        ring.pop()
    if len(ring) < 3:
        f.add(f"{where}.LinearRing.coordinates", f"must have at least 3 distinct vertices, got {len(ring)}")
        return None
    return tuple(ring)


def _kml_geometry(el: ET.Element, where: str, f: _Faults, polys: list[LonLatPolygon], points: list[LonLat],
                  types: list[str]) -> bool:
    tag = _local(el.tag)
    if tag == "Polygon":
        outer = _kml_ring(_child(el, "outerBoundaryIs"), f"{where}.Polygon.outerBoundaryIs", f)
        inner = [_kml_ring(b, f"{where}.Polygon.innerBoundaryIs[{k}]", f)
                 for k, b in enumerate(_children(el, "innerBoundaryIs"))]
        if outer is None or any(r is None for r in inner):
            return False
        polys.append((outer, *(r for r in inner if r is not None)))
        types.append("Polygon")
        return True
    if tag == "Point":
        pts = _kml_coords(el, f"{where}.Point", f)
        if pts is None:
            return False
        if len(pts) != 1:
            f.add(f"{where}.Point.coordinates", f"must be one position, got {len(pts)}")
            return False
        points.append(pts[0])
        types.append("Point")
        return True
    if tag == "MultiGeometry":
        ok = True
        for k, sub in enumerate(c for c in el if _local(c.tag) in _KML_GEOMETRIES):
            ok = _kml_geometry(sub, f"{where}.MultiGeometry[{k}]", f, polys, points, types) and ok
        return ok
    if tag in ("LineString", "LinearRing"):
        types.append("LineString")
        return True
    return True  # gx:Track, Model, ...: nothing to import


_KML_GEOMETRIES = ("Polygon", "Point", "MultiGeometry", "LineString", "LinearRing", "Model", "Track",
                   "MultiTrack")


def _extended(pm: ET.Element) -> dict[str, Any]:
    props: dict[str, Any] = {}
    ext = _child(pm, "ExtendedData")
    if ext is None:
        return props
    for el in ext.iter():
        tag = _local(el.tag)
        if tag == "Data" and el.get("name"):
            value = _child(el, "value")
            props[str(el.get("name"))] = (value.text or "").strip() if value is not None else ""
        elif tag == "SimpleData" and el.get("name"):
            props[str(el.get("name"))] = (el.text or "").strip()
    return props


def parse_kml(text: str, source: str = "<kml>") -> tuple[list[GeoFeature], list[Fault]]:
    """The features of KML text (every ``Placemark``, in document order) and the faults found."""
    f = _Faults(source)
    if re.search(r"<!\s*(DOCTYPE|ENTITY)", text[:100_000], re.IGNORECASE):
        f.add("", "a KML file with a DOCTYPE or ENTITY declaration is not read (they can expand without "
                  "bound); remove it")
        return [], f.items
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        line, col = exc.position
        f.add("", f"not valid XML at line {line}, column {col + 1}: {exc}")
        return [], f.items
    if _local(root.tag) != "kml":
        f.add("", f"is not KML: the root element is <{_local(root.tag)}>, not <kml>")
        return [], f.items
    out: list[GeoFeature] = []
    count = [0]

    def walk(el: ET.Element, folder_kind: str | None) -> None:
        for c in el:
            tag = _local(c.tag)
            if tag in ("Folder", "Document"):
                name_el = _child(c, "name")
                named = normalise_kind(name_el.text or "") if name_el is not None and name_el.text else None
                walk(c, named or folder_kind)
            elif tag == "Placemark":
                i = count[0]
                count[0] += 1
                if i >= MAX_GEO_FEATURES:
                    if i == MAX_GEO_FEATURES:
                        f.add("", f"has more than the limit of {MAX_GEO_FEATURES} Placemarks")
                    continue
                name_el = _child(c, "name")
                name = (name_el.text or "").strip() or None if name_el is not None else None
                where = f"Placemark[{i}]" + (f" ({name!r})" if name else "")
                props = _extended(c)
                kind = _kind_of(props, f"{where}.ExtendedData", f, folder_kind)
                if "kind" in props and kind is None:
                    continue
                if kind in OUTPUT_KINDS:
                    continue
                polys: list[LonLatPolygon] = []
                points: list[LonLat] = []
                types: list[str] = []
                geoms = [g for g in c if _local(g.tag) in _KML_GEOMETRIES]
                if not geoms:
                    f.add(where, "has no geometry (Polygon, MultiGeometry or Point)")
                    continue
                ok = all([_kml_geometry(g, where, f, polys, points, types) for g in geoms])
                if not ok:
                    continue
                gtype = "LineString" if "LineString" in types and not polys and not points else (
                    "MultiPolygon" if len(polys) > 1 else ("Polygon" if polys else "Point"))
                pid = props.get("id") or name
                out.extend(_feature(kind, polys, points, gtype, props, source, where, where, f, pid))

    walk(root, None)
    return out, f.items


# ---- files -----------------------------------------------------------------------------------------
def geo_format_of(path: str | Path) -> str | None:
    """``"geojson"``, ``"kml"``, ``"kmz"`` from a file name's suffix; None if it is none of them."""
    s = Path(path).suffix.lower()
    if s in _GEOJSON_SUFFIXES:
        return "geojson"
    if s in _KML_SUFFIXES:
        return "kml"
    if s in _KMZ_SUFFIXES:
        return "kmz"
    return None


def _kmz_text(raw: bytes, source: str) -> tuple[str | None, str]:
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as z:
            names = [n for n in z.namelist() if n.lower().endswith(".kml")]
            if not names:
                return None, f"{source}: a KMZ with no .kml file inside"
            name = "doc.kml" if "doc.kml" in names else names[0]
            info = z.getinfo(name)
            if info.file_size > MAX_SCENARIO_BYTES:
                return None, (f"{source}: {name} is {info.file_size} bytes, more than the limit of "
                              f"{MAX_SCENARIO_BYTES}")
            with z.open(name) as fh:
                data = fh.read(MAX_SCENARIO_BYTES + 1)
            if len(data) > MAX_SCENARIO_BYTES:
                return None, f"{source}: {name} is more than the limit of {MAX_SCENARIO_BYTES} bytes"
    except (zipfile.BadZipFile, OSError, RuntimeError, NotImplementedError) as exc:
        return None, f"{source}: not a valid KMZ (zip) file: {exc}"
    try:
        return data.decode("utf-8-sig"), ""
    except UnicodeDecodeError:
        return None, f"{source}: {name} is not UTF-8 text"


def read_geo_file(path: str | Path, *, source: str | None = None) -> tuple[list[GeoFeature], list[Fault]]:
    """Read a GeoJSON (``.geojson``, ``.json``), KML (``.kml``) or KMZ (``.kmz``) file: its features and
    the faults found, each naming ``source`` (default: the path as given)."""
    name = source or str(path)
    fmt = geo_format_of(path)
    if fmt is None:
        return [], [Fault("", f"{name}: not a GeoJSON or KML file: the name must end in .geojson, .json, "
                              ".kml or .kmz")]
    raw, why = read_bounded(path, MAX_SCENARIO_BYTES, "geographic input file")
    if raw is None:
        return [], [Fault("", why)]
    if fmt == "kmz":
        text, why = _kmz_text(raw, name)
        if text is None:
            return [], [Fault("", why)]
        return parse_kml(text, name)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return [], [Fault("", f"{name}: not a text file (not UTF-8)")]
    return parse_geojson(text, name) if fmt == "geojson" else parse_kml(text, name)
