"""A fixed-rate loop on absolute deadlines: tick k is due at start + k·period.

Unlike the paper's loop (``sleep(1/f)`` after the work, which drifts by the
work's time every tick), a late tick does not delay the ones after it. When
the work overruns by whole periods, the missed deadlines are skipped (counted,
up to ``max_skip`` at once) so the loop catches up with the clock instead of
running a burst of stale ticks; a warning is logged at most once per
``warn_interval_s``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hil.clock import Clock
from hil.errors import InputError

MAX_RATE_HZ = 1000.0


@dataclass(frozen=True)
class Tick:
    index: int  # k: the deadline number since start
    t_s: float  # k·period: the command time of this tick, relative to start
    deadline_s: float  # absolute clock time the tick was due
    late_s: float  # how late it actually started
    skipped: int  # deadlines dropped just before this tick


@dataclass
class LatenessStats:
    samples_s: list[float] = field(default_factory=list)

    def add(self, late_s: float) -> None:
        self.samples_s.append(late_s)

    def summary_ms(self) -> dict[str, float]:
        if not self.samples_s:
            return {"late_p50_ms": 0.0, "late_p99_ms": 0.0, "late_max_ms": 0.0}
        a = np.asarray(self.samples_s) * 1000.0
        return {
            "late_p50_ms": float(np.percentile(a, 50)),
            "late_p99_ms": float(np.percentile(a, 99)),
            "late_max_ms": float(a.max()),
        }


class Scheduler:
    def __init__(
        self,
        clock: Clock,
        rate_hz: float,
        *,
        max_skip: int = 1000,
        warn_interval_s: float = 1.0,
        warn: Callable[[str], None] | None = None,
    ) -> None:
        if not (math.isfinite(rate_hz) and 1.0 <= rate_hz <= MAX_RATE_HZ):
            raise InputError(f"rate {rate_hz!r} Hz: must be in [1, {MAX_RATE_HZ:g}] Hz")
        self.clock = clock
        self.rate_hz = rate_hz
        self.period_s = 1.0 / rate_hz
        self.max_skip = max_skip
        self.warn_interval_s = warn_interval_s
        self._warn = warn
        self._last_warn_s = -math.inf
        self.start_s: float | None = None
        self.next_index = 0
        self.overruns = 0  # ticks whose work ran past the next deadline
        self.skipped = 0  # deadlines dropped in total
        self.warnings = 0
        self.lateness = LatenessStats()

    def deadline(self, index: int) -> float:
        assert self.start_s is not None
        return self.start_s + index * self.period_s

    def wait(self) -> Tick:
        """Block until the next deadline and return it (skipping ahead after an overrun)."""
        if self.start_s is None:
            self.start_s = self.clock.now()
        k = self.next_index
        now = self.clock.now()
        skipped = 0
        if k > 0 and now > self.deadline(k):
            # The previous tick's work ran past this deadline: an overrun.
            self.overruns += 1
            behind = int((now - self.deadline(k)) / self.period_s)
            if behind >= 1:
                skipped = min(behind, self.max_skip)
                k += skipped
                self.skipped += skipped
            self._maybe_warn(now, k, skipped)
        due = self.deadline(k)
        self.clock.sleep_until(due)
        late = max(0.0, self.clock.now() - due)
        self.lateness.add(late)
        self.next_index = k + 1
        return Tick(k, k * self.period_s, due, late, skipped)

    def _maybe_warn(self, now: float, k: int, skipped: int) -> None:
        if self._warn is None or now - self._last_warn_s < self.warn_interval_s:
            return
        self._last_warn_s = now
        self.warnings += 1
        self._warn(
            f"overrun at tick {k}: {self.overruns} overruns, {self.skipped} deadlines skipped "
            f"so far ({skipped} now)"
        )

    def summary(self) -> dict[str, float | int]:
        out: dict[str, float | int] = {
            "rate_hz": self.rate_hz,
            "overruns": self.overruns,
            "skipped": self.skipped,
            "overrun_warnings": self.warnings,
        }
        out.update(self.lateness.summary_ms())
        return out
