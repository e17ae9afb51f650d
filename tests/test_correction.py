"""Joint trajectory correction (Alg. 2) flown in the simulator on hand-built worlds.

Each test flies the real agent (``companion.agent.Agent``) in ``sitl_mock.fleetsim.FleetSim`` and reads
the run report: a safety violation is what the report counts (inside ``R^s`` of an obstacle's surface,
or two vehicles closer than the larger ``R^s``), measured on the flown track.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import msgspec
import numpy as np
import pytest

from common.lines import Line
from common.plan import Plan, VehiclePlan, build_vehicle_plan
from common.types import Area, Obstacle, Region, Scenario, Vehicle
from companion.correction import CorrectionParams, rejoin_candidates
from companion.rings import RingParams
from experiments.sim_safety import factory_for
from sitl_mock.fleetsim import FleetSim, SimParams, SimResult
from sitl_mock.report import build_report

D = math.radians


def fixed_wing(vid: str, start: tuple[float, float, float], heading_deg: float, **kw: object) -> Vehicle:
    base = dict(
        id=vid, start_m=start, start_heading_rad=D(heading_deg), speed_m_s=20.0, max_turn_rate_rad_s=D(12),
        max_pitch_rate_rad_s=D(8), pitch_min_rad=D(-15), pitch_max_rad=D(20), sensing_range_m=300.0,
        comm_range_m=3000.0, safety_radius_m=60.0, swath_width_m=100.0, sensors=frozenset({"rgb"}),
        endurance_s=5400.0,
    )
    base.update(kw)
    return Vehicle(**base)  # type: ignore[arg-type]


def multirotor(vid: str, start: tuple[float, float, float], heading_deg: float, **kw: object) -> Vehicle:
    base = dict(speed_m_s=12.0, max_turn_rate_rad_s=D(30), max_pitch_rate_rad_s=D(20), pitch_min_rad=D(-30),
                pitch_max_rad=D(30), sensing_range_m=200.0, safety_radius_m=30.0, swath_width_m=60.0,
                kind="multirotor")
    base.update(kw)
    return fixed_wing(vid, start, heading_deg, **base)


@dataclass(frozen=True)
class StripLayout:
    """One area of a single straight mapping line (``common.plan.LayoutLike``)."""

    lines: tuple[Line, ...]

    @property
    def entry_pose(self) -> tuple[float, float, float, float]:
        ln = self.lines[0]
        return (*ln.start_m, ln.start_heading_rad)

    @property
    def exit_pose(self) -> tuple[float, float, float, float]:
        ln = self.lines[-1]
        return (*ln.end_m, ln.end_heading_rad)


def strip(area_id: str, x0: float, x1: float, y: float, z: float) -> StripLayout:
    h = 0.0 if x1 > x0 else math.pi
    return StripLayout((Line("mapping", area_id, (x0, y, z), (x1, y, z), h, h),))


def world(vehicles: list[Vehicle], layouts: dict[str, list[StripLayout]], areas: list[Area],
          obstacles: tuple[Obstacle, ...] = ()) -> tuple[Scenario, Plan]:
    sc = Scenario("hand", Region(6000.0, 4000.0), tuple(vehicles), tuple(areas), (), obstacles)
    vps: list[VehiclePlan] = [build_vehicle_plan(v, layouts.get(v.id, [])) for v in vehicles]
    return sc, Plan.of("hand", 0, vps, lower_bound_s=0.0)


def fly(sc: Scenario, plan: Plan, correction: bool = True, cap_s: float | None = None,
        correction_params: CorrectionParams | None = None, seed: int | None = None,
        **agent_params: object) -> tuple[SimResult, dict]:
    """Fly ``plan`` with the real agent; ``correction_params`` and other ``AgentParams`` fields
    (``agent_params``) replace the experiment's agent factory (``sim_safety.factory_for``)."""
    fac = factory_for(sc, correction)
    if correction_params is not None or agent_params:
        from companion.agent import Agent, AgentParams

        def make(v: Vehicle, vp: VehiclePlan, valuation: str, fleet: str) -> Agent:
            ap = AgentParams(valuation=valuation, correction=correction,  # type: ignore[arg-type]
                             correction_params=correction_params or CorrectionParams(), **agent_params)
            return Agent(v, vp, fleet=fleet, params=ap)

        res = FleetSim(sc, plan, seed=seed, params=SimParams(time_cap_s=cap_s), agent_factory=make).run()
    else:
        res = FleetSim(sc, plan, seed=seed, params=SimParams(time_cap_s=cap_s), agent_factory=fac,
                       agent_kind=fac.agent_kind).run()
    return res, build_report(res)


def kinds(rep: dict, *names: str) -> list[dict]:
    return [e for e in rep["events"] if e["kind"] in names]


# ---- obstacles -----------------------------------------------------------------------------------------


def _box(area_id: str, x0: float, x1: float, half_m: float, z: float) -> Area:
    poly = ((x0, -half_m), (x1, -half_m), (x1, half_m), (x0, half_m))
    return Area(area_id, poly, z, frozenset({"rgb"}))


@pytest.fixture(scope="module")
def on_mapping_line() -> tuple[Scenario, Plan]:
    """A tower standing exactly on the middle of a 1.2 km mapping line."""
    v = fixed_wing("U1", (0.0, 0.0, 120.0), 0.0)
    ob = Obstacle("O1", (1600.0, 0.0, 0.0), 20.0, 200.0)
    layouts = {"U1": [strip("A1", 1000.0, 2200.0, 0.0, 120.0)]}
    return world([v], layouts, [_box("A1", 1000.0, 2200.0, 50.0, 120.0)], (ob,))


def test_an_obstacle_on_a_mapping_line_is_gone_round_and_the_line_rejoined(
    on_mapping_line: tuple[Scenario, Plan],
) -> None:
    sc, plan = on_mapping_line
    res, rep = fly(sc, plan)
    assert rep["safety_violations"] == 0
    assert rep["min_obstacle_clearance_m"] >= sc.vehicles[0].safety_radius_m
    assert rep["vehicles"]["U1"]["home"]
    cov = rep["areas"]["A1"]["coverage"]
    # the coverage lost is shown: the band within R^s of the tower cannot be mapped, the rest is
    assert 0.75 <= cov < 0.99
    (ev,) = kinds(rep, "detour", "correction_done")[:1]
    assert ev["skipped_mapping_m"] > 0
    # the line was re-joined: the track is back on it (|y| small) within 300 m after the tower
    log = res.log
    after = (log.pos_m[:, 0, 0] > 1900.0) & (log.pos_m[:, 0, 0] < 2150.0) & (np.abs(log.pos_m[:, 0, 1]) < 100)
    assert np.any(after) and np.min(np.abs(log.pos_m[after, 0, 1])) < 5.0


