"""Waiting on a condition in the live tests (real sockets, subprocesses, Zenoh discovery).

A live test never sleeps a fixed time and then asserts that something happened: on a loaded machine
that fails a working system. It waits for the condition with :func:`until`, whose bound is generous
(it returns as soon as the condition holds, so a healthy run does not pay for it) and only decides
that the behaviour is broken."""

from __future__ import annotations

import time
from collections.abc import Callable

LIVE_TIMEOUT_S = 30.0  # far beyond any healthy start-up, discovery or answer, even under load


def until(cond: Callable[[], bool], timeout_s: float = LIVE_TIMEOUT_S,
          poke: Callable[[], object] | None = None, every_s: float = 0.02) -> bool:
    """``True`` as soon as ``cond()`` holds, ``False`` if it still does not after ``timeout_s`` wall
    seconds; ``poke()`` (publish again, drain a bus) runs before every look."""
    deadline = time.monotonic() + timeout_s
    while True:
        if poke is not None:
            poke()
        if cond():
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(every_s)
