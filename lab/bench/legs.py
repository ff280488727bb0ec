"""``stewart-hil bench --only legs``: the follower on flights' washout cues, leg by leg.

Offline and stepped, no sockets and no clock but the timer: each of
feed-sim's ``turbulence`` and ``turns`` profiles is flown for ``FLIGHT_S``,
washed out by the cue as ``follow`` does (6 DOF, the shipped config), and the
same cue is followed three ways:

* ``pose_limits_only``: the leg check given a limit no leg reaches, which is
  the follower before the legs were held;
* ``brake``: the leg check on, braking whenever a state fails it
  (``Follower(govern=False)``);
* ``governed``: the shipped follower.

Per variant: peak leg speed, ticks over the planner's leg speed and over the
actuator's, ticks whose jerk flips sign between values past half its limit
(following and braking by turns), the follower's modes, the largest distance
from the cue's aim and the time per tick. The cue's own peak leg speed and
ticks over the leg limit are the baseline.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import numpy.typing as npt

from hil.config import Config
from hil.geometry import Platform
from hil.mavlink.flights import Flight
from hil.mavlink.profiles import PROFILES
from hil.testing.flightcues import RATE_HZ, cue_of
from trajectories.legspeed import leg_speeds
from trajectories.streaming import Follower

Array = npt.NDArray[np.float64]

FLIGHT_S = 120.0
PROFILE_NAMES = ("turbulence", "turns")
# A leg limit no follower comes near: the leg check is then only the workspace's.
UNBOUNDED_LEG_M_S = 1e3


def _flips(acc: Array, jerk_limit: Array, dt: float) -> int:
    jerk = np.diff(acc, axis=0) / dt
    big = np.abs(jerk) > 0.5 * jerk_limit
    return int(((jerk[1:] * jerk[:-1] < 0) & big[1:] & big[:-1]).any(axis=1).sum())


def follow_cue(config: Config, platform: Platform, cue: list[tuple[Array, ...]],
               follower: Follower) -> dict[str, Any]:
    """``follower`` on ``cue``, its legs counted against ``config``'s limits."""
    dt = 1.0 / RATE_HZ
    poses, vels, accs, tick_s = [], [], [], []
    err = 0.0
    for pose, vel, acc in cue:
        t0 = time.perf_counter()
        p, v, a = follower.update(pose, vel, acc)
        tick_s.append(time.perf_counter() - t0)
        aim = pose + vel * dt + 0.5 * acc * dt * dt
        err = max(err, float(np.abs(p - aim)[:3].max()))
        poses.append(p)
        vels.append(v)
        accs.append(a)
    speeds = leg_speeds(platform, np.array(poses), np.array(vels)).max(axis=1)
    us = np.array(tick_s) * 1e6
    return {
        "peak_leg_speed_m_s": float(speeds.max()),
        "ticks_over_leg_limit": int((speeds > config.planner.max_leg_speed_m_s).sum()),
        "ticks_over_actuator_speed": int((speeds > config.actuator.max_speed_m_s).sum()),
        "jerk_flip_ticks": _flips(np.array(accs), np.asarray(config.planner.max_jerk), dt),
        "modes": dict(follower.mode_counts),
        "max_off_cue_mm": err * 1000.0,
        "us_per_tick": {"p50": float(np.percentile(us, 50)), "p99": float(np.percentile(us, 99))},
    }


def run_bench(config: Config, platform: Platform, *, seconds: float = FLIGHT_S) -> dict[str, Any]:
    unbounded = config.replace("planner", max_leg_speed_m_s=UNBOUNDED_LEG_M_S)
    out: dict[str, Any] = {"flight_s": seconds, "rate_hz": RATE_HZ}
    for name in PROFILE_NAMES:
        cue = cue_of(config, platform, Flight(PROFILES[name], seed=1), round(seconds * RATE_HZ))
        speeds = leg_speeds(platform, np.array([c[0] for c in cue]),
                            np.array([c[1] for c in cue])).max(axis=1)
        out[name] = {
            "ticks": len(cue),
            "cue_peak_leg_speed_m_s": float(speeds.max()),
            "cue_ticks_over_leg_limit": int((speeds > config.planner.max_leg_speed_m_s).sum()),
            "pose_limits_only": follow_cue(config, platform, cue, Follower(
                unbounded, platform, RATE_HZ, platform.neutral_pose)),
            "brake": follow_cue(config, platform, cue, Follower(
                config, platform, RATE_HZ, platform.neutral_pose, govern=False)),
            "governed": follow_cue(config, platform, cue, Follower(
                config, platform, RATE_HZ, platform.neutral_pose)),
        }
    return out