def test_flying_the_same_line_blindly_violates(on_mapping_line: tuple[Scenario, Plan]) -> None:
    sc, plan = on_mapping_line
    _, rep = fly(sc, plan, correction=False)
    assert rep["safety_violations"] >= 1
    assert rep["min_obstacle_clearance_m"] < 0.0  # through the tower
    assert not kinds(rep, "detour", "correction_started")


def test_obstacles_across_a_transit_line_cost_little_time() -> None:
    v = fixed_wing("U1", (0.0, 0.0, 120.0), 0.0)
    layouts = {"U1": [strip("A1", 3000.0, 3600.0, 0.0, 120.0)]}
    areas = [_box("A1", 3000.0, 3600.0, 50.0, 120.0)]
    obs = (Obstacle("O1", (1200.0, 10.0, 120.0), 60.0), Obstacle("O2", (2100.0, -15.0, 0.0), 40.0, 250.0))
    sc, plan = world([v], layouts, areas, obs)
    _, ref = fly(replace(sc, obstacles=()), plan)
    _, rep = fly(sc, plan)
    assert rep["safety_violations"] == 0
    assert rep["min_obstacle_clearance_m"] >= 60.0
    assert rep["makespan_s"] <= 1.05 * ref["makespan_s"]
    assert rep["areas"]["A1"]["coverage"] >= 0.99


def test_an_obstacle_discovered_late_is_still_avoided() -> None:
    """Seen first less than 2 R^s from its surface (sensing range 58 m, R^s 30 m), 8 m off the track."""
    v = multirotor("U1", (0.0, 0.0, 100.0), 0.0, sensing_range_m=58.0)
    layouts = {"U1": [strip("A1", 900.0, 1300.0, 0.0, 100.0)]}
    obs = (Obstacle("O1", (500.0, 20.0, 0.0), 12.0, 200.0),)
    sc, plan = world([v], layouts, [_box("A1", 900.0, 1300.0, 30.0, 100.0)], obs)
    res, rep = fly(sc, plan)
    found = kinds(rep, "found_obstacle")
    assert found
    # when found it was inside 2 R^s
    k = int(round(found[0]["t"] / res.log.dt_s))
    p = res.log.pos_m[k, 0]
    assert math.hypot(p[0] - 500.0, p[1] - 20.0) - 12.0 < 2 * 30.0
    assert rep["safety_violations"] == 0
    assert rep["min_obstacle_clearance_m"] >= 30.0
    assert rep["vehicles"]["U1"]["home"]


def test_a_fence_with_no_gap_is_never_flown_through() -> None:
    """The area is ringed by overlapping towers: the vehicle holds off outside and reports."""
    v = fixed_wing("U1", (0.0, 0.0, 120.0), 0.0)
    layouts = {"U1": [strip("A1", 2500.0, 3000.0, 0.0, 120.0)]}
    cx, ring = 2750.0, 500.0
    n = 32  # 98 m apart, radius 60: the towers overlap
    fence = tuple(Obstacle(f"O{i + 1}", (cx + ring * math.cos(2 * math.pi * i / n),
                                         ring * math.sin(2 * math.pi * i / n), 0.0), 60.0, 300.0)
                  for i in range(n))
    sc, plan = world([v], layouts, [_box("A1", 2500.0, 3000.0, 50.0, 120.0)], fence)
    res, rep = fly(sc, plan, cap_s=500.0)
    assert rep["safety_violations"] == 0
    assert rep["min_obstacle_clearance_m"] >= 60.0
    r = np.hypot(res.log.pos_m[:, 0, 0] - cx, res.log.pos_m[:, 0, 1])
    assert np.min(r) > ring + 60.0  # never inside the fence
    assert kinds(rep, "correction_blocked")  # and says so
    assert rep["areas"]["A1"]["coverage"] == 0.0


def test_a_vehicle_that_cannot_get_back_to_its_task_gives_it_up_for_the_next_one() -> None:
    """A1 is fenced off; after holding off for give_up_after_s the vehicle flies on and maps A2."""
    v = fixed_wing("U1", (0.0, 0.0, 120.0), 0.0)
    layouts = {"U1": [strip("A1", 2500.0, 3000.0, 0.0, 120.0), strip("A2", 1500.0, 2500.0, 1500.0, 120.0)]}
    cx, ring, n = 2750.0, 500.0, 32
    fence = tuple(Obstacle(f"O{i + 1}", (cx + ring * math.cos(2 * math.pi * i / n),
                                         ring * math.sin(2 * math.pi * i / n), 0.0), 60.0, 300.0)
                  for i in range(n))
    areas = [_box("A1", 2500.0, 3000.0, 50.0, 120.0), _box("A2", 1500.0, 2500.0, 50.0, 120.0)]
    areas[1] = replace(areas[1], polygon_m=tuple((x, y + 1500.0) for x, y in areas[1].polygon_m))
    sc, plan = world([v], layouts, areas, fence)
    # the usual re-join search does not widen here (no skip growth), so only giving up gets it out
    cp = CorrectionParams(give_up_after_s=30.0, skip_growth_m_s=0.0, neighbour_safety_radius_m=60.0)
    res, rep = fly(sc, plan, cap_s=1500.0, correction_params=cp)
    assert rep["safety_violations"] == 0 and rep["min_obstacle_clearance_m"] >= 60.0
    r = np.hypot(res.log.pos_m[:, 0, 0] - cx, res.log.pos_m[:, 0, 1])
    assert np.min(r) > ring + 60.0  # never inside the fence
    gave_up = kinds(rep, "correction_gave_up")
    assert gave_up and gave_up[0]["unsafe_for_s"] >= 30.0
    assert rep["areas"]["A1"]["coverage"] == 0.0
    assert rep["areas"]["A2"]["coverage"] > 0.9  # the next task is flown
    assert rep["vehicles"]["U1"]["home"]


# ---- two vehicles --------------------------------------------------------------------------------------


