"""The companion's agent (companion/agent.py) on tiny hand-built worlds with a perfect path follower."""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
import pytest

from common.agent_io import (
    Command,
    Event,
    FollowPath,
    Hold,
    Observations,
    OwnState,
    ReturnHome,
    SeenKeyTarget,
    SeenObstacle,
)
from common.lines import Line
from common.messages import (
    MarketState,
    Msg,
    ObstacleReport,
    PlanLeg,
    PlanSummary,
    TaskAnnouncement,
    TaskInfo,
    TaskRecord,
    VehicleState,
    encode,
)
from common.plan import Progress, VehiclePlan, build_vehicle_plan, insert_point_task, remove_point_task
from common.safety import NeighbourTrack
from common.types import KeyTarget, Obstacle, Vehicle
from companion.agent import Agent, AgentParams
from sitl_mock.sim_flight import FleetFlight

SPEED = 18.0


def make_vehicle(vid: str, start: tuple[float, float, float], **kw: object) -> Vehicle:
    args: dict[str, object] = dict(
        id=vid, start_m=start, start_heading_rad=0.0, speed_m_s=SPEED,
        max_turn_rate_rad_s=math.radians(12.0), max_pitch_rate_rad_s=math.radians(8.0),
        pitch_min_rad=math.radians(-15.0), pitch_max_rad=math.radians(20.0), sensing_range_m=250.0,
        comm_range_m=5000.0, safety_radius_m=60.0, swath_width_m=180.0, sensors=frozenset({"rgb"}),
        endurance_s=5400.0,
    )
    args.update(kw)
    return Vehicle(**args)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Strip:
    lines: tuple[Line, ...]

    @property
    def entry_pose(self) -> tuple[float, float, float, float]:
        return (*self.lines[0].start_m, 0.0)

    @property
    def exit_pose(self) -> tuple[float, float, float, float]:
        return (*self.lines[-1].end_m, 0.0)


def strip(task: str, x0: float, x1: float, y: float, z: float = 100.0) -> Strip:
    return Strip((Line("mapping", task, (x0, y, z), (x1, y, z), 0.0, 0.0),))


class Follower:
    """Flies the lines of the last FollowPath exactly, at the vehicle's speed; lands on ReturnHome."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle
        self.pos = np.array(vehicle.start_m, dtype=float)
        self.heading = vehicle.start_heading_rad
        self.pitch = 0.0
        self.pts = self.pos[None, :]
        self.cum = np.zeros(1)
        self.s = 0.0
        self.landed = False
        self.paths: list[FollowPath] = []
        self.returns: list[ReturnHome] = []

    def command(self, commands: Iterable[Command]) -> None:
        for c in commands:
            if isinstance(c, FollowPath):
                self.paths.append(c)
                pts = [self.pos[None, :]] + [ln.points() for ln in c.lines]
                p = np.vstack(pts)
                seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
                keep = np.concatenate([[True], seg > 1e-9])
                self.pts = p[keep]
                step = np.linalg.norm(np.diff(self.pts, axis=0), axis=1)
                self.cum = np.concatenate([[0.0], np.cumsum(step)])
                self.s = 0.0
            elif isinstance(c, ReturnHome):
                self.returns.append(c)
                self.landed = True

    def advance(self, dt: float) -> None:
        if self.landed:
            return
        self.s = min(self.s + SPEED * dt, float(self.cum[-1]))
        j = int(np.clip(np.searchsorted(self.cum, self.s, side="right") - 1, 0, max(len(self.cum) - 2, 0)))
        if len(self.cum) < 2:
            return
        span = self.cum[j + 1] - self.cum[j]
        t = 0.0 if span <= 0 else (self.s - self.cum[j]) / span
        d = self.pts[j + 1] - self.pts[j]
        self.pos = self.pts[j] + t * d
        if np.hypot(d[0], d[1]) > 1e-9:
            self.heading = math.atan2(d[1], d[0])
            self.pitch = math.atan2(d[2], math.hypot(d[0], d[1]))

    def own(self, t: float) -> OwnState:
        return OwnState(t, (float(self.pos[0]), float(self.pos[1]), float(self.pos[2])), self.heading,
                        self.pitch, SPEED)


@dataclass
class World:
    """Hidden truth, sensed within each vehicle's sensing range; a list per vehicle as the bus."""

    agents: list[Agent]
    key_targets: Sequence[KeyTarget] = ()
    obstacles: Sequence[Obstacle] = ()
    wire: bool = False  # deliver encoded bytes (the codec path of the inbox)
    t: float = 0.0
    followers: dict[str, Follower] = field(default_factory=dict)
    events: list[Event] = field(default_factory=list)
    commands: dict[str, list[Command]] = field(default_factory=lambda: defaultdict(list))
    sent: dict[str, list[Msg]] = field(default_factory=lambda: defaultdict(list))
    inbox: dict[str, list[object]] = field(default_factory=lambda: defaultdict(list))

    def __post_init__(self) -> None:
        self.followers = {a.id: Follower(a.vehicle) for a in self.agents}

    def observe(self, agent: Agent) -> Observations:
        f = self.followers[agent.id]
        r = agent.vehicle.sensing_range_m
        seen = tuple(
            SeenKeyTarget(k.id, k.position_m, k.sensors, k.survey_radius_m, k.survey_time_s)
            for k in self.key_targets if math.dist(k.position_m, f.pos) <= r
        )
        obs = tuple(SeenObstacle(o.id, o.center_m, o.radius_m, o.height_m)
                    for o in self.obstacles if math.dist(o.center_m, f.pos) <= r + o.radius_m)
        return Observations(f.own(self.t), seen, obs)

    def step(self, dt: float = 1.0) -> None:
        for a in self.agents:
            inbox, self.inbox[a.id] = self.inbox[a.id], []
            cmds, out = a.step(self.t, self.observe(a), inbox)  # type: ignore[arg-type]
            self.followers[a.id].command(cmds)
            self.commands[a.id].extend(cmds)
            self.sent[a.id].extend(out)
            self.events.extend(a.pop_events())
            for b in self.agents:
                if b is not a:
                    self.inbox[b.id].extend(encode(m) if self.wire else m for m in out)
        for f in self.followers.values():
            f.advance(dt)
        self.t += dt

    def run(self, t_end: float, dt: float = 1.0, until: str | None = None) -> None:
        while self.t < t_end:
            self.step(dt)
            if until is not None and any(e.kind == until for e in self.events):
                return
            if all(a.done for a in self.agents):
                return

    def kinds(self, vehicle: str, task: str | None = None) -> list[str]:
        return [e.kind for e in self.events if e.vehicle == vehicle and (task is None or e.id == task)]


