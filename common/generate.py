"""Random scenarios shaped like the built-in ``paper-4x12``, for batch experiments and property tests.

:func:`random_scenario` draws a region, a heterogeneous fleet (airframe profiles, optionally with
their speeds and ranges jittered, or explicit vehicle fields), non-overlapping convex areas with
corridors between them, obstacles standing across likely transit lines and key targets in the
gaps (``ValueError`` when they do not fit), then builds the scenario *through the validator*
(:func:`common.scenario.parse_scenario`), so what it returns is always a valid scenario. Every
choice comes from the ``rng`` it is given: the same generator state gives the same scenario.

Placement rules (what a test may rely on):

- every area polygon lies inside its own disc; the discs are ``corridor_m`` apart, so areas never
  overlap; polygon vertices are whole metres;
- no vehicle starts inside an area's disc; starts are at least ``2 * max(safety_radius)`` apart, each
  heading (the drawn one, else turned by 30-degree steps) such that any two vehicles turning away
  from each other at their full rates stay beyond the larger ``safety_radius`` + 20 m;
- obstacles and key targets lie outside every area's disc (never in an area's interior); obstacles
  keep clear of starts; each key target's survey orbit keeps clear of obstacles;
- at least one area (when there are 3 or more) needs a sensor only some vehicles carry, if the
  fleet has such a sensor; every area and key target can be served by someone.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import shapely

from common.coverage import is_convex
from common.scenario import load_airframe, parse_scenario, scenario_to_dict
from common.types import Origin, Scenario

DEFAULT_FLEET: tuple[str, ...] = ("fixed-wing-a", "multirotor-a", "fixed-wing-b", "multirotor-b")
_JITTERED = ("speed", "sensing_range", "comm_range", "swath_width")
_MAX_TRIES = 4000


_START_APART_M = 20.0  # the room above the larger R^s two vehicles launched near each other can make
_START_LOOK_S = 30.0


def _turned_apart_m(d0: tuple[float, float], v_a: tuple[float, float], v_b: tuple[float, float],
                    gain_a: tuple[float, float], gain_b: tuple[float, float]) -> float:
    """The least separation two vehicles reach within ``_START_LOOK_S`` flying straight (relative start
    ``d0``, velocities ``v_a``, ``v_b``), plus what both turning away from each other at their full
    rates would add by then (``gain = (turn radius, turn rate)``: ``rho (1 - cos(min(omega t, pi/2)))``
    sideways each)."""
    t = np.linspace(0.0, _START_LOOK_S, 301)
    rel = np.asarray(d0)[None, :] + t[:, None] * (np.asarray(v_b) - np.asarray(v_a))[None, :]
    d = np.hypot(rel[:, 0], rel[:, 1])
    turn = sum(rho * (1.0 - np.cos(np.minimum(omega * t, math.pi / 2))) for rho, omega in (gain_a, gain_b))
    return float(np.min(d + turn))


def _apart_heading(x: float, y: float, heading_deg: int, res: Mapping[str, Any],
                   placed: Sequence[tuple[Sequence[float], Mapping[str, Any]]]) -> int:
    """``heading_deg`` (drawn), or the first of it turned by 30, 60, ... 330 degrees from which this vehicle
    and each one placed before can still turn apart before they are closer than the larger ``R^s`` +
    ``_START_APART_M`` (:func:`_turned_apart_m`): two launched a few hundred metres apart on converging
    courses would otherwise meet seconds after take-off, whatever the correction does."""

    def motion(r: Mapping[str, Any], h_deg: float) -> tuple[tuple[float, float], tuple[float, float]]:
        v = float(r.get("speed", 0.0))
        omega = math.radians(float(r.get("max_turn_rate", 0.0)))
        rho = v / omega if omega > 0.0 else 0.0
        return (v * math.cos(math.radians(h_deg)), v * math.sin(math.radians(h_deg))), (rho, omega)

    def clear(h_deg: int) -> bool:
        vel, gain = motion(res, h_deg)
        for start, r in placed:
            need = _START_APART_M + max(float(res.get("safety_radius", 0.0)),
                                        float(r.get("safety_radius", 0.0)))
            other_vel, other_gain = motion(r, float(start[3]))
            d0 = (x - float(start[0]), y - float(start[1]))
            if _turned_apart_m(d0, other_vel, vel, other_gain, gain) < need:
                return False
        return True

    for k in range(12):
        h = (heading_deg + 180 + 30 * k) % 360 - 180
        if clear(h):
            return h
    return heading_deg


def _hull(points: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Convex hull of integer points (Andrew's monotone chain), counter-clockwise, no collinear vertices."""
    pts = sorted(set(points))
    if len(pts) < 3:
        return pts

    def cross(o: tuple[int, int], a: tuple[int, int], b: tuple[int, int]) -> int:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[int, int]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[int, int]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return lower[:-1] + upper[:-1]


