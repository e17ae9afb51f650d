"""``comap-sim``: the in-process fleet simulator's command line (thin: parse, call, map errors to exit codes).

::

    comap-sim run SCENARIO [--valuation global|marginal] [--seed N] [--report out.json] [--plot DIR]
                           [--gaps-geojson gaps.geojson] [--geojson run.geojson] [--plan plan.json]
                           [--preplan-time S] [--preplan-generations N] [--dt S] [--loss P] [--time-cap S]
    comap-sim batch DIR|FILE ... --output results.jsonl [--valuation global|marginal|both] [--jobs N]
    comap-sim table1 [--seeds N] [--output docs/EXPERIMENTS.md] [--jobs N]
    comap-sim safety [--scenarios 20] [--first 0] [--output docs/EXPERIMENTS.md] [--jobs N]
    comap-sim soak [--scenarios N] [--jobs J] [--family F ...] [--seed S] [--output docs/EXPERIMENTS.md]
                   [--jsonl results.jsonl] [--preplan-generations N] [--budget S] [--wall-budget S]

``run`` and ``batch`` take ``--no-correction``: the agents fly their plans blindly (Fig. 9 baseline);
``--no-launch-slots``: vehicles that share a launch site all start at t = 0 (``SimParams.launch_sequence``);
``--upload-s S``: each mission upload takes ``S`` fleet seconds (``SimParams.upload_s``).

``run``, ``safety`` and ``soak`` take ``--profile NAME|FILE``: every vehicle's parameters from that
profile (companion.params; default: the shipped profile of each vehicle's airframe kind).

``SCENARIO`` is a path, ``builtin:NAME`` or a built-in's name. Bad input (an invalid scenario, a
missing file, an infeasible pre-plan, a bad option) prints one ``error:`` line per fault to stderr and
exits 2.
"""

from __future__ import annotations

import argparse
import functools
import math
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from common.adversarial import FAMILIES
from common.cli_options import add_deprecated_alias, run_command
from common.errors import ComapError, ScenarioError
from common.fileio import atomic_open, refuse_clobber
from common.gaps import gaps_geojson
from common.geojson import mission_geojson, track_features
from common.planfile import read_plan
from common.scenario import resolve_scenario
from common.types import Scenario
from common.version import add_version_argument
from companion.params import Profile, load_profile
from experiments import soak
from experiments.runs import DEFAULT_PREPLAN_GENERATIONS, simulate
from experiments.sim_safety import SafetyConfig, factory_for, save_min_distance, timed_safety
from experiments.sim_table1 import timed_table1
from experiments.soak import DEFAULT_BUDGET_CPU_S, DEFAULT_BUDGET_WALL_FACTOR, DEFAULT_GENERATIONS
from sitl_mock.faults import Faults, parse_fail, parse_partition, parse_restart
from sitl_mock.fleetsim import VALUATIONS, SimParams
from sitl_mock.report import build_report, report_line, write_report
from sitl_mock.sim_flight import ACTIVITY_NAMES


class UsageError(ComapError):
    """A bad command-line value."""


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return v


def _budget(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"must be >= 0 (0: no budget), got {text}")
    return v


def _fraction(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 <= v < 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1), got {text}")
    return v


def _int_from(low: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``low``."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {text}")
        return v

    return parse


_count = _int_from(1)
_index = _int_from(0)


def _fault(parse: Callable[[str], Any]) -> Callable[[str], Any]:
    """An argparse type from a :mod:`sitl_mock.faults` parser (a bad value: exit 2 naming the option)."""
    def typed(text: str) -> Any:
        try:
            return parse(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc).split(": ", 1)[-1]) from None

    typed.__name__ = parse.__name__.removeprefix("parse_")
    return typed