def east_vehicle(vid: str = "U1", start: tuple[float, float, float] = (0.0, 0.0, 100.0),
                 areas: Sequence[Strip] | None = None, **kw: object) -> tuple[Vehicle, VehiclePlan]:
    v = make_vehicle(vid, start, **kw)
    x, y, z = start
    todo = areas if areas is not None else [strip("A1", x + 2000.0, x + 2500.0, y, z)]
    return v, build_vehicle_plan(v, todo)


D1 = KeyTarget("D1", (1200.0, 150.0, 0.0), frozenset({"rgb"}), 100.0, 40.0)


# ---- one vehicle -----------------------------------------------------------------------------------
def test_a_lone_vehicle_finds_wins_inserts_flies_and_measures_a_target() -> None:
    v, plan = east_vehicle()
    agent = Agent(v, plan)
    world = World([agent], key_targets=[D1])
    world.run(600.0)
    kinds = world.kinds("U1", "D1")
    order = ["found_key_target", "won", "inserted", "locked", "started_close_in", "measured_key_target"]
    assert [k for k in kinds if k in order] == order
    assert agent.done and "D1" in agent.completed and "D1" in agent.plan.point_tasks
    assert agent.auction.status("D1") == "done"
    # the orbit was flown: the vehicle passed within the orbit radius of the target's column
    assert agent.plan.close_in_s == pytest.approx(D1.survey_time_s)
    found = next(e for e in world.events if e.kind == "found_key_target")
    measured = next(e for e in world.events if e.kind == "measured_key_target")
    assert measured.t_s - found.t_s >= D1.survey_time_s
    # it flew the longer plan and then went home
    assert world.kinds("U1").count("finished") == 1
    finished = next(e for e in world.events if e.kind == "finished")
    assert finished.t_s == pytest.approx(agent.plan.flight_time_s, abs=3.0)


def test_a_held_targets_bid_is_the_one_valued_against_the_remaining_plan_at_every_step() -> None:
    """The agent caches a held task's E per plan; its bids must equal those valued afresh from the
    remaining plan (value_held, with the later task's E left out) all the way to the orbit."""
    from common.valuation import held_extra_s, remaining_plan, value_held

    d2 = KeyTarget("D2", (1700.0, -150.0, 0.0), frozenset({"rgb"}), 100.0, 40.0)
    v, plan = east_vehicle()
    agent = Agent(v, plan)
    world = World([agent], key_targets=[D1, d2])
    compared = 0
    for _ in range(600):
        held = [t for t in ("D1", "D2") if t in agent.plan.point_tasks and t not in agent.completed]
        rem = remaining_plan(agent.plan, v, agent.progress, exact_pose=False)
        for tid in held:
            info = agent.auction.task(tid)
            assert info is not None
            order = sorted(held, key=lambda t: agent._order[t])
            later = sum(held_extra_s(rem, v, t) for t in order[order.index(tid) + 1:])
            try:
                want = value_held(rem, v, tid, info, agent.flown_s, agent._vparams, later_s=later)
            except Exception:  # behind: the agent says unable
                assert not agent.valuation(info).able
                continue
            got = agent.valuation(info)
            assert got.value_s == pytest.approx(want.value_s, rel=1e-9)
            assert got.extra_s == pytest.approx(want.extra_s, rel=1e-9)
            compared += 1
        world.step()
        if agent.done:
            break
    assert compared > 100  # both orbits were held for a while
    assert {"D1", "D2"} <= agent.completed


