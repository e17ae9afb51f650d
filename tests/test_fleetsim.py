"""The in-process fleet simulator: built-in scenario with the real agent, flight, sensing, determinism."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import pytest

from common.agent_io import Command, FollowPath, Observations
from common.generate import random_scenario
from common.messages import Msg
from common.plan import Plan, VehiclePlan, insert_point_task
from common.scenario import builtin_scenario, parse_scenario_yaml
from common.types import Scenario, Vehicle
from companion.agent_protocol import AgentBase
from experiments.runs import preplan
from experiments.sim_safety import factory_for
from sitl_mock.faults import Fail, Faults
from sitl_mock.fleetsim import FleetSim, SimParams, SimResult, clearance_matrix
from sitl_mock.report import build_report

SMALL = """
version: 1
name: small-2x3
seed: 3
region: {width: 2000, height: 1400}
vehicles:
  - {id: U1, airframe: fixed-wing-a, start: [150, 150, 120, 45]}
  - {id: U2, airframe: multirotor-a, start: [300, 120, 100, 30]}
areas:
  - {id: A1, polygon: [[300, 400], [800, 400], [800, 800], [300, 800]], altitude: 120, sensors: [rgb]}
  - {id: A2, polygon: [[1100, 350], [1600, 350], [1600, 700], [1100, 700]], altitude: 120, sensors: [rgb]}
  - {id: A3, polygon: [[1100, 900], [1500, 900], [1500, 1250], [1100, 1250]], altitude: 110, sensors: [rgb]}
key_targets:
  - {id: D1, position: [950, 600, 0], sensors: [rgb], survey_radius: 100, survey_time: 40}
obstacles:
  - {id: O1, center: [950, 1050, 0], radius: 50, height: 200}
"""


class PlanFollower(AgentBase):
    """A test double (not the product's agent): flies its plan as given, never talks, done once landed."""

    def __init__(self, vehicle: Vehicle, plan: VehiclePlan, valuation: str, fleet: str) -> None:
        super().__init__(plan, fleet)
        self._sent = False

    def step(
        self, now: float, observations: Observations, inbox: Sequence[Msg]
    ) -> tuple[list[Command], list[Msg]]:
        cmds: list[Command] = []
        if not self._sent:
            self._sent = True
            cmds.append(FollowPath(self.plan.lines, 0))
        self.done = not observations.own.airborne
        return cmds, []



@pytest.fixture(scope="module")
def builtin_run() -> tuple[SimResult, dict]:
    # The market and coverage checks of issue 5, with the trajectory correction off (`--no-correction`):
    # with it on, detours round obstacles inside areas cost coverage (A2 0.96, A6 0.96: issue 6, open).
    sc = builtin_scenario()
    plan, _ = preplan(sc, generations=20)
    fac = factory_for(sc, correction=False)
    res = FleetSim(sc, plan, valuation="global", agent_factory=fac, agent_kind=fac.agent_kind).run()
    return res, build_report(res)


@pytest.fixture(scope="module")
def small() -> tuple[Scenario, Plan]:
    sc = parse_scenario_yaml(SMALL)
    plan, _ = preplan(sc, generations=15)
    return sc, plan


# ---- the built-in scenario with the real agent ------------------------------------------------------
def test_builtin_run_uses_the_real_agent_and_finishes(builtin_run: tuple[SimResult, dict]) -> None:
    res, rep = builtin_run
    assert rep["agent"] == "agent-no-correction"  # companion.agent.Agent, not a stand-in
    assert not res.time_capped
    assert all(v["home"] for v in rep["vehicles"].values())


def test_builtin_run_is_conflict_free_and_measures_every_key_target(
    builtin_run: tuple[SimResult, dict],
) -> None:
    _, rep = builtin_run
    assert rep["conflicts"] == 0
    assert rep["unmeasured_key_targets"] == 0


def test_builtin_run_covers_every_area(builtin_run: tuple[SimResult, dict]) -> None:
    _, rep = builtin_run
    low = {a: v["coverage"] for a, v in rep["areas"].items() if v["coverage"] < 0.99}
    assert low == {}
    assert all(v["by"] is not None for v in rep["areas"].values())


def test_each_key_target_is_measured_once_by_a_vehicle_with_its_sensor(
    builtin_run: tuple[SimResult, dict],
) -> None:
    res, rep = builtin_run
    sc = res.scenario
    for kt in sc.key_targets:
        entry = rep["key_targets"][kt.id]
        assert len(entry["measured_by_all"]) == 1, (kt.id, entry)
        assert kt.sensors & sc.vehicle(entry["measured_by"]).sensors
        assert entry["found_at_s"] <= entry["measured_at_s"]


def test_radio_range_restricts_the_builtin_fleet(builtin_run: tuple[SimResult, dict]) -> None:
    _, rep = builtin_run
    m = rep["messages"]
    assert m["sent"] > 0 and m["delivered"] > 0
    assert m["dropped_out_of_range"] > 0  # the launch pairs are ~3 km apart, radios reach 1-1.5 km


def test_time_accounting_adds_up_to_the_mission_time(builtin_run: tuple[SimResult, dict]) -> None:
    _, rep = builtin_run
    for vid, v in rep["vehicles"].items():
        total = v["navigation_s"] + v["mapping_s"] + v["close_in_s"]
        assert total == pytest.approx(v["mission_time_s"], abs=1e-6), vid
    assert rep["makespan_s"] == max(v["mission_time_s"] for v in rep["vehicles"].values())


# ---- flight: the vehicles fly what they are told ----------------------------------------------------
def _distance_to_plan(plan: VehiclePlan, pts: np.ndarray) -> np.ndarray:
    g = plan._geometry
    seg = g.b - g.a
    den = np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12)
    out = np.empty(len(pts))
    for k, p in enumerate(pts):
        t = np.clip(np.einsum("ij,ij->i", p - g.a, seg) / den, 0.0, 1.0)
        out[k] = np.min(np.linalg.norm(g.a + t[:, None] * seg - p, axis=1))
    return out


