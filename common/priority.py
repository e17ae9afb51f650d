"""The priority rule between two vehicles (pure): of two on a collision course, the higher id gives way.

The same total order on every vehicle (natural sort: ``U2 < U10``), so both of a pair decide alike
with no message exchanged. The optimiser and the correction apply it in flight
(``companion.rhc``, ``companion.correction``); the launch rule (:mod:`common.launch`) models it.
"""

from __future__ import annotations

import functools
import re


@functools.lru_cache(maxsize=1024)
def priority_key(vehicle_id: str) -> tuple[tuple[int, int | str], ...]:
    """Natural sort key: ``U2 < U10``; the same total order on every vehicle."""
    parts = re.split(r"(\d+)", vehicle_id)
    return tuple((0, int(p)) if p.isdigit() else (1, p) for p in parts if p)


def gives_way(own_id: str, other_id: str) -> bool:
    """The deterministic rule: of two vehicles on a collision course the higher id gives way."""
    return priority_key(own_id) > priority_key(other_id)