@pytest.mark.parametrize("exact", [False, True])
def test_a_bid_for_a_target_not_held_is_the_one_valued_against_the_remaining_plan(exact: bool) -> None:
    """The agent costs the legs after the current line once per plan and the leg being flown every
    ``valuation_refresh_s``; refreshed every step, its bids must equal value_insertion on the
    remaining plan at every step (legs passed drop out, the leg being flown is costed from here)."""
    from common.valuation import remaining_plan, value_insertion

    home_leg = [strip("A1", 2000.0, 2500.0, 0.0), strip("A2", 2500.0, 2000.0, 400.0),
                strip("A3", 200.0, 700.0, 900.0)]
    v, plan = east_vehicle(areas=home_leg)
    agent = Agent(v, plan, params=AgentParams(valuation_refresh_s=1e-6, exact_pose=exact))
    world = World([agent])
    infos = [TaskInfo("D5", (1500.0, 700.0, 0.0), frozenset({"rgb"}), 100.0, 40.0, "U9", 0.0),
             TaskInfo("D6", (400.0, 300.0, 0.0), frozenset({"rgb"}), 100.0, 40.0, "U9", 0.0)]
    legs_seen: set[tuple[str, int | None]] = set()
    on_current = 0
    for step in range(400):
        if exact and step % 10:  # the exact pose is a 3D Dubins solve: every 10th step
            world.step()
            continue
        rem = remaining_plan(agent.plan, v, agent.progress, exact_pose=exact)
        for info in infos:
            want = value_insertion(rem, v, info, agent.flown_s, agent._vparams)
            got = agent.valuation(info)
            assert got.leg_index == want.leg_index
            assert got.value_s == pytest.approx(want.value_s, rel=1e-9)
            legs_seen.add((info.task_id, got.leg_index))
            on_current += got.leg_index == agent.plan.normalise(agent.progress).line_index
        world.step()
        if agent.done:
            break
    assert len(legs_seen) >= 3  # the best leg moved on as legs were flown
    assert on_current > (1 if exact else 10)  # ... and was often the one flown, costed from the pose


def test_follow_path_revisions_and_one_return_home() -> None:
    v, plan = east_vehicle()
    agent = Agent(v, plan)
    world = World([agent], key_targets=[D1])
    world.run(600.0)
    paths = [c for c in world.commands["U1"] if isinstance(c, FollowPath)]
    assert paths[0].revision == 0 and paths[0].lines == plan.lines
    assert [p.revision for p in paths] == list(range(len(paths))) and len(paths) == 2
    # the new path starts where the vehicle was when it changed and carries the orbit
    inserted = next(e for e in world.events if e.kind == "inserted")
    new = paths[1]
    assert any(ln.task == "D1" and ln.kind == "mapping" for ln in new.lines)
    start = np.array(new.lines[0].start_m)
    assert np.linalg.norm(start[:2] - np.array([inserted.t_s * SPEED, 0.0])) < SPEED + 1.0
    assert sum(isinstance(c, ReturnHome) for c in world.commands["U1"]) == 1
    # after done the agent keeps answering but commands nothing more
    n = len(world.commands["U1"])
    world.step()
    assert len(world.commands["U1"]) == n


def test_a_target_the_vehicle_cannot_measure_is_held_but_not_flown() -> None:
    v, plan = east_vehicle()
    agent = Agent(v, plan)
    lidar = KeyTarget("D2", (1200.0, 150.0, 0.0), frozenset({"lidar"}), 100.0, 40.0)
    world = World([agent], key_targets=[lidar])
    world.run(600.0)
    assert "found_key_target" in world.kinds("U1", "D2")
    assert "won" in world.kinds("U1", "D2")  # it holds it, at +inf, until someone able takes it
    assert agent.auction.price("D2") == math.inf
    assert "inserted" not in world.kinds("U1", "D2") and "D2" not in agent.plan.point_tasks
    assert agent.plan.flight_time_s == pytest.approx(plan.flight_time_s)
    # it says so once (the ledger's reason), however often the market asks
    unable = [e for e in world.events if e.kind == "unable" and e.id == "D2"]
    assert [e.data["reason"] for e in unable] == ["no_capable_vehicle"]
    assert "unmeasurable" not in world.kinds("U1", "D2")  # the fleet is unknown: someone may have one


def test_publishes_state_plan_summary_and_announcements() -> None:
    v, plan = east_vehicle()
    # correction off: this test counts plan revisions from the key target alone (the obstacle stands at
    # R^s from the path, which the correction would also detour round: see tests/test_correction.py)
    agent = Agent(v, plan, params=AgentParams(correction=False))
    obstacle = Obstacle("O1", (700.0, 100.0, 100.0), 40.0)
    world = World([agent], key_targets=[D1], obstacles=[obstacle])
    world.run(200.0)
    sent = world.sent["U1"]
    states = [m for m in sent if isinstance(m, VehicleState)]
    assert len(states) == pytest.approx(world.t, abs=2)  # 1 s steps: one state per step (>= 0.5 s apart)
    assert [m.seq for m in sent] == sorted(m.seq for m in sent)  # one increasing sequence per sender
    assert sum(isinstance(m, TaskAnnouncement) for m in sent) == 1
    reports = [m for m in sent if isinstance(m, ObstacleReport)]
    assert len(reports) == 1 and reports[0].obstacle_id == "O1"
    assert "O1" in agent.known_obstacles
    summaries = [m for m in sent if isinstance(m, PlanSummary)]
    assert {s.plan_rev for s in summaries} == {0, 1}
    last = summaries[-1]
    times = [leg.t_s for leg in last.legs]
    assert times == sorted(times) and times[0] == pytest.approx(last.sent_s)
    assert last.legs[-1].position_m == pytest.approx(agent.plan.end_m, abs=0.01)
    assert times[-1] == pytest.approx(last.sent_s + last.remaining_time_s, abs=0.01)
    assert "D1" in last.tasks
    assert any(isinstance(m, MarketState) for m in sent)


