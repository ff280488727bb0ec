"""Shaping the 50 Hz stroke commands to the physics rate.

A command sample c_k is for grid time t_k = k·T (T = the command period) and
becomes usable at t_k, never earlier: the physics between t_{k-1} and t_k is
driven only by samples up to c_{k-1}, as a real drive would be.

Modes and their latency (a slowly varying command c(t) comes out as c(t − latency)):

* ``bspline``: uniform cubic B-spline over the last four samples. C2, so the
  actuator accelerations (and hence the forces) are continuous. Latency 2·T.
  It approximates rather than interpolates: the output lags with a bias of
  T²/6 · c̈ (0.07 mm per m/s² at 50 Hz).
* ``linear``: straight lines between the last two samples. Latency T; the
  velocity steps at every sample, so forces spike.
* ``hold``: each sample held until the next. Latency 0 (the mean lag is T/2);
  the position steps, so forces are meaningless.

Missing samples (skipped ticks) repeat the previous one, as a drive holds its
last command; samples past the newest one also repeat it, so the output comes
to rest on the last command.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import numpy.typing as npt

from hil.errors import BackendError

Array = npt.NDArray[np.float64]
Mode = Literal["bspline", "linear", "hold"]

# How many command periods each mode delays a slowly varying command.
LATENCY_PERIODS: dict[str, float] = {"bspline": 2.0, "linear": 1.0, "hold": 0.0}

# Sample times are k·T from float arithmetic; this absorbs their rounding.
_TIME_EPS = 1e-9


class CommandShaper:
    """Turns samples on a uniform command grid into targets at any physics time."""

    def __init__(self, period_s: float, mode: Mode, initial: Array) -> None:
        if period_s <= 0 or not math.isfinite(period_s):
            raise BackendError(f"command period must be > 0 s, got {period_s}")
        if mode not in LATENCY_PERIODS:
            raise BackendError(f"unknown interpolation {mode!r}; allowed: bspline, linear, hold")
        self.period_s = period_s
        self.mode: Mode = mode
        # Every grid index before the first command reads as the seed (where the
        # actuators were when enabled), so the output starts at rest there.
        self._seed = np.array(initial, dtype=np.float64)
        self._first = 0
        self._samples: list[Array] = []
        self._trimmed = False

    @property
    def latency_s(self) -> float:
        return LATENCY_PERIODS[self.mode] * self.period_s

    @property
    def last_index(self) -> int | None:
        return self._first + len(self._samples) - 1 if self._samples else None

    def add(self, t_s: float, value: Array) -> None:
        """Record the sample for command time ``t_s`` (snapped to the grid)."""
        k = math.floor(t_s / self.period_s + 0.5)
        if abs(k * self.period_s - t_s) > 0.25 * self.period_s:
            raise BackendError(
                f"setpoint time {t_s:.6f} s is off the {1 / self.period_s:g} Hz command grid"
            )
        v = np.array(value, dtype=np.float64)
        last = self.last_index
        if last is None:
            self._first = k
            self._samples.append(v)
            return
        if k < last:
            raise BackendError(
                f"setpoint time {t_s:.6f} s goes back before {last * self.period_s:.6f} s"
            )
        if k == last:
            self._samples[-1] = v
            return
        hold = self._samples[-1]
        self._samples.extend(hold for _ in range(k - last - 1))
        self._samples.append(v)

    def _at(self, k: int) -> Array:
        if not self._samples:
            return self._seed
        if k < self._first:
            return self._seed if not self._trimmed else self._samples[0]
        return self._samples[min(k - self._first, len(self._samples) - 1)]

    def _trim(self, oldest: int) -> None:
        # Physics time only moves forward, so samples before the oldest one this
        # evaluation reads are never read again; keep the history bounded.
        drop = min(oldest - self._first, len(self._samples) - 1)
        if drop > 16:
            del self._samples[:drop]
            self._first += drop
            self._trimmed = True

    def evaluate(self, t_s: float) -> Array:
        """The shaped target at physics time ``t_s``, from samples usable by then.

        Calls must come in non-decreasing time (the physics clock), which lets
        old samples go.
        """
        m = math.floor(t_s / self.period_s + _TIME_EPS)
        u = min(max(t_s / self.period_s - m, 0.0), 1.0)
        self._trim(m - 3)
        if self.mode == "hold":
            return self._at(m).copy()
        if self.mode == "linear":
            a, b = self._at(m - 1), self._at(m)
            out: Array = a + u * (b - a)
            return out
        p0, p1, p2, p3 = self._at(m - 3), self._at(m - 2), self._at(m - 1), self._at(m)
        u2 = u * u
        u3 = u2 * u
        w0 = (1 - u) ** 3 / 6
        w1 = (3 * u3 - 6 * u2 + 4) / 6
        w2 = (-3 * u3 + 3 * u2 + 3 * u + 1) / 6
        w3 = u3 / 6
        out = w0 * p0 + w1 * p1 + w2 * p2 + w3 * p3
        return out
