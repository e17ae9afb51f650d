"""The paper's Table 1 on our code: mean mission time, proposed ("global") vs market auction ("marginal").

Random scenarios shaped like the paper's (``common.generate.random_scenario``: 4 km x 3 km, 4 UAVs,
12 areas) with 6, 9 and 12 key targets, several seeds each. Each scenario is pre-planned once (the
pre-plan knows no key targets); then the key targets are placed where the fleet will fly
(``common.generate.key_targets_on_routes`` on the pre-plan's routes: half clustered on one vehicle's
route, the rest spread over all routes, each within the sensing reach of the route it lies by), and
both valuations fly that same pre-plan, so the only difference between a pair of runs is the
valuation. The mission time of a run is its makespan (the last vehicle home: the fleet has finished
every task); the table's "mean mission time" is its mean over the seeds.
:func:`run_table1` returns the rows; :func:`write_experiments` writes ``docs/EXPERIMENTS.md``.
"""

from __future__ import annotations

import math
import os
import platform
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from common.fileio import savefig_atomic, write_atomic
from common.generate import key_targets_on_routes, random_scenario
from common.plan import Plan
from common.types import Scenario
from companion.agent import Agent, AgentParams
from experiments.runs import DEFAULT_PREPLAN_GENERATIONS, preplan
from sitl_mock.fleetsim import FleetSim, SimParams
from sitl_mock.report import build_report

KEY_TARGET_COUNTS = (6, 9, 12)
PAPER_TABLE1 = {6: (1850.0, 2020.0), 9: (2190.0, 2890.0), 12: (2490.0, 3510.0)}
"""Mean mission time (s), proposed vs market auction, from the paper's Table 1."""


@dataclass(frozen=True)
class Run:
    key_targets: int
    seed: int
    valuation: str
    mean_mission_time_s: float
    makespan_s: float
    conflicts: int
    unmeasured: int
    unfound: int
    coverage_min: float
    safety_violations: int
    wall_time_s: float
    sim_time_s: float
    agent: str
    gantt: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)


ROUTE_STEP_M = 10.0
"""Routes handed to the key-target placement: each pre-plan sampled every this many metres."""


def plan_routes(plan: Plan, step_m: float = ROUTE_STEP_M) -> dict[str, Any]:
    """Each vehicle's pre-planned route as ``(n, 3)`` points in flight order."""
    out: dict[str, Any] = {}
    for vid, vp in plan.vehicles.items():
        d = np.append(np.arange(0.0, vp.length_m, step_m), vp.length_m)
        out[vid] = vp.poses_at(d)[:, :3]
    return out


def table1_scenario(
    n_key_targets: int, seed: int, generations: int = DEFAULT_PREPLAN_GENERATIONS
) -> tuple[Scenario, Plan]:
    """The scenario of one Table 1 cell and its pre-plan: areas, fleet and obstacles from
    ``random_scenario``, the GA pre-plan of those, then ``n_key_targets`` key targets placed on the
    pre-plan's routes (``key_targets_on_routes``, default rule). Deterministic for the arguments."""
    rng = np.random.default_rng([n_key_targets, seed, 20261])
    base = random_scenario(rng, name=f"table1-k{n_key_targets}-s{seed}", n_key_targets=0, seed=seed)
    plan, _ = preplan(base, seed=seed, generations=generations)
    sc = key_targets_on_routes(rng, base, plan_routes(plan), n_key_targets)
    return sc, plan


def agent_factory(correction: bool) -> Any:
    """The real agent (``companion.agent.Agent``) with its joint trajectory correction on or off."""
    def make(vehicle: Any, plan: Any, valuation: str, fleet: str) -> Any:
        params = AgentParams(valuation=valuation, correction=correction)
        return Agent(vehicle, plan, fleet=fleet, params=params)

    return make


