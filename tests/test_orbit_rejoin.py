"""A vehicle on a key target's survey orbit that gives way to a neighbour re-joins along that orbit.

Clustered key targets put long survey orbits next to each other and across neighbours' mapping lines.
A vehicle that leaves its orbit for a neighbour (who stands on by id) and re-joins past it has cut the
measurement (the target is flown again, then released after ``max_orbit_reflies``), so the correction
goes round back onto the same orbit, at a point moved back by whole laps into its first lap, with one
lap more on the orbit: the whole survey is flown again from there, unbroken
(``companion.correction.orbit_rejoin_candidates``, ``with_orbit_lap``).
"""

from __future__ import annotations

import math

import numpy as np
from test_correction import fixed_wing

from common.agent_io import OwnState
from common.lines import Line
from common.messages import VehicleState
from common.plan import Progress, VehiclePlan, insert_point_task
from companion.correction import (
    CorrectionParams,
    Corrector,
    orbit_lap_m,
    orbit_rejoin_candidates,
    with_orbit_lap,
)


def _state(vid: str, t: float, pos: tuple[float, float, float],
           vel: tuple[float, float, float]) -> VehicleState:
    return VehicleState(vid, 1, t, t, pos, vel, math.atan2(vel[1], vel[0]), 0.0, safety_radius_m=60.0)


def orbit_plan() -> tuple[VehiclePlan, str]:
    """U2 flies east along y = 0 and orbits key target K1 at (0, 600) for 300 s (radius 150 m)."""
    v = fixed_wing("U2", (-1500.0, 0.0, 120.0), 0.0)
    leg = Line("navigation", None, (-1500.0, 0.0, 120.0), (1500.0, 0.0, 120.0), 0.0, 0.0)
    plan = insert_point_task(VehiclePlan("U2", (leg,), v.speed_m_s), v, "K1", (0.0, 600.0, 0.0), 150.0,
                             300.0, 0)
    return plan, "K1"


def test_the_lap_of_an_orbit_is_its_circle_and_an_orbit_re_joined_carries_the_whole_survey() -> None:
    plan, tid = orbit_plan()
    (k,) = plan.task_lines(tid)
    lap = orbit_lap_m(plan.lines[k])
    assert lap is not None and abs(lap - 2.0 * math.pi * 150.0) < 1.0
    assert orbit_lap_m(plan.lines[0]) is None  # not a circle
    got = with_orbit_lap(plan, k)
    assert got is not None
    longer, lap2 = got
    assert lap2 == lap
    assert abs(longer.lines[k].length_m - (plan.lines[k].length_m + lap)) < 1.0
    assert np.allclose(longer.lines[k].end_m, plan.lines[k].end_m)  # it ends where it did
    # re-join points past the conflict, moved back by whole laps into the first lap: from each, the
    # whole survey (the orbit's length) is left
    s0 = float(plan.cumulative_m[k])
    cands = orbit_rejoin_candidates(longer, k, s0 + 2000.0, s0 + 2300.0, lap, CorrectionParams())
    assert cands and all(s0 - 1e-6 <= s < s0 + lap for s in cands)
    end = float(longer.cumulative_m[k + 1])
    assert all(end - s >= plan.lines[k].length_m for s in cands)
    poses = longer.poses_at(np.array([cands[0], s0 + 2300.0]))
    assert np.linalg.norm(poses[0, :2] - poses[1, :2]) < 2.0  # the same point of the circle


def test_a_neighbour_across_the_orbit_being_flown_is_gone_round_back_onto_the_same_orbit() -> None:
    """U2 (gives way to U1 by id) meets U1 crossing its circle 15 s ahead. The correction
    goes round and re-joins the same orbit, with the whole survey ahead again (a survey is flown
    without a break); re-joined
    past the orbit (``rejoin_along_orbit=False``) the orbit is left behind, cut."""
    plan, tid = orbit_plan()
    (k,) = plan.task_lines(tid)
    v = fixed_wing("U2", (-1500.0, 0.0, 120.0), 0.0)
    s_now = float(plan.cumulative_m[k]) + 1200.0
    at = Progress(k, 1200.0)
    here = plan.poses_at(np.array([s_now, s_now + 300.0]))
    x, y, z, h, _ = here[0]
    own = OwnState(100.0, (float(x), float(y), float(z)), float(h), 0.0, 20.0)
    cross = here[1, :3]
    vel = np.array([-20.0 * math.sin(here[1, 3]), 20.0 * math.cos(here[1, 3]), 0.0])  # across the circle
    start = cross - 15.0 * vel
    states = {"U1": _state("U1", 100.0, tuple(start), tuple(vel))}

    def corrected(params: CorrectionParams) -> tuple[VehiclePlan, Progress]:
        corr = Corrector(v, params)
        for i in range(2):
            out = corr.step(100.0 + i, own, plan, at, [], states, {})
            if out.plan is not None:
                assert out.progress is not None
                return out.plan, out.progress
        raise AssertionError("no correction")

    new, p = corrected(CorrectionParams())
    (k2,) = new.task_lines(tid)  # one orbit line, ahead of the vehicle
    assert k2 > p.line_index
    assert new.lines[k2].length_m >= plan.lines[k].length_m - 1.0
    assert new.lines[p.line_index - 1].kind == "navigation"  # the orbit flown leads on to it
    old, q = corrected(CorrectionParams(rejoin_along_orbit=False))
    assert not [j for j in old.task_lines(tid) if j >= q.line_index]
