"""Two vehicles launched facing each other a few hundred metres apart: the pair keeps ``R^s``.

Each hears the other a second after take-off, when the plan it holds of the other is from before
that one heard it. The vehicle that stands on (the lower id) holds its course for
``CorrectionParams.stand_on_hold_s`` after it first hears the other, so the give-way vehicle's turn
is made against a course that stays true (both reacting at once, each against the other's stale
path, turn to one side: known_hazards-23 seed 1 of the soak).
"""

from __future__ import annotations

import numpy as np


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
