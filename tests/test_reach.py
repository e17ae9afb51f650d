"""experiments.reach: how news of an obstacle spreads over the radio, and the ground an area offers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.coverage import mappable_area_m2
from common.types import Area, Obstacle
from experiments.reach import heard_at


def test_news_passes_hop_by_hop_within_both_radio_ranges() -> None:
    # four vehicles on the x axis, 10 rows 1 s apart: 0 senses at t = 2; 1 is always 500 m from 0;
    # 2 is 500 m beyond 1 from row 6 on (900 m before); 3 stays 2 km away
    rows = 10
    pos = np.zeros((rows, 4, 3))
    pos[:, 1, 0] = 500.0
    pos[:, 2, 0] = np.where(np.arange(rows) >= 6, 1000.0, 1400.0)
    pos[:, 3, 0] = 3400.0
    ranges = np.array([600.0, 600.0, 600.0, 5000.0])
    got = heard_at(pos, ranges, 1.0, [(2.0, 0)])
    assert got[0] == 2.0 and got[1] == 2.0  # in the same row as the sighting
    assert got[2] == 6.0  # once within range of a vehicle that knows
    assert math.isinf(got[3])  # its own long range does not help: the smaller range counts
    assert np.all(np.isinf(heard_at(pos, ranges, 1.0, [])))


def test_two_hops_in_one_row() -> None:
    pos = np.zeros((3, 3, 3))
    pos[:, 1, 0], pos[:, 2, 0] = 500.0, 1000.0
    got = heard_at(pos, np.full(3, 600.0), 1.0, [(0.0, 2)])
    assert list(got) == [0.0, 0.0, 0.0]


def test_the_mappable_ground_leaves_out_footprints() -> None:
    area = Area("A1", ((0.0, 0.0), (400.0, 0.0), (400.0, 300.0), (0.0, 300.0)), 100.0, frozenset({"rgb"}))
    tower = Obstacle("T", (200.0, 150.0, 0.0), 30.0, 150.0)
    assert mappable_area_m2(area, ()) == pytest.approx(120000.0, rel=1e-3)
    assert mappable_area_m2(area, (tower,)) == pytest.approx(120000.0 - math.pi * 900.0, rel=2e-3)


def test_a_helper_is_judged_by_its_bound_its_news_and_its_time() -> None:
    """A fixed wing maps a small area round a tower: it cannot reach 0.97 keeping R^s + 6 m, a
    multirotor can; whether it could have done it depends on when it hears and on the budget."""
    from dataclasses import replace
    from types import SimpleNamespace

    from common.types import Region, Scenario, Vehicle
    from experiments.reach import short_areas

    fw = Vehicle("U1", (0.0, 0.0, 100.0), 0.0, 20.0, 0.2, 0.1, -0.2, 0.3, 300.0, 1000.0, 60.0, 90.0,
                 frozenset({"rgb"}), 5400.0)
    mr = replace(fw, id="U2", speed_m_s=10.0, safety_radius_m=25.0, swath_width_m=60.0)
    area = Area("A1", ((0.0, 0.0), (300.0, 0.0), (300.0, 300.0), (0.0, 300.0)), 100.0, frozenset({"rgb"}))
    tower = Obstacle("T", (150.0, 150.0, 0.0), 15.0, 200.0)
    sc = Scenario("t", Region(5000.0, 5000.0), (fw, mr), (area,), (), (tower,))
    rows = 100
    pos = np.zeros((rows, 2, 3))
    pos[:, 0, :2] = (150.0, 400.0)  # the fixed wing beside the area
    pos[:, 1, :2] = (150.0, 900.0)  # the multirotor 500 m on: within radio range
    res = SimpleNamespace(log=SimpleNamespace(vehicle_ids=("U1", "U2"), pos_m=pos),
                          params=SimpleNamespace(dt_s=1.0), obstacle_seen={"T": [(10.0, "U1")]})
    rep = {"areas": {"A1": {"by": "U1", "coverage": 0.9}},
           "vehicles": {"U1": {"mission_time_s": 1000.0}, "U2": {"mission_time_s": 900.0}}}
    (row,) = short_areas(sc, res, rep, 1000.0)
    assert row.mapper == "U1" and row.mapper_bound < 0.97
    (helper,) = row.helpers
    assert helper.vehicle == "U2" and helper.bound >= 0.97 and helper.heard_s == 10.0
    assert helper.verdict == "OK" and 900.0 < helper.finish_s <= 1050.0 and row.feasible
    # a budget it cannot keep
    assert short_areas(sc, res, rep, 900.0)[0].helpers[0].verdict == "over"
    # out of radio range all the time
    far = SimpleNamespace(log=SimpleNamespace(vehicle_ids=("U1", "U2"), pos_m=pos.copy()),
                          params=res.params, obstacle_seen=res.obstacle_seen)
    far.log.pos_m[:, 1, 1] = 4000.0
    assert short_areas(sc, far, rep, 1000.0)[0].helpers[0].verdict == "never hears"
    # covered enough already: not listed
    assert short_areas(sc, res, {**rep, "areas": {"A1": {"by": "U1", "coverage": 0.98}}}, 1000.0) == []


def test_a_polygon_area_is_the_same_either_way_round() -> None:
    # the weights of the safe-flight table's area-weighted coverage (experiments.sim_safety)
    from common.scenario import polygon_area_m2

    square = [(0.0, 0.0), (400.0, 0.0), (400.0, 300.0), (0.0, 300.0)]
    assert abs(polygon_area_m2(square)) == abs(polygon_area_m2(square[::-1])) == 120000.0
    assert abs(polygon_area_m2([(0.0, 0.0), (10.0, 0.0), (0.0, 10.0)])) == 50.0