def test_a_neighbour_predicts_a_turning_and_orbiting_vehicle_from_its_plan_summary_within_metres() -> None:
    v, plan = east_vehicle()
    # an orbit of 100 m round D1 inserted into the first leg, then the area's U-turns: all turns
    with_orbit = insert_point_task(plan, v, "D1", D1.position_m, 100.0, 60.0, leg_index=0)
    agent = Agent(v, with_orbit, params=AgentParams(correction=False))
    summary = agent.plan_summary()
    track = NeighbourTrack.from_legs("U1", summary.legs)
    t = np.arange(0.0, 300.0, 0.5)
    expected = with_orbit.points_at(t * with_orbit.speed_m_s)  # where the plan has it at plan speed
    assert np.max(np.linalg.norm(track.positions_at(summary.sent_s + t) - expected, axis=1)) <= 2.0
    # the orbit alone, one point every 10 s, would have been ~50 m inside the circle a neighbour avoids
    assert len(summary.legs) > 300.0 / AgentParams().plan_sample_s + 2 * len(with_orbit.lines)


@pytest.mark.parametrize("loiter_s", [0.0, 4.0])  # 0: finished right at the point above home
def test_a_finished_vehicle_still_in_the_air_broadcasts_its_flight_home_as_flown(loiter_s: float) -> None:
    # nothing to do: the plan is flown at once, but the vehicle is airborne next to its start and turns
    # back to land there; a neighbour predicting it from its plan summary sees that flight, not a
    # vehicle flying straight on (nor one standing still)
    v = make_vehicle("U1", (0.0, 0.0, 100.0))
    agent = Agent(v, build_vehicle_plan(v, []), params=AgentParams(correction=False))
    flight = FleetFlight([v], frozenset(), dt_s=0.5)
    t = 0.0
    for _ in range(int(loiter_s / 0.5)):  # loitering at the start pose, as at launch before a command
        t += 0.5
        flight.step(0.5, t)
    x, y, z, hd, pitch = (float(c) for c in flight.state[0])
    commands, sent = agent.step(t, Observations(OwnState(t, (x, y, z), hd, pitch, SPEED)), [])
    assert any(isinstance(c, ReturnHome) for c in commands)
    summary = next(m for m in sent if isinstance(m, PlanSummary))
    track = NeighbourTrack.from_legs("U1", summary.legs)
    assert flight.return_home(0)
    truth, times = [], []
    while flight.is_airborne(0) and t < 600.0:
        t += 0.5
        flight.step(0.5, t)
        truth.append(flight.state[0, :3].copy())
        times.append(t)
    assert not flight.is_airborne(0)  # it did land at home
    err = np.linalg.norm(track.positions_at(np.array(times)) - np.array(truth), axis=1)
    assert float(np.max(err)) <= 10.0  # the prediction follows the turn back home within metres
    assert track.times_s[-1] == pytest.approx(times[-1], abs=2.0)  # ... and ends as it lands
    assert np.linalg.norm(track.points_m[-1, :2] - np.array(v.start_m[:2])) <= 2.0 * SPEED * 0.5


@pytest.mark.parametrize("heading_deg", [0.0, 135.0])
def test_a_vehicle_held_by_the_ground_station_broadcasts_the_circle_it_loiters_on(heading_deg: float) -> None:
    """A ground-station hold: the autopilot loiters where the vehicle is. What the vehicle broadcasts
    from then on is that circle (``correction.loiter_track``, the one it is measured turning on), so
    a neighbour predicts it circling, not flying on along its plan nor straight out of the circle."""
    from common.messages import Command as GcsCommand

    v = make_vehicle("U1", (0.0, 0.0, 100.0), start_heading_rad=math.radians(heading_deg))
    h = math.radians(heading_deg)
    far = (6000.0 * math.cos(h), 6000.0 * math.sin(h), 100.0)
    plan = VehiclePlan("U1", (Line("navigation", None, v.start_m, far, h, h),), SPEED)
    agent = Agent(v, plan, params=AgentParams(correction=False))
    flight = FleetFlight([v], frozenset(), dt_s=0.5)
    t, summaries = 0.0, []

    def step(inbox: list) -> list:
        x, y, z, hd, pitch = (float(c) for c in flight.state[0])
        commands, sent = agent.step(t, Observations(OwnState(t, (x, y, z), hd, pitch, SPEED)), inbox)
        summaries.extend(m for m in sent if isinstance(m, PlanSummary))
        return commands

    for c in step([]):
        if isinstance(c, FollowPath):
            flight.follow(0, flight.build_path(0, c.lines, c.revision))
    while t < 30.0:
        t += 0.5
        flight.step(0.5, t)
        step([])
    assert any(isinstance(c, Hold) for c in step([GcsCommand("gcs", 1, t, "hold", None)]))
    assert flight.loiter(0)
    while t < 60.0:  # on its circle
        t += 0.5
        flight.step(0.5, t)
        step([])
    summary = summaries[-1]
    assert summary.sent_s > 30.0
    track = NeighbourTrack.from_legs("U1", summary.legs)
    truth, times = [], []
    while t < summary.sent_s + 120.0:
        t += 0.5
        flight.step(0.5, t)
        truth.append(flight.state[0, :3].copy())
        times.append(t)
    err = np.linalg.norm(track.positions_at(np.array(times)) - np.array(truth), axis=1)
    assert float(np.max(err)) <= 15.0  # two minutes (three laps) of the circle, within metres


