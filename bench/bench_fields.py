"""Fly seeded scenarios of random non-convex fields with holes, with and without a known tower.

``python -m bench.bench_fields [--seeds 10]``: for each seed, 3 or 4 fields from
``common.generate.random_field`` (400-1400 m across, 6-13 vertices, 0-2 holes) for a fixed wing and two
multirotors; then the same with a known 8 m tower inside the first field. Each is pre-planned (20 GA
generations) and flown in the simulator; per field, the coverage by the union of the flown swaths
(shapely, independent of the report's raster) and the report's; the corrections adopted, safety
violations and conflicts.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
import shapely

from common.generate import random_field
from common.scenario import parse_scenario
from common.types import Scenario
from experiments.runs import preplan
from sitl_mock.fleetsim import FleetSim
from sitl_mock.flown import flown_coverage
from sitl_mock.report import build_report

CENTRES = ((900.0, 900.0), (2600.0, 900.0), (900.0, 2600.0), (2600.0, 2600.0))


def fields_scenario(seed: int, tower: bool) -> Scenario:
    """3 fields (4 for odd seeds) in a 3.5 km square; with ``tower`` a known tower in the first."""
    rng = np.random.default_rng([seed, 77])
    areas: list[dict[str, Any]] = []
    for k, centre in enumerate(CENTRES[:3 + seed % 2]):
        size = float(rng.uniform(400.0, 1400.0))
        outline, holes = random_field(rng, size, n_vertices=int(rng.integers(6, 14)),
                                      n_holes=int(rng.integers(0, 3)), centre=centre)
        areas.append({"id": f"F{k}", "polygon": [list(p) for p in outline],
                      "holes": [[list(p) for p in h] for h in holes], "altitude": 120, "sensors": ["rgb"]})
    d: dict[str, Any] = {
        "version": 1, "name": f"fields-{seed}", "seed": seed, "region": {"width": 3500, "height": 3500},
        "vehicles": [{"id": "U1", "airframe": "fixed-wing-a", "start": [100, 100, 120, 45]},
                     {"id": "U2", "airframe": "multirotor-a", "start": [3400, 100, 100, 135]},
                     {"id": "U3", "airframe": "multirotor-b", "start": [1750, 100, 100, 90]}],
        "areas": areas,
    }
    if tower:
        p = shapely.Polygon(areas[0]["polygon"], areas[0]["holes"]).representative_point()
        d["known_obstacles"] = [{"id": "T1", "center": [round(p.x, 1), round(p.y, 1), 0], "radius": 8,
                                 "height": 180}]
    return parse_scenario(d)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.bench_fields", description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=10)
    args = p.parse_args(argv)
    for seed in range(args.seeds):
        for tower in (False, True):
            t0 = time.perf_counter()
            sc = fields_scenario(seed, tower)
            plan, _ = preplan(sc, generations=20)
            res = FleetSim(sc, plan).run()
            rep = build_report(res)
            flown = {a.id: round(flown_coverage(sc, res, a), 4) for a in sc.areas}
            reported = {k: v["coverage"] for k, v in rep["areas"].items()}
            print(f"seed {seed} {'tower' if tower else '-    '} flown {flown} report {reported} "
                  f"corrections {rep['corrections']} violations {rep['safety_violations']} "
                  f"conflicts {rep['conflicts']} makespan {rep['makespan_s']} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
