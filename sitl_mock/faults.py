"""Faults the in-process simulator can inject: a member lost, a companion restarted, the mesh split.

::

    faults = Faults.parse(fail=["U2@600"], restart=["U3@400+60"], partition=["300:900:U1,U2/U3,U4"])
    FleetSim(scenario, plan, faults=faults).run()

- ``fail VEHICLE@T``: at fleet time ``T`` the vehicle and its companion are lost (it comes down where
  it is and is heard no more).
- ``restart VEHICLE@T+D``: at ``T`` the companion stops (its vehicle flies on along the last path it
  was given, and is heard no more), and ``D`` seconds later a new companion starts from the state
  journal the old one kept (``companion.agent.Agent.journal``).
- ``partition START:END:G1/G2/...``: from ``START`` to ``END`` the mesh carries nothing between
  vehicles of different groups (each group a comma-separated list of vehicle ids; a vehicle in no
  group is cut off from every group).

Pure parsing and bookkeeping; :class:`sitl_mock.fleetsim.FleetSim` applies the schedule around its step
loop. Bad values raise :class:`ValueError` naming the option (``comap-sim`` exits 2 with it).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Fail:
    vehicle: str
    at_s: float


@dataclass(frozen=True)
class Restart:
    vehicle: str
    at_s: float
    after_s: float


@dataclass(frozen=True)
class Partition:
    start_s: float
    end_s: float
    groups: tuple[frozenset[str], ...]

    def cuts(self, a: str, b: str) -> bool:
        """Whether the partition keeps ``a`` and ``b`` apart (neither is a ground node)."""
        ga = next((i for i, g in enumerate(self.groups) if a in g), -1)
        gb = next((i for i, g in enumerate(self.groups) if b in g), -2)
        return ga != gb


def _time(text: str, option: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{option}: {what} {text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{option}: {what} must be a finite time >= 0 s, got {text!r}")
    return value


def _vehicle(text: str, option: str) -> str:
    name = text.strip()
    if not name:
        raise ValueError(f"{option}: a vehicle id is empty")
    return name


def parse_fail(text: str, option: str = "--fail") -> Fail:
    """``VEHICLE@T``."""
    vehicle, sep, at = text.partition("@")
    if not sep:
        raise ValueError(f"{option}: expected VEHICLE@SECONDS (e.g. U2@600), got {text!r}")
    return Fail(_vehicle(vehicle, option), _time(at, option, "time"))


def parse_restart(text: str, option: str = "--restart") -> Restart:
    """``VEHICLE@T+D``."""
    vehicle, sep, rest = text.partition("@")
    at, plus, after = rest.partition("+")
    if not (sep and plus):
        raise ValueError(f"{option}: expected VEHICLE@SECONDS+SECONDS (e.g. U2@600+60), got {text!r}")
    d = _time(after, option, "restart delay")
    if d <= 0.0:
        raise ValueError(f"{option}: the restart delay must be > 0 s, got {after!r}")
    return Restart(_vehicle(vehicle, option), _time(at, option, "time"), d)


def parse_partition(text: str, option: str = "--partition") -> Partition:
    """``START:END:U1,U2/U3,U4``."""
    parts = text.split(":", 2)
    if len(parts) != 3:
        raise ValueError(f"{option}: expected START:END:GROUP/GROUP (e.g. 300:900:U1,U2/U3,U4), got {text!r}")
    start, end = _time(parts[0], option, "start"), _time(parts[1], option, "end")
    if end <= start:
        raise ValueError(f"{option}: the end ({parts[1]}) must be after the start ({parts[0]})")
    groups = tuple(frozenset(_vehicle(v, option) for v in g.split(",")) for g in parts[2].split("/"))
    if len(groups) < 2:
        raise ValueError(f"{option}: needs at least two groups separated by '/', got {parts[2]!r}")
    seen: set[str] = set()
    for g in groups:
        if seen & g:
            raise ValueError(f"{option}: vehicle {sorted(seen & g)[0]} is in two groups")
        seen |= g
    return Partition(start, end, groups)


@dataclass(frozen=True)
class Faults:
    """A run's fault schedule."""

    fails: tuple[Fail, ...] = ()
    restarts: tuple[Restart, ...] = ()
    partitions: tuple[Partition, ...] = ()

    @staticmethod
    def parse(fail: Iterable[str] = (), restart: Iterable[str] = (), partition: Iterable[str] = ()) -> Faults:
        return Faults(tuple(parse_fail(t) for t in fail), tuple(parse_restart(t) for t in restart),
                      tuple(parse_partition(t) for t in partition))

    def __bool__(self) -> bool:
        return bool(self.fails or self.restarts or self.partitions)

    def check(self, vehicle_ids: Sequence[str]) -> None:
        """Every vehicle named is in the fleet, and none fails or restarts twice."""
        known = set(vehicle_ids)
        named: list[tuple[str, str]] = [("--fail", f.vehicle) for f in self.fails]
        named += [("--restart", r.vehicle) for r in self.restarts]
        named += [("--partition", v) for p in self.partitions for g in p.groups for v in sorted(g)]
        for option, v in named:
            if v not in known:
                raise ValueError(f"{option}: unknown vehicle {v!r} (the fleet is {', '.join(vehicle_ids)})")
        once = [f.vehicle for f in self.fails] + [r.vehicle for r in self.restarts]
        for v in once:
            if once.count(v) > 1:
                raise ValueError(f"--fail/--restart: vehicle {v} is named more than once")

    def cut(self, t_s: float) -> Partition | None:
        """The partition in force at ``t_s`` (the first, if windows overlap)."""
        return next((p for p in self.partitions if p.start_s <= t_s < p.end_s), None)

    def as_dict(self) -> dict[str, Any]:
        """For the run report (``faults``)."""
        return {
            "fail": [{"vehicle": f.vehicle, "at_s": f.at_s} for f in self.fails],
            "restart": [{"vehicle": r.vehicle, "at_s": r.at_s, "after_s": r.after_s} for r in self.restarts],
            "partition": [{"start_s": p.start_s, "end_s": p.end_s, "groups": [sorted(g) for g in p.groups]}
                          for p in self.partitions],
        }
