"""Coverage after a follow-up: fly a scenario, re-fly its report's gaps, measure both flights together.

:func:`followup_run` takes a finished first flight, builds the follow-up scenario from its report
(``gcs.followup``: rings round obstacles, the gaps' convex pieces, known obstacles, keep-outs left
out), pre-plans it with the GA, flies it with the same agents (trajectory correction on) and measures
each original area's coverage after both flights on the first flight's raster
(:func:`sitl_mock.report.combined_coverage`) and apart from it (:func:`shapely_coverage`: a shapely
union of the sensor-on swaths over the fleet-reachable ground). ``rings=False`` is the follow-up of
pieces only, obstacles unknown to its pre-plan.

``python -m experiments.sim_followup [--builtin NAME] [--safety N] [--first K] [--adversarial
FAMILY:N[@K]] [--compare | --no-rings]`` prints the tables (``--compare``: both follow-ups of each
first flight).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from common.adversarial import adversarial_scenario
from common.coverage import reach_geometry
from common.errors import ScenarioError
from common.scenario import resolve_scenario
from common.types import Area, Scenario
from experiments.runs import DEFAULT_PREPLAN_GENERATIONS, preplan, simulate
from experiments.sim_safety import SafetyConfig, factory_for, safety_scenario
from gcs.followup import best_ring, followup_scenario, ring_band_m
from sitl_mock.fleetsim import FleetSim, SimParams, SimResult
from sitl_mock.report import CombinedCoverage, ReportParams, _Measure, build_report, combined_coverage

TARGET = 0.995
"""The coverage a follow-up aims for, per area, of the part of the mappable ground physics allows."""


@dataclass(frozen=True)
class ShapelyCoverage:
    """An area's coverage measured apart from the report's raster: the union of the flown swaths
    (shapely buffers of the sensor-on tracks, flat ends) over the fleet-reachable mappable ground."""

    first: float  # of the reachable part, the first flight
    combined: float  # of the reachable part, both flights
    left_m2: float  # reachable ground neither flight covered
    left_beside_m2: float  # of it, inside the band the best ring round an obstacle maps


def _swaths(res: SimResult, area: Area) -> shapely.Geometry:
    m, p = _Measure(res), ReportParams()
    parts = []
    for i, v in enumerate(res.scenario.vehicles):
        if not area.mappable_by(v):
            continue
        for tr in m.tracks(area, i, m.sensor_on(area, i, p, False)):
            if len(tr) >= 2:
                parts.append(shapely.LineString(tr).buffer(0.5 * v.swath_width_m, cap_style="flat"))
    return shapely.union_all(parts) if parts else shapely.Polygon()


def shapely_coverage(first: SimResult, followup: SimResult | None) -> dict[str, ShapelyCoverage]:
    """Per area of ``first``'s scenario (:class:`ShapelyCoverage`); the reachable part is the mappable
    ground (polygon less holes and obstacle footprints) within some capable vehicle's
    ``common.coverage.reach_geometry``."""
    sc = first.scenario
    out: dict[str, ShapelyCoverage] = {}
    for area in sc.areas:
        ground = shapely.Polygon(area.polygon_m, area.holes_m)
        for ob in sc.obstacles:
            ground = ground.difference(shapely.Point(ob.center_m[0], ob.center_m[1]).buffer(ob.radius_m))
        reach = []
        for v in sc.vehicles:
            if area.mappable_by(v):
                g = reach_geometry(area, v, sc.obstacles)
                reach.append(ground if g is None else ground.intersection(g))
        target = shapely.union_all(reach) if reach else shapely.Polygon()
        if target.area <= 0.0:
            out[area.id] = ShapelyCoverage(1.0, 1.0, 0.0, 0.0)
            continue
        one = _swaths(first, area)
        both = one if followup is None else one.union(_swaths(followup, area))
        left = target.difference(both)
        beside = []
        for ob in sc.obstacles:
            pick = best_ring(area, ob, sc.vehicles)
            if pick is not None:
                inner, outer = ring_band_m(pick[1], pick[0])
                beside.append(shapely.Point(ob.center_m[0], ob.center_m[1]).buffer(outer + 20.0))
        near = left.intersection(shapely.union_all(beside)).area if beside else 0.0
        out[area.id] = ShapelyCoverage(target.intersection(one).area / target.area,
                                       target.intersection(both).area / target.area, left.area, near)
    return out


@dataclass(frozen=True)
class FollowupRun:
    scenario: str
    gaps: int  # gaps in the first flight's report
    keep_out_gaps: int
    pieces: int  # follow-up areas
    followup_makespan_s: float | None  # None: nothing to re-fly
    areas: dict[str, CombinedCoverage]
    followup_safety_violations: int
    independent: dict[str, ShapelyCoverage] = None  # type: ignore[assignment]

    @property
    def worst_first(self) -> float:
        return min((c.first for c in self.areas.values()), default=1.0)

    @property
    def worst_combined(self) -> float:
        return min((c.combined for c in self.areas.values()), default=1.0)

    @property
    def worst_of_reachable(self) -> float:
        return min((c.combined_of_reachable for c in self.areas.values()), default=1.0)

    @property
    def unmapped_m2(self) -> tuple[float, float]:
        """Mappable ground left unmapped: after the first flight, after the follow-up."""
        return (sum((1.0 - c.first) * c.mappable_m2 for c in self.areas.values()),
                sum(c.unmapped_m2 for c in self.areas.values()))

    @property
    def near_obstacle_share(self) -> float:
        """How much of the ground left unmapped after the follow-up lies near an obstacle."""
        left = sum(c.unmapped_m2 for c in self.areas.values())
        return 0.0 if left == 0 else sum(c.unmapped_near_obstacles_m2 for c in self.areas.values()) / left

    @property
    def below_target(self) -> list[str]:
        """Areas under :data:`TARGET` of their reachable part after the follow-up."""
        return sorted(a for a, c in self.areas.items() if c.combined_of_reachable < TARGET)


def followup_run(
    scenario: Scenario, first: SimResult, *, generations: int = DEFAULT_PREPLAN_GENERATIONS,
    params: SimParams | None = None, rings: bool = True,
) -> FollowupRun:
    """Re-fly ``first``'s gaps (see the module doc) and measure the coverage of both flights."""
    report = build_report(first)
    gaps = [g for a in report["areas"].values() for g in a["gaps"]]
    keep_out = sum(1 for g in gaps if g["reason"] == "keep_out")
    try:
        follow = followup_scenario(scenario, report, rings=rings)
    except ScenarioError:  # no gaps, or nothing that can be re-flown
        return FollowupRun(scenario.name, len(gaps), keep_out, 0, None, combined_coverage(first, first), 0,
                           shapely_coverage(first, None))
    plan, _ = preplan(follow.scenario, seed=scenario.seed, generations=generations)
    fac = factory_for(follow.scenario, True)
    second = FleetSim(follow.scenario, plan, seed=scenario.seed, params=params, agent_factory=fac,
                      agent_kind=fac.agent_kind).run()
    rep2 = build_report(second)
    return FollowupRun(scenario.name, len(gaps), keep_out, len(follow.scenario.areas),
                       float(rep2["makespan_s"]), combined_coverage(first, second),
                       int(rep2["safety_violations"]), shapely_coverage(first, second))


