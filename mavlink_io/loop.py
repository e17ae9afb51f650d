"""A loop that runs in a background thread (``start`` / ``stop``, or ``with``) or in the caller's
(``run_forever``, a CLI): the mock autopilots' server (``sitl_mock.server.MockFleet``) and the fault
proxy (``mavlink_io.faultproxy.FaultProxy``) are both one.

A subclass sets ``_running`` (a ``threading.Event``) and ``_thread`` (None) in its ``__init__``, runs
its loop in ``_run(duration_s)`` while ``_running`` is set, and closes what it holds in
``_release`` (after the thread has stopped)."""

from __future__ import annotations

import threading
from typing import Self

STOP_JOIN_S = 5.0  # how long stop() waits for the loop to notice


class ThreadedLoop:
    thread_name = "comap-loop"
    _running: threading.Event
    _thread: threading.Thread | None

    def _run(self, duration_s: float | None = None) -> None:
        raise NotImplementedError

    def _release(self) -> None:
        """Close sockets and files once the loop has stopped."""

    def start(self) -> Self:
        """Run the loop in a daemon thread (a second call does nothing)."""
        if self._thread is None:
            self._running.set()
            self._thread = threading.Thread(target=self._run, name=self.thread_name, daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=STOP_JOIN_S)
            self._thread = None
        self._release()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def run_forever(self, duration_s: float | None = None) -> None:
        """Run the loop in the calling thread until ``stop()`` or ``duration_s`` wall seconds."""
        self._running.set()
        self._run(duration_s)
