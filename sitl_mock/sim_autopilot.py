"""The autopilot of a simulated vehicle: the vehicle side of ``companion.memory_link``.

:class:`SimAutopilot` is vehicle ``i`` of a :class:`~sitl_mock.sim_flight.FleetFlight` seen as an
autopilot (``companion.memory_link.InProcessAutopilot``): a mission store with a current item, a flight
mode, an offboard position target and arming, as the mock's MAVLink servers have them, driven by calls
instead of messages. The vehicle flies only what it holds: the uploaded mission from its current line
(``AUTO.MISSION``), the position target (``OFFBOARD``), a loiter (``AUTO.LOITER``) or the return
(``AUTO.RTL``). :attr:`SimAutopilot.received` counts every call (``mission_uploads``, ``mission_items``,
``set_current``, ``modes``, ``setpoints``, ``arms``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

from common.agent_io import OwnState
from common.lines import Line
from sitl_mock.sim_flight import HOME, ON_GROUND, FleetFlight, Path

MODES = ("AUTO.MISSION", "AUTO.LOITER", "AUTO.RTL", "OFFBOARD")


class SimAutopilot:
    """Vehicle ``i`` of ``flight`` as an autopilot (see the module docstring)."""

    def __init__(self, flight: FleetFlight, i: int) -> None:
        self.flight = flight
        self.i = i
        self.vehicle = flight.vehicles[i]
        self.mode = "AUTO.LOITER"  # airborne at the start pose, loitering until commanded
        self.mission: Path | None = None
        self.current_line = 0
        self.target: tuple[float, float, float] | None = None
        self.armed = False
        self.departed_at_s = 0.0  # mission time (and the battery) runs from here
        self.received: Counter[str] = Counter()

    @property
    def flight_mode(self) -> str:
        return self.mode

    @property
    def airborne(self) -> bool:
        return bool(self.flight.activity[self.i] not in ON_GROUND)

    def own_state(self, t_s: float) -> OwnState:
        st = self.flight.state[self.i]
        v = self.vehicle
        home = self.flight.activity[self.i] == HOME
        return OwnState(
            t_s=t_s, position_m=(float(st[0]), float(st[1]), float(st[2])), heading_rad=float(st[3]),
            pitch_rad=float(st[4]), speed_m_s=0.0 if home else v.speed_m_s,
            battery_frac=max(0.0, 1.0 - (t_s - self.departed_at_s) / v.endurance_s),
            airborne=not home,
        )

    # ---- the mission protocol --------------------------------------------------------------------
    def upload_mission(self, lines: Sequence[Line], revision: int) -> bool:
        """A mission of ``lines`` replaces the one held; what the vehicle flies changes at
        :meth:`set_current` (PX4 flies on the old mission during an upload)."""
        self.received["mission_uploads"] += 1
        self.received["mission_items"] += len(lines)
        if not lines or self.flight.is_waiting(self.i):
            return False
        self.mission = self.flight.build_path(self.i, lines, revision)
        self.current_line = 0
        return True

    def set_current(self, line: int) -> bool:
        """Fly the mission from ``line`` (airborne, in ``AUTO.MISSION``; else only remembered)."""
        self.received["set_current"] += 1
        if self.mission is None:
            return False
        self.current_line = max(0, min(int(line), len(self.mission.activity) - 1))
        if self.mode == "AUTO.MISSION" and self.airborne:
            self.flight.follow(self.i, self.mission, self.current_line)
            return True
        return False

    # ---- commands --------------------------------------------------------------------------------
    def arm(self) -> bool:
        self.received["arms"] += 1
        if self.airborne or self.flight.is_waiting(self.i):
            return False
        self.armed = True
        return True

    def set_mode(self, mode: str) -> bool:
        """Change the flight mode; whether the vehicle now flies something else."""
        if mode not in MODES:
            raise ValueError(f"unknown flight mode {mode!r} (known: {', '.join(MODES)})")
        self.received["modes"] += 1
        f, i = self.flight, self.i
        if f.is_waiting(i):
            return False
        if mode == "AUTO.MISSION":
            if self.mission is None or not (self.airborne or self.armed):
                return False
            self.mode = mode
            self.armed = False
            f.follow(i, self.mission, self.current_line)  # from the ground: take off into it
            return True
        if mode == "AUTO.LOITER":
            changed = f.loiter(i)
        elif mode == "AUTO.RTL":
            changed = f.return_home(i)
        else:  # OFFBOARD: fly to the position target
            changed = self.target is not None
            if self.target is not None:
                f.goto(i, self.target)
        self.mode = mode
        return changed

    def set_position_target(self, position_m: tuple[float, float, float], heading_rad: float | None) -> bool:
        self.received["setpoints"] += 1
        self.target = (float(position_m[0]), float(position_m[1]), float(position_m[2]))
        if self.mode == "OFFBOARD":
            self.flight.goto(self.i, self.target)
        return True
