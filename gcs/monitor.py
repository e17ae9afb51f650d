"""The ground station's view of the fleet: what ``comap-gcs monitor`` and ``comap-gcs fleet status`` show.

**Over the mesh** (:class:`FleetView`, the product): every companion publishes its ``VehicleState`` on
``vehicle/<id>/state`` a few times a second (mode, armed, airborne, battery, position, velocity, the task
being flown, the plan's progress, the peers it hears, whether the operator paused it) and holds a
liveliness token. :meth:`FleetView.feed` folds those in with the local time they arrived (an argument:
no clock here), :meth:`FleetView.rows` gives one :class:`VehicleRow` per vehicle with its alarms, and
:func:`render` draws them as a rich table. ``--json`` is :func:`status_json` (docs/companion.md, "Fleet
status and monitor"). Alarms:

- ``lost link``: the vehicle's liveliness token went away (the mesh lost it);
- ``stale state``: no ``VehicleState`` for ``stale_s`` seconds (or never, from a vehicle on the mesh);
- ``low battery``: the battery fraction is at or below ``low_battery_frac``;
- ``paused by operator``: a flight mode the companion did not set paused it (docs/companion.md);
- ``awaiting approval``: landed, it holds a task and waits for ``comap-gcs fleet relaunch`` to take off.

**Over MAVLink** (:class:`VehicleWatch`, :func:`watch_fleet`): one :class:`MavlinkClient` per vehicle link,
pumped in turn;
each vehicle's position (GLOBAL_POSITION_INT, turned into the scenario's ENU frame: the autopilot's
own local frame is centred on its home) is appended to its track with the clock's time. A vehicle
is finished when MISSION_CURRENT reported the mission COMPLETE (or, from an autopilot that does not
fill ``mission_state``, it reached the last item) and it is back on the ground after having flown
(the mission ends with return-to-launch).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rich.table import Table
from rich.text import Text

from common.frames import geodetic_to_enu
from common.mavproto import LandedState, MissionState, Telemetry
from common.messages import Msg, VehicleState
from common.types import Origin
from mavlink_io.client import MavlinkClient

STALE_S = 5.0  # a vehicle silent this long (local seconds) has a stale state
LOW_BATTERY_FRAC = 0.2
STATUS_VERSION = 1  # of the --json shape (status_json); extended, never broken


@dataclass
class _Seen:
    state: VehicleState | None = None
    at_s: float | None = None  # local time the last state arrived
    alive: bool | None = None  # liveliness: None = never seen either way


@dataclass(frozen=True)
class VehicleRow:
    """One vehicle as the ground station sees it now (``age_s``: local seconds since its last state)."""

    id: str
    alive: bool | None
    age_s: float | None
    state: VehicleState | None
    alarms: tuple[str, ...]

    def as_json(self) -> dict[str, Any]:
        st = self.state
        speed = None if st is None else math.hypot(*st.velocity_m_s)
        return {
            "id": self.id,
            "alive": self.alive,
            "age_s": None if self.age_s is None else round(self.age_s, 3),
            "t_s": None if st is None else st.t_s,
            "mode": None if st is None else st.mode,
            "armed": None if st is None else st.armed,
            "airborne": None if st is None else st.airborne,
            "battery_frac": None if st is None else st.battery_frac,
            "position_m": None if st is None else [round(c, 2) for c in st.position_m],
            "speed_m_s": None if speed is None else round(speed, 2),
            "heading_deg": None if st is None else round(math.degrees(st.heading_rad) % 360.0, 1),
            "task": None if st is None else st.task,
            "progress_frac": None if st is None else st.progress_frac,
            "peers": None if st is None or st.peers is None else list(st.peers),
            "paused": None if st is None else bool(st.paused),
            "awaiting_approval": None if st is None else bool(st.awaiting_approval),
            "alarms": list(self.alarms),
        }


class FleetView:
    """What the mesh says of every vehicle; pure (times are arguments)."""

    def __init__(self, vehicles: Iterable[str] = (), *, stale_s: float = STALE_S,
                 low_battery_frac: float = LOW_BATTERY_FRAC, only: Iterable[str] | None = None) -> None:
        self.stale_s = float(stale_s)
        self.low_battery_frac = float(low_battery_frac)
        self.only = None if only is None else frozenset(only)
        self._seen: dict[str, _Seen] = {}
        self.ignored = 0
        for vid in vehicles:
            self._entry(vid)

    def _entry(self, vid: str) -> _Seen | None:
        if self.only is not None and vid not in self.only:
            return None
        return self._seen.setdefault(vid, _Seen())

    def feed(self, msg: Msg, now_s: float, key_vehicle: str | None = None) -> None:
        """A message off the mesh (only ``VehicleState`` counts; ``key_vehicle``: the vehicle its key
        names, which must be its sender)."""
        if not isinstance(msg, VehicleState) or (key_vehicle is not None and key_vehicle != msg.sender):
            self.ignored += 1
            return
        e = self._entry(msg.sender)
        if e is None:
            return
        restarted = e.at_s is not None and now_s - e.at_s > self.stale_s
        if e.state is None or msg.t_s >= e.state.t_s or restarted:
            e.state = msg  # newest by the vehicle's own time (a restarted companion's clock may start over)
        e.at_s = float(now_s)

    def liveliness(self, vehicle_id: str, alive: bool) -> None:
        e = self._entry(vehicle_id)
        if e is not None:
            e.alive = bool(alive)

    def heard(self) -> frozenset[str]:
        return frozenset(v for v, e in self._seen.items() if e.state is not None)

    def ids(self) -> list[str]:
        return sorted(self._seen)

    def rows(self, now_s: float) -> list[VehicleRow]:
        out = []
        for vid in sorted(self._seen):
            e = self._seen[vid]
            age = None if e.at_s is None else max(0.0, float(now_s) - e.at_s)
            alarms: list[str] = []
            if e.alive is False:
                alarms.append("lost link")
            if age is None or age > self.stale_s:
                alarms.append("stale state")
            st = e.state
            if st is not None and st.battery_frac is not None and st.battery_frac <= self.low_battery_frac:
                alarms.append("low battery")
            if st is not None and st.paused:
                alarms.append("paused by operator")
            if st is not None and st.awaiting_approval:
                alarms.append("awaiting approval")
            out.append(VehicleRow(vid, e.alive, age, st, tuple(alarms)))
        return out


def status_json(fleet: str, rows: Iterable[VehicleRow], listened_s: float) -> dict[str, Any]:
    """``comap-gcs fleet status --json`` / ``comap-gcs monitor --once --json``: a stable shape."""
    return {"version": STATUS_VERSION, "fleet": fleet, "listened_s": round(float(listened_s), 3),
            "vehicles": [r.as_json() for r in rows]}


def _fmt(v: float | None, spec: str, none: str = "-") -> str:
    return none if v is None else format(v, spec)


def _pct(frac: float | None) -> str:
    return "-" if frac is None else f"{100 * frac:.0f}%"


def status_line(row: VehicleRow) -> str:
    """One line per vehicle (``comap-gcs fleet status``)."""
    st = row.state
    if st is None:
        return f"{row.id}: no state heard" + (f"  alarms: {', '.join(row.alarms)}" if row.alarms else "")
    x, y, z = st.position_m
    flags = " ".join(w for w, on in (("armed", st.armed), ("airborne", st.airborne)) if on)
    prog = "" if st.progress_frac is None else f" {_pct(st.progress_frac)}"
    flags = flags or ("disarmed" if st.armed is False else "-")
    return (f"{row.id}: {st.mode or '-'} {flags} battery {_pct(st.battery_frac)}"
            f" at ({x:.0f}, {y:.0f}, {z:.0f}) m task {st.task or '-'}{prog}"
            f" peers {','.join(st.peers) if st.peers else '-'} t={st.t_s:.0f} s"
            f" alarms: {', '.join(row.alarms) if row.alarms else '-'}")


def render(rows: Iterable[VehicleRow], *, title: str = "comap fleet") -> Table:
    """The monitor's frame: one row per vehicle."""
    table = Table(title=title, title_justify="left", expand=False)
    for name, justify in (("vehicle", "left"), ("mode", "left"), ("armed", "center"), ("battery", "right"),
                          ("position (E, N, U) m", "right"), ("speed", "right"), ("task", "left"),
                          ("progress", "right"), ("peers", "left"), ("age", "right"), ("alarms", "left")):
        table.add_column(name, justify=justify, no_wrap=name != "alarms")  # type: ignore[arg-type]
    for r in rows:
        st = r.state
        alarms = Text(", ".join(r.alarms) if r.alarms else "-", style="bold red" if r.alarms else "green")
        if st is None:
            table.add_row(r.id, "-", "-", "-", "-", "-", "-", "-", "-", "-", alarms)
            continue
        x, y, z = st.position_m
        table.add_row(
            r.id, st.mode or "-", {True: "yes", False: "no", None: "-"}[st.armed],
            Text(_pct(st.battery_frac), style="red" if "low battery" in r.alarms else ""),
            f"{x:7.0f} {y:7.0f} {z:5.0f}", f"{math.hypot(*st.velocity_m_s):.1f} m/s", st.task or "-",
            _pct(st.progress_frac),
            ",".join(st.peers) if st.peers else "-", _fmt(r.age_s, ".1f") + " s", alarms)
    return table


