"""The agent's autopilot in the same process: :class:`MemoryAutopilotLink`, the in-memory
:class:`~companion.autopilot_link.AutopilotLink` the fleet simulator flies every agent through.

It carries out the agent's commands with the protocol of
:class:`~companion.autopilot_link.MavlinkAutopilotLink`, as calls on an :class:`InProcessAutopilot` (the
vehicle side: ``sitl_mock.sim_autopilot``) instead of MAVLink messages:

- :class:`~common.agent_io.FollowPath` -> a mission upload of the lines, then the current item, then
  ``AUTO.MISSION`` if the vehicle flies another mode. Revision 0 (the pre-plan) is uploaded only if it
  differs from what this link uploaded last; a newer path supersedes one still waiting; a path without
  lines is refused (counted). The item made current is the first line (the agent lays it from where the
  vehicle is), unless the upload took time (``upload_s``): then the vehicle flew on meanwhile and the
  link makes current the line it is on, by the live link's rules
  (:func:`~companion.autopilot_link.leg_at_position` with :func:`~companion.autopilot_link.join_limits` on
  the path's waypoints, orbits cut as the live mission cuts them; never past the first orbit after the
  first line).
- A path uploaded to a vehicle that has flown and is on the ground arms it and starts the mission from
  the ground (a relaunch), only with ``allow_relaunch`` (else ``relaunch_refused``).
- :class:`~common.agent_io.Setpoint` -> the position target, then ``OFFBOARD``;
  :class:`~common.agent_io.ReturnHome` -> ``AUTO.RTL``; :class:`~common.agent_io.Hold` -> ``AUTO.LOITER``.

Commands take effect in the order given, at the next :meth:`MemoryAutopilotLink.poll` (the simulator
polls right after the agent's step); an upload takes ``upload_s`` of fleet time (0: at once), and what
was commanded after it waits for it. Every command the vehicle carried out is noted
(:meth:`MemoryAutopilotLink.pop_applied`), and the vehicle side counts what it received (uploads, current
items, modes, setpoints): the simulator's vehicles fly nothing else.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from common.agent_io import Command, FollowPath, Hold, OwnState, ReturnHome, Setpoint
from common.lines import Line
from common.types import Vehicle
from companion.autopilot_link import densify_lines, is_orbit, join_limits, leg_at_position
from mavlink_io.clock import Clock

__all__ = ["InProcessAutopilot", "MemoryAutopilotLink", "path_waypoints", "same_lines"]


class InProcessAutopilot(Protocol):
    """The vehicle side of :class:`MemoryAutopilotLink`: a MAVLink autopilot's mission, command and
    offboard protocols as calls. Each returns whether it changed what the vehicle flies."""

    @property
    def flight_mode(self) -> str: ...

    @property
    def airborne(self) -> bool: ...

    def own_state(self, t_s: float) -> OwnState: ...

    def upload_mission(self, lines: Sequence[Line], revision: int) -> bool: ...

    def set_current(self, line: int) -> bool: ...

    def set_mode(self, mode: str) -> bool: ...

    def set_position_target(self, position_m: tuple[float, float, float],
                            heading_rad: float | None) -> bool: ...

    def arm(self) -> bool: ...


def path_waypoints(lines: Sequence[Line], spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """``(points (m, 3), line of each leg (m - 1,))``: the lines as the waypoints of a mission (the first
    line's start, then each piece's end; curved lines cut into pieces of about ``spacing_m``)."""
    pts: list[Sequence[float]] = [lines[0].start_m] if lines else []
    leg_line: list[int] = []
    for i, ln in enumerate(lines):
        pieces = densify_lines([ln], spacing_m) if ln.path_m is not None else [ln]
        for piece in pieces:
            pts.append(piece.end_m)
            leg_line.append(i)
    return np.asarray(pts, dtype=float).reshape(-1, 3), np.asarray(leg_line, dtype=np.intp)


def same_lines(a: Sequence[Line], b: Sequence[Line]) -> bool:
    """Whether two paths fly the same lines (kind, task, and the same points)."""
    return len(a) == len(b) and all(
        x is y or (x.kind == y.kind and x.task == y.task and np.array_equal(x.points(), y.points()))
        for x, y in zip(a, b, strict=True))


@dataclass
class _Upload:
    cmd: FollowPath
    t0_s: float  # when it was commanded
    done_at_s: float | None = None  # when the upload ends (set when it starts)


_Action = _Upload | Setpoint | ReturnHome | Hold


class MemoryAutopilotLink:
    """The agent's autopilot in the same process (see the module docstring)."""

    def __init__(
        self, vehicle: Vehicle, autopilot: InProcessAutopilot, clock: Clock, *, upload_s: float = 0.0,
        allow_relaunch: bool = True, curve_spacing_m: float | None = None,
    ) -> None:
        if not (math.isfinite(upload_s) and upload_s >= 0.0):
            raise ValueError(f"upload_s must be >= 0, got {upload_s}")
        self.vehicle = vehicle
        self.autopilot = autopilot
        self.clock = clock
        self.upload_s = float(upload_s)
        self.allow_relaunch = bool(allow_relaunch)
        self.curve_spacing_m = (max(0.8 * vehicle.turn_radius_m, 25.0) if curve_spacing_m is None
                                else float(curve_spacing_m))
        self.stats: Counter[str] = Counter()
        self.path_revision: int | None = None  # revision of the path the vehicle now flies
        self._queue: deque[_Action] = deque()
        self._uploaded: tuple[Line, ...] | None = None
        self._applied: list[tuple[str, int | None]] = []
        self._paused = False
        self._flown = False  # the vehicle has been airborne (a path uploaded on the ground relaunches it)

    # ---- the AutopilotLink protocol ------------------------------------------------------------------
    @property
    def paused(self) -> bool:
        return self._paused

    def fleet_time(self) -> float | None:
        return self.clock.now()

    def own_state(self, t_s: float) -> OwnState | None:
        return self.autopilot.own_state(t_s)

    def pop_override(self) -> str | None:
        return None  # no operator takes a simulated vehicle over

    def resume(self) -> None:
        self._paused = False

    def apply(self, commands: Sequence[Command]) -> None:
        """Queue the agent's commands; they take effect at the next :meth:`poll`."""
        if self._paused:
            self.stats["paused_dropped"] += len(commands)
            return
        now = self.clock.now()
        for cmd in commands:
            self.stats[type(cmd).__name__] += 1
            if isinstance(cmd, FollowPath):
                if not cmd.lines:
                    self.stats["empty_paths"] += 1
                    continue
                if cmd.revision == 0 and self._uploaded is not None and same_lines(cmd.lines, self._uploaded):
                    self.path_revision = 0
                    continue
                waiting = [a for a in self._queue if isinstance(a, _Upload) and a.done_at_s is None]
                if waiting:
                    self.stats["paths_superseded"] += len(waiting)
                    self._queue = deque(a for a in self._queue if not any(a is w for w in waiting))
                self._queue.append(_Upload(cmd, now))
            elif isinstance(cmd, (Setpoint, ReturnHome, Hold)):
                self._queue.append(cmd)
            else:
                self.stats["command_errors"] += 1

    def poll(self, wait_s: float = 0.0) -> None:
        """Carry out what is due, in order (``wait_s``: nothing to wait for in memory)."""
        now = self.clock.now()
        self._flown = self._flown or self.autopilot.airborne
        while self._queue:
            act = self._queue[0]
            if isinstance(act, _Upload):
                if act.done_at_s is None:
                    act.done_at_s = now + self.upload_s
                if now < act.done_at_s - 1e-9:
                    return
                self._queue.popleft()
                self._uploaded_path(act, now)
                continue
            self._queue.popleft()
            if isinstance(act, Setpoint):
                if self.autopilot.set_position_target(act.position_m, act.heading_rad):
                    self._note("Setpoint")
                if self.autopilot.flight_mode != "OFFBOARD":
                    self.autopilot.set_mode("OFFBOARD")
            elif isinstance(act, ReturnHome):
                if self.autopilot.set_mode("AUTO.RTL"):
                    self._note("ReturnHome")
            elif self.autopilot.set_mode("AUTO.LOITER"):
                self._note("Hold")

    def start(self, lines: Sequence[Line]) -> None:
        """The start-up of :meth:`~companion.autopilot_link.MavlinkAutopilotLink.start`, at once: upload
        ``lines`` (the pre-plan) as the mission, arm, and fly it from its start (``AUTO.MISSION``). The
        agent's first path (revision 0, the same lines) is then not uploaded again."""
        if not lines:
            return
        ap = self.autopilot
        ap.upload_mission(lines, 0)
        self._uploaded = tuple(lines)
        self.stats["uploads_ok"] += 1
        ap.set_current(0)
        ap.arm()
        ap.set_mode("AUTO.MISSION")
        self.path_revision = 0
        self._note("FollowPath", 0)

    @property
    def busy(self) -> bool:
        """Something commanded has not taken effect yet."""
        return bool(self._queue)

    def pop_applied(self) -> list[tuple[str, int | None]]:
        """``(command, revision or None)`` of each command the vehicle carried out since the last call."""
        out, self._applied = self._applied, []
        return out

    # ---- mission ------------------------------------------------------------------------------------
    def _note(self, what: str, revision: int | None = None) -> None:
        self._applied.append((what, revision))

    def _uploaded_path(self, job: _Upload, now: float) -> None:
        cmd = job.cmd
        ap = self.autopilot
        ap.upload_mission(cmd.lines, cmd.revision)
        self._uploaded = tuple(cmd.lines)
        self.stats["uploads_ok"] += 1
        if ap.airborne:
            line = 0 if now <= job.t0_s + 1e-9 else self._current_line(cmd, now - job.t0_s)
            self.stats["relocated"] += line > 0
            ap.set_current(line)
            self.path_revision = cmd.revision
            if ap.flight_mode != "AUTO.MISSION":
                ap.set_mode("AUTO.MISSION")
            self._note("FollowPath", cmd.revision)
        elif self._flown:
            if not self.allow_relaunch:
                self.stats["relaunch_refused"] += 1
                self.path_revision = cmd.revision
                return
            ap.set_current(0)
            ap.arm()
            ap.set_mode("AUTO.MISSION")  # from the ground: take off into the mission
            self.stats["launches"] += 1
            self.path_revision = cmd.revision
            self._note("FollowPath", cmd.revision)
        else:
            self.path_revision = cmd.revision

    def _current_line(self, cmd: FollowPath, elapsed_s: float) -> int:
        """The line the vehicle is on, ``elapsed_s`` after the path was commanded (module docstring)."""
        pts, leg_line = path_waypoints(cmd.lines, self.curve_spacing_m)
        pos = self.autopilot.own_state(self.clock.now()).position_m
        lim = join_limits(self.vehicle, float(cmd.lines[0].length_m), elapsed_s)
        orbit = next((i for i, ln in enumerate(cmd.lines) if i > 0 and is_orbit(ln)), None)
        last_leg = None
        if orbit is not None:
            legs = np.flatnonzero(leg_line < orbit)
            last_leg = int(legs[-1]) if len(legs) else None
        k = leg_at_position(pts, pos, reach_m=lim.reach_m, margin_m=lim.margin_m, last_leg=last_leg,
                            max_offset_m=lim.max_offset_m, on_leg_m=lim.on_leg_m)
        return 0 if k is None else int(leg_line[k])
