from __future__ import annotations

import math

import numpy as np
import pytest
import ruckig
from traj_checks import assert_within_limits, fd_rates

from hil.config import Config
from hil.errors import PlanningError, WorkspaceError
from hil.geometry import Platform
from hil.mavlink.sender import SyntheticFlight
from hil.testing.flightcues import cue_of
from hil.workspace import evaluate
from trajectories.legspeed import leg_speeds
from trajectories.limits import PlannerConfig
from trajectories.planner import calculate, make_input, plan_move, set_current
from trajectories.streaming import Follower, clamp_to_workspace

RATE = 50.0
DT = 1 / RATE
SETTLE = 100  # ticks of start-up (from rest onto a moving target) left out of the checks


def circle(platform: Platform, t: float, r: float = 0.05, f: float = 0.5, yaw: float = 0.05):  # type: ignore[no-untyped-def]
    w = 2 * math.pi * f
    c, s = math.cos(w * t), math.sin(w * t)
    pos = platform.neutral_pose + np.array([r * c - r, r * s, 0, 0, 0, yaw * s])
    vel = np.array([-r * w * s, r * w * c, 0, 0, 0, yaw * w * c])
    acc = np.array([-r * w * w * c, -r * w * w * s, 0, 0, 0, -yaw * w * w * s])
    return pos, vel, acc


def smooth_target(platform: Platform, limits: PlannerConfig, seed: int):  # type: ignore[no-untyped-def]
    """Three sines per coordinate, 0.1-0.8 Hz, scaled to half the limits and a small workspace."""
    rng = np.random.default_rng(seed)
    w = 2 * math.pi * rng.uniform(0.1, 0.8, (3, 6))
    amp = rng.uniform(-1.0, 1.0, (3, 6))
    phase = rng.uniform(0.0, 2 * math.pi, (3, 6))
    reach = np.array([0.015, 0.015, 0.008, 0.05, 0.05, 0.15])
    scale = reach / np.abs(amp).sum(axis=0)
    for k, lim in enumerate((limits.max_velocity, limits.max_acceleration, limits.max_jerk)):
        peak = (np.abs(amp) * w ** (k + 1)).sum(axis=0) * scale
        scale = scale * np.minimum(1.0, 0.5 * np.asarray(lim) / peak)
    amp = amp * scale

    def at(t: float):  # type: ignore[no-untyped-def]
        s, c = np.sin(w * t + phase), np.cos(w * t + phase)
        pos = platform.neutral_pose + (amp * (s - np.sin(phase))).sum(axis=0)
        return pos, (amp * w * c).sum(axis=0), (-amp * w * w * s).sum(axis=0)

    # And to the legs: coordinates well inside their own limits can add up on one.
    states = [at(t) for t in np.arange(0.0, 20.0, DT)]
    peak = leg_speeds(platform, np.array([x[0] for x in states]),
                      np.array([x[1] for x in states])).max()
    amp = amp * min(1.0, 0.75 * limits.max_leg_speed_m_s / peak)
    return at


def cue_feed(config: Config, platform: Platform, ticks: int) -> list[tuple[np.ndarray, ...]]:
    """What ``stewart-hil follow`` feeds the follower: the washout cue of a synthetic flight."""
    return cue_of(config, platform, SyntheticFlight(seed=2), ticks)


def staircase_flips(jerk: np.ndarray, floor: np.ndarray) -> int:
    """Ticks on which the jerk flips sign with both sides well away from zero.

    A smooth target's jerk crosses zero through small values; a staircase in the
    acceleration (the follower's old horizon mode) flips it by large amounts tick to tick.
    """
    big = np.abs(jerk) > floor
    flips = (jerk[1:] * jerk[:-1] < 0) & big[1:] & big[:-1]
    return int(flips.sum())


def assert_moves_like(out: np.ndarray, target: np.ndarray, limits: PlannerConfig,
                      factor: float = 1.5) -> None:
    """The output's jerk follows the target's: the same peaks (within ``factor``) and no staircase."""
    floor = 0.02 * np.asarray(limits.max_jerk)
    j_out = fd_rates(out, DT)[2]
    j_tgt = fd_rates(target, DT)[2]
    peak_out, peak_tgt = np.abs(j_out).max(axis=0), np.abs(j_tgt).max(axis=0)
    assert (peak_out <= factor * peak_tgt + floor).all(), f"peak jerk {peak_out} vs target's {peak_tgt}"
    assert staircase_flips(j_out, floor) == staircase_flips(j_tgt, floor) == 0


