"""A virtual drive: the C core, its servo, and one axis of a plant."""

from __future__ import annotations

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

    def position_m(self, pulse_ns: int) -> float | None:
        if pulse_ns <= 0:
            return None
        span = (self.pulse_extended_us - self.pulse_retracted_us) * 1000.0
        return (pulse_ns - self.pulse_retracted_us * 1000.0) / span * self.stroke_m


class VirtualDrive:
    """One servo driver on the bus: frames in, frames out; the owner steps the plant."""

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

    def servo_target_m(self) -> float | None:
        """Where the PWM pulse currently tells the servo to go."""
        return self.servo.position_m(self.core.pulse_ns)

    @property
    def state(self) -> State402:
        return self.core.state

    @property
    def position_m(self) -> float:
        return self.plant.positions_m()[self.axis]
