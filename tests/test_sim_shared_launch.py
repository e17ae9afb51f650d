"""The in-process simulator flies a whole fleet from one launch site (tests/data/shared_launch.yaml:
paper-4x12 with its two fixed wings and two multirotors starting 8-55 m apart).

Without the departure slots the four would be airborne at their start poses together, well inside
each other's safety radius; with them the report shows no safety episode, every vehicle flies its
mission and lands, every area is mapped and every key target measured, and the report says who waited
how long: a waiting vehicle is on the ground, its mission time runs from its departure."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from common.agent_io import FollowPath
from common.launch import launch_schedule, retakeoff_clearance_m
from common.lines import Line
from common.plan import Plan, VehiclePlan, build_vehicle_plan
from common.scenario import load_scenario
from common.types import Area, Scenario, Vehicle
from companion.agent_protocol import AgentBase
from experiments.runs import simulate
from experiments.sim_safety import factory_for
from sitl_mock.fleetsim import FleetSim, SimParams, SimResult
from sitl_mock.report import build_report
from sitl_mock.sim_flight import ACTIVITY_NAMES

pytestmark = pytest.mark.system
SHARED = Path(__file__).parent / "data" / "shared_launch.yaml"


@pytest.fixture(scope="module")
def run() -> tuple[SimResult, dict[str, Any]]:
    res = simulate(load_scenario(SHARED))
    return res, build_report(res)


def test_the_layout_needs_a_sequence() -> None:
    sc = load_scenario(SHARED)
    kinds = {v.kind for v in sc.vehicles}
    assert kinds == {"fixed_wing", "multirotor"}
    inside = [(a.id, b.id) for i, a in enumerate(sc.vehicles) for b in sc.vehicles[i + 1:]
              if math.dist(a.start_m, b.start_m) < max(a.safety_radius_m, b.safety_radius_m)]
    assert len(inside) >= 4  # all at their start poses at once: that many pairs inside R^s
    assert launch_schedule(sc).groups == (("U1", "U3", "U2", "U4"),)


def test_no_safety_episode_and_the_mission_completes(run: tuple[SimResult, dict[str, Any]]) -> None:
    res, rep = run
    assert rep["safety_violations"] == 0, rep["safety_episodes"]
    assert rep["min_separation_m"] >= 60.0
    assert not rep["time_capped"]
    assert all(v["home"] for v in rep["vehicles"].values())
    low = {a: v["coverage"] for a, v in rep["areas"].items() if v["coverage"] < 0.97}
    assert low == {}
    assert rep["unmeasured_key_targets"] == 0 and rep["conflicts"] == 0


def test_each_waits_on_the_ground_for_its_slot_and_its_mission_time_runs_from_departure(
        run: tuple[SimResult, dict[str, Any]]) -> None:
    res, rep = run
    sched = launch_schedule(res.scenario)
    assert rep["launch"]["groups"] == [["U1", "U3", "U2", "U4"]]
    log = res.log
    waiting = ACTIVITY_NAMES.index("waiting")
    back = []
    for i, vid in enumerate(log.vehicle_ids):
        wait = sched.wait_s(vid)
        entry = rep["vehicles"][vid]
        assert entry["launch_wait_s"] == pytest.approx(wait, abs=res.params.dt_s)
        before = log.t_s < wait - 1e-9
        assert np.all(log.activity[before, i] == waiting)
        assert np.all(log.pos_m[before, i, 2] == 0.0)  # on the ground
        after = np.flatnonzero(~before)[0]
        assert log.activity[after, i] != waiting
        assert np.allclose(log.pos_m[after, i], res.scenario.vehicle(vid).start_m)  # at its start pose
        back.append(entry["launch_wait_s"] + entry["mission_time_s"])
        assert entry["mission_time_s"] == pytest.approx(res.home_at_s[vid] - entry["launch_wait_s"], abs=1e-6)
    assert rep["makespan_s"] == pytest.approx(max(back))
    # nobody senses anything while on the ground
    first = {e["vehicle"]: e["t"] for e in reversed(rep["events"]) if e["kind"] == "sensed_obstacle"}
    for vid, t in first.items():
        assert t >= sched.wait_s(vid) - 1e-9


# ---- coming back to the shared site ------------------------------------------------------------------
def _homecoming() -> tuple[Scenario, Plan]:
    """The four vehicles of the shared site, each mapping one strip 700 m out in its own direction
    (0, 90, 45 and 20 degrees), the strips' lengths chosen so that all four are planned to be back at
    the same moment (their departures are 0-291 s apart): four approaches to starts 8-55 m apart at
    once."""
    base = load_scenario(SHARED)
    vehicles = list(base.vehicles)
    sched = launch_schedule(base)
    bearing = {"U1": 0.0, "U2": 90.0, "U3": 45.0, "U4": 20.0}

    def lay(lengths: dict[str, float]) -> tuple[dict[str, list[Any]], list[Area]]:
        out: dict[str, list[Any]] = {}
        areas = []
        for v in vehicles:
            a = math.radians(bearing[v.id])
            x0, y0 = v.start_m[0] + 700.0 * math.cos(a), v.start_m[1] + 700.0 * math.sin(a)
            x1, y1 = x0 + lengths[v.id] * math.cos(a), y0 + lengths[v.id] * math.sin(a)
            out[v.id] = [_Strip((Line("mapping", f"A{v.id}", (x0, y0, 120.0), (x1, y1, 120.0), a, a),))]
            nx, ny = -30.0 * math.sin(a), 30.0 * math.cos(a)
            areas.append(Area(f"A{v.id}", ((x0 + nx, y0 + ny), (x0 - nx, y0 - ny), (x1 - nx, y1 - ny),
                                           (x1 + nx, y1 + ny)), 120.0, frozenset({"rgb"})))
        return out, areas

    lengths = {v.id: 200.0 for v in vehicles}
    target = 0.0
    for _ in range(5):
        layouts, areas = lay(lengths)
        vps = {v.id: build_vehicle_plan(v, layouts[v.id]) for v in vehicles}
        back = {v.id: sched.wait_s(v.id) + vps[v.id].flight_time_s for v in vehicles}
        target = max(target, *back.values())
        for v in vehicles:  # out and back: a metre more of strip is two metres more of flight
            lengths[v.id] += 0.5 * (target - back[v.id]) * v.speed_m_s
    sc = dataclasses.replace(base, name="homecoming", areas=tuple(areas), key_targets=(), obstacles=())
    return sc, Plan.of(sc.name, 0, list(vps.values()), lower_bound_s=0.0)


@dataclasses.dataclass(frozen=True)
class _Strip:
    lines: tuple[Line, ...]

    @property
    def entry_pose(self) -> tuple[float, float, float, float]:
        return (*self.lines[0].start_m, self.lines[0].start_heading_rad)

    @property
    def exit_pose(self) -> tuple[float, float, float, float]:
        return (*self.lines[-1].end_m, self.lines[-1].end_heading_rad)


def test_four_vehicles_back_at_one_site_at_once_keep_separation_until_landed() -> None:
    sc, plan = _homecoming()
    sched = launch_schedule(sc)
    planned = [sched.wait_s(vid) + vp.flight_time_s for vid, vp in plan.vehicles.items()]
    assert max(planned) - min(planned) < 5.0  # all four planned back together
    fac = factory_for(sc, correction=True)
    res = FleetSim(sc, plan, agent_factory=fac, agent_kind=fac.agent_kind).run()
    rep = build_report(res)
    assert rep["safety_violations"] == 0, rep["safety_episodes"]
    assert not rep["time_capped"] and all(v["home"] for v in rep["vehicles"].values())
    assert {t["state"] for t in rep["ledger"]["tasks"].values()} == {"mapped"}
    landed = sorted(t for t in res.home_at_s.values() if t is not None)
    assert len(landed) == 4 and len(set(landed)) == 4  # one after another
    # the pairs' closest approach while both airborne, take-off to landing, against the larger R^s
    log = res.log
    airborne = ~np.isin(log.activity, [ACTIVITY_NAMES.index("home"), ACTIVITY_NAMES.index("waiting")])
    for a, u in enumerate(sc.vehicles):
        for b in range(a + 1, len(sc.vehicles)):
            both = airborne[:, a] & airborne[:, b]
            d = np.linalg.norm(log.pos_m[both, a] - log.pos_m[both, b], axis=1)
            assert d.min() >= max(u.safety_radius_m, sc.vehicles[b].safety_radius_m)
    blind = build_report(FleetSim(sc, plan, agent_factory=factory_for(sc, correction=False)).run())
    assert blind["safety_violations"] >= 2  # what the four approaches do flown as planned


class _Relauncher(AgentBase):
    """A stand-in agent: flies its plan; ``again_s`` after it landed, flies it once more (a relaunch)."""

    def __init__(self, plan: VehiclePlan, again_s: float | None) -> None:
        super().__init__(plan)
        self.again_s = again_s
        self._landed_at: float | None = None
        self._flew = False
        self._sent = 0

    def step(self, now: float, observations: Any, inbox: Any) -> tuple[list[Any], list[Any]]:
        own = observations.own
        if self._sent == 0:
            self._sent, self._flew = 1, own.airborne
            return [FollowPath(self.plan.lines, 1)], []
        self._flew = self._flew or own.airborne
        if self._flew and not own.airborne and self._landed_at is None:
            self._landed_at = now
        if (self.again_s is not None and self._sent == 1 and self._landed_at is not None
                and now >= self._landed_at + self.again_s):
            self._sent = 2
            self._flew = False
            self._landed_at = None
            return [FollowPath(self.plan.lines, 2)], []
        self.done = self._sent == 2 or self.again_s is None
        return [], []


def test_a_vehicle_sent_out_again_waits_on_the_ground_until_its_site_is_clear() -> None:
    """U2 and U4 (multirotors) go up and land at once; U4 is sent out again at 500 s, while U1 and U3
    (fixed wings, the real agent) are coming back to starts 30-40 m from its own: it waits on the ground
    until they are far enough (``common.launch.site_clear``; here: landed), then takes off; no pair
    comes inside its safety radius."""
    sc, plan = _homecoming()
    stay = {vid: build_vehicle_plan(sc.vehicle(vid), []) for vid in ("U2", "U4")}
    plan = Plan.of(sc.name, 0, [stay.get(vid, vp) for vid, vp in plan.vehicles.items()], lower_bound_s=0.0)
    real = factory_for(sc, correction=True)
    u4_wait = launch_schedule(sc).wait_s("U4")

    def make(v: Vehicle, vp: VehiclePlan, valuation: str, fleet: str) -> Any:
        if v.id in stay:
            return _Relauncher(vp, 500.0 - u4_wait if v.id == "U4" else None)
        return real(v, vp, valuation, fleet)

    res = FleetSim(sc, plan, agent_factory=make).run()
    rep = build_report(res)
    held = [e for e in rep["events"] if e["kind"] == "takeoff_held"]
    again = [e for e in rep["events"] if e["kind"] == "departed" and e.get("relaunch")]
    assert [e["vehicle"] for e in held] == ["U4"] and [e["vehicle"] for e in again] == ["U4"]
    assert held[0]["t"] == pytest.approx(500.0, abs=2.0) and again[0]["wait_s"] > 0.0
    assert again[0]["t"] == pytest.approx(held[0]["t"] + again[0]["wait_s"])
    assert rep["safety_violations"] == 0, rep["safety_episodes"]
    # when it left, every airborne vehicle of its site was beyond the clearance
    log = res.log
    k = int(np.searchsorted(log.t_s, again[0]["t"] - 1e-9))
    u4 = sc.vehicle("U4")
    on_ground = [ACTIVITY_NAMES.index("home"), ACTIVITY_NAMES.index("waiting")]
    for j, w in enumerate(sc.vehicles):
        if w.id != "U4" and log.activity[k, j] not in on_ground:
            assert math.dist(log.pos_m[k, j], u4.start_m) >= retakeoff_clearance_m(u4, w, sc.launch) - 25.0
    unsequenced = FleetSim(sc, plan, agent_factory=make, params=SimParams(launch_sequence=False)).run()
    assert not [e for e in unsequenced.events if e["kind"] == "takeoff_held"]  # off at once without it
