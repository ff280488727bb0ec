"""Per-tick telemetry (``telemetry.csv``) and the running statistics behind ``summary.json``.

Columns (README, "Telemetry"): the commanded pose and legs, the PWM pulses,
the measured legs and the pose FK finds for them, lateness, and extras: the
run phase, skipped deadlines, measured forces where the backend has them,
and the twin's own measurement of the top's pose where there is one.
"""

from __future__ import annotations

import csv
import io
import math
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any

POSE = ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")
LEGS = tuple(range(1, 7))

COLUMNS: tuple[str, ...] = (
    "t_s",
    *(f"cmd_{p}" for p in POSE),
    *(f"cmd_leg{i}_m" for i in LEGS),
    *(f"pwm{i}_us" for i in LEGS),
    *(f"meas_leg{i}_m" for i in LEGS),
    *(f"meas_{p}" for p in POSE),
    "late_ms",
    # extras
    "phase",
    "skipped",
    "sent_late_ms",
    "stale_legs",  # legs with no fresh reading this tick (their meas_leg columns are empty)
    *(f"cmd_stroke{i}_m" for i in LEGS),
    *(f"cmd_leg_speed{i}_m_s" for i in LEGS),
    *(f"force{i}_n" for i in LEGS),
    *(f"body_{p}" for p in POSE),
    # the rest of each frame's servo command (hil.pwm): screw angle and PWM duty
    *(f"motor{i}_deg" for i in LEGS),
    *(f"duty{i}" for i in LEGS),
)


# ``--telemetry slim``: what a long soak needs to account for every setpoint, at a
# tenth of the size (an hour at 1 kHz in full would be gigabytes).
SLIM: tuple[str, ...] = ("t_s", "late_ms", "phase", "skipped", *(f"cmd_stroke{i}_m" for i in LEGS))
_SLIM_INDEX = tuple(COLUMNS.index(c) for c in SLIM)
_EXACT = frozenset(COLUMNS.index(f"cmd_stroke{i}_m") for i in LEGS)
_EXACT_SLIM = frozenset(SLIM.index(f"cmd_stroke{i}_m") for i in LEGS)


class TelemetryWriter:
    """Writes rows as they come; ``None`` or NaN becomes an empty cell."""

    def __init__(self, path: Path | None, slim: bool = False) -> None:
        self._fh: io.TextIOWrapper | None = None
        self.rows = 0
        self.slim = slim
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = path.open("w", newline="", encoding="utf-8", buffering=1 << 16)
            self._csv = csv.writer(self._fh)
            self._csv.writerow(SLIM if slim else COLUMNS)

    def write(self, values: Sequence[Any]) -> None:
        self.rows += 1
        if self._fh is None:
            return
        exact = _EXACT_SLIM if self.slim else _EXACT
        if self.slim:
            values = [values[i] for i in _SLIM_INDEX]
        # The strokes sent keep every digit: soaks account for them to the drive count.
        self._csv.writerow(["" if v is None or (isinstance(v, float) and math.isnan(v))
                            else ((repr(v) if k in exact else f"{v:.9g}") if isinstance(v, float)
                                  else v) for k, v in enumerate(values)])

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


class TrackingError:
    """Measured pose against the command ``latency_s`` earlier (interpolated between ticks)."""

    def __init__(self, latency_s: float) -> None:
        self.latency_s = latency_s
        self._history: deque[tuple[float, Sequence[float]]] = deque()
        self.max_mm = 0.0
        self.max_deg = 0.0
        self.max_raw_mm = 0.0
        # Per phase (ramp-in, run, park, ...): the ramp-in from home runs every leg at top
        # speed and sets the run's overall maximum, which says nothing about the trajectory.
        self.by_phase: dict[str, dict[str, float]] = {}

    def add(self, t_s: float, cmd: Sequence[float], meas: Sequence[float] | None,
            phase: str = "") -> None:
        self._history.append((t_s, cmd))
        ref = self._at(t_s - self.latency_s)  # also drops what is older: bounded however long
        if meas is None:
            return
        raw = math.dist(cmd[:3], meas[:3]) * 1000.0
        self.max_raw_mm = max(self.max_raw_mm, raw)
        if ref is None:
            return
        mm = math.dist(ref[:3], meas[:3]) * 1000.0
        deg = math.degrees(max(abs(_wrap(a - b)) for a, b in zip(ref[3:], meas[3:], strict=True)))
        self.max_mm = max(self.max_mm, mm)
        self.max_deg = max(self.max_deg, deg)
        if phase:
            m = self.by_phase.setdefault(phase, {"mm": 0.0, "deg": 0.0})
            m["mm"] = max(m["mm"], mm)
            m["deg"] = max(m["deg"], deg)

    def _at(self, t: float) -> Sequence[float] | None:
        h = self._history
        while len(h) > 2 and h[1][0] <= t:
            h.popleft()
        if not h or t < h[0][0] - 1e-12:
            return None
        if len(h) == 1 or t <= h[0][0]:
            return h[0][1]
        (t0, a), (t1, b) = h[0], h[1]
        if t >= t1:
            return b
        w = (t - t0) / (t1 - t0)
        return [x + w * (y - x) for x, y in zip(a, b, strict=True)]


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
