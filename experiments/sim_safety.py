"""The "Safe flight" experiment (issue 6, the paper's Figs. 9-10): joint correction vs flying blindly.

Random paper-like scenarios (``common.generate.random_scenario``) are pre-planned **without**
obstacles; then :func:`obstacles_on_plan` stands obstacles right across the pre-plan's lines (transit
lines and mapping lines), where a vehicle that flies its plan blindly must hit them. Each scenario is
flown three times on the same pre-plan and seed: without obstacles (the reference mission time), with
the obstacles and the joint correction (``AgentParams(correction=True)``), and with the obstacles
flown blindly (``correction=False``, the Fig. 9 baseline). :func:`run_safety` returns the rows,
:func:`write_safety_section` appends / replaces the "Safe flight" section of ``docs/EXPERIMENTS.md``
and draws the minimum-distance plots (:func:`plot_min_distance`).
"""

from __future__ import annotations

import math
import os
import platform
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from common.fileio import savefig_atomic, write_atomic
from common.generate import random_scenario
from common.plan import Plan, VehiclePlan
from common.scenario import polygon_area_m2
from common.types import Obstacle, Scenario, Vehicle
from companion.agent import Agent
from companion.params import Profile, agent_params_for
from experiments.runs import DEFAULT_PREPLAN_GENERATIONS
from experiments.runs import preplan as ga_preplan
from sitl_mock.fleetsim import FleetSim, SimParams, SimResult, clearance_matrix
from sitl_mock.report import build_report
from sitl_mock.sim_flight import ON_GROUND

FloatArray = NDArray[np.float64]

SECTION_TITLE = "## Safe flight"


# ---- agents -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CorrectionAgentFactory:
    """``FleetSim`` agent factory: the real agent with the correction on or off (picklable).

    ``neighbour_safety_radius_m``: the separation neighbours need (messages do not carry their
    ``R^s``); the fleet's largest ``R^s`` is the safe choice (:func:`factory_for`).
    """

    correction: bool = True
    neighbour_safety_radius_m: float | None = None
    profile: Profile | None = None  # None: the shipped profile of each vehicle's airframe kind
    overrides: tuple[tuple[str, Any], ...] = ()  # agent parameters set over the profile: (name, value)

    @property
    def agent_kind(self) -> str:
        return "agent" if self.correction else "agent-no-correction"

    def __call__(self, vehicle: Vehicle, plan: VehiclePlan, valuation: str, fleet: str) -> Any:
        params = agent_params_for(vehicle, self.profile, valuation=valuation, correction=self.correction,
                                  neighbour_safety_radius_m=self.neighbour_safety_radius_m,
                                  **dict(self.overrides))
        return Agent(vehicle, plan, fleet=fleet, params=params)


def factory_for(scenario: Scenario, correction: bool = True, profile: Profile | None = None,
                **overrides: Any) -> CorrectionAgentFactory:
    """The agents of ``scenario``'s runs: its vehicles' profiles (or ``profile`` for all of them), with
    ``overrides`` (agent parameters) set over them."""
    return CorrectionAgentFactory(correction, max(v.safety_radius_m for v in scenario.vehicles), profile,
                                  tuple(sorted(overrides.items())))


