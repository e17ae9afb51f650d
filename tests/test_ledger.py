"""The task ledger: no task is dropped silently, effort on a task is bounded, the report says why.

Unit tests on the agent (the tiny worlds of test_agent.py) and whole-fleet runs of small hand-made
scenarios: a key target beside a tower (its survey orbit crosses the tower's keep-out, which used to
send a vehicle home -> target -> home until its endurance ran out), several obstacles across an
area's lines and the routes, and the built-in scenario.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from test_agent import D1, World, east_vehicle, make_vehicle, strip
from test_agent_market import Relauncher

from common.agent_io import Observations, OwnState
from common.generate import random_scenario
from common.messages import Command as GcsCommand
from common.plan import Plan, VehiclePlan, build_vehicle_plan
from common.scenario import builtin_scenario, parse_scenario_yaml
from common.types import Obstacle, Scenario
from companion.agent import Agent, AgentParams
from experiments.runs import preplan
from experiments.sim_cli import ledger_counts
from experiments.sim_safety import factory_for
from sitl_mock.fleetsim import FleetSim
from sitl_mock.report import LEDGER_TERMINAL, build_report

TOWER = """
version: 1
name: target-beside-a-tower
seed: 3
region: {width: 2400, height: 1600}
vehicles:
  - {id: U1, airframe: fixed-wing-a, start: [200, 150, 120, 45]}
  - {id: U2, airframe: multirotor-a, start: [350, 120, 100, 30]}
areas:
  - {id: A1, polygon: [[300, 400], [850, 400], [850, 800], [300, 800]], altitude: 120, sensors: [rgb]}
  - {id: A2, polygon: [[1400, 450], [1950, 450], [1950, 900], [1400, 900]], altitude: 120, sensors: [rgb]}
  - {id: A3, polygon: [[800, 1050], [1350, 1050], [1350, 1450], [800, 1450]], altitude: 120, sensors: [rgb]}
key_targets:   # 30 m beside the tower: the 80 m orbit passes 10 m from its surface, inside every R^s
  - {id: D1, position: [1120, 700, 0], sensors: [rgb], survey_radius: 80, survey_time: 60}
obstacles:
  - {id: O1, center: [1150, 700, 0], radius: 40, height: 220}
