"""Adversarial scenarios by family: the cases ``random_scenario`` steers clear of, for ``comap-sim soak``.

:func:`common.generate.random_scenario` keeps every key target's orbit 30 m from obstacles, spreads
the starts and keeps obstacles away from areas. Each family here breaks one of those comforts on
purpose (a key target inside a keep-out, an orbit across a tower, a tag one distant vehicle carries,
a tower beside a launch site, radio islands, two starts facing each other, ...), in a scenario of the
paper's shape: 3-6 vehicles of the shipped airframes (fixed wings and multirotors, speeds and ranges
jittered by up to 10 %), 4-9 areas, key targets, obstacles, in a 2.8-4 km by 2.2-3 km region;
missions of ~1000-2500 s.

Public API::

    FAMILIES: dict[str, Callable[[np.random.Generator], dict]]   # name -> generator of scenario data
    adversarial_data(family, index, seed=0) -> dict               # the scenario in the file format
    adversarial_scenario(family, index, seed=0) -> Scenario       # the same, validated

Everything derives from ``numpy.random.default_rng([seed, index, crc32(family)])``: a (family,
index, seed) always gives the same scenario. Every family but ``shared_launch`` builds a scenario
the validator (:mod:`common.scenario`) accepts; ``shared_launch`` puts every start 8-60 m from one
point, which the validator refuses while starts closer than the safety radius are an error.

Rules every family keeps (what a test may rely on): no start within the fleet's largest ``R^s`` (+10 m)
of an obstacle's surface, and from each start at least one full-rate turn circle keeps the vehicle's
``R^s`` (+5 m) from every obstacle (no vehicle is doomed at take-off); starts at least
``2 max R^s`` apart (but in ``shared_launch``); key targets outside obstacles; every area and key
target has a vehicle carrying one of its sensors; generic key targets (those a family does not place
itself) sit 20-80 m outside an area's edge, where its mapper's sensor passes.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely

from common.generate import (
    _START_APART_M,
    _apart_heading,
    _polygon_in_disc,
    _turned_apart_m,
    _vehicle_values,
    random_field,
)
from common.scenario import parse_scenario
from common.types import Scenario

__all__ = [
    "FAMILIES",
    "GAS_TAG",
    "adversarial_data",
    "adversarial_rng",
    "adversarial_scenario",
    "family_doc",
]

AIRFRAMES = ("fixed-wing-a", "fixed-wing-b", "multirotor-a", "multirotor-b")
FIXED_WINGS = ("fixed-wing-a", "fixed-wing-b")
MULTIROTORS = ("multirotor-a", "multirotor-b")
COMMON_TAG = "rgb"  # every shipped airframe carries it
GAS_TAG = "gas"  # the tag of target_one_far_airframe: carried by one vehicle only
_JITTERED = ("speed", "sensing_range", "comm_range", "swath_width")
_TRIES = 400  # placements of one item
_DRAFTS = 60  # whole drafts of one scenario before giving up
_START_GAP_M = 10.0  # starts keep the fleet's largest R^s + this from an obstacle's surface
_ESCAPE_GAP_M = 5.0  # a start's clear turn circle keeps the vehicle's R^s + this from obstacles
_TALL_M = 260.0  # towers this tall stand above every flight altitude used here (<= 150 m)


class _NoRoom(ValueError):
    """One draft could not place something; the family draws another."""


# ---- the draft ---------------------------------------------------------------------------------------
@dataclass
class _Draft:
    """A scenario being built, in file units (m, s, deg); :meth:`data` gives the file's mapping."""

    rng: np.random.Generator
    name: str
    width_m: float
    height_m: float
    vehicles: list[dict[str, Any]] = field(default_factory=list)  # file fields (id, airframe, start, ...)
    resolved: list[dict[str, Any]] = field(default_factory=list)  # the same with the profile's defaults
    discs: list[tuple[float, float, float]] = field(default_factory=list)  # each area's disc
    areas: list[dict[str, Any]] = field(default_factory=list)
    obstacles: list[dict[str, Any]] = field(default_factory=list)
    key_targets: list[dict[str, Any]] = field(default_factory=list)
    known_obstacles: list[dict[str, Any]] = field(default_factory=list)  # the file's known_obstacles
    no_fly: list[dict[str, Any]] = field(default_factory=list)  # the file's no_fly zones

    # -- the fleet's numbers ----------------------------------------------------------------------
    def rs(self, i: int) -> float:
        return float(self.resolved[i]["safety_radius"])

    def rho(self, i: int) -> float:
        r = self.resolved[i]
        return float(r["speed"]) / math.radians(float(r["max_turn_rate"]))

    @property
    def max_rs(self) -> float:
        return max(self.rs(i) for i in range(len(self.resolved)))

    @property
    def max_rho(self) -> float:
        return max(self.rho(i) for i in range(len(self.resolved)))

    def capable(self, tags: Sequence[str]) -> list[int]:
        """Indices of the vehicles carrying one of ``tags``."""
        return [i for i, r in enumerate(self.resolved) if set(r["sensors"]) & set(tags)]

    def start(self, i: int) -> tuple[float, float, float, float]:
        x, y, z, h = self.vehicles[i]["start"]
        return float(x), float(y), float(z), float(h)

    def starts_xy(self) -> np.ndarray:
        return np.array([self.start(i)[:2] for i in range(len(self.vehicles))], dtype=float).reshape(-1, 2)

    # -- checks -----------------------------------------------------------------------------------
    def inside(self, x: float, y: float, margin: float = 0.0) -> bool:
        return margin <= x <= self.width_m - margin and margin <= y <= self.height_m - margin

    def obstacle_ok(self, x: float, y: float, radius: float, *, apart_m: float = 40.0,
                    near_start: bool = False) -> bool:
        """An obstacle footprint at (x, y) keeps every start's rules (module docstring), stays in the
        region, off the other obstacles (surfaces ``apart_m`` apart) and clear of key targets'
        positions (30 m) and, unless ``near_start``, 150 m further from starts."""
        if not self.inside(x, y, 1.0):
            return False
        extra = 0.0 if near_start else 150.0
        for i in range(len(self.vehicles)):
            sx, sy, _, hd = self.start(i)
            if math.hypot(x - sx, y - sy) - radius < self.max_rs + _START_GAP_M + extra:
                return False
            if not self._escape_ok(i, [(x, y, radius)]):
                return False
        for o in self.obstacles:
            ox, oy, _ = o["center"]
            if math.hypot(x - ox, y - oy) < radius + float(o["radius"]) + apart_m:
                return False
        return all(math.hypot(x - k["position"][0], y - k["position"][1]) >= radius + 30.0
                   for k in self.key_targets)

    def _escape_ok(self, i: int, footprints: Sequence[tuple[float, float, float]]) -> bool:
        """Vehicle ``i`` can circle at full rate (left or right) from its start clear of the footprints
        and of every obstacle placed (horizontally: conservative for spheres)."""
        sx, sy, _, hd = self.start(i)
        rho = self.rho(i)
        need = self.rs(i) + _ESCAPE_GAP_M
        all_fp = [*footprints, *((float(o["center"][0]), float(o["center"][1]), float(o["radius"]))
                                 for o in self.obstacles)]
        h = math.radians(hd)
        for side in (1.0, -1.0):
            cx, cy = sx - side * rho * math.sin(h), sy + side * rho * math.cos(h)
            if all(abs(math.hypot(cx - ox, cy - oy) - rho) - orad >= need for ox, oy, orad in all_fp):
                return True
        return False

    def orbit_clear(self, x: float, y: float, orbit_m: float, gap_m: float = 30.0) -> bool:
        """A key target at (x, y) whose orbit (radius ``orbit_m``) keeps ``max R^s + gap_m`` off obstacles."""
        need = orbit_m + self.max_rs + gap_m
        return all(math.hypot(x - o["center"][0], y - o["center"][1]) >= float(o["radius"]) + need
                   for o in self.obstacles)

    def target_apart(self, x: float, y: float, gap_m: float = 150.0) -> bool:
        return all(math.hypot(x - k["position"][0], y - k["position"][1]) >= gap_m for k in self.key_targets)

    # -- adding ---------------------------------------------------------------------------------
    def add_obstacle(self, x: float, y: float, radius: float, *, sphere_z: float | None = None,
                     height: float | None = None) -> dict[str, Any]:
        if sphere_z is None and height is None:
            raise ValueError("an obstacle is a sphere (sphere_z) or a cylinder (height)")
        ob: dict[str, Any] = {"id": f"O{len(self.obstacles) + 1}",
                              "center": [round(x), round(y), 0 if sphere_z is None else round(sphere_z)],
                              "radius": round(radius)}
        if height is not None:
            ob["height"] = round(height)
        self.obstacles.append(ob)
        return ob

    def add_target(self, x: float, y: float, *, tags: Sequence[str] = (COMMON_TAG,),
                   survey_radius_m: float = 120.0, survey_time_s: float = 60.0) -> dict[str, Any]:
        kt = {"id": f"D{len(self.key_targets) + 1}", "position": [round(x), round(y), 0],
              "sensors": sorted(tags), "survey_radius": round(survey_radius_m),
              "survey_time": round(survey_time_s)}
        self.key_targets.append(kt)
        return kt

    def data(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "version": 1,
            "name": self.name,
            "seed": int(self.rng.integers(0, 2**31 - 1)),
            "region": {"width": self.width_m, "height": self.height_m},
            "vehicles": self.vehicles,
            "areas": self.areas,
            "key_targets": self.key_targets,
            "obstacles": self.obstacles,
        }
        if self.known_obstacles:
            out["known_obstacles"] = self.known_obstacles
        if self.no_fly:
            out["no_fly"] = self.no_fly
        return out


