"""Clocks for the service edge (STYLE.md 2): wall time, or simulated time running ``speed_factor`` x faster.

Protocol machines never read a clock; the loop that drives them does, through one of these. With a
mock autopilot running at N x real time, give the client ``ScaledClock(N)`` so its timeouts are in
the same (simulated) seconds as the vehicle's.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    @property
    def speed_factor(self) -> float: ...

    def now(self) -> float:
        """Seconds on this clock's scale (monotonic)."""
        ...

    def sleep(self, dt_s: float) -> None:
        """Wait ``dt_s`` seconds of this clock."""
        ...


class WallClock:
    """Monotonic wall time."""

    speed_factor = 1.0

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, dt_s: float) -> None:
        if dt_s > 0:
            time.sleep(dt_s)


class ScaledClock:
    """Simulated time starting at ``start_s`` and running ``speed_factor`` x wall time."""

    def __init__(self, speed_factor: float = 1.0, start_s: float = 0.0) -> None:
        if not speed_factor > 0:
            raise ValueError(f"speed_factor must be > 0, got {speed_factor}")
        self.speed_factor = float(speed_factor)
        self._start_s = start_s
        self._wall0 = time.monotonic()

    def now(self) -> float:
        return self._start_s + (time.monotonic() - self._wall0) * self.speed_factor

    def sleep(self, dt_s: float) -> None:
        if dt_s > 0:
            time.sleep(dt_s / self.speed_factor)


class ManualClock:
    """Simulated time that moves only when told (:meth:`set`, :meth:`advance`, or :meth:`sleep`): the
    in-process simulator's clock, and a fake clock for tests of the service loop."""

    def __init__(self, start_s: float = 0.0, speed_factor: float = 1.0) -> None:
        self.speed_factor = float(speed_factor)
        self.t_s = float(start_s)

    def now(self) -> float:
        return self.t_s

    def set(self, t_s: float) -> None:
        self.t_s = float(t_s)

    def advance(self, dt_s: float) -> None:
        self.t_s += float(dt_s)

    def sleep(self, dt_s: float) -> None:
        if dt_s > 0:
            self.t_s += float(dt_s)
