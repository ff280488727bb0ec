"""The servo between a drive's position demand and its leg of the twin (pure: no pybullet).

Two stages, both per axis:

1. A moving average of the command over ``average_s`` (one PWM frame, 20 ms):
   the command smoothing filter servo drives have. The drive's demand is linear
   between SYNCs, so its velocity steps at every SYNC and its acceleration is a
   train of impulses; averaged over one SYNC period it becomes a C1 curve whose
   acceleration is constant within each period (the second difference of the
   setpoints). Latency ``average_s / 2``.
2. A critically damped second-order position loop, ω = 2/τ: a ramp lags it by
   τ, the velocity never jumps and the acceleration is continuous.

The command is sampled once per drive cycle and taken as linear in between (a
first-order hold): that reproduces the drive's own linear interpolation
exactly. Both stages are integrated in closed form over each cycle, so the
result does not depend on how the physics steps divide it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
Mask = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class ServoStep:
    """One planned cycle: the averaged command ``u0 + rate·s`` and the loop's response to
    it, ``c + rate·s + (a + b·s)·e^(−ωs)`` (ω = 0: the loop is the command itself)."""

    dt_s: float
    u0: Array
    rate: Array
    c: Array
    a: Array
    b: Array
    w: float


class Servo:
    """Vectorised over axes; time is the caller's (seconds, non-decreasing)."""

    def __init__(self, start_m: Array, time_constant_s: float, average_s: float,
                 t_s: float = 0.0) -> None:
        if not (math.isfinite(time_constant_s) and time_constant_s >= 0):
            raise ValueError(f"servo time constant {time_constant_s!r} s must be >= 0")
        if not (math.isfinite(average_s) and average_s >= 0):
            raise ValueError(f"servo command average {average_s!r} s must be >= 0")
        self.time_constant_s = time_constant_s
        self.average_s = average_s
        self._w = 2.0 / time_constant_s if time_constant_s > 0 else 0.0
        x = np.array(start_m, dtype=np.float64)
        self.x = x.copy()  # the loop's position and velocity
        self.v = np.zeros_like(x)
        self.t_s = t_s
        # The averaging window's history, oldest first: sample times, commands and the
        # command's running integral (only differences of it are used).
        self._times: deque[float] = deque([t_s])
        self._cmds: deque[Array] = deque([x.copy()])
        self._area: deque[Array] = deque([np.zeros_like(x)])
        self._avg = x.copy()  # the averaged command now

    @property
    def latency_s(self) -> float:
        """How far behind a ramp command the loop's position runs."""
        return self.average_s / 2 + self.time_constant_s

    def reset(self, mask: Mask, where_m: Array) -> None:
        """Axes in ``mask`` are at rest at ``where_m``, their history cleared (unpowered,
        stalled): the filter starts afresh from where the leg is."""
        self.x = np.where(mask, where_m, self.x)
        self.v = np.where(mask, 0.0, self.v)
        self._avg = np.where(mask, where_m, self._avg)
        t0 = self._times[0]
        self._cmds = deque(np.where(mask, where_m, u) for u in self._cmds)
        self._area = deque(np.where(mask, (t - t0) * where_m, a)
                           for t, a in zip(self._times, self._area, strict=True))

    def _average_at(self, t_s: float) -> Array:
        """Mean of the first-order-hold command over [t_s − average_s, t_s]; the history
        starts no later than the segment holding t_s − average_s."""
        if self.average_s == 0 or len(self._times) == 1:
            return self._cmds[-1]
        t0, u0 = self._times[0], self._cmds[0]
        into = t_s - self.average_s - t0  # < 0: before the history, the oldest command held
        if into > 0:
            slope = (self._cmds[1] - u0) / (self._times[1] - t0)
            at_start = self._area[0] + into * (u0 + 0.5 * into * slope)
        else:
            at_start = self._area[0] + into * u0
        out: Array = (self._area[-1] - at_start) / self.average_s
        return out

    def plan(self, command_m: Array, dt_s: float) -> ServoStep:
        """Take the command at the end of the next ``dt_s``; the step to sample and finish."""
        end = self.t_s + dt_s
        cmd = np.array(command_m, dtype=np.float64)
        self._area.append(self._area[-1] + 0.5 * (self._cmds[-1] + cmd) * dt_s)
        self._cmds.append(cmd)
        self._times.append(end)
        # Keep from the segment holding the window's start on; older samples go.
        while len(self._times) > 2 and self._times[1] <= end - self.average_s:
            self._times.popleft()
            self._cmds.popleft()
            self._area.popleft()
        u0 = self._avg
        rate = (self._average_at(end) - u0) / dt_s
        w = self._w
        if w == 0:
            return ServoStep(dt_s, u0, rate, u0, np.zeros_like(u0), np.zeros_like(u0), 0.0)
        # The ramp's steady response lags it by 2/ω = τ; the rest decays as (a + b·s)·e^(−ωs).
        c = u0 - 2.0 * rate / w
        a = self.x - c
        return ServoStep(dt_s, u0, rate, c, a, self.v - rate + w * a, w)

    @staticmethod
    def position_at(step: ServoStep, s: float) -> Array:
        """Where the loop is ``s`` seconds into the planned step."""
        out: Array = step.c + step.rate * s
        if step.w:
            out += (step.a + step.b * s) * math.exp(-step.w * s)
        return out

    def finish(self, step: ServoStep) -> None:
        """Move the state to the end of the planned step."""
        s = step.dt_s
        self.x = self.position_at(step, s)
        if step.w:
            self.v = step.rate + (step.b - step.w * (step.a + step.b * s)) * math.exp(-step.w * s)
        else:
            self.v = step.rate.copy()
        self._avg = step.u0 + step.rate * s
        self.t_s += s
