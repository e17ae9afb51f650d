"""In-process fleet simulator: a full run of the built-in scenario, times real time on one core.

Three numbers: the whole run with the real agent (``companion.agent``), the simulator alone (vehicles
flying their pre-plans with a do-nothing follower, so the cost of the world, sensing, bus and flight
is visible on its own), and the report (measured coverage, orbits, safety) of the real run.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

from bench.run import Row
from common.agent_io import Command, FollowPath, Observations
from common.messages import Msg
from common.plan import VehiclePlan
from common.scenario import builtin_scenario
from common.types import Vehicle
from companion.agent_protocol import AgentBase
from experiments.runs import preplan
from sitl_mock.fleetsim import FleetSim
from sitl_mock.report import build_report

SECTION = "fleet simulator (comap-sim)"


class _Follower(AgentBase):
    def __init__(self, vehicle: Vehicle, plan: VehiclePlan, valuation: str, fleet: str) -> None:
        super().__init__(plan, fleet)
        self._sent = False

    def step(
        self, now: float, observations: Observations, inbox: Sequence[Msg]
    ) -> tuple[list[Command], list[Msg]]:
        cmds: list[Command] = [] if self._sent else [FollowPath(self.plan.lines, 0)]
        self._sent = True
        self.done = not observations.own.airborne
        return cmds, []



def _loop_s() -> float:
    """A fixed pure-Python loop (10^7 additions), to tell this machine's speed at the time."""
    t0 = time.process_time()
    acc = 0
    for i in range(10_000_000):
        acc += i
    return time.process_time() - t0


def rows() -> list[Row]:
    sc = builtin_scenario()
    plan, _ = preplan(sc, generations=100)
    out: list[Row] = []
    loops = [_loop_s()]
    walls = []
    for _ in range(3):  # best of 3, as the simulator alone below: this machine's speed varies
        t0 = time.perf_counter()
        res = FleetSim(sc, plan, valuation="global").run()
        walls.append(time.perf_counter() - t0)
    wall = min(walls)
    out.append(
        Row(
            SECTION,
            "paper-4x12, real agent: x real time",
            res.sim_time_s / wall,
            "x",
            f"{res.sim_time_s:.0f} s simulated in {wall:.2f} s wall (best of 3; all: "
            f"{', '.join(f'{w:.2f}' for w in walls)} s); dt 0.5 s, agents every 1 s, 4 vehicles "
            "(pre-plan excluded)",
        )
    )
    loops.append(_loop_s())
    t0 = time.perf_counter()
    rep = build_report(res)
    out.append(
        Row(
            SECTION,
            "run report of that run",
            time.perf_counter() - t0,
            "s",
            f"coverage of 12 areas from the tracks, orbits, safety; conflicts {rep['conflicts']}, "
            f"unmeasured {rep['unmeasured_key_targets']}, min coverage {rep['coverage_min']:.3f}",
        )
    )
    best = 0.0
    for _ in range(3):
        t0 = time.perf_counter()
        r2 = FleetSim(sc, plan, agent_factory=_Follower).run()
        best = max(best, r2.sim_time_s / (time.perf_counter() - t0))
    out.append(
        Row(
            SECTION,
            "paper-4x12, simulator alone: x real time",
            best,
            "x",
            "world, sensing, bus, path following and flight log; a follower that only flies the "
            "pre-plan (best of 3)",
        )
    )
    loops.append(_loop_s())
    out.append(
        Row(
            SECTION,
            "machine speed: a pure-Python loop of 10^7 additions",
            min(loops),
            "s",
            f"before / between / after the runs above: {', '.join(f'{x:.2f}' for x in loops)} s (the "
            "x real time of the same code scales with it: this virtual machine's speed varies)",
        )
    )
    return out
