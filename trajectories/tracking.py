"""One tick of jerk-limited tracking of a moving target state: the core of the
streaming follower and of the tracked spiral. Pure: no clock, no I/O.

Each tick Ruckig plans from the present state to the target state (position,
velocity, acceleration) with a minimum duration of one tick, so a consistent
target is met exactly at the next tick. Every plan starts from the present
state and keeps the limits, so the output is continuous in position, velocity
and acceleration whatever the target does. What can go wrong is a *jump*: a
target state that cannot be met within a tick (noise, an inconsistent source)
makes Ruckig plan a long detour, whose first tick wanders off. A plan longer
than ``jump_ticks`` ticks is such a jump; the tick is then planned instead with
Ruckig's velocity interface toward the target velocity plus a proportional
correction of the position error, which converges without detours.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import ruckig

from trajectories.limits import PlannerConfig
from trajectories.planner import DOFS, calculate, check_rate, make_input, set_current
from trajectories.trajectory import State

Array = npt.NDArray[np.float64]

# Targets are kept this far inside the limits so Ruckig never sees a boundary case.
TARGET_LIMIT_FRACTION = 0.98
HORIZON_TICKS = 3
# A glide reaches its velocity over at least this many ticks: it is re-aimed every
# tick, and reaching each aim within one would make the jerk bang-bang tick by tick.
GLIDE_TICKS = 3


def feasible_state(vel: Array, acc: Array, v_max: Array, a_max: Array,
                   j_max: Array) -> tuple[Array, Array]:
    """Clip a velocity and acceleration to a state the limits can hold.

    Arriving with acceleration a means a velocity a²/2j away a moment before or
    after, so |v| + a²/2j must stay within the velocity limit.
    """
    v = np.clip(vel, -v_max, v_max)
    room = np.maximum(v_max - np.abs(v), 0.0)
    a_lim = np.minimum(a_max, np.sqrt(2.0 * j_max * room))
    return v, np.clip(acc, -a_lim, a_lim)


@dataclass(frozen=True)
class Step:
    traj: ruckig.Trajectory  # valid from the present state; sample at one tick
    mode: str  # "state", "horizon" or "velocity" (after a jump), "rest" (stop at a pose),
    # "brake", "glide" (to a velocity)
    planned_s: float  # the duration of the state plan (the jump detector's input)


class Tracker:
    def __init__(
        self,
        limits: PlannerConfig,
        rate_hz: float,
        *,
        jump_ticks: float = 5.0,
        time_constant_s: float = 0.1,
    ) -> None:
        self.dt = check_rate(rate_hz)
        if not math.isfinite(jump_ticks) or jump_ticks < 1.0:
            raise ValueError(f"jump_ticks {jump_ticks!r} must be >= 1")
        if not math.isfinite(time_constant_s) or time_constant_s <= 0:
            raise ValueError(f"time_constant_s {time_constant_s!r} must be > 0")
        self.jump_ticks = jump_ticks
        self.gain = 1.0 / time_constant_s
        self.v_max = np.asarray(limits.max_velocity) * TARGET_LIMIT_FRACTION
        self.a_max = np.asarray(limits.max_acceleration) * TARGET_LIMIT_FRACTION
        self.j_max = np.asarray(limits.max_jerk)
        self._otg = ruckig.Ruckig(DOFS, self.dt)
        self._state_in = make_input(limits)
        self._state_in.synchronization = ruckig.Synchronization.Phase
        self._state_in.minimum_duration = self.dt
        self._rest_in = make_input(limits)
        self._rest_in.synchronization = ruckig.Synchronization.Phase
        self._rest_in.target_velocity = [0.0] * DOFS
        self._rest_in.target_acceleration = [0.0] * DOFS
        self._brake_in = make_input(limits)
        self._brake_in.control_interface = ruckig.ControlInterface.Velocity
        self._brake_in.synchronization = ruckig.Synchronization.No
        self._brake_in.target_velocity = [0.0] * DOFS
        self._brake_in.target_acceleration = [0.0] * DOFS
        self._vel_in = make_input(limits)
        self._vel_in.control_interface = ruckig.ControlInterface.Velocity
        self._vel_in.synchronization = ruckig.Synchronization.No
        # Reaching the velocity target sooner would be extrapolated with its
        # acceleration for the rest of the tick, past the velocity limit.
        self._vel_in.minimum_duration = self.dt
        self._glide_in = make_input(limits)
        self._glide_in.control_interface = ruckig.ControlInterface.Velocity
        self._glide_in.synchronization = ruckig.Synchronization.Time
        self._glide_in.target_acceleration = [0.0] * DOFS
        self._glide_in.minimum_duration = GLIDE_TICKS * self.dt

    def glide(self, state: State, velocity: Array) -> Step:
        """Plan toward ``velocity`` at zero acceleration, all coordinates arriving together.

        ``velocity`` is clipped to the limits; Ruckig's velocity interface does not
        hold them on the way, so the caller checks the state it flies.
        """
        gin = self._glide_in
        set_current(gin, state)
        v = np.clip(velocity, -self.v_max, self.v_max)
        gin.target_velocity = [float(x) for x in v]
        traj = calculate(self._otg, gin, "tracking (glide)")
        return Step(traj, "glide", traj.duration)

    def feasible(self, vel: Array, acc: Array) -> tuple[Array, Array]:
        """Clip a target velocity and acceleration to a state Ruckig accepts (a margin
        inside the limits: :func:`feasible_state`)."""
        return feasible_state(vel, acc, self.v_max, self.a_max, self.j_max)

    def pull(self, state: State, target: State) -> Array:
        """The velocity toward ``target`` (the state wanted one tick on): its own plus a
        proportional correction, clipped to the limits.

        The target is for one tick ahead: it is compared with where the present state
        would be then, or a steady lag of one tick remains.
        """
        coast = state[0] + state[1] * self.dt + 0.5 * state[2] * self.dt**2
        v, _ = self.feasible(target[1] + self.gain * (target[0] - coast), np.zeros(DOFS))
        return v

    def rest(self, state: State, pose: Array) -> Step:
        """Plan to stop at ``pose`` as fast as the limits allow."""
        set_current(self._rest_in, state)
        self._rest_in.target_position = [float(x) for x in pose]
        traj = calculate(self._otg, self._rest_in, "tracking (stop)")
        return Step(traj, "rest", traj.duration)

    def brake(self, state: State) -> Step:
        """Stop as fast as the limits allow, each coordinate on its own, wherever that ends."""
        set_current(self._brake_in, state)
        traj = calculate(self._otg, self._brake_in, "tracking (brake)")
        return Step(traj, "brake", traj.duration)

    def step(self, state: State, target: State) -> Step:
        """Plan this tick toward ``target`` (the state wanted one tick from now)."""
        tv, ta = self.feasible(target[1], target[2])
        inp = self._state_in
        set_current(inp, state)
        inp.minimum_duration = self.dt
        inp.target_position = [float(x) for x in target[0]]
        inp.target_velocity = [float(x) for x in tv]
        inp.target_acceleration = [float(x) for x in ta]
        traj = calculate(self._otg, inp, "tracking")
        if traj.duration <= self.jump_ticks * self.dt:
            return Step(traj, "state", traj.duration)
        planned = traj.duration
        # A small offset that cannot be closed within one tick often can be over a
        # few: aim at the target's state extrapolated that far ahead.
        h = (HORIZON_TICKS - 1) * self.dt
        hp = target[0] + target[1] * h + 0.5 * target[2] * h * h
        hv, ha = self.feasible(target[1] + target[2] * h, target[2])
        inp.minimum_duration = HORIZON_TICKS * self.dt
        inp.target_position = [float(x) for x in hp]
        inp.target_velocity = [float(x) for x in hv]
        inp.target_acceleration = [float(x) for x in ha]
        traj = calculate(self._otg, inp, "tracking (horizon)")
        if traj.duration <= (HORIZON_TICKS - 1 + self.jump_ticks) * self.dt:
            return Step(traj, "horizon", planned)
        # The target's own acceleration is fed forward so that, once the position
        # error has closed, the velocity plan follows the target without lag.
        vc = self.pull(state, (target[0], tv, ta))
        _, ac = self.feasible(vc, ta)
        vin = self._vel_in
        set_current(vin, state)
        vin.target_velocity = [float(x) for x in vc]
        vin.target_acceleration = [float(x) for x in ac]
        traj = calculate(self._otg, vin, "tracking (velocity)")
        # Ruckig's velocity interface does not enforce the velocity limit on the
        # way; a state from which overshooting it is inevitable is refused, and
        # the tick stops toward the target instead (the position interface does).
        _, v1, a1 = traj.at_time(self.dt)
        reach = np.abs(np.asarray(v1)) + np.square(a1) / (2.0 * self.j_max)
        if (reach > self.v_max / TARGET_LIMIT_FRACTION).any():
            return Step(self.rest(state, target[0]).traj, "rest", planned)
        return Step(traj, "velocity", planned)
