"""Small timing helpers for benchmarks (never used in tests' assertions)."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def per_call_us(fn: Callable[[], object], repeat: int, rounds: int = 5) -> dict[str, float]:
    """Median and best of ``rounds`` rounds of ``repeat`` calls, in µs per call."""
    samples = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn()
        samples.append((time.perf_counter() - t0) / repeat * 1e6)
    return {"median_us": float(np.median(samples)), "best_us": float(min(samples))}


def percentiles_us(samples_s: list[float]) -> dict[str, float]:
    a = np.asarray(samples_s) * 1e6
    return {"p50_us": float(np.percentile(a, 50)), "p99_us": float(np.percentile(a, 99)),
            "max_us": float(a.max())}
