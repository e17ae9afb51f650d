"""Coverage measured on the flown tracks, independently of the report's raster (``common.coverage``).

:func:`flown_coverage` buffers every capable vehicle's track while it was mapping by half its swath
(flat ends) with shapely, unions the strips and intersects them with the area less its holes and the
obstacles' footprints: an exact-geometry check of what the report's grid says, used by the tests of
non-convex fields and by ``python -m bench.bench_fields``."""

from __future__ import annotations

import numpy as np
import shapely

from common.types import Area, Scenario
from sitl_mock.fleetsim import SimResult
from sitl_mock.sim_flight import ACTIVITY_NAMES


def flown_swaths(sc: Scenario, res: SimResult, area: Area) -> list[shapely.Geometry]:
    """One strip per stretch a vehicle that can map ``area`` flew while mapping."""
    log = res.log
    mapping = ACTIVITY_NAMES.index("mapping")
    swaths = []
    for i, vid in enumerate(log.vehicle_ids):
        v = sc.vehicle(vid)
        if not area.mappable_by(v):
            continue
        on = log.activity[:, i] == mapping
        edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            xy = log.pos_m[max(a - 1, 0):b, i, :2]
            if len(xy) >= 2:
                swaths.append(shapely.LineString(xy).buffer(0.5 * v.swath_width_m, cap_style="flat"))
    return swaths


def flown_coverage(sc: Scenario, res: SimResult, area: Area) -> float:
    """The fraction of ``area`` (less its holes and the obstacles' footprints) under a flown swath."""
    swaths = flown_swaths(sc, res, area)
    ground = shapely.Polygon(area.polygon_m, area.holes_m)
    feet = [shapely.Point(o.center_m[:2]).buffer(o.radius_m) for o in sc.obstacles]
    if feet:
        ground = ground.difference(shapely.union_all(feet))
    return float(ground.intersection(shapely.union_all(swaths)).area / ground.area) if swaths else 0.0
