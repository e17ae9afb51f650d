"""Coverage after a follow-up: fly a scenario, re-fly its report's gaps, measure both flights together.

:func:`followup_run` takes a finished first flight, builds the follow-up scenario from its report
(``gcs.followup``: the gaps' convex pieces, keep-outs left out), pre-plans it with the GA, flies it
with the same agents (trajectory correction on: the pre-planner does not avoid obstacles) and
measures each original area's coverage after both flights on the first flight's raster
(:func:`sitl_mock.report.combined_coverage`).

``python -m experiments.sim_followup [--builtin NAME] [--safety N] [--first K]`` prints the table for the
built-in scenario and for ``comap-sim safety``'s scenarios (obstacles across the plan's lines).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass

from common.errors import ScenarioError
from common.scenario import resolve_scenario
from common.types import Scenario
from experiments.runs import DEFAULT_PREPLAN_GENERATIONS, preplan, simulate
from experiments.sim_safety import SafetyConfig, factory_for, safety_scenario
from gcs.followup import followup_scenario
from sitl_mock.fleetsim import FleetSim, SimParams, SimResult
from sitl_mock.report import CombinedCoverage, build_report, combined_coverage

TARGET = 0.995
"""The coverage a follow-up aims for, per area, of the part of the mappable ground physics allows."""


@dataclass(frozen=True)
class FollowupRun:
    scenario: str
    gaps: int  # gaps in the first flight's report
    keep_out_gaps: int
    pieces: int  # follow-up areas
    followup_makespan_s: float | None  # None: nothing to re-fly
    areas: dict[str, CombinedCoverage]
    followup_safety_violations: int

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
    params: SimParams | None = None,
) -> FollowupRun:
    """Re-fly ``first``'s gaps (see the module doc) and measure the coverage of both flights."""
    report = build_report(first)
    gaps = [g for a in report["areas"].values() for g in a["gaps"]]
    keep_out = sum(1 for g in gaps if g["reason"] == "keep_out")
    try:
        follow = followup_scenario(scenario, report)
    except ScenarioError:  # no gaps, or nothing that can be re-flown
        return FollowupRun(scenario.name, len(gaps), keep_out, 0, None, combined_coverage(first, first), 0)
    plan, _ = preplan(follow.scenario, seed=scenario.seed, generations=generations)
    fac = factory_for(follow.scenario, True)
    second = FleetSim(follow.scenario, plan, seed=scenario.seed, params=params, agent_factory=fac,
                      agent_kind=fac.agent_kind).run()
    rep2 = build_report(second)
    return FollowupRun(scenario.name, len(gaps), keep_out, len(follow.scenario.areas),
                       float(rep2["makespan_s"]), combined_coverage(first, second),
                       int(rep2["safety_violations"]))


def builtin_run(name: str, generations: int = DEFAULT_PREPLAN_GENERATIONS) -> FollowupRun:
    sc = resolve_scenario(name)
    first = simulate(sc, preplan_generations=generations, agent_factory=factory_for(sc, True))
    return followup_run(sc, first, generations=generations)


def safety_run(index: int, config: SafetyConfig | None = None) -> FollowupRun:
    cfg = config or SafetyConfig()
    sc, plan = safety_scenario(cfg, index)
    fac = factory_for(sc, True)
    first = FleetSim(sc, plan, seed=sc.seed, agent_factory=fac, agent_kind=fac.agent_kind).run()
    return followup_run(sc, first, generations=cfg.generations)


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
    args = ap.parse_args(argv)
    names = args.builtin if args.builtin is not None else ([] if args.safety else ["paper-4x12"])
    runs = [builtin_run(n) for n in names]
    runs += [safety_run(k) for k in range(args.first, args.first + max(0, args.safety))]
    print(table(runs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
