"""Receding-horizon optimiser: CPU time of one step (``companion.rhc.solve``) and of ``judge_safe``.

A 20 m/s fixed wing (12 deg/s, R^s 60 m), default grid 5 x 3 (15 controls), dt 1.5 s. Two worlds
of 20 obstacles (spheres and towers) and 10 neighbours (each with a broadcast plan of 20 points):
*sensed* scatters the obstacles over 1.2 km x 1.2 km around the vehicle (what it has sensed so far);
*crowded* packs them into 700 m x 700 m, all within the search's reach, off a 300 m corridor ahead;
*crowded + zones* adds two no-fly zones (six-sided polygons) either side of that corridor, their edges
70-90 m off it, within the search's reach and its escape circles.
CPU time of this process (`time.process_time`), median over seeded worlds.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

from bench.run import Row
from common.keepout import ZoneSet
from common.kinematics import Limits
from common.safety import NeighbourTrack, judge_safe, path_samples
from common.types import NoFlyZone, Obstacle
from companion.rhc import RhcParams, RhcResult, solve

SECTION = "Receding-horizon optimiser"
FW = Limits(20.0, math.radians(12), math.radians(8), math.radians(-15), math.radians(20))
RS = 60.0
STATE = np.array([0.0, 0.0, 100.0, 0.0, 0.0])
TARGET = (1500.0, 0.0, 100.0)


def _world(seed: int, half_m: float, corridor_m: float) -> tuple[list[Obstacle], list[NeighbourTrack]]:
    """20 obstacles in a square of half-side ``half_m`` around the vehicle, none within R^s + 40 m of
    it nor within ``corridor_m`` of the line ahead of it (so it has somewhere to go); 10 neighbours
    crossing the square on straight plans."""
    rng = np.random.default_rng(seed)
    obs: list[Obstacle] = []
    while len(obs) < 20:
        x, y = rng.uniform(-half_m, half_m, 2)
        rad = rng.uniform(15.0, 40.0)
        if math.hypot(x, y) - rad < RS + 40.0 or (x > 0 and abs(y) - rad < corridor_m):
            continue
        if rng.random() < 0.5:
            obs.append(Obstacle(f"o{len(obs)}", (x, y, 0.0), rad, height_m=rng.uniform(80, 300)))
        else:
            obs.append(Obstacle(f"o{len(obs)}", (x, y, rng.uniform(60, 140)), rad))
    nbs: list[NeighbourTrack] = []
    while len(nbs) < 10:
        p0 = np.array([*rng.uniform(-half_m - 200, half_m + 200, 2), rng.uniform(80, 120)])
        if np.linalg.norm(p0[:2]) < 250.0:
            continue
        heading = rng.uniform(-math.pi, math.pi)
        end = p0 + 1000.0 * np.array([math.cos(heading), math.sin(heading), 0.0])
        pts, t = path_samples(np.stack([p0, end]), 18.0, 0.0, step_m=50.0)
        nbs.append(NeighbourTrack(f"U{len(nbs) + 2}", t[:20], pts[:20]))
    return obs, nbs


def _zones(seed: int) -> ZoneSet:
    """Two six-sided zones either side of the corridor ahead, their near edges 150-170 m off its axis."""
    rng = np.random.default_rng(seed)
    zones = []
    for k, side in enumerate((1.0, -1.0)):
        gap = rng.uniform(150.0, 170.0)
        cx, r = rng.uniform(200.0, 300.0), rng.uniform(80.0, 140.0)
        a = np.linspace(0.0, 2.0 * math.pi, 7)[:-1] + rng.uniform(0.0, 1.0)
        pts = tuple((float(cx + r * math.cos(t)), float(side * (gap + r + r * math.sin(t)))) for t in a)
        zones.append(NoFlyZone(f"NF{k + 1}", pts))
    return ZoneSet.of(zones)


def _median_ms(params: RhcParams, worlds: list[tuple[list[Obstacle], list[NeighbourTrack]]],
               warm: bool = False, zones: list[ZoneSet] | None = None) -> tuple[float, float]:
    times, feasible = [], 0
    for i, (obs, nbs) in enumerate(worlds):
        zs = None if zones is None else zones[i]
        prev: RhcResult | None = None
        if warm:  # the previous step's solution, one step shorter, as Alg. 2 grows M
            shorter = RhcParams(horizon_steps=params.horizon_steps - 1, beam_width=params.beam_width)
            prev = solve(STATE, FW, TARGET, obs, nbs, RS, 0.0, shorter, own_id="U1", zones=zs)
        t0 = time.process_time()
        res = solve(STATE, FW, TARGET, obs, nbs, RS, 0.0, params, own_id="U1", warm_start=prev, zones=zs)
        times.append(time.process_time() - t0)
        feasible += res.feasible
    return statistics.median(times) * 1e3, feasible / len(worlds)


def rows() -> list[Row]:
    out: list[Row] = []
    n = 25
    sensed = [_world(s, 600.0, 0.0) for s in range(n)]
    crowded = [_world(100 + s, 350.0, 150.0) for s in range(n)]
    solve(STATE, FW, TARGET, *sensed[0], RS, 0.0)  # warm numpy up

    for name, worlds in (("sensed", sensed), ("crowded", crowded)):
        ms, frac = _median_ms(RhcParams(), worlds)
        out.append(Row(SECTION, f"one step, M=3 exhaustive, 20 obstacles + 10 neighbours ({name})", ms, "ms",
                       f"3375 rollouts; goal <= 5 ms; feasible in {frac:.0%} of {n} worlds"))
    zones = [_zones(100 + s) for s in range(n)]
    ms, frac = _median_ms(RhcParams(), crowded, zones=zones)
    out.append(Row(SECTION, "one step, M=3 exhaustive, crowded + 2 no-fly zones", ms, "ms",
                   f"3375 rollouts; zones within reach; feasible in {frac:.0%} of {n} worlds"))
    ms, _ = _median_ms(RhcParams(), [([], [])])
    out.append(Row(SECTION, "one step, M=3, empty sky", ms, "ms", "3375 rollouts, cost only"))
    for m in (4, 5):
        ms, frac = _median_ms(RhcParams(horizon_steps=m), crowded, warm=True)
        out.append(Row(SECTION, f"one step, M={m}, beam 128 (x4 retry) + warm tail (crowded)", ms, "ms",
                       f"<= 128 x 15 children per level; feasible in {frac:.0%}"))
    ms, frac = _median_ms(RhcParams(horizon_steps=4, exhaustive_max_steps=4), crowded[:5])
    out.append(Row(SECTION, "one step, M=4 exhaustive (crowded, for comparison)", ms, "ms",
                   f"50625 rollouts; feasible in {frac:.0%}"))

    obs, nbs = crowded[0]
    pts, t = path_samples([[0, 0, 100], [2000, 300, 100]], 20.0, 0.0, step_m=5.0)
    t0 = time.process_time()
    reps = 50
    for _ in range(reps):
        judge_safe(pts, t, obs, nbs, RS)
    out.append(Row(SECTION, "judge_safe, 2 km line at 5 m, 20 obstacles + 10 neighbours",
                   (time.process_time() - t0) / reps * 1e3, "ms", f"{len(pts)} samples"))
    return out