def test_a_vehicle_flies_its_plan_closely_and_on_time(small: tuple[Scenario, Plan]) -> None:
    sc, plan = small
    res = FleetSim(sc, plan, agent_factory=PlanFollower).run()
    for i, vid in enumerate(res.log.vehicle_ids):
        vp = plan.vehicles[vid]
        home = res.home_at_s[vid]
        assert home is not None
        assert home == pytest.approx(vp.flight_time_s, rel=0.01, abs=2.0)
        flying = res.log.activity[:, i] != 7
        d = _distance_to_plan(vp, res.log.pos_m[flying, i][::3])
        assert np.percentile(d, 99) < 10.0 and d.max() < 20.0, (vid, d.max())


def test_pre_plan_only_flight_covers_the_areas_but_misses_the_key_target(
    small: tuple[Scenario, Plan],
) -> None:
    sc, plan = small
    rep = build_report(FleetSim(sc, plan, agent_factory=PlanFollower).run())
    assert all(a["coverage"] >= 0.99 for a in rep["areas"].values())
    assert rep["unmeasured_key_targets"] == 1
    assert rep["key_targets"]["D1"]["found_by"] is not None  # seen, but nobody flew the orbit


def test_an_inserted_orbit_counts_as_the_measurement(small: tuple[Scenario, Plan]) -> None:
    sc, plan = small
    kt = sc.key_targets[0]
    v = sc.vehicle("U2")
    vp = plan.vehicles["U2"]
    leg = vp.navigation_legs()[1]
    vp2 = insert_point_task(vp, v, kt.id, kt.position_m, kt.survey_radius_m, kt.survey_time_s, leg)
    plan2 = dataclasses.replace(plan, vehicles={**plan.vehicles, "U2": vp2})
    rep = build_report(FleetSim(sc, plan2, agent_factory=PlanFollower).run())
    entry = rep["key_targets"]["D1"]
    assert entry["measured_by_all"] == ["U2"]
    orbit_start = vp2.cumulative_m[vp2.task_lines(kt.id)[0]] / vp2.speed_m_s
    assert entry["measured_at_s"] == pytest.approx(orbit_start, abs=5.0)
    assert rep["vehicles"]["U2"]["close_in_s"] == pytest.approx(kt.survey_time_s, abs=1.0)
    assert "D1" in rep["vehicles"]["U2"]["tasks"]


def test_sensing_happens_exactly_within_the_sensing_range(small: tuple[Scenario, Plan]) -> None:
    sc, plan = small
    res = FleetSim(sc, plan, agent_factory=PlanFollower).run()
    log = res.log
    kt = sc.key_targets[0]
    for t, vid in res.first_seen[kt.id]:
        i = log.vehicle_ids.index(vid)
        k = int(round(t / res.params.dt_s))
        rp = sc.vehicle(vid).sensing_range_m
        d = np.linalg.norm(log.pos_m[:, i] - np.asarray(kt.position_m), axis=1)
        assert d[k] <= rp and (k == 0 or d[k - 1] > rp)
    ob = sc.obstacles[0]
    for t, vid in res.obstacle_seen[ob.id]:
        i = log.vehicle_ids.index(vid)
        k = int(round(t / res.params.dt_s))
        c = clearance_matrix(log.pos_m[:, i], [ob])[:, 0]
        assert c[k] <= sc.vehicle(vid).sensing_range_m