def follow(follower: Follower, feed, ticks: int, with_state: bool = True):  # type: ignore[no-untyped-def]
    """Feed ``feed(k)`` (the target at tick k) for ``ticks`` ticks: output and target poses, both at k+1."""
    out, target = [], []
    for k in range(ticks):
        pos, vel, acc = feed(k)
        o = follower.update(pos, vel, acc) if with_state else follower.update(pos)
        out.append(o[0])
        target.append(feed(k + 1)[0])
    return np.array(out), np.array(target)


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
    settled = max(err[SETTLE:])
    bound = {"state": 0.5e-3, "position": 0.5e-3, "noisy state": 2e-3, "noisy position": 30e-3}
    assert settled <= bound[feed], settled
    assert follower.clamped == 0
    if not feed.startswith("noisy"):
        # A smooth feed keeps every plan's promise and the output moves as the target
        # does. (The old detector fired on every tick here, and its 3-tick horizon left a
        # staircase in the acceleration: yaw jerk up to 62 rad/s³ after start-up, its
        # sign flipping 72 times; the circle's peaks at 6.2 and flips 6 times.)
        assert follower.jumps == 0
        target = np.array([circle(platform, (k + 1) * DT)[0] for k in range(400)])
        assert_moves_like(poses[SETTLE:], target[SETTLE:], config.planner)


@pytest.mark.parametrize("with_state", [True, False], ids=["state", "position"])
@pytest.mark.parametrize("seed", range(6))
def test_smooth_random_targets_are_followed_with_their_own_jerk(
    seed: int, with_state: bool, config: Config, platform: Platform
) -> None:
    at = smooth_target(platform, config.planner, seed)
    follower = Follower(config, platform, RATE, platform.neutral_pose)
    out, target = follow(follower, lambda k: at(k * DT), 400, with_state)
    assert follower.jumps == 0
    assert follower.clamped == 0
    assert_within_limits(out, DT, config.planner, rel=1e-3)
    assert_moves_like(out[SETTLE:], target[SETTLE:], config.planner)
    err = np.abs(out[SETTLE:] - target[SETTLE:]).max(axis=0)
    assert (err[:3] < 0.5e-3).all() and (err[3:] < 2e-3).all(), err


def test_washout_cue_is_followed_with_its_own_jerk(config: Config, platform: Platform) -> None:
    # What the follow path feeds it: pose, velocity and acceleration of the washout
    # cue, not quite consistent with one another (the tilt's are differenced).
    cue = cue_feed(config, platform, 401)
    # Premise: this flight's cue is well within the limits, so following it is possible.
    for n, lim in enumerate((config.planner.max_velocity, config.planner.max_acceleration), 1):
        rates = np.diff(np.array([c[0] for c in cue]), n, axis=0) / DT**n
        assert (np.abs(rates).max(axis=0) < 0.5 * np.asarray(lim)).all()
    follower = Follower(config, platform, RATE, platform.neutral_pose)
    out, target = follow(follower, lambda k: cue[k], 400)
    assert follower.jumps == 0
    assert follower.mode_counts == {"state": 400}
    assert_within_limits(out, DT, config.planner, rel=1e-3)
    assert_moves_like(out[SETTLE:], target[SETTLE:], config.planner)
    err = np.abs(out[SETTLE:] - target[SETTLE:]).max(axis=0)
    assert (err[:3] < 0.2e-3).all() and (err[3:] < 1e-3).all(), err