FirstFlight = tuple[Scenario, SimResult, int]
"""A flown first mission: its scenario, the flight, the GA generations its follow-up is planned with."""


def builtin_first(name: str, generations: int = DEFAULT_PREPLAN_GENERATIONS) -> FirstFlight:
    sc = resolve_scenario(name)
    return sc, simulate(sc, preplan_generations=generations, agent_factory=factory_for(sc, True)), generations


def safety_first(index: int, config: SafetyConfig | None = None) -> FirstFlight:
    cfg = config or SafetyConfig()
    sc, plan = safety_scenario(cfg, index)
    fac = factory_for(sc, True)
    return sc, FleetSim(sc, plan, seed=sc.seed, agent_factory=fac, agent_kind=fac.agent_kind).run(), \
        cfg.generations


def adversarial_first(family: str, index: int, generations: int = 40) -> FirstFlight:
    sc = adversarial_scenario(family, index)
    return sc, simulate(sc, preplan_generations=generations, agent_factory=factory_for(sc, True)), generations


def builtin_run(name: str, generations: int = DEFAULT_PREPLAN_GENERATIONS, rings: bool = True) -> FollowupRun:
    sc, first, gens = builtin_first(name, generations)
    return followup_run(sc, first, generations=gens, rings=rings)


def safety_run(index: int, config: SafetyConfig | None = None, rings: bool = True) -> FollowupRun:
    sc, first, gens = safety_first(index, config)
    return followup_run(sc, first, generations=gens, rings=rings)


