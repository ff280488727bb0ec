from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, seed, settings
from hypothesis import strategies as st
from traj_checks import assert_within_limits

from hil.config import Config
from hil.errors import PlanningError
from hil.geometry import Platform
from trajectories.library import NAMES, build
from trajectories.planner import SegmentSpec, plan_move, plan_sequence

RATE = 50.0


def _neutral_plus(platform: Platform, *delta: float) -> tuple[float, ...]:
    return tuple(float(x) for x in platform.neutral_pose + np.asarray(delta))


@pytest.mark.parametrize("name", NAMES)
def test_library_trajectories_respect_limits(name: str, config: Config, platform: Platform) -> None:
    traj = build(name, config, platform, rate_hz=RATE)
    h = 1e-3
    poses, _, _ = traj.sample_many(np.arange(0.0, traj.duration_s, h))
    assert_within_limits(poses, h, config.planner)


@pytest.mark.parametrize("name", ["test1", "test1-fit", "test2"])
def test_segments_end_within_one_tick_of_the_request(
    name: str, config: Config, platform: Platform
) -> None:
    traj = build(name, config, platform, rate_hz=RATE)
    for seg in traj.segments:
        assert seg.requested_s is not None
        assert abs(seg.duration_s - seg.requested_s) <= 1 / RATE + 1e-9, seg
        assert seg.straight, seg
    p, v, a = traj.end_state
    np.testing.assert_allclose(p, platform.neutral_pose, atol=1e-9)
    np.testing.assert_allclose(v, 0.0, atol=1e-9)
    np.testing.assert_allclose(a, 0.0, atol=1e-9)


@pytest.mark.parametrize("name", ["test2", "spiral"])
def test_joins_are_c2(name: str, config: Config, platform: Platform) -> None:
    traj = build(name, config, platform, rate_hz=RATE)
    eps = 1e-7
    for piece in traj.pieces[1:]:
        before = traj.sample(piece.start_s - eps)
        after = traj.sample(piece.start_s + eps)
        for b, a, tol in zip(before, after, (1e-7, 1e-5, 1e-4), strict=True):
            assert np.abs(b - a).max() <= tol


def test_duration_shorter_than_limits_allow_names_the_shortest(
    config: Config, platform: Platform
) -> None:
    target = _neutral_plus(platform, 0, 0, 0, 0, 0, math.radians(30))
    with pytest.raises(PlanningError, match=r"shorter than the limits allow \(shortest possible"):
        plan_sequence("t", platform.neutral_pose, [SegmentSpec(target, 0.2, "yaw")], config.planner)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_target_is_refused(bad: float, config: Config, platform: Platform) -> None:
    target = list(platform.neutral_pose)
    target[4] = bad
    with pytest.raises(PlanningError, match="must be finite"):
        plan_move(platform.neutral_pose, np.zeros(6), np.zeros(6), target, config.planner)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_bad_duration_is_refused(bad: float, config: Config, platform: Platform) -> None:
    with pytest.raises(PlanningError, match="duration"):
        plan_move(platform.neutral_pose, np.zeros(6), np.zeros(6), platform.neutral_pose,
                  config.planner, duration_s=bad)


def test_plan_move_from_a_moving_state_stops_at_the_target(
    config: Config, platform: Platform
) -> None:
    vel = np.array([0.05, -0.02, 0.03, 0.1, -0.2, 0.3])
    acc = np.array([0.5, 0.0, -0.3, 1.0, 0.0, -2.0])
    start = _neutral_plus(platform, 0.01, 0.0, 0.01, 0.02, 0.0, 0.1)
    traj = plan_move(start, vel, acc, platform.neutral_pose, config.planner, rate_hz=RATE)
    p0, v0, a0 = traj.start_state
    np.testing.assert_allclose(p0, start, atol=1e-12)
    np.testing.assert_allclose(v0, vel, atol=1e-12)
    np.testing.assert_allclose(a0, acc, atol=1e-12)
    p, v, _a = traj.end_state
    np.testing.assert_allclose(p, platform.neutral_pose, atol=1e-8)
    np.testing.assert_allclose(v, 0.0, atol=1e-8)
    h = 1e-3
    poses, _, _ = traj.sample_many(np.arange(0.0, traj.duration_s, h))
    assert_within_limits(poses, h, config.planner)
    assert abs(traj.duration_s * RATE - round(traj.duration_s * RATE)) < 1e-6


