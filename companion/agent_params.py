"""The agent's knobs (:class:`AgentParams`); every default is explained in docs/agent.md."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from common.orbits import OrbitParams
from common.valuation import ValuationParams
from companion.auction import AuctionParams
from companion.correction import CorrectionParams
from companion.relayout import RelayoutParams
from companion.rings import RingParams

LOCATE_BEHIND_M = 50.0
"""The vehicle's progress along its plan is searched for this far behind the last progress (and
``AgentParams.locate_ahead_m`` ahead): a vehicle does not fly backwards along its path, so the window
behind only absorbs the follower's error."""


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
    locate_ahead_m: float = 200.0  # progress search window ahead (at least 3 steps of flight)
    # lost: the vehicle farther than ``lost_offset_m`` (None: 2 turn radii + 50 m) from its progress point
    # for ``relocate_after_s``: progress moves to the earliest point ahead (not past the first half of an
    # unmeasured orbit) within ``relocate_offset_m`` (None: half a turn radius + 30 m) of it and
    # ``agent.RELOCATE_HEADING_DEG`` of its course
    lost_offset_m: float | None = None
    relocate_offset_m: float | None = None
    relocate_after_s: float = 4.0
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
    sweep_transit: bool = True  # ... or its pre-planned navigation legs between tasks
    sweeper_heard_s: float = 5.0  # a left target the market does not know once its sweeper has been in
    # reach this long (its gossip would have carried it) goes on the market if the sweeper's plan, as
    # broadcast since, no longer passes it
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
    # the newest plan copy this vehicle holds of a peer silent to it is relayed to a neighbour in reach
    # whose copy is older (companion.relay; False: plan copies travel only from their own vehicle)
    relay_plans: bool = False

    def __post_init__(self) -> None:
        positive = ("cycle_period_s", "state_period_s", "plan_period_s", "plan_sample_s", "step_m",
                    "plan_chord_tol_m", "plan_fine_s")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: must be > 0, got {value}")
        for name in ("valuation_refresh_s", "plan_horizon_s", "lock_lead_s", "finish_tolerance_m",
                     "locate_ahead_m", "contact_timeout_s", "sweeper_heard_s", "courier_wait_s",
                     "courier_loiter_s", "relocate_after_s", "replan_lead_s", "watchdog_slack",
                     "watchdog_margin_s", "lost_evidence_s", "split_window_s", "approval_wait_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name}: must be >= 0, got {value}")
        lost = self.lost_offset_m
        if lost is not None and not (math.isfinite(lost) and lost > 0):
            raise ValueError(f"lost_offset_m: must be > 0 or None, got {self.lost_offset_m}")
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