# ---- obstacles across the pre-plan ------------------------------------------------------------------
def obstacles_on_plan(
    rng: np.random.Generator,
    scenario: Scenario,
    plan: Plan,
    *,
    n_transit: int = 3,
    n_mapping: int = 3,
    transit_radius_m: tuple[float, float] = (30.0, 80.0),
    mapping_radius_m: tuple[float, float] = (10.0, 25.0),
    min_line_m: float = 300.0,
    max_tries: int = 2000,
) -> tuple[Obstacle, ...]:
    """Obstacles standing on the pre-plan's lines: ``n_transit`` on navigation lines (between 30 % and
    70 % of a line at least ``min_line_m`` long), ``n_mapping`` on mapping lines of areas (between 25 %
    and 75 % of one); spheres centred at the line's altitude or cylinders from the ground to above it
    (alternately), offset sideways by up to a third of their radius. They keep clear of every
    vehicle's start (``r + 3 R^s + 2 turn radii``), of each other (surfaces ``2 R^s + 2 turn radii``
    apart, so a gap is always there) and of key targets' orbits. Deterministic for the ``rng`` state.
    """
    rs = max(v.safety_radius_m for v in scenario.vehicles)
    rho = max(v.turn_radius_m for v in scenario.vehicles)
    pools: dict[str, list[tuple[VehiclePlan, int]]] = {"navigation": [], "mapping": []}
    area_ids = {a.id for a in scenario.areas}
    for vid in sorted(plan.vehicles):
        vp = plan.vehicles[vid]
        for k, ln in enumerate(vp.lines):
            if ln.length_m < min_line_m:
                continue
            if ln.kind == "navigation":
                pools["navigation"].append((vp, k))
            elif ln.kind == "mapping" and ln.task in area_ids:
                pools["mapping"].append((vp, k))
    placed: list[Obstacle] = [*scenario.obstacles]
    out: list[Obstacle] = []
    starts = [v.start_m for v in scenario.vehicles]
    orbits = [(kt.position_m, max(kt.survey_radius_m, rho)) for kt in scenario.key_targets]
    for kind, count, (r_lo, r_hi), (f_lo, f_hi) in (
        ("navigation", n_transit, transit_radius_m, (0.3, 0.7)),
        ("mapping", n_mapping, mapping_radius_m, (0.25, 0.75)),
    ):
        pool = pools[kind]
        for _ in range(count):
            if not pool:
                raise ValueError(f"no {kind} line of at least {min_line_m:g} m to put an obstacle on")
            for _attempt in range(max_tries):
                vp, k = pool[int(rng.integers(0, len(pool)))]
                ln = vp.lines[k]
                s = float(vp.cumulative_m[k]) + rng.uniform(f_lo, f_hi) * ln.length_m
                x, y, z, hd, _ = (float(c) for c in vp.poses_at(np.array([s]))[0])
                r = float(rng.uniform(r_lo, r_hi))
                off = rng.uniform(-r / 3.0, r / 3.0)
                cx, cy = x - off * math.sin(hd), y + off * math.cos(hd)
                if any(math.hypot(cx - sx, cy - sy) < r + 3.0 * rs + 2.0 * rho for sx, sy, _ in starts):
                    continue
                if any(
                    math.hypot(cx - o.center_m[0], cy - o.center_m[1]) < r + o.radius_m + 2 * rs + 2 * rho
                    for o in placed
                ):
                    continue
                if any(math.hypot(cx - p[0], cy - p[1]) < r + orad + 2.0 * rs for p, orad in orbits):
                    continue
                break
            else:
                raise ValueError(f"no room for {count} obstacles on {kind} lines")
            oid = f"O{len(placed) + 1}"
            if len(out) % 2 == 0:
                ob = Obstacle(oid, (round(cx, 1), round(cy, 1), round(z, 1)), round(r, 1))
            else:
                ob = Obstacle(oid, (round(cx, 1), round(cy, 1), 0.0), round(r, 1), round(z + 60.0, 1))
            placed.append(ob)
            out.append(ob)
    return tuple(out)


# ---- the experiment ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class SafetyConfig:
    """Size of the experiment (``make experiment``: the defaults; the tests: a small one)."""

    scenarios: int = 20
    n_vehicles: int = 4
    n_areas: int = 12
    n_key_targets: int = 0
    n_transit: int = 3
    n_mapping: int = 3
    width_m: float = 4000.0
    height_m: float = 3000.0
    area_size_m: tuple[float, float] = (400.0, 750.0)
    generations: int = DEFAULT_PREPLAN_GENERATIONS
    base_seed: int = 0
    profile: Profile | None = None  # every vehicle's parameters (None: by airframe kind)


