"""What every fault scenario shares: the result row, telemetry read-back, limits, child env."""

from __future__ import annotations

import csv
import math
import os
import socket
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

CLI = [sys.executable, "-m", "hil.cli"]
INJECT_AT_S = 3.0  # into the trajectory's timeline (ramp-in included)
HOME_TOL_M = 1e-6
# Float noise of IK at the end stops (~1e-13 m) is not an excursion; the drives' unit is
# 1 um. The run loop's own count uses the same tolerance.
LIMIT_TOL_M = 1e-9


@dataclass
class Result:
    name: str
    fault: str
    expected: str
    observed: str = ""
    ok: bool = False
    time_to_safe_s: float | None = None
    safe_state: str = ""
    limit_violations: int | None = None
    max_outside_m: float | None = None
    exit_code: int | None = None
    stopped_by: str | None = None
    checks: dict[str, bool] = field(default_factory=dict)
    detail: list[str] = field(default_factory=list)
    skipped: str | None = None
    wall_s: float = 0.0
    faults: list[str] = field(default_factory=list)  # the run's own, from its summary
    fault_records: list[dict[str, Any]] = field(default_factory=list)  # the same, as fields
    host_reruns: list[str] = field(default_factory=list)  # attempts the host stopped, why

    def finish(self, **checks: bool) -> Result:
        self.checks.update(checks)
        self.ok = bool(self.checks) and all(self.checks.values())
        return self

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


# -- telemetry ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Row:
    t_s: float
    phase: str
    stroke_m: tuple[float, ...]


def read_telemetry(path: Path) -> list[Row]:
    if not path.exists():
        return []
    rows = []
    with path.open(newline="") as fh:
        for r in csv.DictReader(fh):
            try:
                rows.append(Row(float(r["t_s"]), r.get("phase", ""),
                                tuple(float(r[f"cmd_stroke{i}_m"]) for i in range(1, 7))))
            except (KeyError, TypeError, ValueError):
                break  # a row cut short by a killed writer: the rows before it stand
    return rows


def max_outside_m(rows: list[Row], stroke_m: float) -> float:
    """The largest distance beyond ``LIMIT_TOL_M`` of any stroke sent outside ``[0, stroke]``
    (0.0: none)."""
    worst = 0.0
    for r in rows:
        for s in r.stroke_m:
            if not math.isfinite(s):
                return math.inf
            worst = max(worst, -s - LIMIT_TOL_M, s - stroke_m - LIMIT_TOL_M)
    return worst


def at_home(rows: list[Row]) -> bool:
    return bool(rows) and all(abs(s) <= HOME_TOL_M for s in rows[-1].stroke_m)


def record_limits(res: Result, rows: list[Row], summary: dict[str, Any] | None, stroke_m: float) -> None:
    res.max_outside_m = max_outside_m(rows, stroke_m) if rows else None
    if summary is not None:
        res.limit_violations = summary.get("limit_violations")
        res.exit_code = summary.get("exit_code")
        res.stopped_by = summary.get("stopped_by")
        res.faults = list(summary.get("faults", []))
        res.fault_records = list(summary.get("fault_records", []))
        res.detail += [f"fault: {f}" for f in res.faults]
        res.detail += [f"event: {e}" for e in summary.get("events", [])]


def limits_ok(res: Result) -> dict[str, bool]:
    return {"limit_violations == 0": res.limit_violations == 0,
            "nothing sent outside [0, stroke]": res.max_outside_m == 0.0}


# -- lockstep scenarios (in this process) ------------------------------------------------------



def child_env() -> dict[str, str]:
    root = str(Path(__file__).resolve().parents[2])
    pp = os.environ.get("PYTHONPATH")
    return dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=root + (os.pathsep + pp if pp else ""))


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