"""


def _orbitless(plan: VehiclePlan, tid: str) -> VehiclePlan:
    """``plan`` with the orbit of ``tid`` turned into a navigation line (as a correction's detour that
    cuts an orbit leaves it): the task is still in the plan, with no orbit line."""
    lines = tuple(dataclasses.replace(ln, kind="navigation") if ln.task == tid and ln.kind == "mapping"
                  else ln for ln in plan.lines)
    return dataclasses.replace(plan, lines=lines)


def _events(world: World, kind: str, tid: str | None = None) -> list[Any]:
    return [e for e in world.events if e.kind == kind and (tid is None or e.id == tid)]


# ---- the agent ---------------------------------------------------------------------------------------
def test_a_plan_error_puts_the_task_back_on_the_market_and_another_vehicle_wins_it() -> None:
    v1, p1 = east_vehicle("U1")
    v2 = make_vehicle("U2", (600.0, -300.0, 100.0))
    a1, a2 = Agent(v1, p1), Agent(v2, build_vehicle_plan(v2, []))
    world = World([a1, a2], key_targets=[D1])
    world.followers = {a.id: Relauncher(a.vehicle) for a in world.agents}
    world.run(600.0, until="inserted")
    assert a1.auction.holder("D1") == "U1" and "D1" in a1.plan.point_tasks
    a1.plan = _orbitless(a1.plan, "D1")  # the orbit is gone from the plan
    world.run(world.t + 60.0, until="won")
    kinds = [e.kind for e in world.events if e.vehicle == "U1" and e.id == "D1"]
    assert kinds[kinds.index("plan_error"):kinds.index("plan_error") + 2] == ["plan_error", "released"]
    assert _events(world, "released", "D1")[0].data["reason"] == "plan_error"
    world.run(world.t + 30.0)
    # U2 (finished, at home) won it and was sent out for it; U1 no longer bids for it
    assert a2.auction.holder("D1") == "U2" and a1.auction.holder("D1") == "U2"
    assert "D1" in a2.plan.point_tasks and "relaunched" in world.kinds("U2", "D1")
    info = a1.auction.task("D1")
    assert info is not None and not a1.valuation(info).able
    world.run(world.t + 900.0, until="measured_key_target")
    assert _events(world, "measured_key_target", "D1")[0].vehicle == "U2"


def test_a_task_no_vehicle_can_fly_after_plan_errors_is_given_up_as_unmeasurable() -> None:
    v1, p1 = east_vehicle("U1")
    a1 = Agent(v1, p1)
    a1.know_fleet([])  # alone in the fleet
    world = World([a1], key_targets=[D1])
    world.run(600.0, until="inserted")
    a1.plan = _orbitless(a1.plan, "D1")
    world.run(world.t + 20.0, until="unmeasurable")
    (ev,) = _events(world, "unmeasurable", "D1")
    assert ev.data["reason"] == "plan_error" and ev.data["vehicles"] == ["U1"]
    world.run(world.t + 5.0)
    assert a1.auction.holder("D1") is None and "D1" not in a1.auction.held_tasks()
    world.run(world.t + 2000.0)
    assert a1.done and "relaunched" not in world.kinds("U1", "D1")


def test_the_watchdog_releases_a_task_not_measured_within_its_budget() -> None:
    params = AgentParams(watchdog_slack=0.0, watchdog_margin_s=20.0)
    v, plan = east_vehicle()
    agent = Agent(v, plan, params=params)
    world = World([agent], key_targets=[D1])
    world.run(600.0, until="inserted")
    ins = _events(world, "inserted", "D1")[0]
    remaining_s = plan.flight_time_s - ins.t_s  # the plan's rest when it took the task
    budget_s = remaining_s + ins.data["extra_s"] + params.watchdog_margin_s
    # the vehicle makes no progress (a stuck autopilot): it circles where it is
    pos = world.followers["U1"].pos.copy()
    t = world.t
    while t < ins.t_s + budget_s + 5.0:
        own = OwnState(t, (float(pos[0]), float(pos[1]), float(pos[2])), 0.0, 0.0, 18.0)
        agent.step(t, Observations(own), [])
        t += 1.0
    events = agent.pop_events()
    (dog,) = [e for e in events if e.kind == "watchdog"]
    assert dog.data["budget_s"] == pytest.approx(budget_s, abs=1.0)
    assert dog.data["extra_s"] > dog.data["budget_s"]
    assert dog.t_s == pytest.approx(ins.t_s + budget_s, abs=2.0)
    assert [e.data["reason"] for e in events if e.kind == "released"] == ["watchdog"]
    assert "D1" not in agent.plan.point_tasks
    info = agent.auction.task("D1")
    assert info is not None and not agent.valuation(info).able


def test_no_watchdog_on_a_task_flown_in_time_and_its_knobs_are_checked() -> None:
    v, plan = east_vehicle()
    agent = Agent(v, plan, params=AgentParams(watchdog_slack=0.0, watchdog_margin_s=0.0))
    world = World([agent], key_targets=[D1])
    world.run(900.0)
    assert "D1" in agent.completed and not _events(world, "watchdog")
    for bad in ({"watchdog_slack": -0.1}, {"watchdog_margin_s": math.nan}, {"max_relaunches": -1}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            AgentParams(**bad)  # type: ignore[arg-type]


def test_a_recalled_vehicle_abandons_the_areas_ahead_and_releases_what_it_holds() -> None:
    v, plan = east_vehicle(areas=[strip("A1", 300.0, 800.0, 0.0), strip("A2", 2000.0, 2500.0, 0.0)])
    agent = Agent(v, plan)
    world = World([agent], key_targets=[D1])
    world.run(600.0, until="inserted")
    world.run(world.t + 15.0)  # A1 entered by now: started, so not abandoned
    assert world.followers["U1"].pos[0] > 300.0 and "D1" in agent.plan.point_tasks
    agent.step(world.t, world.observe(agent), [GcsCommand("gcs", 1, world.t, "return", None)])
    events = agent.pop_events()
    assert [(e.id, e.data["reason"]) for e in events if e.kind == "area_abandoned"] == [("A2", "recalled")]
    assert [(e.id, e.data["reason"]) for e in events if e.kind == "released"] == [("D1", "recalled")]


def test_an_endurance_too_short_for_the_plan_sends_the_vehicle_home_with_reasons() -> None:
    v, plan = east_vehicle(areas=[strip("A1", 300.0, 800.0, 0.0), strip("A2", 3000.0, 3500.0, 0.0)],
                           endurance_s=200.0)
    agent = Agent(v, plan)
    world = World([agent])
    world.run(400.0)
    (fin,) = [e for e in world.events if e.kind == "finished"]
    assert fin.data["reason"] == "beyond_endurance"
    # home from where it turned: flown + the way home (x 1.2 + a turn) within the endurance margin
    assert fin.t_s < v.endurance_s - agent.params.endurance_margin_s
    assert [(e.id, e.data["reason"]) for e in world.events if e.kind == "area_abandoned"] == [
        ("A2", "beyond_endurance")]


# ---- whole-fleet runs -------------------------------------------------------------------------------
def _run(sc: Scenario, plan: Plan | None = None, generations: int = 100) -> dict[str, Any]:
    if plan is None:
        plan, _ = preplan(sc, generations=generations)
    return build_report(FleetSim(sc, plan, agent_factory=factory_for(sc, correction=True)).run())


def _terminal(rep: dict[str, Any]) -> None:
    """Every task of the ledger ends in a terminal state of its kind, a failed one with a reason."""
    ledger = rep["ledger"]
    dropped = {k: t for k, t in ledger["tasks"].items() if t["state"] == "dropped"}
    assert ledger["counts"]["dropped"] == 0, dropped
    for tid, t in ledger["tasks"].items():
        assert t["state"] in LEDGER_TERMINAL[t["kind"]], (tid, t)
        failed = t["state"] in ("abandoned", "unmeasurable")
        assert (t["reason"] is not None) == failed, (tid, t)
    assert sum(ledger["counts"].values()) == len(ledger["tasks"])
    # a target an agent says it measured and the flight did not is named (a cut orbit: plan_error)
    said = {e["id"] for e in rep["events"] if e["kind"] == "measured_key_target"}
    for k in said:
        if rep["key_targets"][k]["measured_by"] is None:
            assert ledger["tasks"][k]["state"] == "unmeasurable", (k, ledger["tasks"][k])


@pytest.fixture(scope="module")
def tower() -> dict[str, Any]:
    return _run(parse_scenario_yaml(TOWER))


def test_a_target_beside_a_tower_sends_no_vehicle_round_in_a_loop(tower: dict[str, Any]) -> None:
    rep = tower
    relaunches = [e["vehicle"] for e in rep["events"] if e["kind"] == "relaunched" and e["id"] == "D1"]
    assert all(relaunches.count(v) <= 1 for v in set(relaunches)), relaunches
    valued = max((e["extra_s"] for e in rep["events"] if e["kind"] == "inserted" and e["id"] == "D1"),
                 default=0.0)
    assert rep["makespan_s"] <= 1.5 * (rep["preplan_makespan_s"] + valued)
    d1 = rep["ledger"]["tasks"]["D1"]
    assert d1["state"] in ("measured", "unmeasurable")
    if d1["state"] == "unmeasurable":
        assert d1["reason"] == "obstructed"
        assert rep["key_targets"]["D1"]["measured_by"] is None
    # every plan error (a correction cutting the orbit) is followed by the task's release on that vehicle
    errors = [(e["vehicle"], e["t"]) for e in rep["events"] if e["kind"] == "plan_error" and e["id"] == "D1"]
    released = {(e["vehicle"], e["t"]) for e in rep["events"] if e["kind"] == "released" and e["id"] == "D1"}
    assert set(errors) <= released
    _terminal(rep)
    assert ledger_counts(rep).startswith("A 3/0 K ")


def test_the_builtin_scenario_maps_every_area_and_measures_every_found_target() -> None:
    rep = _run(builtin_scenario(), generations=30)
    _terminal(rep)
    tasks = rep["ledger"]["tasks"]
    assert {t["state"] for t in tasks.values() if t["kind"] == "area"} == {"mapped"}
    found = {k for k, v in rep["key_targets"].items() if v["found_by"] is not None}
    assert found and all(tasks[k]["state"] == "measured" for k in found)
    assert not [e for e in rep["events"] if e["kind"] in ("released", "watchdog", "unmeasurable",
                                                          "area_abandoned", "plan_error")]
    # an area's owner is its pre-plan's vehicle, for the whole run
    for aid, t in tasks.items():
        if t["kind"] == "area":
            assert [o["vehicle"] for o in t["owners"]] == [rep["areas"][aid]["by"]]


def _adversarial(seed: int) -> Scenario:
    """A random scenario whose every key target has a tower 20-40 m beside it and whose areas have
    towers on their lines: what the tuned scenarios never show."""
    rng = np.random.default_rng([seed, 11])
    base = random_scenario(rng, name=f"adversarial-{seed}", n_vehicles=3, n_areas=4, n_key_targets=3,
                           n_obstacles=0, width_m=2400.0, height_m=1800.0, area_size_m=(300.0, 500.0),
                           survey_radius_m=80.0, seed=seed)
    obstacles: list[Obstacle] = []
    for kt in base.key_targets:
        a = rng.uniform(0.0, 2.0 * math.pi)
        d = 30.0 + rng.uniform(20.0, 40.0)  # the tower's radius is 30 m: its surface 20-40 m away
        c = (kt.position_m[0] + d * math.cos(a), kt.position_m[1] + d * math.sin(a), 0.0)
        obstacles.append(Obstacle(f"T{kt.id}", c, 30.0, 200.0))
    for area in base.areas:
        xy = np.asarray(area.polygon_m, dtype=float).mean(axis=0)
        obstacles.append(Obstacle(f"O{area.id}", (float(xy[0]), float(xy[1]), 0.0), 35.0, 200.0))
    width, height = base.region.width_m, base.region.height_m
    keep = [ob for ob in obstacles if 0.0 <= ob.center_m[0] <= width and 0.0 <= ob.center_m[1] <= height
            and all(math.dist(ob.center_m[:2], kt.position_m[:2]) > ob.radius_m for kt in base.key_targets)
            and all(math.dist(ob.center_m[:2], v.start_m[:2]) > ob.radius_m + 2.0 * v.safety_radius_m
                    for v in base.vehicles)]
    return dataclasses.replace(base, obstacles=tuple(keep))


@pytest.mark.parametrize("seed", [0, 2])
def test_every_task_of_an_adversarial_run_ends_in_a_terminal_state(seed: int) -> None:
    sc = _adversarial(seed)
    assert len(sc.obstacles) >= len(sc.key_targets)
    rep = _run(sc, generations=20)
    _terminal(rep)
    assert not rep["time_capped"]
    for v in rep["vehicles"].values():
        assert v["home"]
    relaunches = [(e["vehicle"], e["id"]) for e in rep["events"] if e["kind"] == "relaunched"]
    assert len(relaunches) == len(set(relaunches))  # at most once per vehicle and task


# ---- an orbit a correction re-joins past -----------------------------------------------------------
class _SkipOrbit:
    """A corrector that, ``skip`` times, re-joins the plan at the end of the key target orbit being
    flown, a few seconds into it (as a correction meeting a neighbour on the orbit does)."""

    def __init__(self, inner: Any, skip: int) -> None:
        self.inner, self.skip = inner, skip
        self.optional_tasks: frozenset[str] = frozenset()
        self.active = False

    def step(self, now: float, own: OwnState, plan: VehiclePlan, progress: Any, *args: Any) -> Any:
        from common.plan import Progress
        from companion.correction import CorrectionOutcome
        ln = plan.lines[progress.line_index]
        if self.skip > 0 and ln.task in plan.point_tasks and ln.kind == "mapping" and progress.along_m > 30.0:
            self.skip -= 1
            return CorrectionOutcome(plan, Progress(progress.line_index + 1, 0.0),
                                     [("correction_done", "U1",
                                       {"rejoin_m": ln.length_m - progress.along_m})])
        return CorrectionOutcome()


def _skipping_world(skip: int, **params: Any) -> tuple[Agent, World]:
    v1, p1 = east_vehicle("U1")
    a1 = Agent(v1, p1, params=AgentParams(**params))
    a1.know_fleet([])
    a1.corrector = _SkipOrbit(a1.corrector, skip)  # type: ignore[assignment]
    return a1, World([a1], key_targets=[D1])


def test_an_orbit_a_correction_re_joins_past_is_flown_again_not_called_measured() -> None:
    a1, world = _skipping_world(skip=1)
    world.run(3000.0)
    kinds = world.kinds("U1", "D1")
    assert kinds.count("orbit_skipped") == 1 and kinds.count("started_close_in") == 2
    assert kinds.index("orbit_skipped") < kinds.index("measured_key_target")
    # measured once, after the second orbit was flown whole (its survey time, 40 s)
    (measured,) = _events(world, "measured_key_target", "D1")
    second = _events(world, "started_close_in", "D1")[1]
    assert measured.t_s - second.t_s >= 0.95 * D1.survey_time_s
    assert _events(world, "orbit_skipped", "D1")[0].data["flown_frac"] < 0.95
    assert a1.done and "D1" not in a1.released
    # the re-inserted orbit is valued like any insertion: the makespan check's bound grows by it
    assert [float(str(e.data["added_s"])) > 0.0 for e in _events(world, "inserted", "D1")] == [True, True]


def test_an_orbit_skipped_more_than_max_orbit_reflies_is_released_and_with_0_it_counts_as_flown() -> None:
    a1, world = _skipping_world(skip=3, max_orbit_reflies=2)
    world.run(4000.0)
    kinds = world.kinds("U1", "D1")
    assert kinds.count("orbit_skipped") == 3 and "measured_key_target" not in kinds
    assert "D1" in a1.released and kinds[kinds.index("released") - 1] == "orbit_skipped"
    # off: the skipped orbit is logged measured (the run report's ledger then names the miss)
    _, off = _skipping_world(skip=1, max_orbit_reflies=0)
    off.run(3000.0)
    assert "orbit_skipped" not in off.kinds("U1", "D1") and "measured_key_target" in off.kinds("U1", "D1")
    with pytest.raises(ValueError, match="max_orbit_reflies"):
        AgentParams(max_orbit_reflies=-1)


@pytest.mark.parametrize(("coverage", "said", "state"), [
    (0.9975, False, "mapped"), (0.60, False, "dropped"), (0.9693, True, "mapped"),
    (0.9693, False, "dropped")])
def test_an_area_mapped_before_its_vehicle_ran_out_of_endurance_is_mapped(coverage: float, said: bool,
                                                                         state: str) -> None:
    """A vehicle that stops before its plan's end (here: out of endurance) has still mapped the areas its
    swaths covered, and those whose lines it says it had all flown (``mapped_own_area``: a correction
    may have passed over a stretch, as a vehicle that finishes may); one it only began is not called
    mapped."""
    from sitl_mock.report import MAPPED_SHARE_OF_REACHABLE, build_ledger

    sc = builtin_scenario()
    a = sc.areas[0]
    v = next(x for x in sc.vehicles if a.mappable_by(x))
    events = [{"t": 900.0, "vehicle": v.id, "kind": "finished", "id": v.id, "reason": "beyond_endurance",
               "remaining_m": 1465.0}]
    if said:
        events.append({"t": 900.0, "vehicle": v.id, "kind": "mapped_own_area", "id": a.id,
                       "reason": "beyond_endurance"})
    areas = {a.id: {"by": v.id, "coverage": coverage, "reachable": 1.0, "fleet_reachable": 1.0}}
    ledger = build_ledger(sc, {v.id: [a.id]}, events, areas, {}, {v.id: [a.id]})
    assert ledger["tasks"][a.id]["state"] == state
    assert (coverage >= MAPPED_SHARE_OF_REACHABLE or said) == (state == "mapped")
    if said:  # its holding ends at the stop
        assert ledger["tasks"][a.id]["owners"] == [{"vehicle": v.id, "from_s": 0.0, "to_s": 900.0}]


def test_a_vehicle_stopping_early_says_which_of_its_areas_it_had_flown_and_abandons_the_rest() -> None:
    """Out of endurance after its first area: the area it flew every line of is stated mapped at the
    stop (the ledger needs no plan's end for it), the one ahead is abandoned, nothing else is said."""
    v, plan = east_vehicle(areas=[strip("A1", 200.0, 700.0, 0.0), strip("A2", 1500.0, 2000.0, 0.0)])
    agent = Agent(v, plan)
    world = World([agent])
    world.run(60.0)  # A1 (x 200-700 m at 18 m/s) is behind, A2 ahead
    assert not _events(world, "finished")
    agent.vehicle = dataclasses.replace(agent.vehicle, endurance_s=agent.airborne_s + 60.0)
    world.run(world.t + 5.0)
    (fin,) = _events(world, "finished")
    assert fin.data["reason"] == "beyond_endurance"
    said = {k: [(e.id, e.data["reason"]) for e in _events(world, k)]
            for k in ("mapped_own_area", "area_abandoned")}
    assert said == {"mapped_own_area": [("A1", "beyond_endurance")],
                    "area_abandoned": [("A2", "beyond_endurance")]}


class _PassOver:
    """A corrector that, once, starts an episode for ``cause`` and replaces the plan by the flight home,
    passing over every area ahead (a re-join far ahead)."""

    def __init__(self, cause: str, home: VehiclePlan) -> None:
        self.cause, self.home = cause, home
        self.optional_tasks: frozenset[str] = frozenset()
        self.done = False

    def step(self, now: float, own: OwnState, plan: VehiclePlan, progress: Any, *args: Any) -> Any:
        from common.plan import Progress
        from companion.correction import CorrectionOutcome
        if self.done:
            return CorrectionOutcome()
        self.done = True
        return CorrectionOutcome(self.home, Progress(0, 0.0), [("correction_started", self.cause, {})])


@pytest.mark.parametrize(("cause", "tower_y_m", "reason"), [
    ("U2", None, "skipped_line"), ("O1", 150.0, "keep_out"), ("O1", 1500.0, "skipped_line")])
def test_an_area_a_correction_passes_over_is_abandoned_for_what_it_avoided(
        cause: str, tower_y_m: float | None, reason: str) -> None:
    """Passed over for a neighbour, an area's lines were skipped to keep the separation (``skipped_line``);
    for an obstacle, it is a keep-out (which the soak checks against the obstacles) only if a detour
    round that obstacle could cut its lines; an area a give-up's re-join passes over far from it is
    ``skipped_line`` too."""
    from common.agent_io import SeenObstacle
    from companion.fleet import Peer
    v1 = make_vehicle("U1", (0.0, 0.0, 100.0))
    v2 = make_vehicle("U2", (0.0, 2000.0, 100.0))
    p1 = build_vehicle_plan(v1, [strip("A1", 500.0, 1500.0, 0.0)])
    a1 = Agent(v1, p1)
    a1.know_fleet([Peer(v1, p1), Peer(v2, build_vehicle_plan(v2, [strip("A2", 500.0, 1500.0, 2000.0)]))])
    if tower_y_m is not None:
        a1.known_obstacles["O1"] = SeenObstacle("O1", (1000.0, tower_y_m, 0.0), 20.0, 200.0)
    a1.corrector = _PassOver(cause, build_vehicle_plan(v1, []))  # type: ignore[assignment]
    a1.step(0.0, Observations(OwnState(0.0, (0.0, 0.0, 100.0), 0.0, 0.0, 18.0)), [])
    a1.step(1.0, Observations(OwnState(1.0, (18.0, 0.0, 100.0), 0.0, 0.0, 18.0)), [])
    assert a1.abandoned_areas == {"A1": reason}


def test_a_vehicle_out_of_endurance_inside_an_orbit_releases_the_target_and_never_claims_it() -> None:
    """The endurance runs out while the vehicle circles a key target: it turns home, gives the target
    back with that reason (another vehicle may still measure it) and never says it measured it."""
    v, plan = east_vehicle()
    agent = Agent(v, plan)
    world = World([agent], key_targets=[D1])
    world.run(600.0, until="started_close_in")
    assert _events(world, "started_close_in", "D1") and not _events(world, "measured_key_target")
    # what is left of the endurance no longer covers the way home: as if the battery were older
    agent.vehicle = dataclasses.replace(agent.vehicle, endurance_s=agent.airborne_s + 60.0)
    world.run(world.t + 300.0)
    (fin,) = _events(world, "finished")
    assert fin.data["reason"] == "beyond_endurance"
    assert [(e.id, e.data["reason"]) for e in _events(world, "released")] == [("D1", "beyond_endurance")]
    assert not _events(world, "measured_key_target")
