"""The GA's memetic step: a deterministic best-improvement local search on one individual.

The individual is taken as per-vehicle routes (each vehicle's areas in the order's sequence). One pass
builds every neighbour of these kinds, scores them all at once and moves to the best one if it beats
the current routes by the GA's ranking (endurance excess, makespan, total flight time); passes repeat
until no neighbour is better (a local optimum) or ``max_passes`` is reached:

- **relocate**: every area of the critical (latest) vehicle to every position of every other vehicle
  allowed to map it;
- **swap**: an area of the critical vehicle and an area of another vehicle trade places, where each
  vehicle may map the other's area;
- **or-opt**: a run of 1 to 3 consecutive areas of one route moved elsewhere in that route, as it is
  or reversed (every vehicle: it can shorten the total without touching the makespan);
- **2-opt**: a stretch of one route flown in reverse order (every vehicle).

A neighbour changes one or two routes only, so only those are scored: :func:`route_times` runs the
entry-alternative DP of :mod:`gcs.preplan.decode` over a batch of routes (padded to the longest),
vectorised over the batch. Nothing here draws a random number: the result is a function of the input.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from gcs.preplan.decode import Tables, decode_entries, encode_routes, route_legs

IntArray = NDArray[np.intp]
Refine = Callable[[NDArray[np.intp]], int]
Routes = list[list[int]]
MAX_SEGMENT = 3  # or-opt moves runs of up to this many areas


def route_times(tables: Tables, vehicles: IntArray, routes: IntArray) -> NDArray[np.float64]:
    """Flight time (s) of each route, with its best entry alternatives.

    ``vehicles`` is ``(R,)``, ``routes`` ``(R, L)`` area indices in flying order padded with ``-1``
    (a row of ``-1`` is an idle vehicle). The same DP as :func:`gcs.preplan.decode.decode`, per route.
    """
    vehicles = np.asarray(vehicles, dtype=np.intp)
    routes = np.asarray(routes, dtype=np.intp).reshape(len(vehicles), -1)
    r_n, l_n = routes.shape
    a_n, k_n = tables.n_areas, tables.n_alternatives
    tr, mp = tables.transit, tables.mapping
    cost = np.full((r_n, k_n), np.inf)
    cost[:, 0] = 0.0
    last = np.full(r_n, a_n, dtype=np.intp)
    for t in range(l_n):
        a = routes[:, t]
        on = a >= 0
        if not on.any():
            break
        a_ = np.where(on, a, 0)
        leg = tr[vehicles, last, :, a_, :]  # (R, K_from, K_to)
        best = (cost[:, :, None] + leg).min(axis=1) + mp[vehicles, a_, :]
        cost = np.where(on[:, None], best, cost)
        last = np.where(on, a_, last)
    home = tr[vehicles, last, :, a_n, 0]  # (R, K)
    return np.asarray((cost + home).min(axis=1), dtype=np.float64)


def genes_to_routes(order: IntArray, vehicle: IntArray, n_vehicles: int) -> Routes:
    seq = vehicle[order]
    return [order[seq == v].tolist() for v in range(n_vehicles)]


def routes_to_genes(routes: Routes, n_areas: int) -> tuple[IntArray, IntArray]:
    return encode_routes(routes, n_areas)


def _key(times: NDArray[np.float64], endurance: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(C, 3)`` ranking keys (excess, makespan, total) of ``(C, V)`` vehicle times."""
    excess = np.maximum(times - endurance[None, :], 0.0).sum(axis=1)
    excess = np.where(np.isfinite(excess), excess, np.inf)
    return np.stack([excess, times.max(axis=1), times.sum(axis=1)], axis=1)


