"""What the virtual drives move, built from the config: the lead-screw model or the twin.

One builder for both places the drives run: inside the master's process (the ``can``
backend's ``--drives inprocess``) and in a process of their own (``stewart-hil servos``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from hil.config import Config
from hil.errors import BackendError
from hil.geometry import Platform


def servo_calibration(config: Config) -> Any:
    """How the servos read the drives' pulses: the config's pulse range over the stroke."""
    from firmware_proto import ServoCalibration  # lazy: drive-core, only where drives run here

    return ServoCalibration(config.pwm.min_pulse_us, config.pwm.max_pulse_us, config.actuator.stroke_m)


def make_plant(config: Config, platform: Platform, *, twin: bool,
               start_stroke_m: Sequence[float] | None = None, n_axes: int = 6,
               gui: bool = False, snapshot_dir: str | None = None) -> Any:
    """The plant of the drives (the twin: six legs); it imports pybullet only when asked.

    The twin's servo averages its command over one PWM frame and has the config's
    ``[actuator] time_constant_s`` (:mod:`sim.servo`); ``gui`` opens
    PyBullet's window (refused without a display, as on ``--backend sim``) and
    ``snapshot_dir`` is where :meth:`sim.plant.TwinPlant.snapshot` writes its PNGs.
    """
    from firmware_proto import LeadScrewPlant  # lazy: drive-core
    from firmware_proto.plant import ActuatorSpec  # lazy: drive-core

    act = config.actuator
    if twin:
        from sim.plant import TwinPlant  # lazy: pybullet, only for the twin
        from sim.twin import Twin  # lazy: pybullet

        try:
            return TwinPlant(Twin(config, platform, gui=gui), servo_time_constant_s=act.time_constant_s,
                             command_average_s=1.0 / config.pwm.frequency_hz, snapshot_dir=snapshot_dir)
        except BackendError:
            raise
        except Exception as exc:  # pybullet raises plain errors for a failed load
            raise BackendError(f"can: cannot build the twin: {exc}") from exc
    spec = ActuatorSpec(stroke_m=act.stroke_m, lead_m=act.lead_m, max_speed_m_s=act.max_speed_m_s,
                        max_force_n=act.max_force_n)
    start = list(start_stroke_m) if start_stroke_m is not None else None
    return LeadScrewPlant(n_axes, spec, initial_m=start)