# ---- building blocks -----------------------------------------------------------------------------
def _fleet(d: _Draft, n: int, airframes: Sequence[str] | None = None,
           overrides: dict[str, Any] | None = None) -> None:
    """``n`` vehicles: ``airframes`` in that order, else at least one fixed wing and one multirotor and
    the rest drawn from the four profiles; speeds and ranges jittered by up to 10 %."""
    rng = d.rng
    if airframes is None:
        names = [str(rng.choice(FIXED_WINGS)), str(rng.choice(MULTIROTORS))]
        names += [str(rng.choice(AIRFRAMES)) for _ in range(n - 2)]
        airframes = [names[int(k)] for k in rng.permutation(len(names))]
    for i, name in enumerate(airframes):
        own, res = _vehicle_values(name, None)
        for key in _JITTERED:
            own[key] = round(float(res[key]) * (1.0 + rng.uniform(-0.1, 0.1)), 1)
            res[key] = own[key]
        for key, value in (overrides or {}).items():
            own[key] = value
            res[key] = value
        d.vehicles.append({"id": f"U{i + 1}", **own})
        d.resolved.append(res)


def _place_starts(d: _Draft, sites: Sequence[tuple[float, float]], groups: Sequence[int],
                  spread_m: float) -> None:
    """Vehicle ``i`` starts within ``spread_m`` of ``sites[groups[i]]``, starts ``2 max R^s`` (>= 100 m)
    apart, 80-130 m up, headed so that neighbours can turn apart (``common.generate``'s rule)."""
    rng = d.rng
    gap = max(2.0 * d.max_rs, 100.0)
    margin = 0.03 * min(d.width_m, d.height_m)
    placed: list[tuple[float, float]] = []
    for i, g in enumerate(groups):
        sx, sy = sites[g]
        for _ in range(_TRIES):
            x = float(np.clip(sx + rng.uniform(-spread_m, spread_m), margin, d.width_m - margin))
            y = float(np.clip(sy + rng.uniform(-spread_m, spread_m), margin, d.height_m - margin))
            if all(math.hypot(x - px, y - py) >= gap for px, py in placed):
                break
        else:
            raise _NoRoom("starts")
        placed.append((x, y))
        before = [(v["start"], r) for v, r in zip(d.vehicles[:i], d.resolved[:i], strict=True)]
        heading = _apart_heading(round(x), round(y), int(rng.integers(-180, 180)), d.resolved[i], before)
        d.vehicles[i]["start"] = [round(x), round(y), int(rng.integers(80, 131)), heading]


def _border_sites(d: _Draft, n: int) -> list[tuple[float, float]]:
    """``n`` launch sites in a strip along the region's border (as ``random_scenario``)."""
    rng = d.rng
    margin = min(300.0, 0.1 * min(d.width_m, d.height_m))
    out = []
    for _ in range(n):
        side = int(rng.integers(0, 4))
        t = rng.uniform(margin, (d.width_m if side < 2 else d.height_m) - margin)
        off = rng.uniform(0.3 * margin, margin)
        out.append([(t, off), (t, d.height_m - off), (off, t), (d.width_m - off, t)][side])
    return out


def _default_starts(d: _Draft) -> None:
    n = len(d.vehicles)
    sites = _border_sites(d, int(d.rng.integers(1, min(3, n) + 1)))
    _place_starts(d, sites, [i % len(sites) for i in range(n)], 250.0)


