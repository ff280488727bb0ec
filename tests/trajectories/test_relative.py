from __future__ import annotations

import numpy as np
import pytest

from hil.config import Config
from trajectories.relative import RelativePlanner

RATE = 50.0
DT = 1 / RATE


def planner(config: Config) -> RelativePlanner:
    return RelativePlanner(config.planner, RATE)


def test_on_the_reference_it_moves_as_the_target_does(config: Config) -> None:
    # The follower on the target's extrapolation: nothing to close, the next state is
    # the target's, and the plan is the shortest there is.
    p0 = np.array([0.01, -0.02, 0.1, 0.05, 0.0, -0.1])
    v0 = np.array([0.05, 0.02, -0.01, 0.1, -0.2, 0.3])
    a = np.array([0.3, -0.4, 0.1, 1.0, 0.5, -2.0])
    target = (p0 + v0 * DT + 0.5 * a * DT * DT, v0 + a * DT, a)
    plan = planner(config).plan((p0, v0, a), target)
    for got, want in zip(plan.next_state, target, strict=True):
        np.testing.assert_allclose(got, want, atol=1e-12)
    assert plan.duration_s == pytest.approx(3 * DT)


def test_an_offset_is_closed_within_the_limits(config: Config) -> None:
    # 2 mm behind a target at 80 % of the velocity limit: catching up may not pass it.
    limits = config.planner
    v_max = np.asarray(limits.max_velocity)
    v = 0.8 * v_max
    target = (v * DT, v, np.zeros(6))
    rp = planner(config)
    plan = rp.plan((np.full(6, -2e-3), v, np.zeros(6)), target)
    assert plan.duration_s > 3 * DT
    ts = np.linspace(0.0, DT, 21)
    vel = np.array([v + np.asarray(plan.traj.at_time(float(t))[1]) for t in ts])
    acc = np.array([np.asarray(plan.traj.at_time(float(t))[2]) for t in ts])
    assert (np.abs(vel) <= v_max * (1 + 1e-9)).all()
    assert (np.abs(acc) <= np.asarray(limits.max_acceleration) * (1 + 1e-9)).all()
    assert rp.within_limits(plan.next_state)
    # It gains on the target.
    assert (plan.next_state[0] - target[0] > -2e-3).all()


def test_tiny_offsets_are_none(config: Config) -> None:
    # Asked to close 1e-13 over three ticks, Ruckig can plan a wiggle out and back.
    rp = planner(config)
    target = (np.zeros(6), np.zeros(6), np.zeros(6))
    here = (np.full(6, 1e-13), np.full(6, -2e-12), np.zeros(6))
    plan = rp.plan(here, target)
    np.testing.assert_array_equal(plan.next_state[2], np.zeros(6))
    np.testing.assert_array_equal(plan.next_state[0], np.zeros(6))


def test_within_limits_keeps_the_velocity_limit_reachable(config: Config) -> None:
    limits = config.planner
    v_max = np.asarray(limits.max_velocity)
    a_max = np.asarray(limits.max_acceleration)
    rp = planner(config)
    zero = np.zeros(6)
    assert rp.within_limits((zero, 0.9 * v_max, zero))
    assert rp.within_limits((zero, 0.9 * v_max, -a_max))  # slowing down
    # At 90 % and still accelerating hard, the velocity limit will be passed.
    assert not rp.within_limits((zero, 0.9 * v_max, a_max))
    assert not rp.within_limits((zero, 1.01 * v_max, zero))
    assert not rp.within_limits((zero, zero, 1.01 * a_max))


def test_min_ticks_below_one_is_refused(config: Config) -> None:
    zero = np.zeros(6)
    with pytest.raises(ValueError, match="min_ticks"):
        planner(config).plan((zero, zero, zero), (zero, zero, zero), min_ticks=0.5)
