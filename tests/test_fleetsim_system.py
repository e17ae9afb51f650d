"""Whole-fleet runs with the real agent: the built-in scenario and small random ones, both valuations.

What a user of a run report checks first (issue 5): no conflicts, every key target measured, exactly
once, by a vehicle that carries its sensor, every area covered. These runs fly with the trajectory
correction off (`comap-sim run --no-correction`), as the Table 1 experiment does: detours round
obstacles inside areas still cost coverage (issue 6), which would mask what is checked here.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from common.generate import key_targets_on_routes, random_scenario
from common.plan import Plan
from common.scenario import builtin_scenario
from common.types import Scenario
from experiments.runs import preplan
from experiments.sim_safety import factory_for
from experiments.sim_table1 import plan_routes
from sitl_mock.fleetsim import FleetSim
from sitl_mock.report import build_report

pytestmark = pytest.mark.system


def _check(sc: Scenario, rep: dict[str, Any]) -> None:
    assert rep["conflicts"] == 0
    missing = {k: v for k, v in rep["key_targets"].items() if not v["measured_by"]}
    assert rep["unmeasured_key_targets"] == 0, missing
    low = {a: v["coverage"] for a, v in rep["areas"].items() if v["coverage"] < 0.99}
    assert low == {}
    for kt in sc.key_targets:
        entry = rep["key_targets"][kt.id]
        assert len(entry["measured_by_all"]) == 1, (kt.id, entry)
        assert kt.sensors & sc.vehicle(entry["measured_by"]).sensors


def _small(seed: int) -> tuple[Scenario, Plan]:
    rng = np.random.default_rng([seed, 5])
    base = random_scenario(rng, name=f"small-{seed}", n_vehicles=3, n_areas=4, n_key_targets=0, n_obstacles=1,
                           width_m=2200.0, height_m=1600.0, area_size_m=(300.0, 500.0), seed=seed)
    plan, _ = preplan(base, generations=15)
    return key_targets_on_routes(rng, base, plan_routes(plan), 4), plan


@pytest.mark.parametrize("valuation", ["global", "marginal"])
def test_the_builtin_scenario_is_conflict_free_measured_and_covered(valuation: str) -> None:
    sc = builtin_scenario()
    plan, _ = preplan(sc, generations=20)
    _check(sc, build_report(FleetSim(sc, plan, valuation=valuation,
                                     agent_factory=factory_for(sc, correction=False)).run()))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_small_random_scenarios_with_targets_on_the_routes_are_conflict_free_measured_and_covered(
    seed: int,
) -> None:
    sc, plan = _small(seed)
    for valuation in ("global", "marginal"):
        _check(sc, build_report(FleetSim(sc, plan, valuation=valuation, seed=seed,
                                         agent_factory=factory_for(sc, correction=False)).run()))