def _job(
    n_key_targets: int, seed: int, generations: int, img_dir: str | None, params: SimParams,
    correction: bool = False,
) -> list[Run]:
    sc, plan = table1_scenario(n_key_targets, seed, generations)
    runs = []
    for valuation in ("global", "marginal"):
        res = FleetSim(sc, plan, valuation=valuation, seed=seed, params=params,
                       agent_factory=agent_factory(correction)).run()
        rep = build_report(res)
        gantt = None
        if img_dir is not None and seed == 0:
            from experiments.plots import plot_run_gantt, plt  # deferred: matplotlib, only with images

            fig, ax = plt.subplots(figsize=(10, 2.8))
            plot_run_gantt(
                ax,
                res,
                title=f"{n_key_targets} key targets, seed {seed}, {valuation}: "
                f"makespan {rep['makespan_s']:.0f} s, mean {rep['mean_mission_time_s']:.0f} s",
            )
            fig.tight_layout()
            path = Path(img_dir) / f"table1_k{n_key_targets}_{valuation}.png"
            savefig_atomic(fig, path, dpi=100)
            plt.close(fig)
            gantt = path.name
        runs.append(
            Run(
                key_targets=n_key_targets,
                seed=seed,
                valuation=valuation,
                mean_mission_time_s=float(rep["mean_mission_time_s"]),
                makespan_s=float(rep["makespan_s"]),
                conflicts=int(rep["conflicts"]),
                unmeasured=int(rep["unmeasured_key_targets"]),
                unfound=int(rep["unfound_key_targets"]),
                coverage_min=float(rep["coverage_min"]),
                safety_violations=int(rep["safety_violations"]),
                wall_time_s=float(rep["wall_time_s"]),
                sim_time_s=float(rep["sim_time_s"]),
                agent="companion.agent.Agent" + (" (correction on)" if correction else " (correction off)"),
                gantt=gantt,
                extra={
                    "preplan_makespan_s": float(plan.makespan_s),
                    "messages_sent": int(rep["messages"]["sent"]),
                },
            )
        )
    return runs


def run_table1(
    *,
    seeds: int = 3,
    counts: Sequence[int] = KEY_TARGET_COUNTS,
    jobs: int = 1,
    img_dir: str | Path | None = None,
    generations: int = DEFAULT_PREPLAN_GENERATIONS,
    params: SimParams | None = None,
    correction: bool = False,
    progress: Callable[[str], None] | None = None,
) -> list[Run]:
    """Every (count, seed) pair, both valuations; ``jobs`` processes."""
    p = params or SimParams()
    img = None if img_dir is None else str(img_dir)
    todo = [(k, s) for k in counts for s in range(seeds)]
    out: list[Run] = []
    if jobs <= 1:
        for k, s in todo:
            out.extend(_job(k, s, generations, img, p, correction))
            if progress:
                progress(f"k={k} seed={s} done")
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futs = [pool.submit(_job, k, s, generations, img, p, correction) for k, s in todo]
            for (k, s), f in zip(todo, futs, strict=True):
                out.extend(f.result())
                if progress:
                    progress(f"k={k} seed={s} done")
    return out


def _mean(xs: Sequence[float]) -> float:
    return float(np.mean(xs)) if xs else math.nan


MY_SECTIONS = (
    "How the experiment is set up",
    "Mean mission time (s)",
    "Every run",
    "Gantt charts (seed 0): navigation red, mapping green, maneuver yellow, close-in blue",
    "Caveats",
)
"""The ``## `` sections :func:`write_experiments` writes; any other section of the file is kept."""


def other_sections(text: str) -> str:
    """The ``## `` sections of an existing EXPERIMENTS.md that Table 1 does not write (kept as they are)."""
    kept: list[str] = []
    keep = False
    for line in text.splitlines():
        if line.startswith("## "):
            keep = line[3:].strip() not in MY_SECTIONS
        elif line.startswith("# "):
            keep = False
        if keep:
            kept.append(line)
    return "\n".join(kept).strip()


def _seed(r: Run) -> int:
    return r.seed


def _pct(worse: float, better: float) -> float:
    return (worse - better) / worse * 100.0 if worse > 0 else math.nan


