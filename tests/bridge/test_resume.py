"""Riding through a host stall: the planned motion's clock pauses for it and then restarts
on a ramp, so the path is continuous and the legs take it up again within their limits;
a stall past max_stall_s still returns home."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from hil.backends import create_backend
from hil.clock import SteppedClock
from hil.config import Config
from hil.errors import EXIT_FAULT, EXIT_OK
from hil.geometry import Platform
from hil.motion import PlannedMotion, plan_run
from hil.runloop import Runner, _Resume
from trajectories import library

RATE = 50.0
PERIOD = 1.0 / RATE


def _run(config: Config, platform: Platform, out: Path, stalls: dict[int, float]) -> tuple[dict, np.ndarray]:  # type: ignore[type-arg]
    traj = library.build("spiral", config, platform)
    clock = SteppedClock()

    def source(start: np.ndarray) -> PlannedMotion:
        return plan_run(traj, config, platform, start, rate_hz=RATE)

    def hook(k: int, _t: float) -> None:
        if k in stalls:
            clock.advance(stalls[k])  # the host held the process this long

    r = Runner(config, platform, create_backend("mirror", config, platform), clock, source,
               out_dir=out, on_tick=hook, clock_name="sim").run()
    with (out / "telemetry.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    data = np.array([[float(row["t_s"])] + [float(row[f"cmd_stroke{i}_m"]) for i in range(1, 7)]
                     for row in rows])
    return {"exit": r.exit_code, **r.summary}, data


def _derivatives(data: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per leg, by differences over the ticks' own times (a stall is a long tick)."""
    t, x = data[:, 0], data[:, 1:]
    dt = np.diff(t)[:, None]
    v = np.diff(x, axis=0) / dt
    a = np.diff(v, axis=0) / dt[1:]
    j = np.diff(a, axis=0) / dt[2:]
    return v, a, j


@pytest.mark.parametrize("stall_s", [0.01, 0.03, 0.05, 0.07, 0.09])
def test_a_stall_pauses_the_path_and_resumes_within_the_limits(
        config: Config, platform: Platform, tmp_path: Path, stall_s: float) -> None:
    base, ref = _run(config, platform, tmp_path / "ref", {})
    stalls = {k: stall_s for k in range(150, 900, 75)}  # every 1.5 s, mid-spiral
    s, data = _run(config, platform, tmp_path / "held", stalls)
    assert s["exit"] == EXIT_OK and s["faults"] == [] and s["limit_violations"] == 0
    # The path is the same path, later: the run ends later by the stalls and the ramps.
    # Held past the next deadline, a stall skips one or more and the clock waits for it; a
    # shorter one is lateness only (the setpoint goes out late, on the same timeline).
    skipped = s["skipped"]
    assert s["resumes"]["after_stalls"] == (len(stalls) if stall_s > 2 * PERIOD else 0)
    assert s["duration_s"] == pytest.approx(base["duration_s"] + s["motion_delay_s"], abs=PERIOD)
    assert s["motion_delay_s"] >= skipped * PERIOD - 1e-9
    # The same path: the end is the same place, every stroke sent inside the unstalled run's.
    assert data[-1, 1:] == pytest.approx(ref[-1, 1:], abs=1e-9)
    assert data[:, 1:].min() >= ref[:, 1:].min() - 1e-9 and data[:, 1:].max() <= ref[:, 1:].max() + 1e-9
    p = config.planner
    v, a, j = _derivatives(data)
    after = np.flatnonzero(np.diff(data[:, 0]) > 1.5 * PERIOD)  # the tick that ended a stall
    for k in after:
        # v[k] is the stall's own interval (the drive held the setpoint before it): the legs
        # start from rest, so from a[k] on (the first resumed tick's) it must all be within.
        seg_v, seg_a, seg_j = v[k + 1: k + 30], a[k: k + 29], j[k: k + 28]
        assert np.abs(seg_v).max() <= p.max_leg_speed_m_s + 1e-9
        assert np.abs(seg_a).max() <= p.max_leg_acceleration_m_s2 * 1.05, (stall_s, k)
        assert np.abs(seg_j).max() <= p.max_leg_jerk_m_s3 * 1.05, (stall_s, k)


def test_a_stall_past_the_bound_still_returns_home(config: Config, platform: Platform,
                                                  tmp_path: Path) -> None:
    s, _ = _run(config, platform, tmp_path, {200: 0.15})
    assert s["exit"] == EXIT_FAULT and s["stopped_by"] == "stall"
    assert s["faults"][0].startswith("scheduler stalled 1")


def test_the_ramp_is_long_enough_for_the_limits() -> None:
    # 0.09 m/s, 0.9 m/s^2, 9 m/s^3: the jerk sets it (sqrt(5.774 * 0.09 / 9) = 0.24 s).
    assert _Resume.ramp_for(0.09, 0.9, 9.0) == pytest.approx(0.2403, abs=1e-4)
    assert _Resume.ramp_for(0.0, 0.9, 9.0) == 0.0
    r = _Resume()
    r.start(0.2)
    rates = [r.rate(0.02) for _ in range(12)]
    assert rates[0] > 0 and rates[-1] == 1.0 and rates == sorted(rates)
    assert r.delay_s == pytest.approx(sum(0.02 * (1 - x) for x in rates))
