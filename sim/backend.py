"""``SimBackend``: the twin behind the backend seam, in lockstep with command time.

Each ``write`` records the tick's absolute strokes in the shaper and advances
the physics to the tick's time; ``read`` reports what the twin measured there.
The physics never runs ahead of command time, so whether the run loop paces
the ticks in real time or as fast as it can (``--clock sim``), simulated time
is command time (to within one physics step, without drift).

Options (:class:`SimOptions`): ``gui`` (PyBullet's window; needs a display),
``snapshot_dir`` (PNG pictures at enable and disable), ``physics_hz`` (overrides
``[sim] physics_hz``), ``rate_hz`` (the run's tick rate).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hil.backends.base import Backend, Feedback, Setpoint, State, option_flag, option_number, options_from
from hil.config import Config
from hil.errors import BackendError
from hil.geometry import Platform
from hil.kinematics import ik_one
from sim.shaping import LATENCY_PERIODS, CommandShaper
from sim.twin import Twin

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SimOptions:
    gui: bool = False
    snapshot_dir: str | None = None
    physics_hz: float | None = None  # None: [sim] physics_hz
    rate_hz: float | None = None  # None: [scheduler] rate_hz
    clock: str = "wall"  # given to every backend by the run commands; the twin follows command time

    def __post_init__(self) -> None:
        object.__setattr__(self, "gui", option_flag("sim", "gui", self.gui))
        for key in ("physics_hz", "rate_hz"):
            v = getattr(self, key)
            if v is not None:
                object.__setattr__(self, key, option_number("sim", key, v))


class SimBackend(Backend):
    """The PyBullet twin as a backend (registry name ``sim``)."""

    name = "sim"

    def __init__(self, config: Config, platform: Platform,
                 options: Mapping[str, Any] | SimOptions = SimOptions()) -> None:
        self.config = config
        self.platform = platform
        self.options = opts = options_from(SimOptions, self.name, options)
        self.gui = opts.gui
        self.snapshot_dir = Path(opts.snapshot_dir) if opts.snapshot_dir else None
        self.physics_hz = opts.physics_hz if opts.physics_hz is not None else float(config.sim.physics_hz)
        self.period_s = 1.0 / (opts.rate_hz if opts.rate_hz is not None else config.scheduler.rate_hz)
        self.twin: Twin | None = None
        self.shaper: CommandShaper | None = None
        self._offset_s: float | None = None  # command time minus physics time
        self._wall_s = 0.0
        self._reads = 0
        self._max_gap_m = 0.0
        self._gap_warnings = 0
        self._max_closure_m = 0.0
        self._sat_seen = np.zeros(6, dtype=np.int64)
        self._snapshots: list[str] = []
        self._final: dict[str, Any] | None = None

    # -- lifecycle --------------------------------------------------------------

    def _connect(self) -> None:
        try:
            self.twin = Twin(self.config, self.platform, physics_hz=self.physics_hz, gui=self.gui)
        except BackendError:
            raise
        except Exception as exc:  # pybullet raises plain errors for a failed load
            raise BackendError(f"sim: cannot build the twin: {exc}") from exc

    def _need_twin(self) -> Twin:
        if self.twin is None:
            raise BackendError("sim: not connected")
        return self.twin

    def _enable(self) -> Feedback:
        twin = self._need_twin()
        # The actuators hold where they are; the shaper starts there at rest.
        here = twin.strokes_m()
        twin.set_targets(here)
        self.shaper = CommandShaper(self.period_s, self.config.sim.interpolation, here)
        self._offset_s = None
        self._snapshot("start")
        return self._read(twin.time_s)

    def _write(self, setpoint: Setpoint) -> None:
        twin = self._need_twin()
        assert self.shaper is not None  # made by _enable
        stroke = np.asarray(setpoint.stroke_m, dtype=np.float64)
        if self._offset_s is None:
            self._offset_s = setpoint.t_s - twin.time_s
        self.shaper.add(setpoint.t_s, stroke)
        shaper, offset = self.shaper, self._offset_s
        t0 = time.perf_counter()
        twin.advance_to(setpoint.t_s - offset, lambda t: shaper.evaluate(t + offset), exact=True)
        self._wall_s += time.perf_counter() - t0

    def _read(self, t_s: float) -> Feedback:
        # Stamped with the physics time the twin reached (the last setpoint's, less at most
        # a physics step when the rates do not divide), not with the tick's.
        twin = self._need_twin()
        strokes = twin.strokes_m()
        forces = twin.forces_n()
        known = twin.forces_known()
        new_sat = twin.saturation_steps - self._sat_seen
        for leg in np.flatnonzero((new_sat > 0) & (self._sat_seen == 0)):
            log.warning("sim: leg %d saturated at %.0f N", leg + 1, twin.max_force_n)
        self._sat_seen = twin.saturation_steps.copy()
        status = tuple(
            "saturated" if new_sat[i] > 0 else ("at_stop" if not known[i] else "ok")
            for i in range(6)
        )
        pose = twin.platform_pose()
        gap = twin.constraint_gap_m()
        self._max_gap_m = max(self._max_gap_m, gap)
        if gap > self.config.sim.gap_warn_m:
            if self._gap_warnings == 0:
                log.warning("sim: constraint gap %.4f mm exceeds the warning level", gap * 1e3)
            self._gap_warnings += 1
        # The body's pose through the kinematics must give back the joints' lengths:
        # the twin checks the kinematics rather than assuming them.
        lengths = ik_one(self.platform, [float(v) for v in pose])
        closure = float(np.max(np.abs(np.asarray(lengths) - (self.platform.home_leg_m + strokes))))
        self._max_closure_m = max(self._max_closure_m, closure)
        tracking = float(np.max(np.abs(strokes - twin.goals_m())))
        self._reads += 1
        offset = self._offset_s if self._offset_s is not None else 0.0
        return Feedback(
            t_s=twin.time_s + offset,
            stroke_m=tuple(float(v) for v in strokes),
            forces_n=tuple(float(forces[i]) if known[i] else None for i in range(6)),
            pose=tuple(float(v) for v in pose),
            status=status,
            extra={
                "constraint_gap_m": gap,
                "tracking_error_m": tracking,
                "kinematic_closure_m": closure,
                "saturated_legs": float(int((new_sat > 0).sum())),
                "physics_time_s": twin.time_s,
            },
        )

    def _disable(self, was: State) -> None:
        if self.twin is None or was is not State.ENABLED:
            return
        # Lead screws are self-locking: the legs stay where they are.
        self.twin.set_targets(self.twin.strokes_m())
        self._snapshot("end")

    def _close(self) -> None:
        twin, self.twin = self.twin, None
        if twin is not None:
            self._final = self._summary_of(twin)
            twin.close()

    # -- reporting ----------------------------------------------------------------

    def latency_s(self, period_s: float) -> float:
        """The shaping latency (2 periods for ``bspline``, 1 ``linear``, 0 ``hold``).

        The servo adds none: it lands on each shaped goal within the step. A
        reading is of the physics time in ``Feedback.t_s``, which trails the
        tick by less than one physics step when the rates do not divide.
        """
        self._require_period(period_s, self.period_s)  # the shaper: its own period
        return LATENCY_PERIODS[self.config.sim.interpolation] * period_s

    def _snapshot(self, tag: str) -> None:
        if self.snapshot_dir is None or self.twin is None:
            return
        self._snapshots.append(self.twin.snapshot_in(self.snapshot_dir, tag, "sim"))

    def _summary_of(self, twin: Twin) -> dict[str, Any]:
        sat = twin.saturation_steps
        sim_s = twin.time_s
        return {
            "backend": "sim",
            **twin.figures(),
            "interpolation": self.config.sim.interpolation,
            "shaping_latency_s": self.shaper.latency_s if self.shaper else None,
            "physics_wall_s": self._wall_s,
            "real_time_factor": sim_s / self._wall_s if self._wall_s > 0 else None,
            "max_constraint_gap_m": self._max_gap_m,
            "gap_warnings": self._gap_warnings,
            "max_kinematic_closure_m": self._max_closure_m,
            "saturated": bool((sat > 0).any()),
            "snapshots": list(self._snapshots),
        }

    def summary(self) -> dict[str, Any]:
        if self.twin is not None:
            return self._summary_of(self.twin)
        return dict(self._final) if self._final is not None else {"backend": "sim"}
