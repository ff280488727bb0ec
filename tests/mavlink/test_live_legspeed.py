"""``LiveMotion``'s per-tick leg speed (``hil.mavlink.live.leg_speed``): the scalar IK's
central difference against the Jacobian it replaced, within the tolerance the
over-limit counts allow."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from hil.geometry import Platform
from hil.kinematics import pose_jacobian
from hil.mavlink.live import LEG_SPEED_TOL, leg_speed

# Poses around neutral as far as the follower goes, velocities past the planner's limits.
_POSE_SPAN = np.array([0.05, 0.05, 0.04, 0.25, 0.25, 0.3])
_VEL_SPAN = np.array([0.3, 0.3, 0.3, 1.0, 1.0, 1.0])
units = st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6)


@given(units, units)
def test_leg_speed_is_the_jacobians_within_a_tenth_of_the_tolerance(
        platform: Platform, p: list[float], v: list[float]) -> None:
    pose = np.asarray(platform.neutral_pose, dtype=np.float64) + _POSE_SPAN * np.asarray(p)
    vel = _VEL_SPAN * np.asarray(v)
    _, jac = pose_jacobian(platform, pose[None, :])
    exact = float(np.max(np.abs(jac[0] @ vel)))
    assert abs(leg_speed(platform, pose, vel) - exact) <= 0.1 * LEG_SPEED_TOL


def test_at_rest_no_leg_moves(platform: Platform) -> None:
    pose = np.asarray(platform.neutral_pose, dtype=np.float64)
    assert leg_speed(platform, pose, np.zeros(6)) == 0.0