def _pair(start2: tuple[float, float, float], heading2: float, line2: tuple[float, float, float, float],
          cls: object = fixed_wing) -> tuple[Scenario, Plan]:
    make = cls
    u1 = make("U1", (0.0, 0.0, 120.0), 0.0)  # type: ignore[operator]
    u2 = make("U2", start2, heading2)  # type: ignore[operator]
    x0, y0, x1, y1 = line2
    a1 = StripLayout((Line("mapping", "A1", (2000.0, 0.0, 120.0), (2400.0, 0.0, 120.0), 0.0, 0.0),))
    h2 = math.atan2(y1 - y0, x1 - x0)
    a2 = StripLayout((Line("mapping", "A2", (x0, y0, 120.0), (x1, y1, 120.0), h2, h2),))
    areas = [_box("A1", 2000.0, 2400.0, 50.0, 120.0),
             Area("A2", ((x0 - 10, y0 - 10), (x1 + 10, y0 - 10), (x1 + 10, y1 + 10), (x0 - 10, y1 + 10)),
                  120.0, frozenset({"rgb"}))]
    return world([u1, u2], {"U1": [a1], "U2": [a2]}, areas)


def test_head_on_encounter_passes_at_a_safe_distance_and_only_the_higher_id_gives_way() -> None:
    # U2 flies the same corridor the other way, timed to meet U1 mid-way
    sc, plan = _pair((2400.0, 0.0, 120.0), 180.0, (0.0, 0.0, -400.0, 0.0))
    sc = replace(sc, areas=(sc.areas[0], Area("A2", ((-410, -50), (10, -50), (10, 50), (-410, 50)), 120.0,
                                                frozenset({"rgb"}))))
    res, rep = fly(sc, plan)
    assert rep["safety_violations"] == 0
    assert rep["min_separation_m"] >= 60.0
    lat = np.abs(res.log.pos_m[:, :, 1])
    mid = res.log.t_s < 95.0  # both on their way out, before U1 reaches its area at x = 2000
    # the stand-on vehicle (U1) keeps its line; the give-way vehicle (U2) moves off it
    assert np.max(lat[mid, 0]) < 20.0
    assert np.max(lat[mid, 1]) > 60.0
    _, blind = fly(sc, plan, correction=False)
    assert blind["safety_violations"] >= 1 and blind["min_separation_m"] < 60.0


def test_crossing_encounter_keeps_separation() -> None:
    # U2 crosses U1's transit at right angles, both reaching (1000, 0) at about 50 s
    sc, plan = _pair((1000.0, -1000.0, 120.0), 90.0, (1000.0, 1500.0, 1000.0, 1900.0))
    res, rep = fly(sc, plan)
    assert rep["safety_violations"] == 0
    assert rep["min_separation_m"] >= 60.0
    assert all(rep["vehicles"][v]["home"] for v in ("U1", "U2"))
    _, blind = fly(sc, plan, correction=False)
    assert blind["min_separation_m"] < 60.0


def turn_lines(area_id: str) -> tuple[tuple[Line, Line, Line], Area]:
    """A mapping line east along y = 0 from x = 0 to 600, a half-circle turn of 120 m beyond its end
    and the line back along y = 240, at 120 m; and the area they map (y from -50 to 290)."""
    r = 120.0
    a = np.linspace(-math.pi / 2, math.pi / 2, 37)
    turn = np.column_stack([600.0 + r * np.cos(a), 120.0 + r * np.sin(a), np.full(len(a), 120.0)])
    lines = (Line("mapping", area_id, (0.0, 0.0, 120.0), (600.0, 0.0, 120.0), 0.0, 0.0),
             Line("maneuver", area_id, (600.0, 0.0, 120.0), (600.0, 240.0, 120.0), 0.0, math.pi, turn),
             Line("mapping", area_id, (600.0, 240.0, 120.0), (0.0, 240.0, 120.0), math.pi, math.pi))
    corners = ((0.0, -50.0), (600.0, -50.0), (600.0, 290.0), (0.0, 290.0))
    return lines, Area(area_id, corners, 120.0, frozenset({"rgb"}))


def test_a_neighbour_crossing_the_turn_ahead_is_let_by_by_turning_early_the_stand_on_flies_on() -> None:
    """U2 (gives way: the higher id) maps two lines joined by a U-turn whose apex U1 (stands on) crosses
    on its transit at the same time. U2 leaves its first line just before the conflict and turns onto
    the second (a maneuver cut, CorrectionParams.neighbour_turn_early) while it is still on the line;
    without that it waits for the turn (the optimiser re-joins from where it is) and U1, the stand-on
    vehicle, has to swerve at the last moment."""
    u2 = fixed_wing("U2", (-300.0, 0.0, 120.0), 0.0, swath_width_m=240.0)
    lines, a2 = turn_lines("A2")
    u1 = fixed_wing("U1", (720.0, -980.0, 120.0), 90.0)  # at the turn's apex (720, 120) when U2 is
    a1 = StripLayout((Line("mapping", "A1", (720.0, 1500.0, 120.0), (720.0, 1900.0, 120.0), D(90), D(90)),))
    b1 = Area("A1", ((670.0, 1500.0), (770.0, 1500.0), (770.0, 1900.0), (670.0, 1900.0)), 120.0,
              frozenset({"rgb"}))
    sc, plan = world([u1, u2], {"U1": [a1], "U2": [StripLayout(lines)]}, [b1, a2])
    _, blind = fly(sc, plan, correction=False)
    assert blind["min_separation_m"] < 60.0  # they do meet
    res, rep = fly(sc, plan)
    assert rep["safety_violations"] == 0 and rep["min_separation_m"] >= 60.0
    (turned,) = [e for e in kinds(rep, "detour") if e["vehicle"] == "U2"]
    assert turned["id"] == "U1" and turned["skipped_mapping_m"] < 150.0
    assert not [e for e in rep["events"] if e["vehicle"] == "U1" and e["kind"].startswith("correction")]
    out = res.log.t_s < 60.0  # U1 on its way north past U2's turn (at y ~ 220 m at 60 s)
    assert np.max(np.abs(res.log.pos_m[out, 0, 0] - 720.0)) < 1.0  # the stand-on vehicle's transit, straight
    assert rep["areas"]["A2"]["coverage"] >= 0.98  # swaths with flat ends: the early turn's corner costs ~1 %
    _, late = fly(sc, plan, correction_params=CorrectionParams(neighbour_turn_early=False))
    assert [e["vehicle"] for e in kinds(late, "correction_started")] == ["U1"]


# ---- pieces --------------------------------------------------------------------------------------------


