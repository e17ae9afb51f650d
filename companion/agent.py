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
"""

from __future__ import annotations

import base64
import binascii
import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from common import keys
from common.agent_io import (
    Command,
    Event,
    FollowPath,
    Hold,
    Land,
    Observations,
    OwnState,
    ReturnHome,
    SeenObstacle,
)
from common.coverage import polygon_distance_m
from common.dubins import dubins2d_length_batch
from common.errors import PlanError
from common.guidance import climb_pitch_rate, pursuit_turn_rate
from common.kinematics import Limits
from common.kinematics import step as kin_step
from common.lines import Line
from common.messages import (
    Ack,
    Claim,
    Decoder,
    Grant,
    MarketState,
    MessageError,
    Msg,
    ObstacleReport,
    PlanLeg,
    PlanSummary,
    PrePlan,
    Reject,
    Release,
    TaskAnnouncement,
    TaskInfo,
    VehicleState,
)
from common.messages import Command as GcsCommand
from common.messages import decode as decode_message
from common.messages import encode as encode_message
from common.orbits import OrbitAt, OrbitParams, SafeOrbit, safe_orbit
from common.plan import (
    Progress,
    VehiclePlan,
    chord_distances,
    current_pose,
    find_ahead,
    insert_point_task,
    locate_offset,
    navigation_line,
    orbit_radius_m,
    remove_point_task,
    replace_area_lines,
    vehicle_plan_from_json,
    vehicle_plan_to_json,
)
from common.safety import ObstacleSet
from common.types import Area, Vec3, Vehicle
from common.valuation import (
    Bid,
    Remaining,
    ValuationParams,
    can_sense,
    current_leg_extra_s,
    detour_start,
    held_bid,
    held_extra_s,
    leg_extra_times_s,
    make_bid,
    orbit_altitude_m,
    orbit_args,
    remaining_plan,
    unable,
    value_insertion,
)
from companion.auction import Auction, AuctionParams, Lost, Won
from companion.correction import (
    CorrectionParams,
    Corrector,
    departure_conflict,
    flight_plan,
    tight_turn_extra_m,
)
from companion.fleet import Peer, Sweep, able_peers, designated_sweeper, rendezvous_point
from companion.lost import band_block, segment_distances, segments, unfinished_area_lines
from companion.relayout import RelayoutParams, area_block, best_layout, unsafe_length_m
from companion.rings import (
    RingParams,
    over_deadline,
    own_view,
    ring_area_id,
    ring_needed,
    ring_reach_m,
    ring_task,
)
from companion.skipped import clear_lines, skipped_lines, with_lines_before_home

# a silent peer is expected to be heard only while it is (by its broadcast plan) within this fraction of
# the two radio ranges (a margin for flying off the plan between two broadcasts)
LOST_REACH_FRAC = 0.9
_MARKET_TYPES = (MarketState, TaskAnnouncement, Claim, Grant, Release, Reject, Ack)
# flight modes that take the vehicle home or down: an override into one gives its key targets away
RECALL_MODES = frozenset({"AUTO.RTL", "AUTO.LAND", "AUTO.PRECLAND"})
_ALL_TYPES = (*_MARKET_TYPES, VehicleState, PlanSummary, ObstacleReport, PrePlan, GcsCommand)


def _default_auction() -> AuctionParams:
    return AuctionParams(min_gain_s=1.0, grant_confirm_s=120.0)


@dataclass(frozen=True)
class AgentParams:
    """The agent's knobs; every default is explained in docs/agent.md."""

    valuation: str = "global"  # "global" (E + P, the paper's) | "marginal" (E alone, market baseline)
    cost_method: str = "dubins2d"  # insertion_costs method for bids: dubins3d | dubins2d | straight
    exact_pose: bool = False  # bids from current_pose (3D Dubins, ~7 ms) instead of the interpolated pose
    endurance_margin_s: float = 60.0  # a task must leave this much endurance in reserve
    n_entry: int = 24  # orbit entry angles tried per direction (valuation and insertion)
    cycle_period_s: float = 1.0  # auction cycle (Alg. 1 "each cycle")
    state_period_s: float = 0.5  # VehicleState rate (2 Hz)
    plan_period_s: float = 10.0  # PlanSummary re-sent at least this often (late joiners)
    plan_sample_s: float = 10.0  # PlanSummary: one time-stamped point at least every this many seconds
    plan_horizon_s: float = 300.0  # ... over this horizon (beyond it: line ends only) ...
    # ... and on turns, points close enough that the chords between them (what a neighbour interpolates)
    # stay within plan_chord_tol_m of the path (common.plan.chord_distances, sampled every plan_fine_s):
    # one point every 10 s cut a fixed wing's turn or orbit by up to ~50 m, more than R^s's margin
    plan_chord_tol_m: float = 2.0
    plan_fine_s: float = 0.5
    lock_lead_s: float = 5.0  # lock a task this long before its orbit starts
    # a new path takes effect this long after it is laid (a live mission upload; 0 in the simulator): an
    # orbit inserted into the leg being flown leaves it no sooner, so the autopilot does not pass the
    # turn-off while the path is still uploading (comap-companion: --replan-lead x the speed factor)
    replan_lead_s: float = 0.0
    finish_tolerance_m: float = 10.0  # the plan is over when less than this remains (or on landing)
    locate_behind_m: float = 50.0  # progress search window behind the last progress
    locate_ahead_m: float = 200.0  # ... and ahead (at least 3 steps of flight)
    # lost: the vehicle farther than ``lost_offset_m`` (None: 2 turn radii + 50 m) from its progress point
    # for ``relocate_after_s``: progress moves to the earliest point ahead (not past the first half of an
    # unmeasured orbit) within ``relocate_offset_m`` (None: half a turn radius + 30 m) of it and
    # ``relocate_heading_deg`` of its course
    lost_offset_m: float | None = None
    relocate_offset_m: float | None = None
    relocate_after_s: float = 4.0
    relocate_heading_deg: float = 60.0
    step_m: float = 5.0  # sampling of the Dubins legs laid by insertion / removal
    valuation_refresh_s: float = 2.0  # E of a task not held: cached per plan and line, refreshed this
    # often while on a navigation leg (the leg being flown changes as it is flown); 0: never cached
    sequential_prices: bool = True  # a held task's price leaves out tasks inserted after it
    auction: AuctionParams = field(default_factory=_default_auction)
    correction: bool = True  # joint trajectory correction (Alg. 2); False: fly the plan blindly (Fig. 9)
    correction_params: CorrectionParams = field(default_factory=CorrectionParams)  # docs/safety.md
    # radio islands (companion.fleet; used once the agent knows its fleet, Agent.know_fleet)
    defer_to_sweeper: bool = True  # leave a found target to the designated sweeper out of radio reach
    sweep_reach_frac: float = 0.7  # ... whose pre-planned area lines pass within this x its R^p
    contact_timeout_s: float = 5.0  # a vehicle heard (VehicleState) this recently is in radio reach
    allow_relaunch: bool = True  # a finished vehicle on the ground may take off again for a task it wins
    # ... and only once the ground station approved it (a gcs/command ``relaunch``; one approval, one
    # relaunch): True in the live companion, False in the simulator (approval implied). A task won
    # while waiting goes back to the market (released, reason ``not_approved``) after
    # ``approval_wait_s`` fleet seconds without an approval
    relaunch_needs_approval: bool = False
    approval_wait_s: float = 300.0
    courier: bool = True  # finished holding a task it cannot fly: fly to an able vehicle's radio reach
    courier_wait_s: float = 10.0  # ... after this long finished with no able vehicle in reach
    courier_reach_frac: float = 0.8  # ... to this fraction of the two radio ranges from its home
    courier_loiter_s: float = 900.0  # ... and circle there at most this long (endurance permitting)
    # ring surveys round obstacles that detours left unmapped (companion.rings; used once the agent
    # knows the areas, Agent.know_areas, and only with the correction on)
    rings: RingParams = field(default_factory=RingParams)
    # an area laid again round the obstacles known before it is entered (companion.relayout; once the
    # agent knows the areas, and only with the correction on)
    relayout: RelayoutParams = field(default_factory=RelayoutParams)
    # the task ledger's bounds (docs/agent.md "Task ledger and invariants"): a point task held and in
    # the plan for longer than (1 + watchdog_slack) x (the plan's remaining time when it was taken + its
    # valuation's extra_s) + watchdog_margin_s without being measured is released (reason ``watchdog``)
    watchdog: bool = True
    watchdog_slack: float = 0.25
    watchdog_margin_s: float = 300.0
    max_relaunches: int = 1  # a finished vehicle is sent out again at most this often for one task
    # a plan replacement (a correction's re-join) that leaves a key target's orbit behind before
    # ORBIT_DONE_FRAC of it was flown: the orbit is inserted again ahead (event ``orbit_skipped``), at
    # most this often per task, then the task is released; 0: the skipped orbit counts as flown. Also how
    # often per area the mapping lines a correction passes over are laid again (0: never)
    max_orbit_reflies: int = 2
    # a vehicle whose flight home (straight, x 1.2, plus a turn) would leave less than the endurance margin
    # flies home now: the areas ahead are abandoned and the point tasks held released (beyond_endurance)
    endurance_guard: bool = True
    # a key target's orbit moved or resized to keep R^s from the known obstacles (common.orbits; the
    # margins are taken from correction_params, the search knobs from ``orbit``); False: nominal orbits
    safe_orbits: bool = True
    orbit: OrbitParams = field(default_factory=OrbitParams)
    # losing a member (docs/agent.md "Losing a member"): a peer heard before and silent this long (fleet
    # seconds) while it should be heard (its announced position within radio reach, or its liveliness
    # token gone) is lost: its open key targets are taken over and its unfinished areas re-auctioned
    # (None: never). 30 x the 2 Hz state period of a neighbour, and well under a mission's length
    lost_after_s: float | None = 60.0
    # ... by this vehicle's own count only if it should have gone on hearing it for this long after it
    # last did (30 states at 2 Hz): a vehicle that fell silent out of reach proves nothing
    lost_evidence_s: float = 15.0
    # peers that fell silent within this long of each other are taken for the other side of a split mesh
    # (a partition), not for lost members: leaving radio reach one by one does not happen in step
    split_window_s: float = 3.0

    def __post_init__(self) -> None:
        positive = ("cycle_period_s", "state_period_s", "plan_period_s", "plan_sample_s", "step_m",
                    "plan_chord_tol_m", "plan_fine_s")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: must be > 0, got {value}")
        for name in ("valuation_refresh_s", "plan_horizon_s", "lock_lead_s", "finish_tolerance_m",
                     "locate_behind_m", "locate_ahead_m", "contact_timeout_s", "courier_wait_s",
                     "courier_loiter_s", "relocate_after_s", "replan_lead_s", "watchdog_slack",
                     "watchdog_margin_s", "lost_evidence_s", "split_window_s", "approval_wait_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name}: must be >= 0, got {value}")
        lost = self.lost_offset_m
        if lost is not None and not (math.isfinite(lost) and lost > 0):
            raise ValueError(f"lost_offset_m: must be > 0 or None, got {self.lost_offset_m}")
        if not (math.isfinite(self.relocate_heading_deg) and 0.0 < self.relocate_heading_deg <= 180.0):
            raise ValueError(f"relocate_heading_deg: must be in (0, 180], got {self.relocate_heading_deg}")
        for name in ("max_relaunches", "max_orbit_reflies"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name}: must be an integer >= 0, got {value}")
        if self.lost_after_s is not None and not (math.isfinite(self.lost_after_s) and self.lost_after_s > 0):
            raise ValueError(f"lost_after_s: must be > 0 or None, got {self.lost_after_s}")
        for name in ("sweep_reach_frac", "courier_reach_frac"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 < value <= 1.0):
                raise ValueError(f"{name}: must be in (0, 1], got {value}")
        self.valuation_params()  # validates valuation, cost_method, margin, n_entry

    def valuation_params(self) -> ValuationParams:
        return ValuationParams(self.valuation, self.cost_method, self.endurance_margin_s, self.n_entry)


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


def _finite(v: Sequence[float], n: int = 3) -> bool:
    try:
        return len(v) == n and all(isinstance(x, int | float) and math.isfinite(x) for x in v)
    except TypeError:
        return False


def _num(x: object) -> float | None:
    return float(x) if isinstance(x, int | float) and math.isfinite(x) else None


def _same_task(a: TaskInfo, b: TaskInfo) -> bool:
    """The cached costs of ``a`` hold for ``b`` (the same description; usually the same object)."""
    return a is b or (a.position_m == b.position_m and a.survey_radius_m == b.survey_radius_m
                      and a.survey_time_s == b.survey_time_s)


def _chunk(name: object) -> bool:
    return isinstance(name, str) and _valid_chunk(name)


@lru_cache(maxsize=4096)  # the same few ids in every message
def _valid_chunk(name: str) -> bool:
    try:
        keys.check_chunk(name)
    except keys.KeyNameError:
        return False
    return True


def task_info_fault(t: TaskInfo) -> str | None:
    """Why a task description cannot be valued or flown (None: it can)."""
    if not _chunk(t.task_id):
        return "task_id"
    if not _finite(t.position_m):
        return "position_m"
    if not (isinstance(t.sensors, frozenset) and all(isinstance(s, str) for s in t.sensors)):
        return "sensors"
    r, s = _num(t.survey_radius_m), _num(t.survey_time_s)
    if r is None or r <= 0.0:
        return "survey_radius_m"
    if s is None or s < 0.0:
        return "survey_time_s"
    return None


def _legs_fault(legs: Sequence[PlanLeg]) -> str | None:
    """What is wrong with a broadcast plan's legs (neighbours check their separation against them):
    each a finite ``(x, y, z)`` and time, in time order. One array for all legs (a plan has hundreds)."""
    if not legs:
        return None
    try:
        a = np.array([(*leg.position_m, leg.t_s) for leg in legs], dtype=float)
    except (TypeError, ValueError):
        return "plan.legs"
    if a.ndim != 2 or a.shape[1] != 4 or not bool(np.isfinite(a).all()):
        return "plan.legs"
    if bool((a[1:, 3] < a[:-1, 3]).any()):
        return "plan.legs.t_s"
    return None


def _areas_ahead(plan: VehiclePlan, progress: Progress) -> set[str]:
    """Areas (not point tasks) with a mapping line at or after ``progress``."""
    k = plan.normalise(progress).line_index
    return {str(ln.task) for ln in plan.lines[k:]
            if ln.kind == "mapping" and ln.task is not None and ln.task not in plan.point_tasks}


def _message_fault(msg: Msg) -> str | None:
    if not _chunk(msg.sender):
        return "sender"
    tasks: tuple[TaskInfo, ...] = ()
    if isinstance(msg, TaskAnnouncement):
        tasks = (msg.task,)
    elif isinstance(msg, MarketState):
        tasks = msg.tasks
        if not all(_chunk(r.task_id) for r in msg.records) or not all(_chunk(c.task_id) for c in msg.claims):
            return "task_id"
    elif isinstance(msg, Claim):
        return None if _chunk(msg.claim.task_id) else "task_id"
    elif isinstance(msg, Grant | Release | Reject):
        return None if _chunk(msg.record.task_id) else "task_id"
    elif isinstance(msg, Ack):
        return None if _chunk(msg.task_id) else "task_id"
    elif isinstance(msg, ObstacleReport):
        r = _num(msg.radius_m)
        h = msg.height_m
        if not _finite(msg.center_m) or r is None or r <= 0.0 or (h is not None and (_num(h) or -1.0) <= 0.0):
            return "obstacle"
    elif isinstance(msg, VehicleState):
        if not (_finite(msg.position_m) and _finite(msg.velocity_m_s)):
            return "state"
        rs = msg.safety_radius_m
        if rs is not None and not ((_num(rs) or -1.0) > 0.0):
            return "state.safety_radius_m"
    elif isinstance(msg, PlanSummary):
        return _legs_fault(msg.legs)
    for t in tasks:
        fault = task_info_fault(t)
        if fault is not None:
            return f"task.{fault}"
    return None


