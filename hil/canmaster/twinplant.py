"""The twin's prismatic joints as the virtual drives' plant (``--backend can --twin``).

firmware_proto's ``Plant`` protocol over a :class:`sim.twin.Twin`: each drive's
servo command moves its simulated leg, and the twin's measured lengths (and
motor forces) are what the drives' position sensors read. Physics time is kept
as an absolute sum of the steps asked for, so rounding to whole physics steps
never drifts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hil.config import Config
from hil.geometry import Platform


@dataclass(frozen=True)
class TwinReading:
    """The twin as it was at the start of the last step (the drives' SYNC sample)."""

    pose: tuple[float, ...]
    forces_n: tuple[float | None, ...]
    constraint_gap_m: float
    time_s: float


class TwinPlant:
    """Six legs of the PyBullet twin, commanded by servo position targets."""

    def __init__(self, config: Config, platform: Platform, physics_hz: float | None = None,
                 servo_time_constant_s: float | None = None) -> None:
        from firmware_proto.plant import ActuatorSpec
        from sim.twin import Twin  # pybullet only when the twin is asked for

        self.twin = Twin(config, platform, physics_hz=physics_hz)
        self.time_constant_s = (ActuatorSpec().time_constant_s if servo_time_constant_s is None
                                else servo_time_constant_s)
        self._t = self.twin.time_s
        self._goal = self.twin.strokes_m()  # where the servo's own loop is heading now
        self._target = self._goal.copy()
        self.twin.set_targets(self._goal)
        self.max_gap_m = 0.0
        self.reading = self._read()

    @property
    def n_axes(self) -> int:
        return 6

    def set_targets(self, positions_m: Sequence[float | None]) -> None:
        if len(positions_m) != 6:
            raise ValueError(f"{len(positions_m)} targets for 6 legs")
        here = self.twin.strokes_m()
        # An unpowered servo: the self-locking screw holds where the leg is.
        for i, p in enumerate(positions_m):
            if p is None:
                self._target[i] = here[i]
                self._goal[i] = here[i]
            else:
                self._target[i] = float(p)

    def step(self, dt_s: float) -> None:
        if dt_s <= 0:
            return
        self.reading = self._read()
        t0, g0, target, tau = self._t, self._goal.copy(), self._target.copy(), self.time_constant_s

        def goal(t: float) -> np.ndarray:
            if tau <= 0:
                return target
            out: np.ndarray = target + (g0 - target) * np.exp(-max(0.0, t - t0) / tau)
            return out

        self._t += dt_s
        self.twin.advance_to(self._t, goal)
        self._goal = goal(self._t)

    def _read(self) -> TwinReading:
        forces = self.twin.forces_n()
        known = self.twin.forces_known()
        gap = self.twin.constraint_gap_m()
        self.max_gap_m = max(self.max_gap_m, gap)
        return TwinReading(
            pose=tuple(float(v) for v in self.twin.platform_pose()),
            forces_n=tuple(float(forces[i]) if known[i] else None for i in range(6)),
            constraint_gap_m=gap,
            time_s=self.twin.time_s,
        )

    def positions_m(self) -> list[float]:
        return [float(v) for v in self.twin.strokes_m()]

    def forces_n(self) -> list[float]:
        return [float(v) for v in self.twin.forces_n()]

    def close(self) -> None:
        self.twin.close()