def _sim_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=_index, default=None, help="seed of the run (default: the scenario's)")
    p.add_argument(
        "--no-correction",
        action="store_true",
        help="fly the plan blindly: no joint trajectory correction (the paper's Fig. 9 baseline)",
    )
    p.add_argument(
        "--preplan-time",
        type=_positive,
        default=None,
        metavar="S",
        help="stop the GA pre-plan after S seconds as well (not repeatable across machines)",
    )
    p.add_argument(
        "--preplan-generations",
        type=_count,
        default=DEFAULT_PREPLAN_GENERATIONS,
        metavar="N",
        help=f"GA generations of the pre-plan (default {DEFAULT_PREPLAN_GENERATIONS})",
    )
    p.add_argument(
        "--dt", type=_positive, default=0.5, metavar="S", help="simulation time step (default 0.5)"
    )
    p.add_argument(
        "--agent-period",
        type=_positive,
        default=1.0,
        metavar="S",
        help="agent step period (default 1.0, at least --dt)",
    )
    p.add_argument("--loss", type=_fraction, default=0.0, metavar="P", help="message loss probability")
    p.add_argument("--delay", type=float, default=0.0, metavar="S", help="message delay (s)")
    p.add_argument(
        "--time-cap",
        type=_positive,
        default=None,
        metavar="S",
        help="stop at this simulated time (default: twice the longest endurance)",
    )
    p.add_argument(
        "--no-launch-slots",
        action="store_true",
        help="vehicles that share a launch site all start at t = 0 instead of at their slots (to show "
        "what the slots prevent)",
    )
    p.add_argument(
        "--upload-s",
        type=float,
        default=0.0,
        metavar="S",
        help="fleet seconds each mission upload takes (default 0: at once); the vehicle flies on meanwhile",
    )