# a valuation's reason (common.valuation.unable, companion.rings) as the task ledger's reason code
_LEDGER_REASONS = {"sensor": "no_capable_vehicle", "endurance": "beyond_endurance", "finished": "recalled",
                   "no_leg": "plan_error", "behind": "plan_error", "relaunch_limit": "watchdog"}


ORBIT_DONE_FRAC = 0.95
"""The fraction of an orbit's length that, flown, is its measurement (the run report counts 95 % of the
circle): an orbit left behind earlier is flown again (``AgentParams.max_orbit_reflies``)."""

# a bid's reasons that do not pass as the vehicle flies on (a ring's deadline, no leg ahead, can)
_LASTING = frozenset({"sensor", "endurance", "finished"})


def ledger_reason(reason: str) -> str:
    """The ledger's reason code (docs/agent.md "Task ledger and invariants") for a bid's reason."""
    return _LEDGER_REASONS.get(reason, reason)


def _altitudes(v: Vehicle, plan: VehiclePlan | None) -> list[float]:
    """The orbit altitudes ``v`` flies at: its start's and its plan's navigation legs'."""
    zs = [orbit_altitude_m(v.start_m[2])]
    if plan is not None:
        zs += [orbit_altitude_m(plan.lines[i].start_m[2]) for i in plan.navigation_legs()]
    return zs


@dataclass(frozen=True)
class _Watch:
    """The watchdog of one point task: taken at ``since_s`` of flight, to be measured within ``budget_s``."""

    since_s: float
    budget_s: float


@dataclass(frozen=True)
class _Courier:
    peer: str
    until_s: float  # turn home at this time if nothing was handed over
    tasks: frozenset[str] = frozenset()  # what it carries: back once none of them is held any more


