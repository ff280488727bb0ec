"""The 6-DOF spiral of the paper's Test 3, tracked jerk-limited.

The parametric path, with s running 0 → 1: an Archimedean spiral growing from
the neutral pose out to ``radius_m`` over ``turns`` turns while rising
``rise_m``; the platform tilts toward the direction of travel (the circle's
tangent, counter-clockwise) by up to ``tilt_deg`` and yaws by up to ``yaw_deg``,
both growing with the radius. s(t) is a 7th-order smoothstep over
``duration_s``, so the path starts and ends at rest with zero jerk. The
trajectory is Ruckig tracking the path's state (pose, velocity, acceleration)
tick by tick, then a move home to the neutral pose as fast as the limits allow.

The paper's own repository uses a 5 mm spiral of 100 points at 0.2 s each;
the default here is big enough to see and stays inside the workspace.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from hil.geometry import Platform
from trajectories.limits import PlannerConfig
from trajectories.planner import DOFS, check_rate, finite_vector, plan_move
from trajectories.shapes import SpiralParams
from trajectories.tracking import Tracker
from trajectories.trajectory import Piece, PoseTrajectory, Segment, State, concatenate, state_at

Array = npt.NDArray[np.float64]


def smoothstep7(tau: float) -> tuple[float, float, float]:
    """s, ds/dτ, d²s/dτ² of 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷ (rest and zero jerk at both ends)."""
    t = min(max(tau, 0.0), 1.0)
    s = t**4 * (35 - 84 * t + 70 * t**2 - 20 * t**3)
    ds = 140 * t**3 * (1 - t) ** 3
    dds = 420 * t**2 * (1 - t) ** 2 * (1 - 2 * t)
    return s, ds, dds


def path(params: SpiralParams, centre: Array, s: float) -> State:
    """Pose and its first and second derivatives with respect to s."""
    R, H = params.radius_m, params.rise_m
    T, Y = math.radians(params.tilt_deg), math.radians(params.yaw_deg)
    w = 2 * math.pi * params.turns
    th = w * s
    c, sn = math.cos(th), math.sin(th)
    p = np.array([R * s * c, R * s * sn, H * s, -T * s * c, -T * s * sn, Y * s * sn])
    d1 = np.array([
        R * c - R * s * w * sn,
        R * sn + R * s * w * c,
        H,
        -T * c + T * s * w * sn,
        -T * sn - T * s * w * c,
        Y * sn + Y * s * w * c,
    ])
    d2 = np.array([
        -2 * R * w * sn - R * s * w * w * c,
        2 * R * w * c - R * s * w * w * sn,
        0.0,
        2 * T * w * sn + T * s * w * w * c,
        -2 * T * w * c + T * s * w * w * sn,
        2 * Y * w * c - Y * s * w * w * sn,
    ])
    return centre + p, d1, d2


def reference(params: SpiralParams, centre: Array, t_s: float) -> State:
    """The parametric pose, velocity and acceleration at time t."""
    s, ds, dds = smoothstep7(t_s / params.duration_s)
    sd = ds / params.duration_s
    sdd = dds / params.duration_s**2
    p, d1, d2 = path(params, centre, s)
    return p, d1 * sd, d2 * sd * sd + d1 * sdd


def reference_many(params: SpiralParams, centre: Array, times: Array) -> Array:
    return np.array([reference(params, centre, float(t))[0] for t in times])


def build_spiral(
    params: SpiralParams,
    limits: PlannerConfig,
    *,
    centre: object,
    rate_hz: float = 50.0,
    name: str = "spiral",
    platform: Platform | None = None,
) -> PoseTrajectory:
    dt = check_rate(rate_hz)
    c = finite_vector(centre, "spiral centre")
    tracker = Tracker(limits, rate_hz)
    state: State = (c.copy(), np.zeros(DOFS), np.zeros(DOFS))
    pieces: list[Piece] = []
    ticks = math.ceil(params.duration_s / dt - 1e-9)
    for k in range(ticks):
        target = reference(params, c, min((k + 1) * dt, params.duration_s))
        step = tracker.step(state, target)
        pieces.append(Piece(k / rate_hz, dt, step.traj))
        state = state_at(step.traj, dt)
    # The path has ended at rest; finish the last bit of lag with one stop.
    end_pose = reference(params, c, params.duration_s)[0]
    stop = tracker.rest(state, end_pose)
    t_end = ticks / rate_hz
    if stop.traj.duration > 1e-9:
        pieces.append(Piece(t_end, stop.traj.duration, stop.traj))
        t_end += stop.traj.duration
    seg = Segment(0.0, t_end, f"spiral r={params.radius_m * 1000:g} mm x{params.turns:g}",
                  "track", params.duration_s, None)
    tracked = PoseTrajectory(name, pieces, [seg], rate_hz)
    p, v, a = tracked.end_state
    home = plan_move(p, v, a, c, limits, rate_hz=rate_hz, label="home", platform=platform)
    return concatenate(name, [tracked, home])
