"""Planner figures for ``stewart-hil bench``: measured here, never asserted.

* planning time per segment (random rest-to-rest moves, seeded),
* sampling cost per tick (``sample``, ``sample_many``, ``Follower.update``),
* the follower on a 30 mm, 0.5 Hz circle (with 0.1 rad of yaw), fed positions
  only (the timed run) and full states: jumps, modes, and after start-up the
  peak output jerk against the target's (the worst coordinate's ratio) and the
  tracking error; beside it, on the same ticks and alternating which goes
  first, the follower as it was before its stop check was made cheap
  (``lab.bench.planner_reference``), so the speed-up is measured in one run,
  with the largest difference between the two followers' states and whether
  their counters agree,
* the paper's method (leg lengths stepped linearly at 50 Hz) against this
  planner on ``test2``: peak leg speed, acceleration and jerk by finite
  differences of the commanded leg lengths at the same 50 Hz.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from hil.geometry import Platform
from hil.kinematics import inverse_kinematics
from lab.bench.paper_method import leg_rates, linear_leg_steps
from lab.bench.planner_reference import ReferenceFollower
from trajectories.library import build, shipped_sequence
from trajectories.planner import plan_move
from trajectories.streaming import Follower

BENCH_SEED = 20240603
# Ticks of start-up (from rest onto the moving target) left out of the follower's figures.
FOLLOW_SETTLE_TICKS = 100
# The product follower and the reference take turns over this many ticks at a time.
FOLLOW_BLOCK_TICKS = 50


def _percentiles_us(samples_ns: list[int]) -> dict[str, float]:
    arr = np.asarray(samples_ns, dtype=np.float64) / 1000.0
    return {
        "p50": float(np.percentile(arr, 50)),
        "p99": float(np.percentile(arr, 99)),
        "max": float(arr.max()),
        "n": int(arr.size),
    }


def _peaks(lengths: np.ndarray[Any, Any], rate_hz: float) -> dict[str, float]:
    v, a, j = leg_rates(lengths, rate_hz)
    return {
        "peak_leg_speed_m_s": float(np.abs(v).max()),
        "peak_leg_acceleration_m_s2": float(np.abs(a).max()),
        "peak_leg_jerk_m_s3": float(np.abs(j).max()),
    }


def _circle(neutral: np.ndarray[Any, Any], t: float) -> tuple[np.ndarray[Any, Any], ...]:
    w = 2 * math.pi * 0.5
    c, s = math.cos(w * t), math.sin(w * t)
    pos = neutral + np.array([0.03 * c - 0.03, 0.03 * s, 0.0, 0.0, 0.0, 0.1 * s])
    vel = np.array([-0.03 * w * s, 0.03 * w * c, 0.0, 0.0, 0.0, 0.1 * w * c])
    acc = np.array([-0.03 * w * w * c, -0.03 * w * w * s, 0.0, 0.0, 0.0, -0.1 * w * w * s])
    return pos, vel, acc


def _counters(f: Follower | ReferenceFollower) -> tuple[Any, ...]:
    return f.jumps, f.clamped, f.braked, f.mode_counts


def _follow(
    config: Any, platform: Platform, ticks: int, rate_hz: float, *, with_state: bool
) -> dict[str, Any]:
    neutral = platform.neutral_pose
    follower = Follower(config, platform, rate_hz, neutral)
    reference = ReferenceFollower(config, platform, rate_hz, neutral)
    feed = [_circle(neutral, k / rate_hz) for k in range(ticks)]
    args = [f if with_state else f[:1] for f in feed]
    follow_ns: list[int] = []
    reference_ns: list[int] = []
    states: list[tuple[np.ndarray[Any, Any], ...]] = []
    ref_states: list[tuple[np.ndarray[Any, Any], ...]] = []
    # The two take turns, a block of ticks each over the same ticks: each runs as it
    # would alone (tick by tick, each would find the caches full of the other's data),
    # and a slow spell of the host falls on both alike.
    for start in range(0, ticks, FOLLOW_BLOCK_TICKS):
        block = args[start:start + FOLLOW_BLOCK_TICKS]
        for f, times, sink in ((follower, follow_ns, states), (reference, reference_ns, ref_states)):
            for a in block:
                t0 = time.perf_counter_ns()
                state = f.update(*a)
                times.append(time.perf_counter_ns() - t0)
                sink.append(state)
    diff = max(float(np.abs(x - y).max())
               for s, r in zip(states, ref_states, strict=True) for x, y in zip(s, r, strict=True))
    aims = [_circle(neutral, (k + 1) / rate_hz)[0] for k in range(ticks)]
    settle = min(FOLLOW_SETTLE_TICKS, ticks // 2)  # a short run keeps half of itself
    poses = np.array([s[0] for s in states])[settle:]
    target = np.array(aims)[settle:]
    j_out = np.abs(np.diff(poses, 3, axis=0)).max(axis=0) * rate_hz**3
    j_target = np.abs(np.diff(target, 3, axis=0)).max(axis=0) * rate_hz**3
    moving = j_target > 0
    err = np.abs(poses - target).max(axis=0)
    new, ref = _percentiles_us(follow_ns), _percentiles_us(reference_ns)
    return {
        **new,
        "jumps": follower.jumps,
        "modes": dict(follower.mode_counts),
        "peak_jerk_vs_target": float((j_out[moving] / j_target[moving]).max()),
        "peak_yaw_jerk_rad_s3": float(j_out[5]),
        "target_peak_yaw_jerk_rad_s3": float(j_target[5]),
        "max_error_mm": float(err[:3].max() * 1000.0),
        "max_error_mrad": float(err[3:].max() * 1000.0),
        "reference": ref,
        "speedup_p50": ref["p50"] / new["p50"],
        "speedup_p99": ref["p99"] / new["p99"],
        "max_state_diff_vs_reference": diff,
        "counters_match_reference": _counters(follower) == _counters(reference),
    }


def run_bench(
    config: Any, platform: Platform, *, segments: int = 300, ticks: int = 2000,
    rate_hz: float = 50.0,
) -> dict[str, Any]:
    limits = config.planner
    rng = np.random.default_rng(BENCH_SEED)
    neutral = platform.neutral_pose
    span = np.array([0.03, 0.03, 0.03, 0.15, 0.15, 0.3])
    zeros = np.zeros(6)

    plan_ns: list[int] = []
    timed_ns: list[int] = []
    for _ in range(segments):
        a = neutral + rng.uniform(-1, 1, 6) * span
        b = neutral + rng.uniform(-1, 1, 6) * span
        t0 = time.perf_counter_ns()
        fastest = plan_move(a, zeros, zeros, b, limits, rate_hz=rate_hz)
        plan_ns.append(time.perf_counter_ns() - t0)
        t0 = time.perf_counter_ns()
        plan_move(a, zeros, zeros, b, limits, rate_hz=rate_hz, duration_s=fastest.duration_s * 1.5)
        timed_ns.append(time.perf_counter_ns() - t0)

    build_ms = {}
    for name in ("test2", "spiral"):
        t0 = time.perf_counter_ns()
        build(name, config, platform, rate_hz=rate_hz)
        build_ms[name] = (time.perf_counter_ns() - t0) / 1e6

    test2 = build("test2", config, platform, rate_hz=rate_hz)
    times = [float(t) for t in rng.uniform(0.0, test2.duration_s, ticks)]
    sample_ns = []
    for t in times:
        t0 = time.perf_counter_ns()
        test2.sample(t)
        sample_ns.append(time.perf_counter_ns() - t0)
    t0 = time.perf_counter_ns()
    test2.sample_many(np.asarray(times))
    many_us = (time.perf_counter_ns() - t0) / 1000.0 / len(times)

    # The paper's method and this planner on test2, both as 50 Hz leg commands.
    paper_rate = 50.0
    seq = shipped_sequence("test2", platform)
    paper_legs = linear_leg_steps(platform, neutral, seq.segments, paper_rate)
    planned = build("test2", config, platform, rate_hz=paper_rate)
    planner_legs = inverse_kinematics(platform, planned.sample_many(planned.tick_times())[0])

    return {
        "planning_us_per_segment": {
            "fastest": _percentiles_us(plan_ns),
            "with_duration": _percentiles_us(timed_ns),
        },
        "build_ms": build_ms,
        "sampling_us_per_tick": {
            "sample": _percentiles_us(sample_ns),
            "sample_many_mean": many_us,
        },
        "follower_us_per_tick": _follow(config, platform, ticks, rate_hz, with_state=False),
        "follower_full_state": _follow(config, platform, ticks, rate_hz, with_state=True),
        "test2_paper_vs_planner_50hz": {
            "paper_linear_legs": _peaks(paper_legs, paper_rate),
            "ruckig_planner": _peaks(planner_legs, paper_rate),
        },
    }
