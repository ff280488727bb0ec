"""The master's own heartbeat on the wall clock (in lockstep the cycle sends it on tick time)."""

from __future__ import annotations

import contextlib
import threading
import time

import can

from hil.canmaster.cycle import Cycle
from hil.errors import BackendError


class MasterHeartbeat:
    """A thread that sends the master's heartbeat every ``period_s`` until stopped.

    A send that fails is skipped: a missing heartbeat is what the drives'
    consumers are there to notice.
    """

    def __init__(self, cycle: Cycle, period_s: float) -> None:
        self.cycle = cycle
        self.period_s = period_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="can-master-heartbeat", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            with contextlib.suppress(can.CanError, BackendError):
                self.cycle.master_heartbeat()
            next_t += self.period_s
            self._stop.wait(max(0.0, next_t - time.monotonic()))
