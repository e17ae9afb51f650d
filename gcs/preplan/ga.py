"""The genetic algorithm of the pre-planner (PAPER.md section 3, after [16]).

Encoding (see :mod:`gcs.preplan.decode`): a permutation of the areas (the order) and one vehicle per
area (the assignment); the entry alternatives are decoded optimally by DP. Each generation:

1. rank (feasible first by least endurance excess, then makespan, then total flight time);
2. keep the ``elite`` best unchanged (elitism: the best never gets worse);
3. fill the rest with children of tournament-selected parents: order crossover on the order, uniform
   crossover on the assignment, then one or more mutations (swap, insert, inversion, reassign,
   relocate) — every operator keeps the genes valid;
4. repair children that break an endurance (move areas off the vehicle over its limit);
5. local search around the best: a batch of moves off its critical (latest) vehicle, scored at once;
6. memetic step (:mod:`gcs.preplan.local_search`): a best-improvement descent to a local optimum from
   the best and the best child, and, when stale, from kicked copies of the best (iterated local
   search); each optimum replaces the worst individual;
7. replace duplicates by fresh random immigrants; after long stagnation, re-seed half the population.

Stops on ``max_generations``, ``time_limit_s`` (read from an injected clock) or
``stagnation_generations`` without improvement, whichever comes first. Deterministic for a seed and a
generation limit: every random draw comes from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gcs.preplan import operators as ops
from gcs.preplan.decode import Scores, Tables, decode, decode_entries, encode_routes, route_legs
from gcs.preplan.greedy import RULES, insertion_routes
from gcs.preplan.local_search import local_search

IntArray = NDArray[np.intp]
Progress = Callable[[int, float, float], None]  # (generation, best makespan s, fraction of budget used)
Refine = Callable[[NDArray[np.intp]], int]  # make legs (L, 3) exact; returns how many changed


@dataclass(frozen=True)
class StopCondition:
    """When the search ends: the first of these that is reached (``None`` = no such limit)."""

    max_generations: int | None = None
    time_limit_s: float | None = 5.0
    stagnation_generations: int | None = None

    def __post_init__(self) -> None:
        if self.max_generations is None and self.time_limit_s is None and self.stagnation_generations is None:
            raise ValueError("a stop condition needs at least one limit")


@dataclass(frozen=True)
class GAParams:
    population: int = 100
    elite: int = 4
    tournament: int = 3
    crossover_rate: float = 0.9
    mutation_rate: float = 0.5  # chance of each further mutation after the first
    local_search: int = 48  # neighbours of the best scored per generation (0 = off)
    restart_after: int = 150  # generations without improvement before re-seeding half the population
    repair_attempts: int = 6
    memetic: bool = True  # best-improvement local search (gcs.preplan.local_search) on each new best
    kick_after: int = 3  # stale generations before each generation also kicks the best and descends
    kick_moves: int = 3  # at most this many random moves per kick (1..kick_moves)
    kicks: int = 4  # kicked descents per stale generation
    descend_children: int = 1  # best children of each generation that also descend


@dataclass(frozen=True, eq=False)
class GAResult:
    order: IntArray
    vehicle: IntArray
    routes: list[list[tuple[int, int]]]  # per vehicle (area, alternative) in flying order
    vehicle_s: NDArray[np.float64]  # per vehicle flight time
    makespan_s: float
    total_s: float
    excess_s: float  # endurance excess summed over vehicles (0 when feasible)
    greedy_makespan_s: float
    generations: int
    evaluations: int
    stop_reason: str
    history_s: list[float] = field(default_factory=list)  # best makespan after each generation

    @property
    def feasible(self) -> bool:
        return self.excess_s <= 0.0 and np.isfinite(self.makespan_s)


def random_individual(rng: np.random.Generator, allowed: NDArray[np.bool_]) -> tuple[IntArray, IntArray]:
    v_n, a_n = allowed.shape
    order = rng.permutation(a_n).astype(np.intp)
    # pick, for every area, one allowed vehicle uniformly: argmax of random keys on the allowed set
    keys = np.where(allowed, rng.random((v_n, a_n)), -1.0)
    return order, np.argmax(keys, axis=0).astype(np.intp)


def _mutate(
    rng: np.random.Generator, order: IntArray, vehicle: IntArray, allowed: NDArray[np.bool_],
    near: IntArray | None = None,
) -> tuple[IntArray, IntArray]:
    op = int(rng.integers(6 if near is not None else 5))
    if op == 5 and near is not None:
        # relocate next to a near area of another allowed vehicle
        a = int(rng.integers(len(order)))
        dsts = np.flatnonzero(allowed[:, a])
        return _move_near(rng, order, vehicle, a, int(rng.choice(dsts)), near)
    if op == 0:
        return ops.swap(rng, order), vehicle
    if op == 1:
        return ops.insert(rng, order), vehicle
    if op == 2:
        return ops.inversion(rng, order), vehicle
    if op == 3:
        return order, ops.reassign(rng, vehicle, allowed)
    return ops.relocate(rng, order, vehicle, allowed)


def _neighbours(
    rng: np.random.Generator, order: IntArray, vehicle: IntArray, scores_v: NDArray[np.float64],
    allowed: NDArray[np.bool_], n: int, near: IntArray,
) -> tuple[IntArray, IntArray]:
    """``n`` moves around one individual, most of them taking work off its latest vehicle."""
    crit = int(np.argmax(scores_v))
    crit_areas = np.flatnonzero(vehicle == crit)
    orders = np.empty((n, len(order)), dtype=np.intp)
    vehicles = np.empty((n, len(order)), dtype=np.intp)
    for i in range(n):
        kind = int(rng.integers(4))
        if len(crit_areas) and kind < 2:
            a = int(rng.choice(crit_areas))
            dsts = np.flatnonzero(allowed[:, a])
            o, v = _move_near(rng, order, vehicle, a, int(rng.choice(dsts)), near)
        elif len(crit_areas) and kind == 2:
            # swap the owners of a critical area and another area, if both may
            a = int(rng.choice(crit_areas))
            b = int(rng.integers(len(order)))
            v = vehicle.copy()
            if allowed[vehicle[b], a] and allowed[crit, b]:
                v[a], v[b] = vehicle[b], crit
            o = order.copy()
            ia, ib = int(np.flatnonzero(order == a)[0]), int(np.flatnonzero(order == b)[0])
            o[ia], o[ib] = o[ib], o[ia]
        else:
            o, v = _mutate(rng, order, vehicle, allowed, near)
        orders[i], vehicles[i] = o, v
    return orders, vehicles


def _kick(
    rng: np.random.Generator, order: IntArray, vehicle: IntArray, scores_v: NDArray[np.float64],
    allowed: NDArray[np.bool_], near: IntArray,
) -> tuple[IntArray, IntArray]:
    """One random move of an iterated local search's perturbation: mostly an area of the latest vehicle
    to another allowed vehicle, next to its nearest area there; else any mutation."""
    crit_areas = np.flatnonzero(vehicle == int(np.argmax(scores_v)))
    if len(crit_areas) and rng.random() < 0.5:
        a = int(rng.choice(crit_areas))
        return _move_near(rng, order, vehicle, a, int(rng.choice(np.flatnonzero(allowed[:, a]))), near)
    return _mutate(rng, order, vehicle, allowed, near)


def _repair_batch(
    rng: np.random.Generator, tables: Tables, orders: IntArray, vehicles: IntArray, scores: Scores,
    attempts: int, near: IntArray,
) -> tuple[IntArray, IntArray, Scores]:
    """Scheduler repair, for many individuals at once: each round moves one area off a vehicle over its
    endurance onto the allowed vehicle with the most slack (next to its nearest area there), and keeps
    the move where it lowers the excess. Returns the repaired genes and their scores."""
    orders, vehicles = orders.copy(), vehicles.copy()
    for _ in range(attempts):
        bad = np.flatnonzero(scores.excess_s > 0.0)
        if not len(bad):
            break
        cand_o = orders[bad].copy()
        cand_v = vehicles[bad].copy()
        for r, i in enumerate(bad.tolist()):
            slack = tables.endurance_s - scores.vehicle_s[i]
            over = np.flatnonzero(slack < 0.0)
            if not len(over):
                continue
            src = int(rng.choice(over))
            mine = np.flatnonzero(vehicles[i] == src)
            if not len(mine):
                continue
            a = int(rng.choice(mine))
            dsts = np.flatnonzero(tables.allowed[:, a])
            dsts = dsts[dsts != src]
            if not len(dsts):
                continue
            dst = int(dsts[np.argmax(slack[dsts])])
            cand_o[r], cand_v[r] = _move_near(rng, orders[i], vehicles[i], a, dst, near)
        cs = decode(tables, cand_o, cand_v)
        keep = cs.excess_s < scores.excess_s[bad]
        idx = bad[keep]
        orders[idx], vehicles[idx] = cand_o[keep], cand_v[keep]
        scores = _put_many(scores, idx, cs, np.flatnonzero(keep))
    return orders, vehicles, scores


def _move_near(
    rng: np.random.Generator, order: IntArray, vehicle: IntArray, a: int, dst: int, near: IntArray
) -> tuple[IntArray, IntArray]:
    """Give area ``a`` to vehicle ``dst`` and put it just before or after the area of ``dst`` nearest
    to it in the order (at a random place if ``dst`` has none)."""
    v = vehicle.copy()
    v[a] = dst
    rest = order[order != a]
    theirs = v[near[a]] == dst
    theirs &= near[a] != a
    if theirs.any():
        b = int(near[a][np.argmax(theirs)])
        pos = int(np.flatnonzero(rest == b)[0]) + int(rng.integers(2))
    else:
        pos = int(rng.integers(len(order)))
    return np.insert(rest, pos, a).astype(np.intp), v


def nearest_areas(tables: Tables) -> IntArray:
    """``(A, A)``: for each area, every area by increasing cheapest transit time (any vehicle, any
    alternatives) from its exits; itself last."""
    a_n = tables.n_areas
    t = tables.transit[:, :a_n, :, :a_n, :]
    d = t.min(axis=(0, 2, 4))
    d = np.minimum(d, d.T)
    d[np.arange(a_n), np.arange(a_n)] = np.inf
    return np.argsort(d, axis=1, kind="stable").astype(np.intp)


def _exact_routes(tables: Tables, refine: Refine | None, order: IntArray, vehicle: IntArray) -> None:
    """Refine the legs of one individual's best decoding until that decoding uses exact legs only."""
    if refine is None:
        return
    depot = tables.n_areas * tables.n_alternatives
    for _ in range(100):
        routes, _ = decode_entries(tables, order, vehicle)
        if refine(route_legs(routes, tables.n_alternatives, depot)) == 0:
            return


