"""Fading the cue out to neutral when the feed is lost and back in when it returns.

Pure: time is passed in. The weight follows a smoothstep of a linear phase,
so it starts and ends with zero slope and the platform's target has no
velocity step at either end of a fade.
"""

from __future__ import annotations

import math


class Fade:
    """A weight in [0, 1]: rises over ``fade_in_s`` while active, falls over ``fade_out_s`` while not.

    Starts at 0 (the platform at neutral until the first sample).
    """

    def __init__(self, fade_out_s: float, fade_in_s: float) -> None:
        for name, value in (("fade_out_s", fade_out_s), ("fade_in_s", fade_in_s)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, not {value!r}")
        self.fade_out_s = fade_out_s
        self.fade_in_s = fade_in_s
        self.phase = 0.0

    @property
    def weight(self) -> float:
        s = self.phase
        return s * s * (3.0 - 2.0 * s)

    def update(self, active: bool, dt_s: float) -> tuple[float, float, float]:
        """Advance by ``dt_s``; return the weight and its first two time derivatives."""
        if not (math.isfinite(dt_s) and dt_s >= 0):
            raise ValueError(f"dt_s must be >= 0, not {dt_s!r}")
        rate = 1.0 / self.fade_in_s if active else -1.0 / self.fade_out_s
        self.phase = min(1.0, max(0.0, self.phase + rate * dt_s))
        s = self.phase
        if s in (0.0, 1.0):
            return self.weight, 0.0, 0.0
        return self.weight, 6.0 * s * (1.0 - s) * rate, (6.0 - 12.0 * s) * rate * rate
