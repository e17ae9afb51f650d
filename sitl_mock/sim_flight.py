"""Flight of a fleet in the in-process simulator: what each vehicle's autopilot holds, flown on model (1).

The vehicles are the mock autopilot's (``sitl_mock.vehicle``): model (1) (``common.kinematics.step``)
steered by the guidance laws of ``common.guidance``; here they start airborne at their start pose and
fly at cruise speed. A vehicle given a launch wait (``wait_s``, from ``common.launch`` when it shares a
launch site) is on the ground at home (``waiting``, frozen) until :meth:`FleetFlight.depart` puts it
at its start pose, airborne (the take-off climb is not simulated). The vehicle is told what to fly only by
its autopilot (``sitl_mock.sim_autopilot``, which the agent reaches through ``companion.memory_link``):

- :meth:`FleetFlight.follow` (the mission, ``AUTO.MISSION``): the uploaded lines, as one polyline (a
  line's sampled Dubins path or orbit, or its two waypoints), followed with the L1 law of
  ``common.guidance.track_turn_rate`` generalised to a path: the aim point is ``L1``
  (:data:`L1_TURN_RADII`) ahead, *along the path*, of the vehicle's projection on it, and the heading
  rate is that of the arc through the aim point, ``2 V sin(eta) / d`` (exact on a circular arc, so Dubins
  turns and orbits are held), clipped to the turn-rate limit; ``eta`` behind the vehicle turns at the
  limit. The altitude target is the path's altitude at the aim point
  (``common.guidance.climb_pitch_rate``). The projection only moves forward, within a window, so a path
  that crosses itself (an orbit, a leg over an area) cannot make it jump. At the end of the path the
  vehicle loiters around its end point; a path that ends above home ends the vehicle's mission there (it
  "lands": out of the safety accounting, on the ground at home from the next step).
- :meth:`FleetFlight.goto` (the position target, ``OFFBOARD``): pursuit of the point
  (``common.guidance.pursuit_turn_rate``), then a loiter around it.
- :meth:`FleetFlight.return_home` (``AUTO.RTL``): pursuit of the point above home at the start altitude;
  on arrival the vehicle lands.
- :meth:`FleetFlight.loiter` (``AUTO.LOITER``): loiter around where the vehicle is
  (``common.guidance.orbit_turn_rate``).

Each vehicle also records what it is flying: an activity code (:data:`ACTIVITY_NAMES`) and the task of
the line being flown, which is what the run report's time accounting reads.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from common import guidance
from common.arrays import clip
from common.kinematics import OMEGA, PHI, Limits
from common.kinematics import step as kin_step
from common.lines import Line
from common.plan import segment_vectors
from common.types import Vehicle

FloatArray = NDArray[np.float64]

NAV, MAP, MANEUVER, CLOSE_IN, LOITER, SETPOINT, RETURN, HOME, WAITING = range(9)
ACTIVITY_NAMES = ("navigation", "mapping", "maneuver", "close_in", "loiter", "setpoint", "return", "home",
                  "waiting")
"""Activity codes of the flight log; ``home`` is landed (mission over), ``waiting`` on the ground at home
before the vehicle's launch slot (``common.launch``). Neither is airborne."""
ON_GROUND = (HOME, WAITING)

_LAW_L1, _LAW_PURSUIT, _LAW_ORBIT, _LAW_FROZEN = range(4)
L1_TURN_RADII = 0.6
"""Path following: ``L1 = max(0.6 turn radii, 2 s of flight, 3 steps)``. The mock autopilot's waypoint
L1 (``common.guidance.l1_distance_m``, 1.5 turn radii) cuts the corners of a Dubins path by up to
~50 m (measured on paper-4x12); this keeps a fixed-wing within ~5 m of its mapping lines at dt 0.5 s."""
HOME_TOLERANCE_M = 1.0
"""A path whose end is within this of the start pose ends above home."""


