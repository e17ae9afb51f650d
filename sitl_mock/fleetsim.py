"""The in-process fleet simulator (``comap-sim``): the same agent code, an in-memory bus, no sockets.

One :class:`FleetSim` holds the world's hidden truth (key targets, obstacles), one agent per vehicle
(``companion.agent.Agent``, built from the pre-plan's :class:`~common.plan.VehiclePlan`), the vehicles
(model (1) and the mock autopilot's guidance, see :mod:`sitl_mock.sim_flight`; they start airborne at
their start pose) and a :class:`mesh.bus.MemoryBus` that delivers a message only within
``min(R^c_sender, R^c_receiver)``. Vehicles that share a launch site depart in sequence
(:func:`common.launch.launch_schedule`; ``SimParams.launch_sequence``): until its ``wait_s`` a vehicle is
on the ground at home, out of the safety accounting, and its agent does not run (its first step, and
so its mission time, is at its departure from the start pose). A landed vehicle sent out again (its
autopilot put in ``AUTO.MISSION`` on the ground: a relaunch) from a shared site takes off only while
the site is clear (:func:`common.launch.site_clear`: every airborne vehicle of its site far enough from
its start pose; ``SimAutopilot.takeoff_gate``); until then it waits on the ground (``waiting``, its
agent paused, event ``takeoff_held``), then takes off into the mission it holds (event ``departed``
with ``wait_s`` and ``relaunch``). It
runs on a fixed time step:

1. every ``agent_period_s`` each agent runs the live service's cycle (``companion.service.agent_step``:
   ``agent.step(now, observations, inbox)``, the commands to its link); the inboxes of all agents are
   drained before any agent steps and the outboxes published after all have stepped, so no agent hears
   a message of the same cycle (the order of the vehicles does not matter);
2. each agent's :class:`~companion.memory_link.MemoryAutopilotLink` carries its commands out on the
   vehicle's autopilot (:class:`~sitl_mock.sim_autopilot.SimAutopilot`: mission upload and current line,
   flight mode, position target), which is all the flight model (:class:`~sitl_mock.sim_flight.FleetFlight`)
   flies; a vehicle's first cycle starts it as a companion does (the pre-plan uploaded and flown);
3. the fleet flies ``dt_s`` (one vectorised guidance and kinematics call);
4. each vehicle senses: key targets within ``R^p`` (3D distance), obstacles whose surface is within
   ``R^p``; what was sensed since an agent's last step is in its next observations.

It stops when every vehicle is back home (landed) and every agent is done (or all have been home for
``settle_s``), or at ``time_cap_s``; not while an agent still listens for a silent member whose last plan
ends within its reach (``listening_until_s``, docs/agent.md "Losing a member"). Everything random
derives from the seed: a run is deterministic
for a scenario, a plan, a seed and the parameters. :mod:`sitl_mock.report` turns the :class:`SimResult`
into the run report; ``experiments.runs.simulate`` pre-plans (GA) and runs.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from common.agent_io import (
    Event,
    Observations,
    SeenKeyTarget,
    SeenObstacle,
)
from common.errors import ComapError
from common.launch import launch_schedule, site_clear
from common.limits import MAX_SIM_SAMPLES
from common.messages import Msg
from common.plan import Plan, VehiclePlan
from common.types import Area, NoFlyZone, Obstacle, Scenario, Vehicle
from companion.agent import Agent, AgentParams
from companion.agent_protocol import AgentLike
from companion.fleet import Peer
from companion.memory_link import MemoryAutopilotLink
from companion.service import agent_step
from mavlink_io.clock import ManualClock
from mesh.bus import MemoryBus, MemoryEndpoint
from sitl_mock.faults import Faults
from sitl_mock.sim_autopilot import SimAutopilot
from sitl_mock.sim_flight import ACTIVITY_NAMES, L1_TURN_RADII, ON_GROUND, FleetFlight, TaskCodes

FloatArray = NDArray[np.float64]

VALUATIONS = ("global", "marginal")


DEFAULT_CAP_ENDURANCES = 2.0
"""The default time cap, in units of the fleet's longest endurance. An endurance bounds a vehicle's time in
the air, not the mission's clock: a vehicle that landed at home may be sent out again (a relaunch) long
after the start, and its flight must not be cut off by the cap."""


class SimLimitError(ComapError):
    """A run's recorded steps x vehicles over :data:`common.limits.MAX_SIM_SAMPLES` (a tiny ``dt_s``
    over a long time cap): refused before anything is allocated."""


@dataclass(frozen=True)
class SimParams:
    """Every knob of a simulated run (defaults are the ones ``comap-sim`` uses)."""

    dt_s: float = 0.5
    agent_period_s: float = 1.0
    time_cap_s: float | None = None  # None: DEFAULT_CAP_ENDURANCES x the fleet's longest endurance
    settle_s: float = 30.0  # all home this long: stop even if an agent does not say done
    comm_loss: float = 0.0
    comm_delay_s: float = 0.0
    comm_jitter_s: float = 0.0
    comm_duplicate: float = 0.0
    wire: bool = False  # send every message through the codec (common.messages)
    fleet: str = "sim"
    l1_turn_radii: float = L1_TURN_RADII  # path-following look-ahead (sitl_mock.sim_flight)
    launch_sequence: bool = True  # shared launch sites depart in sequence (common.launch); False: all at 0
    upload_s: float = 0.0  # fleet seconds a mission upload takes (companion.memory_link); 0: at once

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt_s) and self.dt_s > 0):
            raise ValueError(f"dt_s must be > 0, got {self.dt_s}")
        if not (math.isfinite(self.agent_period_s) and self.agent_period_s >= self.dt_s - 1e-12):
            raise ValueError(f"agent_period_s must be >= dt_s, got {self.agent_period_s}")
        if self.time_cap_s is not None and not self.time_cap_s > 0:
            raise ValueError(f"time_cap_s must be > 0, got {self.time_cap_s}")
        if not (math.isfinite(self.upload_s) and self.upload_s >= 0):
            raise ValueError(f"upload_s must be >= 0, got {self.upload_s}")


AgentFactory = Callable[[Vehicle, VehiclePlan, str, str], AgentLike]
"""``(vehicle, plan, valuation, fleet) -> agent``."""


def default_agent_factory() -> tuple[AgentFactory, str]:
    """The real agent (``companion.agent.Agent`` with ``AgentParams(valuation=...)``) and its name."""
    def make(vehicle: Vehicle, plan: VehiclePlan, valuation: str, fleet: str) -> AgentLike:
        agent: AgentLike = Agent(vehicle, plan, fleet=fleet, params=AgentParams(valuation=valuation))
        return agent

    return make, "agent"


# ---- geometry of the hidden truth ------------------------------------------------------------------
def clearance_matrix(pos_m: ArrayLike3, obstacles: Sequence[Obstacle]) -> FloatArray:
    """Distance from points ``(..., 3)`` to each obstacle's surface, ``(..., n_obstacles)`` (negative
    inside); the same as ``common.scenario.obstacle_clearance_m``, vectorised (every obstacle in one
    broadcast, the points in chunks of at most ``_VECTOR_MAX`` point-obstacle pairs)."""
    return _clearance_matrix(pos_m, _obstacle_arrays(obstacles))


def _clearance_matrix(pos_m: ArrayLike3, arrays: _ObstacleArrays) -> FloatArray:
    p = np.asarray(pos_m, dtype=float)
    flat = p.reshape(-1, 3)
    n_ob = len(arrays[1])
    out = np.empty((len(flat), n_ob))
    if n_ob:
        step = max(1, _VECTOR_MAX // n_ob)
        for i in range(0, len(flat), step):
            out[i:i + step] = _clearance_all(flat[i:i + step], arrays)
    return out.reshape(*p.shape[:-1], n_ob)


ArrayLike3 = Any
_VECTOR_MAX = 65536  # point-obstacle pairs in one broadcast (memory)


# centre (n, 3), radius (n,), is a sphere (n,), height (n,; 0 for spheres)
_ObstacleArrays = tuple[FloatArray, FloatArray, NDArray[np.bool_], FloatArray]


def _obstacle_arrays(obstacles: Sequence[Obstacle]) -> _ObstacleArrays:
    """The obstacles as arrays for :func:`_clearance_all` (a simulation builds them once)."""
    return (
        np.array([ob.center_m for ob in obstacles], dtype=float).reshape(-1, 3),
        np.array([ob.radius_m for ob in obstacles], dtype=float),
        np.array([ob.height_m is None for ob in obstacles], dtype=bool),
        np.array([0.0 if ob.height_m is None else ob.height_m for ob in obstacles], dtype=float),
    )


def _clearance_all(p: FloatArray, arrays: _ObstacleArrays) -> FloatArray:
    """:func:`clearance_matrix` of points ``(m, 3)``, every obstacle in one broadcast."""
    c, r, sphere, h = arrays
    d = p[..., None, :] - c
    sph = np.linalg.norm(d, axis=-1) - r
    radial = np.hypot(d[..., 0], d[..., 1]) - r
    z = p[..., None, 2]
    vertical = np.maximum(z - h, -z)
    inside = (radial <= 0) & (vertical <= 0)
    outside = np.hypot(np.maximum(radial, 0.0), np.maximum(vertical, 0.0))
    return np.where(sphere, sph, np.where(inside, np.maximum(radial, vertical), outside))


# ---- results ---------------------------------------------------------------------------------------
@dataclass(eq=False)
class FlightLog:
    """What every vehicle flew, sampled every ``dt_s``: row ``k`` is time ``t_s[k]``."""

    vehicle_ids: tuple[str, ...]
    t_s: FloatArray  # (T,)
    pos_m: FloatArray  # (T, n, 3)
    heading_rad: FloatArray  # (T, n)
    pitch_rad: FloatArray  # (T, n)
    activity: NDArray[np.int8]  # (T, n) codes of sitl_mock.sim_flight.ACTIVITY_NAMES
    task: NDArray[np.int16]  # (T, n) index into task_names, -1 none
    task_names: tuple[str, ...]

    @property
    def dt_s(self) -> float:
        return float(self.t_s[1] - self.t_s[0]) if len(self.t_s) > 1 else 0.0


@dataclass(eq=False)
class SimResult:
    """A finished run: inputs, the flight log, detections, events, bus counters, timings."""

    scenario: Scenario
    plan: Plan
    valuation: str
    seed: int
    params: SimParams
    log: FlightLog
    home_at_s: dict[str, float | None]
    first_seen: dict[str, list[tuple[float, str]]]  # key target id -> (time, vehicle) first per vehicle
    obstacle_seen: dict[str, list[tuple[float, str]]]
    events: list[dict[str, Any]]
    messages: dict[str, int]
    sim_time_s: float
    wall_time_s: float
    agent_kind: str
    time_capped: bool
    final_plans: dict[str, VehiclePlan | None] = field(default_factory=dict)
    preplan: dict[str, Any] = field(default_factory=dict)
    # shared launch sites (common.launch): {"groups": [[id, ...]], "wait_s": {id: s}}; empty: none
    launch: dict[str, Any] = field(default_factory=dict)
    departed_at_s: dict[str, float] = field(default_factory=dict)  # when each was at its start pose
    faults: dict[str, Any] = field(default_factory=dict)  # the fault schedule (sitl_mock.faults), if any


def _event_dict(e: Event) -> dict[str, Any]:
    d: dict[str, Any] = {"t": float(e.t_s), "vehicle": e.vehicle, "kind": e.kind, "id": e.id}
    for k, v in e.data.items():
        d.setdefault(k, v)
    return d


# ---- the simulator ---------------------------------------------------------------------------------
def tell_fleet(agents: Sequence[AgentLike], vehicles: Sequence[Vehicle], plan: Plan,
               areas: Sequence[Area] = (), no_fly: Sequence[NoFlyZone] = (),
               known_obstacles: Sequence[Obstacle] = ()) -> None:
    """Give each agent the fleet's airframes and pre-plan, the scenario's areas, its no-fly zones and
    its known obstacles: what every companion knows before take-off (companion.fleet, companion.rings)."""
    peers = [Peer(v, plan.vehicles.get(v.id)) for v in vehicles]
    for agent in agents:
        agent.know_fleet(peers)
        if areas:
            agent.know_areas(areas)
        if no_fly:
            agent.know_no_fly(no_fly)
        if known_obstacles:
            agent.know_obstacles(known_obstacles)


class FleetSim:
    """One run in progress; :meth:`run` to the end, or :meth:`step` one ``dt``."""

    def __init__(
        self, scenario: Scenario, plan: Plan, *, valuation: str = "global", seed: int | None = None,
        params: SimParams | None = None, agent_factory: AgentFactory | None = None,
        agent_kind: str | None = None, faults: Faults | None = None,
    ) -> None:
        if valuation not in VALUATIONS:
            raise ValueError(f"valuation must be one of {list(VALUATIONS)}, got {valuation!r}")
        missing = [v.id for v in scenario.vehicles if v.id not in plan.vehicles]
        if missing:
            raise ValueError(f"the plan has no lines for vehicles {missing}")
        self.scenario = scenario
        self.plan = plan
        self.valuation = valuation
        self.seed = int(scenario.seed if seed is None else seed)
        self.params = params or SimParams()
        p = self.params
        if agent_factory is None:
            agent_factory, kind = default_agent_factory()
            agent_kind = agent_kind or kind
        self.agent_kind = agent_kind or "custom"
        self.vehicles = list(scenario.vehicles)
        self.ids = tuple(v.id for v in self.vehicles)
        n = len(self.vehicles)
        self.codes = TaskCodes()
        schedule = launch_schedule(scenario)
        self.launch: dict[str, Any] = {}
        self.wait_s = [0.0] * n
        if p.launch_sequence and schedule.shared:
            self.wait_s = [schedule.wait_s(v.id) for v in self.vehicles]
            self.launch = {"groups": [list(g) for g in schedule.groups],
                           "wait_s": {v.id: schedule.wait_s(v.id) for v in self.vehicles}}
        self.launch_params = scenario.launch
        self._site_shared = p.launch_sequence and schedule.shared
        self._retakeoff: dict[int, float] = {}  # vehicles whose take-off waits on the ground: since
        self.departed_at_s: dict[str, float] = {
            v.id: 0.0 for v, w in zip(self.vehicles, self.wait_s, strict=True) if w <= 0.0}
        self.flight = FleetFlight(
            self.vehicles, frozenset(a.id for a in scenario.areas), self.codes, dt_s=p.dt_s,
            l1_turn_radii=p.l1_turn_radii, waiting=[w > 0.0 for w in self.wait_s],
        )
        # every agent flies through its own in-memory autopilot link (companion.memory_link), as on an
        # airframe through MAVLink: the flight model flies only what reached its autopilot
        self.clock = ManualClock(0.0)
        self.autopilots = [SimAutopilot(self.flight, i) for i in range(n)]
        if self._site_shared:  # a landed vehicle takes off again only while its site is clear
            for ap in self.autopilots:
                ap.takeoff_gate = self._site_clear
        self.links = [MemoryAutopilotLink(v, ap, self.clock, upload_s=p.upload_s)
                      for v, ap in zip(self.vehicles, self.autopilots, strict=True)]
        self._started = [False] * n
        self.step_stats: Counter[str] = Counter()  # agent_step's counters (steps, operator overrides)
        self.agents = [agent_factory(v, plan.vehicles[v.id], valuation, p.fleet) for v in self.vehicles]
        tell_fleet(self.agents, self.vehicles, plan, scenario.areas, scenario.no_fly,
                   scenario.known_obstacles)
        self.bus = MemoryBus(
            loss=p.comm_loss, delay_s=p.comm_delay_s, jitter_s=p.comm_jitter_s, duplicate=p.comm_duplicate,
            rng=np.random.default_rng([self.seed, 0xB05]), wire=p.wire,
        )
        self.endpoints: list[MemoryEndpoint] = [
            self.bus.endpoint(v.id, v.comm_range_m) for v in self.vehicles
        ]
        self.cap_s = p.time_cap_s if p.time_cap_s is not None else (
            DEFAULT_CAP_ENDURANCES * max(v.endurance_s for v in self.vehicles))
        self._agent_every = max(1, round(p.agent_period_s / p.dt_s))
        cap_steps = math.ceil(self.cap_s / p.dt_s) + 2
        if cap_steps * max(1, n) > MAX_SIM_SAMPLES:
            raise SimLimitError(
                f"--dt / --time-cap: the run would record {cap_steps} steps of {n} vehicles (time cap "
                f"{self.cap_s:g} s / dt {p.dt_s:g} s), more than the limit of {MAX_SIM_SAMPLES} samples: "
                "use a larger --dt or a shorter --time-cap")
        self._t = np.zeros(cap_steps)
        self._pos = np.zeros((cap_steps, n, 3))
        self._hd = np.zeros((cap_steps, n))
        self._pitch = np.zeros((cap_steps, n))
        self._act = np.zeros((cap_steps, n), dtype=np.int8)
        self._task = np.zeros((cap_steps, n), dtype=np.int16)
        self.k = 0
        self.t_s = 0.0
        # the hidden truth, as arrays for vectorised sensing
        self.targets = list(scenario.key_targets)
        self.obstacles = list(scenario.obstacles)
        self._kt_pos = np.array([kt.position_m for kt in self.targets], dtype=float).reshape(-1, 3)
        self._ob_arrays = _obstacle_arrays(self.obstacles)
        # what a sensor reports of each (immutable: one object each, handed out at every sighting)
        self._kt_seen = [SeenKeyTarget(kt.id, kt.position_m, kt.sensors, kt.survey_radius_m, kt.survey_time_s)
                         for kt in self.targets]
        self._ob_seen = [SeenObstacle(ob.id, ob.center_m, ob.radius_m, ob.height_m) for ob in self.obstacles]
        self._rp = np.array([v.sensing_range_m for v in self.vehicles], dtype=float)
        self._seen_kt: list[dict[str, SeenKeyTarget]] = [{} for _ in range(n)]
        self._seen_ob: list[dict[str, SeenObstacle]] = [{} for _ in range(n)]
        self.first_seen: dict[str, list[tuple[float, str]]] = {kt.id: [] for kt in self.targets}
        self.obstacle_seen: dict[str, list[tuple[float, str]]] = {ob.id: [] for ob in self.obstacles}
        self._sensed_kt = np.zeros((n, len(self.targets)), dtype=bool)
        self._sensed_ob = np.zeros((n, len(self.obstacles)), dtype=bool)
        self.events: list[dict[str, Any]] = []
        # the fault schedule (sitl_mock.faults), applied at the agent steps
        self.faults = faults or Faults()
        self.faults.check(self.ids)
        self._dead = [False] * n  # lost for good (--fail)
        self._down: dict[int, tuple[float, dict[str, Any]]] = {}  # restarting: until when, its journal
        self._fault_queue = sorted(
            [(f.at_s, 0, self.ids.index(f.vehicle), 0.0) for f in self.faults.fails]
            + [(r.at_s, 1, self.ids.index(r.vehicle), r.after_s) for r in self.faults.restarts])
        self._cut_now: object = None
        self._all_home_since: float | None = None
        self._listened_s = -math.inf  # the last step an agent was listening for a silent member
        self.finished = False
        self.time_capped = False
        self._record()
        self._sense()

    # ---- one step ----------------------------------------------------------------------------------
    def _sim_event(self, t: float, vehicle: str, kind: str, id_: str, **data: Any) -> None:
        self.events.append({"t": t, "vehicle": vehicle, "kind": kind, "id": id_, "source": "sim", **data})

    def _record(self) -> None:
        k, st = self.k, self.flight.state
        self._t[k] = self.t_s
        self._pos[k] = st[:, :3]
        self._hd[k] = st[:, 3]
        self._pitch[k] = st[:, 4]
        self._act[k] = self.flight.activity
        self._task[k] = self.flight.task_code

    def _sense(self) -> None:
        pos = self.flight.positions
        airborne = ~np.isin(self.flight.activity, ON_GROUND)
        t = self.t_s
        if self.targets:
            d = np.linalg.norm(pos[:, None, :] - self._kt_pos[None, :, :], axis=-1)
            seen = (d <= self._rp[:, None]) & airborne[:, None]
            for i, j in zip(*np.nonzero(seen), strict=True):
                kt = self.targets[j]
                self._seen_kt[i][kt.id] = self._kt_seen[j]
                if not self._sensed_kt[i, j]:
                    self._sensed_kt[i, j] = True
                    self.first_seen[kt.id].append((t, self.ids[i]))
                    self._sim_event(t, self.ids[i], "sensed_key_target", kt.id)
        if self.obstacles:
            c = _clearance_matrix(pos, self._ob_arrays)
            seen = (c <= self._rp[:, None]) & airborne[:, None]
            for i, j in zip(*np.nonzero(seen), strict=True):
                ob = self.obstacles[j]
                self._seen_ob[i][ob.id] = self._ob_seen[j]
                if not self._sensed_ob[i, j]:
                    self._sensed_ob[i, j] = True
                    self.obstacle_seen[ob.id].append((t, self.ids[i]))
                    self._sim_event(t, self.ids[i], "sensed_obstacle", ob.id)

    def _observations(self, i: int) -> Observations:
        own = self.links[i].own_state(self.t_s)
        assert own is not None  # an in-process autopilot always knows where its vehicle is
        obs = Observations(own, tuple(self._seen_kt[i].values()), tuple(self._seen_ob[i].values()))
        self._seen_kt[i] = {}
        self._seen_ob[i] = {}
        return obs

    def _apply_faults(self) -> None:
        """The fault schedule's events due by now (sitl_mock.faults): a vehicle lost, a companion
        stopped (its journal kept) or started again from its journal, the mesh cut or joined."""
        t = self.t_s
        while self._fault_queue and self._fault_queue[0][0] <= t + 1e-9:
            _, kind, i, after = self._fault_queue.pop(0)
            vid = self.ids[i]
            if kind == 0:
                self._dead[i] = True
                self._down.pop(i, None)
                self.flight.lose(i, t)
                self._sim_event(t, vid, "vehicle_failed", vid)
            else:
                journal_of = getattr(self.agents[i], "journal", None)
                if not callable(journal_of):
                    raise ValueError(f"--restart: the {self.agent_kind} agent keeps no state journal")
                self._down[i] = (t + after, journal_of(t))
                self._sim_event(t, vid, "companion_stopped", vid, restart_in_s=after)
        for i, (until, journal) in list(self._down.items()):
            if t + 1e-9 >= until:
                del self._down[i]
                old = self.agents[i]
                self.agents[i] = type(old).from_journal(  # type: ignore[attr-defined]
                    self.vehicles[i], self.plan.vehicles[self.ids[i]], journal, fleet=self.params.fleet,
                    params=getattr(old, "params", None))
                tell_fleet([self.agents[i]], self.vehicles, self.plan, self.scenario.areas,
                           self.scenario.no_fly, self.scenario.known_obstacles)
                self._sim_event(t, self.ids[i], "companion_restarted", self.ids[i])
        cut = self.faults.cut(t)
        if cut is not self._cut_now:
            self._cut_now = cut
            self.bus.cut = None if cut is None else cut.cuts
            if cut is None:
                self._sim_event(t, "", "partition_end", "")
            else:
                self._sim_event(t, "", "partition", "", groups=[sorted(g) for g in cut.groups])

    def _silent(self, i: int) -> bool:
        """Vehicle ``i``'s companion does not run now (lost, or down for a restart)."""
        return self._dead[i] or i in self._down

    def _step_agents(self) -> None:
        t = self.t_s
        if self.faults:
            self._apply_faults()
        self.bus.advance(t)
        self.bus.set_positions({vid: self.flight.positions[i] for i, vid in enumerate(self.ids)})
        # a vehicle waiting for its launch slot keeps what reaches it for its agent's first step
        inboxes = [[] if self.flight.is_waiting(i) else ep.drain() for i, ep in enumerate(self.endpoints)]
        outboxes: list[list[Msg]] = []
        for i, agent in enumerate(self.agents):
            if self.flight.is_waiting(i) or self._silent(i):
                outboxes.append([])
                continue
            link = self.links[i]
            if not self._started[i]:  # its companion's start-up: the pre-plan uploaded and flown
                self._started[i] = True
                link.start(self.plan.vehicles[self.ids[i]].lines)
                self._command_events(i, t)
            outbox = agent_step(agent, link, t, self._observations(i), inboxes[i], self.step_stats)
            link.poll()
            self._command_events(i, t)
            self._note_held_takeoff(i, t)
            outboxes.append(list(outbox))
            self.events.extend(_event_dict(e) for e in agent.pop_events())
        for i, outbox in enumerate(outboxes):
            for key, msg in self.agents[i].keyed(outbox):
                self.endpoints[i].publish(key, msg)

    def _note_held_takeoff(self, i: int, t: float) -> None:
        """Vehicle ``i``'s autopilot held a take-off on the ground (its site busy): note since when."""
        if self.autopilots[i].takeoff_held and i not in self._retakeoff:
            self._retakeoff[i] = t
            self._sim_event(t, self.ids[i], "takeoff_held", "")

    def _site_clear(self, i: int) -> bool:
        airborne = [(v, self.flight.positions[j]) for j, v in enumerate(self.vehicles)
                    if j != i and self.flight.is_airborne(j)]
        return site_clear(self.vehicles[i], airborne, self.launch_params)

    def _command_events(self, i: int, t: float) -> None:
        """A ``command`` event for each command that reached vehicle ``i``'s autopilot."""
        for name, revision in self.links[i].pop_applied():
            extra = {} if revision is None else {"revision": revision}
            self._sim_event(t, self.ids[i], "command", name, **extra)

    def _all_done(self) -> bool:
        home = all(self.flight.is_home(i) for i in range(len(self.vehicles)))
        if not home:
            self._all_home_since = None
            return False
        if self._all_home_since is None:
            self._all_home_since = self.t_s
        # an agent still listening for a silent member whose last plan ends within its reach (it may
        # yet find it lost and take over what it left) keeps the run going
        listening = max((float(getattr(a, "listening_until_s", -math.inf)) for i, a in enumerate(self.agents)
                         if not self._dead[i]), default=-math.inf)
        if self.t_s < listening:
            self._listened_s = self.t_s
            return False
        if all(bool(a.done) or self._dead[i] for i, a in enumerate(self.agents)) and not self._down:
            return True
        return self.t_s - max(self._all_home_since, self._listened_s) >= self.params.settle_s

    def step(self) -> bool:
        """One ``dt``: agents (on their period), flight, sensing. Returns False once the run is over."""
        if self.finished:
            return False
        self.clock.set(self.t_s)
        if self.k % self._agent_every == 0:
            self._step_agents()
        else:
            for i, link in enumerate(self.links):
                if link.busy:  # an upload under way (SimParams.upload_s)
                    link.poll()
                    self._command_events(i, self.t_s)
                    self._note_held_takeoff(i, self.t_s)
        if self._all_done():
            self.finished = True
            return False
        if self.t_s >= self.cap_s - 1e-9:
            self.finished = True
            self.time_capped = True
            self._sim_event(self.t_s, "", "time_cap", "")
            return False
        dt = self.params.dt_s
        happenings = self.flight.step(dt, self.t_s + dt)
        self.k += 1
        self.t_s = self.k * dt
        for i, what in happenings:
            if what == "home":
                self._sim_event(self.t_s, self.ids[i], "back_home", "")
        for i, since in list(self._retakeoff.items()):
            if self._site_clear(i):
                del self._retakeoff[i]
                self.autopilots[i].release_takeoff()
                self._sim_event(self.t_s, self.ids[i], "departed", "", wait_s=self.t_s - since, relaunch=True)
        for i, wait in enumerate(self.wait_s):
            if self.flight.is_waiting(i) and i not in self._retakeoff and self.t_s >= wait - 1e-9:
                self.flight.depart(i)
                self.departed_at_s[self.ids[i]] = self.t_s
                self.autopilots[i].departed_at_s = self.t_s
                self._sim_event(self.t_s, self.ids[i], "departed", "", wait_s=wait)
        self._record()
        self._sense()
        return True

    def run(self) -> SimResult:
        t0 = time.perf_counter()
        while self.step():
            pass
        return self.result(wall_time_s=time.perf_counter() - t0)

    def result(self, wall_time_s: float = 0.0) -> SimResult:
        k = self.k + 1
        log = FlightLog(
            vehicle_ids=self.ids, t_s=self._t[:k].copy(), pos_m=self._pos[:k].copy(),
            heading_rad=self._hd[:k].copy(), pitch_rad=self._pitch[:k].copy(), activity=self._act[:k].copy(),
            task=self._task[:k].copy(), task_names=tuple(self.codes.names),
        )
        final_plans: dict[str, VehiclePlan | None] = {}
        for vid, a in zip(self.ids, self.agents, strict=True):
            final_plans[vid] = a.plan
        events = sorted(self.events, key=lambda e: float(e["t"]))
        return SimResult(
            scenario=self.scenario, plan=self.plan, valuation=self.valuation, seed=self.seed,
            params=self.params,
            log=log, home_at_s={vid: self.flight.home_at_s[i] for i, vid in enumerate(self.ids)},
            first_seen=self.first_seen, obstacle_seen=self.obstacle_seen, events=events,
            messages=self.bus.stats.as_dict(), sim_time_s=self.t_s, wall_time_s=wall_time_s,
            agent_kind=self.agent_kind, time_capped=self.time_capped, final_plans=final_plans,
            launch=self.launch, departed_at_s=dict(self.departed_at_s),
            faults=self.faults.as_dict() if self.faults else {},
        )


__all__ = [
    "ACTIVITY_NAMES", "VALUATIONS", "AgentFactory", "AgentLike", "FleetSim", "FlightLog", "SimParams",
    "SimResult", "clearance_matrix", "default_agent_factory",
]
