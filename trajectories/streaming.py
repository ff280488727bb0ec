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

These checks are most of a tick's work; ``trajectories.stopcheck`` makes them
cheap (one fused kinematics pass over the stop's samples, no SVD per sample)
while deciding every one exactly as ``hil.workspace.evaluate`` and
``trajectories.legspeed.leg_speeds`` do, so the follower flies as it did with
them (``lab.bench.planner_reference``, tests/lab/test_follower_fast.py).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from hil.errors import PlanningError
from hil.geometry import Platform
from hil.workspace import BoolArray, Reachability, require_reachable
from trajectories.legspeed import aim
from trajectories.planner import DOFS, check_rate, finite_vector
from trajectories.relative import MIN_TICKS, RelativePlanner
from trajectories.stopcheck import StopCheck
from trajectories.tracking import Tracker
from trajectories.trajectory import State, state_at

Array = npt.NDArray[np.float64]

# Two rounds of this many scale factors find the boundary to 1/CLAMP_POINTS² of the way.
CLAMP_POINTS = 32
# While governing, the aim puts the most-loaded leg at this fraction of the limit:
# close enough to use the legs, far enough that the glide's approach rarely has
# to be braked.
GOVERN_FRACTION = 0.95


def clamp_to_workspace(
    platform: Platform, start: Array, target: Array, reach: Reachability | None = None
) -> tuple[Array, bool]:
    """``target`` if reachable, else the last reachable pose on the line from ``start``.

    ``start`` must be reachable. Reachable is ``evaluate(...).ok``, asked of
    ``reach`` (a follower keeps one: its SVD references follow it).
    """
    ok_of = (reach or Reachability(platform)).ok
    if bool(ok_of(target[None, :])[0]):
        return target, False
    return clamp_line(start, target, ok_of), True


def clamp_line(start: Array, target: Array, ok_of: Callable[[Array], BoolArray]) -> Array:
    """The last pose ``ok_of`` finds reachable on the line from ``start`` (reachable) to
    ``target`` (not): a grid of scale factors, then again between the last good and the
    first bad factor."""
    lo, hi = 0.0, 1.0
    for _ in range(2):
        s = np.linspace(lo, hi, CLAMP_POINTS + 1)
        ok = ok_of(start[None, :] + s[:, None] * (target - start)[None, :])
        bad = np.flatnonzero(np.logical_not(ok))
        first_bad = int(bad[0]) if bad.size else CLAMP_POINTS
        lo, hi = float(s[max(first_bad - 1, 0)]), float(s[first_bad])
    out: Array = start + lo * (target - start)
    return out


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
        self.stops = StopCheck(platform, self.tracker, self.max_leg_speed_m_s)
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
        and every leg within its speed limit (``state`` itself is the stop's first sample):
        ``trajectories.stopcheck``."""
        return self.stops.can_stop_inside(state)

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
        target = (pos, vel, acc)
        # The plan toward the target comes before the check that the target is
        # reachable, so that the check can share one batch with the stop from the
        # plan's state (``StopCheck``): every tick that follows the target asks for
        # that stop anyway, unless it is still governing. Planning has no effect but
        # the jump count, which is put back if the target is out of reach.
        jumps = self.jumps
        failure: PlanningError | None = None
        try:
            followed: tuple[State, str, float | None] | None = self._follow(here, target)
        except PlanningError as exc:
            followed, failure = None, exc
        want = fitted = None
        still = False
        if self.govern:
            want = self.tracker.pull(here, target)
            # Governing goes on while the target asks the legs for too much, not just
            # until one plan passes: leaving at once would brake and govern by turns.
            fitted = self._fit(want) if self.last_mode == "govern" else None
            still = fitted is not None and fitted[1] > GOVERN_FRACTION * self.max_leg_speed_m_s
        safe: bool | None = None  # whether ``nxt`` can stop within the limits; None: not checked
        reach = self.stops.reach
        if followed is not None and not still:
            both = self.stops.can_stop_inside(followed[0], also=pos)
            in_reach = both or bool(reach.ok(pos[None, :])[0])
            safe = both if in_reach else None
        else:
            in_reach = bool(reach.ok(pos[None, :])[0])
        promise: float | None = None
        if not in_reach:
            self.jumps = jumps
            self.clamped += 1
            step = self.tracker.rest(here, clamp_line(self.pose, pos, reach.ok))
            nxt, mode = state_at(step.traj, self.dt), step.mode
        else:
            if followed is None:
                assert failure is not None
                raise failure
            nxt, mode, promise = followed
            if self.govern and (still or not safe):
                assert want is not None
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
