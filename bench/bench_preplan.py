"""Pre-planner quality and scale (docs/preplan.md).

Quality: on the built-in scenario and random scenarios of its shape (``common.generate``), the GA with
a short limit against the best of several long runs, and against the greedy insertion heuristic.
Scale: cost-model and search time as the fleet and the number of areas grow.

Quick by default (a few minutes). The long version of the issue (10 random scenarios, reference = best
of 10 runs of 60 s) is ``COMAP_BENCH_FULL=1`` or ``python -m bench.bench_preplan --full``; parts of it
can run in parallel processes (``--part i/n``) and print JSON lines; ``--markdown FILE...`` turns
those lines into the table of docs/BENCHMARKS.md's full-run section.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench.run import Row
from common.generate import random_scenario
from common.scenario import builtin_scenario
from common.types import Scenario
from gcs.preplan.api import plan_problem, prepare
from gcs.preplan.decode import Tables, decode
from gcs.preplan.greedy import greedy_genes

SECTION = "Pre-planner (GA)"


@dataclass(frozen=True)
class Config:
    n_random: int
    ga_time_s: float
    ref_runs: int
    ref_time_s: float
    scale_sizes: tuple[tuple[int, int], ...]
    scale_time_s: float


QUICK = Config(n_random=3, ga_time_s=5.0, ref_runs=2, ref_time_s=15.0,
               scale_sizes=((4, 12), (8, 25), (12, 50), (20, 100)), scale_time_s=10.0)
FULL = Config(n_random=10, ga_time_s=5.0, ref_runs=10, ref_time_s=60.0,
              scale_sizes=((4, 12), (8, 25), (12, 50), (16, 75), (20, 100)), scale_time_s=30.0)


def scenarios(n_random: int) -> list[Scenario]:
    out = [builtin_scenario("paper-4x12")]
    for i in range(n_random):
        out.append(random_scenario(np.random.default_rng(1000 + i), name=f"random-{i}", seed=i))
    return out


def quality(sc: Scenario, cfg: Config) -> dict[str, object]:
    problem = prepare(sc, workers=1)
    tables = Tables.of(problem.costs)
    greedy = float(decode(tables, *greedy_genes(tables)).makespan_s[0])
    _, short = plan_problem(problem, seed=1, time_limit_s=cfg.ga_time_s, stagnation_generations=None)
    refs = []
    for r in range(cfg.ref_runs):
        _, st = plan_problem(problem, seed=100 + r, time_limit_s=cfg.ref_time_s, stagnation_generations=None)
        refs.append(st.makespan_s)
    best = min([*refs, short.makespan_s])
    return {
        "scenario": sc.name, "ga_s": short.makespan_s, "ref_best_s": best, "greedy_s": greedy,
        "lower_bound_s": short.lower_bound_s, "gap_pct": 100.0 * (short.makespan_s / best - 1.0),
        "generations": short.generations, "ref_runs": cfg.ref_runs, "ref_time_s": cfg.ref_time_s,
    }


def scale(v_n: int, a_n: int, cfg: Config, jitter: float) -> dict[str, object]:
    f = (a_n / 12.0) ** 0.5
    sc = random_scenario(np.random.default_rng(7), n_vehicles=v_n, n_areas=a_n, width_m=4000 * f,
                         height_m=3000 * f, n_key_targets=0, n_obstacles=0, jitter=jitter, seed=1)
    t0 = time.perf_counter()
    problem = prepare(sc)
    built = time.perf_counter() - t0
    t1 = time.perf_counter()
    plan, st = plan_problem(problem, seed=1, time_limit_s=cfg.scale_time_s)
    searched = time.perf_counter() - t1
    return {
        "size": f"{v_n}x{a_n}", "jitter": jitter, "cost_model_s": built, "search_s": searched,
        "total_s": built + searched, "makespan_s": st.makespan_s, "greedy_s": st.greedy_makespan_s,
        "lower_bound_s": st.lower_bound_s, "generations": st.generations,
        "lazy_legs": not problem.costs.all_exact, "refined": problem.refined[0],
    }


def _f(d: dict[str, object], key: str) -> float:
    return float(d[key])  # type: ignore[arg-type]


def _rows(qual: list[dict[str, object]], sca: list[dict[str, object]], cfg: Config) -> list[Row]:
    rows: list[Row] = []
    ref = f"best of {cfg.ref_runs} x {cfg.ref_time_s:g} s runs and it"
    for q in qual:
        note = (f"GA {_f(q, 'ga_s'):.1f} s, best {_f(q, 'ref_best_s'):.1f} s, "
                f"greedy {_f(q, 'greedy_s'):.1f} s, bound {_f(q, 'lower_bound_s'):.1f} s")
        name = f"{q['scenario']}: GA {cfg.ga_time_s:g} s gap to {ref}"
        rows.append(Row(SECTION, name, _f(q, "gap_pct"), "%", note))
    if qual:
        gaps = [_f(q, "gap_pct") for q in qual]
        worse = sum(1 for q in qual if _f(q, "ga_s") > _f(q, "greedy_s") + 1e-6)
        rows.append(Row(SECTION, "max gap over scenarios", max(gaps), "%", f"{len(qual)} scenarios"))
        rows.append(Row(SECTION, "mean gap over scenarios", float(np.mean(gaps)), "%"))
        rows.append(Row(SECTION, "scenarios where GA is worse than greedy", float(worse), "count"))
    for sc in sca:
        note = (f"cost model {_f(sc, 'cost_model_s'):.1f} s, GA {_f(sc, 'search_s'):.1f} s "
                f"({sc['generations']} gens), makespan {_f(sc, 'makespan_s'):.0f} s, greedy "
                f"{_f(sc, 'greedy_s'):.0f} s, bound {_f(sc, 'lower_bound_s'):.0f} s")
        if sc["lazy_legs"]:
            note += f", lazy legs ({sc['refined']} refined)"
        name = f"{sc['size']} (jitter {sc['jitter']}) cost model + search"
        rows.append(Row(SECTION, name, _f(sc, "total_s"), "s", note))
    return rows


def rows() -> list[Row]:
    cfg = FULL if os.environ.get("COMAP_BENCH_FULL") else QUICK
    qual = [quality(sc, cfg) for sc in scenarios(cfg.n_random)]
    sca = [scale(v, a, cfg, 0.0) for v, a in cfg.scale_sizes]
    sca.append(scale(20, 100, cfg, 0.1))
    return _rows(qual, sca, cfg)


def quality_markdown(qual: list[dict[str, object]]) -> str:
    """A Markdown table of quality results (JSON lines of ``--what quality``), scenarios in bench order,
    with the max / mean gap and how often the GA lost to the greedy heuristic."""
    rank = {sc: k for k, sc in enumerate(["paper-4x12"] + [f"random-{i}" for i in range(100)])}
    qual = sorted(qual, key=lambda q: rank.get(str(q["scenario"]), len(rank)))
    lines = ["| scenario | GA 5 s (s) | reference best (s) | gap | greedy (s) | lower bound (s) "
             "| generations |", "|---|---:|---:|---:|---:|---:|---:|"]
    for q in qual:
        lines.append(f"| {q['scenario']} | {_f(q, 'ga_s'):.1f} | {_f(q, 'ref_best_s'):.1f} | "
                     f"{_f(q, 'gap_pct'):.2f} % | {_f(q, 'greedy_s'):.1f} | {_f(q, 'lower_bound_s'):.1f} | "
                     f"{q['generations']} |")
    gaps = [_f(q, "gap_pct") for q in qual]
    worse = sum(1 for q in qual if _f(q, "ga_s") > _f(q, "greedy_s") + 1e-6)
    within = sum(1 for g in gaps if g <= 2.0)
    lines += ["", f"{len(qual)} scenarios: max gap {max(gaps):.2f} %, mean gap {float(np.mean(gaps)):.2f} %, "
              f"{within} within 2 %; GA worse than greedy: {worse}."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_preplan")
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--part", default="0/1", help="i/n: run every n-th quality scenario from i")
    ap.add_argument("--what", choices=("quality", "scale", "all"), default="all")
    ap.add_argument("--ref-runs", type=int, default=None)
    ap.add_argument("--ref-time", type=float, default=None)
    ap.add_argument("--markdown", nargs="+", metavar="JSONL",
                    help="print the quality table of earlier --what quality outputs and exit")
    args = ap.parse_args(argv)
    if args.markdown:
        qual = [json.loads(line) for f in args.markdown
                for line in Path(f).read_text().splitlines() if line.strip()]
        print(quality_markdown(qual))
        return 0
    cfg = FULL if args.full or os.environ.get("COMAP_BENCH_FULL") else QUICK
    if args.ref_runs or args.ref_time:
        cfg = Config(cfg.n_random, cfg.ga_time_s, args.ref_runs or cfg.ref_runs,
                     args.ref_time or cfg.ref_time_s, cfg.scale_sizes, cfg.scale_time_s)
    i, n = (int(x) for x in args.part.split("/"))
    if args.what in ("quality", "all"):
        for k, sc in enumerate(scenarios(cfg.n_random)):
            if k % n == i:
                print(json.dumps(quality(sc, cfg)), flush=True)
    if args.what in ("scale", "all"):
        for v, a in cfg.scale_sizes:
            print(json.dumps(scale(v, a, cfg, 0.0)), flush=True)
        print(json.dumps(scale(20, 100, cfg, 0.1)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