def _areas(d: _Draft, n: int, size_m: tuple[float, float] = (300.0, 600.0), corridor_m: float = 150.0,
           start_clear_m: float = 200.0, special_fraction: float = 0.2) -> None:
    """``n`` convex areas in non-overlapping discs (diameters in ``size_m``) ``corridor_m`` apart and
    ``start_clear_m`` from starts; tagged ``rgb`` or, with ``special_fraction``, a tag only some carry."""
    rng = d.rng
    starts = d.starts_xy()
    for _ in range(n):
        for attempt in range(_TRIES * 4):
            r = rng.uniform(*size_m) / 2.0 * 0.9 ** (attempt // 400)
            edge = r + 60.0
            if 2 * edge >= min(d.width_m, d.height_m):
                continue
            cx, cy = rng.uniform(edge, d.width_m - edge), rng.uniform(edge, d.height_m - edge)
            from_starts = np.hypot(starts[:, 0] - cx, starts[:, 1] - cy)
            if all(math.hypot(cx - x, cy - y) >= r + rr + corridor_m for x, y, rr in d.discs) and bool(
                    np.all(from_starts >= r + start_clear_m)):
                d.discs.append((cx, cy, r))
                break
        else:
            raise _NoRoom("areas")
    counts: dict[str, int] = {}
    for res in d.resolved:
        for tag in res["sensors"]:
            counts[tag] = counts.get(tag, 0) + 1
    special = sorted(t for t, c in counts.items() if c < len(d.resolved) and t != GAS_TAG)
    for i, (cx, cy, r) in enumerate(d.discs):
        tag = str(rng.choice(special)) if special and rng.random() < special_fraction else COMMON_TAG
        d.areas.append({"id": f"A{i + 1}", "polygon": _polygon_in_disc(rng, cx, cy, r),
                        "altitude": int(rng.integers(100, 151)), "sensors": [tag],
                        "overlap": float(rng.choice([0.2, 0.2, 0.3]))})


def _base(rng: np.random.Generator, name: str, *, n_vehicles: tuple[int, int] = (3, 6),
          n_areas: tuple[int, int] = (6, 10), airframes: Sequence[str] | None = None,
          overrides: dict[str, Any] | None = None, starts: Callable[[_Draft], None] | None = None,
          size_m: tuple[float, float] = (450.0, 800.0)) -> _Draft:
    """A draft with its region, fleet, starts and areas (no key targets or obstacles yet)."""
    d = _Draft(rng, name, float(rng.integers(32, 45)) * 100.0, float(rng.integers(25, 34)) * 100.0)
    n = len(airframes) if airframes is not None else int(rng.integers(n_vehicles[0], n_vehicles[1] + 1))
    _fleet(d, n, airframes, overrides)
    (starts or _default_starts)(d)
    _areas(d, int(rng.integers(n_areas[0], n_areas[1] + 1)), size_m)
    return d


def _edge_point(d: _Draft, a: int) -> tuple[float, float, float, float]:
    """A point on area ``a``'s boundary and the outward unit normal of its edge there."""
    poly = np.asarray(d.areas[a]["polygon"], dtype=float)
    k = int(d.rng.integers(0, len(poly)))
    p0, p1 = poly[k], poly[(k + 1) % len(poly)]
    t = d.rng.uniform(0.15, 0.85)
    x, y = p0 + t * (p1 - p0)
    ex, ey = p1 - p0
    norm = math.hypot(ex, ey) or 1.0
    return float(x), float(y), ey / norm, -ex / norm  # CCW polygon: outward is to the right of the edge


def _in_polygon(x: float, y: float, poly: Sequence[Sequence[float]]) -> bool:
    """(x, y) strictly inside a convex counter-clockwise polygon."""
    n = len(poly)
    for k in range(n):
        (ax, ay), (bx, by) = poly[k], poly[(k + 1) % n]
        if (bx - ax) * (y - ay) - (by - ay) * (x - ax) <= 0.0:
            return False
    return True


def _ccw(poly: list[list[int]]) -> list[list[int]]:
    p = np.asarray(poly, dtype=float)
    area = 0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))
    return poly if area >= 0 else poly[::-1]


def _generic_targets(d: _Draft, n: int) -> None:
    """``n`` key targets 20-80 m outside area edges, orbits clear of obstacles, 150 m apart."""
    for _ in range(n):
        for _attempt in range(_TRIES):
            a = int(d.rng.integers(0, len(d.areas)))
            x, y, nx, ny = _edge_point(d, a)
            off = d.rng.uniform(20.0, 80.0)
            x, y = x + off * nx, y + off * ny
            if d.inside(x, y, 50.0) and d.orbit_clear(x, y, max(120.0, d.max_rho)) and d.target_apart(x, y):
                d.add_target(x, y, tags=[COMMON_TAG])
                break
        # no room for one more generic target: fewer of them


def _generic_obstacles(d: _Draft, n: int) -> None:
    """``n`` obstacles across transit lines between areas and starts, clear of areas (30 m) and key
    targets' orbits (as ``random_scenario``)."""
    rng = d.rng
    anchors = [(x, y) for x, y, _ in d.discs] + [tuple(p) for p in d.starts_xy()]
    for k in range(n):
        for _attempt in range(_TRIES):
            radius = float(rng.integers(40, 101))
            i, j = rng.choice(len(anchors), size=2, replace=False)
            (ax, ay), (bx, by) = anchors[int(i)], anchors[int(j)]
            t = rng.uniform(0.3, 0.7)
            x, y = ax + t * (bx - ax) + rng.uniform(-30, 30), ay + t * (by - ay) + rng.uniform(-30, 30)
            if any(math.hypot(x - cx, y - cy) < cr + radius + 30.0 for cx, cy, cr in d.discs):
                continue
            if any(math.hypot(x - kt["position"][0], y - kt["position"][1]) < radius + max(120.0, d.max_rho)
                   + d.max_rs + 20.0 for kt in d.key_targets):
                continue
            if d.obstacle_ok(x, y, radius, apart_m=200.0):
                if k % 2:
                    d.add_obstacle(x, y, radius, height=float(rng.integers(150, 251)))
                else:
                    d.add_obstacle(x, y, radius, sphere_z=float(rng.integers(100, 151)))
                break


def _finish(d: _Draft, n_targets: tuple[int, int] = (2, 5),
            n_obstacles: tuple[int, int] = (0, 2)) -> dict[str, Any]:
    _generic_targets(d, int(d.rng.integers(n_targets[0], n_targets[1] + 1)))
    _generic_obstacles(d, int(d.rng.integers(n_obstacles[0], n_obstacles[1] + 1)))
    return d.data()


