"""Mesh traffic: bytes per vehicle per second of the built-in run, and the size of each message type.

The built-in scenario (``paper-4x12``, pre-planned as ``comap-sim run`` does) flown in-process with
``SimParams(wire=True)``: every message goes through the codec (``common.messages.encode`` /
``decode``) and the ``MemoryBus`` counts the bytes each publish puts on the medium
(``BusStats.bytes_published``, split by type in ``MemoryBus.bytes_by_type``). The simulator's
participants are not signed; a signed mesh adds the envelope (``mesh.security``: 77 bytes + the
identity name, 79 for the two-letter vehicle ids) to every message, shown in its own row. Then the
codec's cost on three typical messages.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from functools import partial

from bench.bench_security import _messages
from bench.run import Row
from common.messages import Msg, decode, encode
from common.scenario import builtin_scenario
from experiments.runs import preplan
from sitl_mock.fleetsim import FleetSim, SimParams
from sitl_mock.report import build_report

SECTION = "Mesh traffic (bytes per vehicle per second)"
N = 2000
ENVELOPE_FIXED = 4 + 1 + 8 + 64  # magic, name length, seq, Ed25519 signature (plus the name itself)


def rows() -> list[Row]:
    sc = builtin_scenario()
    plan, _ = preplan(sc)
    sim = FleetSim(sc, plan, valuation="global", params=SimParams(wire=True))
    res = sim.run()
    rep = build_report(res)
    st = sim.bus.stats
    n = len(sc.vehicles)
    per = n * res.sim_time_s
    id_len = sum(len(v.id) for v in sc.vehicles) / n  # every message is a vehicle's (no ground station)
    envelope = st.published * (ENVELOPE_FIXED + id_len)
    out = [
        Row(SECTION, "built-in run: payload", st.bytes_published / per, "bytes/vehicle/s",
            f"{st.bytes_published} bytes in {st.published} messages ({st.bytes_published / st.published:.0f} "
            f"bytes/msg) from {n} vehicles over {res.sim_time_s:.0f} s (makespan {rep['makespan_s']:.0f} s, "
            f"min coverage {rep['coverage_min']:.3f}, conflicts {rep['conflicts']})"),
        Row(SECTION, "built-in run: signed", (st.bytes_published + envelope) / per, "bytes/vehicle/s",
            "the same messages in Ed25519 envelopes (mesh.security)"),
        Row(SECTION, "built-in run: copies offered", st.bytes_sent / per, "bytes/vehicle/s",
            f"payload bytes times the {st.sent} copies offered to the other participants (unsigned)"),
    ]
    for name, size in sorted(sim.bus.bytes_by_type.items(), key=lambda kv: -kv[1]):
        out.append(Row(SECTION, f"built-in run: {name}", size / per, "bytes/vehicle/s",
                       f"{100 * size / st.bytes_published:.1f} % of the payload"))
    for label, msg in _samples():
        data = encode(msg)
        out.append(Row(SECTION, f"one {label}", len(data), "bytes", "encoded payload, unsigned"))
        enc = _per_call(partial(encode, msg))
        dec = _per_call(partial(decode, data))
        out.append(Row(SECTION, f"one {label}: encode", enc * 1e6, "us/msg",
                       f"best of 3 x {N}; includes the decoder's check of the bytes"))
        out.append(Row(SECTION, f"one {label}: decode", dec * 1e6, "us/msg", f"best of 3 x {N}, validated"))
    return out


def _per_call(fn: Callable[[], object], repeats: int = 3) -> float:
    """Seconds per call of ``fn``: the best of ``repeats`` runs of ``N`` calls."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(N):
            fn()
        best = min(best, time.perf_counter() - t0)
    return best / N


def _samples() -> list[tuple[str, Msg]]:
    """The three messages the security bench seals (a state, a 6-task market, a discovery)."""
    return [(label, msg) for label, _, msg in _messages()]