def independent_table(runs: Sequence[FollowupRun]) -> str:
    """Per run, the worst area by the shapely measure (of the fleet-reachable part)."""
    rows = ["| scenario | worst area first (shapely, of reachable) | after follow-up | left m^2 "
            "| of it beside an obstacle |", "|---|---|---|---|---|"]
    for r in runs:
        ind = r.independent or {}
        if not ind:
            continue
        w1 = min(c.first for c in ind.values())
        w2 = min(c.combined for c in ind.values())
        left = sum(c.left_m2 for c in ind.values())
        near = sum(c.left_beside_m2 for c in ind.values())
        rows.append(f"| {r.scenario} | {w1:.4f} | {w2:.4f} | {left:.0f} | "
                    f"{0 if left == 0 else 100 * near / left:.0f} % |")
    firsts = [min(c.first for c in r.independent.values()) for r in runs if r.independent]
    afters = [min(c.combined for c in r.independent.values()) for r in runs if r.independent]
    if firsts:
        rows.append(f"\n{len(firsts)} runs. Worst area first flight: min {min(firsts):.4f}, median "
                    f"{float(np.median(firsts)):.4f}; after the follow-up: min {min(afters):.4f}, median "
                    f"{float(np.median(afters)):.4f}; runs with every area >= 0.995 after: "
                    f"{sum(a >= TARGET for a in afters)} of {len(afters)}.")
    return "\n".join(rows)


def table(runs: Sequence[FollowupRun]) -> str:
    """A markdown table of the runs."""
    head = ("| scenario | gaps (keep-out) | follow-up areas | follow-up makespan s | worst area: first "
            "| after | of reachable | areas < 0.995 of reachable "
            "| unmapped m^2: first -> after "
            "| of it near obstacles | follow-up safety violations |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|")
    rows = [head]
    for r in runs:
        mk = "-" if r.followup_makespan_s is None else f"{r.followup_makespan_s:.0f}"
        below = ", ".join(r.below_target) or "-"
        rows.append(f"| {r.scenario} | {r.gaps} ({r.keep_out_gaps}) | {r.pieces} | {mk} "
                    f"| {r.worst_first:.4f} | {r.worst_combined:.4f} | {r.worst_of_reachable:.4f} | {below} "
                    f"| {r.unmapped_m2[0]:.0f} -> {r.unmapped_m2[1]:.0f} "
                    f"| {100 * r.near_obstacle_share:.0f} % | {r.followup_safety_violations} |")
    return "\n".join(rows)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.sim_followup",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--builtin", action="append", default=None, metavar="NAME",
                    help="a built-in scenario (repeatable; default paper-4x12 unless --safety)")
    ap.add_argument("--safety", type=int, default=0, metavar="N", help="comap-sim safety's scenarios")
    ap.add_argument("--first", type=int, default=0, metavar="K", help="the first safety scenario")
    ap.add_argument("--adversarial", action="append", default=[], metavar="FAMILY:N[@K]",
                    help="N scenarios of a common.adversarial family from index K (default 0; repeatable)")
    ap.add_argument("--no-rings", action="store_true",
                    help="the follow-up without rings round obstacles and without known obstacles")
    ap.add_argument("--compare", action="store_true",
                    help="both follow-ups of each first flight: without rings (first table), with")
    args = ap.parse_args(argv)
    variants = [False, True] if args.compare else [not args.no_rings]
    names = args.builtin if args.builtin is not None else (
        [] if args.safety or args.adversarial else ["paper-4x12"])
    jobs: list[tuple[Callable[..., FirstFlight], tuple[Any, ...]]] = [(builtin_first, (n,)) for n in names]
    jobs += [(safety_first, (k,)) for k in range(args.first, args.first + max(0, args.safety))]
    for spec in args.adversarial:
        fam, _, count = spec.partition(":")
        n, _, start = count.partition("@")
        jobs += [(adversarial_first, (fam, k)) for k in range(int(start or 0), int(start or 0) + int(n or 1))]
    runs: dict[bool, list[FollowupRun]] = {v: [] for v in variants}
    for job, job_args in jobs:
        sc, first, gens = job(*job_args)
        for rings in variants:
            run = followup_run(sc, first, generations=gens, rings=rings)
            runs[rings].append(run)
            ind = run.independent or {}
            print(f"{run.scenario} ({'rings' if rings else 'no rings'}): worst area first "
                  f"{min((c.first for c in ind.values()), default=1.0):.4f}, after "
                  f"{min((c.combined for c in ind.values()), default=1.0):.4f} (shapely, of reachable)",
                  file=sys.stderr, flush=True)
    for rings in variants:
        if len(variants) > 1:
            print(f"\n### follow-up {'with' if rings else 'without'} rings\n")
        print(table(runs[rings]))
        print()
        print(independent_table(runs[rings]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
