"""The tracking error: the measured pose against the command one latency earlier,
overall and per phase of the run."""

from __future__ import annotations

import math

import pytest

from hil.telemetry import TrackingError


def test_error_is_judged_against_the_command_one_latency_earlier_and_kept_per_phase() -> None:
    dt, lag = 0.02, 0.06
    track = TrackingError(lag)
    for k in range(300):
        t = k * dt
        phase = "ramp-in" if t < 2.0 else "run" if t < 5.0 else "park"
        cmd = [0.01 * t, 0.0, 0.1, 0.0, 0.0, 0.2 * t]
        late = max(0.0, t - lag)
        meas = [0.01 * late, 0.0, 0.1, 0.0, 0.0, 0.2 * late]  # exactly the command, lag late
        if phase == "run" and k == 200:
            meas[1] += 0.001  # one 1 mm excursion in the run
        if phase == "park" and k == 280:
            meas[5] += math.radians(0.5)
        track.add(t, cmd, meas, phase)
    by = track.by_phase
    assert list(by) == ["ramp-in", "run", "park"]
    assert by["ramp-in"]["mm"] == pytest.approx(0.0, abs=1e-9)
    assert by["run"]["mm"] == pytest.approx(1.0) and by["run"]["deg"] == pytest.approx(0.0, abs=1e-9)
    assert by["park"]["deg"] == pytest.approx(0.5) and by["park"]["mm"] == pytest.approx(0.0, abs=1e-9)
    assert track.max_mm == pytest.approx(1.0) and track.max_deg == pytest.approx(0.5)
    # Unaligned, the lag itself reads as error: 0.01 m/s x 60 ms = 0.6 mm, plus the excursion.
    assert track.max_raw_mm == pytest.approx(math.hypot(0.6, 1.0))


def test_no_phase_keeps_only_the_overall_figures() -> None:
    track = TrackingError(0.0)
    track.add(0.0, [0.0] * 6, [0.001, 0, 0, 0, 0, 0])
    assert track.by_phase == {} and track.max_mm == pytest.approx(1.0)
