"""``stewart-hil bench`` section ``sim``: the twin's real-time factor, headless.

Drives :class:`sim.backend.SimBackend` exactly as a run does (write then read
every 50 Hz tick, commands shaped to the physics rate) through a smooth move,
at 240 Hz and 1 kHz physics. Measures; never asserts.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from hil.backends.base import BackendOptions, Setpoint
from hil.config import Config
from hil.geometry import Platform
from hil.kinematics import ik_one
from sim.backend import SimBackend

BENCH_RATES_HZ = (240.0, 1000.0)


def bench_pose(platform: Platform, t_s: float) -> list[float]:
    """A smooth move about the neutral pose: heave, sway and yaw together."""
    ramp = 0.5 - 0.5 * math.cos(math.pi * min(t_s / 2.0, 1.0))
    z = platform.neutral_z_m * ramp
    w = 2 * math.pi * 0.25
    return [
        0.02 * ramp * math.sin(w * t_s),
        0.02 * ramp * math.cos(w * t_s) - 0.02 * ramp,
        z + 0.01 * ramp * math.sin(2 * w * t_s),
        0.0,
        0.0,
        math.radians(10.0) * ramp * math.sin(w * t_s),
    ]


def measure(
    config: Config, platform: Platform, physics_hz: float, duration_s: float
) -> dict[str, float]:
    """One headless run of ``duration_s`` simulated seconds at ``physics_hz``."""
    rate = config.scheduler.rate_hz
    ticks = round(duration_s * rate)
    home = platform.home_leg_m
    backend = SimBackend(config, platform, BackendOptions(physics_hz=physics_hz))
    with backend:
        backend.enable()
        max_gap = 0.0
        t0 = time.perf_counter()
        for k in range(ticks + 1):
            t = k / rate
            lengths = ik_one(platform, bench_pose(platform, t))
            stroke = tuple(lengths[i] - float(home[i]) for i in range(6))
            backend.write(Setpoint(t, stroke, (0.0,) * 6, (0.0,) * 6))
            fb = backend.read(t)
            max_gap = max(max_gap, fb.extra["constraint_gap_m"])
        wall = time.perf_counter() - t0
        summary = backend.summary()
    sim_s = float(summary["sim_time_s"])
    return {
        "sim_time_s": sim_s,
        "wall_s": wall,
        "real_time_factor": sim_s / wall if wall > 0 else math.inf,
        "physics_only_rtf": float(summary["real_time_factor"] or math.inf),
        "steps_per_s": float(summary["physics_steps"]) / wall if wall > 0 else math.inf,
        "max_constraint_gap_mm": max_gap * 1e3,
        "max_tracking_error_mm": float(np.max(summary["max_tracking_error_m"])) * 1e3,
    }


def run_bench(config: Config, platform: Platform, duration_s: float = 10.0) -> dict[str, Any]:
    """Real-time factor (simulated / wall time) of the whole tick loop, per physics rate."""
    out: dict[str, Any] = {"duration_sim_s": duration_s, "command_rate_hz": config.scheduler.rate_hz}
    for hz in BENCH_RATES_HZ:
        r = measure(config, platform, hz, duration_s)
        tag = f"{hz:g}hz"
        out[f"rtf_{tag}"] = r["real_time_factor"]
        out[f"physics_only_rtf_{tag}"] = r["physics_only_rtf"]
        out[f"steps_per_s_{tag}"] = r["steps_per_s"]
        out[f"max_gap_mm_{tag}"] = r["max_constraint_gap_mm"]
        out[f"max_tracking_error_mm_{tag}"] = r["max_tracking_error_mm"]
    return out
