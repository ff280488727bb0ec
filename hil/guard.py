"""The workspace guard: the last step before any backend.

It checks the setpoint that is about to be sent (the stroke values
themselves, not the pose they came from, so no upstream bug can slip past)
and the joint cones and condition number of the pose. Nothing outside the
limits is ever passed on: a violation raises :class:`GuardViolation` and the
run loop stops in a controlled way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from hil.errors import WorkspaceError
from hil.geometry import Platform
from hil.workspace import STROKE_TOLERANCE_M, Violation, first_violation_one


class GuardViolation(WorkspaceError):
    def __init__(self, t_s: float, violation: Violation) -> None:
        super().__init__(f"guard at t={t_s:.3f} s: {violation.describe()}; nothing sent")
        self.t_s = t_s
        self.violation = violation


class Guard:
    def __init__(self, platform: Platform) -> None:
        self.platform = platform
        self.refused = 0
        self.checked = 0

    def check(self, t_s: float, pose: Sequence[float], stroke_m: Sequence[float]) -> None:
        """Raise GuardViolation unless every value is finite and inside every limit."""
        self.checked += 1
        lo = -STROKE_TOLERANCE_M
        hi = self.platform.stroke_m + STROKE_TOLERANCE_M
        if len(stroke_m) != 6:
            self._refuse(t_s, Violation(0, None, "setpoint_size", float(len(stroke_m)), 6.0, -1.0, ""))
        for i, s in enumerate(stroke_m):
            if not math.isfinite(s):
                self._refuse(t_s, Violation(0, i + 1, "stroke_finite", s, 0.0, -math.inf, "m"))
            if s < lo:
                self._refuse(t_s, Violation(0, i + 1, "stroke_min", s, 0.0, s, "m"))
            if s > hi:
                v = Violation(0, i + 1, "stroke_max", s, self.platform.stroke_m,
                              self.platform.stroke_m - s, "m")
                self._refuse(t_s, v)
        if not all(math.isfinite(v) for v in pose):
            self._refuse(t_s, Violation(0, None, "pose_finite", math.nan, 0.0, -math.inf, ""))
        found = first_violation_one(self.platform, list(pose))
        if found is not None:
            self._refuse(t_s, found)

    def _refuse(self, t_s: float, v: Violation) -> None:
        self.refused += 1
        raise GuardViolation(t_s, v)
