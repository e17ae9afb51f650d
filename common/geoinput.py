"""Lon/lat in a scenario: geographic entries and referenced GeoJSON / KML files -> the ENU file format.

:func:`resolve_geography` runs before the scenario validator. It rewrites a scenario mapping that
uses any geographic form into the plain ENU form the validator has always read, so every scenario
without them is passed through untouched (same object, same result):

- ``areas[i]`` / ``no_fly[i]`` / ``known_obstacles[i]`` ``lonlat``: a ring ``[[lon, lat], ...]`` or, as
  a GeoJSON Polygon's coordinates, ``[exterior, hole, ...]`` -> ``polygon`` (+ ``holes``); a known
  obstacle's ``lonlat: [lon, lat]`` -> its ``center``;
- ``{from: FILE, ...}`` in ``areas``, ``no_fly`` or ``known_obstacles``: one entry per feature of that
  kind in the GeoJSON / KML file (relative to the scenario file), the entry's other keys the
  defaults of every feature's (``altitude``, ``sensors``, ``overlap``; ``radius``, ``height``);
  ``region: {from: FILE}`` or ``region: {lonlat: ring}``: the region feature's bounding box;
- ``vehicles[i].start_lonlat: [lon, lat, z, heading]`` -> ``start``; ``key_targets[i]`` /
  ``obstacles[i]`` ``lonlat: [lon, lat, z]`` -> ``position`` / ``center``.

Without ``origin`` (or with only ``origin.alt``) the local frame is chosen: the origin is the
south-west corner of the bounding box of all the input (in the frame's own ENU axes) less
:data:`GEO_REGION_MARGIN_M`, or of the region feature when one is given, so that every coordinate is
``>= 0``; without ``region`` it is that bounding box plus the margin on every side. ENU coordinates
cannot be mixed in then (they would be relative to an origin nobody chose). With ``origin`` given,
geographic and ENU entries mix freely.

Faults name the entry (``areas[2].lonlat[3]: ...``) or, for features of a file, the file, the feature
and the field (``fields.geojson: features[3].properties.altitude: ...``); faults the validator finds
later in an entry read from a file say which feature it came from (:class:`GeoResolution`).
"""

from __future__ import annotations

import difflib
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon

from common.errors import Fault
from common.frames import enu_to_geodetic, geodetic_to_enu
from common.geo import GeoFeature, read_geo_file
from common.types import Origin

__all__ = [
    "GEO_REGION_MARGIN_M",
    "apply_homes",
    "GeoResolution",
    "auto_origin",
    "feature_entries",
    "polygon_fault",
    "resolve_geography",
    "sanitise_id",
    "uses_geography",
]

GEO_REGION_MARGIN_M = 200.0
"""Room left round geographic input when the region is chosen for it (turns at an area's edge swing
out of it; starts must lie inside)."""
_ENU_DECIMALS = 4  # 0.1 mm: tidy files, and the scenario's 9-decimal writer round-trips them exactly
_ORIGIN_DECIMALS = 9  # degrees: ~0.1 mm
_SECTION_KIND = {"areas": "area", "no_fly": "no_fly", "known_obstacles": "obstacle"}
_DEFAULT_KEYS: dict[str, tuple[str, ...]] = {"areas": ("altitude", "sensors", "overlap"), "no_fly": (),
                                             "known_obstacles": ("radius", "height")}  # beside `from:`
_ID_BAD = re.compile(r"[^A-Za-z0-9_.-]+")


@dataclass
class GeoResolution:
    """The ENU scenario mapping (None if the geography could not be placed), the faults found, and
    for entries expanded from files: ``provenance[path] = "fields.geojson features[3]"`` and
    ``index_map[section][new_index] = index of the entry in the file as written``."""

    data: Any
    faults: list[Fault] = field(default_factory=list)
    provenance: dict[str, str] = field(default_factory=dict)
    index_map: dict[str, list[int]] = field(default_factory=dict)

    def annotate(self, faults: Sequence[Fault]) -> list[Fault]:
        """Faults of the ENU scenario with the feature each expanded entry came from."""
        out = []
        for fault in faults:
            note = next((src for path, src in self.provenance.items()
                         if fault.path == path or fault.path.startswith((path + ".", path + "["))), None)
            out.append(Fault(fault.path, f"{fault.message} (from {note})") if note else fault)
        return out

    def remap_lines(self, lines: Mapping[str, int]) -> dict[str, int]:
        """The YAML line map re-indexed for expanded sections (an expanded entry: its ``from`` line)."""
        out = {k: v for k, v in lines.items() if not any(k.startswith(s + "[") for s in self.index_map)}
        for section, olds in self.index_map.items():
            for new, old in enumerate(olds):
                prefix, target = f"{section}[{old}]", f"{section}[{new}]"
                if target in self.provenance:
                    if prefix in lines:
                        out[target] = lines[prefix]
                    continue
                for k, v in lines.items():
                    if k == prefix or k.startswith((prefix + ".", prefix + "[")):
                        out[target + k[len(prefix):]] = v
        return out


