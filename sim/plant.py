"""The twin as the virtual drives' plant (``firmware_proto.plant.Plant``).

For ``--backend can --twin``: each drive's servo command moves its leg of the
twin, and the twin's measured strokes and loads go back to the drives. A target
of ``None`` is an unpowered servo: the self-locking screw holds that leg where
it is, whatever the load.

The servo between pulse and leg is modelled as a critically damped second-order
response with ω = 2/τ: a ramp lags it by τ, as behind a first-order servo, but
its velocity never jumps. The drives update the pulse once per 50 Hz PWM frame;
a first-order servo turns each step into a velocity jump, and six of those into
a stiff closed chain read as force spikes of hundreds of newtons.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sim.twin import Twin

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class TwinReading:
    """The twin as it was at the start of the last step (what the drives sample at SYNC)."""

    pose: tuple[float, ...]
    forces_n: tuple[float | None, ...]
    constraint_gap_m: float
    time_s: float


class TwinPlant:
    """Six axes, one per leg, in leg order; satisfies the ``Plant`` protocol structurally."""

    def __init__(self, twin: Twin, servo_time_constant_s: float = 0.0) -> None:
        if not (math.isfinite(servo_time_constant_s) and servo_time_constant_s >= 0):
            raise ValueError(f"servo time constant {servo_time_constant_s!r} s must be >= 0")
        self.twin = twin
        self.time_constant_s = servo_time_constant_s
        self._t = twin.time_s
        self._x = twin.strokes_m().copy()  # the servo's own position and velocity
        self._v = np.zeros(6)
        self._target = self._x.copy()
        self._locked = np.zeros(6, dtype=bool)
        twin.set_targets(self._x)
        self.max_gap_m = 0.0
        self.peak_force_n = 0.0  # largest |motor force| of any leg where it is known
        self.saturated_steps = 0  # steps with a driven leg at its force limit
        self.reading = self._read()

    @property
    def n_axes(self) -> int:
        return 6

    def set_targets(self, positions_m: Sequence[float | None]) -> None:
        if len(positions_m) != 6:
            raise ValueError(f"the twin has 6 axes, got {len(positions_m)} targets")
        here = self.twin.strokes_m()
        self._locked = np.array([p is None for p in positions_m])
        for i, p in enumerate(positions_m):
            if p is None:
                self._target[i] = self._x[i] = here[i]
                self._v[i] = 0.0
            else:
                self._target[i] = float(p)
        self.twin.set_targets(self._x, locked=self._locked)

    def _response(self, s: float) -> tuple[Array, Array]:
        """Servo position and velocity ``s`` seconds into the present step (target held)."""
        if self.time_constant_s == 0:
            return self._target.copy(), np.zeros(6)
        w = 2.0 / self.time_constant_s
        a = self._x - self._target
        b = self._v + w * a
        decay = math.exp(-w * s)
        return self._target + (a + b * s) * decay, (b - w * (a + b * s)) * decay

    def step(self, dt_s: float) -> None:
        if dt_s <= 0:
            return
        self.reading = self._read()
        t0 = self._t
        self._t += dt_s
        self.twin.advance_to(self._t, lambda t: self._response(max(0.0, t - t0))[0])
        self._x, self._v = self._response(dt_s)

    def _read(self) -> TwinReading:
        forces = self.twin.forces_n()
        known = self.twin.forces_known()
        gap = self.twin.constraint_gap_m()
        self.max_gap_m = max(self.max_gap_m, gap)
        loads = [abs(float(forces[i])) for i in range(6) if known[i]]
        self.peak_force_n = max([self.peak_force_n, *loads])
        self.saturated_steps += bool(self.twin.saturated().any())
        return TwinReading(
            pose=tuple(float(v) for v in self.twin.platform_pose()),
            forces_n=tuple(float(forces[i]) if known[i] else None for i in range(6)),
            constraint_gap_m=gap,
            time_s=self.twin.time_s,
        )

    def positions_m(self) -> list[float]:
        return [float(v) for v in self.twin.strokes_m()]

    def forces_n(self) -> list[float]:
        """Motor force per leg (+ = pushing, i.e. carrying a compressive load)."""
        return [float(v) for v in self.twin.forces_n()]

    def close(self) -> None:
        self.twin.close()