@dataclass(frozen=True)
class SafetyRun:
    """The three runs of one scenario, summarised."""

    seed: int
    scenario: str
    obstacles: int
    makespan_ref_s: float
    makespan_s: float
    makespan_blind_s: float
    mean_ref_s: float
    mean_s: float
    violations: int
    violations_blind: int
    obstacle_violations_blind: int
    min_clearance_m: float | None
    min_clearance_blind_m: float | None
    min_separation_m: float | None
    min_separation_blind_m: float | None
    coverage_min: float
    coverage_min_ref: float
    coverage_min_blind: float
    corrections: int
    blocked: int
    time_capped: bool
    wall_s: float
    # what the vehicle that mapped the least covered area could map of it at all (reachable_fraction)
    coverage_min_bound: float = math.nan
    # what the fleet could map at all: the lowest, over the areas, of the best reachable_fraction of the
    # airframes able to map each (fleet_reachable_fraction)
    coverage_fleet_bound: float = math.nan
    # the fleet's coverage of all its areas together (weighted by their areas)
    coverage_weighted: float = math.nan
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def time_ratio(self) -> float:
        return self.makespan_s / self.makespan_ref_s if self.makespan_ref_s > 0 else math.inf


def safety_scenario(config: SafetyConfig, index: int) -> tuple[Scenario, Plan]:
    """Scenario ``index`` of the experiment: random, pre-planned, obstacles across the plan."""
    seed = config.base_seed + index
    rng = np.random.default_rng([seed, 0x5AFE])
    base = random_scenario(
        rng,
        name=f"safety-s{seed}",
        n_vehicles=config.n_vehicles,
        n_areas=config.n_areas,
        n_key_targets=config.n_key_targets,
        n_obstacles=0,
        width_m=config.width_m,
        height_m=config.height_m,
        area_size_m=config.area_size_m,
        seed=seed,
    )
    plan, _ = ga_preplan(base, seed=seed, generations=config.generations)
    obstacles = obstacles_on_plan(rng, base, plan, n_transit=config.n_transit, n_mapping=config.n_mapping)
    return replace(base, obstacles=obstacles), plan


def _fly(scenario: Scenario, plan: Plan, seed: int, correction: bool, params: SimParams,
         profile: Profile | None = None) -> SimResult:
    fac = factory_for(scenario, correction, profile)
    return FleetSim(
        scenario, plan, seed=seed, params=params, agent_factory=fac, agent_kind=fac.agent_kind
    ).run()


def _obstacle_episodes(rep: dict[str, Any], scenario: Scenario) -> int:
    ids = {o.id for o in scenario.obstacles}
    return sum(1 for e in rep.get("safety_episodes", []) if e["other"] in ids)


def _smallest_area_bound(rep: dict[str, Any]) -> float:
    """The report's ``reachable`` of the run's least covered area (for the vehicle that mapped it)."""
    areas = rep["areas"]
    if not areas:
        return math.nan
    reach = areas[min(areas, key=lambda a: areas[a]["coverage"])]["reachable"]
    return math.nan if reach is None else float(reach)


def _fleet_bound(rep: dict[str, Any]) -> float:
    """The lowest ``fleet_reachable`` of the report's areas (common.coverage.fleet_reachable_fraction)."""
    return min((float(a["fleet_reachable"]) for a in rep["areas"].values()), default=1.0)


def _weighted_coverage(rep: dict[str, Any], scenario: Scenario) -> float:
    """The areas' coverages weighted by their polygons' areas: how much of everything was mapped."""
    weights = {a.id: abs(polygon_area_m2(a.polygon_m)) for a in scenario.areas}
    total = sum(weights.values())
    if total <= 0.0:
        return math.nan
    return sum(weights[aid] * float(info["coverage"]) for aid, info in rep["areas"].items()) / total


