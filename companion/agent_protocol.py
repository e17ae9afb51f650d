"""The one agent protocol: what the live service (``companion.service``) and the fleet simulator
(``sitl_mock.fleetsim``) need of an agent, ``companion.agent.Agent`` being the product's.

Both drive it the same way: tell it the fleet, the areas, the no-fly zones and the known obstacles
before take-off (``know_fleet``, ``know_areas``, ``know_no_fly``, ``know_obstacles``); every cycle
``step(now, observations, inbox) -> (commands, outbox)``, the commands to the
autopilot link (``companion.autopilot_link.AutopilotLink``), the outbox published on the keys of
``keyed(outbox)``, the events taken with ``pop_events()``. An operator's mode change is told with
``operator_override``; ``paused`` says the operator is in command. The read-only state (``done``,
``finished``, ``plan``, ``peers``, ``neighbours``) is what the loops decide on: when to stop, which
senders are fleet vehicles (not sensors), whether a neighbour still flies.

:class:`AgentBase` gives a simple agent (a plan follower, a test double) everything but ``step``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Protocol

from common import keys
from common.agent_io import Command, Event, Observations
from common.messages import Msg, VehicleState
from common.plan import VehiclePlan
from common.types import Area, NoFlyZone, Obstacle
from companion.fleet import Peer

__all__ = ["AgentBase", "AgentLike"]


class AgentLike(Protocol):
    """An agent as the service and the simulator drive it (see the module docstring)."""

    @property
    def done(self) -> bool:
        """Nothing left to do: the vehicle may land and the loop stop."""
        ...

    @property
    def finished(self) -> bool:
        """Its plan is flown (it may still hold tasks it cannot fly)."""
        ...

    @property
    def paused(self) -> str | None:
        """The operator's flight mode while the operator is in command, else None."""
        ...

    @property
    def plan(self) -> VehiclePlan: ...

    @property
    def peers(self) -> Mapping[str, Peer]:
        """The other vehicles of the fleet, by id."""
        ...

    @property
    def neighbours(self) -> Mapping[str, VehicleState]:
        """The last state heard from each neighbour."""
        ...

    def know_fleet(self, peers: Iterable[Peer]) -> None: ...

    def know_areas(self, areas: Iterable[Area]) -> None: ...

    def know_no_fly(self, zones: Sequence[NoFlyZone]) -> None: ...

    def know_obstacles(self, obstacles: Sequence[Obstacle]) -> None: ...

    def step(self, now: float, observations: Observations, inbox: Sequence[Msg]
             ) -> tuple[list[Command], list[Msg]]: ...

    def keyed(self, outbox: Sequence[Msg]) -> list[tuple[str, Msg]]: ...

    def operator_override(self, now: float, mode: str) -> None: ...

    def pop_events(self) -> list[Event]: ...


class AgentBase:
    """Everything of :class:`AgentLike` but ``step``, for a simple agent: it knows no fleet, hears no
    neighbour, is never paused, logs nothing, and is finished when done."""

    def __init__(self, plan: VehiclePlan, fleet: str = "sim") -> None:
        self.plan = plan
        self.fleet = fleet
        self.done = False
        self.paused: str | None = None
        self.peers: dict[str, Peer] = {}
        self.neighbours: dict[str, VehicleState] = {}

    @property
    def finished(self) -> bool:
        return self.done

    def know_fleet(self, peers: Iterable[Peer]) -> None:
        return None

    def know_areas(self, areas: Iterable[Area]) -> None:
        return None

    def know_no_fly(self, zones: Sequence[NoFlyZone]) -> None:
        return None

    def know_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        return None

    def keyed(self, outbox: Sequence[Msg]) -> list[tuple[str, Msg]]:
        return [(keys.key_for(self.fleet, m), m) for m in outbox]

    def operator_override(self, now: float, mode: str) -> None:
        self.paused = mode

    def pop_events(self) -> list[Event]:
        return []