# ---- what each family adds -------------------------------------------------------------------------
def _put_target_in_obstacle(d: _Draft) -> None:
    """A key target 20-60 m outside an area's edge and an obstacle whose surface is 3 m to ``min R^s - 3``
    m from it: a tall tower beyond it (two times in five), a sphere of 30-90 m hanging just above it
    (one in three), or else a dome over a target only multirotors can measure (``multispectral`` or
    ``thermal``), just wide enough that no point at the scenario's flight altitudes within such a
    vehicle's sensing range of the target is out of its ``R^s`` of the dome: truly obstructed."""
    rng = d.rng
    for _ in range(_TRIES):
        a = int(rng.integers(0, len(d.areas)))
        x, y, nx, ny = _edge_point(d, a)
        off = rng.uniform(20.0, 60.0)
        tx, ty = x + off * nx, y + off * ny
        tags = [COMMON_TAG]
        rs_min = min(d.rs(i) for i in d.capable(tags))
        c = rng.uniform(3.0, max(rs_min - 3.0, 4.0))
        kind = rng.random()
        if kind < 0.4:  # a tower beyond the target, its wall c from it
            radius = float(rng.integers(30, 91))
            ox, oy = tx + (c + radius) * nx, ty + (c + radius) * ny
            sphere_z, height = None, _TALL_M
        else:  # a sphere right above the target, its bottom c above the ground
            radius = float(rng.integers(30, 91))
            if kind >= 0.73:
                dome = _dome(d, rng)
                if dome is None:
                    continue
                tags, c, radius = dome
            ox, oy = tx, ty
            sphere_z, height = radius + c, None
        if not (d.inside(tx, ty, 50.0) and d.target_apart(tx, ty)):
            continue
        if any(_in_polygon(ox, oy, area["polygon"]) for area in d.areas):
            continue  # its centre outside every area
        if d.obstacle_ok(ox, oy, radius, apart_m=max(120.0, d.max_rho) + d.max_rs):
            d.add_obstacle(ox, oy, radius, sphere_z=sphere_z, height=height)
            d.add_target(tx, ty, tags=tags)
            return
    raise _NoRoom("target_in_obstacle")


def _flight_band_m(d: _Draft) -> tuple[float, float]:
    """The lowest and highest altitude the draft flies at (starts and areas)."""
    z = [float(v["start"][2]) for v in d.vehicles] + [float(a["altitude"]) for a in d.areas]
    return min(z), max(z)


def _dome(d: _Draft, rng: np.random.Generator) -> tuple[list[str], float, float] | None:
    """(tag, bottom gap c, radius) of a dome over a ground target that obstructs it for every vehicle
    carrying the tag, a multirotor-only one; None if the fleet has none or the dome would exceed 320 m.

    A point at altitude z within ``R^p`` of the target lies within ``sqrt(R^p^2 - z^2)`` of it
    horizontally; it is inside ``R^s`` of the dome (centre ``radius + c`` up) when
    ``R^p^2 - z^2 + (z - radius - c)^2 < (radius + R^s)^2``: the smallest radius for which that holds at
    every altitude of the flight band, for every carrier, with 5 % to spare."""
    tags = [t for t in ("multispectral", "thermal") if d.capable([t])
            and all(d.resolved[i]["kind"] == "multirotor" for i in d.capable([t]))]
    if not tags:
        return None
    tag = str(rng.choice(tags))
    able = d.capable([tag])
    c = rng.uniform(3.0, max(min(d.rs(i) for i in able) - 3.0, 4.0))
    lo, hi = _flight_band_m(d)
    zs = np.linspace(lo, hi, 16)
    for radius in np.arange(100.0, 321.0, 5.0):
        ok = all(bool(np.all(1.05 * (float(d.resolved[i]["sensing_range"]) ** 2 - zs**2)
                             + (zs - radius - c) ** 2 < (radius + d.rs(i)) ** 2)) for i in able)
        if ok:
            return [tag], float(round(c)), float(radius)
    return None


def _put_target_beside_obstacle(d: _Draft) -> None:
    """A key target outside every keep-out (surface > ``max R^s`` + 5 m away) whose survey orbit, for
    every vehicle able to measure it (radius ``max(survey radius, turn radius)``), passes inside that
    vehicle's ``R^s`` of a tall tower's wall."""
    rng = d.rng
    able = d.capable([COMMON_TAG])
    for _ in range(_TRIES):
        survey = float(rng.integers(80, 151))
        a = int(rng.integers(0, len(d.areas)))
        x, y, nx, ny = _edge_point(d, a)
        off = rng.uniform(20.0, 80.0)
        tx, ty = x + off * nx, y + off * ny
        radius = float(rng.integers(30, 81))
        orbits = [(max(survey, d.rho(i)), d.rs(i)) for i in able]
        # the axis at D from the target: |D - r| < radius + R^s for every orbit; D - radius > max R^s + 5
        lo = max([r - radius - rs for r, rs in orbits] + [radius + d.max_rs + 5.0]) + 1.0
        hi = min(r + radius + rs for r, rs in orbits) - 1.0
        if lo >= hi:
            continue
        dist = rng.uniform(lo, hi)
        ang = math.atan2(ny, nx) + rng.uniform(-1.0, 1.0)
        ox, oy = tx + dist * math.cos(ang), ty + dist * math.sin(ang)
        if not (d.inside(tx, ty, 50.0) and d.target_apart(tx, ty)):
            continue
        if any(math.hypot(ox - cx, oy - cy) < cr + 0.5 * radius for cx, cy, cr in d.discs):
            continue
        if d.obstacle_ok(ox, oy, radius, apart_m=2.0 * max(survey, d.max_rho) + d.max_rs):
            d.add_obstacle(ox, oy, radius, height=_TALL_M)
            d.add_target(tx, ty, survey_radius_m=survey)
            return
    raise _NoRoom("target_beside_obstacle")


def _put_target_on_area_edge(d: _Draft) -> None:
    """A key target on an area's boundary (an edge or, one time in four, a vertex), whole metres."""
    rng = d.rng
    for _ in range(_TRIES):
        a = int(rng.integers(0, len(d.areas)))
        poly = d.areas[a]["polygon"]
        if rng.random() < 0.25:
            x, y = (float(c) for c in poly[int(rng.integers(0, len(poly)))])
        else:
            x, y, _, _ = _edge_point(d, a)
        if d.inside(x, y, 50.0) and d.target_apart(x, y) and d.orbit_clear(x, y, max(120.0, d.max_rho), 0.0):
            d.add_target(x, y, tags=[str(rng.choice(d.areas[a]["sensors"]))])
            return
    raise _NoRoom("target_on_area_edge")