def safety_job(
    config: SafetyConfig, index: int, img_dir: str | None = None, params: SimParams | None = None
) -> SafetyRun:
    t0 = time.perf_counter()
    sp = params or SimParams()
    sc, plan = safety_scenario(config, index)
    seed = config.base_seed + index
    prof = config.profile
    ref = build_report(_fly(replace(sc, obstacles=()), plan, seed, True, sp, prof))
    res = _fly(sc, plan, seed, True, sp, prof)
    rep = build_report(res)
    blind_res = _fly(sc, plan, seed, False, sp, prof)
    blind = build_report(blind_res)
    if img_dir is not None and index == 0:
        plot_min_distance_pair(res, blind_res, Path(img_dir))
    ev = rep["events"]
    return SafetyRun(
        seed=seed,
        scenario=sc.name,
        obstacles=len(sc.obstacles),
        makespan_ref_s=ref["makespan_s"],
        makespan_s=rep["makespan_s"],
        makespan_blind_s=blind["makespan_s"],
        mean_ref_s=ref["mean_mission_time_s"],
        mean_s=rep["mean_mission_time_s"],
        violations=rep["safety_violations"],
        violations_blind=blind["safety_violations"],
        obstacle_violations_blind=_obstacle_episodes(blind, sc),
        min_clearance_m=rep["min_obstacle_clearance_m"],
        min_clearance_blind_m=blind["min_obstacle_clearance_m"],
        min_separation_m=rep["min_separation_m"],
        min_separation_blind_m=blind["min_separation_m"],
        coverage_min=rep["coverage_min"],
        coverage_min_ref=ref["coverage_min"],
        coverage_min_blind=blind["coverage_min"],
        coverage_min_bound=_smallest_area_bound(rep),
        coverage_fleet_bound=_fleet_bound(rep),
        coverage_weighted=_weighted_coverage(rep, sc),
        corrections=sum(1 for e in ev if e["kind"] == "correction_started"),
        blocked=sum(1 for e in ev if e["kind"] == "correction_blocked"),
        time_capped=bool(rep["time_capped"]),
        wall_s=time.perf_counter() - t0,
        extra={"episodes": rep.get("safety_episodes", []), "ref_violations": ref["safety_violations"]},
    )


