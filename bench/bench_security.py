"""Mesh security: bytes the signed envelope adds to a message, and the cost to seal and to open one.

Messages as the fleet sends them (``common.messages`` MessagePack): a ``VehicleState`` (the most frequent, a
few Hz per vehicle), a ``MarketState`` with 6 tasks (gossip), a ``TaskAnnouncement``. Seal = encode
nothing, sign with Ed25519 (``cryptography``); open = parse the envelope, verify, authorise the key,
check the replay window. Times are the best of 3 runs of N operations, one core.
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable

from bench.run import Row
from common import keys
from common.messages import MarketState, Msg, TaskAnnouncement, TaskInfo, TaskRecord, VehicleState, encode
from mesh.security import init_keys, load_channel

SECTION = "Mesh security (signed envelopes)"
FLEET = "bench"
N = 2000


def _best(fn: Callable[[], None], repeats: int = 3) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _messages() -> list[tuple[str, str, Msg]]:
    tasks = tuple(TaskInfo(f"K{i}", (100.0 * i, 50.0, 0.0), frozenset({"rgb"}), 80.0, 30.0, "U2", 10.0)
                  for i in range(6))
    recs = tuple(TaskRecord(t.task_id, "U2", 1, 3, "U2", 812.5, "open") for t in tasks)
    return [
        ("VehicleState", keys.vehicle_state(FLEET, "U2"),
         VehicleState("U2", 41, 120.5, 120.5, (812.3, 455.1, 100.0), (17.9, 3.2, 0.0), 0.17, 0.0,
                      safety_radius_m=60.0)),
        ("MarketState (6 tasks)", keys.vehicle_market(FLEET, "U2"),
         MarketState("U2", 42, 120.5, recs, (), tasks)),
        ("TaskAnnouncement", keys.vehicle_detections(FLEET, "U2"),
         TaskAnnouncement("U2", 43, 120.5, tasks[0])),
    ]


def rows() -> list[Row]:
    out: list[Row] = []
    with tempfile.TemporaryDirectory() as d:
        init_keys(d, FLEET, ["U1", "U2"])
        tx = load_channel(fleet=FLEET, names=["U2"], keys_dir=d)
        for label, key, msg in _messages():
            payload = encode(msg)
            env = tx.seal(key, payload)
            assert env is not None
            extra = len(env) - len(payload)
            out.append(Row(SECTION, f"{label}: overhead", extra, "bytes/msg",
                           f"on {len(payload)} bytes of MessagePack (+{100 * extra / len(payload):.0f} %)"))
            sealed: list[bytes] = []

            def seal(key: str = key, payload: bytes = payload, sealed: list[bytes] = sealed) -> None:
                sealed.clear()
                sealed.extend(tx.seal(key, payload) or b"" for _ in range(N))

            t = _best(seal)
            out.append(Row(SECTION, f"{label}: seal", t / N * 1e6, "us/msg", "Ed25519 sign + envelope"))

            def open_all(key: str = key, sealed: list[bytes] = sealed) -> None:
                rx = load_channel(fleet=FLEET, names=["U1"], keys_dir=d)  # a fresh replay window each run
                for e in sealed:
                    assert rx.open(key, e) is not None

            t = _best(open_all)
            out.append(Row(SECTION, f"{label}: open", t / N * 1e6, "us/msg",
                           "parse, Ed25519 verify, authorise, replay window"))
    return out
