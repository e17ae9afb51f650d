"""A follow-up mission: a scenario whose areas are the gaps a run report left (docs/plan.md).

:func:`followup_scenario` reads the report's ``areas[id].gaps`` (``common.gaps``) against the scenario
the report was flown on and builds the follow-up scenario: the same region, origin, seed, fleet
(sensors, airframes, starts) and obstacles; no key targets; one area per convex piece of the gaps
that can be re-flown (:func:`common.gaps.convex_pieces`: the scenario contract accepts convex areas
only), at its area's altitude, sensors and overlap. ``keep_out`` gaps are not re-flown: no flight
keeping ``R^s`` can map them. Pieces too small to be worth an area are dropped with a note.

The pre-planner does not avoid obstacles (neither in the first mission nor in this one); in flight
the agents' trajectory correction does.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import shapely
from shapely.geometry import Point, Polygon, box
from shapely.geometry.base import BaseGeometry

from common.coverage import RING_CLEARANCE_M, keep_out_radius_m, layout_alternatives, ring_band_m
from common.errors import Fault, GeometryError, ScenarioError
from common.gaps import (
    FOLLOWUP_MARGIN_M,
    FOLLOWUP_MIN_PIECE_M2,
    REASONS,
    confirm_unreachable,
    convex_pieces,
    gap_min_area_m2,
    gap_shape,
    polygons_of,
)
from common.keepout import KEEP_OUT_MARGIN_M, keep_out_for
from common.scenario import parse_scenario, scenario_to_dict
from common.types import Area, Obstacle, Scenario, Vehicle

NOT_REFLOWN = ("keep_out",)
"""Gap reasons a follow-up does not re-fly (physics: no flight keeping ``R^s`` reaches them)."""


@dataclass(frozen=True)
class FollowUp:
    """The follow-up scenario and how its areas relate to the report's gaps."""

    scenario: Scenario
    pieces: dict[str, str]  # follow-up area id -> the original area id
    gaps: list[dict[str, Any]]  # per report gap: area, index, reason, area_m2, pieces (ids) covering it
    notes: list[str] = field(default_factory=list)

    def metadata(self, report_source: str) -> dict[str, Any]:
        """What the plan file records about its follow-up (``metadata.followup``)."""
        return {"of": self.scenario.name.removesuffix("-followup"), "report": report_source,
                "pieces": self.pieces, "gaps": self.gaps, "notes": self.notes}


def _fail(path: str, message: str) -> ScenarioError:
    return ScenarioError([Fault(path, message)])


def _check_report(scenario: Scenario, report: Any) -> Mapping[str, Any]:
    if not isinstance(report, Mapping):
        raise _fail("report", "must be a run report (a JSON object)")
    name = report.get("scenario")
    if name != scenario.name:
        raise _fail("report.scenario", f"the report is of scenario {name!r}, not {scenario.name!r}")
    areas = report.get("areas")
    if not isinstance(areas, Mapping):
        raise _fail("report.areas", "missing: not a run report")
    ids = {a.id for a in scenario.areas}
    unknown = sorted(set(areas) - ids)
    if unknown:
        raise _fail("report.areas", f"has areas {unknown} that scenario {scenario.name!r} does not have")
    for aid, entry in areas.items():
        if not isinstance(entry, Mapping) or not isinstance(entry.get("gaps"), list):
            raise _fail(f"report.areas.{aid}.gaps", "missing: the report has no gaps (written by an older "
                                                    "comap-sim run?)")
    return areas


def _unique_id(base: str, taken: set[str]) -> str:
    ident, n = base, 1
    while ident in taken:
        n += 1
        ident = f"{base}-{n}"
    taken.add(ident)
    return ident


def _rounded(poly: Polygon) -> Polygon:
    """The piece on a 1 cm grid, made convex again there (the contract checks convexity strictly)."""
    pts = [(round(x, 2), round(y, 2)) for x, y in poly.exterior.coords[:-1]]
    hull = Polygon(pts).convex_hull
    return hull if isinstance(hull, Polygon) else poly


