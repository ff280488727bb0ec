"""The follower keeps every leg within the leg speed limit, whatever the target asks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from traj_checks import assert_within_limits, fd_rates

from hil.config import Config
from hil.geometry import Platform
from hil.kinematics import inverse_kinematics
from hil.mavlink.flights import Flight
from hil.mavlink.profiles import PROFILES
from hil.testing.flightcues import cue_of
from hil.workspace import evaluate
from trajectories.legspeed import aim, leg_speeds
from trajectories.streaming import GOVERN_FRACTION, Follower

RATE = 50.0
DT = 1 / RATE


def random_poses(platform: Platform, rng: np.random.Generator, n: int) -> np.ndarray:
    span = np.array([0.03, 0.03, 0.03, 0.15, 0.15, 0.3])
    return platform.neutral_pose + rng.uniform(-1, 1, (n, 6)) * span


def test_leg_speeds_are_the_legs_rates_by_finite_differences(platform: Platform) -> None:
    rng = np.random.default_rng(3)
    poses = random_poses(platform, rng, 50)
    vel = rng.normal(size=(50, 6)) * np.array([0.1, 0.1, 0.05, 0.3, 0.3, 0.5])
    h = 1e-6
    fd = (inverse_kinematics(platform, poses + h * vel)
          - inverse_kinematics(platform, poses - h * vel)) / (2 * h)
    np.testing.assert_allclose(leg_speeds(platform, poses, vel), np.abs(fd), atol=1e-8)


def test_aim_scales_the_whole_vector_to_the_legs(platform: Platform) -> None:
    rng = np.random.default_rng(4)
    for pose in random_poses(platform, rng, 20):
        want = rng.normal(size=6) * np.array([0.1, 0.1, 0.05, 0.3, 0.3, 0.5])
        peak = float(leg_speeds(platform, pose[None], want[None]).max())
        out, reported = aim(platform, pose, want, 0.09, 0.9)
        assert reported == pytest.approx(peak)
        if peak <= 0.081:
            assert (out == want).all()
        else:
            assert float(leg_speeds(platform, pose[None], out[None]).max()) == pytest.approx(0.081)
            np.testing.assert_allclose(out / np.linalg.norm(out), want / np.linalg.norm(want))


def run(follower: Follower, feed, ticks: int, start: int = 0) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """Output poses and velocities of ``ticks`` updates from tick ``start``, each also
    checked for a safe stop."""
    poses, vels = [], []
    for k in range(start, start + ticks):
        pose, vel, _ = follower.update(*feed(k))
        # The invariant, not just the state: its hardest stop keeps the legs in too.
        assert follower.can_stop_inside(follower.state), k
        poses.append(pose)
        vels.append(vel)
    return np.array(poses), np.array(vels)


def assert_legs_within(config: Config, platform: Platform, poses: np.ndarray,
                       vels: np.ndarray) -> None:
    peak = leg_speeds(platform, poses, vels).max()
    assert peak <= config.planner.max_leg_speed_m_s, peak
    # The sent poses' own differences agree (the state's velocity is not a fiction).
    fd = np.abs(np.diff(inverse_kinematics(platform, poses), axis=0)).max() / DT
    assert fd <= config.planner.max_leg_speed_m_s * 1.001, fd
    assert bool(evaluate(platform, poses).ok.all())


def combined(config: Config, platform: Platform, fraction: float):  # type: ignore[no-untyped-def]
    """Surge and pitch at 1 Hz, each at ``fraction`` of its own velocity limit, signed so
    that they add on legs 3 and 4 (the wall-clock soak's fault was on leg 3)."""
    w = 2 * math.pi
    v = np.asarray(config.planner.max_velocity)
    amp = fraction * np.array([v[0], 0.0, 0.0, 0.0, -v[4], 0.0]) / w

    def at(k: int):  # type: ignore[no-untyped-def]
        t = k * DT
        return (platform.neutral_pose + amp * math.sin(w * t), amp * w * math.cos(w * t),
                -amp * w * w * math.sin(w * t))

    return at


def target_peak(platform: Platform, feed, ticks: int) -> float:  # type: ignore[no-untyped-def]
    states = [feed(k) for k in range(ticks)]
    return float(leg_speeds(platform, np.array([s[0] for s in states]),
                            np.array([s[1] for s in states])).max())


@pytest.mark.parametrize("fraction", [0.7, 0.9])
def test_a_combined_target_too_fast_for_the_legs_is_held_to_them(
    fraction: float, config: Config, platform: Platform
) -> None:
    feed = combined(config, platform, fraction)
    limit = config.planner.max_leg_speed_m_s
    # Premise: each coordinate alone is within its limits; together they ask too much.
    assert target_peak(platform, feed, 100) > 1.2 * limit
    follower = Follower(config, platform, RATE, platform.neutral_pose)
    poses, vels = run(follower, feed, 300)
    assert_within_limits(poses, DT, config.planner, rel=1e-3)
    assert_legs_within(config, platform, poses, vels)
    assert follower.mode_counts.get("govern", 0) > 0
    # Held to the legs, not stopped: the peak leg speed is close to what is allowed,
    # and the motion keeps the target's direction (surge and pitch together).
    assert leg_speeds(platform, poses, vels).max() > 0.95 * GOVERN_FRACTION * limit
    assert np.corrcoef(poses[50:, 0], poses[50:, 4])[0, 1] < -0.95
    amp = fraction * config.planner.max_velocity[0] / (2 * math.pi)
    assert abs(poses[50:, 0] - platform.neutral_pose[0]).max() > 0.5 * amp


def test_a_target_the_legs_can_follow_is_not_governed(config: Config, platform: Platform) -> None:
    feed = combined(config, platform, 0.45)
    assert target_peak(platform, feed, 100) < 0.85 * config.planner.max_leg_speed_m_s
    follower = Follower(config, platform, RATE, platform.neutral_pose)
    run(follower, feed, 20)  # start-up: catching a target that is already moving
    follower.mode_counts.clear()
    run(follower, feed, 200, start=20)
    assert follower.mode_counts == {"state": 200}


@pytest.mark.parametrize("seed", range(4))
def test_random_fast_targets_never_take_a_leg_over(
    seed: int, config: Config, platform: Platform
) -> None:
    rng = np.random.default_rng(100 + seed)
    w = 2 * math.pi * rng.uniform(0.2, 1.0, (2, 6))
    amp = rng.uniform(-1, 1, (2, 6)) * np.array([0.02, 0.02, 0.01, 0.05, 0.05, 0.1])
    phase = rng.uniform(0, 2 * math.pi, (2, 6))

    def feed(k: int):  # type: ignore[no-untyped-def]
        s, c = np.sin(w * k * DT + phase), np.cos(w * k * DT + phase)
        return (platform.neutral_pose + (amp * (s - np.sin(phase))).sum(axis=0),
                (amp * w * c).sum(axis=0), (-amp * w * w * s).sum(axis=0))

    follower = Follower(config, platform, RATE, platform.neutral_pose)
    poses, vels = run(follower, feed, 300)
    assert_within_limits(poses, DT, config.planner, rel=1e-3)
    assert_legs_within(config, platform, poses, vels)


def test_a_turbulent_flights_cue_is_held_to_the_legs(config: Config, platform: Platform) -> None:
    # The case that faulted a drive in the wall-clock soak: a flight's washout cue
    # (feed-sim's turbulence profile) asks some legs for more than 0.09 m/s.
    states = cue_of(config, platform, Flight(PROFILES["turbulence"], seed=1), 1500)
    assert target_peak(platform, lambda k: states[k], len(states)) > \
        1.2 * config.planner.max_leg_speed_m_s
    follower = Follower(config, platform, RATE, platform.neutral_pose)
    poses, vels = run(follower, lambda k: states[k], len(states))
    assert_within_limits(poses, DT, config.planner, rel=1e-3)
    assert_legs_within(config, platform, poses, vels)
    # Governed, not braked tick by tick: the jerk rarely flips between big values.
    jerk = fd_rates(poses, DT)[2]
    big = np.abs(jerk) > 0.5 * np.asarray(config.planner.max_jerk)
    flips = ((jerk[1:] * jerk[:-1] < 0) & big[1:] & big[:-1]).any(axis=1).sum()
    assert flips < 0.05 * len(poses), flips
    assert follower.mode_counts.get("brake", 0) < 0.02 * len(poses)