def test_clearance_matrix_matches_the_scalar_definition() -> None:
    from common.scenario import obstacle_clearance_m
    from common.types import Obstacle

    obs = [Obstacle("S", (0, 0, 100), 50.0), Obstacle("C", (300, 0, 0), 40.0, 150.0),
           Obstacle("C2", (100, 50, 0), 30.0, 80.0)]
    rng = np.random.default_rng(0)
    pts = rng.uniform([-200, -200, -20], [500, 200, 300], size=(200, 3))
    want = np.array([[obstacle_clearance_m(p, o) for o in obs] for p in pts])
    # one chunk (small inputs), many chunks (large), and a single obstacle
    np.testing.assert_allclose(clearance_matrix(pts, obs), want, atol=1e-9)
    big = np.repeat(pts[None], 200, axis=0)  # 40 000 points x 3 obstacles: past one chunk
    np.testing.assert_allclose(clearance_matrix(big, obs)[7], want, atol=1e-9)
    np.testing.assert_allclose(clearance_matrix(pts, obs[1:2])[:, 0], want[:, 1], atol=1e-9)


# ---- determinism ------------------------------------------------------------------------------------
def _strip(rep: dict) -> dict:
    return {k: v for k, v in rep.items() if k != "wall_time_s"}


def test_a_run_is_deterministic_for_a_seed(small: tuple[Scenario, Plan]) -> None:
    sc, plan = small
    params = SimParams(comm_loss=0.2, comm_jitter_s=0.5)
    a = build_report(FleetSim(sc, plan, seed=5, params=params).run())
    b = build_report(FleetSim(sc, plan, seed=5, params=params).run())
    c = build_report(FleetSim(sc, plan, seed=6, params=params).run())
    assert _strip(a) == _strip(b)
    assert a["messages"] != c["messages"]  # the loss draws follow the seed


def _flown(sc: Scenario, faults: Faults) -> tuple[dict, list]:
    """A run from scratch (its own pre-plan, the real agent with the correction on): report and events."""
    plan, _ = preplan(sc, generations=15)
    fac = factory_for(sc, correction=True)
    res = FleetSim(sc, plan, agent_factory=fac, agent_kind=fac.agent_kind, faults=faults).run()
    return _strip(build_report(res)), res.events


def test_a_run_does_not_depend_on_the_runs_flown_before_it_in_the_process() -> None:
    # Module-level state that outlives a run (a cache whose results are changed later or keyed on
    # approximate values, a global counter or unseeded RNG, a class attribute set at run time) would
    # make the same run give another result once a different one has been flown in the process.
    # This one re-lays an area round an obstacle, detours round one and takes over from the member lost.
    sc = random_scenario(np.random.default_rng(3), name="gen-3", n_vehicles=3, n_areas=4, n_key_targets=2,
                         n_obstacles=2, width_m=2200.0, height_m=1600.0, area_size_m=(300.0, 500.0), seed=3)
    first = _flown(sc, Faults((Fail("U1", 250.0),)))
    between = _flown(parse_scenario_yaml(SMALL), Faults((Fail("U2", 200.0),)))
    again = _flown(sc, Faults((Fail("U1", 250.0),)))
    assert {"relayout", "detour", "area_taken_over"} <= {e["kind"] for e in first[1]}
    assert between[0]["scenario"] != first[0]["scenario"]
    assert again[0]["makespan_s"] == first[0]["makespan_s"]
    assert again[1] == first[1]  # the same events, at the same times
    assert again[0] == first[0]


def test_bad_parameters_are_refused(small: tuple[Scenario, Plan]) -> None:
    sc, plan = small
    with pytest.raises(ValueError):
        SimParams(dt_s=0.0)
    with pytest.raises(ValueError):
        SimParams(dt_s=1.0, agent_period_s=0.5)
    with pytest.raises(ValueError):
        FleetSim(sc, plan, valuation="cheapest")


def test_time_cap_stops_the_run(small: tuple[Scenario, Plan]) -> None:
    sc, plan = small
    res = FleetSim(sc, plan, params=SimParams(time_cap_s=100.0)).run()
    rep = build_report(res)
    assert res.time_capped and math.isclose(res.sim_time_s, 100.0)
    assert not any(v["home"] for v in rep["vehicles"].values())
    assert rep["makespan_s"] == pytest.approx(100.0)