def keep_out_discs(scenario: Scenario, area: Area, margin_m: float = KEEP_OUT_MARGIN_M) -> list[Polygon]:
    """Round each obstacle, the disc that every vehicle able to map ``area`` must keep its centre out of
    at the area's altitude, ``R^s + margin_m`` from its surface (the pre-plan's keep-out round a known
    obstacle; the smallest among them: ``common.coverage.keep_out_radius_m``): the ground beyond it is
    flyable by some capable vehicle (a multirotor with a small ``R^s`` beside a tower a fixed wing must
    keep far from), so its lines are re-flown; the ground nearer is a ring's (:func:`ring_areas`)."""
    capable = [v for v in scenario.vehicles if area.mappable_by(v)]
    out = []
    for ob in scenario.obstacles:
        r = min((keep_out_radius_m(ob, area.altitude_m, v.safety_radius_m + margin_m) for v in capable),
                default=0.0)
        if r > 0.0:
            out.append(Point(ob.center_m[0], ob.center_m[1]).buffer(r, quad_segs=16))
    return out


def best_ring(area: Area, obstacle: Obstacle, vehicles: Sequence[Vehicle]) -> tuple[Vehicle, Area] | None:
    """The ring round ``obstacle`` for ``area`` (``Area.ring_m``: each vehicle orbits at its own radius,
    ``common.coverage.ring_radius_m``, clear of the obstacle's solid, ``Area.ring_solid``: round a
    sphere below the area's altitude, nearer than round a tower of its radius) and the capable vehicle
    whose orbit's swath reaches nearest the obstacle (ties: the wider band); None without a capable
    vehicle, or when one flies clear above or below it (its lines cross the obstacle's ground)."""
    cx, cy = float(obstacle.center_m[0]), float(obstacle.center_m[1])
    ring = replace(area, ring_m=(cx, cy, float(obstacle.radius_m)), ring_solid=obstacle)
    capable = [v for v in vehicles if area.mappable_by(v)]
    if not capable or any(keep_out_radius_m(obstacle, area.altitude_m, v.safety_radius_m + RING_CLEARANCE_M)
                          <= 0.0 for v in capable):
        return None
    best = min(capable, key=lambda v: (ring_band_m(ring, v)[0], -ring_band_m(ring, v)[1]))
    return best, ring


def _layable(scenario: Scenario, areas: list[Area], pieces: dict[str, str], gaps: list[dict[str, Any]],
             notes: list[str]) -> list[Area]:
    """``areas`` less those no capable vehicle can lay lines in outside its keep-out round the known
    obstacles (a sliver of a piece between keep-outs): dropped from ``pieces`` and ``gaps``, noted."""
    keep_outs = {v.id: keep_out_for(scenario, v) for v in scenario.vehicles}
    out = []
    for a in areas:
        ok = False
        for v in scenario.vehicles:
            if not a.mappable_by(v):
                continue
            try:
                ok = bool(layout_alternatives(a, v, keep_out=keep_outs[v.id]))
            except GeometryError:
                ok = False
            if ok:
                break
        if ok:
            out.append(a)
            continue
        notes.append(f"{pieces.pop(a.id)}: piece {a.id} ({Polygon(a.polygon_m).area:.0f} m^2) dropped: no "
                     "capable vehicle can fly lines there outside its keep-out")
        for g in gaps:
            if a.id in g["pieces"]:
                g["pieces"].remove(a.id)
    return out


def ring_covers(ring: Area, gap: BaseGeometry) -> bool:
    """Whether the ring area's ground overlaps ``gap``."""
    return bool(Polygon(ring.polygon_m, ring.holes_m).intersects(gap))


def ring_ground(area: Area, ring: Area, vehicle: Vehicle) -> BaseGeometry:
    """The ground of ``area`` that ``vehicle``'s orbit of ``ring`` maps: its band, inside the area."""
    assert ring.ring_m is not None
    c = Point(ring.ring_m[0], ring.ring_m[1])
    inner, outer = ring_band_m(ring, vehicle)
    band = c.buffer(outer, quad_segs=16)
    if inner > 0.0:
        band = band.difference(c.buffer(inner, quad_segs=16))
    return band.intersection(Polygon(area.polygon_m))


