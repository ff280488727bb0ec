"""``stewart-hil bench --only attitude``: ``follow --cueing attitude`` from sample to setpoint.

Offline and stepped: feed-sim's ``circuit`` (take-off, rotation, climb, the first
25° turn), ``turbulence`` (inside the workspace) and ``turns`` (banks past it) are
flown for ``FLIGHT_S``; each tick one sample arrives, as from a vehicle at the tick
rate, and goes through what ``follow`` runs for it:
the ``attitude`` profile's cue (:class:`MotionCue`), then :class:`LiveMotion`'s
follower (jerk-limited, inside the workspace). Per flight:

* ``lag_ms``: the delay that best aligns the commanded roll and pitch with the
  vehicle's (searched in 1 ms steps): the motion's latency from sample to setpoint,
  the sample's wait for its tick not included (up to one period from a real vehicle,
  measured on real sockets by ``bench --only mavlink``);
* ``max_err_deg`` / ``rms_err_deg`` at that lag, over the ticks not clipped, and
  ``max_err_deg_no_lag``;
* the clipped ticks and the largest clip (what the workspace could not reproduce);
* ``us_per_tick``: the cue and the follower's time per tick (p50, p99).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import numpy.typing as npt

from hil.config import Config
from hil.geometry import Platform
from hil.mavlink.cue import MotionCue
from hil.mavlink.decode import VehicleSample
from hil.mavlink.flights import Flight
from hil.mavlink.live import LiveMotion
from hil.mavlink.profiles import PROFILES

Array = npt.NDArray[np.float64]

RATE_HZ = 50.0
FLIGHT_S = 60.0
PROFILE_NAMES = ("circuit", "turbulence", "turns")
MAX_LAG_S = 0.2
SETTLE_S = 3.0  # past the ramp-in and the cue's fade-in


class _OneSamplePerTick:
    """The feed ``LiveMotion`` polls: the flight's state at each poll, as one new sample."""

    def __init__(self, flight: Flight, dt_s: float) -> None:
        self.flight, self.dt_s, self.t_s = flight, dt_s, 0.0
        self.attitudes: list[tuple[float, float, float]] = []

    @property
    def ok(self) -> bool:
        return True

    def poll(self) -> VehicleSample | None:
        s = self.flight.advance(self.t_s)
        self.attitudes.append(s.attitude_rad)
        sample = VehicleSample(self.t_s, s.attitude_rad, s.rates_rad_s, s.specific_force_m_s2,
                               "HIGHRES_IMU", s.velocity_ned_m_s)
        self.t_s += self.dt_s
        return sample


def _align(t: Array, got: Array, want: Array) -> tuple[float, float, float, float]:
    """(lag s, max error, rms error, max error at no lag) of ``got`` behind ``want`` (radians)."""

    def err(lag: float) -> Array:
        shifted = np.column_stack([np.interp(t - lag, t, want[:, i]) for i in range(want.shape[1])])
        ok = t - lag >= t[0]
        out: Array = np.abs(got - shifted)[ok].max(axis=1)
        return out

    best = min(np.arange(0.0, MAX_LAG_S + 1e-9, 0.001), key=lambda lag: float(err(lag).max()))
    e = err(float(best))
    return float(best), float(e.max()), float(np.sqrt(np.mean(e**2))), float(err(0.0).max())


def fly(config: Config, platform: Platform, profile: str, seconds: float) -> dict[str, Any]:
    dt = 1.0 / RATE_HZ
    feed = _OneSamplePerTick(Flight(PROFILES[profile], seed=1), dt)
    cue = MotionCue(config.cueing, config.mavlink, platform.neutral_pose, dof=3,
                    profile="attitude", platform=platform)
    start = np.asarray(platform.neutral_pose, dtype=np.float64)
    motion = LiveMotion(feed, cue, config, platform, start, rate_hz=RATE_HZ)
    ticks = round(seconds * RATE_HZ)
    cmd: list[Array] = []
    tick_s: list[float] = []
    for k in range(ticks):
        t0 = time.perf_counter()
        pose = motion.sample(k * dt)[0]
        tick_s.append(time.perf_counter() - t0)
        cmd.append(np.array(pose, dtype=np.float64))
    summary = cue.summary()
    # The vehicle's roll and pitch in the platform's frame (FLU: pitch reversed), from the
    # first sample after settling, where no tick clipped them.
    vehicle = np.array(feed.attitudes)
    want = np.column_stack([vehicle[:, 0], -vehicle[:, 1]])
    got = np.array(cmd)[:, 3:5]
    t = np.arange(ticks) * dt
    limit = math.radians(float(summary.get("attitude_limits_deg", {}).get("tilt", 90.0)))
    keep = (t >= SETTLE_S) & (np.abs(want).max(axis=1) < 0.9 * limit)
    lag, max_err, rms_err, no_lag = _align(t[keep], got[keep], want[keep])
    us = np.array(tick_s) * 1e6
    return {
        "ticks": ticks,
        "vehicle_max_tilt_deg": math.degrees(float(np.abs(want).max())),
        "lag_ms": lag * 1000.0,
        "max_err_deg": math.degrees(max_err),
        "rms_err_deg": math.degrees(rms_err),
        "max_err_deg_no_lag": math.degrees(no_lag),
        "ticks_compared": int(keep.sum()),
        "clipped_ticks": summary.get("attitude_clipped_ticks"),
        "max_clip_deg": summary.get("attitude_max_clip_deg"),
        "us_per_tick": {"p50": float(np.percentile(us, 50)), "p99": float(np.percentile(us, 99))},
    }


def run_bench(config: Config, platform: Platform, *, seconds: float = FLIGHT_S) -> dict[str, Any]:
    out: dict[str, Any] = {"flight_s": seconds, "rate_hz": RATE_HZ}
    for name in PROFILE_NAMES:
        out[name] = fly(config, platform, name, seconds)
    return out
