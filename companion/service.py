"""The live companion service: the pure agent between a real mesh (Zenoh) and a real autopilot (MAVLink).

::

    svc = CompanionService(agent, link, bus, ServiceConfig(vehicle_id="U1", fleet="demo", speed_factor=40))
    svc.run(stop_event)                        # until stop_event, or done and landed (+ linger)

One loop, one thread (the Zenoh callbacks only queue bytes):

1. ``link.poll(wait)``: MAVLink in (telemetry, acks), the protocol machines, heartbeat, setpoints out;
   the wait is the time to the next agent cycle (at most ``max_wait_s`` wall), so the loop sleeps on
   the socket;
2. every ``agent_period_s`` of fleet time: the mesh's messages since the last cycle
   (``bus.drain_keyed()``) are split into the vehicle's **sensor readings** -- messages on its own
   ``vehicle/<id>/detections`` key whose sender is not a vehicle of the key (the mock's world, or a
   perception node), turned into ``SeenKeyTarget`` / ``SeenObstacle`` -- and the **inbox** (everything
   else; readings meant for other vehicles, and readings on its key in the name of another vehicle of
   the fleet, which is no sensor of this one, are dropped and counted); then
   ``agent.step(now, Observations(own, seen...), inbox)``, ``link.apply(commands)``, and the outbox is
   published on ``agent.keyed(outbox)``.

The operator in command: when the link reports a flight mode it did not command
(``link.pop_override()``, see :mod:`companion.autopilot_link`), the agent is told
(``agent.operator_override(now, mode)``: an ``operator_override`` {mode} event, no more commands, its
key targets released if the vehicle returns or lands, ``paused`` in its ``VehicleState``); a
ground-station ``resume`` for this vehicle (``gcs/command``) unpauses the agent, and then the link.

Time comes from a :class:`~mavlink_io.clock.Clock` reading fleet time: by default :class:`LinkClock`,
the autopilot's (``MavlinkAutopilotLink.fleet_time``, from ``SYSTEM_TIME``) when it sends one, else this
process's clock scaled by ``speed_factor``; a test gives a ``ManualClock``. The agent is driven through
the one agent protocol (``companion.agent_protocol.AgentLike``) and the link through
``companion.autopilot_link.AutopilotLink``: nothing else of either is read. Nothing that arrives can
stop the loop: a failing step is counted (``stats["step_errors"]``, ``last_error``) and the next cycle
runs. Liveliness changes of the other vehicles become events (``peer_alive`` / ``peer_lost``) and
reach an agent that takes them (``agent.peer_gone``: a companion gone and silent for ``lost_after_s``
is a lost member). With ``ServiceConfig.journal_path`` the state journal of an agent that keeps one
(``agent.journal``) is written atomically every ``journal_period_s`` fleet seconds and at the end
(docs/companion.md "Losing a member, restarting").
"""

from __future__ import annotations

import json
import math
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from common import keys
from common.agent_io import Event, Observations, OwnState, SeenKeyTarget, SeenObstacle
from common.fileio import OutputError, write_atomic
from common.messages import Msg, ObstacleReport, TaskAnnouncement
from companion.agent_protocol import AgentLike
from companion.autopilot_link import AutopilotLink
from mavlink_io.clock import Clock

__all__ = ["CompanionService", "KeyedBus", "LinkClock", "ServiceConfig", "agent_step", "split_inbox",
           "sensor_reading"]


LATE_STEP_PERIODS = 2.0  # an agent step this many periods after the one before is late (stats)


class KeyedBus(Protocol):
    def publish(self, key: str, msg: Msg) -> None: ...

    def drain_keyed(self) -> list[tuple[str, Msg]]: ...


class LinkClock:
    """Fleet time of the live service (a :class:`~mavlink_io.clock.Clock`): the autopilot's
    (``link.fleet_time()``) once it sends one, else this process's Unix time running ``speed_factor`` x
    from the moment the clock was made."""

    def __init__(self, link: AutopilotLink, speed_factor: float = 1.0) -> None:
        self.link = link
        self.speed_factor = float(speed_factor)
        self._local0 = time.time()
        self._wall0 = time.monotonic()

    def now(self) -> float:
        t = self.link.fleet_time()
        if t is not None:
            return t
        return self._local0 + (time.monotonic() - self._wall0) * self.speed_factor

    def sleep(self, dt_s: float) -> None:
        if dt_s > 0:
            time.sleep(dt_s / self.speed_factor)