def _ring_polygon(ground: BaseGeometry) -> tuple[tuple[tuple[float, float], ...],
                                                  tuple[tuple[tuple[float, float], ...], ...]] | None:
    """A ring area's polygon and holes (cm grid) from the ground its orbit maps: the largest piece."""
    parts = polygons_of(ground)
    if not parts:
        return None
    big = shapely.geometry.polygon.orient(max(parts, key=lambda p: p.area).simplify(0.05), 1.0)
    if not isinstance(big, Polygon) or big.is_empty:
        return None

    def ring(coords: Any) -> tuple[tuple[float, float], ...]:
        pts = [(round(float(x), 2), round(float(y), 2)) for x, y in coords]
        return tuple(pts[:-1] if pts[0] == pts[-1] else pts)

    return ring(big.exterior.coords), tuple(ring(h.coords) for h in big.interiors)


def ring_areas(scenario: Scenario, area: Area, gaps: BaseGeometry, taken: set[str],
               min_area_m2: float = FOLLOWUP_MIN_PIECE_M2) -> tuple[list[Area], BaseGeometry]:
    """The ring areas that re-fly ``gaps`` (ground of ``area`` to re-fly) beside the obstacles: one per
    obstacle whose best ring (:func:`best_ring`) maps at least ``min_area_m2`` of them, its polygon the
    ground that ring maps. Returns them and the ground left to them: the discs out to each band's outer
    edge less the follow-up margin (the pieces re-fly that edge too; nearer than the band's inner edge no
    capable vehicle reaches)."""
    out: list[Area] = []
    mapped: list[BaseGeometry] = []
    for ob in scenario.obstacles:
        pick = best_ring(area, ob, scenario.vehicles)
        if pick is None:
            continue
        vehicle, ring = pick
        ground = ring_ground(area, ring, vehicle)
        if ground.is_empty or ground.intersection(gaps).area < min_area_m2:
            continue
        shape = _ring_polygon(ground)
        if shape is None:
            continue
        rid = _unique_id(f"{area.id}-ring-{ob.id}", taken)
        out.append(replace(ring, id=rid, polygon_m=shape[0], holes_m=shape[1]))
        # its band and everything nearer (out of every ring's reach), less a margin at its outer edge
        outer = ring_band_m(ring, vehicle)[1] - FOLLOWUP_MARGIN_M
        mapped.append(Point(ob.center_m[0], ob.center_m[1]).buffer(outer, quad_segs=16))
    return out, (shapely.union_all(mapped) if mapped else Polygon())


