"""Two vehicles launched facing each other a few hundred metres apart: the pair keeps ``R^s``.

Each hears the other a second after take-off, when the plan it holds of the other is from before
that one heard it. The vehicle that stands on (the lower id) holds its course for
``CorrectionParams.stand_on_hold_s`` after it first hears the other, so the give-way vehicle's turn
is made against a course that stays true (both reacting at once, each against the other's stale
path, turn to one side: known_hazards-23 seed 1 of the soak).
"""

from __future__ import annotations

import numpy as np
import pytest


def _closest(res: object, a: int = 0, b: int = 1) -> float:
    p = res.log.pos_m  # type: ignore[attr-defined]
    return float(np.min(np.linalg.norm(p[:, a] - p[:, b], axis=1)))


def test_the_soaks_take_off_pair_keeps_the_safety_radius() -> None:
    """known_hazards-23 (seed 1), pre-planned as the soak plans it, its first 30 s: U2 has no task and
    circles from its start pose on the autopilot's return; U5, 240 m away, leaves head-on towards it
    (19.5 and 20 m/s, 10-12 deg/s). They pass more than ``R^s`` apart."""
    from common.adversarial import adversarial_scenario
    from experiments.sim_safety import factory_for
    from experiments.soak import DEFAULT_GENERATIONS, soak_plan
    from sitl_mock.fleetsim import FleetSim, SimParams

    sc = adversarial_scenario("known_hazards", 23, 1)
    plan = soak_plan(sc, DEFAULT_GENERATIONS)
    fac = factory_for(sc, correction=True)
    res = FleetSim(sc, plan, params=SimParams(time_cap_s=30.0), agent_factory=fac,
                   agent_kind=fac.agent_kind).run()
    ids = [v.id for v in sc.vehicles]
    assert _closest(res, ids.index("U2"), ids.index("U5")) >= 60.0


@pytest.mark.parametrize(("index", "pair"), [(3, ("U1", "U5")), (22, ("U1", "U2"))])
def test_facing_starts_the_give_way_vehicle_alone_cannot_part_take_off_in_sequence(
        index: int, pair: tuple[str, str]) -> None:
    """facing_starts (seed 2): two fixed wings ~200 m apart converging at take-off, where both turning
    away at once would part them but the give-way vehicle alone, while the stand-on one holds its
    course, cannot. The launch rule sequences them (``common.launch.departures_meet``), and flown
    (pre-planned with 5 generations) the pair keeps ``R^s``."""
    from common.adversarial import adversarial_scenario
    from common.launch import launch_schedule
    from experiments.sim_safety import factory_for
    from experiments.soak import soak_plan
    from sitl_mock.fleetsim import FleetSim, SimParams

    sc = adversarial_scenario("facing_starts", index, 2)
    sched = launch_schedule(sc)
    assert any(set(pair) <= set(g) for g in sched.groups)
    plan = soak_plan(sc, 5)
    fac = factory_for(sc, correction=True)
    cap = max(sched.slot(v).wait_s for v in pair) + 40.0  # both in the air for 40 s at least
    res = FleetSim(sc, plan, params=SimParams(time_cap_s=cap), agent_factory=fac,
                   agent_kind=fac.agent_kind).run()
    ids = [v.id for v in sc.vehicles]
    a, b = ids.index(pair[0]), ids.index(pair[1])
    p = res.log.pos_m
    up = (p[:, a, 2] > 5.0) & (p[:, b, 2] > 5.0)
    assert up.any()
    sep = max(sc.vehicles[a].safety_radius_m, sc.vehicles[b].safety_radius_m)
    assert float(np.min(np.linalg.norm(p[up, a] - p[up, b], axis=1))) >= sep
