"""Pre-flight: the whole trajectory, sampled at the tick rate, through IK and the
workspace check (and the actuators' top speed when given) before anything moves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hil.errors import WorkspaceError
from hil.geometry import Platform
from hil.kinematics import pose_jacobian
from hil.workspace import evaluate, violations
from trajectories.trajectory import PoseTrajectory

Array = npt.NDArray[np.float64]

_DISPLAY = {  # quantity -> (scale, unit) for one-line reports
    "m": (1000.0, "mm"),
    "m/s": (1000.0, "mm/s"),
    "deg": (1.0, "°"),
    "": (1.0, ""),
}
_UNITS = {
    "stroke_min": "m",
    "stroke_max": "m",
    "base_cone": "deg",
    "platform_cone": "deg",
    "condition": "",
    "leg_speed": "m/s",
}


def _fmt(value: float, unit: str) -> str:
    scale, shown = _DISPLAY[unit]
    return f"{value * scale:.2f}{' ' if shown and shown != '°' else ''}{shown}"


@dataclass(frozen=True)
class PreflightViolation:
    time_s: float
    leg: int | None  # 1..6, None for the platform as a whole (condition number)
    quantity: str
    value: float
    limit: float
    overshoot: float  # how far past the limit, > 0
    unit: str
    segment: str | None

    def describe(self) -> str:
        who = f"leg {self.leg}" if self.leg is not None else "platform"
        where = f" in '{self.segment}'" if self.segment else ""
        return (
            f"t = {self.time_s:.3f} s{where}: {who} {self.quantity} = "
            f"{_fmt(self.value, self.unit)} (limit {_fmt(self.limit, self.unit)}, "
            f"over by {_fmt(self.overshoot, self.unit)})"
        )

    def describe_short(self) -> str:
        who = f"leg {self.leg}" if self.leg is not None else "platform"
        return (f"{who} {self.quantity} {_fmt(self.value, self.unit)} at t = {self.time_s:.3f} s "
                f"(over by {_fmt(self.overshoot, self.unit)})")


@dataclass(frozen=True)
class PreflightReport:
    name: str
    duration_s: float
    rate_hz: float
    samples: int
    first: PreflightViolation | None
    margins: dict[str, float]  # smallest margin over the trajectory, per quantity (SI, deg)
    peak_leg_speed_m_s: float
    # Per quantity past its limit anywhere, the tick and leg furthest past it: the first
    # tick over says where it starts, this says how much has to change for it to fit.
    worst: tuple[PreflightViolation, ...] = ()

    @property
    def ok(self) -> bool:
        return self.first is None

    def describe(self) -> str:
        if self.first is not None:
            worst = "; ".join(w.describe_short() for w in self.worst)
            return f"{self.name}: refused: {self.first.describe()}" + (f"; worst: {worst}" if worst else "")
        margins = ", ".join(f"{k} {_fmt(v, _UNITS[k])}" for k, v in self.margins.items())
        return (
            f"{self.name}: ok, {self.samples} ticks over {self.duration_s:.3f} s at "
            f"{self.rate_hz:g} Hz; smallest margins: {margins}"
        )


def check(
    trajectory: PoseTrajectory,
    platform: Platform,
    rate_hz: float,
    *,
    max_leg_speed_m_s: float | None = None,
) -> PreflightReport:
    """Every tick (and the end) through the workspace; the first violation in time."""
    times = trajectory.tick_times(rate_hz)
    poses, vels, _ = trajectory.sample_many(times)
    report = evaluate(platform, poses)
    margins = report.min_margins()
    _, jac = pose_jacobian(platform, poses)
    leg_speed = np.abs(np.einsum("nij,nj->ni", jac, vels))
    peak = float(leg_speed.max())
    candidates: list[PreflightViolation] = []
    first = violations(report, first_only=True)
    if first:
        v = first[0]
        t = float(times[v.index])
        candidates.append(
            PreflightViolation(t, v.leg, v.quantity, v.value, v.limit, -v.margin, _UNITS[v.quantity],
                               _label(trajectory, t))
        )
    if max_leg_speed_m_s is not None:
        speed_margin = max_leg_speed_m_s - leg_speed
        margins["leg_speed"] = float(speed_margin.min())
        over = np.argwhere(speed_margin < 0)
        if over.size:
            row, leg = (int(x) for x in over[0])
            t = float(times[row])
            candidates.append(
                PreflightViolation(t, leg + 1, "leg_speed", float(leg_speed[row, leg]),
                                   max_leg_speed_m_s, float(-speed_margin[row, leg]), "m/s",
                                   _label(trajectory, t))
            )
    earliest = min(candidates, key=lambda c: c.time_s) if candidates else None
    worst: list[PreflightViolation] = []
    if earliest is not None:
        values = report.values()
        for qty, m in report.margins.items():
            worst += _worst_of(trajectory, times, qty, m, values[qty], report.limits[qty], _UNITS[qty])
        if max_leg_speed_m_s is not None:
            worst += _worst_of(trajectory, times, "leg_speed", max_leg_speed_m_s - leg_speed, leg_speed,
                               max_leg_speed_m_s, "m/s")
    return PreflightReport(trajectory.name, trajectory.duration_s, rate_hz, len(times), earliest,
                           margins, peak, tuple(worst))


def _worst_of(trajectory: PoseTrajectory, times: Array, quantity: str, margin: Array, value: Array,
              limit: float, unit: str) -> list[PreflightViolation]:
    """The tick (and leg) with the most negative margin, if any is negative."""
    at = np.unravel_index(int(np.argmin(margin)), margin.shape)
    if margin[at] >= 0:
        return []
    row = int(at[0])
    leg = int(at[1]) + 1 if margin.ndim == 2 else None
    t = float(times[row])
    return [PreflightViolation(t, leg, quantity, float(value[at]), limit, float(-margin[at]), unit,
                               _label(trajectory, t))]


def _label(trajectory: PoseTrajectory, t: float) -> str | None:
    seg = trajectory.segment_at(t)
    return seg.label if seg else None


def require_ok(
    trajectory: PoseTrajectory,
    platform: Platform,
    rate_hz: float,
    *,
    max_leg_speed_m_s: float | None = None,
) -> PreflightReport:
    """The report, or WorkspaceError (exit 3) with its one line."""
    report = check(trajectory, platform, rate_hz, max_leg_speed_m_s=max_leg_speed_m_s)
    if not report.ok:
        raise WorkspaceError(report.describe())
    return report
