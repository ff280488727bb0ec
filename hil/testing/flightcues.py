"""Flights washed out into cues, tick by tick, as ``follow`` makes them: what the
follower's tests and the legs bench follow."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from hil.config import Config
from hil.geometry import Platform
from hil.mavlink.cue import MotionCue
from hil.mavlink.decode import VehicleSample
from hil.mavlink.flights import Flight

Array = npt.NDArray[np.float64]

RATE_HZ = 50.0


def cue_of(config: Config, platform: Platform, flight: Flight, ticks: int) -> list[tuple[Array, ...]]:
    """The washout cue of ``flight`` for ``ticks`` ticks at ``RATE_HZ``, one (pose, vel, acc)
    per tick, as ``follow`` makes it from an IMU-fed feed (6 DOF). Pure."""
    dt = 1.0 / RATE_HZ
    cue = MotionCue(config.cueing, config.mavlink, platform.neutral_pose)
    out: list[tuple[Array, ...]] = []
    for k in range(ticks):
        s = flight.step(dt)
        sample = VehicleSample(k * dt, s.attitude_rad, s.rates_rad_s, s.specific_force_m_s2,
                               "HIGHRES_IMU", s.velocity_ned_m_s)
        o = cue.step(sample, True, dt)
        out.append((o.pose, o.vel, o.acc))
    return out