def sanitise_id(text: str) -> str:
    """A feature's name as a scenario id (``North field`` -> ``North_field``); empty if nothing is left."""
    s = _ID_BAD.sub("_", text.strip()).strip("_")
    return s.lstrip(".-")


def polygon_fault(exterior: Sequence[Sequence[float]], holes: Sequence[Sequence[Sequence[float]]] = ()
                  ) -> str | None:
    """Why ``(exterior, holes)`` (ENU metres) is not a simple polygon with holes inside it; None if it is."""
    try:
        outer = Polygon(exterior)
    except (ValueError, TypeError) as exc:  # pragma: no cover - callers pass >= 3 numeric vertices
        return f"is not a polygon: {exc}"
    if not outer.is_valid:
        return f"is not a simple polygon: {shapely.is_valid_reason(outer)}"
    for k, h in enumerate(holes):
        hole = Polygon(h)
        if not hole.is_valid:
            return f"hole {k} is not a simple polygon: {shapely.is_valid_reason(hole)}"
        if not outer.contains(hole):
            return f"hole {k} is not inside the exterior ring"
    poly = Polygon(exterior, list(holes))
    if not poly.is_valid:
        return f"its holes touch or overlap: {shapely.is_valid_reason(poly)}"
    return None


def uses_geography(data: Mapping[str, Any]) -> bool:
    """Does the scenario mapping use any geographic form (then :func:`resolve_geography` rewrites it)?"""
    for section in ("areas", "no_fly", "known_obstacles", "key_targets", "obstacles"):
        items = data.get(section)
        if isinstance(items, list) and any(isinstance(it, Mapping) and ("lonlat" in it or "from" in it)
                                           for it in items):
            return True
    vehicles = data.get("vehicles")
    if isinstance(vehicles, list) and any(isinstance(v, Mapping) and "start_lonlat" in v for v in vehicles):
        return True
    region = data.get("region")
    return isinstance(region, Mapping) and ("from" in region or "lonlat" in region)


# ---- numbers from properties (KML gives strings) ---------------------------------------------------
def _prop_number(value: Any) -> float | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, int | float):
        return float(value) if math.isfinite(float(value)) else None
    if isinstance(value, str):
        try:
            x = float(value.strip())
        except ValueError:
            return None
        return x if math.isfinite(x) else None
    return None


def _prop_tags(value: Any) -> list[str] | None:
    if isinstance(value, str):
        tags = [t for t in re.split(r"[\s,;]+", value.strip()) if t]
        return tags or None
    if isinstance(value, list) and all(isinstance(t, str) for t in value):
        return list(value)
    return None


# ---- one feature -> scenario entries (lon/lat still) ------------------------------------------------
_NUMERIC = {"area": ("altitude", "overlap"), "obstacle": ("radius", "height"), "no_fly": ()}


