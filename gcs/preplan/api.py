"""The pre-planner's entry points: scenario -> problem -> GA -> :class:`common.plan.Plan`."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from common.errors import ComapError
from common.plan import Plan, VehiclePlan, build_vehicle_plan
from common.types import Scenario
from gcs.preplan.bounds import lower_bound_s
from gcs.preplan.costs import CostModel
from gcs.preplan.decode import Tables
from gcs.preplan.ga import GAParams, GAResult, Progress, StopCondition, run_ga
from gcs.preplan.problem import Problem, build_problem, single_trip_s

DEFAULT_TIME_LIMIT_S = 5.0
DEFAULT_STAGNATION = 2000


class InfeasibleError(ComapError):
    """No plan can map every area with an allowed vehicle within endurance; ``reasons`` say why."""

    def __init__(self, reasons: list[str]) -> None:
        self.reasons = list(reasons)
        super().__init__("infeasible scenario: " + "; ".join(self.reasons))


@dataclass(frozen=True)
class PlanStats:
    """What the search did and how good its result is."""

    seed: int
    makespan_s: float  # the GA's fitness of the returned plan (== Plan.makespan_s up to rounding)
    total_s: float
    lower_bound_s: float
    greedy_makespan_s: float
    generations: int
    evaluations: int
    stop_reason: str
    search_time_s: float
    cost_model_time_s: float
    vehicle_s: dict[str, float] = field(default_factory=dict)
    entries: dict[str, int] = field(default_factory=dict)  # area id -> entry alternative flown

    @property
    def gap_to_bound(self) -> float:
        """``makespan / lower bound - 1`` (0 is provably optimal)."""
        return self.makespan_s / self.lower_bound_s - 1.0 if self.lower_bound_s > 0 else 0.0


PARALLEL_MIN_LAYOUTS = 64


def prepare(scenario: Scenario, *, workers: int | None = None, exact_pairs: int | None | str = "default",
            should_stop: Callable[[], bool] | None = None) -> Problem:
    """:func:`build_problem`, spread over ``workers`` processes (default: every core) when the scenario
    is large enough for that to pay; the result is the same either way. ``should_stop``: see
    :func:`build_problem` (the pool's pending work is cancelled when it stops)."""
    kwargs: dict[str, object] = {} if exact_pairs == "default" else {"exact_pairs": exact_pairs}
    n_jobs = sum(1 for ve in scenario.vehicles for ar in scenario.areas if ar.mappable_by(ve))
    n_workers = workers if workers is not None else (os.cpu_count() or 1)
    if n_workers <= 1 or n_jobs < PARALLEL_MIN_LAYOUTS:
        return build_problem(scenario, should_stop=should_stop, **kwargs)  # type: ignore[arg-type]
    pool = ProcessPoolExecutor(max_workers=n_workers)
    try:

        def pmap(fn: Callable[..., object], items: Iterable[object]) -> Iterator[object]:
            return pool.map(fn, items, chunksize=4)

        return build_problem(scenario, map_fn=pmap, should_stop=should_stop, **kwargs)  # type: ignore[arg-type]
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def check_feasible(costs: CostModel) -> None:
    """Raise :class:`InfeasibleError` for areas no vehicle may map, or none can reach and map within
    endurance (a necessary condition; the GA's result is checked again)."""
    reasons: list[str] = []
    trip = single_trip_s(costs)
    for a, aid in enumerate(costs.area_ids):
        ok = np.flatnonzero(costs.allowed[:, a])
        if not len(ok):
            reasons.append(f"area {aid}: no vehicle carries a sensor it asks for")
            continue
        fits = trip[ok, a] <= costs.endurance_s[ok]
        if not fits.any():
            best = ok[int(np.argmin(trip[ok, a]))]
            reasons.append(
                f"area {aid}: no allowed vehicle can fly to it, map it and return within endurance "
                f"(best {costs.vehicle_ids[best]}: {trip[best, a]:.0f} s > {costs.endurance_s[best]:.0f} s)"
            )
    if reasons:
        raise InfeasibleError(reasons)


def solve(
    problem: Problem,
    *,
    seed: int,
    stop: StopCondition,
    params: GAParams | None = None,
    progress: Progress | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> GAResult:
    """Run the GA on a problem (after the feasibility check); raise if its best breaks endurance."""
    costs = problem.costs
    check_feasible(costs)
    rng = np.random.default_rng(seed)
    refine = None if costs.all_exact else problem.refine
    result = run_ga(Tables.of(costs), rng, stop, params, clock=clock, progress=progress, refine=refine)
    if not result.feasible:
        over = [
            f"{vid} needs {result.vehicle_s[i]:.0f} s > endurance {costs.endurance_s[i]:.0f} s"
            for i, vid in enumerate(costs.vehicle_ids)
            if result.vehicle_s[i] > costs.endurance_s[i]
        ]
        raise InfeasibleError(["no plan within every vehicle's endurance was found: " + ", ".join(over)])
    return result


def build_plan(problem: Problem, result: GAResult, *, seed: int, lower_bound: float,
               metadata: dict[str, object] | None = None) -> Plan:
    """The fleet's :class:`Plan` for a GA result: each vehicle's layouts, in order, via build_vehicle_plan."""
    sc = problem.scenario
    vplans: list[VehiclePlan] = []
    for i, ve in enumerate(sc.vehicles):
        layouts = [problem.layout(i, a, k) for a, k in result.routes[i]]
        vplans.append(build_vehicle_plan(ve, layouts, keep_out=problem.keep_out(i)))
    return Plan.of(sc.name, seed, vplans, lower_bound_s=lower_bound, metadata=metadata)


def plan_problem(
    problem: Problem,
    *,
    seed: int,
    time_limit_s: float | None = DEFAULT_TIME_LIMIT_S,
    max_generations: int | None = None,
    stagnation_generations: int | None = DEFAULT_STAGNATION,
    params: GAParams | None = None,
    progress: Progress | None = None,
    clock: Callable[[], float] = time.perf_counter,
    cost_model_time_s: float = 0.0,
) -> tuple[Plan, PlanStats]:
    stop = StopCondition(
        max_generations=max_generations, time_limit_s=time_limit_s,
        stagnation_generations=stagnation_generations,
    )
    t0 = clock()
    result = solve(problem, seed=seed, stop=stop, params=params, progress=progress, clock=clock)
    search_s = clock() - t0
    costs = problem.costs
    lb = lower_bound_s(costs)
    entries = {costs.area_ids[a]: k for r in result.routes for a, k in r}
    stats = PlanStats(
        seed=seed,
        makespan_s=result.makespan_s,
        total_s=result.total_s,
        lower_bound_s=lb,
        greedy_makespan_s=result.greedy_makespan_s,
        generations=result.generations,
        evaluations=result.evaluations,
        stop_reason=result.stop_reason,
        search_time_s=search_s,
        cost_model_time_s=cost_model_time_s,
        vehicle_s={vid: float(result.vehicle_s[i]) for i, vid in enumerate(costs.vehicle_ids)},
        entries=entries,
    )
    metadata: dict[str, object] = {
        "planner": "ga",
        "ga_makespan_s": round(result.makespan_s, 3),
        "greedy_makespan_s": round(result.greedy_makespan_s, 3),
        "generations": result.generations,
        "evaluations": result.evaluations,
        "stop_reason": result.stop_reason,
        "time_limit_s": time_limit_s,
        "search_time_s": round(search_s, 3),
        "entries": entries,
    }
    plan = build_plan(problem, result, seed=seed, lower_bound=lb, metadata=metadata)
    if not math.isclose(plan.makespan_s, result.makespan_s, rel_tol=1e-6, abs_tol=1e-3):
        raise AssertionError(  # the cost model and build_vehicle_plan must agree; a bug if not
            f"plan makespan {plan.makespan_s:.6f} s != GA makespan {result.makespan_s:.6f} s"
        )
    return plan, stats


def plan_scenario(
    scenario: Scenario,
    *,
    seed: int,
    time_limit_s: float | None = DEFAULT_TIME_LIMIT_S,
    progress: Progress | None = None,
    max_generations: int | None = None,
    stagnation_generations: int | None = DEFAULT_STAGNATION,
    params: GAParams | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> tuple[Plan, PlanStats]:
    """Pre-plan a scenario: build the cost model, run the GA, lay the plan. ``make demo`` calls this.

    Raises :class:`InfeasibleError` (a :class:`ComapError`) when no vehicle may map an area or no plan
    fits the endurance. Deterministic for a seed when the search ends on generations or stagnation.
    """
    t0 = clock()
    problem = prepare(scenario)
    built = clock() - t0
    return plan_problem(
        problem, seed=seed, time_limit_s=time_limit_s, max_generations=max_generations,
        stagnation_generations=stagnation_generations, params=params, progress=progress, clock=clock,
        cost_model_time_s=built,
    )
