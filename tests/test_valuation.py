"""Valuation of a key target (eqs. 3-5, common/valuation.py) against hand-computed detours."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest

from common.lines import Line
from common.plan import Progress, VehiclePlan, build_vehicle_plan, insert_point_task, insertion_costs
from common.types import KeyTarget, Vehicle
from common.valuation import (
    ValuationParams,
    current_leg_extra_s,
    get_strategy,
    leg_extra_times_s,
    register_strategy,
    remaining_plan,
    value_held,
    value_insertion,
)

SPEED = 18.0
RADIUS = 100.0  # orbit radius (above the 86 m turn radius)
LAP_S = 2.0 * math.pi * RADIUS / SPEED  # one full lap of the orbit


def make_vehicle(
    vid: str = "U1", start: tuple[float, float, float] = (0.0, 0.0, 100.0), **kw: object,
) -> Vehicle:
    args: dict[str, object] = dict(
        id=vid, start_m=start, start_heading_rad=0.0, speed_m_s=SPEED,
        max_turn_rate_rad_s=math.radians(12.0), max_pitch_rate_rad_s=math.radians(8.0),
        pitch_min_rad=math.radians(-15.0), pitch_max_rad=math.radians(20.0), sensing_range_m=250.0,
        comm_range_m=1200.0, safety_radius_m=60.0, swath_width_m=180.0, sensors=frozenset({"rgb"}),
        endurance_s=5400.0,
    )
    args.update(kw)
    return Vehicle(**args)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Strip:
    """One east-bound mapping line as an area layout."""

    lines: tuple[Line, ...]

    @property
    def entry_pose(self) -> tuple[float, float, float, float]:
        return (*self.lines[0].start_m, 0.0)

    @property
    def exit_pose(self) -> tuple[float, float, float, float]:
        return (*self.lines[-1].end_m, 0.0)


def strip(task: str, x0: float, x1: float, y: float = 0.0, z: float = 100.0) -> Strip:
    return Strip((Line("mapping", task, (x0, y, z), (x1, y, z), 0.0, 0.0),))


def east_plan(vehicle: Vehicle, x_area: float = 2000.0) -> VehiclePlan:
    """Start at the origin heading east, a straight leg to a strip at ``x_area``, then home."""
    x, y, z = vehicle.start_m
    return build_vehicle_plan(vehicle, [strip("A1", x + x_area, x + x_area + 500.0, y, z)])


def target(
    x: float, y: float, *, sensors: frozenset[str] = frozenset({"rgb"}), laps: float = 1.0,
) -> KeyTarget:
    return KeyTarget("D1", (x, y, 0.0), sensors, RADIUS, laps * LAP_S)


def test_a_target_beside_a_straight_leg_costs_only_its_orbit() -> None:
    # orbit tangent to the first (straight) leg, one full lap: enter and leave at the tangent point
    v = make_vehicle()
    plan = east_plan(v)
    assert plan.lines[0].length_m == pytest.approx(2000.0)
    rem = remaining_plan(plan, v, Progress(0, 0.0))
    bid = value_insertion(rem, v, target(1000.0, RADIUS), flown_s=0.0)
    assert bid.leg_index == 0
    assert bid.extra_s == pytest.approx(LAP_S, abs=1e-3)
    assert bid.plan_s == pytest.approx(plan.flight_time_s)
    assert bid.value_s == pytest.approx(plan.flight_time_s + LAP_S, abs=1e-3)  # global: P + E
    marginal = value_insertion(rem, v, target(1000.0, RADIUS), 0.0, ValuationParams(strategy="marginal"))
    assert marginal.value_s == pytest.approx(LAP_S, abs=1e-3)


def test_time_already_flown_counts_in_the_global_bid_only() -> None:
    v = make_vehicle()
    plan = east_plan(v)
    p = Progress(0, 300.0)
    rem = remaining_plan(plan, v, p)
    flown = 300.0 / SPEED + 40.0  # 40 s spent before the plan started (take-off)
    g = value_insertion(rem, v, target(1000.0, RADIUS), flown)
    m = value_insertion(rem, v, target(1000.0, RADIUS), flown, ValuationParams(strategy="marginal"))
    assert g.plan_s == pytest.approx(flown + plan.remaining_time_s(p))
    assert g.extra_s == pytest.approx(LAP_S, abs=0.05)  # still ahead on the leg being flown
    assert g.value_s == pytest.approx(plan.flight_time_s + 40.0 + LAP_S, abs=0.05)
    assert m.value_s == pytest.approx(LAP_S, abs=0.05)


def test_a_target_off_the_leg_costs_the_detour_the_plan_would_add() -> None:
    v = make_vehicle()
    plan = east_plan(v)
    t = target(1000.0, 600.0)
    rem = remaining_plan(plan, v, Progress(0, 0.0))
    legs, extra = leg_extra_times_s(rem, v, t)
    assert list(legs) == [0, 2]  # the outbound leg and the way home (the strip is not a leg)
    # on the straight outbound leg, the printed straight-line form is right up to the orbit's radius
    straight = (2.0 * math.hypot(1000.0, 600.0) - 2000.0) / SPEED + t.survey_time_s
    assert straight - 2.0 * RADIUS / SPEED < extra[0] < straight + 2.0 * RADIUS / SPEED
    bid = value_insertion(rem, v, t, 0.0)
    assert bid.extra_s == pytest.approx(float(np.min(extra)))
    assert bid.leg_index == int(legs[int(np.argmin(extra))])
    inserted = insert_point_task(plan, v, "D1", t.position_m, RADIUS, t.survey_time_s, bid.leg_index or 0)
    exact_extra_s = (inserted.length_m - plan.length_m) / SPEED
    assert bid.extra_s == pytest.approx(exact_extra_s, abs=0.5 / SPEED)


def test_legs_behind_the_vehicle_are_not_offered() -> None:
    v = make_vehicle()
    plan = east_plan(v)
    t = target(1000.0, -RADIUS)  # tangent to the outbound leg (clockwise), off the way home
    before = value_insertion(remaining_plan(plan, v, Progress(0, 10.0)), v, t, 0.0)
    assert before.leg_index == 0 and before.extra_s == pytest.approx(LAP_S, abs=0.05)
    on_strip = Progress(1, 100.0)  # past the first leg: only the way home remains
    rem = remaining_plan(plan, v, on_strip)
    legs, extra = leg_extra_times_s(rem, v, t)
    assert list(legs) == [len(plan.lines) - 1]
    home_m = insertion_costs(plan, v, t.position_m, RADIUS, t.survey_time_s, on_strip, method="dubins2d")[-1]
    bid = value_insertion(rem, v, t, 0.0)
    assert bid.leg_index == len(plan.lines) - 1
    assert bid.extra_s == pytest.approx(home_m / SPEED)


def test_global_prefers_the_vehicle_with_spare_time_marginal_the_nearer() -> None:
    # U1 passes right by the target but has a long plan; U2 is 1.5 km away with little to do
    busy = make_vehicle("U1")
    busy_plan = build_vehicle_plan(busy, [strip("A1", 2000.0, 2500.0), strip("A2", 2500.0, 9000.0)])
    idle = make_vehicle("U2", start=(1000.0, 1600.0, 100.0))
    idle_plan = east_plan(idle, x_area=300.0)
    t = target(1000.0, RADIUS)
    bids = {}
    for name in ("global", "marginal"):
        params = ValuationParams(strategy=name)
        bids[name] = [
            value_insertion(remaining_plan(pl, v, Progress(0, 0.0)), v, t, 0.0, params)
            for v, pl in ((busy, busy_plan), (idle, idle_plan))
        ]
    g_busy, g_idle = bids["global"]
    m_busy, m_idle = bids["marginal"]
    assert m_busy.value_s < m_idle.value_s  # the detour is shorter for the vehicle passing by
    assert g_idle.value_s < g_busy.value_s  # but the idle vehicle finishes the fleet's work earlier
    assert g_idle.value_s == pytest.approx(g_idle.plan_s + g_idle.extra_s)


def test_a_vehicle_without_the_sensor_bids_inf() -> None:
    v = make_vehicle()
    rem = remaining_plan(east_plan(v), v, Progress(0, 0.0))
    bid = value_insertion(rem, v, target(1000.0, RADIUS, sensors=frozenset({"lidar"})), 0.0)
    assert bid.value_s == math.inf and bid.leg_index is None and bid.reason == "sensor"
    anyone = value_insertion(rem, v, target(1000.0, RADIUS, sensors=frozenset()), 0.0)
    assert anyone.able


def test_a_vehicle_out_of_endurance_bids_inf() -> None:
    probe = make_vehicle()
    plan = east_plan(probe)
    need_s = plan.flight_time_s + LAP_S
    margin = ValuationParams().endurance_margin_s
    t = target(1000.0, RADIUS)
    short = make_vehicle(endurance_s=need_s + margin - 1.0)
    enough = make_vehicle(endurance_s=need_s + margin + 1.0)
    rem = remaining_plan(plan, probe, Progress(0, 0.0))
    out = value_insertion(rem, short, t, 0.0)
    assert out.value_s == math.inf and out.reason == "endurance"
    assert value_insertion(rem, enough, t, 0.0).able
    # time already flown eats the endurance too
    assert not value_insertion(rem, enough, t, 2.0).able


def test_a_held_task_is_valued_against_the_plan_without_it() -> None:
    v = make_vehicle()
    plan = east_plan(v)
    t = target(1100.0, 500.0)
    for name in ("global", "marginal"):
        params = ValuationParams(strategy=name)
        offer = value_insertion(remaining_plan(plan, v, Progress(0, 0.0)), v, t, 5.0, params)
        assert offer.leg_index is not None
        held_plan = insert_point_task(plan, v, "D1", t.position_m, RADIUS, t.survey_time_s, offer.leg_index)
        held = value_held(remaining_plan(held_plan, v, Progress(0, 0.0)), v, "D1", t, 5.0, params)
        # what the holder asks equals what a challenger with the same plan would offer
        assert held.value_s == pytest.approx(offer.value_s, abs=1.0 / SPEED)
        assert held.total_s == pytest.approx(5.0 + held_plan.flight_time_s)
    # on the way to the orbit, the detour left shrinks
    p = Progress(0, 600.0)
    held_plan = insert_point_task(plan, v, "D1", t.position_m, RADIUS, t.survey_time_s, 0)
    near = value_held(remaining_plan(held_plan, v, p), v, "D1", t, 0.0, ValuationParams(strategy="marginal"))
    far = value_held(remaining_plan(held_plan, v, Progress(0, 0.0)), v, "D1", t, 0.0,
                     ValuationParams(strategy="marginal"))
    assert t.survey_time_s <= near.extra_s < far.extra_s


def test_remaining_plan_costs_equal_insertion_costs_of_the_full_plan() -> None:
    v = make_vehicle()
    areas = [strip("A1", 800.0, 1200.0, 400.0, 130.0), strip("A2", 1500.0, 2000.0, -300.0)]
    plan = build_vehicle_plan(v, areas)
    rng = np.random.default_rng(3)
    legs = plan.navigation_legs()
    for _ in range(8):
        leg = int(rng.choice(legs))
        p = Progress(leg, float(rng.uniform(0.0, plan.lines[leg].length_m)))
        xy = (float(rng.uniform(0, 2500)), float(rng.uniform(-800, 800)))
        ref = insertion_costs(plan, v, (*xy, 0.0), RADIUS, 30.0, p, method="dubins2d")
        for exact in (True, False):
            rem = remaining_plan(plan, v, p, exact_pose=exact)
            kt = replace(target(*xy), survey_time_s=30.0)
            bid = value_insertion(rem, v, kt, 0.0, ValuationParams(strategy="marginal"))
            assert bid.value_s * SPEED == pytest.approx(float(np.min(ref)), abs=0.001 if exact else 0.1)


def test_strategies_are_chosen_by_name() -> None:
    with pytest.raises(ValueError, match="global"):
        ValuationParams(strategy="greedy")
    with pytest.raises(ValueError, match="method"):
        ValuationParams(method="bezier")
    register_strategy("double-detour", lambda e, p: 2.0 * e)
    v = make_vehicle()
    rem = remaining_plan(east_plan(v), v, Progress(0, 0.0))
    bid = value_insertion(rem, v, target(1000.0, RADIUS), 0.0, ValuationParams(strategy="double-detour"))
    assert bid.value_s == pytest.approx(2.0 * LAP_S, abs=1e-3)
    assert get_strategy("global")(3.0, 4.0) == 7.0


@pytest.mark.parametrize("xy", [(900.0, 400.0), (300.0, -250.0), (1600.0, 150.0), (-400.0, 300.0)])
def test_the_cost_of_the_leg_being_flown_never_falls_as_it_is_flown(xy: tuple[float, float]) -> None:
    """What lets the agent stop re-costing the leg it flies once that leg is dearer than the best leg
    ahead (Agent._valuation): from a pose further along the leg, the way to the orbit and on is at most
    the way from here less the stretch flown, and the leg's own rest shrinks by exactly that stretch.
    Sampled along the first leg for targets ahead, beside, behind and across it."""
    v = make_vehicle()
    plan = east_plan(v)
    tgt = target(*xy)
    leg = plan.lines[0].length_m
    es = [current_leg_extra_s(plan, v, Progress(0, s), tgt) for s in np.linspace(0.0, leg - 1.0, 60)]
    finite = np.isfinite(es)
    assert finite.any()
    e = np.asarray(es)[finite]
    assert np.all(np.diff(e) >= -0.5), np.round(e, 1)  # half a second: the 2D estimate's rounding
