"""Could another vehicle have lifted an under-covered area to a coverage target within the time budget?

``python -m experiments.reach --scenarios 20`` (docs/EXPERIMENTS.md "Safe flight: reading the table")
flies the safe-flight experiment's scenarios with the correction and, for every area under
``--target`` whose mapper could not reach the target at all while keeping ``R^s`` + ``--margin-m``
(:func:`common.coverage.reachable_fraction`, the correction's planning margin on top of ``R^s``),
asks of every other vehicle able to map it:

1. could it reach the target itself (its own bound, same margin)? If not: ``cannot``;
2. when did it first hear of the area's obstacles, by radio (:func:`heard_at`: the news spreads from
   the vehicles that sensed an obstacle to any vehicle within both radio ranges, hop by hop, at every
   log row, as it would at best over the mesh)? Never: ``never hears``;
3. the earliest it could then finish: its own finish as flown + a straight out-and-back from the
   nearest point of its track after hearing to the ring it must sweep + the sweep itself (the part
   the mapper could not reach, at the helper's swath width, flown at its speed). Over ``1 + budget``
   x the run without obstacles: ``over``.

The third figure is a lower bound given the flights as flown; a different flight could carry the news
sooner (a courier) or hand work on. So the table says what this fleet, flying as it did, could not
have done, not what no fleet could.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from common.coverage import keep_out_radius_m, mappable_area_m2, reachable_fraction
from common.types import Scenario
from experiments.sim_cli import _count, _fraction, _index
from experiments.sim_safety import SafetyConfig, _fly, safety_scenario
from sitl_mock.fleetsim import SimParams
from sitl_mock.report import build_report

FloatArray = NDArray[np.float64]


def heard_at(pos_m: FloatArray, comm_range_m: FloatArray, dt_s: float,
             sensed: list[tuple[float, int]]) -> FloatArray:
    """When each vehicle first knows of something: ``sensed`` holds (time, vehicle index) of the first-hand
    sightings; at every row of ``pos_m`` (rows x vehicles x 3, ``dt_s`` apart) the news passes to every
    vehicle within the smaller of two radio ranges of one that knows, hop by hop. ``inf``: never."""
    n = pos_m.shape[1]
    out = np.full(n, math.inf)
    if not sensed:
        return out
    link_r = np.minimum(comm_range_m[:, None], comm_range_m[None, :])
    know = np.zeros(n, dtype=bool)
    first = min(t for t, _ in sensed)
    for k in range(max(0, int(math.floor(first / dt_s))), pos_m.shape[0]):
        t = k * dt_s
        for ts, j in sensed:
            if ts <= t + 1e-9 and not know[j]:
                know[j], out[j] = True, t
        if not know.any():
            continue
        xy = pos_m[k, :, :2]
        near = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1]) <= link_r
        while True:
            new = know | near[:, know].any(axis=1)
            fresh = new & ~know
            if not fresh.any():
                break
            out[fresh] = t
            know = new
        if know.all():
            break
    return out


@dataclass(frozen=True)
class Helper:
    vehicle: str
    bound: float  # its reachable_fraction of the area (with the margin)
    verdict: str  # "cannot" | "never hears" | "OK" | "over"
    heard_s: float = math.inf
    finish_s: float = math.inf  # the lower bound of its finish with the sweep


@dataclass(frozen=True)
class ShortArea:
    scenario: str
    area: str
    coverage: float
    mapper: str
    mapper_bound: float
    budget_s: float
    helpers: tuple[Helper, ...]

    @property
    def feasible(self) -> bool:
        return any(h.verdict == "OK" for h in self.helpers)


def short_areas(sc: Scenario, res: Any, rep: dict[str, Any], makespan_ref_s: float, *, target: float = 0.97,
                margin_m: float = 6.0, budget: float = 0.05) -> list[ShortArea]:
    """The areas of one run (``res`` flown, ``rep`` its report) under ``target`` whose mapper's bound is
    under it too, each with what every other able vehicle could have done (module docstring)."""
    ids = list(res.log.vehicle_ids)
    pos, dt = res.log.pos_m, res.params.dt_s
    ranges = np.array([v.comm_range_m for v in sc.vehicles], dtype=float)
    limit = (1.0 + budget) * makespan_ref_s
    out = []
    for area in sc.areas:
        info = rep["areas"][area.id]
        by = info["by"]
        if by is None or info["coverage"] >= target:
            continue
        mj = ids.index(by)
        mapper = replace(sc.vehicles[mj], safety_radius_m=sc.vehicles[mj].safety_radius_m + margin_m)
        bound = reachable_fraction(area, mapper, sc.obstacles)
        if bound >= target:
            continue
        # the obstacles that take ground from the mapper: those that lower its bound
        obs = tuple(ob for ob in sc.obstacles if reachable_fraction(area, mapper, (ob,)) < 1.0)
        sensed = [(t, ids.index(vid)) for ob in obs for t, vid in res.obstacle_seen.get(ob.id, [])]
        heard = heard_at(pos, ranges, dt, sensed)
        need_m2 = (target - bound) * mappable_area_m2(area, sc.obstacles)
        helpers = []
        for j, v in enumerate(sc.vehicles):
            if j == mj or not area.mappable_by(v):
                continue
            wide = replace(v, safety_radius_m=v.safety_radius_m + margin_m)
            hb = reachable_fraction(area, wide, sc.obstacles)
            if hb < target:
                helpers.append(Helper(v.id, hb, "cannot"))
                continue
            if not math.isfinite(heard[j]):
                helpers.append(Helper(v.id, hb, "never hears"))
                continue
            track = pos[int(round(heard[j] / dt)):, j, :2]
            # from its track to the outer edge of the ring it must sweep round each obstacle
            gap = math.inf
            for ob in obs:
                d = np.hypot(track[:, 0] - ob.center_m[0], track[:, 1] - ob.center_m[1])
                edge = keep_out_radius_m(ob, area.altitude_m, wide.safety_radius_m) + v.swath_width_m
                gap = min(gap, float(np.min(np.maximum(0.0, d - edge))))
            finish = float(rep["vehicles"][v.id]["mission_time_s"]) + (
                2.0 * gap + need_m2 / v.swath_width_m) / v.speed_m_s
            helpers.append(Helper(v.id, hb, "OK" if finish <= limit else "over", float(heard[j]), finish))
        out.append(ShortArea(sc.name, area.id, float(info["coverage"]), by, bound, limit, tuple(helpers)))
    return out


def _helper_text(h: Helper) -> str:
    if h.verdict in ("cannot", "never hears"):
        return f"{h.vehicle} {h.bound:.3f} {h.verdict}"
    return f"{h.vehicle} {h.bound:.3f} hears {h.heard_s:.0f} s, >= {h.finish_s:.0f} s {h.verdict}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.reach", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", type=_count, default=20, metavar="N")
    ap.add_argument("--first", type=_index, default=0, metavar="K", help="from scenario safety-sK")
    ap.add_argument("--target", type=_fraction, default=0.97, help="coverage wanted of each area")
    ap.add_argument("--margin-m", type=float, default=6.0, help="planning margin on R^s")
    ap.add_argument("--budget", type=_fraction, default=0.05, help="time allowed over the obstacle-free run")
    a = ap.parse_args(argv)
    cfg = SafetyConfig(scenarios=a.scenarios, base_seed=0)
    print("| scenario | area | coverage | mapper (bound) | budget s | the others: bound, when it hears, "
          "earliest finish |")
    print("|---|---|---|---|---|---|")
    runs_short = 0
    for i in range(a.first, a.first + a.scenarios):
        sc, plan = safety_scenario(cfg, i)
        sp = SimParams()
        ref = build_report(_fly(replace(sc, obstacles=()), plan, cfg.base_seed + i, True, sp))
        res = _fly(sc, plan, cfg.base_seed + i, True, sp)
        rows = short_areas(sc, res, build_report(res), float(ref["makespan_s"]), target=a.target,
                           margin_m=a.margin_m, budget=a.budget)
        runs_short += any(not r.feasible for r in rows)
        for r in rows:
            print(f"| {r.scenario} | {r.area} | {r.coverage:.3f} | {r.mapper} ({r.mapper_bound:.3f}) | "
                  f"{r.budget_s:.0f} | {'; '.join(_helper_text(h) for h in r.helpers) or 'none able'} |",
                  flush=True)
    print(f"\n{runs_short} of {a.scenarios} runs have an area no vehicle could have lifted to {a.target:g} "
          f"within +{100 * a.budget:g} % (margin {a.margin_m:g} m on R^s).")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
