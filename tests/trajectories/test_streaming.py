from __future__ import annotations

import math

import numpy as np
import pytest
from traj_checks import assert_within_limits

from hil.config import Config
from hil.errors import PlanningError, WorkspaceError
from hil.geometry import Platform
from hil.workspace import evaluate
from trajectories.streaming import Follower, clamp_to_workspace

RATE = 50.0
DT = 1 / RATE


def circle(platform: Platform, t: float, r: float = 0.05, f: float = 0.5, yaw: float = 0.2):  # type: ignore[no-untyped-def]
    w = 2 * math.pi * f
    c, s = math.cos(w * t), math.sin(w * t)
    pos = platform.neutral_pose + np.array([r * c - r, r * s, 0, 0, 0, yaw * s])
    vel = np.array([-r * w * s, r * w * c, 0, 0, 0, yaw * w * c])
    acc = np.array([-r * w * w * c, -r * w * w * s, 0, 0, 0, -yaw * w * w * s])
    return pos, vel, acc


@pytest.mark.parametrize("feed", ["state", "position", "noisy state", "noisy position"])
def test_moving_target_within_limits_and_no_jumps(
    feed: str, config: Config, platform: Platform
) -> None:
    rng = np.random.default_rng(7)
    follower = Follower(config, platform, RATE, platform.neutral_pose)
    out, err = [], []
    for k in range(400):
        t = k * DT
        pos, vel, acc = circle(platform, t)
        if feed.startswith("noisy"):
            pos = pos + rng.normal(0.0, 2e-4, 6) * np.array([1, 1, 1, 0.02, 0.02, 0.02])
        o = follower.update(pos, vel, acc) if feed.endswith("state") else follower.update(pos)
        out.append(o[0])
        err.append(float(np.abs(o[0] - circle(platform, t + DT)[0])[:3].max()))
    poses = np.array(out)
    assert_within_limits(poses, DT, config.planner, rel=1e-3)
    # Never a step: no tick moves further than the velocity limit allows.
    step = np.abs(np.diff(poses, axis=0)).max(axis=0)
    assert (step <= np.asarray(config.planner.max_velocity) * DT * 1.001).all()
    settled = max(err[100:])
    bound = {"state": 0.5e-3, "position": 0.5e-3, "noisy state": 2e-3, "noisy position": 30e-3}
    assert settled <= bound[feed], settled
    assert follower.clamped == 0


def test_consistent_target_is_met_exactly(config: Config, platform: Platform) -> None:
    # Starting on the target's own state, a feasible feed is tracked tick for tick.
    pos0, vel0, acc0 = circle(platform, 0.0, r=0.02, f=0.2, yaw=0.05)
    follower = Follower(config, platform, RATE, pos0)
    follower.vel, follower.acc = vel0.copy(), acc0.copy()
    worst = 0.0
    for k in range(200):
        pos, vel, acc = circle(platform, k * DT, r=0.02, f=0.2, yaw=0.05)
        o = follower.update(pos, vel, acc)
        worst = max(worst, float(np.abs(o[0] - circle(platform, (k + 1) * DT, 0.02, 0.2, 0.05)[0]).max()))
    assert worst < 1e-6
    assert follower.jumps == 0


def test_step_target_is_followed_smoothly(config: Config, platform: Platform) -> None:
    follower = Follower(config, platform, RATE, platform.neutral_pose)
    target = platform.neutral_pose + np.array([0.03, -0.02, 0.02, 0.05, -0.05, 0.2])
    out = [follower.update(target)[0] for _ in range(150)]
    assert_within_limits(np.array(out), DT, config.planner, rel=1e-3)
    np.testing.assert_allclose(out[-1], target, atol=1e-6)


def test_target_outside_workspace_is_clamped_never_passed_on(
    config: Config, platform: Platform
) -> None:
    follower = Follower(config, platform, RATE, platform.neutral_pose)
    unreachable = platform.neutral_pose + np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0])
    assert not evaluate(platform, unreachable).ok[0]
    out = np.array([follower.update(unreachable)[0] for _ in range(200)])
    assert follower.clamped == 200
    assert evaluate(platform, out).ok.all()
    # It ends on the boundary along the way (z up), not short of it.
    assert evaluate(platform, out[-1]).min_margins()["stroke_max"] < 1e-3
    np.testing.assert_allclose(out[-1][[0, 1, 3, 4, 5]], 0.0, atol=1e-9)
    assert_within_limits(out, DT, config.planner, rel=1e-3)


def test_clamp_finds_the_boundary(platform: Platform) -> None:
    start = platform.neutral_pose
    target = start + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.5])
    pose, clamped = clamp_to_workspace(platform, start, target)
    assert clamped
    assert evaluate(platform, pose).ok[0]
    beyond = start + (pose - start) * 1.01
    assert not evaluate(platform, beyond).ok[0]


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_target_is_an_error(bad: float, config: Config, platform: Platform) -> None:
    follower = Follower(config, platform, RATE, platform.neutral_pose)
    target = platform.neutral_pose.copy()
    target[0] = bad
    with pytest.raises(PlanningError, match="finite"):
        follower.update(target)
    with pytest.raises(PlanningError, match="target velocity"):
        follower.update(platform.neutral_pose, [0, 0, bad, 0, 0, 0])


def test_unreachable_initial_pose_is_refused(config: Config, platform: Platform) -> None:
    with pytest.raises(WorkspaceError):
        Follower(config, platform, RATE, platform.neutral_pose + np.array([0, 0, 0.5, 0, 0, 0]))


@pytest.mark.parametrize("seed", range(24))
def test_sweeping_past_the_boundary_never_leaves_the_workspace(
        seed: int, config: Config, platform: Platform) -> None:
    # A target sweeping at speed far past the workspace in a random direction: a reachable
    # clamped target is not enough (the jerk-limited stop at the boundary would overshoot
    # it; seed 11 did by 2 ticks before the stop was checked), every pose sent must be inside.
    rng = np.random.default_rng(seed)
    d = rng.normal(size=6)
    d[:3] *= 0.15 / np.linalg.norm(d[:3])
    d[3:] *= 0.6 / np.linalg.norm(d[3:])
    w = 2 * math.pi * rng.uniform(0.2, 1.5)
    follower = Follower(config, platform, RATE, platform.neutral_pose)
    out = []
    for k in range(300):
        s, c = math.sin(w * k * DT), math.cos(w * k * DT)
        out.append(follower.update(platform.neutral_pose + d * s, d * w * c, -d * w * w * s)[0])
    poses = np.array(out)
    assert evaluate(platform, poses).ok.all()
    assert follower.clamped > 0  # it did ram the boundary
    assert_within_limits(poses, DT, config.planner, rel=1e-3)
    assert sum(follower.mode_counts.values()) == follower.ticks == 300


def test_brake_keeps_the_limits_and_comes_to_rest(config: Config, platform: Platform) -> None:
    follower = Follower(config, platform, RATE, platform.neutral_pose)
    v = np.asarray(config.planner.max_velocity) * 0.9
    step = follower.tracker.brake((platform.neutral_pose, v, np.zeros(6)))
    assert step.mode == "brake" and step.traj.duration > 0
    _, v_end, a_end = step.traj.at_time(step.traj.duration)
    np.testing.assert_allclose(v_end, 0.0, atol=1e-9)
    np.testing.assert_allclose(a_end, 0.0, atol=1e-9)
    ts = np.linspace(0, step.traj.duration, 200)
    vel = np.array([step.traj.at_time(float(t))[1] for t in ts])
    assert (np.abs(vel) <= np.asarray(config.planner.max_velocity) * (1 + 1e-9)).all()
