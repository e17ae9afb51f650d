"""The GA's memetic step (gcs.preplan.local_search) on synthetic cost models: it returns valid genes
never worse than its input, its route scoring agrees with the decoder, it stops at a local optimum of
its moves, and it is deterministic."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.preplan import operators as ops
from gcs.preplan.costs import CostModel, synthetic_costs
from gcs.preplan.decode import Scores, Tables, decode
from gcs.preplan.ga import random_individual
from gcs.preplan.local_search import genes_to_routes, local_search, route_times, routes_to_genes


def _key(s: Scores) -> tuple[float, float, float]:
    return (float(s.excess_s[0]), float(s.makespan_s[0]), float(s.total_s[0]))


def _costs(seed: int, v: int, a: int, frac: float) -> CostModel:
    return synthetic_costs(np.random.default_rng(seed), v, a, allowed_fraction=frac)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 4), st.integers(1, 12), st.floats(0.3, 1.0), st.integers(0, 2**32 - 1))
def test_local_search_returns_valid_genes_never_worse_than_its_start(
    v: int, a: int, frac: float, seed: int
) -> None:
    costs = _costs(seed, v, a, frac)
    rng = np.random.default_rng(seed)
    if rng.random() < 0.3:  # sometimes a tight endurance, so the excess term matters
        work = float(costs.mapping_s[np.isfinite(costs.mapping_s)].sum())
        costs = replace(costs, endurance_s=np.full(v, work / (2 * v)))
    tables = Tables.of(costs)
    order, vehicle = random_individual(rng, costs.allowed)
    lo, lv, scored = local_search(tables, order, vehicle)
    assert ops.is_valid(lo, lv, costs.allowed)
    before, after = _key(decode(tables, order, vehicle)), _key(decode(tables, lo, lv))
    assert after <= before
    assert scored >= 0


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 4), st.integers(1, 10), st.integers(0, 2**32 - 1))
def test_route_scoring_agrees_with_the_decoder(v: int, a: int, seed: int) -> None:
    costs = _costs(seed, v, a, 0.6)
    tables = Tables.of(costs)
    order, vehicle = random_individual(np.random.default_rng(seed), costs.allowed)
    routes = genes_to_routes(order, vehicle, v)
    pad = np.full((v, a), -1, dtype=np.intp)
    for i, r in enumerate(routes):
        pad[i, : len(r)] = r
    times = route_times(tables, np.arange(v), pad)
    np.testing.assert_allclose(times, decode(tables, order, vehicle).vehicle_s[0])
    o2, v2 = routes_to_genes(routes, a)
    assert genes_to_routes(o2, v2, v) == routes


def test_local_search_improves_a_random_plan_and_ends_at_a_local_optimum() -> None:
    costs = _costs(3, 4, 12, 0.7)
    tables = Tables.of(costs)
    order, vehicle = random_individual(np.random.default_rng(5), costs.allowed)
    start = decode(tables, order, vehicle)
    lo, lv, _ = local_search(tables, order, vehicle)
    end = decode(tables, lo, lv)
    # a random plan is far from a local optimum: the makespan drops a lot
    assert end.makespan_s[0] < 0.8 * start.makespan_s[0]
    # no single move of the critical vehicle's areas to another vehicle or place helps any more
    routes = genes_to_routes(lo, lv, 4)
    crit = int(np.argmax(end.vehicle_s[0]))
    best = _key(end)
    for a in routes[crit]:
        for dst in np.flatnonzero(costs.allowed[:, a]).tolist():
            for j in range(len(routes[dst]) + 1):
                new = [list(r) for r in routes]
                new[crit].remove(a)
                new[dst].insert(j, a)
                assert _key(decode(tables, *routes_to_genes(new, 12))) >= best
    # starting again from the optimum changes nothing; the same start gives the same result
    again_o, again_v, _ = local_search(tables, lo, lv)
    assert np.array_equal(again_o, lo) and np.array_equal(again_v, lv)
    same_o, same_v, _ = local_search(tables, order, vehicle)
    assert np.array_equal(same_o, lo) and np.array_equal(same_v, lv)


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 4), st.integers(2, 10), st.integers(0, 2**32 - 1))
def test_with_lazy_legs_the_result_is_never_worse_on_the_exact_costs(v: int, a: int, seed: int) -> None:
    true = _costs(seed, v, a, 0.7)
    rng = np.random.default_rng(seed)
    # most legs start as optimistic lower bounds (as on large scenarios); refine makes them exact
    exact = rng.random(true.transit_s.shape) < 0.3
    lazy = replace(true, transit_s=np.where(exact, true.transit_s, 0.5 * true.transit_s), exact=exact)

    def refine(legs: np.ndarray) -> int:
        idx = tuple(legs[~exact[legs[:, 0], legs[:, 1], legs[:, 2]]].T)
        lazy.transit_s[idx] = true.transit_s[idx]
        exact[idx] = True
        return len(idx[0])

    order, vehicle = random_individual(rng, true.allowed)
    lo, lv, _ = local_search(Tables.of(lazy), order, vehicle, refine=refine)
    assert ops.is_valid(lo, lv, true.allowed)
    exact_tables = Tables.of(true)
    assert _key(decode(exact_tables, lo, lv)) <= _key(decode(exact_tables, order, vehicle))
