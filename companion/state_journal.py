"""The state journal (docs/agent.md "Losing a member"): what a restarted companion needs to go on
from where its vehicle is (the plan and the progress on it, the tasks measured, released and handed
on, the market as this vehicle knew it), written as JSON-ready data and read back into a new
:class:`~companion.agent.Agent`."""

from __future__ import annotations

import base64
import binascii
from collections import Counter
from typing import TYPE_CHECKING, Any

from common.agent_io import SeenObstacle
from common.errors import PlanError
from common.messages import MarketState, MessageError
from common.messages import decode as decode_message
from common.messages import encode as encode_message
from common.plan import Progress, VehiclePlan, vehicle_plan_from_json, vehicle_plan_to_json
from common.types import Vehicle
from companion.agent_params import AgentParams

if TYPE_CHECKING:
    from companion.agent import Agent

JOURNAL_VERSION = 1


def journal(agent: Agent, now: float) -> dict[str, object]:
    """What a restarted companion needs to go on from where its vehicle is (JSON-ready): the plan
    as it is now and the progress on it, the revision, what was measured, released, handed on, and
    the market as this vehicle knew it (docs/agent.md "Losing a member")."""
    obstacles = [[o.id, list(o.center_m), o.radius_m, o.height_m]
                 for o in agent.known_obstacles.values()]
    return {
        "version": agent.JOURNAL_VERSION, "vehicle": agent.id, "t_s": float(now),
        "t0_s": agent._t0, "revision": agent.revision, "seq": agent._seq,
        "ground_s": agent._ground_s, "flew": agent._flew,
        "plan": vehicle_plan_to_json(agent.plan),
        "progress": [agent._progress.line_index, agent._progress.along_m],
        "finished": agent._finished, "recalled": agent._recalled, "was_airborne": agent._was_airborne,
        "completed": sorted(agent._completed), "locked": sorted(agent._locked),
        "started": sorted(agent._started),
        "seen_targets": sorted(agent._seen_targets), "skip": sorted(agent._skip),
        "released": dict(agent.released), "abandoned_areas": dict(agent.abandoned_areas),
        "unmeasurable": dict(agent.unmeasurable), "area_held": dict(agent._area_held),
        "area_locked": sorted(agent._area_locked), "handed_over": dict(agent.handed_over),
        "area_started": sorted(agent._area_started), "relaunches": dict(agent._relaunches),
        "relaunch_approved": agent._approved, "awaiting_approval": dict(agent._awaiting),
        "obstacles": obstacles,
        # the market as the mesh carries it (the message codec's bytes, base64)
        "market": base64.b64encode(encode_message(agent.auction.market_state(now))).decode("ascii"),
    }


def from_journal(cls: type[Agent], vehicle: Vehicle, preplan: VehiclePlan, journal: dict[str, object], *,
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
