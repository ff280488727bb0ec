"""The follower with the cheap stop check flies exactly as the one before it.

``lab.bench.planner_reference.ReferenceFollower`` is the follower as it was
(every stop sample through ``evaluate`` and ``leg_speeds``); on the planner
bench's circle, the legs bench's flights and targets past the workspace the
product follower's states equal its to 1e-9 and its counters are the same.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.config import Config
from hil.geometry import Platform
from hil.mavlink.flights import Flight
from hil.mavlink.profiles import PROFILES
from hil.workspace import evaluate
from lab.bench import planner_reference as bench_reference
from lab.bench.legs import RATE_HZ, UNBOUNDED_LEG_M_S, cue_of
from lab.bench.planner import FOLLOW_BLOCK_TICKS, _circle, _follow
from lab.bench.planner_reference import ReferenceFollower
from trajectories.legspeed import aim, leg_speeds
from trajectories.stopcheck import BRAKE_MAX_POINTS, BRAKE_POINTS_PER_TICK, stop_times
from trajectories.streaming import GOVERN_FRACTION, Follower, clamp_to_workspace

DT = 1.0 / RATE_HZ
# The legs bench flies 120 s; the first 40 s of the same flights hold every path (govern,
# brake, unsynced, absolute) and keep this file to a few seconds' worth of reference ticks.
FLIGHT_TICKS = 2000
STATE_TOLERANCE = 1e-9

Feed = list[tuple[np.ndarray, ...]]


def fly_both(new: Follower, ref: ReferenceFollower, feed: Feed) -> float:
    """Both followers on ``feed``; the largest difference of any state value, any tick."""
    worst = 0.0
    for target in feed:
        a = new.update(*target)
        b = ref.update(*target)
        worst = max(worst, *(float(np.abs(x - y).max()) for x, y in zip(a, b, strict=True)))
    return worst


def assert_same(new: Follower, ref: ReferenceFollower, worst: float) -> None:
    assert worst <= STATE_TOLERANCE
    assert (new.jumps, new.clamped, new.braked, new.ticks) == \
        (ref.jumps, ref.clamped, ref.braked, ref.ticks)
    assert new.mode_counts == ref.mode_counts


@pytest.mark.parametrize("with_state", [False, True], ids=["positions", "full_state"])
def test_the_planner_benchs_circle(with_state: bool, config: Config, platform: Platform) -> None:
    neutral = platform.neutral_pose
    feed = [_circle(neutral, k / 50.0) if with_state else (_circle(neutral, k / 50.0)[0],)
            for k in range(2000)]
    new = Follower(config, platform, 50.0, neutral)
    ref = ReferenceFollower(config, platform, 50.0, neutral)
    assert_same(new, ref, fly_both(new, ref, feed))


@pytest.mark.parametrize("profile", ["turbulence", "turns"])
@pytest.mark.parametrize("variant", ["pose_limits_only", "brake", "governed"])
def test_the_legs_benchs_flights(profile: str, variant: str, config: Config,
                                 platform: Platform) -> None:
    cue = cue_of(config, platform, Flight(PROFILES[profile], seed=1), FLIGHT_TICKS)
    cfg = config.replace("planner", max_leg_speed_m_s=UNBOUNDED_LEG_M_S) \
        if variant == "pose_limits_only" else config
    govern = variant != "brake"
    new = Follower(cfg, platform, RATE_HZ, platform.neutral_pose, govern=govern)
    ref = ReferenceFollower(cfg, platform, RATE_HZ, platform.neutral_pose, govern=govern)
    assert_same(new, ref, fly_both(new, ref, cue))
    # The paths the cheap checks decide were taken (else this would prove little).
    if variant == "brake":
        assert new.braked > 0
    if variant == "governed":
        assert new.mode_counts.get("govern", 0) > 0


@pytest.mark.parametrize("seed", range(6))
def test_targets_past_the_workspace(seed: int, config: Config, platform: Platform) -> None:
    # As test_streaming's sweep: fast targets far past the boundary, so targets are
    # clamped, stops are refused and the follower brakes, near every limit.
    rng = np.random.default_rng(700 + seed)
    d = rng.normal(size=6)
    d[:3] *= 0.15 / np.linalg.norm(d[:3])
    d[3:] *= 0.6 / np.linalg.norm(d[3:])
    w = 2 * math.pi * rng.uniform(0.2, 1.5)
    neutral = platform.neutral_pose
    feed: Feed = []
    for k in range(300):
        s, c = math.sin(w * k * DT), math.cos(w * k * DT)
        full = (neutral + d * s, d * w * c, -d * w * w * s)
        feed.append(full if seed % 2 else full[:1])
    new = Follower(config, platform, RATE_HZ, neutral)
    ref = ReferenceFollower(config, platform, RATE_HZ, neutral)
    assert_same(new, ref, fly_both(new, ref, feed))
    assert new.clamped > 0 and new.braked > 0


def random_state(platform: Platform, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """A reachable pose, often near the boundary, moving fast in a random direction."""
    ray = rng.normal(size=6) * np.array([0.1, 0.1, 0.1, 0.4, 0.4, 0.6])
    start = platform.neutral_pose
    lo, hi = 0.0, 1.0
    for _ in range(40):  # the boundary along the ray, then somewhere up to it
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if bool(evaluate(platform, start + mid * ray).ok[0]) else (lo, mid)
    pose = start + lo * rng.choice([1.0, 1.0 - 1e-9, 0.999, 0.98, 0.9, 0.5]) * ray
    vel = rng.normal(size=6) * np.array([0.05, 0.05, 0.05, 0.3, 0.3, 0.3])
    acc = rng.normal(size=6) * np.array([0.3, 0.3, 0.3, 1.0, 1.0, 1.0])
    return pose, vel, acc


def test_the_stop_check_decides_as_the_reference(config: Config, platform: Platform) -> None:
    rng = np.random.default_rng(31)
    new = Follower(config, platform, RATE_HZ, platform.neutral_pose)
    ref = ReferenceFollower(config, platform, RATE_HZ, platform.neutral_pose)
    answers = []
    for _ in range(400):
        pose, vel, acc = random_state(platform, rng)
        vel, acc = new.relative.feasible(vel, acc)
        answer = new.can_stop_inside((pose, vel, acc))
        assert answer == ref.can_stop_inside((pose, vel, acc))
        answers.append(answer)
    assert 0.1 < np.mean(answers) < 0.9  # both answers were asked for


def stop_peak(follower: ReferenceFollower, state: tuple[np.ndarray, ...]) -> float:
    """The reference's peak leg speed over the stop's samples (sampled as it samples them)."""
    traj = follower.tracker.brake(state).traj
    n = int(min(BRAKE_MAX_POINTS, np.ceil(traj.duration / follower.dt * BRAKE_POINTS_PER_TICK) + 1))
    ts = np.linspace(0.0, traj.duration, max(n, 2))
    samples = [traj.at_time(float(t)) for t in ts]
    return float(leg_speeds(follower.platform, np.array([s[0] for s in samples]),
                            np.array([s[1] for s in samples])).max())


def test_the_stop_check_at_the_leg_limit_to_the_bit(config: Config, platform: Platform) -> None:
    # Set the leg limit to the stop's own peak (allowed) and one float below it (refused):
    # the twist-Jacobian speeds differ from leg_speeds by rounding, so only the fallback
    # within the guard gets both right.
    rng = np.random.default_rng(5)
    probe = ReferenceFollower(config, platform, RATE_HZ, platform.neutral_pose)
    for _ in range(40):
        state = (platform.neutral_pose + rng.uniform(-1, 1, 6) * np.array([.02, .02, .02, .1, .1, .1]),
                 rng.normal(size=6) * 0.03, np.zeros(6))
        peak = stop_peak(probe, state)
        answers = []
        for limit in (peak, math.nextafter(peak, 0.0)):
            cfg = config.replace("planner", max_leg_speed_m_s=limit)
            new = Follower(cfg, platform, RATE_HZ, platform.neutral_pose)
            ref = ReferenceFollower(cfg, platform, RATE_HZ, platform.neutral_pose)
            assert new.can_stop_inside(state) == ref.can_stop_inside(state)
            answers.append(new.can_stop_inside(state))
        assert answers == [True, False]  # at the peak it may stop; one float below, not


def test_aim_at_its_cap_to_the_bit(platform: Platform) -> None:
    rng = np.random.default_rng(6)
    for _ in range(50):
        pose = platform.neutral_pose + rng.uniform(-1, 1, 6) * np.array([.02, .02, .02, .1, .1, .1])
        want = rng.normal(size=6) * 0.05
        peak = float(leg_speeds(platform, pose[None], want[None]).max())
        for cap in (peak, math.nextafter(peak, 0.0), math.nextafter(peak, 1.0)):
            limit = cap / GOVERN_FRACTION
            a = aim(platform, pose, want, limit, GOVERN_FRACTION)
            b = bench_reference.aim(platform, pose, want, limit, GOVERN_FRACTION)
            assert (a[1] <= GOVERN_FRACTION * limit) == (b[1] <= GOVERN_FRACTION * limit)
            assert a[1] == pytest.approx(b[1], rel=1e-14)
            np.testing.assert_allclose(a[0], b[0], rtol=1e-14, atol=1e-16)


def test_clamp_matches_the_reference(platform: Platform) -> None:
    rng = np.random.default_rng(8)
    start = platform.neutral_pose
    for _ in range(60):
        target = start + rng.normal(size=6) * np.array([0.06, 0.06, 0.06, 0.3, 0.3, 0.5])
        a, clamped_a = clamp_to_workspace(platform, start, target)
        b, clamped_b = bench_reference.clamp_to_workspace(platform, start, target)
        assert clamped_a == clamped_b
        assert (a == b).all()


@given(duration=st.floats(0.0, 5.0), rate=st.sampled_from([25.0, 50.0, 100.0, 250.0]))
def test_stop_times_are_linspace_to_the_bit(duration: float, rate: float) -> None:
    dt = 1.0 / rate
    n = int(min(BRAKE_MAX_POINTS, np.ceil(duration / dt * BRAKE_POINTS_PER_TICK) + 1))
    assert stop_times(duration, dt) == np.linspace(0.0, duration, max(n, 2)).tolist()


def test_the_planner_bench_measures_both_followers_on_the_same_ticks(
        config: Config, platform: Platform) -> None:
    ticks = 2 * FOLLOW_BLOCK_TICKS + 7  # a partial last block too
    for with_state in (False, True):
        fig = _follow(config, platform, ticks, 50.0, with_state=with_state)
        assert fig["n"] == fig["reference"]["n"] == ticks
        assert fig["counters_match_reference"] is True
        assert fig["max_state_diff_vs_reference"] <= STATE_TOLERANCE
        assert fig["speedup_p50"] == pytest.approx(fig["reference"]["p50"] / fig["p50"])
        assert sum(fig["modes"].values()) == ticks
