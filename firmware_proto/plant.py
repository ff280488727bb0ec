"""The plant seam: what the virtual drives' servos move.

A plant covers every axis at once, so the PyBullet twin stands in for all six
legs with one object (``sim.plant.TwinPlant``, ``--twin``). Positions are
metres of stroke from fully retracted; a target of ``None`` means the servo gets
no pulses (unpowered), and the self-locking lead screw holds wherever it is.

What the drives hand to ``set_targets`` is the plant's choice, an optional
class attribute ``servo_input`` (read by :class:`firmware_proto.group.DriveGroup`):

* ``"pulse"`` (default): where the present 50 Hz PWM frame's pulse tells the
  servo to go; it changes once per frame, a staircase.
* ``"demand"``: where the drive's interpolated position demand (0x6062) would
  put the pulse now, every drive cycle: the same mapping, without the frame's
  staircase (the twin takes this: docs/twin.md).

Loads go the other way: every drive cycle each drive reads its axis of
``forces_n()`` (:attr:`firmware_proto.virtual_drive.VirtualDrive.load_n`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable


@runtime_checkable
class Plant(Protocol):
    """Six (or n) actuators driven by servo position commands."""

    @property
    def n_axes(self) -> int: ...

    def set_targets(self, positions_m: Sequence[float | None]) -> None:
        """Servo commands per axis, metres; None = not driven."""

    def step(self, dt_s: float) -> None:
        """Advance the physics by dt_s seconds."""

    def positions_m(self) -> list[float]:
        """Measured stroke per axis, metres (what the position sensors read)."""

    def forces_n(self) -> list[float]:
        """Axial force each actuator carries, newtons (+ = compressive load)."""


@dataclass(frozen=True)
class ActuatorSpec:
    """The paper's leg: 5 mm lead screw turned by a PWM servo."""

    stroke_m: float = 0.190
    lead_m: float = 0.005
    max_speed_m_s: float = 0.100  # 20 rev/s of the servo on the 5 mm screw
    max_force_n: float = 250.0
    time_constant_s: float = 0.020  # the servo's own position loop

    @property
    def max_screw_rev_s(self) -> float:
        return self.max_speed_m_s / self.lead_m


class LeadScrewPlant:
    """First-order, speed-limited lead-screw actuators with hard end stops.

    The servo closes its own position loop (time constant ``time_constant_s``);
    its speed falls linearly with the load opposing the motion and reaches zero
    at ``max_force_n`` (stall). The screw is self-locking: loads never back-drive
    it, so an unpowered or stalled leg stays put.
    """

    servo_input = "pulse"

    def __init__(self, n_axes: int = 6, spec: ActuatorSpec | None = None,
                 initial_m: Sequence[float] | None = None) -> None:
        if n_axes < 1:
            raise ValueError("a plant needs at least one axis")
        self.spec = spec or ActuatorSpec()
        self._n = n_axes
        start = list(initial_m) if initial_m is not None else [0.0] * n_axes
        if len(start) != n_axes:
            raise ValueError(f"{len(start)} initial positions for {n_axes} axes")
        self._pos = [self._clamp(p) for p in start]
        self._targets: list[float | None] = [None] * n_axes
        self._loads = [0.0] * n_axes

    @property
    def n_axes(self) -> int:
        return self._n

    def _clamp(self, p: float) -> float:
        return min(max(p, 0.0), self.spec.stroke_m)

    def set_targets(self, positions_m: Sequence[float | None]) -> None:
        if len(positions_m) != self._n:
            raise ValueError(f"{len(positions_m)} targets for {self._n} axes")
        self._targets = list(positions_m)

    def set_loads_n(self, loads_n: Sequence[float]) -> None:
        """External axial loads (+ = pushes the leg shorter), e.g. the platform weight."""
        if len(loads_n) != self._n:
            raise ValueError(f"{len(loads_n)} loads for {self._n} axes")
        self._loads = [float(f) for f in loads_n]

    def step(self, dt_s: float) -> None:
        if dt_s <= 0.0:
            return
        s = self.spec
        for i, target in enumerate(self._targets):
            if target is None:
                continue
            goal = self._clamp(target)
            pos = self._pos[i]
            # Exact first-order response over dt (stable for any step size).
            want = goal + (pos - goal) * math.exp(-dt_s / s.time_constant_s)
            delta = want - pos
            opposing = self._loads[i] if delta > 0 else -self._loads[i]
            derate = 1.0 - max(opposing, 0.0) / s.max_force_n
            vmax = s.max_speed_m_s * max(derate, 0.0)
            delta = max(-vmax * dt_s, min(vmax * dt_s, delta))
            self._pos[i] = self._clamp(pos + delta)

    def positions_m(self) -> list[float]:
        return list(self._pos)

    def forces_n(self) -> list[float]:
        lim = self.spec.max_force_n
        return [max(-lim, min(lim, f)) if t is not None else f
                for f, t in zip(self._loads, self._targets, strict=True)]