def test_rejoin_rule_follows_the_line_kind(on_mapping_line: tuple[Scenario, Plan]) -> None:
    """Navigation -> the start of the next task's first line; mapping -> past the unsafe stretch."""
    _, plan = on_mapping_line
    vp = plan.vehicles["U1"]
    p = CorrectionParams()
    nav = rejoin_candidates(vp, 0, 500.0, p)
    assert nav[0] == pytest.approx(float(vp.cumulative_m[1]))  # the mapping line's start
    on_map = rejoin_candidates(vp, 1, float(vp.cumulative_m[1]) + 700.0, p)
    assert on_map[0] == pytest.approx(float(vp.cumulative_m[1]) + 700.0)
    assert np.all(np.diff(on_map) > 0)


def test_a_tower_in_the_way_of_a_turn_between_mapping_lines_costs_only_the_line_ends() -> None:
    """Two 600 m mapping lines joined by a U-turn whose apex passes a tower beyond the area's end:
    the vehicle leaves the first line late and re-joins the second early (Alg. 2's maneuver rule),
    instead of looping round the tower and leaving out long stretches of both lines."""
    v = fixed_wing("U1", (-300.0, 0.0, 120.0), 0.0)
    lines, area = turn_lines("A1")
    tower = Obstacle("O1", (760.0, 120.0, 0.0), 20.0, 200.0)
    sc, plan = world([v], {"U1": [StripLayout(lines)]}, [area], (tower,))
    _, rep = fly(sc, plan)
    assert rep["safety_violations"] == 0
    assert rep["min_obstacle_clearance_m"] >= v.safety_radius_m
    (ev,) = [e for e in kinds(rep, "detour") if e["line_kind"] == "maneuver"][:1]
    assert ev["skipped_mapping_m"] < 120.0  # ~40 m of each line's end: a turn of 1.15 rho must fit
    _, ref = fly(replace(sc, obstacles=()), plan)
    lost = ref["areas"]["A1"]["coverage"] - rep["areas"]["A1"]["coverage"]
    assert lost < 0.04  # the two swaths' ends near the tower, not long stretches of both lines


def two_lines_and_a_turn() -> tuple[Vehicle, VehiclePlan, np.ndarray]:
    """A fixed wing's in-leg, a mapping line east along y = 0, a half-circle turn of 120 m beyond its end
    and the line back along y = 240: ``(vehicle, plan, state at the start)``."""
    v = fixed_wing("U1", (-300.0, 0.0, 120.0), 0.0)
    in_leg = Line("navigation", None, (-300.0, 0.0, 120.0), (0.0, 0.0, 120.0), 0.0, 0.0)
    lines = (in_leg, *turn_lines("A1")[0])
    return v, VehiclePlan("U1", lines, v.speed_m_s), np.array([-300.0, 0.0, 120.0, 0.0, 0.0])


def test_a_maneuver_cut_that_failed_for_neighbours_is_tried_again_one_for_obstacles_is_not() -> None:
    # Corrector._maneuver_cut remembers a cut that failed for obstacles alone (same plan, same
    # obstacle set); a failure a neighbour caused must not stick once the neighbour has gone
    from common.plan import Progress
    from common.safety import NeighbourTrack, ObstacleSet
    from companion.correction import Corrector, Neighbours

    v, plan, state = two_lines_and_a_turn()
    none = Neighbours((), ())
    tower = ObstacleSet.of([Obstacle("O1", (760.0, 120.0, 0.0), 20.0, 200.0)])
    corr = Corrector(v)
    ok = corr._maneuver_cut(0.0, plan, Progress(0, 0.0), state, 2, tower, none)
    assert ok is not None  # the tower beyond the turn: leave the first line late, re-join early
    # neighbours hovering all along the second line: every cut fails ...
    on = Progress(1, 300.0)
    here = np.array([300.0, 0.0, 120.0, 0.0, 0.0])
    parked = tuple(NeighbourTrack.constant_velocity(f"U{9 - i}", 0.0, (600.0 - 80.0 * i, 240.0, 120.0),
                                                    (0.0, 0.0, 0.0), 600.0, 60.0) for i in range(8))
    # (the shortest Dubins words only: a longer word round the tower reaches the second line after the
    # neighbours' check window, tested below)
    corr = Corrector(v, CorrectionParams(maneuver_cut_words=1))
    assert corr._maneuver_cut(0.0, plan, on, here, 2, tower, Neighbours(parked, ())) is None
    assert not corr._cut_failed  # not for obstacles alone
    # ... and is found again once they have gone (same plan, same obstacle set)
    assert corr._maneuver_cut(3.0, plan, on, here, 2, tower, none) is not None
    # a wall over the whole turn fails for obstacles alone: remembered for this plan and set only
    wall = ObstacleSet.of([Obstacle("O1", (760.0, 120.0, 0.0), 20.0, 200.0),
                           Obstacle("W", (430.0, 120.0, 0.0), 150.0, 300.0)])
    assert corr._maneuver_cut(6.0, plan, Progress(0, 0.0), state, 2, wall, none) is None
    assert corr._cut_failed  # remembered
    assert corr._maneuver_cut(9.0, plan, Progress(0, 0.0), state, 2, wall, none) is None
    assert corr._maneuver_cut(12.0, plan, Progress(0, 0.0), state, 2, tower, none) is not None


def test_a_tower_inside_the_turn_is_passed_the_other_way_round_when_the_shortest_loop_meets_it() -> None:
    # a tower just beyond two lines' ends, inside the turn between them: every shortest Dubins path from
    # the first line to the second swings through its keep-out; the next shortest words go round it
    from common.plan import Progress
    from common.safety import ObstacleSet
    from companion.correction import Corrector, Neighbours

    v, plan, state = two_lines_and_a_turn()
    tower = ObstacleSet.of([Obstacle("O1", (680.0, 120.0, 0.0), 20.0, 200.0)])
    none = Neighbours((), ())
    shortest_only = Corrector(v, CorrectionParams(maneuver_cut_words=1))
    assert shortest_only._maneuver_cut(0.0, plan, Progress(0, 0.0), state, 2, tower, none) is None
    cut = Corrector(v)._maneuver_cut(0.0, plan, Progress(0, 0.0), state, 2, tower, none)
    assert cut is not None
    new, _, skipped, _ = cut
    pts = new.points_at(np.arange(0.0, new.length_m, 5.0))
    assert float(np.min(tower.clearance(pts))) >= v.safety_radius_m  # round it, never through
    assert skipped < 200.0  # 120 m of line ends (the shortest loops would skip less, unsafely)
    with pytest.raises(ValueError, match="maneuver_cut_words"):
        CorrectionParams(maneuver_cut_words=0)