def test_small_offset_that_makes_ruckig_leap_is_not_a_jump(
    config: Config, platform: Platform
) -> None:
    # The community build's jump: 50 µm off the moving circle, Ruckig's synchronised
    # plan straight to the target's next state leaps far past one tick, though each
    # coordinate alone needs about one. That is the premise, checked first.
    t0 = 0.3
    pos, vel, acc = circle(platform, t0)
    start = pos + np.array([5e-5, 5e-5, 0.0, 0.0, 0.0, 5e-5])
    inp = make_input(config.planner)
    inp.synchronization = ruckig.Synchronization.Time
    inp.minimum_duration = DT
    set_current(inp, (start, vel, acc))
    nxt = circle(platform, t0 + DT)
    inp.target_position, inp.target_velocity, inp.target_acceleration = (
        [float(x) for x in v] for v in nxt)
    leap = calculate(ruckig.Ruckig(6, DT), inp, "premise")
    assert leap.duration > 10 * DT
    assert max(leap.independent_min_durations) < 1.5 * DT

    follower = Follower(config, platform, RATE, start)
    follower.vel, follower.acc = vel.copy(), acc.copy()
    out, target = follow(follower, lambda k: circle(platform, t0 + k * DT), 200)
    assert follower.jumps == 0
    assert follower.mode_counts == {"state": 200}
    assert_within_limits(out, DT, config.planner, rel=1e-3)
    assert_moves_like(out[20:], target[20:], config.planner)
    err = np.abs(out[20:] - target[20:]).max(axis=0)
    assert (err[:3] < 20e-6).all() and (err[3:] < 0.1e-3).all(), err


@pytest.mark.parametrize("with_state", [True, False], ids=["state", "position"])
def test_target_step_is_a_jump_followed_within_the_limits(
    with_state: bool, config: Config, platform: Platform
) -> None:
    offset = np.array([0.02, -0.01, 0.005, 0.02, 0.0, 0.1])

    def feed(k: int):  # type: ignore[no-untyped-def]
        pos, vel, acc = circle(platform, k * DT)
        return (pos + offset if k >= 200 else pos), vel, acc

    follower = Follower(config, platform, RATE, platform.neutral_pose)
    out, acc_out, modes, jumps = [], [], [], []
    for k in range(400):
        pos, vel, acc = feed(k)
        o = follower.update(pos, vel, acc) if with_state else follower.update(pos)
        out.append(o[0])
        acc_out.append(o[2])
        modes.append(follower.last_mode)
        jumps.append(follower.jumps)
    assert jumps[199] == 0
    assert 1 <= follower.jumps <= 3
    assert modes[200] == "unsynced"
    poses = np.array(out)
    assert_within_limits(poses, DT, config.planner, rel=1e-3)
    # No step in acceleration, commanded or flown: a tick changes it by at most jerk·dt.
    j_dt = np.asarray(config.planner.max_jerk) * DT * (1 + 1e-3)
    assert (np.abs(np.diff(np.array(acc_out), axis=0)) <= j_dt).all()
    assert (np.abs(np.diff(fd_rates(poses, DT)[1], axis=0)) <= j_dt).all()
    # It rejoins the moved target and follows it again.
    target = np.array([feed(k + 1)[0] for k in range(400)])
    err = np.abs(poses[300:] - target[300:]).max(axis=0)
    assert (err[:3] < 0.5e-3).all() and (err[3:] < 2e-3).all(), err
    assert_moves_like(poses[300:], target[300:], config.planner)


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


@pytest.mark.parametrize("seed", range(4))
def test_planned_move_fed_as_sampled_is_met_exactly(
    seed: int, config: Config, platform: Platform
) -> None:
    # How the follow path parks: a planned move's own state for the end of each tick,
    # without prediction. Such a move runs at the limits (full jerk, often full
    # velocity), and each of its states is met within the tick.
    rng = np.random.default_rng(seed)
    start = platform.neutral_pose
    goal = start + rng.uniform(-1, 1, 6) * np.array([0.03, 0.03, 0.02, 0.1, 0.1, 0.3])
    move = plan_move(start, np.zeros(6), np.zeros(6), goal, config.planner, rate_hz=RATE,
                     platform=platform)
    follower = Follower(config, platform, RATE, start, predict=False)
    ticks = int(np.ceil(move.duration_s * RATE)) + 10
    worst = 0.0
    for k in range(ticks):
        aim = move.sample((k + 1) * DT)
        worst = max(worst, float(np.abs(follower.update(*aim)[0] - aim[0]).max()))
    assert worst < 1e-6
    assert follower.jumps == 0
    assert follower.mode_counts == {"state": ticks}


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