def followup_scenario(scenario: Scenario, report: Any, *, min_piece_m2: float = FOLLOWUP_MIN_PIECE_M2,
                      airframe_dirs: Sequence[Path] | None = None, avoid_keep_outs: bool = True,
                      rings: bool = True) -> FollowUp:
    """The follow-up of ``scenario`` that re-flies ``report``'s gaps; :class:`ScenarioError` (a field
    named ``report....``) for a report of another scenario, without gaps, or with nothing to re-fly."""
    areas = _check_report(scenario, report)
    taken = {v.id for v in scenario.vehicles} | {o.id for o in scenario.obstacles}
    new_areas: list[Area] = []
    pieces: dict[str, str] = {}
    gaps_out: list[dict[str, Any]] = []
    notes: list[str] = []
    n_gaps = 0
    for area in scenario.areas:
        entry = areas.get(area.id)
        if entry is None:
            continue
        # the pieces reach past the area's edge by the margin (within the region): a line that ends at
        # the edge leaves a sliver there when the vehicle tracks it a little off or turns the sensor on late
        crumb_m2 = gap_min_area_m2(Polygon(area.polygon_m, area.holes_m).area)
        area_poly = Polygon(area.polygon_m).buffer(FOLLOWUP_MARGIN_M, join_style="mitre").intersection(
            box(0.0, 0.0, scenario.region.width_m, scenario.region.height_m))
        # without rings, the pieces keep out of R^s alone (the ground beside obstacles is theirs)
        avoid = keep_out_discs(scenario, area, KEEP_OUT_MARGIN_M if rings else 0.0) if avoid_keep_outs else []
        shapes: list[tuple[int, Mapping[str, Any], Polygon]] = []
        for k, gap in enumerate(entry["gaps"]):
            path = f"report.areas.{area.id}.gaps[{k}]"
            if not isinstance(gap, Mapping) or gap.get("reason") not in REASONS:
                raise _fail(f"{path}.reason", f"must be one of {list(REASONS)}")
            try:
                shapes.append((k, gap, gap_shape(gap)))
            except (ValueError, TypeError) as exc:
                raise _fail(path, str(exc)) from None
        n_gaps += len(shapes)
        refly = [sh for _, g, sh in shapes if g["reason"] not in NOT_REFLOWN]
        laid, by_rings = ring_areas(scenario, area, shapely.union_all(refly), taken, min_piece_m2) \
            if refly and avoid_keep_outs and rings else ([], Polygon())
        for ring in laid:
            pieces[ring.id] = area.id
            new_areas.append(ring)
        for k, gap, shape in shapes:
            record: dict[str, Any] = {"area": area.id, "index": k, "reason": gap["reason"],
                                      "area_m2": round(shape.area, 1), "pieces": []}
            gaps_out.append(record)
            if gap["reason"] in NOT_REFLOWN:
                share = confirm_unreachable(shape, area, scenario.vehicles, scenario.obstacles)
                record["unreachable_confirmed"] = round(share, 4)
                notes.append(f"{area.id} gap {k} ({shape.area:.0f} m^2) is {gap['reason']}: not re-flown "
                             f"(no capable airframe's swath reaches {100 * share:.0f} % of it safely)")
                continue
            record["pieces"].extend(r.id for r in laid if ring_covers(r, shape))
            rest = shape.difference(by_rings)
            keep: list[Polygon] = []
            for part in polygons_of(rest):
                if part.area < crumb_m2:  # a crumb the rings left (a reported gap is at least this)
                    continue
                got, dropped = convex_pieces(part, area_poly, min_area_m2=min_piece_m2, avoid=avoid)
                keep.extend(got)
                notes.extend(f"{area.id} gap {k}: a piece of {d.area:.0f} m^2 (< {min_piece_m2:g}) dropped"
                             for d in dropped)
            for piece in keep:
                piece = _rounded(piece)
                n_area = sum(1 for a in pieces.values() if a == area.id)
                pid = _unique_id(f"{area.id}-gap{n_area + 1}", taken)
                pieces[pid] = area.id
                record["pieces"].append(pid)
                new_areas.append(replace(area, id=pid, polygon_m=tuple(
                    (float(x), float(y)) for x, y in polygons_of(piece)[0].exterior.coords[:-1])))
    if n_gaps == 0:
        raise _fail("report.areas", "no gaps: every area's mappable part was mapped, nothing to re-fly")
    if not new_areas:
        raise _fail("report.areas", "no gap can be re-flown: " + "; ".join(notes))
    # the first flight met the obstacles: the follow-up's pre-plan keeps out of them (known obstacles)
    known = scenario.obstacles if avoid_keep_outs and rings else scenario.known_obstacles
    if known:
        new_areas = _layable(replace(scenario, known_obstacles=known), new_areas, pieces, gaps_out, notes)
        if not new_areas:
            raise _fail("report.areas", "no gap can be re-flown: " + "; ".join(notes))
    follow = replace(scenario, name=f"{scenario.name}-followup", areas=tuple(new_areas), key_targets=(),
                     known_obstacles=known)
    # the contract's checks (convex, inside the region, ...)
    follow = parse_scenario(scenario_to_dict(follow), airframe_dirs=airframe_dirs)
    return FollowUp(follow, pieces, gaps_out, notes)