def test_a_leg_whose_shortest_turn_meets_a_tower_is_flown_the_other_way_round_skipping_no_line() -> None:
    # the leg from one area's line to the next area's (a U-turn 300 m across): a tower on its outer
    # side; the leg by the next shortest words keeps R^s and leaves both mapping lines whole
    from common.plan import Progress
    from common.safety import ObstacleSet
    from companion.correction import Corrector, Neighbours

    v = fixed_wing("U1", (-400.0, 0.0, 120.0), 0.0)
    _, plan = world([v], {"U1": [strip("A1", 0.0, 600.0, 0.0, 120.0), strip("A2", 600.0, 0.0, 300.0, 120.0)]},
                    [])
    vp = plan.vehicles["U1"]
    k = 2
    assert vp.lines[k].kind == "navigation" and vp.lines[k].task == "A2"
    tower = ObstacleSet.of([Obstacle("O1", (775.0, 100.0, 0.0), 20.0, 200.0)])
    leg = vp.points_at(np.arange(vp.cumulative_m[k], vp.cumulative_m[k + 1], 5.0))
    assert float(np.min(tower.clearance(leg))) < v.safety_radius_m  # the planned leg is unsafe
    out = Corrector(v)._reroute_leg(0.0, vp, Progress(0, 0.0), k, tower, Neighbours((), ()))
    assert out is not None
    new, _, skipped, lost = out
    assert skipped == lost == 0.0
    pts = new.points_at(np.arange(0.0, new.length_m, 5.0))
    assert float(np.min(tower.clearance(pts))) >= v.safety_radius_m
    maps = [(ln.start_m, ln.end_m) for ln in new.lines if ln.kind == "mapping"]
    assert maps == [(ln.start_m, ln.end_m) for ln in vp.lines if ln.kind == "mapping"]  # both lines whole
    assert Corrector(v, CorrectionParams(maneuver_cut_words=1))._reroute_leg(
        0.0, vp, Progress(0, 0.0), k, tower, Neighbours((), ())) is None


def test_a_tower_between_two_close_lines_near_their_ends_costs_the_stretches_by_it_only() -> None:
    """safety-s3's A8 and its tower: a fixed wing's lines 60 m apart (a long loop between them), two of
    them passing the tower near their ends. Turning early from one line onto the next must re-join the
    next past its own stretch by the tower: when the cut's tries all went to re-join points before it
    (the fewest skipped first), every cut failed, and the detour that was left skipped 475 m of line
    (coverage 0.849; in the experiment an optimiser episode of 40 s and +7 % mission time)."""
    from common.types import Region
    from experiments.runs import preplan

    v = Vehicle("U3", (300.0, 2400.0, 95.0), D(-52.0), 19.6, D(10.0), D(6.0), D(-12.0), D(15.0), 255.2,
                1541.2, 60.0, 85.9, frozenset({"rgb"}), 4800.0, kind="fixed_wing")
    area = Area("A8", ((375.0, 1668.0), (718.0, 1582.0), (795.0, 1887.0), (452.0, 1974.0)), 100.0,
                frozenset({"rgb"}))
    base = Scenario("corner-tower", Region(4000.0, 3000.0), (v,), (area,), (), ())
    plan, _ = preplan(base, generations=5)
    _, ref = fly(base, plan)
    sc = replace(base, obstacles=(Obstacle("O4", (679.8, 1874.8, 0.0), 19.6, 160.0),))
    # the ring round the tower, which A8 needs, would be flown past the mission's end: not this test's
    _, rep = fly(sc, plan, rings=RingParams(needed_past_deadline=False))
    assert rep["safety_violations"] == 0
    assert not kinds(rep, "correction_started")  # Dubins paths round it, no optimiser episode
    assert rep["makespan_s"] <= ref["makespan_s"]  # 316 s against 329 s: stretches skipped, none added
    assert rep["areas"]["A8"]["coverage"] >= 0.9  # 0.923: the disc round the tower and a corner


def test_the_quick_clear_test_never_hides_a_conflict_the_full_check_finds() -> None:
    # Corrector._clear_of_everything lets a step skip the check ahead: it must be conservative
    from common.safety import NeighbourTrack, ObstacleSet
    from common.types import Obstacle
    from companion.correction import Corrector, Neighbours, plan_samples, sample_margins

    rng = np.random.default_rng(11)
    v = fixed_wing("U1", (-200.0, 0.0, 100.0), 0.0)
    lanes = [strip("A1", 0.0, 2000.0, 0.0, 100.0), strip("A2", 2000.0, 0.0, 300.0, 100.0)]
    plan = build_vehicle_plan(v, lanes)
    corr = Corrector(v)
    p = corr.params
    skipped = 0
    for _ in range(300):
        centres = [(float(rng.uniform(-500, 2500)), float(rng.uniform(-800, 800)), 0.0)
                   for _ in range(int(rng.integers(0, 3)))]
        obs = ObstacleSet.of([Obstacle(f"O{k}", c, float(rng.uniform(10, 60)), 200.0)
                              for k, c in enumerate(centres)])
        nbs_list = []
        for k in range(int(rng.integers(0, 3))):
            start = (float(rng.uniform(-500, 2500)), float(rng.uniform(-800, 800)), 100.0)
            vel = (float(rng.uniform(-20, 20)), float(rng.uniform(-20, 20)), 0.0)
            nbs_list.append(NeighbourTrack.constant_velocity(f"N{k}", 0.0, start, vel, 60.0, 60.0))
        nbs = Neighbours(tuple(nbs_list), ())
        s_now = float(rng.uniform(0.0, plan.length_m))
        here = plan.poses_at(np.array([s_now]))[0, :3]
        ahead = plan_samples(plan, s_now, s_now + p.check_horizon_s * plan.speed_m_s, 0.0, p.sample_step_m)
        margin, _ = sample_margins(ahead, obs, nbs, v.safety_radius_m, 0.0, p)
        if corr._clear_of_everything(here, plan, s_now, obs, nbs, 0.0):
            skipped += 1
            assert not len(margin) or float(np.min(margin)) >= 0.0
    assert 30 <= skipped <= 270  # both branches exercised