def _less(a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
    return tuple(a.tolist()) < tuple(b.tolist())


Move = list[tuple[int, list[int]]]  # the routes a neighbour changes: [(vehicle, new route), ...]


def _inter(routes: Routes, crit: int, allowed: NDArray[np.bool_]) -> list[Move]:
    """Relocations and swaps of the critical vehicle's areas to / with the other vehicles."""
    out: list[Move] = []
    v_n = len(routes)
    rc = routes[crit]
    for i, a in enumerate(rc):
        rest = rc[:i] + rc[i + 1 :]
        for v in range(v_n):
            if v == crit or not allowed[v, a]:
                continue
            rv = routes[v]
            for j in range(len(rv) + 1):
                out.append([(crit, rest), (v, rv[:j] + [a] + rv[j:])])
            for j, b in enumerate(rv):
                if allowed[crit, b]:
                    out.append([(crit, rc[:i] + [b] + rc[i + 1 :]), (v, rv[:j] + [a] + rv[j + 1 :])])
    return out


def _intra(r: list[int]) -> list[list[int]]:
    """Or-opt and 2-opt neighbours of one route (distinct, the route itself left out)."""
    n = len(r)
    seen: set[tuple[int, ...]] = {tuple(r)}
    out: list[list[int]] = []

    def add(cand: list[int]) -> None:
        tc = tuple(cand)
        if tc not in seen:
            seen.add(tc)
            out.append(cand)

    for s in range(1, min(MAX_SEGMENT, n - 1) + 1):
        for i in range(n - s + 1):
            seg = r[i : i + s]
            rest = r[:i] + r[i + s :]
            for j in range(len(rest) + 1):
                add(rest[:j] + seg + rest[j:])
                if s > 1:
                    add(rest[:j] + seg[::-1] + rest[j:])
    for i in range(n - 1):
        for j in range(i + 2, n + 1):
            add(r[:i] + r[i:j][::-1] + r[j:])
    return out


def _pad(rs: list[list[int]]) -> IntArray:
    pad = np.full((len(rs), max(max((len(r) for r in rs), default=0), 1)), -1, dtype=np.intp)
    for row, r in enumerate(rs):
        pad[row, : len(r)] = r
    return pad


def _score(tables: Tables, times: NDArray[np.float64], moves: list[Move]) -> NDArray[np.float64]:
    """``(C, V)`` vehicle times of each neighbour."""
    flat = [(c, v, r) for c, mv in enumerate(moves) for v, r in mv]
    veh = np.fromiter((v for _, v, _ in flat), dtype=np.intp, count=len(flat))
    cid = np.fromiter((c for c, _, _ in flat), dtype=np.intp, count=len(flat))
    t = route_times(tables, veh, _pad([r for _, _, r in flat]))
    out = np.repeat(times[None, :], len(moves), axis=0)
    out[cid, veh] = t
    return out


def _make_exact(tables: Tables, refine: Refine, routes: Routes) -> int:
    """Refine the legs of the routes' best decoding until that decoding uses exact legs only (then its
    times are exact: every other value being optimistic); returns how many legs changed."""
    o, ve = routes_to_genes(routes, tables.n_areas)
    depot = tables.n_areas * tables.n_alternatives
    changed = 0
    for _ in range(100):
        n = refine(route_legs(decode_entries(tables, o, ve)[0], tables.n_alternatives, depot))
        changed += n
        if n == 0:
            break
    return changed


def local_search(
    tables: Tables, order: IntArray, vehicle: IntArray, *, max_passes: int = 200,
    refine: Refine | None = None, should_stop: Callable[[], bool] | None = None,
) -> tuple[IntArray, IntArray, int]:
    """Best-improvement descent from one individual; returns its genes at a local optimum (never worse
    than the input by the GA's ranking on the cost model as it then is) and the neighbours scored.

    With lazy legs (``refine`` given), the legs of each move's best decoding are made exact before it is
    taken, so the result is never worse on the exact costs either (every value left is optimistic).
    ``should_stop`` (a deadline) is asked before each pass; the descent then ends where it is.

    A move within one route improves the ranking exactly when it shortens that route (the excess, the
    makespan and the total cannot grow, the total drops), so each route's best such move is kept until
    the route changes; moves between vehicles are scored afresh every pass.
    """
    v_n, a_n = tables.n_vehicles, tables.n_areas
    routes = genes_to_routes(np.asarray(order), np.asarray(vehicle), v_n)
    allowed, endurance = tables.allowed, tables.endurance_s
    all_v = np.arange(v_n, dtype=np.intp)

    def times_of(rs: Routes) -> NDArray[np.float64]:
        return route_times(tables, all_v, _pad(rs))

    times = times_of(routes)
    key = _key(times[None, :], endurance)[0]
    scored = 0
    intra: dict[int, tuple[tuple[int, ...], list[int] | None]] = {}  # vehicle -> (route, its best move)
    for _ in range(max_passes):
        if should_stop is not None and should_stop():
            break
        # the best move within each route that changed
        todo = [v for v in range(v_n) if v not in intra or intra[v][0] != tuple(routes[v])]
        cands = [(v, c) for v in todo for c in _intra(routes[v])]
        best_of: dict[int, tuple[float, list[int]]] = {}
        if cands:
            ct = route_times(tables, np.fromiter((v for v, _ in cands), np.intp, len(cands)),
                             _pad([c for _, c in cands]))
            scored += len(cands)
            for (v, c), t in zip(cands, ct.tolist(), strict=True):
                if t < times[v] and (v not in best_of or t < best_of[v][0]):
                    best_of[v] = (t, c)
        for v in todo:
            intra[v] = (tuple(routes[v]), best_of[v][1] if v in best_of else None)
        moves = _inter(routes, int(np.argmax(times)), allowed)
        moves += [[(v, m)] for v, (_, m) in sorted(intra.items()) if m is not None]
        if not moves:
            break
        cand = _score(tables, times, moves)
        scored += len(moves)
        keys = _key(cand, endurance)
        best = int(np.lexsort((keys[:, 2], keys[:, 1], keys[:, 0]))[0])
        if not _less(keys[best], key):
            break
        new = [list(r) for r in routes]
        for v, r in moves[best]:
            new[v] = r
        if refine is not None and _make_exact(tables, refine, new):
            # some legs were optimistic: re-score both (the current routes' legs may have changed
            # too), forget the kept moves, and take this one only if it still wins
            intra.clear()
            times = times_of(routes)
            key = _key(times[None, :], endurance)[0]
            t_new = times_of(new)
            k_new = _key(t_new[None, :], endurance)[0]
            if _less(k_new, key):
                routes, times, key = new, t_new, k_new
            continue
        routes, times, key = new, cand[best], keys[best]
    o, ve = routes_to_genes(routes, a_n)
    return o, ve, scored
