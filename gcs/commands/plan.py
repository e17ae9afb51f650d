"""``comap-gcs plan SCENARIO``: pre-plan a scenario with the GA (docs/preplan.md).

Shows a progress bar while it searches (on stderr), then a table per vehicle and the makespan against
the lower bound (stdout). ``-o`` writes the plan file, ``--plot`` the map and Gantt chart,
``--export-costs`` the cost model the GA searched on (for other solvers). An infeasible scenario (an
area no vehicle may map, an endurance too short) ends with the reason and exit code 2.

``--json`` prints, instead of the table, one JSON document (:func:`plan_json_summary`; docs/plan.md
"comap-gcs plan --json"): the makespan, the bound, the search's statistics and per vehicle its areas in
order, distance, flight time and time per line kind; the plan file itself is still ``-o``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from common.errors import Fault, ScenarioError
from common.fileio import refuse_clobber, write_atomic
from common.inputs import load_json, read_bounded
from common.limits import MAX_PLAN_BYTES
from common.plan import Plan
from common.planfile import plan_to_text
from common.scenario import resolve_scenario, scenario_to_yaml
from common.types import Scenario
from gcs.followup import followup_scenario
from gcs.preplan.api import DEFAULT_STAGNATION, DEFAULT_TIME_LIMIT_S, check_feasible, plan_problem, prepare
from gcs.preplan.costs import write_costs
from gcs.preplan.problem import CostModelTimeout
from gcs.preplan.report import plan_table, summary_line


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "plan",
        help="pre-plan a scenario (GA): who maps which area, in which order",
        description="Pre-plan a scenario with the genetic algorithm and print the plan per vehicle. "
        "Exit 2 if the scenario is invalid or infeasible.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenario", metavar="SCENARIO", help="scenario YAML, builtin:NAME, or a built-in name")
    p.add_argument("-o", "--output", type=Path, default=None, help="write the plan file (JSON) here")
    p.add_argument("--seed", type=int, default=None, help="GA seed (default: the scenario's seed)")
    p.add_argument("--time-limit", type=float, default=DEFAULT_TIME_LIMIT_S, metavar="S",
                   help="time limit of the whole command, seconds: the cost model must be done by then "
                        f"(else exit 2) and the search stops then (default {DEFAULT_TIME_LIMIT_S:g})")
    p.add_argument("--generations", type=int, default=None, metavar="N",
                   help="stop after N generations (with a seed: a reproducible plan whatever the machine)")
    p.add_argument("--stagnation", type=int, default=DEFAULT_STAGNATION, metavar="N",
                   help=f"stop after N generations without improvement (default {DEFAULT_STAGNATION})")
    p.add_argument("--plot", type=Path, default=None, metavar="PNG", help="draw the map and Gantt chart")
    p.add_argument("--export-costs", type=Path, default=None, metavar="JSON",
                   help="write the cost model (mapping and transit times) for other solvers")
    p.add_argument("--airframes", metavar="DIR", action="append", type=Path, default=None,
                   help="directory of airframe profiles (repeatable)")
    p.add_argument("--gaps", type=Path, default=None, metavar="REPORT",
                   help="plan a follow-up that re-flies the gaps of this run report (comap-sim run --report) "
                   "of SCENARIO; the follow-up scenario is written too (--gaps-scenario)")
    p.add_argument("--gaps-scenario", type=Path, default=None, metavar="YAML",
                   help="where to write the follow-up scenario (default: beside -o, NAME.scenario.yaml)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true",
                   help="print a JSON summary of the plan (stdout) instead of the table; no progress bar")
    p.set_defaults(func=run)


EPILOG = """examples:
  comap-gcs plan builtin:paper-4x12 -o plan.json --plot plan.png
  comap-gcs plan site.yaml -o plan.json --seed 7 --generations 200
  comap-gcs plan site.yaml -o plan.json --json > plan-summary.json
  comap-gcs plan site.yaml --gaps report.json -o followup.json