def test_the_bound_from_state_reports_never_passes_a_neighbour_the_track_test_would_not() -> None:
    # Corrector._far_from_neighbours skips even building the tracks: it must imply the neighbour half
    # of _clear_of_everything (which the test above holds to the full check)
    from common.messages import PlanLeg, PlanSummary, VehicleState
    from common.safety import ObstacleSet
    from companion.correction import Corrector, neighbour_tracks

    rng = np.random.default_rng(12)
    v = fixed_wing("U1", (-200.0, 0.0, 100.0), 0.0)
    plan = build_vehicle_plan(v, [strip("A1", 0.0, 2000.0, 0.0, 100.0)])
    corr = Corrector(v)
    p = corr.params
    none = ObstacleSet.of([])
    passed = 0
    for trial in range(400):
        now = 100.0
        states: dict[str, VehicleState] = {}
        plans: dict[str, PlanSummary] = {}
        for k in range(int(rng.integers(1, 4))):
            vid = f"U{k + 2}" if rng.random() < 0.5 else f"N{k}"  # both sides of the priority rule
            t0 = now - float(rng.uniform(0.0, 4.0))
            pos = (float(rng.uniform(-1500, 3500)), float(rng.uniform(-1500, 1500)), 100.0)
            vel = (float(rng.uniform(-25, 25)), float(rng.uniform(-25, 25)), 0.0)
            states[vid] = VehicleState(vid, trial, t0, t0, pos, vel, 0.0, 0.0,
                                       safety_radius_m=float(rng.uniform(20, 90)))
            if rng.random() < 0.7:
                pts = np.cumsum(rng.uniform(-600, 600, size=(6, 3)) * [1, 1, 0], axis=0) + pos
                ts = t0 + np.cumsum(rng.uniform(-5.0, 40.0, size=6))
                legs = tuple(PlanLeg((float(a), float(b), float(c)), float(t), "navigation", None)
                             for (a, b, c), t in zip(pts, np.maximum.accumulate(ts), strict=True))
                plans[vid] = PlanSummary(vid, trial, t0, 1, (), legs, 0.0, 0.0)
        s_now = float(rng.uniform(0.0, plan.length_m))
        here = plan.poses_at(np.array([s_now]))[0, :3]
        nbs = neighbour_tracks(v.id, now, states, plans, v.safety_radius_m, p)
        if corr._far_from_neighbours(here, plan.speed_m_s, now, states, plans):
            passed += 1
            assert corr._clear_of_everything(here, plan, s_now, none, nbs, now)
    assert 40 <= passed <= 360  # both branches exercised
    # a neighbour reported 4 s ago flying straight at us: it has come closer since its report, so a
    # bound that forgot the report's age would pass it at some range where the track test does not
    here = np.array([0.0, 0.0, 100.0])
    for d0 in np.arange(300.0, 2600.0, 5.0):  # past the stand-on and the give-way reach
        st = VehicleState("U2", 0, 96.0, 96.0, (float(d0), 0.0, 100.0), (-25.0, 0.0, 0.0), math.pi, 0.0,
                          safety_radius_m=60.0)
        nbs = neighbour_tracks(v.id, now, {"U2": st}, {}, v.safety_radius_m, p)
        if corr._far_from_neighbours(here, plan.speed_m_s, 100.0, {"U2": st}, {}):
            assert corr._clear_of_everything(here, plan, 0.0, none, nbs, 100.0), d0


def test_a_neighbour_is_kept_at_the_larger_of_the_two_safety_radii_its_state_carries() -> None:
    from common.messages import VehicleState
    from companion.correction import neighbour_tracks

    p = CorrectionParams()
    states = {
        "U2": VehicleState("U2", 1, 9.0, 9.0, (0.0, 0.0, 100.0), (10.0, 0.0, 0.0), 0.0, 0.0,
                           safety_radius_m=90.0),
        "U3": VehicleState("U3", 1, 9.0, 9.0, (500.0, 0.0, 100.0), (10.0, 0.0, 0.0), 0.0, 0.0),  # no R^s sent
    }
    nbs = neighbour_tracks("U1", 10.0, states, {}, 30.0, p)
    seps = {nb.id: nb.safety_radius_m for nb in nbs.all}
    assert seps == {"U2": 90.0, "U3": 30.0}
    wide = CorrectionParams(neighbour_safety_radius_m=60.0)
    fallback = neighbour_tracks("U1", 10.0, states, {}, 30.0, wide)
    assert {nb.id: nb.safety_radius_m for nb in fallback.all} == {"U2": 90.0, "U3": 60.0}


