"""The twin on the paper's moves: pose tracks the shaped command, the loop stays closed,
forces at holds match the statics model with the same leg masses."""

from __future__ import annotations

import numpy as np
import pytest

from hil.config import Config
from hil.geometry import Platform
from hil.kinematics import forward_kinematics
from hil.statics import MassModel, static_leg_forces
from hil.testing.twinruns import (
    PoseFn,
    Run,
    drive,
    own_moves,
    rise_then,
    rotation_error_deg,
    translation_error_m,
)
from trajectories.library import build

POSE_TOL_M = 0.05e-3
POSE_TOL_DEG = 0.05
GAP_TOL_M = 0.01e-3
STATICS_TOL = 0.02
TAIL_S = 1.0  # commands held at the end, so every run ends in a hold


def check_run(run: Run, pose_fn: PoseFn, holds: list[tuple[float, float]],
              config: Config, platform: Platform) -> None:
    # 1. The body's pose against the command delayed by the shaping latency.
    ref = np.array([pose_fn(t - run.latency_s) for t in run.t_s])
    assert translation_error_m(run.pose, ref).max() <= POSE_TOL_M
    assert rotation_error_deg(platform, run.pose, ref).max() <= POSE_TOL_DEG
    # 2. ... and against the shaped goals themselves, taken through forward
    # kinematics: this is how well the physics follows what it was told.
    fk = np.array([forward_kinematics(platform, platform.home_leg_m + g, guess=p)
                   for g, p in zip(run.goals, run.pose, strict=True)])
    assert translation_error_m(run.pose, fk).max() <= POSE_TOL_M
    assert rotation_error_deg(platform, run.pose, fk).max() <= POSE_TOL_DEG
    # 3. The loop stays closed throughout, and nothing saturated.
    assert run.gap.max() <= GAP_TOL_M
    assert run.summary["saturated"] is False
    # 4. Forces at holds: the shaped command is still once its last four samples
    # are equal (three periods after the hold starts).
    mass = MassModel.from_config(config)
    period = 1.0 / config.scheduler.rate_hz
    checked = 0
    for start, end in holds:
        sel = np.flatnonzero((run.t_s >= start + 3 * period + 0.01) & (run.t_s <= end))
        assert sel.size > 0
        for i in sel[:: max(1, sel.size // 5)]:
            forces = run.forces[i]
            assert all(f is not None for f in forces)
            f = np.array(forces, dtype=np.float64)
            want = static_leg_forces(platform, mass, run.pose[i])[0]
            np.testing.assert_allclose(f, want, rtol=STATICS_TOL)
            checked += 1
    assert checked >= len(holds)


def library_holds(traj: object, offset: float, duration: float) -> list[tuple[float, float]]:
    """Intervals (run time) where the planned trajectory is at rest for ≥ 0.2 s."""
    times = np.arange(0.0, duration + 1e-9, 0.005)
    still = []
    for t in times:
        _, vel, acc = traj.sample(float(t))  # type: ignore[attr-defined]
        still.append(bool(np.abs(vel).max() < 1e-9 and np.abs(acc).max() < 1e-9))
    out = []
    i = 0
    while i < len(times):
        if still[i]:
            j = i
            while j + 1 < len(times) and still[j + 1]:
                j += 1
            if times[j] - times[i] >= 0.2:
                out.append((offset + float(times[i]), offset + float(times[j])))
            i = j + 1
        else:
            i += 1
    out.append((offset + duration, offset + duration + TAIL_S))
    return out


@pytest.mark.parametrize("name", ["test1-fit", "test2", "spiral"])
def test_library_moves(name: str, leg_config: Config, leg_platform: Platform) -> None:
    traj = build(name, leg_config, leg_platform)
    duration = float(traj.duration_s)

    def planned(t: float) -> np.ndarray:
        return np.asarray(traj.sample(min(max(t, 0.0), duration))[0], dtype=np.float64)

    pose_fn, start = rise_then(leg_platform, planned)
    run = drive(leg_config, leg_platform, pose_fn, start + duration + TAIL_S)
    holds = [(start - 0.5, start), *library_holds(traj, start, duration)]
    check_run(run, pose_fn, holds, leg_config, leg_platform)


@pytest.mark.parametrize("name", ["test1", "test2", "spiral"])
def test_hand_written_moves(name: str, leg_config: Config, leg_platform: Platform) -> None:
    move, duration, holds = own_moves()[name]
    pose_fn, start = rise_then(leg_platform, move)
    run = drive(leg_config, leg_platform, pose_fn, start + duration + TAIL_S)
    all_holds = [(start - 0.5, start)] + [(start + a, start + b) for a, b in holds]
    all_holds.append((start + duration, start + duration + TAIL_S))
    check_run(run, pose_fn, all_holds, leg_config, leg_platform)


def test_tracking_at_1khz(leg_config: Config, leg_platform: Platform) -> None:
    move = own_moves()["test1"][0]
    pose_fn, start = rise_then(leg_platform, move)
    run = drive(leg_config, leg_platform, pose_fn, start + 5.0, physics_hz=1000.0)
    check_run(run, pose_fn, [(start - 0.5, start), (start + 2.0, start + 3.0)],
              leg_config, leg_platform)
