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


# Lateness is binned, not kept: an hour at 1 kHz would be 3.6 million samples (the
# hour-long soak's memory grew 8 bytes a tick). Log bins from 0.1 us to 100 s, 100 per
# decade: a percentile is within 2.3 % of its value; the maximum is exact.
_LATE_MIN_S = 1e-7
_BINS_PER_DECADE = 100
_N_BINS = 9 * _BINS_PER_DECADE


@dataclass
class LatenessStats:
    count: int = 0
    max_s: float = 0.0
    below: int = 0  # at most _LATE_MIN_S: counted as 0
    bins: list[int] = field(default_factory=lambda: [0] * (_N_BINS + 1))

    def add(self, late_s: float) -> None:
        self.count += 1
        if late_s > self.max_s:
            self.max_s = late_s
        if late_s <= _LATE_MIN_S:
            self.below += 1
            return
        i = int(math.log10(late_s / _LATE_MIN_S) * _BINS_PER_DECADE)
        self.bins[min(i, _N_BINS)] += 1

    def percentile_s(self, q: float) -> float:
        """The q-th percentile (nearest rank), as the upper edge of its bin (capped at the max)."""
        if self.count == 0:
            return 0.0
        rank = max(1, math.ceil(q / 100.0 * self.count))
        if rank <= self.below:
            return 0.0
        seen = self.below
        for i, n in enumerate(self.bins):
            seen += n
            if seen >= rank:
                edge: float = _LATE_MIN_S * 10.0 ** ((i + 1) / _BINS_PER_DECADE)
                return min(self.max_s, edge)
        return self.max_s

    def summary_ms(self) -> dict[str, float]:
        return {
            "late_p50_ms": 1000.0 * self.percentile_s(50),
            "late_p99_ms": 1000.0 * self.percentile_s(99),
            "late_max_ms": 1000.0 * self.max_s,
        }


def check_rate(rate_hz: float) -> float:
    """The tick rate, or InputError saying what is allowed."""
    if not (math.isfinite(rate_hz) and 1.0 <= rate_hz <= MAX_RATE_HZ):
        raise InputError(f"rate {rate_hz!r} Hz: must be in [1, {MAX_RATE_HZ:g}] Hz")
    return rate_hz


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
        check_rate(rate_hz)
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
