"""Scripted runs of the sim backend: a tick driver, reference moves, error measures.

Used by ``python -m lab.measure.twin`` and the tests. :func:`drive` runs
:class:`SimBackend` tick by tick as the run loop does (write, then read);
:func:`own_moves` writes the paper's moves out by hand, independent of the
trajectory library.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from hil.backends.base import BackendOptions, Feedback, Setpoint
from hil.config import Config, load_config
from hil.geometry import Platform
from hil.kinematics import ik_one
from hil.rotation import rotation_matrices
from sim.backend import SimBackend

Array = npt.NDArray[np.float64]
PoseFn = Callable[[float], Array]

# The legs of the paper's actuators weigh about this much; the default config
# has massless legs, which would hide any leg-mass error in the twin.
CYLINDER_KG = 1.0
ROD_KG = 0.8


def legged_config() -> Config:
    return load_config().replace("actuator", cylinder_mass_kg=CYLINDER_KG, rod_mass_kg=ROD_KG)


def smoothstep(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return u**3 * (10 - 15 * u + 6 * u * u)


@dataclass
class Run:
    """What the backend reported every tick, as arrays."""

    t_s: Array  # (N,) feedback (physics) times
    pose: Array  # (N, 6) measured body poses
    stroke: Array  # (N, 6)
    forces: list[tuple[float | None, ...]]
    gap: Array  # (N,)
    tracking: Array  # (N,)
    goals: Array  # (N, 6) the shaped stroke goals the physics aimed at
    feedback: list[Feedback]
    latency_s: float
    summary: dict[str, Any]


def drive(
    config: Config,
    platform: Platform,
    pose_fn: PoseFn,
    duration_s: float,
    *,
    physics_hz: float | None = None,
) -> Run:
    """Run the sim backend tick by tick as the run loop does: write, then read."""
    rate = config.scheduler.rate_hz
    home = platform.home_leg_m
    opts = BackendOptions() if physics_hz is None else BackendOptions(physics_hz=physics_hz)
    backend = SimBackend(config, platform, opts)
    fbs: list[Feedback] = []
    goals: list[Array] = []
    with backend:
        backend.enable()
        assert backend.twin is not None and backend.shaper is not None
        for k in range(round(duration_s * rate) + 1):
            t = k / rate
            lengths = ik_one(platform, [float(v) for v in pose_fn(t)])
            stroke = tuple(lengths[i] - float(home[i]) for i in range(6))
            backend.write(Setpoint(t, stroke, (0.0,) * 6, (0.0,) * 6))
            fbs.append(backend.read(t))
            goals.append(backend.twin.goals_m())
        latency = backend.shaper.latency_s
        summary = backend.summary()
    return Run(
        t_s=np.array([f.t_s for f in fbs]),
        pose=np.array([f.pose for f in fbs], dtype=np.float64),
        stroke=np.array([f.stroke_m for f in fbs]),
        forces=[f.forces_n or (None,) * 6 for f in fbs],
        gap=np.array([f.extra["constraint_gap_m"] for f in fbs]),
        tracking=np.array([f.extra["tracking_error_m"] for f in fbs]),
        goals=np.array(goals),
        feedback=fbs,
        latency_s=latency,
        summary=summary,
    )


def rotation_error_deg(platform: Platform, a: Array, b: Array) -> Array:
    """(N,) angle of the rotation between two pose sets, degrees."""
    ra = rotation_matrices(np.asarray(a)[:, 3:], platform.euler)
    rb = rotation_matrices(np.asarray(b)[:, 3:], platform.euler)
    rel = np.einsum("nji,njk->nik", ra, rb)
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    out: Array = np.degrees(np.arccos(cos))
    return out


def translation_error_m(a: Array, b: Array) -> Array:
    out: Array = np.linalg.norm(np.asarray(a)[:, :3] - np.asarray(b)[:, :3], axis=1)
    return out


def rise_then(platform: Platform, pose_fn: PoseFn, rise_s: float = 2.5) -> tuple[PoseFn, float]:
    """From home (the retracted stop) up to neutral, a short rest, then ``pose_fn``."""
    start = rise_s + 0.5
    neutral = platform.neutral_pose

    def pose(t: float) -> Array:
        if t < start:
            out: Array = neutral * smoothstep(t / rise_s)
            return out
        return pose_fn(t - start)

    return pose, start


def sequence(keys: list[tuple[float, list[float], float]]) -> tuple[PoseFn, float, list[tuple[float, float]]]:
    """Quintic moves between key poses from neutral, each followed by a hold.

    ``keys``: (move duration, pose at its end, hold after). Returns the pose
    function, its duration and the hold intervals.
    """
    segs: list[tuple[float, float, Array, Array]] = []
    holds: list[tuple[float, float]] = []
    t = 0.0
    prev = np.array([0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
    for dur, key, hold in keys:
        end = np.asarray(key, dtype=np.float64)
        segs.append((t, t + dur, prev, end))
        t += dur
        if hold > 0:
            segs.append((t, t + hold, end, end))
            holds.append((t, t + hold))
            t += hold
        prev = end
    last = prev

    def pose(s: float) -> Array:
        for a, b, p0, p1 in segs:
            if s < b:
                out: Array = p0 + (p1 - p0) * smoothstep((s - a) / (b - a))
                return out
        return last.copy()

    return pose, t, holds


def own_moves() -> dict[str, tuple[PoseFn, float, list[tuple[float, float]]]]:
    """The paper's moves written out by hand: yaw 30°, pitch 20°, roll 15° at +0.1 m; a spiral."""
    d = math.radians
    n = [0.0, 0.0, 0.1, 0.0, 0.0, 0.0]
    test1 = sequence([
        (2.0, [0, 0, 0.1, 0, 0, d(30)], 1.0), (2.0, n, 0.5),
        (2.0, [0, 0, 0.1, 0, d(20), 0], 1.0), (2.0, n, 0.5),
        (2.0, [0, 0, 0.1, d(15), 0, 0], 1.0), (2.0, n, 1.0),
    ])
    test2 = sequence([
        (2.0, [0, 0, 0.1, 0, 0, -d(30)], 1.0), (2.0, [0, 0, 0.1, 0, -d(20), 0], 1.0),
        (2.0, [0, 0, 0.1, -d(15), 0, 0], 1.0), (2.0, [0.05, 0.0, 0.1, 0, 0, 0], 1.0),
        (2.0, [0.0, 0.05, 0.12, 0, 0, 0], 1.0), (2.0, n, 1.0),
    ])

    def spiral(t: float) -> Array:
        # Three turns of a growing circle while climbing 20 mm, then back to the centre.
        u = smoothstep(t / 12.0)
        ang = 2 * math.pi * 3 * u
        r = 0.04 * math.sin(math.pi * u)
        return np.array([r * math.cos(ang), r * math.sin(ang), 0.1 + 0.02 * math.sin(math.pi * u),
                         0.0, 0.0, 0.0])

    return {"test1": test1, "test2": test2, "spiral": (spiral, 13.0, [(12.0, 13.0)])}
