"""Pacing the mock's accelerated clock by its companions (pure: wall times are arguments).

At ``speed_factor`` 40 a companion starved of the CPU for 100 ms of wall time misses 4 s of flight: its
vehicle flies on its old mission, its neighbours stop hearing it, a correction it decided reaches the
autopilot after the conflict. A real autopilot runs in real time, where the same 100 ms is 100 ms of
flight; the accelerated mock multiplies every scheduling delay of the machine it runs on by the speed
factor. With a :class:`Pacer` the mock's simulated clock runs at ``speed_factor`` x wall time as
before, but never more than ``lead_s`` simulated seconds ahead of the slowest companion's report of
the fleet time it has caught up with (``TIMESYNC`` ``ts1`` from the companion, see
``companion.autopilot_link``): a starved companion holds the simulation instead of being outrun, so a
run at 40x on a loaded machine flies as a run in real time whose companion is at most ``lead_s`` late.

A companion not heard for ``timeout_wall_s`` wall seconds (killed, exited, its link cut) no longer
holds the clock: the autopilot flies on without it, as a real one does. A companion that never sends a
report is never waited for (a ground station, MAVSDK, an older companion)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["Pacer", "report_seconds"]

UNIX_EPOCH_MIN_S = 1e8  # a report this large is Unix time (about 1973 on), not time since boot


def report_seconds(ts1_ns: int, epoch_unix_s: float) -> float | None:
    """A companion's ``TIMESYNC`` ``ts1`` (nanoseconds of the autopilot's clock: since boot, or Unix
    time as ``SYSTEM_TIME`` gives both) as simulated seconds since boot; None if it is no time."""
    try:
        t = float(ts1_ns) / 1e9
    except (TypeError, ValueError, OverflowError):
        return None
    if not math.isfinite(t) or t <= 0.0:
        return None
    if t >= UNIX_EPOCH_MIN_S:
        t -= epoch_unix_s
    return t if t >= 0.0 else None


@dataclass
class Pacer:
    """The bound on the mock's simulated clock (module docstring). ``lead_s``: simulated seconds the clock
    may run ahead of the slowest companion heard within ``timeout_wall_s`` wall seconds."""

    lead_s: float
    timeout_wall_s: float = 1.5
    reports: dict[int, tuple[float, float]] = field(default_factory=dict)  # key -> (fleet s, wall s)

    def __post_init__(self) -> None:
        if not (self.lead_s > 0 and math.isfinite(self.lead_s)):
            raise ValueError(f"pace lead must be > 0 simulated seconds, got {self.lead_s}")
        if not (self.timeout_wall_s > 0 and math.isfinite(self.timeout_wall_s)):
            raise ValueError(f"pace timeout must be > 0 wall seconds, got {self.timeout_wall_s}")

    def report(self, key: int, fleet_s: float, wall_s: float) -> None:
        """Companion ``key`` (its vehicle's system id) has caught up with ``fleet_s``, heard at ``wall_s``.
        Reports arrive out of order on UDP: a companion's time never goes back."""
        old = self.reports.get(key)
        self.reports[key] = (fleet_s if old is None else max(old[0], fleet_s), wall_s)

    def bound(self, wall_s: float) -> float:
        """The latest simulated time the clock may reach now (+inf: no companion holds it)."""
        live = [t for t, heard in self.reports.values() if wall_s - heard <= self.timeout_wall_s]
        return min(live) + self.lead_s if live else math.inf

    def holding(self, wall_s: float) -> list[int]:
        """The companions heard within the timeout (the ones that hold the clock)."""
        return sorted(k for k, (_, heard) in self.reports.items() if wall_s - heard <= self.timeout_wall_s)