def feature_entries(feature: GeoFeature, defaults: Mapping[str, Any], faults: list[Fault],
                    used_ids: set[str]) -> list[dict[str, Any]]:
    """The scenario entries (``lonlat`` geometry) of one area / no-fly / obstacle feature: its
    properties (numbers may be strings, as KML gives them), else ``defaults``. A MultiPolygon gives one
    entry per part (ids ``NAME.1``, ``NAME.2``, ...)."""
    props = feature.properties
    base = sanitise_id(feature.name) if feature.name else ""
    if not base:
        stem = sanitise_id(Path(feature.source).stem) or "feature"
        base = f"{stem}-{feature.where.split('[', 1)[-1].split(']', 1)[0]}"
    entry: dict[str, Any] = {}
    ok = True
    for key in _NUMERIC[feature.kind]:
        if key in props and props[key] not in (None, ""):
            x = _prop_number(props[key])
            if x is None:
                faults.append(Fault(feature.path(f"properties.{key}"),
                                    f"must be a number, got {props[key]!r}"))
                ok = False
            else:
                entry[key] = x
        elif key in defaults:
            entry[key] = defaults[key]
    if feature.kind == "area":
        if "sensors" in props and props["sensors"] not in (None, ""):
            tags = _prop_tags(props["sensors"])
            if tags is None:
                faults.append(Fault(feature.path("properties.sensors"),
                                    f"must be sensor tags (a list, or a string 'rgb, lidar'), got "
                                    f"{props['sensors']!r}"))
                ok = False
            else:
                entry["sensors"] = tags
        elif "sensors" in defaults:
            entry["sensors"] = defaults["sensors"]
        for key, flag in (("altitude", "--altitude"), ("sensors", "--sensors")):
            if key not in entry and ok:
                faults.append(Fault(feature.path(f"properties.{key}"),
                                    f"missing: give it in the feature's properties, or as the default "
                                    f"(`{key}:` beside `from:` in a scenario, {flag} for scenario new)"))
                ok = False
    if feature.kind == "obstacle" and ok:
        if feature.point is not None and "radius" not in entry:
            faults.append(Fault(feature.path("properties.radius"),
                                "missing: an obstacle given as a point needs a radius (m)"))
            ok = False
        elif "height" not in entry:
            faults.append(Fault(feature.path("properties.height"),
                                "missing: a known obstacle needs its height above the ground (m), in the "
                                "feature's properties or as `height:` beside `from:`"))
            ok = False
        if feature.polygons:
            entry.pop("radius", None)  # a default for the point obstacles of the file
    if not ok:
        return []
    out = []
    if feature.point is not None:
        geoms: list[Any] = [list(feature.point)]
    else:
        geoms = [[[list(p) for p in ring] for ring in poly] for poly in feature.polygons]
    for k, g in enumerate(geoms):
        ident = base if len(geoms) == 1 else f"{base}.{k + 1}"
        n = 2
        while ident in used_ids:  # two features of one name: the later ones numbered
            ident = f"{base}-{n}" if len(geoms) == 1 else f"{base}.{k + 1}-{n}"
            n += 1
        used_ids.add(ident)
        out.append({"id": ident, "lonlat": g, **entry})
    return out


# ---- the frame ---------------------------------------------------------------------------------
def auto_origin(lonlat: np.ndarray, alt_m: float, margin_m: float) -> Origin:
    """The origin whose ENU frame puts the south-west corner of the points' bounding box (in that
    frame) at ``(margin_m, margin_m)``: every point has ``x, y >= margin_m``."""
    pts = np.asarray(lonlat, dtype=float).reshape(-1, 2)
    lon = pts[:, 0].copy()
    lon = lon[0] + (lon - lon[0] + 180.0) % 360.0 - 180.0  # unwrapped round the first point (antimeridian)
    lon0 = 0.5 * (lon.min() + lon.max())
    lat0 = 0.5 * (pts[:, 1].min() + pts[:, 1].max())
    origin = Origin(float(lat0), float((lon0 + 180.0) % 360.0 - 180.0), alt_m)
    for _ in range(8):
        x, y, _ = geodetic_to_enu(pts[:, 1], pts[:, 0], alt_m, origin)
        dx, dy = float(x.min()) - margin_m, float(y.min()) - margin_m
        lat1, lon1, _ = enu_to_geodetic(dx, dy, 0.0, origin)
        origin = Origin(round(float(lat1), _ORIGIN_DECIMALS), round(float(lon1), _ORIGIN_DECIMALS), alt_m)
        if abs(dx) < 1e-4 and abs(dy) < 1e-4:
            break
    return origin


def _enclosing_circle(ring: Sequence[Sequence[float]]) -> tuple[float, float, float]:
    """The smallest circle round a footprint: centre and radius (rounded up to 1 cm), metres."""
    poly = Polygon(ring)
    c = shapely.minimum_bounding_circle(poly)
    centre = c.centroid
    r = shapely.minimum_bounding_radius(poly)
    return (round(float(centre.x), _ENU_DECIMALS), round(float(centre.y), _ENU_DECIMALS),
            math.ceil(float(r) * 100.0) / 100.0)


