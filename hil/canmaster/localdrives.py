"""The virtual drives in the master's own process (``--drives inprocess``).

Six :class:`firmware_proto.DriveGroup` drives on a bus of their own to the
master's channel, moving the lead-screw model or the twin
(:mod:`hil.canmaster.plants`). On the wall clock they run in their own thread;
in lockstep the master's cycle steps them, in sub-steps no longer than that
thread's tick. Also here: how far the legs run behind a command, which
depends on what the drives move.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from typing import Any

from hil.canmaster.bus import open_bus
from hil.canmaster.plants import make_plant, servo_calibration
from hil.config import Config
from hil.geometry import Platform

DRIVE_TICK_S = 0.001  # the drives' time step (their thread's tick on the wall clock)


def servo_tau_s(plant: Any) -> float:
    """The servo time constant of ``plant`` (the lead-screw model's default if it has none)."""
    tau = getattr(plant, "time_constant_s", None)  # the twin's servo model
    if tau is not None:
        return float(tau)
    spec = getattr(plant, "spec", None)
    if spec is not None:
        return float(spec.time_constant_s)
    from firmware_proto.plant import ActuatorSpec  # lazy: drive-core

    return ActuatorSpec().time_constant_s


def latency_s(config: Config, plant: Any, twin: bool, period_s: float) -> float:
    """How far a reading at tick k runs behind the command of tick k.

    The reading is the TPDO sampled at SYNC k: the drive has just reached the
    setpoint of tick k-1 (one interpolation period), the servo sees it at its next
    50 Hz PWM frame (half a frame on average) and closes on it with its own time
    constant (the lead-screw plant's). The twin's servo takes the demand every
    drive cycle instead, averaged over one frame, with the config's time constant
    (sim.servo), and a drive reads the leg as of the last physics step, on
    average half a step before. ``plant`` None: not built yet (the twin if
    ``twin``, else the lead-screw model).
    """
    demand = twin if plant is None else getattr(plant, "servo_input", "pulse") == "demand"
    if demand:
        lag = (config.actuator.time_constant_s + 0.5 / config.pwm.frequency_hz
               if plant is None else float(getattr(plant, "latency_s", servo_tau_s(plant))))
        return period_s + lag + 0.5 / float(config.sim.physics_hz)
    return period_s + 0.5 / config.pwm.frequency_hz + servo_tau_s(plant)


class LocalDrives:
    """The in-process drives, their plant and their bus; built at the master's connect."""

    def __init__(self, config: Config, platform: Platform, settings: Any, ids: list[int], *,
                 twin: bool, gui: bool = False, snapshot_dir: str | None = None,
                 plant: Any = None, start_stroke_m: Any = None,
                 bus_wrap: Callable[[Any], Any] | None = None) -> None:
        from firmware_proto import DriveGroup  # lazy: drive-core

        self.twin = twin
        if plant is None:
            plant = make_plant(config, platform, twin=twin, start_stroke_m=start_stroke_m,
                               gui=gui, snapshot_dir=snapshot_dir)
        self.plant: Any = plant
        self._bus: Any = open_bus(settings)
        bus = bus_wrap(self._bus) if bus_wrap is not None else self._bus
        self.group: Any = DriveGroup(bus, ids, plant=plant, servo=servo_calibration(config))
        self.time_s = 0.0  # lockstep: the drives' simulated time, which stamps the CAN log

    def step(self, dt_s: float) -> None:
        """Lockstep: advance ``dt_s``. One big step would collapse the drive's interpolation
        and its 50 Hz servo frame into the period and make lockstep look better than real
        time, so in sub-steps no longer than the thread's tick."""
        n = max(1, math.ceil(dt_s / DRIVE_TICK_S - 1e-9))
        for _ in range(n):
            self.group.step(dt_s / n)
        self.time_s += dt_s

    def answer_now(self) -> None:
        """Lockstep: let the drives answer what is on the bus, with no time passing."""
        self.group.step(0.0)

    def start(self, period_s: float) -> None:
        """Wall clock: the drives' own thread, at least two ticks per master period."""
        self.group.start(tick_s=min(DRIVE_TICK_S, period_s / 2))

    def snapshot(self, tag: str) -> None:
        """The twin's PNGs, never halfway through a physics step of the drives' thread."""
        snap = getattr(self.plant, "snapshot", None) if self.twin else None
        if snap is not None:
            with self.group.locked():
                snap(tag)

    def stop(self) -> None:
        with contextlib.suppress(Exception):
            self.group.stop()

    def close(self) -> None:
        self.stop()
        if self._bus is not None:
            with contextlib.suppress(Exception):
                self._bus.shutdown()
            self._bus = None
        close_plant = getattr(self.plant, "close", None)
        if close_plant is not None:
            with contextlib.suppress(Exception):
                close_plant()

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {"drive_send_errors": self.group.send_errors,
                               "drive_tick_late_max_ms": 1000.0 * self.group.late_max_s,
                               "drive_caught_up": self.group.caught_up}
        if self.twin:
            # The sim backend's twin figures under its keys (saturation, gap, forces).
            twin_summary = getattr(self.plant, "summary", None)
            out.update(twin_summary() if callable(twin_summary)
                       else {"max_constraint_gap_m": getattr(self.plant, "max_gap_m", None)})
            out["drive_peak_load_n"] = {str(n): v for n, v in self.group.peak_loads_n().items()}
        return out
