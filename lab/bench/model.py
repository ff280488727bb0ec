"""Benchmarks of the platform model: IK batch vs per-pose, single-pose IK, FK cold and warm."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from hil.config import Config
from hil.geometry import Platform
from hil.kinematics import forward_kinematics_result, ik_one, inverse_kinematics, leg_vectors
from lab.bench.timing import per_call_us


def _random_poses(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = np.zeros((n, 6))
    q[:, :2] = rng.uniform(-0.03, 0.03, (n, 2))
    q[:, 2] = rng.uniform(0.06, 0.14, n)
    q[:, 3:] = rng.uniform(-0.15, 0.15, (n, 3))
    return q


def _plain_per_pose(platform: Platform, poses: np.ndarray) -> np.ndarray:
    """The straightforward way: one numpy IK call per pose."""
    out = np.empty((poses.shape[0], 6))
    for i in range(poses.shape[0]):
        out[i] = np.linalg.norm(leg_vectors(platform, poses[i])[0], axis=1)
    return out


def run_bench(config: Config, platform: Platform) -> dict[str, Any]:
    n = 1_000_000
    q = _random_poses(n)
    inverse_kinematics(platform, q[:1000])
    t_batch = []
    for _ in range(3):
        t0 = time.perf_counter()
        inverse_kinematics(platform, q)
        t_batch.append(time.perf_counter() - t0)
    n_plain = 5000
    t0 = time.perf_counter()
    _plain_per_pose(platform, q[:n_plain])
    t_plain = time.perf_counter() - t0
    pose = [float(v) for v in q[0]]
    single = per_call_us(lambda: ik_one(platform, pose), 20000)
    # FK: cold from the neutral pose, warm from the previous pose along a 500 Hz path.
    m = 500
    path = np.zeros((m, 6))
    t = np.arange(m) / 500.0
    path[:, 2] = 0.1 + 0.03 * np.sin(2 * np.pi * 0.5 * t)
    path[:, 0] = 0.02 * np.sin(2 * np.pi * 0.7 * t)
    path[:, 5] = 0.2 * np.sin(2 * np.pi * 0.4 * t)
    path[:, 3] = 0.1 * np.sin(2 * np.pi * 0.3 * t)
    lengths = inverse_kinematics(platform, path)
    cold = [forward_kinematics_result(platform, lengths[i]) for i in range(m)]
    t0 = time.perf_counter()
    for i in range(m):
        forward_kinematics_result(platform, lengths[i])
    cold_us = (time.perf_counter() - t0) / m * 1e6
    warm_it = []
    t0 = time.perf_counter()
    prev = path[0]
    for i in range(m):
        r = forward_kinematics_result(platform, lengths[i], prev)
        prev = r.pose
        warm_it.append(r.iterations)
    warm_us = (time.perf_counter() - t0) / m * 1e6
    best = min(t_batch)
    return {
        "ik_batch_poses_per_s": n / best,
        "ik_plain_per_pose_poses_per_s": n_plain / t_plain,
        "ik_batch_speedup": (n / best) / (n_plain / t_plain),
        "ik_single_us": single["median_us"],
        "fk_cold_us": cold_us,
        "fk_cold_iterations_mean": float(np.mean([r.iterations for r in cold])),
        "fk_warm_us": warm_us,
        "fk_warm_iterations_mean": float(np.mean(warm_it)),
        "fk_warm_iterations_max": int(max(warm_it)),
        "fk_all_converged": all(r.converged for r in cold),
    }