def _settle(
    tables: Tables, refine: Refine | None, pop_o: IntArray, pop_v: IntArray, scores: Scores
) -> Scores:
    """With lazy legs: refine the best individual until it is scored on exact legs only. Every other
    value being optimistic, it then truly is the population's best."""
    if refine is None:
        return scores
    for _ in range(100):
        b = int(scores.ranking()[0])
        routes, _ = decode_entries(tables, pop_o[b], pop_v[b])
        if refine(route_legs(routes, tables.n_alternatives, tables.n_areas * tables.n_alternatives)) == 0:
            break
        scores = decode(tables, pop_o, pop_v)
    return scores


def _seed_population(
    rng: np.random.Generator, tables: Tables, size: int, refine: Refine | None = None
) -> tuple[IntArray, IntArray, float]:
    a_n = tables.n_areas
    orders: list[IntArray] = []
    vehicles: list[IntArray] = []
    for rule in RULES:
        o, v = encode_routes(insertion_routes(tables, rule), a_n)
        _exact_routes(tables, refine, o, v)
        orders.append(o)
        vehicles.append(v)
    greedy = decode(tables, np.stack(orders), np.stack(vehicles))
    greedy_best = float(greedy.makespan_s[greedy.ranking()[0]])
    # a few insertions in a random area order (cheap diversity of good quality)
    for _ in range(min(4, max(size // 10, 1))):
        o, v = encode_routes(insertion_routes(tables, "finish", rng.permutation(a_n)), a_n)
        orders.append(o)
        vehicles.append(v)
    base = len(orders)
    while len(orders) < size:
        if len(orders) < size // 2:
            i = int(rng.integers(base))
            o, v = orders[i], vehicles[i]
            for _ in range(1 + int(rng.integers(3))):
                o, v = _mutate(rng, o, v, tables.allowed)
        else:
            o, v = random_individual(rng, tables.allowed)
        orders.append(o)
        vehicles.append(v)
    return np.stack(orders[:size]), np.stack(vehicles[:size]), greedy_best


def _select(rng: np.random.Generator, rank_of: IntArray, k: int, n: int) -> IntArray:
    """``n`` tournament winners (indices), each the best-ranked of ``k`` random picks."""
    picks = rng.integers(len(rank_of), size=(n, k))
    return picks[np.arange(n), np.argmin(rank_of[picks], axis=1)]


def _better(a: Scores, i: int, b: Scores, j: int) -> bool:
    ka = (a.excess_s[i], a.makespan_s[i], a.total_s[i])
    kb = (b.excess_s[j], b.makespan_s[j], b.total_s[j])
    return ka < kb


def run_ga(
    tables: Tables,
    rng: np.random.Generator,
    stop: StopCondition,
    params: GAParams | None = None,
    *,
    clock: Callable[[], float] = time.perf_counter,
    progress: Progress | None = None,
    refine: Refine | None = None,
) -> GAResult:
    """Search; return the best individual found, with its decoded routes.

    ``refine`` (see :meth:`gcs.preplan.problem.Problem.refine`) is given when some legs of the cost
    model are lower bounds: the best individual is then re-scored on exact legs every generation.
    """
    prm = params or GAParams()
    p_n = max(prm.population, prm.elite + 2)
    t0 = clock()
    pop_o, pop_v, greedy_best = _seed_population(rng, tables, p_n, refine)
    scores = _settle(tables, refine, pop_o, pop_v, decode(tables, pop_o, pop_v))
    evaluations = p_n
    history: list[float] = []
    gen = 0
    stale = 0
    stale_restart = 0
    reason = "generations"
    allowed = tables.allowed
    near = nearest_areas(tables)
    descended: set[bytes] = set()  # genes the local search already started from

    def out_of_time() -> bool:
        return stop.time_limit_s is not None and clock() - t0 >= stop.time_limit_s

    def descend(o: IntArray, v: IntArray) -> tuple[IntArray, IntArray, int] | None:
        """Local search from (o, v) unless done before; the optimum's genes and the neighbours scored."""
        k = o.tobytes() + v.tobytes()
        if k in descended:
            return None
        descended.add(k)
        lo, lv, n = local_search(tables, o, v, refine=refine, should_stop=out_of_time)
        descended.add(lo.tobytes() + lv.tobytes())
        return lo, lv, n

    def budget_used() -> float:
        fr = 0.0
        if stop.time_limit_s:
            fr = max(fr, (clock() - t0) / stop.time_limit_s)
        if stop.max_generations:
            fr = max(fr, gen / stop.max_generations)
        return min(fr, 1.0)

    while True:
        rank = scores.ranking()
        pop_o, pop_v = pop_o[rank], pop_v[rank]
        scores = _take(scores, rank)
        history.append(float(scores.makespan_s[0]))
        if progress is not None:
            progress(gen, float(scores.makespan_s[0]), budget_used())
        if stop.max_generations is not None and gen >= stop.max_generations:
            reason = "generations"
            break
        if stop.time_limit_s is not None and clock() - t0 >= stop.time_limit_s:
            reason = "time limit"
            break
        if stop.stagnation_generations is not None and stale >= stop.stagnation_generations:
            reason = "stagnation"
            break
        gen += 1

        # children
        n_child = p_n - prm.elite
        rank_of = np.arange(p_n)
        par = _select(rng, rank_of, prm.tournament, 2 * n_child).reshape(n_child, 2)
        ch_o = np.empty((n_child, tables.n_areas), dtype=np.intp)
        ch_v = np.empty((n_child, tables.n_areas), dtype=np.intp)
        for c in range(n_child):
            i, j = int(par[c, 0]), int(par[c, 1])
            if rng.random() < prm.crossover_rate:
                o = ops.order_crossover(rng, pop_o[i], pop_o[j])
                v = ops.assignment_crossover(rng, pop_v[i], pop_v[j])
            else:
                o, v = pop_o[i].copy(), pop_v[i].copy()
            o, v = _mutate(rng, o, v, allowed, near)
            while rng.random() < prm.mutation_rate:
                o, v = _mutate(rng, o, v, allowed, near)
            ch_o[c], ch_v[c] = o, v
        ch_s = decode(tables, ch_o, ch_v)
        evaluations += n_child
        if prm.repair_attempts and (ch_s.excess_s > 0.0).any():
            n_bad = int((ch_s.excess_s > 0.0).sum())
            ch_o, ch_v, ch_s = _repair_batch(rng, tables, ch_o, ch_v, ch_s, prm.repair_attempts, near)
            evaluations += n_bad * prm.repair_attempts

        new_o = np.concatenate([pop_o[: prm.elite], ch_o])
        new_v = np.concatenate([pop_v[: prm.elite], ch_v])
        new_s = _concat(_take(scores, slice(0, prm.elite)), ch_s)

        # local search around the best
        if prm.local_search:
            nb_o, nb_v = _neighbours(
                rng, pop_o[0], pop_v[0], scores.vehicle_s[0], allowed, prm.local_search, near
            )
            nb_s = decode(tables, nb_o, nb_v)
            evaluations += prm.local_search
            b = int(nb_s.ranking()[0])
            if _better(nb_s, b, scores, 0):
                worst = int(new_s.ranking()[-1])
                new_o[worst], new_v[worst] = nb_o[b], nb_v[b]
                new_s = _put(new_s, worst, nb_s, b)

        # memetic step: descend from the best to a local optimum; when stale, also from a kicked best
        if prm.memetic:
            starts = [(pop_o[0], pop_v[0])]
            if prm.descend_children:
                top = ch_s.ranking()[: prm.descend_children]
                starts += [(ch_o[c], ch_v[c]) for c in top.tolist()]
            if stale >= prm.kick_after:
                for _ in range(prm.kicks):
                    o, v = pop_o[0], pop_v[0]
                    for _ in range(1 + int(rng.integers(prm.kick_moves))):
                        o, v = _kick(rng, o, v, scores.vehicle_s[0], allowed, near)
                    starts.append((o, v))
            for o, v in starts:
                got = descend(o, v)
                if got is None:
                    continue
                lo, lv, n = got
                evaluations += n
                ls = decode(tables, lo, lv)
                worst = int(new_s.ranking()[-1])
                new_o[worst], new_v[worst] = lo, lv
                new_s = _put(new_s, worst, ls, 0)

        # diversity: duplicates become immigrants
        keys = np.concatenate([new_o, new_v], axis=1)
        _, first = np.unique(keys, axis=0, return_index=True)
        dup = np.setdiff1d(np.arange(p_n), first)
        stale_restart_now = stale_restart >= prm.restart_after
        if stale_restart_now:
            order_now = new_s.ranking()
            dup = np.union1d(dup, order_now[p_n // 2 :])
            stale_restart = 0
        if len(dup):
            for d in dup.tolist():
                new_o[d], new_v[d] = random_individual(rng, allowed)
                if stale_restart_now and rng.random() < 0.5:
                    # perturb the best instead: a restart near the incumbent
                    o, v = pop_o[0], pop_v[0]
                    for _ in range(2 + int(rng.integers(4))):
                        o, v = _mutate(rng, o, v, allowed)
                    new_o[d], new_v[d] = o, v
            imm = decode(tables, new_o[dup], new_v[dup])
            evaluations += len(dup)
            for t, d in enumerate(dup.tolist()):
                new_s = _put(new_s, d, imm, t)

        new_s = _settle(tables, refine, new_o, new_v, new_s)
        prev_best = scores
        pop_o, pop_v, scores = new_o, new_v, new_s
        bi = int(scores.ranking()[0])
        if _better(scores, bi, prev_best, 0):
            stale = 0
            stale_restart = 0
        else:
            stale += 1
            stale_restart += 1

    routes, times = decode_entries(tables, pop_o[0], pop_v[0])
    return GAResult(
        order=pop_o[0].copy(),
        vehicle=pop_v[0].copy(),
        routes=routes,
        vehicle_s=times,
        makespan_s=float(scores.makespan_s[0]),
        total_s=float(scores.total_s[0]),
        excess_s=float(scores.excess_s[0]),
        greedy_makespan_s=greedy_best,
        generations=gen,
        evaluations=evaluations,
        stop_reason=reason,
        history_s=history,
    )


def _take(s: Scores, idx: slice | IntArray) -> Scores:
    return Scores(s.vehicle_s[idx], s.makespan_s[idx], s.total_s[idx], s.excess_s[idx])


def _concat(a: Scores, b: Scores) -> Scores:
    return Scores(
        np.concatenate([a.vehicle_s, b.vehicle_s]),
        np.concatenate([a.makespan_s, b.makespan_s]),
        np.concatenate([a.total_s, b.total_s]),
        np.concatenate([a.excess_s, b.excess_s]),
    )


def _put_many(dst: Scores, idx: IntArray, src: Scores, sidx: IntArray) -> Scores:
    dst.vehicle_s[idx] = src.vehicle_s[sidx]
    dst.makespan_s[idx] = src.makespan_s[sidx]
    dst.total_s[idx] = src.total_s[sidx]
    dst.excess_s[idx] = src.excess_s[sidx]
    return dst


def _put(dst: Scores, i: int, src: Scores, j: int) -> Scores:
    dst.vehicle_s[i] = src.vehicle_s[j]
    dst.makespan_s[i] = src.makespan_s[j]
    dst.total_s[i] = src.total_s[j]
    dst.excess_s[i] = src.excess_s[j]
    return dst
