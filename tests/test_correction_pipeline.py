"""The correction's stages, one by one (companion.correction.PIPELINE; docs/safety.md).

Each test runs the stages before the one it tests (so the step holds what that stage is given), then
that stage alone, and checks what it decides: a stage broken (always handing on, never handing on,
the wrong plan) fails its test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.agent_io import OwnState
from common.lines import Line
from common.messages import VehicleState
from common.plan import Progress, VehiclePlan
from common.safety import ObstacleSet
from common.types import Obstacle, Vehicle
from companion.correction import (
    PIPELINE,
    CorrectionOutcome,
    CorrectionParams,
    Corrector,
    Neighbours,
    Step,
    judge_plan,
    rollout_points,
    stages,
)

D = math.radians
Z = 120.0


def fixed_wing(vid: str = "U1") -> Vehicle:
    return Vehicle(id=vid, start_m=(-300.0, 0.0, Z), start_heading_rad=0.0, speed_m_s=20.0,
                   max_turn_rate_rad_s=D(12), max_pitch_rate_rad_s=D(8), pitch_min_rad=D(-15),
                   pitch_max_rad=D(20), sensing_range_m=300.0, comm_range_m=3000.0, safety_radius_m=60.0,
                   swath_width_m=100.0, sensors=frozenset({"rgb"}), endurance_s=5400.0)


def long_line(v: Vehicle, length_m: float = 2000.0) -> VehiclePlan:
    """An in-leg from (-300, 0) and one mapping line east along y = 0 from x = 0 to ``length_m``."""
    lines = (Line("navigation", None, (-300.0, 0.0, Z), (0.0, 0.0, Z), 0.0, 0.0),
             Line("mapping", "A1", (0.0, 0.0, Z), (length_m, 0.0, Z), 0.0, 0.0),
             Line("navigation", None, (length_m, 0.0, Z), (length_m + 600.0, 0.0, Z), 0.0, 0.0))
    return VehiclePlan(v.id, lines, v.speed_m_s)


def turn_plan(v: Vehicle) -> VehiclePlan:
    """An in-leg, a mapping line east along y = 0 to x = 600, a half-circle turn of 120 m, the line back
    along y = 240."""
    r = 120.0
    a = np.linspace(-math.pi / 2, math.pi / 2, 37)
    turn = np.column_stack([600.0 + r * np.cos(a), 120.0 + r * np.sin(a), np.full(len(a), Z)])
    lines = (Line("navigation", None, (-300.0, 0.0, Z), (0.0, 0.0, Z), 0.0, 0.0),
             Line("mapping", "A1", (0.0, 0.0, Z), (600.0, 0.0, Z), 0.0, 0.0),
             Line("maneuver", "A1", (600.0, 0.0, Z), (600.0, 240.0, Z), 0.0, math.pi, turn),
             Line("mapping", "A1", (600.0, 240.0, Z), (0.0, 240.0, Z), math.pi, math.pi))
    return VehiclePlan(v.id, lines, v.speed_m_s)


def tower(x: float, y: float = 0.0, r: float = 20.0, oid: str = "O1") -> Obstacle:
    return Obstacle(oid, (x, y, 0.0), r, 200.0)


def at(plan: VehiclePlan, line: int, along_m: float, t_s: float = 0.0) -> tuple[OwnState, Progress]:
    s = float(plan.cumulative_m[line]) + along_m
    x, y, z, h, _ = plan.poses_at(np.array([s]))[0]
    own = OwnState(t_s, (float(x), float(y), float(z)), float(h), 0.0, plan.speed_m_s)
    return own, Progress(line, along_m)


def hovering(vid: str, xyz: tuple[float, float, float], t_s: float = 0.0) -> VehicleState:
    return VehicleState(sender=vid, seq=1, sent_s=t_s, t_s=t_s, position_m=xyz, velocity_m_s=(0.0, 0.0, 0.0),
                        heading_rad=0.0, pitch_rad=0.0)


def begin(corr: Corrector, plan: VehiclePlan, line: int, along_m: float, obstacles: list[Obstacle],
          states: dict[str, VehicleState] | None = None, t_s: float = 0.0) -> Step:
    own, prog = at(plan, line, along_m, t_s)
    return corr.begin(t_s, own, plan, prog, obstacles, states or {}, {})


def run_until(corr: Corrector, st: Step, stage: str) -> Step:
    """The stages before ``stage`` on ``st``; none of them may decide the step."""
    names = [s.name for s in PIPELINE]
    for s in PIPELINE[:names.index(stage)]:
        assert s.run(corr, st) is None, f"{s.name} decided the step before {stage}"
    return st


def run_stage(corr: Corrector, st: Step, stage: str) -> CorrectionOutcome | None:
    return stages(stage)[0].run(corr, st)


def test_the_pipeline_is_the_named_stages_in_order_and_step_runs_it() -> None:
    assert [s.name for s in PIPELINE] == [
        "screen", "predict", "judge", "maneuver_cut", "detour", "neighbour_turn", "wait", "open_episode",
        "rejoin_points", "optimise", "rejoin", "fallback", "escalate"]
    with pytest.raises(KeyError, match="no correction stage"):
        stages("nope")
    v = fixed_wing()
    plan = long_line(v)
    own, prog = at(plan, 1, 200.0)
    a, b = Corrector(v), Corrector(v)
    by_step = a.step(0.0, own, plan, prog, [tower(800.0)], {}, {})
    by_run = b.run(b.begin(0.0, own, plan, prog, [tower(800.0)], {}, {}))
    assert by_step.plan is not None and by_run.plan is not None
    assert by_step.plan.length_m == pytest.approx(by_run.plan.length_m)
    assert [e[0] for e in by_step.events] == [e[0] for e in by_run.events] == ["detour"]


def test_screen_lets_a_clear_plan_fly_on_and_hands_on_one_near_an_obstacle() -> None:
    v = fixed_wing()
    plan = long_line(v)
    corr = Corrector(v)
    clear = begin(corr, plan, 1, 200.0, [tower(800.0, 1500.0)])
    out = run_stage(corr, clear, "screen")
    assert out is not None and out.plan is None and not out.events  # nothing can be in the way
    assert clear.nbs is None  # no track was built
    near = begin(corr, plan, 1, 200.0, [tower(800.0)])
    assert run_stage(corr, near, "screen") is None
    # a neighbour heard close by is not screened out either
    nb = begin(corr, plan, 1, 200.0, [], {"U0": hovering("U0", (500.0, 0.0, Z))})
    assert run_stage(corr, nb, "screen") is None


def test_predict_builds_the_tracks_of_neighbours_heard_lately_split_by_the_give_way_rule() -> None:
    v = fixed_wing("U2")
    plan = long_line(v)
    corr = Corrector(v)
    states = {"U1": hovering("U1", (500.0, 0.0, Z), 9.0), "U3": hovering("U3", (600.0, 30.0, Z), 9.0),
              "U4": hovering("U4", (700.0, 0.0, Z), 0.0)}  # U4 not heard for 10 s: stale
    begin(corr, plan, 1, 180.0, [], states, t_s=8.0)  # heard for 2 s (> stand_on_hold_s) by t = 10
    st = begin(corr, plan, 1, 200.0, [], states, t_s=10.0)
    assert run_stage(corr, st, "predict") is None
    nbs = st.neighbours
    assert [t.id for t in nbs.give_way] == ["U1"]  # U2 gives way to the lower id
    assert [t.id for t in nbs.stand_on] == ["U3"] and nbs.held == ()
    # nothing heard and no obstacle: the step is decided (no conflict possible)
    alone = begin(corr, plan, 1, 200.0, [], {"U4": hovering("U4", (700.0, 0.0, Z), 0.0)}, t_s=10.0)
    out = run_stage(corr, alone, "predict")
    assert out is not None and out.plan is None and alone.neighbours.all == ()


def test_a_stand_on_vehicle_holds_its_course_against_a_give_way_neighbour_it_has_just_heard() -> None:
    """U1 stands on to U2, which hovers on U1's line 150 m ahead (a conflict within ``stand_on_react_s``).
    Heard first this step, U2's track is held: no conflict counts, U1 flies on (U2's plan is from
    before it heard U1; its next broadcast says how it gives way); the optimiser would still keep
    clear of it. Heard
    ``stand_on_hold_s`` later, the imminent conflict counts; a neighbour gone quiet for
    ``neighbour_stale_s`` is heard anew."""
    v = fixed_wing("U1")
    plan = long_line(v)
    corr = Corrector(v)
    hold = corr.params.stand_on_hold_s
    near = {"U2": hovering("U2", (350.0, 0.0, Z), 10.0)}
    st = run_until(corr, begin(corr, plan, 1, 200.0, [], near, t_s=10.0), "predict")
    out = run_stage(corr, st, "predict")  # nothing counts in the way: fly on
    assert out is not None and out.plan is None and not out.events
    assert [t.id for t in st.neighbours.held] == ["U2"] and st.neighbours.stand_on == ()
    assert [t.id for t in st.neighbours.all] == ["U2"]
    later = {"U2": hovering("U2", (350.0, 0.0, Z), 10.0 + hold)}
    st = run_until(corr, begin(corr, plan, 1, 200.0, [], later, t_s=10.0 + hold), "judge")
    assert [t.id for t in st.neighbours.stand_on] == ["U2"]
    assert run_stage(corr, st, "judge") is None and st.conflict_.who == "U2"
    gone = 10.0 + hold + corr.params.neighbour_stale_s + 1.0
    begin(corr, plan, 1, 200.0, [], {}, t_s=gone)
    back = {"U2": hovering("U2", (350.0, 0.0, Z), gone + 1.0)}
    st = run_until(corr, begin(corr, plan, 1, 200.0, [], back, t_s=gone + 1.0), "predict")
    assert run_stage(corr, st, "predict") is not None and [t.id for t in st.neighbours.held] == ["U2"]


def test_judge_finds_where_the_plan_first_comes_within_the_safety_radius_and_margin() -> None:
    v = fixed_wing()
    plan = long_line(v)
    corr = Corrector(v)
    p = corr.params
    st = run_until(corr, begin(corr, plan, 1, 200.0, [tower(800.0)]), "judge")
    assert run_stage(corr, st, "judge") is None
    c = st.conflict_
    assert c.who == "O1" and c.obstacle and plan.lines[c.line].kind == "mapping"
    keep = v.safety_radius_m + p.margin_m + 20.0  # R^s + margin from the tower's surface
    s_tower = float(plan.cumulative_m[1]) + 800.0
    assert s_tower - keep - 1e-6 <= c.s_m <= s_tower - keep + p.sample_step_m  # the first sample inside
    assert c.unsafe_end_m(p.sample_step_m) == pytest.approx(s_tower + keep, abs=p.sample_step_m + 1e-6)
    # the same tower just clear of R^s + margin (too near for the screen): no conflict, plan kept
    off = run_until(corr, begin(corr, plan, 1, 200.0, [tower(800.0, 89.0)]), "judge")
    out = run_stage(corr, off, "judge")
    assert out is not None and out.plan is None and off.conflict is None


def test_maneuver_cut_turns_inside_a_tower_beyond_the_turn_and_marks_others_for_a_detour() -> None:
    v = fixed_wing()
    plan = turn_plan(v)
    corr = Corrector(v)
    obstacles = [tower(760.0, 120.0)]  # beyond the apex of the turn
    st = run_until(corr, begin(corr, plan, 1, 100.0, obstacles), "maneuver_cut")
    out = run_stage(corr, st, "maneuver_cut")
    assert out is not None and out.plan is not None
    assert [e[0] for e in out.events] == ["detour"]
    assert out.plan.length_m < plan.length_m  # a tighter turn: shorter, and safe
    assert judge_plan(out.plan, out.progress or Progress(1, 100.0), 0.0, obstacles, Neighbours((), ()),
                      v.safety_radius_m, corr.params)[0]
    # a tower on the middle of a mapping line is no maneuver's: handed on to the detour
    corr = Corrector(v)
    mid = run_until(corr, begin(corr, long_line(v), 1, 200.0, [tower(800.0)]), "maneuver_cut")
    assert run_stage(corr, mid, "maneuver_cut") is None and mid.go_round
    # ... and not tried again within detour_retry_s of the same obstacle set
    again = run_until(corr, begin(corr, long_line(v), 1, 220.0, [tower(800.0)], t_s=1.0), "maneuver_cut")
    assert run_stage(corr, again, "maneuver_cut") is None and not again.go_round


def test_detour_goes_round_a_tower_on_a_mapping_line_and_rejoins_it() -> None:
    v = fixed_wing()
    plan = long_line(v)
    corr = Corrector(v)
    obstacles = [tower(800.0)]
    st = run_until(corr, begin(corr, plan, 1, 200.0, obstacles), "detour")
    out = run_stage(corr, st, "detour")
    assert out is not None and out.plan is not None
    (kind, cause, data), = out.events
    assert (kind, cause) == ("detour", "O1")
    assert 0.0 < float(data["added_m"]) < 1000.0  # type: ignore[arg-type]
    assert judge_plan(out.plan, out.progress or Progress(1, 200.0), 0.0, obstacles, Neighbours((), ()),
                      v.safety_radius_m, corr.params)[0]
    assert out.plan.lines[-1] == plan.lines[-1]  # the plan after the line is flown as it was
    # without the maneuver_cut's go-ahead (an obstacle not to be retried yet) the detour does nothing
    st2 = run_until(Corrector(v), begin(Corrector(v), plan, 1, 200.0, obstacles), "detour")
    st2.go_round = False
    assert run_stage(Corrector(v), st2, "detour") is None


def test_neighbour_turn_turns_onto_the_next_line_before_a_neighbour_over_the_turn() -> None:
    v = fixed_wing()
    plan = turn_plan(v)
    corr = Corrector(v)
    states = {"U0": hovering("U0", (720.0, 120.0, Z))}  # over the apex of the turn (U1 gives way)
    st = run_until(corr, begin(corr, plan, 1, 450.0, [], states), "neighbour_turn")
    assert not st.conflict_.obstacle
    out = run_stage(corr, st, "neighbour_turn")
    assert out is not None and out.plan is not None and [e[0] for e in out.events] == ["detour"]
    assert judge_plan(out.plan, out.progress or Progress(1, 450.0), 0.0, [], st.neighbours,
                      v.safety_radius_m, corr.params)[0]
    off = Corrector(v, CorrectionParams(neighbour_turn_early=False))
    st = run_until(off, begin(off, plan, 1, 450.0, [], states), "neighbour_turn")
    assert run_stage(off, st, "neighbour_turn") is None


def test_wait_flies_on_while_the_conflict_is_beyond_reach_and_hands_on_when_it_is_near() -> None:
    v = fixed_wing()
    plan = long_line(v)
    corr = Corrector(v, CorrectionParams(detour=False))  # the optimiser's path only
    far = run_until(corr, begin(corr, plan, 1, 200.0, [tower(1300.0)]), "wait")
    out = run_stage(corr, far, "wait")
    assert out is not None and out.plan is None and not corr.active
    near = run_until(corr, begin(corr, plan, 1, 200.0, [tower(420.0)]), "wait")
    assert run_stage(corr, near, "wait") is None


def test_open_episode_starts_one_episode_and_reports_it_once() -> None:
    v = fixed_wing()
    plan = long_line(v)
    corr = Corrector(v, CorrectionParams(detour=False))
    st = run_until(corr, begin(corr, plan, 1, 200.0, [tower(420.0)]), "open_episode")
    assert run_stage(corr, st, "open_episode") is None
    assert corr.active and corr.episodes == 1 and st.out.active
    assert [e[0] for e in st.out.events] == ["correction_started"]
    st2 = begin(corr, plan, 1, 205.0, [tower(420.0)], t_s=0.25)
    st2.conflict = st.conflict
    assert run_stage(corr, st2, "open_episode") is None
    assert corr.episodes == 1 and not st2.out.events and corr.since_s == 0.0


def test_rejoin_points_lie_past_the_unsafe_stretch_or_at_the_next_task_when_giving_up() -> None:
    v = fixed_wing()
    plan = long_line(v)
    corr = Corrector(v, CorrectionParams(detour=False))
    st = run_until(corr, begin(corr, plan, 1, 200.0, [tower(420.0)]), "rejoin_points")
    assert run_stage(corr, st, "rejoin_points") is None
    c = st.conflict_
    assert st.rejoins and st.rejoins[0] >= c.unsafe_end_m(corr.params.sample_step_m) - 1e-6
    assert st.rejoins[0] <= float(plan.cumulative_m[2])  # on the mapping line: go round, re-join it
    assert not st.giving_up
    corr.since_s = -corr.params.give_up_after_s  # unsafe for that long: leave the line
    assert run_stage(corr, st, "rejoin_points") is None
    assert st.giving_up and st.rejoins == [plan.length_m]  # no later task: home


def test_optimise_finds_a_safe_sequence_towards_the_rejoin_point() -> None:
    v = fixed_wing()
    plan = long_line(v)
    corr = Corrector(v, CorrectionParams(detour=False))
    obstacles = [tower(420.0)]
    st = run_until(corr, begin(corr, plan, 1, 200.0, obstacles), "optimise")
    assert run_stage(corr, st, "optimise") is None
    res = st.rollout_
    assert res.feasible and len(res.controls) == corr.params.rhc.horizon_steps
    pts, _ = rollout_points(st.state_, res.controls, corr.params.rhc.dt_s, corr.limits, 5.0)
    clearance = ObstacleSet.of(obstacles).clearance(pts).min()
    assert clearance >= v.safety_radius_m + corr.params.margin_m - 1e-6
    assert corr.solves == 1 and corr.warm is res


def test_rejoin_adopts_a_safe_new_plan_within_the_skip_allowance_and_ends_the_episode() -> None:
    # the vehicle is off to the side of its line (an optimiser sequence flown), a tower on the line
    # ahead: past it the line is re-joined, but only where that skips no more than the allowance
    v = fixed_wing()
    plan = long_line(v)
    obstacles = [tower(500.0)]
    own = OwnState(0.0, (550.0, 300.0, Z), D(-20.0), 0.0, v.speed_m_s)

    def step_of(corr: Corrector) -> Step:
        return run_until(corr, corr.begin(0.0, own, plan, Progress(1, 300.0), obstacles, {}, {}), "rejoin")

    wide = Corrector(v, CorrectionParams(detour=False, skip_slack_m=300.0))
    st = step_of(wide)
    out = run_stage(wide, st, "rejoin")
    assert out is not None and out.plan is not None and not wide.active and not out.active
    assert [e[0] for e in out.events] == ["correction_started", "correction_done"]
    assert judge_plan(out.plan, out.progress or Progress(0, 0.0), 0.0, obstacles, Neighbours((), ()),
                      v.safety_radius_m, wide.params)[0]
    skipped = float(out.events[-1][2]["skipped_mapping_m"])  # type: ignore[arg-type]
    first = st.rejoins[0] - st.s_now
    assert first <= skipped <= first + 300.0 + 1e-6
    # the default allowance (40 m past the first candidate) is too little from here: handed on
    tight = Corrector(v, CorrectionParams(detour=False))
    assert run_stage(tight, step_of(tight), "rejoin") is None and tight.active


def fence_step(corr: Corrector, t_s: float = 0.0) -> Step:
    """A wall of towers across the line, no gap: no re-join is safe."""
    v = corr.vehicle
    plan = long_line(v)
    wall = [tower(450.0, y, 40.0, f"W{k}") for k, y in enumerate(np.arange(-1200.0, 1201.0, 60.0))]
    return begin(corr, plan, 1, 200.0, wall, t_s=t_s)


def test_fallback_flies_the_optimisers_sequence_and_once_blocked_holds_it_to_its_end() -> None:
    v = fixed_wing()
    corr = Corrector(v, CorrectionParams(detour=False))
    st = run_until(corr, fence_step(corr), "fallback")
    assert run_stage(corr, st, "rejoin") is None  # nothing gets through
    assert run_stage(corr, st, "fallback") is None
    assert st.out.plan is not None  # the optimiser's sequence, then the Dubins path
    seq = st.rollout_.controls
    assert corr._hold_until_s == pytest.approx(st.now + corr.params.rhc.dt_s * len(seq))
    # blocked: within the sequence adopted, no new plan
    corr.since_s = st.now - corr.params.blocked_report_s
    later = begin(corr, st.plan, 1, 201.0, [], t_s=st.now + 0.5)
    later.obs, later.nbs, later.conflict, later.state, later.rollout, later.rejoins = (
        st.obs, st.nbs, st.conflict, st.state, st.rollout, st.rejoins)
    assert run_stage(corr, later, "fallback") is None and later.out.plan is None
    off = Corrector(v, CorrectionParams(detour=False, hold_fallback=False))
    off._hold_until_s, off.since_s = corr._hold_until_s, corr.since_s
    assert run_stage(off, later, "fallback") is None and later.out.plan is not None


def test_escalate_grows_the_horizon_and_reports_blocked_once() -> None:
    v = fixed_wing()
    corr = Corrector(v, CorrectionParams(detour=False))
    st = run_until(corr, fence_step(corr), "escalate")
    p = corr.params
    out = run_stage(corr, st, "escalate")
    assert out is st.out and corr.horizon == p.rhc.horizon_steps + 1
    assert "correction_blocked" not in [e[0] for e in out.events]
    late = begin(corr, st.plan, 1, 200.0, [], t_s=p.blocked_report_s)
    late.conflict, late.rollout = st.conflict, st.rollout
    for _ in range(2 * p.max_horizon_steps):
        run_stage(corr, late, "escalate")
    assert corr.horizon == p.max_horizon_steps
    assert [e[0] for e in late.out.events].count("correction_blocked") == 1