@dataclass(frozen=True, eq=False)
class Path:
    """The polyline of an uploaded mission: vertices, cumulative distance, line of each segment."""

    pts: FloatArray  # (m, 3)
    s: FloatArray  # (m,) distance along the path at each vertex
    seg_line: NDArray[np.intp]  # (m - 1,) index of the line each segment belongs to
    activity: NDArray[np.int8]  # (n_lines,) activity code of each line
    task_code: NDArray[np.int16]  # (n_lines,) task code of each line (-1: none)
    revision: int
    ends_home: bool

    @property
    def length_m(self) -> float:
        return float(self.s[-1])

    @cached_property
    def _s_list(self) -> list[float]:
        return [float(v) for v in self.s]

    @cached_property
    def _segments(self) -> tuple[FloatArray, FloatArray]:
        """Each segment's vector and ``1 / |seg|^2`` (``common.plan.segment_vectors``): for projecting
        the vehicles onto the path."""
        return segment_vectors(self.pts[:-1], self.pts[1:])

    @cached_property
    def _pts_list(self) -> list[tuple[float, float, float]]:
        return [(float(p[0]), float(p[1]), float(p[2])) for p in self.pts]

    def point_at(self, s_m: float) -> tuple[float, float, float]:
        """The point at path distance ``s_m`` (clamped to the path), in Python floats (the same
        IEEE arithmetic as the array expression, without its per-call overhead)."""
        s = min(max(s_m, 0.0), self.length_m)
        j = self.segment_at(s)
        sl = self._s_list
        span = sl[j + 1] - sl[j]
        t = (s - sl[j]) / span if span > 0 else 0.0
        p, q = self._pts_list[j], self._pts_list[j + 1]
        return (p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]), p[2] + t * (q[2] - p[2]))

    def segment_at(self, s_m: float) -> int:
        j = bisect.bisect_right(self._s_list, s_m) - 1
        return min(max(j, 0), len(self.pts) - 2)

    def project_first(self, xyz: FloatArray, slack_m: float, from_line: int = 0) -> float:
        """Where a vehicle joins a new path: the earliest point within ``slack_m`` of the nearest one, on
        line ``from_line`` or later."""
        seg, inv = self._segments
        j0 = 0
        if from_line > 0:
            after = np.flatnonzero(self.seg_line >= from_line)
            j0 = int(after[0]) if len(after) else len(seg) - 1
        ap = xyz - self.pts[j0:-1]
        t = clip(np.einsum("ij,ij->i", ap, seg[j0:]) * inv[j0:], 0.0, 1.0)
        d = np.linalg.norm(ap - t[:, None] * seg[j0:], axis=1)
        k = j0 + int(np.flatnonzero(d <= float(d.min()) + slack_m)[0])
        return float(self.s[k] + t[k - j0] * (self.s[k + 1] - self.s[k]))


def line_activity(line: Line, area_ids: frozenset[str]) -> int:
    """Activity code of flying ``line`` (a mapping line not of an area is a close-in orbit)."""
    if line.kind == "navigation":
        return NAV
    if line.kind == "maneuver":
        return MANEUVER
    return MAP if line.task in area_ids else CLOSE_IN


class TaskCodes:
    """Task ids <-> small integer codes of the flight log."""

    def __init__(self) -> None:
        self.names: list[str] = []
        self._codes: dict[str, int] = {}

    def code(self, task: str | None) -> int:
        if task is None:
            return -1
        c = self._codes.get(task)
        if c is None:
            c = self._codes[task] = len(self.names)
            self.names.append(task)
        return c