def run_safety(
    config: SafetyConfig,
    *,
    jobs: int = 1,
    img_dir: str | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[SafetyRun]:
    idx = list(range(config.scenarios))
    runs: list[SafetyRun] = []
    if jobs <= 1:
        for i in idx:
            runs.append(safety_job(config, i, img_dir))
            if progress:
                progress(_progress_line(runs[-1]))
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futs = [pool.submit(safety_job, config, i, img_dir) for i in idx]
            for f in futs:
                runs.append(f.result())
                if progress:
                    progress(_progress_line(runs[-1]))
    return runs


def _progress_line(r: SafetyRun) -> str:
    return (
        f"{r.scenario}: violations {r.violations} (blind {r.violations_blind}), time x{r.time_ratio:.3f}, "
        f"coverage min {r.coverage_min:.3f}, {r.wall_s:.0f} s"
    )


# ---- plots ------------------------------------------------------------------------------------------
def min_distance_series(res: SimResult) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per vehicle, over time, the distance to the nearest obstacle's surface (``inf`` without one, NaN
    once landed): ``(t (T,), distance (T, n), R^s (n,))``."""
    log = res.log
    obs = list(res.scenario.obstacles)
    n = len(log.vehicle_ids)
    d = np.min(clearance_matrix(log.pos_m, obs), axis=-1) if obs else np.full((len(log.t_s), n), np.inf)
    d = np.where(np.isin(log.activity, ON_GROUND), np.nan, d)
    rs = np.array([res.scenario.vehicle(v).safety_radius_m for v in log.vehicle_ids], dtype=float)
    return log.t_s, d, rs


def plot_min_distance(ax: Any, res: SimResult, title: str, cap_m: float = 600.0) -> None:
    """Figs. 9 / 10: each vehicle's minimum distance to the nearest obstacle against time, with its
    safety radius drawn."""
    t, d, rs = min_distance_series(res)
    for i, vid in enumerate(res.log.vehicle_ids):
        line = ax.plot(t, np.minimum(d[:, i], cap_m), lw=1.0, label=vid)[0]
        ax.axhline(rs[i], color=line.get_color(), ls="--", lw=0.8)
    finite = d[np.isfinite(d)]
    low = float(finite.min()) if len(finite) else math.nan
    ax.set_title(f"{title} (minimum {low:.1f} m)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance to nearest obstacle (m)")
    ax.set_ylim(0.0, cap_m)
    ax.legend(loc="upper right", fontsize=7, ncol=len(rs))


def plot_min_distance_pair(res: SimResult, blind: SimResult, out_dir: Path) -> tuple[Path, Path]:
    """``safety_without_correction.png`` (Fig. 9) and ``safety_with_correction.png`` (Fig. 10)."""
    from experiments.plots import plt  # deferred: matplotlib (~0.5 s), only when a figure is drawn

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for r, name, title in (
        (blind, "safety_without_correction.png", "without joint correction"),
        (res, "safety_with_correction.png", "with joint correction"),
    ):
        fig, ax = plt.subplots(figsize=(10, 3.2))
        plot_min_distance(ax, r, f"{r.scenario.name}, {title}")
        fig.tight_layout()
        path = out_dir / name
        savefig_atomic(fig, path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths[0], paths[1]


# ---- the section of docs/EXPERIMENTS.md ----------------------------------------------------------
def _f(x: float | None, nd: int = 1) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def safety_markdown(
    runs: Sequence[SafetyRun], config: SafetyConfig, wall_s: float, img_rel: str | None
) -> str:
    lines = [
        SECTION_TITLE,
        "",
        "Generated by `comap-sim safety` (`experiments/sim_safety.py`). "
        f"{len(runs)} random paper-like scenarios (`common.generate.random_scenario`, {config.n_vehicles} "
        f"vehicles, {config.n_areas} areas, {config.n_key_targets} key targets, "
        f"{config.width_m:g} x {config.height_m:g} m, GA pre-plan of {config.generations} generations), "
        f"each with {config.n_transit} obstacles stood on transit lines and {config.n_mapping} on mapping "
        "lines of its "
        "pre-plan (`obstacles_on_plan`: spheres at the line's altitude and cylinders from the ground, "
        "alternately). Every scenario is flown on the same pre-plan three times: without obstacles "
        "(reference), with them and the joint correction, and with them flown blindly "
        "(`--no-correction`, the paper's Fig. 9 baseline). Violations are the run report's "
        "`safety_violations` (episodes inside `R^s` of an obstacle's surface, or of a pair closer than the "
        "larger `R^s`); time is the makespan; coverage the smallest area coverage of the mappable part "
        "(and, third, how much of that area the vehicle that mapped it could reach at all while keeping "
        "its `R^s`: `reachable_fraction`; fourth, the same bound for the whole fleet: of every area, the "
        "best fraction of the airframes able to map it, the lowest over the areas: "
        "`fleet_reachable_fraction`).",
        "",
        "| scenario | violations (corrected / blind) | min clearance m (corrected / blind) "
        "| min separation m (corrected / blind) | makespan s (ref / corrected / blind) | time vs ref "
        "| coverage min (ref / corrected / reachable / fleet) | corrections | blocked |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        lines.append(
            f"| {r.scenario} | {r.violations} / {r.violations_blind} | {_f(r.min_clearance_m)} / "
            f"{_f(r.min_clearance_blind_m)} | {_f(r.min_separation_m)} / {_f(r.min_separation_blind_m)} | "
            f"{r.makespan_ref_s:.0f} / {r.makespan_s:.0f} / {r.makespan_blind_s:.0f} | "
            f"{100 * (r.time_ratio - 1):+.1f} % | {r.coverage_min_ref:.3f} / {r.coverage_min:.3f} / "
            f"{r.coverage_min_bound:.3f} / {r.coverage_fleet_bound:.3f} | "
            f"{r.corrections} | {r.blocked} |"
        )
    n = max(len(runs), 1)
    tot_v = sum(r.violations for r in runs)
    tot_b = sum(r.violations_blind for r in runs)
    with_b = sum(1 for r in runs if r.violations_blind > 0)
    worst_t = max((r.time_ratio for r in runs), default=math.nan)
    mean_t = sum(r.time_ratio for r in runs) / n
    cov = min((r.coverage_min for r in runs), default=math.nan)
    short = sum(1 for r in runs if r.coverage_min_bound < 0.97)
    short_fleet = sum(1 for r in runs if r.coverage_fleet_bound < 0.97)
    weighted = sorted(r.coverage_weighted for r in runs) or [math.nan]
    clear = [r.min_clearance_m for r in runs if r.min_clearance_m is not None]
    clear_b = [r.min_clearance_blind_m for r in runs if r.min_clearance_blind_m is not None]
    lines += [
        "",
        f"Summary: with correction **{tot_v}** violations over {len(runs)} runs (smallest obstacle clearance "
        f"{_f(min(clear, default=None))} m); blind **{tot_b}** violations, in {with_b} of {len(runs)} runs "
        f"(smallest clearance {_f(min(clear_b, default=None))} m). Mission time with correction: mean "
        f"{100 * (mean_t - 1):+.1f} %, worst {100 * (worst_t - 1):+.1f} % against the same run without "
        "obstacles. "
        f"Smallest area coverage with correction {cov:.3f}; in {short} of {len(runs)} runs the vehicle "
        "that mapped the least covered area could not reach 0.97 of it at all (reachable: the part its "
        "swath can reach while it keeps its `R^s`, flying at the area's altitude), and in "
        f"{short_fleet} no airframe of the fleet could reach 0.97 of some area. All areas together "
        f"(weighted by their areas), the fleet mapped {weighted[0]:.3f} in its worst run, "
        f"{weighted[len(weighted) // 2]:.3f} in the median one. "
        f"Wall time {wall_s:.0f} s on "
        f"{platform.processor() or platform.machine()} ({os.cpu_count()} cores).",
    ]
    if img_rel:
        lines += [
            "",
            "Each vehicle's distance to the nearest obstacle's surface against time (dashed: its `R^s`), the "
            "first scenario; without correction (Fig. 9) and with it (Fig. 10):",
            "",
            f"![without correction]({img_rel}/safety_without_correction.png)",
            "",
            f"![with correction]({img_rel}/safety_with_correction.png)",
        ]
    return "\n".join(lines) + "\n"


def replace_section(path: Path, title: str, text: str) -> Path:
    """Replace the section ``title`` (a ``## `` heading) of the Markdown file ``path``, up to the next
    ``## `` heading, by ``text``, or append it; written atomically."""
    old = path.read_text() if path.exists() else "# Experiments\n"
    start = old.find(title + "\n")
    if start < 0:
        new = old.rstrip("\n") + "\n\n" + text
    else:
        nxt = old.find("\n## ", start + len(title))
        new = old[:start] + text + ("" if nxt < 0 else old[nxt:])
    write_atomic(path, new)
    return path


def write_safety_section(path: Path, text: str) -> Path:
    """Replace the "Safe flight" section of ``path`` (up to the next ``## `` heading) or append it."""
    return replace_section(path, SECTION_TITLE, text)


def timed_safety(
    out: Path, config: SafetyConfig, *, jobs: int = 1, progress: Callable[[str], None] | None = None
) -> tuple[Path, list[SafetyRun]]:
    t0 = time.perf_counter()
    img_dir = out.parent / "img"
    runs = run_safety(config, jobs=jobs, img_dir=str(img_dir), progress=progress)
    text = safety_markdown(runs, config, time.perf_counter() - t0, "img")
    return write_safety_section(out, text), runs


__all__ = [
    "CorrectionAgentFactory",
    "SafetyConfig",
    "SafetyRun",
    "factory_for",
    "min_distance_series",
    "obstacles_on_plan",
    "plot_min_distance",
    "run_safety",
    "safety_job",
    "safety_markdown",
    "safety_scenario",
    "timed_safety",
    "replace_section",
    "write_safety_section",
]


def save_min_distance(res: SimResult, path: Path) -> Path:
    """One run's Fig. 9 / 10 plot (``comap-sim run --plot DIR`` writes ``DIR/min_distance.png``)."""
    from experiments.plots import plt  # deferred: matplotlib (~0.5 s), only when a figure is drawn

    fig, ax = plt.subplots(figsize=(10, 3.2))
    label = "with joint correction" if res.agent_kind == "agent" else res.agent_kind
    plot_min_distance(ax, res, f"{res.scenario.name}, {label}")
    fig.tight_layout()
    try:
        savefig_atomic(fig, path, dpi=110)
    finally:
        plt.close(fig)
    return path
