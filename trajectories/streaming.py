"""Following a live target, one tick per call: jerk-limited, inside the workspace.

The source gives a target pose each tick and, where it has them, its velocity
and acceleration; missing ones are estimated by differencing successive
targets. The follower aims at the target's state one tick ahead, planned
relative to the target's own extrapolated motion (``trajectories.relative``),
so a consistent feed is followed with the target's own jerk. Every target is
checked against the workspace first: one outside is replaced by the last
reachable pose on the way from the present pose toward it, at rest, and never
passed on.

A *jump* is a plan that breaks the previous one's promise: each plan says when
the follower will be back on the target's extrapolation, and a target that
keeps to its extrapolation keeps that time, one tick less each tick. A plan
ending more than ``jump_ticks`` ticks later than promised means the target's
state moved (a step, a glitch, an inconsistent feed) or Ruckig's
synchronisation leapt into a blocked interval (the community build does when
a synchronised plan chases a target that moves every cycle); that tick flies
the plan with each coordinate on its own, which cannot wait on a detour.

A reachable target is not enough near the boundary: moving toward it, the
jerk-limited stop there overshoots it. So each tick's next state is accepted
only if the hardest stop from it (``Tracker.brake``) stays inside the workspace
all the way; otherwise the tick brakes from the present state, whose own stop
was checked a tick earlier. Starting at rest inside, every pose sent is inside.

Legs: the pose limits are a box, and coordinates inside it can add up on one
leg past the actuator (``trajectories.legspeed``). The same hardest stop is
therefore also checked leg by leg against ``planner.max_leg_speed_m_s``, at
every sample, so no state sent has a leg over it and none has a stop that
would take one over (a stop can: a coordinate that stops sooner can leave the
others' contributions to a leg uncancelled). Braking at the limit every other
tick would make the jerk bang-bang, so when the plan's state fails that check,
or the follower is already *governing* and the target still asks the legs for
more than ``GOVERN_FRACTION`` of the limit, the tick instead glides
(``Tracker.glide``) toward the velocity the follower wants, scaled as a whole
until it fits the legs (``legspeed.aim``): mode ``govern``. The glide's state
is checked the same way, and braking stays the last resort.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from hil.errors import PlanningError
from hil.geometry import Platform
from hil.workspace import evaluate, require_reachable
from trajectories.legspeed import aim, leg_speeds
from trajectories.planner import DOFS, check_rate, finite_vector
from trajectories.relative import MIN_TICKS, RelativePlanner
from trajectories.tracking import Tracker
from trajectories.trajectory import State, state_at

Array = npt.NDArray[np.float64]

# Two rounds of this many scale factors find the boundary to 1/CLAMP_POINTS² of the way.
CLAMP_POINTS = 32
# A stop is checked at this many points per tick of its duration (and at its end), up to
# BRAKE_MAX_POINTS: a stop at these speeds moves well under a millimetre between points.
BRAKE_POINTS_PER_TICK = 2
BRAKE_MAX_POINTS = 64
# While governing, the aim puts the most-loaded leg at this fraction of the limit:
# close enough to use the legs, far enough that the glide's approach rarely has
# to be braked.
GOVERN_FRACTION = 0.95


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


class Follower:
    """Jerk-limited following of a target that changes every tick.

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