def build_path(lines: Sequence[Line], revision: int, vehicle: Vehicle, area_ids: frozenset[str],
               codes: TaskCodes) -> Path:
    """The polyline of ``lines`` (consecutive duplicate vertices dropped)."""
    pts: list[FloatArray] = []
    seg_line: list[NDArray[np.intp]] = []
    for i, ln in enumerate(lines):
        p = ln.points()
        if pts:
            p = p[1:] if np.allclose(p[0], pts[-1][-1]) else p
        else:
            pts.append(p[:1])
            p = p[1:]
        if len(p):
            pts.append(p)
            seg_line.append(np.full(len(p), i, dtype=np.intp))
    all_pts = np.vstack(pts) if pts else np.zeros((1, 3))
    if len(all_pts) == 1:
        all_pts = np.vstack([all_pts, all_pts])
        seg_line = [np.zeros(1, dtype=np.intp)]
    seg = np.linalg.norm(np.diff(all_pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    end = all_pts[-1]
    ends_home = (
        bool(lines) and lines[-1].task is None and math.dist(tuple(end), vehicle.start_m) <= HOME_TOLERANCE_M
    )
    return Path(
        pts=all_pts, s=s, seg_line=np.concatenate(seg_line),
        activity=np.array([line_activity(ln, area_ids) for ln in lines] or [NAV], dtype=np.int8),
        task_code=np.array([codes.code(ln.task) for ln in lines] or [-1], dtype=np.int16),
        revision=revision, ends_home=ends_home,
    )


class FleetFlight:
    """The vehicles' state and what each is commanded to fly; :meth:`step` advances all by ``dt``."""

    def __init__(
        self, vehicles: Sequence[Vehicle], area_ids: frozenset[str], codes: TaskCodes | None = None, *,
        dt_s: float = 0.5, l1_turn_radii: float = L1_TURN_RADII, waiting: Sequence[bool] | None = None,
    ) -> None:
        self.vehicles = list(vehicles)
        n = len(self.vehicles)
        self.area_ids = area_ids
        self.codes = codes if codes is not None else TaskCodes()
        self.limits = Limits.stack(self.vehicles)
        self.speed = np.array([v.speed_m_s for v in self.vehicles], dtype=float)
        self.turn_radius = np.array([v.turn_radius_m for v in self.vehicles], dtype=float)
        self.l1 = np.maximum(
            np.maximum(l1_turn_radii * self.turn_radius, 2.0 * self.speed), 3.0 * self.speed * dt_s
        )
        self.loiter_r = np.maximum(1.1 * self.turn_radius, 20.0)
        self.state = np.array(
            [[*v.start_m, v.start_heading_rad, 0.0] for v in self.vehicles], dtype=float
        ).reshape(n, 5)
        self.activity = np.full(n, LOITER, dtype=np.int8)
        self.task_code = np.full(n, -1, dtype=np.int16)
        self.paths: list[Path | None] = [None] * n
        self.s = np.zeros(n)  # progress along the path
        self.target = self.state[:, :3].copy()  # POINT / RETURN target, LOITER centre
        self._law = np.full(n, _LAW_ORBIT, dtype=np.int8)
        for i in range(n):  # loiter ahead-left of the start until the first command
            self._loiter_here(i)
        self.home_at_s: list[float | None] = [None] * n
        self.arrived: list[bool] = [False] * n  # at the end of a path / at the setpoint
        for i, wait in enumerate(waiting or ()):
            if wait:  # on the ground at home until its launch slot (depart)
                self.state[i, :3] = self.vehicles[i].home_m
                self.activity[i] = WAITING
                self._law[i] = _LAW_FROZEN

    def is_waiting(self, i: int) -> bool:
        """On the ground before its launch slot."""
        return bool(self.activity[i] == WAITING)

    def hold_on_ground(self, i: int) -> None:
        """A landed vehicle told to take off again waits on the ground at home (``waiting``) until
        :meth:`release_from_ground` (its site is busy: ``common.launch.site_clear``)."""
        self.activity[i] = WAITING
        self._law[i] = _LAW_FROZEN

    def release_from_ground(self, i: int) -> None:
        """Back to landed at home, ready to apply the take-off command that waited."""
        self.activity[i] = HOME

    def is_airborne(self, i: int) -> bool:
        return bool(self.activity[i] not in ON_GROUND)

    def depart(self, i: int) -> None:
        """The launch slot of a waiting vehicle: at its start pose, airborne, loitering until commanded."""
        v = self.vehicles[i]
        self.state[i] = (*v.start_m, v.start_heading_rad, 0.0)
        self.activity[i] = LOITER
        self._loiter_here(i)

    # ---- commands ----------------------------------------------------------------------------------
    def _loiter_here(self, i: int) -> None:
        """Loiter on a circle through the current position, turning left (centre one radius abeam)."""
        x, y, z, hd = self.state[i, 0], self.state[i, 1], self.state[i, 2], self.state[i, PHI]
        r = self.loiter_r[i]
        self.target[i] = (x - r * math.sin(hd), y + r * math.cos(hd), z)
        self._law[i] = _LAW_ORBIT

    def build_path(self, i: int, lines: Sequence[Line], revision: int) -> Path:
        """The polyline vehicle ``i`` flies for ``lines`` (an uploaded mission)."""
        return build_path(lines, revision, self.vehicles[i], self.area_ids, self.codes)

    def follow(self, i: int, path: Path, from_line: int = 0) -> None:
        """Fly ``path`` (the mission), joining it at the earliest point near the vehicle on or after line
        ``from_line`` (the current item); a vehicle on the ground takes off into it (from its start pose)."""
        self.paths[i] = path
        self.s[i] = path.project_first(self.state[i, :3], slack_m=0.5 * float(self.l1[i]),
                                       from_line=from_line)
        self._law[i] = _LAW_L1
        self._takeoff(i)
        self.arrived[i] = False

    def goto(self, i: int, position_m: Sequence[float]) -> None:
        """Fly to a point (an offboard position target), then loiter around it."""
        self.target[i] = position_m
        self._law[i] = _LAW_PURSUIT
        self.activity[i] = SETPOINT
        self.task_code[i] = -1
        self.paths[i] = None
        self._takeoff(i)
        self.arrived[i] = False

    def return_home(self, i: int) -> bool:
        """Fly to the point above home and land there; False if landed or returning already."""
        if self.activity[i] in (HOME, RETURN):
            return False
        self.target[i] = self.vehicles[i].start_m
        self._law[i] = _LAW_PURSUIT
        self.activity[i] = RETURN
        self.task_code[i] = -1
        self.paths[i] = None
        self.arrived[i] = False
        return True

    def loiter(self, i: int) -> bool:
        """Loiter where the vehicle is; False if landed."""
        if self.activity[i] == HOME:
            return False
        self._loiter_here(i)
        self.activity[i] = LOITER
        self.paths[i] = None
        return True

    def _takeoff(self, i: int) -> None:
        if self.activity[i] == HOME:  # sent off again after landing: from its start pose (no climb),
            self.home_at_s[i] = None  # heading as it started (its plan's first leg leaves along it), not
            self.state[i, :3] = self.vehicles[i].start_m  # the heading it last landed on
            self.state[i, PHI] = self.vehicles[i].start_heading_rad

    def _land(self, i: int, t_s: float, at_m: Sequence[float]) -> None:
        """Mission over: the vehicle is put down exactly at ``at_m`` (the point above home)."""
        self.state[i, :3] = at_m
        self.activity[i] = HOME
        self.task_code[i] = -1
        self._law[i] = _LAW_FROZEN
        self.paths[i] = None
        self.home_at_s[i] = t_s
        self.state[i, OMEGA] = 0.0

    def lose(self, i: int, t_s: float) -> None:
        """Vehicle ``i`` is lost (a simulated failure): it comes down where it is and stays there, out
        of the flight and safety accounting, as a landed vehicle is."""
        x, y = float(self.state[i, 0]), float(self.state[i, 1])
        self._land(i, t_s, (x, y, 0.0))

    # ---- stepping ----------------------------------------------------------------------------------
    def step(self, dt_s: float, t_s: float) -> list[tuple[int, str]]:
        """Advance every vehicle by ``dt_s`` (``t_s`` is the time after the step); returns
        ``(vehicle index, what happened)`` for path ends, arrivals and landings."""
        n = len(self.vehicles)
        st = self.state
        law = self._law
        aim = self.target[:, :2].copy()
        zt = self.target[:, 2].copy()
        following = [i for i in range(n) if law[i] == _LAW_L1]
        s_new = self._project_all(following, dt_s)
        for i, s_i in zip(following, s_new, strict=True):
            path = self.paths[i]
            assert path is not None
            l1 = float(self.l1[i])
            self.s[i] = max(self.s[i], s_i)
            p_aim = path.point_at(self.s[i] + l1)
            aim[i, 0], aim[i, 1], zt[i] = p_aim
            line = int(path.seg_line[path.segment_at(self.s[i])])
            self.activity[i] = path.activity[line]
            self.task_code[i] = path.task_code[line]
        pos = st[:, :2]
        hd = st[:, PHI]
        tr = np.asarray(self.limits.max_turn_rate_rad_s, dtype=float)
        d = aim - pos
        dist = np.hypot(d[:, 0], d[:, 1])
        eta = (np.arctan2(d[:, 1], d[:, 0]) - hd + np.pi) % (2.0 * np.pi) - np.pi
        l1_rate = 2.0 * self.speed * np.sin(eta) / np.maximum(dist, 1e-6)
        l1_rate = np.where(np.abs(eta) > 0.5 * np.pi, np.sign(eta) * tr, l1_rate)
        rate = clip(l1_rate, -tr, tr)
        if (law == _LAW_PURSUIT).any():
            pr = guidance.pursuit_turn_rate(pos, hd, aim, self.speed, tr)
            rate = np.where(law == _LAW_PURSUIT, pr, rate)
        if (law == _LAW_ORBIT).any():
            orb = guidance.orbit_turn_rate(pos, hd, aim, self.loiter_r, 1.0, self.speed, tr)
            rate = np.where(law == _LAW_ORBIT, orb, rate)
        pitch = guidance.climb_pitch_rate(st[:, 2], st[:, OMEGA], zt, self.speed, self.limits)
        u = np.stack([rate, pitch], axis=-1)
        new = kin_step(st, u, dt_s, self.limits)
        frozen = law == _LAW_FROZEN
        if frozen.any():
            new[frozen] = st[frozen]
            # landed: on the ground at home from the step after the landing (which is recorded at the
            # point above home), as an autopilot reports it; a neighbour returning to a home close by
            # must not take it for a vehicle hovering at its start pose
            down = frozen & (self.activity == HOME)
            if down.any():
                new[down, 2] = 0.0
        self.state = new
        return self._progress(dt_s, t_s)

    def _project_all(self, following: Sequence[int], dt_s: float) -> list[float]:
        """Where each path-following vehicle is along its path: the distance of the point nearest to it
        among the segments of its window (from one step back to its L1 point; ties: the earliest), all
        vehicles' windows in one padded batch."""
        if not following:
            return []
        paths = [self.paths[i] for i in following]
        wins = []
        for i, path in zip(following, paths, strict=True):
            assert path is not None
            v_dt = float(self.speed[i]) * dt_s
            j0 = path.segment_at(self.s[i] - v_dt)
            j1 = path.segment_at(self.s[i] + max(float(self.l1[i]), 3.0 * v_dt)) + 1
            wins.append((j0, j1))
        width = max(j1 - j0 for j0, j1 in wins)
        m = len(following)
        a = np.zeros((m, width, 3))
        seg = np.zeros((m, width, 3))
        inv = np.zeros((m, width))
        valid = np.zeros((m, width), dtype=bool)
        for r, (path, (j0, j1)) in enumerate(zip(paths, wins, strict=True)):
            assert path is not None
            seg_all, inv_all = path._segments
            w = j1 - j0
            a[r, :w] = path.pts[j0:j1]
            seg[r, :w] = seg_all[j0:j1]
            inv[r, :w] = inv_all[j0:j1]
            valid[r, :w] = True
        ap = self.state[following, None, :3] - a
        t = clip(np.einsum("mkj,mkj->mk", ap, seg) * inv, 0.0, 1.0)
        res = ap - t[..., None] * seg
        d2 = np.where(valid, np.einsum("mkj,mkj->mk", res, res), np.inf)
        best = d2.argmin(axis=1)
        out = []
        for r, (path, (j0, _)) in enumerate(zip(paths, wins, strict=True)):
            assert path is not None
            k = int(best[r])
            sl = path._s_list
            out.append(float(sl[j0 + k] + float(t[r, k]) * (sl[j0 + k + 1] - sl[j0 + k])))
        return out

    def _progress(self, dt_s: float, t_s: float) -> list[tuple[int, str]]:
        out: list[tuple[int, str]] = []
        st = self.state
        for i in range(len(self.vehicles)):
            law = self._law[i]
            v_dt = float(self.speed[i]) * dt_s
            if law == _LAW_L1:
                path = self.paths[i]
                assert path is not None
                end = path.pts[-1]
                near_end = math.hypot(st[i, 0] - end[0], st[i, 1] - end[1]) <= max(v_dt, 2.0)
                if self.s[i] >= path.length_m - 0.5 * v_dt or (self.s[i] + self.l1[i] >= path.length_m
                                                                and near_end):
                    self.s[i] = path.length_m
                    if path.ends_home:
                        self._land(i, t_s, self.vehicles[i].start_m)
                        out.append((i, "home"))
                    else:
                        self.target[i] = end
                        self._law[i] = _LAW_ORBIT
                        self.activity[i] = LOITER
                        self.task_code[i] = -1
                        self.arrived[i] = True
                        out.append((i, "path_end"))
            elif law == _LAW_PURSUIT:
                dh = math.hypot(st[i, 0] - self.target[i, 0], st[i, 1] - self.target[i, 1])
                if self.activity[i] == RETURN:
                    if dh <= max(v_dt, 2.0):
                        self._land(i, t_s, self.vehicles[i].start_m)
                        out.append((i, "home"))
                elif dh <= max(self.loiter_r[i], v_dt):
                    self._law[i] = _LAW_ORBIT  # loiter around the setpoint
                    self.arrived[i] = True
                    out.append((i, "setpoint_reached"))
        return out

    @property
    def positions(self) -> FloatArray:
        return self.state[:, :3]

    def is_home(self, i: int) -> bool:
        return bool(self.activity[i] == HOME)
