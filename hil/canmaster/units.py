"""Metres of stroke <-> a drive's own position units: the one place that converts.

A drive counts in its own increments (4096 per motor revolution, say), in its
own direction, from its own zero. :class:`LegUnits` holds one leg's
``counts_per_m``, ``polarity`` (+1: counts grow as the leg extends) and
``offset_counts`` (the count at stroke 0, fully retracted). Every target
(0x607A), position (0x6064), software limit (0x607D), following-error window
(0x6065), speed and acceleration the master exchanges with a drive is made here.

Pure: no bus, no config objects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class LegUnits:
    counts_per_m: float
    polarity: int = 1
    offset_counts: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.counts_per_m) and self.counts_per_m > 0):
            raise ValueError(f"counts_per_m {self.counts_per_m!r} must be > 0")
        if self.polarity not in (1, -1):
            raise ValueError(f"polarity {self.polarity!r} must be +1 or -1")

    # -- positions ---------------------------------------------------------------------
    def counts(self, stroke_m: float) -> int:
        """The drive's count for a stroke (m from fully retracted), rounded to the nearest."""
        return self.offset_counts + self.polarity * round(stroke_m * self.counts_per_m)

    def stroke_m(self, counts: int) -> float:
        """The stroke a drive's count stands for."""
        return (counts - self.offset_counts) * self.polarity / self.counts_per_m

    def span(self, lo_m: float, hi_m: float) -> tuple[int, int]:
        """The counts of a stroke interval, low first (polarity -1 swaps the ends)."""
        a, b = self.counts(lo_m), self.counts(hi_m)
        return (a, b) if a <= b else (b, a)

    # -- magnitudes (no sign, no offset) ------------------------------------------------
    def distance(self, metres: float) -> int:
        """A length (window, tolerance) in counts, at least 1."""
        return max(1, round(abs(metres) * self.counts_per_m))

    def per_second(self, metres_per_s: float) -> int:
        """A speed (m/s) or acceleration (m/s²) in counts/s or counts/s², at least 1."""
        return max(1, round(abs(metres_per_s) * self.counts_per_m))

    def describe(self) -> str:
        sign = "+" if self.polarity > 0 else "-"
        return f"{self.counts_per_m:g} counts/m, polarity {sign}1, {self.offset_counts} at stroke 0"


# This project's drives (firmware_proto): 1 count = 1 um of stroke, 0 = fully retracted.
OWN_UNITS = LegUnits(1_000_000.0, 1, 0)