def write_experiments(
    runs: Sequence[Run],
    path: str | Path,
    *,
    seeds: int,
    img_rel: str = "img",
    wall_s: float | None = None,
    command: str = "comap-sim table1",
    correction: bool = False,
) -> Path:
    """``docs/EXPERIMENTS.md``: the table beside the paper's, per-run rows, Gantt charts. Sections of an
    existing file that are not Table 1's (:data:`MY_SECTIONS`) are kept after these."""
    counts = sorted({r.key_targets for r in runs})
    agent = sorted({r.agent for r in runs})
    lines = [
        "# Experiments: the paper's Table 1 on this code",
        "",
        f"Generated by `{command}` (do not edit the Table 1 sections by hand; other sections are kept "
        "when it is re-run).",
        "",
        "## How the experiment is set up",
        "",
        "- **Scenarios.** Shaped like the paper's (`common.generate.random_scenario`: 4 km x 3 km, 4 "
        "heterogeneous UAVs from two launch sites, 12 areas, 3 obstacles), "
        f"{seeds} seed(s) for each of 6, 9 and 12 key targets.",
        f"- **Pre-plan.** GA, {DEFAULT_PREPLAN_GENERATIONS} generations, on the areas only (key targets "
        "are unknown in advance). Both valuations fly that same pre-plan: the only difference between "
        "the two runs of a seed is the valuation.",
        "- **Key targets where the fleet flies** (`common.generate.key_targets_on_routes` on the "
        "pre-plan's routes sampled every 10 m). The paper's key targets are found during flight, so "
        "each is placed at a horizontal offset of 10-70 % of the horizontal sensing reach "
        "`sqrt(R^p^2 - z^2)` of a point of some vehicle's planned route (transit, mapping or maneuver "
        "line), in a random direction: the vehicle flying that route senses it. Half of them (rounded) "
        "are clustered along one stretch (30 % of the length) of one vehicle's route, that vehicle drawn "
        "at random, so that vehicle finds them one after another (the situation in which the paper's "
        "myopic market overloads one UAV); the rest are spread over all routes, a vehicle drawn in "
        "proportion to its route length. A target is redrawn if it is within 50 m of the region's edge, "
        "within 150 m of another, or if its orbit comes within 30 m of an obstacle. Sensor: the fleet's "
        "common one, or (15 %) one only some vehicles carry.",
        "- **Flight.** The in-process simulator (`comap-sim`, dt 0.5 s, agents every 1 s, restricted "
        "communication by range, no loss). **global** is the paper's valuation (extra time + own "
        "global plan time, eqs. 3-5); **marginal** the market-auction baseline (extra time alone). "
        + ("The agents' joint trajectory correction (Alg. 2) is **on**." if correction else
           "The agents' joint trajectory correction (Alg. 2) is **off** (`--correction` turns it on): "
           "this table isolates the valuation, and safety is the subject of its own section."),
        "- **Mission time.** The paper's objective is that the fleet finishes *all* tasks sooner, so "
        "the mission time of a run is its **makespan**: the time the last vehicle is back home (from "
        "the flown tracks, docs/simulator.md). The table's *mean mission time* is the mean of the "
        "makespans over the seeds. The mean over the vehicles of each one's own time home is given "
        "as an extra column: marginal (least extra flight) tends to win that one, since it minimises "
        "the total of the detours, while global balances the load and so shortens the makespan.",
        "",
        f"Agent: `{', '.join(agent)}`. Machine: {platform.machine()}, Python {platform.python_version()}"
        + (f"; {wall_s:.0f} s wall for the whole table." if wall_s is not None else "."),
        "",
        "## Mean mission time (s)",
        "",
        "| key targets | paper: proposed | paper: market | paper: improvement | ours: global "
        "| ours: marginal | ours: improvement | seeds global / tie / marginal better "
        "| mean over vehicles g / m (improvement) | conflicts (g / m) "
        "| unmeasured g / m (never sensed) | min coverage (g / m) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for k in counts:
        g = sorted((r for r in runs if r.key_targets == k and r.valuation == "global"), key=_seed)
        m = sorted((r for r in runs if r.key_targets == k and r.valuation == "marginal"), key=_seed)
        pg, pm = PAPER_TABLE1.get(k, (math.nan, math.nan))
        sg, sm = _mean([r.makespan_s for r in g]), _mean([r.makespan_s for r in m])
        vg, vm = _mean([r.mean_mission_time_s for r in g]), _mean([r.mean_mission_time_s for r in m])
        pairs = [(a.makespan_s, b.makespan_s) for a in g for b in m if a.seed == b.seed]
        better = sum(a < b - 0.5 for a, b in pairs)
        worse = sum(a > b + 0.5 for a, b in pairs)
        lines.append(
            f"| {k} | {pg:.0f} | {pm:.0f} | {_pct(pm, pg):.1f} % | {sg:.0f} | {sm:.0f} "
            f"| {_pct(sm, sg):+.1f} % | {better} / {len(pairs) - better - worse} / {worse} "
            f"| {vg:.0f} / {vm:.0f} ({_pct(vm, vg):+.1f} %) "
            f"| {sum(r.conflicts for r in g)} / {sum(r.conflicts for r in m)} "
            f"| {sum(r.unmeasured for r in g)} / {sum(r.unmeasured for r in m)} "
            f"({sum(r.unfound for r in g)} / {sum(r.unfound for r in m)}) of {k * len(g)} "
            f"| {min(r.coverage_min for r in g):.3f} / {min(r.coverage_min for r in m):.3f} |"
        )
    summary = []
    for k in counts:
        gs = [r.makespan_s for r in runs if r.key_targets == k and r.valuation == "global"]
        ms = [r.makespan_s for r in runs if r.key_targets == k and r.valuation == "marginal"]
        paper = PAPER_TABLE1.get(k)
        ref = f" (paper: {_pct(paper[1], paper[0]):.0f} %)" if paper else ""
        summary.append(f"{k} key targets: {_pct(_mean(ms), _mean(gs)):+.1f} %{ref}")
    bad = [f"k={r.key_targets} seed {r.seed} {r.valuation}: "
           + ", ".join(x for x in (f"{r.conflicts} conflict(s)" if r.conflicts else "",
                                    f"{r.unmeasured} unmeasured" if r.unmeasured else "",
                                    f"coverage {r.coverage_min:.3f}" if r.coverage_min < 0.99 else "") if x)
           for r in sorted(runs, key=lambda r: (r.key_targets, r.seed, r.valuation))
           if r.conflicts or r.unmeasured or r.coverage_min < 0.99]
    lines += [
        "",
        "**Result.** Mean makespan, global below marginal by: " + "; ".join(summary) + ".",
        "",
        "**Runs that miss a criterion** (conflicts = 0, every key target measured, coverage >= 0.99): "
        + ("; ".join(bad) if bad else "none") + ".",
    ]
    lines += [
        "",
        "Improvement = (marginal - global) / marginal, of the mean makespan. The paper reports 24 % "
        "(9 targets) and 29 % (12 targets); its 6-target row is 8 %. A seed counts as a tie when the "
        "two makespans are within 0.5 s (e.g. the key targets never land on the vehicle that "
        "finishes last). Unmeasured key targets: in brackets those no vehicle ever had within its "
        "sensing range.",
        "",
        "## Every run",
        "",
        "| key targets | seed | valuation | makespan (s) | mean over vehicles (s) | pre-plan makespan (s) "
        "| conflicts | unmeasured | min coverage | safety episodes | messages sent | wall (s) "
        "| x real time |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(runs, key=lambda r: (r.key_targets, r.seed, r.valuation)):
        speed = r.sim_time_s / r.wall_time_s if r.wall_time_s > 0 else math.inf
        lines.append(
            f"| {r.key_targets} | {r.seed} | {r.valuation} | {r.makespan_s:.0f} "
            f"| {r.mean_mission_time_s:.0f} "
            f"| {r.extra.get('preplan_makespan_s', math.nan):.0f} | {r.conflicts} | {r.unmeasured} "
            f"| {r.coverage_min:.3f} | {r.safety_violations} | {r.extra.get('messages_sent', 0)} "
            f"| {r.wall_time_s:.1f} | {speed:.0f} |"
        )
    gantts = [r for r in runs if r.gantt]
    if gantts:
        lines += ["", f"## {MY_SECTIONS[3]}", ""]
        for r in sorted(gantts, key=lambda r: (r.key_targets, r.valuation)):
            lines.append(f"![{r.key_targets} key targets, {r.valuation}]({img_rel}/{r.gantt})")
            lines.append("")
    lines += [
        "## Caveats",
        "",
        "- Safety episodes count passes inside `R^s` of an obstacle or a neighbour, as flown by the "
        "agent of these runs (its joint trajectory correction, if any, included).",
        "- The paper's absolute times come from its own (unpublished) speeds and ranges; only the "
        "relative improvement is comparable. Its scenarios are not published either: how much global "
        "gains depends on how unevenly the key targets load the fleet (here: the placement rule above).",
        "",
    ]
    out = Path(path)
    kept = other_sections(out.read_text()) if out.exists() else ""
    if kept:
        lines += [kept, ""]
    write_atomic(out, "\n".join(lines))
    return out


def timed_table1(
    out: str | Path,
    *,
    seeds: int,
    jobs: int,
    generations: int = DEFAULT_PREPLAN_GENERATIONS,
    progress: Callable[[str], None] | None = None,
    correction: bool = False,
) -> tuple[Path, list[Run]]:
    outp = Path(out)
    img_dir = outp.parent / "img"
    t0 = time.perf_counter()
    runs = run_table1(seeds=seeds, jobs=jobs, img_dir=img_dir, generations=generations, progress=progress,
                      correction=correction)
    wall = time.perf_counter() - t0
    cmd = f"comap-sim table1 --seeds {seeds}" + (" --correction" if correction else "") + (
        f" --out {os.fspath(out)}" if str(out) != "docs/EXPERIMENTS.md" else ""
    )
    return write_experiments(runs, outp, seeds=seeds, wall_s=wall, command=cmd, correction=correction), runs