def test_a_vehicle_told_to_land_where_it_is_broadcasts_its_way_on_not_its_plan() -> None:
    """Told to land where it is, a vehicle has no flight of its own to broadcast: it broadcasts where
    it is and its velocity, so a neighbour predicts it straight on from there, not along the plan it
    dropped."""
    from common.messages import Command as GcsCommand

    v, plan = east_vehicle("U1", areas=[strip("A1", 2000.0, 4000.0, 0.0)])
    agent = Agent(v, plan, params=AgentParams(correction=False))
    agent.step(0.0, Observations(OwnState(0.0, (0.0, 0.0, 100.0), 0.0, 0.0, SPEED)), [])
    for t in range(1, 100):  # along its plan, east
        agent.step(float(t), Observations(OwnState(float(t), (t * SPEED, 0.0, 100.0), 0.0, 0.0, SPEED)), [])
    at = (100.0 * SPEED, 40.0, 100.0)  # turning north, away from its plan, as it comes down
    _, sent = agent.step(100.0, Observations(OwnState(100.0, at, 0.5 * math.pi, 0.0, SPEED)),
                         [GcsCommand("gcs", 1, 100.0, "land", "U1")])
    (summary,) = [m for m in sent if isinstance(m, PlanSummary)]
    track = NeighbourTrack.from_legs("U1", summary.legs)
    assert track.positions_at(np.array([100.0, 120.0])) == pytest.approx(
        np.array([at, (100.0 * SPEED, 40.0 + 20.0 * SPEED, 100.0)]), abs=1e-6)


# ---- two vehicles trading ---------------------------------------------------------------------------
U1_AREAS = (strip("A1", 2000.0, 2500.0, 0.0), strip("A2", 2500.0, 8000.0, 0.0))


def two_vehicles(valuation: str) -> tuple[World, Agent, Agent]:
    # U1 passes right by D1 but has a long plan; U2, 850 m away, has little to do
    v1, p1 = east_vehicle("U1", areas=U1_AREAS)
    v2, p2 = east_vehicle("U2", start=(900.0, 1000.0, 100.0),
                          areas=[strip("B1", 1600.0, 2000.0, 1000.0)])
    params = AgentParams(valuation=valuation)
    a1, a2 = Agent(v1, p1, params=params), Agent(v2, p2, params=params)
    return World([a1, a2], key_targets=[D1]), a1, a2


def test_global_valuation_trades_the_target_to_the_vehicle_with_spare_time() -> None:
    world, a1, a2 = two_vehicles("global")
    world.run(900.0, until="measured_key_target")
    assert world.kinds("U1", "D1")[:3] == ["found_key_target", "won", "inserted"]
    assert "lost" in world.kinds("U1", "D1") and "removed" in world.kinds("U1", "D1")
    assert "D1" not in a1.plan.point_tasks
    preplan_s = east_vehicle("U1", areas=U1_AREAS)[1].flight_time_s
    assert a1.plan.flight_time_s == pytest.approx(preplan_s, abs=1.0)  # back to the pre-plan
    steps = ["won", "inserted", "locked", "started_close_in", "measured_key_target"]
    assert [k for k in world.kinds("U2", "D1") if k in steps] == steps
    assert a1.auction.holder("D1") == a2.auction.holder("D1") == "U2"
    # U1's path: pre-plan, with the target, without it again
    assert [p.revision for p in world.followers["U1"].paths] == [0, 1, 2]


def test_marginal_valuation_leaves_the_target_with_the_nearer_vehicle() -> None:
    world, a1, a2 = two_vehicles("marginal")
    world.run(900.0, until="measured_key_target")
    assert "measured_key_target" in world.kinds("U1", "D1")
    assert "won" not in world.kinds("U2", "D1")
    assert a2.auction.holder("D1") == "U1"


def test_an_able_neighbour_takes_a_target_the_finder_cannot_measure() -> None:
    v1, p1 = east_vehicle("U1", sensors=frozenset({"lidar"}))
    v2, p2 = east_vehicle("U2", start=(900.0, 1000.0, 100.0), areas=[strip("B1", 1600.0, 2000.0, 1000.0)])
    a1, a2 = Agent(v1, p1), Agent(v2, p2)
    world = World([a1, a2], key_targets=[D1], wire=True)
    world.run(900.0, until="measured_key_target")
    assert "found_key_target" in world.kinds("U1", "D1") and "inserted" not in world.kinds("U1", "D1")
    assert "measured_key_target" in world.kinds("U2", "D1")
    assert a1.stats.malformed.total() == 0 and a1.decoder.accepted > 0