def _params(args: argparse.Namespace) -> SimParams:
    if args.delay < 0 or not math.isfinite(args.delay):
        raise UsageError(f"--delay: must be >= 0, got {args.delay}")
    if args.upload_s < 0 or not math.isfinite(args.upload_s):
        raise UsageError(f"--upload-s: must be >= 0, got {args.upload_s}")
    if args.agent_period < args.dt:
        raise UsageError(f"--agent-period: must be >= --dt ({args.dt}), got {args.agent_period}")
    return SimParams(
        dt_s=args.dt,
        agent_period_s=args.agent_period,
        comm_loss=args.loss,
        comm_delay_s=args.delay,
        time_cap_s=args.time_cap,
        launch_sequence=not args.no_launch_slots,
        upload_s=args.upload_s,
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="comap-sim", description="comap in-process fleet simulator")
    add_version_argument(parser)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="pre-plan and fly one scenario; write the run report and plots")
    p.add_argument("scenario", metavar="SCENARIO", help="scenario YAML, builtin:NAME, or a built-in name")
    p.add_argument("--valuation", choices=VALUATIONS, default="global")
    p.add_argument("--report", type=Path, default=None, metavar="FILE", help="write the run report (JSON)")
    p.add_argument(
        "--plot", type=Path, default=None, metavar="DIR", help="write map, Gantt and coverage PNGs"
    )
    p.add_argument("--gaps-geojson", type=Path, default=None, metavar="FILE",
                   help="write the areas' unmapped ground (the report's gaps) as GeoJSON (WGS84)")
    p.add_argument("--geojson", type=Path, default=None, metavar="FILE",
                   help="write the scenario, plan lines, flown tracks, gaps and photos as one GeoJSON "
                        "(WGS84)")
    p.add_argument("--plan", type=Path, default=None, metavar="FILE",
                   help="fly this plan file (comap-gcs plan -o) instead of pre-planning")
    p.add_argument("--fail", action="append", type=_fault(parse_fail), default=[], metavar="VEHICLE@T",
                   help="lose the vehicle and its companion at fleet time T s (repeatable)")
    p.add_argument("--restart", action="append", type=_fault(parse_restart), default=[],
                   metavar="VEHICLE@T+D",
                   help="stop the companion at T s (its vehicle flies on) and start it again D s later from "
                        "its state journal (repeatable)")
    p.add_argument("--partition", action="append", type=_fault(parse_partition), default=[],
                   metavar="START:END:G1/G2", help="split the mesh into groups (U1,U2/U3,U4) from START to "
                                                   "END s (repeatable)")
    _sim_options(p)
    _add_profile(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("batch", help="run many scenarios; one report per line")
    p.add_argument("inputs", nargs="+", metavar="DIR|FILE", help="scenario files, or directories of *.yaml")
    p.add_argument(
        "-o", "--output", dest="out", type=Path, required=True, metavar="FILE",
        help="results, one JSON report per line"
    )
    add_deprecated_alias(p, "--out", "--output")
    p.add_argument("--valuation", choices=(*VALUATIONS, "both"), default="global")
    p.add_argument("--jobs", type=_count, default=1, metavar="N", help="parallel processes")
    _sim_options(p)
    p.set_defaults(func=cmd_batch)

    p = sub.add_parser(
        "table1", help="the paper's Table 1: global vs marginal on random paper-like scenarios"
    )
    p.add_argument("--seeds", type=_count, default=3, metavar="N", help="scenarios per key-target count")
    p.add_argument("-o", "--output", dest="out", type=Path, default=Path("docs/EXPERIMENTS.md"),
                   metavar="FILE")
    add_deprecated_alias(p, "--out", "--output")
    p.add_argument("--jobs", type=_count, default=1, metavar="N", help="parallel processes")
    p.add_argument("--preplan-generations", type=_count, default=DEFAULT_PREPLAN_GENERATIONS, metavar="N")
    p.add_argument("--correction", action="store_true",
                   help="agents apply the joint trajectory correction (default off)")
    p.set_defaults(func=cmd_table1)

    p = sub.add_parser(
        "safety", help="Safe flight: obstacles on the pre-plan's lines, with and without joint correction"
    )
    p.add_argument("--scenarios", type=_count, default=20, metavar="N", help="random scenarios (default 20)")
    p.add_argument("--first", type=_index, default=0, metavar="K",
                   help="the first scenario: safety-sK (default 0; --first 20 --scenarios 80: s20 to s99)")
    p.add_argument("-o", "--output", dest="out", type=Path, default=Path("docs/EXPERIMENTS.md"),
                   metavar="FILE")
    add_deprecated_alias(p, "--out", "--output")
    p.add_argument("--jobs", type=_count, default=1, metavar="N", help="parallel processes")
    p.add_argument("--preplan-generations", type=_count, default=DEFAULT_PREPLAN_GENERATIONS, metavar="N")
    _add_profile(p)
    p.set_defaults(func=cmd_safety)

    p = sub.add_parser(
        "soak", help="fly adversarial scenarios by family and count invariant violations per family"
    )
    p.add_argument("--scenarios", type=_count, default=len(FAMILIES), metavar="N",
                   help=f"runs, spread evenly over the families (default {len(FAMILIES)}: one each)")
    p.add_argument("--jobs", type=_count, default=1, metavar="N", help="parallel processes")
    p.add_argument("--family", action="extend", nargs="+", choices=tuple(FAMILIES), default=None, metavar="F",
                   help="only these families (default all: " + ", ".join(FAMILIES) + ")")
    p.add_argument("--seed", type=_index, default=0, metavar="S", help="seed of the scenario set (default 0)")
    p.add_argument("-o", "--output", dest="out", type=Path, default=None, metavar="FILE",
                   help="write / replace the '## Soak' section of this markdown file")
    add_deprecated_alias(p, "--out", "--output")
    p.add_argument("--jsonl", dest="json", type=Path, default=None, metavar="FILE",
                   help="every run, one JSON line each")
    add_deprecated_alias(p, "--json", "--jsonl")
    p.add_argument("--preplan-generations", type=_count, default=DEFAULT_GENERATIONS, metavar="N",
                   help=f"GA generations of each pre-plan (default {DEFAULT_GENERATIONS})")
    p.add_argument("--replay", type=Path, default=None, metavar="FILE",
                   help="fly nothing: the table (and --output section) of the runs in an earlier "
                   "--jsonl file")
    p.add_argument("--budget", type=_budget, default=DEFAULT_BUDGET_CPU_S, metavar="S",
                   help=f"CPU seconds per run, each in a process of its own; a run over it is killed "
                        f"and counted 'slow' (default {DEFAULT_BUDGET_CPU_S:g}; 0: no budget, all in this "
                        "process)")
    p.add_argument("--wall-budget", type=_positive, default=None, metavar="S",
                   help=f"wall seconds per run (default {DEFAULT_BUDGET_WALL_FACTOR:g} x --budget)")
    _add_profile(p)
    p.set_defaults(func=cmd_soak)
    return parser


# ---- run -------------------------------------------------------------------------------------------
def ledger_counts(report: dict[str, Any]) -> str:
    """The ledger's counts in one cell: ``mapped/abandoned`` areas and rings, then key targets
    ``measured/unmeasurable/unfound`` (``-`` for a report without a ledger)."""
    ledger = report.get("ledger")
    if not isinstance(ledger, dict):
        return "-"
    n: dict[str, dict[str, int]] = {}
    for t in ledger.get("tasks", {}).values():
        kind = n.setdefault(t["kind"], {})
        kind[t["state"]] = kind.get(t["state"], 0) + 1
    a, k, g = n.get("area", {}), n.get("key_target", {}), n.get("ring", {})
    return (f"A {a.get('mapped', 0)}/{a.get('abandoned', 0)} "
            f"K {k.get('measured', 0)}/{k.get('unmeasurable', 0)}/{k.get('unfound', 0)} "
            f"R {g.get('surveyed', 0)}/{g.get('abandoned', 0)}")


def _summary_table(reports: Sequence[dict[str, Any]], title: str) -> None:
    t = Table(title=title)
    for col in (
        "scenario",
        "planner",
        "seed",
        "makespan s",
        "mean s",
        "conflicts",
        "unmeasured",
        "min cov",
        "ledger",
        "dropped",
        "safety",
        "msgs sent",
        "x real time",
    ):
        t.add_column(col, justify="left" if col in ("scenario", "planner", "ledger") else "right")
    for r in reports:
        wall = r.get("wall_time_s") or 0.0
        speed = f"{r['sim_time_s'] / wall:.0f}" if wall else "-"
        t.add_row(
            str(r["scenario"]),
            str(r["planner"]),
            str(r["seed"]),
            f"{r['makespan_s']:.0f}",
            f"{r['mean_mission_time_s']:.0f}",
            str(r["conflicts"]),
            str(r["unmeasured_key_targets"]),
            f"{r['coverage_min']:.3f}",
            ledger_counts(r),
            str(r.get("ledger", {}).get("counts", {}).get("dropped", "-")),
            str(r["safety_violations"]),
            str(r["messages"]["sent"]),
            speed,
        )
    (Console() if sys.stdout.isatty() else Console(width=160)).print(t)


def cmd_run(args: argparse.Namespace) -> int:
    inputs = [Path(args.scenario)] if Path(args.scenario).exists() else []
    if args.report is not None:
        refuse_clobber(args.report, inputs, "--report")
    if args.geojson is not None:
        refuse_clobber(args.geojson, inputs, "--geojson")
    scenario = resolve_scenario(args.scenario)
    params = _params(args)
    faults = Faults(tuple(args.fail), tuple(args.restart), tuple(args.partition))
    try:
        faults.check([v.id for v in scenario.vehicles])
    except ValueError as exc:
        print(f"comap-sim run: {exc}", file=sys.stderr)
        return 2
    plan = None if args.plan is None else _plan_for(args.plan, scenario)
    res = simulate(
        scenario,
        valuation=args.valuation,
        seed=args.seed,
        plan=plan,
        params=params,
        preplan_time_s=args.preplan_time,
        preplan_generations=args.preplan_generations,
        agent_factory=factory_for(scenario, not args.no_correction, _profile(args)),
        faults=faults,
    )
    report = build_report(res)
    if args.report is not None:
        write_report(report, args.report)
    if args.gaps_geojson is not None:
        write_report(gaps_geojson(report["areas"], scenario.origin, scenario.name), args.gaps_geojson)
    if args.geojson is not None:
        write_report(run_geojson(res, report), args.geojson)
    if args.plot is not None:
        from experiments.plots import save_run_plots  # deferred: matplotlib (~0.5 s), only with --plot

        save_run_plots(res, report, args.plot)
        if scenario.obstacles:
            save_min_distance(res, args.plot / "min_distance.png")
    _summary_table([report], f"comap-sim run {scenario.name} (agent: {report['agent']})")
    return 0


def run_geojson(res: Any, report: dict[str, Any]) -> dict[str, Any]:
    """The run as one GeoJSON FeatureCollection: scenario, planned lines, flown tracks, gaps, photos."""
    log = res.log
    tracks = track_features(log.vehicle_ids, log.t_s, log.pos_m, log.activity, ACTIVITY_NAMES,
                            res.scenario.origin, task=log.task, task_names=log.task_names)
    return mission_geojson(res.scenario, plan=res.plan, report=report, tracks=tracks,
                           name=f"{res.scenario.name} run")


def _plan_for(path: Path, scenario: Scenario) -> Any:
    """The plan file at ``path``, checked to be a plan of ``scenario`` (UsageError naming the field)."""
    plan = read_plan(path)
    if plan.scenario != scenario.name:
        raise UsageError(f"--plan: {path} is a plan of scenario {plan.scenario!r}, not {scenario.name!r}")
    missing = sorted({v.id for v in scenario.vehicles} - set(plan.vehicles))
    if missing:
        raise UsageError(f"--plan: {path} has no lines for vehicles {missing} of {scenario.name!r}")
    tasks = {a.id for a in scenario.areas} | {k.id for k in scenario.key_targets}
    unknown = sorted({ln.task for vp in plan.vehicles.values() for ln in vp.lines
                      if ln.task is not None} - tasks)
    if unknown:
        raise UsageError(f"--plan: {path} has lines for tasks {unknown} that {scenario.name!r} does not have")
    return plan


# ---- batch -----------------------------------------------------------------------------------------
def _inputs(items: Sequence[str]) -> list[Path]:
    out: list[Path] = []
    for it in items:
        p = Path(it)
        if p.is_dir():
            found = sorted([*p.glob("*.yaml"), *p.glob("*.yml")])
            if not found:
                raise UsageError(f"{it}: no *.yaml scenario in this directory")
            out.extend(found)
        else:
            out.append(p)
    return out


def _batch_job(
    scenario: Scenario,
    valuation: str,
    seed: int | None,
    params: SimParams,
    preplan_time: float | None,
    generations: int,
    correction: bool = True,
) -> dict[str, Any]:
    res = simulate(
        scenario,
        valuation=valuation,
        seed=seed,
        params=params,
        preplan_time_s=preplan_time,
        preplan_generations=generations,
        agent_factory=factory_for(scenario, correction),
    )
    return build_report(res)


def cmd_batch(args: argparse.Namespace) -> int:
    params = _params(args)
    paths = _inputs(args.inputs)
    scenarios: list[Scenario] = []
    faults: list[str] = []
    for p in paths:  # validate everything before any work starts
        try:
            scenarios.append(resolve_scenario(p))
        except ScenarioError as exc:
            faults.extend(f"{p}: {f}" for f in exc.faults)
    if faults:
        for f in faults:
            print(f"error: {f}", file=sys.stderr)
        return 2
    vals = list(VALUATIONS) if args.valuation == "both" else [args.valuation]
    jobs = [(sc, v) for sc in scenarios for v in vals]
    reports: list[dict[str, Any]] = []
    refuse_clobber(args.out, paths, "--output")
    with atomic_open(args.out) as fh:
        if args.jobs <= 1:
            for sc, v in jobs:
                correction = not args.no_correction
                rep = _batch_job(
                    sc, v, args.seed, params, args.preplan_time, args.preplan_generations, correction
                )
                fh.write(report_line(rep) + "\n")
                reports.append(rep)
        else:
            with ProcessPoolExecutor(max_workers=args.jobs) as pool:
                futs = [
                    pool.submit(
                        _batch_job,
                        sc,
                        v,
                        args.seed,
                        params,
                        args.preplan_time,
                        args.preplan_generations,
                        not args.no_correction,
                    )
                    for sc, v in jobs
                ]
                for fut in futs:
                    rep = fut.result()
                    fh.write(report_line(rep) + "\n")
                    reports.append(rep)
    _summary_table(reports, f"comap-sim batch: {len(reports)} runs -> {args.out}")
    return 0


# ---- table1 ----------------------------------------------------------------------------------------
def cmd_table1(args: argparse.Namespace) -> int:
    path, runs = timed_table1(
        args.out,
        seeds=args.seeds,
        jobs=args.jobs,
        generations=args.preplan_generations,
        progress=lambda s: print(s, file=sys.stderr),
        correction=args.correction,
    )
    print(f"wrote {path} ({len(runs)} runs)")
    return 0


def _profile(args: argparse.Namespace) -> Profile | None:
    """``--profile NAME|FILE`` loaded (ProfileError, exit 2, if it is not a valid profile); None: each
    vehicle flies the shipped profile of its airframe kind."""
    return None if args.profile is None else load_profile(args.profile)


def _add_profile(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default=None, metavar="NAME|FILE",
                   help="every vehicle's parameter profile: a shipped one (fixed_wing, multirotor) or a "
                        "YAML file (default: the shipped profile of each vehicle's airframe kind)")


# ---- safety ----------------------------------------------------------------------------------------
def cmd_safety(args: argparse.Namespace) -> int:
    config = SafetyConfig(scenarios=args.scenarios, generations=args.preplan_generations,
                          base_seed=args.first, profile=_profile(args))
    path, runs = timed_safety(args.out, config, jobs=args.jobs, progress=lambda s: print(s, file=sys.stderr))
    print(f"wrote {path} ({len(runs)} scenarios)")
    return 0


# ---- soak ------------------------------------------------------------------------------------------
def cmd_soak(args: argparse.Namespace) -> int:
    families = list(dict.fromkeys(args.family or FAMILIES))
    t0 = time.perf_counter()
    elapsed: float | None = None
    scenarios, seed = args.scenarios, args.seed
    if args.replay is not None:
        try:
            runs = soak.runs_from_jsonl(args.replay.read_text(), str(args.replay))
        except ValueError as exc:
            raise UsageError(f"--replay: {exc}") from None
        runs = [r for r in runs if r.family in families]
        scenarios, seed = len(runs), (runs[0].seed if runs else args.seed)
    else:
        profile = _profile(args)
        job = None if profile is None else functools.partial(soak.soak_job, profile=profile)
        runs = soak.run_soak(args.scenarios, families, seed=args.seed, jobs=args.jobs,
                             generations=args.preplan_generations,
                             progress=lambda r: print(soak.progress_line(r), file=sys.stderr, flush=True),
                             budget_cpu_s=args.budget or None, budget_wall_s=args.wall_budget,
                             job=job)
        elapsed = time.perf_counter() - t0
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(soak.runs_jsonl(runs))
    if args.out is not None:
        flags = f" --seed {seed}" if seed else ""
        flags += "".join(f" --family {f}" for f in args.family or ())
        command = f"comap-sim soak --scenarios {scenarios} --jobs {args.jobs}{flags}"
        if args.budget != DEFAULT_BUDGET_CPU_S:
            command += f" --budget {args.budget:g}"
        if args.wall_budget is not None:
            command += f" --wall-budget {args.wall_budget:g}"
        text = soak.soak_markdown(runs, seed=seed, generations=args.preplan_generations, jobs=args.jobs,
                                  elapsed_s=elapsed, command=command, budget_cpu_s=args.budget or None,
                                  budget_wall_s=args.wall_budget)
        soak.write_soak_section(args.out, text)
    t = Table(title=f"comap-sim soak: {len(runs)} runs (a check's cell: runs with a violation (violations))")
    for col in soak.TABLE_HEADER:
        t.add_column(col, justify="left" if col == "family" else "right")
    for cells in soak.table_rows(soak.soak_table(runs)):
        t.add_row(*cells)
    (Console() if sys.stdout.isatty() else Console(width=160)).print(t)
    if args.out is not None:
        print(f"wrote {args.out}")
    print(soak.totals_line(runs, elapsed))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    return run_command(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["build_parser", "main"]
