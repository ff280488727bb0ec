"""Whether the hardest stop from a state stays inside the workspace and the leg limit.

The follower (``trajectories.streaming``) accepts a tick's next state only if
the hardest stop from it (``Tracker.brake``) keeps every pose reachable and
every leg within ``planner.max_leg_speed_m_s``, checked at two points per tick
of the stop's duration (at most 64) and its end. This is its per-tick cost, so
it is made cheap without changing a single decision:

* the stop is sampled at the same times as always (``at_time``), one Python
  call per sample gathered into one array;
* one fused pass (``hil.kinematics.leg_frames``: one matrix product for all
  samples) gives what both checks need, legs, cone cosines, the scaled twist
  Jacobian;
* the workspace check is ``hil.workspace.Reachability``: exactly
  ``evaluate(...).ok``, with no SVD per sample (Weyl's bound around a kept
  reference) and ``evaluate`` itself for any margin within
  ``DECISION_GUARD`` of zero;
* leg speeds are l̇ = J·(ṗ, ω) on that Jacobian; a peak within
  ``DECISION_GUARD`` of the limit is measured again with
  ``trajectories.legspeed.leg_speeds``, the follower's reference.

So :meth:`StopCheck.can_stop_inside` answers as the plain check (every sample
through ``evaluate`` and ``leg_speeds``) does, which
tests/lab/test_follower_fast.py holds it to.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from hil.geometry import Platform
from hil.kinematics import LegFrames, leg_frames
from hil.workspace import DECISION_GUARD, Reachability
from trajectories.legspeed import leg_speeds
from trajectories.tracking import Tracker
from trajectories.trajectory import State

Array = npt.NDArray[np.float64]

# A stop is checked at this many points per tick of its duration (and at its end), up to
# BRAKE_MAX_POINTS: a stop at these speeds moves well under a millimetre between points.
BRAKE_POINTS_PER_TICK = 2
BRAKE_MAX_POINTS = 64


def stop_times(duration_s: float, dt: float) -> list[float]:
    """The times a stop of ``duration_s`` is checked at: 0, evenly spaced, its end.

    ``np.linspace(0, duration_s, n)`` to the bit (k·step, the end set exactly), without
    its few microseconds of overhead.
    """
    n = max(int(min(BRAKE_MAX_POINTS, math.ceil(duration_s / dt * BRAKE_POINTS_PER_TICK) + 1)), 2)
    step = duration_s / (n - 1)
    return [k * step for k in range(n - 1)] + [duration_s]


class StopCheck:
    """The hardest stop from a state, checked for the workspace and the legs."""

    def __init__(self, platform: Platform, tracker: Tracker, max_leg_speed_m_s: float) -> None:
        self.platform = platform
        self.tracker = tracker
        self.dt = tracker.dt
        self.max_leg_speed_m_s = max_leg_speed_m_s
        self.reach = Reachability(platform)

    def samples(self, state: State) -> tuple[Array, Array]:
        """Poses and velocities (n, 6) of the hardest stop from ``state`` at :func:`stop_times`."""
        traj = self.tracker.brake(state).traj
        at = traj.at_time
        flat: list[float] = []
        for t in stop_times(traj.duration, self.dt):
            p, v, _ = at(t)
            flat += p
            flat += v
        pv = np.array(flat).reshape(-1, 2, 6)
        return pv[:, 0], pv[:, 1]

    def legs_within(self, poses: Array, velocities: Array, frames: LegFrames | None = None) -> bool:
        """Whether every leg's speed at every sample is within the limit, as
        ``leg_speeds(...).max() <= limit`` decides; ``frames`` if made for ``poses``."""
        f = leg_frames(self.platform, poses) if frames is None else frames
        rates = f.leg_rates(velocities)
        peak = float(np.abs(rates).max())
        limit = self.max_leg_speed_m_s
        if abs(peak - limit) <= DECISION_GUARD:
            peak = float(leg_speeds(self.platform, poses, velocities).max())
        return peak <= limit

    def can_stop_inside(self, state: State, also: Array | None = None) -> bool:
        """Whether the hardest stop from ``state`` keeps every pose on the way reachable
        and every leg within its speed limit (``state`` itself is the stop's first sample).

        With ``also`` (a pose), whether that pose is reachable too, in the same batch:
        the follower's target, whose own check would cost as much as the stop's.
        """
        poses, vels = self.samples(state)
        batch = poses if also is None else np.concatenate([also[None, :], poses])
        frames = leg_frames(self.platform, batch)
        if not self.reach.all_ok(batch, frames):
            return False
        if also is not None:
            frames = LegFrames(frames.rows[1:], frames.rates_to_omega[1:])
        return self.legs_within(poses, vels, frames)
