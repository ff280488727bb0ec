"""Clocks are passed in: the wall clock for hardware, a stepped clock for lockstep runs.

The same scheduler and run loop run on either; with the stepped clock a run
takes no wall time waiting and its results are identical from run to run.
"""

from __future__ import annotations

import time
from typing import Protocol

from hil.errors import InputError


class Clock(Protocol):
    def now(self) -> float:
        """Seconds on a monotonic time base."""
        ...

    def sleep_until(self, t_s: float) -> None:
        """Return once ``now() >= t_s`` (at once if already past)."""
        ...


class WallClock:
    """``time.perf_counter``; sleeps coarse, then yields in short slices near the deadline."""

    name = "wall"

    def __init__(self, spin_s: float = 0.0005) -> None:
        self._spin_s = spin_s

    def now(self) -> float:
        return time.perf_counter()

    def sleep_until(self, t_s: float) -> None:
        while True:
            left = t_s - time.perf_counter()
            if left <= 0:
                return
            # Sleep most of the way; the last fraction of a millisecond in short
            # sleeps, so lateness stays small without burning a core.
            time.sleep(left - self._spin_s if left > 2 * self._spin_s else left / 2)


class SteppedClock:
    """Simulated time: ``sleep_until`` jumps forward; work takes ``work_s`` per tick if set."""

    name = "sim"

    def __init__(self, start_s: float = 0.0) -> None:
        self._t = start_s

    def now(self) -> float:
        return self._t

    def sleep_until(self, t_s: float) -> None:
        if t_s > self._t:
            self._t = t_s

    def advance(self, dt_s: float) -> None:
        """Let simulated time pass without a deadline (an injected stall, or work time)."""
        self._t += dt_s


def make_clock(name: str) -> Clock:
    if name == "wall":
        return WallClock()
    if name == "sim":
        return SteppedClock()
    raise InputError(f"--clock {name!r}: allowed: wall, sim")