def _polygon_in_disc(rng: np.random.Generator, cx: float, cy: float, r: float) -> list[list[int]]:
    """A convex polygon inside the disc: a rotated rectangle or a random 4-7-gon, whole metres."""
    if rng.random() < 0.4:
        half_diag_angle = rng.uniform(math.radians(30), math.radians(55))  # aspect 0.58..1.43
        rot = rng.uniform(0.0, math.pi)
        angles = [rot + half_diag_angle, rot + math.pi - half_diag_angle, rot + math.pi + half_diag_angle,
                  rot - half_diag_angle]
        radii = [r * 0.97] * 4
    else:
        k = int(rng.integers(4, 8))
        base = np.sort(rng.uniform(0.0, 2.0 * math.pi, size=k))
        # spread the angles: at least 60% of an even share apart
        even = np.arange(k) * (2.0 * math.pi / k)
        mix = 0.6
        spread = mix * even + (1.0 - mix) * (base - base[0]) + rng.uniform(0, 2 * math.pi)
        angles = sorted(spread % (2 * math.pi))
        radii = list(r * rng.uniform(0.8, 0.97, size=k))
    pts = [(round(cx + rr * math.cos(a)), round(cy + rr * math.sin(a)))
           for a, rr in zip(angles, radii, strict=True)]
    hull = _hull(pts)
    return [[x, y] for x, y in hull]


def random_field(rng: np.random.Generator, size_m: float, *, n_vertices: int = 12, n_holes: int = 2,
                 centre: tuple[float, float] = (0.0, 0.0)
                 ) -> tuple[list[tuple[float, float]], list[list[tuple[float, float]]]]:
    """A random field shaped as operators draw them: a simple, non-convex polygon about ``size_m``
    across (a star-shaped outline: ``n_vertices`` vertices at random angles, each at a random distance
    from ``centre``, so bays and spurs but never a crossing) and up to ``n_holes`` holes (small random
    convex polygons well inside it and apart from each other). Coordinates rounded to 0.1 m."""
    cx, cy = centre
    for _ in range(100):
        ang = (np.arange(n_vertices) + rng.uniform(-0.35, 0.35, n_vertices)) * (2.0 * math.pi / n_vertices)
        rad = 0.5 * size_m * rng.uniform(0.4, 1.0, n_vertices)
        outline = [(round(cx + r * math.cos(a), 1), round(cy + r * math.sin(a), 1))
                   for a, r in zip(ang, rad, strict=True)]
        shell = shapely.Polygon(outline)
        if shell.is_valid and not is_convex(outline):
            break
    else:  # pragma: no cover - the loop finds one within a few tries
        raise RuntimeError("no random field found")
    holes: list[list[tuple[float, float]]] = []
    placed: list[shapely.Polygon] = []
    inner = shell.buffer(-0.08 * size_m)
    for _ in range(20 * max(n_holes, 1)):
        if len(holes) >= n_holes or inner.is_empty:
            break
        minx, miny, maxx, maxy = inner.bounds
        hx, hy = rng.uniform(minx, maxx), rng.uniform(miny, maxy)
        hr = size_m * rng.uniform(0.04, 0.1)
        k = int(rng.integers(3, 7))
        ha = np.sort(rng.uniform(0.0, 2.0 * math.pi, k))
        ring = [(round(hx + hr * math.cos(a), 1), round(hy + hr * math.sin(a), 1)) for a in ha]
        hole = shapely.Polygon(ring).convex_hull
        if hole.area < 1.0 or not inner.contains(hole) or any(hole.buffer(0.05 * size_m).intersects(p)
                                                             for p in placed):
            continue
        coords = [(round(float(x), 1), round(float(y), 1)) for x, y in list(hole.exterior.coords)[:-1]]
        holes.append(coords)
        placed.append(hole)
    return outline, holes