@dataclass(frozen=True)
class ServiceConfig:
    vehicle_id: str
    fleet: str = "demo"
    agent_period_s: float = 1.0  # fleet seconds between agent steps
    speed_factor: float = 1.0  # fleet seconds per wall second (the mock's --speed)
    max_wait_s: float = 0.02  # longest socket wait per loop (wall)
    linger_s: float = 20.0  # after done and landed, keep gossiping this long (fleet seconds), then stop
    settle_s: float = 120.0  # finished and landed but holding a task it cannot fly: stop after this long
    exit_when_done: bool = True
    max_time_s: float | None = None  # stop after this much fleet time (None: no limit)
    status_period_s: float = 0.0  # wall seconds between status lines (0: none)
    # the agent's state journal (Agent.journal), written atomically this often (fleet seconds) and at the
    # end: what a restarted companion goes on from (comap-companion --state-dir); None: no journal
    journal_path: str | None = None
    journal_period_s: float = 10.0


def sensor_reading(msg: Msg) -> SeenKeyTarget | SeenObstacle | None:
    """A detection message as the agent's observation (None: not a reading)."""
    if isinstance(msg, TaskAnnouncement):
        t = msg.task
        return SeenKeyTarget(t.task_id, t.position_m, t.sensors, t.survey_radius_m, t.survey_time_s)
    if isinstance(msg, ObstacleReport):
        return SeenObstacle(msg.obstacle_id, msg.center_m, msg.radius_m, msg.height_m)
    return None


def split_inbox(
    items: Sequence[tuple[str, Msg]], vehicle_id: str, counters: Counter[str] | None = None,
    fleet: Collection[str] = (),
) -> tuple[list[Msg], list[SeenKeyTarget], list[SeenObstacle]]:
    """``(inbox, key targets seen, obstacles seen)`` of what the mesh brought (see the module docstring);
    ``fleet``: the vehicle ids whose messages on this vehicle's detections key are not readings."""
    c = counters if counters is not None else Counter()
    inbox: list[Msg] = []
    seen_kt: dict[str, SeenKeyTarget] = {}
    seen_ob: dict[str, SeenObstacle] = {}
    for key, msg in items:
        try:
            parsed = keys.parse(key)
        except keys.KeyNameError:
            c["foreign_keys"] += 1
            continue
        if parsed.kind == "vehicle" and parsed.topic == "detections" and msg.sender != parsed.name:
            if parsed.name != vehicle_id:
                c["others_readings"] += 1
                continue
            if msg.sender in fleet:
                c["foreign_readings"] += 1  # another vehicle is not this vehicle's sensor
                continue
            reading = sensor_reading(msg)
            if isinstance(reading, SeenKeyTarget):
                seen_kt[reading.id] = reading
            elif isinstance(reading, SeenObstacle):
                seen_ob[reading.id] = reading
            else:
                c["bad_readings"] += 1
                continue
            c["readings"] += 1
            continue
        inbox.append(msg)
    return inbox, list(seen_kt.values()), list(seen_ob.values())


def _jsonable(x: object) -> object:
    """numpy scalars and sets in a journal as JSON."""
    if isinstance(x, set | frozenset | tuple):
        return sorted(x) if isinstance(x, set | frozenset) else list(x)
    item = getattr(x, "item", None)
    if callable(item):
        return item()
    raise TypeError(f"not JSON: {type(x).__name__}")


def agent_step(agent: AgentLike, link: AutopilotLink, now: float, observations: Observations,
               inbox: Sequence[Msg], stats: Counter[str]) -> list[Msg]:
    """One agent cycle, as the live service and the fleet simulator both run it: an operator's mode
    change the link saw goes to the agent first, then ``agent.step``; a ground-station resume that reached
    the agent unpauses the link; the commands go to the link (``link.apply``). Returns the outbox (to be
    published on ``agent.keyed(outbox)``); an exception of the step is the caller's to count."""
    mode = link.pop_override()
    if mode is not None:
        stats["operator_overrides"] += 1
        agent.operator_override(now, mode)
    commands, outbox = agent.step(now, observations, inbox)
    stats["steps"] += 1
    if link.paused and agent.paused is None:
        link.resume()  # the ground station's resume reached the agent
        stats["operator_resumes"] += 1
    link.apply(commands)
    return outbox


