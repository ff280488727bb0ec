"""Leg speeds of a pose motion, and a velocity aim scaled to fit them. Pure: no clock, no I/O.

The planner's limits are a box, one bound per pose coordinate; the
actuators' is per leg, l̇ = J(q)·q̇ with J = ∂l/∂pose. Each coordinate alone at
its limit keeps its most-loaded leg under the leg limit, but several at once
add up on one leg (`stewart-hil check --limits`: 0.44 m/s with the worst
signs), and a flight's washout cue does combine them: surge with pitch, sway
with roll. The follower (``trajectories.streaming``) uses these two functions
to keep every leg within the limit:

* :func:`leg_speeds` is the reference for the check of a state's hardest
  stop, sample by sample, along with the workspace (``trajectories.stopcheck``,
  which computes the same speeds from the twist Jacobian and falls back on
  this near the limit): a state whose stop would take a leg past the limit is
  never sent;
* :func:`aim` is the velocity the follower steers for while the target asks
  the legs for more: the target's own velocity plus a proportional pull
  toward its position, scaled as a whole vector until the most-loaded leg is
  at ``fraction`` of the limit. Scaling the whole vector keeps the cue's
  direction, so the rider feels less of the same motion rather than a
  different one.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from hil.geometry import Platform
from hil.kinematics import leg_frames, pose_jacobian
from hil.workspace import DECISION_GUARD

Array = npt.NDArray[np.float64]


def leg_speeds(platform: Platform, poses: Array, velocities: Array) -> Array:
    """|l̇| per leg, (N, 6), for pose velocities ``velocities`` at ``poses`` (both (N, 6))."""
    _, jac = pose_jacobian(platform, poses)
    out: Array = np.abs(np.einsum("nij,nj->ni", jac, velocities))
    return out


def aim(
    platform: Platform, pose: Array, want: Array, limit_m_s: float, fraction: float
) -> tuple[Array, float]:
    """``want`` scaled so no leg at ``pose`` exceeds ``fraction · limit_m_s``; and the unscaled peak.

    ``want`` is returned unchanged when it already fits. Whether it fits is
    first asked of the twist Jacobian (``leg_frames``), a third of the cost
    of :func:`leg_speeds` and equal to it to rounding; only a peak that is not
    below the cap by more than ``DECISION_GUARD`` is measured again with
    :func:`leg_speeds`, and that peak is the one returned and scaled by. So
    whether ``want`` fits (and whether the follower goes on governing, which
    compares the returned peak with the same cap) is decided as
    :func:`leg_speeds` decides it, and a scaled ``want`` is the same to the
    bit: it becomes the follower's state, and one float's difference there
    can grow, tick after tick against the workspace's boundary, until some
    later check falls the other way.
    """
    q = pose[None, :]
    cap = fraction * limit_m_s
    fast = float(np.abs(leg_frames(platform, q).leg_rates(want[None, :])).max())
    if fast < cap - DECISION_GUARD:
        return want, fast
    peak = float(leg_speeds(platform, q, want[None, :]).max())
    if peak <= cap:
        return want, peak
    scaled: Array = want * (cap / peak)
    return scaled, peak