# ---- robustness -------------------------------------------------------------------------------------
def test_malformed_inbox_is_counted_and_dropped() -> None:
    v, plan = east_vehicle()
    agent = Agent(v, plan)
    own = OwnState(0.0, v.start_m, 0.0, 0.0, SPEED)
    bad_info = TaskInfo("D9", (math.nan, 0.0, 0.0), frozenset({"rgb"}), 80.0, 60.0, "U7", 0.0)
    zero_radius = TaskInfo("D8", (100.0, 0.0, 0.0), frozenset({"rgb"}), 0.0, 60.0, "U7", 0.0)
    slashed = TaskInfo("D/7", (100.0, 0.0, 0.0), frozenset({"rgb"}), 80.0, 60.0, "U7", 0.0)
    inbox: list[object] = [
        b"not json", "{}", b'{"type":"vehicle_state","version":99}', object(), 42,
        TaskAnnouncement("U7", 1, 0.0, bad_info),
        MarketState("U7", 2, 0.0, (), (), (zero_radius,)),
        TaskAnnouncement("U7", 3, 0.0, slashed),
        ObstacleReport("U7", 4, 0.0, "O1", (0.0, 0.0, 0.0), -5.0, None, 0.0),
        VehicleState("U7", 5, 0.0, 0.0, (math.inf, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0),
        VehicleState("U7", 7, 0.0, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, safety_radius_m=-30.0),
        PlanSummary("U7", 8, 0.0, 1, (), (PlanLeg((0.0, 0.0, 100.0), 10.0, "navigation", None),
                                          PlanLeg((50.0, 0.0, 100.0), 5.0, "navigation", None)), 0.0, 0.0),
        PlanSummary("U7", 9, 0.0, 1, (), (PlanLeg((math.nan, 0.0, 100.0), 10.0, "navigation", None),),
                    0.0, 0.0),
    ]
    good = TaskInfo("D3", (900.0, 300.0, 0.0), frozenset({"rgb"}), 80.0, 30.0, "U7", 0.0)
    inbox.append(encode(TaskAnnouncement("U7", 6, 0.0, good)))
    commands, _ = agent.step(0.0, Observations(own), inbox)  # type: ignore[arg-type]
    assert agent.stats.malformed.total() == len(inbox) - 1
    assert agent.auction.task("D3") == good  # the good announcement got through
    assert all(agent.auction.task(t) is None for t in ("D9", "D8", "D/7"))
    assert "U7" not in agent.neighbours and not agent.known_obstacles and "U7" not in agent.neighbour_plans
    assert isinstance(commands[0], FollowPath)
    # and it keeps working
    agent.step(1.0, Observations(OwnState(1.0, (18.0, 0.0, 100.0), 0.0, 0.0, SPEED)), [])
    assert agent.progress.along_m == pytest.approx(18.0, abs=0.5)


def test_progress_follows_the_vehicle_and_never_runs_backwards() -> None:
    v, plan = east_vehicle()
    agent = Agent(v, plan)
    for t, x in [(0.0, 0.0), (1.0, 18.0), (2.0, 36.0), (3.0, 30.0), (4.0, 54.0)]:
        agent.step(t, Observations(OwnState(t, (x, 3.0, 100.0), 0.0, 0.0, SPEED)), [])
        if t == 2.0:
            assert agent.progress.along_m == pytest.approx(36.0, abs=1e-6)
    assert agent.progress.along_m == pytest.approx(54.0, abs=1e-6)
    assert agent.flown_s == 4.0


def _detour_plan() -> tuple[Vehicle, VehiclePlan]:
    """A1 east along y = 0, then A2 600 m north of its end, then A3 east along y = 0 again: a vehicle
    flying straight on from A1 to A3 leaves out the loop to A2 (as an autopilot does that takes up a
    corrected path further along)."""
    v = make_vehicle("U1", (0.0, 0.0, 100.0))
    a2 = Strip((Line("mapping", "A2", (1000.0, 600.0, 100.0), (1000.0, 640.0, 100.0), math.pi / 2,
                     math.pi / 2),))
    return v, build_vehicle_plan(v, [strip("A1", 200.0, 1000.0, 0.0), a2, strip("A3", 1300.0, 2600.0, 0.0)])


def _fly_straight(agent: Agent, x0: float, x1: float, t0: float = 0.0, heading: float = 0.0) -> float:
    t = t0
    for x in np.arange(x0, x1, SPEED * (1.0 if x1 > x0 else -1.0)):
        agent.step(t, Observations(OwnState(t, (float(x), 0.0, 100.0), heading, 0.0, SPEED)), [])
        t += 1.0
    return t


def test_progress_is_found_again_further_along_when_the_vehicle_left_out_part_of_its_plan() -> None:
    v, plan = _detour_plan()
    a3 = [i for i, ln in enumerate(plan.lines) if ln.task == "A3"]
    agent = Agent(v, plan, params=AgentParams(correction=False))
    _fly_straight(agent, 0.0, 2000.0)
    events = agent.pop_events()
    relocated = [e for e in events if e.kind == "relocated"]
    assert len(relocated) == 1 and relocated[0].data["line"] in a3, relocated
    assert agent.stats.relocations == 1
    # from there on it follows the vehicle along A3
    here = agent.plan.position_at(agent.progress)
    last_x = float(np.arange(0.0, 2000.0, SPEED)[-1])
    assert agent.progress.line_index in a3 and abs(here.x_m - last_x) < 1.0 and abs(here.y_m) < 1.0


def test_progress_is_not_moved_onto_a_leg_the_vehicle_crosses() -> None:
    v, plan = _detour_plan()
    agent = Agent(v, plan, params=AgentParams(correction=False))
    t = _fly_straight(agent, 0.0, 1000.0)
    before = agent.progress
    # the vehicle is seen crossing A3's line (and the leg home along it) northwards: neither is being flown
    for y in np.arange(-400.0, 400.0, SPEED):
        agent.step(t, Observations(OwnState(t, (1800.0, float(y), 100.0), math.pi / 2, 0.0, SPEED)), [])
        t += 1.0
    assert "relocated" not in [e.kind for e in agent.pop_events()]
    assert agent.plan.distance_m(agent.progress) - agent.plan.distance_m(before) < 300.0


def test_a_vehicle_seen_beside_its_way_home_on_its_way_out_is_not_taken_to_be_going_home() -> None:
    # the way home runs back beside the way out: a vehicle off its line for a few seconds (a wide turn, a
    # slow upload) near the way home has not flown the kilometres between; relocating it there would skip
    # its area and end its mission half an hour early
    v, plan = east_vehicle()
    # lost once 100 m off its line (the way home here runs 2 turn radii beside the way out)
    agent = Agent(v, plan, params=AgentParams(correction=False, lost_offset_m=100.0))
    t = 0.0
    for x in np.arange(0.0, 400.0, SPEED):  # on its way out
        agent.step(t, Observations(OwnState(t, (float(x), 0.0, 100.0), 0.0, 0.0, SPEED)), [])
        t += 1.0
    home = agent.plan.lines[-1].points()
    seg = np.linalg.norm(np.diff(home, axis=0), axis=1)
    s_m = np.concatenate([[0.0], np.cumsum(seg)])
    at = np.linspace(0.0, s_m[-1], 400)
    pts = np.stack([np.interp(at, s_m, home[:, i]) for i in range(3)], axis=1)
    near = pts[int(np.argmin(np.hypot(pts[:, 0] - 1000.0, pts[:, 1])))]  # on the way home, 1 km out
    for k in range(10):  # seen on the way home, flying it, for 10 s
        agent.step(t, Observations(OwnState(t, (float(near[0]) - SPEED * k, float(near[1]), 100.0), math.pi,
                                            0.0, SPEED)), [])
        t += 1.0
    assert "relocated" not in [e.kind for e in agent.pop_events()]
    assert agent.progress.line_index == 0 and not agent.finished


def test_progress_is_not_found_again_past_an_orbit_the_vehicle_skipped() -> None:
    # D1 is won and put into the plan on the way home; at the orbit the autopilot flies straight home
    # instead (the new path was still being uploaded): the orbit must stay unmeasured (the link sends
    # the vehicle back to it), and once the vehicle flies it, it is followed round it and measured
    v, plan = east_vehicle()
    agent = Agent(v, plan, params=AgentParams(correction=False))
    world = World([agent], key_targets=[D1])
    world.run(900.0, until="locked")
    (k,) = agent.plan.task_lines("D1")
    orbit, home_leg = agent.plan.lines[k], agent.plan.lines[k + 1]
    t = world.t + 1.0

    def fly(points: np.ndarray, t: float) -> float:
        for a, b in zip(points[:-1], points[1:], strict=True):
            h = math.atan2(float(b[1] - a[1]), float(b[0] - a[0]))
            agent.step(t, Observations(OwnState(t, (float(a[0]), float(a[1]), float(a[2])), h, 0.0, SPEED)),
                       [])
            t += 1.0
        return t

    def along(line: Line, n: int) -> np.ndarray:
        pts = line.points()
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        at = np.minimum(np.arange(n) * SPEED, s[-1])
        return np.stack([np.interp(at, s, pts[:, i]) for i in range(3)], axis=1)

    t = fly(along(home_leg, 40), t)  # 720 m towards home, the orbit left out
    kinds = [e.kind for e in agent.pop_events()]
    assert "measured_key_target" not in kinds and "D1" not in agent.completed
    assert agent.progress.line_index <= k
    t = fly(along(orbit, int(orbit.length_m / SPEED) + 2), t)  # sent back: it flies the orbit
    fly(along(home_leg, 8), t)
    assert "D1" in agent.completed


def test_an_orbit_inserted_into_the_leg_being_flown_turns_off_after_the_replan_lead() -> None:
    # K is found beside the outbound leg (the way home is far from it): the orbit goes into the leg
    # being flown. A live path takes replan_lead_s to reach the autopilot, so the turn-off is laid that
    # far ahead; the simulator's 0 turns off from where the vehicle is
    v = make_vehicle("U1", (0.0, 0.0, 100.0))
    a2 = Strip((Line("mapping", "A2", (2500.0, 1000.0, 100.0), (2000.0, 1000.0, 100.0), math.pi, math.pi),))
    plan = build_vehicle_plan(v, [strip("A1", 2000.0, 2500.0, 0.0), a2])
    k = KeyTarget("K", (1200.0, 100.0, 0.0), frozenset({"rgb"}), 100.0, 20.0)
    turn_off_ahead = {}
    for lead_s in (0.0, 20.0):
        agent = Agent(v, plan, params=AgentParams(correction=False, replan_lead_s=lead_s))
        world = World([agent], key_targets=[k])
        world.run(600.0, until="inserted")
        (ev,) = [e for e in world.events if e.kind == "inserted"]
        assert ev.data["leg"] == 0
        here_m = agent.plan.distance_m(agent.progress)
        turn_off_ahead[lead_s] = float(agent.plan.cumulative_m[1]) - here_m  # end of the stub kept
        world.run(900.0, until="measured_key_target")
        assert "K" in agent.completed
    assert turn_off_ahead[0.0] == pytest.approx(0.0, abs=1.0)
    assert turn_off_ahead[20.0] == pytest.approx(20.0 * SPEED, abs=1.0)


def test_parameters_are_checked() -> None:
    with pytest.raises(ValueError, match="valuation"):
        AgentParams(valuation="cheapest")
    with pytest.raises(ValueError, match="cycle_period_s"):
        AgentParams(cycle_period_s=0.0)
    v, plan = east_vehicle()
    other, _ = east_vehicle("U2")
    with pytest.raises(ValueError, match="plan is for"):
        Agent(other, plan)


def test_a_failed_lock_drops_the_target_from_the_plan() -> None:
    # U1 holds D1; as it reaches the orbit it learns that U2 (another radio island) already locked it
    v, plan = east_vehicle()
    agent = Agent(v, plan)
    world = World([agent], key_targets=[D1])
    world.run(600.0, until="inserted")
    assert "D1" in agent.plan.point_tasks
    (k,) = agent.plan.task_lines("D1")
    near = agent.plan.progress_at(float(agent.plan.cumulative_m[k]) - 2.0 * SPEED)
    pos = agent.plan.position_at(near)
    info = agent.auction.task("D1")
    assert info is not None
    theirs = TaskRecord("D1", "U2", 0, 1, "U2", -math.inf, "locked")
    t = world.t + 60.0
    revision = agent.revision
    commands, _ = agent.step(t, Observations(OwnState(t, pos.xyz, pos.heading_rad, 0.0, SPEED)),
                             [MarketState("U2", 9, t, (theirs,), (), (info,))])
    kinds = [e.kind for e in agent.pop_events()]
    assert kinds[:2] == ["lock_failed", "removed"]
    assert "D1" not in agent.plan.point_tasks and "D1" not in agent.completed
    assert [c.revision for c in commands if isinstance(c, FollowPath)] == [revision + 1]
    assert agent.auction.holder("D1") == "U2"


def test_a_target_lost_and_won_again_goes_back_into_the_plan() -> None:
    # D3 inserted into the leg being flown towards D8 leaves a flown stub labelled D8; after D8 is
    # removed the label must not block D8 from coming back
    v, plan = east_vehicle()
    p1 = insert_point_task(plan, v, "D8", (1500.0, 300.0, 0.0), 100.0, 30.0, 0)
    here = Progress(0, 200.0)
    p2 = insert_point_task(p1, v, "D3", (700.0, -300.0, 0.0), 100.0, 30.0, 0, here)
    p3 = remove_point_task(p2, v, "D8", here)
    assert "D8" not in p3.tasks and p3.tasks[0] == "D3"
    p4 = insert_point_task(p3, v, "D8", (1500.0, 300.0, 0.0), 100.0, 30.0, len(p3.lines) - 1, here)
    assert "D8" in p4.point_tasks


def test_a_state_with_an_absurd_velocity_on_the_wire_is_counted_and_the_agent_keeps_stepping() -> None:
    """A neighbour's velocity of -1e308 (finite, so no NaN check catches it) once made the agent's
    speed check overflow; the schema's range for speeds refuses it at decoding."""
    import msgspec

    v, plan = east_vehicle()
    agent = Agent(v, plan)
    near = VehicleState("U2", 1, 1.0, 1.0, (50.0, 0.0, 100.0), (18.0, 0.0, 0.0), 0.0, 0.0)
    frame = msgspec.msgpack.decode(encode(near))
    frame[1][6][2] = -1e308  # velocity_m_s[2]
    agent.step(1.0, Observations(OwnState(1.0, v.start_m, 0.0, 0.0, SPEED)), [msgspec.msgpack.encode(frame)])
    assert agent.stats.malformed.total() == 1 and "U2" not in agent.neighbours
    assert "velocity_m_s[2]" in (agent.decoder.last_error or "")
    agent.step(2.0, Observations(OwnState(2.0, (18.0, 0.0, 100.0), 0.0, 0.0, SPEED)), [encode(near)])
    assert "U2" in agent.neighbours
