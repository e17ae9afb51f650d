"""The companion's brain (STYLE.md 3): a pure step from observations and mesh messages to commands.

::

    agent = Agent(vehicle, plan, fleet="sim", params=AgentParams(valuation="global"))
    commands, outbox = agent.step(now, observations, inbox)   # every control cycle
    agent.pop_events()                                         # for the run report

One step (docs/agent.md):

1. **Progress**: :func:`common.plan.locate` of the observed position, searched near the last progress
   (so an orbit or a leg crossing an area cannot make the vehicle jump); never moves backwards.
2. **Inbox**: every message is checked (bytes are decoded; values that a radio or a faulty peer could
   bring, e.g. NaN positions or a zero orbit radius, are refused) and counted and dropped if bad;
   market messages go to the :class:`~companion.auction.Auction`, states / plans / obstacles of
   neighbours are recorded, ground-station commands obeyed (hold, resume, return).
3. **Sensing**: a key target seen for the first time becomes a task (``Auction.on_discover``); an
   obstacle seen for the first time is recorded and announced (``ObstacleReport``).
4. **Execution**: a point task is locked (``Auction.lock``) ``lock_lead_s`` before its orbit; if the
   lock fails the task is dropped from the plan; the orbit starting is ``started_close_in``, its end
   ``measured_key_target`` (``Auction.complete``). A point task whose orbit is no longer in the plan
   (``plan_error``), or that the watchdog finds overdue, is released to the market (docs/agent.md
   "Task ledger and invariants").
5. **Market**: every ``cycle_period_s`` the auction ticks (re-bids through :meth:`Agent.valuation`,
   claims, grants, gossip); its output is published. Won/Lost events are logged and the plan is
   reconciled with what the vehicle holds: a held task with a finite valuation is inserted at its
   valuation leg (``insert_point_task``), a task no longer held is removed (``remove_point_task``).
6. **Commands**: ``FollowPath`` (revision 0 at the first step, then the remaining lines from the
   current position at every plan change), ``ReturnHome`` once at the end of the plan (``done``),
   plus what :meth:`Agent.correct_trajectory` returns: an area re-laid round the known obstacles on
   the way to it (:mod:`companion.relayout`), then the joint trajectory correction (Alg. 2,
   :mod:`companion.correction`, against ``known_obstacles`` and ``neighbour_plans``), whose detours
   that leave an area's lines unmapped start ring surveys (:mod:`companion.rings`).
7. **Publishing**: ``VehicleState`` every ``state_period_s``; ``PlanSummary`` (time-stamped points of
   the remaining plan) on every change and every ``plan_period_s``.

This module holds the state, the step and the wiring; each mechanism is a module of functions of the
agent, bound as its methods (``_release = ledger.release``), so a call reads ``self._release(...)``
wherever the code lives: :mod:`~companion.agent_params` (the knobs), :mod:`~companion.faults`
(message checks), :mod:`~companion.bids` (valuation and bids), :mod:`~companion.trajectory` (the
correction as the agent applies it), :mod:`~companion.dispatch` (inbox and ground station),
:mod:`~companion.relaunch`, :mod:`~companion.ledger` (task ledger), :mod:`~companion.courier` (radio
islands), :mod:`~companion.safe_orbits`, :mod:`~companion.state_journal`, :mod:`~companion.members`
(losing a member), :mod:`~companion.takeover` (areas taken over), :mod:`~companion.publishing`.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from common import keys
from common.agent_io import Command, Event, FollowPath, Observations, OwnState, ReturnHome, SeenObstacle
from common.errors import PlanError
from common.keepout import KeepOut, ZoneSet, keep_out_of
from common.lines import Line
from common.messages import Decoder, Msg, ObstacleReport, PlanSummary, TaskInfo, VehicleState
from common.orbits import SafeOrbit
from common.plan import (
    Progress,
    VehiclePlan,
    find_ahead,
    insert_point_task,
    locate_offset,
    remove_point_task,
    route_round,
)
from common.safety import ObstacleSet
from common.types import Area, NoFlyZone, Obstacle, Vec3, Vehicle
from common.valuation import InsertionExtra, Remaining, remaining_plan
from companion import (
    bids,
    courier,
    dispatch,
    ledger,
    members,
    publishing,
    relaunch,
    relay,
    safe_orbits,
    state_journal,
    takeover,
    trajectory,
)
from companion.agent_params import LOCATE_BEHIND_M, AgentParams
from companion.auction import Auction, Lost, Won
from companion.correction import Corrector
from companion.courier import Away, Courier
from companion.dispatch import RECALL_MODES
from companion.faults import chunk, finite, num, task_info_fault
from companion.fleet import Peer, Sweep
from companion.ledger import Watch, areas_ahead, ledger_reason
from companion.members import LOST_REACH_FRAC
from companion.rings import own_view
from companion.trajectory import ORBIT_DONE_FRAC

# what other modules import from here (the mechanisms' own modules hold the rest)
__all__ = ["LOST_REACH_FRAC", "ORBIT_DONE_FRAC", "RECALL_MODES", "Agent", "AgentParams", "AgentStats",
           "ledger_reason", "task_info_fault"]

RELOCATE_HEADING_DEG = 60.0
"""A vehicle off its plan is found again only at a point whose course is within this of its heading (a
leg crossing the path, or flown the other way, is not where it is): ``_track``."""


@dataclass
class AgentStats:
    """Counters for a status line and the run report."""

    steps: int = 0
    messages_in: int = 0
    malformed: Counter[str] = field(default_factory=Counter)
    last_malformed: str | None = None
    ignored: int = 0
    valuations: int = 0
    valuation_errors: int = 0
    insertions: int = 0
    removals: int = 0
    plan_errors: int = 0
    relocations: int = 0  # progress found again after the vehicle was lost off its plan (see _track)
    paused_dropped: int = 0  # commands not sent while the operator was in command


class Agent:
    """One vehicle's online planner: follows its plan, trades key targets, inserts what it wins."""

    def __init__(self, vehicle: Vehicle, plan: VehiclePlan, *, fleet: str = "sim",
                 params: AgentParams | None = None) -> None:
        keys.check_chunk(fleet, "fleet")
        keys.check_chunk(vehicle.id, "vehicle id")
        if plan.vehicle_id != vehicle.id:
            raise ValueError(f"plan is for {plan.vehicle_id!r}, vehicle is {vehicle.id!r}")
        self.vehicle = vehicle
        self.fleet = fleet
        self.params = params or AgentParams()
        self._vparams = self.params.valuation_params()
        self.plan = plan
        self.preplan = plan  # as given: the common knowledge of companion.fleet
        self._progress = Progress(0, 0.0)
        self._finished = False  # the plan is flown (returning or landed); see ``done``
        self._recalled = False  # a ground-station return: never sent out again
        self._landing = False  # told to land where it is (no flight home to broadcast)
        self._away: Away | None = None  # finished and airborne: the path it flies (see _correct_away)
        self._held_for: str | None = None  # a relaunch waits on the ground for this neighbour to pass
        self.revision = 0
        self.auction = Auction(vehicle.id, self._bid, self.params.auction, seq_source=self._next_seq)
        self.stats = AgentStats()
        self.known_obstacles: dict[str, SeenObstacle] = {}
        self.no_fly_zones: tuple[NoFlyZone, ...] = ()  # the scenario's (know_no_fly)
        self.no_fly_keep_out: KeepOut | None = None  # ... grown by this vehicle's R^s + the margin
        self._no_fly_by_rs: dict[float, KeepOut | None] = {}
        self.known_hazards: tuple[Obstacle, ...] = ()  # the scenario's known obstacles (know_obstacles)
        self._home_keep_out: tuple[tuple[str, ...], KeepOut | None] | None = None  # (found ids, keep-out)
        self._home_refused: tuple[KeepOut, float] | None = None  # (keep-out, when) a home path was refused
        self.obstacle_sources: dict[str, str] = {}
        self.neighbours: dict[str, VehicleState] = {}
        self.neighbour_plans: dict[str, PlanSummary] = {}
        self.holding = False  # a ground-station hold is in force
        self.paused: str | None = None  # the operator's flight mode while the operator is in command
        self._released_on_pause = False
        self._relaunch_released = False
        # the ground station's approval of a relaunch (AgentParams.relaunch_needs_approval)
        self._approved = False  # a gcs ``relaunch`` arrived since the last relaunch
        self._awaiting: dict[str, float] = {}  # held task a relaunch would fly -> since when it waits
        self._awaiting_said = False  # relaunch_awaiting_approval logged for this wait
        self._seq = 0
        self._events: list[Event] = []
        self._decoder = Decoder()
        self._t0: float | None = None
        # flight time is what drains the endurance: the time since the first step less the time landed
        # after a flight (a finished vehicle waiting at home to be sent out again)
        self._ground_s = 0.0
        self._flew = False  # airborne at some step
        self._prev_step_s: float | None = None
        self._now = 0.0
        self._last_now: float | None = None
        self._fix_t: float | None = None  # when the vehicle was last within lost_offset_m of its progress
        self._last_tick_s = -math.inf
        self._last_state_s = -math.inf
        self._last_plan_s = -math.inf
        self._urgent = False
        self._plan_changed = False
        self._seen_targets: set[str] = set()
        self._locked: set[str] = set()
        self._started: set[str] = set()
        self._reflies: Counter[str] = Counter()  # task -> orbits of it skipped and inserted again
        self._line_reflies: Counter[str] = Counter()  # area -> times a correction passed over its lines
        self._disturbed: set[str] = set()  # point tasks whose orbit a plan replacement may have cut
        self._completed: set[str] = set()
        self._skip: set[str] = set()  # in the plan but neither flyable nor removable (left alone)
        # insertion E of tasks not held (valuation): task -> (plan, first line costed, legs, E, best leg
        # per line, task) for the legs ahead; task -> (plan, line, when, E, task) for the leg being flown
        self._leg_costs: dict[str, tuple[VehiclePlan, int, np.ndarray, np.ndarray,
                                         dict[int, tuple[float, int | None]], TaskInfo]] = {}
        self._leg_now: dict[str, tuple[VehiclePlan, int, float, float, TaskInfo]] = {}
        # a finished vehicle's standby plan ((pose or None at home, speed), plan) and, per task, the
        # insertion E into it: task -> (standby plan, task, its flight time, (E, leg, why))
        self._standby_memo: tuple[tuple[tuple[float, ...] | None, float], VehiclePlan] | None = None
        self._standby_costs: dict[str, tuple[VehiclePlan, TaskInfo, float, InsertionExtra]] = {}
        self._order: dict[str, int] = {}  # insertion order of point tasks (sequential valuation)
        self._rem_key: tuple[int, Progress] | None = None
        self._rem: Remaining | None = None
        # task -> (the plan, index of its orbit's first line or in-leg, E once computed): _held_extra_s
        self._held_cache: dict[str, tuple[VehiclePlan, int, float | None]] = {}
        self._own: OwnState | None = None
        self._turn_rate_rad_s = 0.0  # the heading rate between the last two own states
        self._was_airborne = False
        self._finished_at: float | None = None
        self.peers: dict[str, Peer] = {}
        self._fleet_known = False  # know_fleet was called: peers is the whole fleet
        self._sweeps: dict[str, Sweep] = {}
        self._transit_sweeps: dict[str, Sweep] = {}
        self._heard_at: dict[str, float] = {}  # neighbour -> when its last VehicleState arrived (own clock)
        self.deferred: dict[str, str] = {}  # key target -> the designated sweeper it is left to
        self._deferred_info: dict[str, TaskInfo] = {}
        self._deferred_heard: dict[str, float] = {}  # deferred target -> since when its sweeper is in reach
        self._courier: Courier | None = None
        self._correcting_for: str | None = None  # what the last correction started for (obstacle, peer)
        self._courier_tried: set[str] = set()  # peers a courier flight went to (once each)
        self.corrector = Corrector(vehicle, self.params.correction_params)
        self.areas: dict[str, Area] = {}  # Agent.know_areas: the areas ring surveys are started for
        self._fleet_finish_s = plan.flight_time_s  # the pre-plan's makespan once know_fleet is called
        self._ring_needs: dict[str, bool] = {}  # ring -> its area needs it (companion.rings.ring_needed)
        self._ring_deadlines: dict[str, float] = {}  # optional task -> the deadline it was worth flying by
        self._views: dict[str, tuple[TaskInfo, TaskInfo]] = {}  # task -> (as told, as this vehicle flies it)
        self._relaid: set[tuple[str, frozenset[str]]] = set()  # (area, obstacles known) already weighed
        # safe orbits (common.orbits): the correction's margins, one orbit per task and altitude until a
        # new obstacle is known (then the orbits held in the plan are checked again)
        cp = self.params.correction_params
        self._orbit_params = replace(self.params.orbit, margin_m=cp.margin_m,
                                     tight_turn_margin_m=cp.tight_turn_margin_m,
                                     tight_turn_radii=cp.tight_turn_radii,
                                     tight_turn_window_m=cp.tight_turn_window_m)
        self._orbits: dict[tuple[str, tuple[float, ...], float, float, float], SafeOrbit | None] = {}
        self._obstacle_set: ObstacleSet | None = None
        self._orbits_stale = False
        self._alts_key: tuple[VehiclePlan, int] | None = None  # _obstructed: (plan, line) of _alts_ahead
        self._alts_ahead: frozenset[float] = frozenset()
        # the task ledger (docs/agent.md "Task ledger and invariants")
        self.released: dict[str, str] = {}  # point task -> why this vehicle gave it back (never bids again)
        self._relaunches: Counter[str] = Counter()  # point task -> times sent out again for it
        self._watch: dict[str, Watch] = {}  # point task held in the plan -> its watchdog
        self._unable_said: set[tuple[str, str]] = set()  # (task, reason) already logged as ``unable``
        self._unable_now: dict[str, str] = {}  # task -> the reason of its last bid, while that is +inf
        self.unmeasurable: dict[str, str] = {}  # key target -> why no vehicle known can measure it
        self.abandoned_areas: dict[str, str] = {}  # area -> why its lines were dropped
        self._area_started: set[str] = set()  # areas whose mapping lines the vehicle has flown
        self._started_at: dict[str, float] = {}  # point task -> when its orbit started
        # losing a member (docs/agent.md "Losing a member")
        self._last_heard: dict[str, float] = {}  # peer -> when any valid message of it last arrived
        self.lost_peers: dict[str, float] = {}  # peer -> since when it is lost
        self._lost_by_plan: dict[str, bool] = {}  # peer -> lost on where its plan copy put it
        self._gone: set[str] = set()  # peers whose liveliness token is gone (peer_gone)
        # peer -> (when this vehicle last heard it, since when it has been within reach by its plan while
        # silent, whether it was within reach that long: it should have been heard)
        self._watch_silence: dict[str, tuple[float, float, bool]] = {}
        self._area_held: dict[str, float] = {}  # area task inserted into the plan -> its E (s)
        self._area_cost: dict[str, tuple[VehiclePlan, int, float, tuple[Line, ...]]] = {}
        self._standby_plan: VehiclePlan | None = None
        self._standby_s = -math.inf  # when it was laid (a vehicle in the air: from where it was then)
        self._retake_s = -math.inf  # when the areas of lost members were last offered again
        self._retook_finished = False  # they were offered again once this vehicle had finished
        self._heard_any: dict[str, float] = {}  # peer -> the latest anyone (its heard tables) heard it
        self._relayed: dict[str, tuple[float, float]] = {}  # peer -> (its plan copy relayed: sent_s, when)
        self._relayed_plans: dict[str, PlanSummary] = {}  # peer -> its plan relayed by a neighbour
        # entered area take-over -> (its member, found lost at, heard again or locked at, the earlier):
        # given back or trimmed by the member's first plan since
        self._trim_pending: dict[str, tuple[str, float, float]] = {}
        self._home_now = False  # nothing but the way home is left ahead (trim_area): fly home from here
        self._home_when_clear = False  # fly home from here once nothing but navigation is ahead
        self._area_locked: set[str] = set()
        self._locked_s: dict[str, float] = {}  # area task -> when this vehicle locked it (this run)
        self.handed_over: dict[str, str | None] = {}  # pre-planned area -> who took its lines over
        self._relocate_all = False  # restored from a journal: find the vehicle anywhere ahead first
        self._restored = False  # started from a journal: what others took meanwhile stays theirs
        self._split_said: set[str] = set()  # silent peers held on the other side of a split (member_split)
        self._restored_from: tuple[float, int] | None = None  # (journal time, line): logged at the first step

    def know_fleet(self, peers: Iterable[Peer]) -> None:
        """The rest of the fleet as the scenario and the pre-plan give it (:mod:`companion.fleet`):
        turns on the designated-sweeper and courier rules for radio islands. Call before the first step."""
        self.peers = {p.vehicle.id: p for p in peers if p.vehicle.id != self.id}
        self._fleet_known = True
        self.auction.set_fleet(self.peers)  # market messages naming a vehicle outside the fleet are refused
        self._sweeps = {pid: Sweep.of(p.preplan) for pid, p in self.peers.items()}
        self._sweeps[self.id] = Sweep.of(self.preplan)
        if self.params.sweep_transit:  # the area lines and the legs between tasks
            self._transit_sweeps = {pid: Sweep.of(p.preplan, transit=True) for pid, p in self.peers.items()}
            self._transit_sweeps[self.id] = Sweep.of(self.preplan, transit=True)
        times = [p.preplan.flight_time_s for p in self.peers.values() if p.preplan is not None]
        self._fleet_finish_s = max([self.preplan.flight_time_s, *times])

    def know_areas(self, areas: Iterable[Area]) -> None:
        """The scenario's areas: turns on ring surveys (companion.rings) for the areas this vehicle maps."""
        self.areas = {a.id: a for a in areas}

    def no_fly_for(self, vehicle: Vehicle) -> KeepOut | None:
        """The no-fly zones grown by ``vehicle``'s ``R^s`` + ``KEEP_OUT_MARGIN_M`` (None without zones)."""
        if not self.no_fly_zones:
            return None
        rs = float(vehicle.safety_radius_m)
        if rs not in self._no_fly_by_rs:
            self._no_fly_by_rs[rs] = keep_out_of(self.no_fly_zones, (), rs)
        return self._no_fly_by_rs[rs]

    def know_no_fly(self, zones: Sequence[NoFlyZone]) -> None:
        """The scenario's no-fly zones: every plan this vehicle adopts in flight has its navigation legs
        ahead laid round them, ``R^s`` + ``KEEP_OUT_MARGIN_M`` clear, as the pre-plan's are
        (:func:`common.plan.route_round`; docs/safety.md "Joint trajectory correction in the agent"), and
        every path its correction lays keeps out of them too (``Corrector.zones``)."""
        self.no_fly_zones = tuple(zones)
        self._no_fly_by_rs.clear()
        self.corrector.zones = ZoneSet.of(self.no_fly_zones) if self.no_fly_zones else None
        self.no_fly_keep_out = self.no_fly_for(self.vehicle)
        self._orbits.clear()  # safe orbits keep out of the zones too
        self._standby_costs.clear()
        if self.no_fly_keep_out is not None:
            self.plan = route_round(self.plan, self.vehicle, self.no_fly_keep_out, self._progress.line_index)

    def know_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """The scenario's known obstacles (the towers the pre-plan routes round): with the no-fly zones
        and the obstacles found in flight they make the keep-out the flight home is laid round
        (:meth:`home_keep_out`, ``companion.trajectory.home_path``)."""
        self.known_hazards = tuple(obstacles)
        self._home_keep_out = None

    def home_keep_out(self) -> KeepOut | None:
        """Everything this vehicle knows to keep out of, as the pre-plan does (``common.keepout``): the
        no-fly zones, the known obstacles and those found in flight (sensed or heard), each grown by
        its ``R^s`` + ``KEEP_OUT_MARGIN_M``; None when it knows none. Built again when an obstacle is
        found."""
        found = tuple(sorted(self.known_obstacles))
        hit = self._home_keep_out
        if hit is None or hit[0] != found:
            known = {o.id for o in self.known_hazards}
            obstacles = [*self.known_hazards,
                         *(Obstacle(o.id, o.center_m, o.radius_m, o.height_m)
                           for k, o in sorted(self.known_obstacles.items()) if k not in known)]
            hit = (found, keep_out_of(self.no_fly_zones, obstacles, self.vehicle.safety_radius_m))
            self._home_keep_out = hit
        return hit[1]

    # ---------------------------------------------------------------------------- valuation and bids

    valuation = bids.valuation
    _orbit_too_late = bids.orbit_too_late
    _ring_is_needed = bids.ring_is_needed
    _ring_nearer_peer = bids.ring_nearer_peer
    _valuation = bids.plan_valuation
    _best_ahead = bids.best_ahead
    _held_extra_s = bids.plan_held_extra_s
    standby_plan = bids.standby_plan
    _standby_valuation = bids.standby_valuation
    _later_s = bids.later_s
    _barred = bids.barred
    _bid = bids.auction_bid
    _say_unable = bids.say_unable
    deadline_s = bids.deadline_s
    _ring_worth = bids.ring_worth

    def own_view(self, task: TaskInfo) -> TaskInfo:
        """``task`` as this vehicle would fly it (its own ring radius and laps; companion.rings.own_view)."""
        hit = self._views.get(task.task_id)
        if hit is not None and task is hit[1]:
            return task  # already this vehicle's view
        if hit is None or hit[0] is not task:
            view = own_view(task, self.vehicle, self.plan.speed_m_s, self.params.rings.clearance_m)
            hit = (task, view)
            self._views[task.task_id] = hit
        return hit[1]

    def in_contact(self, vehicle_id: str) -> bool:
        """Heard from ``vehicle_id`` within ``contact_timeout_s``."""
        t = self._heard_at.get(vehicle_id)
        return t is not None and self._now - t <= self.params.contact_timeout_s

    # ------------------------------------------------------------------------------------ queries

    @property
    def id(self) -> str:
        return self.vehicle.id

    @property
    def done(self) -> bool:
        """The plan is flown and the vehicle holds nothing (a finished vehicle that holds a task it
        cannot fly is not done: it waits, on the ground, for an able vehicle to take it)."""
        return self._finished and not set(self.auction.held_tasks()) - set(self.unmeasurable)

    @property
    def finished(self) -> bool:
        """The plan is flown: the vehicle is returning or on the ground (it may still be sent out)."""
        return self._finished

    @property
    def progress(self) -> Progress:
        return self._progress

    @property
    def flown_s(self) -> float:
        """Time since the first step (the ``t_c`` of eq. 4)."""
        return 0.0 if self._t0 is None else max(self._now - self._t0, 0.0)

    @property
    def ground_s(self) -> float:
        """Of :attr:`flown_s`, the time spent landed after a flight: it counts in the bids (the mission
        time), not against the endurance (``airborne_s``)."""
        return min(self._ground_s, self.flown_s)

    @property
    def airborne_s(self) -> float:
        """The flight time so far: what the endurance is spent on."""
        return self.flown_s - self.ground_s

    @property
    def completed(self) -> frozenset[str]:
        return frozenset(self._completed)

    @property
    def decoder(self) -> Decoder:
        return self._decoder

    def pop_events(self) -> list[Event]:
        events, self._events = self._events, []
        return events

    def keyed(self, outbox: Sequence[Msg]) -> list[tuple[str, Msg]]:
        """``(key, message)`` pairs to publish (``common.keys.key_for``)."""
        return [(keys.key_for(self.fleet, m), m) for m in outbox]

    def remaining(self) -> Remaining:
        """The plan still ahead, from the vehicle's pose on it (cached per plan and progress)."""
        key = (id(self.plan), self._progress)
        if self._rem is None or self._rem_key != key:
            self._rem = remaining_plan(self.plan, self.vehicle, self._progress,
                                       exact_pose=self.params.exact_pose)
            self._rem_key = key
        return self._rem

    # --------------------------------------------------------------------------------------- step

    def step(
        self, now: float, observations: Observations, inbox: Sequence[Msg],
    ) -> tuple[list[Command], list[Msg]]:
        """One control cycle: see docs/agent.md. Returns ``(commands, outbox)``."""
        self._now = float(now)
        self.stats.steps += 1
        commands: list[Command] = []
        outbox: list[Msg] = []
        first = self._t0 is None
        if first:
            self._t0 = self._now
            commands.append(FollowPath(self.plan.lines, self.revision))
            self._urgent = True
            self._plan_changed = False
        prev = self._own
        if prev is not None and observations.own.t_s > prev.t_s:  # for a hold's prediction (loiter_track)
            self._turn_rate_rad_s = math.remainder(observations.own.heading_rad - prev.heading_rad,
                                                   2.0 * math.pi) / (observations.own.t_s - prev.t_s)
        self._own = observations.own
        if self._prev_step_s is not None and self._flew and not observations.own.airborne:
            self._ground_s += max(self._now - self._prev_step_s, 0.0)
        self._flew = self._flew or observations.own.airborne
        self._prev_step_s = self._now
        if self._restored_from is not None:
            t_j, line = self._restored_from
            self._restored_from = None
            self._log("restored", self.id, journal_t_s=t_j, revision=self.revision, line=line)
        self._track(observations.own)
        held_lines = self._held_area_lines()  # the ledger's guard: what a step must not drop silently
        commands.extend(self._read_inbox(inbox))
        self._check_lost()
        self._recheck_deferred()
        self._give_back_to_flying_origins()
        outbox.extend(self._sense(observations))
        if self._orbits_stale:
            self._recheck_orbits()
        self._handle_auction_events()
        self._execute()
        self._guard_held_areas(held_lines)
        self._execute_areas()
        self._watchdog()
        self._approval_timeouts()
        if self._urgent or self._now - self._last_tick_s >= self.params.cycle_period_s:
            outbox.extend(self.auction.tick(self._now))
            self._last_tick_s = self._now
            self._urgent = False
            self._handle_auction_events()
            self._execute()
            if self._urgent:  # a lock or completion: tell the market now, not a cycle later
                outbox.extend(self.auction.tick(self._now))
                self._urgent = False
                self._handle_auction_events()
            self._guard_held_areas(held_lines)
        if self._plan_changed:
            self._plan_changed = False
            self.revision += 1
            if not self._finished:
                commands.append(FollowPath(self.remaining().plan.lines, self.revision))
            self._last_plan_s = -math.inf
        at_end = self.plan.remaining_length_m(self._progress) <= self.params.finish_tolerance_m
        landed = self._was_airborne and not observations.own.airborne
        self._was_airborne = self._was_airborne or observations.own.airborne
        low = not (self._finished or at_end or landed) and self._endurance_low(observations.own)
        if self._home_when_clear and not self._finished and not self.plan.point_tasks - self._completed \
                and all(ln.kind == "navigation" for ln in self.plan.lines[self.plan.normalise(self._progress)
                                                                      .line_index:]):
            self._home_when_clear = False
            self._home_now = True
        home_now, self._home_now = self._home_now, False
        if not self._finished and (at_end or landed or low or home_now):
            self._finished = True
            self._finished_at = self._now
            commands.append(ReturnHome())
            self._last_plan_s = -math.inf  # neighbours hear of the flight home at once
            self._log("finished", self.id, flight_time_s=self.flown_s, plan_time_s=self.plan.flight_time_s,
                      remaining_m=self.plan.remaining_length_m(self._progress), landed=landed,
                      **({"reason": "beyond_endurance"} if low else {}))
            if not (at_end or home_now):
                self._drop_plan("beyond_endurance" if low else "vehicle_lost")
        if not self._finished:
            commands.extend(self.correct_trajectory(self._now, observations))
        elif self.peers and self.params.courier:
            commands.extend(self._courier_step(observations.own))
        if self._finished:
            commands.extend(self._correct_away(self._now, observations))
        if self._finished and not self._relaunch_released and self._relaunch_blocked():
            self._relaunch_released = True  # on the ground for good: what it holds goes back to the market
            for tid in sorted(self._held()):
                if self.auction.release(tid, self._now):
                    self._log("released", tid, reason="recalled")
        outbox.extend(self._publish(observations.own))
        if self.paused is not None:
            self.stats.paused_dropped += len(commands)
            commands = []
        return commands, outbox

    # -------------------------------------------------------------------- trajectory correction

    correct_trajectory = trajectory.correct_trajectory
    _departure_held = trajectory.departure_held
    _correct_away = trajectory.correct_away
    _fly = trajectory.fly
    _refly_skipped_orbits = trajectory.refly_skipped_orbits
    _refly_skipped_lines = trajectory.refly_skipped_lines
    _refly = trajectory.refly
    _orbit_short = trajectory.orbit_short
    _relayout = trajectory.relayout
    _start_ring = trajectory.start_ring

    # ------------------------------------------------------------------------------ step pieces

    def _track(self, own: OwnState) -> None:
        """Progress from the observed position: :func:`locate` near the last progress, never backwards.

        A live autopilot does not always fly the path the agent laid: an upload takes time and the vehicle
        flies on meanwhile, so a corrected path can be taken up further along (the autopilot link makes
        the item where the vehicle is current). Progress then sticks at a point the vehicle left, which
        would make it miss an orbit it flew and be sent out again for it. So once the vehicle has been
        lost (farther than ``lost_offset_m`` from its progress point) for ``relocate_after_s``, the plan
        is searched ahead (not past an orbit not yet measured) for the earliest point near the vehicle on
        a stretch flown in its direction of flight (:func:`common.plan.find_ahead`; event ``relocated``).
        """
        if not finite(own.position_m):
            self.stats.malformed["own_state"] += 1
            return
        dt = 0.0 if self._last_now is None else max(self._now - self._last_now, 0.0)
        self._last_now = self._now
        ahead = max(self.params.locate_ahead_m, 3.0 * self.plan.speed_m_s * dt)
        p, offset = locate_offset(self.plan, own.position_m, self._progress,
                                  behind_m=LOCATE_BEHIND_M, ahead_m=ahead)
        x = np.asarray(own.position_m, dtype=float)
        if self._relocate_all:  # restored from a journal: the vehicle flew on while nobody watched
            self._relocate_all = False
            near = self.params.relocate_offset_m
            near = 0.5 * self.vehicle.turn_radius_m + 30.0 if near is None else near
            s0 = self.plan.distance_m(self._progress)
            found = find_ahead(self.plan, x, own.heading_rad, s0, self.plan.length_m, max_offset_m=near,
                               max_turn_rad=math.radians(RELOCATE_HEADING_DEG))
            if found is not None and self.plan.distance_m(found[0]) > s0:
                p, offset = found
                self._log("relocated", self.id, skipped_m=round(self.plan.distance_m(p) - s0, 1),
                          offset_m=round(offset, 1), lost_s=0.0, line=p.line_index, restored=True)
        if self.plan.distance_m(p) >= self.plan.distance_m(self._progress):
            self._progress = p
            ln = self.plan.lines[min(p.line_index, len(self.plan.lines) - 1)]
            if ln.kind == "mapping" and ln.task is not None and ln.task not in self.plan.point_tasks:
                self._area_started.add(ln.task)
        else:  # the nearest point is behind: how far is the vehicle from its progress point?
            offset = float(np.linalg.norm(self.plan.xyz_at(self._progress) - x))
        lost_m = self.params.lost_offset_m
        if lost_m is None:
            lost_m = 2.0 * self.vehicle.turn_radius_m + 50.0
        if self._fix_t is None or offset <= lost_m:
            self._fix_t = self._now
            return
        lost_s = self._now - self._fix_t
        if lost_s < self.params.relocate_after_s or own.speed_m_s < 1.0:
            return
        s0 = self.plan.distance_m(self._progress)
        # never past an orbit not yet measured: a vehicle seen beyond it skipped it (its autopilot still
        # flew the old path while the new one was uploaded) and will be sent back to it; one seen on it
        # is found on it and followed round it as usual
        # (an orbit ends about where it starts: one found near its end may as well have skipped it, so
        # only its first half is searched)
        limit = self.plan.length_m
        cum = self.plan.cumulative_m
        for tid in self.plan.point_tasks - self._completed:
            for k in self.plan.task_lines(tid):
                half = float(cum[k]) + 0.5 * float(self.plan.line_lengths_m[k])
                if half > s0:
                    limit = min(limit, half)
        # nor further than the vehicle can have flown since it was last on its plan (out by lost_m at most,
        # speed x lost_s since, a turn's loop the autopilot may have cut, twice over): a part of the plan
        # passing near it further on (its way home beside its way into an area) is not where it is
        speed = max(self.plan.speed_m_s, float(own.speed_m_s))
        limit = min(limit, s0 + 2.0 * (lost_m + speed * lost_s) + 2.0 * math.pi * self.vehicle.turn_radius_m)
        # nor past the way into an area inserted in flight (taken over, won) and not yet entered: its lines
        # were never in the pre-plan's mission, so a vehicle seen beyond them flew the old path while the
        # new one was uploaded, and the link sends it back to them
        preplanned = {ln.task for ln in self.preplan.lines if ln.kind == "mapping"}
        for aid in set(self._area_held) - self._area_started - self._completed - preplanned:
            span = self._area_span(aid)
            if span is not None and float(cum[span[0]]) > s0:
                limit = min(limit, float(cum[span[0]]))
        near_m = self.params.relocate_offset_m
        if near_m is None:
            near_m = 0.5 * self.vehicle.turn_radius_m + 30.0
        found = find_ahead(self.plan, x, own.heading_rad, s0, limit, max_offset_m=min(near_m, lost_m),
                           max_turn_rad=math.radians(RELOCATE_HEADING_DEG))
        if found is not None and self.plan.distance_m(found[0]) > s0:
            q, off = found
            s1 = self.plan.distance_m(q)
            before = self._progress
            self._progress = q
            self._abandon_areas(self.plan, before, "skipped_line")  # an area passed over entirely
            self._fix_t = self._now
            self.stats.relocations += 1
            self._log("relocated", self.id, skipped_m=round(s1 - s0, 1), offset_m=round(off, 1),
                      lost_s=round(lost_s, 1), line=q.line_index)

    # -------------------------------------------------------------- inbox and ground station

    _read_inbox = dispatch.read_inbox
    _malformed = dispatch.malformed
    _dispatch = dispatch.dispatch
    _gcs = dispatch.gcs
    operator_override = dispatch.operator_override

    # ----------------------------------------------------------------------------------- relaunch

    _approve = relaunch.approve
    _approval_timeouts = relaunch.approval_timeouts
    _relaunch_blocked = relaunch.relaunch_blocked
    _relaunch = relaunch.relaunch
    _standby = relaunch.standby
    _relaunch_area = relaunch.relaunch_area
    _begin_relaunch = relaunch.begin_relaunch
    _settle_held = relaunch.settle_held
    _standing_by = relaunch.standing_by

    def _held(self) -> set[str]:
        return set(self.auction.held_tasks()) - self._completed

    @property
    def awaiting_approval(self) -> bool:
        """Finished, holding a task a relaunch would fly, and waiting for the ground station's approval
        (``AgentParams.relaunch_needs_approval``; ``VehicleState.awaiting_approval``)."""
        return bool(self._awaiting)

    # ---------------------------------------------------------------------- sensing and the market

    def _sense(self, obs: Observations) -> list[Msg]:
        out: list[Msg] = []
        for kt in obs.key_targets:
            if kt.id in self._seen_targets:
                continue
            info = TaskInfo(kt.id, tuple(float(c) for c in kt.position_m), frozenset(kt.sensors),  # type: ignore[arg-type]
                            float(kt.survey_radius_m), float(kt.survey_time_s), self.id, self._now)
            fault = task_info_fault(info)
            if fault is not None:
                self._malformed(f"detection.{fault}", kt.id)
                continue
            self._seen_targets.add(kt.id)
            known = kt.id in self.auction.known_tasks()
            self._log("found_key_target", kt.id, position_m=list(info.position_m), new=not known)
            if not known and not self._measurable(info):
                self._declare_unmeasurable(kt.id)  # no vehicle known can orbit it: not put on the market
                continue
            if not known and self._defer(info):
                continue
            self.auction.on_discover(info, self._now)
            self._urgent = True
        for ob in obs.obstacles:
            if ob.id in self.known_obstacles and self.obstacle_sources.get(ob.id) == self.id:
                continue
            ok = chunk(ob.id) and finite(ob.center_m) and (num(ob.radius_m) or 0.0) > 0.0
            if not ok:
                self._malformed("detection.obstacle", str(ob.id))
                continue
            first_here = ob.id not in self.known_obstacles
            self.known_obstacles[ob.id] = ob
            if first_here:
                self._obstacles_changed()
            self.obstacle_sources[ob.id] = self.id
            self._log("found_obstacle", ob.id, center_m=list(ob.center_m), radius_m=ob.radius_m,
                      new=first_here)
            centre: Vec3 = (float(ob.center_m[0]), float(ob.center_m[1]), float(ob.center_m[2]))
            height = None if ob.height_m is None else float(ob.height_m)
            out.append(ObstacleReport(self.id, self._next_seq(), self._now, ob.id, centre, float(ob.radius_m),
                                      height, self._now))
        return out

    def _handle_auction_events(self) -> None:
        for ev in self.auction.pop_events():
            if isinstance(ev, Won):
                self._log("won", ev.task_id, price_s=num(ev.price_s))
            elif isinstance(ev, Lost):
                self._watch.pop(ev.task_id, None)
                self._log("lost", ev.task_id, to=ev.to)
        self._reconcile()
        self._check_unmeasurable()

    def _reconcile(self) -> None:
        """Make the plan hold exactly the point tasks the market says this vehicle holds (and can fly)."""
        held = set(self.auction.held_tasks())
        for tid in sorted(self.plan.point_tasks - held - self._completed - self._skip):
            self._remove(tid, "not held")
        for aid in sorted(set(self._area_held) - held - self._completed):
            self._remove_area(aid)
        self._yield_areas()
        self._settle_held(held)
        if self._finished and not self._relaunch(held):
            return
        for tid in sorted(held - self.plan.point_tasks - self._completed - set(self._area_held)):
            info = self.auction.task(tid)
            if info is None or self.auction.status(tid) != "open":
                continue
            if info.area_lines_m is not None and info.task_id in areas_ahead(self.plan, self._progress):
                self._area_held[info.task_id] = 0.0  # its own pre-planned lines: held as they are
                self._log("inserted", info.task_id, task_kind="area", lines=0, own=True)
            elif info.area_lines_m is not None:
                self._insert_area(info)
            else:
                self._insert(info)

    # ------------------------------------------------------------------------------ task ledger

    _release = ledger.release
    _failure_reason = ledger.failure_reason
    _watch_task = ledger.watch_task
    _watchdog = ledger.watchdog
    _check_unmeasurable = ledger.check_unmeasurable
    _abandon_areas = ledger.abandon_areas
    _near_keep_out = ledger.near_keep_out
    _endurance_low = ledger.endurance_low
    _drop_plan = ledger.drop_plan
    _held_area_lines = ledger.held_area_lines
    _guard_held_areas = ledger.guard_held_areas

    # ------------------------------------------------------------------------------ radio islands

    _defer = courier.defer
    _recheck_deferred = courier.recheck_deferred
    _stuck = courier.stuck
    _courier_peers = courier.courier_peers
    _courier_step = courier.courier_step
    _hold_here = courier.hold_here

    # ------------------------------------------------------------------------- inserting a point task

    def _insert(self, info: TaskInfo) -> bool:
        info = self.own_view(info)
        bid = self.valuation(info)
        if not bid.able or bid.leg_index is None:
            return False
        at = self._progress
        lead_m = self.params.replan_lead_s * self.plan.speed_m_s
        if lead_m > 0.0 and bid.leg_index == at.line_index:
            ahead = self.plan.progress_at(self.plan.distance_m(at) + lead_m)
            # still on that leg, with room left to turn off it
            if ahead.line_index == at.line_index and self.plan.distance_m(ahead) < float(
                    self.plan.cumulative_m[at.line_index + 1]) - 1.0:
                at = ahead
        orbit = self._insertion_orbit(self.plan, info, bid.leg_index, at)
        if orbit is None:
            return False
        centre, radius, altitude = orbit
        try:
            new = insert_point_task(
                self.plan, self.vehicle, info.task_id, centre, radius, info.survey_time_s, bid.leg_index,
                at, step_m=self.params.step_m, n_entry=self.params.n_entry, altitude_m=altitude,
            )
        except PlanError as exc:  # held, valued, and cannot be laid: back to the market
            self.stats.plan_errors += 1
            self._log("insert_failed", info.task_id, error=str(exc))
            self._release(info.task_id, "plan_error")
            return False
        added_s = new.flight_time_s - self.plan.flight_time_s
        self._disturbed.discard(info.task_id)
        self._watch_task(info.task_id, self.plan.remaining_time_s(self._progress), bid.extra_s)
        self._order[info.task_id] = max(self._order.values(), default=0) + 1
        self._set_plan(new)
        self.stats.insertions += 1
        self._log("inserted", info.task_id, leg=bid.leg_index, bid_s=bid.value_s, extra_s=bid.extra_s,
                  added_s=added_s)
        return True

    # ---------------------------------------------------------------------------------- safe orbits

    _orbit_at = safe_orbits.orbit_at
    _insertion_orbit = safe_orbits.insertion_orbit
    _obstructed = safe_orbits.obstructed
    _note_unable = safe_orbits.note_unable
    _obstacles_changed = safe_orbits.obstacles_changed
    _could_orbit = safe_orbits.could_orbit
    _measurable = safe_orbits.measurable
    _declare_unmeasurable = safe_orbits.declare_unmeasurable
    _recheck_orbits = safe_orbits.recheck_orbits

    def _optional(self, tid: str) -> bool:
        """``tid`` is an optional task (a ring survey) as the market describes it."""
        info = self.auction.task(tid)
        return info is not None and info.optional

    @staticmethod
    def _orbit_altitude(info: TaskInfo) -> float | None:
        """A ring survey is flown at its area's altitude (``position_m``'s z): only there does its
        swath map the area (SCENARIO.md); a key target's orbit at the altitude of the leg it is
        inserted into (None)."""
        return float(info.position_m[2]) if info.keep_clear_m > 0.0 else None

    def _remove(self, tid: str, why: str) -> bool:
        try:
            new = remove_point_task(self.plan, self.vehicle, tid, self._progress, step_m=self.params.step_m)
        except PlanError as exc:
            self.stats.plan_errors += 1
            self._skip.add(tid)
            self._log("remove_failed", tid, error=str(exc))
            return False
        self._set_plan(new)
        self._locked.discard(tid)
        self.stats.removals += 1
        self._log("removed", tid, reason=why)
        return True

    def _set_plan(self, new: VehiclePlan) -> None:
        at = new.normalise(self._progress)
        if self.no_fly_keep_out is not None:  # legs ahead round the no-fly zones (not the line being flown)
            first = at.line_index + (1 if at.along_m > 0.0 else 0)
            new = route_round(new, self.vehicle, self.no_fly_keep_out, first)
        self.plan = new
        self._progress = new.normalise(self._progress)
        self._plan_changed = True
        self._rem = None

    # ------------------------------------------------------------------------------- state journal

    JOURNAL_VERSION = state_journal.JOURNAL_VERSION
    journal = state_journal.journal
    from_journal = classmethod(state_journal.from_journal)

    # -------------------------------------------------------------------------- losing a member

    peer_gone = members.peer_gone
    _where = members.where
    _track_of = members.track_of
    _plan_stale = members.plan_stale
    _reporters = members.reporters
    _expected = members.expected
    _check_lost = members.check_lost

    @property
    def listening_until_s(self) -> float:
        """Fleet time until which this vehicle should keep listening (and stepping) for a silent member
        whose last plan ends within its radio reach (home, near this one's; a copy it sent a newer plan
        since from when it is due home, ``members.home_after``): once that plan is over and it is still
        silent there, it is found lost (``_check_lost``) and what it left is taken over;
        and, with a member lost, until what it left has been offered again once this vehicle has
        finished. ``-inf``: none. The simulator runs on until then after every vehicle is home."""
        after = self.params.lost_after_s
        if after is None or self._own is None:
            return -math.inf
        until = -math.inf
        for pid, peer in sorted(self.peers.items()):
            if pid in self.lost_peers or self._now - self._heard_any.get(pid, -math.inf) <= after:
                continue
            track = self._track_of(pid)
            home = None if track is not None else members.home_after(self, pid)
            if track is not None:
                end_m, end_s = track[1][-1], float(track[0][-1]) + after
            elif home is not None:  # a copy it sent a newer plan since: its home, from when it is due
                end_m, end_s = home[1], home[0]
            else:
                continue
            reach = min(self.vehicle.comm_range_m, peer.vehicle.comm_range_m)
            if math.dist(end_m[:2], self._own.position_m[:2]) <= LOST_REACH_FRAC * reach:
                until = max(until, end_s + after + self.params.lost_evidence_s)
        if self.lost_peers and not self._retook_finished:
            # what a lost member left is offered again once this vehicle has finished (it bids as if
            # sent out again then; flying its own plan it may have been unable)
            until = max(until, self._now + self.params.plan_period_s)
        return until

    # --------------------------------------------------------------------------- areas taken over

    _plan_done_s = takeover.plan_done_s
    _taken_from = takeover.taken_from
    _taken_over_at = takeover.taken_over_at_s
    _give_areas_back = takeover.give_areas_back
    _give_back_to_flying_origins = takeover.give_back_to_flying_origins
    _origin_flies = takeover.origin_flies
    _area_task = takeover.area_task
    _take_areas = takeover.take_areas
    _hand_areas_on = takeover.hand_areas_on
    _flew_own_area = takeover.flew_own_area
    _area_flown = takeover.area_flown
    _area_cost_of = takeover.area_cost_of
    _area_valuation = takeover.area_valuation
    _insert_area = takeover.insert_area
    _insert_area_into = takeover.insert_area_into
    _with_area = takeover.with_area
    _area_span = takeover.area_span
    _cut_area = takeover.cut_area
    _trim_area = takeover.trim_area
    _remove_area = takeover.remove_area
    _yield_areas = takeover.yield_areas
    _execute_areas = takeover.execute_areas

    # ------------------------------------------------------------------------------ point tasks

    def _execute(self) -> None:
        """Lock before each orbit, note its start, complete it after. A finished vehicle flies home,
        not its plan: nothing of the plan is locked or completed any more."""
        if self._finished:
            return
        lead_m = self.params.lock_lead_s * self.plan.speed_m_s
        here_m = self.plan.distance_m(self._progress)
        line = self._progress.line_index
        for tid in sorted(self.plan.point_tasks - self._completed - self._skip):
            orbit = self.plan.task_lines(tid)
            if len(orbit) != 1:  # a plan replaced without its orbit (or with two): say so, give it back
                self.stats.plan_errors += 1
                self._log("plan_error", tid, error=f"{len(orbit)} orbit lines of a point task in the plan")
                if not self._release(tid, self._failure_reason(tid)):
                    self._skip.add(tid)
                return self._execute()  # indices may have moved
            (k,) = orbit
            if tid not in self._locked:
                if float(self.plan.cumulative_m[k]) - here_m > lead_m:
                    continue
                if not self.auction.lock(tid, self._now):
                    self._log("lock_failed", tid, holder=self.auction.holder(tid))
                    if not self._remove(tid, "lock failed"):
                        self._skip.add(tid)
                    return self._execute()  # indices moved
                self._locked.add(tid)
                self._urgent = True
                self._log("locked", tid)
            if line >= k and tid not in self._started:
                self._started.add(tid)
                self._started_at[tid] = self._now
                self._log("started_close_in", tid, orbit_s=self.plan.lines[k].length_m / self.plan.speed_m_s)
            if line > k:
                short = self._orbit_short(tid, k)
                if short is not None:  # the orbit flown was cut shorter than the survey: fly it again
                    self._refly(tid, short)
                    return self._execute()
                self.auction.complete(tid, self._now)
                self._completed.add(tid)
                self._urgent = True
                self._log("surveyed_ring" if self._optional(tid) else "measured_key_target", tid)

    # -------------------------------------------------------------------------------- publishing

    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq

    _publish = publishing.publish
    _relays = relay.relays
    _relayed_plan = relay.relayed_plan
    _newest_copy = relay.newest_copy
    _monitor_fields = publishing.monitor_fields
    plan_summary = publishing.plan_summary
    _return_legs = publishing.return_legs
    _off_plan_legs = publishing.off_plan_legs

    def _log(self, kind: str, ident: str, **data: object) -> None:
        clean = {k: (num(v) if isinstance(v, float) else v) for k, v in data.items()}
        self._events.append(Event(self._now, self.id, kind, ident, clean))
