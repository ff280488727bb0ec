"""Jerk-limited moves between poses with Ruckig, chained into trajectories.

A segment is a target pose reached at rest, either within a requested duration
(Ruckig's ``minimum_duration``) or as fast as the limits allow. Phase
synchronization makes a move from rest a straight line in pose space. Durations
are whole ticks (``DurationDiscretization.Discrete``) so joins land on ticks.
Intermediate waypoints are never used: the community build of Ruckig would send
them to a remote server.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import ruckig

from hil.errors import PlanningError
from hil.geometry import Platform
from hil.kinematics import pose_jacobian
from trajectories.limits import PlannerConfig
from trajectories.trajectory import Piece, PoseTrajectory, Segment, State, state_at

Array = npt.NDArray[np.float64]

DOFS = 6
# Ruckig's precision is absolute (1e-8 in position); a requested duration within
# this of the shortest possible is not "too short".
DURATION_TOLERANCE_S = 1e-6
STRAIGHT_TOLERANCE = 1e-7
REST_TOLERANCE = 1e-9
MIN_DISTANCE = 1e-12
LINE_SAMPLES = 65
# The sampled maximum of |dl/ds| can miss the true one between samples by O(h²).
LINE_GAIN_MARGIN = 1.001
# Ruckig refuses a move longer than about 7600 s (its result -101, "the trajectory duration
# exceeds its numerical limits"; measured here between 7600 and 8000 s). Two hours is the
# longest segment accepted, a longer hold is several segments.
MAX_SEGMENT_DURATION_S = 7200.0


@dataclass(frozen=True)
class SegmentSpec:
    """A target pose and either a duration or ``None`` for "as fast as the limits allow"."""

    pose: tuple[float, ...]
    duration_s: float | None = None
    label: str = ""


def finite_vector(values: object, what: str, n: int = DOFS) -> Array:
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise PlanningError(f"{what}: must be {n} numbers") from None
    if arr.shape != (n,):
        raise PlanningError(f"{what}: must be {n} numbers, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise PlanningError(f"{what}: value {bad + 1} is {arr[bad]}; every value must be finite")
    return arr


def check_duration(duration_s: float | None, what: str) -> None:
    if duration_s is None:
        return
    if not math.isfinite(duration_s) or not 0 < duration_s <= MAX_SEGMENT_DURATION_S:
        raise PlanningError(f"{what}: duration {duration_s!r} s must be in (0, {MAX_SEGMENT_DURATION_S:g}] s")


def check_rate(rate_hz: float) -> float:
    if not math.isfinite(rate_hz) or rate_hz <= 0:
        raise PlanningError(f"rate {rate_hz!r} Hz must be finite and > 0")
    return 1.0 / rate_hz


def make_input(limits: PlannerConfig) -> ruckig.InputParameter:
    inp = ruckig.InputParameter(DOFS)
    inp.max_velocity = list(limits.max_velocity)
    inp.max_acceleration = list(limits.max_acceleration)
    inp.max_jerk = list(limits.max_jerk)
    return inp


def set_current(inp: ruckig.InputParameter, state: State) -> None:
    inp.current_position = [float(x) for x in state[0]]
    inp.current_velocity = [float(x) for x in state[1]]
    inp.current_acceleration = [float(x) for x in state[2]]


def calculate(
    otg: ruckig.Ruckig, inp: ruckig.InputParameter, what: str
) -> ruckig.Trajectory:
    traj = ruckig.Trajectory(DOFS)
    try:
        result = otg.calculate(inp, traj)
    except ruckig.RuckigError as exc:
        raise PlanningError(f"{what}: {str(exc).replace('[ruckig]', '').strip()}") from None
    except ValueError as exc:
        # The binding raises this for result codes it has no enum member for.
        if str(exc).startswith("-101 "):
            raise PlanningError(f"{what}: the move would last longer than Ruckig can plan (its result -101); "
                                f"split it into segments of at most {MAX_SEGMENT_DURATION_S:g} s") from None
        raise PlanningError(f"{what}: Ruckig could not plan this move ({exc})") from None
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise PlanningError(f"{what}: Ruckig could not plan this move ({result})")
    return traj


def is_straight(traj: ruckig.Trajectory, start: Array, target: Array) -> bool:
    """Whether every sampled pose lies on the line from start to target."""
    d = target - start
    dd = float(d @ d)
    if dd == 0.0:
        return True
    for t in np.linspace(0.0, traj.duration, 9)[1:-1]:
        p = np.array(traj.at_time(float(t))[0]) - start
        s = float(p @ d) / dd
        if float(np.max(np.abs(p - s * d))) > STRAIGHT_TOLERANCE:
            return False
    return True


def at_rest(state: State) -> bool:
    return float(np.max(np.abs(state[1]))) < REST_TOLERANCE and float(
        np.max(np.abs(state[2]))
    ) < REST_TOLERANCE


def leg_gain_along(platform: Platform, start: Array, d: Array) -> float:
    """max over the line and the legs of |dl/ds| for poses start + s·d, s in [0, 1]."""
    s = np.linspace(0.0, 1.0, LINE_SAMPLES)
    _, jac = pose_jacobian(platform, start[None, :] + s[:, None] * d[None, :])
    return float(np.max(np.abs(jac @ d))) * LINE_GAIN_MARGIN


def straight_line_limits(
    inp: ruckig.InputParameter,
    limits: PlannerConfig,
    d: Array,
    leg_gain: float | None = None,
) -> None:
    """Give every moving coordinate the same limits per unit of its distance.

    Then each coordinate solves the same problem scaled by its distance, so the
    move is a straight line in pose space at every time. Ruckig's phase
    synchronization does this too, but falls back to time synchronization once
    a minimum duration stretches the move, and that is not straight.

    With ``leg_gain`` (max |dl/ds| along the line) the path rate is also held to
    the leg limits: exact for speed (l̇ = dl/ds·ṡ), first order for acceleration
    and jerk (the curvature term in ṡ² is left out).
    """
    moving = np.abs(d) > MIN_DISTANCE
    if not moving.any():
        return
    dist = np.abs(d[moving])
    legs = (limits.max_leg_speed_m_s, limits.max_leg_acceleration_m_s2, limits.max_leg_jerk_m_s3)
    for key, lim, leg in zip(
        ("max_velocity", "max_acceleration", "max_jerk"),
        (limits.max_velocity, limits.max_acceleration, limits.max_jerk),
        legs,
        strict=True,
    ):
        full = np.asarray(lim, dtype=np.float64)
        per_unit = float(np.min(full[moving] / dist))
        if leg_gain is not None and leg_gain > 0.0:
            per_unit = min(per_unit, leg / leg_gain)
        scaled = full.copy()
        scaled[moving] = per_unit * dist
        setattr(inp, key, [float(x) for x in scaled])


def plan_piece(
    start: State,
    target_pose: Array,
    limits: PlannerConfig,
    *,
    duration_s: float | None,
    rate_hz: float,
    what: str,
    platform: Platform | None = None,
) -> ruckig.Trajectory:
    """One move from ``start`` (any state) to ``target_pose`` at rest.

    From rest the move is a straight line; with ``platform`` and no duration
    ("fastest") it also keeps the legs within the planner's leg limits.
    """
    dt = check_rate(rate_hz)
    check_duration(duration_s, what)
    otg = ruckig.Ruckig(DOFS, dt)
    inp = make_input(limits)
    if at_rest(start):
        # Residues of the last move's stop, far below Ruckig's precision, would
        # otherwise exceed the tiny scaled limits of a coordinate that barely moves.
        start = (start[0], np.zeros(DOFS), np.zeros(DOFS))
        d = target_pose - start[0]
        gain = None
        if platform is not None and duration_s is None:
            gain = leg_gain_along(platform, start[0], d)
        straight_line_limits(inp, limits, d, gain)
    set_current(inp, start)
    inp.target_position = [float(x) for x in target_pose]
    inp.target_velocity = [0.0] * DOFS
    inp.target_acceleration = [0.0] * DOFS
    inp.synchronization = ruckig.Synchronization.Phase
    if duration_s is not None:
        fastest = calculate(otg, inp, what)  # continuous: the true shortest duration
        if duration_s < fastest.duration - DURATION_TOLERANCE_S:
            raise PlanningError(
                f"{what}: {duration_s:g} s is shorter than the limits allow "
                f"(shortest possible {math.ceil(fastest.duration * 1000) / 1000:.3f} s)"
            )
        inp.minimum_duration = float(duration_s)
    inp.duration_discretization = ruckig.DurationDiscretization.Discrete
    return calculate(otg, inp, what)


def plan_move(
    start_pose: object,
    start_vel: object,
    start_acc: object,
    target_pose: object,
    limits: PlannerConfig,
    *,
    duration_s: float | None = None,
    rate_hz: float = 50.0,
    label: str = "move",
    platform: Platform | None = None,
) -> PoseTrajectory:
    """From any state (e.g. moving, on a fault) to ``target_pose`` at rest, within the limits."""
    start = (
        finite_vector(start_pose, "start pose"),
        finite_vector(start_vel, "start velocity"),
        finite_vector(start_acc, "start acceleration"),
    )
    target = finite_vector(target_pose, "target pose")
    traj = plan_piece(start, target, limits, duration_s=duration_s, rate_hz=rate_hz, what=label,
                      platform=platform)
    seg = Segment(0.0, traj.duration, label, "move", duration_s,
                  is_straight(traj, start[0], target) if at_rest(start) else None)
    return PoseTrajectory(label, [Piece(0.0, traj.duration, traj)], [seg], rate_hz)


def plan_sequence(
    name: str,
    start_pose: object,
    specs: Sequence[SegmentSpec],
    limits: PlannerConfig,
    *,
    rate_hz: float = 50.0,
    platform: Platform | None = None,
) -> PoseTrajectory:
    """Segments one after another from ``start_pose`` at rest; each starts where the last ended."""
    if not specs:
        raise PlanningError(f"{name}: a sequence needs at least one segment")
    pose = finite_vector(start_pose, "start pose")
    state: State = (pose, np.zeros(DOFS), np.zeros(DOFS))
    pieces: list[Piece] = []
    segments: list[Segment] = []
    t = 0.0
    for k, spec in enumerate(specs, start=1):
        label = spec.label or f"segment {k}"
        what = f"{name} segment {k} ({label})"
        target = finite_vector(spec.pose, f"{what} pose")
        traj = plan_piece(state, target, limits, duration_s=spec.duration_s,
                          rate_hz=rate_hz, what=what, platform=platform)
        kind = "hold" if float(np.max(np.abs(target - state[0]))) < 1e-12 else "move"
        segments.append(Segment(t, t + traj.duration, label, kind, spec.duration_s,
                                is_straight(traj, state[0], target)))
        if traj.duration > 0.0:
            pieces.append(Piece(t, traj.duration, traj))
        t += traj.duration
        state = state_at(traj, traj.duration)
    if not pieces:
        raise PlanningError(f"{name}: every segment is empty (no motion and no duration)")
    return PoseTrajectory(name, pieces, segments, rate_hz)
