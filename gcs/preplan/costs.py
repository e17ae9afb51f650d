"""The pre-planner's cost model: every time the GA needs, computed once per scenario.

Per vehicle ``v`` the model holds

- ``mapping_s[v, a, k]``: the time to fly alternative ``k`` of area ``a``'s coverage layout (its
  mapping and maneuver lines, ``AreaLayout.length_m / V_v``);
- ``transit_s[v, i, j]``: the time of the 3D Dubins navigation leg from the *exit* of node ``i`` to the
  *entry* of node ``j``, over the vehicle's speed. Nodes are ``a * K + k`` (area ``a``, alternative
  ``k``) for ``a < A``, and the *depot* ``D = A * K``: as a source it is the vehicle's start pose, as a
  target its home (the start pose again, where the mission ends). The matrix is ``(A + 1) K`` square
  so that it reshapes to ``(V, A + 1, K, A + 1, K)`` without a copy; nodes ``D + 1 .. D + K - 1`` are
  unused (``inf``).
- ``exact[v, i, j]`` (optional): whether the value is the exact Dubins time. On large scenarios the
  far legs start as a *lower bound* and are made exact lazily, when a good plan uses them
  (:mod:`gcs.preplan.problem`); ``None`` means every value is exact.

Missing alternatives, areas a vehicle may not map and legs that are never flown (an area to itself)
are ``inf``. ``transit_s[v, D, D]`` is 0: a vehicle that gets no area does not fly.

The model is plain arrays so that the GA's fitness is gathers and sums, and so that it can be
exported (:func:`costs_to_json`) and other solvers compared on the very same numbers.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from common.fileio import write_atomic

COSTS_FORMAT_VERSION = 1


@dataclass(frozen=True, eq=False)
class CostModel:
    """Times (s) of every mapping task and every navigation leg, per vehicle. See the module doc."""

    scenario: str
    vehicle_ids: tuple[str, ...]
    area_ids: tuple[str, ...]
    speed_m_s: NDArray[np.float64]  # (V,)
    endurance_s: NDArray[np.float64]  # (V,)
    allowed: NDArray[np.bool_]  # (V, A): the vehicle has a sensor the area asks for
    mapping_s: NDArray[np.float64]  # (V, A, K)
    transit_s: NDArray[np.float64]  # (V, (A + 1) K, (A + 1) K)
    exact: NDArray[np.bool_] | None = None  # (V, (A + 1) K, (A + 1) K); None: all exact

    @property
    def n_vehicles(self) -> int:
        return len(self.vehicle_ids)

    @property
    def n_areas(self) -> int:
        return len(self.area_ids)

    @property
    def n_alternatives(self) -> int:
        return int(self.mapping_s.shape[2])

    @property
    def depot(self) -> int:
        """Index of the start/home node in ``transit_s``."""
        return self.n_areas * self.n_alternatives

    def node(self, area: int, alternative: int) -> int:
        return area * self.n_alternatives + alternative

    def transit5(self) -> NDArray[np.float64]:
        """``transit_s`` viewed as ``(V, A + 1, K, A + 1, K)`` (no copy: writes show through). Area
        index ``A`` is the depot (start as a source, home as a target); only its alternative 0 is real."""
        v, a, k = self.n_vehicles, self.n_areas, self.n_alternatives
        return self.transit_s.reshape(v, a + 1, k, a + 1, k)

    @property
    def all_exact(self) -> bool:
        return self.exact is None or bool(self.exact.all())

    def route_times_s(self, vehicle: int, route: list[tuple[int, int]]) -> tuple[float, float, float]:
        """(navigation, mapping, total) time of flying ``route`` (``(area, alternative)`` pairs) from start
        to home, in the order given. Plain Python sums: the reference the vectorised fitness is
        checked against."""
        nav = 0.0
        mapping = 0.0
        prev = self.depot
        for a, k in route:
            node = self.node(a, k)
            nav += float(self.transit_s[vehicle, prev, node])
            mapping += float(self.mapping_s[vehicle, a, k])
            prev = node
        nav += float(self.transit_s[vehicle, prev, self.depot])
        return nav, mapping, nav + mapping

    def validate(self) -> None:
        """Raise ``ValueError`` if the arrays disagree in shape or hold negative or NaN times."""
        v, a = len(self.vehicle_ids), len(self.area_ids)
        k = self.mapping_s.shape[2] if self.mapping_s.ndim == 3 else -1
        n = (a + 1) * k
        shapes = {
            "speed_m_s": (self.speed_m_s.shape, (v,)),
            "endurance_s": (self.endurance_s.shape, (v,)),
            "allowed": (self.allowed.shape, (v, a)),
            "mapping_s": (self.mapping_s.shape, (v, a, k)),
            "transit_s": (self.transit_s.shape, (v, n, n)),
        }
        if self.exact is not None:
            shapes["exact"] = (self.exact.shape, (v, n, n))
        for name, (got, want) in shapes.items():
            if got != want:
                raise ValueError(f"cost model {name}: shape {got}, expected {want}")
        for name, arr in (("mapping_s", self.mapping_s), ("transit_s", self.transit_s)):
            if np.isnan(arr).any() or (arr < 0).any():
                raise ValueError(f"cost model {name}: negative or NaN times")


def _finite_or_none(arr: NDArray[np.float64]) -> Any:
    """Nested lists with ``inf`` as ``None`` (JSON has no infinity), rounded to the microsecond."""
    out = np.where(np.isfinite(arr), np.round(arr, 6), np.nan).tolist()

    def fix(x: Any) -> Any:
        if isinstance(x, list):
            return [fix(y) for y in x]
        return None if (isinstance(x, float) and math.isnan(x)) else x

    return fix(out)


def _from_json_array(data: Any) -> NDArray[np.float64]:
    def fix(x: Any) -> Any:
        if isinstance(x, list):
            return [fix(y) for y in x]
        return math.inf if x is None else float(x)

    return np.array(fix(data), dtype=float)


def node_labels(costs: CostModel) -> list[str]:
    """Labels of the transit matrices' rows/columns: ``"A3#1"`` (area A3, alternative 1), then
    ``"depot"`` (start / home) and ``K - 1`` unused ``"-"``."""
    k_n = costs.n_alternatives
    return [f"{aid}#{k}" for aid in costs.area_ids for k in range(k_n)] + ["depot"] + ["-"] * (k_n - 1)


def costs_to_json(costs: CostModel) -> dict[str, Any]:
    """The documented export (docs/preplan.md, "Cost export"): plain JSON, ``null`` for infinity."""
    return {
        "version": COSTS_FORMAT_VERSION,
        "scenario": costs.scenario,
        "units": "seconds",
        "vehicles": [
            {"id": vid, "speed_m_s": float(costs.speed_m_s[i]), "endurance_s": float(costs.endurance_s[i])}
            for i, vid in enumerate(costs.vehicle_ids)
        ],
        "areas": list(costs.area_ids),
        "alternatives": costs.n_alternatives,
        "allowed": costs.allowed.astype(bool).tolist(),
        "nodes": node_labels(costs),
        "mapping_s": _finite_or_none(costs.mapping_s),
        "transit_s": _finite_or_none(costs.transit_s),
        "exact": None if costs.exact is None else costs.exact.astype(bool).tolist(),
    }


def costs_from_json(data: dict[str, Any]) -> CostModel:
    """Inverse of :func:`costs_to_json`."""
    if data.get("version") != COSTS_FORMAT_VERSION:
        raise ValueError(f"cost export version {data.get('version')!r} is not {COSTS_FORMAT_VERSION}")
    costs = CostModel(
        scenario=str(data["scenario"]),
        vehicle_ids=tuple(v["id"] for v in data["vehicles"]),
        area_ids=tuple(data["areas"]),
        speed_m_s=np.array([v["speed_m_s"] for v in data["vehicles"]], dtype=float),
        endurance_s=np.array([v["endurance_s"] for v in data["vehicles"]], dtype=float),
        allowed=np.array(data["allowed"], dtype=bool).reshape(len(data["vehicles"]), len(data["areas"])),
        mapping_s=_from_json_array(data["mapping_s"]),
        transit_s=_from_json_array(data["transit_s"]),
        exact=None if data.get("exact") is None else np.array(data["exact"], dtype=bool),
    )
    costs.validate()
    return costs


def write_costs(costs: CostModel, path: Path) -> None:
    write_atomic(path, json.dumps(costs_to_json(costs), separators=(",", ":")) + "\n")


def read_costs(path: Path) -> CostModel:
    return costs_from_json(json.loads(path.read_text()))


def synthetic_costs(
    rng: np.random.Generator,
    n_vehicles: int,
    n_areas: int,
    n_alternatives: int = 4,
    *,
    region_m: float = 4000.0,
    allowed_fraction: float = 1.0,
) -> CostModel:
    """A random Euclidean cost model (no Dubins, no layouts) for tests and benchmarks of the GA alone.

    Areas are points with ``n_alternatives`` entry/exit offsets; speeds 15-25 m/s; every area is
    allowed for at least one vehicle.
    """
    v, a, k = n_vehicles, n_areas, n_alternatives
    centre = rng.uniform(0.0, region_m, size=(a, 2))
    size = rng.uniform(200.0, 600.0, size=a)
    ang = rng.uniform(0.0, 2 * math.pi, size=(a, k))
    entry = centre[:, None, :] + size[:, None, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    exit_ = centre[:, None, :] - size[:, None, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    starts = rng.uniform(0.0, region_m, size=(v, 2))
    speed = rng.uniform(15.0, 25.0, size=v)
    allowed = rng.random((v, a)) < allowed_fraction
    allowed[rng.integers(0, v, size=a), np.arange(a)] = True
    work_m = (size * size / 40.0)[:, None] * rng.uniform(0.8, 1.2, size=(a, k))
    n = a * k
    m = n + k
    src = np.concatenate([exit_.reshape(n, 2), np.zeros((k, 2))])
    dst = np.concatenate([entry.reshape(n, 2), np.zeros((k, 2))])
    transit = np.empty((v, m, m))
    mapping = np.empty((v, a, k))
    for i in range(v):
        src[n:] = starts[i]
        dst[n:] = starts[i]
        d = np.linalg.norm(src[:, None, :] - dst[None, :, :], axis=-1)
        transit[i] = d / speed[i]
        mapping[i] = np.where(allowed[i][:, None], work_m / speed[i], np.inf)
    same = np.repeat(np.arange(a + 1), k)
    transit[:, same[:, None] == same[None, :]] = np.inf
    transit[:, n + 1 :, :] = np.inf
    transit[:, :, n + 1 :] = np.inf
    transit[:, n, n] = 0.0
    return CostModel(
        scenario="synthetic",
        vehicle_ids=tuple(f"U{i + 1}" for i in range(v)),
        area_ids=tuple(f"A{j + 1}" for j in range(a)),
        speed_m_s=speed,
        endurance_s=np.full(v, 1e9),
        allowed=allowed,
        mapping_s=mapping,
        transit_s=transit,
    )