def test_a_landed_neighbour_is_not_in_the_way_however_its_plan_ends() -> None:
    """A vehicle on the ground at a home next to ours (a shared launch site) still broadcasts a plan
    that ends at the point above its home; taken for a track, it kept the returning vehicle circling
    its own home until the time cap."""
    from common.messages import PlanLeg, PlanSummary, VehicleState
    from companion.correction import neighbour_tracks

    p = CorrectionParams()
    above_home = (PlanLeg((8.0, 0.0, 100.0), 9.0, "navigation", None),
                  PlanLeg((8.0, 0.0, 100.0), 60.0, "navigation", None))
    plans = {"U2": PlanSummary("U2", 1, 9.0, 3, (), above_home, 0.0, 900.0)}
    landed = {"U2": VehicleState("U2", 1, 9.0, 9.0, (8.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0,
                                 safety_radius_m=60.0)}
    assert neighbour_tracks("U1", 10.0, landed, plans, 60.0, p).all == ()
    for pos, vel in (((8.0, 0.0, 30.0), (0.0, 0.0, 0.0)), ((8.0, 0.0, 0.5), (0.0, 0.0, 3.0))):
        # hovering / lifting off
        climbing = {"U2": msgspec.structs.replace(landed["U2"], position_m=pos, velocity_m_s=vel)}
        assert [nb.id for nb in neighbour_tracks("U1", 10.0, climbing, plans, 60.0, p).all] == ["U2"]


LINE_END = """
version: 1
name: line-end
seed: 2
region: {width: 3000, height: 2000}
vehicles:
  - {id: U1, airframe: fixed-wing-a, start: [200, 1000, 120, 0]}
areas:
  - {id: A1, polygon: [[800, 700], [1800, 700], [1800, 1300], [800, 1300]], altitude: 120, sensors: [rgb]}
"""


def test_a_tower_near_a_mapping_lines_end_is_turned_before_rather_than_gone_round() -> None:
    from common.scenario import parse_scenario_yaml
    from companion.agent import Agent, AgentParams
    from experiments.runs import preplan

    base = parse_scenario_yaml(LINE_END)
    plan, _ = preplan(base, generations=5)
    first = next(ln for ln in plan.vehicles["U1"].lines if ln.kind == "mapping")
    assert first.start_m[1] == first.end_m[1] and first.end_m[0] == pytest.approx(1800.0)
    tower = Obstacle("O1", (1740.0, first.end_m[1], 0.0), 20.0, 200.0)  # 60 m before the line's end
    sc = replace(base, obstacles=(tower,))
    out = {}
    for early in (False, True):
        def make(v: Vehicle, vp: VehiclePlan, valuation: str, fleet: str, early: bool = early) -> Agent:
            # against going round on the circle the vehicle can hold (the bump that touches the
            # keep-out circle, detour_tangent, skips as little as turning early: tested below)
            cp = CorrectionParams(turn_early=early, detour_tangent=False)
            return Agent(v, vp, fleet=fleet, params=AgentParams(valuation=valuation, correction_params=cp))

        rep = build_report(FleetSim(sc, plan, agent_factory=make).run())
        assert rep["safety_violations"] == 0
        out[early] = rep
    # turning onto the next line short of the tower skips less of the area than going round it
    assert out[True]["areas"]["A1"]["coverage"] > out[False]["areas"]["A1"]["coverage"] + 0.01
    assert out[True]["makespan_s"] <= out[False]["makespan_s"]


def test_a_fixed_wing_passes_a_tower_on_a_mapping_line_by_a_bump_that_touches_its_keep_out_circle() -> None:
    """A fixed wing cannot hold the circle of ``R^s`` + margin round a thin tower (its turn radius is
    larger): holding the wider circle it can fly keeps its swath far from the tower and costs a long
    way round; the bump through the point abeam the tower on the keep-out circle (its turns, wider
    than the circle, stay outside it) maps nearer the tower and is shorter, and still keeps ``R^s``."""
    from common.scenario import parse_scenario_yaml
    from companion.agent import Agent, AgentParams
    from experiments.runs import preplan

    base = parse_scenario_yaml(LINE_END)
    plan, _ = preplan(base, generations=5)
    first = next(ln for ln in plan.vehicles["U1"].lines if ln.kind == "mapping")
    tower = Obstacle("O1", (1300.0, first.end_m[1] + 20.0, 0.0), 20.0, 200.0)  # mid-line, 20 m off it
    sc = replace(base, obstacles=(tower,))
    veh = sc.vehicles[0]
    keep_out = tower.radius_m + veh.safety_radius_m + 8.0
    assert CorrectionParams().turn_radius_factor * veh.turn_radius_m > keep_out
    out = {}
    for tangent in (False, True):
        def make(v: Vehicle, vp: VehiclePlan, valuation: str, fleet: str, tangent: bool = tangent) -> Agent:
            # one re-join point, as in the circle's own test: the shapes compared, nothing else
            # (and no ring round the tower flown past the mission's end, which the area needs)
            cp = CorrectionParams(detour_tangent=tangent, detour_rejoins=(0,))
            return Agent(v, vp, fleet=fleet, params=AgentParams(
                valuation=valuation, correction_params=cp, rings=RingParams(needed_past_deadline=False)))

        res = FleetSim(sc, plan, agent_factory=make).run()
        rep = build_report(res)
        assert rep["safety_violations"] == 0
        assert rep["min_obstacle_clearance_m"] >= veh.safety_radius_m
        xy = res.log.pos_m[:, 0, :2]
        closest = float(np.min(np.hypot(xy[:, 0] - tower.center_m[0], xy[:, 1] - tower.center_m[1])))
        out[tangent] = (rep, closest)
    (circle, near_circle), (bump, near_bump) = out[False], out[True]
    assert near_bump < near_circle - 10.0  # its swath reaches nearer the tower
    assert bump["makespan_s"] < circle["makespan_s"] - 10.0
    # as much mapped (within 0.2 %: the flat swath ends where each shape leaves and rejoins the line)
    assert bump["areas"]["A1"]["coverage"] >= circle["areas"]["A1"]["coverage"] - 0.002


def test_the_mapping_a_detour_leaves_uncovered_is_measured_from_its_own_swath() -> None:
    from common.plan import Line
    from companion.correction import _skipped_mapping, _uncovered_mapping

    line = Line("mapping", "A1", (0.0, 0.0, 100.0), (400.0, 0.0, 100.0), 0.0, 0.0, None, 400.0)
    plan = VehiclePlan("U1", (line,), 15.0)
    x = np.arange(0.0, 401.0, 5.0)

    def path(y: float) -> np.ndarray:
        return np.column_stack([x, np.full(len(x), y), np.full(len(x), 100.0)])

    hw = 40.0
    assert _skipped_mapping(plan, 100.0, 300.0) == pytest.approx(200.0)
    assert _uncovered_mapping(plan, 100.0, 300.0, path(0.0), hw, 10.0) == pytest.approx(0.0)
    assert _uncovered_mapping(plan, 100.0, 300.0, path(500.0), hw, 10.0) == pytest.approx(200.0)
    # a path half a swath to one side covers the probes on that side and the middle one: 3 of 5
    assert _uncovered_mapping(plan, 100.0, 300.0, path(40.0), hw, 10.0) == pytest.approx(200.0 * 2 / 5)
    # only the stretch asked for counts
    assert _uncovered_mapping(plan, 350.0, 999.0, path(500.0), hw, 10.0) == pytest.approx(50.0)


def test_a_detour_that_would_re_join_just_before_the_plan_passes_the_tower_again_re_joins_past_it() -> None:
    """safety-s6 of the experiment: a multirotor's mapping lines end in U-turns round a tower, so the
    first re-join point after it is followed at once by the plan passing it again (the tail check fails
    there). With only that point tried, each such detour took a circle 1.3 times wider (+115-267 m);
    trying points 100 and 200 m on as well (``detour_rejoins``) re-joins past the second pass."""
    from experiments.sim_safety import SafetyConfig, safety_scenario

    cfg = SafetyConfig()
    sc, plan = safety_scenario(cfg, 6)
    out = {}
    for rejoins in ((0,), CorrectionParams().detour_rejoins):
        # (the maneuver cuts with the shortest Dubins words only, as when this was written: another
        # word round a tower also spares some of these detours, which would blur what is measured)
        # (nor rings flown past the mission's end, which its areas need)
        cp = CorrectionParams(detour_rejoins=rejoins, maneuver_cut_words=1)
        _, rep = fly(sc, plan, correction_params=cp, rings=RingParams(needed_past_deadline=False))
        assert rep["safety_violations"] == 0
        out[rejoins] = rep
    first, several = out[(0,)], out[CorrectionParams().detour_rejoins]
    # 1241.5 -> 1214.5 s (the run without obstacles: 1216 s); before the maneuver cut skipped re-join
    # points whose line passes the tower, the single point cost 4 % more
    assert several["makespan_s"] < 0.985 * first["makespan_s"]
    assert several["coverage_min"] >= first["coverage_min"]

    def added(rep: dict) -> float:  # what U2's detours on mapping lines added, in all
        return sum(e["added_m"] for e in kinds(rep, "detour")
                   if e["vehicle"] == "U2" and e["line_kind"] == "mapping")

    assert added(several) < 0.6 * added(first)  # 1471 -> 512 m when written, now 684 -> -21 m


def test_a_detour_goes_round_the_pass_that_conflicts_first_not_a_closer_one_later() -> None:
    """The plan passes a big obstacle twice within the horizon, the second time nearer. The detour is
    laid round the first pass: laid round the nearest one (the old rule), it left the plan after the
    first pass, which stayed unsafe, and another detour followed a step later (safety-s13)."""
    from common.plan import Progress
    from common.safety import ObstacleSet
    from companion.correction import Corrector, Neighbours, plan_samples, sample_margins

    v = fixed_wing("U1", (0.0, 0.0, 120.0), 0.0)
    r = 300.0
    a = np.linspace(-math.pi / 2, math.pi / 2, 91)
    turn = np.column_stack([1000.0 + r * np.cos(a), r + r * np.sin(a), np.full(len(a), 120.0)])
    lines = (Line("mapping", "A1", (0.0, 0.0, 120.0), (1000.0, 0.0, 120.0), 0.0, 0.0),
             Line("maneuver", "A1", (1000.0, 0.0, 120.0), (1000.0, 600.0, 120.0), 0.0, math.pi, turn),
             Line("mapping", "A1", (1000.0, 600.0, 120.0), (0.0, 600.0, 120.0), math.pi, math.pi))
    plan = VehiclePlan("U1", lines, v.speed_m_s)
    # 310 m from the first line (50 m of clearance), 290 m from the second (30 m): both inside R^s + 6
    obs = ObstacleSet.of([Obstacle("O1", (400.0, 310.0, 0.0), 260.0, 300.0)])
    p = CorrectionParams(check_horizon_s=150.0)
    corr = Corrector(v, p)
    ahead = plan_samples(plan, 0.0, p.check_horizon_s * v.speed_m_s, 0.0, p.sample_step_m)
    none = Neighbours((), ())
    margin, _ = sample_margins(ahead, obs, none, v.safety_radius_m, 0.0, p)
    i1 = int(np.flatnonzero(margin < 0.0)[0])
    assert ahead.s_m[i1] < 1000.0  # the first conflict is on the first line
    state = np.array([0.0, 0.0, 120.0, 0.0, 0.0])
    found = corr._detour(0.0, plan, Progress(0, 0.0), state, ahead, i1, "O1", obs, none)
    assert found is not None
    # the new plan keeps R^s + margin over its first 1200 m: past the first pass (the second is ~2500 m on)
    clear = obs.clearance(found[0].points_at(np.arange(0.0, 1200.0, 2.0)))[:, 0]
    assert float(clear.min()) >= v.safety_radius_m + p.margin_m - 0.5


# ---- bounded correction effort ---------------------------------------------------------------------------


def _home_past_a_tower() -> tuple[Scenario, Plan]:
    """A fixed wing maps a strip north-east of home and comes back; it must arrive home on its start
    heading (132 deg), i.e. from the south-east, where a sphere stands 143 m from home: every approach
    on that heading swings inside R^s + margin of it (the planned leg does too)."""
    v = fixed_wing("U1", (0.0, 0.0, 110.0), 132.0)
    ob = Obstacle("O1", (163.0, -160.0, 112.0), 85.0)
    area = Area("A1", ((600.0, 850.0), (1100.0, 850.0), (1100.0, 950.0), (600.0, 950.0)), 110.0,
                frozenset({"rgb"}))
    return world([v], {"U1": [strip("A1", 600.0, 1100.0, 900.0, 110.0)]}, [area], (ob,))


def _follow_paths_per_minute(rep: dict, vehicle: str) -> dict[int, int]:
    out: dict[int, int] = {}
    for e in rep["events"]:
        if e["kind"] == "command" and e["vehicle"] == vehicle and e["id"] == "FollowPath":
            out[int(e["t"] // 60.0)] = out.get(int(e["t"] // 60.0), 0) + 1
    return out


def test_a_vehicle_whose_planned_way_home_passes_a_tower_lands_on_another_heading_not_circling() -> None:
    """The plan's end is home, where the vehicle lands whatever its heading: the correction re-joins it
    on another heading (CorrectionParams.free_end_heading) instead of circling home for ever, trying
    to arrive on the planned one (a new plan every step, until the endurance ran out)."""
    sc, plan = _home_past_a_tower()
    res, rep = fly(sc, plan, cap_s=900.0)
    assert not rep["time_capped"] and rep["vehicles"]["U1"]["home"]
    assert rep["makespan_s"] < 1.5 * plan.makespan_s
    assert rep["safety_violations"] == 0 and rep["min_obstacle_clearance_m"] >= 60.0
    assert kinds(rep, "correction_started") and not kinds(rep, "correction_blocked")
    assert sum(_follow_paths_per_minute(rep, "U1").values()) <= 5
    assert rep["areas"]["A1"]["coverage"] >= 0.97


def test_a_blocked_correction_re_plans_once_per_optimiser_sequence_not_every_step() -> None:
    """Arriving on the planned heading only (free_end_heading off), nothing gets through: the vehicle
    holds off, safe, and reports ``correction_blocked``; from then on it flies each optimiser sequence
    it adopted to its end (CorrectionParams.hold_fallback) instead of adopting a new plan every step."""
    sc, plan = _home_past_a_tower()
    cp = CorrectionParams(free_end_heading=False)
    res, rep = fly(sc, plan, cap_s=540.0, correction_params=cp)
    assert rep["safety_violations"] == 0 and rep["min_obstacle_clearance_m"] >= 60.0
    (blocked,) = kinds(rep, "correction_blocked")
    per_minute = _follow_paths_per_minute(rep, "U1")
    after = [n for m, n in per_minute.items() if m * 60.0 >= blocked["t"] and (m + 1) * 60.0 <= 540.0]
    assert len(after) >= 5
    rhc = cp.rhc
    assert max(after) <= math.ceil(60.0 / (rhc.horizon_steps * rhc.dt_s)) + 1  # one per sequence at most
    _, every_step = fly(sc, plan, cap_s=240.0, correction_params=replace(cp, hold_fallback=False))
    assert max(_follow_paths_per_minute(every_step, "U1").values()) >= 50  # what it does without