@dataclass
class VehicleWatch:
    vehicle_id: str
    client: MavlinkClient
    origin: Origin
    track: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, x, y, z
    saw_complete: bool = False
    airborne_seen: bool = False
    finished_at_s: float | None = None

    def update(self, now_s: float) -> None:
        tel: Telemetry = self.client.telemetry()
        if tel.lat_deg is not None and tel.lon_deg is not None and tel.alt_amsl_m is not None:
            # the autopilot's local frame is centred on its own home: use the scenario's frame instead
            x, y, z = geodetic_to_enu(tel.lat_deg, tel.lon_deg, tel.alt_amsl_m, self.origin)
            p = (float(x), float(y), float(z))
            if not self.track or self.track[-1][1:] != p:
                self.track.append((now_s, *p))
        if tel.landed_state == LandedState.IN_AIR:
            self.airborne_seen = True
        # MISSION_CURRENT's mission_state says COMPLETE (PX4 >= 1.14, the mock); an autopilot that
        # leaves the field out (UNKNOWN) counts as done once it is at the last item
        last_item = tel.mission_total is not None and tel.mission_seq is not None and \
            tel.mission_seq >= tel.mission_total - 1
        if tel.mission_state == MissionState.COMPLETE or (
                last_item and tel.mission_state == MissionState.UNKNOWN and tel.flight_mode != "UNKNOWN"):
            self.saw_complete = True
        if (self.finished_at_s is None and self.saw_complete and self.airborne_seen
                and tel.landed_state == LandedState.ON_GROUND):
            self.finished_at_s = now_s

    def track_array(self) -> NDArray[np.float64]:
        return np.array(self.track, dtype=float).reshape(-1, 4)


def watch_fleet(clients: Mapping[str, MavlinkClient], origin: Origin, *, timeout_s: float,
                now: Callable[[], float], on_tick: Callable[[dict[str, VehicleWatch]], None] | None = None,
                tick_s: float = 1.0) -> dict[str, VehicleWatch]:
    """Pump every client until all vehicles finished or ``timeout_s`` (clock seconds) passed."""
    watches = {vid: VehicleWatch(vid, c, origin) for vid, c in clients.items()}
    start = now()
    next_tick = start
    while now() - start < timeout_s:
        for w in watches.values():
            w.client.pump(0.01)
            w.update(now())
        if on_tick is not None and now() >= next_tick:
            next_tick = now() + tick_s
            on_tick(watches)
        if all(w.finished_at_s is not None for w in watches.values()):
            break
    return watches
