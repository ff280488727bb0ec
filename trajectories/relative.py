"""One tick of following, planned relative to the target's own motion. Pure: no clock, no I/O.

The target's state for the end of the tick defines a reference motion: the
target extrapolated with its acceleration held. The follower plans its
*offset* from that reference back to zero, a Ruckig plan from the present
offset to rest at the origin, and flies its first tick. On the reference the
offset stays zero and the follower moves exactly as the target does.

Why not plan straight to the target's state, as ``trajectories.tracking``
does? That state is fixed in space while the target moves on: a plan that
cannot arrive within the tick must arrive late at a spot the target has left,
still moving, and to do that Ruckig dawdles; synchronising six such
coordinates then falls into a blocked interval and the plan leaps from one
tick to ~17 (measured: 50 µm off a 50 mm, 0.5 Hz circle, each coordinate alone
needing ~1 tick). In offset coordinates the target is at rest, so a plan
longer than a tick is an honest intercept, and its duration is how long the
follower will take to rejoin the target; a target that keeps to its
extrapolation keeps that promise tick after tick, which is what the
follower's jump detection checks.

Offsets are closed over at least ``min_ticks`` ticks. One tick meets a
target exactly when it can, which is right when the targets are the source's
own states for the end of each tick (a planned move, followed as it is
sampled). The follower's targets are usually extrapolated one tick from the
source's pose with its velocity and acceleration, and those are a little
inconsistent with one another (the extrapolation leaves out the target's jerk;
the washout cue's tilt and a differenced velocity lag): met exactly tick by
tick, the aimed positions' wobble becomes the output's and bang-bang jerk
inside each tick makes it (measured on the washout cue of the synthetic
flight: peak output jerk 99 times the cue's). Closed over three ticks
(``MIN_TICKS``) the wobble averages out: 1.3 times the cue's.

Limits: the follower's velocity is the reference's plus the offset's, its
acceleration likewise, its jerk the offset's alone (the reference has none).
So Ruckig gets the limits shifted by the reference: the velocity bounds hold
over the tick flown (the reference's velocity changes by a·dt in it), the
acceleration bounds exactly. Later in the plan the reference's velocity keeps
changing, so the caller checks the state after the tick with ``within_limits``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import ruckig

from trajectories.limits import PlannerConfig
from trajectories.planner import DOFS, calculate, check_rate, make_input, set_current
from trajectories.tracking import feasible_state
from trajectories.trajectory import State

Array = npt.NDArray[np.float64]

MIN_TICKS = 3.0
# A velocity or acceleration bound the reference has used up is kept this far open (a
# fraction of the limit), so Ruckig still has a valid target; ``within_limits`` has
# the last word.
BOUND_FLOOR = 1e-3
LIMIT_TOLERANCE = 1e-9
# A coordinate whose offset is below all three (position, velocity, acceleration) is
# on the reference: asked to close an offset this far below its 1e-8 precision over
# three ticks, Ruckig sometimes plans a wiggle out and back at a good part of the
# jerk limit (measured: 1270 of 20 000 random offsets below 5e-10, none of 8000
# planned above these).
SNAP = (1e-8, 1e-6, 1e-4)


@dataclass(frozen=True)
class RelativePlan:
    traj: ruckig.Trajectory  # the offset from the reference, from now back to zero
    duration_s: float  # when the follower will be back on the target's extrapolation
    next_state: State  # the follower's state one tick from now


class RelativePlanner:
    def __init__(self, limits: PlannerConfig, rate_hz: float) -> None:
        self.dt = check_rate(rate_hz)
        self.v_max = np.asarray(limits.max_velocity, dtype=np.float64)
        self.a_max = np.asarray(limits.max_acceleration, dtype=np.float64)
        self.j_max = np.asarray(limits.max_jerk, dtype=np.float64)
        self._otg = ruckig.Ruckig(DOFS, self.dt)
        self._inputs: dict[object, ruckig.InputParameter] = {}
        for sync in (ruckig.Synchronization.Time, ruckig.Synchronization.No):
            inp = make_input(limits)
            inp.synchronization = sync
            inp.target_position = [0.0] * DOFS
            inp.target_velocity = [0.0] * DOFS
            inp.target_acceleration = [0.0] * DOFS
            self._inputs[sync] = inp

    def plan(
        self, state: State, target: State, *, min_ticks: float = MIN_TICKS,
        synchronized: bool = True,
    ) -> RelativePlan:
        """Plan toward ``target``, the target's state one tick from now (within the limits).

        The offset closes in ``min_ticks`` ticks at the soonest.
        ``synchronized=False`` plans each coordinate on its own: none waits for
        another, so no coordinate can be sent on a detour to match a slower one.
        Raises ``PlanningError`` if Ruckig cannot plan it.
        """
        if not math.isfinite(min_ticks) or min_ticks < 1.0:
            raise ValueError(f"min_ticks {min_ticks!r} must be >= 1")
        dt = self.dt
        p1, v1, acc = target
        # The reference now: the target's state one tick back along its extrapolation.
        v0 = v1 - acc * dt
        p0 = p1 - v1 * dt + 0.5 * acc * dt * dt
        sync = ruckig.Synchronization.Time if synchronized else ruckig.Synchronization.No
        inp = self._inputs[sync]
        inp.minimum_duration = min_ticks * dt
        offset = np.array([state[0] - p0, state[1] - v0, state[2] - acc])
        on_reference = (np.abs(offset) < np.array(SNAP)[:, None]).all(axis=0)
        offset[:, on_reference] = 0.0
        set_current(inp, (offset[0], offset[1], offset[2]))
        floor_v = BOUND_FLOOR * self.v_max
        floor_a = BOUND_FLOOR * self.a_max
        inp.max_velocity = _floats(np.maximum(self.v_max - np.maximum(v0, v1), floor_v))
        inp.min_velocity = _floats(np.minimum(-self.v_max - np.minimum(v0, v1), -floor_v))
        inp.max_acceleration = _floats(np.maximum(self.a_max - acc, floor_a))
        inp.min_acceleration = _floats(np.minimum(-self.a_max - acc, -floor_a))
        traj = calculate(self._otg, inp, "following (relative)")
        dp, dv, da = traj.at_time(dt)
        nxt = (p1 + np.asarray(dp), v1 + np.asarray(dv), acc + np.asarray(da))
        return RelativePlan(traj, float(traj.duration), nxt)

    def feasible(self, vel: Array, acc: Array) -> tuple[Array, Array]:
        """Clip a target velocity and acceleration to a state the follower can be in.

        As ``Tracker.feasible`` but to the limits themselves: the reference may
        move at them (a planned move does), the offset plan then has only the
        other way to go, and ``within_limits`` has the last word.
        """
        return feasible_state(vel, acc, self.v_max, self.a_max, self.j_max)

    def within_limits(self, state: State) -> bool:
        """Velocity and acceleration within the limits, and the velocity limit still keepable.

        Arriving at zero acceleration from ``a`` moves the velocity a further
        a·|a|/2j, so ``|v + a·|a|/2j|`` must stay within the velocity limit too.
        """
        _, v, a = state
        tol = 1.0 + LIMIT_TOLERANCE
        reach = v + a * np.abs(a) / (2.0 * self.j_max)
        return bool(
            (np.abs(v) <= self.v_max * tol).all()
            and (np.abs(a) <= self.a_max * tol).all()
            and (np.abs(reach) <= self.v_max * tol).all()
        )


def _floats(values: Array) -> list[float]:
    return [float(x) for x in values]