"""
JSON_VERSION = 1


def plan_json_summary(plan: Plan, *, output: Path | None, plot: Path | None) -> dict[str, Any]:
    """``plan --json``: a stable shape (extended, never broken)."""
    meta = plan.metadata
    search = {k: meta[k] for k in ("generations", "evaluations", "search_time_s", "stop_reason",
                                   "greedy_makespan_s", "cost_model_time_s", "time_limit_s") if k in meta}
    return {
        "version": JSON_VERSION, "scenario": plan.scenario, "seed": plan.seed,
        "makespan_s": round(plan.makespan_s, 3), "lower_bound_s": round(plan.lower_bound_s, 3),
        "search": search,
        "vehicles": [{"id": vid, "tasks": list(vp.tasks), "distance_m": round(vp.length_m, 1),
                      "flight_time_s": round(vp.flight_time_s, 3),
                      "time_by_kind_s": {k: round(v, 3) for k, v in vp.times_by_kind_s.items()}}
                     for vid, vp in plan.vehicles.items()],
        "output": None if output is None else str(output), "plot": None if plot is None else str(plot),
    }


def _positive_or_none(x: float | int | None, name: str) -> None:
    if x is not None and not (math.isfinite(float(x)) and x > 0):
        raise argparse.ArgumentTypeError(f"{name} must be > 0, got {x}")


def scenario_metadata(scenario: Scenario, source: str) -> dict[str, Any]:
    """What ``show`` and ``export`` need besides the lines: the areas, the region, where it came from."""
    return {
        "scenario_source": source,
        "region": [scenario.region.width_m, scenario.region.height_m],
        "areas": {a.id: [[round(x, 3), round(y, 3)] for x, y in a.polygon_m] for a in scenario.areas},
    }


def run(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    err = Console(stderr=True)
    try:
        _positive_or_none(args.time_limit, "--time-limit")
        _positive_or_none(args.generations, "--generations")
        _positive_or_none(args.stagnation, "--stagnation")
    except argparse.ArgumentTypeError as exc:
        err.print(f"error: {exc}")
        return 2
    inputs = [Path(args.scenario)] if Path(args.scenario).exists() else []
    if args.gaps is not None:
        inputs.append(args.gaps)
    outputs = [(args.output, "-o"), (args.plot, "--plot"), (args.export_costs, "--export-costs")]
    if args.gaps is not None:
        outputs.append((followup_scenario_path(args.output, args.gaps_scenario), "--gaps-scenario"))
    for out_path, flag in outputs:
        if out_path is not None:
            refuse_clobber(out_path, inputs, flag)
    scenario = resolve_scenario(args.scenario, airframe_dirs=args.airframes)
    source = str(args.scenario)
    followup: dict[str, Any] | None = None
    if args.gaps is not None:
        scenario, source, followup = _followup(args, scenario, err)
    elif args.gaps_scenario is not None:
        err.print("error: --gaps-scenario: only with --gaps REPORT")
        return 2
    seed = scenario.seed if args.seed is None else args.seed
    deadline = t_start + args.time_limit
    t0 = time.perf_counter()
    try:
        with err.status("laying coverage lines and computing transit costs", spinner="dots"):
            problem = prepare(scenario, exact_pairs=None if args.export_costs is not None else "default",
                              should_stop=lambda: time.perf_counter() > deadline)
    except CostModelTimeout:
        raise CostModelTimeout(
            f"the cost model of {len(scenario.vehicles)} vehicles x {len(scenario.areas)} areas did not "
            "finish "
            f"within --time-limit {args.time_limit:g} s; raise --time-limit") from None
    built_s = time.perf_counter() - t0
    remaining_s = deadline - time.perf_counter()
    if remaining_s <= 0.0:
        raise CostModelTimeout(
            f"the cost model took {built_s:.1f} s, all of --time-limit {args.time_limit:g} s; raise "
            "--time-limit")
    if args.export_costs is not None:
        write_costs(problem.costs, args.export_costs)
        err.print(f"cost model written to {args.export_costs}")
    check_feasible(problem.costs)  # InfeasibleError -> cli: exit 2 with the reasons

    columns = (
        TextColumn("[bold]GA[/] {task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=err, transient=True, disable=args.quiet or args.json) as bar:
        task = bar.add_task("starting", total=1.0)

        def progress(gen: int, best_s: float, frac: float) -> None:
            if gen % 5 == 0 or frac >= 1.0:
                bar.update(task, completed=frac, description=f"gen {gen:5d}  best makespan {best_s:8.1f} s")

        plan, stats = plan_problem(
            problem, seed=seed, time_limit_s=remaining_s, max_generations=args.generations,
            stagnation_generations=args.stagnation, progress=progress, cost_model_time_s=built_s,
        )
    plan = replace(plan, metadata={**plan.metadata, **scenario_metadata(scenario, source),
                                   "cost_model_time_s": round(built_s, 3), "time_limit_s": args.time_limit,
                                   **({"followup": followup} if followup is not None else {})})
    out = stdout_console()
    if not args.json:
        out.print(plan_table(plan))
        out.print(summary_line(plan))
        n_v, n_a = len(scenario.vehicles), len(scenario.areas)
        out.print(f"cost model: {n_v} vehicles x {n_a} areas in {built_s:.1f} s")
    if args.output is not None:
        write_plan(plan, args.output)
        if not args.json:
            out.print(f"plan written to {args.output}")
    if args.plot is not None:
        # deferred: matplotlib (~0.5 s), only with --plot
        from gcs.draw import areas_from_metadata, save_plan_figure

        areas, region = areas_from_metadata(plan)
        save_plan_figure(plan, args.plot, areas, region)
        if not args.json:
            out.print(f"plot written to {args.plot}")
    if args.json:
        print(json.dumps(plan_json_summary(plan, output=args.output, plot=args.plot), indent=2))
    return 0


def followup_scenario_path(output: Path | None, gaps_scenario: Path | None) -> Path | None:
    """Where ``--gaps`` writes the follow-up scenario: ``--gaps-scenario``, else beside the plan
    (``followup.json`` -> ``followup.scenario.yaml``)."""
    if gaps_scenario is not None:
        return gaps_scenario
    return None if output is None else output.with_name(f"{output.stem}.scenario.yaml")


def _followup(args: argparse.Namespace, scenario: Scenario, err: Console
              ) -> tuple[Scenario, str, dict[str, Any]]:
    """The follow-up scenario of ``--gaps REPORT`` (written to its path), its source, the plan's note."""
    path = followup_scenario_path(args.output, args.gaps_scenario)
    if path is None:
        raise ScenarioError([Fault("--gaps", "needs -o PLAN or --gaps-scenario YAML: the follow-up "
                                             "scenario is written to a file")])
    raw, why = read_bounded(args.gaps, MAX_PLAN_BYTES, "run report")
    if raw is None:
        raise ScenarioError([Fault("--gaps", why)])
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ScenarioError([Fault("--gaps", f"{args.gaps}: not a text file")]) from None
    report, problems = load_json(text, str(args.gaps))
    if problems:
        raise ScenarioError([Fault("--gaps", problems[0])])
    follow = followup_scenario(scenario, report, airframe_dirs=args.airframes)
    header = f"# follow-up of {scenario.name}: the gaps of {args.gaps.name} (comap-gcs plan --gaps)\n"
    write_atomic(path, header + scenario_to_yaml(follow.scenario))
    for note in follow.notes:
        err.print(f"note: {note}")
    n = len(follow.scenario.areas)
    err.print(f"follow-up scenario: {n} area{'s' if n != 1 else ''} re-flying {len(follow.gaps)} gaps, "
              f"written to {path}")
    return follow.scenario, str(path), follow.metadata(str(args.gaps))


def stdout_console() -> Console:
    """stdout, wide enough for the table when it is a file or a pipe (rich assumes 80 columns)."""
    con = Console()
    return con if con.is_terminal else Console(width=160)


def write_plan(plan: Plan, path: Path) -> None:
    write_atomic(path, plan_to_text(plan))
