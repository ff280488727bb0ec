"""The paper's method, for comparison: leg lengths stepped linearly at 50 Hz.

Each segment's end pose goes through IK once; the commanded leg lengths then
move in equal steps per tick from one segment's end to the next, so the leg
speed is constant within a segment and jumps at every join.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from hil.geometry import Platform
from hil.kinematics import inverse_kinematics
from trajectories.planner import SegmentSpec

Array = npt.NDArray[np.float64]


def linear_leg_steps(
    platform: Platform, start_pose: Array, specs: Sequence[SegmentSpec], rate_hz: float = 50.0
) -> Array:
    """(N, 6) leg lengths, one row per tick, the start included."""
    poses = np.array([start_pose, *[s.pose for s in specs]], dtype=np.float64)
    legs = inverse_kinematics(platform, poses)
    rows = [legs[0][None, :]]
    for k, spec in enumerate(specs):
        if spec.duration_s is None:
            raise ValueError("the paper's method needs a duration for every segment")
        n = max(round(spec.duration_s * rate_hz), 1)
        frac = np.arange(1, n + 1)[:, None] / n
        rows.append(legs[k] + frac * (legs[k + 1] - legs[k]))
    return np.concatenate(rows)


def leg_rates(lengths: Array, rate_hz: float) -> tuple[Array, Array, Array]:
    """Leg velocity, acceleration and jerk by finite differences at the tick rate."""
    dt = 1.0 / rate_hz
    return (
        np.diff(lengths, 1, axis=0) / dt,
        np.diff(lengths, 2, axis=0) / dt**2,
        np.diff(lengths, 3, axis=0) / dt**3,
    )
