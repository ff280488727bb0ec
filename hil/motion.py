"""Where each tick's target comes from: a planned trajectory in phases, or a live source.

A planned run is ramp-in (from wherever the platform is to the trajectory's
start), the trajectory itself, then park (back to home, fully retracted), all
jerk-limited, so every run starts and ends at rest on the actuators' stops.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt
import ruckig

from hil.config import Config
from hil.errors import InputError
from hil.geometry import Platform
from trajectories import preflight
from trajectories.planner import (
    DOFS,
    at_rest,
    calculate,
    check_rate,
    finite_vector,
    make_input,
    plan_move,
    set_current,
)
from trajectories.trajectory import Piece, PoseTrajectory, Segment

Array = npt.NDArray[np.float64]
State = tuple[Array, Array, Array]

# Below this distance (m or rad) the platform is already where a phase starts.
AT_POSE = 1e-6


class MotionSource(Protocol):
    name: str

    def sample(self, t_s: float) -> State:
        """Target pose, velocity and acceleration at run time ``t_s``."""
        ...

    def phase(self, t_s: float) -> str: ...

    def finished(self, t_s: float) -> bool: ...


@dataclass(frozen=True)
class Phase:
    name: str
    start_s: float
    trajectory: PoseTrajectory

    @property
    def end_s(self) -> float:
        return self.start_s + self.trajectory.duration_s


class PlannedMotion:
    def __init__(self, name: str, phases: Sequence[Phase]) -> None:
        self.name = name
        self.phases = list(phases)
        self.duration_s = self.phases[-1].end_s if self.phases else 0.0
        self._ends = [ph.end_s for ph in self.phases]

    def _phase_at(self, t_s: float) -> Phase:
        i = bisect.bisect_right(self._ends, t_s)
        return self.phases[min(i, len(self.phases) - 1)]

    def sample(self, t_s: float) -> State:
        ph = self._phase_at(t_s)
        return ph.trajectory.sample(t_s - ph.start_s)

    def phase(self, t_s: float) -> str:
        return self._phase_at(t_s).name

    def finished(self, t_s: float) -> bool:
        return t_s >= self.duration_s - 1e-12

    def trajectories(self) -> list[PoseTrajectory]:
        """Each distinct trajectory once (a repeated one is one object in several phases)."""
        seen: dict[int, PoseTrajectory] = {}
        for p in self.phases:
            seen.setdefault(id(p.trajectory), p.trajectory)
        return list(seen.values())


def _far(a: Array, b: Array) -> bool:
    return bool(np.max(np.abs(np.asarray(a) - np.asarray(b))) > AT_POSE)


def plan_run(
    main: PoseTrajectory,
    config: Config,
    platform: Platform,
    start_pose: Array,
    *,
    rate_hz: float,
    park: bool = True,
    repeat: int = 1,
) -> PlannedMotion:
    """Ramp-in from ``start_pose`` (at rest), the trajectory ``repeat`` times, then park at home.

    Repeating needs the trajectory to end where it starts, at rest (every named one does).
    """
    phases: list[Phase] = []
    t = 0.0
    zero = np.zeros(6)
    first, _, _ = main.start_state
    if _far(start_pose, first):
        ramp = plan_move(start_pose, zero, zero, first, config.planner, rate_hz=rate_hz, platform=platform,
                         label="ramp-in")
        phases.append(Phase("ramp-in", t, ramp))
        t += ramp.duration_s
    if repeat > 1 and (_far(main.start_state[0], main.end_state[0])
                       or _far(main.end_state[1], zero) or _far(main.end_state[2], zero)):
        raise InputError(f"{main.name}: cannot repeat a trajectory that does not end where it starts")
    for _ in range(max(1, repeat)):
        phases.append(Phase("run", t, main))
        t += main.duration_s
    last, _, _ = main.end_state
    home = np.zeros(6)
    if park and _far(last, home):
        back = plan_move(last, zero, zero, home, config.planner, rate_hz=rate_hz, label="park",
                         platform=platform)
        phases.append(Phase("park", t, back))
    return PlannedMotion(main.name, phases)


# Rotations are undone above this height before descending: at home every leg is at its
# retracted stop, so descending while still rotated would pull some legs below it.
RETURN_MIN_Z_M = 0.02


def plan_brake(state: State, config: Config, rate_hz: float) -> PoseTrajectory:
    """The quickest jerk-limited stop from ``state``: velocity and acceleration to zero,
    wherever that ends, within the planner's pose limits.

    Ruckig's velocity interface with phase synchronization: where the state's velocity and
    acceleration are in line (any planned move) every coordinate slows in proportion, so the
    legs slow in proportion too and none runs faster than it already was, plus what braking
    from an acceleration must add (a²/2j). Elsewhere (a tracked path) Ruckig falls back to
    time synchronization. Stopping short of the trajectory's next target, not steering back
    toward a level pose while still moving, is what keeps the legs within their speed: that
    steering once asked a leg for 10 % over it.
    """
    dt = check_rate(rate_hz)
    inp = make_input(config.planner)
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.synchronization = ruckig.Synchronization.Phase
    inp.duration_discretization = ruckig.DurationDiscretization.Discrete
    set_current(inp, (finite_vector(state[0], "brake start pose"),
                      finite_vector(state[1], "brake start velocity"),
                      finite_vector(state[2], "brake start acceleration")))
    inp.target_velocity = [0.0] * DOFS
    inp.target_acceleration = [0.0] * DOFS
    traj = calculate(ruckig.Ruckig(DOFS, dt), inp, "brake")
    return PoseTrajectory("brake", [Piece(0.0, traj.duration, traj)],
                          [Segment(0.0, traj.duration, "brake", "move")], rate_hz)


def _moving(state: State) -> bool:
    return not at_rest((np.asarray(state[0]), np.asarray(state[1]), np.asarray(state[2])))


def plan_return(
    state: State, config: Config, platform: Platform, t_s: float, rate_hz: float
) -> PlannedMotion | None:
    """A controlled stop from the command state at ``t_s``: brake, level out, descend to home.

    From motion, first :func:`plan_brake` to rest; then, from rest, to
    (0, 0, z, 0, 0, 0) at that height (at least RETURN_MIN_Z_M) and straight down
    to home: straight lines held to the planner's leg limits. Every part is
    checked against the workspace and the actuators' top speed before it is used;
    None if any would leave them. The first tick after ``t_s`` is one tick on
    along the brake, so the command's velocity and acceleration carry straight on.
    """
    zero = np.zeros(6)
    pose = np.asarray(state[0], dtype=np.float64)
    phases: list[Phase] = []
    t = t_s
    if _moving(state):
        brake = plan_brake(state, config, rate_hz)
        phases.append(Phase("return", t, brake))
        t += brake.duration_s
        pose = brake.end_state[0]
    level = zero.copy()
    level[2] = max(float(pose[2]), RETURN_MIN_Z_M)
    if _far(pose, level):
        first = plan_move(pose, zero, zero, level, config.planner, rate_hz=rate_hz, label="level",
                          platform=platform)
        phases.append(Phase("return", t, first))
        t += first.duration_s
    down = plan_move(level, zero, zero, zero, config.planner, rate_hz=rate_hz, label="descend",
                     platform=platform)
    phases.append(Phase("return", t, down))
    speed = config.actuator.max_speed_m_s
    if not all(preflight.check(ph.trajectory, platform, rate_hz, max_leg_speed_m_s=speed).ok
               for ph in phases):
        return None
    return PlannedMotion("return", phases)


def plan_stop(state: State, config: Config, platform: Platform, t_s: float,
              rate_hz: float) -> PlannedMotion | None:
    """The last resort when no return home from ``state`` keeps the limits: the brake alone,
    checked against the workspace only (a leg may be asked for more than its speed and lag);
    None if even that would leave the workspace."""
    brake = plan_brake(state, config, rate_hz)
    if not preflight.check(brake, platform, rate_hz).ok:
        return None
    return PlannedMotion("return", [Phase("return", t_s, brake)])
