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

from shapely.geometry import Point, Polygon

from common.coverage import keep_out_radius_m
from common.errors import Fault, ScenarioError
from common.gaps import FOLLOWUP_MIN_PIECE_M2, REASONS, convex_pieces, gap_shape, polygons_of
from common.scenario import parse_scenario, scenario_to_dict
from common.types import Area, Scenario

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


def keep_out_discs(scenario: Scenario, area: Area) -> list[Polygon]:
    """Round each obstacle, the disc that every vehicle able to map ``area`` must keep its centre out of
    at the area's altitude (the smallest keep-out radius among them: ``common.coverage.keep_out_radius_m``):
    the ground beyond it is flyable by some capable vehicle (a multirotor with a small ``R^s`` beside a
    tower a fixed wing must keep far from), so it is re-flown."""
    capable = [v for v in scenario.vehicles if area.mappable_by(v)]
    out = []
    for ob in scenario.obstacles:
        r = min((keep_out_radius_m(ob, area.altitude_m, v.safety_radius_m) for v in capable), default=0.0)
        if r > 0.0:
            out.append(Point(ob.center_m[0], ob.center_m[1]).buffer(r, quad_segs=16))
    return out


def followup_scenario(scenario: Scenario, report: Any, *, min_piece_m2: float = FOLLOWUP_MIN_PIECE_M2,
                      airframe_dirs: Sequence[Path] | None = None, avoid_keep_outs: bool = True) -> FollowUp:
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
        area_poly = Polygon(area.polygon_m)
        avoid = keep_out_discs(scenario, area) if avoid_keep_outs else []
        for k, gap in enumerate(entry["gaps"]):
            path = f"report.areas.{area.id}.gaps[{k}]"
            if not isinstance(gap, Mapping) or gap.get("reason") not in REASONS:
                raise _fail(f"{path}.reason", f"must be one of {list(REASONS)}")
            try:
                shape = gap_shape(gap)
            except (ValueError, TypeError) as exc:
                raise _fail(path, str(exc)) from None
            n_gaps += 1
            record: dict[str, Any] = {"area": area.id, "index": k, "reason": gap["reason"],
                                      "area_m2": round(shape.area, 1), "pieces": []}
            gaps_out.append(record)
            if gap["reason"] in NOT_REFLOWN:
                notes.append(f"{area.id} gap {k} ({shape.area:.0f} m^2) is {gap['reason']}: not re-flown")
                continue
            keep, dropped = convex_pieces(shape, area_poly, min_area_m2=min_piece_m2, avoid=avoid)
            for d in dropped:
                notes.append(f"{area.id} gap {k}: a piece of {d.area:.0f} m^2 (< {min_piece_m2:g}) dropped")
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
    follow = replace(scenario, name=f"{scenario.name}-followup", areas=tuple(new_areas), key_targets=())
    # the contract's checks (convex, inside the region, ...)
    follow = parse_scenario(scenario_to_dict(follow), airframe_dirs=airframe_dirs)
    return FollowUp(follow, pieces, gaps_out, notes)
