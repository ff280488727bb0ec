"""A virtual drive: the C core, its servo, and one axis of a plant."""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_proto.binding import COUNTS_PER_M, DriveCore, State402
from firmware_proto.frames import Frame
from firmware_proto.plant import Plant


@dataclass(frozen=True)
class ServoCalibration:
    """How the servo reads the pulse: its own setting, not the drive's."""

    pulse_retracted_us: float = 1000.0
    pulse_extended_us: float = 2000.0
    stroke_m: float = 0.190

    def position_m(self, pulse_ns: float) -> float | None:
        if pulse_ns <= 0:
            return None
        span = (self.pulse_extended_us - self.pulse_retracted_us) * 1000.0
        return (pulse_ns - self.pulse_retracted_us * 1000.0) / span * self.stroke_m


class VirtualDrive:
    """One servo driver on the bus: frames in, frames out; the owner steps the plant.

    Each drive cycle the owner hands it its axis's load (:meth:`sense_load`): the
    force its motor applies, as a drive reads it from its motor current. The C
    core has no object for it, so it stays on this side: ``load_n``,
    ``peak_load_n`` and :meth:`report`.
    """

    def __init__(self, node_id: int, plant: Plant, axis: int = 0,
                 servo: ServoCalibration | None = None, serial: int | None = None) -> None:
        if not 0 <= axis < plant.n_axes:
            raise ValueError(f"axis {axis} outside a {plant.n_axes}-axis plant")
        self.core = DriveCore(node_id, serial if serial is not None else 0x53480000 + node_id)
        self.node_id = node_id
        self.plant = plant
        self.axis = axis
        self.servo = servo or ServoCalibration()
        self._carry_us = 0.0
        self.load_n = 0.0
        self.peak_load_n = 0.0
        self._sense()

    def _sense(self) -> None:
        pos = self.plant.positions_m()[self.axis]
        self.core.set_position_counts(round(pos * COUNTS_PER_M))

    def receive(self, frame: Frame) -> list[Frame]:
        self._sense()
        self.core.rx(frame)
        return self.core.pop_tx()

    def advance(self, dt_s: float) -> list[Frame]:
        """Run the core for dt_s (sub-microsecond remainders carry over)."""
        self._carry_us += dt_s * 1e6
        us = int(self._carry_us)
        self._carry_us -= us
        self._sense()
        if us > 0:
            self.core.process(us)
        return self.core.pop_tx()

    def sense_load(self, load_n: float) -> None:
        """The axial force on this drive's actuator now (N, + = compressive; NaN: unknown)."""
        self.load_n = float(load_n)
        if math.isfinite(self.load_n):
            self.peak_load_n = max(self.peak_load_n, abs(self.load_n))

    def servo_target_m(self) -> float | None:
        """Where the PWM pulse currently tells the servo to go."""
        return self.servo.position_m(self.core.pulse_ns)

    def demand_target_m(self) -> float | None:
        """Where the pulse would tell the servo to go if it were made from the position
        demand (0x6062) now rather than at the last 50 Hz frame; None while unpowered.

        The drive's own mapping (0x2000, 0x2001, 0x2003, as servo.c), read through the
        servo's calibration, so a mismatch between the two shows as it would on the pulse.
        """
        if self.core.pulse_ns <= 0:
            return None
        c = self.core
        lo_us, hi_us, stroke = c.read(0x2000), c.read(0x2001), c.read(0x2003)
        pos = min(max(c.demand_counts, 0), stroke)
        return self.servo.position_m(1000.0 * (lo_us + (hi_us - lo_us) * pos / stroke))

    def report(self) -> dict[str, object]:
        """The drive as it is now: 402 state, error code, pulse and load."""
        return {"node": self.node_id, "state": self.state.name,
                "error_code": f"0x{self.core.read(0x603F):04X}", "pulse_ns": self.core.pulse_ns,
                "load_n": self.load_n if math.isfinite(self.load_n) else None,
                "peak_load_n": self.peak_load_n}

    @property
    def state(self) -> State402:
        return self.core.state

    @property
    def position_m(self) -> float:
        return self.plant.positions_m()[self.axis]
