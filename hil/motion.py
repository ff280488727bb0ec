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

from hil.config import Config
from hil.errors import InputError
from hil.geometry import Platform
from trajectories.planner import plan_move
from trajectories.trajectory import PoseTrajectory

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
RETURN_SPEED_MARGIN = 1.05


def plan_return(
    state: State, config: Config, platform: Platform, t_s: float, rate_hz: float
) -> PlannedMotion | None:
    """A controlled stop from the present command state: level out, then descend to home.

    First to (0, 0, z, 0, 0, 0) at the present height (at least RETURN_MIN_Z_M),
    then straight down to home, both jerk-limited. The whole path is checked
    against the workspace before it is used; None if it would leave it.
    """
    from trajectories import preflight

    pose, vel, acc = (np.asarray(x, dtype=np.float64) for x in state)
    zero = np.zeros(6)
    level = zero.copy()
    level[2] = max(float(pose[2]), RETURN_MIN_Z_M)
    phases: list[Phase] = []
    t = t_s
    if _far(pose, level) or _far(vel, zero) or _far(acc, zero):
        first = plan_move(pose, vel, acc, level, config.planner, rate_hz=rate_hz, label="level",
                          platform=platform)
        phases.append(Phase("return", t, first))
        t += first.duration_s
    down = plan_move(level, zero, zero, zero, config.planner, rate_hz=rate_hz, label="descend",
                     platform=platform)
    phases.append(Phase("return", t, down))
    for ph in phases:
        # Braking from motion can ask a leg for a hair over its top speed (the actuator just
        # lags a few µm); holding still instead would be the harder stop, so allow 5 %.
        if not preflight.check(ph.trajectory, platform, rate_hz,
                               max_leg_speed_m_s=RETURN_SPEED_MARGIN * config.actuator.max_speed_m_s).ok:
            return None
    return PlannedMotion("return", phases)
