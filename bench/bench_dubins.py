"""Dubins paths: CPU time per path, single and batched, 2D and 3D (radius 40 m, pitch -15..+20 deg).

CPU time of this process (`time.process_time`), so other load on the machine does not inflate it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from bench.run import Row
from common.dubins import (
    dubins2d,
    dubins2d_length_batch,
    dubins3d,
    dubins3d_batch,
    dubins3d_length_batch,
    dubins3d_sample_batch,
)

SECTION = "Dubins paths"
RADIUS_M = 40.0
PMIN, PMAX = math.radians(-15.0), math.radians(20.0)


def _pairs(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Transits over a 4 km x 3 km area at 50-150 m altitude, level at both ends."""
    rng = np.random.default_rng(seed)

    def poses() -> np.ndarray:
        return np.c_[
            rng.uniform(0, 4000, n), rng.uniform(0, 3000, n), rng.uniform(50, 150, n),
            rng.uniform(-math.pi, math.pi, n), np.zeros(n),
        ]

    return poses(), poses()


def _best_time(fn: Callable[[], object], repeats: int = 3) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def rows() -> list[Row]:
    out: list[Row] = []
    n_single, n_batch = 300, 20000
    q0, q1 = _pairs(n_batch, 1)
    q0_2d, q1_2d = q0[:, [0, 1, 3]], q1[:, [0, 1, 3]]

    def single_2d() -> None:
        for i in range(n_single):
            dubins2d(q0_2d[i], q1_2d[i], RADIUS_M)

    t = _best_time(single_2d)
    out.append(Row(SECTION, "2D dubins2d, one pair", t / n_single * 1e6, "us/path", "path object, six words"))
    t = _best_time(lambda: dubins2d_length_batch(q0_2d, q1_2d, RADIUS_M))
    out.append(Row(SECTION, "2D batch length", t / n_batch * 1e6, "us/path", f"{n_batch} pairs, one call"))
    out.append(Row(SECTION, "2D batch throughput", n_batch / t, "paths/s", f"{n_batch} pairs, one core"))

    n3 = 100

    def single_3d() -> None:
        for i in range(n3):
            dubins3d(q0[i], q1[i], RADIUS_M, PMIN, PMAX)

    t = _best_time(single_3d, repeats=2)
    out.append(Row(SECTION, "3D dubins3d, one pair", t / n3 * 1e6, "us/path", "path object with bounds"))
    t = _best_time(lambda: dubins3d_length_batch(q0, q1, RADIUS_M, PMIN, PMAX), repeats=2)
    out.append(Row(SECTION, "3D batch length", t / n_batch * 1e6, "us/path", f"{n_batch} transits, one call"))
    out.append(Row(SECTION, "3D batch throughput", n_batch / t, "paths/s", f"{n_batch} transits, one core"))

    # sampled legs (what the keep-out router checks): path objects sampled one by one, or one batch
    n_s, step = 1000, 5.0
    t = _best_time(lambda: [p.sample(step) for p in dubins3d_batch(q0[:n_s], q1[:n_s], RADIUS_M, PMIN, PMAX)],
                   repeats=2)
    out.append(Row(SECTION, "3D sampled legs, path objects", t / n_s * 1e6, "us/path",
                   f"{n_s} pairs, dubins3d_batch + sample({step:g} m)"))
    t = _best_time(lambda: dubins3d_sample_batch(q0[:n_s], q1[:n_s], RADIUS_M, PMIN, PMAX, step), repeats=2)
    out.append(Row(SECTION, "3D sampled legs, one batch", t / n_s * 1e6, "us/path",
                   f"{n_s} pairs, dubins3d_sample_batch({step:g} m), the same samples"))

    # steep case: climbs of 200-600 m over short distances (loops and large radii)
    rng = np.random.default_rng(2)
    s0, s1 = _pairs(5000, 3)
    s1[:, :2] = s0[:, :2] + rng.uniform(-150, 150, (5000, 2))
    s1[:, 2] = s0[:, 2] + rng.choice([-1.0, 1.0], 5000) * rng.uniform(200, 600, 5000)
    t = _best_time(lambda: dubins3d_length_batch(s0, s1, RADIUS_M, PMIN, PMAX), repeats=2)
    out.append(
        Row(SECTION, "3D batch throughput, steep climbs", 5000 / t, "paths/s", "dz 200-600 m, xy < 150 m")
    )
    return out