def _event_dict(e: Event) -> dict[str, Any]:
    d: dict[str, Any] = {"t": float(e.t_s), "vehicle": e.vehicle, "kind": e.kind, "id": e.id}
    for k, v in e.data.items():
        d.setdefault(k, v)
    return d


class CompanionService:
    """The loop of one companion (see the module docstring)."""

    def __init__(
        self, agent: AgentLike, link: AutopilotLink, bus: KeyedBus, config: ServiceConfig,
        *, on_event: Callable[[dict[str, Any]], None] | None = None,
        status: Callable[[str], None] | None = None, clock: Clock | None = None,
    ) -> None:
        self.agent = agent
        self.link = link
        self.bus = bus
        self.config = config
        self.clock: Clock = clock if clock is not None else LinkClock(link, config.speed_factor)
        self.on_event = on_event
        self.status = status
        self.stats: Counter[str] = Counter()
        self.events: list[dict[str, Any]] = []
        self.last_error = ""
        self.last_own: OwnState | None = None
        self.finished_reason = ""
        self._t_first: float | None = None
        self._quiet_since: float | None = None  # finished, landed, and no peer active since then
        self._last_status = -math.inf
        self._alive: set[str] = set()
        self._journal_at = -math.inf
        self._last_cycle: float | None = None

    # ------------------------------------------------------------------------------ time
    def now(self) -> float:
        """Fleet time (the service's clock)."""
        return self.clock.now()

    # ------------------------------------------------------------------------------ one cycle
    def _event(self, d: dict[str, Any]) -> None:
        self.events.append(d)
        if self.on_event is not None:
            try:
                self.on_event(d)
            except Exception:  # noqa: BLE001 - a logging sink must not stop the vehicle
                self.stats["event_sink_errors"] += 1

    def _liveliness(self, now: float) -> None:
        pop = getattr(self.bus, "pop_liveliness", None)
        if pop is None:
            return
        for vid, alive in pop():
            if vid == self.config.vehicle_id:
                continue
            gone = getattr(self.agent, "peer_gone", None)
            if alive and vid not in self._alive:
                self._alive.add(vid)
                self._event({"t": now, "vehicle": self.config.vehicle_id, "kind": "peer_alive", "id": vid})
                if gone is not None:
                    gone(vid, False)
            elif not alive and vid in self._alive:
                self._alive.discard(vid)
                self._event({"t": now, "vehicle": self.config.vehicle_id, "kind": "peer_lost", "id": vid})
                if gone is not None:
                    gone(vid, True)  # its companion is gone: silent long enough, it is a lost member

    def cycle(self, now: float) -> None:
        """One agent step at fleet time ``now`` (errors counted, never raised)."""
        own = self.link.own_state(now)
        if own is None:
            self.stats["no_position"] += 1
            return
        self.last_own = own
        try:
            items = self.bus.drain_keyed()
        except Exception:  # noqa: BLE001
            self.stats["bus_errors"] += 1
            items = []
        inbox, kts, obs = split_inbox(items, self.config.vehicle_id, self.stats, self.agent.peers)
        self._liveliness(now)
        try:
            outbox = agent_step(self.agent, self.link, now, Observations(own, tuple(kts), tuple(obs)), inbox,
                                self.stats)
        except Exception:  # noqa: BLE001 - a bug in a step must not crash the vehicle's companion
            self.stats["step_errors"] += 1
            self.last_error = traceback.format_exc()
            return
        try:
            for key, msg in self.agent.keyed(outbox):
                self.bus.publish(key, msg)
                self.stats["published"] += 1
        except Exception:  # noqa: BLE001
            self.stats["publish_errors"] += 1
            self.last_error = traceback.format_exc()
        for e in self.agent.pop_events():
            self._event(_event_dict(e))
        if self.config.journal_path is not None and now - self._journal_at >= self.config.journal_period_s:
            self.write_journal(now)

    def write_journal(self, now: float) -> None:
        """Write the agent's state journal (atomic: a kill mid-write leaves the previous one)."""
        journal = getattr(self.agent, "journal", None)
        path = self.config.journal_path
        if journal is None or path is None:
            return
        self._journal_at = now
        try:
            write_atomic(path, json.dumps(journal(now), default=_jsonable))
            self.stats["journal_writes"] += 1
        except (OutputError, TypeError, ValueError):
            self.stats["journal_errors"] += 1
            self.last_error = traceback.format_exc()

    def _print_status(self, now: float) -> None:
        if self.status is None or self.config.status_period_s <= 0:
            return
        wall = self.clock.now() / self.clock.speed_factor
        if wall - self._last_status < self.config.status_period_s:
            return
        self._last_status = wall
        own = self.last_own
        pos = "-" if own is None else "({:.0f}, {:.0f}, {:.0f})".format(*own.position_m)
        tasks = sorted(self.agent.plan.point_tasks)
        self.status(f"t={now - (self._t_first or now):7.1f}s pos={pos} steps={self.stats['steps']} "
                    f"tasks={','.join(tasks) or '-'} done={self.agent.done} "
                    f"errors={self.stats['step_errors']}")

    def peers_active(self) -> list[str]:
        """Neighbours that may still need this vehicle: alive (when the bus tells liveliness) and, by
        their last ``VehicleState``, in the air or moving. A landed vehicle stays available while one
        flies: a target found late can still go to it (it is sent out again), so it must not exit."""
        neighbours = self.agent.neighbours
        watch = hasattr(self.bus, "pop_liveliness")
        out = []
        for vid, st in neighbours.items():
            if vid == self.config.vehicle_id or (watch and vid not in self._alive):
                continue
            speed = math.sqrt(sum(float(v) ** 2 for v in st.velocity_m_s))
            if float(st.position_m[2]) > 2.0 or speed > 1.0:
                out.append(vid)
        return sorted(out)

    def _should_stop(self, now: float) -> str:
        """Why the loop ends now ('' = go on): done, landed and no peer active for ``linger_s``; or
        finished and landed holding only tasks it cannot fly (no able vehicle took them) for ``settle_s``
        with no peer active (not while it waits for the ground station's approval of a relaunch)."""
        cfg = self.config
        finished = self.agent.finished
        landed = self.last_own is not None and not self.last_own.airborne
        if not (cfg.exit_when_done and finished and landed) or self.peers_active():
            self._quiet_since = None
            return ""
        if self._quiet_since is None:
            self._quiet_since = now
        quiet = now - self._quiet_since
        if self.agent.done and quiet >= cfg.linger_s:
            return "done"
        if getattr(self.agent, "awaiting_approval", False):
            return ""  # waiting for the ground station's relaunch (bounded by the agent's approval_wait_s)
        if not self.agent.done and quiet >= cfg.settle_s:
            return "held_unflyable"
        return ""

    def _note_gap(self, now: float) -> None:
        """Measure the companion's own lag: the fleet time since its last agent step (``step_gap_max_ms``)
        and the steps that came more than ``LATE_STEP_PERIODS`` periods after the one before
        (``late_steps``): meanwhile the autopilot flew the old commands and the mesh heard nothing."""
        last, self._last_cycle = self._last_cycle, now
        if last is None:
            return
        gap_ms = round(1e3 * (now - last))
        self.stats["step_gap_max_ms"] = max(self.stats["step_gap_max_ms"], gap_ms)
        if now - last > LATE_STEP_PERIODS * self.config.agent_period_s:
            self.stats["late_steps"] += 1

    # ------------------------------------------------------------------------------ the loop
    def run(self, stop: threading.Event | None = None) -> str:
        """Loop until ``stop`` is set, or (``exit_when_done``, :meth:`_should_stop`) the agent is done, the
        vehicle on the ground and no peer flying for ``linger_s``, or ``max_time_s``. Returns why it
        stopped."""
        cfg = self.config
        stop = stop or threading.Event()
        next_step = -math.inf
        while not stop.is_set():
            now = self.now()
            wait = 0.0 if now >= next_step else min((next_step - now) / cfg.speed_factor, cfg.max_wait_s)
            try:
                self.link.poll(wait)
            except Exception:  # noqa: BLE001
                self.stats["link_errors"] += 1
                self.last_error = traceback.format_exc()
            now = self.now()
            if now < next_step:
                continue
            if self._t_first is None:
                self._t_first = now
            self._note_gap(now)
            self.cycle(now)
            next_step = (now if now - next_step > cfg.agent_period_s else next_step) + cfg.agent_period_s
            self._print_status(now)
            if cfg.max_time_s is not None and now - self._t_first >= cfg.max_time_s:
                self.finished_reason = "max_time"
                break
            why = self._should_stop(now)
            if why:
                self.finished_reason = why
                break
        else:
            self.finished_reason = "stopped"
        if self.config.journal_path is not None and self._t_first is not None:
            self.write_journal(self.now())
        return self.finished_reason
