"""Unmapped ground as polygons, and the convex pieces a follow-up mission re-flies.

The run report measures an area's coverage on a :class:`~common.coverage.CoverageRaster`. Its
**gaps** are the mappable cells no swath covered, each labelled with why (:data:`REASONS`), turned
into polygons: the union of the unmapped cells of one reason (exact, on the cell edges), simplified
with :data:`GAP_SIMPLIFY_CELLS` cells of tolerance, pieces and holes smaller than
:data:`GAP_MIN_AREA_M2` dropped (slivers along swath edges; a covered island that small is re-flown
with its surroundings).

A scenario area must be convex, so a follow-up re-flies each gap as convex pieces
(:func:`convex_pieces`): the gap grown by :data:`FOLLOWUP_MARGIN_M` (the simplification's and the
track's tolerance), clipped to its area, less the ground to avoid (the keep-out discs round
obstacles, :func:`gcs.followup.keep_out_discs`); a piece without holes whose convex hull is at most
:data:`HULL_EXCESS` larger than itself, and overlaps the ground to avoid by at most
:data:`AVOID_EXCESS` of itself, is flown as that hull, otherwise it is cut in two across its
longer side and each half decomposed again. Pieces under :data:`FOLLOWUP_MIN_PIECE_M2` are dropped
(the caller notes them).

:func:`gaps_geojson` writes the gaps as an RFC 7946 FeatureCollection: WGS84 ``[lon, lat]``,
closed rings, exteriors counter-clockwise and holes clockwise.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import MultiPolygon, Polygon, box
from shapely.geometry.base import BaseGeometry

from common.coverage import REACH_MARGIN_M, keep_out_discs_m
from common.geojson import feature_collection, gap_features
from common.types import Area, Obstacle, Origin, Vehicle

REASONS = ("keep_out", "abandoned", "skipped_line", "unflown")
MAPPED_SHARE_OF_REACHABLE = 0.97
"""The flown-coverage goal per area: an area is ``mapped`` when its flown swaths cover this share of the
ground the fleet can reach (the run report's ledger); ground beside an obstacle worth more than the rest
(``1 -`` this) of an area is worth a ring survey whatever it costs (``companion.rings.ring_needed``)."""
"""Why ground is unmapped, in the order a cell takes them: ``keep_out`` (no capable vehicle's swath can
reach it while keeping its ``R^s`` round a known obstacle), ``abandoned`` (its area's task was
abandoned), ``skipped_line`` (under a planned mapping line of the area that was not flown over it),
``unflown`` (no mapping line of the area was planned over it, or nobody mapped the area)."""
GAP_MIN_AREA_M2 = 50.0
"""Gap pieces (and holes in them) smaller than this are dropped from the report (in a small area, smaller
than :data:`GAP_MIN_SHARE` of it: :func:`gap_min_area_m2`)."""
GAP_MIN_SHARE = 0.001
"""... or than this share of the area, when that is smaller: an area of 0.6 ha whose swaths miss 30 m^2
at each end of its one line is 99 % mapped, which a gap list without them would not show."""
GAP_SIMPLIFY_CELLS = 1.0
"""Simplification tolerance of a gap's outline, in raster cells (the outline is exact to one cell)."""
FOLLOWUP_MARGIN_M = 10.0
"""A follow-up re-flies each gap grown by this much (within its area)."""
HULL_EXCESS = 0.25
"""A piece is flown as its convex hull when the hull is at most this fraction larger."""
AVOID_EXCESS = 0.05
"""... and when it overlaps the ground to avoid by at most this fraction of itself."""
FOLLOWUP_MIN_PIECE_M2 = 100.0
"""Convex pieces smaller than this are not worth a follow-up area; they are dropped (and noted)."""
_MAX_DEPTH = 12

BoolArray = NDArray[np.bool_]


def gap_min_area_m2(area_m2: float, min_area_m2: float = GAP_MIN_AREA_M2) -> float:
    """The smallest gap piece worth reporting in an area of ``area_m2``: ``min_area_m2``, or
    :data:`GAP_MIN_SHARE` of the area when that is smaller."""
    return min(float(min_area_m2), GAP_MIN_SHARE * max(float(area_m2), 0.0))


# ---- raster -> polygons ---------------------------------------------------------------------------
def cells_geometry(mask: BoolArray, x0_m: float, y0_m: float, resolution_m: float) -> BaseGeometry:
    """The union of the ``True`` cells of ``mask`` (``(ny, nx)``, cell ``(j, i)`` spanning
    ``x0 + i r .. x0 + (i + 1) r``), exact on the cell edges, in metres."""
    m = np.asarray(mask, dtype=bool)
    if not m.any():
        return Polygon()
    pad = np.zeros((m.shape[0], m.shape[1] + 2), dtype=np.int8)
    pad[:, 1:-1] = m
    d = np.diff(pad, axis=1)
    rows, starts = np.nonzero(d == 1)
    _, ends = np.nonzero(d == -1)  # row-major order: the k-th end closes the k-th start
    boxes = shapely.box(starts, rows, ends, rows + 1)  # in cell units: exact integers
    union = shapely.union_all(boxes)
    r = float(resolution_m)
    return shapely.affinity.affine_transform(union, [r, 0.0, 0.0, r, float(x0_m), float(y0_m)])


def polygons_of(geom: BaseGeometry) -> list[Polygon]:
    """The polygons of any geometry (others dropped)."""
    if isinstance(geom, Polygon):
        return [] if geom.is_empty else [geom]
    if isinstance(geom, MultiPolygon):
        return [g for g in geom.geoms if not g.is_empty]
    if hasattr(geom, "geoms"):
        return [p for g in geom.geoms for p in polygons_of(g)]
    return []


def gap_polygons(
    mask: BoolArray, x0_m: float, y0_m: float, resolution_m: float, *,
    min_area_m2: float = GAP_MIN_AREA_M2, simplify_m: float | None = None, clip: Polygon | None = None,
) -> list[Polygon]:
    """The unmapped cells ``mask`` as simplified polygons, largest first (pieces and holes under
    ``min_area_m2`` dropped; ``simplify_m`` default :data:`GAP_SIMPLIFY_CELLS` cells), within ``clip``
    (the area's polygon: its boundary cells reach past it)."""
    tol = GAP_SIMPLIFY_CELLS * resolution_m if simplify_m is None else float(simplify_m)
    out: list[Polygon] = []
    geom = cells_geometry(mask, x0_m, y0_m, resolution_m)
    if clip is not None:
        geom = geom.intersection(clip)
    for poly in polygons_of(geom):
        if poly.area < min_area_m2:
            continue
        holes = [h for h in poly.interiors if Polygon(h).area >= min_area_m2]
        poly = Polygon(poly.exterior, holes).simplify(0.0)  # collinear cell-edge vertices first
        simple = poly.simplify(tol, preserve_topology=True) if tol > 0 else poly
        if clip is not None:
            simple = simple.intersection(clip)
        for p in polygons_of(simple):
            if p.area >= min_area_m2:
                out.append(shapely.geometry.polygon.orient(p, 1.0))
    out.sort(key=lambda p: -p.area)
    return out


def _ring(coords: Iterable[Sequence[float]], nd: int = 2) -> list[list[float]]:
    pts = [[round(float(x), nd), round(float(y), nd)] for x, y, *_ in coords]
    return pts[:-1] if len(pts) > 1 and pts[0] == pts[-1] else pts  # open, as scenario polygons are


def gap_entry(poly: Polygon, reason: str) -> dict[str, Any]:
    """The report's ``{"polygon", "holes", "area_m2", "reason"}`` of one gap (ENU metres, open rings,
    exterior counter-clockwise)."""
    if reason not in REASONS:
        raise ValueError(f"reason must be one of {REASONS}, got {reason!r}")
    p = shapely.geometry.polygon.orient(poly, 1.0)
    return {
        "polygon": _ring(p.exterior.coords),
        "holes": [_ring(h.coords) for h in p.interiors],
        "area_m2": round(float(p.area), 1),
        "reason": reason,
    }


def gap_shape(entry: Mapping[str, Any]) -> Polygon:
    """A report gap back as a shapely polygon (``ValueError`` if it is not one)."""
    ext = entry.get("polygon")
    holes = entry.get("holes") or []
    if not isinstance(ext, list) or len(ext) < 3:
        raise ValueError("polygon: needs at least 3 [x, y] vertices")
    rings = [[(float(x), float(y)) for x, y in h] for h in holes]
    poly = Polygon([(float(x), float(y)) for x, y in ext], rings)
    if not poly.is_valid or poly.area <= 0.0:
        poly = poly.buffer(0)
        if not isinstance(poly, Polygon) or poly.area <= 0.0:
            raise ValueError("polygon: not a valid polygon")
    return poly


# ---- GeoJSON -------------------------------------------------------------------------------------
def gaps_geojson(areas: Mapping[str, Mapping[str, Any]], origin: Origin, scenario: str = ""
                 ) -> dict[str, Any]:
    """An RFC 7946 FeatureCollection of the report's gaps (``areas[id]["gaps"]``): one Polygon feature
    per gap, ``properties`` ``kind`` (``gap``), ``area``, ``reason``, ``area_m2``; exteriors
    counter-clockwise, holes clockwise, in ``[lon, lat]`` around ``origin`` (:mod:`common.geojson`)."""
    name = f"{scenario} gaps" if scenario else "gaps"
    return feature_collection(gap_features(areas, origin), name)


# ---- convex pieces for a follow-up ----------------------------------------------------------------------
def _split(poly: Polygon) -> tuple[Polygon, Polygon]:
    x0, y0, x1, y1 = poly.bounds
    if x1 - x0 >= y1 - y0:
        xm = 0.5 * (x0 + x1)
        return box(x0, y0, xm, y1), box(xm, y0, x1, y1)
    ym = 0.5 * (y0 + y1)
    return box(x0, y0, x1, ym), box(x0, ym, x1, y1)


def _decompose(poly: Polygon, area: Polygon, excess: float, avoid: BaseGeometry | None, depth: int,
               out: list[Polygon]) -> None:
    hull = poly.convex_hull.intersection(area)
    ok = not poly.interiors and hull.area <= (1.0 + excess) * poly.area
    if ok and avoid is not None:
        ok = hull.intersection(avoid).area <= AVOID_EXCESS * hull.area
    if depth >= _MAX_DEPTH or ok:
        out.extend(p for p in polygons_of(hull.convex_hull if not isinstance(hull, Polygon) else hull))
        return
    for half in _split(poly):
        for piece in polygons_of(poly.intersection(half)):
            _decompose(piece, area, excess, avoid, depth + 1, out)


def convex_pieces(
    gap: Polygon, area: Polygon, *, margin_m: float = FOLLOWUP_MARGIN_M, excess: float = HULL_EXCESS,
    min_area_m2: float = FOLLOWUP_MIN_PIECE_M2, avoid: Sequence[BaseGeometry] = (),
) -> tuple[list[Polygon], list[Polygon]]:
    """Convex polygons inside ``area`` (convex) that together cover ``gap`` grown by ``margin_m``, less
    ``avoid`` (up to the hulls' excess): ``(pieces, dropped)``, ``dropped`` those under
    ``min_area_m2``. Holes of the gap are flown over."""
    grown = Polygon(gap.exterior).buffer(margin_m, join_style="mitre").intersection(area)
    shun = shapely.union_all(list(avoid)) if avoid else None
    if shun is not None:
        grown = grown.difference(shun)
    raw: list[Polygon] = []
    for part in polygons_of(grown):
        _decompose(part, area, excess, shun, 0, raw)
    keep: list[Polygon] = []
    dropped: list[Polygon] = []
    for p in raw:
        c = shapely.geometry.polygon.orient(p.convex_hull.simplify(0.01), 1.0)
        if not isinstance(c, Polygon) or c.area < min_area_m2:
            dropped.append(p)
        else:
            keep.append(c)
    return keep, dropped


# ---- the check that keep-out ground is truly out of reach ----------------------------------------------
CHECK_SPACING_M = 4.0
""":func:`confirm_unreachable` samples a gap on a grid of this spacing (at most :data:`CHECK_MAX_POINTS`)."""
CHECK_MAX_POINTS = 2000


def confirm_unreachable(gap: Polygon, area: Area, vehicles: Sequence[Vehicle], obstacles: Sequence[Obstacle],
                        margin_m: float = REACH_MARGIN_M) -> float:
    """The share of ``gap``'s sample points that no vehicle able to map ``area`` can cover: for each, the
    disc of half its swath round the point lies wholly inside the union of its keep-out discs (``R^s +
    margin_m`` from every obstacle's surface at the area's altitude), so no safe pose of it has the
    point under its swath. Independent of :func:`common.coverage.reach_geometry` (point by point, by
    difference rather than by growing the free space); 1.0 confirms a ``keep_out`` gap."""
    x0, y0, x1, y1 = gap.bounds
    step = max(CHECK_SPACING_M, math.sqrt(max(gap.area, 1.0) / CHECK_MAX_POINTS))
    gx, gy = np.meshgrid(np.arange(x0 + 0.5 * step, x1, step), np.arange(y0 + 0.5 * step, y1, step))
    inside = shapely.contains_xy(gap, gx, gy)
    pts = shapely.points(gx[inside], gy[inside])
    if len(pts) == 0:
        pts = np.array([gap.representative_point()], dtype=object)
    out = np.ones(len(pts), dtype=bool)
    for v in vehicles:
        if not area.mappable_by(v):
            continue
        discs = [shapely.Point(x, y).buffer(r, quad_segs=32)
                 for x, y, r in keep_out_discs_m(area, v, obstacles, margin_m)]
        if not discs:
            return 0.0
        blocked = shapely.union_all(discs)
        free = shapely.difference(shapely.buffer(pts, 0.5 * v.swath_width_m, quad_segs=16), blocked)
        out &= shapely.area(free) <= 1e-6 * v.swath_width_m**2
    return float(out.mean())