def _put_cluster_beyond_endurance(d: _Draft) -> None:
    """4-6 key targets 150-200 m apart round a point beside an area, whose survey times add up to
    1.1-1.5 times the longest endurance of the vehicles able to measure them."""
    rng = d.rng
    able = d.capable([COMMON_TAG])
    longest = max(float(d.resolved[i]["endurance"]) for i in able)
    n = int(rng.integers(4, 7))
    total = rng.uniform(1.1, 1.5) * longest
    times = rng.dirichlet(np.full(n, 4.0)) * total
    for _ in range(_TRIES // 4):
        a = int(rng.integers(0, len(d.areas)))
        x, y, nx, ny = _edge_point(d, a)
        cx, cy = x + 150.0 * nx, y + 150.0 * ny
        spots: list[tuple[float, float]] = []
        for _k in range(_TRIES):
            ang, rad = rng.uniform(0.0, 2 * math.pi), rng.uniform(0.0, 260.0)
            px, py = cx + rad * math.cos(ang), cy + rad * math.sin(ang)
            if not d.inside(px, py, 50.0) or not d.orbit_clear(px, py, max(120.0, d.max_rho)):
                continue
            if d.target_apart(px, py) and all(math.hypot(px - qx, py - qy) >= 150.0 for qx, qy in spots):
                spots.append((px, py))
                if len(spots) == n:
                    break
        if len(spots) == n:
            for (px, py), t in zip(spots, times, strict=True):
                d.add_target(px, py, survey_time_s=float(math.ceil(t)))
            return
    raise _NoRoom("targets_beyond_endurance")


def _put_target_one_far_airframe(d: _Draft) -> None:
    """A key target tagged ``gas``, a sensor one vehicle alone carries, beside the area farthest from that
    vehicle's start (at least 40 % of the region's diagonal away from it)."""
    rng = d.rng
    diag = math.hypot(d.width_m, d.height_m)
    carriers = [int(i) for i in rng.permutation(len(d.vehicles))]
    for i in carriers:
        sx, sy, _, _ = d.start(i)
        order = sorted(range(len(d.areas)), key=lambda a: -math.hypot(d.discs[a][0] - sx, d.discs[a][1] - sy))
        for a in order[:2]:
            for _ in range(_TRIES // 4):
                x, y, nx, ny = _edge_point(d, a)
                off = rng.uniform(20.0, 80.0)
                tx, ty = x + off * nx, y + off * ny
                if math.hypot(tx - sx, ty - sy) < 0.4 * diag:
                    continue
                clear = d.orbit_clear(tx, ty, max(120.0, d.max_rho))
                if d.inside(tx, ty, 50.0) and d.target_apart(tx, ty) and clear:
                    tags = sorted({*d.resolved[i]["sensors"], GAS_TAG})
                    d.vehicles[i]["sensors"] = tags
                    d.resolved[i]["sensors"] = tags
                    d.add_target(tx, ty, tags=[GAS_TAG])
                    return
    raise _NoRoom("target_one_far_airframe")


def _put_obstacle_near_launch(d: _Draft) -> None:
    """An obstacle ``max R^s`` + 10-120 m from a start: beside it (60-120 degrees off its heading) or
    across its first transit (on the line to the nearest area); every start keeps its rules."""
    rng = d.rng
    for _ in range(_TRIES):
        i = int(rng.integers(0, len(d.vehicles)))
        sx, sy, sz, hd = d.start(i)
        radius = float(rng.integers(30, 91))
        gap = d.max_rs + rng.uniform(_START_GAP_M + 1.0, 120.0)
        if rng.random() < 0.5:
            ang = math.radians(hd) + rng.choice([-1.0, 1.0]) * math.radians(rng.uniform(60.0, 120.0))
        else:
            near = min(d.discs, key=lambda c: math.hypot(c[0] - sx, c[1] - sy))
            ang = math.atan2(near[1] - sy, near[0] - sx) + rng.uniform(-0.15, 0.15)
        ox, oy = sx + (gap + radius) * math.cos(ang), sy + (gap + radius) * math.sin(ang)
        if any(math.hypot(ox - cx, oy - cy) < cr + radius for cx, cy, cr in d.discs):
            continue
        if d.obstacle_ok(ox, oy, radius, near_start=True):
            if rng.random() < 0.5:
                d.add_obstacle(ox, oy, radius, height=_TALL_M)
            else:
                d.add_obstacle(ox, oy, radius, sphere_z=sz)
            return
    raise _NoRoom("obstacle_near_launch")


def _put_obstacle_across_lines(d: _Draft) -> None:
    """An obstacle centred inside an area, its keep-out (radius + the mappers' smallest ``R^s``) at least
    two of the area's mapping-line spacings wide: a tall tower, or a sphere at the area's altitude."""
    rng = d.rng
    order = [int(a) for a in rng.permutation(len(d.areas))]
    for a in order:
        area = d.areas[a]
        mappers = d.capable(area["sensors"])
        spacing = max(float(d.resolved[i]["swath_width"]) * (1.0 - float(area["overlap"])) for i in mappers)
        rs_min = min(d.rs(i) for i in mappers)
        cx, cy, cr = d.discs[a]
        for _ in range(_TRIES // 4):
            radius = max(15.0, rng.uniform(spacing - rs_min, 2.0 * spacing - rs_min) + 10.0)
            if radius > 0.45 * cr:
                radius = 0.45 * cr
            if radius + rs_min < spacing + 5.0:
                break  # this area is too small for it
            ang, rad = rng.uniform(0.0, 2 * math.pi), rng.uniform(0.0, 0.3 * cr)
            ox, oy = cx + rad * math.cos(ang), cy + rad * math.sin(ang)
            if _in_polygon(ox, oy, area["polygon"]) and d.obstacle_ok(ox, oy, radius):
                if rng.random() < 0.5:
                    d.add_obstacle(ox, oy, radius, height=_TALL_M)
                else:
                    d.add_obstacle(ox, oy, radius, sphere_z=float(area["altitude"]))
                return
    raise _NoRoom("obstacle_across_lines")


def _thin_tiny(d: _Draft) -> None:
    """At least half of the areas (rounded up) become strips narrower than the narrowest swath of their
    mappers (10 m up to 0.8 of it, 150-500 m long) or squares of 10-40 m."""
    rng = d.rng
    n = len(d.areas)
    k = max(1, math.ceil(n / 2) + int(rng.integers(0, n // 2 + 1)))
    chosen = [int(a) for a in rng.permutation(n)[:k]]
    for a in chosen:
        cx, cy, cr = d.discs[a]
        swath = min(float(d.resolved[i]["swath_width"]) for i in d.capable(d.areas[a]["sensors"]))
        rot = rng.uniform(0.0, math.pi)
        if rng.random() < 0.6:
            w = rng.uniform(10.0, max(0.8 * swath, 12.0))
            length = min(rng.uniform(150.0, 500.0), 1.9 * cr)
        else:
            w = length = rng.uniform(10.0, 40.0)
        u = (math.cos(rot), math.sin(rot))
        v = (-u[1], u[0])
        corners = [(cx + (su * length * u[0] + sv * w * v[0]) / 2,
                    cy + (su * length * u[1] + sv * w * v[1]) / 2)
                   for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        d.areas[a]["polygon"] = _ccw([[round(x), round(y)] for x, y in corners])


def _single_mapper_fleet(rng: np.random.Generator) -> tuple[list[str], str]:
    """A fleet with exactly one vehicle of an airframe carrying a sensor no other airframe carries
    (lidar: fixed-wing-a, multispectral: multirotor-a, thermal: multirotor-b), and that sensor."""
    unique = {"fixed-wing-a": "lidar", "multirotor-a": "multispectral", "multirotor-b": "thermal"}
    solo = str(rng.choice(sorted(unique)))
    others = [a for a in AIRFRAMES if a != solo]
    n = int(rng.integers(3, 6))
    rest = [str(rng.choice(others)) for _ in range(n - 1)]
    if not any(a in FIXED_WINGS for a in [solo, *rest]):
        rest[0] = "fixed-wing-b"
    if not any(a in MULTIROTORS for a in [solo, *rest]):
        rest[0] = str(rng.choice([a for a in MULTIROTORS if a != solo]))
    fleet = [solo, *rest]
    return [fleet[int(k)] for k in rng.permutation(len(fleet))], unique[solo]


def _single_mapper_areas(d: _Draft, tag: str) -> None:
    """2-3 areas (at most all but one) need ``tag``: one vehicle alone can map them; the others are rgb."""
    rng = d.rng
    k = min(int(rng.integers(2, 4)), max(1, len(d.areas) - 1))
    for a, area in enumerate(d.areas):
        area["sensors"] = [COMMON_TAG]
        if a < k:
            area["sensors"] = [tag]


# ---- launch layouts ---------------------------------------------------------------------------------
def _island_starts(d: _Draft) -> None:
    """2-3 groups launched in distant corners, every radio range 300-600 m: a group hears itself at
    launch and no other group (every pair of starts of two groups is farther apart than every range,
    +150 m)."""
    rng = d.rng
    n = len(d.vehicles)
    n_groups = int(rng.integers(2, min(3, n) + 1))
    ranges = [round(float(rng.uniform(300.0, 600.0)), 1) for _ in range(n)]
    for i, rc in enumerate(ranges):
        d.vehicles[i]["comm_range"] = rc
        d.resolved[i]["comm_range"] = rc
    corners = [(0.12, 0.12), (0.88, 0.88), (0.88, 0.12), (0.12, 0.88)]
    picks = [corners[int(k)] for k in rng.permutation(4)[:n_groups]]
    sites = [(fx * d.width_m, fy * d.height_m) for fx, fy in picks]
    groups = [i % n_groups for i in range(n)]
    groups = [groups[int(k)] for k in rng.permutation(n)]
    # a box of +-0.3 of the smallest range round each site: a group's starts within 0.85 of it
    spread = max(0.3 * min(ranges), 80.0)
    _place_starts(d, sites, groups, spread)
    xy = d.starts_xy()
    for i in range(n):
        for j in range(i + 1, n):
            dij = float(np.hypot(*(xy[i] - xy[j])))
            same = groups[i] == groups[j]
            if same and dij > min(ranges[i], ranges[j]):
                raise _NoRoom("island group too wide")
            if not same and dij <= max(ranges) + 150.0:
                raise _NoRoom("islands too close")


def _shared_starts(d: _Draft) -> None:
    """Every start 8-60 m from one launch point near the border, starts at least 8 m apart."""
    rng = d.rng
    (px, py), = _border_sites(d, 1)
    placed: list[tuple[float, float]] = []
    for i in range(len(d.vehicles)):
        for _ in range(_TRIES):
            ang, rad = rng.uniform(0.0, 2 * math.pi), rng.uniform(8.0, 60.0)
            x, y = round(px + rad * math.cos(ang)), round(py + rad * math.sin(ang))
            apart = all(math.hypot(x - qx, y - qy) >= 8.0 for qx, qy in placed)
            if 8.0 <= math.hypot(x - px, y - py) <= 60.0 and apart:
                break
        else:
            raise _NoRoom("shared launch")
        placed.append((x, y))
        d.vehicles[i]["start"] = [x, y, int(rng.integers(80, 131)), int(rng.integers(-180, 180))]


def _facing_starts(d: _Draft) -> None:
    """The default starts, then one vehicle's start moved 150-450 m ahead of another's, headed back at
    it (within 25 degrees): the two can still turn apart (``common.generate``'s rule: both turning away
    at their full rates keeps more than the larger ``R^s`` + ``_START_APART_M``), by at most 60 m more
    than that, and the moved start keeps that rule and ``2 max R^s`` with every other start."""
    _default_starts(d)
    rng = d.rng
    n = len(d.vehicles)
    margin = 0.03 * min(d.width_m, d.height_m)
    gap = max(2.0 * d.max_rs, 100.0)

    def motion(k: int, h_deg: float) -> tuple[tuple[float, float], tuple[float, float]]:
        r = d.resolved[k]
        v, omega = float(r["speed"]), math.radians(float(r["max_turn_rate"]))
        return (v * math.cos(math.radians(h_deg)), v * math.sin(math.radians(h_deg))), (v / omega, omega)

    def apart(i: int, x: float, y: float, h: float, k: int) -> float:
        sx, sy, _, hk = d.start(k)
        vel, gain = motion(i, h)
        other, other_gain = motion(k, hk)
        return _turned_apart_m((x - sx, y - sy), other, vel, other_gain, gain) - (
            _START_APART_M + max(d.rs(i), d.rs(k)))

    for _ in range(_TRIES):
        a, b = (int(k) for k in rng.permutation(n)[:2])
        ax, ay, _, ah = d.start(a)
        bearing = ah + rng.uniform(-20.0, 20.0)
        dist = rng.uniform(150.0, 450.0)
        x = ax + dist * math.cos(math.radians(bearing))
        y = ay + dist * math.sin(math.radians(bearing))
        h = (bearing + 180.0 + rng.uniform(-25.0, 25.0) + 180.0) % 360.0 - 180.0
        if not d.inside(x, y, margin):
            continue
        others = [k for k in range(n) if k not in (a, b)]
        if any(math.hypot(x - d.start(k)[0], y - d.start(k)[1]) < gap for k in others):
            continue
        if not 0.0 <= apart(b, x, y, h, a) <= 60.0 or any(apart(b, x, y, h, k) < 0.0 for k in others):
            continue
        d.vehicles[b]["start"] = [round(x), round(y), int(rng.integers(80, 131)), round(h)]
        return
    raise _NoRoom("facing starts")


def _field_areas(d: _Draft) -> None:
    """1-2 areas redrawn as fields are drawn (``common.generate.random_field``: non-convex, 0-2 holes)
    inside their own discs."""
    rng = d.rng
    for a in [int(k) for k in rng.permutation(len(d.areas))[: int(rng.integers(1, 3))]]:
        cx, cy, r = d.discs[a]
        outline, holes = random_field(rng, 2.0 * r * 0.95, n_vertices=int(rng.integers(6, 13)),
                                      n_holes=int(rng.integers(0, 3)), centre=(cx, cy))
        d.areas[a]["polygon"] = [[round(x, 1), round(y, 1)] for x, y in outline]
        if holes:
            d.areas[a]["holes"] = [[[round(x, 1), round(y, 1)] for x, y in h] for h in holes]


def _no_fly_across_transits(d: _Draft) -> None:
    """1-3 no-fly zones (rectangles at a random angle, 150-600 m by 40-250 m) across the way from a start
    to an area, 30 m off every area's disc; each start keeps the fleet's largest ``R^s``, the
    pre-plan's margin and two turn radii from every zone (it can turn before it)."""
    rng = d.rng
    starts = d.starts_xy()
    clear = d.max_rs + 12.0 + 2.0 * d.max_rho + 20.0
    for _ in range(int(rng.integers(1, 4))):
        for _attempt in range(_TRIES):
            sx, sy = starts[int(rng.integers(0, len(starts)))]
            ax, ay, _ = d.discs[int(rng.integers(0, len(d.discs)))]
            t = rng.uniform(0.3, 0.7)
            cx, cy = sx + t * (ax - sx), sy + t * (ay - sy)
            across = math.atan2(ay - sy, ax - sx) + math.pi / 2.0 + rng.uniform(-0.6, 0.6)
            half_l, half_w = rng.uniform(75.0, 300.0), rng.uniform(20.0, 125.0)
            u = (math.cos(across), math.sin(across))
            w = (-u[1], u[0])
            signs = ((-1, -1), (1, -1), (1, 1), (-1, 1))
            corners = [(cx + i * half_l * u[0] + j * half_w * w[0],
                        cy + i * half_l * u[1] + j * half_w * w[1]) for i, j in signs]
            poly = shapely.Polygon(corners)
            if any(poly.distance(shapely.Point(x, y)) < rr + 30.0 for x, y, rr in d.discs):
                continue
            if any(poly.distance(shapely.Point(float(x), float(y))) < clear for x, y in starts):
                continue
            if any(poly.distance(shapely.Polygon(z["polygon"])) < 60.0 for z in d.no_fly):
                continue
            d.no_fly.append({"id": f"NF{len(d.no_fly) + 1}",
                             "polygon": [[round(x, 1), round(y, 1)] for x, y in corners]})
            break


def _known_towers(d: _Draft) -> None:
    """1-2 known towers (cylinders above every flight altitude, radius 5-25 m) inside areas, off their
    holes and edges, keeping the start rules of every obstacle."""
    rng = d.rng
    for _ in range(int(rng.integers(1, 3))):
        for _attempt in range(_TRIES):
            a = int(rng.integers(0, len(d.areas)))
            area = d.areas[a]
            shell = shapely.Polygon(area["polygon"], area.get("holes") or None)
            radius = float(rng.integers(5, 26))
            minx, miny, maxx, maxy = shell.bounds
            x, y = float(rng.uniform(minx, maxx)), float(rng.uniform(miny, maxy))
            if not shell.buffer(-(radius + 20.0)).contains(shapely.Point(x, y)):
                continue
            if any(math.hypot(x - o["center"][0], y - o["center"][1]) < radius + float(o["radius"]) + 150.0
                   for o in d.known_obstacles):
                continue
            if any(shapely.Polygon(z["polygon"]).distance(shapely.Point(x, y)) < radius + 2.0 * d.max_rs
                   for z in d.no_fly):
                continue
            if not d.obstacle_ok(x, y, radius, apart_m=100.0):
                continue
            d.known_obstacles.append({"id": f"T{len(d.known_obstacles) + 1}",
                                      "center": [round(x), round(y), 0], "radius": round(radius),
                                      "height": _TALL_M})
            break


# ---- the families ----------------------------------------------------------------------------------
def target_in_obstacle(rng: np.random.Generator) -> dict[str, Any]:
    """1-2 key targets inside an obstacle's keep-out (within every able vehicle's ``R^s`` of a tower's
    wall or a sphere's underside): no orbit centred on them is safe; an offset orbit may be."""
    d = _base(rng, "target_in_obstacle")
    for _ in range(int(rng.integers(1, 3))):
        _put_target_in_obstacle(d)
    return _finish(d)


def target_beside_obstacle(rng: np.random.Generator) -> dict[str, Any]:
    """1-2 key targets outside every keep-out whose survey orbit crosses a tower's keep-out: the orbit
    flown as planned breaks ``R^s``."""
    d = _base(rng, "target_beside_obstacle")
    for _ in range(int(rng.integers(1, 3))):
        _put_target_beside_obstacle(d)
    return _finish(d)


def target_on_area_edge(rng: np.random.Generator) -> dict[str, Any]:
    """2-3 key targets exactly on area boundaries (edges and vertices): found while mapping, their
    orbits half inside the area."""
    d = _base(rng, "target_on_area_edge")
    for _ in range(int(rng.integers(2, 4))):
        _put_target_on_area_edge(d)
    return _finish(d, n_targets=(0, 2))


def targets_beyond_endurance(rng: np.random.Generator) -> dict[str, Any]:
    """A cluster of 4-6 key targets beside an area whose survey times add up to more than the longest
    endurance of the vehicles able to measure them (1.1-1.5x; endurances cut to 2400-3000 s): one
    vehicle cannot hold them all, the market must spread them or give some up with a reason."""
    endurance = int(rng.integers(24, 31)) * 100
    d = _base(rng, "targets_beyond_endurance", n_areas=(4, 6), overrides={"endurance": endurance})
    _put_cluster_beyond_endurance(d)
    return _finish(d, n_targets=(0, 1))


def target_one_far_airframe(rng: np.random.Generator) -> dict[str, Any]:
    """A key target whose sensor (``gas``) one vehicle alone carries, found far from that vehicle's start
    (>= 40 % of the region's diagonal): the finder cannot measure it and must hand it over."""
    d = _base(rng, "target_one_far_airframe")
    _put_target_one_far_airframe(d)
    return _finish(d)


def obstacle_near_launch(rng: np.random.Generator) -> dict[str, Any]:
    """1-2 obstacles 10-120 m beyond the fleet's largest ``R^s`` from a start, beside it or across its
    first transit; no start inside a keep-out and every vehicle can circle clear at take-off."""
    d = _base(rng, "obstacle_near_launch")
    for _ in range(int(rng.integers(1, 3))):
        _put_obstacle_near_launch(d)
    return _finish(d, n_obstacles=(0, 1))


def obstacle_across_lines(rng: np.random.Generator) -> dict[str, Any]:
    """1-2 obstacles standing inside areas across at least two mapping lines (keep-out >= 2 line spacings
    wide): mapping lines must be cut, re-laid or given up with a reason."""
    d = _base(rng, "obstacle_across_lines", size_m=(500.0, 850.0))
    for _ in range(int(rng.integers(1, 3))):
        _put_obstacle_across_lines(d)
    return _finish(d)


def radio_islands(rng: np.random.Generator) -> dict[str, Any]:
    """2-3 groups launched in distant corners with radio ranges of 300-600 m: at launch no group hears
    another; found targets and stuck tasks must cross the gap by flight, not by message."""
    d = _base(rng, "radio_islands", n_vehicles=(4, 6), starts=_island_starts)
    return _finish(d)


def shared_launch(rng: np.random.Generator) -> dict[str, Any]:
    """Every vehicle launched 8-60 m from one point (closer to each other than their safety radii): the
    take-off must be sequenced. The validator refuses it while such starts are an error."""
    d = _base(rng, "shared_launch", n_vehicles=(3, 5), starts=_shared_starts)
    return _finish(d)


def thin_tiny_areas(rng: np.random.Generator) -> dict[str, Any]:
    """At least half of the areas are strips narrower than a swath or squares of 10-40 m: one line or a
    single pass maps them, turns dominate."""
    d = _base(rng, "thin_tiny_areas", n_areas=(5, 9))
    _thin_tiny(d)
    return _finish(d)


def single_mapper_area(rng: np.random.Generator) -> dict[str, Any]:
    """2-3 areas need a sensor only one vehicle carries (lidar, multispectral or thermal): no other
    vehicle can take them over."""
    fleet, tag = _single_mapper_fleet(rng)
    d = _base(rng, "single_mapper_area", airframes=fleet, n_areas=(4, 7))
    _single_mapper_areas(d, tag)
    return _finish(d)


def facing_starts(rng: np.random.Generator) -> dict[str, Any]:
    """Two vehicles launched 150-450 m apart headed at each other (within 25 degrees), at the edge of
    what the start rule allows (both turning away at once keeps at most 60 m more than the larger
    ``R^s`` + 20 m), with 4-6 areas (so a vehicle may have nothing to do at the start): each hears
    the other a second after take-off, seconds before they would meet."""
    d = _base(rng, "facing_starts", n_areas=(4, 6), starts=_facing_starts)
    return _finish(d)


def known_hazards(rng: np.random.Generator) -> dict[str, Any]:
    """Hazards the operator knows before take-off: 1-2 areas drawn as fields are (non-convex, with
    holes), 1-3 no-fly zones across the ways from launch sites to areas and 1-2 known towers inside
    areas. The pre-plan lays its lines and transits round them; what is inserted in flight keeps out
    of the zones too."""
    d = _base(rng, "known_hazards")
    _field_areas(d)
    _no_fly_across_transits(d)
    _known_towers(d)
    if not d.no_fly or not d.known_obstacles:
        raise _NoRoom("known hazards")
    return _finish(d)


_MIX_PARTS: dict[str, Callable[[_Draft], None]] = {
    "target_in_obstacle": _put_target_in_obstacle,
    "target_beside_obstacle": _put_target_beside_obstacle,
    "target_on_area_edge": _put_target_on_area_edge,
    "target_one_far_airframe": _put_target_one_far_airframe,
    "obstacle_near_launch": _put_obstacle_near_launch,
    "obstacle_across_lines": _put_obstacle_across_lines,
    "thin_tiny_areas": _thin_tiny,
}


def mixed(rng: np.random.Generator) -> dict[str, Any]:
    """2-4 of the other families' hazards in one scenario (drawn among the placements above, on radio
    islands one time in four): their interactions."""
    names = sorted(_MIX_PARTS)
    picks = [names[int(k)] for k in rng.permutation(len(names))[: int(rng.integers(2, 5))]]
    islands = rng.random() < 0.25
    d = _base(rng, "mixed", n_vehicles=(4, 6) if islands else (3, 6),
              starts=_island_starts if islands else None)
    # areas first reshaped, obstacles next, targets last (they keep clear of what is there)
    rank = {"thin_tiny_areas": 0, "obstacle_across_lines": 1, "obstacle_near_launch": 1}
    for name in sorted(picks, key=lambda p: rank.get(p, 2)):
        _MIX_PARTS[name](d)
    return _finish(d)


FAMILIES: dict[str, Callable[[np.random.Generator], dict[str, Any]]] = {
    f.__name__: f
    for f in (
        target_in_obstacle,
        target_beside_obstacle,
        target_on_area_edge,
        targets_beyond_endurance,
        target_one_far_airframe,
        obstacle_near_launch,
        obstacle_across_lines,
        radio_islands,
        shared_launch,
        thin_tiny_areas,
        single_mapper_area,
        known_hazards,
        facing_starts,
        mixed,
    )
}
"""Family name -> generator of one scenario's data (file format) from a ``numpy`` Generator."""


def family_doc(family: str) -> str:
    """The first paragraph of a family's docstring, on one line: what it stresses."""
    doc = (FAMILIES[family].__doc__ or "").strip().split("\n\n")[0]
    return " ".join(doc.split())


def adversarial_rng(family: str, index: int, seed: int = 0) -> np.random.Generator:
    """The generator scenario ``index`` of ``family`` is drawn from."""
    return np.random.default_rng([int(seed), int(index), zlib.crc32(family.encode())])


def adversarial_data(family: str, index: int, seed: int = 0) -> dict[str, Any]:
    """Scenario ``index`` of ``family`` in the file format (not validated). ``KeyError`` for an unknown
    family; ``ValueError`` if no draft fits (does not happen for the shipped families)."""
    if family not in FAMILIES:
        raise KeyError(f"unknown family {family!r}; families: {', '.join(FAMILIES)}")
    if index < 0:
        raise ValueError(f"index must be >= 0, got {index}")
    rng = adversarial_rng(family, index, seed)
    for _ in range(_DRAFTS):
        try:
            data = FAMILIES[family](rng)
        except _NoRoom:
            continue
        data["name"] = f"adv-{family.replace('_', '-')}-{index}"
        return data
    raise ValueError(f"{family}: no scenario fits after {_DRAFTS} drafts (index {index}, seed {seed})")


def adversarial_scenario(family: str, index: int, seed: int = 0) -> Scenario:
    """Scenario ``index`` of ``family``, validated (``ScenarioError`` for ``shared_launch`` while the
    validator refuses starts closer than their safety radius)."""
    data = adversarial_data(family, index, seed)
    return parse_scenario(data, source=f"adversarial_scenario({family!r}, {index}, seed={seed})")
