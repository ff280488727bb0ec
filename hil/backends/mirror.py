"""``mirror``: feedback follows the setpoints through a first-order, speed-limited actuator.

For tests and dry runs: no hardware, no physics, but the legs lag and
saturate as a real servo would, so tracking error and latency are not zero.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from hil.backends.base import Backend, Feedback, Setpoint, State, option_number, options_from
from hil.config import Config
from hil.errors import InputError
from hil.geometry import Platform


@dataclass(frozen=True)
class MirrorOptions:
    start_stroke_m: tuple[float, ...] = (0.0,) * 6  # where the legs are at connect
    # Given to every backend by the run commands; the mirror needs neither.
    clock: str = "wall"
    rate_hz: float | None = None

    def __post_init__(self) -> None:
        start = tuple(float(v) for v in self.start_stroke_m)
        if len(start) != 6 or not all(math.isfinite(v) for v in start):
            raise InputError(f"mirror option start_stroke_m={self.start_stroke_m!r}: must be six "
                             "finite strokes")
        object.__setattr__(self, "start_stroke_m", start)
        if self.rate_hz is not None:
            object.__setattr__(self, "rate_hz", option_number("mirror", "rate_hz", self.rate_hz))


class MirrorBackend(Backend):
    name = "mirror"

    def __init__(self, config: Config, platform: Platform,
                 options: Mapping[str, Any] | MirrorOptions = MirrorOptions()) -> None:
        self.options = options_from(MirrorOptions, self.name, options)
        act = config.actuator
        self._tau = act.time_constant_s
        self._vmax = act.max_speed_m_s
        self._stroke = act.stroke_m
        self._x = list(self.options.start_stroke_m)
        self._target = list(self._x)
        self._t = 0.0
        self._writes = 0

    def _connect(self) -> None:
        pass

    def _enable(self) -> Feedback:
        self._target = list(self._x)
        return self._feedback(State.ENABLED)

    def _advance(self, t_s: float) -> None:
        """Integrate ẋ = clamp((target − x)/τ, ±vmax) exactly from the last time to ``t_s``.

        Far from the target the actuator runs at its top speed; within vmax·τ it
        closes exponentially. Both pieces have closed forms, so no substeps.
        """
        dt = t_s - self._t
        if dt <= 0:
            return
        tau, vmax = self._tau, self._vmax
        band = vmax * tau
        for i in range(6):
            e = self._target[i] - self._x[i]
            sign = 1.0 if e >= 0 else -1.0
            mag = abs(e)
            left = dt
            if mag > band:
                t_lin = (mag - band) / vmax
                if left <= t_lin:
                    mag -= vmax * left
                    left = 0.0
                else:
                    mag = band
                    left -= t_lin
            if left > 0:
                mag *= math.exp(-left / tau)
            x = self._target[i] - sign * mag
            self._x[i] = min(self._stroke, max(0.0, x))
        self._t = t_s

    def _write(self, setpoint: Setpoint) -> None:
        # The previous target acted until now; the new one acts from now on.
        self._advance(setpoint.t_s)
        self._target = list(setpoint.stroke_m)
        self._writes += 1

    def _read(self, t_s: float) -> Feedback:
        # The legs as of the last write: what the next target does after it is the next
        # write's to integrate.
        return self._feedback(self.state)

    def _feedback(self, state: State) -> Feedback:
        return Feedback(self._t, tuple(self._x), None, None, (state.value,) * 6)

    def _disable(self, was: State) -> None:
        pass

    def _close(self) -> None:
        pass

    def latency_s(self, period_s: float) -> float:
        return period_s + self._tau

    def summary(self) -> dict[str, Any]:
        return {"writes": self._writes}
