"""Two pseudo-terminals joined back to back, like a null-modem cable between two serial ports (what
``socat pty,raw pty,raw`` makes): bytes written to one device come out of the other.

    with PtyPair() as (autopilot_dev, gcs_dev):   # e.g. /dev/pts/5, /dev/pts/6
        ...  # one side opens serial:/dev/pts/5, the other serial:/dev/pts/6:921600

A thread copies between the two master ends. Both slave ends are put in raw mode at once and kept
open, so nothing written before a program opens its device is echoed back, and a master does not
read EIO while no program holds its slave. What a side cannot take (its input queue is full) is
dropped and counted, as a UART overruns.
"""

from __future__ import annotations

import os
import select
import threading
import tty
from types import TracebackType


class PtyPair:
    def __init__(self) -> None:
        self._ma, sa = os.openpty()
        self._mb, sb = os.openpty()
        for fd in (sa, sb):
            tty.setraw(fd)
        self._slaves = (sa, sb)
        self.paths = (os.ttyname(sa), os.ttyname(sb))
        for fd in (self._ma, self._mb):
            os.set_blocking(fd, False)
        self.copied = 0
        self.dropped = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pty-pair", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        other = {self._ma: self._mb, self._mb: self._ma}
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select(list(other), [], [], 0.05)
            except (OSError, ValueError):
                return
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except (BlockingIOError, InterruptedError):
                    continue
                except OSError:
                    continue
                try:
                    n = os.write(other[fd], data)
                except (BlockingIOError, OSError):
                    n = 0
                self.copied += n
                self.dropped += len(data) - n

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for fd in (self._ma, self._mb, *self._slaves):
            os.close(fd)

    def __enter__(self) -> tuple[str, str]:
        return self.paths

    def __exit__(self, t: type[BaseException] | None, e: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