def _vehicle_values(
    spec: str | Mapping[str, Any], airframe_dirs: Sequence[str | os.PathLike[str]] | None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the vehicle's own file fields, its resolved fields incl. profile defaults)."""
    if isinstance(spec, str):
        airframe = load_airframe(spec, airframe_dirs=airframe_dirs)
        own: dict[str, Any] = {"airframe": spec}
        resolved = {**dict(airframe.defaults), "kind": airframe.kind}
        return own, resolved
    own = dict(spec)
    resolved = dict(own)
    if "airframe" in own:
        airframe = load_airframe(str(own["airframe"]), airframe_dirs=airframe_dirs)
        resolved = {**dict(airframe.defaults), "kind": airframe.kind, **own}
    return own, resolved


def random_scenario(
    rng: np.random.Generator,
    *,
    name: str = "random",
    n_vehicles: int = 4,
    n_areas: int = 12,
    n_key_targets: int = 6,
    n_obstacles: int = 3,
    width_m: float = 4000.0,
    height_m: float = 3000.0,
    area_size_m: tuple[float, float] = (400.0, 750.0),
    corridor_m: float = 150.0,
    fleet: Sequence[str | Mapping[str, Any]] = DEFAULT_FLEET,
    jitter: float = 0.1,
    n_launch_sites: int = 2,
    survey_radius_m: float = 120.0,
    survey_time_s: float = 60.0,
    special_area_fraction: float = 0.2,
    origin: Origin | None = None,
    seed: int | None = None,
    airframe_dirs: Sequence[str | os.PathLike[str]] | None = None,
) -> Scenario:
    """A random valid scenario shaped like ``paper-4x12``; deterministic for the ``rng``'s state.

    ``fleet`` lists airframe names or explicit vehicle field mappings (file units, without ``id``
    and ``start``), cycled over ``n_vehicles``; ``jitter`` perturbs the profile's speed, sensing and
    communication ranges and swath by up to that fraction (0: the profiles as they are).
    ``area_size_m`` bounds the diameter of the disc each area is inscribed in (its polygon spans
    80-97% of it), shrunk by 10% steps only when the region is too full to place the next area.
    ``seed`` is the scenario's recorded seed (default: drawn from ``rng``). Raises ``ValueError``
    when the areas, obstacles or key targets cannot be placed in the region.
    """
    if n_vehicles < 1 or n_areas < 1 or n_key_targets < 0 or n_obstacles < 0:
        raise ValueError("need n_vehicles >= 1, n_areas >= 1 and non-negative target/obstacle counts")
    if not fleet:
        raise ValueError("fleet must name at least one airframe or vehicle")
    if not 0.0 <= jitter < 0.5:
        raise ValueError(f"jitter must be in [0, 0.5), got {jitter}")
    lo_size, hi_size = sorted(area_size_m)
    if lo_size <= 0:
        raise ValueError(f"area_size_m must be positive, got {area_size_m}")
    w, h = float(width_m), float(height_m)
    scenario_seed = int(rng.integers(0, 2**31 - 1)) if seed is None else int(seed)

    # -- fleet ----------------------------------------------------------------------------------
    vehicles: list[dict[str, Any]] = []
    resolved: list[dict[str, Any]] = []
    for i in range(n_vehicles):
        own, res = _vehicle_values(fleet[i % len(fleet)], airframe_dirs)
        if jitter > 0.0:
            for key in _JITTERED:
                if key in res:
                    own[key] = round(float(res[key]) * (1.0 + rng.uniform(-jitter, jitter)), 1)
                    res[key] = own[key]
        vehicles.append({"id": f"U{i + 1}", **own})
        resolved.append(res)
    safety = [float(r.get("safety_radius", 0.0)) for r in resolved]
    max_safety = max(safety)

    # -- starts: launch sites in a strip along the border ----------------------------------------
    margin = min(300.0, 0.1 * min(w, h))

    def border_point() -> tuple[float, float]:
        side = int(rng.integers(0, 4))
        t = rng.uniform(margin, (w if side < 2 else h) - margin)
        d = rng.uniform(0.3 * margin, margin)
        return [(t, d), (t, h - d), (d, t), (w - d, t)][side]

    sites = [border_point() for _ in range(max(1, min(n_launch_sites, n_vehicles)))]
    starts: list[tuple[float, float, float]] = []
    min_gap = max(2.0 * max_safety, 100.0)
    for i in range(n_vehicles):
        sx, sy = sites[i % len(sites)]
        for attempt in range(_MAX_TRIES):
            spread = 250.0 * (1.0 + attempt / 200.0)
            x = float(np.clip(sx + rng.uniform(-spread, spread), 0.3 * margin, w - 0.3 * margin))
            y = float(np.clip(sy + rng.uniform(-spread, spread), 0.3 * margin, h - 0.3 * margin))
            if all(math.hypot(x - px, y - py) >= min_gap for px, py, _ in starts):
                break
        else:
            raise ValueError(f"cannot place {n_vehicles} vehicle starts in a {w:g} x {h:g} m region")
        z = float(rng.integers(80, 131))
        starts.append((round(x), round(y), z))
        heading = _apart_heading(round(x), round(y), int(rng.integers(-180, 180)), resolved[i],
                                 [(v["start"], r) for v, r in zip(vehicles[:i], resolved[:i], strict=True)])
        vehicles[i]["start"] = [round(x), round(y), z, heading]

    # -- areas: discs packed with corridors, a convex polygon in each ---------------------------
    discs: list[tuple[float, float, float]] = []
    r_lo, r_hi = lo_size / 2.0, hi_size / 2.0
    start_clear = 100.0
    for _ in range(n_areas):
        for attempt in range(_MAX_TRIES):
            shrink = 0.9 ** (attempt // 400)
            r = rng.uniform(r_lo, r_hi) * shrink
            edge = r + 50.0
            if 2 * edge >= min(w, h):
                continue
            cx, cy = rng.uniform(edge, w - edge), rng.uniform(edge, h - edge)
            if all(math.hypot(cx - x, cy - y) >= r + rr + corridor_m for x, y, rr in discs) and all(
                math.hypot(cx - x, cy - y) >= r + start_clear for x, y, _ in starts
            ):
                discs.append((cx, cy, r))
                break
        else:
            raise ValueError(f"cannot pack {n_areas} areas of {lo_size:g}-{hi_size:g} m in {w:g} x {h:g} m")

    fleet_tags = [frozenset(r.get("sensors", ())) for r in resolved]
    counts: dict[str, int] = {}
    for tags in fleet_tags:
        for tag in tags:
            counts[tag] = counts.get(tag, 0) + 1
    common_tag = max(sorted(counts), key=lambda t: counts[t])
    special = sorted(t for t, c in counts.items() if c < n_vehicles)
    area_tags: list[list[str]] = []
    for _ in range(n_areas):
        if special and rng.random() < special_area_fraction:
            area_tags.append([str(rng.choice(special))])
        else:
            area_tags.append([common_tag])
    if special and n_areas >= 3 and all(t == [common_tag] for t in area_tags):
        area_tags[int(rng.integers(0, n_areas))] = [str(rng.choice(special))]
    areas = [
        {
            "id": f"A{i + 1}",
            "polygon": _polygon_in_disc(rng, cx, cy, r),
            "altitude": int(rng.integers(100, 151)),
            "sensors": area_tags[i],
            "overlap": float(rng.choice([0.2, 0.2, 0.3])),
        }
        for i, (cx, cy, r) in enumerate(discs)
    ]

    # -- obstacles: across transit lines between areas (or a start and an area) -------------------
    anchors = [(x, y) for x, y, _ in discs] + [(x, y) for x, y, _ in starts]
    obstacles: list[dict[str, Any]] = []
    placed: list[tuple[float, float, float]] = []

    def obstacle_ok(x: float, y: float, radius: float) -> bool:
        if not (radius <= x <= w - radius and radius <= y <= h - radius):
            return False
        if any(math.hypot(x - cx, y - cy) < cr + radius + 30.0 for cx, cy, cr in discs):
            return False
        if any(math.hypot(x - sx, y - sy) < radius + max_safety + 150.0 for sx, sy, _ in starts):
            return False
        return all(math.hypot(x - ox, y - oy) >= radius + orad + 200.0 for ox, oy, orad in placed)

    for i in range(n_obstacles):
        cylinder = (i % 2 == 1) if n_obstacles >= 2 else bool(rng.random() < 0.5)
        for attempt in range(_MAX_TRIES):
            radius = float(rng.integers(40, 101))
            if attempt < _MAX_TRIES // 2 and len(anchors) >= 2:
                a, b = rng.choice(len(anchors), size=2, replace=False)
                (ax, ay), (bx, by) = anchors[int(a)], anchors[int(b)]
                t = rng.uniform(0.3, 0.7)
                x = ax + t * (bx - ax) + rng.uniform(-30.0, 30.0)
                y = ay + t * (by - ay) + rng.uniform(-30.0, 30.0)
            else:
                x, y = rng.uniform(0.0, w), rng.uniform(0.0, h)
            if obstacle_ok(x, y, radius):
                break
        else:
            raise ValueError(f"no room for {n_obstacles} obstacles clear of areas and starts")
        x, y = float(round(x)), float(round(y))
        placed.append((x, y, radius))
        if cylinder:
            obstacles.append({"id": f"O{len(obstacles) + 1}", "center": [x, y, 0], "radius": radius,
                              "height": int(rng.integers(150, 251))})
        else:
            obstacles.append({"id": f"O{len(obstacles) + 1}", "center": [x, y, int(rng.integers(100, 151))],
                              "radius": radius})

    # -- key targets: in the gaps --------------------------------------------------------------
    key_targets: list[dict[str, Any]] = []
    spots: list[tuple[float, float]] = []
    edge = min(100.0, 0.05 * min(w, h))
    for _ in range(n_key_targets):
        for _attempt in range(_MAX_TRIES):
            x, y = rng.uniform(edge, w - edge), rng.uniform(edge, h - edge)
            if any(math.hypot(x - cx, y - cy) < cr + 20.0 for cx, cy, cr in discs):
                continue
            if any(math.hypot(x - ox, y - oy) < orad + survey_radius_m + 20.0 for ox, oy, orad in placed):
                continue
            if all(math.hypot(x - px, y - py) >= 150.0 for px, py in spots):
                break
        else:
            raise ValueError(f"no room for {n_key_targets} key targets outside areas and obstacles")
        spots.append((x, y))
        tag = str(rng.choice(special)) if special and rng.random() < 0.15 else common_tag
        key_targets.append({"id": f"D{len(key_targets) + 1}", "position": [round(x), round(y), 0],
                            "sensors": [tag], "survey_radius": survey_radius_m, "survey_time": survey_time_s})

    data: dict[str, Any] = {"version": 1, "name": name, "seed": scenario_seed}
    if origin is not None:
        data["origin"] = {"lat": origin.lat_deg, "lon": origin.lon_deg, "alt": origin.alt_m}
    data.update({
        "region": {"width": w, "height": h},
        "vehicles": vehicles,
        "areas": areas,
        "key_targets": key_targets,
        "obstacles": obstacles,
    })
    return parse_scenario(data, source=f"random_scenario(name={name!r})", airframe_dirs=airframe_dirs)


def key_targets_on_routes(
    rng: np.random.Generator,
    scenario: Scenario,
    routes: Mapping[str, Any],
    n_key_targets: int,
    *,
    cluster_fraction: float = 0.5,
    cluster_span: float = 0.3,
    reach: tuple[float, float] = (0.1, 0.7),
    survey_radius_m: float = 120.0,
    survey_time_s: float = 60.0,
    special_fraction: float = 0.15,
    min_gap_m: float = 150.0,
    airframe_dirs: Sequence[str | os.PathLike[str]] | None = None,
) -> Scenario:
    """``scenario`` with ``n_key_targets`` new key targets where the fleet will fly (found in flight).

    ``routes`` maps a vehicle id to its planned route, ``(n, 3)`` points in flight order (e.g. its
    pre-plan sampled every few metres; navigation, mapping and maneuver lines alike). The rule:

    - ``round(cluster_fraction * n)`` targets are **clustered** on one vehicle's route (drawn at
      random among vehicles with a route): at arc lengths drawn uniformly in one stretch of
      ``cluster_span`` of that route (its start drawn uniformly), so that vehicle finds them one after
      the other and a myopic market loads them all on it;
    - the others are **spread**: a vehicle drawn with probability proportional to its route length,
      a point drawn uniformly along that route;
    - each target lies at a horizontal offset, in a random direction, of ``reach`` (a fraction drawn
      uniformly in that range) times the vehicle's horizontal sensing reach at that point,
      ``sqrt(R^p^2 - z^2)`` (sensing is 3D, targets are on the ground): the vehicle that flies that
      route passes within its sensing range;
    - it is rejected and redrawn if it is outside the region (less a 50 m edge), within
      ``min_gap_m`` of another target, or if its survey orbit (radius ``max(survey_radius_m, the
      largest turn radius)``) comes within 30 m of an obstacle;
    - its sensor is the fleet's most common one, or with ``special_fraction`` probability one only
      some vehicles carry (the finder may then have to hand it over).

    Existing key targets are replaced. Built through the validator; ``ValueError`` if no room.
    """
    if n_key_targets < 0:
        raise ValueError(f"n_key_targets must be >= 0, got {n_key_targets}")
    if not 0.0 <= cluster_fraction <= 1.0 or not 0.0 < cluster_span <= 1.0:
        raise ValueError("cluster_fraction must be in [0, 1] and cluster_span in (0, 1]")
    lo_reach, hi_reach = sorted(reach)
    if not 0.0 <= lo_reach <= hi_reach < 1.0:
        raise ValueError(f"reach must be within [0, 1), got {reach}")
    by_id = {v.id: v for v in scenario.vehicles}
    tracks: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for vid, pts in routes.items():
        if vid not in by_id:
            raise ValueError(f"routes: no vehicle {vid!r} in the scenario")
        p = np.asarray(pts, dtype=float).reshape(-1, 3)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1))])
        if len(p) >= 2 and s[-1] > 0.0:
            tracks[vid] = (p, s)
    if n_key_targets and not tracks:
        raise ValueError("routes: no vehicle has a route of positive length")
    ids = sorted(tracks)
    lengths = np.array([tracks[v][1][-1] for v in ids])
    w, h = scenario.region.width_m, scenario.region.height_m
    orbit_r = max([float(survey_radius_m)] + [v.turn_radius_m for v in scenario.vehicles])
    counts: dict[str, int] = {}
    for v in scenario.vehicles:
        for tag in v.sensors:
            counts[tag] = counts.get(tag, 0) + 1
    common_tag = max(sorted(counts), key=lambda t: counts[t])
    special = sorted(t for t, c in counts.items() if c < len(scenario.vehicles))
    n_cluster = round(cluster_fraction * n_key_targets)
    cluster_vid = ids[int(rng.integers(0, len(ids)))] if ids else ""
    c_len = tracks[cluster_vid][1][-1] if ids else 0.0
    c_lo = rng.uniform(0.0, 1.0 - cluster_span) * c_len if ids else 0.0

    def point_on(vid: str, at_m: float) -> tuple[float, float, float]:
        p, s = tracks[vid]
        j = int(np.clip(np.searchsorted(s, at_m, side="right") - 1, 0, len(s) - 2))
        span = s[j + 1] - s[j]
        t = 0.0 if span <= 0.0 else (at_m - s[j]) / span
        q = p[j] + t * (p[j + 1] - p[j])
        return float(q[0]), float(q[1]), float(q[2])

    placed: list[tuple[float, float]] = []
    key_targets: list[dict[str, Any]] = []
    for i in range(n_key_targets):
        for _attempt in range(_MAX_TRIES):
            if i < n_cluster:
                vid, at = cluster_vid, c_lo + rng.uniform(0.0, cluster_span) * c_len
            else:
                vid = ids[int(rng.choice(len(ids), p=lengths / lengths.sum()))]
                at = rng.uniform(0.0, float(tracks[vid][1][-1]))
            x0, y0, z0 = point_on(vid, at)
            r_p = by_id[vid].sensing_range_m
            horiz = math.sqrt(max(r_p * r_p - z0 * z0, 0.0))
            d = rng.uniform(lo_reach, hi_reach) * horiz
            ang = rng.uniform(0.0, 2.0 * math.pi)
            x, y = round(x0 + d * math.cos(ang)), round(y0 + d * math.sin(ang))
            if math.hypot(x - x0, y - y0) > hi_reach * horiz + 1.0:
                continue  # rounding pushed it out of reach (only for a tiny reach)
            if not (50.0 <= x <= w - 50.0 and 50.0 <= y <= h - 50.0):
                continue
            if any(math.hypot(x - px, y - py) < min_gap_m for px, py in placed):
                continue
            if any(math.hypot(x - o.center_m[0], y - o.center_m[1]) < o.radius_m + orbit_r + 30.0
                   for o in scenario.obstacles):
                continue
            break
        else:
            raise ValueError(f"no room for {n_key_targets} key targets along the routes")
        placed.append((x, y))
        tag = str(rng.choice(special)) if special and rng.random() < special_fraction else common_tag
        key_targets.append({"id": f"D{i + 1}", "position": [x, y, 0], "sensors": [tag],
                            "survey_radius": survey_radius_m, "survey_time": survey_time_s})
    data = scenario_to_dict(scenario)
    data["key_targets"] = key_targets
    source = f"key_targets_on_routes({scenario.name!r})"
    return parse_scenario(data, source=source, airframe_dirs=airframe_dirs)
