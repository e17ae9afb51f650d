"""Local auction: rounds to agreement and messages per task for fleets of 4, 8, 12 and 20.

Each run: ``n`` vehicles on a random connected radio graph (random geometric graph, mean degree ~3,
so agreement is multi-hop), or on a line (the worst diameter); 6 key targets found at round 0 by
random vehicles (one of them by two vehicles at once, so two chains must merge); static random bids,
a quarter of them ``+inf`` (unable). A round is one tick of every vehicle (1 s of fleet time); a
message is one broadcast or addressed send (a broadcast heard by k neighbours counts once). Every
message goes through the real codec (MessagePack). "Agreement" is the first round from which every vehicle
names the same holder for every task, that holder is the argmin of (bid, id) among able vehicles, and
exactly that vehicle holds it.
"""

from __future__ import annotations

import math
import random
import statistics
import time
from collections.abc import Callable

from bench.run import Row
from common.messages import Decoder, Msg, TaskInfo, encode, recipient
from companion.auction import Auction

SECTION = "Local auction (Alg. 1 over a lossy mesh)"
N_TASKS = 6
SEEDS = range(5)
MAX_ROUNDS = 400

Edges = set[frozenset[str]]


def _geometric_graph(ids: list[str], rng: random.Random) -> Edges:
    n = len(ids)
    radius = math.sqrt(3.0 / (math.pi * n))  # mean degree ~3 in the unit square
    while True:
        pts = {v: (rng.random(), rng.random()) for v in ids}
        edges = {frozenset((a, b)) for i, a in enumerate(ids) for b in ids[i + 1:]
                 if math.dist(pts[a], pts[b]) <= radius}
        if _connected(ids, edges):
            return edges


def _connected(ids: list[str], edges: Edges) -> bool:
    seen, todo = {ids[0]}, [ids[0]]
    while todo:
        a = todo.pop()
        for e in edges:
            if a in e:
                (b,) = e - {a}
                if b not in seen:
                    seen.add(b)
                    todo.append(b)
    return len(seen) == len(ids)


def _run(n: int, seed: int, loss: float, topology: str) -> tuple[int, int, int, float]:
    """(rounds to agreement, messages, bytes, mean tick wall time in microseconds)."""
    rng = random.Random(seed)
    ids = [f"U{k:02d}" for k in range(n)]
    tids = [f"D{k}" for k in range(N_TASKS)]
    bids = {v: {t: (math.inf if rng.random() < 0.25 else float(rng.randint(100, 2000))) for t in tids}
            for v in ids}
    if topology == "line":
        order = ids[:]
        rng.shuffle(order)
        edges = {frozenset((a, b)) for a, b in zip(order, order[1:], strict=False)}
    else:
        edges = _geometric_graph(ids, rng)
    def bid_of(v: str) -> Callable[[TaskInfo], float]:
        return lambda t: bids[v][t.task_id]

    nodes = {v: Auction(v, bid_of(v)) for v in ids}
    decoders = {v: Decoder() for v in ids}
    for k, t in enumerate(tids):
        finders = rng.sample(ids, 2 if k == 0 else 1)
        for f in finders:
            nodes[f].on_discover(TaskInfo(t, (0.0, 0.0, 0.0), frozenset({"rgb"}), 80.0, 60.0, f, 0.0), 0.0)
    best = {}
    for t in tids:
        able = [(bids[v][t], v) for v in ids if math.isfinite(bids[v][t])]
        best[t] = min(able)[1] if able else None
    inbox: dict[str, list[bytes]] = {v: [] for v in ids}
    sent = sent_bytes = 0
    tick_s = 0.0
    ticks = 0
    for r in range(MAX_ROUNDS):
        now = float(r)
        for v in ids:
            for data in inbox[v]:
                msg = decoders[v].decode(data)
                if msg is not None:
                    nodes[v].on_message(msg, now)
            inbox[v] = []
        outgoing: list[tuple[str, Msg]] = []
        for v in ids:
            t0 = time.perf_counter()
            outgoing.extend((v, m) for m in nodes[v].tick(now))
            tick_s += time.perf_counter() - t0
            ticks += 1
            nodes[v].pop_events()
        for src, msg in outgoing:
            data = encode(msg)
            sent += 1
            sent_bytes += len(data)
            to = recipient(msg)
            for dst in ids:
                if dst != src and frozenset((src, dst)) in edges and (to is None or to == dst) \
                        and rng.random() >= loss:
                    inbox[dst].append(data)
        if all(_agreed(nodes, t, best[t]) for t in tids):
            return r + 1, sent, sent_bytes, 1e6 * tick_s / ticks
    return MAX_ROUNDS, sent, sent_bytes, 1e6 * tick_s / ticks


def _agreed(nodes: dict[str, Auction], tid: str, best: str | None) -> bool:
    holders = {n.holder(tid) for n in nodes.values()}
    if len(holders) != 1:
        return False
    (h,) = holders
    if h is None or (best is not None and h != best):
        return False
    return [v for v, n in nodes.items() if tid in n.held_tasks()] == [h]


def rows() -> list[Row]:
    out: list[Row] = []
    for topology, loss in (("geometric", 0.0), ("geometric", 0.2), ("line", 0.0)):
        for n in (4, 8, 12, 20):
            results = [_run(n, seed, loss, topology) for seed in SEEDS]
            rounds = [r[0] for r in results]
            failed = sum(1 for r in rounds if r >= MAX_ROUNDS)
            tag = f"n={n}, {topology}, loss {loss:.0%}"
            note = f"mean of {len(SEEDS)} seeds, {N_TASKS} tasks"
            if failed:
                note += f"; {failed} not agreed in {MAX_ROUNDS}"
            out.append(Row(SECTION, f"rounds to agreement ({tag})", statistics.mean(rounds), "rounds",
                           f"{note}; max {max(rounds)}"))
            out.append(Row(SECTION, f"messages per task ({tag})",
                           statistics.mean(r[1] for r in results) / N_TASKS, "msgs", note))
            bytes_per_task = statistics.mean(r[2] for r in results) / N_TASKS
            out.append(Row(SECTION, f"bytes per task ({tag})", bytes_per_task, "B", f"{note}; MessagePack"))
            if loss == 0.0 and topology == "geometric":
                out.append(Row(SECTION, f"tick cost per vehicle (n={n})",
                               statistics.mean(r[3] for r in results), "us", note))
    return out


if __name__ == "__main__":
    for row in rows():
        print(f"{row.name:55s} {row.value:10.1f} {row.unit:6s} {row.note}")
