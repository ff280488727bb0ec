"""The twin as the virtual drives' plant (``firmware_proto.plant.Plant``).

For ``--backend can --twin``: each drive's servo command moves its leg of the
twin, and the twin's measured strokes and loads go back to the drives. A target
of ``None`` is an unpowered servo: the self-locking screw holds that leg where
it is, whatever the load.

What the servo follows (``servo_input = "demand"``): the drive's interpolated
position demand (0x6062, linear between SYNCs), read every drive cycle through
the drive's own pulse mapping, not the 50 Hz pulse frame. The pulse is a
staircase that steps once per frame (up to 1.8 mm on the demo sequence); into
a stiff closed chain each step is a force spike, and the demo sequence peaked
at the 250 N limit where the rigid-body model needs 127 N (docs/twin.md).
The servo (:class:`sim.servo.Servo`) averages that command over one PWM frame
and follows the average with a critically damped second-order loop of time
constant τ (``[actuator] time_constant_s``); it is integrated in closed form
over each drive cycle and sampled at every physics step, so the legs move on a
curve with continuous acceleration.

Loads, the lead screw's side: a driven leg whose motor pushes against its load
at the force limit stalls. The self-locking screw then holds it where it is
(the twin's motor gets the loop's constraint force as its limit, so it is not
back-driven), and the servo's own state follows the leg instead of running
ahead; it moves again once the load it has to push against is below the limit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from sim.servo import Servo
from sim.twin import SATURATION_FRACTION, Twin

Array = npt.NDArray[np.float64]

# A leg slower than this the way its servo wants it to go is not getting there.
_STILL_M_S = 1e-6


@dataclass(frozen=True)
class TwinReading:
    """The twin after its latest physics step (what the drives sample at SYNC)."""

    pose: tuple[float, ...]
    forces_n: tuple[float | None, ...]  # leg loads; None within the unknown band of a stop
    constraint_gap_m: float
    time_s: float


class TwinPlant:
    """Six axes, one per leg, in leg order; satisfies the ``Plant`` protocol structurally."""

    # Read by firmware_proto.group.DriveGroup: what the drives hand to set_targets.
    servo_input = "demand"

    def __init__(self, twin: Twin, servo_time_constant_s: float = 0.0,
                 snapshot_dir: str | Path | None = None, command_average_s: float = 0.0) -> None:
        self.twin = twin
        self.servo = Servo(twin.strokes_m(), servo_time_constant_s, command_average_s, twin.time_s)
        self.time_constant_s = servo_time_constant_s
        self.snapshot_dir = Path(snapshot_dir) if snapshot_dir is not None else None
        self.snapshots: list[str] = []
        self._t = twin.time_s
        here = twin.strokes_m()
        self._u_next = here.copy()  # the servo's command at the end of the next step
        self._unpowered = np.zeros(6, dtype=bool)
        self._stalled = np.zeros(6, dtype=bool)
        self._held = np.zeros(6, dtype=bool)
        self._stall_checked = -1
        twin.set_targets(here)
        self.max_gap_m = 0.0
        self.peak_force_n = 0.0  # largest |leg load| where it is known
        self.stall_steps = np.zeros(6, dtype=np.int64)  # physics steps each leg spent stalled
        self.saturated_steps = 0  # drive cycles with a driven leg at its force limit or stalled
        self._seen_steps = -1
        self.reading = self._refresh()

    @property
    def n_axes(self) -> int:
        return 6

    @property
    def latency_s(self) -> float:
        """How far the legs run behind a ramp in the drives' demand."""
        return self.servo.latency_s

    def set_targets(self, positions_m: Sequence[float | None]) -> None:
        """The servo input at the end of the next step; None = that servo is unpowered."""
        if len(positions_m) != 6:
            raise ValueError(f"the twin has 6 axes, got {len(positions_m)} targets")
        off = np.array([p is None for p in positions_m])
        self._u_next = np.array([0.0 if p is None else p for p in positions_m], dtype=np.float64)
        # Switched off or on: the servo starts afresh from where the leg is.
        changed = off != self._unpowered
        self._unpowered = off
        if changed.any():
            self.servo.reset(changed, self.twin.strokes_m())

    def _stall(self) -> None:
        """Legs pushing against a load at the force limit and not getting anywhere stall;
        the screw holds them. (At the limit while accelerating the wanted way is not a
        stall: the leg moves.)"""
        if self.twin.steps == self._stall_checked:
            return  # nothing has moved since the last look
        self._stall_checked = self.twin.steps
        twin = self.twin
        q = twin.strokes_m()
        limit = SATURATION_FRACTION * twin.max_force_n
        # The direction each servo wants to go, and the load it has to push against there.
        way = np.sign(self._u_next - q)
        stuck = way * twin.velocities_m_s() <= _STILL_M_S
        stalled = ~self._unpowered & (way * twin.forces_n() >= limit) & stuck
        new = stalled & ~self._stalled
        self._stalled = stalled
        if new.any():
            self.servo.reset(new, q)

    def step(self, dt_s: float) -> None:
        if dt_s <= 0:
            return
        self.reading = self._refresh()
        self._stall()
        held = self._unpowered | self._stalled
        servo = self.servo
        if not np.array_equal(held, self._held):  # the motors' limits change with it
            self.twin.set_targets(servo.x, locked=held)
            self._held = held
        t0 = self._t
        self._t += dt_s
        # Held legs' commands are where they are held, so the servo keeps them there.
        plan = servo.plan(np.where(held, servo.x, self._u_next), dt_s)
        before = self.twin.steps
        sat_before = int(self.twin.saturation_steps.sum())
        self.twin.advance_to(self._t, lambda t: servo.position_at(plan, min(max(t - t0, 0.0), dt_s)))
        if self._stalled.any():
            self.stall_steps += self._stalled * (self.twin.steps - before)
            self.saturated_steps += 1
        elif int(self.twin.saturation_steps.sum()) != sat_before:
            self.saturated_steps += 1
        servo.finish(plan)

    def _refresh(self) -> TwinReading:
        """The reading and the running figures, recomputed only after a physics step."""
        if self.twin.steps == self._seen_steps:
            return self.reading
        self._seen_steps = self.twin.steps
        forces = self.twin.forces_n()
        known = self.twin.forces_known()
        gap = self.twin.constraint_gap_m()
        self.max_gap_m = max(self.max_gap_m, gap)
        loads = [abs(float(forces[i])) for i in range(6) if known[i]]
        self.peak_force_n = max([self.peak_force_n, *loads])
        return TwinReading(
            pose=tuple(float(v) for v in self.twin.platform_pose()),
            forces_n=tuple(float(forces[i]) if known[i] else None for i in range(6)),
            constraint_gap_m=gap,
            time_s=self.twin.time_s,
        )

    def positions_m(self) -> list[float]:
        return [float(v) for v in self.twin.strokes_m()]

    def forces_n(self) -> list[float]:
        """The load each drive reads from its motor (+ = pushing, carrying a compressive load).

        NaN within the unknown band of an end stop (1 mm), as in ``reading.forces_n``:
        there the motor and the stop share the load arbitrarily, and a drive's
        current would say nothing about the leg.
        """
        known = self.twin.forces_known()
        return [float(v) if known[i] else math.nan for i, v in enumerate(self.twin.forces_n())]

    def snapshot(self, tag: str) -> str | None:
        """``twin_<tag>.png`` in the snapshot folder, if one was given; its path."""
        if self.snapshot_dir is None:
            return None
        path = self.twin.snapshot_in(self.snapshot_dir, tag, "can")
        self.snapshots.append(path)
        return path

    def summary(self) -> dict[str, Any]:
        """The twin's figures under the sim backend's summary keys (+ the stall)."""
        twin = self.twin
        sat = twin.saturation_steps
        return {
            **twin.figures(),
            "servo_input": self.servo_input,
            "servo_time_constant_s": self.time_constant_s,
            "servo_command_average_s": self.servo.average_s,
            "max_constraint_gap_m": self.max_gap_m,
            "stall_steps": [int(v) for v in self.stall_steps],
            "saturated": bool((sat > 0).any() or (self.stall_steps > 0).any()),
            "peak_force_n": self.peak_force_n,
            "force_limit_n": twin.max_force_n,
            "snapshots": list(self.snapshots),
        }

    def close(self) -> None:
        self.twin.close()