def test_sample_clamps_time_and_matches_sample_many(config: Config, platform: Platform) -> None:
    traj = build("test2", config, platform, rate_hz=RATE)
    times = np.array([-1.0, 0.0, 3.3, 7.01, traj.duration_s, 99.0])
    many = traj.sample_many(times)
    for k, t in enumerate(times):
        one = traj.sample(float(t))
        for a, b in zip(one, many, strict=True):
            np.testing.assert_array_equal(a, b[k])
    np.testing.assert_array_equal(traj.sample(-1.0)[0], traj.sample(0.0)[0])


poses = st.tuples(
    st.floats(-0.03, 0.03), st.floats(-0.03, 0.03), st.floats(-0.03, 0.03),
    st.floats(-0.15, 0.15), st.floats(-0.15, 0.15), st.floats(-0.3, 0.3),
)


@seed(20240603)
@settings(max_examples=30, deadline=None)
@given(a=poses, b=poses, stretch=st.one_of(st.none(), st.floats(1.0, 2.0)))
def test_random_moves_are_straight_within_limits_and_on_time(
    a: tuple[float, ...], b: tuple[float, ...], stretch: float | None,
    config: Config, platform: Platform,
) -> None:
    assume(max(abs(x - y) for x, y in zip(a, b, strict=True)) > 1e-3)
    start = _neutral_plus(platform, *a)
    target = _neutral_plus(platform, *b)
    fastest = plan_sequence("f", start, [SegmentSpec(target, None)], config.planner,
                            rate_hz=RATE, platform=platform)
    duration = None if stretch is None else fastest.duration_s * stretch + 0.05
    specs = [SegmentSpec(target, duration, "m"), SegmentSpec(start, None, "back")]
    traj = plan_sequence("r", start, specs, config.planner, rate_hz=RATE, platform=platform)
    assert all(seg.straight for seg in traj.segments)
    if duration is not None:
        assert abs(traj.segments[0].duration_s - duration) <= 1 / RATE + 1e-9
    h = 2e-3
    samples, vels, _ = traj.sample_many(np.arange(0.0, traj.duration_s, h))
    assert_within_limits(samples, h, config.planner)
    if duration is None:
        # "fastest" also holds every leg to the planner's leg speed.
        from hil.kinematics import pose_jacobian

        _, jac = pose_jacobian(platform, samples)
        speed = np.abs(np.einsum("nij,nj->ni", jac, vels)).max()
        assert speed <= config.planner.max_leg_speed_m_s * (1 + 1e-6)


def test_a_move_longer_than_ruckig_can_plan_says_so(config: Config, platform: Platform) -> None:
    import dataclasses

    slow = dataclasses.replace(config.planner, max_angular_velocity_rad_s=(1e-5,) * 3)
    target = _neutral_plus(platform, 0, 0, 0, 0, 0, math.radians(30))  # ~52,000 s at this speed
    with pytest.raises(PlanningError, match=r"longer than Ruckig can plan \(its result -101\); "
                                            r"split it into segments of at most 7200 s"):
        plan_move(platform.neutral_pose, np.zeros(6), np.zeros(6), target, slow)
    with pytest.raises(PlanningError, match=r"duration 7201.0 s must be in \(0, 7200\] s"):
        plan_move(platform.neutral_pose, np.zeros(6), np.zeros(6), target, config.planner,
                  duration_s=7201.0)