@dataclass
class _Away:
    """What a finished, airborne vehicle flies as a path (a courier's leg out, a corrected flight
    home), tracked like the mission plan so the correction can keep judging it."""

    plan: VehiclePlan
    progress: Progress
    home: bool  # it ends above home (the vehicle lands there)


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
        self._away: _Away | None = None  # finished and airborne: the path it flies (see _correct_away)
        self._held_for: str | None = None  # a relaunch waits on the ground for this neighbour to pass
        self.revision = 0
        self.auction = Auction(vehicle.id, self._bid, self.params.auction, seq_source=self._next_seq)
        self.stats = AgentStats()
        self.known_obstacles: dict[str, SeenObstacle] = {}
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
        self._order: dict[str, int] = {}  # insertion order of point tasks (sequential valuation)
        self._rem_key: tuple[int, Progress] | None = None
        self._rem: Remaining | None = None
        # task -> (the plan, index of its orbit's first line or in-leg, E once computed): _held_extra_s
        self._held_cache: dict[str, tuple[VehiclePlan, int, float | None]] = {}
        self._own: OwnState | None = None
        self._was_airborne = False
        self._finished_at: float | None = None
        self.peers: dict[str, Peer] = {}
        self._fleet_known = False  # know_fleet was called: peers is the whole fleet
        self._sweeps: dict[str, Sweep] = {}
        self._heard_at: dict[str, float] = {}  # neighbour -> when its last VehicleState arrived (own clock)
        self.deferred: dict[str, str] = {}  # key target -> the designated sweeper it is left to
        self._deferred_info: dict[str, TaskInfo] = {}
        self._courier: _Courier | None = None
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
        self._watch: dict[str, _Watch] = {}  # point task held in the plan -> its watchdog
        self._unable_said: set[tuple[str, str]] = set()  # (task, reason) already logged as ``unable``
        self._unable_now: dict[str, str] = {}  # task -> the reason of its last bid, while that is +inf
        self.unmeasurable: dict[str, str] = {}  # key target -> why no vehicle known can measure it
        self.abandoned_areas: dict[str, str] = {}  # area -> why its lines were dropped
        self._area_started: set[str] = set()  # areas whose mapping lines the vehicle has flown
        self._started_at: dict[str, float] = {}  # point task -> when its orbit started
        # losing a member (docs/agent.md "Losing a member")
        self._last_heard: dict[str, float] = {}  # peer -> when any valid message of it last arrived
        self.lost_peers: dict[str, float] = {}  # peer -> since when it is lost
        self._gone: set[str] = set()  # peers whose liveliness token is gone (peer_gone)
        # peer -> (when this vehicle last heard it, since when it has been within reach by its plan while
        # silent, whether it was within reach that long: it should have been heard)
        self._watch_silence: dict[str, tuple[float, float, bool]] = {}
        self._area_held: dict[str, float] = {}  # area task inserted into the plan -> its E (s)
        self._area_cost: dict[str, tuple[VehiclePlan, int, float, tuple[Line, ...]]] = {}
        self._standby_plan: VehiclePlan | None = None
        self._retake_s = -math.inf  # when the areas of lost members were last offered again
        self._heard_any: dict[str, float] = {}  # peer -> the latest anyone (its heard tables) heard it
        # entered area take-over -> (its member, found lost at, heard again at): trimmed by its plan
        self._trim_pending: dict[str, tuple[str, float, float]] = {}
        self._area_locked: set[str] = set()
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
        times = [p.preplan.flight_time_s for p in self.peers.values() if p.preplan is not None]
        self._fleet_finish_s = max([self.preplan.flight_time_s, *times])

    def know_areas(self, areas: Iterable[Area]) -> None:
        """The scenario's areas: turns on ring surveys (companion.rings) for the areas this vehicle maps."""
        self.areas = {a.id: a for a in areas}

    def deadline_s(self, task_id: str | None = None) -> float:
        """When the fleet is expected to finish: the latest of the pre-plan's flight times x (1 +
        ``rings.deadline_slack``) and the neighbours' announced ones (flown + remaining; the slack is not
        put on these, or a ring flown on the slack would raise every other vehicle's deadline). An
        optional task that would make this vehicle finish later is not worth its time (companion.rings).

        With ``task_id``, an optional task's deadline never drops below the one it was last found worth
        flying by: a neighbour's announced finish counts the ring it holds, so when this vehicle won
        the ring from it, that neighbour's finish (and this deadline) fell, the ring was no longer worth
        this vehicle's time, and the two traded it back and forth (safety-s87)."""
        latest = self._fleet_finish_s * (1.0 + self.params.rings.deadline_slack)
        for ps in self.neighbour_plans.values():
            latest = max(latest, ps.flown_time_s + ps.remaining_time_s)
        if task_id is not None:
            latest = max(latest, self._ring_deadlines.get(task_id, -math.inf))
        return latest

    def _ring_worth(self, task: TaskInfo, bid: Bid) -> Bid:
        """``bid`` for optional ``task`` against its deadline (:meth:`deadline_s`); a bid found worth
        flying latches that deadline for the task."""
        if self._ring_is_needed(task):
            return bid
        deadline = self.deadline_s(task.task_id)
        out = over_deadline(task, bid, deadline)
        if task.optional and out.able:
            self._ring_deadlines[task.task_id] = deadline
        return out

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

    def valuation(self, task: TaskInfo) -> Bid:
        """This vehicle's bid for ``task`` now (eqs. 3-5): held tasks against the plan without them.

        Only a fresh insertion valuation (and the ``E`` of a held task whose in-leg is being flown)
        needs the remaining plan from the vehicle's pose; everything else is cached per plan, and the
        remaining time ``P`` is the plan's length ahead over the speed (the remaining plan's own). An
        optional task (a ring survey) that would end after :meth:`deadline_s` is ``+inf``."""
        self.stats.valuations += 1
        barred = self._barred(task.task_id)
        if barred is not None:
            return unable(barred)
        if task.area_lines_m is not None:
            return self._area_valuation(task)
        view = self.own_view(task)
        if self.paused is not None and (self._released_on_pause or view.task_id not in self._held()):
            return unable("operator")
        if self._finished:
            return self._standby_valuation(view)
        if not view.optional:
            return self._valuation(view)
        if view.task_id not in self.plan.point_tasks:
            too_late = self._orbit_too_late(view, self.flown_s + self.plan.remaining_time_s(self._progress))
            if too_late is not None:
                return too_late
        if view.task_id not in self.plan.point_tasks and self._ring_nearer_peer(view) is not None:
            return unable("reach", self.flown_s + self.plan.remaining_time_s(self._progress))
        return self._ring_worth(view, self._valuation(view))

    def _orbit_too_late(self, task: TaskInfo, plan_s: float) -> Bid | None:
        """``+inf`` (reason ``deadline``) if the orbit of optional ``task`` alone, after ``plan_s`` of
        flight, already ends after :meth:`deadline_s`: a whole lap's entry pose is its exit pose, so no
        leg gets shorter and the orbit's time is a lower bound of ``E`` (most vehicles, most of the
        time, need cost no leg to say no). None if it might fit."""
        if (task.optional and plan_s + task.survey_time_s > self.deadline_s(task.task_id)
                and not self._ring_is_needed(task)):
            return unable("deadline", plan_s)
        return None

    def _ring_is_needed(self, task: TaskInfo) -> bool:
        """Ring ``task``'s area needs it to count as mapped (``companion.rings.ring_needed``), and
        ``rings.needed_past_deadline``: worth flying past the deadline."""
        if not (task.optional and self.params.rings.needed_past_deadline):
            return False
        hit = self._ring_needs.get(task.task_id)
        if hit is None:
            aid = ring_area_id(task.task_id, self.areas)
            hit = self._ring_needs[task.task_id] = ring_needed(task, self.areas.get(aid) if aid else None)
        return hit

    def _ring_nearer_peer(self, task: TaskInfo) -> str | None:
        """A peer not lost and not seen unable to fly ring ``task``, in radio reach or the ring found
        less than ``rings.reach_wait_s`` ago, that can map its area and whose ring's swath reaches more
        than ``rings.reach_tolerance_m`` nearer the obstacle than this vehicle's
        (``companion.rings.ring_reach_m``): the ring is that peer's to fly."""
        aid = ring_area_id(task.task_id, self.areas)
        area = self.areas.get(aid) if aid else None
        if area is None or task.keep_clear_m <= 0.0:
            return None
        rp = self.params.rings
        mine = ring_reach_m(task, self.vehicle, rp.clearance_m)
        unable_ = self.auction.unable_holders(task.task_id)
        waiting = self._now - task.discovered_at_s < rp.reach_wait_s
        for pid in sorted(self.peers):
            v = self.peers[pid].vehicle
            if (pid in self.lost_peers or pid in unable_ or not area.mappable_by(v)
                    or not (waiting or self.in_contact(pid))):
                continue
            if ring_reach_m(task, v, rp.clearance_m) < mine - rp.reach_tolerance_m:
                return pid
        return None

    def _valuation(self, task: TaskInfo) -> Bid:
        tid = task.task_id
        if tid in self.plan.point_tasks and tid not in self._completed and tid not in self._skip:
            if not can_sense(self.vehicle, task):
                return unable("sensor", self.flown_s + self.plan.remaining_time_s(self._progress))
            try:
                extra_s = self._held_extra_s(tid)
                later_s = self._later_s(tid)
            except PlanError:
                return unable("behind")
            total_s = self.flown_s + self.plan.remaining_time_s(self._progress)
            return held_bid(extra_s, total_s, self.vehicle, self._vparams, later_s=later_s,
                            ground_s=self.ground_s)
        if not can_sense(self.vehicle, task):
            return unable("sensor")
        orbit_at = self._orbit_at(task)
        if orbit_at is not None and self._obstructed(orbit_at):
            self._note_unable(tid)
            return unable("obstructed", self.flown_s + self.plan.remaining_time_s(self._progress))
        refresh = self.params.valuation_refresh_s
        if refresh <= 0.0:
            return value_insertion(self.remaining(), self.vehicle, task, self.flown_s, self._vparams,
                                   orbit_at=orbit_at, ground_s=self.ground_s)
        # E of a leg depends on that leg alone: the legs after the current line are costed once per
        # plan; the leg being flown (its E changes as it is flown) is costed again every ``refresh``
        plan_s = self.flown_s + self.plan.remaining_time_s(self._progress)
        k = self.plan.normalise(self._progress).line_index
        best_e, best_leg = self._best_ahead(task, k, orbit_at)
        if self.plan.lines[k].kind == "navigation":
            cur = self._leg_now.get(tid)
            # E of the leg being flown never falls as the leg is flown (from a pose further along,
            # the way to the orbit and on is at most the way from here less the stretch flown, and
            # the leg's own remaining length falls by exactly that): once it is above the best leg
            # ahead it stays there, and need not be costed again on this leg
            stale = (cur is None or cur[0] is not self.plan or cur[1] != k or not _same_task(cur[4], task)
                     or (self._now - cur[2] >= refresh and cur[3] <= best_e))
            if stale or cur is None:
                e0 = current_leg_extra_s(self.plan, self.vehicle, self._progress, task, self._vparams,
                                         exact_pose=self.params.exact_pose, orbit_at=orbit_at)
                cur = (self.plan, k, self._now, e0, task)
                self._leg_now[tid] = cur
            if cur[3] <= best_e and math.isfinite(cur[3]):
                best_e, best_leg = cur[3], k
        if best_leg is None or not math.isfinite(best_e):
            return unable("no_leg", plan_s)
        return make_bid(best_e, plan_s, best_leg, self.vehicle, self._vparams, ground_s=self.ground_s)

    def _best_ahead(
        self, task: TaskInfo, line: int, orbit_at: OrbitAt | None = None,
    ) -> tuple[float, int | None]:
        """``(E in s, line index)`` of the cheapest navigation leg after ``line`` for ``task`` (``inf``,
        None: none). The legs are costed once per plan (later lines of the same plan need a subset),
        the best one found once per line (and again once a new obstacle is known: the orbits move)."""
        hit = self._leg_costs.get(task.task_id)
        if hit is None or hit[0] is not self.plan or line < hit[1] or not _same_task(hit[5], task):
            legs_all = [i for i in self.plan.navigation_legs() if i > line]
            whole = Remaining(self.plan, 0, self.plan.line_start_pose(0))
            legs, extra = leg_extra_times_s(whole, self.vehicle, task, self._vparams, only=legs_all,
                                            orbit_at=orbit_at)
            hit = (self.plan, line, legs, extra, {}, task)
            self._leg_costs[task.task_id] = hit
        best = hit[4].get(line)
        if best is None:
            legs, extra = hit[2], hit[3]
            ahead = legs > line
            best = (math.inf, None)
            if np.any(ahead):
                j = int(np.argmin(np.where(ahead, extra, np.inf)))
                best = (float(extra[j]), int(legs[j]))
            hit[4][line] = best
        return best

    def _held_extra_s(self, tid: str) -> float:
        """``E`` of a point task in the plan (:func:`held_extra_s`). While the vehicle has not reached
        the task's in-leg, the detour's lines and the direct leg are the full plan's, so ``E`` is
        computed once per plan; on the in-leg it is from the vehicle's pose (the remaining plan).
        ``PlanError`` if the orbit is not ahead."""
        line = self.plan.normalise(self._progress).line_index
        hit = self._held_cache.get(tid)
        if hit is None or hit[0] is not self.plan:
            idx = self.plan.task_lines(tid)
            first = detour_start(self.plan.lines, idx[0]) if len(idx) == 1 else -1
            hit = (self.plan, first, None)
            self._held_cache[tid] = hit
        plan, first, extra = hit
        if first <= line:
            return held_extra_s(self.remaining(), self.vehicle, tid, self._vparams.method)
        if extra is None:
            whole = Remaining(plan, 0, plan.line_start_pose(0))
            extra = held_extra_s(whole, self.vehicle, tid, self._vparams.method)
            self._held_cache[tid] = (plan, first, extra)
        return extra

    def standby_plan(self) -> VehiclePlan:
        """What a finished vehicle would fly: one zero-length navigation line at its start pose (home),
        into which a task is inserted as ``home -> orbit -> home``."""
        v = self.vehicle
        home: Vec3 = (float(v.start_m[0]), float(v.start_m[1]), float(v.start_m[2]))
        line = Line("navigation", None, home, home, v.start_heading_rad, v.start_heading_rad, None, 0.0)
        return VehiclePlan(self.id, (line,), self.plan.speed_m_s)

    def _standby_valuation(self, task: TaskInfo) -> Bid:
        """A finished vehicle bids as if sent out again from home: ``E`` of ``home -> orbit -> home`` and
        ``P`` = the time since the start (its mission time grows from now on if it goes)."""
        if self._recalled or self._relaunch_blocked():
            return unable("finished")
        barred = self._barred(task.task_id)
        if barred is not None:
            return unable(barred)
        if not can_sense(self.vehicle, task):
            return unable("sensor")
        task = self.own_view(task)
        too_late = self._orbit_too_late(task, self.flown_s)
        if too_late is not None:
            return too_late
        rem = remaining_plan(self.standby_plan(), self.vehicle, Progress(0, 0.0), exact_pose=False)
        bid = value_insertion(rem, self.vehicle, task, self.flown_s, self._vparams,
                              orbit_at=self._orbit_at(task), ground_s=self.ground_s)
        if bid.reason == "obstructed":
            self._note_unable(task.task_id)
        return self._ring_worth(task, bid)

    def _later_s(self, tid: str) -> float:
        """Extra time of the point tasks inserted after ``tid`` (sequential valuation, docs/agent.md)."""
        if not self.params.sequential_prices:
            return 0.0
        mine = self._order.get(tid, 0)
        total = 0.0
        for other in self.plan.point_tasks - self._completed - self._skip - {tid}:
            if self._order.get(other, 0) > mine:
                try:
                    total += self._held_extra_s(other)
                except PlanError:
                    continue
        for aid, extra in self._area_held.items():  # area tasks taken over later (losing a member)
            if aid not in self._completed and self._order.get(aid, 0) > mine:
                total += extra
        return total

    def _barred(self, tid: str) -> str | None:
        """Why this vehicle bids ``+inf`` for ``tid`` whatever the geometry (None: it values it): it
        released the task before, or it is finished and was sent out for it ``max_relaunches`` times."""
        why = self.released.get(tid)
        if why is None and self._finished and self._relaunches[tid] >= self.params.max_relaunches:
            why = "relaunch_limit"
        return why

    def _bid(self, task: TaskInfo) -> float:
        try:
            bid = self.valuation(task)
        except Exception as exc:  # noqa: BLE001 - a bad task must not stop the market
            self.stats.valuation_errors += 1
            self._log("valuation_error", task.task_id, error=f"{type(exc).__name__}: {exc}")
            return math.inf
        if bid.able:
            self._unable_now.pop(task.task_id, None)
        else:
            self._unable_now[task.task_id] = bid.reason
            self._say_unable(task.task_id, bid.reason)
        return bid.value_s

    def _say_unable(self, tid: str, why: str) -> None:
        """Log ``unable`` (this vehicle valued ``tid`` and cannot fly it) once per task and reason."""
        reason = ledger_reason(why or "plan_error")
        if (tid, reason) in self._unable_said:
            return
        self._unable_said.add((tid, reason))
        self._log("unable", tid, reason=reason, detail=why)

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
        commands.extend(self._read_inbox(inbox))
        self._check_lost()
        self._give_back_to_flying_origins()
        outbox.extend(self._sense(observations))
        if self._orbits_stale:
            self._recheck_orbits()
        self._handle_auction_events()
        self._execute()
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
        if not self._finished and (at_end or landed or low):
            self._finished = True
            self._finished_at = self._now
            commands.append(ReturnHome())
            self._last_plan_s = -math.inf  # neighbours hear of the flight home at once
            self._log("finished", self.id, flight_time_s=self.flown_s, plan_time_s=self.plan.flight_time_s,
                      remaining_m=self.plan.remaining_length_m(self._progress), landed=landed,
                      **({"reason": "beyond_endurance"} if low else {}))
            if not at_end:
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

    def correct_trajectory(self, now: float, observations: Observations) -> list[Command]:
        """Joint trajectory correction (Alg. 2, :mod:`companion.correction`; off with
        ``AgentParams(correction=False)``).

        The plan ahead is judged against ``known_obstacles`` and, time-aligned, against
        ``neighbour_plans``; while it is unsafe the plan is replaced every step by the optimiser's safe
        sequence, a Dubins path and the plan from the re-join point, and once a re-join is safe by the
        optimiser's first step, the Dubins path and the plan. Each replacement is flown as a new
        ``FollowPath`` (revision + 1) and published (``PlanSummary``) at once, so neighbours see it.
        """
        if not self.params.correction or self.holding or not _finite(observations.own.position_m):
            return []
        relaid = self._relayout()
        cmds: list[Command] = [] if relaid is None else [relaid]
        self.corrector.optional_tasks = frozenset(t for t in self.plan.point_tasks if self._optional(t))
        try:
            out = self.corrector.step(now, observations.own, self.plan, self._progress,
                                      list(self.known_obstacles.values()), self.neighbours,
                                      self.neighbour_plans)
        except (PlanError, ValueError) as exc:  # a geometry it cannot lay: keep the plan, say so
            self.stats.plan_errors += 1
            self._log("correction_error", self.id, error=f"{type(exc).__name__}: {exc}")
            return cmds
        for kind, ident, data in out.events:
            self._log(kind, ident, **data)
            if kind == "correction_started":
                self._correcting_for = ident
            if kind == "detour":
                self._start_ring(ident, data.get("uncovered_mapping_m"), data.get("task"))
            elif kind == "correction_gave_up":
                self._start_ring(ident, data.get("skipped_mapping_m"), data.get("task"))
            elif kind == "correction_done":
                self._start_ring(str(data.get("cause")), data.get("skipped_mapping_m"), data.get("task"))
        if out.plan is None:
            return cmds
        # an area the replacement leaves out is abandoned for what the correction avoids: a keep-out,
        # or (a neighbour) a stretch of its lines skipped to keep the separation
        cause = self._correcting_for
        why = "skipped_line" if cause is not None and cause in self.peers else "keep_out"
        return [self._fly(out.plan, out.progress, why, refly_lines=True)]

    def _departure_held(self, plan: VehiclePlan) -> bool:
        """A relaunch from the ground waits while a neighbour's predicted track crosses its departure
        (:func:`companion.correction.departure_conflict`; event ``relaunch_held`` once per neighbour
        waited for): airborne, it could give way; on the ground it cannot."""
        own = self._own
        if not self.params.correction or own is None or own.airborne:
            return False
        hit = departure_conflict(self.vehicle, plan, self._now, self.neighbours, self.neighbour_plans,
                                 self.params.correction_params)
        if hit is None:
            self._held_for = None
            return False
        if hit[0] != self._held_for:
            self._held_for = hit[0]
            self._log("relaunch_held", hit[0], in_s=hit[1])
        return True

    def _correct_away(self, now: float, observations: Observations) -> list[Command]:
        """The correction of a finished, airborne vehicle's flight (docs/safety.md "After the mission"):
        a courier's leg out, or the flight home, which is the autopilot's return-to-launch predicted by
        :meth:`_return_legs` until a correction replaces it by a path (flown as a ``FollowPath`` that
        ends above home, where the vehicle lands). Not while told to land, recalled by the operator
        (the ground station's return is flown as commanded), held or paused."""
        own = observations.own
        if (not self.params.correction or self.holding or self.paused is not None or self._landing
                or self._recalled or not own.airborne or not _finite(own.position_m)):
            return []
        away = self._away
        if away is not None:
            pa, _ = locate_offset(away.plan, own.position_m, away.progress,
                                  behind_m=self.params.locate_behind_m, ahead_m=self.params.locate_ahead_m)
            if away.plan.distance_m(pa) > away.plan.distance_m(away.progress):
                away.progress = pa
            if away.plan.remaining_length_m(away.progress) <= self.params.finish_tolerance_m:
                self._away = None  # flown: a courier loiters there; home: the autopilot's return lands it
                return [ReturnHome()] if away.home else []
            plan, progress, home = away.plan, away.progress, away.home
        elif self._courier is not None:
            return []  # loitering at the rendezvous
        else:
            legs = self._return_legs(own)
            flight = None if legs is None else flight_plan(self.id, [lg.position_m for lg in legs],
                                                           self.vehicle.speed_m_s, self.vehicle.start_m)
            if flight is None:
                return []
            plan, progress, home = flight, Progress(0, 0.0), True
        try:
            out = self.corrector.step(now, own, plan, progress, list(self.known_obstacles.values()),
                                      self.neighbours, self.neighbour_plans)
        except (PlanError, ValueError) as exc:
            self.stats.plan_errors += 1
            self._log("correction_error", self.id, error=f"{type(exc).__name__}: {exc}")
            return []
        for kind, ident, data in out.events:
            self._log(kind, ident, **data)
        if out.plan is None:
            return []
        at = out.progress if out.progress is not None else out.plan.normalise(progress)
        self._away = _Away(out.plan, at, home)
        self.revision += 1
        self._last_plan_s = -math.inf  # publish the new flight this step
        k = self._away.progress.line_index
        return [FollowPath(out.plan.lines[k:], self.revision)]

    def _fly(self, plan: VehiclePlan, progress: Progress | None, reason: str = "keep_out",
             refly_lines: bool = False) -> FollowPath:
        """Replace the plan by ``plan`` (``progress`` on it, or the current one normalised) and fly
        it: a new revision, published at once. With ``refly_lines`` (a correction's replacement) the
        mapping lines it passes over are flown again later (:meth:`_refly_skipped_lines`); an area whose
        lines it leaves out all the same is abandoned (``reason``)."""
        before, before_at = self.plan, self._progress
        self.plan = plan
        self._progress = progress if progress is not None else plan.normalise(self._progress)
        self._rem = None
        self._disturbed |= before.point_tasks
        if refly_lines:
            self._refly_skipped_lines(before, before_at)
        self._abandon_areas(before, before_at, reason)
        self._refly_skipped_orbits(before, before_at)
        self.revision += 1
        self._last_plan_s = -math.inf  # publish the new plan this step
        return FollowPath(self.remaining().plan.lines, self.revision)

    def _refly_skipped_orbits(self, before: VehiclePlan, before_at: Progress) -> None:
        """Point task orbits (key targets and ring surveys) that were ahead in ``before`` (at
        ``before_at``, less than ``ORBIT_DONE_FRAC`` of them flown) and that the plan now in force leaves
        behind its progress or out (a correction re-joined past the orbit being flown, or past a ring it
        may skip): the stub flown of each becomes navigation,
        the orbit is inserted again ahead (event ``orbit_skipped``, then ``inserted``), at most
        ``max_orbit_reflies`` times per task; past that, or if it no longer fits, it is released."""
        if self.params.max_orbit_reflies <= 0:
            return
        at = self._progress.line_index
        done = self._completed | self._skip | set(self.released) | set(self.unmeasurable)
        skipped = []
        for tid in sorted(before.point_tasks - done):
            old = before.task_lines(tid)
            if len(old) != 1 or old[0] < before_at.line_index:
                continue
            k = old[0]
            length = float(before.lines[k].length_m)
            flown = before_at.along_m if k == before_at.line_index else 0.0
            if length > 0.0 and flown >= ORBIT_DONE_FRAC * length:
                continue
            if any(j >= at for j in self.plan.task_lines(tid)):
                continue  # still ahead: not skipped
            skipped.append((tid, flown / length if length > 0.0 else 0.0))
        for tid, frac in skipped:
            self._refly(tid, frac)

    def _refly_skipped_lines(self, before: VehiclePlan, before_at: Progress) -> None:
        """Mapping lines ahead in ``before`` (at ``before_at``) that the plan now in force passes over
        (:func:`companion.skipped.skipped_lines`: a swath's length or more of a line the path ahead no
        longer covers) and that keep ``R^s`` +
        the correction's margin from every known obstacle (a keep-out does not cut them) are flown again
        before the way home (event ``lines_skipped`` {lines, skipped_m, reflown, count}, then
        ``inserted`` {task_kind: area}), at most ``max_orbit_reflies`` times per area and only while the
        endurance allows; otherwise they stay unflown (``reflown`` 0, ``why``)."""
        if self.params.max_orbit_reflies <= 0 or not self.areas:
            return
        mine = [a.id for a in self.areas.values() if a.mappable_by(self.vehicle)]
        swath_m = self.vehicle.swath_width_m
        found = skipped_lines(before, before_at, self.plan, self._progress, 0.5 * swath_m, swath_m, mine)
        if not found:
            return
        obs = self._obstacle_set or ObstacleSet.of(list(self.known_obstacles.values()))
        need = self.vehicle.safety_radius_m + self.params.correction_params.margin_m
        for aid, got in found.items():
            self._line_reflies[aid] += 1
            n, count = len(got), self._line_reflies[aid]
            skipped_m = round(sum(m for _, m in got), 1)
            lines = clear_lines([ln for ln, _ in got], obs, need, self.params.step_m)
            laid = with_lines_before_home(self.plan, self._progress, self.vehicle, aid, lines,
                                          self.params.step_m)
            why = ("keep_out" if not lines else "max_reflies" if count > self.params.max_orbit_reflies
                   else None)
            if why is None and laid is not None:
                extra_s = laid[0].remaining_time_s(laid[1]) - self.plan.remaining_time_s(self._progress)
                plan_s = self.flown_s + self.plan.remaining_time_s(self._progress)
                bid = make_bid(extra_s, plan_s, len(self.plan.lines) - 1, self.vehicle, self._vparams,
                               ground_s=self.ground_s)
                why = None if bid.able else ledger_reason(bid.reason or "endurance")
            if why is not None or laid is None:
                self._log("lines_skipped", aid, lines=n, skipped_m=skipped_m, reflown=0, count=count,
                          why=why or "plan_error")
                continue
            self.plan, self._progress = laid
            self._rem = None
            self._log("lines_skipped", aid, lines=n, skipped_m=skipped_m, reflown=len(lines), count=count)
            self._log("inserted", aid, task_kind="area", lines=len(lines), extra_s=extra_s, added_s=extra_s,
                      refly=True)

    def _refly(self, tid: str, flown_frac: float) -> None:
        """The orbit of key target ``tid`` was left less than ``ORBIT_DONE_FRAC`` flown: its lines in
        the plan (the stub flown) become navigation leading on, and it is inserted again ahead (event
        ``orbit_skipped``, then ``inserted``), or released past ``max_orbit_reflies`` or if it no
        longer fits."""
        lines = list(self.plan.lines)
        for i in range(len(lines) - 1, -1, -1):  # the stubs flown lead on to what follows them
            if lines[i].task == tid:
                nxt = lines[i + 1].task if i + 1 < len(lines) else None
                lines[i] = replace(lines[i], kind="navigation", task=nxt)
        self._set_plan(replace(self.plan, lines=tuple(lines), point_tasks=self.plan.point_tasks - {tid}))
        self._started.discard(tid)
        self._started_at.pop(tid, None)
        self._reflies[tid] += 1
        self._log("orbit_skipped", tid, flown_frac=round(flown_frac, 3), count=self._reflies[tid])
        info = self.auction.task(tid)
        if info is None:
            return
        bid = self.valuation(self.own_view(info))
        if self._reflies[tid] > self.params.max_orbit_reflies or not bid.able:
            why = self._failure_reason(tid) if bid.able else ledger_reason(bid.reason or "plan_error")
            self._release(tid, why)
            return
        self._watch.pop(tid, None)  # a new orbit: its own watchdog budget
        if not self._insert(info) and tid not in self.released:
            self._release(tid, self._failure_reason(tid))

    def _orbit_short(self, tid: str, k: int) -> float | None:
        """The fraction of its survey flown, if the orbit of ``tid`` (line ``k``, now behind the
        progress), in a plan replaced since it was inserted, was less than ``ORBIT_DONE_FRAC`` of it:
        the line is shorter than the survey (a detour or re-join cut it), or the progress left it
        sooner than the survey time less one cycle (it ran ahead along the circle while the vehicle
        flew a detour inside it), else None."""
        info = self.auction.task(tid)
        if (info is None or self.params.max_orbit_reflies <= 0 or self._optional(tid)
                or tid not in self._disturbed):
            return None  # only a plan replacement (a correction's detour or re-join) cuts an orbit
        need_s = self.own_view(info).survey_time_s
        if need_s <= 0.0:
            return None
        got_s = float(self.plan.lines[k].length_m) / self.plan.speed_m_s
        if tid in self._started_at:
            got_s = min(got_s, self._now - self._started_at[tid] + self.params.cycle_period_s)
        return got_s / need_s if got_s < ORBIT_DONE_FRAC * need_s else None

    def _relayout(self) -> FollowPath | None:
        """On the way to an area whose planned lines pass inside ``R^s`` + margin of a known obstacle:
        lay it again if another layout flies clear enough to be worth it (companion.relayout), once per
        area and set of known obstacles. The new revision to fly, if the plan changed."""
        rp = self.params.relayout
        if not (rp.enabled and self.areas and self.known_obstacles) or self.corrector.active:
            return None
        p = self.plan.normalise(self._progress)
        block = area_block(self.plan, p.line_index)
        if block is None:
            return None
        in_leg, end = block
        area = self.areas.get(str(self.plan.lines[in_leg + 1].task))
        if area is None or not area.mappable_by(self.vehicle):
            return None
        key = (area.id, frozenset(self.known_obstacles))
        if key in self._relaid:
            return None
        self._relaid.add(key)
        obs = ObstacleSet.of(list(self.known_obstacles.values()))
        need = self.vehicle.safety_radius_m + self.params.correction_params.margin_m
        planned = self.plan.lines[in_leg + 1:end + 1]
        if unsafe_length_m(planned, obs, need, rp.sample_step_m) <= 0.0:
            return None
        here = current_pose(self.plan, self.vehicle, p)
        out_leg = self.plan.lines[end + 1]
        found = best_layout(area, self.vehicle, (*here.xyz, here.heading_rad), planned,
                            (*out_leg.end_m, out_leg.end_heading_rad), obs, need, rp)
        if found is None:
            return None
        try:
            new = replace_area_lines(self.plan, self.vehicle, in_leg, end, found.lines, p,
                                     step_m=self.params.step_m)
        except PlanError as exc:
            self.stats.plan_errors += 1
            self._log("relayout_failed", area.id, error=str(exc))
            return None
        self._log("relayout", area.id, sweep_angle_deg=found.sweep_angle_deg, unsafe_m=found.unsafe_m,
                  planned_unsafe_m=found.planned_unsafe_m, gain_m=found.planned_score_m - found.score_m)
        return self._fly(new, new.normalise(p), "skipped_line")

    def _start_ring(self, obstacle_id: str, lost: object, area_id: object) -> None:
        """A detour (or an optimiser episode) round ``obstacle_id`` that left ``lost`` m of area
        ``area_id``'s mapping lines unmapped: start the ring survey round it for that area
        (companion.rings), once per area and obstacle."""
        rp = self.params.rings
        ob = self.known_obstacles.get(obstacle_id)
        if not (rp.enabled and ob is not None and isinstance(lost, float | int)
                and lost >= rp.min_uncovered_m):
            return
        # the area the event names is the one the conflict was on; a detour on the leg into it may have
        # cut the end of the area before, so the nearest of this vehicle's areas to the obstacle wins
        mine = dict.fromkeys([str(area_id), *(ln.task for ln in self.preplan.lines if ln.kind == "mapping")])
        best: tuple[float, TaskInfo, Area] | None = None
        for aid in mine:
            area = self.areas.get(str(aid))
            if area is None or not area.mappable_by(self.vehicle):
                continue
            info = ring_task(area, ob, self.vehicle, self._now, rp)
            if info is None:
                continue
            d = polygon_distance_m(area.polygon_m, ob.center_m)
            if best is None or d < best[0]:
                best = (d, info, area)
        if best is None or best[1].task_id in self.auction.known_tasks():
            return
        _, info, area = best
        self._log("found_ring", info.task_id, obstacle=ob.id, area=area.id, uncovered_m=float(lost),
                  radius_m=info.survey_radius_m)
        self.auction.on_discover(info, self._now)
        self._urgent = True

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
        if not _finite(own.position_m):
            self.stats.malformed["own_state"] += 1
            return
        dt = 0.0 if self._last_now is None else max(self._now - self._last_now, 0.0)
        self._last_now = self._now
        ahead = max(self.params.locate_ahead_m, 3.0 * self.plan.speed_m_s * dt)
        p, offset = locate_offset(self.plan, own.position_m, self._progress,
                                  behind_m=self.params.locate_behind_m, ahead_m=ahead)
        x = np.asarray(own.position_m, dtype=float)
        if self._relocate_all:  # restored from a journal: the vehicle flew on while nobody watched
            self._relocate_all = False
            near = self.params.relocate_offset_m
            near = 0.5 * self.vehicle.turn_radius_m + 30.0 if near is None else near
            s0 = self.plan.distance_m(self._progress)
            found = find_ahead(self.plan, x, own.heading_rad, s0, self.plan.length_m, max_offset_m=near,
                               max_turn_rad=math.radians(self.params.relocate_heading_deg))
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
                           max_turn_rad=math.radians(self.params.relocate_heading_deg))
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

    def _read_inbox(self, inbox: Sequence[object]) -> list[Command]:
        commands: list[Command] = []
        for raw in inbox:
            self.stats.messages_in += 1
            msg: object = raw
            if isinstance(raw, bytes | bytearray | memoryview | str):
                msg = self._decoder.decode(raw)
                if msg is None:
                    self._malformed("decode", self._decoder.last_error or "")
                    continue
            if not isinstance(msg, _ALL_TYPES):
                self._malformed("type", type(raw).__name__)
                continue
            try:
                fault = _message_fault(msg)
                if fault is not None:
                    self._malformed(fault, f"{type(msg).__name__} from {getattr(msg, 'sender', '?')}")
                    continue
                if msg.sender == self.id:
                    continue
                commands.extend(self._dispatch(msg))
            except Exception as exc:  # noqa: BLE001 - nothing from the radio may crash the agent
                self._malformed("error", f"{type(exc).__name__}: {exc}")
        return commands

    def _malformed(self, reason: str, detail: str) -> None:
        self.stats.malformed[reason] += 1
        self.stats.last_malformed = f"{reason}: {detail}"

    def _dispatch(self, msg: Msg) -> list[Command]:
        if msg.sender != self.id and (msg.sender in self.peers or not self._fleet_known) \
                and not isinstance(msg, PrePlan | GcsCommand):
            self._last_heard[msg.sender] = self._now
        if isinstance(msg, _MARKET_TYPES):
            self.auction.on_message(msg, self._now)
        elif isinstance(msg, VehicleState):
            cur = self.neighbours.get(msg.sender)
            if cur is None or msg.t_s >= cur.t_s:
                self.neighbours[msg.sender] = msg
            self._heard_at[msg.sender] = self._now
        elif isinstance(msg, PlanSummary):
            cur_plan = self.neighbour_plans.get(msg.sender)
            if cur_plan is None or (msg.plan_rev, msg.sent_s) >= (cur_plan.plan_rev, cur_plan.sent_s):
                self.neighbour_plans[msg.sender] = msg
        elif isinstance(msg, ObstacleReport):
            if msg.obstacle_id not in self.known_obstacles:
                ob = SeenObstacle(msg.obstacle_id, msg.center_m, msg.radius_m, msg.height_m)
                self.known_obstacles[msg.obstacle_id] = ob
                self.obstacle_sources[msg.obstacle_id] = msg.sender
                self._obstacles_changed()
                self._log("heard_obstacle", msg.obstacle_id, source=msg.sender)
        elif isinstance(msg, GcsCommand):
            return self._gcs(msg)
        else:
            self.stats.ignored += 1
        return []

    def _gcs(self, msg: GcsCommand) -> list[Command]:
        if msg.target is not None and msg.target != self.id:
            return []
        self._log("gcs_command", msg.command, sender=msg.sender)
        if msg.command == "relaunch":
            self._approve(msg)
            return []
        if msg.command == "hold" and not self._finished:
            self.holding = True
            return [Hold("ground station")]
        if msg.command == "resume" and self.paused is not None:
            if msg.target != self.id:
                return []  # the operator took this vehicle over: only a resume naming it hands it back
            self._log("operator_resume", self.id, mode=self.paused)
            self.paused = None
            self.holding = False
            self._released_on_pause = False
            self._urgent = True  # re-price what it still holds now
            if not self._finished:
                self._plan_changed = True  # a fresh FollowPath from here
            return []
        if msg.command == "resume" and self.holding and not self._finished:
            self.holding = False
            self._plan_changed = True  # a fresh FollowPath from here
        if msg.command in ("return", "land") and not self._recalled:
            was_finished = self._finished
            self._finished = self._recalled = True
            self._approved = False
            self._log("finished", self.id, flight_time_s=self.flown_s, reason=f"gcs {msg.command}")
            if not was_finished:
                self._drop_plan("recalled")
            self._landing = msg.command == "land"
            self._last_plan_s = -math.inf  # neighbours hear of the flight home (or its end) at once
            return [Land("ground station") if msg.command == "land" else ReturnHome("ground station")]
        return []

    def _held(self) -> set[str]:
        return set(self.auction.held_tasks()) - self._completed

    @property
    def awaiting_approval(self) -> bool:
        """Finished, holding a task a relaunch would fly, and waiting for the ground station's approval
        (``AgentParams.relaunch_needs_approval``; ``VehicleState.awaiting_approval``)."""
        return bool(self._awaiting)

    def _approve(self, msg: GcsCommand) -> None:
        """A ground-station ``relaunch``: this finished vehicle may be sent out again once (event
        ``relaunch_approved``). Ignored (``relaunch_approval_ignored`` {reason}) without
        ``allow_relaunch``, after a ground-station return, and while the vehicle flies its mission: an
        approval is for a vehicle whose plan is over."""
        why = None
        if not self.params.allow_relaunch:
            why = "relaunch_not_allowed"
        elif self._recalled:
            why = "recalled"
        elif not self._finished:
            why = "on_mission"
        if why is not None:
            self._log("relaunch_approval_ignored", self.id, reason=why, sender=msg.sender)
            return
        if self._approved:
            return  # a repeat of the same approval
        self._approved = True
        self._urgent = True  # reconcile now: what waited goes
        self._log("relaunch_approved", self.id, sender=msg.sender, tasks=sorted(self._awaiting),
                  waited_s=round(self._now - min(self._awaiting.values()), 3) if self._awaiting else 0.0)

    def _approval_timeouts(self) -> None:
        """A task that waited ``approval_wait_s`` for the ground station's approval of a relaunch goes
        back to the market (``released``, reason ``not_approved``): it is not stranded on a vehicle
        that cannot go."""
        if not self._awaiting:
            return
        held = self._held()
        for tid in sorted(self._awaiting):
            since = self._awaiting[tid]
            if tid not in held or not self._finished or self._recalled:
                del self._awaiting[tid]
            elif self._now - since >= self.params.approval_wait_s:
                del self._awaiting[tid]
                self._release(tid, "not_approved", waited_s=round(self._now - since, 3))
        if not self._awaiting:
            self._awaiting_said = False

    def _relaunch_blocked(self) -> bool:
        """Finished and on the ground after flying, and relaunch is not allowed."""
        own = self._own
        return (not self.params.allow_relaunch and self._was_airborne and own is not None
                and not own.airborne)

    def operator_override(self, now: float, mode: str) -> None:
        """The operator (or the autopilot's failsafe) took the vehicle into ``mode``: the agent stops
        commanding it (every command of :meth:`step` is dropped until a ground-station ``resume``), bids
        for nothing new and, returning or landing, gives its held key targets back to the market
        (``released``, reason ``recalled``) so others can win them. docs/companion.md."""
        self._now = max(self._now, float(now))
        if self.paused is not None:
            return
        self.paused = mode
        self._log("operator_override", self.id, mode=mode)
        if mode in RECALL_MODES:
            self._released_on_pause = True
            for tid in sorted(self._held()):
                if self.auction.release(tid, self._now):
                    self._log("released", tid, reason="recalled")
            ahead = _areas_ahead(self.plan, self._progress) - set(self.abandoned_areas)
            self._hand_areas_on(ahead, "recalled")
        self._urgent = True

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
            ok = _chunk(ob.id) and _finite(ob.center_m) and (_num(ob.radius_m) or 0.0) > 0.0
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
                self._log("won", ev.task_id, price_s=_num(ev.price_s))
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
        if self._finished and not self._relaunch(held):
            return
        for tid in sorted(held - self.plan.point_tasks - self._completed - set(self._area_held)):
            info = self.auction.task(tid)
            if info is None or self.auction.status(tid) != "open":
                continue
            if info.area_lines_m is not None and self._flew_own_area(info.task_id):
                self.auction.complete(info.task_id, self._now)  # already mapped: done, nobody flies it again
                self._completed.add(info.task_id)
                self._urgent = True
                self._log("mapped_area", info.task_id, flown_before=True)
            elif info.area_lines_m is not None and info.task_id in _areas_ahead(self.plan, self._progress):
                self._area_held[info.task_id] = 0.0  # its own pre-planned lines: held as they are
                self._log("inserted", info.task_id, task_kind="area", lines=0, own=True)
            elif info.area_lines_m is not None:
                self._insert_area(info)
            else:
                self._insert(info)

    def _relaunch(self, held: set[str]) -> bool:
        """A finished vehicle that holds a task it can fly is sent out again: its plan becomes
        ``home -> orbit -> home`` (more held tasks are inserted into it as usual). True if it went."""
        if self._recalled:
            return False
        for tid in sorted(held - self._completed):
            info = self.auction.task(tid)
            if info is None or self.auction.status(tid) != "open" or self._barred(tid) is not None:
                continue
            if info.area_lines_m is not None:
                if self._relaunch_area(info):
                    return True
                continue
            info = self.own_view(info)
            bid = self._standby_valuation(info)
            if not bid.able or bid.leg_index is None:
                continue
            if self.params.relaunch_needs_approval and not self._approved:
                self._awaiting.setdefault(tid, self._now)  # on the ground until the ground station says go
                continue
            standby = self.standby_plan()
            orbit = self._insertion_orbit(standby, info, bid.leg_index, None)
            if orbit is None:
                continue
            centre, radius, altitude = orbit
            try:
                new = insert_point_task(
                    standby, self.vehicle, tid, centre, radius, info.survey_time_s, bid.leg_index, None,
                    step_m=self.params.step_m, n_entry=self.params.n_entry, altitude_m=altitude,
                )
            except PlanError as exc:
                self.stats.plan_errors += 1
                self._log("insert_failed", tid, error=str(exc))
                self._release(tid, "plan_error")
                continue
            if len(new.task_lines(tid)) != 1:  # a flight out that cannot measure it: none
                self.stats.plan_errors += 1
                self._log("plan_error", tid, error=f"{len(new.task_lines(tid))} orbit lines in the relaunch")
                self._release(tid, "plan_error")
                continue
            if self._departure_held(new):
                return False  # on the ground until the way out is clear; tried again next step
            self._begin_relaunch(tid)
            self._order[tid] = max(self._order.values(), default=0) + 1
            self._set_plan(new)
            self.stats.insertions += 1
            self._log("relaunched", tid, bid_s=bid.value_s, extra_s=bid.extra_s, added_s=new.flight_time_s,
                      relaunches=self._relaunches[tid])
            self._log("inserted", tid, leg=0, bid_s=bid.value_s, extra_s=bid.extra_s,
                      added_s=new.flight_time_s)
            self._watch.pop(tid, None)  # a new flight out: its own budget (bounded by max_relaunches)
            self._watch_task(tid, 0.0, bid.extra_s)
            return True
        if self._awaiting and not self._awaiting_said:
            self._awaiting_said = True
            self._log("relaunch_awaiting_approval", self.id, tasks=sorted(self._awaiting),
                      wait_s=self.params.approval_wait_s)
        return False

    def _standby(self) -> VehiclePlan:
        """:meth:`standby_plan`, one object (area bids are cached against the plan they price)."""
        if self._standby_plan is None:
            self._standby_plan = self.standby_plan()
        return self._standby_plan

    def _relaunch_area(self, info: TaskInfo) -> bool:
        """A finished vehicle holding an area task (a lost member's lines) is sent out again for it: its
        plan becomes ``home -> lines -> home`` (event ``relaunched`` {task_kind: area}). True if it went."""
        aid = info.task_id
        if self._flew_own_area(aid):
            return False
        extra, block = self._area_cost_of(info, self._standby())
        if not block or not math.isfinite(extra):
            return False
        if self.params.relaunch_needs_approval and not self._approved:
            self._awaiting.setdefault(aid, self._now)  # on the ground until the ground station says go
            return False
        new = self._with_area(info, self._standby())
        if new is None or self._departure_held(new):
            return False  # on the ground until the way out is clear; tried again next step
        self._begin_relaunch(aid)
        self._log("relaunched", aid, task_kind="area", extra_s=extra, relaunches=self._relaunches[aid])
        return self._insert_area_into(info, self._standby())

    def _begin_relaunch(self, tid: str) -> None:
        """A finished vehicle goes out again for task ``tid``: one relaunch counted, the approval spent
        (one approval, one relaunch), no longer finished, couriering or flying a path of its own, its
        progress at the start of the plan it is about to get (it may still be on the ground this step)."""
        self._relaunches[tid] += 1
        self._approved = False
        self._awaiting.clear()
        self._awaiting_said = False
        self._finished = False
        self._finished_at = None
        self._courier = None
        self._away = None
        self._was_airborne = False
        self._progress = Progress(0, 0.0)
        self._fix_t = None

    # ------------------------------------------------------------------------------ task ledger

    def _release(self, tid: str, reason: str, **data: object) -> bool:
        """Give held point task ``tid`` back to the market (event ``released``): it is held at ``+inf``
        until an able vehicle claims it, this vehicle never bids for it again, and its orbit leaves the
        plan. True if the task is out of the plan."""
        if tid in self.released or tid in self._completed:
            return tid not in self.plan.point_tasks
        self.released[tid] = reason
        self._watch.pop(tid, None)
        self._locked.discard(tid)
        self._urgent = True
        self._log("released", tid, reason=reason, **data)
        self.auction.release(tid, self._now)
        if tid in self.plan.point_tasks and tid not in self._skip and len(self.plan.task_lines(tid)) == 1:
            return self._remove(tid, reason)
        return tid not in self.plan.point_tasks

    def _failure_reason(self, tid: str) -> str:
        """``obstructed`` if the orbit ``tid`` asks for passes within ``R^s`` of a known obstacle (the
        trajectory correction cuts such an orbit), else ``plan_error``."""
        info = self.auction.task(tid)
        if info is None or not self.known_obstacles:
            return "plan_error"
        info = self.own_view(info)
        r = orbit_radius_m(self.vehicle, info.survey_radius_m)
        a = np.linspace(0.0, 2.0 * math.pi, 72, endpoint=False)
        x, y, z = (float(c) for c in info.position_m)
        alt = float(self.plan.xyz_at(self._progress)[2]) if info.keep_clear_m <= 0.0 else z
        ring = np.column_stack([x + r * np.cos(a), y + r * np.sin(a), np.full(a.shape, alt)])
        clear = ObstacleSet.of(list(self.known_obstacles.values())).clearance(ring)
        return "obstructed" if float(np.min(clear)) < self.vehicle.safety_radius_m else "plan_error"

    def _watch_task(self, tid: str, remaining_s: float, extra_s: float) -> None:
        """Start the watchdog of ``tid`` as it is taken (kept while it stays held): its budget is
        ``(1 + watchdog_slack) x (remaining_s + extra_s) + watchdog_margin_s`` of flight."""
        if tid in self._watch or not self.params.watchdog:
            return
        extra = extra_s if math.isfinite(extra_s) else 0.0
        budget = (1.0 + self.params.watchdog_slack) * (remaining_s + extra) + self.params.watchdog_margin_s
        self._watch[tid] = _Watch(self.flown_s, budget)

    def _watchdog(self) -> None:
        """Release (reason ``watchdog``) each watched task not measured within its budget."""
        for tid in sorted(self._watch):
            w = self._watch[tid]
            if tid in self._completed or tid not in self.plan.point_tasks:
                if tid in self._completed:
                    del self._watch[tid]
                continue
            spent = self.flown_s - w.since_s
            if spent <= w.budget_s or (self.auction.is_locked(tid) and tid in self._started):
                continue
            self._log("watchdog", tid, extra_s=spent, budget_s=w.budget_s)
            self._release(tid, "watchdog")

    def _check_unmeasurable(self) -> None:
        """A point task this vehicle holds at ``+inf`` that every vehicle of the fleet able to sense
        it has been seen unable to fly (holding it at ``+inf``) is given up (event ``unmeasurable``):
        it leaves the market, and nobody is sent for it again."""
        if not self._fleet_known:
            return  # the fleet it knows may not be the whole fleet
        for tid in self.auction.held_tasks():
            if tid in self.unmeasurable or self.auction.price(tid) != math.inf or self._optional(tid):
                continue
            info = self.auction.task(tid)
            if info is None:
                continue
            fleet = [self.vehicle, *(p.vehicle for p in self.peers.values())]
            capable = {v.id for v in fleet if can_sense(v, info)}
            if not capable <= self.auction.unable_holders(tid) | {self.id}:
                continue
            mine = self._barred(tid)
            if self.id not in capable:
                mine = "no_capable_vehicle"
            elif mine is None:
                mine = self._unable_now.get(tid)
                if mine not in _LASTING:
                    continue  # valued afresh next cycle: this vehicle may still fly it
            assert mine is not None
            reason = "no_capable_vehicle" if not capable else ledger_reason(mine)
            self.unmeasurable[tid] = reason
            self._watch.pop(tid, None)
            self._log("unmeasurable", tid, reason=reason, vehicles=sorted(capable))
            self.auction.give_up(tid, self._now)

    def _abandon_areas(self, before: VehiclePlan, before_at: Progress, reason: str) -> None:
        """Areas whose mapping lines were ahead in ``before`` (at ``before_at``), none of them flown yet,
        and none of them ahead in the plan now: log ``area_abandoned`` (once per area)."""
        was = _areas_ahead(before, before_at)
        if not was:
            return
        now = _areas_ahead(self.plan, self._progress)
        for aid in sorted(was - now - self._area_started - set(self.abandoned_areas)):
            why = reason
            if why == "keep_out" and not self._near_keep_out(before, aid):
                why = "skipped_line"  # passed over by a re-join far ahead: no detour cuts its lines
            self.abandoned_areas[aid] = why
            self._log("area_abandoned", aid, reason=why)

    def _near_keep_out(self, plan: VehiclePlan, aid: str) -> bool:
        """Some mapping line of area ``aid`` in ``plan`` comes within a detour's reach (``R^s`` + two turn
        radii + the correction's margin) of a known obstacle: a keep-out may be what cut it."""
        if not self.known_obstacles:
            return False
        v = self.vehicle
        reach_m = v.safety_radius_m + 2.0 * v.turn_radius_m + self.params.correction_params.margin_m
        obs = self._obstacle_set or ObstacleSet.of(list(self.known_obstacles.values()))
        for k, ln in enumerate(plan.lines):
            if ln.kind != "mapping" or ln.task != aid:
                continue
            a, b = float(plan.cumulative_m[k]), float(plan.cumulative_m[k + 1])
            pts = plan.points_at(np.linspace(a, b, max(2, math.ceil((b - a) / self.params.step_m) + 1)))
            if float(np.min(obs.clearance(pts))) < reach_m:
                return True
        return False

    def _endurance_low(self, own: OwnState) -> bool:
        """The flight home from here (straight x 1.2, plus a full turn) would leave less than
        ``endurance_margin_s`` of the endurance (``endurance_guard``)."""
        if not (self.params.endurance_guard and own.airborne and _finite(own.position_m)):
            return False
        v = self.vehicle
        home_s = (1.2 * math.dist(own.position_m, v.start_m) + 2.0 * math.pi * v.turn_radius_m) / v.speed_m_s
        return self.airborne_s + home_s > v.endurance_s - self.params.endurance_margin_s

    def _drop_plan(self, reason: str) -> None:
        """The vehicle stops before the end of its plan: the areas ahead are abandoned and the point
        tasks it holds and has not flown are released (``reason``)."""
        ahead = _areas_ahead(self.plan, self._progress) - set(self.abandoned_areas)
        handed = self._hand_areas_on(ahead, reason) if reason in ("vehicle_lost", "recalled") else set()
        for aid in sorted(ahead - handed):
            self.abandoned_areas[aid] = reason
            self._log("area_abandoned", aid, reason=reason)
        for tid in sorted(set(self.auction.held_tasks()) - self._completed - set(self.released) - handed):
            if not (self.auction.is_locked(tid) and tid in self._started):
                self._release(tid, reason)

    # ------------------------------------------------------------------------------ radio islands

    def _defer(self, info: TaskInfo) -> bool:
        """Leave a newly found target to its designated sweeper if that is another vehicle this one
        cannot hear (companion.fleet); True if left."""
        if not (self.params.defer_to_sweeper and self.peers):
            return False
        vehicles = {pid: p.vehicle for pid, p in self.peers.items() if pid not in self.lost_peers}
        vehicles[self.id] = self.vehicle
        sweeps = {pid: sw for pid, sw in self._sweeps.items() if pid not in self.lost_peers}
        who = designated_sweeper(info, info.position_m, vehicles, sweeps, self.params.sweep_reach_frac)
        if who is None or who == self.id or self.in_contact(who):
            return False
        self.deferred[info.task_id] = who
        self._deferred_info[info.task_id] = info
        self._log("deferred", info.task_id, to=who)
        return True

    def _stuck(self) -> list[TaskInfo]:
        """Held tasks a finished vehicle cannot fly itself (no sensor, too little endurance, or given
        back: a released task stays held at ``+inf`` until an able vehicle claims it, and only its
        holder can grant it, so it is as stuck as any other while no able vehicle hears it)."""
        out = []
        for tid in self.auction.held_tasks():
            info = self.auction.task(tid)
            if (info is None or info.optional or tid in self._completed or tid in self.unmeasurable
                    or self.auction.status(tid) != "open"):
                continue
            if not self._standby_valuation(info).able:
                out.append(info)
        return out

    def _courier_peers(self, stuck: Sequence[TaskInfo]) -> dict[str, set[str]]:
        """Able peer -> the stuck tasks a courier flight to it would carry: a peer carrying one of a
        task's sensors, not seen unable to fly it (holding it at ``+inf``), with a safe orbit of it at an
        altitude it flies (against the obstacles known here), and not in contact: a peer in contact
        hears the task held at ``+inf`` and claims it if it can (the market hands it over), so one in
        contact that has not claimed it cannot fly it now."""
        out: dict[str, set[str]] = {}
        for info in stuck:
            unable = self.auction.unable_holders(info.task_id)
            for p in able_peers(info, self.peers.values()):
                pid = p.vehicle.id
                if pid in unable or self.in_contact(pid):
                    continue
                zs = _altitudes(p.vehicle, p.preplan)
                if self.known_obstacles and not self._could_orbit(p.vehicle, zs, info):
                    continue
                out.setdefault(pid, set()).add(info.task_id)
        return out

    def _courier_step(self, own: OwnState) -> list[Command]:
        """A finished vehicle holding tasks it cannot fly, out of reach of every able vehicle, flies to
        the radio reach of the nearest able vehicle's home and circles there until they are handed
        over (docs/agent.md, "Radio islands")."""
        stuck = self._stuck()
        c = self._courier
        if c is not None:
            handed = not {i.task_id for i in stuck} & c.tasks
            if handed or self._now >= c.until_s:
                self._courier = None
                self._away = None
                self._log("courier_back", c.peer, handed_over=handed)
                return [ReturnHome()]
            return []
        if not stuck or self._recalled or self._finished_at is None:
            return []
        if self._now - self._finished_at < self.params.courier_wait_s:
            return []
        if any(self.auction.claimed(i.task_id, self._now) for i in stuck):
            return []  # an able vehicle in reach has claimed: the market is handing it over
        able = self._courier_peers(stuck)
        v = self.vehicle
        here: Vec3 = own.position_m if own.airborne else v.start_m
        heading = own.heading_rad if own.airborne else v.start_heading_rad
        options = sorted(
            (math.dist(here[:2], self.peers[pid].vehicle.start_m[:2]), pid) for pid in able
            if pid not in self._courier_tried
        )
        for _, pid in options:
            peer = self.peers[pid].vehicle
            self._courier_tried.add(pid)
            reach = self.params.courier_reach_frac * min(v.comm_range_m, peer.comm_range_m)
            dest = rendezvous_point(here, peer.start_m, reach, v.start_m[2])
            if dest is None:
                continue  # already within its home's reach: it is away; nothing to fly to
            towards = math.atan2(peer.start_m[1] - dest[1], peer.start_m[0] - dest[0])
            try:
                line = navigation_line((*here, heading, 0.0), (*dest, towards, 0.0), v, None,
                                       self.params.step_m)
            except (PlanError, ValueError) as exc:
                self._log("courier_failed", pid, error=str(exc))
                continue
            out_s = line.length_m / v.speed_m_s
            back_s = (1.2 * math.dist(dest, v.start_m) + 2.0 * math.pi * v.turn_radius_m) / v.speed_m_s
            left_s = v.endurance_s - self.airborne_s - self.params.endurance_margin_s - out_s - back_s
            loiter_s = min(self.params.courier_loiter_s, left_s)
            if loiter_s <= 0.0:
                self._log("courier_unable", pid, reason="endurance", left_s=left_s)
                continue
            self._courier = _Courier(pid, self._now + out_s + loiter_s, frozenset(able[pid]))
            self._away = _Away(VehiclePlan(self.id, (line,), v.speed_m_s), Progress(0, 0.0), home=False)
            self.revision += 1
            self._log("courier_out", pid, tasks=sorted(able[pid]), to_m=list(dest),
                      loiter_s=loiter_s)
            return [FollowPath((line,), self.revision)]
        return []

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

    def _orbit_at(self, task: TaskInfo) -> OrbitAt | None:
        """The safe orbit of key target ``task`` at an altitude (common.orbits.safe_orbit against the
        known obstacles, cached per task and altitude); None (the nominal orbit) for a ring survey, with
        safe orbits off, or while no obstacle is known."""
        if task.optional or not self.params.safe_orbits or not self.known_obstacles:
            return None
        if self._obstacle_set is None:
            self._obstacle_set = ObstacleSet.of(list(self.known_obstacles.values()))
        obs = self._obstacle_set
        geometry = (tuple(task.position_m), float(task.survey_radius_m), float(task.survey_time_s))

        def at(z_m: float) -> SafeOrbit | None:
            key = (task.task_id, *geometry, float(z_m))
            if key not in self._orbits:
                self._orbits[key] = safe_orbit(task.position_m, task.survey_radius_m, task.survey_time_s,
                                               self.vehicle, obs, z_m, self._orbit_params)
            return self._orbits[key]

        return at

    def _insertion_orbit(
        self, plan: VehiclePlan, info: TaskInfo, leg: int, at: Progress | None,
    ) -> tuple[Sequence[float], float, float | None] | None:
        """``(centre, survey radius, altitude)`` to insert ``info`` into line ``leg`` of ``plan`` from
        ``at`` with: its safe orbit at the altitude it is inserted at (the valuation's), or the nominal
        one; None if there is no safe orbit there (event ``insert_failed``)."""
        orbit_at = self._orbit_at(info)
        if orbit_at is None:
            return info.position_m, info.survey_radius_m, self._orbit_altitude(info)
        z = plan.lines[leg].start_m[2]
        if at is not None:
            p = plan.normalise(at)
            if p.line_index == leg and p.along_m > 0.0:
                z = plan.position_at(p).z_m
        orbit = orbit_at(orbit_altitude_m(z))
        if orbit is None:
            self._log("insert_failed", info.task_id, error="obstructed: no safe orbit at the leg's altitude")
            return None
        return orbit_args(orbit, info)

    def _obstructed(self, orbit_at: OrbitAt) -> bool:
        """:func:`common.valuation.obstructed` of the remaining plan without building it: the altitudes
        of the navigation legs after the current line are kept per plan and line, the leg being flown
        is taken at the (interpolated) pose, as the valuation prices it."""
        p = self.plan.normalise(self._progress)
        k = p.line_index
        if self._alts_key is None or self._alts_key[0] is not self.plan or self._alts_key[1] != k:
            self._alts_key = (self.plan, k)
            self._alts_ahead = frozenset(orbit_altitude_m(self.plan.lines[i].start_m[2])
                                         for i in self.plan.navigation_legs() if i > k)
        zs = set(self._alts_ahead)
        if self.plan.lines[k].kind == "navigation":
            here = self.remaining().pose if self.params.exact_pose else self.plan.position_at(p)
            zs.add(orbit_altitude_m(here.z_m))
        return all(orbit_at(z) is None for z in zs)

    def _note_unable(self, tid: str) -> None:
        """Event ``unable`` (reason ``obstructed``) the first time this vehicle finds no safe orbit for
        ``tid``."""
        self._say_unable(tid, "obstructed")

    def _obstacles_changed(self) -> None:
        """A new obstacle is known: orbits and the insertion costs priced with them are stale, and the
        orbits in the plan are checked again at the next step (:meth:`_recheck_orbits`)."""
        self._obstacle_set = None
        self._orbits.clear()
        self._leg_costs.clear()
        self._leg_now.clear()
        self._orbits_stale = True

    def _could_orbit(self, vehicle: Vehicle, altitudes: Iterable[float], info: TaskInfo) -> bool:
        """``vehicle`` carries a sensor for ``info`` and has a safe orbit of it at one of ``altitudes``."""
        if not can_sense(vehicle, info):
            return False
        obs = self._obstacle_set or ObstacleSet.of(list(self.known_obstacles.values()))
        return any(safe_orbit(info.position_m, info.survey_radius_m, info.survey_time_s, vehicle, obs, z,
                              self._orbit_params) is not None for z in sorted(set(altitudes)))

    def _measurable(self, info: TaskInfo) -> bool:
        """Some vehicle this agent knows of (itself, and its fleet once :meth:`know_fleet` is called)
        could orbit key target ``info`` safely at an altitude it flies (its plan's navigation legs, its
        start). True while nothing known could make it unmeasurable (no obstacle known, or the fleet
        not known: another vehicle may be able)."""
        if info.optional or not self.params.safe_orbits or not self.known_obstacles or not self._fleet_known:
            return True
        if self._could_orbit(self.vehicle, _altitudes(self.vehicle, self.plan), info):
            return True
        return any(self._could_orbit(p.vehicle, _altitudes(p.vehicle, p.preplan), info)
                   for p in self.peers.values())

    def _declare_unmeasurable(self, tid: str) -> None:
        """Event ``unmeasurable`` (reason ``obstructed``), once: no vehicle known can orbit ``tid``."""
        if tid not in self.unmeasurable:
            self.unmeasurable[tid] = "obstructed"
            self._log("unmeasurable", tid, reason="obstructed")

    def _recheck_orbits(self) -> None:
        """After a new obstacle is known: an orbit in the plan not yet started that now comes closer to a
        known obstacle than the correction keeps (``R^s`` + margin + its tight-turn margin) is taken out
        and inserted again with its safe orbit (none: it stays out, priced ``+inf``, reason
        ``obstructed``, for the market to hand over); a held key target that no vehicle known could orbit
        safely is ``unmeasurable``."""
        self._orbits_stale = False
        if not self.params.safe_orbits or not self.known_obstacles:
            return
        cp = self.params.correction_params
        if self._obstacle_set is None:
            self._obstacle_set = ObstacleSet.of(list(self.known_obstacles.values()))
        obs = self._obstacle_set
        need = self.vehicle.safety_radius_m + cp.margin_m
        for tid in sorted(self.plan.point_tasks - self._completed - self._skip - self._started):
            info = self.auction.task(tid)
            idx = self.plan.task_lines(tid)
            if info is None or info.optional or len(idx) != 1:
                continue
            k = idx[0]
            a, b = float(self.plan.cumulative_m[k]), float(self.plan.cumulative_m[k + 1])
            s = np.linspace(a, b, max(2, math.ceil((b - a) / self.params.step_m) + 1))
            extra = tight_turn_extra_m(self.plan, s, self.vehicle.turn_radius_m, cp)
            clear = np.min(obs.clearance(self.plan.points_at(s)), axis=1) - need - extra
            if float(clear.min()) >= 0.0:
                continue
            if self._remove(tid, "obstructed"):
                self._insert(info)
        for tid in sorted(self.auction.held_tasks()):
            info = self.auction.task(tid)
            if info is None or info.optional or tid in self._completed or tid in self.plan.point_tasks:
                continue
            if not self._measurable(info):
                self._declare_unmeasurable(tid)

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
        self.plan = new
        self._progress = new.normalise(self._progress)
        self._plan_changed = True
        self._rem = None

    # ------------------------------------------------------------------------------- state journal

    JOURNAL_VERSION = 1

    def journal(self, now: float) -> dict[str, object]:
        """What a restarted companion needs to go on from where its vehicle is (JSON-ready): the plan
        as it is now and the progress on it, the revision, what was measured, released, handed on, and
        the market as this vehicle knew it (docs/agent.md "Losing a member")."""
        obstacles = [[o.id, list(o.center_m), o.radius_m, o.height_m]
                     for o in self.known_obstacles.values()]
        return {
            "version": self.JOURNAL_VERSION, "vehicle": self.id, "t_s": float(now),
            "t0_s": self._t0, "revision": self.revision, "seq": self._seq,
            "ground_s": self._ground_s, "flew": self._flew,
            "plan": vehicle_plan_to_json(self.plan),
            "progress": [self._progress.line_index, self._progress.along_m],
            "finished": self._finished, "recalled": self._recalled, "was_airborne": self._was_airborne,
            "completed": sorted(self._completed), "locked": sorted(self._locked),
            "started": sorted(self._started),
            "seen_targets": sorted(self._seen_targets), "skip": sorted(self._skip),
            "released": dict(self.released), "abandoned_areas": dict(self.abandoned_areas),
            "unmeasurable": dict(self.unmeasurable), "area_held": dict(self._area_held),
            "area_locked": sorted(self._area_locked), "handed_over": dict(self.handed_over),
            "area_started": sorted(self._area_started), "relaunches": dict(self._relaunches),
            "relaunch_approved": self._approved, "awaiting_approval": dict(self._awaiting),
            "obstacles": obstacles,
            # the market as the mesh carries it (the message codec's bytes, base64)
            "market": base64.b64encode(encode_message(self.auction.market_state(now))).decode("ascii"),
        }

    @classmethod
    def from_journal(cls, vehicle: Vehicle, preplan: VehiclePlan, journal: dict[str, object], *,
                     fleet: str = "sim", params: AgentParams | None = None) -> Agent:
        """An agent that goes on from ``journal`` (:meth:`journal`): the same plan and tasks, its first
        step finds the vehicle wherever it has flown since on the plan ahead and lays the path from
        there (never the pre-plan from its start); tasks others took meanwhile stay theirs.
        ``ValueError`` if the journal is not this vehicle's or not readable."""
        j: Any = journal
        if j.get("version") != cls.JOURNAL_VERSION or j.get("vehicle") != vehicle.id:
            raise ValueError(f"state journal: not a version-{cls.JOURNAL_VERSION} journal of {vehicle.id}")
        agent = cls(vehicle, preplan, fleet=fleet, params=params)
        try:
            agent.plan = vehicle_plan_from_json(vehicle.id, j["plan"], "journal.plan")
            line, along = j["progress"]
            agent._progress = agent.plan.normalise(Progress(int(line), float(along)))
            t0 = j.get("t0_s")
            agent._t0 = None if t0 is None else float(t0)
            agent._now = float(j["t_s"])
            agent._ground_s = float(j.get("ground_s", 0.0))
            agent._flew = bool(j.get("flew", False))
            agent.revision = int(j["revision"]) + 1
            agent._seq = int(j["seq"]) + 1000
            agent._finished = bool(j["finished"])
            agent._recalled = bool(j["recalled"])
            agent._was_airborne = bool(j["was_airborne"])
            agent._completed = set(j["completed"])
            agent._locked = set(j["locked"])
            agent._started = set(j["started"])
            agent._seen_targets = set(j["seen_targets"])
            agent._skip = set(j["skip"])
            agent.released = dict(j["released"])
            agent.abandoned_areas = dict(j["abandoned_areas"])
            agent.unmeasurable = dict(j["unmeasurable"])
            agent._area_held = {k: float(v) for k, v in dict(j["area_held"]).items()}
            agent._area_locked = set(j["area_locked"])
            agent.handed_over = dict(j["handed_over"])
            agent._area_started = set(j["area_started"])
            agent._relaunches = Counter(dict(j["relaunches"]))
            agent._approved = bool(j.get("relaunch_approved", False))
            agent._awaiting = {str(k): float(v) for k, v in dict(j.get("awaiting_approval", {})).items()}
            for oid, c, r, h in j["obstacles"]:
                agent.known_obstacles[oid] = SeenObstacle(oid, tuple(c), r, h)
            market = decode_message(base64.b64decode(str(j["market"]), validate=True))
        except (KeyError, TypeError, ValueError, PlanError, binascii.Error, MessageError) as exc:
            raise ValueError(f"state journal of {vehicle.id}: {type(exc).__name__}: {exc}") from None
        if not isinstance(market, MarketState):
            raise ValueError(f"state journal of {vehicle.id}: market is not a MarketState")
        agent.auction.restore(market)
        if agent.known_obstacles:
            agent._obstacles_changed()
        agent._restored = True
        agent._relocate_all = not agent._finished
        agent._plan_changed = not agent._finished
        agent._urgent = True
        agent._restored_from = (float(j["t_s"]), agent._progress.line_index)
        return agent

    # -------------------------------------------------------------------------- losing a member

    def peer_gone(self, vehicle_id: str, gone: bool = True) -> None:
        """The mesh says ``vehicle_id``'s companion is gone (its Zenoh liveliness token was dropped), or
        back (``gone=False``). A gone peer silent for ``lost_after_s`` is lost wherever it is."""
        if gone:
            self._gone.add(vehicle_id)
        else:
            self._gone.discard(vehicle_id)

    def _where(self, pid: str) -> tuple[Sequence[float], float] | None:
        """Where ``pid`` said it would be now, and how far from there it may be (m): its broadcast plan
        interpolated (its end, home, once the plan should be over), off by 0; else its last state, off by
        as far as it can have flown since (0 on the ground): a state says where a vehicle was, not where
        it went. None when the plan is stale (``_plan_stale``)."""
        track = self._track_of(pid)
        if track is not None:
            return [float(np.interp(self._now, track[0], track[1][:, k])) for k in range(3)], 0.0
        ps = self.neighbour_plans.get(pid)
        st = self.neighbours.get(pid)
        if st is None or (ps is not None and ps.legs):
            return None
        if st.airborne is False:
            return st.position_m, 0.0
        peer = self.peers.get(pid)
        speed = max(math.hypot(*st.velocity_m_s), peer.vehicle.speed_m_s if peer is not None else 0.0)
        return st.position_m, speed * max(self._now - self._heard_at.get(pid, self._now), 0.0)

    def _track_of(self, pid: str) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """``pid``'s broadcast plan as (times, positions), or None without one, when it is stale, or when
        anyone heard ``pid`` more than ``plan_period_s`` after it sent it (it has sent a newer one since)."""
        ps = self.neighbour_plans.get(pid)
        if ps is None or not ps.legs or self._plan_stale(pid, ps):
            return None
        if self._heard_any.get(pid, -math.inf) > ps.sent_s + self.params.plan_period_s + \
                self.params.contact_timeout_s:
            return None  # heard (by anyone) since it sent a newer plan this vehicle does not have
        ts = np.array([leg.t_s for leg in ps.legs], dtype=float)
        return ts, np.array([leg.position_m for leg in ps.legs], dtype=float).reshape(-1, 3)

    def _plan_stale(self, pid: str, ps: PlanSummary) -> bool:
        """The market (gossiped multi-hop) says ``pid``'s plan changed since it broadcast ``ps``: it holds
        a task ``ps`` does not fly (a key target or a lost member's area, won or taken over since), or
        another vehicle holds or did one ``ps`` flies. Where it is then is not known: its silence proves
        nothing."""
        planned = set(ps.tasks)
        for tid in self.auction.known_tasks():
            rec = self.auction.record(tid)
            if rec is None:
                continue
            flies = rec.holder == pid and (rec.status == "locked" or (rec.status == "open"
                                                                        and math.isfinite(rec.price_s)))
            if flies and tid not in planned:
                return True
            if tid in planned and rec.holder != pid and rec.holder is not None:
                return True
        return False

    @property
    def listening_until_s(self) -> float:
        """Fleet time until which this vehicle should keep listening (and stepping) for a silent member
        whose last plan ends within its radio reach (home, near this one's): once that plan is over and
        it is still silent there, it is found lost (``_check_lost``) and what it left is taken over.
        ``-inf``: none. The simulator runs on until then after every vehicle is home."""
        after = self.params.lost_after_s
        if after is None or self._own is None:
            return -math.inf
        until = -math.inf
        for pid, peer in sorted(self.peers.items()):
            if pid in self.lost_peers or self._now - self._heard_any.get(pid, -math.inf) <= after:
                continue
            track = self._track_of(pid)
            if track is None:
                continue
            reach = min(self.vehicle.comm_range_m, peer.vehicle.comm_range_m)
            if math.dist(track[1][-1][:2], self._own.position_m[:2]) <= LOST_REACH_FRAC * reach:
                until = max(until, float(track[0][-1]) + 2.0 * after + self.params.lost_evidence_s)
        return until

    def _reporters(self) -> list[tuple[str, PlanSummary]]:
        """Neighbours whose broadcast plan (with its ``heard`` table) is fresh: within ``lost_after_s``."""
        after = self.params.lost_after_s or math.inf
        return [(nb, ps) for nb, ps in sorted(self.neighbour_plans.items())
                if nb not in self.lost_peers and self._now - self._last_heard.get(nb, -math.inf) < after]

    def _expected(self, pid: str, listeners: Sequence[tuple[str, Sequence[float]]]) -> bool:
        """``pid`` should be heard by one of ``listeners`` (id, position): where it said it would be is
        within ``LOST_REACH_FRAC`` of the two radio ranges of one of them (always, without ranges), give or
        take how far it may be from there, over the whole lateness window: the times its broadcast plan
        gave from ``now - late`` to ``now``, ``late``
        the plan's age up to ``lost_after_s`` (a vehicle is at most as late as the time since its plan,
        and a longer delay comes from a task, which makes the plan stale in the market)."""
        peer = self.peers.get(pid)
        if peer is None:
            return True
        track = self._track_of(pid)
        if track is not None:
            ps = self.neighbour_plans[pid]
            late = min(max(self._now - ps.sent_s, 0.0), self.params.lost_after_s or 0.0)
            n = 1 + int(math.ceil(late / self.params.plan_sample_s))
            times = np.linspace(self._now - late, self._now, n)
            where = np.stack([np.interp(times, track[0], track[1][:, k]) for k in range(3)], axis=1)
            off_m = 0.0
        else:
            w = self._where(pid)
            if w is None:
                return False  # no telling where it is: its silence proves nothing
            where, off_m = np.array([w[0]], dtype=float), w[1]
        for lid, pos in listeners:
            lv = self.vehicle if lid == self.id else (self.peers[lid].vehicle if lid in self.peers else None)
            reach = math.inf if lv is None else min(lv.comm_range_m, peer.vehicle.comm_range_m)
            if not math.isfinite(reach):
                return True
            d = np.linalg.norm(where - np.asarray(pos, dtype=float)[None, :3], axis=1)
            if float(d.max()) + off_m <= LOST_REACH_FRAC * reach:
                return True
        return False

    def _check_lost(self) -> None:
        """Declare lost (event ``member_lost``) a peer this vehicle stopped hearing while it should have
        heard it, and has not heard since for ``lost_after_s``: for ``lost_evidence_s`` after it was last
        heard, where it said it would be (its broadcast plan) stayed within ``LOST_REACH_FRAC`` of the two
        radio ranges for ``lost_evidence_s`` at a stretch; or whose liveliness
        token is gone; or that a neighbour holds lost (``PlanSummary.lost``) and that this vehicle has not
        heard for ``lost_after_s`` either. Nobody must have heard it meanwhile (``PlanSummary.heard`` of
        the neighbours). Found again once anyone has (``member_rejoined``). A peer that went out of reach
        is never lost by this vehicle's own count: where it flies then is a guess (its plan may have
        changed since), and silence is what radio islands are made of."""
        after = self.params.lost_after_s
        if after is None or self._own is None:
            return
        reporters = self._reporters()
        last: dict[str, float] = dict(self._last_heard)
        # peer -> the latest a neighbour that holds it lost had heard it: its verdict stands on silence
        # from then on, so it is void once this vehicle knows the peer was heard later
        said_lost: dict[str, float] = {}
        for _, ps in reporters:
            table = dict(zip(ps.heard or (), ps.heard_s or (), strict=False))
            for pid, t in table.items():
                if pid != self.id and (pid in self.peers or not self._fleet_known):
                    last[pid] = max(last.get(pid, -math.inf), float(t))
            for pid in ps.lost or ():
                said_lost[pid] = max(said_lost.get(pid, -math.inf), float(table.get(pid, -math.inf)))
        self._heard_any = last
        me = [(self.id, self._own.position_m)]
        changed = False
        for pid, t in sorted(last.items()):
            silent = self._now - t
            own_t = self._last_heard.get(pid, -math.inf)
            # (when last heard, since when it has been within reach by its plan while silent, suspect)
            # the evidence counts from the latest anyone heard it (a sign of life voids what came before)
            watch = self._watch_silence.get(pid)
            if watch is None or watch[0] != t:
                watch = (t, t, False)
            if not watch[2] and self._now - own_t > self.params.contact_timeout_s:
                if not self._expected(pid, me):
                    watch = (t, math.inf, False)  # out of reach: its silence proves nothing (yet)
                else:
                    since = min(watch[1], self._now)
                    watch = (t, since, self._now - since >= self.params.lost_evidence_s)
            self._watch_silence[pid] = watch
            if silent < after:
                self._split_said.discard(pid)
            if pid in self.lost_peers:
                # heard again, or heard (by anyone) later than this vehicle found it lost: the verdict
                # stood on a silence that was not (the other side of a split mesh told of it late)
                if silent < after or t > self.lost_peers[pid]:
                    since = self.lost_peers.pop(pid)
                    changed = True
                    self._log("member_rejoined", pid, lost_s=self._now - since)
                    self._give_areas_back(pid, since)
                continue
            if silent < after or self._now - own_t < after:
                continue
            gone = pid in self._gone
            told = said_lost.get(pid, -math.inf) + self.params.contact_timeout_s >= t
            # two or more peers that fell silent at the same moment (to everyone this vehicle hears
            # from) are on the other side of a split mesh, not lost: a split is waited out
            split = [q for q, tq in last.items() if q != pid and abs(tq - t) <= self.params.split_window_s
                     and self._now - tq >= after]
            if split and not gone:
                if pid not in self._split_said:
                    self._split_said.add(pid)
                    self._log("member_split", pid, silent_s=silent, together=sorted(split))
                continue
            if gone or told or (watch[2] and math.isfinite(own_t)):
                self.lost_peers[pid] = self._now
                changed = True
                self._log("member_lost", pid, silent_s=silent, liveliness=gone, told=told)
        for aid in sorted(set(self._area_held) - self._area_locked - self._completed):
            owner = self._taken_from(aid)
            if owner is not None and owner in self.peers and owner not in self.lost_peers:
                self._give_areas_back(owner)  # won from a taker of a member that is not lost to this one
        for aid, (pid, lost_s, back_s) in sorted(self._trim_pending.items()):
            fresh, peer = self.neighbour_plans.get(pid), self.peers.get(pid)
            if aid in self._completed or peer is None or peer.preplan is None or pid in self.lost_peers:
                del self._trim_pending[aid]
            elif fresh is not None and fresh.sent_s > lost_s:  # its first plan since it was found lost
                del self._trim_pending[aid]
                if aid in fresh.tasks:
                    band = unfinished_area_lines(peer.preplan, fresh, self.areas).get(aid, ())
                    self._trim_area(aid, band, peer.vehicle.swath_width_m)
                elif fresh.sent_s <= back_s:  # sent before it could hear this one's lock: it flew it all
                    self._trim_area(aid, (), peer.vehicle.swath_width_m)
        if changed:
            waits: dict[str, float] = {}
            for pid in sorted(self.lost_peers):
                if self.lost_peers[pid] == self._now:
                    waits.update({t: ts for t, ts in self._plan_done_s(pid).items() if t not in self.areas})
            self.auction.set_lost(self.lost_peers, waits)
            self._urgent = True
            for pid in sorted(self.lost_peers):
                if self.lost_peers[pid] == self._now:
                    self._take_areas(pid)
                    for tid in sorted(t for t, who in self.deferred.items() if who == pid):
                        del self.deferred[tid]  # left to a sweeper now lost: into the market after all
                        self.auction.on_discover(self._deferred_info[tid], self._now)
                        self._log("undeferred", tid, lost=pid)
        elif self.lost_peers and self._now - self._retake_s >= self.params.plan_period_s:
            # what a lost member left that nobody took (every survivor unable then: flying home, say)
            # is offered again: a vehicle that has landed since bids as if sent out again
            self._retake_s = self._now
            for pid in sorted(self.lost_peers):
                self._take_areas(pid, untaken_only=True)

    def _plan_done_s(self, pid: str) -> dict[str, float]:
        """Task -> when lost ``pid``'s own last broadcast plan would have it done (its last point on the
        task) plus ``lost_after_s``, for the tasks it had still ahead after now. Until then a peer that is
        only cut off (a split mesh) does the task itself and its ``done`` settles the fork when the mesh
        heals; a peer really lost loses the fleet that long at most."""
        ps = self.neighbour_plans.get(pid)
        after = self.params.lost_after_s or 0.0
        out: dict[str, float] = {}
        for leg in ps.legs if ps is not None else ():
            if leg.task is not None and leg.t_s + after > self._now:
                out[leg.task] = max(out.get(leg.task, -math.inf), leg.t_s + after)
        return out

    def _taken_from(self, aid: str) -> str | None:
        """The vehicle whose area task ``aid`` is, if it is a take-over (a survivor put it in the market
        for a member it found lost, not the member's own hand-on), else None."""
        rec, info = self.auction.record(aid), self.auction.task(aid)
        if rec is None or info is None or info.area_lines_m is None or info.discovered_by == rec.origin:
            return None
        return rec.origin

    def _give_areas_back(self, pid: str, lost_since: float | None = None) -> None:
        """``pid`` is heard again, or is not lost to this vehicle: the areas taken over from it that this
        vehicle holds and has not entered go back to it (their chains abandoned, their lines out of the
        plan): it still flies them, or has. One entered is trimmed to what ``pid``'s first plan since
        it was found lost (``lost_since``) leaves (``_trim_area``)."""
        for aid in sorted((self._area_locked & set(self._area_held)) - self._completed):
            if lost_since is not None and self._taken_from(aid) == pid and aid not in self.preplan.tasks:
                self._trim_pending[aid] = (pid, lost_since, self._now)
        for aid in sorted(set(self._area_held) - self._area_locked - self._completed):
            if self._taken_from(aid) != pid or aid in self.released or aid in self.preplan.tasks:
                continue
            if self.auction.give_up(aid, self._now):
                self._remove_area(aid)
                self._log("given_back", aid, to=pid)

    def _give_back_to_flying_origins(self) -> None:
        """An area taken over from a peer (its chain's origin; the task's discoverer is a taker) that is
        not lost to this vehicle, whose plan heard within ``lost_after_s`` still has the area ahead, goes
        back to it if this vehicle has not entered it (``given_back``): the origin flies it. Who took it
        over need not be who holds it when the origin is heard again (it may have changed hands while
        the origin was away), so this is judged on every step, not only when a lost peer rejoins."""
        after = self.params.lost_after_s or math.inf
        for aid in sorted(set(self._area_held) - self._area_locked - self._completed - self._area_started):
            rec, info = self.auction.record(aid), self.auction.task(aid)
            if rec is None or info is None or rec.holder != self.id or aid in self.released:
                continue
            pid = rec.origin
            ps = self.neighbour_plans.get(pid)
            if (pid == self.id or info.discovered_by == pid or pid in self.lost_peers or ps is None
                    or self._now - ps.sent_s >= after or aid not in ps.tasks or aid in self.preplan.tasks):
                continue
            if self.auction.give_up(aid, self._now):
                self._remove_area(aid)
                self._log("given_back", aid, to=pid)

    def _area_task(self, aid: str, band: Sequence[tuple[float, float, float, float]], swath_m: float,
                   speed_m_s: float) -> TaskInfo | None:
        area = self.areas.get(aid)
        if area is None or not band:
            return None
        length = sum(math.hypot(x1 - x0, y1 - y0) for x0, y0, x1, y1 in band)
        x0, y0 = band[0][0], band[0][1]
        return TaskInfo(aid, (float(x0), float(y0), float(area.altitude_m)), frozenset(area.sensors), 1.0,
                        length / max(speed_m_s, 1e-6), self.id, self._now,
                        area_lines_m=tuple(float(v) for seg in band for v in seg),
                        area_swath_m=float(swath_m))

    def _take_areas(self, pid: str, untaken_only: bool = False) -> None:
        """Put what lost ``pid`` left of its areas in the market, held by this vehicle at its bid
        (``untaken_only``: only areas of which the market has no chain at all)."""
        peer = self.peers.get(pid)
        if peer is None or peer.preplan is None or not self.areas:
            return
        left = unfinished_area_lines(peer.preplan, self.neighbour_plans.get(pid), self.areas)
        for aid, band in left.items():
            if untaken_only and self.auction.chains(aid):
                continue
            info = self._area_task(aid, band, peer.vehicle.swath_width_m, peer.vehicle.speed_m_s)
            if info is not None and self.auction.take_over_area(info, pid, self._now):
                self._log("area_taken_over", aid, origin=pid, lines=len(band))

    def _hand_areas_on(self, ahead: set[str], reason: str) -> set[str]:
        """The vehicle stops early (landing, recall): the lines it has not flown of each area ahead go
        to the market, held by it at ``+inf`` (``released``), so any able vehicle's claim takes them."""
        handed: set[str] = set()
        if not self.areas:
            return handed
        k = self.plan.normalise(self._progress).line_index
        for aid in sorted(ahead):
            if self.auction.chains(aid):
                continue
            band = [(ln.start_m[0], ln.start_m[1], ln.end_m[0], ln.end_m[1])
                    for ln in self.plan.lines[k + 1:] if ln.kind == "mapping" and ln.task == aid]
            info = self._area_task(aid, band, self.vehicle.swath_width_m, self.vehicle.speed_m_s)
            if info is None:
                continue
            self.released[aid] = reason
            self.auction.on_discover(info, self._now)
            self._area_held.pop(aid, None)
            handed.add(aid)
            self._log("released", aid, reason=reason, task_kind="area", lines=len(band))
        return handed

    def _flew_own_area(self, aid: str) -> bool:
        """Area ``aid`` is one of this vehicle's pre-planned areas and it has flown all of its lines (it
        started it, and nothing of it is ahead, handed on or abandoned): an area task of it (taken over
        while this vehicle was thought lost, from what it had broadcast before) asks for ground it mapped."""
        gone = (self._area_held, self.handed_over, self.abandoned_areas, self.released)
        return (aid in self.preplan.tasks and aid in self._area_started and not any(aid in g for g in gone)
                and aid not in _areas_ahead(self.plan, self._progress))

    def _area_cost_of(self, task: TaskInfo, base: VehiclePlan | None = None
                      ) -> tuple[float, tuple[Line, ...]]:
        """``(E in s, block)``: the area task's lines for this airframe flown before the way home of
        ``base`` (the plan; a finished vehicle: its standby plan, ``home -> lines -> home``)."""
        plan = self.plan if base is None else base
        n = len(plan.lines)
        hit = self._area_cost.get(task.task_id)
        if hit is not None and hit[0] is plan and hit[1] == n:
            return hit[2], hit[3]
        area = self.areas[task.task_id]
        home = plan.lines[-1]
        q0 = plan.line_start_pose(n - 1)
        block = band_block(area, self.vehicle, segments(task.area_lines_m), task.area_swath_m or 0.0, q0)
        extra = math.inf
        if block:
            first, last = block[0], block[-1]
            a = [[q0.x_m, q0.y_m, q0.heading_rad], [last.end_m[0], last.end_m[1], last.end_heading_rad]]
            b = [[first.start_m[0], first.start_m[1], first.start_heading_rad],
                 [home.end_m[0], home.end_m[1], home.end_heading_rad]]
            legs = dubins2d_length_batch(np.array(a), np.array(b), self.vehicle.turn_radius_m)
            extra_m = float(legs.sum()) + sum(ln.length_m for ln in block) - home.length_m
            extra = max(extra_m, 0.0) / plan.speed_m_s
        self._area_cost[task.task_id] = (plan, n, extra, block)
        return extra, block

    def _area_valuation(self, task: TaskInfo) -> Bid:
        """An area task's bid: the plan's time with the task's lines flown before the way home."""
        aid = task.task_id
        barred = self._barred(aid)
        if barred is not None:
            return unable(barred)
        plan_s = self.flown_s + self.plan.remaining_time_s(self._progress)
        area = self.areas.get(aid)
        if area is None or not area.mappable_by(self.vehicle):
            return unable("sensor")
        own = aid in _areas_ahead(self.plan, self._progress) and aid not in self.released
        if self._flew_own_area(aid):
            return Bid(0.0, None, 0.0, plan_s)  # it mapped those lines itself (the others thought it lost)
        if aid in self._area_held or (own and aid not in self.handed_over):
            e = self._area_held.get(aid, 0.0)  # its own lines still ahead: it holds what it flies anyway
            return make_bid(e, plan_s - e, len(self.plan.lines) - 1, self.vehicle, self._vparams,
                            ground_s=self.ground_s)
        owner = self._taken_from(aid)
        if owner is not None and owner != self.id and owner in self.peers and owner not in self.lost_peers:
            return unable("owner_alive", plan_s)  # taken over from a member this vehicle still counts on
        if self._finished and self.paused is None and not (self._recalled or self._relaunch_blocked()):
            extra, _ = self._area_cost_of(task, self._standby())  # sent out again: home -> lines -> home
            return make_bid(extra, self.flown_s, 0, self.vehicle, self._vparams, ground_s=self.ground_s)
        if self._finished or self.paused is not None:
            return unable("finished")
        if self.plan.normalise(self._progress).line_index >= len(self.plan.lines) - 1:
            return unable("behind", plan_s)
        extra, _ = self._area_cost_of(task)
        return make_bid(extra, plan_s, len(self.plan.lines) - 1, self.vehicle, self._vparams,
                        ground_s=self.ground_s)

    def _insert_area(self, info: TaskInfo) -> bool:
        """Fly a won area task's lines (this airframe's, :func:`companion.lost.band_block`) before the
        way home: event ``inserted`` {kind: area}. Released if it cannot be laid."""
        return self._insert_area_into(info, self.plan)

    def _insert_area_into(self, info: TaskInfo, plan: VehiclePlan) -> bool:
        """:meth:`_insert_area` before the way home of ``plan`` (the plan, or the standby plan)."""
        aid = info.task_id
        n = len(plan.lines)
        behind = plan is self.plan and plan.normalise(self._progress).line_index >= n - 1
        if aid not in self.areas or behind:
            return self._release(aid, "plan_error")
        new = self._with_area(info, plan)
        if new is None:
            return self._release(aid, "plan_error")
        extra, block = self._area_cost_of(info, plan)
        before = plan.flight_time_s
        self._set_plan(new)
        self._area_held[aid] = extra
        self._order[aid] = max(self._order.values(), default=0) + 1
        self._log("inserted", aid, task_kind="area", lines=len(block), bid_s=_num(self.auction.price(aid)),
                  extra_s=extra, added_s=self.plan.flight_time_s - before)
        return True

    def _with_area(self, info: TaskInfo, plan: VehiclePlan) -> VehiclePlan | None:
        """``plan`` with area task ``info``'s lines for this airframe flown before its way home (None if
        they cannot be laid)."""
        extra, block = self._area_cost_of(info, plan)
        if not block or not math.isfinite(extra):
            return None
        n, step = len(plan.lines), self.params.step_m
        home = plan.lines[-1]
        q0 = plan.line_start_pose(n - 1)
        first, last = block[0], block[-1]
        lines = (*plan.lines[:n - 1],
                 navigation_line(q0, (*first.start_m, first.start_heading_rad, 0.0), self.vehicle,
                                 info.task_id, step),
                 *block,
                 navigation_line((*last.end_m, last.end_heading_rad, 0.0),
                                 (*home.end_m, home.end_heading_rad, 0.0), self.vehicle, home.task, step))
        pitch = (*plan.start_pitch_rad[:n - 1], q0.pitch_rad, *(0.0,) * (len(block) + 1))
        return VehiclePlan(plan.vehicle_id, lines, plan.speed_m_s, plan.point_tasks, pitch)

    def _area_span(self, aid: str) -> tuple[int, int] | None:
        """First and last index of the plan's lines of area ``aid`` (its way in included)."""
        idx = [i for i, ln in enumerate(self.plan.lines) if ln.task == aid]
        return (idx[0], idx[-1]) if idx else None

    def _cut_area(self, aid: str) -> bool:
        """Take the lines of area ``aid`` not yet entered out of the plan, one navigation leg joining
        what was before them to the end of the leg after them. False if nothing could be cut."""
        span = self._area_span(aid)
        if span is None:
            return False
        i0, i1 = span
        k = self.plan.normalise(self._progress).line_index
        start = max(i0, k + 1)
        if start > i1 or i1 + 1 >= len(self.plan.lines):
            return False
        out = self.plan.lines[i1 + 1]
        if out.kind != "navigation":
            return False
        prev = self.plan.lines[start - 1]
        q0 = (*prev.end_m, prev.end_heading_rad, 0.0)
        leg = navigation_line(q0, (*out.end_m, out.end_heading_rad, 0.0), self.vehicle, out.task,
                              self.params.step_m)
        lines = (*self.plan.lines[:start], leg, *self.plan.lines[i1 + 2:])
        sp = self.plan.start_pitch_rad
        pitch = (*sp[:start], 0.0, *sp[i1 + 2:])
        self._set_plan(VehiclePlan(self.plan.vehicle_id, lines, self.plan.speed_m_s, self.plan.point_tasks,
                                   pitch))
        return True

    def _trim_area(self, aid: str, band: Sequence[tuple[float, float, float, float]], swath_m: float) -> bool:
        """Lay what is left ahead of area task ``aid`` again over the strips ``band`` (of a vehicle with
        swath ``swath_m``) less those this vehicle has flown of it: the member it was taken over from is
        heard again and has flown the rest meanwhile (a split mesh). Kept only if it is shorter."""
        span, area = self._area_span(aid), self.areas.get(aid)
        if span is None or area is None:
            return False
        i0, i1 = span
        k = self.plan.normalise(self._progress).line_index
        start = max(i0, k + 1)
        if start > i1 or i1 + 1 >= len(self.plan.lines) or self.plan.lines[i1 + 1].kind != "navigation":
            return False
        flown = [(ln.start_m[0], ln.start_m[1], ln.end_m[0], ln.end_m[1])
                 for ln in self.plan.lines[i0:start] if ln.kind == "mapping"]
        if flown:  # its own strips flown already are not flown again
            mids = np.array([[0.5 * (a + c), 0.5 * (b + d)] for a, b, c, d in band]).reshape(-1, 2)
            near = segment_distances(mids, np.array(flown, dtype=float)) <= 0.5 * self.vehicle.swath_width_m
            band = [seg for seg, n in zip(band, near, strict=True) if not n]
        prev, out = self.plan.lines[start - 1], self.plan.lines[i1 + 1]
        step = self.params.step_m
        q0 = (*prev.end_m, prev.end_heading_rad, 0.0)
        q1 = (*out.end_m, out.end_heading_rad, 0.0)
        block = band_block(area, self.vehicle, band, swath_m, prev.end_m) if band else ()
        if block:
            a, b = block[0], block[-1]
            new: tuple[Line, ...] = (
                navigation_line(q0, (*a.start_m, a.start_heading_rad, 0.0), self.vehicle, aid, step), *block,
                navigation_line((*b.end_m, b.end_heading_rad, 0.0), q1, self.vehicle, out.task, step))
        else:
            new = (navigation_line(q0, q1, self.vehicle, out.task, step),)
        if sum(ln.length_m for ln in new) >= sum(ln.length_m for ln in self.plan.lines[start:i1 + 2]) - 1.0:
            return False
        lines = (*self.plan.lines[:start], *new, *self.plan.lines[i1 + 2:])
        sp = self.plan.start_pitch_rad
        pitch = (*sp[:start], *(0.0,) * len(new), *sp[i1 + 2:])
        before = self.plan.flight_time_s
        self._set_plan(VehiclePlan(self.plan.vehicle_id, lines, self.plan.speed_m_s, self.plan.point_tasks,
                                   pitch))
        self._log("trimmed", aid, lines=len([ln for ln in block if ln.kind == "mapping"]),
                  saved_s=before - self.plan.flight_time_s)
        return True

    def _remove_area(self, aid: str) -> None:
        """An area task no longer held (granted to a better bidder before it was entered) leaves the plan."""
        self._area_held.pop(aid, None)
        if aid not in self._area_locked and self._cut_area(aid):
            self._log("removed", aid, task_kind="area")

    def _yield_areas(self) -> None:
        """A pre-planned area another vehicle has started or finished (it took it over while it could not
        hear this one, from what this one had broadcast): its lines not yet entered leave the plan
        (``handed_over``). One taken over and not started goes back to this vehicle as soon as the taker
        hears it (:meth:`_give_areas_back`), so it is kept meanwhile."""
        for aid in sorted(_areas_ahead(self.plan, self._progress) - set(self._area_held)
                          - set(self.handed_over)):
            rec = self.auction.record(aid)
            if rec is None or rec.holder in (None, self.id) or rec.status not in ("locked", "done"):
                continue
            self.handed_over[aid] = rec.holder
            cut = self._cut_area(aid)
            self._log("handed_over", aid, to=rec.holder, cut=cut)

    def _execute_areas(self) -> None:
        """An area task is locked once its way in is entered and complete once its lines are flown."""
        k = self.plan.normalise(self._progress).line_index
        for aid in sorted(set(self._area_held) - self._completed):
            span = self._area_span(aid)
            if span is None:
                continue
            if aid not in self._area_locked and k >= span[0]:
                if not self.auction.lock(aid, self._now):
                    self._log("lock_failed", aid, holder=self.auction.holder(aid))
                    self._remove_area(aid)
                    continue
                self._area_locked.add(aid)
                self._urgent = True
                self._log("locked", aid, task_kind="area")
            if aid in self._area_locked and k > span[1]:
                self.auction.complete(aid, self._now)
                self._completed.add(aid)
                self._urgent = True
                self._log("mapped_area", aid)

    def _execute(self) -> None:
        """Lock before each orbit, note its start, complete it after."""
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

    def _publish(self, own: OwnState) -> list[Msg]:
        out: list[Msg] = []
        if self._now - self._last_state_s >= self.params.state_period_s and _finite(own.position_m):
            v = own.speed_m_s
            cw = math.cos(own.pitch_rad)
            vel: Vec3 = (v * cw * math.cos(own.heading_rad), v * cw * math.sin(own.heading_rad),
                         v * math.sin(own.pitch_rad))
            task, progress, peers = self._monitor_fields()
            out.append(VehicleState(self.id, self._next_seq(), self._now, own.t_s, own.position_m, vel,
                                    own.heading_rad, own.pitch_rad,
                                    safety_radius_m=float(self.vehicle.safety_radius_m),
                                    paused=True if self.paused is not None else None,
                                    awaiting_approval=True if self._awaiting else None,
                                    mode=own.mode, armed=own.armed, airborne=bool(own.airborne),
                                    battery_frac=min(1.0, max(0.0, float(own.battery_frac))),
                                    task=task, progress_frac=progress, peers=peers))
            self._last_state_s = self._now
        if self._now - self._last_plan_s >= self.params.plan_period_s:
            out.append(self.plan_summary(own))
            self._last_plan_s = self._now
        return out

    def _monitor_fields(self) -> tuple[str | None, float | None, tuple[str, ...]]:
        """The current task, the plan's progress and the peers in reach, for the ground station's view."""
        task: str | None = None
        progress: float | None = None
        if self.plan.lines:
            k = min(self.plan.normalise(self._progress).line_index, len(self.plan.lines) - 1)
            task = None if self._finished else self.plan.lines[k].task
            flown, left = self.flown_s, self.plan.remaining_time_s(self._progress)
            progress = 1.0 if self._finished else (flown / (flown + left) if flown + left > 0 else 0.0)
        peers = tuple(sorted(v for v in self._heard_at if self.in_contact(v)))
        return task, None if progress is None else min(1.0, max(0.0, progress)), peers

    def plan_summary(self, own: OwnState | None = None) -> PlanSummary:
        """The remaining plan as time-stamped points: here, within ``plan_horizon_s`` one at least every
        ``plan_sample_s`` and as many on turns as keep the chords between them within
        ``plan_chord_tol_m`` of the path (:func:`common.plan.chord_distances`), and every line end
        (expected times at the plan speed from now). A finished vehicle flying home (``own`` airborne)
        broadcasts that flight instead (:meth:`_return_legs`): its plan is flown, but it is still in the
        air, and neighbours must not take it for one flying straight on; one flying a path of its own
        (a courier's leg, a corrected flight home: :meth:`_correct_away`) broadcasts that path."""
        legs_home = self._return_legs(own)
        if legs_home is not None:
            heard = sorted(self._last_heard.items())
            return PlanSummary(self.id, self._next_seq(), self._now, self.revision, (), legs_home,
                               float(legs_home[-1].t_s - self._now), self.flown_s,
                               heard=tuple(h for h, _ in heard) or None,
                               heard_s=tuple(float(t) for _, t in heard) or None,
                               lost=tuple(sorted(self.lost_peers)) or None)
        away = self._away if self._finished and own is not None and own.airborne else None
        plan, p = (self.plan, self._progress) if away is None else (away.plan, away.progress)
        prm = self.params
        v = plan.speed_m_s
        d0 = plan.distance_m(p)
        ends = plan.cumulative_m[p.line_index + 1:]
        horizon = min(d0 + prm.plan_horizon_s * v, plan.length_m)
        samples = chord_distances(plan, d0, horizon, max_step_m=prm.plan_sample_s * v,
                                  fine_step_m=prm.plan_fine_s * v, tolerance_m=prm.plan_chord_tol_m)
        dist = np.unique(np.concatenate([[d0], samples, ends]))
        dist = dist[dist >= d0]
        points = plan.points_at(dist).tolist()
        line_of = np.clip(plan.cumulative_m.searchsorted(dist, side="left") - 1, p.line_index,
                          len(plan.lines) - 1)
        line_of[0] = p.line_index
        times = (self._now + (dist - d0) / v).tolist()
        lines = plan.lines
        legs = []
        for (x, y, z), t, li in zip(points, times, line_of.tolist(), strict=True):
            ln = lines[li]
            legs.append(PlanLeg((x, y, z), t, ln.kind, ln.task))
        tasks = tuple(t for t in dict.fromkeys(ln.task for ln in plan.lines[p.line_index:]) if t is not None)
        heard = sorted(self._last_heard.items())
        return PlanSummary(self.id, self._next_seq(), self._now, self.revision, tasks, tuple(legs),
                           plan.remaining_time_s(p), self.flown_s, heard=tuple(h for h, _ in heard) or None,
                           heard_s=tuple(float(t) for _, t in heard) or None,
                           lost=tuple(sorted(self.lost_peers)) or None)

    def _return_legs(self, own: OwnState | None) -> tuple[PlanLeg, ...] | None:
        """The flight home of a finished, airborne vehicle (not couriering, not landing where it is) as
        time-stamped points: model (1) flown from ``own`` by pursuit of the point above home
        (``common.guidance.pursuit_turn_rate``, the return-to-launch law) until it is there or
        ``plan_horizon_s`` is up, one point every ``plan_fine_s`` turning, every ``plan_sample_s``
        straight. None otherwise (the plan's own points are what it flies)."""
        if (own is None or not own.airborne or not self._finished or self._landing or self._away is not None
                or self._courier is not None or self.paused is not None or not _finite(own.position_m)):
            return None
        v = self.vehicle
        lim = Limits.of(v)
        prm = self.params
        speed, max_rate = float(v.speed_m_s), float(v.max_turn_rate_rad_s)
        fine = prm.plan_fine_s
        home = np.asarray(v.start_m, dtype=float)
        arrive_m = max(speed * fine, 2.0)
        state = np.array([*own.position_m, own.heading_rad, own.pitch_rad], dtype=float)

        def leg(xyz: Sequence[float] | np.ndarray, t: float) -> PlanLeg:
            return PlanLeg((float(xyz[0]), float(xyz[1]), float(xyz[2])), t, "navigation", None)

        legs = [leg(state, self._now)]
        t, t_last, turning = self._now, self._now, False
        while t - self._now < prm.plan_horizon_s:
            dx, dy = home[0] - state[0], home[1] - state[1]
            to_home = math.hypot(dx, dy)
            eta = (math.atan2(dy, dx) - state[3] + math.pi) % (2.0 * math.pi) - math.pi
            arc_rate = 2.0 * speed * math.sin(eta) / max(to_home, 1e-6)
            if abs(eta) < 0.5 * math.pi and abs(arc_rate) <= max_rate:
                # on the arc through home the pursuit law holds its rate: the rest is that arc, one
                # point as often as keeps its chords within plan_chord_tol_m (the altitude: straight
                # towards home's at the pitch limits)
                arc_s = (to_home if abs(eta) < 1e-9 else to_home * eta / math.sin(eta)) / speed
                radius = speed / max(abs(arc_rate), 1e-9)
                half = math.acos(max(-1.0, 1.0 - prm.plan_chord_tol_m / radius))
                step_s = min(max(2.0 * half * radius / speed, fine), prm.plan_sample_s)
                n = max(1, math.ceil(arc_s / step_s))
                flat = np.array([state[0], state[1], state[2], state[3], 0.0])
                up, down = speed * math.sin(float(v.pitch_max_rad)), speed * math.sin(-float(v.pitch_min_rad))
                for j in range(1, n + 1):
                    tau = arc_s * j / n
                    x, y = kin_step(flat, np.array([arc_rate, 0.0]), tau, lim)[:2]
                    z = state[2] + min(max(home[2] - state[2], -down * tau), up * tau)
                    legs.append(leg((x, y, z), t + tau))
                return tuple(legs)
            # turning onto that arc (or straight while home is inside the turning circle), as the
            # autopilot steps it
            rate = float(pursuit_turn_rate(state[:2], state[3], home[:2], speed, max_rate))
            pitch = float(climb_pitch_rate(state[2], state[4], home[2], speed, lim))
            if rate != 0.0 and not turning and t_last < t:
                legs.append(leg(state, t))  # where the straight run ends
            turning = rate != 0.0
            state = kin_step(state, np.array([rate, pitch]), fine, lim)
            t += fine
            there = math.hypot(state[0] - home[0], state[1] - home[1]) <= arrive_m  # checked after a step
            if there or turning or t - t_last >= prm.plan_sample_s - 1e-9:
                legs.append(leg(state, t))
                t_last = t
            if there:
                break
        return tuple(legs) if len(legs) > 1 else None

    def _log(self, kind: str, ident: str, **data: object) -> None:
        clean = {k: (_num(v) if isinstance(v, float) else v) for k, v in data.items()}
        self._events.append(Event(self._now, self.id, kind, ident, clean))
