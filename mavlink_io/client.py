"""``MavlinkClient``: runs the pure protocol machines of :mod:`common.mavproto` over a ``Link``.

Blocking helpers, one vehicle at a time (one client per thread if several run at once)::

    with Link("udpin:127.0.0.1:14540") as link:          # or "serial:/dev/ttyACM0:921600", "tcp:..."
        client = MavlinkClient(link)
        sysid = client.wait_heartbeat(timeout_s=10)
        result = client.upload_mission(items)
        check = client.download_mission()
        client.arm(); client.takeoff(); client.start_mission()

While a helper waits it keeps reading: every message updates the per-system telemetry, and the
client sends its own GCS heartbeat once per ``heartbeat_period_s``. Timeouts and retry budgets are
measured on the injected :class:`Clock` (simulated seconds with a :class:`ScaledClock`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, Protocol

from common.mavproto import (
    MAV_AUTOPILOT_INVALID,
    MAV_STATE_ACTIVE,
    MAV_TYPE_GCS,
    CommandResult,
    CommandSender,
    LandedState,
    Machine,
    MavCmd,
    MissionClearer,
    MissionDownloader,
    MissionItem,
    MissionResult,
    MissionUploader,
    Msg,
    SetCurrent,
    SetCurrentResult,
    Telemetry,
    TelemetryTracker,
    Timing,
    set_mode_params,
)
from mavlink_io.clock import Clock, WallClock
from mavlink_io.link import Link

AUTOPILOT_COMPONENT = 1
CLIENT_TIMING = Timing(timeout_s=1.0, retries=5, adaptive=True, min_timeout_s=0.05)


class LinkTimeout(Exception):
    """No vehicle answered in time (no heartbeat, or a condition never became true)."""


class _Machine(Machine, Protocol):
    def next_deadline(self) -> float: ...


class MavlinkClient:
    """The ground side of one MAVLink link (see the module docstring)."""

    def __init__(self, link: Link, clock: Clock | None = None, *, timing: Timing = CLIENT_TIMING,
                 heartbeat_period_s: float = 1.0, target_component: int = AUTOPILOT_COMPONENT,
                 max_wait_s: float = 0.05) -> None:
        self.link = link
        self.clock: Clock = clock or WallClock()
        self.timing = timing
        self.heartbeat_period_s = heartbeat_period_s
        self.target_component = target_component
        self.max_wait_s = max_wait_s  # longest single socket wait (clock seconds)
        self.system_id: int | None = None  # the vehicle, once a heartbeat named it
        self.trackers: dict[int, TelemetryTracker] = {}
        self.listeners: list[Callable[[Msg, float], None]] = []
        self._next_heartbeat_s = -math.inf

    # ------------------------------------------------------------------------------ the loop
    def telemetry(self, system_id: int | None = None) -> Telemetry:
        sid = self._sid(system_id)
        tracker = self.trackers.get(sid)
        return tracker.value if tracker is not None else Telemetry(system_id=sid)

    def pump(self, wait_s: float = 0.0) -> list[Msg]:
        """Read for up to ``wait_s`` clock seconds; update telemetry; heartbeat if due. Returns what came."""
        now = self.clock.now()
        if now >= self._next_heartbeat_s:
            self._next_heartbeat_s = now + self.heartbeat_period_s
            self.link.send(Msg("HEARTBEAT", {"type": MAV_TYPE_GCS, "autopilot": MAV_AUTOPILOT_INVALID,
                                             "base_mode": 0, "custom_mode": 0,
                                             "system_status": MAV_STATE_ACTIVE, "mavlink_version": 3}))
        wait = min(max(wait_s, 0.0), self._next_heartbeat_s - now)
        msgs = self.link.receive(wait / self.clock.speed_factor)
        now = self.clock.now()
        for msg in msgs:
            if msg.src_system == self.link.system_id and msg.src_component == self.link.component_id:
                continue  # our own echo on a shared port
            if msg.name == "HEARTBEAT" and msg.src_component == self.target_component and \
                    msg.get("type") != MAV_TYPE_GCS and self.system_id is None:
                self.system_id = msg.src_system
            tracker = self.trackers.get(msg.src_system)
            if tracker is None and msg.name == "HEARTBEAT" and msg.get("type") != MAV_TYPE_GCS:
                tracker = self.trackers[msg.src_system] = TelemetryTracker(msg.src_system)
            if tracker is not None:
                tracker.feed(msg, now)
            for listener in self.listeners:
                listener(msg, now)
        return msgs

    def run(self, machine: _Machine, *, limit_s: float | None = None) -> None:
        """Drive one protocol machine until it is done (or ``limit_s`` clock seconds have passed)."""
        start = self.clock.now()
        while True:
            now = self.clock.now()
            for out in machine.poll(now):
                self.link.send(out)
            if machine.done or (limit_s is not None and now - start > limit_s):
                return
            wait = min(self.max_wait_s, max(machine.next_deadline() - now, 0.0))
            for msg in self.pump(wait):
                machine.feed(msg, self.clock.now())

    def wait_heartbeat(self, timeout_s: float = 10.0, system_id: int | None = None) -> int:
        """Wait for an autopilot heartbeat (of ``system_id``, or any); returns the vehicle's system id."""
        deadline = self.clock.now() + timeout_s
        while True:
            if system_id is not None:
                t = self.trackers.get(system_id)
                if t is not None and t.value.last_heartbeat_s is not None:
                    self.system_id = system_id
                    return system_id
            elif self.system_id is not None:
                return self.system_id
            left = deadline - self.clock.now()
            if left <= 0:
                raise LinkTimeout(f"no heartbeat within {timeout_s:g} s on {self.link.spec}")
            self.pump(min(left, self.max_wait_s))

    def wait_until(self, condition: Callable[[Telemetry], bool], timeout_s: float,
                   system_id: int | None = None) -> Telemetry:
        """Pump until ``condition(telemetry)`` holds; :class:`LinkTimeout` after ``timeout_s``."""
        deadline = self.clock.now() + timeout_s
        while True:
            t = self.telemetry(system_id)
            if condition(t):
                return t
            left = deadline - self.clock.now()
            if left <= 0:
                raise LinkTimeout(f"condition not met within {timeout_s:g} s on {self.link.spec}")
            self.pump(min(left, self.max_wait_s))

    def _sid(self, system_id: int | None) -> int:
        sid = system_id if system_id is not None else self.system_id
        if sid is None:
            raise LinkTimeout(f"no vehicle known on {self.link.spec}: call wait_heartbeat first")
        return sid

    def _kw(self, system_id: int | None, timing: Timing | None) -> dict[str, Any]:
        return {"target_system": self._sid(system_id), "target_component": self.target_component,
                "timing": timing or self.timing, "own_system": self.link.system_id}

    # ------------------------------------------------------------------------------ missions
    def upload_mission(self, items: Sequence[MissionItem], *, system_id: int | None = None,
                       timing: Timing | None = None) -> MissionResult:
        m = MissionUploader(items, **self._kw(system_id, timing))
        self.run(m)
        assert m.result is not None
        return m.result

    def download_mission(self, *, system_id: int | None = None,
                         timing: Timing | None = None) -> MissionResult:
        m = MissionDownloader(**self._kw(system_id, timing))
        self.run(m)
        assert m.result is not None
        return m.result

    def clear_mission(self, *, system_id: int | None = None, timing: Timing | None = None) -> MissionResult:
        m = MissionClearer(**self._kw(system_id, timing))
        self.run(m)
        assert m.result is not None
        return m.result

    def set_current(self, seq: int, *, system_id: int | None = None,
                    timing: Timing | None = None) -> SetCurrentResult:
        m = SetCurrent(seq, **self._kw(system_id, timing))
        self.run(m)
        assert m.result is not None
        return m.result

    # ------------------------------------------------------------------------------ commands
    def command_long(self, command: int, params: Sequence[float] = (), *, system_id: int | None = None,
                     timing: Timing | None = None, in_progress_timeout_s: float = 10.0) -> CommandResult:
        m = CommandSender(command, params, in_progress_timeout_s=in_progress_timeout_s,
                          **self._kw(system_id, timing))
        self.run(m)
        assert m.result is not None
        return m.result

    def command_int(self, command: int, frame: int, params: Sequence[float] = (), *,
                    system_id: int | None = None, timing: Timing | None = None) -> CommandResult:
        """``params`` 5 and 6 are the integer x / y (lat, lon * 1e7 in global frames), 7 is z."""
        m = CommandSender(command, params, frame=frame, **self._kw(system_id, timing))
        self.run(m)
        assert m.result is not None
        return m.result

    def arm(self, *, system_id: int | None = None, force: bool = False) -> CommandResult:
        return self.command_long(MavCmd.COMPONENT_ARM_DISARM, (1.0, 21196.0 if force else 0.0),
                                 system_id=system_id)

    def disarm(self, *, system_id: int | None = None, force: bool = False) -> CommandResult:
        return self.command_long(MavCmd.COMPONENT_ARM_DISARM, (0.0, 21196.0 if force else 0.0),
                                 system_id=system_id)

    def takeoff(self, altitude_amsl_m: float | None = None, *, system_id: int | None = None) -> CommandResult:
        """``MAV_CMD_NAV_TAKEOFF``; without an altitude PX4 climbs to ``MIS_TAKEOFF_ALT`` above home."""
        alt = math.nan if altitude_amsl_m is None else altitude_amsl_m
        return self.command_long(MavCmd.NAV_TAKEOFF, (-1.0, 0.0, 0.0, math.nan, math.nan, math.nan, alt),
                                 system_id=system_id)

    def request_message(self, message_id: int, *, system_id: int | None = None) -> CommandResult:
        """``MAV_CMD_REQUEST_MESSAGE``: ask for one message now (242 HOME_POSITION, 148 AUTOPILOT_VERSION)."""
        return self.command_long(MavCmd.REQUEST_MESSAGE, (float(message_id),), system_id=system_id)

    def set_mode(self, mode: str, *, system_id: int | None = None) -> CommandResult:
        """PX4 flight mode by name (``AUTO.MISSION``, ``AUTO.RTL``, ``AUTO.LOITER``, ``OFFBOARD``...)."""
        return self.command_long(MavCmd.DO_SET_MODE, set_mode_params(mode), system_id=system_id)

    def start_mission(self, *, system_id: int | None = None) -> CommandResult:
        return self.set_mode("AUTO.MISSION", system_id=system_id)

    def return_to_launch(self, *, system_id: int | None = None) -> CommandResult:
        return self.set_mode("AUTO.RTL", system_id=system_id)

    def wait_airborne(self, timeout_s: float, *, min_rel_alt_m: float = 5.0,
                      system_id: int | None = None) -> Telemetry:
        """Until the vehicle reports IN_AIR or is ``min_rel_alt_m`` above home."""
        return self.wait_until(lambda t: t.landed_state is LandedState.IN_AIR
                               or (t.rel_alt_m is not None and t.rel_alt_m >= min_rel_alt_m),
                               timeout_s, system_id)

    def wait_mode(self, mode: str, timeout_s: float, *, system_id: int | None = None) -> Telemetry:
        return self.wait_until(lambda t: t.flight_mode == mode.upper(), timeout_s, system_id)