def _xy(lonlat: Sequence[Sequence[float]], origin: Origin) -> list[list[float]]:
    a = np.asarray(lonlat, dtype=float).reshape(-1, 2)
    x, y, _ = geodetic_to_enu(a[:, 1], a[:, 0], origin.alt_m, origin)
    return [[round(float(u), _ENU_DECIMALS), round(float(v), _ENU_DECIMALS)]
            for u, v in zip(np.atleast_1d(x), np.atleast_1d(y), strict=True)]


# ---- the pass ----------------------------------------------------------------------------------
class _Pass:
    def __init__(self, data: Mapping[str, Any], base_dir: Path | None) -> None:
        self.data = data
        self.base = base_dir
        self.faults: list[Fault] = []
        self.files: dict[Path, list[GeoFeature] | None] = {}  # None: the file has faults (reported once)
        self.provenance: dict[str, str] = {}
        self.index_map: dict[str, list[int]] = {}

    def fault(self, path: str, message: str) -> None:
        self.faults.append(Fault(path, message))

    def features(self, value: Any, path: str) -> list[GeoFeature] | None:
        if not isinstance(value, str) or not value.strip():
            self.fault(path, "must be the name of a GeoJSON or KML file")
            return None
        p = Path(value)
        if not p.is_absolute() and self.base is not None:
            p = self.base / p
        if p not in self.files:
            feats, faults = read_geo_file(p, source=value)
            self.faults.extend(faults)
            self.files[p] = None if faults else feats
        return self.files[p]

    # -- expansion of {from: FILE} entries -------------------------------------------------------------
    def expand(self, section: str, items: list[Any]) -> list[Any]:
        kind = _SECTION_KIND[section]
        used = {str(it["id"]) for it in items if isinstance(it, Mapping) and isinstance(it.get("id"), str)}
        out: list[Any] = []
        olds: list[int] = []
        for i, item in enumerate(items):
            if not (isinstance(item, Mapping) and "from" in item):
                out.append(item)
                olds.append(i)
                continue
            path = f"{section}[{i}]"
            if "id" in item or "lonlat" in item or "polygon" in item:
                bad = next(k for k in ("id", "lonlat", "polygon") if k in item)
                self.fault(f"{path}.{bad}", "not with `from:`: every feature of the file is an entry (its "
                                            "id is the feature's name)")
                continue
            feats = self.features(item["from"], f"{path}.from")
            if feats is None:
                continue
            mine = [ft for ft in feats if ft.kind == kind]
            if not mine:
                kinds = sorted({ft.kind for ft in feats}) or ["none"]
                self.fault(f"{path}.from", f"{item['from']} has no {kind} features (it has: "
                                           f"{', '.join(kinds)}; a feature's kind is its `kind` property)")
                continue
            defaults = {k: v for k, v in item.items() if k != "from"}
            allowed = _DEFAULT_KEYS[section]
            unknown = [k for k in defaults if k not in allowed]
            if unknown:
                close = difflib.get_close_matches(str(unknown[0]), allowed, n=1, cutoff=0.6)
                rest = f"allowed beside `from:`: {', '.join(allowed)}" if allowed else "nothing else goes"
                hint = f"did you mean '{close[0]}'?" if close else rest
                self.fault(f"{path}.{unknown[0]}", f"unknown key; {hint}")
                continue
            for ft in mine:
                for entry in feature_entries(ft, defaults, self.faults, used):
                    self.provenance[f"{section}[{len(out)}]"] = f"{ft.source} {ft.where}"
                    out.append(entry)
                    olds.append(i)
        if any(isinstance(it, Mapping) and "from" in it for it in items):
            self.index_map[section] = olds
        return out

    def region_ring(self, region: Mapping[str, Any]) -> list[list[float]] | None:
        if "from" in region:
            feats = self.features(region["from"], "region.from")
            if feats is None:
                return None
            regions = [ft for ft in feats if ft.kind == "region"]
            if len(regions) != 1:
                self.fault("region.from", f"{region['from']} must hold exactly one region feature, it has "
                                          f"{len(regions)}")
                return None
            return [list(p) for p in regions[0].polygons[0][0]]
        ring = region.get("lonlat")
        rings = self._rings(ring, "region.lonlat")
        return None if rings is None else [list(p) for p in rings[0]]

    # -- lon/lat values ------------------------------------------------------------------------------------
    def _lonlat_point(self, value: Any, path: str, n: int) -> list[float] | None:
        if not isinstance(value, list) or len(value) != n or not all(
                isinstance(c, int | float) and not isinstance(c, bool) and math.isfinite(c) for c in value):
            what = {2: "[lon, lat]", 3: "[lon, lat, z]", 4: "[lon, lat, z, heading_deg]"}[n]
            self.fault(path, f"must be {what} (degrees, metres), got {value!r}"[:200])
            return None
        lon, lat = float(value[0]), float(value[1])
        if not (-180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
            self.fault(path, f"lon must be in [-180, 180] and lat in [-90, 90], got [{lon:g}, {lat:g}]")
            return None
        return [float(c) for c in value]

    def _rings(self, value: Any, path: str) -> list[list[list[float]]] | None:
        """``[[lon, lat], ...]`` (one ring) or ``[ring, hole, ...]`` -> rings, open."""
        if not isinstance(value, list) or not value:
            self.fault(path, "must be a ring [[lon, lat], ...] or rings [[[lon, lat], ...], ...] (exterior, "
                             "holes)")
            return None
        nested = all(isinstance(r, list) and r and isinstance(r[0], list) for r in value)
        rings = value if nested else [value]
        out = []
        for k, ring in enumerate(rings):
            rpath = f"{path}[{k}]" if nested else path
            if not isinstance(ring, list) or len(ring) < 3:
                self.fault(rpath, "must have at least 3 [lon, lat] vertices")
                return None
            pts = [self._lonlat_point(p[:2] if isinstance(p, list) and len(p) == 3 else p, f"{rpath}[{j}]", 2)
                   for j, p in enumerate(ring)]
            if any(p is None for p in pts):
                return None
            good = [p for p in pts if p is not None]
            if len(good) > 3 and good[0] == good[-1]:
                good.pop()
            out.append(good)
        return out

    # -- the whole -----------------------------------------------------------------------------------------
    def run(self) -> Any:
        data = dict(self.data)
        for section in _SECTION_KIND:
            if isinstance(data.get(section), list):
                data[section] = self.expand(section, list(data[section]))
        region = data.get("region")
        region_ring = self.region_ring(region) if isinstance(region, Mapping) and (
            "from" in region or "lonlat" in region) else None
        if isinstance(region, Mapping) and ("from" in region or "lonlat" in region):
            extra = sorted(set(region) - {"from", "lonlat"})
            if extra:
                self.fault(f"region.{extra[0]}", "not with `from:` / `lonlat:` (the region is the feature's "
                                                 "bounding box)")
        if self.faults:
            return None

        # every geographic position, and the ENU ones that need an origin
        geo_pts: list[list[float]] = []
        enu_paths: list[str] = []
        rings: dict[str, list[list[list[float]]]] = {}
        points: dict[str, list[float]] = {}
        point_n = {"key_targets": 3, "obstacles": 3}
        for section in ("areas", "no_fly", "known_obstacles", "key_targets", "obstacles"):
            items = data.get(section)
            if not isinstance(items, list):
                continue
            enu_key = {"areas": "polygon", "no_fly": "polygon", "known_obstacles": "center",
                       "key_targets": "position", "obstacles": "center"}[section]
            for i, it in enumerate(items):
                if not isinstance(it, Mapping):
                    continue
                path = f"{section}[{i}]"
                if "lonlat" in it:
                    both = [k for k in (enu_key, "polygon", "holes") if k in it]
                    if both:
                        self.fault(f"{path}.{both[0]}", "give either lonlat or ENU coordinates, not both")
                        continue
                    v = it["lonlat"]
                    is_point = section in point_n or (section == "known_obstacles" and isinstance(v, list)
                                                      and bool(v) and not isinstance(v[0], list))
                    if is_point:
                        n = point_n.get(section, 3 if isinstance(v, list) and len(v) == 3 else 2)
                        pt = self._lonlat_point(v, f"{path}.lonlat", n)
                        if pt is not None:
                            points[path] = pt
                            geo_pts.append(pt[:2])
                    else:
                        rs = self._rings(v, f"{path}.lonlat")
                        if rs is not None:
                            rings[path] = rs
                            geo_pts.extend(p for r in rs[:1] for p in r)
                elif enu_key in it:
                    enu_paths.append(f"{path}.{enu_key}")
        vehicles = data.get("vehicles")
        if isinstance(vehicles, list):
            for i, v in enumerate(vehicles):
                if not isinstance(v, Mapping):
                    continue
                if "start_lonlat" in v:
                    if "start" in v:
                        self.fault(f"vehicles[{i}].start", "give either start or start_lonlat, not both")
                        continue
                    pt = self._lonlat_point(v["start_lonlat"], f"vehicles[{i}].start_lonlat", 4)
                    if pt is not None:
                        points[f"vehicles[{i}]"] = pt
                        geo_pts.append(pt[:2])
                elif "start" in v:
                    enu_paths.append(f"vehicles[{i}].start")
        if region_ring is not None:
            geo_pts.extend(region_ring)
        if self.faults:
            return None

        # the origin
        given = data.get("origin")
        auto = not (isinstance(given, Mapping) and "lat" in given and "lon" in given)
        if auto:
            alt = given.get("alt", 0.0) if isinstance(given, Mapping) else 0.0
            extra = sorted(set(given) - {"alt"}) if isinstance(given, Mapping) else []
            if (given is not None and not isinstance(given, Mapping)) or extra or not isinstance(
                    alt, int | float) or isinstance(alt, bool) or not math.isfinite(alt):
                self.fault("origin", "must be {lat, lon, alt} (or just {alt}: the frame is then chosen) to "
                                     f"place the lon/lat input, got {given!r}"[:300])
                return None
            for p in enu_paths:
                self.fault(p, "ENU coordinates need an explicit origin {lat, lon} when the rest of the input "
                              "is in lon/lat (give origin, or this entry's position in lon/lat)")
            if self.faults or not geo_pts:
                return None if self.faults else data
            margin = 0.0 if region_ring is not None else GEO_REGION_MARGIN_M
            origin = auto_origin(np.asarray(region_ring if region_ring is not None else geo_pts), float(alt),
                                 margin)
            data["origin"] = {"lat": origin.lat_deg, "lon": origin.lon_deg, "alt": float(alt)}
        else:
            assert isinstance(given, Mapping)
            nums = [given.get(k, 0.0) for k in ("lat", "lon", "alt")]
            numeric = all(isinstance(c, int | float) and not isinstance(c, bool) and math.isfinite(c)
                          for c in nums)
            if not numeric or not (-90.0 <= nums[0] <= 90.0 and -180.0 <= nums[1] <= 180.0):
                self.fault("origin", "must be {lat, lon, alt} numbers (lat in [-90, 90], lon in [-180, 180]) "
                                     f"to place the lon/lat input, got {dict(given)!r}"[:300])
                return None
            origin = Origin(float(nums[0]), float(nums[1]), float(nums[2]))

        # everything to ENU
        extent: list[list[float]] = []
        for path, rs in rings.items():
            section, i = path.split("[")[0], int(path.split("[")[1].rstrip("]"))
            item = dict(data[section][i])
            xy = [_xy(r, origin) for r in rs]
            del item["lonlat"]
            why = polygon_fault(xy[0], xy[1:]) if all(len(r) >= 3 for r in xy) else None
            if why is not None:
                self.fault(f"{path}.lonlat", why)
            elif section == "known_obstacles":  # a footprint: the cylinder of the smallest circle round it
                cx, cy, r = _enclosing_circle(xy[0])
                item["center"], item["radius"] = [cx, cy, 0.0], r
            else:
                item["polygon"] = xy[0]
                if len(xy) > 1:
                    item["holes"] = xy[1:]
            extent.extend(xy[0])
            data[section] = list(data[section])
            data[section][i] = item
        for path, pt in points.items():
            section, i = path.split("[")[0], int(path.split("[")[1].rstrip("]"))
            pxy = _xy([pt[:2]], origin)[0]
            extent.append(pxy)
            data[section] = list(data[section])
            item = dict(data[section][i])
            if section == "vehicles":
                del item["start_lonlat"]
                item["start"] = [pxy[0], pxy[1], pt[2], pt[3]]
            else:
                del item["lonlat"]
                key = {"key_targets": "position", "obstacles": "center", "known_obstacles": "center"}[section]
                item[key] = [pxy[0], pxy[1], pt[2] if len(pt) > 2 else 0.0]
            data[section][i] = item
        if region_ring is not None:
            rxy = np.asarray(_xy(region_ring, origin))
            if auto:
                data["region"] = {"width": float(math.ceil(rxy[:, 0].max() - 1e-6)),
                                  "height": float(math.ceil(rxy[:, 1].max() - 1e-6))}
            else:
                lo = rxy.min(axis=0)
                if lo.min() < -1e-3:
                    self.fault("region", f"the region feature reaches {-lo.min():.1f} m south or west of the "
                                         "origin; the region is x, y >= 0 (move the origin to its south-west "
                                         "corner, or leave origin out)")
                data["region"] = {"width": float(math.ceil(rxy[:, 0].max())),
                                  "height": float(math.ceil(rxy[:, 1].max()))}
        elif "region" not in data and extent:
            e = np.asarray(extent + _enu_positions(data, enu_paths))  # ENU entries beside, with an origin
            if not auto and e.min() < 0.0:
                k = int(np.argmin(e.min(axis=1)))
                self.fault("origin", f"lon/lat input lies {-e[k].min():.1f} m south or west of the origin "
                                     "(the region is x, y >= 0): move the origin to the south-west, or leave "
                                     "it out")
            data["region"] = {"width": float(math.ceil(e[:, 0].max() + GEO_REGION_MARGIN_M)),
                              "height": float(math.ceil(e[:, 1].max() + GEO_REGION_MARGIN_M))}
        return None if self.faults else data


def _enu_positions(data: Mapping[str, Any], paths: Sequence[str]) -> list[list[float]]:
    """The ``(x, y)`` of the ENU entries at ``paths`` (``areas[2].polygon``, ``vehicles[0].start``) that
    are well formed (the validator reports the others)."""
    out: list[list[float]] = []
    for path in paths:
        head, key = path.rsplit(".", 1)
        section, i = head.split("[")[0], int(head.split("[")[1].rstrip("]"))
        value = data[section][i].get(key)
        pts = value if key == "polygon" else [value]
        for p in pts if isinstance(pts, list) else []:
            if isinstance(p, list) and len(p) >= 2 and all(isinstance(c, int | float) and not isinstance(
                    c, bool) and math.isfinite(c) for c in p[:2]):
                out.append([float(p[0]), float(p[1])])
    return out


def resolve_geography(data: Any, base_dir: str | os.PathLike[str] | None = None) -> GeoResolution:
    """Rewrite a scenario mapping's geographic forms into ENU (see the module docstring); files named
    by ``from:`` are relative to ``base_dir`` (the scenario file's directory; default the working
    directory). A mapping without any is returned as it is."""
    if not isinstance(data, Mapping) or not uses_geography(data):
        return GeoResolution(data)
    p = _Pass(data, None if base_dir is None else Path(base_dir))
    out = p.run()
    return GeoResolution(out, p.faults, p.provenance, p.index_map)


def apply_homes(vehicles: list[Any], homes: Sequence[GeoFeature], faults: list[Fault]) -> list[Any]:
    """Vehicles without ``start`` / ``start_lonlat`` take theirs from the ``home`` features: the one whose
    ``vehicles`` property (a list, or a string ``U1, U2``) names them, else the one home without that
    property; its ``altitude`` (m, the start height) and ``heading`` (deg, default 0)."""
    named: dict[str, GeoFeature] = {}
    anyone: list[GeoFeature] = []
    for h in homes:
        raw = h.properties.get("vehicles")
        ids = _prop_tags(raw) if raw not in (None, "") else None
        if ids is None:
            anyone.append(h)
        for vid in ids or []:
            named.setdefault(vid, h)
    out = []
    for i, v in enumerate(vehicles):
        if not isinstance(v, Mapping) or "start" in v or "start_lonlat" in v \
                or not isinstance(v.get("id"), str):
            out.append(v)
            continue
        home = named.get(v["id"]) or (anyone[0] if len(anyone) == 1 else None)
        if home is None:
            why = (f"{len(anyone)} homes name no vehicles: say which in their `vehicles` property" if anyone
                   else "no home feature names it")
            faults.append(Fault(f"vehicles[{i}].start",
                                "missing: give start_lonlat: [lon, lat, z, heading_deg], or a home point in "
                                f"the areas file ({why})"))
            out.append(v)
            continue
        alt = _prop_number(home.properties.get("altitude"))
        heading = _prop_number(home.properties.get("heading", 0.0))
        if alt is None or heading is None:
            bad = "altitude" if alt is None else "heading"
            what = "height, m" if bad == "altitude" else "heading, deg"
            faults.append(Fault(home.path(f"properties.{bad}"),
                                f"must be a number (the start's {what}), got {home.properties.get(bad)!r}"))
            out.append(v)
            continue
        assert home.point is not None
        out.append({**v, "start_lonlat": [home.point[0], home.point[1], alt, heading]})
    return out
