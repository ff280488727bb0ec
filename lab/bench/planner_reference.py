"""The follower as it was before the fast stop check (issue 20): the bench's baseline.

A frozen copy of ``trajectories.streaming`` (``clamp_to_workspace`` and
``Follower``) and of ``trajectories.legspeed.aim`` as they stood, evaluating
every pose with ``hil.workspace.evaluate`` and every leg speed with
``pose_jacobian``. ``stewart-hil bench --only planner`` runs it beside the
product follower on the same ticks, and tests/lab/test_follower_fast.py
holds the product follower's outputs to it. Lab code: product code never
imports it, and it is not changed except to follow an API it calls.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from hil.errors import PlanningError
from hil.geometry import Platform
from hil.kinematics import pose_jacobian
from hil.workspace import evaluate, require_reachable
from trajectories.planner import DOFS, check_rate, finite_vector
from trajectories.relative import MIN_TICKS, RelativePlanner
from trajectories.tracking import Tracker
from trajectories.trajectory import State, state_at

Array = npt.NDArray[np.float64]

# The constants of trajectories.streaming, copied so the baseline stays as it was.
CLAMP_POINTS = 32
BRAKE_POINTS_PER_TICK = 2
BRAKE_MAX_POINTS = 64
GOVERN_FRACTION = 0.95


def leg_speeds(platform: Platform, poses: Array, velocities: Array) -> Array:
    """|l̇| per leg, (N, 6), for pose velocities ``velocities`` at ``poses`` (both (N, 6))."""
    _, jac = pose_jacobian(platform, poses)
    out: Array = np.abs(np.einsum("nij,nj->ni", jac, velocities))
    return out


def aim(
    platform: Platform, pose: Array, want: Array, limit_m_s: float, fraction: float
) -> tuple[Array, float]:
    """``want`` scaled so no leg at ``pose`` exceeds ``fraction · limit_m_s``; and the unscaled peak."""
    peak = float(leg_speeds(platform, pose[None, :], want[None, :]).max())
    cap = fraction * limit_m_s
    if peak <= cap:
        return want, peak
    scaled: Array = want * (cap / peak)
    return scaled, peak


def clamp_to_workspace(platform: Platform, start: Array, target: Array) -> tuple[Array, bool]:
    """``target`` if reachable, else the last reachable pose on the line from ``start``.

    ``start`` must be reachable. The line is searched on a grid of scale
    factors, then again between the last good and first bad factor.
    """
    if bool(evaluate(platform, target).ok[0]):
        return target, False
    lo, hi = 0.0, 1.0
    for _ in range(2):
        s = np.linspace(lo, hi, CLAMP_POINTS + 1)
        ok = evaluate(platform, start[None, :] + s[:, None] * (target - start)[None, :]).ok
        bad = np.flatnonzero(np.logical_not(ok))
        first_bad = int(bad[0]) if bad.size else CLAMP_POINTS
        lo, hi = float(s[max(first_bad - 1, 0)]), float(s[first_bad])
    return start + lo * (target - start), True


class ReferenceFollower:
    """The follower as it was (``trajectories.streaming.Follower`` before issue 20).

    ``update`` advances one tick (``1/rate_hz``) and returns the commanded pose,
    velocity and acceleration for the end of that tick. ``jumps`` counts ticks
    whose plan ended more than ``jump_ticks`` ticks later than the previous
    plan had promised; ``mode_counts`` says how each tick was planned:
    ``state`` (relative to the target), ``unsynced`` (a jump: each coordinate
    on its own), ``absolute`` (the relative plan's next state would have broken
    a limit: planned straight to the target, ``Tracker.step``), ``rest`` (a
    clamped target), ``govern`` (the target asks the legs for too much) and
    ``brake``. ``clamped`` counts targets outside the workspace; ``braked``
    counts ticks spent braking because the planned next state could not have
    stopped inside the workspace with every leg within its speed limit.
    ``govern=False`` brakes where it would govern: the legs are held either way,
    and ``stewart-hil bench --only legs`` compares the two.
    """

    def __init__(
        self,
        config: Any,
        platform: Platform,
        rate_hz: float,
        initial_pose: object,
        *,
        predict: bool = True,
        jump_ticks: float = 5.0,
        time_constant_s: float = 0.1,
        govern: bool = True,
    ) -> None:
        self.dt = check_rate(rate_hz)
        self.platform = platform
        self.predict = predict
        self.max_leg_speed_m_s = float(config.planner.max_leg_speed_m_s)
        # Off only to measure what governing is for (the legs are held either way).
        self.govern = govern
        self.tracker = Tracker(
            config.planner, rate_hz, jump_ticks=jump_ticks, time_constant_s=time_constant_s
        )
        self.jump_ticks = jump_ticks  # validated by Tracker
        self.relative = RelativePlanner(config.planner, rate_hz)
        pose = finite_vector(initial_pose, "initial pose")
        require_reachable(platform, pose)
        self.pose = pose
        self.vel = np.zeros(DOFS)
        self.acc = np.zeros(DOFS)
        self.jumps = 0
        self.clamped = 0
        self.braked = 0
        self.ticks = 0
        self.last_mode = "rest"
        self.mode_counts: dict[str, int] = {}
        # When the last relative plan said the follower would be back on the target,
        # counted from now; None when there is no promise to hold a plan to.
        self.promised_s: float | None = None
        self._prev_pos: Array | None = None
        self._prev_vel: Array | None = None

    def can_stop_inside(self, state: State) -> bool:
        """Whether the hardest stop from ``state`` keeps every pose on the way reachable
        and every leg within its speed limit (``state`` itself is the stop's first sample)."""
        traj = self.tracker.brake(state).traj
        n = int(min(BRAKE_MAX_POINTS, np.ceil(traj.duration / self.dt * BRAKE_POINTS_PER_TICK) + 1))
        ts = np.linspace(0.0, traj.duration, max(n, 2))
        samples = [traj.at_time(float(t)) for t in ts]
        poses = np.array([x[0] for x in samples])
        if not bool(evaluate(self.platform, poses).ok.all()):
            return False
        speeds = leg_speeds(self.platform, poses, np.array([x[1] for x in samples]))
        return bool(speeds.max() <= self.max_leg_speed_m_s)

    @property
    def state(self) -> State:
        return self.pose.copy(), self.vel.copy(), self.acc.copy()

    def _estimate(
        self, pos: Array, vel: Array | None, acc: Array | None
    ) -> tuple[Array, Array, bool]:
        """The target's velocity and acceleration, and whether both rest on enough targets."""
        complete = True
        if vel is None:
            complete = self._prev_pos is not None
            vel = np.zeros(DOFS) if self._prev_pos is None else (pos - self._prev_pos) / self.dt
        if acc is None:
            complete = complete and self._prev_vel is not None
            acc = np.zeros(DOFS) if self._prev_vel is None else (vel - self._prev_vel) / self.dt
        self._prev_pos, self._prev_vel = pos, vel
        return vel, acc, complete

    def _follow(self, here: State, target: State) -> tuple[State, str, float | None]:
        """The next state toward a reachable target, the mode, and the plan's promise."""
        pos, vel, acc = target
        tv, ta = self.relative.feasible(vel, acc)
        # An extrapolated aim is closed on over a few ticks; the source's own state
        # for the end of the tick (a planned move) is met at once (relative.py).
        min_ticks = MIN_TICKS if self.predict else 1.0
        try:
            plan = self.relative.plan(here, (pos, tv, ta), min_ticks=min_ticks)
            mode = "state"
            promised = self.promised_s
            if promised is not None and plan.duration_s > (
                max(promised, min_ticks * self.dt) + self.jump_ticks * self.dt
            ):
                self.jumps += 1
                plan = self.relative.plan(here, (pos, tv, ta), min_ticks=min_ticks,
                                          synchronized=False)
                mode = "unsynced"
            if self.relative.within_limits(plan.next_state):
                return plan.next_state, mode, plan.duration_s - self.dt
        except PlanningError:
            pass
        step = self.tracker.step(here, target)
        return state_at(step.traj, self.dt), "absolute", None

    def _fit(self, want: Array) -> tuple[Array, float]:
        """``want`` scaled to fit the legs at the present pose, and its unscaled peak."""
        return aim(self.platform, self.pose, want, self.max_leg_speed_m_s, GOVERN_FRACTION)

    def _glide(self, here: State, velocity: Array) -> State | None:
        """One tick gliding toward ``velocity``; None if that breaks a limit."""
        try:
            nxt = state_at(self.tracker.glide(here, velocity).traj, self.dt)
        except PlanningError:
            return None
        return nxt if self.relative.within_limits(nxt) else None

    def update(
        self, target_pose: object, target_vel: object = None, target_acc: object = None
    ) -> State:
        pos = finite_vector(target_pose, "target pose")
        vel_in = None if target_vel is None else finite_vector(target_vel, "target velocity")
        acc_in = None if target_acc is None else finite_vector(target_acc, "target acceleration")
        vel, acc, complete = self._estimate(pos, vel_in, acc_in)
        if self.predict:
            pos = pos + vel * self.dt + 0.5 * acc * self.dt**2
            vel = vel + acc * self.dt
        here = (self.pose, self.vel, self.acc)
        reachable, was_clamped = clamp_to_workspace(self.platform, self.pose, pos)
        promise: float | None = None
        if was_clamped:
            self.clamped += 1
            step = self.tracker.rest(here, reachable)
            nxt, mode = state_at(step.traj, self.dt), step.mode
        else:
            nxt, mode, promise = self._follow(here, (pos, vel, acc))
        safe: bool | None = None  # whether ``nxt`` can stop within the limits; None: not checked
        if self.govern and not was_clamped:
            want = self.tracker.pull(here, (pos, vel, acc))
            # Governing goes on while the target asks the legs for too much, not just
            # until one plan passes: leaving at once would brake and govern by turns.
            fitted = self._fit(want) if self.last_mode == "govern" else None
            still = fitted is not None and fitted[1] > GOVERN_FRACTION * self.max_leg_speed_m_s
            if still or not (safe := self.can_stop_inside(nxt)):
                glide = self._glide(here, (fitted or self._fit(want))[0])
                if glide is not None:
                    nxt, mode, promise, safe = glide, "govern", None, None
        if not (self.can_stop_inside(nxt) if safe is None else safe):
            self.braked += 1
            step = self.tracker.brake(here)
            nxt, mode, promise = state_at(step.traj, self.dt), step.mode, None
        # A promise made on a half-filled estimate would judge the first full one.
        self.promised_s = promise if complete else None
        self.pose, self.vel, self.acc = nxt
        self.last_mode = mode
        self.mode_counts[mode] = self.mode_counts.get(mode, 0) + 1
        self.ticks += 1
        return self.state
