"""Pre-plan with the GA and fly the plan in the fleet simulator: the entry points of every experiment.

:func:`preplan` runs ``gcs.preplan.plan_scenario`` for a fixed number of generations (repeatable for a
seed); :func:`simulate` pre-plans (unless given a plan) and flies one run of
:class:`sitl_mock.fleetsim.FleetSim`.
"""

from __future__ import annotations

from typing import Any

from common.plan import Plan
from common.types import Scenario
from gcs.preplan import plan_scenario
from sitl_mock.faults import Faults
from sitl_mock.fleetsim import AgentFactory, FleetSim, SimParams, SimResult

DEFAULT_PREPLAN_GENERATIONS = 100
"""The GA stops after this many generations (deterministic); a time limit instead is not repeatable."""


def preplan(
    scenario: Scenario, *, seed: int | None = None, time_limit_s: float | None = None,
    generations: int | None = DEFAULT_PREPLAN_GENERATIONS,
) -> tuple[Plan, dict[str, Any]]:
    """The GA pre-plan every run starts from (``gcs.preplan.plan_scenario``) and a summary of its stats.

    By default the GA stops after ``generations`` (repeatable for a seed); with ``time_limit_s`` it
    stops at whichever comes first, which is not repeatable across machines.
    """
    s = int(scenario.seed if seed is None else seed)
    plan, stats = plan_scenario(scenario, seed=s, time_limit_s=time_limit_s, max_generations=generations)
    summary = {
        "makespan_s": round(float(stats.makespan_s), 3),
        "lower_bound_s": round(float(stats.lower_bound_s), 3),
        "generations": int(stats.generations), "stop_reason": stats.stop_reason,
        "search_time_s": round(float(stats.search_time_s), 3),
        "cost_model_time_s": round(float(stats.cost_model_time_s), 3),
    }
    return plan, summary


def simulate(
    scenario: Scenario, *, valuation: str = "global", seed: int | None = None, plan: Plan | None = None,
    params: SimParams | None = None, preplan_time_s: float | None = None,
    preplan_generations: int | None = DEFAULT_PREPLAN_GENERATIONS, agent_factory: AgentFactory | None = None,
    faults: Faults | None = None,
) -> SimResult:
    """Pre-plan (unless ``plan`` is given) and fly one run; ``wall_time_s`` counts the flight only."""
    summary: dict[str, Any] = {}
    if plan is None:
        plan, summary = preplan(
            scenario, seed=seed, time_limit_s=preplan_time_s, generations=preplan_generations
        )
    sim = FleetSim(scenario, plan, valuation=valuation, seed=seed, params=params, agent_factory=agent_factory,
                   agent_kind=getattr(agent_factory, "agent_kind", None), faults=faults)
    res = sim.run()
    res.preplan = summary or {"makespan_s": round(float(plan.makespan_s), 3)}
    return res


__all__ = ["DEFAULT_PREPLAN_GENERATIONS", "preplan", "simulate"]
